"""Units of the files: metres per length unit, newtons per force unit, and a plausibility check of marker coordinates."""

from __future__ import annotations

import warnings

import numpy as np

from .._errors import TrialFileError

__all__ = ["length_scale"]

_LENGTH_UNITS = {
    "m": 1.0,
    "meter": 1.0,
    "meters": 1.0,
    "metre": 1.0,
    "metres": 1.0,
    "cm": 1e-2,
    "centimeter": 1e-2,
    "centimeters": 1e-2,
    "centimetre": 1e-2,
    "centimetres": 1e-2,
    "mm": 1e-3,
    "millimeter": 1e-3,
    "millimeters": 1e-3,
    "millimetre": 1e-3,
    "millimetres": 1e-3,
}

_FORCE_UNITS = {"n": 1.0, "newton": 1.0, "newtons": 1.0, "kn": 1e3}

# Markers farther than this from the origin after conversion (m) mean the units are wrong.
_MAX_PLAUSIBLE_M = 100.0


def length_scale(units: str, *, where: str = "") -> float:
    """Metres per unit for ``"mm"``, ``"cm"`` or ``"m"`` (and spelled-out forms); TrialFileError otherwise."""
    key = str(units).strip().lower()
    if key not in _LENGTH_UNITS:
        raise TrialFileError(
            f"{where}unknown length units {units!r}: gojax reads mm, cm or m. "
            "Pass the right one with load_trial(path, units='mm') (or 'cm', 'm'), or fix the file's units."
        )
    return _LENGTH_UNITS[key]


def _check_plausible(markers_m: np.ndarray, where: str, units: str) -> None:
    """TrialFileError when converted coordinates are far too large; a warning when far too small."""
    finite = markers_m[np.isfinite(markers_m)]
    if finite.size == 0:
        return
    big = float(np.max(np.abs(finite)))
    if big > _MAX_PLAUSIBLE_M:
        raise TrialFileError(
            f"{where}marker coordinates reach {big:.0f} m after converting from {units!r}: the file's units "
            "are wrong (millimetres labelled as metres?). Pass the right ones with load_trial(path, units='mm')."
        )
    if markers_m.shape[1] >= 3:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            extent = np.nanmax(markers_m, axis=1) - np.nanmin(markers_m, axis=1)  # [F, 3]
            typical = np.nanmedian(np.nanmax(extent, axis=1))
        if np.isfinite(typical) and typical < 0.01:
            warnings.warn(
                f"{where}the markers span only {typical * 1000:.1f} mm within a frame after converting from "
                f"{units!r}: are these metres labelled as millimetres? Pass units='m' if so.",
                stacklevel=3,
            )
