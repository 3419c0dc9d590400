"""Joint coordinate systems, joint angles and joint displacements.

For a joint between a proximal segment p and a distal segment d, the joint matrix
is ``T = T_p^-1 T_d`` with ``T_p`` the proximal segment's Bwu frame (origin rD_p)
and ``T_d`` the distal segment's Buv frame (origin rP_d; Buw for the foot), as in
Dumas & Chèze 2007 / Dumas et al. 2012.

Angles (degrees), from the rotation ``R`` of ``T``:

* hip and knee, mobile sequence ZXY: ``FE = atan2(-R12, R22)`` about the proximal
  Z (lateral) axis, ``AA = asin(R32)`` about the floating axis,
  ``IER = atan2(-R31, R33)`` about the distal Y (long) axis;
* ankle, mobile ZYX: ``FE = atan2(R21, R11)``, ``AA = asin(-R31)``,
  ``IER = atan2(R32, R33)`` (distal X = the foot's u, its superior axis).

Reported in the clinical convention, for either side: **flexion +** at hip and knee
(the knee's raw ZXY angle is extension-positive and is negated),
**dorsiflexion +** at the ankle (raw angle minus 90 degrees, since the foot's X axis
is superior), **adduction +** at hip and knee and **inversion +** at the ankle (the raw
ZYX angle about the floating axis, which points posterior, is negated),
**internal rotation +**. For a left
limb (whose ``w`` axes point to the right, i.e. medially) AA and IER are negated so
that mirrored motions give equal angles.

Displacements (millimetres): ``d = T[0:3, 3]`` decomposed on the non-orthogonal
JCS axes of :func:`joint_axes` (``e1 = Z_p``, ``e2 = unit(Y_d x e1)``, ``e3 = Y_d``; ankle:
``e2 = unit(e1 x X_d)``, ``e3 = X_d``), reported as LM (lateral +), AP (anterior +)
and PD (proximal +). They are exactly 0 for S, U and H joints; hip displacements
are relative to their mean over the frames given.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import jax
import numpy as np
from jaxtyping import Array, Float

from .._config import float64
from .._errors import InputError
from ..geometry import _frames as frames
from ..geometry import _natural as natural
from ..geometry._namespace import namespace
from ..model._model import Model
from ._pelvis import PELVIS_ANGLE_NAMES, foot_progression, pelvis_angles, progression_frame

__all__ = [
    "JointKinematics",
    "joint_kinematics",
    "joint_angles_displacements",
    "joint_matrix",
    "joint_axes",
    "segment_frames",
    "ANGLE_NAMES",
    "DISPLACEMENT_NAMES",
]

ANGLE_NAMES = ("FE", "AA", "IER")
DISPLACEMENT_NAMES = ("LM", "AP", "PD")


@dataclass(frozen=True)
class JointKinematics:
    """Joint angles (degrees) and displacements (millimetres) per joint name, and the pelvis and
    foot progression angles per side (:mod:`gojax.kinematics._pelvis`).

    Attributes:
        angles: joint name -> ``[F, 3]`` degrees (FE, AA, IER).
        displacements: joint name -> ``[F, 3]`` mm (LM, AP, PD).
        pelvis: side -> ``[F, 3]`` degrees (tilt, obliquity, rotation), in the progression frame.
        foot_progression: side -> ``[F]`` degrees (toe-in +).
        progression: ``[3, 3]`` the progression frame (columns: walking direction, up, right, in
            laboratory coordinates), or None where it could not be found.
        axes: joint name -> ``[F, 3, 3]`` the joint coordinate system's axes, rows ``e1, e2, e3``
            (unit vectors, laboratory coordinates) of :func:`joint_axes`.
    """

    angles: dict
    displacements: dict
    pelvis: dict = field(default_factory=dict)
    foot_progression: dict = field(default_factory=dict)
    progression: np.ndarray | None = None
    axes: dict = field(default_factory=dict)

    def table(self, joints=None):
        """Columns ``{"hip_FE": [F], ...}`` of angles and displacements, as numpy, for ``joints``
        (default: every joint, in the model's order; ``"right_hip_FE"`` ... for both limbs), then
        ``pelvis_tilt``, ``pelvis_obliquity``, ``pelvis_rotation`` and ``foot_progression``
        (prefixed ``right_`` / ``left_`` for both limbs)."""
        joints = tuple(self.angles) if joints is None else tuple(joints)
        cols = {}
        for j in joints:
            if j in self.angles:
                for k, n in enumerate(ANGLE_NAMES):
                    cols[f"{j}_{n}"] = np.asarray(self.angles[j][..., k])
        for j in joints:
            if j in self.displacements:
                for k, n in enumerate(DISPLACEMENT_NAMES):
                    cols[f"{j}_{n}"] = np.asarray(self.displacements[j][..., k])
        both = len(self.pelvis) > 1
        for side, a in self.pelvis.items():
            for k, n in enumerate(PELVIS_ANGLE_NAMES):
                cols[f"{side}_pelvis_{n}" if both else f"pelvis_{n}"] = np.asarray(a[..., k])
        for side, a in self.foot_progression.items():
            cols[f"{side}_foot_progression" if both else "foot_progression"] = np.asarray(a)
        return cols


@float64
def joint_matrix(q_proximal: Float[Array, "*b 12"], q_distal: Float[Array, "*b 12"], distal_kind: str = "uv"):
    """Rotation ``[..., 3, 3]`` and translation ``[..., 3]`` (metres) of ``T_p^-1 T_d``,
    plus the distal frame's rotation expressed in the proximal frame."""
    return _relative(frames.segment_frame(q_proximal, "wu"), frames.segment_frame(q_distal, distal_kind))


def _relative(proximal, distal):
    """``(R, d)`` of ``T_p^-1 T_d`` from the frames ``(R, origin)`` of :func:`segment_frame`."""
    (Rp, op), (Rd, od) = proximal, distal
    xp = namespace(Rp, Rd)
    RpT = xp.swapaxes(Rp, -1, -2)
    return RpT @ Rd, xp.einsum("...ij,...j->...i", RpT, od - op)


class _Frames:
    """The frames ``(R [..., 3, 3], origin [..., 3])`` of :func:`segment_frame` of the segments of
    ``q [..., S, 12]`` (``segments``: those alone; default: every one), one call per kind of frame
    for all of them at once, each kind computed when first asked for: what the joints of a model
    need, without a call per joint and side (on the host, each call costs far more than its
    arithmetic; a program of one joint computes its two segments' frames only)."""

    def __init__(self, model: Model, q, segments=None):
        self.model, self._kinds = model, {}
        self._row = None if segments is None else {s: k for k, s in enumerate(dict.fromkeys(segments))}
        self.q = q if self._row is None else q[..., list(self._row), :]

    def __call__(self, segment: int, kind: str):
        if kind not in self._kinds:
            self._kinds[kind] = frames.segment_frame(self.q, kind)
        R, o = self._kinds[kind]
        k = segment if self._row is None else self._row[segment]
        return R[..., k, :, :], o[..., k, :]

    def proximal(self, j):
        """The frame of the joint ``j``'s proximal segment (Bwu)."""
        return self(j.proximal, "wu")

    def distal(self, j):
        """The frame of the joint ``j``'s distal segment (Buv; Buw for the foot)."""
        return self(j.distal, _distal_kind(self.model, j))


def _zxy(R):
    xp = namespace(R)
    fe = xp.arctan2(-R[..., 0, 1], R[..., 1, 1])
    aa = xp.arcsin(xp.clip(R[..., 2, 1], -1.0, 1.0))
    ie = xp.arctan2(-R[..., 2, 0], R[..., 2, 2])
    return xp.stack([fe, aa, ie], -1)


def _zyx(R):
    xp = namespace(R)
    fe = xp.arctan2(R[..., 1, 0], R[..., 0, 0])
    aa = xp.arcsin(xp.clip(-R[..., 2, 0], -1.0, 1.0))
    ie = xp.arctan2(R[..., 2, 1], R[..., 2, 2])
    return xp.stack([fe, aa, ie], -1)


def _decompose(d, e1, e2, e3):
    E = namespace(d, e1, e2, e3).stack([e1, e2, e3], -1)
    return natural.solve3(E, d)


def _unit(x):
    return x / namespace(x).linalg.norm(x, axis=-1, keepdims=True)


def _axes(Rp, Rd, is_ankle: bool):
    """The JCS axes ``(e1, e2, e3)`` of :func:`joint_axes` from the rotations of the proximal
    (Bwu) and distal frames (columns: X, Y, Z), in whichever frame both are expressed. The one
    place where the axes are defined."""
    e1 = Rp[..., :, 2]
    if is_ankle:
        e3 = Rd[..., :, 0]
        return e1, _unit(natural.cross(e1, e3)), e3
    e3 = Rd[..., :, 1]
    return e1, _unit(natural.cross(e3, e1)), e3


def _own_kind(model: Model, segment: int) -> str:
    """A segment's own frame, the one it has as the distal segment of a joint: Buw for a foot, Buv
    for the others."""
    return "uw" if model.kind_of(segment) == "foot" else "uv"


def _distal_kind(model: Model, j) -> str:
    return _own_kind(model, j.distal)


@float64
def segment_frames(model: Model, q: Float[Array, "*batch S 12"]):
    """Every segment's own frame at ``q``: rotations ``[..., S, 3, 3]`` (columns X, Y, Z, in
    laboratory coordinates) and origins ``[..., S, 3]`` (rP, metres) of its Buv frame, Buw for
    a foot (the distal frames of the joint coordinate systems); one :func:`segment_frame` call
    per kind of frame for all segments."""
    frames_of = _Frames(model, q)
    own = [frames_of(s, _own_kind(model, s)) for s in range(model.n_segments)]
    xp = namespace(q)
    return xp.stack([R for R, _ in own], axis=-3), xp.stack([o for _, o in own], axis=-2)


@float64
def joint_axes(
    model: Model, joint, q: Float[Array, "*batch S 12"]
) -> tuple[Float[Array, "*batch 3"], Float[Array, "*batch 3"], Float[Array, "*batch 3"]]:
    """The joint coordinate system's axes ``(e1, e2, e3)`` of one joint of ``model`` (a
    :class:`~gojax.Joint` or its name) at ``q``: unit vectors ``[..., 3]`` each, in laboratory
    coordinates; float64 numpy for a numpy ``q`` (a JAX ``q`` keeps its type and dtype).

    * ``e1`` is the proximal segment's Z axis (its Bwu frame's ``w``: the pelvis's at the hip,
      the thigh's at the knee, the shank's at the ankle): the flexion-extension axis;
    * ``e3`` is the distal segment's axis of internal-external rotation: Y of its Buv frame (the
      thigh's long axis at the hip, the shank's at the knee) or, at the ankle, X of the foot's Buw
      frame (its ``u``, superior in the neutral foot);
    * ``e2`` is the floating axis (ab-adduction; inversion-eversion at the ankle), perpendicular
      to both: ``unit(e3 x e1)`` at hip and knee (anterior in the neutral posture),
      ``unit(e1 x e3)`` at the ankle (posterior).

    ``e1`` and ``e3`` are not perpendicular in general. The construction is the same for either
    side: for a left limb, whose ``w`` axes point to the right (medially), ``e1`` points medially;
    :func:`joint_angles_displacements` mirrors the signs of the angles and displacements, not the
    axes. Its displacements are the decomposition of the joint's translation on these axes.

    Raises:
        InputError: ``q`` is not ``[..., S, 12]`` with the model's ``S`` segments.
    """
    j = model.joint(joint) if isinstance(joint, str) else joint
    q = q if isinstance(q, jax.Array) else np.asarray(q, dtype=float)
    if tuple(q.shape[-2:]) != (model.n_segments, 12):
        raise InputError(
            f"q has shape {tuple(q.shape)}; expected [..., {model.n_segments}, 12] (the natural "
            "coordinates of each of the model's segments)"
        )
    return _joint_axes(j, _Frames(model, q, (j.proximal, j.distal)))


def _joint_axes(j, frames_of: _Frames):
    return _axes(frames_of.proximal(j)[0], frames_of.distal(j)[0], j.role == "ankle")


def _joint(frames_of: _Frames, j):
    is_ankle = j.role == "ankle"
    R, d = _relative(frames_of.proximal(j), frames_of.distal(j))
    xp = namespace(R)
    # the axes of joint_axes, in the proximal frame (where that frame's rotation is the identity)
    e1, e2, e3 = _axes(xp.broadcast_to(xp.eye(3), R.shape), R, is_ankle)
    if is_ankle:
        ang = _zyx(R)
        disp = _decompose(d, e1, e2, e3) * xp.asarray([1.0, -1.0, 1.0])  # e2 points posterior
        # neutral foot: its X axis (u) is superior, so the raw FE is 90 degrees; the raw
        # rotation about the floating (posterior) axis is eversion-positive
        ang = (ang - xp.asarray([xp.pi / 2, 0.0, 0.0])) * xp.asarray([1.0, -1.0, 1.0])
    else:
        ang = _zxy(R)
        disp = _decompose(d, e1, e2, e3)
    return xp.rad2deg(ang), 1e3 * disp


@float64
def joint_angles_displacements(model: Model, joint, q: Float[Array, "*batch S 12"]):
    """Angles (degrees) and displacements (mm) of one joint of ``model`` (a
    :class:`~gojax.Joint` or its name) at ``q``, with the clinical signs of the
    module docstring; hip displacements are *not* made relative to their mean here."""
    j = model.joint(joint) if isinstance(joint, str) else joint
    return _signed(model, j, *_joint(_Frames(model, q, (j.proximal, j.distal)), j))


def _signed(model: Model, j, a, d):
    """The clinical signs of the module docstring on a joint's raw angles and displacements."""
    sign_a = np.array([-1.0 if j.role == "knee" else 1.0, 1.0, 1.0])
    sign_d = np.array([1.0, 1.0, 1.0])
    if model.side_of(j.distal) == "left":
        sign_a = sign_a * np.array([1.0, -1.0, -1.0])
        sign_d = sign_d * np.array([-1.0, 1.0, 1.0])
    return a * sign_a, d * sign_d


@float64
def joint_kinematics(model: Model, q: Float[Array, "*batch S 12"]) -> JointKinematics:
    """Angles and displacements of every joint of ``model`` at ``q`` (``[F, S, 12]``).

    Returns a :class:`JointKinematics` with ``angles[name]`` ``[F, 3]`` degrees
    (FE, AA, IER) and ``displacements[name]`` ``[F, 3]`` mm (LM, AP, PD), for each
    of the model's joints ("ankle", "knee", "hip"; "right_ankle" ... "left_hip" for both limbs).
    See the module docstring for the sign conventions. For a concrete ``q [F, S, 12]`` of a model
    with a pelvis, the pelvis angles and foot progression angles of each side too
    (:mod:`gojax.kinematics._pelvis`). A concrete ``q`` gives numpy arrays (computed on the host, with no
    program compiled); under ``jax.jit``, ``grad`` or ``vmap`` the result is traced.
    """
    q = q if isinstance(q, jax.core.Tracer) else np.asarray(q, dtype=float)
    xp = namespace(q)
    angles, disps, axes = {}, {}, {}
    frames_of = _Frames(model, q)  # every segment's frames, once
    for j in model.joints:
        a, d = _signed(model, j, *_joint(frames_of, j))
        axes[j.name] = xp.stack(_joint_axes(j, frames_of), axis=-2)
        if j.role == "hip":
            with warnings.catch_warnings():  # numpy warns of a trial with no solved frame: NaN, as JAX gives
                warnings.simplefilter("ignore", RuntimeWarning)
                d = d - xp.nanmean(d.reshape(-1, 3), axis=0)
        angles[j.name] = a
        disps[j.name] = d
    if isinstance(q, jax.core.Tracer):
        return JointKinematics(angles=angles, displacements=disps, axes=axes)
    kinds = [model.kind_of(s) for s in range(model.n_segments)]
    if "pelvis" not in kinds or q.ndim != 3:
        return JointKinematics(angles=angles, displacements=disps, axes=axes)
    q_pelvis = q[:, kinds.index("pelvis")]
    P, why = progression_frame(q_pelvis)
    if P is None and why != "no solved frame":
        warnings.warn(f"pelvis and foot progression angles left NaN: {why}", stacklevel=2)
    sides = [model.side_of(j.distal) for j in model.joints] or [model.side]
    pelvis, feet = {}, {}
    for side in dict.fromkeys(x for x in sides if x):
        pelvis[side] = (
            pelvis_angles(q_pelvis, side, P) if P is not None else np.full(q_pelvis.shape[:-1] + (3,), np.nan)
        )
        foot = [s for s in range(model.n_segments) if kinds[s] == "foot" and model.side_of(s) == side]
        if foot:
            feet[side] = foot_progression(q[:, foot[0]], side, P)
    return JointKinematics(
        angles=angles, displacements=disps, pelvis=pelvis, foot_progression=feet, progression=P, axes=axes
    )
