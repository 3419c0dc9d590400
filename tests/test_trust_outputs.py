"""Issue 14, the results: a frame that did not converge is NaN in every file and in the Python
API's angles, the summary's statistics are over the converged frames, and the console never
prints "nan mm"."""

import dataclasses
import json

import numpy as np
import pytest

import gojax as gj
from gojax.cli._outcome import EXIT_NOTHING, EXIT_OK, EXIT_PARTIAL, exit_status, mm
from gojax.data import mask_unconverged, summarise, write_trial_outputs
from gojax.solver import NONFINITE, NOT_CONVERGED, SUCCESS


@pytest.fixture(scope="module")
def diverged():
    """A solved synthetic walk of 8 frames, with frame 2 made to diverge (q ~ 1e163, residuals
    ~ 1e153, as the issue saw) and frame 5 not converged."""
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=8, seed=3)
    sol = gj.solve(model, trial)
    assert np.all(np.asarray(sol.result) == SUCCESS)
    q = np.array(sol.q)
    res = np.array(sol.result)
    cr = np.array(sol.constraint_residual)
    mr = np.array(sol.marker_residual)
    q[2] = 1e163
    res[2], cr[2], mr[2] = NONFINITE, 1e150, 1e153
    res[5] = NOT_CONVERGED
    bad = dataclasses.replace(sol, q=q, result=res, constraint_residual=cr, marker_residual=mr)
    return model, trial, sol, bad


def test_mask_unconverged_is_nan_exactly_where_not_converged(diverged):
    _, _, good, bad = diverged
    m = mask_unconverged(bad)
    off = np.array([2, 5])
    keep = np.setdiff1d(np.arange(8), off)
    for name in ("q", "constraint_residual", "marker_residual", "multipliers"):
        x = np.asarray(getattr(m, name))
        assert np.isnan(x[off]).all(), name
        np.testing.assert_array_equal(x[keep], np.asarray(getattr(good, name))[keep])
    np.testing.assert_array_equal(m.result, bad.result)
    np.testing.assert_array_equal(mask_unconverged(m).q, m.q)  # twice: the same


def test_joint_kinematics_of_the_masked_q_is_nan_in_those_frames(diverged):
    """gj.joint_kinematics takes q only: given the masked q, the frames that did not converge get
    NaN angles, the others the same angles as the undamaged solution."""
    model, _, good, bad = diverged
    kin = gj.joint_kinematics(model, mask_unconverged(bad).q)
    ref = gj.joint_kinematics(model, good.q)
    for j in ("hip", "knee", "ankle"):
        a = np.asarray(kin.angles[j])
        assert np.isnan(a[[2, 5]]).all() and np.isfinite(a[[0, 1, 3, 4, 6, 7]]).all()
        np.testing.assert_allclose(a[[0, 1, 3, 4, 6, 7]], np.asarray(ref.angles[j])[[0, 1, 3, 4, 6, 7]], atol=1e-9)


def test_the_files_and_the_summary_hold_no_diverged_number(diverged, tmp_path):
    model, trial, good, bad = diverged
    s = summarise(model, trial, bad)
    ok = np.asarray(bad.result) == SUCCESS
    mr = np.asarray(good.marker_residual)[ok]  # an independent reference: the converged frames only
    assert s["marker_rms_mm"] == pytest.approx(1e3 * np.sqrt(np.mean(mr**2)), rel=1e-12)
    assert s["max_constraint_residual"] == pytest.approx(np.max(np.asarray(good.constraint_residual)[ok]))
    assert s["frames_not_converged"] == 2 and s["converged_frames"] == 6
    assert s["statistics_over"] == "converged frames"
    write_trial_outputs(tmp_path, model, trial, bad, summary=s, plot=False)
    q = np.load(tmp_path / "q.npz")
    assert np.isnan(q["q"][[2, 5]]).all() and np.nanmax(np.abs(q["q"])) < 10.0
    assert np.isnan(q["marker_residual"][2]).all() and np.isnan(q["constraint_residual"][[2, 5]]).all()
    rows = (tmp_path / "frames.csv").read_text().splitlines()
    assert rows[3].split(",")[1:5] == ["2", "non-finite iterate", "", ""]
    assert rows[6].split(",")[1] == "1" and rows[6].split(",")[3:5] == ["", ""]
    angles = (tmp_path / "angles.csv").read_text().splitlines()
    assert set(angles[3].split(",")[1:]) == {""}
    assert "e+15" not in (tmp_path / "frames.csv").read_text() + (tmp_path / "displacements.csv").read_text()
    json.loads((tmp_path / "summary.json").read_text())


def test_nothing_converged_gives_null_statistics_and_n_a_on_the_console(diverged):
    model, trial, _, bad = diverged
    none = dataclasses.replace(bad, result=np.full(8, NOT_CONVERGED))
    s = summarise(model, trial, none)
    assert s["marker_rms_mm"] is None and s["max_constraint_residual"] is None and s["frames_not_converged"] == 8
    assert mm(s["marker_rms_mm"]).strip() == "n/a" and mm(float("nan")).strip() == "n/a"
    assert mm(12.345) == "  12.35 mm"


def test_exit_status_rules():
    assert exit_status(solved_frames=300, incomplete=0) == EXIT_OK == 0
    assert exit_status(solved_frames=300, incomplete=1) == EXIT_PARTIAL
    assert exit_status(solved_frames=0, incomplete=2) == EXIT_NOTHING
    assert len({EXIT_OK, EXIT_PARTIAL, EXIT_NOTHING, 2}) == 4  # 2: argparse's and gojax's command-line error
