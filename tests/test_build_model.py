"""Model construction from a static trial, functional calibration (SCoRE, SARA) and input checks.

The synthetic subject of :mod:`gojax.synthetic` is built from the same landmark
definitions, so a static made of its landmarks must give back its natural coordinates.
"""

import numpy as np
import pytest

import gojax as gj
from conftest import shared_data
from gojax import synthetic
from gojax.model import FOOT, PELVIS, SHANK, THIGH

SYNTH_SET = {
    "name": "synthetic",
    "prefixes": {"right": "R", "left": "L"},
    "landmarks": {
        "RASIS": "{R}ASI",
        "LASIS": "{L}ASI",
        "RPSIS": "{R}PSI",
        "LPSIS": "{L}PSI",
        "GT": "{side}GTR",
        "LFE": "{side}LFE",
        "MFE": "{side}MFE",
        "FH": "{side}FAX",
        "TT": "{side}TTC",
        "LM": "{side}LMA",
        "MM": "{side}MMA",
        "CAL": "{side}HEE",
        "MH1": "{side}MH1",
        "MH5": "{side}MH5",
        "TOE": "{side}TOE",
    },
    "segments": {
        "pelvis": ["{R}ASI", "{L}ASI", "{R}PSI", "{L}PSI"],
        "thigh": ["{side}GTR", "{side}TH1", "{side}TH2", "{side}TH3", "{side}LFE", "{side}MFE"],
        "shank": ["{side}FAX", "{side}TTC", "{side}SH1", "{side}SH2", "{side}SH3", "{side}LMA", "{side}MMA"],
        "foot": ["{side}HEE", "{side}MH1", "{side}MH5", "{side}TOE", "{side}NAV"],
    },
}


def synthetic_static(side="right", n_frames=8, noise_m=0.0, seed=0, scale=1.0, edit=None):
    """A static Trial of the synthetic subject's landmarks (metres, standard lab frame)."""
    lm, _, _ = synthetic.reference_subject()
    lm = {k: np.array(v, float) for k, v in lm.items()}
    if edit:
        edit(lm)
    if side == "left":
        ren = lambda k: ("L" + k[1:]) if k[0] == "R" else ("R" + k[1:])  # noqa: E731
        lm = {ren(k): v * np.array([1.0, 1.0, -1.0]) for k, v in lm.items()}
    labels = tuple(lm)
    m = np.stack([lm[k] for k in labels])[None].repeat(n_frames, 0)
    m = m + np.random.default_rng(seed).normal(scale=noise_m, size=m.shape)
    return gj.Trial(markers=scale * m, labels=labels, rate=100.0, name=f"synthetic static {side}")


def test_reproduces_the_synthetic_subject():
    lm, q_true, hjc = synthetic.reference_subject()
    c = gj.calibrate_static(synthetic_static(), "SSS", markerset=SYNTH_SET)
    q = c.q_ref
    for s in (THIGH, SHANK, FOOT):
        np.testing.assert_allclose(q[s], q_true[s], atol=1e-12)
    # pelvis: same hip-centre midpoint and right-pointing w; u is the ISB anterior axis
    np.testing.assert_allclose(q[PELVIS, 6:9], q_true[PELVIS, 6:9], atol=1e-12)
    np.testing.assert_allclose(q[PELVIS, 9:12], q_true[PELVIS, 9:12], atol=1e-12)
    np.testing.assert_allclose(c.hip_centre, hjc, atol=1e-12)
    assert c.hip_centre_method == "harrington" and c.knee_axis_method == "epicondyles"
    # every marker of the static is reproduced by the model at q_ref
    m = np.asarray(gj.model_markers(c.model, q))
    static = synthetic_static()
    np.testing.assert_allclose(m, static.select(c.model.marker_labels)[0], atol=1e-12)
    # averaged geometry = the reference pose's geometry; rigid constraints hold exactly
    L, a, b, g = (np.asarray(x) for x in gj.geometry.geometry(q))
    np.testing.assert_allclose(L, np.asarray(c.model.length), atol=1e-12)
    np.testing.assert_allclose(a, np.asarray(c.model.alpha), atol=1e-12)


