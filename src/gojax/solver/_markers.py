"""Markers of a trial in a model's marker order: the input of every solver."""

from __future__ import annotations

import warnings

import jax
import numpy as np

from .._errors import InputError

__all__ = ["as_marker_array", "MissingMarkersWarning"]


class MissingMarkersWarning(UserWarning):
    """Some of the model's markers are absent from a trial: they are treated as missing."""


def _is_trial(x) -> bool:
    return hasattr(x, "labels") and hasattr(x, "markers") and hasattr(x, "select")


def as_marker_array(trial, model, *, warn: bool = True):
    """Marker array ``[F, M, 3]`` (metres) in the model's marker order, validated.

    ``trial`` is a :class:`gojax.Trial` (matched by label) or an array already in the
    model's order. A model marker whose label the trial lacks (a medial landmark placed
    only for the static, say) is missing in every frame: NaN, so weight 0 in the
    objective, and a :class:`MissingMarkersWarning` names it.

    Raises:
        InputError: a wrong shape, no frame, coordinates that look like millimetres.
    """
    if _is_trial(trial):
        have = set(trial.labels)
        absent = [lab for lab in model.marker_labels if lab not in have]
        if absent and warn:
            warnings.warn(
                f"trial {getattr(trial, 'name', '')!r} lacks the model's markers {absent}: they are treated as "
                "missing in every frame",
                MissingMarkersWarning,
                stacklevel=3,
            )
        markers = np.full((trial.markers.shape[0], model.n_markers, 3), np.nan)
        present = [j for j, lab in enumerate(model.marker_labels) if lab in have]
        if present:
            markers[:, present] = trial.select([model.marker_labels[j] for j in present])
    elif isinstance(trial, jax.core.Tracer):
        # inside jit/grad: only the shape can be checked, the units cannot
        markers = trial[None] if trial.ndim == 2 else trial
        if markers.ndim != 3 or markers.shape[1:] != (model.n_markers, 3) or markers.shape[0] == 0:
            raise InputError(f"markers must have shape [frames, {model.n_markers}, 3] in metres, got {trial.shape}")
        return markers
    else:
        markers = np.asarray(trial, dtype=float)
        if markers.ndim == 2 and markers.shape == (model.n_markers, 3):
            markers = markers[None]
        if markers.ndim != 3 or markers.shape[1:] != (model.n_markers, 3):
            raise InputError(
                f"markers must have shape [frames, {model.n_markers}, 3] (the model's markers "
                f"{list(model.marker_labels)[:6]}... in metres), got {markers.shape}"
            )
    if markers.shape[0] == 0:
        raise InputError("the trial has no frames")
    finite = markers[np.isfinite(markers)]
    if finite.size and np.nanmax(np.abs(finite)) > 100.0:
        raise InputError(
            f"marker coordinates reach {np.nanmax(np.abs(finite)):.0f}: gojax works in metres and these look "
            "like millimetres; divide by 1000 (gj.load_trial converts from the file's units; on the command "
            "line, --units mm)."
        )
    return markers
