"""Orthonormal segment coordinate systems from natural coordinates (Dumas & Chèze 2007).

The matrix ``B`` maps the natural basis to an orthonormal segment frame:
``[u v w] = R B``, so ``R = [u v w] B^-1`` (columns of ``R`` are the frame's X, Y, Z
axes in the laboratory frame). Three choices of frame are used:

``"uv"`` (Buv)
    X = u, Y in the (u, v) plane; origin rP. Thigh, shank and pelvis as *distal*
    segments of a joint.
``"wu"`` (Bwu)
    Z = w, X in the (w, u) plane; origin rD. Every segment as *proximal* segment of
    a joint.
``"uw"`` (Buw)
    X = u, Z in the (u, w) plane; origin rP. The foot as distal segment of the ankle.
"""

from __future__ import annotations

from jaxtyping import Array, Float

from .._config import float64
from .._errors import InputError
from . import _natural as natural
from ._namespace import namespace

__all__ = ["b_matrix", "segment_frame", "frame_to_natural", "natural_to_frame"]

KINDS = ("uv", "wu", "uw")


@float64
def b_matrix(length, alpha, beta, gamma, kind: str = "uv") -> Float[Array, "*batch 3 3"]:
    """The ``B`` matrix of a segment of shape (L, alpha, beta, gamma) (metres, radians)."""
    xp = namespace(length, alpha, beta, gamma)
    L = xp.asarray(length)
    ca, cb, cg = xp.cos(alpha), xp.cos(beta), xp.cos(gamma)
    sb, sg = xp.sin(beta), xp.sin(gamma)
    zero = xp.zeros_like(L * ca)
    one = xp.ones_like(zero)
    if kind == "uv":
        w2 = (ca - cb * cg) / sg
        w3 = xp.sqrt(1.0 - cb**2 - w2**2)
        rows = [[one, L * cg, cb], [zero, L * sg, w2], [zero, zero, w3]]
    elif kind == "wu":
        v1 = (cg - ca * cb) / sb  # the whole numerator is divided by sin(beta)
        v2 = xp.sqrt(1.0 - ca**2 - v1**2)
        rows = [[sb, L * v1, zero], [zero, L * v2, zero], [cb, L * ca, one]]
    elif kind == "uw":
        v3 = (ca - cg * cb) / sb
        v2 = xp.sqrt(1.0 - cg**2 - v3**2)
        rows = [[one, L * cg, cb], [zero, L * v2, zero], [zero, L * v3, sb]]
    else:
        raise InputError(f"unknown frame kind {kind!r}; expected one of {KINDS}")
    return xp.stack([xp.stack([xp.broadcast_to(x, zero.shape) for x in r], -1) for r in rows], -2)


@float64
def segment_frame(q: Float[Array, "*batch 12"], kind: str = "uv"):
    """Rotation ``R`` [..., 3, 3] and origin [..., 3] of a segment's orthonormal frame.

    The segment's shape is recomputed from ``q`` itself, so the frame is exactly
    orthonormal even where ``q`` violates its rigid-body constraints slightly.
    """
    u, rP, rD, w = natural.split(q)
    B = b_matrix(*natural.geometry(q), kind=kind)
    M = namespace(q).stack([u, rP - rD, w], axis=-1)
    R = M @ natural.inverse3(B)  # no LAPACK call: see natural.inverse3
    origin = rD if kind == "wu" else rP
    return R, origin


@float64
def frame_to_natural(p, length, alpha, beta, gamma, kind: str = "uv", direction: bool = False):
    """Natural coordinates ``n = B^-1 p`` of a point given in a segment's frame.

    ``p`` is relative to the frame's origin (rP for "uv"/"uw", rD for "wu"); the
    returned ``n`` is relative to rP, as every natural coordinate is. Uses ``B^-1``,
    not ``(B^T)^-1``: the two differ for non-orthogonal segments. With
    ``direction=True``, ``p`` is a direction and no origin shift applies.
    """
    xp = namespace(p, length, alpha, beta, gamma)
    B = b_matrix(length, alpha, beta, gamma, kind=kind)
    n = natural.solve3(B, xp.asarray(p, dtype=B.dtype))
    if kind == "wu" and not direction:
        n = n + xp.asarray(natural.DISTAL)
    return n


@float64
def natural_to_frame(n, length, alpha, beta, gamma, kind: str = "uv", direction: bool = False):
    """Inverse of :func:`frame_to_natural`: ``p = B (n - n_origin)``."""
    xp = namespace(n, length, alpha, beta, gamma)
    n = xp.asarray(n)
    if kind == "wu" and not direction:
        n = n - xp.asarray(natural.DISTAL)
    B = b_matrix(length, alpha, beta, gamma, kind=kind)
    return (B @ n[..., None])[..., 0]
