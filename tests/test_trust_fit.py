"""Issue 14: "converged" says something about the fit. Damaged inputs built from the shared trials
(a static of a smaller subject, a collinear thigh cluster, a duplicated label before the real
marker, swapped markers; TRC and C3D) are flagged by :func:`gojax.check_fit`, and every frame that
differs by more than 5 degrees from the undamaged run carries a warning; the undamaged shared
trials raise no alarm."""

import dataclasses
import json

import ezc3d
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gojax as gj
from conftest import shared_data
from gojax import subject
from gojax.cli import main
from gojax.cli._outcome import EXIT_OK, EXIT_PARTIAL
from gojax.solver import SUCCESS
from gojax.solver._results import IMPLAUSIBLE

pytestmark = pytest.mark.xdist_group("real_trials")

S01 = ("opensim_gait2354_subject01", "subject01_static.trc"), ("opensim_gait2354_subject01", "subject01_walk1.trc")
IST = ("c3dorg_ist_static_gait", "Static_Pose.c3d"), ("c3dorg_ist_static_gait", "Gait_with_EMG.c3d")
ISB = (None, ("ezc3d_qualisys_isb", "Qualisys.c3d"))
_CACHE: dict = {}


def _load(parts):
    return subject.load_standard(shared_data(*parts))[0]


def _solve(static, walk, joints="PPS"):
    """``(calibration, prepared trial, solution, fit check, angles [F, 9] deg)``."""
    c = gj.calibrate_static(static, joints, labels=walk.labels)
    tr = c.prepare(walk)
    sol = gj.solve(c.model, tr)
    fit = gj.check_fit(c, tr, sol)
    kin = gj.joint_kinematics(c.model, sol.q)
    ang = np.concatenate([np.asarray(kin.angles[j]) for j in ("hip", "knee", "ankle")], axis=1)
    return c, tr, sol, fit, ang


def undamaged(name, joints="PPS"):
    key = (name, joints)
    if key not in _CACHE:
        static_parts, walk_parts = {"s01": S01, "ist": IST, "isb": ISB}[name]
        walk = _load(walk_parts)
        static = walk if static_parts is None else _load(static_parts)
        _CACHE[key] = (static, walk, _solve(static, walk, joints))
    return _CACHE[key]


def _replace(trial, **markers):
    """``trial`` with some markers' trajectories replaced: ``label=[F, 3]``."""
    m = np.array(trial.markers)
    for lab, x in markers.items():
        m[:, trial.labels.index(lab.replace("__", "."))] = x
    return dataclasses.replace(trial, markers=m)


def _scaled(trial, factor, pelvis):
    """Every marker scaled by ``factor`` about the pelvis markers' centroid, frame by frame."""
    c = np.nanmean(trial.select(pelvis), axis=1, keepdims=True)
    return dataclasses.replace(trial, markers=c + factor * (trial.markers - c))


def _assert_no_silent_wrong_frame(name, damaged_fit, damaged_angles, sol, reference_angles, damage_changes_angles=True):
    """The acceptance: no frame that differs by more than 5 deg from the undamaged run is
    called converged without a warning (and, unless ``damage_changes_angles`` is False, some
    frame does differ: else the damage shows nothing)."""
    res = np.asarray(damaged_fit.result)
    d = np.abs(damaged_angles - reference_angles)
    diff = np.where(np.isfinite(d).any(1), np.nanmax(np.where(np.isfinite(d), d, -1.0), axis=1), 0.0)
    wrong = np.flatnonzero(diff > 5.0)
    silent = [f for f in wrong if res[f] == SUCCESS]
    assert not silent, (name, silent, diff[silent], damaged_fit.warning())
    assert wrong.size or not damage_changes_angles, (
        f"{name}: the damage did not change the angles, the test shows nothing"
    )
    # the flagged frames are the converged ones: the solution said converged, the check did not
    assert np.all(res[np.asarray(sol.result) == SUCCESS] == IMPLAUSIBLE) or not damaged_fit.trial_implausible


# ---------------------------------------------------------------- no false alarm


