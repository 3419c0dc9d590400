"""The whole-trial solver: exact recovery, optimality against scipy SLSQP, methods, bad input."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

import gojax as gj
from gojax.solver import NOT_CONVERGED, SUCCESS, TOO_FEW_MARKERS

CORE_MODELS = ["SSS", "USS", "SHS", "UHS"]
KKT = gj.Solver(method=gj.KKTNewton(), fallback=())
AL = gj.Solver(method=gj.AugmentedLagrangian(), fallback=())


def _perturb(q, rng, angle_deg=5.0, shift_m=0.01):
    """Rotate and shift every segment of every frame by a random rigid motion."""
    q = np.array(q)
    F, S, _ = q.shape
    out = q.copy()
    for f in range(F):
        for s in range(S):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            a = np.deg2rad(angle_deg) * rng.uniform(0.5, 1.0)
            K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            R = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
            t = shift_m * rng.normal(size=3)
            u, rP, rD, w = q[f, s, 0:3], q[f, s, 3:6], q[f, s, 6:9], q[f, s, 9:12]
            out[f, s] = np.concatenate([R @ u, R @ rP + t, R @ rD + t, R @ w])
    return out


@pytest.mark.parametrize("joints", CORE_MODELS)
def test_noiseless_trial_recovers_truth(joints):
    model, trial, truth = gj.synthetic.walking_trial(joints=joints, n_frames=1000, noise_mm=0.0, sta_mm=0.0)
    sol = gj.solve(model, trial)
    assert bool(np.all(sol.converged)), sol.report()
    assert float(np.max(sol.constraint_residual)) <= 1e-10
    assert float(np.max(np.abs(np.asarray(sol.q) - truth.q))) <= 1e-8
    assert float(np.max(sol.marker_residual)) <= 1e-8


@pytest.mark.parametrize("joints", ["SSS", "UHS"])
@pytest.mark.parametrize("method", ["kkt", "al"])
def test_converges_to_truth_from_a_perturbed_start(joints, method):
    solver = {"kkt": KKT, "al": AL}[method]
    """The start is 5 degrees and 1 cm off on every segment: the solver must do the work."""
    model, trial, truth = gj.synthetic.walking_trial(joints=joints, n_frames=60, noise_mm=0.0, sta_mm=0.0)
    q_init = _perturb(truth.q, np.random.default_rng(3))
    assert np.max(np.abs(q_init - truth.q)) > 0.02
    sol = gj.solve(model, trial, solver, q_init=q_init)
    assert bool(np.all(sol.converged)), sol.report()
    assert float(np.max(sol.constraint_residual)) <= 1e-10
    assert float(np.max(np.abs(np.asarray(sol.q) - truth.q))) <= 1e-8


def _slsqp_functions(model):
    """The objective (value and gradient), the constraints and their Jacobian of one frame,
    compiled once per model (the frame's markers are an argument, not a constant)."""
    w = jnp.asarray(model.marker_weights)
    fj = jax.jit(
        jax.value_and_grad(
            lambda x, mk: 0.5 * jnp.sum(w[:, None] * gj.marker_residuals(model, x.reshape(4, 12), mk) ** 2)
        )
    )
    cj = jax.jit(lambda x: gj.constraints(model, x.reshape(4, 12)))
    jj = jax.jit(jax.jacfwd(lambda x: gj.constraints(model, x.reshape(4, 12))))
    return fj, cj, jj


def _slsqp(functions, markers, q0):
    """Independent reference: scipy SLSQP on the same objective and constraints, one frame.
    Returns ``(q, objective, max |constraint|)``."""
    fj, cj, jj = functions
    m = jnp.asarray(markers)
    res = minimize(
        lambda x: float(fj(jnp.asarray(x), m)[0]),
        q0.reshape(-1),
        jac=lambda x: np.asarray(fj(jnp.asarray(x), m)[1]),
        constraints=[
            {
                "type": "eq",
                "fun": lambda x: np.asarray(cj(jnp.asarray(x))),
                "jac": lambda x: np.asarray(jj(jnp.asarray(x))),
            }
        ],
        method="SLSQP",
        options={"ftol": 1e-16, "maxiter": 500},
    )
    x = jnp.asarray(res.x)
    return res.x.reshape(4, 12), float(fj(x, m)[0]), float(np.max(np.abs(np.asarray(cj(x)))))


@pytest.mark.parametrize("joints", CORE_MODELS)
def test_noisy_trial_is_optimal_against_slsqp(joints):
    model, trial, truth = gj.synthetic.walking_trial(joints=joints, n_frames=1000, noise_mm=2.0, sta_mm=10.0, seed=1)
    sol = gj.solve(model, trial)
    assert bool(np.all(sol.converged)), sol.report()
    assert float(np.max(sol.constraint_residual)) <= 1e-10
    markers = trial.select(model.marker_labels)
    functions = _slsqp_functions(model)
    for f in (0, 333, 777):
        ours = float(functions[0](jnp.asarray(sol.q[f]).reshape(-1), jnp.asarray(markers[f]))[0])
        q_ref, ref, ref_c = _slsqp(functions, markers[f], truth.q[f])
        assert ref_c < 1e-8, "SLSQP reference did not satisfy its constraints"
        # ours is at least as good (the reference is feasible only to ~1e-9)
        assert ours <= ref * (1 + 1e-8) + 1e-12, (f, ours, ref)
        assert abs(ours - ref) <= 1e-6 * ref  # and they describe the same optimum
        np.testing.assert_allclose(np.asarray(sol.q[f]), q_ref, atol=1e-4)


def test_methods_and_batchings_agree():
    model, trial, _ = gj.synthetic.walking_trial(joints="UHS", n_frames=120, noise_mm=2.0, sta_mm=10.0, seed=2)
    ref = gj.solve(model, trial, gj.Solver(method=gj.KKTNewton(batching="vmap"), fallback=()))
    assert bool(np.all(ref.converged))
    # batching applies to the per-frame optimistix methods (KKT-Newton, the augmented
    # Lagrangian, the fallback); the rigid-segment SQP steps every frame at once
    methods = [cls(batching=b) for cls in (gj.KKTNewton, gj.AugmentedLagrangian) for b in ("vmap", "map", "scan")]
    for method in methods + [gj.RigidSQP()]:
        sol = gj.solve(model, trial, gj.Solver(method=method, fallback=()))
        assert bool(np.all(sol.converged)), (method, sol.report())
        assert float(np.max(sol.constraint_residual)) <= 1e-10
        np.testing.assert_allclose(np.asarray(sol.q), np.asarray(ref.q), atol=1e-8, err_msg=str(method))


def test_redundant_constraints_fall_back_to_augmented_lagrangian():
    model, trial, _ = gj.synthetic.walking_trial(joints="UHS", n_frames=50, noise_mm=1.0, sta_mm=5.0, seed=4)
    plain = gj.solve(model, trial)
    hip = model.joint("hip")
    duplicated = eqx.tree_at(
        lambda m: m.joints,
        model,
        model.joints + (gj.Joint("hip_copy", "S", hip.proximal, hip.distal, hip.constraints),),
    )
    assert duplicated.n_constraints == model.n_constraints + 3
    kkt = gj.solve(duplicated, trial, KKT)
    assert not bool(np.any(kkt.converged))  # a singular KKT matrix
    sol = gj.solve(duplicated, trial)  # the default: per-frame fallback
    assert bool(np.all(sol.converged)), sol.report()
    assert bool(np.all(sol.used_fallback))
    assert float(np.max(sol.constraint_residual)) <= 1e-10
    np.testing.assert_allclose(np.asarray(sol.q), np.asarray(plain.q), atol=1e-8)


def test_fallback_methods_run_in_turn_give_what_one_chained_program_gives():
    """Outside jit the fallback methods are separate programs, each run on the frames the one before
    left, from the same starts; the result is what one program chaining them under ``lax.cond``
    gives (``solve_arrays``, as inside ``jax.jit``): every frame's q, result code, steps and
    multipliers, with a first method that converges on some frames only."""
    import dataclasses

    from gojax.solver import _solve

    model, trial, truth = gj.synthetic.walking_trial(joints="SSS", n_frames=32, noise_mm=2.0, sta_mm=10.0, seed=5)
    markers = np.asarray(trial.select(model.marker_labels))
    F, C = markers.shape[0], model.n_constraints
    sol = gj.Solution(  # a solution whose odd frames "converged" on the true poses
        q=np.asarray(truth.q, float),
        converged=np.ones(F, bool),
        result=np.zeros(F, np.int32),
        steps=np.full(F, 3, np.int32),
        constraint_residual=np.zeros(F),
        marker_residual=np.zeros((F, model.n_markers)),
        multipliers=np.zeros((F, C)),
        used_fallback=np.zeros(F, bool),
    )
    need, near = np.arange(0, F, 2), np.arange(1, F, 2)  # 16 frames, each from its neighbour's pose
    # 4: some converge; "optimised": the build of the programs this test calls directly (the
    # augmented Lagrangian's step counts can differ between a quick and an optimised build)
    solver = gj.Solver(fallback=(gj.KKTNewton(max_steps=4), gj.AugmentedLagrangian()), compilation="optimised")
    chained = dataclasses.replace(solver, method=solver.fallback[0], fallback=solver.fallback[1:])
    ref = _solve._solve_chunk(model, chained, markers[need], sol.q[near], None)
    first = _solve._solve_chunk(model, _solve._fallback_settings(solver, model)[0], markers[need], sol.q[near], None)
    left = np.asarray(first.result) != SUCCESS
    assert 0 < left.sum() < need.size, np.asarray(first.result)  # both methods have frames to solve
    out = _solve._fallback_round(model, solver, sol, markers, None, need, near)
    assert bool(np.all(out.converged))
    np.testing.assert_array_equal(np.asarray(out.result)[need], np.asarray(ref.result))
    np.testing.assert_array_equal(np.asarray(out.steps)[need], sol.steps[need] + np.asarray(ref.steps))
    np.testing.assert_allclose(np.asarray(out.q)[need], np.asarray(ref.q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(out.multipliers)[need], np.asarray(ref.multipliers), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(out.q)[near], sol.q[near])  # the other frames untouched
    assert bool(np.all(np.asarray(out.used_fallback)[need])) and not bool(np.any(np.asarray(out.used_fallback)[near]))


def test_a_staged_model_solved_as_two_programs_gives_what_one_program_gives():
    """On one device, a model with a parallel mechanism is solved by two programs (the spherical
    first stage, then the solve from it: ``gojax.solver._programs.staged_solve``, compiled side by
    side); inside ``jax.jit`` (``solve_arrays``) by one. Every frame's q, result code, steps and
    multipliers agree, on both limbs with PPS and on a trial with frames lacking markers; the
    solve's compile time counts both programs'."""
    from gojax.solver import _solve

    model, trial, _ = gj.synthetic.walking_trial(
        joints="PPS", n_frames=60, side="both", noise_mm=2.0, sta_mm=10.0, seed=9
    )
    markers = np.array(trial.select(model.marker_labels))
    markers[5:9, :6] = np.nan  # a few frames without the markers of some segments
    solver = gj.Solver(fallback=(), compilation="optimised")
    calls = []
    real = _solve.staged_solve
    monkey = lambda *a, **k: calls.append(1) or real(*a, **k)  # noqa: E731
    _solve.staged_solve = monkey
    try:
        two = gj.solve(model, markers, solver)
    finally:
        _solve.staged_solve = real
    assert calls and two.timing.staged
    one = jax.jit(lambda m: gj.solver.solve_arrays(model, _solve._main_settings(solver), m, None))(markers)
    np.testing.assert_array_equal(np.asarray(two.result), np.asarray(one.result))
    assert int(np.sum(np.asarray(two.result) == TOO_FEW_MARKERS)) == 4
    assert int(np.sum(np.asarray(two.result) == SUCCESS)) == 56
    np.testing.assert_array_equal(np.asarray(two.steps), np.asarray(one.steps))
    np.testing.assert_allclose(np.asarray(two.q), np.asarray(one.q), rtol=0, atol=1e-12, equal_nan=True)
    with pytest.raises(gj.InputError, match="q_init"):  # the frames solved without the starts they go with
        gj.solver.solve_arrays(model, solver, markers, None, np.ones(markers.shape[0], bool))
    # the multipliers solve a system built from q: its rounding, amplified (seen: 2e-9 relative)
    np.testing.assert_allclose(
        np.asarray(two.multipliers), np.asarray(one.multipliers), rtol=1e-7, atol=1e-12, equal_nan=True
    )


def test_a_staged_solve_is_float64_in_a_process_that_is_not():
    """The first program of a staged solve is made in a second thread; JAX's float64 switch,
    which gojax's calls set for their own thread only (``gojax._config.float64``), holds there
    too: in a process whose default is float32, the solve is the float64 one."""
    model, trial, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=20, noise_mm=1.0, sta_mm=3.0, seed=2)
    reference = gj.solve(model, trial)
    default = bool(jax.config.jax_enable_x64)
    gj.solver.release_compiled_if_needed(1e-9)  # no program kept: both made again
    jax.config.update("jax_enable_x64", False)
    try:
        sol = gj.solve(model, trial)
    finally:
        jax.config.update("jax_enable_x64", default)
    assert sol.timing.staged and sol.q.dtype == np.float64
    np.testing.assert_array_equal(np.asarray(sol.result), np.asarray(reference.result))
    np.testing.assert_allclose(np.asarray(sol.q), np.asarray(reference.q), rtol=0, atol=1e-12)


def test_a_staged_solve_with_some_frames_started_gives_the_solution_of_all():
    """A staged model with ``q_init`` on some frames (NaN rows elsewhere): the frames it starts skip
    the spherical first stage, the others take it, and every frame reaches the solution of the
    solve without ``q_init``."""
    model, trial, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=20, noise_mm=1.0, sta_mm=3.0, seed=5)
    solver = gj.Solver(fallback=(), compilation="quick")
    reference = gj.solve(model, trial, solver)
    q_init = np.array(reference.q)
    q_init[1::2] = np.nan  # odd frames: the marker-based guess, then the spherical stage
    sol = gj.solve(model, trial, solver, q_init=q_init)
    assert bool(np.all(reference.converged)) and bool(np.all(sol.converged)), sol.report()
    np.testing.assert_allclose(np.asarray(sol.q), np.asarray(reference.q), rtol=0, atol=1e-9)
    assert int(np.max(np.asarray(sol.steps)[0::2])) <= 2  # started at the solution


