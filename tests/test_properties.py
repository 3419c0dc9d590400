"""Property-based tests (hypothesis): segment geometry, frames, interpolation, joint angles and
model markers are invariant under (or move with) a rigid motion of the laboratory frame."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import gojax as gj
from conftest import random_segment
from gojax.geometry import _frames as frames
from gojax.geometry import _natural as natural

PROPERTY = settings(max_examples=50, deadline=None)
N_FRAMES = 6  # frames of the synthetic trial; the module's pose set holds twice as many


# --------------------------------------------------------------------------- strategies


def _floats(lo, hi):
    # no subnormals (|x| < 2.2e-308): XLA's CPU kernels may flush them to zero (`x * 1.0` of 2.2e-313 gives 0), so a
    # drawn 1e-313 would compare JAX's 0 with numpy's 1e-313; no measurement in metres is that small
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def _vectors(lo, hi):
    return st.tuples(_floats(lo, hi), _floats(lo, hi), _floats(lo, hi)).map(np.array)


@st.composite
def _quaternion_rotations(draw):
    q = np.array(draw(st.tuples(*[_floats(-1.0, 1.0)] * 4)))
    norm = np.linalg.norm(q)
    assume(norm > 0.1)
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _axis_angle(axis, angle):
    """Rodrigues' formula: rotation by ``angle`` (rad) about ``axis``."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


@st.composite
def _axis_angle_rotations(draw):
    axis = draw(_vectors(-1.0, 1.0))
    assume(np.linalg.norm(axis) > 0.1)
    return _axis_angle(axis, draw(_floats(0.0, np.pi)))


rotations = st.one_of(_quaternion_rotations(), _axis_angle_rotations())
#: a rigid motion ``x -> R x + t`` with ``t`` in [-2, 2] m
motions = st.tuples(rotations, _vectors(-2.0, 2.0))


@st.composite
def segments(draw):
    """``(q, (L, alpha, beta, gamma))``: a segment of random shape, randomly placed."""
    length = draw(_floats(0.05, 0.8))
    angles = np.array(draw(st.tuples(*[_floats(60.0, 120.0)] * 3)))
    ca, cb, cg = np.cos(np.deg2rad(angles))
    # squared volume of (u, v/L, w): keep away from the coplanar corners of the angle box
    assume(1.0 - ca**2 - cb**2 - cg**2 + 2.0 * ca * cb * cg > 0.05)
    q = random_segment(np.random.default_rng(draw(st.integers(0, 2**32 - 1))), length, tuple(angles))
    return q, (length, *np.deg2rad(angles))


def move(q, R, t):
    """Natural coordinates ``[..., 12]`` moved rigidly: ``(R u, R rP + t, R rD + t, R w)``."""
    q = np.asarray(q, float)
    parts = q.reshape(q.shape[:-1] + (4, 3)) @ R.T
    parts[..., 1:3, :] += t
    return parts.reshape(q.shape)


def _close(actual, expected, atol):
    np.testing.assert_allclose(np.asarray(actual), np.asarray(expected), rtol=0.0, atol=atol)


# --------------------------------------------------------------------------- one segment


@PROPERTY
@given(segment=segments(), motion=motions)
def test_rigid_motion_keeps_rigid_body_constraints_and_shape(segment, motion):
    q, shape = segment
    moved = move(q, *motion)
    _close(natural.geometry(jnp.asarray(q)), shape, 1e-12)
    _close(natural.geometry(jnp.asarray(moved)), shape, 1e-12)
    _close(natural.rigid_body_constraints(jnp.asarray(q), *shape), np.zeros(6), 1e-12)
    _close(natural.rigid_body_constraints(jnp.asarray(moved), *shape), np.zeros(6), 1e-12)


@PROPERTY
@given(
    segment=segments(),
    n=_vectors(-2.0, 2.0),
    kind=st.sampled_from(frames.KINDS),
    is_direction=st.booleans(),
)
def test_frame_coordinates_round_trip_and_locate_the_point(segment, n, kind, is_direction):
    q, shape = segment
    p = frames.natural_to_frame(n, *shape, kind=kind, direction=is_direction)
    _close(frames.frame_to_natural(p, *shape, kind=kind, direction=is_direction), n, 1e-12)
    # p is the point (or direction) n expressed in the segment's orthonormal frame
    R, origin = frames.segment_frame(jnp.asarray(q), kind)
    if is_direction:
        _close(R @ p, natural.direction(jnp.asarray(q), jnp.asarray(n)), 1e-12)
    else:
        _close(origin + R @ p, natural.point(jnp.asarray(q), jnp.asarray(n)), 1e-12)


