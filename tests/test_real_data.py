"""The acceptance checks on the shared real trials (../shared/data; skipped when absent).

* both static + walk pairs (OpenSim subject01: TRC, mm, Y up; IST: C3D, metres, Z up) and the
  ISB Qualisys walk (no static: calibrated on its own mid-stance), all seven joint models:
  every frame converged or reported, constraints <= 1e-10, marker RMS < 20 mm per segment;
* OpenSim subject01: hip and knee flexion against OpenSim's own IK result;
* functional calibration: SCoRE hip centre and SARA knee axis (biobuddy trials) against the
  Harrington regression and the epicondyle axis.

Each dataset's seven models are solved once (module cache) and shared by the tests.
"""

import numpy as np
import pytest

import gojax as gj
from conftest import shared_data
from gojax import subject
from gojax.solver import SUCCESS, TOO_FEW_MARKERS
from gojax.subject import _landmarks

# one worker solves the shared real trials, so that its compiled programs serve both modules
pytestmark = pytest.mark.xdist_group("real_trials")

DATASETS = {
    "opensim": (
        ("opensim_gait2354_subject01", "subject01_static.trc"),
        ("opensim_gait2354_subject01", "subject01_walk1.trc"),
    ),
    "ist": (("c3dorg_ist_static_gait", "Static_Pose.c3d"), ("c3dorg_ist_static_gait", "Gait_with_EMG.c3d")),
    "isb": (None, ("ezc3d_qualisys_isb", "Qualisys.c3d")),
}

_SOLVED: dict = {}


def solved(name):
    """``{model: (calibration, trial, solution, gaps)}`` for one dataset, computed once."""
    if name in _SOLVED:
        return _SOLVED[name]
    static_parts, trial_parts = DATASETS[name]
    trial, _, axes = subject.load_standard(shared_data(*trial_parts))
    assert axes.confident, axes.reason
    static = trial if static_parts is None else subject.load_standard(shared_data(*static_parts))[0]
    out = {}
    for jm in gj.JOINT_MODELS:
        c = gj.calibrate_static(static, jm, labels=trial.labels)
        tr = c.prepare(trial)
        gaps = gj.check_trial(c.model, tr)
        sol = gj.solve(c.model, tr)
        out[jm] = (c, tr, sol, gaps)
    _SOLVED[name] = out
    return out


@pytest.mark.parametrize("name", list(DATASETS))
def test_all_models_on_real_trials(name):
    results = solved(name)
    print(f"\n{name}: model, converged, max|Phi|, marker RMS (mm) overall / foot shank thigh pelvis, max frame RMS")
    for jm, (c, _trial, sol, gaps) in results.items():
        res = np.asarray(sol.result)
        # every frame converged or explicitly reported as unsolvable (too few markers)
        assert np.all((res == SUCCESS) | (res == TOO_FEW_MARKERS)), (jm, sol.report())
        short = sorted({f for fr in gaps["segment_short_frames"].values() for f in fr})
        np.testing.assert_array_equal(np.flatnonzero(res == TOO_FEW_MARKERS), short)
        ok = res == SUCCESS
        assert ok.mean() > 0.98
        cr = np.asarray(sol.constraint_residual)[ok]
        assert np.max(cr) <= 1e-10, (jm, np.max(cr))
        mr = np.asarray(sol.marker_residual)
        rms = 1e3 * np.sqrt(np.nanmean(mr**2))
        per_seg = gj.model.segment_marker_rms(c.model, mr)
        frame_rms = 1e3 * np.sqrt(np.nanmean(mr[ok] ** 2, axis=1))
        print(
            f"  {jm}: {ok.mean():6.1%} {np.max(cr):8.1e} {rms:5.1f} / "
            + " ".join(f"{per_seg[s]:5.1f}" for s in gj.SEGMENTS)
            + f"  {frame_rms.max():5.1f}"
        )
        assert rms < 20.0
        assert all(v < 20.0 for v in per_seg.values()), per_seg
        assert frame_rms.max() < 30.0  # no frame on a wrong assembly branch of a mechanism
        kin = gj.joint_kinematics(c.model, sol.q)
        knee = np.asarray(kin.angles["knee"])[ok]
        assert 45.0 < np.ptp(knee[:, 0]) < 85.0  # a walking knee
        assert np.all(np.isfinite(np.asarray(kin.angles["hip"])[ok]))
        disp = np.asarray(kin.displacements["knee"])[ok]
        if jm[1] == "P":
            assert 0.1 < np.max(np.abs(disp)) < 30.0  # the mechanism translates, within reason
        else:
            assert np.max(np.abs(disp)) < 1e-6


