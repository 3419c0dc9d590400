"""The fast path of :func:`gojax.solve`: Gauss-Newton SQP on the rigid-segment manifold.

The problem is the one of :mod:`gojax.solver` — per frame, minimise
``f(Q) = 1/2 sum_j w_j |m_j - N(n_j) Q_seg(j)|^2`` subject to the rigid-body and the joint
constraints ``Phi(Q) = 0`` — but solved with its structure in view:

* **Rigid-body constraints are kept exactly.** Every step moves each segment rigidly:
  a rotation ``omega`` about the centroid ``c_s`` of its visible markers and a
  translation ``delta`` of that centroid, ``xi_s = (omega, delta)`` (rad, m). The six
  rigid-body constraints of a segment then hold at every iterate (to rounding), so only
  the joint constraints ``Phi_J`` (13 for PPS, not 37) enter the linear algebra.
* **The marker Hessian is constant and block-diagonal.** In these coordinates the
  Gauss-Newton Hessian of ``f`` is, per segment, ``diag(I_c, W I_3)``: the weighted
  inertia tensor of the markers about ``c_s`` and their total weight. Both come from
  per-frame marker moments computed once before the loop (``W``, the mean natural
  coordinates, and two 3x3 second moments), so no marker is touched inside the loop.
* **One constrained Gauss-Newton step per iteration, all frames in lock-step.** The
  quadratic programme ``min 1/2 xi^T H xi + g^T xi  s.t.  Phi_J + J xi = 0`` is solved
  by its Schur complement ``(J H^-1 J^T) lambda = Phi_J - J H^-1 g``, a small
  symmetric positive-definite system per frame, factored by a Cholesky unrolled over the
  matrix entries so that it vectorises across frames. Joint equations couple only through
  the segments they share, so the system is sparse; it is eliminated leaves first (a chain
  or a tree of joints: no fill) and the factor's zero entries are skipped. ``J`` comes from autodiff of each group of joint-constraint
  primitives with respect to the natural coordinates of the segments it touches, then
  the chain rule to their motions. Every built-in primitive is a polynomial of degree 1
  or 2 in ``Q`` (:attr:`~gojax.JointConstraint.degree`), so its Jacobian is ``J0 + H0 Q``
  with ``J0`` and the constant Hessian ``H0`` taken by autodiff once per solve; a new
  primitive that declares no degree is differentiated (reverse mode) at every iterate.
  Either way a new mechanism needs no derivative written by hand.
* **No per-frame while loop.** All frames of a block (:attr:`~gojax.RigidSQP.chunk_frames`, 32
  on a CPU) take the same iteration; a block's loop stops when every frame of it has converged
  (or ``max_steps``); a converged frame is frozen, and a frame without markers takes no step.

Gauss-Newton SQP drops the curvature of the constraints weighted by their multipliers,
so it converges linearly near the solution (a factor of about 50-100 per step on gait
data) instead of quadratically; six or seven steps reach ``|Phi| ~ 1e-15`` and steps
below 1e-8. It converges to the same point as Newton on the KKT conditions
(``tests/test_sqp.py`` checks this to 1e-9 on every joint model). Where the multipliers are
large, the rate is poor (0.7-0.8 per step on Codamotion's trial with PSS): with
:attr:`~gojax.RigidSQP.newton_below`, the steps take the neglected curvature
(:mod:`gojax.solver._tree_kkt`) and converge quadratically; the default fallback re-solves the
frames left over so.

The loop is optimistix's: :class:`_LockStepSQP` is an :class:`optimistix.AbstractRootFinder`
whose state is every frame's progress and whose step is the one above, so
:func:`optimistix.root_find` carries the iteration (measured on 1000 PPS and SSS frames:
the same q to the last bit and the same time, 31.8 against 31.4 ms and 17.4 against
16.9 ms, as the ``lax.while_loop`` it replaced). What optimistix does not have is the
linear algebra: it has no equality-constrained least-squares solver that could be told
this block structure, and a generic dense solve of the 85 x 85 KKT matrix per frame made
the per-frame optimistix path take 0.6 s per 1000 frames. The optimistix KKT-Newton and
augmented-Lagrangian solvers stay as the fallback for the frames this path does not
converge on (redundant constraints, bad starts).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ..geometry import _frames as frames
from ..geometry import _natural as natural
from ..model._model import Model
from ._cholesky import schur_pattern, spd_solve
from ._joint_jacobians import group_jacobians, joint_groups, joint_residuals, natural_jacobian, to_motion
from ._moments import MarkerMoments, marker_moments
from ._tree_kkt import AUGMENTATION, augment, lagrangian_curvature, segment_tree, tree_kkt_solve

__all__ = [
    "solve_sqp",
    "project_to_rigid",
    "full_multipliers",
    "marker_gradient_hessian",
    "natural_marker_gradient",
    "constraint_violation",
]

# --------------------------------------------------------------------------- small vector algebra


def _rotate(omega, x):
    """``exp([omega]x) x`` by Rodrigues' formula (series near zero)."""
    th2 = jnp.sum(omega**2, axis=-1, keepdims=True)
    small = th2 < 1e-12
    safe = jnp.where(small, 1.0, th2)
    th = jnp.sqrt(safe)
    a = jnp.where(small, 1.0 - th2 / 6.0, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / safe)
    ox = natural.cross(omega, x)
    return x + a * ox + b * natural.cross(omega, ox)