@PROPERTY
@given(segment=segments(), motion=motions, kind=st.sampled_from(frames.KINDS))
def test_segment_frame_is_a_rotation_that_moves_with_the_segment(segment, motion, kind):
    q, shape = segment
    R_motion, t = motion
    R, origin = (np.asarray(x) for x in frames.segment_frame(jnp.asarray(q), kind))
    _close(R.T @ R, np.eye(3), 1e-12)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12
    u, rP, rD, w = natural.split(q)
    _close(R @ frames.b_matrix(*shape, kind=kind), np.stack([u, rP - rD, w], axis=-1), 1e-12)
    R_moved, origin_moved = frames.segment_frame(jnp.asarray(move(q, R_motion, t)), kind)
    _close(R_moved, R_motion @ R, 1e-12)
    _close(origin_moved, R_motion @ origin + t, 1e-12)


@PROPERTY
@given(segment=segments(), motion=motions, r=_vectors(-2.0, 2.0), d=_vectors(-1.0, 1.0))
def test_interpolation_of_moved_coordinates_is_the_moved_point(segment, motion, r, d):
    q, _ = segment
    R, t = motion
    moved = jnp.asarray(move(q, R, t))
    n = natural.point_coordinates(jnp.asarray(q), jnp.asarray(r))
    _close(natural.interpolation_matrix(n) @ moved, R @ r + t, 1e-12)
    _close(natural.point(moved, n), R @ r + t, 1e-12)
    n_d = natural.direction_coordinates(jnp.asarray(q), jnp.asarray(d))
    _close(natural.direction_matrix(n_d) @ moved, R @ d, 1e-12)
    _close(natural.direction(moved, n_d), R @ d, 1e-12)


# --------------------------------------------------------------------------- the whole model


@functools.cache
def _walking():
    """The SSS synthetic model, its poses, its jitted kinematics, markers and constraints, and the
    kinematics of the poses.

    The poses are the true frames of a short walking trial (joints satisfied, displacements 0)
    followed by the same frames with every segment moved on its own, so that joint constraints
    and joint displacements are far from 0 and their invariance is not trivial.
    """
    model, _, truth = gj.synthetic.walking_trial("SSS", n_frames=N_FRAMES)
    rng = np.random.default_rng(2024)
    loose = np.stack(
        [
            [move(qs, _axis_angle(rng.normal(size=3), np.deg2rad(8.0)), rng.normal(scale=0.02, size=3)) for qs in qf]
            for qf in truth.q
        ]
    )
    q = np.concatenate([truth.q, loose])
    assert model.joint_model == "SSS"  # every joint equation is one 3-vector point residual

    def angles_displacements(q):
        k = gj.joint_kinematics(model, q)
        return k.angles, k.displacements

    kinematics = jax.jit(angles_displacements)
    markers = jax.jit(lambda q: gj.model_markers(model, q))
    constraints = jax.jit(lambda q: gj.constraints(model, q))
    angles, displacements = kinematics(q)
    assert np.abs(np.asarray(displacements["knee"][N_FRAMES:])).max() > 1.0  # mm
    assert np.abs(np.asarray(constraints(q)[N_FRAMES:])).max() > 1e-3
    return model, q, kinematics, markers, constraints, (angles, displacements)


frame_masks = st.lists(st.booleans(), min_size=2 * N_FRAMES, max_size=2 * N_FRAMES).map(np.array)


def _move_frames(q, motion, mask):
    moved = np.array(q, float)
    moved[mask] = move(q[mask], *motion)
    return moved


@PROPERTY
@given(motion=motions, mask=frame_masks)
def test_joint_angles_and_displacements_ignore_a_global_rigid_motion(motion, mask):
    _, q, kinematics, _, _, (angles, displacements) = _walking()
    angles_moved, displacements_moved = kinematics(_move_frames(q, motion, mask))
    assert set(angles_moved) == {"ankle", "knee", "hip"}
    for joint in angles:
        _close(angles_moved[joint], angles[joint], 1e-9)  # degrees
        _close(displacements_moved[joint], displacements[joint], 1e-9)  # mm


@PROPERTY
@given(motion=motions, mask=frame_masks)
def test_model_markers_and_joint_residuals_move_with_the_segments(motion, mask):
    model, q, _, markers, constraints, _ = _walking()
    moved = _move_frames(q, motion, mask)
    R, t = motion
    expected = np.array(markers(q))
    expected[mask] = expected[mask] @ R.T + t
    _close(markers(moved), expected, 1e-12)
    # rigid-body constraints are invariant; the spherical joints' residuals are lab vectors and rotate
    n_rigid = 6 * model.n_segments
    c, c_moved = np.array(constraints(q)), np.asarray(constraints(moved))
    _close(c_moved[:, :n_rigid], c[:, :n_rigid], 1e-12)
    residual = c[:, n_rigid:].reshape(len(q), -1, 3)
    residual[mask] = residual[mask] @ R.T
    _close(c_moved[:, n_rigid:].reshape(residual.shape), residual, 1e-12)


# --------------------------------------------------------------------------- 3x3 solves without LAPACK


