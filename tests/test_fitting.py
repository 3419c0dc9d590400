"""Mechanism constants fitted by gradient through the solver (gojax.fitting.fit_mechanism).

Acceptance checks of the issue, on the package's synthetic subject (and on real data when
../shared/data is present):

* gradients through the whole-trial solve match central finite differences for every
  fitted constant (200 frames, noise and soft-tissue artefact), and cost at most 3x a
  forward solve;
* synthetic recovery without regularisation: ligament lengths perturbed by +-5 % come back
  within 0.1 mm; with the attachment points perturbed by up to 3 mm as well, the marker
  residual falls by more than half and the constants come back within 0.5 mm in every
  direction the data determine (the others are reported, with why);
* with noise and artefact, the fit reduces the error against the truth;
* the seed's equation-(6) ankle fitted to the passive path of Di Gregorio's mechanism;
* real data (IST): the marker residual falls and the mechanism stays valid.
"""

from __future__ import annotations

import json
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gojax as gj
from conftest import shared_data
from gojax.fitting import (
    NORMAL_UNIT,
    PathTarget,
    fit_mechanism,
    fit_mechanism_files,
    marker_loss,
    parametrisation,
    passive_path,
    resolve_params,
)
from gojax.fitting._losses import MarkerProblem, residuals
from gojax.model import REFERENCE_SHANK_LENGTH, mechanism_joint
from gojax.solver import as_marker_array, solve_arrays

# one worker runs the module: its fits share compiled programs (a fit of the same parameters on
# trials of the same size is one program), which two workers would each compile
pytestmark = pytest.mark.xdist_group("fitting")

SOLVER = gj.Solver()
LIGAMENTS = ("ACL", "PCL", "MCL")
N_RECOVERY = 120  # frames of the noiseless recovery trials


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def pps_noisy():
    """200-frame PPS trial with 1 mm noise and 5 mm soft-tissue artefact."""
    model, trial, truth = gj.synthetic.walking_trial(joints="PPS", n_frames=200, noise_mm=1.0, sta_mm=5.0, seed=1)
    markers = jnp.asarray(as_marker_array(trial, model))
    par = parametrisation(model, ("knee", "ankle"))

    def loss(p):
        return marker_loss(par.apply(model, p), markers, SOLVER)

    vg = jax.jit(jax.value_and_grad(loss))
    return {
        "model": model,
        "markers": markers,
        "par": par,
        "fwd": lambda p: vg(p)[0],  # the loss by the program that gives the gradient: one compilation, not two
        "vg": vg,
    }


@pytest.fixture(scope="module")
def sps_clean():
    return gj.synthetic.walking_trial(joints="SPS", n_frames=N_RECOVERY, seed=0)


def _perturbed(model, rng, points_mm=0.0, lengths=0.05):
    c = gj.mechanism_constants(model, "knee")
    ch = {}
    for lig in LIGAMENTS:
        ch[f"{lig}_length"] = float(c[f"{lig}_length"]) * (1 + lengths * rng.choice([-1.0, 1.0]))
        if points_mm:
            ch[f"{lig}_origin"] = np.asarray(c[f"{lig}_origin"]) + rng.uniform(-points_mm, points_mm, 3)
            ch[f"{lig}_insertion"] = np.asarray(c[f"{lig}_insertion"]) + rng.uniform(-points_mm, points_mm, 3)
    return gj.with_mechanism_constants(model, "knee", **ch), ch


def _truth_dict(model, keys):
    c = gj.mechanism_constants(model, "knee")
    return {k: np.asarray(c[k.split(".", 1)[1]]) for k in keys}


# --------------------------------------------------------------------------- parameters


