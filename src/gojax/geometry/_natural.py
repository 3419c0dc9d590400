"""Natural coordinates of a rigid segment (Dumas & Chèze 2007).

A segment's natural coordinates are ``Q = [u, rP, rD, w]`` (12 numbers, metres for
the points, unitless for the unit vectors ``u`` and ``w``), laid out in that order
along the last axis. ``v = rP - rD`` is *not* normalised: ``|v| = L``, the segment
length. The segment's shape is fixed by ``L`` and the three angles of its
(non-orthogonal) frame::

    alpha = angle(v, w),   beta = angle(u, w),   gamma = angle(u, v)

A point embedded in the segment has natural coordinates ``n = (n1, n2, n3)`` with
``r = rP + n1 u + n2 v + n3 w``; a direction drops the translation,
``d = n1 u + n2 v + n3 w``. All functions here are pure, work on arrays of any
leading batch shape and are differentiable.
"""

from __future__ import annotations

from jaxtyping import Array, Float

from .._config import float64
from ._namespace import namespace

__all__ = [
    "split",
    "assemble",
    "point",
    "direction",
    "interpolation_matrix",
    "direction_matrix",
    "geometry",
    "cross",
    "rigid_body_constraints",
    "point_coordinates",
    "direction_coordinates",
    "inverse3",
    "solve3",
    "DISTAL",
    "PROXIMAL",
]

#: Natural coordinates of the proximal endpoint rP.
PROXIMAL = (0.0, 0.0, 0.0)
#: Natural coordinates of the distal endpoint rD.
DISTAL = (0.0, -1.0, 0.0)


@float64
def split(q: Float[Array, "*batch 12"]):
    """Return ``(u, rP, rD, w)``, each ``[..., 3]``."""
    return q[..., 0:3], q[..., 3:6], q[..., 6:9], q[..., 9:12]


@float64
def assemble(u, rP, rD, w) -> Float[Array, "*batch 12"]:
    """Inverse of :func:`split`."""
    return namespace(u, rP, rD, w).concatenate([u, rP, rD, w], axis=-1)


def _basis(q):
    u, rP, rD, w = split(q)
    return u, rP - rD, w