def _basis(q):
    u, rP, rD, w = natural.split(q)
    return u, rP - rD, w


def _centroid(q, n_bar):
    u, v, w = _basis(q)
    return q[..., 3:6] + n_bar[..., 0:1] * u + n_bar[..., 1:2] * v + n_bar[..., 2:3] * w


def _move(q, xi, c):
    """Rigid motion of segments ``q`` by ``xi = (omega, delta)``: rotation about ``c``
    then translation by ``delta`` (exact on the manifold)."""
    u, rP, rD, w = natural.split(q)
    om, d = xi[..., :3], xi[..., 3:]
    ru, rp, rd, rw = jnp.unstack(_rotate(om[..., None, :], jnp.stack([u, rP - c, rD - c, w], axis=-2)), axis=-2)
    return natural.assemble(ru, c + d + rp, c + d + rd, rw)


def _inverse_sym3(A):
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 1], A[..., 1, 2], A[..., 2, 2]
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * c00 + b * c01 + c * c02
    adj = jnp.stack(
        [jnp.stack([c00, c01, c02], -1), jnp.stack([c01, c11, c12], -1), jnp.stack([c02, c12, c22], -1)], -2
    )
    return adj / det[..., None, None]


# --------------------------------------------------------------------------- joint constraints in motion coordinates


def marker_gradient_hessian(q: Float[Array, "F S 12"], mom: MarkerMoments):
    """Gradient ``g [F, S, 6]`` of the marker objective with respect to the segment
    motions ``xi = (omega, delta)`` about the marker centroids ``c [F, S, 3]``, and its
    Gauss-Newton Hessian, block-diagonal per segment: ``diag(I_c, W I_3)`` with the
    weighted inertia tensor ``I_c [F, S, 3, 3]`` of the markers about ``c``.

    ``g_delta = W (c - m_bar)`` and ``g_omega = -sum_j b_j x P_j`` (``b_j``: u, v, w),
    from the moments alone. Returns ``(g, I_c, W, c)``.
    """
    W = mom.weight
    c = _centroid(q, mom.mean_coords)
    u, v, w = _basis(q)
    basis = jnp.stack([u, v, w], axis=-2)  # [F, S, j, 3]: rows u, v, w
    g_d = W[..., None] * (c - mom.measured_mean)
    g_w = -jnp.sum(natural.cross(basis, mom.cross_moment), axis=-2)
    T = jnp.einsum("fsji,fsjk,fskl->fsil", basis, mom.coords_moment, basis)  # sum w d d^T
    inertia = jnp.trace(T, axis1=-2, axis2=-1)[..., None, None] * jnp.eye(3, dtype=q.dtype) - T
    return jnp.concatenate([g_w, g_d], -1), inertia, W, c