@pytest.mark.parametrize("name", ["s01", "ist", "isb"])
def test_every_frame_of_the_undamaged_shared_trials_passes(name):
    _, _, (c, tr, sol, fit, _) = undamaged(name)
    res = np.asarray(sol.result)
    assert fit.n_implausible == 0 and not fit.trial_implausible, fit.warning()
    np.testing.assert_array_equal(fit.result, res)
    assert fit.warning() == ""
    # the thresholds stated in the docstring: K spreads of noise with the static's own spread in it
    for lab in c.model.marker_labels:
        t = fit.thresholds[lab]
        assert t["threshold"] == pytest.approx(gj.subject._plausibility.K_SIGMA * t["noise"])
        assert t["noise"] >= max(t["spread"], t["static"], gj.subject._plausibility.FLOOR_MM)
        assert t["static"] == pytest.approx(c.marker_spread_mm[lab])


def test_the_undamaged_trial_under_another_joint_model_passes():
    _, _, (_, _, _, fit, _) = undamaged("s01", "SSS")
    assert fit.n_implausible == 0, fit.warning()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["s01", "ist", "isb"])
def test_every_joint_model_on_the_undamaged_shared_trials_passes(name):
    """No false alarm under any of the seven joint models (the check is the model's fit's, and
    each model leaves the markers a different residual)."""
    for joints in gj.JOINT_MODELS:
        _, _, (_, _, sol, fit, _) = undamaged(name, joints)
        assert np.any(np.asarray(sol.result) == SUCCESS), (name, joints)
        assert fit.n_implausible == 0 and not fit.trial_implausible, (name, joints, fit.warning())
        assert fit.unchecked == (), (name, joints)  # medial markers: every segment is measured


# ---------------------------------------------------------------- damaged inputs (Python API)


@pytest.mark.parametrize("factor", [0.85, 1.15])
def test_a_static_of_a_smaller_or_larger_subject_is_implausible(factor):
    static, walk, (_, _, _, _, ref) = undamaged("s01")
    small = _scaled(static, factor, ["R.ASIS", "L.ASIS", "V.Sacral"])
    c, tr, sol, fit, ang = _solve(small, walk)
    assert fit.trial_implausible
    assert "thigh" in fit.segments()
    thigh = [r for r in fit.reasons if r["segment"] == "thigh" and r["check"] == "length"]
    assert thigh and thigh[0]["value_mm"] > 30  # a thigh 15 % off: about 65 mm
    msg = fit.warning()
    assert "static of another subject or session" in msg and "swapped or mislabelled" in msg
    assert "R.Thigh.Upper" in msg
    _assert_no_silent_wrong_frame(f"static x{factor}", fit, ang, sol, ref)


def test_a_collinear_thigh_cluster_is_implausible():
    static, walk, (_, _, _, _, ref) = undamaged("s01")
    up, rear, front = (walk.select([k])[:, 0] for k in ("R.Thigh.Upper", "R.Thigh.Rear", "R.Thigh.Front"))
    d = (rear - up) / np.linalg.norm(rear - up, axis=1, keepdims=True)
    on_line = up + np.sum((front - up) * d, 1, keepdims=True) * d  # Front projected on the Upper-Rear line
    c, tr, sol, fit, ang = _solve(static, _replace(walk, R__Thigh__Front=on_line))
    assert "thigh" in fit.segments()
    assert any("R.Thigh.Front" in r["markers"] for r in fit.reasons if r["segment"] == "thigh")
    _assert_no_silent_wrong_frame("collinear thigh", fit, ang, sol, ref)


def test_swapped_markers_of_two_segments_are_implausible():
    static, walk, (_, _, _, _, ref) = undamaged("s01")
    thigh, shank = walk.select(["R.Thigh.Front"])[:, 0], walk.select(["R.Shank.Front"])[:, 0]
    c, tr, sol, fit, ang = _solve(static, _replace(walk, R__Thigh__Front=shank, R__Shank__Front=thigh))
    assert {"thigh", "shank"} <= set(fit.segments()), fit.warning()
    _assert_no_silent_wrong_frame("swapped thigh/shank", fit, ang, sol, ref)


