import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

import gojax as gj


def _session_cache_dir() -> Path:
    """One persistent compilation cache per test session, shared by its xdist workers (they
    compile many of the same solvers: a program one worker compiled, the other loads)."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or f"pid{os.getpid()}"
    return Path(tempfile.gettempdir()) / f"gojax-test-cache-{run}"


# the tests compute with JAX on gojax's results: float64 for the whole process, as a user would
gj.configure(x64=True, cache=_session_cache_dir())
# the processes the tests start (the command line, the notebook's kernel) share that cache, and
# never touch the user's own ~/.cache/gojax; a test of the cache itself sets its own folder
os.environ.setdefault("GOJAX_CACHE_DIR", str(_session_cache_dir()))
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_session_cache_dir()))

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def shared_data(*parts) -> Path:
    """Path inside ../shared/data; skips the test with a message when it is absent."""
    p = DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared data not found at {p} (the real trials live in ../shared/data beside the project)")
    return p


def random_segment(rng, length=0.4, angles_deg=(70.0, 105.0, 80.0)):
    """Natural coordinates of a non-orthogonal segment of given L, alpha, beta, gamma,
    randomly placed and oriented."""
    a, b, g = np.deg2rad(angles_deg)
    # build u, v, w in a local frame with the required angles
    u = np.array([1.0, 0.0, 0.0])
    v = length * np.array([np.cos(g), np.sin(g), 0.0])
    wx = np.cos(b)
    wy = (np.cos(a) - np.cos(b) * np.cos(g)) / np.sin(g)
    w = np.array([wx, wy, np.sqrt(1 - wx**2 - wy**2)])
    A = rng.normal(size=(3, 3))
    Qm, _ = np.linalg.qr(A)
    if np.linalg.det(Qm) < 0:
        Qm[:, 0] *= -1
    rP = rng.normal(size=3) * 0.5
    u, v, w = Qm @ u, Qm @ v, Qm @ w
    return np.concatenate([u, rP, rP - v, w])


@pytest.fixture(autouse=True)
def _stay_below_the_memory_map_limit():
    """A test worker compiles hundreds of solvers; XLA's CPU backend maps memory for each,
    and past the kernel's limit (vm.max_map_count) the next compilation segfaults. After a
    test, drop the compiled programs when the worker holds more than half of that limit."""
    yield
    from gojax.solver import release_compiled_if_needed

    release_compiled_if_needed(0.5)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