def _step(model: Model, q, mom: MarkerMoments, max_step: float = 0.05, groups=None, lam=None, curved=None):
    """One SQP step for every frame: returns the moved ``q``, the step ``xi [F, S, 6]`` and
    the joint multipliers (model order). Gauss-Newton; with ``lam`` (the joint multipliers of
    the previous step, model order) and ``curved`` (``[F]`` bool), Newton's step on the frames
    ``curved``: the Lagrangian's curvature added to the Hessian
    (:func:`~gojax.solver._tree_kkt.lagrangian_curvature`), which couples the segments of a
    joint, and the KKT system solved by eliminating the segments from the leaves of the tree
    the joints make (:func:`~gojax.solver._tree_kkt.tree_kkt_solve`; a model whose joints make
    no tree takes Gauss-Newton's step). Gauss-Newton's step solves the Schur complement below.

    The Schur complement ``J H^-1 J^T`` is assembled block by block, each block summing
    over the segments two groups of equations share, so that no product runs over the
    segments an equation does not touch. A step that would move a segment by more than
    ``max_step`` (rad or m) is shortened to that length: a parallel mechanism started a few
    millimetres off its constraints is otherwise thrown onto another assembly branch in
    some frames (seen on OpenSim subject01 with PPS)."""
    F, S = q.shape[:2]
    g, inertia, W, c = marker_gradient_hessian(q, mom)
    inertia_inv = _inverse_sym3(inertia)
    Winv = 1.0 / W

    def h_inv(x, segs):  # H^-1 x for x [F, ..., t, 6] of the t segments segs, all at once
        idx = np.asarray(segs)
        extra = x.ndim - 3
        Ii = inertia_inv[:, idx].reshape((F,) + (1,) * extra + (len(segs), 3, 3))
        wi = Winv[:, idx].reshape((F,) + (1,) * extra + (len(segs), 1))
        return jnp.concatenate([jnp.sum(Ii * x[..., None, :3], -1), x[..., 3:] * wi], -1)

    groups = joint_groups(model) if groups is None else groups
    tree = segment_tree([gr.segments for gr in groups], S) if groups and curved is not None else None
    if tree is not None:
        xi, lam_groups = _tree_step(q, mom, groups, tree, g, inertia, W, c, lam, curved)
        xi = _shorten(xi, max_step)
        rows = np.concatenate([gr.rows for gr in groups])
        return _move(q, xi, c), xi, jnp.concatenate(lam_groups, axis=1)[:, np.argsort(rows)]
    Hg = h_inv(g, range(S))  # [F, S, 6]
    groups = group_jacobians(model, q, c, groups)
    if not groups:
        xi = -Hg
        return _move(q, xi, c), xi, jnp.zeros((F, 0), q.dtype)
    HJ = [h_inv(J, segs) for _, J, segs, _ in groups]  # [F, k, t, 6] each
    rhs = jnp.concatenate(
        [phi - sum(jnp.sum(J[:, :, j] * Hg[:, None, s], -1) for j, s in enumerate(segs)) for phi, J, segs, _ in groups],
        axis=1,
    )
    block_rows = []
    for pa, Ja, sa, _ in groups:
        row = []
        for b, (pb, _Jb, sb, _) in enumerate(groups):
            shared = [s for s in sa if s in sb]
            if shared:  # elementwise products summed (XLA fuses them; a 2x6 by 6x2 dot is a kernel of its own)
                ia, ib = [sa.index(s) for s in shared], [sb.index(s) for s in shared]
                row.append(jnp.sum(Ja[:, :, None, ia] * HJ[b][:, None, :, ib], axis=(-2, -1)))
            else:
                row.append(jnp.zeros((F, pa.shape[1], pb.shape[1]), q.dtype))
        block_rows.append(jnp.concatenate(row, axis=2))
    pattern = schur_pattern([(segs, p.shape[1]) for p, _, segs, _ in groups])
    lam = spd_solve(jnp.concatenate(block_rows, axis=1), rhs, pattern)  # group order
    offsets = np.cumsum([0] + [p.shape[1] for p, _, _, _ in groups])
    corr = [jnp.zeros((F, 6), q.dtype) for _ in range(S)]
    for k, (_, _J, segs, _) in enumerate(groups):
        lk = lam[:, offsets[k] : offsets[k + 1]]
        for j, s in enumerate(segs):
            corr[s] = corr[s] + jnp.sum(HJ[k][:, :, j] * lk[..., None], axis=1)
    xi = _shorten(-(Hg + jnp.stack(corr, axis=1)), max_step)
    inverse = np.argsort(np.concatenate([rows for _, _, _, rows in groups]))
    return _move(q, xi, c), xi, lam[:, inverse]


