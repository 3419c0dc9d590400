"""A trial's calls side by side (gj.Padding.workers): where the frames go, and the same solution
whatever the number of calls run at once.

The rigid SQP's calls run side by side on the host's cores; a per-frame method's do not, since two
calls of KKT-Newton's ``batching="vmap"`` program side by side hung in XLA's CPU runtime (jaxlib
0.10.2, 2 cores). The rigid SQP's were stress-tested with a script of this form, for minutes per
model (SSS and PPS optimised, PPS quick, SHS tiered: about 36,000 solves of 70-300 frames, no hang)::

    trials = [gj.synthetic.walking_trial(joints=j, n_frames=n, noise_mm=2.0, sta_mm=10.0, seed=n)
              for n in (70, 134, 300)]
    solver = gj.Solver(padding=gj.Padding(workers=2), compilation="optimised")
    while time.time() - t0 < seconds:
        for model, trial, _ in trials:
            gj.solve(model, trial, solver)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gojax as gj
from gojax.solver import frame_rows, host_workers, side_by_side


@settings(max_examples=300, deadline=None)
@given(
    frames=st.integers(1, 3000),
    chunk=st.sampled_from([16, 64, 100, 256]),
    block=st.sampled_from([1, 8, 32, 48]),
    calls=st.integers(1, 8),
)
def test_frames_go_to_whole_blocks_of_calls_that_end_together(frames, chunk, block, calls):
    rows, n = frame_rows(frames, chunk, block, calls)
    assert n % chunk == 0 and rows.shape == (frames,)
    assert np.all(np.diff(rows) > 0) and rows[0] == 0 and rows[-1] < n  # in order, each its own row
    n_calls = n // chunk
    per_call = np.bincount(rows // chunk, minlength=n_calls)
    assert np.all(per_call >= 1), per_call  # no call without a frame
    assert np.all(per_call <= chunk)
    b = min(block, chunk)
    in_call = rows % chunk
    assert np.all(np.diff(in_call)[np.diff(rows // chunk) == 0] == 1)  # each call a run from its first row
    blocks = -(-per_call // b)
    assert blocks.max() - blocks.min() <= 1, blocks  # they end together
    assert np.all(per_call[:-1] % b == 0)  # whole blocks: only the last frames make a part of one
    fewest = -(-frames // ((chunk // b) * b))
    assert n_calls >= min(calls, -(-frames // b)) and n_calls >= fewest
    assert n_calls <= max(fewest, -(-fewest // calls) * calls)  # no more calls than asked


def test_one_call_at_a_time_fills_the_calls_in_turn():
    for frames in (1, 255, 256, 257, 1000):
        rows, n = frame_rows(frames, 256, 256, 1)
        assert np.array_equal(rows, np.arange(frames)) and n == 256 * -(-frames // 256)
    # IST's 134 frames, blocks of 32, two cores: 3 blocks in one call and 2 in the other
    rows, n = frame_rows(134, 256, 32, 2)
    assert n == 512 and np.array_equal(np.bincount(rows // 256), [96, 38])


def test_workers_setting_is_checked_and_auto_is_the_cores():
    for bad in (0, -1, 1.5, True, "all"):
        with pytest.raises(gj.InputError, match="Padding.workers"):
            gj.Padding(workers=bad)
    auto = host_workers("auto")
    assert 1 <= auto <= gj.solver.MAX_AUTO_WORKERS
    if jax.default_backend() == "cpu":
        assert auto == min(len(__import__("os").sched_getaffinity(0)), gj.solver.MAX_AUTO_WORKERS)
    assert host_workers(3) == 3


def test_side_by_side_keeps_the_order_the_float64_setting_and_the_errors():
    def call(k):
        return jnp.full((2,), float(k)) * 2  # float64 only with the caller's x64 setting

    with jax.enable_x64(True):
        out = side_by_side(call, range(7), 3)
    assert [float(o[0]) for o in out] == [2.0 * k for k in range(7)]
    assert all(o.dtype == jnp.float64 for o in out)

    def fails(k):
        if k == 2:
            raise ValueError("call 2 failed")
        return jnp.zeros(())

    with pytest.raises(ValueError, match="call 2 failed"):
        side_by_side(fails, range(4), 2)


def _same(a: gj.Solution, b: gj.Solution):
    for name in (
        "q",
        "converged",
        "result",
        "steps",
        "constraint_residual",
        "marker_residual",
        "multipliers",
        "used_fallback",
    ):
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.shape == y.shape, name
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name


@pytest.mark.parametrize("joints", ["PPS", "SSS"])
def test_the_solution_is_the_same_bit_for_bit_whatever_the_calls_side_by_side(joints):
    """A staged model (PPS: two programs per call) and a plain one (SSS); 150 frames make five
    blocks of 32, spread over one, two or three calls; frames 40-44 lose a thigh's markers (too
    few: not solved) and two trials go in one call, and (SSS) a main method cut short sends frames
    to the fallback, so that each frame's row, its trial's first row and the nearest converged
    frame of a fallback start all move with the calls."""
    model, trial, _ = gj.synthetic.walking_trial(joints=joints, n_frames=150, noise_mm=2.0, sta_mm=10.0, seed=5)
    _, other, _ = gj.synthetic.walking_trial(joints=joints, n_frames=70, noise_mm=2.0, sta_mm=10.0, seed=6)
    markers = np.array(trial.select(model.marker_labels))
    thigh = [k for k, s in enumerate(model.marker_segment) if model.segment_names[s].startswith("thigh")]
    markers[40:45, thigh[:-2]] = np.nan
    # SSS: a main method cut short, so that frames go to the fallback and start from converged
    # neighbours (the fallback's starts do not depend on the staging; its programs compile slowly)
    short = gj.RigidSQP(max_steps=4)
    sols = {}
    for w in (1, 2, 3):
        pad = gj.Padding(workers=w)
        one = gj.solve(model, markers, gj.Solver(padding=pad))
        two = gj.solve(model, [markers, other], gj.Solver(padding=pad))
        cut = [gj.solve(model, markers, gj.Solver(method=short, padding=pad))] if joints == "SSS" else []
        sols[w] = (one, *two, *cut)
    one, first = sols[1][:2]
    assert np.all(np.asarray(one.result)[40:45] == gj.solver.TOO_FEW_MARKERS)
    assert int(np.sum(one.converged)) == 145
    if joints == "SSS":
        cut = sols[1][3]
        assert 0 < int(np.sum(cut.used_fallback)) < 145 and bool(np.all(cut.converged[np.asarray(cut.used_fallback)]))
    _same(one, first)  # with another trial in the call, the same
    for w in (2, 3):
        for a, b in zip(sols[1], sols[w]):
            _same(a, b)
