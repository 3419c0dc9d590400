"""Joint constraint primitives: pure JAX functions of the natural coordinates.

Every primitive is an :class:`equinox.Module` whose array fields are its constants
(natural coordinates of embedded points and directions, lengths, radii), so that
they are pytree leaves that can be differentiated. Segment indices are static.
A primitive maps ``q`` of shape ``[n_segments, 12]`` to its residuals ``[k]``; its
Jacobian comes from autodiff, so a new primitive needs only that function.

Points and directions are natural coordinates in their segment (see
:mod:`gojax.geometry`): ``point(q[i], n) = rP + n1 u + n2 v + n3 w``.
Units: metres for positions, lengths and radii.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..geometry import _natural as natural

__all__ = [
    "JointConstraint",
    "Spherical",
    "AxisAngle",
    "SphereOnPlane",
    "Ligament",
    "SphereOnSphere",
    "Joint",
]


def _vec(x):
    return jnp.asarray(x, dtype=float)


class JointConstraint(eqx.Module):
    """Base class: ``constraint(q) -> residuals [n_equations]``, zero when satisfied.

    ``degree``: a subclass sets it to 1 or 2 when its residuals are polynomials of that
    degree in ``q`` (linear in the natural coordinates, or products of two points or
    directions, as every primitive of this module). Its Jacobian is then constant (1), or
    its Hessian is (2), and the fast solver evaluates the Jacobian as ``J0`` or ``J0 + H q``
    from derivatives taken once by autodiff, instead of differentiating at every iterate.
    Left None (the default), a new primitive of any form is differentiated by reverse-mode
    autodiff at every step. ``tests/test_sqp.py`` checks the declared degrees.

    ``segment_fields``: the names of the (static) fields that hold segment indices, in the
    order of the segments' roles (e.g. ``("proximal", "distal")``). Where a subclass names
    them, primitives of one class whose fields differ only in their segments (a joint of the
    right limb and the same joint of the left) share one program for the constant
    derivatives above (:func:`gojax.solver.joint_groups`); left empty, each set of segments
    gets its own, with the same result.
    """

    n_equations: ClassVar[int]
    degree: ClassVar[int | None] = None
    segment_fields: ClassVar[tuple[str, ...]] = ()

    def __call__(self, q: Float[Array, "S 12"]) -> Float[Array, " k"]:
        raise NotImplementedError

    @property
    def segments(self) -> tuple[int, ...]:
        """The segments the primitive reads: its ``segment_fields``' values, in their order (a
        subclass that names none says them by a ``segments`` property of its own)."""
        if not self.segment_fields:
            raise NotImplementedError
        return tuple(getattr(self, f) for f in self.segment_fields)


class Spherical(JointConstraint):
    """Two embedded points coincide: ``N(n_p) Q_p - N(n_d) Q_d = 0`` (3 equations, m).

    The knee and ankle use ``rD`` of the proximal and ``rP`` of the distal segment;
    the hip uses a virtual point of the pelvis (the hip centre) and ``rP`` of the thigh.
    """

    proximal: int = eqx.field(static=True)
    distal: int = eqx.field(static=True)
    proximal_point: Float[Array, 3] = eqx.field(converter=_vec)
    distal_point: Float[Array, 3] = eqx.field(converter=_vec)
    n_equations: ClassVar[int] = 3
    degree: ClassVar[int | None] = 1
    segment_fields: ClassVar[tuple[str, ...]] = ("proximal", "distal")

    def __call__(self, q):
        return natural.point(q[self.proximal], self.proximal_point) - natural.point(q[self.distal], self.distal_point)


class AxisAngle(JointConstraint):
    """A constant dot product between two embedded directions (1 equation).

    ``N_dir(n_a) Q_a . N_dir(n_b) Q_b - value = 0``. ``value`` is the dot product at
    the reference pose, so it carries the segment length whenever ``v`` enters
    (``w_thigh . v_shank = L_shank cos(theta)``). Universal and hinge joints are
    spherical joints plus one or two of these.
    """

    segment_a: int = eqx.field(static=True)
    segment_b: int = eqx.field(static=True)
    direction_a: Float[Array, 3] = eqx.field(converter=_vec)
    direction_b: Float[Array, 3] = eqx.field(converter=_vec)
    value: Float[Array, ""] = eqx.field(converter=_vec)
    n_equations: ClassVar[int] = 1
    degree: ClassVar[int | None] = 2
    segment_fields: ClassVar[tuple[str, ...]] = ("segment_a", "segment_b")

    def __call__(self, q):
        a = natural.direction(q[self.segment_a], self.direction_a)
        b = natural.direction(q[self.segment_b], self.direction_b)
        return jnp.atleast_1d(jnp.dot(a, b) - self.value)


class SphereOnPlane(JointConstraint):
    """A sphere of one segment touches a plane of another: ``(C - A) . n - r = 0`` (m).

    ``centre`` (C) is a point of ``sphere_segment``; ``plane_point`` (A) and the unit
    ``normal`` (n, a direction's natural coordinates) belong to ``plane_segment``;
    ``radius`` is r (metres).
    """

    sphere_segment: int = eqx.field(static=True)
    plane_segment: int = eqx.field(static=True)
    centre: Float[Array, 3] = eqx.field(converter=_vec)
    plane_point: Float[Array, 3] = eqx.field(converter=_vec)
    normal: Float[Array, 3] = eqx.field(converter=_vec)
    radius: Float[Array, ""] = eqx.field(converter=_vec)
    n_equations: ClassVar[int] = 1
    degree: ClassVar[int | None] = 2
    segment_fields: ClassVar[tuple[str, ...]] = ("sphere_segment", "plane_segment")

    def __call__(self, q):
        c = natural.point(q[self.sphere_segment], self.centre)
        a = natural.point(q[self.plane_segment], self.plane_point)
        n = natural.direction(q[self.plane_segment], self.normal)
        return jnp.atleast_1d(jnp.dot(c - a, n) - self.radius)


class Ligament(JointConstraint):
    """A ligament of constant length: ``|P - D|^2 - d^2 = 0`` (m^2)."""

    origin_segment: int = eqx.field(static=True)
    insertion_segment: int = eqx.field(static=True)
    origin: Float[Array, 3] = eqx.field(converter=_vec)
    insertion: Float[Array, 3] = eqx.field(converter=_vec)
    length: Float[Array, ""] = eqx.field(converter=_vec)
    n_equations: ClassVar[int] = 1
    degree: ClassVar[int | None] = 2
    segment_fields: ClassVar[tuple[str, ...]] = ("origin_segment", "insertion_segment")

    def __call__(self, q):
        p = natural.point(q[self.origin_segment], self.origin)
        d = natural.point(q[self.insertion_segment], self.insertion)
        return jnp.atleast_1d(jnp.sum((p - d) ** 2) - self.length**2)


class SphereOnSphere(JointConstraint):
    """Two spheres in contact: ``|C_a - C_b|^2 - (r_a +- r_b)^2 = 0`` (m^2).

    ``internal=True`` is a sphere inside a concave sphere (distance ``r_a - r_b``),
    otherwise the two are outside each other (``r_a + r_b``).
    """

    segment_a: int = eqx.field(static=True)
    segment_b: int = eqx.field(static=True)
    centre_a: Float[Array, 3] = eqx.field(converter=_vec)
    centre_b: Float[Array, 3] = eqx.field(converter=_vec)
    radius_a: Float[Array, ""] = eqx.field(converter=_vec)
    radius_b: Float[Array, ""] = eqx.field(converter=_vec)
    internal: bool = eqx.field(static=True, default=False)
    n_equations: ClassVar[int] = 1
    degree: ClassVar[int | None] = 2
    segment_fields: ClassVar[tuple[str, ...]] = ("segment_a", "segment_b")

    def __call__(self, q):
        ca = natural.point(q[self.segment_a], self.centre_a)
        cb = natural.point(q[self.segment_b], self.centre_b)
        d = self.radius_a - self.radius_b if self.internal else self.radius_a + self.radius_b
        return jnp.atleast_1d(jnp.sum((ca - cb) ** 2) - d**2)


class Joint(eqx.Module):
    """A named joint between a proximal and a distal segment (indices into the model's
    segments).

    ``kind`` is the model letter ("S", "U", "H", "P") or "custom"; ``constraints``
    is any tuple of :class:`JointConstraint` (named in ``names``). ``anatomy`` is the
    anatomical joint ("hip", "knee", "ankle"), which sets its JCS sequence and signs;
    empty: the joint's name (so a joint named "knee" is a knee).
    """

    name: str = eqx.field(static=True)
    kind: str = eqx.field(static=True)
    proximal: int = eqx.field(static=True)
    distal: int = eqx.field(static=True)
    constraints: tuple[JointConstraint, ...]
    names: tuple[str, ...] = eqx.field(static=True, default=())
    anatomy: str = eqx.field(static=True, default="")

    @property
    def role(self) -> str:
        """The anatomical joint: ``anatomy``, or the name."""
        return self.anatomy or self.name

    @property
    def n_equations(self) -> int:
        return sum(c.n_equations for c in self.constraints)

    def __call__(self, q: Float[Array, "S 12"]) -> Float[Array, " k"]:
        if not self.constraints:
            return jnp.zeros((0,), dtype=q.dtype)
        return jnp.concatenate([c(q) for c in self.constraints])