def _shorten(xi, max_step: float):
    """``xi`` scaled, per frame, so that no segment rotates or moves by more than ``max_step``."""
    return xi * jnp.minimum(1.0, max_step / jnp.maximum(jnp.max(jnp.abs(xi), axis=(-1, -2), keepdims=True), 1e-300))


def _tree_step(q, mom, groups, tree, g, inertia, W, c, lam, curved):
    """The step ``xi`` and the groups' multipliers of a model whose joints join its segments
    into a tree (:func:`_step`): Newton's on the frames ``curved``, Gauss-Newton's on the others."""
    F, S = q.shape[:2]
    natural_parts = [natural_jacobian(gr, q) for gr in groups]
    residuals = [phi for phi, _ in natural_parts]
    segments = [gr.segments for gr in groups]
    jacobians = [to_motion(G, q[:, list(segs)], c[:, list(segs)]) for segs, (_, G) in zip(segments, natural_parts)]
    H = jnp.zeros((F, S, 6, 6), q.dtype).at[..., :3, :3].set(inertia)
    H = H.at[..., 3:, 3:].set(W[..., None, None] * jnp.eye(3, dtype=q.dtype))
    multipliers = [lam[:, np.asarray(gr.rows)] for gr in groups]
    own, cross = lagrangian_curvature(q, c, mom, groups, [G for _, G in natural_parts], multipliers, curved)
    scale = jnp.max(jnp.abs(own), axis=(1, 2, 3)) + jnp.max(W, axis=1)
    H, cross, g = augment(
        H + own, cross, g, jacobians, residuals, segments, AUGMENTATION * scale * curved.astype(q.dtype)
    )
    return tree_kkt_solve(H, cross, g, jacobians, residuals, segments, tree)


def constraint_violation(model: Model, q: Float[Array, "F S 12"], groups=None) -> Float[Array, " F"]:
    """``max |Phi|`` of every frame over the rigid-body and the joint constraints (units
    mixed as in :func:`gojax.constraints`; ``groups``: :func:`~gojax.solver.joint_groups`
    of ``model``, made unless given)."""
    rigid = natural.rigid_body_constraints(q, model.length, model.alpha, model.beta, model.gamma)
    joint = joint_residuals(joint_groups(model, derivatives=False) if groups is None else groups, q)
    return jnp.maximum(jnp.max(jnp.abs(rigid), axis=(-1, -2)), jnp.max(jnp.abs(joint), axis=-1, initial=0.0))


def project_to_rigid(model: Model, q: Float[Array, "F S 12"]) -> Float[Array, "F S 12"]:
    """The rigid segment of the model's shape nearest in orientation to ``q``: ``u``
    and the ``u``-``v`` plane of ``q`` are kept, ``rP`` is kept, and ``v``, ``w`` and
    ``rD`` are rebuilt from the model's ``B`` matrix. Exact on an already rigid ``q``."""
    B = frames.b_matrix(model.length, model.alpha, model.beta, model.gamma, "uv")  # [S, 3, 3]
    u, v, _ = _basis(q)
    X = u / jnp.linalg.norm(u, axis=-1, keepdims=True)
    y = v - jnp.sum(v * X, -1, keepdims=True) * X
    Y = y / jnp.linalg.norm(y, axis=-1, keepdims=True)
    Z = natural.cross(X, Y)
    R = jnp.stack([X, Y, Z], axis=-1)  # columns
    rot = lambda x: jnp.einsum("fsij,sj->fsi", R, x)  # noqa: E731
    rP = q[..., 3:6]
    return natural.assemble(rot(B[:, :, 0]), rP, rP - rot(B[:, :, 1]), rot(B[:, :, 2]))


