"""Newton steps of the fast solver (``gojax.solver._tree_kkt``): the tree-structured KKT solve
against numpy's dense solve, the Lagrangian's curvature against ``jax.hessian`` of the
Lagrangian itself, and Newton-stepped solves against Gauss-Newton ones."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gojax as gj
from gojax.solver import _sqp
from gojax.solver._joint_jacobians import joint_groups, natural_jacobian
from gojax.solver._moments import marker_moments
from gojax.solver._tree_kkt import AUGMENTATION, augment, lagrangian_curvature, segment_tree, tree_kkt_solve


def test_segment_tree_orders_leaves_first_and_refuses_what_is_not_a_tree():
    tree = segment_tree([(0, 1), (1, 2), (2, 3), (1, 2)], 4)
    order = [s for s, _, _ in tree]
    parent = {s: p for s, p, _ in tree}
    assert parent == {0: -1, 1: 0, 2: 1, 3: 2}
    assert all(order.index(s) < order.index(p) for s, p in parent.items() if p >= 0)
    assert sorted(k for _, _, ks in tree for k in ks) == [0, 1, 2, 3]  # every group once
    assert segment_tree([(0, 1), (1, 2), (2, 0)], 3) is None  # a loop
    assert segment_tree([(0, 1, 2)], 3) is None  # a group on three segments


def _random_tree_system(rng, F, edges, S, sizes, self_groups=()):
    """A positive definite block-structured H (coupled along ``edges``), Jacobians and
    residuals of groups on ``edges`` and on single segments ``self_groups``."""
    B = np.zeros((F, 6 * S, 6 * S))
    for s in range(S):
        B[:, 6 * s : 6 * s + 6, 6 * s : 6 * s + 6] = rng.normal(size=(F, 6, 6)) + 3 * np.eye(6)
    for a, b in edges:  # B block-bidiagonal along the tree: B^T B couples only a joint's segments
        B[:, 6 * b : 6 * b + 6, 6 * a : 6 * a + 6] = 0.5 * rng.normal(size=(F, 6, 6))
    H = np.einsum("fki,fkj->fij", B, B)
    groups = [((a, b), k) for (a, b), k in zip(edges, sizes)] + [((s,), 2) for s in self_groups]
    jac = [rng.normal(size=(F, k, len(segs), 6)) for segs, k in groups]
    phi = [rng.normal(size=(F, k)) for _, k in groups]
    g = rng.normal(size=(F, S, 6))
    return H, groups, jac, phi, g


@pytest.mark.parametrize(
    "edges, S, selfs",
    [
        ([(0, 1), (1, 2), (2, 3)], 4, ()),  # a limb
        ([(0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (5, 6)], 7, (3,)),  # both limbs, a group on one segment
    ],
)
def test_tree_kkt_solve_gives_the_dense_solution(edges, S, selfs):
    rng = np.random.default_rng(3)
    F = 5
    H, groups, jac, phi, g = _random_tree_system(rng, F, edges, S, [3, 5, 4, 3, 5, 4][: len(edges)], selfs)
    own = np.stack([H[:, 6 * s : 6 * s + 6, 6 * s : 6 * s + 6] for s in range(S)], axis=1)
    cross = {
        (a, b): jnp.asarray(H[:, 6 * a : 6 * a + 6, 6 * b : 6 * b + 6]) for x, y in edges for a, b in ((x, y), (y, x))
    }
    segs = [s for s, _ in groups]
    tree = segment_tree(segs, S)
    xi, lam = tree_kkt_solve(jnp.asarray(own), cross, jnp.asarray(g), [jnp.asarray(j) for j in jac], phi, segs, tree)
    _assert_dense_solution(xi, lam, H, _dense_jacobian(groups, jac, S), g, phi, 1e-9)


def _dense_jacobian(groups, jac, S):
    """The groups' Jacobians as one ``[F, n, 6 S]`` matrix, groups in order."""
    F, n = jac[0].shape[0], sum(k for _, k in groups)
    J = np.zeros((F, n, 6 * S))
    row = 0
    for (ss, k), jk in zip(groups, jac):
        for t, s in enumerate(ss):
            J[:, row : row + k, 6 * s : 6 * s + 6] = jk[:, :, t]
        row += k
    return J


