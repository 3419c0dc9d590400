"""The fast path (Gauss-Newton SQP on the rigid-segment manifold) against independent references:
the optimistix KKT-Newton solution, autodiff and finite differences of the objective and the
constraints, and the fallback to the robust methods."""

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gojax as gj
from gojax.model._model import _frame_markers
from gojax.solver import NOT_CONVERGED, SUCCESS, initial_guess
from gojax.solver import _sqp as sqp

KKT = gj.Solver(method=gj.KKTNewton(), fallback=())
SQP = gj.Solver(fallback=())

# SSS, USS and SHS go through the fast path in test_solver.py too (exact recovery, agreement
# of every method); here they are slow extras, so that the default suite stays under 15 min.
_COVERED = {"SSS", "USS", "SHS"}
ALL_MODELS = [pytest.param(j, marks=pytest.mark.slow) if j in _COVERED else j for j in gj.JOINT_MODELS]


@pytest.mark.parametrize("joints", ALL_MODELS)
def test_sqp_reaches_the_kkt_solution(joints):
    """Same optimum as Newton on the KKT conditions, multipliers included, on noisy data."""
    model, trial, _ = gj.synthetic.walking_trial(joints=joints, n_frames=120, noise_mm=1.0, sta_mm=5.0, seed=1)
    ref = gj.solve(model, trial, KKT)
    sol = gj.solve(model, trial, SQP)
    assert bool(np.all(ref.converged)), ref.report()
    assert bool(np.all(sol.converged)), sol.report()
    assert float(np.max(sol.constraint_residual)) <= 1e-10
    # 1e-8: positions in metres (10 nm) and unit vectors; the SQP stops on steps <= 1e-8
    np.testing.assert_allclose(np.asarray(sol.q), np.asarray(ref.q), atol=1e-8)
    lam, lam_ref = np.asarray(sol.multipliers), np.asarray(ref.multipliers)
    assert np.max(np.abs(lam - lam_ref)) <= 1e-6 * max(1.0, np.max(np.abs(lam_ref)))
    assert int(np.max(sol.steps)) <= 12


@functools.cache  # one synthetic trial per model for the tests below (jax arrays: immutable)
def _frame(joints="PPS", frame=37, seed=0):
    model, trial, _ = gj.synthetic.walking_trial(joints=joints, n_frames=60, noise_mm=2.0, sta_mm=10.0, seed=seed)
    m = jnp.asarray(trial.select(model.marker_labels))[frame : frame + 1]
    w = jnp.broadcast_to(model.marker_weights, (1, model.n_markers))
    w = w.at[0, 3].set(0.0)  # one marker missing: the moments must leave it out
    q, _ = initial_guess(model, m, w)
    return model, q, m, w


