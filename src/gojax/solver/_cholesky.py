"""Small symmetric positive-definite systems of every frame at once: the linear algebra of the
fast solver (:class:`gojax.RigidSQP`).

Each frame's systems are tiny (a segment's 6 x 6 block, a joint's few equations, the Schur
system of all the joint equations: 26 for both legs with PPS) and there are hundreds of frames.
LAPACK's batched solve loops over the frames one small matrix at a time; the Cholesky
factorisation here is unrolled over the matrix entries instead, so that every operation runs
across all frames at once (about 3x faster for the Schur systems). Written by hand because no
library JAX can call offers a frame-vectorised factorisation of small matrices that skips the
zero entries of a known sparsity pattern.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = ["UNROLLED_CHOLESKY_MAX", "elimination_order", "schur_pattern", "spd_solve"]

#: Largest system factored by the unrolled (frame-vectorised) sparse Cholesky (the Schur system
#: of both legs with PPS: 26 equations); above it LAPACK's batched solve is used.
UNROLLED_CHOLESKY_MAX = 32


def elimination_order(pattern: np.ndarray) -> np.ndarray:
    """A fill-reducing order of the unknowns of a symmetric system with the structure
    ``pattern`` (``[n, n]`` bool, True where an entry may be nonzero): the reverse of a
    maximum cardinality search (Tarjan & Yannakakis 1984; ties by index). When the
    structure is chordal, as that of joint equations coupled through the segments they
    share is (every segment's equations form a clique, and the segments a tree), the order
    eliminates without fill; otherwise it is a heuristic."""
    n = pattern.shape[0]
    adj = [set(np.flatnonzero(pattern[i])) - {i} for i in range(n)]
    weight = np.zeros(n, int)
    visited: list[int] = []
    left = set(range(n))
    while left:
        i = max(left, key=lambda k: (weight[k], -k))
        visited.append(i)
        left.remove(i)
        for k in adj[i] & left:
            weight[k] += 1
    return np.asarray(visited[::-1], dtype=int)


def schur_pattern(groups) -> np.ndarray:
    """The structure of the Schur system ``J H^-1 J^T`` (``[n, n]`` bool) of joint-equation
    groups given as ``(segments, number of equations)``, in group order: two groups' equations
    are coupled where they share a segment (``H`` is block-diagonal per segment)."""
    return np.block([[np.full((na, nb), bool(set(sa) & set(sb))) for sb, nb in groups] for sa, na in groups])


def spd_solve(
    A: Float[Array, "*b n n"], b: Float[Array, "*b n"], pattern: np.ndarray | None = None, *, columns: bool = False
):
    """Solve SPD systems ``A x = b`` batched over leading axes (``columns=True``: ``b`` is
    ``[*b, n, m]``, ``m`` right-hand sides for one factorisation). Systems of at most
    :data:`UNROLLED_CHOLESKY_MAX` unknowns use a Cholesky unrolled over the matrix entries.
    With ``pattern`` (``[n, n]`` bool, the entries that may be nonzero), the unknowns are
    eliminated in :func:`elimination_order` and the entries of the factor that stay zero
    are skipped (fewer operations to compile and to run). A matrix that is not positive
    definite gives NaN (reported as a non-finite frame)."""
    n = A.shape[-1]
    if n == 0:
        return b
    if n > UNROLLED_CHOLESKY_MAX:
        return jnp.linalg.solve(A, b) if columns else jnp.linalg.solve(A, b[..., None])[..., 0]
    rhs = (lambda i: b[..., i, :]) if columns else (lambda i: b[..., i])  # noqa: E731
    col = (lambda x: x[..., None]) if columns else (lambda x: x)  # noqa: E731
    if pattern is None:
        pattern = np.ones((n, n), bool)
    pattern = np.asarray(pattern, bool) | np.eye(n, dtype=bool)
    p = elimination_order(pattern)
    nz = pattern[np.ix_(p, p)]
    L = [[None] * n for _ in range(n)]  # L[i][j] of the permuted system; None: zero
    for j in range(n):
        s = A[..., p[j], p[j]]
        for k in range(j):
            if L[j][k] is not None:
                s = s - L[j][k] ** 2
        d = jnp.sqrt(jnp.where(s > 0, s, jnp.nan))
        L[j][j] = d
        for i in range(j + 1, n):
            terms = [k for k in range(j) if L[i][k] is not None and L[j][k] is not None]
            if not nz[i, j] and not terms:
                continue
            s = A[..., p[i], p[j]]
            for k in terms:
                s = s - L[i][k] * L[j][k]
            L[i][j] = s / d
    y = []
    for i in range(n):
        s = rhs(p[i])
        for k in range(i):
            if L[i][k] is not None:
                s = s - col(L[i][k]) * y[k]
        y.append(s / col(L[i][i]))
    x = [None] * n
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            if L[k][i] is not None:
                s = s - col(L[k][i]) * x[k]
        x[i] = s / col(L[i][i])
    return jnp.stack([x[i] for i in np.argsort(p)], axis=-2 if columns else -1)