@pytest.mark.parametrize("joints", gj.JOINT_MODELS)
def test_reference_pose_satisfies_every_constraint(joints):
    c = gj.calibrate_static(synthetic_static(noise_m=3e-4), joints, markerset=SYNTH_SET)
    phi = np.asarray(gj.constraints(c.model, c.q_ref))
    assert np.max(np.abs(phi)) < 1e-12, (joints, c.model.constraint_names[int(np.argmax(np.abs(phi)))])
    assert c.model.joint_model == joints


def test_frames_reference_leaves_mechanisms_in_segment_frames():
    c = gj.calibrate_static(synthetic_static(), "PPS", markerset=SYNTH_SET, mechanism_reference="frames")
    aligned = gj.calibrate_static(synthetic_static(), "PPS", markerset=SYNTH_SET)
    assert np.max(np.abs(np.asarray(gj.constraints(c.model, c.q_ref)))) > 1e-4
    assert np.max(np.abs(np.asarray(gj.constraints(aligned.model, aligned.q_ref)))) < 1e-12
    # the proximal (femoral, tibial) constants are the same: only distal ones move
    k0 = gj.mechanism_constants(c.model, "knee")
    k1 = gj.mechanism_constants(aligned.model, "knee")
    np.testing.assert_allclose(k0["medial_centre"], k1["medial_centre"], atol=1e-9)
    np.testing.assert_allclose(k0["ACL_length"], k1["ACL_length"], atol=1e-9)


def test_averaging_over_a_noisy_static():
    c = gj.calibrate_static(synthetic_static(n_frames=200, noise_m=1e-3, seed=3), "SSS", markerset=SYNTH_SET)
    _, q_true, _ = synthetic.reference_subject()
    L_true = np.asarray(gj.geometry.geometry(q_true)[0])
    np.testing.assert_allclose(np.asarray(c.model.length)[:3], L_true[:3], atol=1e-3)
    assert max(c.marker_spread_mm.values()) < 5.0


def test_left_side_mirrors_the_right():
    right = gj.calibrate_static(synthetic_static(), "UHS", markerset=SYNTH_SET)
    left = gj.calibrate_static(synthetic_static("left"), "UHS", "left", markerset=SYNTH_SET)
    assert left.model.side == "left"
    np.testing.assert_allclose(left.q_ref, synthetic._mirror_q(right.q_ref), atol=1e-12)
    # w points to the right for every segment, for both sides
    for c in (left, right):
        assert np.all(c.q_ref[:, 11] > 0.9)
    np.testing.assert_allclose(np.asarray(left.model.length), np.asarray(right.model.length), atol=1e-12)


def test_solving_a_synthetic_walk_gives_the_true_angles():
    """End to end: a model built from the static recovers the generating motion."""
    model_true, trial, truth = synthetic.walking_trial("SSS", n_frames=120)
    c = gj.calibrate_static(synthetic_static(), "SSS", markerset=SYNTH_SET, labels=trial.labels)
    sol = gj.solve(c.model, trial)
    assert bool(np.all(np.asarray(sol.converged)))
    assert float(np.nanmax(np.asarray(sol.marker_residual))) < 1e-8
    kin = gj.joint_kinematics(c.model, sol.q)
    ref = gj.joint_kinematics(model_true, truth.q)
    for j in ("knee", "ankle"):
        np.testing.assert_allclose(np.asarray(kin.angles[j]), np.asarray(ref.angles[j]), atol=1e-6)
    # the hip differs only by the pelvis's u (its own definition of the anterior axis)
    d = np.asarray(kin.angles["hip"]) - np.asarray(ref.angles["hip"])
    assert np.all(np.std(d, axis=0) < 0.5) and np.all(np.abs(np.mean(d, axis=0)) < 10)