def test_marker_moments_give_the_gradient_and_gauss_newton_hessian():
    """Against autodiff of the objective through the rigid motion of every segment."""
    model, q, m, w = _frame("PPS")
    mom = sqp.marker_moments(model, m, w)
    g, inertia, W, c = sqp.marker_gradient_hessian(q, mom)

    def objective(xi):
        qq = sqp._move(q[0], xi, c[0])
        r = m[0] - _frame_markers(model, qq)
        return 0.5 * jnp.sum(w[0, :, None] * r**2)

    xi0 = jnp.zeros((model.n_segments, 6))
    np.testing.assert_allclose(np.asarray(g[0]), np.asarray(jax.jit(jax.grad(objective))(xi0)), rtol=1e-10, atol=1e-13)
    # Gauss-Newton Hessian J^T W J of the marker positions
    # jitted: one program, not hundreds of op-by-op compilations
    Jm = jax.jit(jax.jacfwd(lambda xi: _frame_markers(model, sqp._move(q[0], xi, c[0]))))(xi0)  # [M, 3, S, 6]
    H = jnp.einsum("m,mias,mibt->asbt", w[0], Jm, Jm)
    for s in range(model.n_segments):
        np.testing.assert_allclose(np.asarray(H[s, :3, s, :3]), np.asarray(inertia[0, s]), rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(np.asarray(H[s, 3:, s, 3:]), float(W[0, s]) * np.eye(3), atol=1e-12)
        # rotation about the centroid decouples rotation from translation
        np.testing.assert_allclose(np.asarray(H[s, :3, s, 3:]), 0.0, atol=1e-12)
        for t in range(model.n_segments):
            if t != s:
                np.testing.assert_allclose(np.asarray(H[s, :, t, :]), 0.0, atol=0.0)


def test_marker_moments_give_the_gradient_in_natural_coordinates():
    """``natural_marker_gradient`` (from the moments, which the multipliers of every solve take)
    against autodiff of the objective written with the markers, on a frame with a marker
    missing and away from the solution (the gradient is not small there)."""
    model, q, m, w = _frame("PPS")
    q = q + 0.01 * jax.random.normal(jax.random.key(3), q.shape)  # off the rigid manifold too
    g = sqp.natural_marker_gradient(q, sqp.marker_moments(model, m, w))

    def objective(qq):
        return 0.5 * jnp.sum(w[0, :, None] * (m[0] - _frame_markers(model, qq)) ** 2)

    ref = jax.jit(jax.grad(objective))(q[0])
    assert float(jnp.max(jnp.abs(ref))) > 1e-3  # a gradient worth comparing
    np.testing.assert_allclose(np.asarray(g[0]), np.asarray(ref), rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("joints", ["PPS", "UHS"])
def test_joint_jacobian_matches_central_differences(joints):
    model, q, m, w = _frame(joints)
    c = q[..., 3:6] + 0.01  # any rotation centre
    phi, J = gj.solver.joint_jacobian(model, q, c)
    joint = lambda qq: jnp.concatenate([j(qq) for j in model.joints])  # noqa: E731
    np.testing.assert_allclose(np.asarray(phi[0]), np.asarray(joint(q[0])), atol=1e-15)
    h = 1e-6
    S = model.n_segments
    # every motion coordinate at once: one compiled program (op by op, 48 evaluations compiled
    # hundreds of small programs and took a minute)
    e = h * jnp.eye(S * 6).reshape(S * 6, S, 6)
    moved = jax.jit(jax.vmap(lambda ek: joint(sqp._move(q[0], ek, c[0]))))
    fd = (moved(e) - moved(-e)) / (2 * h)  # [S*6, equations]
    np.testing.assert_allclose(np.asarray(J[0]).reshape(-1, S * 6), np.asarray(fd).T, atol=1e-8)


def test_declared_polynomial_degrees_hold():
    """Every built-in primitive declaring degree 1 or 2 has, by autodiff at random points, a
    zero Hessian (1) or the same Hessian everywhere (2): the fast path's constant
    derivatives are then exact. A primitive that did not declare it would be caught here."""
    rng = np.random.default_rng(1)
    seen = set()
    for joints in ("PPS", "UHS", "SSS"):
        model = gj.synthetic.walking_trial(joints=joints, n_frames=2)[0]
        for joint in model.joints:
            for prim in joint.constraints:
                degree = type(prim).degree
                assert degree in (1, 2), f"{type(prim).__name__} declares no polynomial degree"
                seen.add((type(prim).__name__, degree))
                qa, qb = (jnp.asarray(rng.normal(size=(model.n_segments, 12))) for _ in range(2))
                ha, hb = jax.hessian(prim)(qa), jax.hessian(prim)(qb)
                assert float(jnp.max(jnp.abs(ha))) > 0 or degree == 1
                if degree == 1:
                    assert float(jnp.max(jnp.abs(ha))) == 0.0
                np.testing.assert_allclose(np.asarray(ha), np.asarray(hb), atol=1e-12)
    assert {n for n, _ in seen} >= {"Spherical", "AxisAngle", "SphereOnPlane", "Ligament"}


@pytest.mark.parametrize("joints", ["PPS", "UHS"])
def test_constant_derivative_jacobian_equals_autodiff_at_every_iterate(joints):
    """The constant-derivative Jacobian (J0 + H0 x) against the generic path that a primitive
    with no declared degree takes (reverse-mode autodiff at q), on a frame far from assembly."""
    model, q, _, _ = _frame(joints)
    q = q + 0.05 * jnp.asarray(np.random.default_rng(2).normal(size=q.shape))
    c = q[..., 3:6] + 0.01
    plain = [dataclasses.replace(g, phi0=None, J0=None, H0=None) for g in sqp.joint_groups(model)]
    fast = eqx.filter_jit(lambda qq, cc: sqp.group_jacobians(model, qq, cc))(q, c)
    generic = eqx.filter_jit(lambda qq, cc: sqp.group_jacobians(model, qq, cc, plain))(q, c)
    assert len(fast) == len(generic) >= 2
    for (pa, Ja, sa, ra), (pb, Jb, sb, rb) in zip(fast, generic):
        assert sa == sb and np.array_equal(ra, rb)
        np.testing.assert_allclose(np.asarray(pa), np.asarray(pb), rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.asarray(Ja), np.asarray(Jb), rtol=0, atol=1e-13)


def test_moves_keep_segments_rigid_and_projection_restores_them():
    model, trial, truth = gj.synthetic.walking_trial(joints="SSS", n_frames=10)
    q = jnp.asarray(truth.q)
    rng = np.random.default_rng(0)
    xi = jnp.asarray(rng.normal(scale=0.5, size=(10, 4, 6)))
    moved = sqp._move(q, xi, q[..., 3:6] + 0.1)
    assert float(jnp.max(jnp.abs(gj.constraints(model, moved)[:, :24]))) <= 1e-14
    np.testing.assert_allclose(np.asarray(sqp.project_to_rigid(model, q)), truth.q, atol=1e-14)
    noisy = q + 1e-3 * jnp.asarray(rng.normal(size=q.shape))
    assert float(jnp.max(jnp.abs(gj.constraints(model, noisy)[:, :24]))) > 1e-4
    fixed = sqp.project_to_rigid(model, noisy)
    assert float(jnp.max(jnp.abs(gj.constraints(model, fixed)[:, :24]))) <= 1e-14
    # u and the u-v plane are kept: a 1 mm perturbation moves no coordinate by more than a few cm
    assert float(jnp.max(jnp.abs(fixed - q))) <= 5e-2
    np.testing.assert_allclose(np.asarray(sqp.project_to_rigid(model, fixed)), np.asarray(fixed), atol=1e-14)


def test_the_fallback_runs_only_for_the_frames_that_need_it():
    model, trial, _ = gj.synthetic.walking_trial(joints="UHS", n_frames=20, noise_mm=2.0, sta_mm=10.0, seed=3)
    ref = gj.solve(model, trial, KKT)
    crippled = gj.Solver(method=gj.RigidSQP(max_steps=2))
    fast = gj.solve(model, trial, gj.Solver(method=gj.RigidSQP(max_steps=2), fallback=()))
    assert np.all(np.asarray(fast.result) == NOT_CONVERGED)
    sol = gj.solve(model, trial, crippled)  # every frame goes to the KKT fallback
    assert bool(np.all(sol.converged)) and bool(np.all(sol.used_fallback)), sol.report()
    np.testing.assert_allclose(np.asarray(sol.q), np.asarray(ref.q), atol=1e-10)
    plain = gj.solve(model, trial)
    assert bool(np.all(plain.converged)) and not bool(np.any(plain.used_fallback))
    assert np.all(np.asarray(plain.result) == SUCCESS)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.booleans(), min_size=1, max_size=40),
    st.lists(st.integers(1, 39), max_size=3),
    st.lists(st.integers(1, 4), min_size=40, max_size=40),
)
def test_nearest_converged_frame_by_brute_force(converged, cuts, gaps):
    """The start of a fallback frame: the nearest converged frame of its own trial, the earlier
    one on a tie, -1 where its trial has none; against a search over every pair of frames, with
    the frames next to each other and with frames left out between them (``positions``: a frame
    with too few markers is not solved, and "nearest" is measured in the trial's own frames)."""
    from gojax.solver._trial_frames import nearest_converged

    ok = np.asarray(converged)
    starts = tuple(sorted({0} | {c for c in cuts if c < ok.size}))
    trial = np.searchsorted(np.asarray(starts), np.arange(ok.size), side="right")
    for positions in (None, np.cumsum(gaps[: ok.size])):
        pos = np.arange(ok.size) if positions is None else positions
        want = []
        for i in range(ok.size):
            cands = [j for j in range(ok.size) if ok[j] and trial[j] == trial[i]]
            want.append(min(cands, key=lambda j: (abs(pos[j] - pos[i]), j)) if cands else -1)
        np.testing.assert_array_equal(nearest_converged(ok, starts, positions), want)


