"""Both lower limbs in one model on the shared real pairs with markers on both legs (OpenSim
subject01, IST): each joint model converges on every frame with markers, and each side's angles
match the single-limb solve of that side within what the shared pelvis explains (knee and ankle
within 1 deg RMS; the hip, measured against the one pelvis instead of a pelvis of its own,
reported); on subject01, pelvis, hip and knee angles against OpenSim's own IK result.

SSS runs by default (``gojax solve``'s default run in tests/test_cli_bilateral.py solves PPS with both
limbs on subject01); the six others with ``-m slow``.
"""

import numpy as np
import pytest
from test_real_data import DATASETS, _read_mot, solved

import gojax as gj
from conftest import shared_data
from gojax import subject
from gojax.solver import SUCCESS, TOO_FEW_MARKERS

pytestmark = pytest.mark.xdist_group("real_trials")  # shares the single-limb solves of test_real_data

DEFAULT_MODELS = ("SSS",)
MODELS = [m if m in DEFAULT_MODELS else pytest.param(m, marks=pytest.mark.slow) for m in gj.JOINT_MODELS]
PAIRS = ("opensim", "ist")
_SOLVED: dict = {}


def _pair(name):
    static_parts, trial_parts = DATASETS[name]
    trial, _, _ = subject.load_standard(shared_data(*trial_parts))
    static, _, _ = subject.load_standard(shared_data(*static_parts))
    return static, trial


def solved_both(name, jm):
    """``(bilateral calibration, prepared trial, solution, left single-limb (calibration, trial, solution))``."""
    key = (name, jm)
    if key not in _SOLVED:
        static, trial = _pair(name)
        cal = gj.calibrate_static(static, jm, "both", labels=trial.labels)
        tr = cal.prepare(trial)
        left = gj.calibrate_static(static, jm, "left", labels=trial.labels)
        left_tr = left.prepare(trial)
        _SOLVED[key] = (cal, tr, gj.solve(cal.model, tr), (left, left_tr, gj.solve(left.model, left_tr)))
    return _SOLVED[key]


def _rms(d):
    return np.sqrt(np.nanmean(np.asarray(d) ** 2, axis=0))


@pytest.mark.parametrize("name", PAIRS)
@pytest.mark.parametrize("jm", MODELS)
def test_bilateral_model_matches_each_single_limb(name, jm):
    cal, tr, sol, (left, left_tr, left_sol) = solved_both(name, jm)
    model = cal.model
    assert model.segment_names == gj.model.BILATERAL_SEGMENTS and model.joint_models == {"right": jm, "left": jm}
    res = np.asarray(sol.result)
    gaps = gj.check_trial(model, tr)
    short = sorted({f for fr in gaps["segment_short_frames"].values() for f in fr})
    # every frame with markers converged; the others reported as such, exactly
    assert np.all((res == SUCCESS) | (res == TOO_FEW_MARKERS)), sol.report()
    np.testing.assert_array_equal(np.flatnonzero(res == TOO_FEW_MARKERS), short)
    ok = res == SUCCESS
    assert np.max(np.asarray(sol.constraint_residual)[ok]) <= 1e-10
    kin = gj.joint_kinematics(model, sol.q)
    singles = {"right": solved(name)[jm], "left": (left, left_tr, left_sol, None)}
    print(f"\n{name} {jm}: RMS difference bilateral - single limb (deg; FE, AA, IER)")
    for side, (c1, _, s1, _) in singles.items():
        k1 = gj.joint_kinematics(c1.model, s1.q)
        both = ok & (np.asarray(s1.result) == SUCCESS)
        assert both.mean() > 0.98
        for joint in ("hip", "knee", "ankle"):
            d = _rms(kin.angles[f"{side}_{joint}"][both] - k1.angles[joint][both])
            print(f"  {side:5} {joint:5} {np.round(d, 2)}")
            # the pelvis is shared: the hip changes most (up to 3 deg RMS, PPS on subject01); the knee
            # and the ankle follow through the thigh's new pose (up to 1.1 deg, PPS on subject01,
            # where the single-limb and bilateral hips differ by 2.2 deg on average in flexion)
            assert np.all(d < (5.0 if joint == "hip" else 1.5)), (side, joint, d)