def test_select_markers_and_its_errors():
    c = gj.calibrate_static(synthetic_static(), "SSS", markerset=SYNTH_SET)
    trial_labels = [x for x in c.model.marker_labels if x not in ("RMFE", "RMMA")]
    sub = gj.select_markers(c.model, trial_labels)
    assert sub.marker_labels == tuple(trial_labels)
    keep = [c.model.marker_labels.index(x) for x in trial_labels]
    np.testing.assert_array_equal(np.asarray(sub.marker_coords), np.asarray(c.model.marker_coords)[keep])
    assert gj.select_markers(c.model, c.model.marker_labels) is c.model
    with pytest.raises(gj.SubjectError, match="thigh has 2 marker"):
        gj.select_markers(c.model, [x for x in c.model.marker_labels if x not in ("RTH1", "RTH2", "RTH3", "RGTR")])
    # build_model(labels=...) gives the same restricted model
    m2 = gj.build_model(synthetic_static(), "SSS", markerset=SYNTH_SET, labels=trial_labels)
    assert m2.marker_labels == sub.marker_labels


def test_collinear_markers_are_refused():
    def line_up(lm):  # the thigh's technical markers on the line from the trochanter to the knee
        a, b = lm["RGTR"], lm["RLFE"]
        for k, f in (("RTH1", 0.3), ("RTH2", 0.5), ("RTH3", 0.7)):
            lm[k] = a + f * (b - a)

    static = synthetic_static(edit=line_up)
    labels = [x for x in static.labels if x not in ("RMFE", "RLFE")]
    with pytest.raises(gj.SubjectError, match="collinear"):
        gj.build_model(static, "SSS", markerset=SYNTH_SET, labels=labels)


def test_missing_landmark_is_reported():
    static = synthetic_static()
    keep = [i for i, x in enumerate(static.labels) if x != "RMFE"]
    static = gj.Trial(static.markers[:, keep], tuple(static.labels[i] for i in keep), static.rate)
    with pytest.raises(gj.MarkerSetError, match="RMFE"):
        gj.build_model(static, "SSS", markerset=SYNTH_SET)


def test_unit_errors():
    # metres declared as millimetres (1000x too small), or a wrong scale the other way
    with pytest.raises(gj.SubjectError, match="x too small.*units"):
        gj.build_model(synthetic_static(scale=1e-3), "SSS", markerset=SYNTH_SET)
    with pytest.raises(gj.SubjectError, match=r"\d+x too large.*units"):
        gj.build_model(synthetic_static(scale=30.0), "SSS", markerset=SYNTH_SET)
    c = gj.calibrate_static(synthetic_static(), "SSS", markerset=SYNTH_SET)
    _, trial, _ = synthetic.walking_trial("SSS", n_frames=20)
    trial_mm = gj.Trial(trial.markers * 1e-3, trial.labels, trial.rate)  # e.g. metres declared as mm
    model = gj.select_markers(c.model, trial.labels)
    with pytest.raises(gj.SubjectError, match="units"):
        gj.check_trial(model, trial_mm)
    gaps = gj.check_trial(model, trial)
    assert gaps["frames_with_missing_markers"] == 0 and gaps["segment_short_frames"] == {}


def test_check_trial_reports_gaps():
    c = gj.calibrate_static(synthetic_static(), "SSS", markerset=SYNTH_SET)
    _, trial, _ = synthetic.walking_trial("SSS", n_frames=60)
    m = trial.markers.copy()
    for lab in ("RGTR", "RTH1", "RTH2", "RLFE"):
        m[10:40, trial.labels.index(lab)] = np.nan
    gappy = gj.Trial(m, trial.labels, trial.rate)
    model = gj.select_markers(c.model, trial.labels)
    g = gj.check_trial(model, gappy)
    assert g["longest_gap_frames"]["RTH1"] == 30
    assert g["segment_short_frames"] == {"thigh": list(range(10, 40))}
    with pytest.raises(gj.SubjectError, match="lacks the model's markers"):
        gj.check_trial(c.model, gj.Trial(trial.markers[:, :5], trial.labels[:5], trial.rate))


# --------------------------------------------------------------------------- functional calibration