def test_the_synthetic_subject_is_float64_in_a_process_that_is_not():
    """``gj.synthetic.subject_model`` builds float64 models whatever the process's default: a
    float32 model's constants (its joint axes rounded to 6e-8) leave the joint constraints unmet
    by 3e-8 at the solution, so that SHS and UHS sent every frame of the hard synthetic trial to
    the fallback (0.6 s instead of 0.03 s) in a script that had not called ``gj.configure``."""
    default = bool(jax.config.jax_enable_x64)
    gj.synthetic._cached_model.cache_clear()  # built again, in the float32 process
    jax.config.update("jax_enable_x64", False)
    try:
        models = [gj.synthetic.subject_model(j, side) for j in ("SHS", "PPS") for side in ("right", "both")]
    finally:
        jax.config.update("jax_enable_x64", default)
        gj.synthetic._cached_model.cache_clear()
    for model in models:
        floats = [x for x in jax.tree_util.tree_leaves(model) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)]
        assert floats and all(jnp.asarray(x).dtype == jnp.float64 for x in floats)


def test_missing_markers_get_zero_weight_and_are_reported():
    model, trial, truth = gj.synthetic.walking_trial(joints="SHS", n_frames=40)
    markers = trial.select(model.marker_labels).copy()
    j = model.marker_labels.index("RTH2")
    markers[5:15, j] = np.nan
    markers[5:15, j + 1] += 0.5  # would pull the solution away if NaN were not handled
    markers[5:15, j + 1] = np.nan
    foot = [i for i, s in enumerate(model.marker_segment) if s == gj.FOOT]
    markers[20, foot] = np.nan  # a whole segment missing
    markers[21, foot[:3]] = np.nan  # two foot markers left: fewer than 3
    sol = gj.solve(model, markers)
    res = np.asarray(sol.result)
    assert res[20] == TOO_FEW_MARKERS and res[21] == TOO_FEW_MARKERS
    assert np.all(np.isnan(np.asarray(sol.q)[[20, 21]]))
    ok = np.setdiff1d(np.arange(40), [20, 21])
    assert np.all(res[ok] == SUCCESS)
    np.testing.assert_allclose(np.asarray(sol.q)[ok], truth.q[ok], atol=1e-8)
    mr = np.asarray(sol.marker_residual)
    assert np.all(np.isnan(mr[5:15, j])) and np.all(np.isfinite(mr[5:15, j + 2]))
    assert "too few" in sol.report() or "fewer than 3" in sol.report()