def natural_marker_gradient(q: Float[Array, "F S 12"], mom: MarkerMoments) -> Float[Array, "F S 12"]:
    """Gradient of the marker objective ``f = 1/2 sum_j w_j |N(n_j) Q - m_j|^2`` with respect
    to each segment's natural coordinates ``(u, rP, rD, w)`` (``[F, S, 12]``; m^2 per unit of
    ``u`` and ``w``, m per metre of ``rP`` and ``rD``, as ``f`` is in weighted m^2), from the
    moments alone: with ``r_j = N(n_j) Q - m_j``, ``sum w r = W (c - m_bar)`` (``c``: the
    marker centroid) and ``sum w n r^T = n_bar (sum w r)^T + M B^T - P`` (``M``, ``P``: the
    moments' ``coords_moment`` and ``cross_moment``; ``B^T``: rows ``u, v, w``), so that
    ``df/du = (sum w n r^T)_1``, ``df/drP = sum w r + (sum w n r^T)_2``, ``df/drD = -(sum w n
    r^T)_2`` and ``df/dw = (sum w n r^T)_3``."""
    W = mom.weight
    c = _centroid(q, mom.mean_coords)
    r_sum = W[..., None] * (c - mom.measured_mean)  # [F, S, 3]
    MB = sum(mom.coords_moment[..., :, j, None] * b[..., None, :] for j, b in enumerate(_basis(q)))  # M B^T
    nr = mom.mean_coords[..., :, None] * r_sum[..., None, :] + MB - mom.cross_moment  # sum w n r^T [F, S, 3, 3]
    return jnp.concatenate([nr[..., 0, :], r_sum + nr[..., 1, :], -nr[..., 1, :], nr[..., 2, :]], axis=-1)


def full_multipliers(
    model: Model, q, lam_joint, markers, weights, groups=None, moments: MarkerMoments | None = None
) -> Float[Array, "F C"]:
    """Multipliers of every constraint (rigid-body ones first, as in
    ``model.constraint_names``), from the joint ones: the rigid multipliers of each
    segment solve ``K_r K_r^T lam_r = -K_r grad_Q (f + lam_J . Phi_J)`` (least squares
    on the stationarity of the Lagrangian, exact at a KKT point). The marker term of the
    gradient comes from the marker moments (:func:`natural_marker_gradient`; ``moments``:
    :func:`~gojax.solver.marker_moments` of ``markers`` and ``weights``, made unless given),
    the joint term from the groups' Jacobians (:func:`~gojax.solver.natural_jacobian`;
    ``groups``: :func:`~gojax.solver.joint_groups` of ``model``, made unless given). The
    products over the 6 rigid-body equations and 12 coordinates are elementwise sums: as
    batched matrix products, the 6 x 12 by 12 x 6 product of every frame and segment took a
    third of a millisecond per 256 frames."""
    F, S = q.shape[:2]
    mom = marker_moments(model, markers, weights) if moments is None else moments
    gamma = list(jnp.unstack(natural_marker_gradient(q, mom), axis=1))  # [F, 12] per segment
    for g in joint_groups(model) if groups is None else groups:
        _, G = natural_jacobian(g, q)  # [F, k, t, 12]
        term = jnp.sum(lam_joint[:, np.asarray(g.rows), None, None] * G, axis=1)  # [F, t, 12]
        for j, s in enumerate(g.segments):
            gamma[s] = gamma[s] + term[:, j]
    gamma = jnp.stack(gamma, axis=1)
    rigid = jax.jacrev(natural.rigid_body_constraints)  # one segment: [6, 12]
    Kr = jax.vmap(jax.vmap(rigid), in_axes=(0, None, None, None, None))(
        q, model.length, model.alpha, model.beta, model.gamma
    )  # [F, S, 6, 12]
    A = jnp.sum(Kr[..., :, None, :] * Kr[..., None, :, :], axis=-1)
    lam_r = spd_solve(A, -jnp.sum(Kr * gamma[..., None, :], axis=-1))
    return jnp.concatenate([lam_r.reshape(F, 6 * S), lam_joint], axis=-1)


