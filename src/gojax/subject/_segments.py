"""The four segments' natural coordinates from landmarks, marker positions in the segments, and
the checks that a static's segments are plausible and trackable (Duprey et al. 2010).

Natural coordinates ``Q = [u, rP, rD, w]`` (metres, laboratory frame), with ``u = unit(v x w)``
and ``v = rP - rD`` for every segment:

- pelvis: ``rD`` midpoint of the two hip centres, ``rP`` the point 0.68 PW above it along
  the pelvis Y axis (about L5/S1, 0.17 m for PW = 0.25 m), ``w = unit(RASIS - LASIS)`` (to
  the right, either side), so that ``u`` is the ISB pelvis X axis;
- thigh: ``rP`` hip centre, ``rD`` knee centre, ``w`` the knee axis (epicondyles or SARA);
- shank: ``rP`` knee centre, ``rD`` ankle centre (midpoint of the malleoli), ``w`` the
  malleolar axis;
- foot: ``rP`` ankle centre, ``rD`` midpoint of the metatarsal heads (or the toe marker),
  ``w = MH5 - MH1`` (with a single forefoot marker: the malleolar axis made orthogonal
  to ``v``).

For a left limb every ``w`` still points to the right (medial minus lateral).
"""

from __future__ import annotations

import numpy as np

from .._errors import SubjectError
from ..geometry import b_matrix, segment_frame
from ..model import FOOT, PELVIS, SHANK, THIGH, Model
from ._landmarks import (
    DELP_SUBTALAR_AXIS,
    ankle_centre,
    harrington_hip_centres,
    malleolar_axis,
    pelvis_axes,
    side_sign,
    unit,
)

__all__ = [
    "COLLINEAR_TOL_M",
    "PLAUSIBLE_SIZES_M",
    "SEGMENT_INDEX",
    "anatomical_frame",
    "check_segments",
    "check_sizes",
    "landmark_segments",
    "line_distance",
    "local_positions",
    "model_local_positions",
    "natural_coordinates",
    "reshape_chain",
    "subtalar_axis",
]

#: Segment name -> index in the model.
SEGMENT_INDEX = {"foot": FOOT, "shank": SHANK, "thigh": THIGH, "pelvis": PELVIS}

#: Plausible segment lengths and pelvis width (m) of an adult or child lower limb, for unit checks.
PLAUSIBLE_SIZES_M = {"thigh": (0.20, 0.70), "shank": (0.20, 0.65), "foot": (0.06, 0.35), "pelvis width": (0.12, 0.45)}

#: The foot's anatomical axes (X anterior, Y superior, Z) from its Buw axes (X superior, Y posterior, Z).
_BUW_TO_ANATOMICAL = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

#: Markers of a segment closer than this to a common line (RMS, m) cannot give its rotation.
COLLINEAR_TOL_M = 0.005


def natural_coordinates(rP, rD, w):
    """``[F, 12]`` natural coordinates ``[u, rP, rD, unit(w)]`` with ``u = unit((rP - rD) x w)``."""
    w = unit(w)
    u = unit(np.cross(rP - rD, w))
    return np.concatenate([u, rP, rD, w], axis=-1)


def landmark_segments(lm: dict, side: str, hip_centre, knee_centre, knee_axis, pw: float):
    """Per-frame ``Q [F, 4, 12]`` of the four segments from landmark series ``[F, 3]`` (see the
    module docstring); ``pw`` is the pelvis width (m) that places the pelvis's ``rP``."""
    sgn = side_sign(side)
    _, _, y, z, _, _ = pelvis_axes(lm)
    hr, hl, _, _ = harrington_hip_centres(lm)
    mid_hjc = 0.5 * (hr + hl)
    F = lm["RASIS"].shape[0]
    q = np.full((F, 4, 12), np.nan)
    q[:, PELVIS] = natural_coordinates(mid_hjc + 0.68 * pw * y, mid_hjc, z)
    ajc = ankle_centre(lm)
    q[:, THIGH] = natural_coordinates(hip_centre, knee_centre, knee_axis)
    q[:, SHANK] = natural_coordinates(knee_centre, ajc, malleolar_axis(lm, side))
    if "MH1" in lm and "MH5" in lm:
        fore = 0.5 * (lm["MH1"] + lm["MH5"])
        wf = sgn * (lm["MH5"] - lm["MH1"])
    else:
        fore = next(lm[k] for k in ("TOE", "MH1", "MH5") if k in lm)
        v = unit(ajc - fore)
        wm = malleolar_axis(lm, side)
        wf = wm - np.sum(wm * v, -1, keepdims=True) * v
    q[:, FOOT] = natural_coordinates(ajc, fore, wf)
    return q


