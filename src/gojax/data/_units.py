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


def _units_fix(units: str = "mm") -> str:
    """How to give the right length units, on the command line and in Python (for messages)."""
    return f"--units {units} on the command line, load_trial(path, units={units!r}) in Python"


def length_scale(units: str, *, where: str = "") -> float:
    """Metres per unit for ``"mm"``, ``"cm"`` or ``"m"`` (and spelled-out forms); TrialFileError otherwise."""
    key = str(units).strip().lower()
    if key not in _LENGTH_UNITS:
        raise TrialFileError(
            f"{where}unknown length units {units!r}: gojax reads mm, cm or m. "
            f"Pass the right one ({_units_fix('mm')}; or cm, m), or fix the file's units."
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
            f"are wrong (millimetres labelled as metres?). Pass the right ones ({_units_fix('mm')})."
        )
    if markers_m.shape[1] >= 3:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            extent = np.nanmax(markers_m, axis=1) - np.nanmin(markers_m, axis=1)  # [F, 3]
            typical = np.nanmedian(np.nanmax(extent, axis=1))
        if np.isfinite(typical) and typical < 0.01:
            warnings.warn(
                f"{where}the markers span only {typical * 1000:.1f} mm within a frame after converting from "
                f"{units!r}: are these metres labelled as millimetres? If so, pass {_units_fix('m')}.",
                stacklevel=3,
            )


def infer_length_units(values: np.ndarray, where: str = "") -> str | None:
    """The length units (``"mm"``, ``"cm"`` or ``"m"``) of marker coordinates ``[F, M, 3]`` whose
    file does not say them, from the body's size: the markers' typical extent within a frame
    (median over frames with at least 3 markers of the largest per-axis range) must be that of
    a lower body or a whole body, 0.3-3 m, in exactly one of the units. None when it is not
    (too few markers, or a size that fits none): the caller then asks for the units."""
    v = np.asarray(values, float)
    seen = np.isfinite(v).all(-1) & ~(v == 0).all(-1)
    if v.ndim != 3 or v.shape[1] < 3:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        w = np.where(seen[..., None], v, np.nan)
        extent = np.nanmax(np.nanmax(w, axis=1) - np.nanmin(w, axis=1), axis=1)  # [F]
        typical = float(np.nanmedian(extent[seen.sum(1) >= 3])) if np.any(seen.sum(1) >= 3) else float("nan")
    if not np.isfinite(typical):
        return None
    fits = [u for u in ("mm", "cm", "m") if 0.3 <= typical * _LENGTH_UNITS[u] < 3.0]
    if len(fits) != 1:
        return None
    warnings.warn(
        f"{where}the file does not say its length units (POINT:UNITS missing or empty): the markers span "
        f"{typical:.4g} units in a frame, a body's size ({typical * _LENGTH_UNITS[fits[0]]:.2f} m) in "
        f"{fits[0]}, so read as {fits[0]}. If that is wrong, pass the units ({_units_fix(fits[0])}).",
        stacklevel=4,
    )
    return fits[0]