def _assert_dense_solution(xi, lam, H, J, g, phi, rtol):
    """``xi`` and ``lam`` solve ``[H J^T; J 0] [xi; lam] = [-g; -phi]`` (numpy's dense solve)."""
    F, n, N = J.shape
    K = np.block([[H, np.swapaxes(J, 1, 2)], [J, np.zeros((F, n, n))]])
    rhs = np.concatenate([-g.reshape(F, -1), -np.concatenate(phi, axis=1)], axis=1)
    ref = np.linalg.solve(K, rhs[..., None])[..., 0]
    np.testing.assert_allclose(np.asarray(xi).reshape(F, -1), ref[:, :N], rtol=rtol, atol=rtol * 1e-2)
    lam = np.concatenate([np.asarray(x) for x in lam], axis=1)
    np.testing.assert_allclose(lam, ref[:, N:], rtol=rtol, atol=rtol * 1e-2)


@pytest.mark.parametrize("joints", ["PPS", "UHS"])
def test_lagrangian_curvature_is_the_lagrangians_second_derivative(joints):
    """Own and coupling blocks against ``jax.hessian`` of ``f(move(q, xi)) + lam . Phi(move(q, xi))``
    at ``xi = 0`` (the markers and the joint primitives themselves, no moment and no Taylor
    form), less the Gauss-Newton Hessian ``diag(I_c, W I)``."""
    gj.configure(x64=True)
    model = gj.synthetic.subject_model(joints, "right")
    _, trial, truth = gj.synthetic.walking_trial(joints="SSS", n_frames=3, noise_mm=2, sta_mm=10, seed=1)
    markers = jnp.asarray(gj.solver.as_marker_array(trial, model), float)
    q = jnp.asarray(truth.q) + 1e-3 * jax.random.normal(jax.random.PRNGKey(0), truth.q.shape)  # any rigid pose
    q = _sqp.project_to_rigid(model, q)
    weights = jnp.broadcast_to(model.marker_weights, markers.shape[:2])
    mom = marker_moments(model, markers, weights)
    _, inertia, W, c = _sqp.marker_gradient_hessian(q, mom)
    lam = jax.random.normal(jax.random.PRNGKey(1), (q.shape[0], len(model.constraint_names) - 6 * model.n_segments))

    @jax.jit
    def curvature(q, c, mom, lam):
        groups = joint_groups(model)
        return lagrangian_curvature(
            q, c, mom, groups, [natural_jacobian(g, q)[1] for g in groups], [lam[:, np.asarray(g.rows)] for g in groups],
            jnp.ones(q.shape[0], bool),
        )  # fmt: skip

    own, cross = curvature(q, c, mom, lam)
    plain = joint_groups(model, derivatives=False)
    S = model.n_segments

    def lagrangian(xi, qf, cf, mf, lf):
        moved = _sqp._move(qf[None], xi.reshape(1, S, 6), cf[None])[0]
        f = 0.5 * jnp.sum(weights[0][:, None] * (mf - gj.model_markers(model, moved)) ** 2)
        phi = jnp.concatenate([g.primitives(moved) for g in plain])
        rows = np.concatenate([g.rows for g in plain])
        return f + jnp.sum(lf[rows] * phi)

    hessian = jax.jit(jax.hessian(lagrangian))
    for fr in range(q.shape[0]):
        ref = hessian(jnp.zeros(6 * S), q[fr], c[fr], markers[fr], lam[fr]).reshape(S, 6, S, 6)
        for s in range(S):
            gn = jnp.zeros((6, 6)).at[:3, :3].set(inertia[fr, s]).at[3:, 3:].set(W[fr, s] * jnp.eye(3))
            np.testing.assert_allclose(own[fr, s] + gn, ref[s, :, s, :], rtol=1e-8, atol=1e-10)
            for t in range(S):
                if t != s:
                    got = cross[(s, t)][fr] if (s, t) in cross else jnp.zeros((6, 6))
                    np.testing.assert_allclose(got, ref[s, :, t, :], rtol=1e-8, atol=1e-10)


