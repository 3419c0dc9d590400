"""Initial guess of the natural coordinates from the markers of each frame.

Each segment's pose is found by weighted least-squares rigid registration of its
markers' calibrated positions onto the measured ones (Kabsch; Söderkvist & Wedin 1993),
using whichever markers are visible in that frame; the segment's calibrated natural
coordinates then give ``Q = [R u0, t, t - R v0, R w0]``. It needs no anatomical marker,
only three non-collinear markers of each segment.

The cross-covariance comes from the marker moments (:func:`gojax.solver.marker_moments`), and the
rotation from the two largest singular directions of it, found by cyclic Jacobi sweeps on
``H^T H`` written element-wise, so that all frames and segments are rotated at once
(LAPACK's batched SVD loops over 3x3 matrices one at a time, ten times slower here, and
several concurrent SVD kernels have deadlocked XLA's CPU thread pool).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._errors import InputError
from ..geometry import _frames as frames
from ..geometry import _natural as natural
from ..model._model import Model
from ._moments import MarkerMoments, marker_moments

__all__ = ["initial_guess", "initial_pose", "kabsch_rotation", "MIN_MARKERS", "frames_with_enough_markers"]

#: Markers a segment needs in a frame for its pose to be determined from them.
MIN_MARKERS = 3
JACOBI_SWEEPS = 8


def frames_with_enough_markers(model: Model, markers: np.ndarray) -> np.ndarray:
    """``[F]`` bool, on the host: the frames of ``markers [F, M, 3]`` (the model's marker order,
    NaN missing) in which every segment has at least :data:`MIN_MARKERS` visible markers of
    positive weight. The other frames cannot be posed (:func:`initial_pose` finds them too, and
    also the frames whose markers are collinear): :func:`gojax.solve` reports them as
    ``TOO_FEW_MARKERS`` without solving them."""
    markers = np.asarray(markers)
    seen = np.all(np.isfinite(markers), axis=-1) & (np.asarray(model.marker_weights) > 0)[None, :]  # [F, M]
    segment = np.asarray(model.marker_segment, int)
    counts = np.zeros((markers.shape[0], model.n_segments), int)
    for s in range(model.n_segments):
        counts[:, s] = np.count_nonzero(seen[:, segment == s], axis=-1)
    return np.all(counts >= MIN_MARKERS, axis=-1)


def _jacobi_eigh3(A):
    """Eigenvalues ``[..., 3]`` and eigenvectors (the columns ``[..., 3, 3]``) of symmetric
    3x3 matrices by cyclic Jacobi rotations (Numerical Recipes' update formulas)."""
    a = {(i, j): A[..., i, j] for i in range(3) for j in range(i, 3)}
    one, zero = jnp.ones_like(a[0, 0]), jnp.zeros_like(a[0, 0])
    V = [[one if i == j else zero for j in range(3)] for i in range(3)]  # V[row][col]

    def get(d, i, j):
        return d[(i, j) if i <= j else (j, i)]

    def sweep(_, state):
        a, V = state
        a = dict(a)
        V = [list(r) for r in V]
        for p, q in ((0, 1), (0, 2), (1, 2)):
            r = 3 - p - q
            apq, app, aqq = get(a, p, q), get(a, p, p), get(a, q, q)
            nz = jnp.abs(apq) > 1e-300 * (jnp.abs(app) + jnp.abs(aqq) + 1e-300)
            theta = (aqq - app) / (2.0 * jnp.where(nz, apq, 1.0))
            t = jnp.where(theta >= 0, 1.0, -1.0) / (jnp.abs(theta) + jnp.sqrt(1.0 + theta * theta))
            t = jnp.where(nz, t, 0.0)
            c = 1.0 / jnp.sqrt(1.0 + t * t)
            s = t * c
            arp, arq = get(a, r, p), get(a, r, q)
            a[(min(p, p), p)] = app - t * apq
            a[(q, q)] = aqq + t * apq
            a[(p, q)] = zero
            a[(min(r, p), max(r, p))] = c * arp - s * arq
            a[(min(r, q), max(r, q))] = s * arp + c * arq
            for i in range(3):
                vp, vq = V[i][p], V[i][q]
                V[i][p] = c * vp - s * vq
                V[i][q] = s * vp + c * vq
        return a, V

    def changes(state):  # another sweep while one moved an eigenvalue or an eigenvector of some matrix
        k, a, V, moved = state
        a2, V2 = sweep(k, (a, V))
        moved = jnp.zeros((), bool)
        for i in range(3):
            moved = moved | jnp.any(a2[i, i] != a[i, i])
            for j in range(3):
                moved = moved | jnp.any(V2[i][j] != V[i][j])
        return k + 1, a2, V2, moved

    # a sweep that moves no eigenvalue and no eigenvector leaves the later ones nothing to move
    # (the off-diagonal entries only shrink): stopping there gives the JACOBI_SWEEPS sweeps'
    # result bit for bit, after 4-5 sweeps on gait data instead of 8
    _, a, V, _ = jax.lax.while_loop(
        lambda state: (state[0] < JACOBI_SWEEPS) & state[3], changes, (0, a, V, jnp.ones((), bool))
    )
    lam = jnp.stack([a[0, 0], a[1, 1], a[2, 2]], axis=-1)
    return lam, jnp.stack([jnp.stack(r, axis=-1) for r in V], axis=-2)


def kabsch_rotation(H: Float[Array, "*b 3 3"]):
    """The proper rotation ``R`` minimising ``sum w |R p - m|^2`` for the centred
    cross-covariance ``H = sum w p m^T``, and the two largest singular values ``[..., 2]``.

    With ``H = U S V^T``, ``R = v1 u1^T + v2 u2^T + (v1 x v2)(u1 x u2)^T`` from the two
    largest singular pairs only: a reflection is never returned, and three markers (a
    rank-2 ``H``) are enough.
    """
    lam, V = _jacobi_eigh3(jnp.swapaxes(H, -1, -2) @ H)
    k = jnp.argmin(lam, axis=-1)[..., None]
    cols = [V[..., :, i] for i in range(3)]
    lams = [lam[..., i : i + 1] for i in range(3)]
    v1 = jnp.where(k == 0, cols[1], cols[0])
    v2 = jnp.where(k == 2, cols[1], cols[2])
    l1 = jnp.where(k == 0, lams[1], lams[0])
    l2 = jnp.where(k == 2, lams[1], lams[2])
    u1 = jnp.einsum("...ij,...j->...i", H, v1)
    u2 = jnp.einsum("...ij,...j->...i", H, v2)
    unit = lambda x: x / jnp.maximum(jnp.linalg.norm(x, axis=-1, keepdims=True), 1e-300)  # noqa: E731
    u1 = unit(u1)
    u2 = unit(u2 - jnp.sum(u2 * u1, -1, keepdims=True) * u1)
    v1 = unit(v1)
    v2 = unit(v2 - jnp.sum(v2 * v1, -1, keepdims=True) * v1)
    outer = lambda a, b: a[..., :, None] * b[..., None, :]  # noqa: E731
    R = outer(v1, u1) + outer(v2, u2) + outer(natural.cross(v1, v2), natural.cross(u1, u2))
    sv = jnp.sqrt(jnp.maximum(jnp.concatenate([l1, l2], axis=-1), 0.0))
    return R, jnp.sort(sv, axis=-1)[..., ::-1]


def initial_pose(model: Model, mom: MarkerMoments):
    """Initial natural coordinates ``[F, S, 12]`` from the marker moments, and whether each
    segment's pose was determined (``[F, S]``: at least 3 markers, not collinear)."""
    B = frames.b_matrix(model.length, model.alpha, model.beta, model.gamma, "uv")  # [S, 3, 3]
    H = jnp.einsum("sij,fsjk->fsik", B, mom.cross_moment)  # sum w (p - pc)(m - mc)^T, p in the B frame
    R, sv = kabsch_rotation(H)
    pc = jnp.einsum("sij,fsj->fsi", B, mom.mean_coords)
    t = mom.measured_mean - jnp.einsum("fsij,fsj->fsi", R, pc)
    determined = (
        (mom.count >= MIN_MARKERS) & (sv[..., 1] > 1e-10 * jnp.maximum(sv[..., 0], 1e-300)) & (sv[..., 1] > 1e-12)
    )
    rot = lambda x: jnp.einsum("fsij,sj->fsi", R, x)  # noqa: E731
    q = natural.assemble(rot(B[:, :, 0]), t, t - rot(B[:, :, 1]), rot(B[:, :, 2]))
    return q, determined


def initial_guess(model: Model, markers: Float[Array, "F M 3"], weights: Float[Array, "F M"]):
    """Per-frame initial natural coordinates ``[F, S, 12]`` and, per frame and segment,
    whether the segment's pose was determined by its visible markers (``[F, S]`` bool).

    ``weights`` must be zero where a marker is missing; missing positions may hold
    any finite value. Compiled (once per model structure and array shapes), so that a call
    outside ``jax.jit`` does not run, and compile, operation by operation.
    """
    check_segments_have_markers(model)
    return _initial_guess(model, markers, weights)


@eqx.filter_jit
def _initial_guess(model: Model, markers, weights):
    m0 = jnp.where(jnp.isfinite(markers), markers, 0.0)
    return initial_pose(model, marker_moments(model, m0, weights))


def check_segments_have_markers(model: Model) -> None:
    """Raise ValueError naming the segments of ``model`` that have no marker."""
    seg = np.asarray(model.marker_segment, dtype=int)
    empty = [model.segment_names[s] for s in range(model.n_segments) if not np.any(seg == s)]
    if empty:
        raise InputError(f"segments {empty} have no markers in the model; each segment needs at least 3")