def test_resolve_params_names_elements_globs_and_errors():
    model = gj.synthetic.subject_model("PPS")
    knee = resolve_params(model, "knee")
    assert len(knee) == 2 * 4 + 3 * 3 and knee[0].startswith("knee.")
    assert resolve_params(model, "knee.ACL") == ("knee.ACL_origin", "knee.ACL_insertion", "knee.ACL_length")
    assert resolve_params(model, "knee.*_length") == ("knee.ACL_length", "knee.PCL_length", "knee.MCL_length")
    assert resolve_params(model, ("knee.ACL_length", "knee.ACL")) == (
        "knee.ACL_length",
        "knee.ACL_origin",
        "knee.ACL_insertion",
    )
    assert len(resolve_params(model, ("knee", "ankle"))) == len(knee) + 3 * 4 + 2 * 3
    with pytest.raises(gj.FittingError, match="valid names"):
        resolve_params(model, "knee.LCL_length")
    with pytest.raises(gj.FittingError, match="no joint"):
        resolve_params(model, "elbow")
    with pytest.raises(gj.FittingError, match="spherical|S joint|parallel"):
        resolve_params(gj.synthetic.subject_model("SPS"), "ankle")


def test_parametrisation_is_valid_by_construction():
    model = gj.synthetic.subject_model("PPS")
    par = parametrisation(model, ("knee", "ankle"))
    start = gj.mechanism_constants(model, "knee")
    vals0 = par.values(jnp.zeros(par.n))
    for c, v in zip(par.consts, vals0):
        if c.joint == "knee":
            np.testing.assert_allclose(v, start[c.name], atol=1e-12)
    # huge parameters: still valid constants
    p = jnp.asarray(np.random.default_rng(0).normal(scale=500.0, size=par.n))
    b = float(par.bound)
    assert abs(b - 20.0 * float(model.length[1]) / REFERENCE_SHANK_LENGTH) < 1e-12
    for c, v, v0 in zip(par.consts, par.values(p), par.start):
        v = np.asarray(v)
        if c.kind == "length":
            assert v > 0
        elif c.kind == "normal":
            assert abs(np.linalg.norm(v) - 1) < 1e-12
        else:
            assert np.max(np.abs(v - np.asarray(v0))) <= b + 1e-9
    # a normal's two parameters tilt it by about 1 degree per unit
    k = par.labels().index("knee.medial_normal[tilt1]")
    n = np.asarray(par.values(jnp.zeros(par.n).at[k].set(1.0))[[c.key for c in par.consts].index("knee.medial_normal")])
    assert abs(np.degrees(np.arccos(np.dot(n, np.asarray(start["medial_normal"])))) - 1.0) < 1e-3
    assert abs(NORMAL_UNIT - np.pi / 180) < 1e-15
    # the model built from p solves the same constraint functions
    m2 = par.apply(model, p)
    assert isinstance(m2, gj.Model) and m2.joint("knee").n_equations == 5


# --------------------------------------------------------------------------- gradients (acceptance)


def test_gradient_matches_central_fd_for_every_constant(pps_noisy):
    """d loss / d constant (reverse mode through the solver's implicit rule) vs central FD, 200 frames with
    noise and artefact, every knee and ankle constant (along a random direction of its own
    parameters), relative error <= 1e-5 (float64). Every scalar parameter one by one:
    ``python benchmarks/bench_gradient.py --fd full``."""
    model, markers, par = pps_noisy["model"], pps_noisy["markers"], pps_noisy["par"]
    assert markers.shape[0] == 200
    p0 = jnp.zeros(par.n)
    value, g = pps_noisy["vg"](p0)
    g = np.asarray(g)
    assert np.all(np.isfinite(g))
    rng = np.random.default_rng(0)
    dirs, k = [], 0
    for c in par.consts:
        d = np.zeros(par.n)
        v = rng.normal(size=c.size)
        d[k : k + c.size] = v / np.linalg.norm(v)
        dirs.append(d)
        k += c.size
    assert len(dirs) == len(resolve_params(model, ("knee", "ankle"))) == 35
    h = 1e-4
    fwd = pps_noisy["fwd"]
    fd = np.array([(float(fwd(p0 + h * jnp.asarray(d))) - float(fwd(p0 - h * jnp.asarray(d)))) / (2 * h) for d in dirs])
    an = np.array([g @ d for d in dirs])
    rel = np.abs(an - fd) / np.maximum(np.abs(fd), 1e-3 * np.max(np.abs(fd)))
    worst = int(np.argmax(rel))
    print(
        f"FD check: {len(dirs)} constants, max rel error {rel.max():.2e} ({par.consts[worst].key}), median {np.median(rel):.1e}"
    )
    assert rel.max() <= 1e-5, (par.consts[worst].key, an[worst], fd[worst])


