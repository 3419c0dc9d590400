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
