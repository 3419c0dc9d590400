"""A model's markers against a trial's: the model restricted to a trial's markers, units and gaps."""

from __future__ import annotations

import dataclasses

import numpy as np

from .._config import float64
from .._errors import SubjectError
from ..data import Trial
from ..model import Model
from ._segments import check_segments, model_local_positions

__all__ = ["check_trial", "select_markers"]

#: Ratios of a trial's marker distances to the static's, with the unit mix-up each suggests.
_UNIT_HINTS = (
    (1000, "the trial seems to be in mm and the static in m"),
    (1e-3, "the trial seems to be in m and the static in mm"),
    (10, "a factor 10 (cm vs mm?)"),
    (0.1, "a factor 10 (cm vs mm?)"),
)


@float64
def select_markers(model: Model, labels) -> Model:
    """The model restricted to the markers among ``labels`` (order kept; ``model`` itself when
    it keeps them all).

    Raises :class:`~gojax.SubjectError` when a segment keeps fewer than 3 markers or only
    collinear ones (its pose could not be tracked).
    """
    labels = set(labels)
    keep = [i for i, lab in enumerate(model.marker_labels) if lab in labels]
    if len(keep) == model.n_markers:
        return model
    sub = dataclasses.replace(
        model,
        marker_labels=tuple(model.marker_labels[i] for i in keep),
        marker_segment=tuple(model.marker_segment[i] for i in keep),
        marker_coords=model.marker_coords[np.asarray(keep, int)],
        marker_weights=model.marker_weights[np.asarray(keep, int)],
    )
    check_segments(sub, "model restricted to the trial's markers")
    return sub


def _distance_ratio(model: Model, markers) -> float | None:
    """Median ratio of the trial's distances between markers of one segment (``markers [F, M, 3]``,
    the model's order) to the model's, over the pairs more than 20 mm apart; None without any."""
    seg = np.asarray(model.marker_segment, int)
    local = model_local_positions(model)
    ratios = []
    for s in range(model.n_segments):
        idx = np.flatnonzero(seg == s)
        for a in range(len(idx)):
            for b in range(a + 1, len(idx)):
                d_model = np.linalg.norm(local[idx[a]] - local[idx[b]])
                d = np.linalg.norm(markers[:, idx[a]] - markers[:, idx[b]], axis=-1)
                if d_model > 0.02 and np.isfinite(d).any():
                    ratios.append(np.nanmedian(d) / d_model)
    return float(np.median(ratios)) if ratios else None


def _longest_gap(visible) -> int:
    """The longest run of False in ``visible [F]`` (frames)."""
    run = best = 0
    for v in visible:
        run = 0 if v else run + 1
        best = max(best, run)
    return best


@float64
def check_trial(model: Model, trial: Trial) -> dict:
    """Check that ``trial`` (metres, matched by label) suits ``model``; return gap statistics.

    Raises :class:`~gojax.SubjectError` when a model marker is absent from the trial's labels,
    when none is ever visible, or when the trial's marker distances are a multiple of the
    static's (a unit mismatch).

    Returns ``{"missing_frames": {label: n}, "longest_gap_frames": {label: n},
    "frames_with_missing_markers": n, "segment_short_frames": {segment: [frames]}}``, the last
    being frames where a segment has fewer than 3 visible markers (reported as
    ``TOO_FEW_MARKERS`` by :func:`gojax.solve`).
    """
    absent = [lab for lab in model.marker_labels if lab not in trial.labels]
    if absent:
        raise SubjectError(
            f"trial {trial.name!r} lacks the model's markers {absent}; build the model with "
            "labels=trial.labels (or select_markers(model, trial.labels))"
        )
    m = trial.select(model.marker_labels)
    vis = np.all(np.isfinite(m), axis=-1)  # [F, M]
    if not vis.any():
        raise SubjectError(f"trial {trial.name!r}: none of the model's markers is ever visible")
    r = _distance_ratio(model, m)
    if r is not None and not 0.7 < r < 1.4:
        hint = ": the two files' markers do not match (a static of another subject, or mislabelled markers?)"
        for f, desc in _UNIT_HINTS:
            if 0.7 < r / f < 1.4:
                hint = (
                    f": the two files' units do not match ({desc}); give the right units: --units mm, cm or m "
                    "on the command line, load_trial(path, units=...) in Python"
                )
        raise SubjectError(
            f"trial {trial.name!r}: distances between markers of the same segment are {r:.3g} times those "
            f"of the static{hint}"
        )
    missing = {lab: int((~vis[:, j]).sum()) for j, lab in enumerate(model.marker_labels) if (~vis[:, j]).any()}
    longest = {lab: g for j, lab in enumerate(model.marker_labels) if (g := _longest_gap(vis[:, j]))}
    seg = np.asarray(model.marker_segment, int)
    short = {}
    for s, name in enumerate(model.segment_names):
        fr = np.flatnonzero(vis[:, seg == s].sum(1) < 3)
        if fr.size:
            short[name] = fr.tolist()
    return {
        "missing_frames": missing,
        "longest_gap_frames": longest,
        "frames_with_missing_markers": int((~vis).any(1).sum()),
        "segment_short_frames": short,
    }