def test_a_marker_swapped_in_a_few_frames_flags_those_frames():
    static, walk, (_, _, sol0, _, ref) = undamaged("s01")
    a, b = walk.select(["R.Thigh.Upper"])[:, 0].copy(), walk.select(["R.Thigh.Rear"])[:, 0].copy()
    frames = np.arange(60, 64)
    a[frames], b[frames] = b[frames].copy(), a[frames].copy()
    c, tr, sol, fit, ang = _solve(static, _replace(walk, R__Thigh__Upper=a, R__Thigh__Rear=b))
    assert not fit.trial_implausible
    # those frames do not converge (the solver says so) or are flagged
    assert np.all(fit.result[frames] != SUCCESS), fit.result[frames]
    assert fit.n_implausible <= 2 * frames.size  # the frames, not the trial
    assert np.all(fit.result[np.setdiff1d(np.arange(fit.result.size), frames)] == SUCCESS)
    # the marker-based guess turns the thigh over in those frames; the fallback starts them from
    # their converged neighbours and keeps the thigh on its side (from their own guess, at b2e02a5,
    # the angles were 167-176 deg off): flagged, and not wrong either
    solved = frames[np.asarray(sol.result)[frames] == SUCCESS]
    assert np.nanmax(np.abs(ang[solved] - ref[solved])) <= 1.0, np.abs(ang[frames] - ref[frames]).max(1)
    _assert_no_silent_wrong_frame("swap in 4 frames", fit, ang, sol, ref, damage_changes_angles=False)


# ---------------------------------------------------------------- damaged files, command line


def _trc_rows(path):
    lines = path.read_text().splitlines()
    labels = [c for c in lines[3].split("\t")[2:] if c.strip()]
    return lines, labels


def _scale_trc(src, dst, factor, pelvis):
    """A TRC copy with every marker scaled by ``factor`` about the pelvis markers' centroid."""
    lines, labels = _trc_rows(src)
    out = lines[:6]
    for line in lines[6:]:
        cells = line.split("\t")
        if len(cells) < 2 + 3 * len(labels):
            out.append(line)
            continue
        xyz = np.array([[float(x) for x in cells[2 + 3 * k : 5 + 3 * k]] for k in range(len(labels))])
        c = xyz[[labels.index(p) for p in pelvis]].mean(0)
        xyz = c + factor * (xyz - c)
        out.append("\t".join(cells[:2] + [f"{x:.5f}" for x in xyz.ravel()] + cells[2 + 3 * len(labels) :]))
    dst.write_text("\n".join(out) + "\n")
    return dst


def _duplicate_label_before(src, dst, label, data_of):
    """A TRC copy with a column group labelled ``label`` (holding ``data_of``'s values) inserted
    before the real ``label``: the reader keeps the first and renames the real one ``label_2``."""
    lines, labels = _trc_rows(src)
    k, j = labels.index(label), labels.index(data_of)
    head3 = lines[3].split("\t")
    head3[2 + 3 * k : 2 + 3 * k] = [label, "", ""]
    out = lines[:3] + ["\t".join(head3)]
    head4 = lines[4].split("\t")
    n = len(labels) + 1
    out.append("\t".join(head4[:2] + [f"{a}{i + 1}" for i in range(n) for a in "XYZ"]))
    out.append(lines[5])
    for line in lines[6:]:
        cells = line.split("\t")
        if len(cells) < 2 + 3 * len(labels):
            out.append(line)
            continue
        cells[2 + 3 * k : 2 + 3 * k] = cells[2 + 3 * j : 5 + 3 * j]
        out.append("\t".join(cells))
    header2 = out[2].split("\t")
    header2[3] = str(n)  # NumMarkers
    out[2] = "\t".join(header2)
    dst.write_text("\n".join(out) + "\n")
    return dst


def _cli(static, walk, out, capsys):
    # one limb: these are the single-limb fit check's cases (both limbs: tests/test_cli_bilateral.py)
    args = ["solve", str(static), str(walk), "--model", "PPS", "--side", "right", "--out", str(out)]
    rc = main(args + ["--no-plot", "--quiet"])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return rc, cap.out + cap.err