def _read_mot(path):
    lines = path.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    header = lines[k + 1].split()
    data = np.array([[float(x) for x in line.split()] for line in lines[k + 2 :] if line.strip()])
    return {h: data[:, i] for i, h in enumerate(header)}


def test_opensim_ik_agreement():
    ik = _read_mot(shared_data("opensim_gait2354_subject01", "subject01_walk1_ik.mot"))
    results = solved("opensim")
    t = ik["time"]
    print(
        "\nOpenSim IK (gait2354) vs gojax: r, RMS difference, mean offset (gojax - OpenSim), SD of the difference (deg)"
    )
    for jm, (c, trial, sol, _) in results.items():
        kin = gj.joint_kinematics(c.model, sol.q)
        assert trial.time[0] <= t[0] and trial.time[-1] >= t[-1]
        row = []
        for joint, col, sign in (("hip", "hip_flexion_r", 1.0), ("knee", "knee_angle_r", -1.0)):
            ours = np.interp(t, trial.time, np.asarray(kin.angles[joint][:, 0]))
            theirs = sign * ik[col]  # OpenSim's knee_angle_r is negative in flexion
            r = np.corrcoef(ours, theirs)[0, 1]
            d = ours - theirs
            row.append(f"{joint} r={r:.3f} RMS={np.sqrt(np.mean(d**2)):4.1f} offset={d.mean():+5.1f} SD={d.std():3.1f}")
            assert abs(r) >= 0.95, (jm, joint, r)
            assert np.sqrt(np.mean(d**2)) < 10.0
        print(f"  {jm}: " + "; ".join(row))


def test_functional_calibration_biobuddy():
    d = ("biobuddy_functional_ECH",)
    hip, _, _ = subject.load_standard(shared_data(*d, "right_hip.c3d"))
    knee, _, _ = subject.load_standard(shared_data(*d, "right_knee.c3d"))
    anat, _, _ = subject.load_standard(shared_data(*d, "anat_pose_ECH.c3d"))
    pelvis = ["RASIS", "LASIS", "RPSIS", "LPSIS"]
    thigh = ["RTHI1", "RTHI2", "RTHI3"]
    leg = ["RLEG1", "RLEG2", "RLEG3"]
    score = gj.score_centre(hip, pelvis, thigh)
    sara = gj.sara_axis(knee, thigh, leg)
    print(
        f"\nSCoRE: {score.range_deg:.0f} deg of hip motion, residual {score.rms_mm:.1f} mm; "
        f"SARA: {sara.range_deg:.0f} deg of knee motion, residual {sara.rms_mm:.1f} mm, "
        f"singular values {np.round(sara.singular_values[-2:], 2)}"
    )
    assert score.range_deg > 30 and score.rms_mm < 15.0
    assert sara.range_deg > 30 and sara.singular_values[-1] < 0.2 * sara.singular_values[-2]
    for trial in (anat, knee):
        lm = {r: trial.select([r])[:, 0] for r in pelvis}
        hr, _, _, _ = subject.harrington_hip_centres(lm)
        _, x, y, z, _, _ = _landmarks.pelvis_axes(lm)
        diff = score.in_trial(trial) - hr
        dist = 1e3 * np.nanmedian(np.linalg.norm(diff, axis=-1))
        comp = 1e3 * np.nanmedian(np.stack([np.sum(diff * e, -1) for e in (x, y, z)], -1), axis=0)
        p, u = sara.in_trial(trial)
        ep = _landmarks.unit(trial.select(["RLFE"])[:, 0] - trial.select(["RMFE"])[:, 0])
        ang = np.degrees(np.arccos(np.clip(np.abs(np.sum(ep * u, -1)), 0, 1)))
        kjc = 0.5 * (trial.select(["RLFE"])[:, 0] + trial.select(["RMFE"])[:, 0])
        v = kjc - p
        off = 1e3 * np.linalg.norm(v - np.sum(v * u, -1, keepdims=True) * u, axis=-1)
        print(
            f"  in {trial.name}: SCoRE - Harrington {dist:.1f} mm (anterior {comp[0]:+.1f}, superior {comp[1]:+.1f}, "
            f"right {comp[2]:+.1f}); SARA vs epicondyle axis {np.nanmedian(ang):.1f} deg, epicondyle midpoint "
            f"{np.nanmedian(off):.1f} mm from the SARA axis"
        )
        assert dist < 30.0
        assert np.nanmedian(off) < 20.0
        assert np.nanmedian(ang) < (20.0 if trial is knee else 35.0)
    # the functional results calibrate a model
    c = gj.calibrate_static(anat, "PPS", functional={"hip_centre": score, "knee_axis": sara})
    assert c.hip_centre_method == "score" and c.knee_axis_method == "sara"
    assert np.max(np.abs(np.asarray(gj.constraints(c.model, c.q_ref)))) < 1e-12
    print("  " + "; ".join(c.notes))


