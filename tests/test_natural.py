"""Natural coordinates and segment frames against closed-form and independent constructions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import random_segment
from gojax.geometry import _frames as frames
from gojax.geometry import _natural as natural

ANGLES = [(90.0, 90.0, 90.0), (70.0, 105.0, 80.0), (60.0, 115.0, 75.0), (110.0, 60.0, 100.0)]


@pytest.mark.parametrize("angles", ANGLES)
def test_geometry_and_rigid_constraints(rng, angles):
    q = random_segment(rng, 0.37, angles)
    L, a, b, g = (float(x) for x in natural.geometry(jnp.asarray(q)))
    assert L == pytest.approx(0.37, abs=1e-14)
    np.testing.assert_allclose(np.rad2deg([a, b, g]), angles, atol=1e-10)
    phi = natural.rigid_body_constraints(jnp.asarray(q), L, a, b, g)
    assert np.max(np.abs(phi)) < 1e-14
    # a wrong length shows up in |v|^2 - L^2 and in the L-weighted dot products
    phi_bad = np.asarray(natural.rigid_body_constraints(jnp.asarray(q), L * 1.01, a, b, g))
    assert abs(phi_bad[3]) > 1e-3


def test_interpolation_matrices_match_point_and_direction(rng):
    q = jnp.asarray(random_segment(rng))
    for _ in range(5):
        n = jnp.asarray(rng.normal(size=3))
        np.testing.assert_allclose(natural.interpolation_matrix(n) @ q, natural.point(q, n), atol=1e-14)
        np.testing.assert_allclose(natural.direction_matrix(n) @ q, natural.direction(q, n), atol=1e-14)
    u, rP, rD, w = natural.split(q)
    np.testing.assert_allclose(natural.point(q, jnp.asarray(natural.PROXIMAL)), rP)
    np.testing.assert_allclose(natural.point(q, jnp.asarray(natural.DISTAL)), rD)


@pytest.mark.parametrize("angles", ANGLES)
def test_nonorthogonal_projection_round_trip(rng, angles):
    q = jnp.asarray(random_segment(rng, 0.42, angles))
    r = jnp.asarray(rng.normal(size=(7, 3)))
    n = natural.point_coordinates(jnp.broadcast_to(q, (7, 12)), r)
    np.testing.assert_allclose(natural.point(jnp.broadcast_to(q, (7, 12)), n), r, atol=1e-13)
    # the triple-product formula of Desroches et al. (2010), written out independently
    u, rP, rD, w = (np.asarray(x) for x in natural.split(q))
    v = rP - rD
    V = np.asarray(r[0]) - rP
    den = np.dot(np.cross(u, v), w)
    expect = [np.dot(np.cross(v, w), V) / den, np.dot(np.cross(w, u), V) / den, np.dot(np.cross(u, v), V) / den]
    np.testing.assert_allclose(n[0], expect, atol=1e-12)


@pytest.mark.parametrize("kind", frames.KINDS)
@pytest.mark.parametrize("angles", ANGLES)
def test_b_matrix_gives_orthonormal_frame(rng, kind, angles):
    q = jnp.asarray(random_segment(rng, 0.4, angles))
    R, origin = frames.segment_frame(q, kind)
    R = np.asarray(R)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    u, rP, rD, w = (np.asarray(x) for x in natural.split(q))
    B = np.asarray(frames.b_matrix(*natural.geometry(q), kind=kind))
    np.testing.assert_allclose(R @ B, np.stack([u, rP - rD, w], -1), atol=1e-12)
    # the axis that defines each frame
    if kind == "uv":
        np.testing.assert_allclose(R[:, 0], u, atol=1e-12)
        assert abs(np.dot(R[:, 2], rP - rD)) < 1e-12  # Z normal to the (u, v) plane
        np.testing.assert_allclose(origin, rP)
    elif kind == "wu":
        np.testing.assert_allclose(R[:, 2], w, atol=1e-12)
        assert abs(np.dot(R[:, 1], u)) < 1e-12  # Y normal to the (w, u) plane
        np.testing.assert_allclose(origin, rD)
    else:
        np.testing.assert_allclose(R[:, 0], u, atol=1e-12)
        assert abs(np.dot(R[:, 1], w)) < 1e-12  # Y normal to the (u, w) plane


@pytest.mark.parametrize("kind", frames.KINDS)
def test_frame_to_natural_uses_b_inverse_not_its_transpose(rng, kind):
    angles = (60.0, 115.0, 75.0)
    q = jnp.asarray(random_segment(rng, 0.4, angles))
    geom = natural.geometry(q)
    R, origin = frames.segment_frame(q, kind)
    p = jnp.asarray([0.03, -0.12, 0.05])  # a point given in the segment frame
    n = frames.frame_to_natural(p, *geom, kind=kind)
    expect = np.asarray(origin) + np.asarray(R) @ np.asarray(p)
    np.testing.assert_allclose(natural.point(q, n), expect, atol=1e-13)
    np.testing.assert_allclose(frames.natural_to_frame(n, *geom, kind=kind), p, atol=1e-13)
    # the (B^T)^-1 pitfall gives a visibly different point on a non-orthogonal segment
    B = np.asarray(frames.b_matrix(*geom, kind=kind))
    wrong = np.linalg.solve(B.T, np.asarray(p)) + (np.array(natural.DISTAL) if kind == "wu" else 0.0)
    assert np.linalg.norm(np.asarray(natural.point(q, jnp.asarray(wrong))) - expect) > 1e-3
    # directions: no origin shift
    d = jnp.asarray([0.0, 0.0, 1.0])
    nd = frames.frame_to_natural(d, *geom, kind=kind, direction=True)
    np.testing.assert_allclose(natural.direction(q, nd), np.asarray(R) @ np.asarray(d), atol=1e-13)


def test_b_matrices_orthogonal_segment_are_simple():
    B = np.asarray(frames.b_matrix(0.4, np.pi / 2, np.pi / 2, np.pi / 2, "uv"))
    np.testing.assert_allclose(B, np.diag([1.0, 0.4, 1.0]), atol=1e-15)
    for kind in ("wu", "uw"):
        np.testing.assert_allclose(
            np.asarray(frames.b_matrix(0.4, np.pi / 2, np.pi / 2, np.pi / 2, kind)),
            np.diag([1.0, 0.4, 1.0]),
            atol=1e-15,
        )
    with pytest.raises(ValueError, match="unknown frame kind"):
        frames.b_matrix(0.4, 1.0, 1.0, 1.0, "vw")


def test_cross_is_numpys_cross_to_the_bit_and_broadcasts(rng):
    """The element-wise cross product (segment frames, angles, JCS axes) gives np.cross's bits on
    numpy arrays, broadcasts as it does, and is JAX's to rounding under jit."""
    a, b = rng.normal(size=(7, 5, 3)), rng.normal(size=(5, 3))
    np.testing.assert_array_equal(natural.cross(a, b), np.cross(a, b))
    got = np.asarray(jax.jit(natural.cross)(jnp.asarray(a), jnp.asarray(b)))
    np.testing.assert_allclose(got, np.cross(a, b), rtol=0, atol=1e-15)
    A = rng.normal(size=(20, 3, 3)) + 3 * np.eye(3)
    np.testing.assert_allclose(natural.inverse3(A), np.linalg.inv(A), rtol=0, atol=1e-12)
