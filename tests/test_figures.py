"""The angles figure drawn by the worker process (:class:`gojax.data.FigureWorker`) is the figure
drawn in the command's own process, and a figure that cannot be drawn is said, never lost."""

import numpy as np
import pytest

from gojax.data import FigureWorker, plot_bilateral_angles
from gojax.data._figures import angle_panels


def _angles(n=120, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    names = [f"{j}_{a}" for j in ("hip", "knee", "ankle") for a in ("FE", "AA", "IER")]
    names += ["pelvis_tilt", "pelvis_obliquity", "pelvis_rotation"]
    angles = {
        f"{s}_{c}": 20 * np.sin(3 * t + k) + rng.normal(size=n) for s in ("right", "left") for k, c in enumerate(names)
    }
    angles["left_knee_FE"][40:55] = np.nan  # a run not solved: a grey band
    return t, angles


def test_the_worker_draws_the_same_figure_as_this_process(tmp_path):
    pytest.importorskip("matplotlib")
    t, angles = _angles()
    here = plot_bilateral_angles(tmp_path / "here.png", t, angles, title="trial: PPS", label="gojax PPS")
    worker = FigureWorker()
    assert worker._proc is not None  # the process started
    worker.draw(tmp_path / "worker.png", t, *angle_panels(angles, True, "trial: PPS", "gojax PPS"))
    assert worker.close() == {}
    assert (tmp_path / "worker.png").read_bytes() == here.read_bytes()  # the same pixels and metadata


def test_a_figure_that_cannot_be_drawn_is_said(tmp_path):
    t, angles = _angles()
    worker = FigureWorker()
    bad = tmp_path / "no such folder" / "angles.png"
    worker.draw(bad, t, *angle_panels(angles, True))
    worker.draw(tmp_path / "good.png", t, *angle_panels(angles, True))
    failed = worker.close()
    assert list(failed) == [str(bad)] and "No such file or directory" in failed[str(bad)], failed
    assert (tmp_path / "good.png").exists()


def test_figures_are_drawn_here_when_the_worker_dies(tmp_path):
    t, angles = _angles()
    worker = FigureWorker()
    worker.draw(tmp_path / "a.png", t, *angle_panels(angles, True))
    worker._proc.kill()  # before or after it drew a.png: either way both figures exist
    worker._proc.wait()
    worker.draw(tmp_path / "b.png", t, *angle_panels(angles, True))
    assert worker.close() == {}
    assert (tmp_path / "a.png").exists() and (tmp_path / "b.png").exists()


def test_the_command_says_which_figure_it_could_not_draw(tmp_path, monkeypatch, capsys):
    """`gojax solve` reports a figure that could not be drawn as an error and exits non-zero,
    the other result files written."""
    from conftest import shared_data
    from gojax.cli._main import main

    folder = shared_data("opensim_gait2354_subject01")
    close = FigureWorker.close

    def failing_close(self):  # the worker ends as it does, and answers a failure
        close(self)
        return {str(tmp_path / "angles.png"): "OSError: disk full"}

    monkeypatch.setattr(FigureWorker, "close", failing_close)
    rc = main(
        ["solve", str(folder / "subject01_static.trc"), str(folder / "subject01_walk1.trc"), "--model", "SSS",
         "--side", "right", "--out", str(tmp_path), "--quiet"]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert rc != 0 and "cannot draw the angles figure: OSError: disk full" in err, err
    assert (tmp_path / "angles.csv").exists() and (tmp_path / "summary.json").exists()
