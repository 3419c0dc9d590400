"""Issue 14, end to end: ``gojax solve`` on damaged copies of subject01 (written to tmp_path)
exits with a status that says what was solved, never leaves a mix of two runs' files, and
names the real cause of a failure."""

import json

import pytest

from conftest import shared_data
from gojax.cli import build_parser, main
from gojax.cli._outcome import EXIT_ERROR, EXIT_NOTHING, EXIT_OK, EXIT_PARTIAL


def _run(argv, capsys):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    assert "nan mm" not in cap.out + cap.err
    return rc, cap.out, cap.err


@pytest.fixture(scope="module")
def subject01():
    return (
        shared_data("opensim_gait2354_subject01", "subject01_static.trc"),
        shared_data("opensim_gait2354_subject01", "subject01_walk1.trc"),
    )


def _blank(walk, tmp_path, label, rows, name):
    """A copy of the walk with ``label``'s cells blank in the data rows ``rows`` (0-based)."""
    lines = walk.read_text().splitlines()
    labels = [c for c in lines[3].split("\t")[2:] if c.strip()]
    k = 2 + 3 * labels.index(label)
    for r in rows:
        cells = lines[6 + r].split("\t")
        cells[k : k + 3] = ["", "", ""]
        lines[6 + r] = "\t".join(cells)
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_help_documents_the_exit_status():
    sub = build_parser()._subparsers._group_actions[0].choices["solve"]
    text = " ".join(sub.format_help().split())
    for code in (EXIT_OK, EXIT_PARTIAL, EXIT_NOTHING, EXIT_ERROR):
        assert f"{code} when" in text or f"{code} for" in text
    assert "nothing could be solved" in text and "results are written for the rest" in text


def test_command_line_errors_before_solving(subject01, tmp_path, capsys):
    static, walk = subject01
    rc, _, err = _run(["solve", static, walk, "--model", "", "--out", tmp_path / "o"], capsys)
    assert rc == EXIT_ERROR and "names no joint model" in err and "--model PPS" in err
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    rc, out, err = _run(["solve", static, walk, "--out", blocker / "res"], capsys)
    assert rc == EXIT_ERROR and "not writable" in err and "--out" in err and "solve:" not in out


def test_exit_status_and_a_reused_output_folder(subject01, tmp_path, capsys):
    """One folder, four runs: the undamaged walk (0, with angles.png); V.Sacral blank in 30
    frames with --no-plot (3: the old angles.png gone, the rest written); V.Sacral blank in
    every frame (4, nothing solved); a walk with a deleted cell (4: refused, naming the line,
    and the previous results removed so that none is taken for this run's)."""
    static, walk = subject01
    out = tmp_path / "res"
    common = ["--model", "SSS", "--out", out, "--quiet"]
    rc, stdout, err = _run(["solve", static, walk, *common], capsys)
    assert rc == EXIT_OK, err
    assert (out / "angles.png").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["frames_not_converged"] == 0 and s["converged_frames"] == 151

    gap = _blank(walk, tmp_path, "V.Sacral", range(40, 70), "walk_gap.trc")
    rc, stdout, err = _run(["solve", static, gap, *common, "--no-plot"], capsys)
    assert rc == EXIT_PARTIAL, err
    assert not (out / "angles.png").exists()  # no stale figure of the previous trial
    assert not list(out.glob(".gojax-*"))
    s = json.loads((out / "summary.json").read_text())
    assert s["trial"] == "walk_gap" and s["outcomes"]["too_few_markers"]["frames"] == [[40, 69]]
    assert s["frames_not_converged"] == 30 and s["marker_rms_mm"] is not None
    assert "incomplete: 0 of 1 trial-model run(s) solved every frame" in err and "exit status 3" in err
    assert "over the 121 converged frames" in stdout

    never = _blank(walk, tmp_path, "V.Sacral", range(151), "walk_nosacral.trc")
    rc, stdout, err = _run(["solve", static, never, *common, "--no-plot"], capsys)
    assert rc == EXIT_NOTHING, err
    assert "nothing could be solved" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["converged_frames"] == 0 and s["marker_rms_mm"] is None
    assert " n/a " in stdout

    lines = walk.read_text().splitlines()
    lines[6:] = [line.replace("\t", "", 1) if k == 3 else line for k, line in enumerate(lines[6:])]
    deleted = tmp_path / "walk_deleted.trc"
    deleted.write_text("\n".join(lines) + "\n")
    rc, stdout, err = _run(["solve", static, deleted, *common], capsys)
    assert rc == EXIT_NOTHING, err
    assert "line 10 has 125 cells where the header's lines have 126" in err and "units" not in err
    assert "previous run's results there removed" in err
    assert not (out / "summary.json").exists() and not (out / "angles.csv").exists()


def test_a_static_with_cm_for_mm_is_called_a_units_problem(subject01, tmp_path, capsys):
    static, walk = subject01
    lines = static.read_text().splitlines()
    vals = lines[2].split("\t")
    vals[4] = "cm"
    lines[2] = "\t".join(vals)
    cm = tmp_path / "static_cm.trc"
    cm.write_text("\n".join(lines) + "\n")
    rc, _, err = _run(["solve", cm, walk, "--model", "SSS", "--out", tmp_path / "o", "--quiet"], capsys)
    assert rc in (EXIT_ERROR, EXIT_NOTHING), err
    assert "10x too large" in err and "--units mm on the command line" in err
    assert "landmark" not in err.lower()
