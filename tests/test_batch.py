"""Many trials in one call of gj.solve, and the sharded path against the single-device one."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import gojax as gj


def test_a_list_of_trials_equals_one_call_per_trial():
    model, a, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=70, noise_mm=1.0, sta_mm=5.0, seed=1)
    _, b, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=45, noise_mm=1.0, sta_mm=5.0, seed=2)
    heavy = model.with_weights(np.asarray(model.marker_weights) * np.linspace(0.5, 2.0, model.n_markers))
    sols = gj.solve([model, heavy, model], [a, b, b])
    assert [s.n_frames for s in sols] == [70, 45, 45]
    for sol, mdl, tr in zip(sols, [model, heavy, model], [a, b, b]):
        ref = gj.solve(mdl, tr)
        assert bool(np.all(sol.converged)), sol.report()
        np.testing.assert_allclose(np.asarray(sol.q), np.asarray(ref.q), atol=1e-12)
        np.testing.assert_allclose(np.asarray(sol.marker_residual), np.asarray(ref.marker_residual), atol=1e-12)
    # the weights matter: the second trial's two solutions differ
    assert float(np.max(np.abs(np.asarray(sols[1].q) - np.asarray(sols[2].q)))) > 1e-5
    with pytest.raises(ValueError, match="2 models for 3 trials"):
        gj.solve([model, model], [a, b, b])
    with pytest.raises(gj.InputError, match="q_init is for one trial"):
        gj.solve(model, [a], q_init=np.zeros((70, 4, 12)))


def test_trials_of_any_length_share_one_compiled_program():
    """gj.solve cuts a trial into chunks of Padding.chunk_frames frames (the last one padded):
    once one trial of a model has been solved, trials of other lengths, and models of the
    same structure with other constants, compile nothing; the chunked solution equals the
    whole-trial one."""
    model, long, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=300, noise_mm=1.0, sta_mm=5.0, seed=5)
    _, short, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=37, noise_mm=1.0, sta_mm=5.0, seed=6)
    first = gj.solve(model, short)
    heavy = model.with_weights(np.asarray(model.marker_weights) * np.linspace(0.5, 2.0, model.n_markers))
    for m, tr in ((model, long), (heavy, short)):
        sol = gj.solve(m, tr)
        assert sol.timing.compile_seconds == 0.0, (tr.n_frames, sol.timing)
        assert bool(np.all(sol.converged)), sol.report()
    assert first.n_frames == 37
    whole = gj.solve(model, long, gj.Solver(padding=gj.Padding(frames=False)))
    chunked = gj.solve(model, long)
    np.testing.assert_allclose(np.asarray(chunked.q), np.asarray(whole.q), atol=1e-12)
    with pytest.raises(gj.InputError, match="chunk_frames"):
        gj.Padding(chunk_frames=0)


def test_sharded_path_equals_the_single_device_path():
    """Two CPU devices (XLA_FLAGS=--xla_force_host_platform_device_count=2, set before JAX
    starts, hence a subprocess): the frames are split over both and the results equal
    those of the unsharded solve, for one model and for one model per trial."""
    script = textwrap.dedent(
        """
        import jax, numpy as np
        import gojax as gj
        assert len(jax.devices()) == 2, jax.devices()
        # SSS: the sharding does not depend on the joint model, and this process (other XLA flags)
        # compiles everything afresh; a P joint would add its passive paths and staged start
        model, a, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=91, noise_mm=1.0, sta_mm=5.0, seed=3)
        _, b, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=40, noise_mm=1.0, sta_mm=5.0, seed=4)
        heavy = model.with_weights(np.asarray(model.marker_weights) * np.linspace(0.5, 2.0, model.n_markers))
        # one model; then one model per trial (two calls of one shape: one compiled solver)
        sols = gj.solve(model, [a, b]) + gj.solve([heavy, model], [a, a])
        for sol, tr, mdl in zip(sols, [a, b, a, a], [model, model, heavy, model]):
            assert len(sol.q.sharding.device_set) == 2, sol.q.sharding
            ref = gj.solve(mdl, tr, devices=jax.devices()[:1])
            assert len(ref.q.sharding.device_set) == 1
            assert bool(np.all(sol.converged)), sol.report()
            d = float(np.max(np.abs(np.asarray(sol.q) - np.asarray(ref.q))))
            assert d <= 1e-12, d
            assert np.array_equal(np.asarray(sol.result), np.asarray(ref.result))
        print("sharded ok")
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "sharded ok" in out.stdout
