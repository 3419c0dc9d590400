"""The kinematic model: segments, markers and joints, as one differentiable pytree.

Segments are indexed in the seed paper's order (0 foot, 1 shank, 2 thigh, 3 pelvis).
A :class:`Model` holds every constant as an array leaf: segment shapes
(L in metres, alpha/beta/gamma in radians), the natural coordinates of every marker
in its segment and the marker weights, and the joint constraints. Labels, segment
indices and names are static.
"""

from __future__ import annotations

import functools
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._config import float64
from .._errors import InputError, UnknownNameError
from ..geometry import _natural as natural
from ..geometry._namespace import host_float, namespace
from ._groups import joint_constraint_values, primitive_groups
from ._primitives import AxisAngle, Joint, Spherical

__all__ = [
    "Model",
    "SEGMENTS",
    "FOOT",
    "SHANK",
    "THIGH",
    "PELVIS",
    "constraints",
    "model_markers",
    "marker_residuals",
    "spherical_joint",
    "universal_joint",
    "hinge_joint",
    "segment_marker_rms",
]

SEGMENTS = ("foot", "shank", "thigh", "pelvis")
FOOT, SHANK, THIGH, PELVIS = range(4)


class _lookup:
    """A method of a module reached as a plain bound function (``functools.partial``), for the
    static lookups that the host makes thousands of times per trial (a segment's kind or side, a
    joint by name). Equinox makes every method reached on a module an ``eqx.Module`` of its own
    (a pytree for JAX transformations), and building it flattens the model: 0.1 ms per lookup
    for a model of both limbs, 0.6 ms for :attr:`Model.joint_model`. These lookups return
    names, never arrays, so nothing needs them as pytrees."""

    def __init__(self, method):
        self._method = method
        functools.update_wrapper(self, method)

    def __get__(self, obj, cls=None):
        return self._method if obj is None else functools.partial(self._method, obj)