@PROPERTY
@given(_quaternion_rotations(), _vectors(0.2, 2.0), _vectors(-0.3, 0.3), _vectors(-5.0, 5.0))
def test_solve3_equals_a_factorisation(R, scales, shear, b):
    """natural.solve3 (the adjugate, no LAPACK call) against numpy's LU solve on rotated,
    scaled and sheared matrices, conditioned like segment bases (condition number < 100)."""
    A = R @ (np.diag(scales) + np.triu(np.outer(shear, np.ones(3)), 1))
    assume(np.linalg.cond(A) < 100.0)
    x = np.asarray(natural.solve3(jnp.asarray(A), jnp.asarray(b)))
    np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-11, atol=1e-11 * np.abs(b).max())
    np.testing.assert_allclose(np.asarray(natural.inverse3(jnp.asarray(A))) @ A, np.eye(3), atol=1e-12)


def test_frames_and_joint_angles_compile_without_lapack():
    """Segment frames and joint kinematics are plain XLA operations: a LAPACK custom call in a
    large batch can deadlock XLA's CPU thread pool (see natural.inverse3)."""
    model, trial, truth = gj.synthetic.walking_trial(joints="SSS", n_frames=8)
    q = jnp.asarray(truth.q)
    hlo = jax.jit(lambda q: gj.joint_kinematics(model, q).angles).lower(q).as_text()
    calls = [line for line in hlo.splitlines() if "custom_call" in line]
    assert not calls, calls[:3]


# --------------------------------------------------------------------------- result files


@PROPERTY
@given(
    st.lists(
        st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=3, max_size=3),
        min_size=1,
        max_size=8,
    ),
    st.sampled_from([(",", ""), ("\t", "NaN")]),
)
def test_result_tables_are_written_as_one_format_per_value_writes_them(rows, style):
    """The rows of angles.csv and kinematics.mot, formatted a whole row at a time, are the text of
    one ``format`` per value (NaN and infinities as the file's empty cell or ``NaN``)."""
    import math

    from gojax.data._outputs import _rows

    separator, missing = style
    digits = [6, 3, 8]
    want = [
        separator.join(format(x, f".{d}f") if math.isfinite(x) else missing for x, d in zip(row, digits))
        for row in rows
    ]
    assert list(_rows(np.array(rows, float), digits, separator, missing)) == want


@PROPERTY
@given(
    rotation=rotations,
    points=st.lists(_vectors(-0.2, 0.2), min_size=3, max_size=6),
    noise=_floats(0.0, 0.003),
    seed=st.integers(0, 2**16),
)
def test_kabsch_rotation_recovers_a_rotation_and_more_jacobi_sweeps_change_nothing(rotation, points, noise, seed):
    """The initial pose's rotation (``kabsch_rotation``: the Jacobi eigenvectors of ``H^T H``)
    against numpy's SVD Kabsch on 3-6 markers of a segment moved by a drawn rotation, with up to
    3 mm of noise; and the Jacobi iterations, which stop at the first sweep that moves no
    eigenvalue and no eigenvector, give bit for bit what twice as many sweeps give."""
    p = np.asarray(points)
    p = p - p.mean(axis=0)
    assume(np.linalg.svd(p, compute_uv=False)[1] > 0.02)  # not collinear: the pose is determined
    m = p @ rotation.T + np.random.default_rng(seed).normal(scale=noise, size=p.shape) if noise else p @ rotation.T
    m = m - m.mean(axis=0)
    H = p.T @ m  # sum p m^T
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    reference = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T  # R minimising sum |R p - m|^2
    R, sv = _kabsch(jnp.asarray(H)[None])
    np.testing.assert_allclose(np.asarray(R[0]), reference, atol=1e-9)
    np.testing.assert_allclose(np.asarray(sv[0]), np.linalg.svd(H, compute_uv=False)[:2], rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(np.asarray(_kabsch_more_sweeps(jnp.asarray(H)[None])[0]), np.asarray(R))


@functools.cache
def _kabsch_programs():
    """``kabsch_rotation`` compiled with the default number of Jacobi sweeps and with twice as
    many (the number is read when the program is traced: each program traced once)."""
    from gojax.solver import _initial

    default = jax.jit(lambda H: _initial.kabsch_rotation(H))
    more = jax.jit(lambda H: _initial.kabsch_rotation(H))
    H = jnp.eye(3)[None]
    default.lower(H)  # traced with the default
    sweeps = _initial.JACOBI_SWEEPS
    try:
        _initial.JACOBI_SWEEPS = 2 * sweeps
        more = more.lower(H).compile()
    finally:
        _initial.JACOBI_SWEEPS = sweeps
    return default.lower(H).compile(), more


def _kabsch(H):
    return _kabsch_programs()[0](H)


def _kabsch_more_sweeps(H):
    return _kabsch_programs()[1](H)