def _frames_csv(path):
    rows = path.read_text().splitlines()[1:]
    return np.array([int(r.split(",")[1]) for r in rows])


def test_cli_a_static_of_a_smaller_subject_exits_flagged_trc(tmp_path, capsys):
    static, walk = (shared_data(*p) for p in S01)
    small = _scale_trc(static, tmp_path / "small_static.trc", 0.85, ["R.ASIS", "L.ASIS", "V.Sacral"])
    rc, text = _cli(small, walk, tmp_path / "out", capsys)
    assert rc == EXIT_PARTIAL, text
    assert "implausible" in text and "static of another subject or session" in text and "thigh" in text
    res = _frames_csv(tmp_path / "out" / "frames.csv")
    assert np.sum(res == IMPLAUSIBLE) > 0.9 * res.size
    assert not np.any(res == SUCCESS)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["outcomes"]["implausible"]["count"] == s["implausible_frames"] == int(np.sum(res == IMPLAUSIBLE))
    assert s["fit_check"]["trial_implausible"] and s["fit_check"]["thresholds_mm"]
    # the values are kept (flagged, not hidden): a clinician can see what was computed
    angles = np.genfromtxt(tmp_path / "out" / "angles.csv", delimiter=",", skip_header=1)
    assert np.isfinite(angles[res == IMPLAUSIBLE, 1:]).all()


def test_cli_a_duplicated_label_before_the_real_marker_is_flagged_trc(tmp_path, capsys):
    static, walk = (shared_data(*p) for p in S01)
    dup = _duplicate_label_before(walk, tmp_path / "dup.trc", "R.Thigh.Front", "R.Shank.Front")
    rc, text = _cli(static, dup, tmp_path / "out", capsys)
    assert rc == EXIT_PARTIAL, text
    assert "R.Thigh.Front" in text and "implausible" in text
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["implausible_frames"] > 0.9 * s["frames"]


def test_cli_swapped_left_and_right_knee_markers_are_flagged_c3d(tmp_path, capsys):
    static, walk = (shared_data(*p) for p in IST)
    c = ezc3d.c3d(str(walk))
    labels = list(c["parameters"]["POINT"]["LABELS"]["value"])
    r, left = labels.index("RLFC"), labels.index("LLFC")
    labels[r], labels[left] = labels[left], labels[r]
    c["parameters"]["POINT"]["LABELS"]["value"] = labels
    p = tmp_path / "swapped.c3d"
    c.write(str(p))
    rc, text = _cli(static, p, tmp_path / "out", capsys)
    assert rc == EXIT_PARTIAL, text
    assert "RLFC" in text and "thigh" in text
    # the undamaged walk: exit 0, no implausible frame
    rc0, text0 = _cli(static, walk, tmp_path / "out0", capsys)
    s0 = json.loads((tmp_path / "out0" / "summary.json").read_text())
    assert s0["implausible_frames"] == 0 and "implausible" not in text0
    assert rc0 in (EXIT_OK, EXIT_PARTIAL)  # IST has a frame or two with a gap: 3 says so, not the fit


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.lists(st.one_of(st.floats(0.0, 1e3), st.just(float("nan"))), min_size=1, max_size=4).map(tuple),
        min_size=1,
        max_size=60,
    ).filter(lambda rows: len({len(r) for r in rows}) == 1)
)
def test_the_robust_centre_and_spread_are_numpys_median_and_percentiles(rows):
    """The fit check's centre and spread of each marker's residuals, from one sort of every
    column, are numpy's median, MAD and 5-95 % percentiles of the column's finite values, to the bit."""
    from gojax.subject._pattern_fit import _MAD_TO_SD, _robust_columns

    x = np.array(rows, float)
    med, spread = _robust_columns(x)
    for k in range(x.shape[1]):
        v = x[:, k][np.isfinite(x[:, k])]
        if not v.size:
            assert np.isnan(med[k]) and np.isnan(spread[k])
            continue
        m = np.median(v)
        lo, hi = np.percentile(v, [5.0, 95.0])
        assert med[k] == m and spread[k] == max(_MAD_TO_SD * np.median(np.abs(v - m)), (hi - lo) / 3.29)
