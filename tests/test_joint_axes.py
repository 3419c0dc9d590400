"""gojax.kinematics.joint_axes: the one definition of the JCS axes, against references built from the
natural coordinates themselves, and joint_kinematics against an independent Cardan decomposition
(scipy) on the same axes, on random rigid poses of both limbs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import gojax as gj
from gojax.geometry import segment_frame
from gojax.kinematics import joint_axes, reference_pose


@pytest.fixture(scope="module")
def poses():
    """The model and ``q [F, 7, 12]`` of a two-limb SSS walk, each segment of each frame moved by its
    own random rigid motion (rotation up to 20 degrees about its rP, translation up to 10 mm) so that
    the joints are displaced too: natural coordinates of rigid segments, not satisfying the joints."""
    model, _, truth = gj.synthetic.walking_trial(joints="SSS", n_frames=20, side="both")
    q = np.asarray(truth.q, float)
    rng = np.random.default_rng(7)
    F, S = q.shape[:2]
    axis = _unit(rng.normal(size=(F * S, 3)))
    angle = rng.uniform(0.0, np.deg2rad(20.0), size=(F * S, 1))
    rot = Rotation.from_rotvec(axis * angle).as_matrix().reshape(F, S, 3, 3)
    shift = rng.uniform(-0.01, 0.01, size=(F, S, 3))
    u, rP, rD, w = q[..., 0:3], q[..., 3:6], q[..., 6:9], q[..., 9:12]
    turn = lambda x: np.einsum("fsij,fsj->fsi", rot, x)  # noqa: E731
    moved = np.concatenate([turn(u), rP + shift, rP + turn(rD - rP) + shift, turn(w)], axis=-1)
    return model, moved


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _reference_axes(model, j, q):
    """e1, e3 from the natural coordinates alone: Z of Bwu is w; Y of Buv is the part of v = rP - rD
    perpendicular to u; X of Buw is u. e2 by the documented cross product."""
    p, d = q[:, j.proximal], q[:, j.distal]
    e1 = p[:, 9:12]
    if j.role == "ankle":
        e3 = d[:, 0:3]
        return e1, _unit(np.cross(e1, e3)), e3
    u, v = d[:, 0:3], d[:, 3:6] - d[:, 6:9]
    e3 = _unit(v - np.sum(u * v, -1, keepdims=True) * u)
    return e1, _unit(np.cross(e3, e1)), e3


def test_axes_are_unit_e2_perpendicular_and_the_segments_axes(poses):
    model, q = poses
    assert len(model.joints) == 6  # ankle, knee, hip of each side
    for j in model.joints:
        e = joint_axes(model, j.name, q)
        assert all(isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape == (20, 3) for x in e)
        e1, e2, e3 = e
        for x in e:
            np.testing.assert_allclose(np.linalg.norm(x, axis=-1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.sum(e2 * e1, -1), 0.0, atol=1e-12)
        np.testing.assert_allclose(np.sum(e2 * e3, -1), 0.0, atol=1e-12)
        for got, want in zip(e, _reference_axes(model, j, q)):
            np.testing.assert_allclose(got, want, atol=1e-12)
        # and the public frames: e1 = Z of the proximal Bwu frame, e3 = Y of the distal Buv (X of Buw)
        Rp, _ = segment_frame(q[:, j.proximal], "wu")
        Rd, _ = segment_frame(q[:, j.distal], "uw" if j.role == "ankle" else "uv")
        np.testing.assert_allclose(e1, np.asarray(Rp)[..., :, 2], atol=1e-12)
        np.testing.assert_allclose(e3, np.asarray(Rd)[..., :, 0 if j.role == "ankle" else 1], atol=1e-12)


def test_the_floating_axis_points_anterior_at_hip_and_knee_posterior_at_the_ankle():
    """The docstring's directions: exactly so in each joint's reference pose (both frames on the
    laboratory axes: X anterior, Y up, Z right), and as the distal segment's axes during a walk."""
    model, _, truth = gj.synthetic.walking_trial(joints="SSS", n_frames=20, side="both")
    right = gj.joint_kinematics(model, truth.q).progression[:, 2]  # columns: walking direction, up, right
    for j in model.joints:
        ankle = j.role == "ankle"
        _, e2, e3 = joint_axes(model, j, np.asarray(reference_pose(model, j.name)))
        np.testing.assert_allclose(e2, [-1.0 if ankle else 1.0, 0.0, 0.0], atol=1e-12, err_msg=j.name)
        np.testing.assert_allclose(e3, [0.0, 1.0, 0.0], atol=1e-12, err_msg=j.name)  # thigh, shank long; foot up
        e1, e2, _ = joint_axes(model, j, truth.q)
        Rd, _ = segment_frame(truth.q[:, j.distal], "uw" if ankle else "uv")
        # the distal Buv's X is anterior, the foot Buw's Y posterior
        assert np.all(np.sum(e2 * np.asarray(Rd)[..., :, 1 if ankle else 0], -1) > 0.9), j.name
        assert np.all(e1 @ right > 0.9), j.name  # to the right on either side: medial on the left limb


