"""Newton steps of the fast solver (:class:`gojax.RigidSQP`): the curvature of the Lagrangian in
the segments' motion coordinates, and the KKT system of a tree of segments.

Near the solution, each frame's step solves the quadratic programme of the Lagrangian
``L = f + lambda . Phi_J`` in the segment motions ``xi_s = (omega_s, delta_s)`` (rotation about
the marker centroid ``c_s``, translation; rad, m):
``min 1/2 xi^T (H + C) xi + g^T xi  s.t.  Phi_J + J xi = 0``, where ``H`` is the Gauss-Newton
Hessian of the marker term and ``C`` the rest of the Lagrangian's second derivative at
``xi = 0``, with the multipliers of the previous step (:func:`lagrangian_curvature`). With ``C``
the step is Newton's, and converges quadratically instead of linearly.

``C`` has two parts. A rotation moves a point ``x`` (about ``c``) or a direction to
``x + omega x x + 1/2 omega x (omega x x) + ...``, so a force ``a`` acting on it (the gradient
of ``L`` there) contributes ``1/2 (a x^T + x a^T) - (a . x) I`` to the segment's rotation block:
the markers (``a = w (p - m)``) and the natural coordinates ``u, rP, rD, w`` of the joint
constraints (``a = lambda . dPhi/dQ``) give each segment a block of its own. The joint
primitives of degree 2 (:attr:`gojax.JointConstraint.degree`: hinge and universal axes,
ligaments, sphere-on-plane contacts) add their constant Hessian ``H0`` (autodiff, once per
solve), contracted with the multipliers and carried to motion coordinates by the chain rule of
:func:`~gojax.solver._joint_jacobians.to_motion`: blocks of their own and blocks that couple
the two segments of a joint.

The coupled KKT matrix has the structure of the skeleton: segments joined by joints into a
tree (a limb: pelvis, thigh, shank, foot). :func:`tree_kkt_solve` eliminates each segment with
the joint to its parent, from the leaves to the root (each a 6 x 6 and a few-equation positive
definite solve, :func:`~gojax.solver._cholesky.spd_solve`, every frame at once), then
substitutes back: no fill, and the same answer as a dense solve (``tests/test_tree_kkt.py``).
Where large multipliers make ``H + C`` indefinite (the Lagrangian's Hessian need be positive
only on the constraints' null space), :func:`augment` adds ``J^T R J`` to it and ``J^T R Phi``
to the gradient, which leaves the KKT solution as it is and makes the blocks positive definite.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ..geometry import _natural as natural
from ._cholesky import spd_solve
from ._joint_jacobians import to_motion
from ._moments import MarkerMoments

__all__ = ["segment_tree", "lagrangian_curvature", "augment", "tree_kkt_solve", "AUGMENTATION"]

#: The augmentation of a Newton step's Hessian (:func:`augment`), relative to the largest entry
#: of the curvature plus the markers' total weight (1 made some frames' Hessians indefinite, 10
#: none: Codamotion's trial with PSS, 234 frames at their solutions).
AUGMENTATION = 10.0


def segment_tree(group_segments: Sequence[tuple[int, ...]], n_segments: int) -> tuple | None:
    """The elimination order of the segments joined by groups of joint equations touching
    ``group_segments`` (one or two segments each): ``((segment, parent, groups), ...)``, leaves
    first, a root (parent -1) after its tree; each group goes with the deeper of its segments.
    None when a group touches more than two segments or the joints close a loop (the KKT
    system is then not a tree's)."""
    adjacent: dict[int, set[int]] = {s: set() for s in range(n_segments)}
    for segs in group_segments:
        if len(set(segs)) > 2:
            return None
        if len(set(segs)) == 2:
            a, b = sorted(set(segs))
            adjacent[a].add(b)
            adjacent[b].add(a)
    parent = dict.fromkeys(range(n_segments), -2)
    visit: list[int] = []
    for root in range(n_segments):
        if parent[root] != -2:
            continue
        parent[root], queue = -1, [root]
        while queue:
            s = queue.pop(0)
            visit.append(s)
            for t in sorted(adjacent[s]):
                if t == parent[s]:
                    continue
                if parent[t] != -2:
                    return None  # reached twice: a loop
                parent[t] = s
                queue.append(t)
    depth_first = visit[::-1]  # every segment after all of its descendants
    owner = {}
    for k, segs in enumerate(group_segments):
        pair = set(segs)
        owner[k] = next(s for s in depth_first if s in pair)  # the deeper one
    return tuple((s, parent[s], tuple(k for k in owner if owner[k] == s)) for s in depth_first)


def _rotation_curvature(a: Float[Array, "*b 3"], x: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """Second derivative in ``omega`` of ``a . R(omega) x`` at ``omega = 0``."""
    ax = a[..., :, None] * x[..., None, :]
    return 0.5 * (ax + jnp.swapaxes(ax, -1, -2)) - jnp.sum(a * x, -1)[..., None, None] * jnp.eye(3, dtype=a.dtype)


def lagrangian_curvature(
    q: Float[Array, "F S 12"],
    c: Float[Array, "F S 3"],
    moments: MarkerMoments,
    groups: Sequence,
    jacobians: Sequence[Float[Array, "F k t 12"]],
    multipliers: Sequence[Float[Array, "F k"]],
    curved: Bool[Array, " F"],
) -> tuple[Float[Array, "F S 6 6"], dict]:
    """The Lagrangian's second derivative in the motions ``xi`` at ``xi = 0``, less the
    Gauss-Newton Hessian of the markers, of the frames ``curved`` (zero elsewhere): per segment
    ``[F, S, 6, 6]``, and ``{(a, b): [F, 6, 6]}`` the blocks ``d2L / dxi_a dxi_b`` coupling two
    segments (``a != b``). ``groups``: the joint groups (:func:`~gojax.solver.joint_groups`),
    ``jacobians`` their Jacobians in natural coordinates (:func:`natural_jacobian`) and
    ``multipliers`` their multipliers (the previous step's)."""
    F, S = q.shape[:2]
    on = curved.astype(q.dtype)
    u, rP, rD, w = natural.split(q)
    basis = jnp.stack([u, rP - rD, w], axis=-2)  # rows u, v, w
    # the markers: E = sum w (p - m)(p - c)^T from the moments (p - c = B dn)
    E = jnp.einsum("fsji,fsjk,fskl->fsil", basis, moments.coords_moment, basis) - jnp.einsum(
        "fsji,fsjl->fsil", moments.cross_moment, basis
    )
    rot = 0.5 * (E + jnp.swapaxes(E, -1, -2)) - jnp.trace(E, axis1=-2, axis2=-1)[..., None, None] * jnp.eye(3)
    rot = [rot[:, s] for s in range(S)]
    own = [None] * S
    cross: dict = {}
    arms_all = jnp.stack([u, rP - c, rD - c, w], axis=-2)  # [F, S, 4, 3]
    for segs, members in _by_segments(groups).items():  # groups on the same segments together
        idx, t = list(segs), len(segs)
        G = jnp.concatenate([jacobians[k] for k in members], axis=1)
        lam = jnp.concatenate([multipliers[k] for k in members], axis=1) * on[:, None]
        a = _weighted_sum(lam, G).reshape(F, t, 4, 3)
        curv = jnp.sum(_rotation_curvature(a, arms_all[:, idx]), axis=-3)  # [F, t, 3, 3]
        for j, s in enumerate(idx):
            rot[s] = rot[s] + curv[:, j]
        second = [k for k in members if groups[k].H0 is not None]
        if not second:
            continue
        H0 = jnp.concatenate([groups[k].H0 for k in second], axis=0)
        lam2 = jnp.concatenate([multipliers[k] for k in second], axis=1) * on[:, None]
        Hq = _weighted_sum(lam2, jnp.broadcast_to(H0, (F,) + H0.shape))
        # made once: fused into its use, XLA would sum it again for every product it enters
        Hq = jax.lax.optimization_barrier(Hq).reshape(F, 12 * t, t, 12)
        qs, cs = q[:, idx], c[:, idx]
        HD = to_motion(Hq, qs, cs)  # [F, 12t, t, 6]: columns in motion coordinates
        HD = jnp.moveaxis(HD.reshape(F, t, 12, t * 6), 3, 1)  # [F, 6t, t, 12]
        DHD = to_motion(HD, qs, cs).reshape(F, t, 6, t, 6)
        for i, si in enumerate(idx):
            for j, sj in enumerate(idx):
                block = DHD[:, i, :, j, :]
                if si == sj:
                    own[si] = block if own[si] is None else own[si] + block
                else:
                    cross[(si, sj)] = cross[(si, sj)] + block if (si, sj) in cross else block
    zero3 = jnp.zeros((F, 3, 3), q.dtype)
    blocks = []
    for s in range(S):
        r = on[:, None, None] * rot[s]
        padded = jnp.concatenate([jnp.concatenate([r, zero3], -1), jnp.concatenate([zero3, zero3], -1)], -2)
        blocks.append(padded if own[s] is None else own[s] + padded)
    return jnp.stack(blocks, axis=1), cross


def _weighted_sum(weights: Float[Array, "F k"], x: Float[Array, "F k ..."]) -> Float[Array, "F ..."]:
    """``sum_k weights[:, k] x[:, k]``, term by term: a few elementwise products, which XLA's
    CPU backend fuses, where a matrix product with so short a contraction (the few equations of
    a joint) runs slowly (a ``[256, 2] x [2, 576]`` product took about 1 ms)."""
    extra = (1,) * (x.ndim - 2)
    return sum(weights[:, k].reshape((-1,) + extra) * x[:, k] for k in range(x.shape[1]))


def _by_segments(groups) -> dict:
    """``{segments: [group indices]}``: the groups on the same segments, in the same order."""
    out: dict = {}
    for k, g in enumerate(groups):
        out.setdefault(tuple(g.segments), []).append(k)
    return out


def augment(H, cross: dict, g, jacobians, residuals, group_segments, rho: Float[Array, " F"]):
    """The same KKT system with ``H + J^T R J`` and ``g + J^T R Phi`` (``R``: ``rho`` over each
    joint equation's squared Jacobian norm): since ``J xi = -Phi``, the solution is unchanged,
    while ``H`` becomes positive definite where the reduced Hessian is (a Newton step's ``H``
    is indefinite where the joint constraints' curvature, weighted by large multipliers,
    outweighs the markers'). Returns ``(H, cross, g)``."""
    H, cross, g = H, dict(cross), g
    for J, phi, segs in zip(jacobians, residuals, group_segments):
        norm2 = jnp.sum(J**2, axis=(-1, -2))  # [F, k]
        r = rho[:, None] / jnp.where(norm2 > 0, norm2, 1.0)
        for i, si in enumerate(segs):
            Ji = J[:, :, i]
            g = g.at[:, si].add(_weighted_sum(r * phi, Ji))
            for j, sj in enumerate(segs):
                block = _weighted_sum(r, Ji[..., :, None] * J[:, :, j][..., None, :])
                if si == sj:
                    H = H.at[:, si].add(block)
                else:
                    cross[(si, sj)] = cross[(si, sj)] + block if (si, sj) in cross else block
    return H, cross, g


def tree_kkt_solve(
    H: Float[Array, "F S 6 6"],
    cross: dict,
    g: Float[Array, "F S 6"],
    jacobians: Sequence[Float[Array, "F k t 6"]],
    residuals: Sequence[Float[Array, "F k"]],
    group_segments: Sequence[tuple[int, ...]],
    tree: tuple,
) -> tuple[Float[Array, "F S 6"], list]:
    """The step ``xi`` and multipliers of ``H xi + C xi + g + J^T lambda = 0``,
    ``J xi + Phi = 0`` for every frame: ``H`` the segments' own blocks, ``cross`` the blocks
    coupling two segments (``{(a, b): [F, 6, 6]}``), ``jacobians`` (in motion coordinates) and
    ``residuals`` of the joint groups touching ``group_segments``, ``tree`` their
    :func:`segment_tree`. Returns ``xi [F, S, 6]`` and the multipliers of each group. A frame
    whose eliminated blocks are not positive definite gets NaN."""
    F, S = g.shape[:2]
    Hs, gs = [H[:, s] for s in range(S)], [g[:, s] for s in range(S)]
    kept, lam = {}, [None] * len(jacobians)
    for s, p, gids in tree:
        zero = jnp.zeros((F, 0, 6), g.dtype)
        Js = jnp.concatenate([jacobians[k][:, :, list(group_segments[k]).index(s)] for k in gids] or [zero], 1)
        Jp = jnp.concatenate(
            [
                jacobians[k][:, :, list(group_segments[k]).index(p)]
                if p in group_segments[k]
                else jnp.zeros_like(jacobians[k][:, :, 0])
                for k in gids
            ]
            or [zero],
            1,
        )
        phi = jnp.concatenate([residuals[k] for k in gids] or [jnp.zeros((F, 0), g.dtype)], 1)
        Csp = cross.get((s, p)) if p >= 0 else None
        cols = [gs[s][..., None]] + ([Csp] if Csp is not None else []) + [jnp.swapaxes(Js, 1, 2)]
        X = spd_solve(Hs[s], jnp.concatenate(cols, -1), columns=True)
        n_c = 6 if Csp is not None else 0
        Ag, AC, AJ = X[..., 0], X[..., 1 : 1 + n_c], X[..., 1 + n_c :]
        S_ = jnp.einsum("fki,fil->fkl", Js, AJ)
        r = phi - jnp.einsum("fki,fi->fk", Js, Ag)
        if p < 0:
            lam_s = spd_solve(S_, r)
            kept[s] = (Ag, AC, AJ, lam_s, None)
            continue
        T = Jp - (jnp.einsum("fki,fij->fkj", Js, AC) if n_c else 0.0)
        Y = spd_solve(S_, jnp.concatenate([r[..., None], T], -1), columns=True)
        Hs[p] = Hs[p] + sum(T[:, k, :, None] * Y[:, k, None, 1:] for k in range(T.shape[1]))  # T^T Y
        gs[p] = gs[p] + _weighted_sum(Y[..., 0], T)
        if n_c:
            Cps = cross[(p, s)]
            Hs[p] = Hs[p] - jnp.einsum("fij,fjk->fik", Cps, AC)
            gs[p] = gs[p] - jnp.einsum("fij,fj->fi", Cps, Ag)
        kept[s] = (Ag, AC, AJ, Y[..., 0], Y[..., 1:])
    xi = [None] * S
    for s, p, gids in reversed(tree):
        Ag, AC, AJ, y0, Y1 = kept[s]
        lam_s = y0 if p < 0 else y0 + jnp.einsum("fkj,fj->fk", Y1, xi[p])
        x = Ag + _weighted_sum(lam_s, jnp.swapaxes(AJ, 1, 2))
        if p >= 0 and AC.shape[-1]:
            x = x + jnp.einsum("fij,fj->fi", AC, xi[p])
        xi[s] = -x
        offsets = np.cumsum([0] + [jacobians[k].shape[1] for k in gids])
        for k, a, b in zip(gids, offsets[:-1], offsets[1:]):
            lam[k] = lam_s[:, a:b]
    return jnp.stack(xi, axis=1), lam