@pytest.mark.parametrize(
    "parts",
    [
        ("opensim_gait2354_subject01", "subject01_static.trc"),
        ("opensim_gait2354_subject01", "subject01_walk1.trc"),
        ("c3dorg_ist_static_gait", "Static_Pose.c3d"),
        ("c3dorg_ist_static_gait", "Gait_with_EMG.c3d"),
        ("ezc3d_qualisys_isb", "Qualisys.c3d"),
        ("biobuddy_functional_ECH", "right_hip.c3d"),
    ],
)
def test_standard_frame_of_shared_files(parts):
    """After load_standard: metres, Y up (pelvis above the feet), X the walking/facing direction, Z right."""
    trial, R, axes = subject.load_standard(shared_data(*parts))
    assert np.isclose(np.linalg.det(R), 1.0)
    r = gj.detect_markerset(trial.labels, "right", require_landmarks=False)
    t = subject.rename_labels(trial, r.rename)
    asis_r, asis_l = t.select([r.landmarks["RASIS"]])[:, 0], t.select([r.landmarks["LASIS"]])[:, 0]
    foot = t.select([r.landmarks.get("CAL", r.landmarks.get("TOE"))])[:, 0]
    assert 0.5 < np.nanmedian(asis_r[:, 1] - foot[:, 1]) < 1.3  # metres, up
    assert np.nanmedian(asis_r[:, 2] - asis_l[:, 2]) > 0.15  # right is +Z
    post = r.landmarks.get("SACRUM", r.landmarks.get("RPSIS"))
    assert np.nanmedian(asis_r[:, 0] - t.select([post])[:, 0][:, 0]) > 0.05  # anterior is +X


def test_missing_anatomical_marker_in_a_real_walk():
    """The ISB walk without its lateral epicondyle marker for 60 frames: the thigh is tracked by
    its other markers (static calibration), every frame still converges, the angles barely change."""
    c, trial, sol, _ = solved("isb")["UHS"]
    m = trial.markers.copy()
    m[100:160, trial.labels.index("R_FLE")] = np.nan
    gappy = gj.Trial(m, trial.labels, trial.rate, trial.time, name="isb without R_FLE")
    sol2 = gj.solve(c.model, gappy)
    assert bool(np.all(np.asarray(sol2.converged)))
    a = np.asarray(gj.joint_kinematics(c.model, sol.q).angles["knee"])
    b = np.asarray(gj.joint_kinematics(c.model, sol2.q).angles["knee"])
    diff = np.abs(a - b)[100:160]
    print(f"\nknee angles without R_FLE in 60 frames: max change {diff.max(axis=0).round(2)} deg (FE, AA, IER)")
    assert np.all(diff.max(axis=0) < 5.0)
    np.testing.assert_allclose(a[:100], b[:100], atol=1e-8)
