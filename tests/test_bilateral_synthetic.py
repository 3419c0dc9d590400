"""Both lower limbs on the synthetic subject (issue 16): the bilateral model recovers the known
motion of both legs as well as the single-limb model recovers one; the study and the fitting of
mechanism constants take the bilateral model.

The trial is ``gj.synthetic.walking_trial(joints, side="both")``: the right limb exactly as
``side="right"`` generates it, the mirrored left limb half a gait cycle later, on one pelvis,
every marker with 2 mm noise and soft-tissue artefact (10 mm peak on the thigh). The reference
of each side's errors is the single-limb model of that side solved on the *same* markers (the
same noise and artefact draw), both against the truth the generator knows.

About 3.5 min on a busy 2-core machine (197-213 s, load average 2-4), nearly all of it
compiling: per joint model the bilateral and the single-limb solvers (the left limb's reuses the
right's program) and, for PPS, the passive paths that generate the trial; then the gradient's.
The slow-marked fit (``-m slow``) adds about 100 s.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gojax as gj
from gojax import study
from gojax.fitting import parametrisation
from gojax.fitting._losses import _marker_residuals
from gojax.model import RIGHT_LIMB, limb_indices
from gojax.solver import as_marker_array

# one worker runs the module, so that its module-scoped solves run once
pytestmark = pytest.mark.xdist_group("bilateral_synthetic")

# the simplest model, and the one with both parallel mechanisms and the staged start
MODELS = ("SSS", "PPS")
# the recovery of both legs: PPS with -m slow (tests/test_cli_bilateral.py solves it on real data by default)
RECOVERY_MODELS = ("SSS", pytest.param("PPS", marks=pytest.mark.slow))
FRAMES = 256  # 2.3 gait cycles at 0.9 Hz; one 256-frame chunk of the solver
NOISE_MM, STA_MM = 2.0, 10.0
#: How much worse (deg RMS) the bilateral solve may be than the single-limb one, per joint angle.
#: The two solves differ only through the pelvis: the bilateral one fits it to both legs' markers
#: (two hips pull on it), the single-limb one to its own leg's. With the pelvis markers' artefact
#: (5 mm peak) the pelvis, hence the hip centre that carries the thigh, can differ by a few mm;
#: 3.5 mm at the proximal end of a 0.4 m thigh turns it by 0.5 deg, which reaches the hip and
#: the knee angles. Measured here (256 frames, seed 0): the bilateral solve at most 0.02 deg worse
#: (SSS right ankle FE), and better at the hip (AA 0.4-0.6 vs 0.6-0.9 deg: two hips locate the
#: pelvis); with 300 frames, at most 0.21 deg worse (SSS right knee IER).
MARGIN_DEG = 0.5
#: ... and averaged over the nine angles of a side, the bilateral solve may not be worse by more
#: than this (measured: -0.06 to -0.04 deg here, up to +0.02 with 300 frames): the shared pelvis
#: does not cost accuracy overall.
MEAN_MARGIN_DEG = 0.1
#: Absolute bounds (deg RMS against the truth) at this noise and artefact: flexion is well
#: determined; axial rotations and ab/adduction, small angles driven by the artefact, less so
#: (the hip's internal rotation with a spherical knee worst: about 3 deg).
ABSOLUTE_DEG = {"FE": 1.5, "AA": 3.0, "IER": 4.0}
PHI_TOL = 1e-10


def _rms(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def _check_solution(sol, what):
    assert bool(np.all(np.asarray(sol.converged))), f"{what}: {sol.report()}"
    assert float(np.max(np.asarray(sol.constraint_residual))) <= PHI_TOL, f"{what}: {sol.report()}"


@pytest.fixture(scope="module", params=RECOVERY_MODELS)
def solved(request):
    """Per joint model: the bilateral trial and its truth, the bilateral solve and each side's
    single-limb solve of the same markers, and their wall seconds (compile included)."""
    joints = request.param
    model, trial, truth = gj.synthetic.walking_trial(
        joints, n_frames=FRAMES, side="both", noise_mm=NOISE_MM, sta_mm=STA_MM, seed=0
    )
    t0 = time.perf_counter()
    both = gj.solve(model, trial)
    seconds = {"both": time.perf_counter() - t0}
    single = {}
    for side in ("right", "left"):
        m = gj.synthetic.subject_model(joints, side)
        t0 = time.perf_counter()
        single[side] = (m, gj.solve(m, trial))  # the trial's other limb's markers are not the model's: ignored
        seconds[side] = time.perf_counter() - t0
    return {"joints": joints, "model": model, "truth": truth, "both": both, "single": single, "seconds": seconds}


# --------------------------------------------------------------------------- the synthetic subject


def test_bilateral_trial_is_the_right_trial_plus_a_left_limb_half_a_cycle_later():
    """The right limb of ``side="both"`` is ``side="right"``'s to the bit (markers with their noise,
    truth); the truth satisfies the bilateral model's constraints and its markers are the model's;
    the left knee and ankle angles are the right ones half a cycle later (cadence 1 Hz at 100 Hz:
    50 frames), which are also the mirrored single-limb subject's (``side="left"``)."""
    kw = dict(joints="SSS", n_frames=200, noise_mm=1.0, sta_mm=5.0, seed=4, cadence_hz=1.0)
    model, trial, truth = gj.synthetic.walking_trial(side="both", **kw)
    _, right, truth_r = gj.synthetic.walking_trial(side="right", **kw)
    _, left, truth_l = gj.synthetic.walking_trial(side="left", **kw)
    assert model.segment_names == gj.model.BILATERAL_SEGMENTS and model.joint_models == {"right": "SSS", "left": "SSS"}
    assert truth.q.shape == (200, 7, 12) and trial.markers.shape == (200, model.n_markers, 3)
    assert set(trial.labels) == set(model.marker_labels)
    np.testing.assert_array_equal(trial.select(list(right.labels)), right.markers)
    np.testing.assert_array_equal(truth.q[:, list(RIGHT_LIMB)], truth_r.q)
    assert float(np.max(np.abs(np.asarray(gj.model.constraints(model, truth.q))))) <= 1e-12
    order = [trial.labels.index(lab) for lab in model.marker_labels]
    np.testing.assert_allclose(np.asarray(gj.model.model_markers(model, truth.q)), truth.markers[:, order], atol=1e-12)
    a, a_l = truth.angles, truth_l.angles
    for col in ("knee_FE", "knee_AA", "knee_IER", "ankle_FE", "ankle_AA", "ankle_IER"):
        np.testing.assert_allclose(a[f"left_{col}"][:150], a[f"right_{col}"][50:], atol=1e-9, err_msg=col)
        np.testing.assert_allclose(a[f"left_{col}"][:150], a_l[col][50:], atol=1e-9, err_msg=col)
    assert np.ptp(a["left_knee_FE"]) > 50.0  # the left knee does walk
    np.testing.assert_allclose(truth.drivers["left_knee_FE"][:150], truth.drivers["right_knee_FE"][50:], atol=1e-12)
    with pytest.raises(gj.InputError, match="right', 'left' or 'both"):
        gj.synthetic.walking_trial(side="middle", n_frames=2)