def reshape_chain(q_mean, geom, hip_centre):
    """``q_ref`` near ``q_mean`` [4, 12] with exactly the geometry ``geom`` (L, alpha, beta,
    gamma arrays [4]): each segment keeps its orthonormal frame, the pelvis its rD, the
    thigh starts at the hip centre and each distal segment starts where its proximal
    one ends, so that the knee and ankle centres are shared."""
    q_mean = np.asarray(q_mean, float)
    R, _ = segment_frame(q_mean, "uv")
    B = b_matrix(*(np.asarray(g, float) for g in geom), "uv")
    M = R @ B  # columns u, v, w
    out = np.zeros((4, 12))

    def put(s, rP):
        u, v, w = M[s][:, 0], M[s][:, 1], M[s][:, 2]
        out[s] = np.concatenate([u, rP, rP - v, w])

    qm = np.asarray(q_mean)
    put(PELVIS, qm[PELVIS, 6:9] + M[PELVIS][:, 1])  # keep rD (mid hip centres)
    put(THIGH, np.asarray(hip_centre))
    put(SHANK, out[THIGH, 6:9])
    put(FOOT, out[SHANK, 6:9])
    return out


def anatomical_frame(q_seg, is_foot: bool) -> np.ndarray:
    """Rotation ``[3, 3]`` (columns X anterior, Y superior/proximal, Z = w) of a segment's
    anatomical frame as the mechanisms of :mod:`gojax.model` define it: the ``Buv`` frame
    of its natural coordinates ``q_seg [12]``, or for the foot its ``Buw`` frame turned
    -90 degrees about Z."""
    if is_foot:
        Rb, _ = segment_frame(np.asarray(q_seg, float), "uw")
        return Rb @ _BUW_TO_ANATOMICAL
    R, _ = segment_frame(np.asarray(q_seg, float), "uv")
    return R


def subtalar_axis(q_foot, side: str) -> np.ndarray:
    """The Delp 1990 subtalar axis ``[3]`` (unit, laboratory frame) at the foot pose ``q_foot [12]``:
    :data:`DELP_SUBTALAR_AXIS` in the foot's :func:`anatomical_frame`, its Z component mirrored for a
    left foot (whose ``w`` points medially)."""
    return anatomical_frame(q_foot, True) @ (DELP_SUBTALAR_AXIS * np.array([1.0, 1.0, side_sign(side)]))


def local_positions(geom, seg_idx, coords):
    """Markers' positions ``[..., M, 3]`` (m) from their segment's ``rP``, in its orthonormal ``uv``
    frame, from their natural coordinates ``coords [..., M, 3]`` (e.g. one row per static frame;
    NaN stays NaN), segment indices ``seg_idx [M]`` and the segments' geometry
    ``geom = (L, alpha, beta, gamma)``."""
    B = b_matrix(*(np.asarray(g, float)[seg_idx] for g in geom), "uv")  # [M, 3, 3]
    return np.einsum("mij,...mj->...mi", B, np.asarray(coords, float))


def model_local_positions(model: Model):
    """:func:`local_positions` of every marker of ``model``, ``[M, 3]`` (m)."""
    geom = (model.length, model.alpha, model.beta, model.gamma)
    return local_positions(geom, np.asarray(model.marker_segment, int), np.asarray(model.marker_coords))