def test_a_run_of_hard_frames_is_solved_from_its_ends_inwards(monkeypatch):
    """The fallback's rounds, with a stand-in method that converges a frame only when it starts
    from an adjacent frame's solution: a run of 5 unconverged frames is solved in 3 rounds, from
    both ends inwards, each frame once per start; a trial without a converged frame is tried
    once, from its own guess, and stays unconverged; no start crosses into the other trial."""
    from gojax.solver import _solve

    F = 12
    res = np.full(F, SUCCESS)
    res[2:7] = NOT_CONVERGED  # a run of 5 in the first trial (frames 0-8)
    res[9:] = NOT_CONVERGED  # the second trial (frames 9-11): none converged
    sol = gj.Solution(
        q=np.arange(F, dtype=float)[:, None, None] * np.ones((F, 1, 12)),  # frame k's q is k
        converged=res == SUCCESS,
        result=res.astype(np.int32),
        steps=np.zeros(F, np.int32),
        constraint_residual=np.zeros(F),
        marker_residual=np.zeros((F, 1)),
        multipliers=np.zeros((F, 1)),
        used_fallback=np.zeros(F, bool),
    )
    rounds = []

    def stand_in(model, solver, sol, markers, q_init, need, near):
        rounds.append(sorted(zip(need.tolist(), near.tolist())))
        ok = (near >= 0) & (np.abs(need - near) == 1)
        result = np.asarray(sol.result).copy()
        result[need[ok]] = SUCCESS
        return dataclasses.replace(sol, result=result, converged=result == SUCCESS)

    monkeypatch.setattr(_solve, "_fallback_round", stand_in)
    out, n = _solve._fallback(None, gj.Solver(), sol, None, None, starts=(0, 9))
    assert rounds == [
        [(2, 1), (3, 1), (4, 1), (5, 7), (6, 7), (9, -1), (10, -1), (11, -1)],
        [(3, 2), (4, 2), (5, 6)],  # 4: two frames away on both sides now, the earlier on a tie
        [(4, 3)],
    ]
    np.testing.assert_array_equal(np.asarray(out.result)[:9], SUCCESS)
    np.testing.assert_array_equal(np.asarray(out.result)[9:], NOT_CONVERGED)
    assert n == 8