@pytest.mark.slow
def test_forward_mode_layer_matches_solver_vjp_on_noisy_trial(pps_noisy):
    """The forward-mode Jacobian of the fit's residuals (what the optimiser uses) gives the
    same gradient as reverse mode through marker_loss, for every knee and ankle parameter."""
    model, markers, par = pps_noisy["model"], pps_noisy["markers"], pps_noisy["par"]
    p0 = jnp.zeros(par.n)
    g = np.asarray(pps_noisy["vg"](p0)[1])
    prob = MarkerProblem(
        model=model,
        layout=par,
        markers=markers,
        q_init=jnp.full((200, 4, 12), jnp.nan),
        use=jnp.ones(200, bool),
        reg=jnp.asarray(0.0),
        solver=SOLVER,
    )

    @jax.jit
    def grad_fwd(p):
        r, lin, _ = jax.linearize(lambda z: residuals(z, prob), p, has_aux=True)
        J = jax.vmap(lin, out_axes=1)(jnp.eye(p.shape[0]))
        return 2.0 * J.T @ r

    np.testing.assert_allclose(np.asarray(grad_fwd(p0)), g, rtol=1e-9, atol=1e-9 * np.max(np.abs(g)))


@pytest.mark.slow  # a timing: its figure belongs to benchmarks/bench_gradient.py --solver kkt (same check, <= 3)
def test_gradient_costs_at_most_three_forward_solves(pps_noisy):
    """With the KKT-Newton solve (the per-frame linear algebra that the implicit rule reuses),
    value_and_grad costs at most 3 forward solves. (The default solver's rigid-segment SQP
    forward solve is far cheaper than a KKT solve, so against it the ratio is larger, although
    its value_and_grad costs less than one KKT solve: ``python benchmarks/bench_gradient.py``
    with and without ``--solver kkt``.)"""
    model, markers, par = pps_noisy["model"], pps_noisy["markers"], pps_noisy["par"]
    kkt = gj.Solver(method=gj.KKTNewton(), fallback=())

    def loss(p):
        return marker_loss(par.apply(model, p), markers, kkt)

    fwd, vg = jax.jit(loss), jax.jit(jax.value_and_grad(loss))
    p0 = jnp.zeros(par.n)
    jax.block_until_ready(fwd(p0))
    jax.block_until_ready(vg(p0))
    t_f, t_g = np.inf, np.inf
    for _ in range(5):  # interleaved, best of 5: load from other processes affects both alike
        t0 = time.perf_counter()
        jax.block_until_ready(fwd(p0))
        t_f = min(t_f, time.perf_counter() - t0)
        t0 = time.perf_counter()
        jax.block_until_ready(vg(p0))
        t_g = min(t_g, time.perf_counter() - t0)
    print(f"forward {t_f:.3f} s, value_and_grad {t_g:.3f} s, ratio {t_g / t_f:.2f}")
    assert t_g <= 3.0 * t_f


@pytest.mark.slow
def test_solved_q_forward_mode_matches_reverse_mode():
    """q of gojax.solver.solve_arrays through the one implicit rule: the forward-mode
    derivative (what the Levenberg-Marquardt Jacobian uses) equals the reverse-mode one."""
    model, trial, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=20, noise_mm=1.0, sta_mm=3.0, seed=3)
    m = jnp.asarray(as_marker_array(trial, model))
    par = parametrisation(model, "knee.*_length")
    w = jnp.asarray(np.random.default_rng(0).normal(size=(20, 4, 12)))

    def f(p):
        sol = solve_arrays(par.apply(model, p), SOLVER, m, None)
        return jnp.sum(w * jnp.where(sol.converged[:, None, None], sol.q, 0.0))

    p0 = jnp.zeros(par.n)
    reverse = jax.jit(jax.grad(f))(p0)
    forward = jax.jit(jax.jacfwd(f))(p0)
    np.testing.assert_allclose(forward, reverse, rtol=1e-10, atol=1e-12)