def test_frames_without_enough_markers_are_reported_without_being_solved(monkeypatch):
    """A trial of 300 frames of which 200 have only two foot markers: those frames are reported as
    TOO_FEW_MARKERS (NaN coordinates, residuals and multipliers, no step) and cost no chunk: the
    100 others are solved in one call of the 256-frame program instead of two (one call at a
    time; side by side, as many as the cores), with the same
    solution as when they are solved alone; and a trial with no frame to solve runs no program."""
    from gojax.solver import _solve

    model, trial, truth = gj.synthetic.walking_trial(joints="SHS", n_frames=300, seed=4)
    markers = trial.select(model.marker_labels).copy()
    foot = [i for i, s in enumerate(model.marker_segment) if s == gj.FOOT]
    short = np.r_[0:120, 160:240]  # two runs of frames with two foot markers
    markers[np.ix_(short, foot[2:])] = np.nan
    calls = []  # the rows of each solve's calls
    real_calls = _solve.solve_calls
    monkeypatch.setattr(_solve, "solve_calls", lambda *a, **k: calls.append(a[2].shape[0]) or real_calls(*a, **k))
    one_call = gj.Solver(padding=gj.Padding(workers=1))  # one call at a time: the rows are the calls'
    sol = gj.solve(model, markers, one_call)
    assert calls == [256]  # one chunk, not ceil(300 / 256) = 2
    res = np.asarray(sol.result)
    np.testing.assert_array_equal(np.flatnonzero(res == TOO_FEW_MARKERS), short)
    solved = np.setdiff1d(np.arange(300), short)
    assert np.all(res[solved] == SUCCESS)
    for name in ("q", "constraint_residual", "marker_residual", "multipliers"):
        assert np.all(np.isnan(np.asarray(getattr(sol, name))[short])), name
    assert np.all(np.asarray(sol.steps)[short] == 0) and not np.any(np.asarray(sol.converged)[short])
    alone = gj.solve(model, markers[solved])
    for name in ("q", "result", "steps", "constraint_residual", "marker_residual", "multipliers"):
        np.testing.assert_array_equal(np.asarray(getattr(sol, name))[solved], np.asarray(getattr(alone, name)), name)
    np.testing.assert_allclose(np.asarray(sol.q)[solved], truth.q[solved], atol=1e-8)
    calls.clear()
    none = gj.solve(model, markers[short])
    assert calls == [] and np.all(np.asarray(none.result) == TOO_FEW_MARKERS)
    assert np.asarray(none.q).shape == (200, model.n_segments, 12)
    assert np.asarray(none.marker_residual).shape == (200, model.n_markers)
    assert np.asarray(none.multipliers).shape == (200, model.n_constraints)
    # a parallel-mechanism model's spherical first stage did not run either, and is not reported as run
    pps = gj.synthetic.subject_model("PPS")
    unposed = gj.solve(pps, np.full((5, pps.n_markers, 3), np.nan))
    assert calls == [] and not unposed.timing.staged
    assert np.all(np.asarray(unposed.result) == TOO_FEW_MARKERS)


