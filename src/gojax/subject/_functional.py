"""Functional joint calibration: SCoRE centres (Ehrig et al. 2006) and SARA axes (Ehrig et al. 2007).

Both methods take a functional trial in which a joint is moved through a range of motion
and the markers of the two segments it connects are tracked. Each segment's pose in
every frame, ``x_lab = R_k x_local + t_k``, comes from least-squares rigid registration
(SVD, Söderkvist & Wedin 1993) of its markers onto their positions in a reference frame
(the first frame where they are all visible, centred on their centroid), so that
neither segment needs to be still.

SCoRE (symmetrical centre of rotation estimation)
    Find a point ``c_p`` fixed in the proximal segment and ``c_d`` fixed in the distal one
    that coincide in every frame: ``R_pk c_p + t_pk = R_dk c_d + t_dk``, a linear least
    squares problem in the 6 unknowns over all frames.
SARA (symmetrical axis of rotation approach)
    The same linear system for a hinge has a one-parameter family of solutions: the
    right singular vector of the smallest singular value gives the axis direction in
    both segments, and the minimum-norm solution without it a point on the axis.

Results hold the reference marker positions of each segment, so they can be expressed
in any other trial (a static) that sees the same markers: :meth:`FunctionalCentre.in_trial`,
:meth:`FunctionalAxis.in_trial`. Units: metres.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .._config import float64
from .._errors import InputError, SubjectError, UnknownNameError
from ..data import Trial

__all__ = [
    "FunctionalAxis",
    "FunctionalCentre",
    "SegmentPoses",
    "register",
    "sara_axis",
    "score_centre",
    "segment_poses",
]


def _unit(x):
    x = np.asarray(x, float)
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


@float64
def register(reference, measured):
    """Rigid registration of reference points onto measured ones, per frame.

    Args:
        reference: ``[M, 3]`` marker positions in the segment's local frame (m).
        measured: ``[F, M, 3]`` measured positions, NaN where missing.

    Returns:
        ``R [F, 3, 3]``, ``t [F, 3]``, ``ok [F]`` (at least 3 visible, non-collinear markers)
        and ``rms [F]`` (metres, RMS distance between registered and measured markers),
        such that ``measured ~ R @ reference + t``. Frames that are not ``ok`` hold NaN.
    """
    ref = np.asarray(reference, float)
    m = np.asarray(measured, float)
    F, M = m.shape[:2]
    vis = np.all(np.isfinite(m), axis=-1) & np.all(np.isfinite(ref), axis=-1)[None]
    w = vis.astype(float)
    n = w.sum(1)
    safe = np.maximum(n, 1)[:, None]
    m0 = np.where(vis[..., None], m, 0.0)
    r0 = np.where(vis[..., None], ref[None], 0.0)
    mc = m0.sum(1) / safe
    rc = r0.sum(1) / safe
    P = (r0 - rc[:, None]) * w[..., None]
    Qm = (m0 - mc[:, None]) * w[..., None]
    H = np.einsum("fki,fkj->fij", P, Qm)
    U, s, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("fji,fkj->fik", Vt, U)))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros((F, 3, 3))
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.einsum("fji,fjk,flk->fil", Vt, D, U)
    t = mc - np.einsum("fij,fj->fi", R, rc)
    # non-collinear: the second singular value of the centred reference configuration
    with np.errstate(invalid="ignore"):
        sref = np.linalg.svd(P, compute_uv=False)
    ok = (n >= 3) & (sref[:, 1] > 1e-3 * np.maximum(sref[:, 0], 1e-300)) & (sref[:, 1] > 1e-6)
    fitted = np.einsum("fij,mj->fmi", R, ref) + t[:, None]
    err = np.linalg.norm(fitted - m, axis=-1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rms = np.sqrt(np.nanmean(np.where(vis, err, np.nan) ** 2, axis=1))
    R[~ok] = np.nan
    t[~ok] = np.nan
    rms[~ok] = np.nan
    return R, t, ok, rms


@dataclass(frozen=True)
class SegmentPoses:
    """Poses of a segment over a trial from its markers.

    Attributes:
        labels: the markers used.
        reference: ``[M, 3]`` their positions in the segment's local frame (m): their lab
            positions in ``reference_frame``, centred on their centroid.
        R, t: ``[F, 3, 3]``, ``[F, 3]``: ``x_lab = R x_local + t`` (NaN where not ``ok``).
        ok: ``[F]`` frames with at least 3 visible, non-collinear markers.
        rms: ``[F]`` registration RMS (m).
        reference_frame: index of the reference frame.
    """

    labels: tuple
    reference: np.ndarray
    R: np.ndarray
    t: np.ndarray
    ok: np.ndarray
    rms: np.ndarray
    reference_frame: int


def _markers(trial: Trial, labels, what: str) -> np.ndarray:
    labels = list(labels)
    if len(labels) < 3:
        raise InputError(f"{what}: a segment's pose needs at least 3 markers, got {labels}")
    missing = [x for x in labels if x not in trial.labels]
    if missing:
        raise UnknownNameError(f"{what}: trial {trial.name!r} lacks the markers {missing}; it has {list(trial.labels)}")
    return trial.select(labels)


@float64
def segment_poses(trial: Trial, labels, reference=None, what: str = "segment") -> SegmentPoses:
    """Poses of the segment carrying ``labels`` in every frame of ``trial``.

    ``reference`` (``[M, 3]``, local frame) defaults to the markers' positions in the first
    frame where all of them are visible, centred on their centroid.
    """
    m = _markers(trial, labels, what)
    if reference is None:
        full = np.flatnonzero(np.all(np.isfinite(m), axis=(1, 2)))
        if full.size == 0:
            raise SubjectError(f"{what}: no frame of {trial.name!r} shows all of {list(labels)}")
        k = int(full[0])
        reference = m[k] - m[k].mean(0)
    else:
        k = -1
    R, t, ok, rms = register(reference, m)
    return SegmentPoses(tuple(labels), np.asarray(reference, float), R, t, ok, rms, k)


def _relative_rotation_deg(Rp, Rd):
    """Angle (degrees) of the distal segment's rotation relative to the proximal one, per
    frame, measured from the first frame."""
    rel = np.einsum("fji,fjk->fik", Rp, Rd)  # Rp^T Rd
    rel0 = rel[0]
    d = np.einsum("ji,fjk->fik", rel0, rel)
    c = np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(c))


def _carried(R, t, x_local):
    """``[F, 3]`` a point fixed in a segment (``x_local [3]``, m) in the laboratory, from the poses ``R``, ``t``."""
    return np.einsum("fij,j->fi", R, x_local) + t


def _functional_system(trial, proximal_labels, distal_labels, method: str, feature: str):
    """The two segments' poses and the SCoRE/SARA linear system ``A x = b`` (``x``: a point in
    each segment, 6 unknowns) over the frames ``ok`` where both poses are known, with the
    range (degrees) of the relative rotation.

    Raises:
        SubjectError: fewer than 10 usable frames, or a range of motion under 15 degrees.
    """
    if not isinstance(trial, Trial):
        raise InputError("trial must be a gojax Trial (gj.load_trial(path))")
    prox = segment_poses(trial, proximal_labels, what="proximal segment")
    dist = segment_poses(trial, distal_labels, what="distal segment")
    ok = prox.ok & dist.ok
    if ok.sum() < 10:
        raise SubjectError(
            f"functional calibration needs at least 10 frames in which both segments have 3 visible markers; "
            f"got {int(ok.sum())}"
        )
    Rp, tp, Rd, td = prox.R[ok], prox.t[ok], dist.R[ok], dist.t[ok]
    A = np.concatenate([Rp, -Rd], axis=2).reshape(-1, 6)
    b = (td - tp).reshape(-1)
    rng = float(np.nanmax(_relative_rotation_deg(Rp, Rd)))
    if rng < 15.0:
        raise SubjectError(
            f"{method}: the joint moves only {rng:.1f} degrees in {trial.name!r}; {feature} needs a "
            "functional trial with a range of motion of at least 15 degrees"
        )
    return prox, dist, ok, A, b, rng


def _residual(prox: SegmentPoses, dist: SegmentPoses, cp, cd):
    """``[F]`` distance (m) between a point as carried by the proximal (``cp``) and the distal (``cd``) segment."""
    return np.linalg.norm(_carried(prox.R, prox.t, cp) - _carried(dist.R, dist.t, cd), axis=-1)


@dataclass(frozen=True)
class FunctionalCentre:
    """A joint centre from SCoRE.

    Attributes:
        proximal, distal: the :class:`SegmentPoses` of the two segments in the functional trial.
        centre_proximal, centre_distal: ``[3]`` the centre in each segment's local frame (m).
        residual: ``[F]`` distance between the two estimates of the centre per frame (m, NaN
            where a segment's pose was unknown).
        frames: ``[F]`` bool, frames used.
        range_deg: range of the relative rotation over the trial (degrees).
    """

    proximal: SegmentPoses
    distal: SegmentPoses
    centre_proximal: np.ndarray
    centre_distal: np.ndarray
    residual: np.ndarray
    frames: np.ndarray
    range_deg: float

    @property
    def rms_mm(self) -> float:
        return float(1e3 * np.sqrt(np.nanmean(self.residual**2)))

    def centres(self) -> np.ndarray:
        """``[F, 3]`` the centre in the functional trial's lab frame (mean of both segments' estimates)."""
        a = _carried(self.proximal.R, self.proximal.t, self.centre_proximal)
        b = _carried(self.distal.R, self.distal.t, self.centre_distal)
        return 0.5 * (a + b)

    def in_trial(self, trial: Trial) -> np.ndarray:
        """``[F, 3]`` the centre in another trial's lab frame, carried by the proximal segment's
        markers (NaN in frames where they do not give a pose)."""
        p = segment_poses(trial, self.proximal.labels, self.proximal.reference, "functional centre")
        return _carried(p.R, p.t, self.centre_proximal)


@dataclass(frozen=True)
class FunctionalAxis:
    """A joint axis from SARA.

    Attributes:
        proximal, distal: the :class:`SegmentPoses` of the two segments in the functional trial.
        point_proximal, direction_proximal: a point on the axis and its unit direction in the
            proximal segment's local frame (m); ``point_distal``, ``direction_distal`` likewise.
        residual: ``[F]`` per-frame distance between the two estimates of the axis point (m).
        singular_values: the 6 singular values of the SARA system (the smallest ~0 for a
            hinge; the ratio of the two smallest says how well the axis is determined).
        frames: ``[F]`` bool; range_deg: range of the relative rotation (degrees).
    """

    proximal: SegmentPoses
    distal: SegmentPoses
    point_proximal: np.ndarray
    direction_proximal: np.ndarray
    point_distal: np.ndarray
    direction_distal: np.ndarray
    residual: np.ndarray
    singular_values: np.ndarray
    frames: np.ndarray
    range_deg: float

    @property
    def rms_mm(self) -> float:
        return float(1e3 * np.sqrt(np.nanmean(self.residual**2)))

    def in_trial(self, trial: Trial):
        """``(points [F, 3], directions [F, 3])`` of the axis in another trial's lab frame,
        carried by the proximal segment's markers."""
        p = segment_poses(trial, self.proximal.labels, self.proximal.reference, "functional axis")
        pts = _carried(p.R, p.t, self.point_proximal)
        dirs = np.einsum("fij,j->fi", p.R, self.direction_proximal)
        return pts, dirs


