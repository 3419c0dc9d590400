"""Host-side bookkeeping of a trial's frames for :func:`gojax.solve`: where a frame that the fast
method did not converge on starts again (:func:`nearest_converged`), and the frames left out of
the solve (too few markers) put back into its solution (:func:`with_unsolved_frames`)."""

from __future__ import annotations

import numpy as np

from ._results import _SOLUTION_ARRAYS, TOO_FEW_MARKERS, Solution

__all__ = ["nearest_converged", "with_unsolved_frames"]


def nearest_converged(converged: np.ndarray, starts=(0,), positions: np.ndarray | None = None) -> np.ndarray:
    """For every frame, the index of the nearest converged frame of the same trial (the
    earlier one on a tie; -1 where the trial has none). ``converged`` ``[F]`` bool; ``starts``:
    the first frame of each trial laid end to end; ``positions`` ``[F]`` (increasing within a
    trial): each frame's place in its trial, where frames were left out between them (default:
    ``arange(F)``), by which "nearest" is measured."""
    F = converged.size
    pos = np.arange(F) if positions is None else np.asarray(positions)
    out = np.full(F, -1)
    for a, b in zip(starts, list(starts[1:]) + [F]):
        ok = np.asarray(converged[a:b], bool)
        i, p = np.arange(b - a), pos[a:b]
        before = np.maximum.accumulate(np.where(ok, i, -1))  # the last converged at or before i
        after = np.minimum.accumulate(np.where(ok, i, b - a)[::-1])[::-1]  # the first at or after
        has_after = after < b - a
        d_before = p - p[np.maximum(before, 0)]
        d_after = p[np.minimum(after, b - a - 1)] - p
        earlier = (before >= 0) & (~has_after | (d_before <= d_after))
        out[a:b] = np.where(earlier, before + a, np.where(has_after, after + a, -1))
    return out


def with_unsolved_frames(sol: Solution | None, kept, total: int, n_segments: int, width: int, n_constraints: int):
    """The solution of ``total`` frames, from ``sol``, that of the frames ``kept`` (in their
    order, padding frames after them; None: no frame kept): every other frame reported as
    ``TOO_FEW_MARKERS``, with NaN coordinates, residuals and multipliers and no step, as
    :func:`solve_arrays` reports the frames it cannot pose. Numpy arrays."""
    fill = {
        "q": (np.nan, (n_segments, 12), float),
        "converged": (False, (), bool),
        "result": (TOO_FEW_MARKERS, (), np.int32),
        "steps": (0, (), np.int32),
        "constraint_residual": (np.nan, (), float),
        "marker_residual": (np.nan, (width,), float),
        "multipliers": (np.nan, (n_constraints,), float),
        "used_fallback": (False, (), bool),
    }
    arrays = {}
    for name in _SOLUTION_ARRAYS:
        value, shape, dtype = fill[name]
        a = np.full((total,) + shape, value, dtype)
        if sol is not None:
            a[kept] = np.asarray(getattr(sol, name))[: kept.size]
        arrays[name] = a
    return Solution(**arrays)
