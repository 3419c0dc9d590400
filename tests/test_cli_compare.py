"""`gojax compare` and `gojax demo` from the command line."""

import csv

import numpy as np
import pytest

from conftest import shared_data
from gojax import study
from gojax.cli import main


@pytest.mark.parametrize(
    "folder,static,walk",
    [
        ("opensim_gait2354_subject01", "subject01_static.trc", "subject01_walk1.trc"),
        ("c3dorg_ist_static_gait", None, None),
    ],
)
def test_compare_on_real_trials(tmp_path, capsys, folder, static, walk):
    base = shared_data(folder)
    if static is None:
        files = sorted(p.name for p in base.glob("*.c3d"))
        static = next(f for f in files if "static" in f.lower())
        walk = next(f for f in files if f != static)
    out = tmp_path / "cmp"
    assert main(["compare", str(base / static), str(base / walk), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for name in (
        "table1.csv",
        "table1.md",
        "table2.csv",
        "table2.md",
        "figure1.png",
        "figure2.png",
        "figure3.png",
        "summary.json",
    ):
        assert (out / name).stat().st_size > 100, name
    rows = {r[0]: r[1:] for r in csv.reader(open(out / "table2.csv"))}
    assert list(rows)[1:] == [f"{a}-{b}" for a, b in study.PAIRS] + ["Average"]
    cols = rows["pair"]
    uss = np.array(rows["USS-SSS"], float)
    assert np.all(np.abs(uss) < 1e-6)  # no displacement without a P mechanism
    assert float(rows["PPS-SSS"][cols.index("knee_AP")]) > 1.0
    # every frame converged, or was reported (the IST walk starts with one empty frame)
    for line in text.splitlines():
        if "warning:" in line:
            assert "fewer than 3" in line, line


def test_compare_bad_input(tmp_path, capsys):
    assert main(["compare", str(tmp_path / "missing.c3d"), str(tmp_path / "x.c3d"), "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err
