"""The guard against the kernel's memory-map limit (gojax.solver.release_compiled_if_needed)."""

import jax
import numpy as np
import pytest

import gojax as gj
from gojax.solver import memory_maps, release_compiled_if_needed


def test_release_unmaps_compiled_programs_and_solving_goes_on():
    if memory_maps() is None:
        pytest.skip("/proc/self/maps not available (not Linux)")
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=6)
    before = gj.solve(model, trial)
    jax.block_until_ready(before.q)
    held = memory_maps()[0]
    assert release_compiled_if_needed(1.0) is False  # far below the limit: nothing dropped
    assert release_compiled_if_needed(1e-9) is True
    assert memory_maps()[0] < held - 500  # the solver's mappings are gone
    again = gj.solve(model, trial)  # compiles again
    np.testing.assert_array_equal(np.asarray(again.q), np.asarray(before.q))


_SOLVE = """
import sys, numpy as np, gojax as gj
gj.configure(cache=sys.argv[1])
model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=6)
sol = gj.solve(model, trial)
np.save(sys.argv[2], np.asarray(sol.q))
print("compile_seconds", sol.timing.compile_seconds)
"""


def _solve_in_fresh_process(cache, out):
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-c", _SOLVE, str(cache), str(out)], capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return np.load(out), run.stderr


def test_program_cache_serves_later_processes_and_replaces_bad_entries(tmp_path):
    """The solve program is stored in ``gojax-programs`` and loaded by the next process (the same q
    to the last bit, no new entry); an entry stored by a process whose compilation JAX's own cache
    served works as well (serialised executables did not: some of their functions went missing);
    a damaged entry is reported, replaced, and the answer is unchanged."""
    cache = tmp_path / "cache"
    q1, _ = _solve_in_fresh_process(cache, tmp_path / "q1.npy")
    programs = sorted((cache / "gojax-programs").glob("*.bin"))
    assert len(programs) == 1
    q2, _ = _solve_in_fresh_process(cache, tmp_path / "q2.npy")
    assert sorted((cache / "gojax-programs").glob("*.bin")) == programs  # loaded, not compiled again
    np.testing.assert_array_equal(q2, q1)
    # JAX's cache holds the executable, gojax's does not: the new entry must be complete
    programs[0].unlink()
    q3, _ = _solve_in_fresh_process(cache, tmp_path / "q3.npy")
    q4, err4 = _solve_in_fresh_process(cache, tmp_path / "q4.npy")
    assert "gojax:" not in err4, err4[-2000:]
    np.testing.assert_array_equal(q3, q1)
    np.testing.assert_array_equal(q4, q1)
    # a damaged entry: warned about, replaced, same answer
    path = next((cache / "gojax-programs").glob("*.bin"))
    path.write_bytes(path.read_bytes()[:1000])
    q5, err5 = _solve_in_fresh_process(cache, tmp_path / "q5.npy")
    assert "could not be loaded" in err5, err5[-2000:]
    np.testing.assert_array_equal(q5, q1)
    assert path.stat().st_size > 1000  # stored again, whole
