"""Issue 14, no hang: long passive paths are solved in fixed-size chunks by programs without LAPACK
custom calls (the calls that wedged XLA's CPU thread pool at 100,000 frames), and 100,000 PPS frames
are generated and solved within a time limit."""

import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import gojax as gj
from gojax.kinematics import _passive, joint_angles_displacements
from gojax.study import synthetic


def _knee_flexion(n):
    return 30.0 + 30.0 * np.sin(np.linspace(0.0, 40.0, n))


def test_a_chunked_path_of_20000_frames_matches_the_unchunked_one():
    model = synthetic.subject_model("PPS")
    fl = _knee_flexion(20000)
    seen = []
    long = gj.mechanism_path(model, "knee", fl, progress=lambda done, total: seen.append((done, total)))
    short = gj.mechanism_path(model, "knee", fl[:1000], chunk=None)
    assert long.converged.all() and short.converged.all()
    np.testing.assert_allclose(long.q[:1000], short.q, atol=1e-12)
    np.testing.assert_allclose(long.angles[:1000], short.angles, atol=1e-9)
    np.testing.assert_allclose(long.angles[:, 0], fl, atol=1e-9)  # the requested flexion, exactly
    assert seen[-1] == (20000, 20000) and len(seen) == -(-20000 // _passive.PATH_CHUNK)


@pytest.mark.parametrize(("joint", "side"), [("knee", "left"), ("ankle", "right")])  # both signs, both frames
def test_the_lapack_free_jcs_equals_joint_angles_displacements(joint, side):
    model = synthetic.subject_model("PPS", side)
    fl = np.linspace(0.0, 60.0, 50) if joint == "knee" else np.linspace(-20.0, 15.0, 50)
    path = gj.mechanism_path(model, joint, fl, chunk=64)
    assert path.converged.all()
    a, d = joint_angles_displacements(model, joint, np.asarray(path.q))  # the host (numpy) computation
    np.testing.assert_allclose(path.angles, np.asarray(a), atol=1e-10)
    np.testing.assert_allclose(path.displacements, np.asarray(d), atol=1e-10)


def test_the_path_programs_have_no_lapack_custom_call():
    """The root cause of the wedge: a LAPACK custom call run on a worker of XLA's intra-op pool
    fans its batch out onto the same pool and blocks. The path's programs contain none."""
    model = synthetic.subject_model("PPS")
    x0, _, _ = _passive._reference_flexion(model, "knee")
    grid = jnp.linspace(0.0, 60.0, 64)
    xs = jnp.broadcast_to(x0, (64, 12))
    chunk = _passive._path_chunk.lower(model, "knee", grid, xs, jnp.zeros(_passive.PATH_CHUNK)).as_text()
    cont = _passive._continuation.lower(model, "knee", x0, grid, jnp.zeros(64, bool)).as_text()
    assert "custom_call" not in chunk and "custom_call" not in cont


_LONG = textwrap.dedent(
    """
    import time, numpy as np, gojax as gj
    t = time.perf_counter()
    m, tr, truth = gj.synthetic.walking_trial(joints="PPS", n_frames=100000)
    t_gen = time.perf_counter() - t
    sol = gj.solve(m, tr)
    knee = np.asarray(gj.joint_kinematics(m, sol.q).angles["knee"])[:, 0]
    print(f"generated {t_gen:.1f} s, solved {sol.timing.seconds:.1f} s, converged {np.mean(sol.converged):.4f}, "
          f"knee error {np.nanmax(np.abs(knee - truth.drivers['knee_FE'])):.2e} deg")
    assert np.all(sol.converged) and np.nanmax(np.abs(knee - truth.drivers["knee_FE"])) < 1e-6
    """
)


@pytest.mark.slow
def test_100000_pps_frames_are_generated_and_solved_within_a_time_limit():
    # a fresh process with XLA's multi-threaded CPU pool (no gj.configure: the flag that the test
    # session sets against pool wedges would hide the one this guards against)
    out = subprocess.run([sys.executable, "-c", _LONG], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    print(out.stdout)
