"""Joint centres and axes from anatomical landmarks: the ISB pelvis frame, the Harrington et al.
2007 hip centres, the epicondyle and malleolar centres and axes, the Delp 1990 subtalar axis (in the foot).

``lm`` maps landmark roles (:data:`gojax.subject.ROLES`) to ``[F, 3]`` positions in metres,
laboratory frame. The axes point to the right for either limb (lateral minus medial for
a right limb, medial minus lateral for a left one), as :func:`gojax.synthetic` mirrors them.
"""

from __future__ import annotations

import warnings

import numpy as np

from .._config import float64

__all__ = [
    "DELP_SUBTALAR_AXIS",
    "ankle_centre",
    "harrington_hip_centres",
    "knee_centre_axis",
    "malleolar_axis",
    "pelvis_axes",
    "side_sign",
    "unit",
]

#: Delp 1990 subtalar axis in the right foot's anatomical frame (X anterior, Y superior, Z lateral).
DELP_SUBTALAR_AXIS = np.array([0.781, 0.600, -0.120]) / np.linalg.norm([0.781, 0.600, -0.120])


def unit(x):
    """``x`` divided by its norm along the last axis (NaN where the norm is 0)."""
    x = np.asarray(x, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return x / np.linalg.norm(x, axis=-1, keepdims=True)


def side_sign(side: str) -> float:
    """+1 for a right limb, -1 for a left one: ``side_sign(side) * (lateral - medial)`` points to the right."""
    return 1.0 if side == "right" else -1.0


def pelvis_axes(lm):
    """Per-frame ISB pelvis axes (origin mid-ASIS; x anterior, y up, z right) and PW, PD (m).

    Returns ``(origin, x, y, z, pw, pd)``: ``[F, 3]`` each, then PW (inter-ASIS distance) and
    PD (mid-ASIS to mid-PSIS, or to the sacrum marker) ``[F]``.
    """
    rasis, lasis = lm["RASIS"], lm["LASIS"]
    if "RPSIS" in lm and "LPSIS" in lm:
        post = 0.5 * (lm["RPSIS"] + lm["LPSIS"])
        if "SACRUM" in lm:  # fill frames where a PSIS is missing
            post = np.where(np.isfinite(post), post, lm["SACRUM"])
    else:
        post = lm["SACRUM"]
    origin = 0.5 * (rasis + lasis)
    z = unit(rasis - lasis)
    a = origin - post
    x = unit(a - np.sum(a * z, -1, keepdims=True) * z)
    y = np.cross(z, x)
    pw = np.linalg.norm(rasis - lasis, axis=-1)
    pd = np.linalg.norm(origin - post, axis=-1)
    return origin, x, y, z, pw, pd


@float64
def harrington_hip_centres(lm: dict, pw: float | None = None, pd: float | None = None):
    """Right and left hip centres ``[F, 3]`` (m) by the Harrington et al. 2007 regression.

    ``lm`` maps roles (RASIS, LASIS and RPSIS+LPSIS or SACRUM) to ``[F, 3]`` positions.
    PW (inter-ASIS) and PD (mid-ASIS to mid-PSIS or sacrum) default to their means over
    the frames. In the ISB pelvis frame, in mm: x = -0.24 PD - 9.9, y = -0.30 PW - 10.9,
    z = +-(0.33 PW + 7.3). Returns ``(right, left, pw, pd)``, PW and PD in metres.
    """
    origin, x, y, z, pw_f, pd_f = pelvis_axes(lm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        pw = float(np.nanmean(pw_f)) if pw is None else pw
        pd = float(np.nanmean(pd_f)) if pd is None else pd
    PW, PD = 1e3 * pw, 1e3 * pd
    lx, ly, lz = 1e-3 * (-0.24 * PD - 9.9), 1e-3 * (-0.30 * PW - 10.9), 1e-3 * (0.33 * PW + 7.3)
    right = origin + lx * x + ly * y + lz * z
    left = origin + lx * x + ly * y - lz * z
    return right, left, pw, pd


def knee_centre_axis(lm, side: str):
    """Knee centre (midpoint of the epicondyles) and epicondyle axis (pointing to the right, not unit), ``[F, 3]``."""
    return 0.5 * (lm["LFE"] + lm["MFE"]), side_sign(side) * (lm["LFE"] - lm["MFE"])


def ankle_centre(lm):
    """Ankle centre: the midpoint of the malleoli, ``[F, 3]``."""
    return 0.5 * (lm["LM"] + lm["MM"])


def malleolar_axis(lm, side: str):
    """Malleolar axis (pointing to the right, not unit), ``[F, 3]``."""
    return side_sign(side) * (lm["LM"] - lm["MM"])