def test_joint_kinematics_equals_a_cardan_decomposition_on_the_same_axes(poses):
    """The angles and displacements of joint_kinematics as the JCS convention defines them, computed
    here from scipy's intrinsic Cardan angles and numpy's solve: nothing changed by the refactor."""
    model, q = poses
    kin = gj.joint_kinematics(model, q)
    for j in model.joints:
        ankle, left = j.role == "ankle", model.side_of(j.distal) == "left"
        Rp, op = (np.asarray(x) for x in segment_frame(q[:, j.proximal], "wu"))
        Rd, od = (np.asarray(x) for x in segment_frame(q[:, j.distal], "uw" if ankle else "uv"))
        R = np.swapaxes(Rp, -1, -2) @ Rd
        seq = "ZYX" if ankle else "ZXY"  # FE about e1, then the floating axis, then about e3
        raw = np.rad2deg(Rotation.from_matrix(R).as_euler(seq))
        if ankle:  # the foot's X is superior: dorsiflexion = raw - 90; the floating axis is posterior
            want = (raw - [90.0, 0.0, 0.0]) * [1.0, -1.0, 1.0]
        else:
            want = raw * ([-1.0, 1.0, 1.0] if j.role == "knee" else 1.0)  # knee flexion +
        if left:
            want = want * [1.0, -1.0, -1.0]
        np.testing.assert_allclose(kin.angles[j.name], want, atol=1e-9, err_msg=j.name)
        E = np.stack(_reference_axes(model, j, q), -1)
        disp = 1e3 * np.linalg.solve(E, (od - op)[..., None])[..., 0]
        disp = disp * ([1.0, -1.0, 1.0] if ankle else 1.0) * ([-1.0, 1.0, 1.0] if left else 1.0)
        if j.role == "hip":
            disp = disp - disp.mean(axis=0)
        assert np.abs(disp).max() > 1.0  # the random motions did displace the joint (mm)
        np.testing.assert_allclose(kin.displacements[j.name], disp, atol=1e-9, err_msg=j.name)
        # the axes it carries (rows e1, e2, e3) are the natural coordinates' own
        np.testing.assert_allclose(kin.axes[j.name], np.stack(_reference_axes(model, j, q), -2), atol=1e-12)


def test_joint_axes_traces_and_rejects_a_wrong_shape(poses):
    model, q = poses
    got = jax.jit(lambda x: jnp.stack(joint_axes(model, "left_knee", x)))(jnp.asarray(q))
    np.testing.assert_allclose(np.asarray(got), np.stack(joint_axes(model, "left_knee", q)), atol=1e-12)
    with pytest.raises(gj.InputError, match=r"expected \[\.\.\., 7, 12\]"):
        joint_axes(model, "left_knee", q[:, :4])


def test_segment_frames_are_each_segments_own_frame(poses):
    """Every segment's own frame in one call: Buw for a foot, Buv for the others, as
    :func:`segment_frame` gives it segment by segment."""
    from gojax.kinematics import segment_frames

    model, q = poses
    R, origin = segment_frames(model, q)
    assert R.shape == (20, model.n_segments, 3, 3) and origin.shape == (20, model.n_segments, 3)
    kinds = {model.kind_of(s) for s in range(model.n_segments)}
    assert {"foot", "pelvis"} <= kinds
    for s in range(model.n_segments):
        want_R, want_o = segment_frame(q[:, s], "uw" if model.kind_of(s) == "foot" else "uv")
        np.testing.assert_array_equal(R[:, s], want_R)
        np.testing.assert_array_equal(origin[:, s], want_o)