# --------------------------------------------------------------------------- recovery of both legs


def test_bilateral_solve_recovers_both_legs_as_well_as_single_limb_solves(solved, capsys):
    """Per side and joint angle: RMS error of the bilateral solve against the truth within
    :data:`MARGIN_DEG` of the single-limb solve's on the same markers (and within
    :data:`MEAN_MARGIN_DEG` on average over the side's nine angles), both under
    :data:`ABSOLUTE_DEG`; every frame of every solve converged with max |Phi| <= 1e-10."""
    joints, model, truth = solved["joints"], solved["model"], solved["truth"]
    _check_solution(solved["both"], f"{joints} bilateral")
    both = gj.joint_kinematics(model, solved["both"].q).table()
    lines = []
    for side in ("right", "left"):
        m, sol = solved["single"][side]
        _check_solution(sol, f"{joints} {side} single limb")
        single = gj.joint_kinematics(m, sol.q).table()
        # the truth of the single-limb model is the bilateral truth's, on that limb's segments
        truth_single = gj.joint_kinematics(m, truth.q[:, list(limb_indices(model, side))]).table()
        diffs = []
        for col in study.ANGLE_COLUMNS:
            true = truth.angles[f"{side}_{col}"]
            np.testing.assert_allclose(truth_single[col], true, atol=1e-9, err_msg=col)
            e_both, e_single = _rms(both[f"{side}_{col}"], true), _rms(single[col], true)
            lines.append(f"{joints} {side:5} {col:9} bilateral {e_both:5.2f}  single {e_single:5.2f} deg")
            bound = ABSOLUTE_DEG[col.split("_")[1]]
            assert e_single <= bound and e_both <= bound, (side, col, e_both, e_single, bound)
            assert e_both <= e_single + MARGIN_DEG, (side, col, e_both, e_single)
            diffs.append(e_both - e_single)
        assert np.mean(diffs) <= MEAN_MARGIN_DEG, (side, diffs)
    s = solved["seconds"]
    with capsys.disabled():
        print(
            f"\n{joints}: solve seconds (compile included) bilateral {s['both']:.1f}, right {s['right']:.1f}, "
            f"left {s['left']:.1f}\n" + "\n".join(lines)
        )


