"""Issue 16, the command line: ``gojax solve`` solves both limbs with one pelvis by default, falls
back to the limb a file has (with a note; an error for an explicit ``--side both``), checks each
limb's fit against the static and writes both limbs' columns, figure and summary."""

import json
import types
from pathlib import Path

import numpy as np
import pytest

import gojax as gj
from conftest import shared_data
from gojax.cli import main
from gojax.cli._outcome import EXIT_ERROR, EXIT_NOTHING, EXIT_OK
from gojax.data import ANGLE_COLUMNS, DISPLACEMENT_COLUMNS
from gojax.data._outputs import BILATERAL_ANGLE_COLUMNS, BILATERAL_DISPLACEMENT_COLUMNS
from gojax.solver import SUCCESS
from gojax.subject import check_fit, load_standard

S01 = "opensim_gait2354_subject01"


def _run(argv, capsys):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return rc, cap.out, cap.err


def _read_csv(path):
    lines = Path(path).read_text().splitlines()
    return lines[0].split(","), np.array([[float(x) if x else np.nan for x in r.split(",")] for r in lines[1:]])


def _trc_labels(path) -> list:
    return [c for c in Path(path).read_text().splitlines()[3].split("\t")[2:] if c.strip()]


def trc_without(src, dst, drop) -> Path:
    """A copy of the TRC file ``src`` without the markers ``drop`` (their columns removed, every
    other cell as written)."""
    lines = Path(src).read_text().splitlines()
    labels = _trc_labels(src)
    keep = [k for k, lab in enumerate(labels) if lab not in drop]
    head = lines[2].split("\t")
    head[3] = str(len(keep))  # NumMarkers
    out = lines[:2] + ["\t".join(head)]
    out.append("Frame#\tTime\t" + "\t".join(f"{labels[k]}\t\t" for k in keep))
    out.append("\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(len(keep))))
    out.append(lines[5])
    for line in lines[6:]:
        c = line.split("\t")
        out.append("\t".join(c[:2] + [x for k in keep for x in c[2 + 3 * k : 5 + 3 * k]]))
    Path(dst).write_text("\n".join(out) + "\n")
    return Path(dst)


def _left_leg(labels) -> list:
    """subject01's left thigh, knee, shank, ankle and foot markers (not the left ASIS, a pelvis marker)."""
    parts = ("Thigh", "Knee", "Shank", "Ankle", "Heel", "Midfoot", "Toe")
    return [lab for lab in labels if lab.startswith("L.") and any(p in lab for p in parts)]


@pytest.fixture(scope="module")
def subject01():
    return shared_data(S01, "subject01_static.trc"), shared_data(S01, "subject01_walk1.trc")


def test_default_solves_both_limbs_with_one_pelvis(subject01, tmp_path, capsys):
    """SSS and PPS, the default side: every frame converged, every column of the joint kinematics
    of both limbs in the files (equal to joint_kinematics of the written q), the .mot's hip and
    knee of each side following OpenSim's inverse kinematics of the same walk."""
    from test_real_data import _read_mot

    static, walk = subject01
    out = tmp_path / "res"
    norm = tmp_path / "norm.csv"
    norm.write_text("variable,percent,mean,sd\nknee_FE,0,5,4\nknee_FE,100,5,4\n")
    rc, stdout, err = _run(
        ["solve", static, walk, "--model", "SSS,PPS", "--out", out, "--quiet", "--normative", norm], capsys
    )
    assert rc == EXIT_OK, err
    for m in (
        "SSS",
        "PPS",
    ):  # the gait report, drawn with the normative band (tests/test_gait_report.py checks the page)
        assert (out / m / "report.pdf").stat().st_size > 10_000 and (out / m / "report.png").stat().st_size > 10_000
    assert "both limbs" in stdout and "lacks" not in stdout
    ik = _read_mot(shared_data(S01, "subject01_walk1_ik.mot"))
    model_sss = gj.calibrate_static(static, "SSS", "both", labels=load_standard(walk)[0].labels).model
    for m in ("SSS", "PPS"):
        d = out / m
        s = json.loads((d / "summary.json").read_text())
        assert s["side"] == "both" and s["model"] == m and s["joint_models"] == {"right": m, "left": m}
        assert s["frames"] == 151 and s["converged_frames"] == 151 and s["implausible_frames"] == 0
        assert set(s["fit_check"]["sides"]) == {"right", "left"} and not s["fit_check"]["findings"]
        assert set(s["marker_rms_mm_per_side"]) == {"right", "left"}
        assert all(0 < v < 15 for v in s["marker_rms_mm_per_side"].values())
        # per side: that limb's foot, shank, thigh and pelvis markers, from the written residuals
        q = np.load(d / "q.npz")
        assert q["q"].shape == (151, 7, 12) and tuple(q["segment_names"]) == gj.model.BILATERAL_SEGMENTS
        labels = list(q["marker_labels"])
        pelvis_labels = {"R.ASIS", "L.ASIS", "V.Sacral"}
        for side, pre in (("right", "R."), ("left", "L.")):
            cols = [k for k, lab in enumerate(labels) if lab.startswith(pre) or lab in pelvis_labels]
            rms = 1e3 * np.sqrt(np.mean(q["marker_residual"][:, cols] ** 2))
            assert s["marker_rms_mm_per_side"][side] == pytest.approx(rms, rel=1e-9)
        ha, a = _read_csv(d / "angles.csv")
        hd, disp = _read_csv(d / "displacements.csv")
        assert ha == ["time", *BILATERAL_ANGLE_COLUMNS] and hd == ["time", *BILATERAL_DISPLACEMENT_COLUMNS]
        assert np.all(np.isfinite(a)) and a.shape == (151, 1 + 26)
        if m == "SSS":  # the files are the joint kinematics of the written q, every column of its table
            table = gj.joint_kinematics(model_sss, q["q"]).table()
            assert set(table) == set(ha[1:]) | set(hd[1:])
            for k, c in enumerate(ha[1:] + hd[1:]):
                x = a[:, 1 + k] if k < len(ha) - 1 else disp[:, 1 + k - (len(ha) - 1)]
                np.testing.assert_allclose(x, table[c], atol=2e-6, err_msg=c)
        mot = _read_mot(d / "kinematics.mot")
        for side, s_ in (("right", "r"), ("left", "l")):
            for col in ("hip_flexion", "hip_adduction", "knee_angle", "ankle_angle", "pelvis_tilt", "knee_LM"):
                assert f"{col}_{s_}" in mot, col
            np.testing.assert_allclose(mot[f"knee_angle_{s_}"], -a[:, ha.index(f"{side}_knee_FE")], atol=1e-5)
            for col in ("hip_flexion", "knee_angle"):
                x = np.interp(ik["time"], mot["time"], mot[f"{col}_{s_}"])
                assert np.corrcoef(x, ik[f"{col}_{s_}"])[0, 1] > 0.95, (m, side, col)
        assert (d / "angles.png").exists()


@pytest.fixture(scope="module")
def one_leg_files(subject01, tmp_path_factory):
    """subject01's walk and static written without the left leg's markers."""
    static, walk = subject01
    d = tmp_path_factory.mktemp("one_leg")
    return {
        "walk": trc_without(walk, d / "walk_noleft.trc", _left_leg(_trc_labels(walk))),
        "static": trc_without(static, d / "static_noleft.trc", _left_leg(_trc_labels(static))),
        "left": _left_leg(_trc_labels(walk)),
    }


def test_a_trial_without_a_leg_falls_back_to_the_other(subject01, one_leg_files, tmp_path, capsys):
    """The walk without the left leg's markers: by default the right limb alone, with a note naming
    the left limb and its markers; with an explicit --side both, an error naming them, nothing solved."""
    static, _ = subject01
    walk = one_leg_files["walk"]
    out = tmp_path / "res"
    rc, stdout, err = _run(["solve", static, walk, "--model", "SSS", "--out", out, "--quiet", "--no-plot"], capsys)
    assert rc == EXIT_OK, err
    note = next(line for line in stdout.splitlines() if line.startswith("note: walk_noleft.trc"))
    assert "left limb" in note and "right limb alone" in note
    assert all(lab in note for lab in one_leg_files["left"])
    s = json.loads((out / "summary.json").read_text())
    assert s["side"] == "right" and s["converged_frames"] == 151
    assert set(s["limbs_not_solved"]) == {"left"} and "L.Heel" in s["limbs_not_solved"]["left"]
    header, _ = _read_csv(out / "angles.csv")
    assert header == ["time", *ANGLE_COLUMNS]  # the single limb's files, as with --side right
    assert _read_csv(out / "displacements.csv")[0] == ["time", *DISPLACEMENT_COLUMNS]

    rc, stdout, err = _run(
        ["solve", static, walk, "--model", "SSS", "--side", "both", "--out", tmp_path / "b", "--quiet"], capsys
    )
    assert rc == EXIT_NOTHING
    assert "--side both" in err and "left limb" in err and "L.Heel" in err and "--side right" in err
    assert not (tmp_path / "b" / "summary.json").exists()


def test_a_static_without_a_leg_falls_back_or_stops(subject01, one_leg_files, tmp_path, capsys):
    """The static without the left leg's markers: the right limb alone by default (a note naming the
    left limb's markers); an explicit --side both stops before solving (exit status 2)."""
    _, walk = subject01
    static = one_leg_files["static"]
    rc, stdout, err = _run(
        ["solve", static, walk, "--model", "SSS", "--out", tmp_path / "a", "--quiet", "--no-plot"], capsys
    )
    assert rc == EXIT_OK, err
    assert "note: the static static_noleft.trc lacks the left limb's markers" in stdout and "L.Knee.Lat" in stdout
    assert "right limb" in stdout
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["side"] == "right" and s["converged_frames"] == 151 and "left" in s["limbs_not_solved"]
    rc, stdout, err = _run(["solve", static, walk, "--side", "both", "--out", tmp_path / "b", "--quiet"], capsys)
    assert rc == EXIT_ERROR
    assert "--side both" in err and "left limb" in err and "L.Knee.Lat" in err and "--side right" in err
    assert "solve:" not in stdout  # stopped before solving


def test_check_fit_names_the_damaged_limb(subject01):
    """Two left shank markers swapped in frames 60-64: those frames are implausible, for the left
    limb's reasons only (the right limb, checked alone, is clean); the left limb's own check flags
    the same frames. The check uses the solution's result codes only: every frame 'converged'."""
    static, walk = subject01
    st, w = gj.load_trial(static), gj.load_trial(walk)
    cal = gj.calibrate_static(st, "SSS", "both", labels=w.labels)
    m = np.array(w.markers)
    a, b = w.labels.index("L.Shank.Upper"), w.labels.index("L.Shank.Rear")
    m[60:65, [a, b]] = m[60:65, [b, a]]
    tr = cal.prepare(gj.Trial(m, w.labels, w.rate, name="swapped"))
    converged = types.SimpleNamespace(result=np.full(w.n_frames, SUCCESS))
    fit = check_fit(cal, tr, converged)
    np.testing.assert_array_equal(np.flatnonzero(fit.implausible), np.arange(60, 65))
    assert not fit.trial_implausible and fit.reasons
    assert all(r["side"] == "left" and r["segment"].startswith("left_") for r in fit.reasons)
    assert "left shank" in fit.warning() and "right" not in fit.warning().split(". Likely")[0]
    right, left = check_fit(cal.right, tr, converged), fit.sides["left"]
    assert right.n_implausible == 0 and not right.reasons and fit.sides["right"].n_implausible == 0
    np.testing.assert_array_equal(left.implausible, fit.implausible)
    info = json.loads(json.dumps(fit.info()))
    assert info["implausible_frames"] == 5 and info["sides"]["left"]["implausible_frames"] == 5
    assert fit.pattern_mm.shape == (w.n_frames, cal.model.n_markers)
    # the undamaged walk: clean on both sides; the sacral marker 100 mm up in 5 frames: the pelvis
    # finding, in both limbs' checks, is given once
    assert check_fit(cal, cal.prepare(w), converged).n_implausible == 0
    m = np.array(w.markers)
    m[90:95, w.labels.index("V.Sacral"), 1] += 0.1
    fit = check_fit(cal, cal.prepare(gj.Trial(m, w.labels, w.rate)), converged)
    np.testing.assert_array_equal(np.flatnonzero(fit.implausible), np.arange(90, 95))
    found = [[r["markers"] for r in c.reasons if r["segment"] == "pelvis"] for c in fit.sides.values()]
    assert found[0] == found[1] and len(found[0]) == 1 and "V.Sacral" in found[0][0]
    assert [r["markers"] for r in fit.reasons if r["segment"] == "pelvis"] == found[0]


def test_vendor_comparison_per_side(tmp_path, capsys):
    """Vicon's Plug-in Gait sample (both sides' angles in the file, no static): both limbs with their
    virtual joint centres, compared with the vendor's angles of each side."""
    path = shared_data("protocols", "vicon_pig_sample09", "PlugInC3D.c3d")
    mp = shared_data("protocols", "vicon_pig_sample09", "42798.mp")
    out = tmp_path / "res"
    rc, stdout, err = _run(
        ["solve", "-", path, "--model", "SSS", "--subject", mp, "--compare-vendor", "--out", out, "--quiet"], capsys
    )
    assert rc == EXIT_OK, err
    s = json.loads((out / "summary.json").read_text())
    assert s["side"] == "both" and "note" not in s["vendor_comparison"]
    # Plug-in Gait's pelvis follows its markers alone, as the bilateral model's (weighted,
    # PELVIS_MARKER_WEIGHT) nearly does: hip flexion r = 1.0 and 0.98, RMS 1.2 and 0.8 deg after the
    # offset (abduction 0.3 deg). The knee and ankle are constrained in gojax and not in Plug-in Gait
    # (a chain of independent segments): knee flexion r = 0.99 and 1.0, ankle 0.99 and 0.88 (left: RMS
    # 2.9 deg; 0.91 and 2.6 deg at equal pelvis weights, whose hips were 1.4-1.8 deg RMS off Vicon's).
    for side in ("right", "left"):
        assert (out / f"vendor_comparison_{side}.png").exists()
        for joint in ("hip", "knee", "ankle"):
            c = s["vendor_comparison"][side]["angles"][f"{joint}_FE"]
            r_min = 0.95 if joint == "hip" else 0.85
            assert c["frames"] > 130 and c["r"] >= r_min and c["rms_after_offset_deg"] <= 5.0, (side, joint, c)
        hip_aa = s["vendor_comparison"][side]["angles"]["hip_AA"]
        assert hip_aa["rms_after_offset_deg"] <= 1.0, (side, hip_aa)


def test_a_missing_or_bad_normative_file_stops_before_solving(subject01, tmp_path, capsys):
    static, walk = subject01
    rc, _, err = _run(["solve", static, walk, "--normative", tmp_path / "none.csv", "--out", tmp_path / "o"], capsys)
    assert rc == 2 and "--normative" in err and "no such file" in err
    bad = tmp_path / "bad.csv"
    bad.write_text("variable,percent\nknee_FE,0\n")
    rc, _, err = _run(["solve", static, walk, "--normative", bad, "--out", tmp_path / "o"], capsys)
    assert rc == 2 and "--normative" in err and not (tmp_path / "o" / "summary.json").exists()
