"""Parallel mechanisms and the seven joint models."""

from dataclasses import replace

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gojax as gj
from gojax import model as M
from gojax.kinematics import _passive as P


@pytest.fixture(scope="module")
def sss():
    model, _, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=2)
    return model


def _with_joint(model, joint):
    return eqx.tree_at(lambda m: m.joints, model, tuple(joint if j.name == joint.name else j for j in model.joints))


@pytest.mark.parametrize("name", sorted(M.PRESETS))
def test_preset_is_exact_at_reference_pose_and_has_one_dof(sss, name):
    pr = gj.preset(name)
    model = _with_joint(sss, M.mechanism_joint(pr, (sss.length, sss.alpha, sss.beta, sss.gamma)))
    j = model.joint(pr.joint)
    assert j.n_equations == 5
    q = P.reference_pose(model, pr.joint)
    assert float(np.max(np.abs(np.asarray(j(q))))) <= 1e-9
    s = np.linalg.svd(P.relative_motion_jacobian(model, pr.joint), compute_uv=False)
    assert s.shape == (5,) and s[-1] > 1e-6 * s[0], s  # rank 5: exactly one degree of freedom
    # the constants read back are the preset's own, in mm and in the segment frames
    c = gj.mechanism_constants(model, pr.joint)
    for ct in pr.contacts:
        np.testing.assert_allclose(c[f"{ct.name}_centre"], ct.centre, atol=1e-10)
        np.testing.assert_allclose(c[f"{ct.name}_point"], ct.point, atol=1e-10)
        np.testing.assert_allclose(c[f"{ct.name}_normal"], ct.normal, atol=1e-12)
        assert float(c[f"{ct.name}_radius"]) == pytest.approx(ct.radius, abs=1e-10)
    for g in pr.ligaments:
        np.testing.assert_allclose(c[f"{g.name}_origin"], g.origin, atol=1e-10)
        np.testing.assert_allclose(c[f"{g.name}_insertion"], g.insertion, atol=1e-10)
        assert float(c[f"{g.name}_length"]) == pytest.approx(g.length, abs=1e-10)


def test_published_feikes_constants_are_reproduced():
    pr = gj.preset("feikes2003")
    got = {f"{c.name}_radius": c.radius for c in pr.contacts} | {f"{g.name}_length": g.length for g in pr.ligaments}
    for k, v in pr.published.items():
        assert got[k] == pytest.approx(v, abs=0.01), k


def test_knee_passive_path_rollback_and_screw_home(sss):
    model = _with_joint(sss, M.mechanism_joint("feikes2003", (sss.length, sss.alpha, sss.beta, sss.gamma)))
    path = gj.mechanism_path(model, "knee", np.linspace(0.0, 90.0, 19))
    assert np.all(path.converged) and path.residual.max() < 1e-9
    np.testing.assert_allclose(path.angles[:, 0], path.flexion, atol=1e-8)
    ap, ier = path.displacements[:, 1], path.angles[:, 2]
    # femoral rollback: the tibia moves anteriorly under the femur as the knee flexes,
    # and the tibia rotates internally (the screw-home mechanism run backwards)
    assert ap[-1] - ap[0] >= 3.0, ap
    assert np.max(ier - ier[0]) >= 3.0, ier
    assert ier[2] > ier[0]  # internal rotation starts at once from full extension


def test_ankle_passive_path_small_displacements_coupled_rotations(sss):
    for name in ("duprey2010", "digregorio2007"):
        model = _with_joint(sss, M.mechanism_joint(name, (sss.length, sss.alpha, sss.beta, sss.gamma)))
        path = gj.mechanism_path(model, "ankle", np.linspace(-30.0, 30.0, 13))
        assert np.all(path.converged)
        np.testing.assert_allclose(path.angles[:, 0], path.flexion, atol=1e-8)
        assert np.max(np.abs(path.displacements)) < 5.0  # mm
        assert np.ptp(path.angles[:, 1]) > 1.0 or np.ptp(path.angles[:, 2]) > 1.0  # coupled rotations


