"""Tiered compilation of the solver's programs (``gojax._tiers``, :attr:`gojax.Solver.compilation`):
a quick program (XLA's CPU backend without LLVM's optimisations) while a program has solved few
frames, the optimised one once the frames solved would have paid for its compilation or once it
is ready. The two compile the same exported program and give the same solution to rounding; the
count of frames goes on across processes through the program folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

import gojax as gj
from gojax import _cache, _tiers
from gojax.solver import COMPILATIONS, program_label
from gojax.solver._solve import _main_settings


@pytest.fixture
def fresh_tiers(tmp_path, monkeypatch):
    """A program folder of its own and no program in memory (as a new process), the level of
    each program made recorded: ``[True (quick) / False (optimised), ...]``."""
    levels = []
    made = _cache._compile

    def recording(lowered, quick=False):
        levels.append(quick)
        return made(lowered, quick)

    def new_process(folder=tmp_path):
        monkeypatch.setattr(_cache, "program_folder", lambda: folder)
        monkeypatch.setattr(_cache, "_PROGRAMS", {})
        for name, empty in (("OPTIMISED", set()), ("LABELS_OPTIMISED", set()), ("QUICK_FRAMES", {})):
            monkeypatch.setattr(_tiers, name, empty)

    monkeypatch.setattr(_cache, "_compile", recording)
    new_process()
    return levels, new_process


def _agree(a, b):
    np.testing.assert_array_equal(np.asarray(a.result), np.asarray(b.result))
    np.testing.assert_array_equal(np.asarray(a.steps), np.asarray(b.steps))
    np.testing.assert_allclose(np.asarray(a.q), np.asarray(b.q), rtol=0, atol=1e-12)


def test_tiered_solves_are_quick_until_the_frames_pay_for_the_optimised_program(tmp_path, monkeypatch, fresh_tiers):
    """With 700 frames to pay (``TIER_FRAMES``) and 256 a call (one chunk): two calls take the
    quick program (compiled once), the third the optimised one (768 frames would exceed 700); the
    answers agree to rounding. A later process takes the optimised program at once (it is noted
    as stored), and one whose folder counts 512 quick frames goes on counting from there."""
    levels, new_process = fresh_tiers
    monkeypatch.setattr(_tiers, "TIER_FRAMES", 700)
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=100, noise_mm=1.0, sta_mm=3.0, seed=5)
    sols = [gj.solve(model, trial) for _ in range(3)]
    assert all(bool(np.all(s.converged)) and s.timing.fallback_frames == 0 for s in sols)
    assert levels == [True, False]  # the quick program kept for the second call, then the optimised one
    _agree(sols[0], sols[2])
    _agree(sols[0], sols[1])
    tiers = json.loads((tmp_path / _tiers.TIERS_INDEX).read_text())
    (label, frames), = tiers["quick_frames"].items()  # fmt: skip
    assert frames == 512 and len(tiers["optimised"]) == 1
    # a later process: the optimised program, noted as stored, at once
    new_process()
    _agree(gj.solve(model, trial), sols[0])
    assert levels == [True, False, False]
    # a later process with 512 frames counted and no optimised program: 512 + 256 >= 700
    other = tmp_path / "other"
    other.mkdir()
    (other / _tiers.TIERS_INDEX).write_text(json.dumps({"quick_frames": {label: 512}, "optimised": []}))
    new_process(other)
    gj.solve(model, trial)
    assert levels[-1] is False
    # an optimised program loaded ahead (as a session's command does) is noted as compiled too
    (other / _tiers.TIERS_INDEX).unlink()
    new_process(other)
    assert _cache.preload_programs([label], quick=False) == [label]
    assert json.loads((other / _tiers.TIERS_INDEX).read_text())["optimised"] == tiers["optimised"]
    # and with 0 counted: quick, and counted
    (other / _tiers.TIERS_INDEX).write_text(json.dumps({"quick_frames": {label: 0}, "optimised": []}))
    new_process(other)
    gj.solve(model, trial)
    assert levels[-1] is True
    assert json.loads((other / _tiers.TIERS_INDEX).read_text())["quick_frames"][label] == 256


def test_a_tiered_solve_takes_the_optimised_fallback_program(fresh_tiers):
    """Its frames are few and slow in a quick build, which saves little compilation
    (``gojax.solver._solve._fallback_chunks``): the main program quick, the fallback's optimised."""
    levels, _ = fresh_tiers
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=12, noise_mm=2.0, sta_mm=10.0, seed=3)
    sol = gj.solve(model, trial, gj.Solver(method=gj.RigidSQP(max_steps=2), fallback=(gj.KKTNewton(),)))
    assert sol.timing.fallback_frames > 0 and bool(np.all(sol.converged))
    assert levels == [True, False]


def test_quick_and_optimised_programs_agree_with_the_fallback(fresh_tiers):
    """A main method of 2 steps leaves frames to the fallback (KKT-Newton): ``compilation="quick"``
    and ``"optimised"`` give the same result codes, steps and q (to 1e-12), each from its own
    main and fallback programs."""
    levels, _ = fresh_tiers
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=12, noise_mm=2.0, sta_mm=10.0, seed=3)
    sols = {
        c: gj.solve(model, trial, gj.Solver(method=gj.RigidSQP(max_steps=2), fallback=(gj.KKTNewton(),), compilation=c))
        for c in ("quick", "optimised")
    }
    assert sols["quick"].timing.fallback_frames > 0  # the premise: the fallback program ran
    assert bool(np.all(sols["quick"].converged))
    _agree(sols["quick"], sols["optimised"])
    assert levels == [True, True, False, False]  # main and fallback programs, at each level


def test_compilation_is_checked_and_is_not_part_of_the_program():
    with pytest.raises(gj.InputError, match="tiered"):
        gj.Solver(compilation="fast")
    labels = {program_label({"right": "SSS"}, _main_settings(gj.Solver(compilation=c)), 256) for c in COMPILATIONS}
    assert len(labels) == 1  # one program (and one exported entry) for every level