def test_trials_solved_together_skip_their_short_frames_as_alone():
    """Three trials in one call (one of them with no frame to solve, the others with runs of
    frames short of markers): each gets the solution it gets alone, frame for frame; the
    short frames are reported in the trial they belong to."""
    model, trial, _ = gj.synthetic.walking_trial(joints="SHS", n_frames=90, seed=5)
    markers = trial.select(model.marker_labels)
    foot = [i for i, s in enumerate(model.marker_segment) if s == gj.FOOT]
    a, b, c = markers[:40].copy(), markers[40:55].copy(), markers[55:].copy()
    a[np.ix_(np.r_[5:12, 30:40], foot[2:])] = np.nan
    b[:, foot[2:]] = np.nan  # no frame of this trial can be posed
    c[np.ix_(np.r_[0:3], foot[2:])] = np.nan
    together = gj.solve(model, [a, b, c])
    for m, sol in zip((a, b, c), together):
        alone = gj.solve(model, m)
        for name in ("q", "result", "steps", "constraint_residual", "multipliers"):
            np.testing.assert_array_equal(np.asarray(getattr(sol, name)), np.asarray(getattr(alone, name)), name)
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(together[0].result) == TOO_FEW_MARKERS), np.r_[5:12, 30:40])
    assert np.all(np.asarray(together[1].result) == TOO_FEW_MARKERS)
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(together[2].result) == TOO_FEW_MARKERS), [0, 1, 2])