@pytest.mark.parametrize("joints", gj.JOINT_MODELS)
def test_seven_models_solve_noisy_trials(joints):
    model, trial, truth = gj.synthetic.walking_trial(joints=joints, n_frames=1000, noise_mm=1.0, sta_mm=5.0, seed=11)
    assert model.joint_model == joints
    assert float(np.max(np.abs(np.asarray(gj.constraints(model, truth.q))))) <= 1e-12  # the truth is exact
    sol = gj.solve(model, trial)
    assert bool(np.all(sol.converged)), sol.report()
    assert float(np.max(sol.constraint_residual)) <= 1e-10
    kin = gj.joint_kinematics(model, sol.q)
    for joint, kind in (("knee", joints[1]), ("ankle", joints[0])):
        d = np.asarray(kin.displacements[joint])
        if kind == "P":
            assert np.ptp(d[:, 1]) > (3.0 if joint == "knee" else 0.3), (joint, np.ptp(d, 0))
        else:
            assert float(np.max(np.abs(d))) < 1e-6  # exactly zero up to the constraint tolerance


def test_p_knee_trial_truth_has_rollback():
    model, trial, truth = gj.synthetic.walking_trial(joints="SPS", n_frames=200)
    kin = gj.joint_kinematics(model, truth.q)
    assert np.ptp(np.asarray(kin.displacements["knee"])[:, 1]) >= 3.0
    sol = gj.solve(model, trial)
    np.testing.assert_allclose(np.asarray(sol.q), truth.q, atol=1e-8)


def test_left_p_models_mirror_the_right():
    kw = dict(joints="PPS", n_frames=80, noise_mm=1.0, sta_mm=5.0, seed=5)
    mr, tr, _ = gj.synthetic.walking_trial(side="right", **kw)
    ml, tl, _ = gj.synthetic.walking_trial(side="left", **kw)
    sr, sl = gj.solve(mr, tr), gj.solve(ml, tl)
    assert bool(np.all(sr.converged)) and bool(np.all(sl.converged))
    kr, kl = gj.joint_kinematics(mr, sr.q), gj.joint_kinematics(ml, sl.q)
    for j in ("knee", "ankle"):
        np.testing.assert_allclose(np.asarray(kl.angles[j]), np.asarray(kr.angles[j]), atol=1e-6)
        np.testing.assert_allclose(np.asarray(kl.displacements[j]), np.asarray(kr.displacements[j]), atol=1e-6)
    cr, cl = gj.mechanism_constants(mr, "knee"), gj.mechanism_constants(ml, "knee")
    np.testing.assert_allclose(np.asarray(cl["ACL_origin"]), np.asarray(cr["ACL_origin"]) * [1, 1, -1], atol=1e-10)


def test_custom_mechanisms_and_a_removed_ligament():
    joints = {"ankle": "digregorio2007", "knee": gj.preset("gasparutto2015"), "hip": "S"}
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=50, noise_mm=1.0, sta_mm=5.0)
    lm, q_ref, hjc = gj.synthetic.reference_subject()
    custom = eqx.tree_at(lambda m: m.joints, model, gj.build_joints(joints, q_ref, hjc))
    assert [j.kind for j in custom.joints] == ["P", "P", "S"]
    sol = gj.solve(custom, trial)
    assert bool(np.all(sol.converged)) and float(np.max(sol.constraint_residual)) <= 1e-10
    # an ACL-deficient knee: 4 equations, 2 DoF, still solvable
    no_acl = gj.build_joints({"knee": gj.preset("feikes2003").without("ACL")}, q_ref, hjc)
    m2 = eqx.tree_at(lambda m: m.joints, model, no_acl)
    assert m2.joint("knee").n_equations == 4 and "ACL" not in m2.joint("knee").names
    sol = gj.solve(m2, trial)
    assert bool(np.all(sol.converged)), sol.report()
    with pytest.raises(KeyError, match="has no"):
        gj.preset("feikes2003").without("LCL")


