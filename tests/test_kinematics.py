"""Joint coordinate systems, angles and displacements against constructed motions."""

import jax.numpy as jnp
import numpy as np
import pytest

import gojax as gj
from conftest import random_segment
from gojax.geometry import _frames as frames
from gojax.kinematics._jcs import _zxy, _zyx


def _rot(axis, deg):
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _segment_with_frame(R, origin, length, angles_deg, kind):
    """Natural coordinates of a segment of the given shape whose `kind` frame is (R, origin)."""
    a, b, g = np.deg2rad(angles_deg)
    B = np.asarray(frames.b_matrix(length, a, b, g, kind))
    u, v, w = (R @ B).T
    rP = origin + (v if kind == "wu" else 0.0)
    return np.concatenate([u, rP, rP - v, w])


@pytest.mark.parametrize("seq,fn", [("zxy", _zxy), ("zyx", _zyx)])
def test_euler_sequences_recover_known_rotations(seq, fn, rng):
    for _ in range(20):
        a = rng.uniform(-80, 80, size=3)
        if seq == "zxy":
            R = _rot("z", a[0]) @ _rot("x", a[1]) @ _rot("y", a[2])
        else:
            R = _rot("z", a[0]) @ _rot("y", a[1]) @ _rot("x", a[2])
        np.testing.assert_allclose(np.rad2deg(np.asarray(fn(jnp.asarray(R)))), a, atol=1e-10)


def _model(side="right"):
    model, _, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=2, side=side)
    return model


@pytest.mark.parametrize("joint", ["hip", "knee", "ankle"])
def test_joint_angles_of_a_constructed_relative_pose(joint, rng):
    """Place a non-orthogonal distal segment at a known rotation and offset from a
    non-orthogonal proximal one and read them back, with the documented signs."""
    model = _model()
    j = model.joint(joint)
    q = np.zeros((4, 12))
    for s in range(4):
        q[s] = random_segment(rng, 0.3 + 0.05 * s, (80 + 3 * s, 100 - 2 * s, 84 + s))
    Rp, op = (np.asarray(x) for x in frames.segment_frame(jnp.asarray(q[j.proximal]), "wu"))
    a = np.array([25.0, -8.0, 12.0])
    if joint == "ankle":
        R_rel = _rot("z", a[0] + 90.0) @ _rot("y", -a[1]) @ _rot("x", a[2])
        kind = "uw"
    else:
        R_rel = _rot("z", -a[0] if joint == "knee" else a[0]) @ _rot("x", a[1]) @ _rot("y", a[2])
        kind = "uv"
    d_local = np.array([0.004, -0.006, 0.002])
    geom = (0.33, 78.0, 97.0, 88.0)
    q[j.distal] = _segment_with_frame(Rp @ R_rel, op + Rp @ d_local, geom[0], geom[1:], kind)
    kin = gj.joint_kinematics(model, jnp.asarray(q)[None])
    np.testing.assert_allclose(np.asarray(kin.angles[joint])[0], a, atol=1e-9)
    # displacement: the offset decomposed on the JCS axes, reported in mm
    Rd = R_rel
    e1 = np.array([0, 0, 1.0])
    if joint == "ankle":
        e3 = Rd[:, 0]
        e2 = np.cross(e1, e3)
        e2 /= np.linalg.norm(e2)
        coef = np.linalg.solve(np.stack([e1, e2, e3], -1), d_local) * np.array([1, -1, 1])
    else:
        e3 = Rd[:, 1]
        e2 = np.cross(e3, e1)
        e2 /= np.linalg.norm(e2)
        coef = np.linalg.solve(np.stack([e1, e2, e3], -1), d_local)
    if joint != "hip":  # hip displacements are reported relative to their mean
        np.testing.assert_allclose(np.asarray(kin.displacements[joint])[0], 1e3 * coef, atol=1e-9)


@pytest.mark.parametrize("joints", ["SSS", "USS", "SHS", "UHS"])
def test_displacements_are_zero_for_s_u_h_joints(joints):
    model, trial, _ = gj.synthetic.walking_trial(joints=joints, n_frames=200, noise_mm=2.0, sta_mm=10.0)
    sol = gj.solve(model, trial)
    assert bool(np.all(sol.converged))
    kin = gj.joint_kinematics(model, sol.q)
    for j in ("hip", "knee", "ankle"):
        assert float(np.max(np.abs(np.asarray(kin.displacements[j])))) < 1e-6  # mm
        assert np.ptp(np.asarray(kin.angles[j])[:, 0]) > 5.0  # but the joint moves


def test_angle_signs_follow_the_driving_motion():
    """Synthetic SSS truth: hip and knee flexion, ankle dorsiflexion follow their drivers."""
    model, _, truth = gj.synthetic.walking_trial(joints="SSS", n_frames=300)
    kin = gj.joint_kinematics(model, truth.q)
    for joint, driver in [("hip", "hip_FE"), ("knee", "knee_FE"), ("ankle", "ankle_FE")]:
        x = np.asarray(kin.angles[joint])[:, 0]
        r = np.corrcoef(x, truth.drivers[driver])[0, 1]
        assert r > 0.99, (joint, r)
    drivers = {
        "hip": ("hip_FE", "hip_AA", "hip_IER"),
        "knee": ("knee_FE", "knee_AA", "knee_IER"),
        "ankle": ("ankle_FE", "ankle_inversion", "ankle_IER"),
    }
    for joint, names in drivers.items():  # adduction/inversion and internal rotation too
        a = np.asarray(kin.angles[joint])
        for k, name in enumerate(names):
            assert np.corrcoef(a[:, k], truth.drivers[name])[0, 1] > 0.8, (joint, name)
    # a pure knee flexion of the SHS model has the driver's amplitude
    model, _, truth = gj.synthetic.walking_trial(joints="SHS", n_frames=300)
    kin = gj.joint_kinematics(model, truth.q)
    knee = np.asarray(kin.angles["knee"])
    assert np.ptp(knee[:, 0]) == pytest.approx(np.ptp(truth.drivers["knee_FE"]), abs=0.5)
    assert np.ptp(knee[:, 1]) < 1.0 and np.ptp(knee[:, 2]) < 1.0  # hinge: no coupled rotations


@pytest.mark.parametrize("joints", ["SSS", "UHS"])
def test_left_and_right_give_mirrored_sign_consistent_angles(joints):
    kw = dict(joints=joints, n_frames=150, noise_mm=1.0, sta_mm=5.0, seed=7)
    mr, tr, _ = gj.synthetic.walking_trial(side="right", **kw)
    ml, tl, _ = gj.synthetic.walking_trial(side="left", **kw)
    assert ml.marker_labels[0].startswith("L") or "LASI" in ml.marker_labels
    sr, sl = gj.solve(mr, tr), gj.solve(ml, tl)
    assert bool(np.all(sr.converged)) and bool(np.all(sl.converged))
    kr, kl = gj.joint_kinematics(mr, sr.q), gj.joint_kinematics(ml, sl.q)
    for j in ("hip", "knee", "ankle"):
        np.testing.assert_allclose(np.asarray(kl.angles[j]), np.asarray(kr.angles[j]), atol=1e-6)
        np.testing.assert_allclose(np.asarray(kl.displacements[j]), np.asarray(kr.displacements[j]), atol=1e-6)
    # the raw lab-frame motion really is mirrored
    np.testing.assert_allclose(np.asarray(sl.q)[..., 3:6], np.asarray(sr.q)[..., 3:6] * [1, 1, -1], atol=1e-8)