def test_the_frames_solved_are_those_the_initial_pose_can_determine():
    """The host's count of each segment's visible markers (which frames gj.solve sends to the
    program) agrees with the program's own test of the initial pose on a trial with markers
    missing at random (none collinear), at several rates of missing markers."""
    from gojax.solver import frames_with_enough_markers, initial_guess

    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=200, seed=6)
    rng = np.random.default_rng(0)
    for rate in (0.1, 0.3, 0.5):
        markers = trial.select(model.marker_labels).copy()
        markers[rng.random(markers.shape[:2]) < rate] = np.nan
        seen = np.all(np.isfinite(markers), axis=-1)
        weights = np.where(seen, np.asarray(model.marker_weights), 0.0)
        _, determined = initial_guess(model, jnp.asarray(np.nan_to_num(markers)), jnp.asarray(weights))
        want = np.all(np.asarray(determined), axis=-1)
        assert 0 < want.sum() < want.size, rate
        np.testing.assert_array_equal(frames_with_enough_markers(model, markers), want)


def test_not_converged_is_reported_not_hidden():
    model, trial, _ = gj.synthetic.walking_trial(joints="UHS", n_frames=10, noise_mm=2.0, sta_mm=10.0)
    sol = gj.solve(model, trial, gj.Solver(method=gj.KKTNewton(max_steps=1), fallback=()))
    assert np.all(np.asarray(sol.result) == NOT_CONVERGED)
    assert not bool(np.any(sol.converged))
    assert "not converged" in sol.report()