# --------------------------------------------------------------------------- synthetic recovery (acceptance)


def test_recovery_of_ligament_lengths(sps_clean, capsys):
    model, trial, _ = sps_clean
    start, _ = _perturbed(model, np.random.default_rng(0), points_mm=0.0)
    cal, hist = fit_mechanism(start, trial, params="knee.*_length", regularisation=0.0, steps=15, initial="markers")
    out = capsys.readouterr().out
    assert "fit_mechanism [" in out and "loss" in out  # the progress bar
    true = gj.mechanism_constants(model, "knee")
    got = gj.mechanism_constants(cal, "knee")
    for lig in LIGAMENTS:
        err = abs(float(got[f"{lig}_length"]) - float(true[f"{lig}_length"]))
        print(
            f"{lig} length error {err:.2e} mm (started {abs(float(gj.mechanism_constants(start, 'knee')[f'{lig}_length']) - float(true[f'{lig}_length'])):.2f} mm off)"
        )
        assert err < 0.1
    name = next(iter(hist.after))
    assert hist.after[name]["rms_mm"] < 1e-3 < hist.before[name]["rms_mm"]
    assert hist.after[name]["n_converged"] == N_RECOVERY and not any(hist.excluded_frames.values())
    assert all(hist.valid.values())
    ident = hist.identifiability
    assert ident.n_null == 0 and set(ident.identifiable) == set(hist.params)
    # history: JSON-friendly and a figure
    d = json.loads(json.dumps(hist.to_dict()))
    assert d["loss"][0] > d["loss"][-1] and len(d["loss"]) == hist.n_steps
    fig = hist.plot()
    assert fig.axes


def test_recovery_with_attachment_points(sps_clean):
    """Lengths +-5 % and attachment points up to 3 mm off per coordinate: the marker residual
    falls by far more than half; in the directions the data determine, the constants come
    back within 0.5 mm; the undetermined ones are reported with why."""
    model, trial, _ = sps_clean
    start, ch = _perturbed(model, np.random.default_rng(1), points_mm=3.0)
    cal, hist = fit_mechanism(
        start,
        trial,
        params=("knee.ACL", "knee.PCL", "knee.MCL"),
        regularisation=0.0,
        steps=40,
        initial="markers",
        progress=False,
    )
    name = next(iter(hist.after))
    before, after = hist.before[name]["rms_mm"], hist.after[name]["rms_mm"]
    print(f"marker RMS {before:.3f} -> {after:.4f} mm")
    assert after < 0.5 * before
    assert after < 0.05
    ident = hist.identifiability
    truth = _truth_dict(model, hist.params)
    e_start = -hist.to_scaled(truth)
    e_final = hist.to_scaled(hist.final) - hist.to_scaled(truth)
    det0, und0 = ident.split(e_start)
    det1, und1 = ident.split(e_final)
    print(f"error in determined directions {det0:.2f} -> {det1:.3f} mm; in undetermined {und0:.2f} -> {und1:.2f} mm")
    print(ident.summary())
    assert 0 < ident.n_null < len(ident.labels)
    assert det1 < 0.5 and det1 < 0.1 * det0
    # every constant classified identifiable is back within 0.5 mm
    for key in ident.identifiable:
        assert np.linalg.norm(np.atleast_1d(hist.final[key] - truth[key])) < 0.5, key
    # the report says which constants are not identifiable, and why
    assert ident.not_identifiable
    assert any("1-DoF path" in e for e in ident.explanations)
    assert all(hist.valid.values())


