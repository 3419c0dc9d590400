"""The one padding rule: trials of any length and marker set share one compiled program.

:func:`gojax.solve` solves a trial in calls of a fixed number of frames
(:attr:`gojax.Padding.chunk_frames`), each padded, spread so that the calls can run side by
side (:func:`frame_rows`), and lays every segment's markers out in a fixed number of slots
(:func:`padded_model`). Padding frames and slots are missing markers (NaN, weight 0): they
change no result and are cut off again.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..model._model import Model

__all__ = ["padded_model", "pad_markers", "frame_rows"]


#: The padded models of the models solved last (``id(model)`` -> (model, slots, padded, index)): a
#: model is immutable, and it is held here, so that its ``id`` names it while it is kept.
_PADDED: dict[int, tuple] = {}
_PADDED_KEPT = 16


def padded_model(model: Model, slots: int = 8) -> tuple[Model, np.ndarray]:
    """A copy of ``model`` with every segment's markers padded to ``slots`` (a multiple of 4
    at least as large as its largest segment's count) and generic labels (``"foot0"``...),
    plus ``index [S * slots]`` (read-only): the original marker of each slot, or -1.

    Models of different subjects, marker sets and trials then have the same static
    structure (same joint model and side), so that one compiled solver serves them all.
    A concrete model only (its marker coordinates are read on the host). The padded models of
    the last few models are kept (half a millisecond of every :func:`gojax.solve` call
    otherwise).
    """
    kept = _PADDED.get(id(model))
    if kept is not None and kept[0] is model and kept[1] == slots:
        return kept[2], kept[3]
    padded, index = _padded_model(model, slots)
    index.setflags(write=False)
    if len(_PADDED) >= _PADDED_KEPT:
        _PADDED.pop(next(iter(_PADDED)))
    _PADDED[id(model)] = (model, slots, padded, index)
    return padded, index


def _padded_model(model: Model, slots: int) -> tuple[Model, np.ndarray]:
    seg = np.asarray(model.marker_segment, int)
    need = max(int(np.max(np.bincount(seg, minlength=model.n_segments))), 1)
    slots = max(int(slots), 4 * int(np.ceil(need / 4)))
    index = np.full(model.n_segments * slots, -1, int)
    for s in range(model.n_segments):
        idx = np.flatnonzero(seg == s)
        index[s * slots : s * slots + idx.size] = idx
    have = index >= 0
    coords = np.zeros((index.size, 3))
    coords[have] = np.asarray(model.marker_coords)[index[have]]
    weights = np.zeros(index.size)
    weights[have] = np.asarray(model.marker_weights)[index[have]]
    labels = tuple(f"{model.segment_names[k // slots]}{k % slots}" for k in range(index.size))
    padded = dataclasses.replace(
        model,
        marker_labels=labels,
        marker_segment=tuple(k // slots for k in range(index.size)),
        marker_coords=jnp.asarray(coords),
        marker_weights=jnp.asarray(weights),
    )
    return padded, index


def pad_markers(markers: np.ndarray, index: np.ndarray | None, n_frames: int, rows=None) -> np.ndarray:
    """``markers [F, M, 3]`` laid out as ``[n_frames, slots, 3]`` by ``index`` (or kept in
    their order when None), each frame in its row of ``rows`` (:func:`frame_rows`; default:
    the first ``F`` rows), NaN elsewhere."""
    F = markers.shape[0]
    width = markers.shape[1] if index is None else index.size
    rows = np.arange(F) if rows is None else np.asarray(rows)
    out = np.full((n_frames, width, 3), np.nan)
    if index is None:
        out[rows] = markers
    else:
        have = index >= 0
        out[np.ix_(rows, np.flatnonzero(have))] = markers[:, index[have]]
    return out


def frame_rows(frames: int, chunk: int, block: int = 1, calls: int = 1) -> tuple[np.ndarray, int]:
    """Where each of ``frames`` frames goes in the rows of calls of ``chunk`` frames:
    ``(rows [frames], n_rows)``, ``n_rows`` a multiple of ``chunk``.

    The frames keep their order and each call takes a run of them: as few calls as hold the
    frames, but at least ``calls`` (the calls that run side by side, :attr:`gojax.Padding.workers`)
    where the frames make that many blocks of ``block`` frames (the blocks that the rigid SQP
    iterates on, :attr:`gojax.RigidSQP.chunk_frames`), rounded up to a multiple of ``calls``.
    Each call takes whole blocks (the last frames may make a part of one), as many as the next
    call or one more, so that calls run side by side end together; the rest of each call is
    padding. With ``calls=1`` and ``block=chunk``, the frames fill the calls one after the
    other (rows ``0 .. frames-1``).
    """
    if frames <= 0:
        return np.zeros(0, int), 0
    calls = max(int(calls), 1)
    block = max(1, min(int(block), chunk))
    blocks = -(-frames // block)
    fewest = -(-blocks // (chunk // block))  # a call holds whole blocks only
    n_calls = max(fewest, min(blocks, -(-fewest // calls) * calls))
    per_call = np.full(n_calls, blocks // n_calls) + (np.arange(n_calls) < blocks % n_calls)
    first = np.concatenate([[0], np.cumsum(per_call)[:-1]]) * block  # each call's first frame
    frame = np.arange(frames)
    call = np.searchsorted(first, frame, side="right") - 1
    return call * chunk + frame - first[call], n_calls * chunk