@functools.cache
def _lock_step_sqp() -> type:
    """The class :class:`_LockStepSQP`, defined on first use: importing optimistix takes a third
    of a second, which a process that loads the solver's traced program from the program cache
    (:func:`gojax.solver.run_program`) never needs."""
    import optimistix as optx

    class _LockStepSQP(optx.AbstractRootFinder):
        """The rigid-segment Gauss-Newton SQP as an optimistix solver: :func:`optimistix.root_find`
        runs the loop (its while loop, step count and termination), each ``step`` moves every
        frame not yet done by :func:`_step`. The state is per frame: joint multipliers, done
        (last step <= ``step_tol``, or non-finite), non-finite, steps taken. The loop ends
        when every frame is done or after ``max_steps``. ``fn`` is unused (the problem is in
        ``args = (model, moments, joint groups, frames to solve)``: a frame not to solve is done
        from the start, and a block of such frames takes no step); derivatives of the solution come from
        :func:`gojax.solver.implicit_solution`, not from optimistix."""

        n_joint: int = eqx.field(static=True)
        max_step: float = eqx.field(static=True)
        step_tol: float = eqx.field(static=True)
        newton_below: float = eqx.field(static=True, default=0.0)
        rtol: float = eqx.field(static=True, default=0.0)
        atol: float = eqx.field(static=True, default=0.0)
        norm: Callable = eqx.field(static=True, default=optx.max_norm)

        def init(self, fn, y, args, options, f_struct, aux_struct, tags):
            F = y.shape[0]
            return (
                jnp.zeros((F, self.n_joint), y.dtype),
                ~args[3],
                jnp.zeros(F, bool),
                jnp.zeros(F, jnp.int32),
                jnp.full(F, jnp.inf, y.dtype),
            )

        def step(self, fn, y, args, options, state, tags):
            model, mom, groups, _ = args
            lam, done, nonfinite, steps, last = state
            curved = last < self.newton_below if self.newton_below > 0 else None
            q_new, xi, lam_new = _step(model, y, mom, self.max_step, groups, lam, curved)
            finite = jnp.all(jnp.isfinite(q_new), axis=(-1, -2)) & jnp.all(jnp.isfinite(lam_new), axis=-1)
            # a frame is done once its step is negligible, or once it fails. The step closes
            # the linearised joints exactly, so the residual left is of the order of the step
            # squared (1e-14 for a 1e-7 step); it is checked after the loop. A Newton step that
            # fails (a curvature that is not positive definite) is not a failure: the frame's
            # next step is Gauss-Newton's.
            size = jnp.max(jnp.abs(xi), axis=(-1, -2))
            active = ~done
            update = active & finite
            retry = active & ~finite & (curved if curved is not None else False)
            failed = active & ~finite & ~retry
            q = jnp.where(update[:, None, None], q_new, y)
            lam = jnp.where(update[:, None], lam_new, lam)
            last = jnp.where(update, size, jnp.where(retry, jnp.inf, last))
            done = done | (update & (size <= self.step_tol)) | failed
            state = (lam, done, nonfinite | failed, steps + active.astype(steps.dtype), last)
            return q, state, None

        def terminate(self, fn, y, args, options, state, tags):
            return jnp.all(state[1]), optx.RESULTS.successful

        def postprocess(self, fn, y, aux, args, options, state, tags, result):
            return y, aux, {}

    return _LockStepSQP


#: :attr:`~gojax.RigidSQP.chunk_frames` "auto" on a CPU
CPU_BLOCK_FRAMES = 32


def block_frames(chunk_frames: int | str | None) -> int | None:
    """The frames per block of :func:`solve_sqp` for :attr:`~gojax.RigidSQP.chunk_frames`:
    "auto" is :data:`CPU_BLOCK_FRAMES` when JAX's default backend is the CPU, else None (one
    block)."""
    if chunk_frames == "auto":
        return CPU_BLOCK_FRAMES if jax.default_backend() == "cpu" else None
    return chunk_frames