@float64
def score_centre(trial: Trial, proximal_labels, distal_labels) -> FunctionalCentre:
    """SCoRE centre of rotation between two segments (Ehrig et al. 2006).

    Args:
        trial: a functional trial (metres); the joint must move through a range of motion.
        proximal_labels: markers of the proximal segment (e.g. the pelvis: ASIS and PSIS).
        distal_labels: markers of the distal segment (e.g. a thigh cluster).

    Returns:
        A :class:`FunctionalCentre`; ``rms_mm`` is the RMS distance between the centre as
        carried by either segment.

    Raises:
        SubjectError: the motion is too small (< 15 deg) to determine a centre, or fewer
            than 10 frames show both segments.
    """
    prox, dist, ok, A, b, rng = _functional_system(
        trial, proximal_labels, distal_labels, "SCoRE", "a centre of rotation"
    )
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    cp, cd = x[:3], x[3:]
    return FunctionalCentre(prox, dist, cp, cd, _residual(prox, dist, cp, cd), ok, rng)


@float64
def sara_axis(trial: Trial, proximal_labels, distal_labels) -> FunctionalAxis:
    """SARA axis of rotation between two segments (Ehrig et al. 2007).

    Args:
        trial: a functional trial (metres) in which the joint flexes (a hinge-like motion).
        proximal_labels: markers of the proximal segment (e.g. a thigh cluster).
        distal_labels: markers of the distal segment (e.g. a shank cluster).

    Returns:
        A :class:`FunctionalAxis`; its directions are signed arbitrarily (flip as needed), but
        consistently in both segments.

    Raises:
        SubjectError: the motion is too small (< 15 deg) to determine an axis, or fewer
            than 10 frames show both segments.
    """
    prox, dist, ok, A, b, rng = _functional_system(trial, proximal_labels, distal_labels, "SARA", "an axis of rotation")
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    axis = Vt[-1]
    coef = (U[:, :5].T @ b) / s[:5]
    x = Vt[:5].T @ coef
    dp, dd = _unit(axis[:3]), _unit(axis[3:])  # R_p dp = R_d dd: one physical direction
    cp, cd = x[:3], x[3:]
    return FunctionalAxis(prox, dist, cp, dp, cd, dd, _residual(prox, dist, cp, cd), s, ok, rng)