def test_augmenting_an_indefinite_hessian_keeps_the_kkt_solution():
    """A Hessian indefinite off the constraints' null space (large multipliers) cannot be
    eliminated by Cholesky; ``augment`` adds ``J^T R J`` (and ``J^T R Phi``), which leaves the
    solution of the KKT system as it is: the dense solve of the unaugmented system."""
    rng = np.random.default_rng(5)
    F, S, edges = 4, 4, [(0, 1), (1, 2), (2, 3)]
    H, groups, jac, phi, g = _random_tree_system(rng, F, edges, S, [5, 5, 5])
    J = _dense_jacobian(groups, jac, S)
    # make H indefinite in the range of J^T: subtract a multiple of J^T J (reduced Hessian unchanged)
    H = H - 3.0 * np.einsum("fki,fkj->fij", J, J) / np.max(np.abs(J)) ** 2 * np.max(np.abs(H))
    assert (np.linalg.eigvalsh(H)[:, 0] < 0).all()
    own = jnp.asarray(np.stack([H[:, 6 * s : 6 * s + 6, 6 * s : 6 * s + 6] for s in range(S)], axis=1))
    cross = {
        (a, b): jnp.asarray(H[:, 6 * a : 6 * a + 6, 6 * b : 6 * b + 6]) for x, y in edges for a, b in ((x, y), (y, x))
    }
    segs = [s for s, _ in groups]
    tree = segment_tree(segs, S)
    jj = [jnp.asarray(j) for j in jac]
    xi_plain, _ = tree_kkt_solve(own, cross, jnp.asarray(g), jj, phi, segs, tree)
    assert not np.all(np.isfinite(np.asarray(xi_plain)))  # Cholesky of an indefinite block
    rho = jnp.full(F, AUGMENTATION * float(np.max(np.abs(H))))
    own_a, cross_a, g_a = augment(own, cross, jnp.asarray(g), jj, phi, segs, rho)
    xi, lam = tree_kkt_solve(own_a, cross_a, g_a, jj, phi, segs, tree)
    _assert_dense_solution(xi, lam, H, J, g, phi, 1e-7)


def test_the_newton_fallback_finds_the_solution_the_main_method_reaches_in_more_steps():
    """Frames the main method leaves (here: cut to 3 steps, a PPS model on gait that a spherical
    model generated: large multipliers) are solved by the default fallback, the rigid SQP with
    Newton's steps from the nearest converged frame, to the point the main method reaches with 200
    steps. (KKT-Newton, the first fallback before, lands two of these frames on another solution,
    2.5 times the marker residual.)"""
    gj.configure(x64=True)
    model = gj.synthetic.subject_model("PPS", "right")
    _, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=40, noise_mm=2, sta_mm=10, seed=2)
    assert isinstance(gj.Solver().fallback[0], gj.RigidSQP) and gj.Solver().fallback[0].newton_below == np.inf
    newton = gj.solve(model, trial, solver=gj.Solver(method=gj.RigidSQP(max_steps=3)))
    reference = gj.solve(model, trial, solver=gj.Solver(method=gj.RigidSQP(max_steps=200), fallback=()))
    assert newton.timing.fallback_frames > 10
    assert np.asarray(newton.converged).all() and np.asarray(reference.converged).all()
    # the main method stops within about its step tolerance (1e-7) of the solution
    np.testing.assert_allclose(np.asarray(newton.q), np.asarray(reference.q), atol=1e-6)
    assert np.max(np.asarray(newton.constraint_residual)) <= 1e-10