def test_compare_models_with_both_limbs():
    """``compare_models(side="both")``: every model is the bilateral one, tables per side, each
    side normalised to its own gait cycles. (After the recovery tests, its solves are compiled.)"""
    _, trial, _ = gj.synthetic.walking_trial(
        MODELS[-1], n_frames=FRAMES, side="both", noise_mm=NOISE_MM, sta_mm=STA_MM, seed=0
    )
    comp = study.compare_models(lambda j: gj.synthetic.subject_model(j, "both"), [trial], models=MODELS, side="both")
    assert comp.side == "both" and comp.sides == ("right", "left")
    pair = f"{MODELS[1]}-{MODELS[0]}"
    assert list(comp.table1) == [pair, "Average"]
    assert set(comp.table1[pair]) == {f"{s}_{c}" for s in ("right", "left") for c in study.ANGLE_COLUMNS}
    cols, rows = comp.table_rows(1, "left")
    assert cols == study.ANGLE_COLUMNS and rows[0][1] == [comp.table1[pair][f"left_{c}"] for c in cols]
    for side in ("right", "left"):
        n, source = comp.cycles_of(trial.name, side)
        assert n >= 1 and source.startswith("kinematics"), (side, n, source)
    # the PPS knee rolls back, the SSS one cannot: the displacement differences show it on both sides
    assert comp.table2[pair]["right_knee_AP"] > 1.0 and comp.table2[pair]["left_knee_AP"] > 1.0
    with pytest.raises(gj.InputError, match="name a side"):
        comp.table_rows(1)
    with pytest.raises(gj.InputError, match="builder of right models"):
        study.compare_models(gj.synthetic.subject_model, [trial], models=("SSS",), side="both")


# --------------------------------------------------------------------------- fitting through the bilateral solve


def test_fit_parameters_of_a_bilateral_model_name_the_side():
    model = gj.synthetic.subject_model("PPS", "both")
    with pytest.raises(gj.FittingError, match="name the side .'right_knee' or 'left_knee'"):
        parametrisation(model, "knee")
    par = parametrisation(model, ("right_knee.ACL_length", "left_ankle"))
    assert par.keys[0] == "right_knee.ACL_length" and all(k.startswith("left_ankle.") for k in par.keys[1:])
    # the points' bound scales with the fitted limbs' shank (both limbs: their mean), as a single limb's
    single = parametrisation(gj.synthetic.subject_model("PPS", "right"), "knee")
    assert float(par.bound) == pytest.approx(float(single.bound), rel=1e-12)