class Model(eqx.Module):
    """A multibody kinematic model in natural coordinates: a tree of segments and the
    joints between them, as data.

    Every segment is a row of ``q[..., i, :]`` with its shape and markers; every joint names
    its proximal and distal segment by index and carries its constraints. Nothing in the
    solver or the kinematics assumes a chain or a segment count: a second leg, a toe or a
    trunk is a longer description. The seed's single lower limb is
    ``segment_names = ("foot", "shank", "thigh", "pelvis")`` with ankle, knee and hip.

    Attributes:
        segment_names: names of the segments, in the order of ``q[..., i, :]``.
        length, alpha, beta, gamma: segment shapes ``[S]`` (metres, radians).
        marker_labels: ``M`` marker labels, matched by name against a trial.
        marker_segment: segment index of every marker (static).
        marker_coords: ``[M, 3]`` natural coordinates of every marker in its segment.
        marker_weights: ``[M]`` weights of the least-squares objective (1 by default).
        joints: the joints, each a tuple of constraints.
        side: "right" or "left": the side of every segment that ``segment_sides`` does not name
            ("both" for a model of both limbs, :func:`gojax.model.bilateral_model`).
        segment_kinds: the anatomical kind of every segment ("foot", "shank", "thigh",
            "pelvis", ...; it chooses the segment's JCS frame: Buw for a foot, Buv
            otherwise); empty: the segment names.
        segment_sides: "right", "left" or "" (a midline segment) per segment; empty: ``side``
            for every segment. The JCS signs of a joint follow its distal segment's side.
    """

    segment_names: tuple[str, ...] = eqx.field(static=True)
    length: Float[Array, " S"]
    alpha: Float[Array, " S"]
    beta: Float[Array, " S"]
    gamma: Float[Array, " S"]
    marker_labels: tuple[str, ...] = eqx.field(static=True)
    marker_segment: tuple[int, ...] = eqx.field(static=True)
    marker_coords: Float[Array, "M 3"]
    marker_weights: Float[Array, " M"]
    joints: tuple[Joint, ...]
    side: str = eqx.field(static=True, default="right")
    segment_kinds: tuple[str, ...] = eqx.field(static=True, default=())
    segment_sides: tuple[str, ...] = eqx.field(static=True, default=())

    def __check_init__(self):
        S = len(self.segment_names)
        for what, v in (("segment_kinds", self.segment_kinds), ("segment_sides", self.segment_sides)):
            if v and len(v) != S:
                raise InputError(f"Model.{what} has {len(v)} entries for {S} segments")
        for j in self.joints:
            if not (0 <= j.proximal < S and 0 <= j.distal < S) or j.proximal == j.distal:
                raise InputError(f"joint {j.name!r} links segments {j.proximal} and {j.distal} of a {S}-segment model")

    @classmethod
    def lower_limb(
        cls, geometry, marker_labels, marker_segment, marker_coords, joints, *, side: str = "right", marker_weights=None
    ) -> Model:
        """The seed's single lower limb (foot, shank, thigh, pelvis) from segment shapes
        ``geometry = (L [4] m, alpha [4], beta [4], gamma [4] rad)``, the markers (labels,
        segment indices, natural coordinates ``[M, 3]``; weights 1 by default) and the joints."""
        L, a, b, g = (jnp.asarray(x, dtype=float) for x in geometry)
        w = jnp.asarray(np.ones(len(marker_labels)) if marker_weights is None else marker_weights, dtype=float)
        return cls(
            segment_names=SEGMENTS, length=L, alpha=a, beta=b, gamma=g,
            marker_labels=tuple(marker_labels), marker_segment=tuple(int(k) for k in marker_segment),
            marker_coords=jnp.asarray(marker_coords, dtype=float), marker_weights=w, joints=tuple(joints), side=side,
        )  # fmt: skip

    @_lookup
    def kind_of(self, segment: int) -> str:
        """The anatomical kind of a segment (its name where ``segment_kinds`` is empty)."""
        return self.segment_kinds[segment] if self.segment_kinds else self.segment_names[segment]

    @_lookup
    def side_of(self, segment: int) -> str:
        """The side of a segment: "right", "left" or "" (midline)."""
        return self.segment_sides[segment] if self.segment_sides else self.side

    @property
    def n_segments(self) -> int:
        return len(self.segment_names)

    @property
    def n_markers(self) -> int:
        return len(self.marker_labels)

    @property
    def n_constraints(self) -> int:
        return 6 * self.n_segments + sum(j.n_equations for j in self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @_lookup
    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise UnknownNameError(f"model has no joint {name!r}; it has {self.joint_names}")

    @property
    def joint_models(self) -> dict:
        """The model string, ankle-knee-hip (e.g. "UHS"), of each side's limb: ``{side: str}``
        (one entry for a single limb; "right" and "left" for both limbs)."""
        kinds: dict = {}
        for j in self.joints:
            kinds.setdefault(self.side_of(j.distal), {})[j.role] = j.kind
        return {s: "".join(k.get(n, "?")[0] for n in ("ankle", "knee", "hip")) for s, k in kinds.items()}

    @property
    def joint_model(self) -> str:
        """The model string, ankle-knee-hip (e.g. "UHS"), from the joints' anatomical roles; for
        both limbs with different models, ``"right PPS, left SSS"``."""
        per_side = self.joint_models
        if len(set(per_side.values())) == 1:
            return next(iter(per_side.values()))
        return ", ".join(f"{s} {m}" for s, m in per_side.items())

    @property
    def constraint_names(self) -> tuple[str, ...]:
        rigid = ("|u|^2-1", "u.v-Lcos(gamma)", "u.w-cos(beta)", "|v|^2-L^2", "v.w-Lcos(alpha)", "|w|^2-1")
        names = [f"{s}:{r}" for s in self.segment_names for r in rigid]
        for j in self.joints:
            for k, c in enumerate(j.constraints):
                label = j.names[k] if k < len(j.names) else type(c).__name__
                names += [f"{j.name}:{label}" + (f"[{e}]" if c.n_equations > 1 else "") for e in range(c.n_equations)]
        return tuple(names)

    @float64
    def with_weights(self, weights) -> Model:
        """A copy with new marker weights ``[M]`` (or a dict label -> weight)."""
        if isinstance(weights, dict):
            unknown = sorted(set(weights) - set(self.marker_labels))
            if unknown:
                raise UnknownNameError(f"unknown marker labels {unknown}; the model has {list(self.marker_labels)}")
            w = np.asarray(self.marker_weights).copy()
            for k, v in weights.items():
                w[self.marker_labels.index(k)] = v
            weights = w
        weights = jnp.asarray(weights, dtype=float)
        if weights.shape != (self.n_markers,):
            raise InputError(f"weights must have shape ({self.n_markers},), got {weights.shape}")
        return eqx.tree_at(lambda m: m.marker_weights, self, weights)


def _per_frame(fn, q, *extra):
    """Apply ``fn(q[S,12], *extra) `` over any leading batch axes of ``q``."""
    batch = q.shape[:-2]
    flat = q.reshape((-1,) + q.shape[-2:])
    if extra:
        extra = tuple(e.reshape((-1,) + e.shape[len(batch) :]) for e in extra)
    out = jax.vmap(fn)(flat, *extra)
    return out.reshape(batch + out.shape[1:])


def _frame_constraints(model: Model, q: Float[Array, "S 12"]) -> Float[Array, " C"]:
    rigid = natural.rigid_body_constraints(q, model.length, model.alpha, model.beta, model.gamma)
    return jnp.concatenate([rigid.reshape(-1), joint_constraint_values(primitive_groups(model), q)])


@float64
def constraints(model: Model, q: Float[Array, "*batch S 12"]) -> Float[Array, "*batch C"]:
    """Every rigid-body and joint constraint of ``model`` at ``q`` (``[..., n_constraints]``).

    Order: 6 rigid-body constraints per segment (segment order), then each joint's
    equations (see ``model.constraint_names``). Zero where satisfied.
    """
    q = jnp.asarray(q, dtype=float)
    return _per_frame(lambda qq: _frame_constraints(model, qq), q)


def _frame_markers(model: Model, q: Float[Array, "S 12"]) -> Float[Array, "M 3"]:
    seg = np.asarray(model.marker_segment, dtype=int)
    return natural.point(q[seg], model.marker_coords)


@float64
def model_markers(model: Model, q: Float[Array, "*batch S 12"]) -> Float[Array, "*batch M 3"]:
    """Model-determined marker positions ``N(n_j) Q_i`` (metres)."""
    q = jnp.asarray(q, dtype=float)
    return _per_frame(lambda qq: _frame_markers(model, qq), q)


@float64
def marker_residuals(model: Model, q: Float[Array, "*batch S 12"], markers: Float[Array, "*batch M 3"]):
    """Measured minus model marker positions ``[..., M, 3]`` (metres; NaN where missing)."""
    return jnp.asarray(markers, dtype=float) - model_markers(model, q)


# --------------------------------------------------------------------------- joints from a reference pose


@float64
def spherical_joint(name: str, proximal: int, distal: int, q_ref, centre=None) -> Joint:
    """A spherical joint whose centre is ``centre`` (default: rP of the distal segment).

    ``q_ref`` [S, 12] is a reference pose; the centre's natural coordinates in both
    segments are taken from it.
    """
    q_ref = host_float(q_ref)
    if centre is None:
        centre = q_ref[distal, 3:6]
    c = host_float(centre)
    s = Spherical(
        proximal=proximal,
        distal=distal,
        proximal_point=natural.point_coordinates(q_ref[proximal], c),
        distal_point=natural.point_coordinates(q_ref[distal], c),
    )
    return Joint(name=name, kind="S", proximal=proximal, distal=distal, constraints=(s,), names=("centre",))


def _axis_angle(a: int, na, b: int, nb, q_ref) -> AxisAngle:
    na, nb = host_float(na), host_float(nb)
    da, db = natural.direction(q_ref[a], na), natural.direction(q_ref[b], nb)
    value = namespace(da, db).sum(da * db, axis=-1)
    return AxisAngle(segment_a=a, segment_b=b, direction_a=na, direction_b=nb, value=value)


@float64
def universal_joint(name: str, proximal: int, distal: int, q_ref, distal_axis) -> Joint:
    """A universal joint: spherical, plus a constant angle between the proximal
    segment's ``w`` and ``distal_axis`` (a unit direction of the distal segment, given
    in the laboratory frame at ``q_ref``; the subtalar axis of the foot at the ankle).
    """
    q_ref = host_float(q_ref)
    s = spherical_joint(name, proximal, distal, q_ref).constraints[0]
    axis = host_float(distal_axis)
    n_axis = natural.direction_coordinates(q_ref[distal], axis / namespace(axis).linalg.norm(axis))
    aa = _axis_angle(proximal, (0.0, 0.0, 1.0), distal, n_axis, q_ref)
    return Joint(
        name=name, kind="U", proximal=proximal, distal=distal, constraints=(s, aa), names=("centre", "w_p.axis_d")
    )


@float64
def hinge_joint(name: str, proximal: int, distal: int, q_ref) -> Joint:
    """A hinge about the proximal segment's ``w``: spherical plus constant
    ``w_p . v_d = L_d cos(theta1)`` and ``w_p . u_d = cos(theta2)``."""
    q_ref = host_float(q_ref)
    s = spherical_joint(name, proximal, distal, q_ref).constraints[0]
    a1 = _axis_angle(proximal, (0.0, 0.0, 1.0), distal, (0.0, 1.0, 0.0), q_ref)
    a2 = _axis_angle(proximal, (0.0, 0.0, 1.0), distal, (1.0, 0.0, 0.0), q_ref)
    return Joint(
        name=name,
        kind="H",
        proximal=proximal,
        distal=distal,
        constraints=(s, a1, a2),
        names=("centre", "w_p.v_d", "w_p.u_d"),
    )


@float64
def segment_marker_rms(model: Model, marker_residual) -> dict:
    """RMS marker residual (mm) per segment from a solution's ``marker_residual [F, M]`` (m)."""
    r = np.asarray(marker_residual)
    seg = np.asarray(model.marker_segment, int)
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for s, name in enumerate(model.segment_names):
            x = r[:, seg == s]
            out[name] = float(1e3 * np.sqrt(np.nanmean(x**2))) if np.isfinite(x).any() else float("nan")
    return out