@float64
def point(q: Float[Array, "*batch 12"], n: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """Position ``N(n) Q`` of the embedded point with natural coordinates ``n`` (metres)."""
    u, rP, rD, w = split(q)
    return rP + n[..., 0:1] * u + n[..., 1:2] * (rP - rD) + n[..., 2:3] * w


@float64
def direction(q: Float[Array, "*batch 12"], n: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """Embedded direction ``N_dir(n) Q = n1 u + n2 v + n3 w``."""
    u, v, w = _basis(q)
    return n[..., 0:1] * u + n[..., 1:2] * v + n[..., 2:3] * w


@float64
def interpolation_matrix(n: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3 12"]:
    """``N(n) = [n1 I, (1 + n2) I, -n2 I, n3 I]`` so that ``point(q, n) == N(n) @ q``."""
    xp = namespace(n)
    eye = xp.eye(3, dtype=xp.result_type(n, float))
    n1, n2, n3 = (n[..., i, None, None] for i in range(3))
    return xp.concatenate([n1 * eye, (1.0 + n2) * eye, -n2 * eye, n3 * eye], axis=-1)


@float64
def direction_matrix(n: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3 12"]:
    """``N_dir(n) = [n1 I, n2 I, -n2 I, n3 I]`` so that ``direction(q, n) == N_dir(n) @ q``."""
    xp = namespace(n)
    eye = xp.eye(3, dtype=xp.result_type(n, float))
    n1, n2, n3 = (n[..., i, None, None] for i in range(3))
    return xp.concatenate([n1 * eye, n2 * eye, -n2 * eye, n3 * eye], axis=-1)


def _angle(a, b):
    xp = namespace(a, b)
    na = xp.linalg.norm(a, axis=-1)
    nb = xp.linalg.norm(b, axis=-1)
    sine = xp.linalg.norm(_cross(a, b, xp), axis=-1)
    return xp.arctan2(sine, xp.sum(a * b, axis=-1) * xp.ones_like(na * nb))


@float64
def geometry(q: Float[Array, "*batch 12"]):
    """Segment shape ``(L, alpha, beta, gamma)`` measured on ``q`` (metres, radians)."""
    u, v, w = _basis(q)
    return namespace(q).linalg.norm(v, axis=-1), _angle(v, w), _angle(u, w), _angle(u, v)


@float64
def rigid_body_constraints(
    q: Float[Array, "*batch 12"],
    length: Float[Array, "*batch"],
    alpha: Float[Array, "*batch"],
    beta: Float[Array, "*batch"],
    gamma: Float[Array, "*batch"],
) -> Float[Array, "*batch 6"]:
    """The six rigid-body constraints of a segment, in this order::

        |u|^2 - 1,  u.v - L cos(gamma),  u.w - cos(beta),
        |v|^2 - L^2,  v.w - L cos(alpha),  |w|^2 - 1

    Units: unitless, metres, unitless, square metres, metres, unitless.
    """
    xp = namespace(q, length, alpha, beta, gamma)
    u, v, w = _basis(q)
    dot = lambda a, b: xp.sum(a * b, axis=-1)  # noqa: E731
    return xp.stack(
        [
            dot(u, u) - 1.0,
            dot(u, v) - length * xp.cos(gamma),
            dot(u, w) - xp.cos(beta),
            dot(v, v) - length**2,
            dot(v, w) - length * xp.cos(alpha),
            dot(w, w) - 1.0,
        ],
        axis=-1,
    )


@float64
def cross(a: Float[Array, "*batch 3"], b: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """``a x b`` written element-wise: under ``jit`` it fuses with its neighbours across batch
    axes, and on numpy arrays it takes half the time of ``np.cross`` (which moves axes and checks
    shapes on every call: 29 against 15 microseconds for 151 vectors)."""
    return _cross(a, b, namespace(a, b))


def _cross(a, b, xp):
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return xp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _basis_matrix(q):
    u, v, w = _basis(q)
    return namespace(q).stack([u, v, w], axis=-1)  # columns u, v, w


def inverse3(A: Float[Array, "*batch 3 3"]) -> Float[Array, "*batch 3 3"]:
    """Inverse of ``[..., 3, 3]`` matrices by the adjugate (cross products of the columns).

    Plain XLA operations, not ``jnp.linalg.solve``/``inv``: on the CPU those are LAPACK
    custom calls that fan a large batch out onto XLA's intra-op thread pool and wait for it;
    called from a worker of that same pool (XLA does so once arrays are large enough to be
    split), every worker can end up waiting on tasks no free worker will run, a deadlock
    (seen with 100,000 frames; see :func:`gojax.kinematics.mechanism_path`). The frames of
    natural coordinates are well conditioned (near-orthogonal axes), where the adjugate is
    as accurate as a factorisation."""
    xp = namespace(A)
    a, b, c = A[..., :, 0], A[..., :, 1], A[..., :, 2]
    bc, ca, ab = _cross(b, c, xp), _cross(c, a, xp), _cross(a, b, xp)
    det = xp.sum(a * bc, -1)[..., None, None]
    return xp.stack([bc, ca, ab], -2) / det


def solve3(A: Float[Array, "*batch 3 3"], b: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """``A^-1 b`` for ``[..., 3, 3]`` matrices, by :func:`inverse3` (no LAPACK call)."""
    return namespace(A, b).einsum("...ij,...j->...i", inverse3(A), b)


@float64
def point_coordinates(q: Float[Array, "*batch 12"], r: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """Natural coordinates of the point ``r`` in segment ``q``.

    This is the non-orthogonal projection of ``r - rP`` on ``(u, v, w)``
    (Desroches et al. 2010), i.e. Cramer's rule on ``[u v w] n = r - rP``.
    """
    _, rP, _, _ = split(q)
    return solve3(_basis_matrix(q), r - rP)


@float64
def direction_coordinates(q: Float[Array, "*batch 12"], d: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """Natural coordinates of the direction ``d`` in segment ``q`` (``[u v w] n = d``)."""
    return solve3(_basis_matrix(q), d)