def test_bad_constants_are_rejected(sss):
    pr = gj.preset("feikes2003")
    geom = (sss.length, sss.alpha, sss.beta, sss.gamma)
    short = replace(pr, ligaments=(replace(pr.ligaments[0], length=10.0),) + pr.ligaments[1:])
    with pytest.raises(ValueError, match="cannot reach"):
        M.mechanism_joint(short, geom)
    flat = replace(pr, contacts=(replace(pr.contacts[0], normal=(0.0, 0.0, 0.0)),) + pr.contacts[1:])
    with pytest.raises(ValueError, match="zero normal"):
        M.mechanism_joint(flat, geom)
    far = replace(pr, ligaments=(replace(pr.ligaments[0], origin=(0.0, 900.0, 0.0), length=None),) + pr.ligaments[1:])
    with pytest.raises(ValueError, match="outside the segment"):
        M.mechanism_joint(far, geom)
    model, _, _ = gj.synthetic.walking_trial(joints="SPS", n_frames=2)
    with pytest.raises(ValueError, match="must be > 0"):
        gj.with_mechanism_constants(model, "knee", ACL_length=-1.0)
    with pytest.raises(ValueError, match="zero vector"):
        gj.with_mechanism_constants(model, "knee", medial_normal=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="outside the segment"):
        gj.with_mechanism_constants(model, "knee", MCL_origin=[0.0, 0.0, 500.0])
    with pytest.raises(KeyError, match="valid names"):
        gj.with_mechanism_constants(model, "knee", LCL_length=50.0)
    with pytest.raises(ValueError, match="not a parallel mechanism"):
        gj.mechanism_constants(model, "ankle")
    with pytest.raises(ValueError, match="1-DoF"):
        gj.mechanism_path(sss, "knee", [0.0, 10.0])


def test_with_mechanism_constants_round_trip_and_gradient():
    model, trial, truth = gj.synthetic.walking_trial(joints="SPS", n_frames=3)
    c = gj.mechanism_constants(model, "knee")
    new = gj.with_mechanism_constants(model, "knee", ACL_length=c["ACL_length"] + 1.0, PCL_origin=c["PCL_origin"] + 2.0)
    c2 = gj.mechanism_constants(new, "knee")
    assert float(c2["ACL_length"]) == pytest.approx(float(c["ACL_length"]) + 1.0, abs=1e-10)
    np.testing.assert_allclose(np.asarray(c2["PCL_origin"]), np.asarray(c["PCL_origin"]) + 2.0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(c2["MCL_origin"]), np.asarray(c["MCL_origin"]), atol=1e-12)
    q = jnp.asarray(truth.q[1])

    def f(length_mm, origin_mm):
        m = gj.with_mechanism_constants(model, "knee", ACL_length=length_mm, PCL_origin=origin_mm)
        return jnp.sum(gj.constraints(m, q) ** 2)

    x0, o0 = jnp.asarray(c["ACL_length"]) + 0.5, jnp.asarray(c["PCL_origin"]) + 0.3
    g_len, g_org = jax.jit(jax.grad(f, argnums=(0, 1)))(x0, o0)
    h = 1e-4
    fd_len = (f(x0 + h, o0) - f(x0 - h, o0)) / (2 * h)
    np.testing.assert_allclose(float(g_len), float(fd_len), rtol=1e-6)
    e = jnp.array([0.0, 1.0, 0.0])
    fd_org = (f(x0, o0 + h * e) - f(x0, o0 - h * e)) / (2 * h)
    np.testing.assert_allclose(float(g_org[1]), float(fd_org), rtol=1e-5, atol=1e-14)
    assert float(jnp.abs(g_len)) > 0
