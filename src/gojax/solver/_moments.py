"""Marker moments: the sufficient statistics of the marker objective of every frame.

For each frame and segment, the weighted markers enter the least-squares objective only
through a few moments of their natural coordinates ``n`` and measured positions ``m``:
the total weight ``W``, the mean ``n_bar``, and the second moments ``sum w dn dn^T`` and
``sum w dn m^T`` with ``dn = n - n_bar``. They give the initial pose of each segment
(:func:`gojax.solver.initial_pose`) and the gradient and Gauss-Newton Hessian of the fast solver
(:class:`gojax.RigidSQP`) without touching the markers again.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = ["MarkerMoments", "marker_moments"]


class MarkerMoments(eqx.Module):
    """Per-frame, per-segment moments of the visible markers (all ``[F, S, ...]``).

    Attributes:
        weight: total weight ``W`` of the segment's visible markers.
        count: number of visible (weighted) markers.
        mean_coords: weighted mean natural coordinates ``n_bar`` (the marker centroid is
            ``rP + n_bar1 u + n_bar2 v + n_bar3 w``).
        coords_moment: ``sum w dn dn^T`` with ``dn = n - n_bar`` (3x3).
        cross_moment: ``sum w dn_j m^T`` (3x3, metres; row j).
        measured_mean: weighted mean measured position (metres).
    """

    weight: Float[Array, "F S"]
    count: Float[Array, "F S"]
    mean_coords: Float[Array, "F S 3"]
    coords_moment: Float[Array, "F S 3 3"]
    cross_moment: Float[Array, "F S 3 3"]
    measured_mean: Float[Array, "F S 3"]


def marker_moments(model, markers: Float[Array, "F M 3"], weights: Float[Array, "F M"]) -> MarkerMoments:
    """The moments of every frame and segment of ``model``.

    ``weights`` must be zero where a marker is missing; its position may then hold any
    finite value.
    """
    seg = np.asarray(model.marker_segment, dtype=int)
    S = model.n_segments
    slots = seg.size // S if S else 0
    if slots and np.array_equal(seg, np.repeat(np.arange(S), slots)):
        # the same number of markers per segment, in segment order (gojax.Padding's marker
        # slots): every segment at once
        return _moments(
            model.marker_coords.reshape(S, slots, 3),
            markers.reshape(markers.shape[0], S, slots, 3),
            weights.reshape(weights.shape[0], S, slots),
        )
    parts = []
    for s in range(S):  # segments with different numbers of markers: one at a time
        idx = np.flatnonzero(seg == s)
        parts.append(_moments(model.marker_coords[idx][None], markers[:, idx][:, None], weights[:, idx][:, None]))
    return jax.tree_util.tree_map(lambda *x: jnp.concatenate(x, axis=1), *parts)


def _moments(n: Float[Array, "S k 3"], m: Float[Array, "F S k 3"], w: Float[Array, "F S k"]) -> MarkerMoments:
    """:func:`marker_moments` of segments with ``k`` markers (or marker slots) each."""
    W = jnp.sum(w, axis=-1)
    safe = jnp.where(W > 0, W, 1.0)[..., None]
    n_bar = jnp.sum(w[..., None] * n, axis=-2) / safe
    m_bar = jnp.sum(w[..., None] * m, axis=-2) / safe
    dn = n - n_bar[..., None, :]  # [F, S, k, 3]
    wdn = w[..., None] * dn
    M = jnp.sum(wdn[..., :, None] * dn[..., None, :], axis=-3)
    P = jnp.sum(wdn[..., :, None] * m[..., None, :], axis=-3)
    count = jnp.sum(w > 0, axis=-1).astype(m.dtype)
    return MarkerMoments(weight=W, count=count, mean_coords=n_bar, coords_moment=M, cross_moment=P, measured_mean=m_bar)
