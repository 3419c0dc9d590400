"""One obvious path: ``gj.solve(gj.build_model(static, joints=m), trial)`` with no other
argument gives, on the shared real static + walk pairs and for all seven joint models,
what the command line gives (it calls the same function): every frame with markers
converged, max |Phi| <= 1e-10, the same q to 1e-8, and a marker RMS no worse.

The marker RMS bound is the command line's figure of the previous release (0.1.0, commit
da93fcd) on the same files, as it printed them (``gojax solve STATIC WALK --model all``,
two decimals), plus 0.01 mm for that rounding.
"""

import json
import warnings

import numpy as np
import pytest

import gojax as gj
from conftest import shared_data
from gojax.cli import main

# one worker solves the shared real trials, so that its compiled programs serve both modules
pytestmark = pytest.mark.xdist_group("real_trials")

#: marker RMS (mm) printed by ``gojax solve`` 0.1.0 on each pair, per joint model
PREVIOUS_RMS_MM = {
    "subject01": {"SSS": 5.12, "USS": 5.46, "PSS": 6.25, "SHS": 6.07, "SPS": 8.43, "UHS": 6.57, "PPS": 11.50},
    "ist": {"SSS": 4.96, "USS": 5.14, "PSS": 5.27, "SHS": 6.32, "SPS": 6.94, "UHS": 6.96, "PPS": 7.95},
}

PAIRS = {
    "subject01": (
        ("opensim_gait2354_subject01", "subject01_static.trc"),
        ("opensim_gait2354_subject01", "subject01_walk1.trc"),
    ),
    "ist": (("c3dorg_ist_static_gait", "Static_Pose.c3d"), ("c3dorg_ist_static_gait", "Gait_with_EMG.c3d")),
}


@pytest.mark.parametrize("pair", sorted(PAIRS))
def test_solve_with_no_other_argument_matches_the_command_line(pair, tmp_path):
    static_path, walk_path = (shared_data(*p) for p in PAIRS[pair])
    assert (
        main(
            [
                "solve",
                str(static_path),
                str(walk_path),
                "--model",
                "all",
                "--side",  # the single limb of gj.build_model's default (both limbs: tests/test_bilateral_real.py)
                "right",
                "--out",
                str(tmp_path),
                "--no-plot",
                "--quiet",
            ]
        )
        == 0
    )
    trial, _, _ = gj.load_standard(walk_path)  # the command line's laboratory frame (X anterior, Y up)
    for m in gj.JOINT_MODELS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", gj.MissingMarkersWarning)  # static-only landmarks (medial markers)
            sol = gj.solve(gj.build_model(static_path, joints=m), trial)
        res = np.asarray(sol.result)
        with_markers = res != gj.solver.TOO_FEW_MARKERS
        assert with_markers.any()
        assert np.all(res[with_markers] == gj.solver.SUCCESS), (m, sol.report())
        assert float(np.nanmax(np.asarray(sol.constraint_residual))) <= 1e-10, m
        cli_q = np.load(tmp_path / m / "q.npz")["q"]
        ours = np.asarray(sol.q)
        assert cli_q.shape == ours.shape
        same = np.isfinite(cli_q) & np.isfinite(ours)
        assert np.array_equal(np.isfinite(cli_q), np.isfinite(ours)), m
        assert float(np.max(np.abs(cli_q[same] - ours[same]))) <= 1e-8, m
        summary = json.loads((tmp_path / m / "summary.json").read_text())
        mr = np.asarray(sol.marker_residual)[with_markers]
        rms = 1e3 * float(np.sqrt(np.nanmean(mr**2)))
        assert abs(rms - summary["marker_rms_mm"]) <= 0.01, (m, rms, summary["marker_rms_mm"])
        assert rms <= PREVIOUS_RMS_MM[pair][m] + 0.01, (m, rms, PREVIOUS_RMS_MM[pair][m])
