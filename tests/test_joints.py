"""Every constraint primitive: value at known configurations, Jacobian against central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gojax as gj
from conftest import random_segment
from gojax.geometry import _natural as natural


def _random_q(rng, S=4):
    return np.stack([random_segment(rng, 0.3 + 0.1 * i, (80 + 5 * i, 95 - 3 * i, 85 + 2 * i)) for i in range(S)])


def _fd_jacobian(f, q, h=1e-6):
    q = np.asarray(q, float)
    f0 = np.asarray(f(jnp.asarray(q)))
    J = np.zeros(f0.shape + q.shape)
    for idx in np.ndindex(q.shape):
        dq = np.zeros_like(q)
        dq[idx] = h
        J[(...,) + idx] = (np.asarray(f(jnp.asarray(q + dq))) - np.asarray(f(jnp.asarray(q - dq)))) / (2 * h)
    return J


def _primitives(rng):
    r = lambda: rng.normal(size=3)  # noqa: E731
    return [
        gj.Spherical(proximal=3, distal=2, proximal_point=r(), distal_point=r()),
        gj.AxisAngle(segment_a=2, segment_b=1, direction_a=(0, 0, 1.0), direction_b=(0, 1.0, 0), value=0.1),
        gj.SphereOnPlane(sphere_segment=2, plane_segment=1, centre=r(), plane_point=r(), normal=r(), radius=0.02),
        gj.Ligament(origin_segment=2, insertion_segment=1, origin=r(), insertion=r(), length=0.04),
        gj.SphereOnSphere(segment_a=1, segment_b=0, centre_a=r(), centre_b=r(), radius_a=0.03, radius_b=0.01),
        gj.SphereOnSphere(
            segment_a=1, segment_b=0, centre_a=r(), centre_b=r(), radius_a=0.03, radius_b=0.01, internal=True
        ),
    ]


@pytest.mark.parametrize("k", range(6))
def test_primitive_jacobian_matches_finite_differences(rng, k):
    prim = _primitives(rng)[k]
    q = _random_q(rng)
    J_ad = np.asarray(jax.jacfwd(prim)(jnp.asarray(q)))
    J_fd = _fd_jacobian(prim, q)
    assert J_ad.shape == (prim.n_equations, 4, 12)
    np.testing.assert_allclose(J_ad, J_fd, atol=1e-7, rtol=1e-7)
    # only the segments the primitive names carry derivatives
    other = [s for s in range(4) if s not in prim.segments]
    assert np.all(J_ad[:, other] == 0)


def test_sphere_on_plane_blocks_are_not_swapped(rng):
    """The sphere centre's segment gets +n^T N(c), the plane's segment the rest: check the
    closed form (a known pitfall of public implementations)."""
    q = _random_q(rng)
    c, a, nrm = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    prim = gj.SphereOnPlane(sphere_segment=2, plane_segment=1, centre=c, plane_point=a, normal=nrm, radius=0.0)
    J = np.asarray(jax.jacfwd(prim)(jnp.asarray(q)))[0]
    n_vec = np.asarray(natural.direction(jnp.asarray(q[1]), jnp.asarray(nrm)))
    C = np.asarray(natural.point(jnp.asarray(q[2]), jnp.asarray(c)))
    A = np.asarray(natural.point(jnp.asarray(q[1]), jnp.asarray(a)))
    Nc = np.asarray(natural.interpolation_matrix(jnp.asarray(c)))
    Na = np.asarray(natural.interpolation_matrix(jnp.asarray(a)))
    Nn = np.asarray(natural.direction_matrix(jnp.asarray(nrm)))
    np.testing.assert_allclose(J[2], n_vec @ Nc, atol=1e-12)
    np.testing.assert_allclose(J[1], -n_vec @ Na + (C - A) @ Nn, atol=1e-12)


def test_primitive_values_closed_form():
    # two identical unit-cube-like segments, offset along X
    q0 = np.concatenate([[1, 0, 0], [0, 0, 0], [0, -0.4, 0], [0, 0, 1.0]])
    q1 = q0.copy()
    q1[3:9] += np.tile([0.1, 0, 0], 2)
    q = jnp.asarray(np.stack([q0, q1]))
    lig = gj.Ligament(origin_segment=0, insertion_segment=1, origin=(0, 0, 0), insertion=(0, 0, 0), length=0.06)
    assert float(lig(q)[0]) == pytest.approx(0.1**2 - 0.06**2, abs=1e-15)
    # sphere centre 0.05 above a plane through rP of segment 1 with normal +Y (direction n = (0, 1/L, 0))
    sop = gj.SphereOnPlane(
        sphere_segment=0,
        plane_segment=1,
        centre=(0, 0.05 / 0.4, 0),
        plane_point=(0, 0, 0),
        normal=(0, 1 / 0.4, 0),
        radius=0.05,
    )
    assert float(sop(q)[0]) == pytest.approx(0.0, abs=1e-15)
    sph = gj.Spherical(proximal=0, distal=1, proximal_point=(0, 0, 0), distal_point=(0, 0, 0))
    np.testing.assert_allclose(sph(q), [-0.1, 0, 0], atol=1e-15)
    aa = gj.AxisAngle(segment_a=0, segment_b=1, direction_a=(0, 0, 1), direction_b=(0, 1, 0), value=0.0)
    assert float(aa(q)[0]) == pytest.approx(0.0, abs=1e-15)
    sos = gj.SphereOnSphere(
        segment_a=0, segment_b=1, centre_a=(0, 0, 0), centre_b=(0, 0, 0), radius_a=0.07, radius_b=0.03
    )
    assert float(sos(q)[0]) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("joints", ["SSS", "UHS"])
def test_model_constraint_jacobian_matches_finite_differences(rng, joints):
    model, _, truth = gj.synthetic.walking_trial(joints=joints, n_frames=3)
    q = truth.q[1] + 1e-2 * rng.normal(size=(4, 12))
    f = lambda qq: gj.constraints(model, qq)  # noqa: E731
    np.testing.assert_allclose(np.asarray(jax.jacfwd(f)(jnp.asarray(q))), _fd_jacobian(f, q), atol=1e-7, rtol=1e-7)
    assert np.asarray(f(jnp.asarray(q))).shape == (model.n_constraints,)
    assert len(model.constraint_names) == model.n_constraints