@pytest.mark.slow  # the single-limb gradient checks (tests/test_fitting.py) run by default, on the same rule
def test_gradient_through_the_bilateral_solve_matches_central_fd():
    """d(marker loss)/d(right-knee constants) through the seven-segment solve (the implicit rule),
    against central finite differences: the ACL length and the PCL origin along a random
    direction, relative error <= 1e-5 (as tests/test_fitting.py's single-limb check). No fallback
    method (every frame converges without one; one program less to compile), and the differences
    taken with the value of the same compiled ``value_and_grad``."""
    model, trial, _ = gj.synthetic.walking_trial(
        "PPS", n_frames=24, side="both", noise_mm=NOISE_MM, sta_mm=STA_MM, seed=2
    )
    markers = jnp.asarray(as_marker_array(trial, model))
    par = parametrisation(model, ("right_knee.ACL_length", "right_knee.PCL_origin"))
    assert par.n == 4

    solver = gj.Solver(fallback=())

    def loss(p):  # gojax.fitting.marker_loss, with the count of converged frames
        r, _, sol = _marker_residuals(par.apply(model, p), solver, markers, None)
        n = jnp.sum(sol.converged)
        return jnp.sum(r**2) / jnp.maximum(n, 1), n

    vg = jax.jit(jax.value_and_grad(loss, has_aux=True))
    fwd = lambda p: vg(p)[0][0]  # noqa: E731
    p0 = jnp.zeros(par.n)
    (_, n_converged), g = vg(p0)
    assert int(n_converged) == markers.shape[0]
    g = np.asarray(g)
    v = np.random.default_rng(0).normal(size=3)
    dirs = [np.eye(4)[0], np.concatenate([[0.0], v / np.linalg.norm(v)])]
    h = 1e-4
    fd = np.array([(float(fwd(p0 + h * jnp.asarray(d))) - float(fwd(p0 - h * jnp.asarray(d)))) / (2 * h) for d in dirs])
    an = np.array([g @ d for d in dirs])
    assert np.all(np.abs(fd) > 1e-6), fd  # the loss does depend on the right knee's constants
    np.testing.assert_allclose(an, fd, rtol=1e-5)


@pytest.mark.slow  # about 2 min, nearly all compiling the fit's loop
def test_fit_mechanism_recovers_right_knee_ligaments_of_a_bilateral_model():
    """``gj.fit_mechanism`` on a model of both limbs (right SPS, left SSS: the per-side joint
    models of the synthetic subject): the right knee's ligament lengths perturbed by +-5 % come
    back within 1e-6 mm on a noiseless trial (measured: 1e-11 mm in 8 steps)."""
    model, trial, _ = gj.synthetic.walking_trial({"right": "SPS", "left": "SSS"}, n_frames=60, side="both", seed=0)
    true = gj.mechanism_constants(model, "right_knee")
    start = gj.with_mechanism_constants(
        model, "right_knee", ACL_length=float(true["ACL_length"]) * 1.05, PCL_length=float(true["PCL_length"]) * 0.95
    )
    fitted, hist = gj.fit_mechanism(start, trial, params="right_knee.*_length", regularisation=0.0, progress=False)
    assert hist.params == ("right_knee.ACL_length", "right_knee.PCL_length", "right_knee.MCL_length")
    assert hist.valid["all_frames_solved"] and hist.final_loss < 1e-12 * hist.initial_loss
    got = gj.mechanism_constants(fitted, "right_knee")
    for k in ("ACL_length", "PCL_length", "MCL_length"):
        assert float(got[k]) == pytest.approx(float(true[k]), abs=1e-6), k
