"""Model construction from a static trial (Duprey et al. 2010; reference section 5).

:func:`build_model` turns a static trial (or a quiet window of a dynamic trial when there
is no static) into a :class:`~gojax.model.Model`:

* landmarks are found by label through a marker set (:mod:`gojax.markersets`);
* every static frame gives the natural coordinates of the four segments
  (``Q = [u, rP, rD, w]``, metres, laboratory frame):

  - pelvis: ``rD`` midpoint of the two hip centres, ``rP`` the point 0.68 PW above it
    along the pelvis Y axis (about L5/S1, 0.17 m for PW = 0.25 m), ``w = unit(RASIS -
    LASIS)`` (to the right, either side), ``u = unit(v x w)`` = the ISB pelvis X axis;
  - thigh: ``rP`` hip centre (Harrington et al. 2007 regression, or SCoRE), ``rD`` knee
    centre (midpoint of the epicondyles, or its projection on the SARA axis), ``w`` the
    epicondyle (or SARA) axis;
  - shank: ``rP`` knee centre, ``rD`` ankle centre (midpoint of the malleoli), ``w`` the
    malleolar axis;
  - foot: ``rP`` ankle centre, ``rD`` midpoint of the metatarsal heads (or the toe
    marker), ``w = unit(MH5 - MH1)`` (with a single forefoot marker: the malleolar axis
    made orthogonal to ``v``);

  ``u = unit(v x w)`` for every segment; for a left limb ``w`` still points to the right
  (medial - lateral), as :func:`gojax.synthetic` mirrors it;
* ``L``, ``alpha``, ``beta``, ``gamma`` and every marker's natural coordinates are averaged
  over the static frames; the reference pose ``q_ref`` (mean landmarks, reshaped to the
  averaged geometry, joint centres shared) gives the joint constants
  (:func:`gojax.joint_models.build_joints`; P mechanisms scaled by the shank length, the
  U ankle's subtalar axis from Delp 1990 in the foot's anatomical frame).

P mechanisms get their reference pose at the static (:func:`align_mechanisms`), and
:func:`solve_staged` solves a trial from a spherical-joint first pass, so that Newton's
method stays on the mechanism's anatomical assembly branch.

Main entry points: :func:`build_model` (the model), :func:`calibrate_static` (the model
and how it was obtained, a :class:`Calibration`), :func:`select_markers` (a model
restricted to a trial's markers), :func:`check_trial` (units and gaps of a trial),
:func:`solve_staged` (the solve for real trials), :func:`load_standard` (a file in the
package's laboratory frame). Errors that a user can fix (a missing landmark, collinear
markers, wrong units) raise :class:`SubjectError` (or
:class:`~gojax.markersets.MarkerSetError`) with a message saying what to do.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..geometry import _frames as _frames
from ..geometry import _natural as natural
from ..data._io import detect_axes, load_trial, to_standard_frame
from ..model._joint_models import build_joints, parse_joint_model
from ..model._primitives import Ligament, SphereOnPlane, Spherical
from ..model._mechanisms import mechanism_constants, with_mechanism_constants
from ._markersets import SEGMENT_NAMES, MarkerSetError, ResolvedMarkerSet, detect_markerset, match_labels
from ..model._model import FOOT, PELVIS, SEGMENTS, SHANK, THIGH, Model
from ..data._trial import Trial
from .._errors import SubjectError
from .._config import float64

__all__ = [
    "Calibration",
    "SubjectError",
    "DELP_SUBTALAR_AXIS",
    "align_mechanisms",
    "build_model",
    "calibrate_static",
    "check_trial",
    "conform_labels",
    "harrington_hip_centres",
    "load_standard",
    "quiet_window",
    "rename_labels",
    "select_markers",
]

#: Delp 1990 subtalar axis in the right foot's anatomical frame (X anterior, Y superior, Z lateral).
DELP_SUBTALAR_AXIS = np.array([0.781, 0.600, -0.120]) / np.linalg.norm([0.781, 0.600, -0.120])

_SEG_INDEX = {"foot": FOOT, "shank": SHANK, "thigh": THIGH, "pelvis": PELVIS}

#: Plausible segment lengths (m) of an adult or child lower limb, for unit checks.
_PLAUSIBLE = {"thigh": (0.20, 0.70), "shank": (0.20, 0.65), "foot": (0.06, 0.35), "pelvis width": (0.12, 0.45)}

#: Markers of a segment closer than this to a common line (RMS, m) cannot give its rotation.
COLLINEAR_TOL_M = 0.005


# --------------------------------------------------------------------------- trials


@float64
def load_standard(path_or_trial, *, units: str | None = None, name: str | None = None):
    """A trial in the package's laboratory frame (X anterior, Y up, Z right), metres.

    Loads a C3D/TRC path with :func:`gojax.load_trial` (``units`` overrides the file's) and
    rotates it with :func:`gojax.to_standard_frame`. Returns ``(trial, R, axes)`` where
    ``R`` is the rotation applied and ``axes`` the :class:`~gojax.io.AxesGuess`.
    """
    trial = path_or_trial if isinstance(path_or_trial, Trial) else load_trial(path_or_trial, units=units, name=name)
    axes = detect_axes(trial)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rotated, R = to_standard_frame(trial, axes)
    return rotated, R, axes


@float64
def rename_labels(trial: Trial, rename: dict) -> Trial:
    """A copy of ``trial`` with labels renamed (``{old: new}``), e.g. a marker set's canonical names."""
    if not rename:
        return trial
    labels = tuple(rename.get(x, x) for x in trial.labels)
    return Trial(trial.markers, labels, trial.rate, trial.time, dict(trial.events), trial.name)


def _window_mean(x, n):
    c = np.concatenate([[0.0], np.cumsum(x)])
    return (c[n:] - c[:-n]) / n


@float64
def conform_labels(trial: Trial, labels) -> Trial:
    """``trial`` with the labels that match ``labels`` loosely (case, ``Subject:`` prefix)
    renamed to exactly those."""
    found = match_labels(list(labels), trial.labels)
    return rename_labels(trial, {v: k for k, v in found.items() if v != k})


@float64
def quiet_window(trial: Trial, labels, seconds: float = 0.1, speed_labels=None, extension=None) -> np.ndarray:
    """Frame indices of a quiet window of ``seconds`` in which every one of ``labels`` is visible.

    Without ``extension``: the window where the markers ``speed_labels`` (default
    ``labels``) move least in the laboratory. With ``extension`` (``[F]`` knee flexion,
    degrees): among the windows where those markers move slowly (the foot flat: under
    0.15 m/s, or the slowest fifth), the one where the knee is most extended: in a walk,
    the mid-stance of the limb, the closest a walk comes to a standing static.
    """
    m = trial.select(list(labels))
    vis = np.all(np.isfinite(m), axis=(1, 2))
    ms_ = trial.select(list(speed_labels)) if speed_labels is not None else m
    F = m.shape[0]
    n = int(max(1, min(F, round(seconds * trial.rate))))
    speed = np.zeros(F)
    if F > 1:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sp = np.nanmean(np.linalg.norm(np.diff(ms_, axis=0), axis=-1), axis=-1) * trial.rate
        speed[1:] = sp
        speed[0] = sp[0]
    speed = np.where(np.isfinite(speed), speed, 1e12)
    ok = _window_mean(vis.astype(float), n) > 1 - 1e-9
    if not ok.any():
        raise SubjectError(
            f"trial {trial.name!r} has no window of {seconds} s in which all of {list(labels)} are visible; "
            "calibrate on a static trial instead"
        )
    wspeed = np.where(ok, _window_mean(speed, n), np.inf)
    if extension is None:
        k = int(np.argmin(wspeed))
    else:
        ext = _window_mean(np.where(np.isfinite(extension), np.abs(extension), 1e3), n)
        slow = ok & ((wspeed < 0.15) | (wspeed <= np.quantile(wspeed[ok], 0.2)))
        k = int(np.argmin(np.where(slow, ext, np.inf)))
    return np.arange(k, k + n)


def _moving(trial: Trial, labels) -> float:
    """Horizontal displacement (m) of the centroid of ``labels`` over the trial."""
    m = trial.select(list(labels))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        c = np.nanmean(m, axis=1)
        ok = np.all(np.isfinite(c), axis=-1)
        if ok.sum() < 2:
            return 0.0
        c = c[ok]
        span = np.nanmax(c, axis=0) - np.nanmin(c, axis=0)
    return float(np.max(span))


# --------------------------------------------------------------------------- geometry helpers


def _unit(x):
    x = np.asarray(x, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _q(rP, rD, w):
    """``[F, 12]`` natural coordinates with ``u = unit(v x w)``."""
    w = _unit(w)
    u = _unit(np.cross(rP - rD, w))
    return np.concatenate([u, rP, rD, w], axis=-1)


def _pelvis_axes(lm):
    """Per-frame ISB pelvis axes (origin mid-ASIS; x anterior, y up, z right) and PW, PD (m)."""
    rasis, lasis = lm["RASIS"], lm["LASIS"]
    if "RPSIS" in lm and "LPSIS" in lm:
        post = 0.5 * (lm["RPSIS"] + lm["LPSIS"])
        if "SACRUM" in lm:  # fill frames where a PSIS is missing
            post = np.where(np.isfinite(post), post, lm["SACRUM"])
    else:
        post = lm["SACRUM"]
    origin = 0.5 * (rasis + lasis)
    z = _unit(rasis - lasis)
    a = origin - post
    x = _unit(a - np.sum(a * z, -1, keepdims=True) * z)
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
    z = +-(0.33 PW + 7.3).
    """
    origin, x, y, z, pw_f, pd_f = _pelvis_axes(lm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        pw = float(np.nanmean(pw_f)) if pw is None else pw
        pd = float(np.nanmean(pd_f)) if pd is None else pd
    PW, PD = 1e3 * pw, 1e3 * pd
    lx, ly, lz = 1e-3 * (-0.24 * PD - 9.9), 1e-3 * (-0.30 * PW - 10.9), 1e-3 * (0.33 * PW + 7.3)
    right = origin + lx * x + ly * y + lz * z
    left = origin + lx * x + ly * y - lz * z
    return right, left, pw, pd


def _segments_q(lm: dict, side: str, hip_centre, knee_centre, knee_axis, pw: float):
    """Per-frame ``Q [F, 4, 12]`` from landmark series (see the module docstring)."""
    sgn = 1.0 if side == "right" else -1.0
    _, _, y, z, _, _ = _pelvis_axes(lm)
    hr, hl, _, _ = harrington_hip_centres(lm)
    mid_hjc = 0.5 * (hr + hl)
    F = lm["RASIS"].shape[0]
    q = np.full((F, 4, 12), np.nan)
    q[:, PELVIS] = _q(mid_hjc + 0.68 * pw * y, mid_hjc, z)
    ajc = 0.5 * (lm["LM"] + lm["MM"])
    q[:, THIGH] = _q(hip_centre, knee_centre, knee_axis)
    q[:, SHANK] = _q(knee_centre, ajc, sgn * (lm["LM"] - lm["MM"]))
    if "MH1" in lm and "MH5" in lm:
        fore = 0.5 * (lm["MH1"] + lm["MH5"])
        wf = sgn * (lm["MH5"] - lm["MH1"])
    else:
        fore = next(lm[k] for k in ("TOE", "MH1", "MH5") if k in lm)
        wf = None
    if wf is None:
        v = _unit(ajc - fore)
        wm = sgn * (lm["LM"] - lm["MM"])
        wf = wm - np.sum(wm * v, -1, keepdims=True) * v
    q[:, FOOT] = _q(ajc, fore, wf)
    return q


def _reshape_chain(q_mean, geom, hip_centre):
    """``q_ref`` near ``q_mean`` [4, 12] with exactly the geometry ``geom`` (L, alpha, beta,
    gamma arrays [4]): each segment keeps its orthonormal frame, the pelvis its rD, the
    thigh starts at the hip centre and each distal segment starts where its proximal
    one ends, so that the knee and ankle centres are shared."""
    q_mean = jnp.asarray(q_mean)
    R, _ = _frames.segment_frame(q_mean, "uv")
    B = _frames.b_matrix(*(jnp.asarray(g) for g in geom), "uv")
    M = np.asarray(R @ B)  # columns u, v, w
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


def _local_positions(model_like_geom, seg_idx, coords):
    B = _frames.b_matrix(*(jnp.asarray(g)[seg_idx] for g in model_like_geom), "uv")
    return np.asarray(jnp.einsum("mij,mj->mi", B, jnp.asarray(coords)))


def _line_distance(p):
    """RMS distance (m) of points ``[n, 3]`` from their best-fit line."""
    p = np.asarray(p, float)
    if len(p) < 2:
        return 0.0
    s = np.linalg.svd(p - p.mean(0), compute_uv=False)
    return float(np.sqrt(np.sum(s[1:] ** 2) / len(p)))


def _anatomical_frame(q_seg, is_foot: bool):
    """Rotation ``[3, 3]`` (columns X anterior, Y superior/proximal, Z = w) of a segment's
    anatomical frame as :mod:`gojax.mechanisms` defines it (foot: Buw turned -90 deg about Z)."""
    if is_foot:
        Rb, _ = _frames.segment_frame(jnp.asarray(q_seg), "uw")
        P = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        return np.asarray(Rb) @ P
    R, _ = _frames.segment_frame(jnp.asarray(q_seg), "uv")
    return np.asarray(R)


@float64
def align_mechanisms(model: Model, q_ref) -> Model:
    """Place every P mechanism's reference pose at the static pose ``q_ref``.

    The published constants (Feikes 2003, Di Gregorio 2007...) give the proximal and distal
    points in two anatomical frames that coincide at the mechanism's reference pose. A
    subject's anatomical frames built from skin landmarks do not coincide in the standing
    static (tibial torsion puts the malleolar axis 20-30 deg from the epicondyle axis; the
    foot's long axis is inclined), so keeping the distal constants in the distal frame
    forces the distal segment tens of millimetres away from its markers. Here the distal
    constants (points, normals) are re-expressed so that, at ``q_ref``, they sit where the
    published configuration puts them relative to the *proximal* segment: every equation
    of the mechanism then holds exactly in the static pose, and the 1-DoF passive path
    starts from the subject's own neutral posture.
    """
    q_ref = np.asarray(q_ref, float)
    for j in model.joints:
        if j.kind != "P":
            continue
        Rp = _anatomical_frame(q_ref[j.proximal], False)
        Rd = _anatomical_frame(q_ref[j.distal], j.distal == FOOT)
        op = q_ref[j.proximal, 6:9]  # proximal anatomical origin: rD
        od = q_ref[j.distal, 3:6]  # distal anatomical origin: rP
        consts = mechanism_constants(model, j.name)
        changes = {}

        def moved(x_mm, direction=False):
            x = np.asarray(x_mm, float) * (1.0 if direction else 1e-3)
            lab = Rp @ x + (0.0 if direction else op)
            local = Rd.T @ (lab - (0.0 if direction else od))
            return local if direction else 1e3 * local

        for name, c in zip(j.names, j.constraints):
            if isinstance(c, SphereOnPlane):
                if c.sphere_segment == j.distal:
                    changes[f"{name}_centre"] = moved(consts[f"{name}_centre"])
                else:
                    changes[f"{name}_point"] = moved(consts[f"{name}_point"])
                    changes[f"{name}_normal"] = moved(consts[f"{name}_normal"], direction=True)
            elif isinstance(c, Ligament):
                key = f"{name}_insertion" if c.insertion_segment == j.distal else f"{name}_origin"
                changes[key] = moved(consts[key])
            elif isinstance(c, Spherical):
                changes[f"{name}_centre_distal"] = moved(consts[f"{name}_centre_distal"])
        model = with_mechanism_constants(model, j.name, **changes)
    return model


# --------------------------------------------------------------------------- calibration result


@dataclass(frozen=True)
class Calibration:
    """A calibrated model and how it was obtained.

    Attributes:
        model: the :class:`~gojax.model.Model` (every static marker of the segments).
        markerset: the resolved marker set.
        side, joints: the limb and the joint model string.
        q_ref: ``[4, 12]`` reference pose (m), laboratory frame of the static.
        hip_centre: ``[3]`` hip centre at ``q_ref`` (m); hip_centre_method "harrington" or "score".
        knee_axis_method: "epicondyles" or "sara".
        pelvis_width, pelvis_depth: PW and PD (m) of the Harrington regression.
        static_name, static_frames: the trial and the frame indices that calibrated the model.
        marker_spread_mm: per marker, the RMS variation (mm) of its position in its
            segment over the static frames (0 for a perfectly still static).
        notes: what was decided automatically (for reports).
    """

    model: Model
    markerset: ResolvedMarkerSet
    side: str
    joints: str
    q_ref: np.ndarray
    hip_centre: np.ndarray
    hip_centre_method: str
    knee_axis_method: str
    pelvis_width: float
    pelvis_depth: float
    static_name: str
    static_frames: np.ndarray
    marker_spread_mm: dict
    landmarks: dict = field(default_factory=dict)
    notes: tuple = ()

    def model_for(self, labels) -> Model:
        """The model restricted to the markers among ``labels`` (a trial's labels)."""
        return select_markers(self.model, labels)

    def prepare(self, trial: Trial) -> Trial:
        """``trial`` with its labels renamed to the model's (matched ignoring case and a
        ``Subject:`` prefix), ready for :func:`gojax.solve`."""
        return conform_labels(trial, self.model.marker_labels)

    def info(self) -> dict:
        """JSON-friendly description."""
        return {
            "markerset": self.markerset.name,
            "side": self.side,
            "joints": self.joints,
            "static": self.static_name,
            "static_frames": [int(self.static_frames[0]), int(self.static_frames[-1])] if len(self.static_frames) else [],
            "hip_centre_method": self.hip_centre_method,
            "knee_axis_method": self.knee_axis_method,
            "pelvis_width_mm": 1e3 * self.pelvis_width,
            "pelvis_depth_mm": 1e3 * self.pelvis_depth,
            "segment_lengths_mm": {n: 1e3 * float(v) for n, v in zip(SEGMENTS, np.asarray(self.model.length))},
            "marker_spread_mm": self.marker_spread_mm,
            "notes": list(self.notes),
        }


def _functional_hip(func, static: Trial, frames_idx):
    from ._functional import FunctionalCentre

    if isinstance(func, FunctionalCentre):
        try:
            c = func.in_trial(static)[frames_idx]
        except KeyError as e:
            raise SubjectError(f"functional hip centre: {e.args[0]}") from None
        return c
    c = np.asarray(func, float)
    if c.shape != (3,):
        raise SubjectError("functional hip_centre must be a SCoRE result (gj.score_centre) or a point [3] in metres")
    return np.broadcast_to(c, (len(frames_idx), 3))


def _functional_knee(func, static: Trial, frames_idx):
    from ._functional import FunctionalAxis

    if isinstance(func, FunctionalAxis):
        try:
            p, d = func.in_trial(static)
        except KeyError as e:
            raise SubjectError(f"functional knee axis: {e.args[0]}") from None
        return p[frames_idx], d[frames_idx]
    try:
        p, d = (np.asarray(x, float) for x in func)
    except (TypeError, ValueError):
        raise SubjectError(
            "functional knee_axis must be a SARA result (gj.sara_axis) or a (point [3], direction [3]) pair in metres"
        ) from None
    return np.broadcast_to(p, (len(frames_idx), 3)), np.broadcast_to(_unit(d), (len(frames_idx), 3))


def _check_lengths(geom, pw, where):
    L = np.asarray(geom[0])
    vals = {"thigh": L[THIGH], "shank": L[SHANK], "foot": L[FOOT], "pelvis width": pw}
    bad = {k: v for k, v in vals.items() if not (_PLAUSIBLE[k][0] <= v <= _PLAUSIBLE[k][1])}
    if bad:
        desc = ", ".join(f"{k} {1e3 * v:.4g} mm (expected {1e3 * _PLAUSIBLE[k][0]:.0f}-{1e3 * _PLAUSIBLE[k][1]:.0f})" for k, v in bad.items())
        ratio = np.median([v / np.mean(_PLAUSIBLE[k]) for k, v in bad.items()])
        hint = ""
        if ratio < 0.1:
            hint = (f" The sizes are ~{1 / ratio:.0f}x too small: check the units of the file (metres stored but "
                    "declared as mm, or cm?); load it with units='m' / 'cm' (--units).")
        elif ratio > 10:
            hint = (f" The sizes are ~{ratio:.0f}x too large: check the units of the file (mm stored but declared "
                    "as metres?); load it with units='mm' (--units mm).")
        else:
            hint = " Check the landmark labels (a marker set mapping) and that the right markers are on the right segments."
        raise SubjectError(f"{where}: implausible segment sizes: {desc}.{hint}")


def _static_frames(static: Trial, resolved: ResolvedMarkerSet, frames_opt, seconds: float, notes: list):
    used = ("RASIS", "LASIS", "RPSIS", "LPSIS", "SACRUM", "LFE", "MFE", "LM", "MM", "MH1", "MH5", "TOE")
    required = [resolved.landmarks[r] for r in used if r in resolved.landmarks]
    m = static.select(required)
    vis = np.all(np.isfinite(m), axis=(1, 2))
    if isinstance(frames_opt, str):
        if frames_opt not in ("auto", "all", "quiet"):
            raise ValueError(f"frames must be 'auto', 'all', 'quiet' or frame indices, got {frames_opt!r}")
        mode = frames_opt
        if mode == "auto":
            moving = _moving(static, [resolved.landmarks[k] for k in ("RASIS", "LASIS")])
            mode = "quiet" if moving > 0.25 else "all"
            if mode == "quiet":
                notes.append(
                    f"{static.name!r} is not a static (the pelvis moves {moving:.2f} m): calibrated on the "
                    f"{seconds:g} s window where the {resolved.side} limb moves least (mid-stance)"
                )
        if mode == "quiet":
            foot = [resolved.landmarks[r] for r in ("LM", "MM", "MH1", "MH5", "TOE", "CAL") if r in resolved.landmarks]
            lm_all = {r: static.markers[:, static.labels.index(lab)] for r, lab in resolved.landmarks.items()}
            hr, hl, _, _ = harrington_hip_centres(lm_all)
            hip = hr if resolved.side == "right" else hl
            kjc = 0.5 * (lm_all["LFE"] + lm_all["MFE"])
            ajc = 0.5 * (lm_all["LM"] + lm_all["MM"])
            a, b = _unit(hip - kjc), _unit(kjc - ajc)
            flexion = np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))
            idx = quiet_window(static, required, seconds, speed_labels=foot, extension=flexion)
        else:
            idx = np.flatnonzero(vis)
    else:
        idx = np.asarray(np.arange(static.n_frames)[frames_opt] if isinstance(frames_opt, slice) else frames_opt, int)
        idx = idx[vis[idx]]
    if idx.size == 0:
        lacking = [lab for lab in required if not np.any(np.all(np.isfinite(static.select([lab])[:, 0]), -1))]
        raise SubjectError(
            f"static {static.name!r}: no frame shows every calibration landmark at once"
            + (f" ({lacking} are never visible)" if lacking else "")
        )
    return idx


@float64
def calibrate_static(
    static,
    joints="PPS",
    side: str = "right",
    markerset=None,
    functional: dict | None = None,
    *,
    labels=None,
    frames="auto",
    quiet_seconds: float = 0.1,
    units: str | None = None,
    weights: dict | None = None,
    mechanism_reference: str = "static",
) -> Calibration:
    """Calibrate a model on a static trial; see :func:`build_model` for the arguments.

    Returns a :class:`Calibration` (the model plus how it was obtained).
    """
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    kinds = parse_joint_model(joints)
    joints_str = joints if isinstance(joints, str) else "".join(str(kinds[k])[0] for k in ("ankle", "knee", "hip"))
    notes: list = []
    if not isinstance(static, Trial):
        path = Path(static)
        static, _, axes = load_standard(path, units=units)
        if not axes.confident:
            notes.append(f"lab axes of {path.name} uncertain: {axes.reason}")
    resolved = detect_markerset(static.labels, side, markerset)
    static = rename_labels(static, resolved.rename)
    idx = _static_frames(static, resolved, frames, quiet_seconds, notes)

    lm = {r: static.markers[idx, static.labels.index(lab)] for r, lab in resolved.landmarks.items()}
    lm_mean = {r: np.nanmean(v, axis=0, keepdims=True) for r, v in lm.items()}
    hr, hl, pw, pd = harrington_hip_centres(lm)
    hip_method, knee_method = "harrington", "epicondyles"
    functional = dict(functional or {})
    unknown = sorted(set(functional) - {"hip_centre", "knee_axis"})
    if unknown:
        raise ValueError(f"functional accepts 'hip_centre' and 'knee_axis', got {unknown}")
    hip = hr if side == "right" else hl
    if functional.get("hip_centre") is not None:
        hip = _functional_hip(functional["hip_centre"], static, idx)
        hip_method = "score"
        d = 1e3 * np.nanmean(np.linalg.norm(hip - (hr if side == "right" else hl), axis=-1))
        notes.append(f"functional (SCoRE) hip centre, {d:.1f} mm from the Harrington regression")
    sgn = 1.0 if side == "right" else -1.0
    kjc = 0.5 * (lm["LFE"] + lm["MFE"])
    kaxis = sgn * (lm["LFE"] - lm["MFE"])
    if functional.get("knee_axis") is not None:
        p, d = _functional_knee(functional["knee_axis"], static, idx)
        d = _unit(d)
        d = np.where(np.sum(d * kaxis, -1, keepdims=True) < 0, -d, d)
        kjc_f = p + np.sum((kjc - p) * d, -1, keepdims=True) * d
        ang = np.degrees(np.arccos(np.clip(np.abs(np.nanmean(np.sum(_unit(kaxis) * d, -1))), -1, 1)))
        dist = 1e3 * np.nanmean(np.linalg.norm(kjc_f - kjc, axis=-1))
        notes.append(f"functional (SARA) knee axis, {ang:.1f} deg from the epicondyle axis, knee centre moved {dist:.1f} mm")
        kjc, kaxis = kjc_f, d
        knee_method = "sara"

    q_frames = _segments_q(lm, side, hip, kjc, kaxis, pw)  # [F, 4, 12]
    geom_f = [np.asarray(g) for g in natural.geometry(jnp.asarray(q_frames))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        geom = [np.nanmean(g, axis=0) for g in geom_f]
    if not all(np.all(np.isfinite(g)) for g in geom):
        raise SubjectError(f"static {static.name!r}: a segment's axes are degenerate (coincident landmarks?)")
    _check_lengths(geom, pw, f"static {static.name!r}")

    # reference pose from the mean landmarks, reshaped to the averaged geometry
    hr_m, hl_m, _, _ = harrington_hip_centres(lm_mean, pw, pd)
    hip_m = np.nanmean(hip, axis=0, keepdims=True)
    kjc_m = np.nanmean(kjc, axis=0, keepdims=True)
    kax_m = np.nanmean(_unit(kaxis), axis=0, keepdims=True)
    q_mean = _segments_q(lm_mean, side, hip_m, kjc_m, kax_m, pw)[0]
    q_ref = _reshape_chain(q_mean, geom, hip_m[0])
    hip_ref = q_ref[THIGH, 3:6].copy()

    # markers: every marker of the set's segments present in the static
    seg_of = resolved.segment_of
    wanted = [lab for lab in resolved.labels() if lab in static.labels]
    if labels is not None:
        keep = set(match_labels(wanted, list(labels)))  # canonical names the trial has (any case or prefix)
        wanted = [lab for lab in wanted if lab in keep]
    if labels is not None:
        for seg in SEGMENT_NAMES:
            in_static = [lab for lab in resolved.segments.get(seg, ()) if lab in static.labels]
            both = [lab for lab in wanted if seg_of[lab] == seg]
            if len(both) < 3:
                raise SubjectError(
                    f"the {seg} has {len(both)} marker(s) {both} in both the static and the trial (at least 3 "
                    f"needed): the static's {seg} markers are {in_static}, the trial lacks "
                    f"{[x for x in in_static if x not in both]}. Are the two files from the same protocol? "
                    f"(marker set {resolved.name!r})"
                )
    m_static = static.select(wanted)[idx]  # [F, M, 3]
    seg_idx = np.array([_SEG_INDEX[seg_of[lab]] for lab in wanted], int)
    qm = jnp.asarray(q_frames[:, seg_idx])  # [F, M, 12]
    coords_f = np.asarray(jax.vmap(jax.vmap(natural.point_coordinates))(qm, jnp.asarray(m_static)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        coords = np.nanmean(coords_f, axis=0)
    never = [lab for lab, c in zip(wanted, coords) if not np.all(np.isfinite(c))]
    if never:
        keep_i = [i for i, lab in enumerate(wanted) if lab not in never]
        notes.append(f"markers never visible in the static frames, left out: {never}")
        wanted = [wanted[i] for i in keep_i]
        seg_idx, coords, coords_f = seg_idx[keep_i], coords[keep_i], coords_f[:, keep_i]
    # spread of each marker in its segment over the static (mm)
    local_f = np.stack([_local_positions(geom, seg_idx, c) if np.all(np.isfinite(c)) else np.full((len(seg_idx), 3), np.nan) for c in coords_f])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        spread = np.sqrt(np.nanmean(np.sum((local_f - np.nanmean(local_f, 0)) ** 2, -1), 0))
    spread_mm = {lab: float(1e3 * s) for lab, s in zip(wanted, spread)}

    w = np.ones(len(wanted))
    if weights:
        unknown_w = sorted(set(weights) - set(wanted))
        if unknown_w:
            raise ValueError(f"weights for markers that are not in the model: {unknown_w}; it has {wanted}")
        for k, v in weights.items():
            w[wanted.index(k)] = float(v)

    subtalar = None
    if kinds["ankle"] == "U":
        Rb, _ = _frames.segment_frame(jnp.asarray(q_ref[FOOT]), "uw")
        a = DELP_SUBTALAR_AXIS * np.array([1.0, 1.0, sgn])  # Z mirrored for a left foot (w points medially)
        buw = np.array([a[1], -a[0], a[2]])  # anatomical (X ant, Y sup, Z) -> Buw axes (X sup, Y post, Z)
        subtalar = np.asarray(Rb) @ buw
    joint_objs = build_joints(joints, jnp.asarray(q_ref), jnp.asarray(hip_ref), side=side, subtalar_axis=subtalar)
    model = Model(
        segment_names=SEGMENTS,
        length=jnp.asarray(geom[0]),
        alpha=jnp.asarray(geom[1]),
        beta=jnp.asarray(geom[2]),
        gamma=jnp.asarray(geom[3]),
        marker_labels=tuple(wanted),
        marker_segment=tuple(int(s) for s in seg_idx),
        marker_coords=jnp.asarray(coords),
        marker_weights=jnp.asarray(w),
        joints=joint_objs,
        side=side,
    )
    if mechanism_reference == "static":
        model = align_mechanisms(model, q_ref)
    elif mechanism_reference != "frames":
        raise ValueError(f"mechanism_reference must be 'static' or 'frames', got {mechanism_reference!r}")
    _check_segments(model, "static " + repr(static.name))
    landmarks = {r: np.nanmean(v, axis=0) for r, v in lm.items()}
    return Calibration(
        model=model,
        markerset=resolved,
        side=side,
        joints=joints_str,
        q_ref=q_ref,
        hip_centre=hip_ref,
        hip_centre_method=hip_method,
        knee_axis_method=knee_method,
        pelvis_width=pw,
        pelvis_depth=pd,
        static_name=static.name,
        static_frames=idx,
        marker_spread_mm=spread_mm,
        landmarks=landmarks,
        notes=tuple(notes),
    )


@float64
def build_model(
    static,
    joints="PPS",
    side: str = "right",
    markerset=None,
    functional: dict | None = None,
    *,
    labels=None,
    frames="auto",
    quiet_seconds: float = 0.1,
    units: str | None = None,
    weights: dict | None = None,
    mechanism_reference: str = "static",
) -> Model:
    """A lower-limb :class:`~gojax.model.Model` calibrated on a static trial.

    Args:
        static: a :class:`~gojax.Trial` in metres (any right-handed lab frame) or a C3D/TRC
            path (loaded and rotated to X anterior, Y up, Z right). A dynamic trial works
            too: its quietest ``quiet_seconds`` window is used (no static available).
        joints: joint model string (ankle, knee, hip), one of :data:`gojax.JOINT_MODELS`, or a mapping.
        side: "right" or "left".
        markerset: a built-in marker set name, a mapping, a TOML/JSON file or a
            :class:`~gojax.markersets.MarkerSet` (default: detected from the labels).
        functional: ``{"hip_centre": gj.score_centre(...), "knee_axis": gj.sara_axis(...)}``
            (either optional) to replace the Harrington hip centre and the epicondyle axis.
        labels: keep only markers among these labels (the dynamic trial's; see
            :func:`select_markers`).
        frames: "auto" (all frames of a static, the quiet window of a dynamic trial), "all",
            "quiet", or frame indices.
        units: length units override when ``static`` is a path.
        weights: optional per-marker weights ``{label: w}``.
        mechanism_reference: "static" (default): P mechanisms have their reference pose at
            the static (see :func:`align_mechanisms`); "frames": the published constants
            stay in each segment's anatomical frame (frames coincide at the reference).

    Raises:
        MarkerSetError: a landmark is missing (the message lists missing and unknown labels).
        SubjectError: implausible sizes (units), collinear markers, no usable frame.
    """
    return calibrate_static(
        static, joints, side, markerset, functional, labels=labels, frames=frames,
        quiet_seconds=quiet_seconds, units=units, weights=weights, mechanism_reference=mechanism_reference,
    ).model


# --------------------------------------------------------------------------- marker subsets and checks


def _check_segments(model: Model, where: str, min_markers: int = 3):
    B_geom = (model.length, model.alpha, model.beta, model.gamma)
    seg = np.asarray(model.marker_segment, int)
    local = _local_positions(B_geom, seg, np.asarray(model.marker_coords))
    for s, name in enumerate(model.segment_names):
        idx = np.flatnonzero(seg == s)
        labs = [model.marker_labels[i] for i in idx]
        if idx.size < min_markers:
            raise SubjectError(
                f"{where}: the {name} has {idx.size} marker(s) {labs}; its pose needs at least {min_markers} "
                "non-collinear markers present in both the static and the trial (add technical markers to the "
                "marker set's segment, or check the labels)"
            )
        d = _line_distance(local[idx])
        if d < COLLINEAR_TOL_M:
            raise SubjectError(
                f"{where}: the {name}'s markers {labs} are collinear (RMS {1e3 * d:.1f} mm from a common line): "
                "they cannot give the segment's rotation about that line. Add a marker off the line (a cluster "
                "or a technical marker) to the segment."
            )


@float64
def select_markers(model: Model, labels) -> Model:
    """The model restricted to the markers among ``labels`` (order kept).

    Raises :class:`SubjectError` when a segment keeps fewer than 3 markers or only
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
    _check_segments(sub, "model restricted to the trial's markers")
    return sub


@float64
def check_trial(model: Model, trial: Trial) -> dict:
    """Check that ``trial`` (metres, matched by label) suits ``model``; return gap statistics.

    Raises :class:`SubjectError` when a model marker is absent from the trial's labels
    or when the trial's marker distances are a multiple of the static's (a unit mismatch).

    Returns ``{"missing_frames": {label: n}, "longest_gap_frames": {label: n},
    "frames_with_missing_markers": n, "segment_short_frames": {segment: [frames]}}``, the last
    being frames where a segment has fewer than 3 visible markers (reported as
    TOO_FEW_MARKERS by the solver).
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
    # unit check: distances between markers of the same segment, trial vs model
    seg = np.asarray(model.marker_segment, int)
    local = _local_positions((model.length, model.alpha, model.beta, model.gamma), seg, np.asarray(model.marker_coords))
    ratios = []
    for s in range(model.n_segments):
        idx = np.flatnonzero(seg == s)
        for a in range(len(idx)):
            for b in range(a + 1, len(idx)):
                d_model = np.linalg.norm(local[idx[a]] - local[idx[b]])
                d = np.linalg.norm(m[:, idx[a]] - m[:, idx[b]], axis=-1)
                if d_model > 0.02 and np.isfinite(d).any():
                    ratios.append(np.nanmedian(d) / d_model)
    if ratios:
        r = float(np.median(ratios))
        if not 0.7 < r < 1.4:
            hint = ""
            for f, desc in ((1000, "the trial seems to be in mm and the static in m"), (1e-3, "the trial seems to be in m and the static in mm"),
                            (10, "a factor 10 (cm vs mm?)"), (0.1, "a factor 10 (cm vs mm?)")):
                if 0.7 < r / f < 1.4:
                    hint = f" ({desc}: load them with the right units=...)"
            raise SubjectError(
                f"trial {trial.name!r}: distances between markers of the same segment are {r:.3g} times those "
                f"of the static: the two files' units or markers do not match{hint}"
            )
    missing = {lab: int((~vis[:, j]).sum()) for j, lab in enumerate(model.marker_labels) if (~vis[:, j]).any()}
    longest = {}
    for j, lab in enumerate(model.marker_labels):
        run = best = 0
        for v in vis[:, j]:
            run = 0 if v else run + 1
            best = max(best, run)
        if best:
            longest[lab] = best
    short = {}
    for s, name in enumerate(model.segment_names):
        n = vis[:, seg == s].sum(1)
        fr = np.flatnonzero(n < 3)
        if fr.size:
            short[name] = fr.tolist()
    return {
        "missing_frames": missing,
        "longest_gap_frames": longest,
        "frames_with_missing_markers": int((~vis).any(1).sum()),
        "segment_short_frames": short,
    }




# --------------------------------------------------------------------------- solving real trials