def test_the_fallback_starts_from_the_nearest_converged_frame():
    """A fast method that converges on some frames only: the fallback re-solves the others from
    their converged neighbours and reaches the same solution as KKT-Newton on every frame."""
    model, trial, _ = gj.synthetic.walking_trial(joints="UHS", n_frames=40, noise_mm=2.0, sta_mm=10.0, seed=3)
    ref = gj.solve(model, trial, KKT)
    steps = np.asarray(gj.solve(model, trial).steps)
    few = gj.RigidSQP(max_steps=int(np.median(steps)))  # about half the frames converge within it
    fast = gj.solve(model, trial, gj.Solver(method=few, fallback=()))
    res = np.asarray(fast.result)
    assert 0 < np.sum(res == SUCCESS) < res.size, (steps, res)
    sol = gj.solve(model, trial, gj.Solver(method=few))
    assert bool(np.all(sol.converged)), sol.report()
    np.testing.assert_array_equal(np.asarray(sol.used_fallback), res != SUCCESS)
    # the same minimum from another start: equal to what a KKT residual of 1e-12 pins q to
    np.testing.assert_allclose(np.asarray(sol.q), np.asarray(ref.q), atol=1e-8)


def test_solve_inside_jit_equals_the_eager_call():
    model, trial, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=30, noise_mm=1.0, sta_mm=5.0)
    markers = jnp.asarray(trial.select(model.marker_labels))
    eager = gj.solve(model, markers)
    jitted = jax.jit(lambda mk: gj.solve(model, mk).q)(markers)
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(eager.q), atol=1e-12)