def _rot(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _functional_trial(kind, centre, axis=None, n=300, noise=0.0, seed=0):
    """Pelvis (or thigh) markers moving slowly, distal markers rotating about a centre (star arcs)
    or an axis relative to them."""
    rng = np.random.default_rng(seed)
    prox = {"P1": [0.1, 0.0, 0.1], "P2": [0.1, 0.0, -0.1], "P3": [-0.05, 0.02, 0.05], "P4": [-0.05, 0.03, -0.04]}
    dist = {"D1": [0.05, -0.15, 0.05], "D2": [0.07, -0.25, 0.0], "D3": [0.0, -0.3, 0.06]}
    t = np.linspace(0, 1, n)
    out = {k: np.zeros((n, 3)) for k in (*prox, *dist)}
    c = np.asarray(centre, float)
    Rps, tps = np.zeros((n, 3, 3)), np.zeros((n, 3))
    for f in range(n):
        Rp = _rot([0, 1, 0], 0.3 * np.sin(2 * np.pi * t[f])) @ _rot([1, 0, 0], 0.1 * np.cos(2 * np.pi * t[f]))
        tp = np.array([0.2 * t[f], 0.9, 0.01 * np.sin(6 * t[f])])
        if kind == "centre":
            a = 2 * np.pi * 3 * t[f]
            Rrel = _rot([np.cos(a), 0.0, np.sin(a)], 0.6 * np.sin(2 * np.pi * 5 * t[f]))
        else:
            Rrel = _rot(axis, 1.2 * (0.5 - 0.5 * np.cos(2 * np.pi * 3 * t[f])))
        Rps[f], tps[f] = Rp, tp
        for k, p in prox.items():
            out[k][f] = Rp @ p + tp
        for k, p in dist.items():
            out[k][f] = Rp @ (Rrel @ (np.asarray(p) - c) + c) + tp
    labels = tuple(out)
    m = np.stack([out[k] for k in labels], 1) + rng.normal(scale=noise, size=(n, len(labels), 3))
    return gj.Trial(m, labels, 100.0, name=f"functional {kind}"), Rps, tps


def test_score_recovers_the_centre():
    c = np.array([0.08, -0.07, 0.09])
    trial, Rp, tp = _functional_trial("centre", c)
    truth = np.einsum("fij,j->fi", Rp, c) + tp  # the centre in the lab, frame by frame
    res = gj.score_centre(trial, ["P1", "P2", "P3", "P4"], ["D1", "D2", "D3"])
    assert res.rms_mm < 1e-6 and res.range_deg > 30
    np.testing.assert_allclose(res.centres(), truth, atol=1e-9)
    np.testing.assert_allclose(res.in_trial(trial), truth, atol=1e-9)
    noisy, _, _ = _functional_trial("centre", c, noise=1e-3, seed=1)
    res_n = gj.score_centre(noisy, ["P1", "P2", "P3", "P4"], ["D1", "D2", "D3"])
    assert np.max(np.linalg.norm(res_n.in_trial(trial) - truth, axis=-1)) < 0.005


def test_sara_recovers_the_axis():
    c = np.array([0.0, -0.2, 0.03])
    axis = np.array([0.1, 0.05, 1.0])
    trial, Rp, tp = _functional_trial("axis", c, axis)
    res = gj.sara_axis(trial, ["P1", "P2", "P3", "P4"], ["D1", "D2", "D3"])
    pts, dirs = res.in_trial(trial)
    true_dir = np.einsum("fij,j->fi", Rp, axis / np.linalg.norm(axis))
    true_pt = np.einsum("fij,j->fi", Rp, c) + tp
    np.testing.assert_allclose(np.abs(np.sum(dirs * true_dir, -1)), 1.0, atol=1e-10)
    v = pts - true_pt  # the point lies on the true axis
    assert np.max(np.linalg.norm(v - np.sum(v * true_dir, -1, keepdims=True) * true_dir, axis=-1)) < 1e-8
    assert res.singular_values[-1] < 1e-8 * res.singular_values[-2]


def test_functional_errors():
    trial, _, _ = _functional_trial("centre", [0, 0, 0])
    with pytest.raises(KeyError, match="lacks the markers"):
        gj.score_centre(trial, ["P1", "P2", "X9"], ["D1", "D2", "D3"])
    with pytest.raises(gj.InputError, match="at least 3 markers"):
        gj.score_centre(trial, ["P1", "P2"], ["D1", "D2", "D3"])
    still = gj.Trial(np.repeat(trial.markers[:1], 50, 0), trial.labels, 100.0)
    with pytest.raises(gj.SubjectError, match="range of motion"):
        gj.score_centre(still, ["P1", "P2", "P3"], ["D1", "D2", "D3"])


def test_build_model_with_functional_results():
    static = synthetic_static()
    lm, q_true, hjc = synthetic.reference_subject()
    # a functional trial of the static's own pelvis and thigh markers, rotating about a point 12 mm from Harrington
    centre = hjc + np.array([0.004, -0.006, 0.010])
    knee_c = q_true[THIGH, 6:9] + np.array([0.0, 0.004, 0.0])
    knee_axis = np.array([0.05, 0.02, 1.0])
    F = 200
    t = np.linspace(0, 1, F)
    pel = ["RASI", "LASI", "RPSI", "LPSI"]
    th = ["RGTR", "RTH1", "RTH2", "RTH3"]
    sh = ["RFAX", "RTTC", "RSH1", "RSH2", "RSH3"]
    labels = pel + th + sh
    m = np.zeros((F, len(labels), 3))
    for f in range(F):
        a = 2 * np.pi * 3 * t[f]
        Rh = _rot([np.cos(a), 0.2, np.sin(a)], 0.5 * np.sin(2 * np.pi * 4 * t[f]))
        Rk = _rot(knee_axis, -1.0 * (0.5 - 0.5 * np.cos(2 * np.pi * 2 * t[f])))
        for k, lab in enumerate(labels):
            p = lm[lab]
            if lab in th or lab in sh:
                if lab in sh:
                    p = Rk @ (p - knee_c) + knee_c
                p = Rh @ (p - centre) + centre
            m[f, k] = p
    func = gj.Trial(m, tuple(labels), 100.0, name="functional")
    score = gj.score_centre(func, pel, th)
    # for SARA the thigh is the proximal segment (its markers move with the hip too)
    sara = gj.sara_axis(func, th, sh)
    c = gj.calibrate_static(static, "SHS", markerset=SYNTH_SET, functional={"hip_centre": score, "knee_axis": sara})
    assert c.hip_centre_method == "score" and c.knee_axis_method == "sara"
    np.testing.assert_allclose(c.hip_centre, centre, atol=1e-9)
    np.testing.assert_allclose(c.q_ref[THIGH, 3:6], centre, atol=1e-9)
    w = c.q_ref[THIGH, 9:12]
    assert abs(np.dot(w, knee_axis / np.linalg.norm(knee_axis))) > 1 - 1e-9 and w[2] > 0
    # the knee centre lies on the functional axis, and is shared by thigh and shank
    v = c.q_ref[THIGH, 6:9] - knee_c
    assert np.linalg.norm(v - np.dot(v, w) * w) < 1e-9
    np.testing.assert_allclose(c.q_ref[THIGH, 6:9], c.q_ref[SHANK, 3:6], atol=1e-12)
    assert np.max(np.abs(np.asarray(gj.constraints(c.model, c.q_ref)))) < 1e-12
    assert any("SCoRE" in n for n in c.notes) and any("SARA" in n for n in c.notes)
    # a plain point and a (point, direction) pair work too
    c2 = gj.calibrate_static(
        static, "SSS", markerset=SYNTH_SET, functional={"hip_centre": centre, "knee_axis": (knee_c, knee_axis)}
    )
    np.testing.assert_allclose(c2.hip_centre, centre, atol=1e-12)
    with pytest.raises(gj.InputError, match="functional accepts"):
        gj.calibrate_static(static, "SSS", markerset=SYNTH_SET, functional={"ankle": 1})


# --------------------------------------------------------------------------- real statics


@pytest.mark.parametrize(
    "folder, file, lengths",
    [
        ("opensim_gait2354_subject01", "subject01_static.trc", {"thigh": (0.40, 0.50), "shank": (0.40, 0.48)}),
        ("c3dorg_ist_static_gait", "Static_Pose.c3d", {"thigh": (0.38, 0.46), "shank": (0.34, 0.42)}),
        ("biobuddy_functional_ECH", "anat_pose_ECH.c3d", {"thigh": (0.35, 0.50), "shank": (0.33, 0.45)}),
        ("ezc3d_qualisys_isb", "Qualisys.c3d", {"thigh": (0.33, 0.42), "shank": (0.34, 0.42)}),
    ],
)
@pytest.mark.parametrize("side", ["right", "left"])
def test_real_statics(folder, file, lengths, side):
    c = gj.calibrate_static(shared_data(folder, file), "PPS", side)
    L = dict(zip(gj.SEGMENTS, np.asarray(c.model.length)))
    for seg, (lo, hi) in lengths.items():
        assert lo < L[seg] < hi, (seg, L[seg])
    assert 0.18 < c.pelvis_width < 0.30
    assert np.max(np.abs(np.asarray(gj.constraints(c.model, c.q_ref)))) < 1e-12
    assert np.all(c.q_ref[:, 11] > 0.8)  # every w points to the right in the standard frame
    # the thigh and shank point down, their u forward
    for s in (THIGH, SHANK):
        v = c.q_ref[s, 3:6] - c.q_ref[s, 6:9]
        assert v[1] / np.linalg.norm(v) > 0.9
        assert c.q_ref[s, 0] > 0.8
    # the hip centre is inside the pelvis, on the modelled side, below the ASIS
    sign = 1 if side == "right" else -1
    mid = 0.5 * (c.landmarks["RASIS"] + c.landmarks["LASIS"])
    d = c.hip_centre - mid
    assert 0.05 < sign * d[2] < 0.12 and -0.12 < d[1] < -0.05
    if file == "Qualisys.c3d":
        assert any("mid-stance" in n for n in c.notes)
    assert max(c.marker_spread_mm.values()) < 10.0


def test_padded_solve_gives_the_unpadded_solution():
    """gj.solve pads markers and frames so that one compiled solver serves every trial;
    the result must be that of the unpadded solve, frame by frame."""
    _, trial, _ = synthetic.walking_trial("SSS", n_frames=90, noise_mm=1.0, sta_mm=5.0)
    m = trial.markers.copy()
    m[20:25, trial.labels.index("RTH1")] = np.nan  # a gap
    m[40] = np.nan  # a lost frame
    trial = gj.Trial(m, trial.labels, trial.rate)
    model = gj.build_model(synthetic_static(), "UHS", markerset=SYNTH_SET, labels=trial.labels)
    shared = gj.solve(model, trial)
    plain = gj.solve(model, trial, gj.Solver(padding=gj.Padding(frames=False, marker_slots=0)))
    padded, index = gj.solver.padded_model(model)
    assert padded.n_markers == 32 and np.sum(index >= 0) == model.n_markers
    np.testing.assert_array_equal(np.asarray(shared.result), np.asarray(plain.result))
    assert int(np.asarray(shared.result)[40]) == gj.solver.TOO_FEW_MARKERS
    ok = np.asarray(plain.converged)
    np.testing.assert_allclose(np.asarray(shared.q)[ok], np.asarray(plain.q)[ok], atol=1e-8)
    np.testing.assert_allclose(
        np.asarray(shared.marker_residual), np.asarray(plain.marker_residual), atol=1e-8, equal_nan=True
    )
    assert shared.q.shape == plain.q.shape and shared.marker_residual.shape == plain.marker_residual.shape


def test_labels_match_loosely_between_static_and_trial():
    """A static exported with 'Subject:' prefixes and a trial in lower case calibrate together."""
    s = synthetic_static()
    static = gj.Trial(s.markers, tuple("Subj01:" + x for x in s.labels), s.rate)
    _, trial, _ = synthetic.walking_trial("SSS", n_frames=10)
    trial = gj.Trial(trial.markers, tuple(x.lower() for x in trial.labels), trial.rate)
    c = gj.calibrate_static(static, "SSS", markerset=SYNTH_SET, labels=trial.labels)
    assert "RTH1" in c.model.marker_labels  # canonical names
    ready = c.prepare(trial)
    assert set(c.model.marker_labels) <= set(ready.labels)
    assert gj.check_trial(c.model, ready)["frames_with_missing_markers"] == 0