def test_bad_input_gives_clear_errors():
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=5)
    markers = trial.select(model.marker_labels)
    with pytest.raises(ValueError, match=r"shape \[frames, 22, 3\]"):
        gj.solve(model, markers[:, :10])
    with pytest.raises(ValueError, match="millimetres"):
        gj.solve(model, markers * 1000)
    renamed = gj.Trial(markers, tuple("X" + x if x == "RTOE" else x for x in model.marker_labels), trial.rate)
    with pytest.warns(gj.MissingMarkersWarning, match="RTOE"):  # a marker the trial lacks is missing
        sol = gj.solve(model, renamed)
    assert bool(np.all(sol.converged)) and bool(
        np.all(np.isnan(np.asarray(sol.marker_residual)[:, model.marker_labels.index("RTOE")]))
    )
    with pytest.raises(gj.InputError, match="unknown batching"):
        gj.KKTNewton(batching="parallel")
    with pytest.raises(gj.InputError, match="Solver.method"):
        gj.Solver(method="kkt")
    with pytest.raises(ValueError, match="q_init"):
        gj.solve(model, trial, q_init=np.zeros((5, 4)))
    with pytest.raises(ValueError, match="joint model"):
        gj.synthetic.walking_trial(joints="SSH")


def test_weights_change_the_solution():
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=20, noise_mm=2.0, sta_mm=10.0)
    a = gj.solve(model, trial)
    b = gj.solve(model.with_weights({"RTH1": 10.0}), trial)
    assert bool(np.all(b.converged))
    j = model.marker_labels.index("RTH1")
    assert np.all(np.asarray(b.marker_residual)[:, j] < np.asarray(a.marker_residual)[:, j])


def test_padded_models_are_kept_per_model():
    """``padded_model`` keeps the padded copy of a model (the same object again), never another
    model's, with a read-only slot index."""
    import dataclasses

    from gojax.solver import padded_model

    model = gj.synthetic.subject_model("SSS", "right")
    moved = dataclasses.replace(model, marker_coords=model.marker_coords + 0.01)
    padded, index = padded_model(model)
    assert padded_model(model)[0] is padded
    with pytest.raises(ValueError):
        index[0] = 0
    other, other_index = padded_model(moved)
    assert other is not padded
    np.testing.assert_array_equal(other_index, index)
    have = index >= 0
    np.testing.assert_allclose(np.asarray(other.marker_coords)[have], np.asarray(padded.marker_coords)[have] + 0.01)