def test_gradient_through_the_fast_path_matches_finite_differences():
    """Implicit differentiation at the SQP solution uses its multipliers: a wrong rigid
    multiplier would give a wrong gradient."""
    model, trial, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=4, noise_mm=1.0, sta_mm=5.0, seed=5)
    markers = jnp.asarray(trial.select(model.marker_labels))
    probe = jnp.asarray(np.random.default_rng(1).normal(size=(4, 4, 12)))

    tight = gj.Solver(method=gj.RigidSQP(step_tol=1e-12), fallback=())  # finite differences need q to ~1e-13

    def loss(mk):
        sol = gj.solve(model, mk, tight)
        return jnp.sum(probe * sol.q)

    g = jax.grad(loss)(markers)
    direction = jnp.asarray(np.random.default_rng(2).normal(size=markers.shape))
    h = 1e-6  # truncation error ~h^2 (1e-8 relative here); q is solved to ~1e-13

    def value(mk):  # the loss by the forward pass that jax.grad compiled (the same solve; no second compilation)
        return jax.vjp(loss, mk)[0]

    fd = (value(markers + h * direction) - value(markers - h * direction)) / (2 * h)
    assert abs(float(jnp.sum(g * direction)) - float(fd)) <= 1e-6 * max(1.0, abs(float(fd)))
    # and the same gradient as implicit differentiation at the optimistix KKT solution
    g_kkt = jax.grad(lambda mk: jnp.sum(probe * gj.solve(model, mk, KKT).q))(markers)
    np.testing.assert_allclose(np.asarray(g), np.asarray(g_kkt), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("joints", gj.JOINT_MODELS)
def test_groups_that_differ_in_their_segments_share_one_pass_with_the_same_derivatives(joints, monkeypatch):
    """The constant derivatives of the joint groups of both limbs, taken in one pass per family
    of groups that differ only in their segments (the same joint of the right and left limb; a
    contact whose sphere is on either segment), equal, bit for bit, those of each group by its
    own autodiff pass. A primitive class that names no ``segment_fields`` takes its own pass,
    with the same result."""
    from gojax.solver import _joint_jacobians as jj

    model = gj.synthetic.subject_model(joints, "both")
    passes = []
    taylor = jj._taylor
    monkeypatch.setattr(jj, "_taylor", lambda *a: passes.append(a[1:]) or taylor(*a))
    groups = jj.joint_groups(model)
    families = {(type(g.primitives.static), g.primitives.degree) for g in groups}
    assert len(passes) == len(families) < len(groups)  # one pass per class here, not per group
    for g in groups:
        x0, q0 = jnp.zeros(12 * len(g.segments)), jnp.zeros((g.n_segments, 12))
        own = taylor(lambda x, g=g, q0=q0: g.residuals(x, q0), x0.size, g.primitives.degree)
        assert set(own) == {k for k in ("phi0", "J0", "H0") if getattr(g, k) is not None}
        for k, v in own.items():
            assert np.array_equal(np.asarray(getattr(g, k)), np.asarray(v)), (g.segments, k)

    from gojax.model import _primitives as prims

    class LigamentUnnamed(prims.Ligament):  # its segments said as a class without the names says them
        segment_fields = ()

        @property
        def segments(self):
            return (self.origin_segment, self.insertion_segment)

    swapped = eqx.tree_at(
        lambda m: m.joints,
        model,
        tuple(
            dataclasses.replace(
                j,
                constraints=tuple(
                    LigamentUnnamed(**{f.name: getattr(c, f.name) for f in dataclasses.fields(c)})
                    if type(c) is prims.Ligament
                    else c
                    for c in j.constraints
                ),
            )
            for j in model.joints
        ),
    )
    ligaments = [c for j in swapped.joints for c in j.constraints if isinstance(c, LigamentUnnamed)]
    if not ligaments:
        return
    passes.clear()
    alone = jj.joint_groups(swapped)
    unnamed = [g for g in alone if type(g.primitives.static) is LigamentUnnamed]
    assert len(passes) == len(families) - 1 + len(unnamed)
    for a, b in zip(alone, groups):
        for k in ("phi0", "J0", "H0"):
            assert (getattr(a, k) is None) == (getattr(b, k) is None)
            if getattr(a, k) is not None:
                assert np.array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(b, k)))


