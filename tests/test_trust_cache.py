"""Issue 14: every runtime dependency is declared (``filelock``, without which JAX's persistent
compilation cache silently stays off), and in a fresh virtual environment the second
``gojax solve`` of the same trial loads its program from the cache, with no warning.

Measured on the 2-core CPU (2027-01, subject01 walk, SSS, --no-plot): first run 28.2 s wall
(compile 11.6 s), second run 8.9 s (compile 1.6 s); under load from other jobs, compile 22.1 s -> 2.5 s."""

import importlib.metadata
import json
import os
import re
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from conftest import shared_data

ROOT = Path(__file__).resolve().parents[1]


def test_filelock_is_a_declared_dependency():
    text = (ROOT / "pyproject.toml").read_text()
    deps = text.split("dependencies = [", 1)[1].split("]", 1)[0]
    assert re.search(r'"filelock>=[\d.]+"', deps)
    assert any(r.startswith("filelock") for r in importlib.metadata.requires("gojax") or [])
    import filelock  # noqa: F401  (JAX imports it for the cache's lock)


@pytest.mark.slow
def test_second_solve_in_a_fresh_venv_loads_from_the_cache(tmp_path):
    static = shared_data("opensim_gait2354_subject01", "subject01_static.trc")
    walk = shared_data("opensim_gait2354_subject01", "subject01_walk1.trc")
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(ROOT)], check=True, timeout=900)
    env = {**os.environ, "GOJAX_CACHE_DIR": str(tmp_path / "cache")}
    runs = []
    for k in (1, 2):
        out = tmp_path / f"out{k}"
        p = subprocess.run(
            [str(env_dir / "bin" / "gojax"), "solve", str(static), str(walk), "--model", "SSS"]
            + ["--out", str(out), "--no-plot", "--quiet"],
            capture_output=True,
            text=True,
            env=env,
            timeout=600,
            cwd=tmp_path,
        )
        assert p.returncode == 0, p.stderr
        assert "warning" not in p.stderr.lower() and "cache off" not in p.stderr, p.stderr
        runs.append(json.loads((out / "summary.json").read_text())["compile_seconds"])
    assert any((tmp_path / "cache").iterdir())
    print(f"compile seconds: first run {runs[0]:.2f}, second run {runs[1]:.2f}", file=sys.stderr)
    assert runs[1] < 0.5 * runs[0], runs