def test_fit_with_noise_and_artefact_reduces_error_against_truth():
    model, trial, truth = gj.synthetic.walking_trial(
        joints="SPS", n_frames=N_RECOVERY, noise_mm=1.0, sta_mm=5.0, seed=2
    )
    start, _ = _perturbed(model, np.random.default_rng(4), points_mm=0.0)
    cal, hist = fit_mechanism(
        start, trial, params="knee.*_length", regularisation=0.0, steps=15, initial="markers", progress=False
    )
    true = gj.mechanism_constants(model, "knee")
    e0 = np.array(
        [float(gj.mechanism_constants(start, "knee")[f"{lg}_length"]) - float(true[f"{lg}_length"]) for lg in LIGAMENTS]
    )
    e1 = np.array(
        [float(gj.mechanism_constants(cal, "knee")[f"{lg}_length"]) - float(true[f"{lg}_length"]) for lg in LIGAMENTS]
    )

    # kinematics against the true bone motion
    def knee_error(m):
        sol = gj.solve(m, trial, SOLVER)
        a = np.asarray(gj.joint_kinematics(m, sol.q).angles["knee"])
        b = np.asarray(gj.joint_kinematics(model, truth.q).angles["knee"])
        return float(np.sqrt(np.nanmean((a - b) ** 2)))

    k0, k1 = knee_error(start), knee_error(cal)
    print(f"length errors {np.round(e0, 2)} -> {np.round(e1, 3)} mm; knee angle RMS error {k0:.3f} -> {k1:.3f} deg")
    assert np.linalg.norm(e1) < 0.5 * np.linalg.norm(e0)
    assert k1 < k0
    name = next(iter(hist.after))
    assert hist.after[name]["rms_mm"] < hist.before[name]["rms_mm"]


def test_regularisation_pulls_towards_the_prior(sps_clean):
    model, trial, _ = sps_clean
    start, _ = _perturbed(model, np.random.default_rng(0), points_mm=0.0)
    # prior = the truth: with a strong regularisation the lengths go there even without data pull
    cal, hist = fit_mechanism(
        start,
        trial,
        params="knee.*_length",
        regularisation=1e3,
        steps=15,
        initial="markers",
        prior=model,
        progress=False,
    )
    assert hist.reg_loss[-1] < hist.reg_loss[0]
    true = gj.mechanism_constants(model, "knee")
    got = gj.mechanism_constants(cal, "knee")
    assert max(abs(float(got[f"{lg}_length"]) - float(true[f"{lg}_length"])) for lg in LIGAMENTS) < 0.1


def test_fit_mechanism_argument_errors(sps_clean):
    model, trial, _ = sps_clean
    with pytest.raises(gj.InputError, match="trials"):
        fit_mechanism(model, None, params="knee.ACL_length")
    with pytest.raises(gj.InputError, match="regularisation"):
        fit_mechanism(model, trial, params="knee.ACL_length", regularisation=-1.0)
    with pytest.raises(gj.InputError, match="unknown loss"):
        fit_mechanism(model, trial, params="knee.ACL_length", loss="angles")
    with pytest.raises(gj.InputError, match="optimizer"):
        fit_mechanism(model, trial, params="knee.ACL_length", optimizer="adam")
    with pytest.raises(gj.InputError, match="build_model"):
        fit_mechanism(trial, trial)
    with pytest.raises(gj.FittingError, match="spherical|parallel"):
        fit_mechanism(model, trial, params="ankle")


# --------------------------------------------------------------------------- application: eq. (6) ankle vs Di Gregorio


def _digregorio_model(model):
    geom = (model.length, model.alpha, model.beta, model.gamma)
    scale = float(model.length[1]) / REFERENCE_SHANK_LENGTH
    dg = mechanism_joint("digregorio2007", geom, side="right", scale=scale)
    return eqx.tree_at(lambda m: m.joints, model, tuple(dg if j.name == "ankle" else j for j in model.joints))


