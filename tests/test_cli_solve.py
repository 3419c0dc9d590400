"""``gojax solve``: output files on trials the tests write themselves, batches, real trials, and
bad input (each a clear message, exit status 2, no traceback)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_build_model import SYNTH_SET, synthetic_static

import gojax as gj
from conftest import shared_data
from gojax import synthetic
from gojax.cli import main
from gojax.data import ANGLE_COLUMNS, DISPLACEMENT_COLUMNS


def write_trc(path, trial, units="mm", z_up=True, scale=None):
    """An OpenSim-style TRC file of a Trial (metres, X anterior, Y up, Z right).

    ``z_up`` writes it in a Z-up lab (X forward, Y left, Z up), as many C3D labs are;
    ``scale`` overrides the factor from metres (for files with wrong units)."""
    m = np.asarray(trial.markers, float)
    if z_up:
        m = np.stack([m[..., 0], -m[..., 2], m[..., 1]], -1)
    m = m * ({"mm": 1000.0, "m": 1.0, "cm": 100.0}[units] if scale is None else scale)
    F, M = m.shape[:2]
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{trial.rate:g}\t{trial.rate:g}\t{F}\t{M}\t{units}\t{trial.rate:g}\t1\t{F}",
        "Frame#\tTime\t" + "\t".join(f"{lab}\t\t" for lab in trial.labels),
        "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(M)),
        "",
    ]
    for f in range(F):
        cells = ["" if not np.isfinite(x) else f"{x:.5f}" for x in m[f].reshape(-1)]
        lines.append(f"{f + 1}\t{trial.time[f]:.6f}\t" + "\t".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_mapping(path):
    lines = [f'name = "{SYNTH_SET["name"]}"']
    for table in ("prefixes", "landmarks", "segments"):
        lines.append(f"[{table}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in SYNTH_SET[table].items()]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    _, walk, truth = synthetic.walking_trial("SSS", n_frames=150, noise_mm=0.5, sta_mm=3.0, seed=2)
    walk = gj.Trial(walk.markers, walk.labels, walk.rate, name="walk")
    gap = walk.markers.copy()
    for lab in ("RGTR", "RTH1", "RTH2", "RLFE"):
        gap[50:90, walk.labels.index(lab)] = np.nan
    out = {
        "static": write_trc(d / "static.trc", synthetic_static(n_frames=30, noise_m=2e-4)),
        "walk": write_trc(d / "walk.trc", walk),
        "gaps": write_trc(d / "walk_gaps.trc", gj.Trial(gap, walk.labels, walk.rate)),
        "mapping": write_mapping(d / "synthetic.toml"),
        "dir": d,
        "truth": truth,
    }
    return out


def _run(argv, capsys):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _read_csv(path):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = [[float(x) if x else np.nan for x in line.split(",")] for line in lines[1:]]
    return header, np.array(rows)


def test_solve_writes_every_output(files, tmp_path, capsys):
    out = tmp_path / "res"
    rc, stdout, err = _run(
        ["solve", files["static"], files["walk"], "--model", "UHS", "--markerset", files["mapping"], "--out", out],
        capsys,
    )
    assert rc == 0, err
    assert "UHS" in stdout and "walk" in stdout
    for name in (
        "angles.csv",
        "displacements.csv",
        "frames.csv",
        "q.npz",
        "kinematics.mot",
        "angles.png",
        "summary.json",
    ):
        assert (out / name).exists(), name
    header, a = _read_csv(out / "angles.csv")
    assert header == ["time", *ANGLE_COLUMNS]
    assert a.shape == (150, 10) and np.all(np.isfinite(a))
    np.testing.assert_allclose(a[:, 0], np.arange(150) / 100.0, atol=1e-6)
    header, disp = _read_csv(out / "displacements.csv")
    assert header == ["time", *DISPLACEMENT_COLUMNS]
    assert np.nanmax(np.abs(disp[:, 1:7])) < 1e-6  # U ankle, H knee: no displacement
    # the knee follows the true motion (file written Z-up in mm, rotated back by the loader)
    true_knee = synthetic._gait_curves((np.arange(150) / 100.0 * 0.9) % 1.0)["knee_FE"]
    assert np.corrcoef(a[:, ANGLE_COLUMNS.index("knee_FE") + 1], true_knee)[0, 1] > 0.99
    mot = (out / "kinematics.mot").read_text().splitlines()
    assert mot[1:6] == ["version=1", "nRows=150", "nColumns=19", "inDegrees=yes", "endheader"]
    cols = mot[6].split("\t")
    assert cols[:5] == ["time", "hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r"]
    row = np.array(mot[7].split("\t"), float)
    assert row[4] == pytest.approx(-a[0, 4], abs=1e-5)  # OpenSim's knee angle is negative in flexion
    s = json.loads((out / "summary.json").read_text())
    for key in (
        "frames",
        "converged_fraction",
        "max_constraint_residual",
        "marker_rms_mm",
        "marker_rms_mm_per_marker",
        "marker_rms_mm_per_segment",
        "solve_seconds",
        "compile_seconds",
    ):
        assert key in s, key
    assert s["frames"] == 150 and s["converged_fraction"] == 1.0
    assert s["max_constraint_residual"] <= 1e-10 and s["marker_rms_mm"] < 10.0
    assert set(s["marker_rms_mm_per_marker"]) == set(s["markers"])
    assert s["calibration"]["markerset"] == "synthetic"
    q = np.load(out / "q.npz")
    assert q["q"].shape == (150, 4, 12) and list(q["segment_names"]) == list(gj.SEGMENTS)


def test_batch_with_gaps_reports_partial_frames(files, tmp_path, capsys):
    out = tmp_path / "batch"
    rc, stdout, err = _run(
        [
            "solve",
            files["static"],
            files["walk"],
            files["gaps"],
            "--model",
            "SSS,SHS",
            "--markerset",
            files["mapping"],
            "--out",
            out,
            "--no-plot",
        ],
        capsys,
    )
    assert rc == 3, err  # frames 50-89 of walk_gaps cannot be solved: results for the rest, exit status 3
    assert "4/4" in err  # progress
    assert "2 of 4 trial-model run(s) solved every frame" in err
    for trial in ("walk", "walk_gaps"):
        for m in ("SSS", "SHS"):
            assert (out / trial / m / "summary.json").exists()
    s = json.loads((out / "walk_gaps" / "SHS" / "summary.json").read_text())
    assert s["outcomes"]["too_few_markers"]["frames"] == [[50, 89]]
    assert s["gaps"]["segments_with_too_few_markers"] == {"thigh": [[50, 89]]}
    assert s["converged_fraction"] == pytest.approx(110 / 150)
    assert "40 frame(s)" in stdout and "fewer than 3" in stdout
    _, a = _read_csv(out / "walk_gaps" / "SHS" / "angles.csv")
    assert a.shape[0] == 150  # no frame dropped
    assert np.all(np.isnan(a[50:90, 1:])) and np.all(np.isfinite(a[:50, 1:]))
    frames = (out / "walk_gaps" / "SHS" / "frames.csv").read_text().splitlines()
    assert len(frames) == 151 and ",3," in frames[51] and ",0,converged" in frames[1]


def _bad(argv, capsys, *expected):
    rc, stdout, err = _run(argv, capsys)
    assert rc in (2, 4), (stdout, err)  # 2: stopped before solving; 4: every trial failed, nothing solved
    assert "Traceback" not in err
    for e in expected:
        assert e in err, (e, err)
    return err


def test_bad_input_messages(files, tmp_path, capsys):
    st, walk, mp = files["static"], files["walk"], files["mapping"]
    common = ["--markerset", mp, "--out", tmp_path / "o", "--no-plot", "--model", "SSS"]
    # a missing file
    _bad(["solve", tmp_path / "nope.trc", walk, *common], capsys, "no such file", "nope.trc")
    _bad(["solve", st, tmp_path / "absent.c3d", *common], capsys, "no such file")
    # not a C3D or TRC file
    txt = tmp_path / "trial.txt"
    txt.write_text("hello\n")
    _bad(["solve", st, txt, *common], capsys, "trial.txt")
    # a corrupt C3D and a truncated TRC
    c3d = tmp_path / "corrupt.c3d"
    c3d.write_bytes(np.random.default_rng(0).bytes(700))
    _bad(["solve", st, c3d, *common], capsys, "corrupt.c3d")
    trunc = tmp_path / "trunc.trc"
    trunc.write_text("\n".join(walk.read_text().splitlines()[:3]) + "\n")
    _bad(["solve", trunc, walk, *common], capsys, "trunc.trc")
    # a static without a landmark: the message lists it and shows a mapping
    s = synthetic_static(n_frames=5)
    keep = [i for i, x in enumerate(s.labels) if x != "RMFE"]
    nomfe = write_trc(
        tmp_path / "static_nomfe.trc", gj.Trial(s.markers[:, keep], tuple(s.labels[i] for i in keep), 100.0)
    )
    _bad(["solve", nomfe, walk, *common], capsys, "RMFE", "[landmarks]")
    # a unit mismatch: the trial in metres but declared as millimetres
    wrong = write_trc(tmp_path / "walk_units.trc", gj.load_trial(walk), units="mm", scale=1.0, z_up=False)
    _bad(["solve", st, wrong, *common], capsys, "units")
    # a static whose thigh markers are collinear (and a trial without the knee landmarks)

    def line_up(lm):
        a, b = lm["RGTR"], lm["RLFE"]
        for k, f in (("RTH1", 0.3), ("RTH2", 0.5), ("RTH3", 0.7)):
            lm[k] = a + f * (b - a)

    col = write_trc(tmp_path / "static_collinear.trc", synthetic_static(n_frames=5, edit=line_up))
    t = gj.load_trial(walk)
    keep = [i for i, x in enumerate(t.labels) if x not in ("RLFE", "RMFE", "RGTR")]
    noknee = write_trc(
        tmp_path / "walk_noknee.trc", gj.Trial(t.markers[:, keep], tuple(t.labels[i] for i in keep), t.rate, t.time)
    )
    _bad(["solve", col, noknee, "--markerset", mp, "--out", tmp_path / "o", "--model", "SSS"], capsys, "collinear")
    # bad options
    _bad(["solve", st, walk, "--model", "XYZ", "--out", tmp_path / "o"], capsys, "joint model")
    _bad(["solve", st, walk, "--markerset", tmp_path / "none.toml", "--out", tmp_path / "o"], capsys, "none.toml")
    # a batch keeps going past a bad trial, and says which failed
    rc, stdout, err = _run(["solve", st, walk, txt, *common], capsys)
    assert rc == 3 and "trial.txt" in err and (tmp_path / "o" / "walk" / "summary.json").exists()


def test_no_traceback_from_a_fresh_process(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "gojax.cli", "solve", str(tmp_path / "missing.trc"), str(tmp_path / "x.c3d")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and "no such file" in p.stderr


def test_a_fresh_process_writes_every_result_before_it_ends(tmp_path):
    """The ``gojax`` script ends its process at once after the command (no interpreter teardown):
    the exit status, the whole report on stdout and every result file, the figure drawn by the
    worker process included, are there."""
    static = shared_data("opensim_gait2354_subject01", "subject01_static.trc")
    walk = shared_data("opensim_gait2354_subject01", "subject01_walk1.trc")
    out = tmp_path / "o"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # stdout buffered, as usual in a pipe
    p = subprocess.run(
        [sys.executable, "-m", "gojax.cli", "solve", str(static), str(walk), "--model", "SSS", "--side", "right",
         "--out", str(out), "--quiet"],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "subject01_walk1.trc" in p.stdout and p.stdout.rstrip().endswith(str(out)), p.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["frames"] == 151 and s["converged_fraction"] == 1.0
    assert (out / "angles.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(np.loadtxt(out / "angles.csv", delimiter=",", skiprows=1)) == 151


def test_cli_on_opensim_subject01(tmp_path, capsys):
    static = shared_data("opensim_gait2354_subject01", "subject01_static.trc")
    walk = shared_data("opensim_gait2354_subject01", "subject01_walk1.trc")
    rc, stdout, err = _run(["solve", static, walk, "--model", "SSS", "--out", tmp_path], capsys)
    assert rc == 0, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["frames"] == 151 and s["converged_fraction"] == 1.0
    assert s["calibration"]["markerset"] == "opensim-gait2354"
    assert s["marker_rms_mm"] < 20 and all(v < 20 for v in s["marker_rms_mm_per_segment"].values())
    # our .mot next to OpenSim's IK: same columns and signs for hip flexion and knee angle
    from test_real_data import _read_mot

    ours = _read_mot(tmp_path / "kinematics.mot")
    ik = _read_mot(shared_data("opensim_gait2354_subject01", "subject01_walk1_ik.mot"))
    for col in ("hip_flexion_r", "knee_angle_r"):
        x = np.interp(ik["time"], ours["time"], ours[col])
        assert np.corrcoef(x, ik[col])[0, 1] > 0.95


def test_cli_without_static(tmp_path, capsys):
    trial = shared_data("ezc3d_qualisys_isb", "Qualisys.c3d")
    rc, stdout, err = _run(
        ["solve", "-", trial, "--model", "SHS", "--side", "left", "--out", tmp_path, "--no-plot"], capsys
    )
    assert rc == 0, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["side"] == "left" and s["converged_fraction"] == 1.0 and s["marker_rms_mm"] < 20
    assert any("mid-stance" in n for n in s["calibration"]["notes"])


def test_one_trial_is_solved_tiered_and_a_session_optimised(files, tmp_path, capsys, monkeypatch):
    """``gojax solve`` of one trial compiles its solver tiered (quick first: a short trial's solve
    is a small part of the command); of several trials, optimised at once (a session's solves pay
    for it). Seen in the calls' own choice (:attr:`gojax.Solver.compilation`)."""
    from gojax.solver import _solve

    seen = []
    choose = _solve._quick
    monkeypatch.setattr(_solve, "_quick", lambda compilation, *a: seen.append(compilation) or choose(compilation, *a))
    common = ["--model", "SSS", "--markerset", files["mapping"], "--no-plot", "--quiet"]
    rc, _, err = _run(["solve", files["static"], files["walk"], "--out", tmp_path / "one", *common], capsys)
    assert rc == 0, err
    one = set(seen)
    seen.clear()
    rc, _, err = _run(
        ["solve", files["static"], files["walk"], files["walk"], "--out", tmp_path / "two", *common], capsys
    )
    assert rc == 0, err
    assert one == {"tiered"} and set(seen) == {"optimised"}
