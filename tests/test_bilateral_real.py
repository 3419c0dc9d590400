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


def _pelvis_weighted(model):
    """A single-limb model with the bilateral model's pelvis weights (``PELVIS_MARKER_WEIGHT``)."""
    pelvis = [lab for lab, s in zip(model.marker_labels, model.marker_segment) if s == gj.model.PELVIS]
    return model.with_weights(dict.fromkeys(pelvis, subject.PELVIS_MARKER_WEIGHT))


def solved_both(name, jm):
    """``(bilateral calibration, prepared trial, solution, {side: {weights: (single-limb model,
    solution)}})``: each side's single limb solved at the bilateral model's pelvis weights
    ("pelvis weighted") and at its own default, the seed's equal weights ("equal")."""
    key = (name, jm)
    if key not in _SOLVED:
        static, trial = _pair(name)
        cal = gj.calibrate_static(static, jm, "both", labels=trial.labels)
        tr = cal.prepare(trial)
        left = gj.calibrate_static(static, jm, "left", labels=trial.labels)
        left_tr = left.prepare(trial)
        right, right_tr, right_sol, _ = solved(name)[jm]
        singles = {}
        for side, c1, t1, equal in (("right", right, right_tr, right_sol), ("left", left, left_tr, None)):
            weighted = _pelvis_weighted(c1.model)
            singles[side] = {
                "pelvis weighted": (weighted, gj.solve(weighted, t1)),
                "equal": (c1.model, equal if equal is not None else gj.solve(c1.model, t1)),
            }
        _SOLVED[key] = (cal, tr, gj.solve(cal.model, tr), singles)
    return _SOLVED[key]


def _rms(d):
    return np.sqrt(np.nanmean(np.asarray(d) ** 2, axis=0))


@pytest.mark.parametrize("name", PAIRS)
@pytest.mark.parametrize("jm", MODELS)
def test_bilateral_model_matches_each_single_limb(name, jm):
    """Each side's angles against the single-limb solve of that side: at the same marker weights
    (the single limb with the bilateral model's pelvis weight), what differs is the shared pelvis
    alone, and the knee and the ankle stay within 1 deg RMS; against the single limb at its own
    default (the seed's equal weights, ``gojax solve --side right``), the weights differ too
    (reported; up to 2.0 deg at the SSS left ankle's rotation on subject01)."""
    cal, tr, sol, singles = solved_both(name, jm)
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
    for weights, (hip_max, distal_max) in {"pelvis weighted": (5.0, 1.0), "equal": (5.0, 3.0)}.items():
        print(f"\n{name} {jm}: RMS difference bilateral - single limb at {weights} weights (deg; FE, AA, IER)")
        for side in ("right", "left"):
            m1, s1 = singles[side][weights]
            k1 = gj.joint_kinematics(m1, s1.q)
            both = ok & (np.asarray(s1.result) == SUCCESS)
            assert both.mean() > 0.98
            for joint in ("hip", "knee", "ankle"):
                d = _rms(kin.angles[f"{side}_{joint}"][both] - k1.angles[joint][both])
                print(f"  {side:5} {joint:5} {np.round(d, 2)}")
                # the hip, measured against another pelvis, changes most
                assert np.all(d < (hip_max if joint == "hip" else distal_max)), (weights, side, joint, d)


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
    for k in ("right_pelvis_rotation", "right_hip_FE", "left_hip_FE", "right_knee_FE", "left_knee_FE"):
        assert found[k] >= 0.95, (k, found[k])
    # gojax's pelvis follows its markers: its obliquity against the inter-ASIS line's own (a
    # model-free obliquity), r = 0.93 (SSS) and 0.92 (PPS); 0.35 and 0.75 at equal weights, where
    # the thighs pulled the pelvis off its markers. OpenSim's pelvis tilt and obliquity do not follow
    # these markers (test_opensim_pelvis_does_not_follow_its_own_pelvis_markers), so no r against
    # them is asserted: gojax's r with them is printed above (about 0.7 and 0.0).
    r_self = np.corrcoef(cols["right_pelvis_obliquity"], _asis_line_obliquity(tr))[0, 1]
    print(f"  gojax pelvis obliquity against the inter-ASIS line's: r={r_self:+.3f}")
    assert r_self >= 0.9, r_self
    r_asis = np.corrcoef(np.interp(t, tr.time, _asis_line_obliquity(tr)), -ik["pelvis_list"])[0, 1]
    assert r_asis < 0.5, r_asis  # the markers' own obliquity against OpenSim's: r = -0.22