def solve_sqp(
    model: Model,
    q0: Float[Array, "F S 12"],
    markers: Float[Array, "F M 3"],
    weights: Float[Array, "F M"],
    *,
    constraint_tol: float,
    step_tol: float,
    max_steps: int,
    chunk_frames: int | str | None = None,
    max_step: float = 0.05,
    newton_below: float = 0.0,
    moments: MarkerMoments | None = None,
    multipliers: bool = True,
    active: Bool[Array, " F"] | None = None,
):
    """Solve every frame from ``q0`` (projected onto the rigid manifold first).

    With ``chunk_frames`` (:func:`block_frames`), the iterations run ``chunk_frames`` frames at
    a time (``lax.map``), each block until its own frames are done: a converged frame waits
    only for the slowest of its block, and the time grows linearly with the number of frames.
    The constraint check and the multipliers then take all frames at once.

    ``active`` (``[F]`` bool; None: every frame): the frames to solve. The others (frames
    without markers, padding) take no step, cost nothing in a block of their own, and are
    returned as ``q0`` projected, with code 1 and 0 steps.

    Returns ``(q, multipliers [F, C], code, steps)`` with codes 0 (converged: last step
    ``<= step_tol`` in m and rad, then every constraint ``<= constraint_tol``),
    1 (not converged within ``max_steps``), 2 (non-finite). ``weights`` are zero for
    missing markers; every frame must have at least 3 weighted markers per segment.
    ``moments``: :func:`~gojax.solver.marker_moments` of ``markers`` and ``weights``, when
    the caller has them already. ``multipliers=False`` returns zeros for the multipliers
    (for a start that only needs ``q``, which then skips their least-squares solve).
    """
    from ._results import NONFINITE, NOT_CONVERGED, SUCCESS

    F = q0.shape[0]
    mom = marker_moments(model, markers, weights) if moments is None else moments
    act = jnp.ones(F, bool) if active is None else active
    q = project_to_rigid(model, q0)
    groups = joint_groups(model)  # constant Jacobian parts, once outside the loop
    iterate = functools.partial(
        _iterate, model, groups, max_steps=max_steps, max_step=max_step, step_tol=step_tol, newton_below=newton_below
    )
    chunk_frames = block_frames(chunk_frames)
    if chunk_frames is not None and F > chunk_frames:  # blocks of frames: only the loop in each
        n = -(-F // chunk_frames)
        pad = n * chunk_frames - F

        def blocks(x):
            x = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad,) + x.shape[1:])]) if pad else x
            return x.reshape((n, chunk_frames) + x.shape[1:])

        act_blocks = jnp.concatenate([act, jnp.zeros(pad, bool)]).reshape(n, chunk_frames)  # padding: not solved
        out = jax.lax.map(lambda a: iterate(*a), (blocks(q), jax.tree_util.tree_map(blocks, mom), act_blocks))
        q, lam, done, nonfinite, steps = (x.reshape((n * chunk_frames,) + x.shape[2:])[:F] for x in out)
    else:
        q, lam, done, nonfinite, steps = iterate(q, mom, act)
    ok = done & ~nonfinite & (constraint_violation(model, q, groups) <= constraint_tol) & act
    code = jnp.where(ok, SUCCESS, jnp.where(nonfinite, NONFINITE, NOT_CONVERGED))
    if multipliers:
        lam_full = full_multipliers(model, q, lam, markers, weights, groups, mom)
    else:
        lam_full = jnp.zeros((q.shape[0], model.n_constraints), q.dtype)
    return q, lam_full, code.astype(jnp.int32), steps


def _iterate(model, groups, q, mom, active, *, max_steps, max_step, step_tol, newton_below):
    """The lock-step loop of :func:`solve_sqp` on the frames of ``q`` (on the rigid manifold):
    ``(q, joint multipliers, done, non-finite, steps)`` per frame."""
    import optimistix as optx

    n_joint = sum(j.n_equations for j in model.joints)
    sol = optx.root_find(
        lambda y, args: y,  # the loop's state is q; the step below is the method (see _LockStepSQP)
        _lock_step_sqp()(n_joint=n_joint, max_step=max_step, step_tol=step_tol, newton_below=newton_below),
        q,
        args=(model, mom, groups, active),
        max_steps=max_steps,
        throw=False,
        adjoint=optx.ImplicitAdjoint(),
    )
    lam, done, nonfinite, steps, _ = sol.state
    return sol.value, lam, done, nonfinite, steps