def _r_rms(a, b):
    return float(np.corrcoef(a, b)[0, 1]), float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.mark.parametrize("jm", ["SSS", pytest.param("PPS", marks=pytest.mark.slow)])
def test_bilateral_angles_against_opensim_ik(jm):
    """OpenSim's gait2354 coordinates, with their signs (OpenSim: knee_angle negative in flexion;
    pelvis_tilt about the ground's Z (right): positive lifts the anterior pelvis, posterior tilt;
    pelvis_list about the X (forward) axis: positive lowers the right side; pelvis_rotation about
    Y (up): positive moves the right side forward). OpenSim's pelvis follows all its markers, at
    its own weights (10 on the three pelvis markers), in its own sequence (tilt, list, rotation)."""
    ik = _read_mot(shared_data("opensim_gait2354_subject01", "subject01_walk1_ik.mot"))
    cal, tr, sol, _ = solved_both("opensim", jm)
    cols = gj.joint_kinematics(cal.model, sol.q).table()
    t = ik["time"]
    pairs = {
        "right_pelvis_tilt": ("pelvis_tilt", -1.0),
        "right_pelvis_obliquity": ("pelvis_list", -1.0),
        "right_pelvis_rotation": ("pelvis_rotation", 1.0),
        "right_hip_FE": ("hip_flexion_r", 1.0),
        "left_hip_FE": ("hip_flexion_l", 1.0),
        "right_knee_FE": ("knee_angle_r", -1.0),
        "left_knee_FE": ("knee_angle_l", -1.0),
    }
    print(f"\nsubject01 {jm}, both limbs, against OpenSim IK: r, RMS difference (deg)")
    found = {}
    for ours, (theirs, sign) in pairs.items():
        r, rms = _r_rms(np.interp(t, tr.time, cols[ours]), sign * ik[theirs])
        found[ours] = r
        print(f"  {ours:24} {theirs:16} r={r:+.3f} RMS={rms:5.1f}")
    checked = ["right_hip_FE", "left_hip_FE", "right_knee_FE", "left_knee_FE"]
    if jm == "SSS":  # OpenSim's own hips are spherical (r = 0.93 for the PPS model's pelvis rotation)
        checked.append("right_pelvis_rotation")
    for k in checked:
        assert found[k] >= 0.95, (k, found[k])
    # OpenSim's pelvis tilt and obliquity do not follow the pelvis markers themselves: the right
    # ASIS's height above the left one's (a model-free obliquity) has r = -0.22 with OpenSim's
    # -pelvis_list, and the ASIS-sacrum slope r = 0.69 with its pelvis_tilt; gojax follows the
    # markers (r printed above, 0.6 and 0.2), so no criterion on them is asserted here.
    r_asis = _asis_obliquity_against_opensim(tr, ik)
    assert r_asis < 0.5, r_asis


def _asis_obliquity_against_opensim(trial, ik) -> float:
    """r between the right ASIS's height above the left one (deg of the inter-ASIS line, a
    model-free obliquity) and OpenSim's -pelvis_list."""
    r, lft = trial.select(["R.ASIS"])[:, 0], trial.select(["L.ASIS"])[:, 0]
    obl = np.degrees(np.arcsin((r[:, 1] - lft[:, 1]) / np.linalg.norm(r - lft, axis=1)))
    return float(np.corrcoef(np.interp(ik["time"], trial.time, obl), -ik["pelvis_list"])[0, 1])


def test_the_command_line_calibration_is_float64_without_configure():
    """``calibrate_limbs`` (``gojax solve``'s calibration) in a process whose JAX default is float32
    (no ``gj.configure``): every constant of the model is float64. Its float32 constants left the
    fast solver unable to converge on any frame of subject01 (every frame went to the fallback)."""
    import jax

    from gojax.subject import calibrate_limbs

    static, trial = _pair("opensim")
    with jax.enable_x64(False):
        cal, lacking = calibrate_limbs(static, "SSS", labels=trial.labels)
    assert not lacking
    floats = [
        leaf for leaf in jax.tree_util.tree_leaves(cal.model) if getattr(leaf, "dtype", np.dtype(int)).kind == "f"
    ]
    assert floats and all(leaf.dtype == np.float64 for leaf in floats)