def line_distance(p):
    """RMS distance (m) of points ``[n, 3]`` from their best-fit line."""
    p = np.asarray(p, float)
    if len(p) < 2:
        return 0.0
    s = np.linalg.svd(p - p.mean(0), compute_uv=False)
    return float(np.sqrt(np.sum(s[1:] ** 2) / len(p)))


def check_segments(model: Model, where: str, min_markers: int = 3):
    """Raise :class:`~gojax.SubjectError` when a segment of ``model`` has fewer than ``min_markers``
    markers or only collinear ones (within :data:`COLLINEAR_TOL_M`)."""
    seg = np.asarray(model.marker_segment, int)
    local = model_local_positions(model)
    for s, name in enumerate(model.segment_names):
        idx = np.flatnonzero(seg == s)
        labs = [model.marker_labels[i] for i in idx]
        if idx.size < min_markers:
            raise SubjectError(
                f"{where}: the {name} has {idx.size} marker(s) {labs}; its pose needs at least {min_markers} "
                "non-collinear markers present in both the static and the trial (add technical markers to the "
                "marker set's segment, or check the labels)"
            )
        d = line_distance(local[idx])
        if d < COLLINEAR_TOL_M:
            raise SubjectError(
                f"{where}: the {name}'s markers {labs} are collinear (RMS {1e3 * d:.1f} mm from a common line): "
                "they cannot give the segment's rotation about that line. Add a marker off the line (a cluster "
                "or a technical marker) to the segment."
            )


def check_sizes(geom, pw: float, where: str):
    """Raise :class:`~gojax.SubjectError` when the thigh, shank or foot length (``geom[0]``, m) or the
    pelvis width ``pw`` (m) is outside :data:`PLAUSIBLE_SIZES_M`, saying which unit error it suggests."""
    L = np.asarray(geom[0])
    vals = {"thigh": L[THIGH], "shank": L[SHANK], "foot": L[FOOT], "pelvis width": pw}
    lim = PLAUSIBLE_SIZES_M
    bad = {k: v for k, v in vals.items() if not (lim[k][0] <= v <= lim[k][1])}
    if not bad:
        return
    desc = ", ".join(
        f"{k} {1e3 * v:.4g} mm (expected {1e3 * lim[k][0]:.0f}-{1e3 * lim[k][1]:.0f})" for k, v in bad.items()
    )
    # a units error scales every size by the same power of ten: the one that makes them all plausible
    causes = {
        10: ("large", "mm declared as cm", "mm"),
        100: ("large", "cm declared as m", "cm"),
        1000: ("large", "mm declared as m", "mm"),
        0.1: ("small", "cm declared as mm", "cm"),
        0.01: ("small", "m declared as cm", "m"),
        0.001: ("small", "m declared as mm", "m"),
    }
    # (all sizes but one: a landmark-based size, e.g. the thigh from a hip centre placed in mm, may not scale)
    fits = [f for f in causes if sum(lim[k][0] <= v / f <= lim[k][1] for k, v in vals.items()) >= len(vals) - 1]
    if fits:
        f = fits[0]
        size, what, units = causes[f]
        times = f if f > 1 else 1 / f
        hint = (
            f" Every size is {times:.0f}x too {size}, as when the file's units are wrong ({what}?): a units "
            f"problem, not a marker one. Give the right units: --units {units} on the command line, "
            f"load_trial(path, units={units!r}) in Python."
        )
    elif (ratio := float(np.median([v / np.mean(lim[k]) for k, v in vals.items()]))) > 3 or ratio < 1 / 3:
        size = "large" if ratio > 1 else "small"
        hint = (
            f" The sizes are ~{max(ratio, 1 / ratio):.0f}x too {size}: check the units and the scale of the file "
            "(--units mm, cm or m on the command line; load_trial(path, units=...) in Python)."
        )
    else:
        hint = " Check the landmark labels (a marker set mapping) and that the right markers are on the right segments."
    raise SubjectError(f"{where}: implausible segment sizes: {desc}.{hint}")