def test_equation6_ankle_fitted_to_digregorio_path():
    model = gj.synthetic.subject_model("PPS")
    flex = np.linspace(-30.0, 20.0, 21)
    target = PathTarget.from_model(_digregorio_model(model), "ankle", flex, source="Di Gregorio 2007")
    cal, hist = fit_mechanism(model, None, params="ankle", loss=target, regularisation=0.0, steps=40, progress=False)
    b, a = hist.before[next(iter(hist.before))], hist.after[next(iter(hist.after))]
    print(
        f"eq-6 ankle vs Di Gregorio path: {b['angle_rms_deg']:.3f} -> {a['angle_rms_deg']:.4f} deg, "
        f"{b['displacement_rms_mm']:.3f} -> {a['displacement_rms_mm']:.4f} mm"
    )
    assert b["angle_rms_deg"] > 0.5 and b["displacement_rms_mm"] > 0.2
    assert a["angle_rms_deg"] < 0.1 * b["angle_rms_deg"] and a["displacement_rms_mm"] < 0.1 * b["displacement_rms_mm"]
    assert all(hist.valid.values()) and a["n_converged"] == len(flex)
    # the fitted mechanism's own host path agrees
    p2 = gj.mechanism_path(cal, "ankle", flex)
    assert np.all(p2.converged)
    assert np.sqrt(np.mean((p2.angles[:, 1:] - target.angles[:, 1:]) ** 2)) < 0.1 * b["angle_rms_deg"]
    # the contact planes' exact gauges are found (3 per contact)
    assert hist.identifiability.n_gauge == 9


@pytest.mark.slow
def test_passive_path_gradient_matches_fd():
    """The differentiable passive path: equal to gj.mechanism_path, gradient = central FD."""
    model = gj.synthetic.subject_model("PPS")
    par = parametrisation(model, "ankle.TiCaL")
    flex = np.array([-20.0, -5.0, 10.0])

    def f(p):
        ang, disp, _, _ = passive_path(par.apply(model, p), "ankle", flex)
        return jnp.sum(ang[:, 1:] ** 2) + jnp.sum(disp**2)

    ang, disp, _, res = passive_path(model, "ankle", flex)
    host = gj.mechanism_path(model, "ankle", flex)
    np.testing.assert_allclose(np.asarray(ang), host.angles, atol=1e-9)
    np.testing.assert_allclose(np.asarray(disp), host.displacements, atol=1e-9)
    assert np.all(np.asarray(res) < 1e-9)
    p0 = jnp.zeros(par.n)
    g = np.asarray(jax.grad(f)(p0))
    h = 1e-5
    fd = np.array([(float(f(p0.at[i].add(h))) - float(f(p0.at[i].add(-h)))) / (2 * h) for i in range(par.n)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))


# --------------------------------------------------------------------------- real data (gojax fit)


def test_fit_mechanism_files_on_real_data(tmp_path):
    static = shared_data("c3dorg_ist_static_gait", "Static_Pose.c3d")
    gait = shared_data("c3dorg_ist_static_gait", "Gait_with_EMG.c3d")
    res = fit_mechanism_files(static, [gait], model="SPS", params=("knee",), out=tmp_path, steps=6, progress=False)
    hist = res["history"]
    name = next(iter(hist.after))
    before, after = hist.before[name]["rms_mm"], hist.after[name]["rms_mm"]
    print(f"IST gait, SPS knee: marker RMS {before:.3f} -> {after:.3f} mm; valid {hist.valid}")
    assert after < before
    assert all(hist.valid.values())
    for f in ("constants.json", "residuals.json", "history.json", "loss_history.png"):
        assert (tmp_path / f).stat().st_size > 0
    consts = json.loads((tmp_path / "constants.json").read_text())
    assert set(consts["final"]) == set(hist.params) and "mm" in consts["units"]
    resid = json.loads((tmp_path / "residuals.json").read_text())
    assert resid["after"][name]["rms_mm"] == pytest.approx(after)