def _asis_line_obliquity(points):
    """``[F]`` deg: the slope of the inter-ASIS line, right ASIS up + (a model-free obliquity), of a
    trial or of ``{label: [F, 3]}``."""
    if isinstance(points, dict):
        r, lft = points["R.ASIS"], points["L.ASIS"]
    else:
        r, lft = points.select(["R.ASIS"])[:, 0], points.select(["L.ASIS"])[:, 0]
    return np.degrees(np.arcsin((r[:, 1] - lft[:, 1]) / np.linalg.norm(r - lft, axis=1)))


def _asis_sacrum_slope(points: dict):
    """``[F]`` deg: the slope of the sacrum-to-mid-ASIS line, anterior up + (a model-free tilt)."""
    mid = 0.5 * (points["R.ASIS"] + points["L.ASIS"])
    d = mid - points["V.Sacral"]
    return np.degrees(np.arctan2(d[..., 1], np.linalg.norm(d[..., [0, 2]], axis=-1)))


def test_opensim_pelvis_does_not_follow_its_own_pelvis_markers():
    """Why gojax's pelvis tilt and obliquity are not held to OpenSim's: OpenSim's own model, posed
    at its IK result (``subject01_walk1_ik.mot``), puts its R.ASIS, L.ASIS and V.Sacral markers
    where the inter-ASIS line's obliquity has r = -0.18 with the measured markers' and the
    sacrum-ASIS slope r = 0.66 (5-8 mm mean errors at weight 10: its legs, with a one-degree-of-
    freedom knee and ankle and heel and toe markers at weight 10, set its pelvis). A pelvis that
    follows its markers cannot correlate with that one at r >= 0.95."""
    osim = pytest.importorskip("opensim", reason="OpenSim is the optional extra: pip install '.[opensim]'")
    folder = shared_data("opensim_gait2354_subject01")
    ik = _read_mot(folder / "subject01_walk1_ik.mot")
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("error")
    model = osim.Model(str(folder / "subject01_simbody.osim"))
    state = model.initSystem()
    coords = model.getCoordinateSet()
    trial, _, _ = subject.load_standard(folder / "subject01_walk1.trc")  # the lab turned: Y up in both
    names = ("R.ASIS", "L.ASIS", "V.Sacral")
    posed = {n: [] for n in names}
    for i in range(len(ik["time"])):
        for c in (c for c in ik if c != "time"):
            coord = coords.get(c)
            v = ik[c][i]
            coord.setValue(state, np.radians(v) if coord.getMotionType() == 1 else v, False)
        model.realizePosition(state)
        for n in names:
            p = model.getMarkerSet().get(n).getLocationInGround(state)
            posed[n].append([p.get(k) for k in range(3)])
    posed = {n: np.asarray(v) for n, v in posed.items()}
    frames = np.argmin(np.abs(np.asarray(trial.time)[None] - ik["time"][:, None]), axis=1)
    measured = {n: trial.select([n])[frames, 0] for n in names}
    tilt_r = np.corrcoef(_asis_sacrum_slope(posed), _asis_sacrum_slope(measured))[0, 1]
    obliquity_r = np.corrcoef(_asis_line_obliquity(posed), _asis_line_obliquity(measured))[0, 1]
    print(
        f"\nOpenSim's posed pelvis markers against the measured: tilt r={tilt_r:+.3f}, obliquity r={obliquity_r:+.3f}"
    )
    assert obliquity_r < 0.5 and tilt_r < 0.8, (obliquity_r, tilt_r)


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


def test_the_bilateral_pelvis_markers_weigh_more_unless_told():
    """The joined model weights its pelvis markers ``PELVIS_MARKER_WEIGHT`` and every other marker
    1; a weight the caller gives wins; the single-limb model keeps equal weights (the seed's)."""
    static, trial = _pair("opensim")
    cal = gj.calibrate_static(static, "SSS", "both", labels=trial.labels, weights={"R.ASIS": 2.0})
    weights = dict(zip(cal.model.marker_labels, np.asarray(cal.model.marker_weights)))
    pelvis = {"R.ASIS": 2.0, "L.ASIS": subject.PELVIS_MARKER_WEIGHT, "V.Sacral": subject.PELVIS_MARKER_WEIGHT}
    assert {k: weights[k] for k in pelvis} == pelvis
    assert all(w == 1.0 for k, w in weights.items() if k not in pelvis)
    assert cal.info()["marker_weights"] == pelvis
    assert np.all(
        np.asarray(gj.calibrate_static(static, "SSS", "right", labels=trial.labels).model.marker_weights) == 1.0
    )
