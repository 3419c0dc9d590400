"""The study: gait-cycle normalisation, model comparison tables and figures, validation, demo."""

import csv
import json

import numpy as np
import pytest

import gojax as gj
from gojax import study
from gojax.study import run_demo

# one worker runs the module, so that its module-scoped demo runs once
pytestmark = pytest.mark.xdist_group("study_demo")


def test_normalise_to_cycle_closed_form():
    t = np.linspace(0.0, 3.0, 301)
    strikes = np.array([0.5, 1.5, 2.5])
    v = np.sin(2 * np.pi * (t - 0.5))  # one period per cycle
    curve, n = study.normalise_to_cycle(t, v, strikes)
    assert n == 2
    np.testing.assert_allclose(curve[:, 0], np.sin(2 * np.pi * study.CYCLE / 100), atol=1e-3)
    curve, n = study.normalise_to_cycle(t, v, np.array([1.0]))  # no complete cycle: whole trial
    assert n == 0 and np.isfinite(curve).all()


def test_heel_strikes_follow_the_cadence():
    model, trial, truth = gj.synthetic.walking_trial(joints="SSS", n_frames=500, cadence_hz=0.9)
    hs = study.heel_strikes_from_markers(truth.q, trial.time)
    assert len(hs) >= 3
    np.testing.assert_allclose(np.diff(hs), 1 / 0.9, atol=0.02)
    strikes, source = study.gait_cycles(trial, "right", truth.q)
    assert source.startswith("kinematics")
    events = gj.Trial(trial.markers, trial.labels, trial.rate, events={"Right Foot Strike": np.array([0.3, 1.4, 2.5])})
    strikes, source = study.gait_cycles(events, "right")
    assert source == "events" and len(strikes) == 3


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    lines = []
    summary = run_demo(out, n_frames=200, echo=lines.append)
    return out, summary, "\n".join(lines)


def test_demo_writes_tables_figures_and_summary(demo):
    out, summary, text = demo
    for name in (
        "table1.csv",
        "table1.md",
        "table2.csv",
        "table2.md",
        "figure1.png",
        "figure2.png",
        "figure3.png",
        "validation.csv",
        "validation.md",
        "validation.png",
        "summary.json",
    ):
        assert (out / name).stat().st_size > 100, name
    assert (out / "figure1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.reader(open(out / "table1.csv")))
    assert rows[0] == ["pair"] + list(study.ANGLE_COLUMNS)
    assert [r[0] for r in rows[1:]] == [f"{a}-{b}" for a, b in study.PAIRS] + ["Average"]
    rows2 = list(csv.reader(open(out / "table2.csv")))
    assert rows2[0] == ["pair"] + list(study.DISPLACEMENT_COLUMNS)
    assert json.loads((out / "summary.json").read_text())["frames"] == 200
    assert "Table 1" in text and "Table 2" in text and "demo finished in" in text
    for m, s in summary["models"].items():
        assert s["converged_fraction"] == 1.0, m
        assert s["max_constraint_residual"] <= 1e-10, m


def test_paper_findings_on_the_synthetic_study(demo):
    _, summary, _ = demo
    t1, t2 = summary["table1"], summary["table2"]
    # displacements vanish unless a P mechanism is involved
    assert all(v == pytest.approx(0.0, abs=1e-6) for v in t2["USS-SSS"].values())
    assert all(v == pytest.approx(0.0, abs=1e-6) for v in t2["SHS-SSS"].values())
    assert t2["PPS-SSS"]["knee_AP"] > 1.0
    assert t2["PSS-SSS"]["ankle_AP"] > 0.0 and t2["PSS-SSS"]["knee_AP"] == pytest.approx(0.0, abs=1e-6)
    # hip kinematics and knee flexion vary little; knee IER varies more
    avg = t1["Average"]
    assert avg["knee_FE"] < avg["knee_IER"] and avg["hip_FE"] < avg["knee_IER"]


def test_generating_model_recovers_the_truth_best(demo):
    _, summary, _ = demo
    err = summary["validation_rms_error"]
    for col in ("knee_AA", "knee_IER", "knee_AP", "ankle_AA", "ankle_IER"):
        best = min(err, key=lambda m: err[m][col])
        assert err["PPS"][col] <= err[best][col] + 0.05, (col, best, err[best][col], err["PPS"][col])
    # at the noise level: 1 mm noise and 10 mm artefact give sub-degree, sub-millimetre knee errors
    assert err["PPS"]["knee_IER"] < 1.0 and err["PPS"]["knee_AP"] < 1.0
    assert err["SSS"]["knee_AP"] > 2.0  # a spherical knee cannot follow the rollback


def test_compare_models_with_a_subset_and_several_trials():
    builder = gj.synthetic.subject_model
    trials = [
        gj.synthetic.walking_trial(joints="SHS", n_frames=150, noise_mm=1.0, sta_mm=5.0, seed=s)[1] for s in (1, 2)
    ]
    comp = study.compare_models(builder, trials, models=("SSS", "SHS"))
    assert list(comp.table1) == ["SHS-SSS", "Average"]
    assert len(comp.curves) == 2  # two trials with the same name are kept apart
    single = [study.compare_models(builder, [t], models=("SSS", "SHS")).table1["SHS-SSS"]["knee_IER"] for t in trials]
    assert comp.table1["SHS-SSS"]["knee_IER"] == pytest.approx(np.mean(single), rel=1e-9)