def test_blocks_of_frames_and_frames_not_solved():
    """``solve_sqp`` in blocks (:attr:`gj.RigidSQP.chunk_frames`) gives every frame the solution
    and the step count it has when all frames step together (a frame's iterations read no other
    frame), on a trial that no block length divides; frames left out by ``active`` take no step,
    come back as their start projected onto the rigid manifold with code 1, and leave the other
    frames' solutions as they are."""
    model, trial, _ = gj.synthetic.walking_trial(joints="USS", n_frames=45, noise_mm=2.0, sta_mm=10.0, seed=3)
    m = jnp.asarray(trial.select(model.marker_labels))
    w = jnp.broadcast_to(model.marker_weights, m.shape[:2])
    q0, _ = initial_guess(model, m, w)

    def solve(chunk, active=None):
        run = eqx.filter_jit(
            lambda q0, m, w, active: sqp.solve_sqp(
                model, q0, m, w, constraint_tol=1e-10, step_tol=1e-7, max_steps=30, chunk_frames=chunk, active=active
            )
        )
        return run(q0, m, w, active)

    one_block = solve(None)
    active = jnp.asarray(np.arange(45) % 5 != 2)
    for chunk in (16, "auto"):  # 45 frames: 3 blocks of 16, 2 of 32 (on a CPU)
        q, lam, code, steps = solve(chunk)
        np.testing.assert_allclose(np.asarray(q), np.asarray(one_block[0]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(lam), np.asarray(one_block[1]), rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(np.asarray(steps), np.asarray(one_block[3]))
        np.testing.assert_array_equal(np.asarray(code), np.asarray(one_block[2]))
        q, _, code, steps = solve(chunk, active)
        a = np.asarray(active)
        np.testing.assert_allclose(np.asarray(q)[a], np.asarray(one_block[0])[a], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(steps)[a], np.asarray(one_block[3])[a])
        np.testing.assert_array_equal(np.asarray(steps)[~a], 0)
        np.testing.assert_array_equal(np.asarray(code)[~a], NOT_CONVERGED)
        np.testing.assert_allclose(np.asarray(q)[~a], np.asarray(sqp.project_to_rigid(model, q0))[~a], atol=1e-14)
    assert bool(np.all(np.asarray(one_block[2]) == SUCCESS)) and int(np.max(one_block[3])) >= 3
    assert sqp.block_frames("auto") == (sqp.CPU_BLOCK_FRAMES if jax.default_backend() == "cpu" else None)
    for bad in (0, -3, 2.5, "all", True):
        with pytest.raises(gj.InputError, match="chunk_frames"):
            gj.RigidSQP(chunk_frames=bad)
