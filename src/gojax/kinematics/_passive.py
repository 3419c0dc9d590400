"""Passive motion of a parallel mechanism: its 1-DoF path over a range of flexion angles.

The proximal segment is held in its anatomical frame; the distal segment's 12 natural
coordinates solve its 6 rigid-body equations, the mechanism's 5 equations and one
more, ``FE(q) = target``, by Newton's method (optimistix), continued from the
mechanism's reference pose in 1-degree steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._config import float64
from .._errors import InputError
from ..geometry import _frames as frames
from ..geometry import _natural as natural
from ..model._model import Model
from ._jcs import joint_angles_displacements

__all__ = ["MechanismPath", "mechanism_path", "reference_pose", "relative_motion_jacobian", "path_transforms"]


@dataclass(frozen=True)
class MechanismPath:
    """A mechanism's passive path.

    Attributes:
        flexion: ``[N]`` requested flexion angles (degrees; dorsiflexion at the ankle).
        angles: ``[N, 3]`` JCS angles (degrees), as :func:`gojax.joint_kinematics`.
        displacements: ``[N, 3]`` JCS displacements (mm), LM, AP, PD.
        q: ``[N, S, 12]`` natural coordinates (proximal held in its anatomical frame).
        converged: ``[N]`` bool; residual: ``[N]`` max |equation|.
    """

    flexion: np.ndarray
    angles: np.ndarray
    displacements: np.ndarray
    q: np.ndarray
    converged: np.ndarray
    residual: np.ndarray


@float64
def reference_pose(model: Model, joint: str) -> jnp.ndarray:
    """``q [S, 12]`` with the joint's proximal and distal anatomical frames coinciding
    with the laboratory axes at the origin (the mechanism's reference pose). Other
    segments are placed likewise (they do not enter the joint's equations)."""
    j = model.joint(joint)
    qs = []
    for s in range(model.n_segments):
        L, a, b, g = model.length[s], model.alpha[s], model.beta[s], model.gamma[s]
        if model.kind_of(s) == "foot":
            R = jnp.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # Buw axes of a neutral foot
            B = R @ frames.b_matrix(L, a, b, g, "uw")
        else:
            B = frames.b_matrix(L, a, b, g, "uv")
        u, v, w = B[:, 0], B[:, 1], B[:, 2]
        if s == j.proximal:
            rD = jnp.zeros(3)
            rP = v
        else:
            rP = jnp.zeros(3)
            rD = -v
        qs.append(natural.assemble(u, rP, rD, w))
    return jnp.stack(qs)


def _equations(model, j, q_base, target_deg):
    def fn(x, args):
        q = q_base.at[j.distal].set(x)
        rigid = natural.rigid_body_constraints(
            x, model.length[j.distal], model.alpha[j.distal], model.beta[j.distal], model.gamma[j.distal]
        )
        fe = joint_angles_displacements(model, j, q)[0][0]
        return jnp.concatenate([rigid, j(q), jnp.atleast_1d((fe - args) / 57.29577951308232)])

    return fn


def _newton(model, j, q_base):
    fn = _equations(model, j, q_base, None)
    solver = optx.Newton(rtol=0.0, atol=1e-13)

    def solve(x0, target):
        sol = optx.root_find(fn, solver, x0, args=target, max_steps=40, throw=False)
        res = jnp.max(jnp.abs(fn(sol.value, target)))
        return sol.value, res

    return solve


@float64
def relative_motion_jacobian(model: Model, joint: str, q=None) -> np.ndarray:
    """Jacobian ``[n_equations, 6]`` of the joint's equations with respect to a small
    rigid motion of the distal segment (rotation vector, rad; translation, m) at ``q``
    (default: the reference pose). A 1-DoF mechanism has rank 5."""
    j = model.joint(joint)
    q = reference_pose(model, joint) if q is None else jnp.asarray(q)

    def moved(xi):
        th, t = xi[:3], xi[3:]
        K = jnp.array([[0, -th[2], th[1]], [th[2], 0, -th[0]], [-th[1], th[0], 0]])
        R = jax.scipy.linalg.expm(K)
        u, rP, rD, w = natural.split(q[j.distal])
        c = rP  # rotate about the distal origin
        qd = natural.assemble(R @ u, R @ (rP - c) + c + t, R @ (rD - c) + c + t, R @ w)
        return j(q.at[j.distal].set(qd))

    return np.asarray(jax.jacfwd(moved)(jnp.zeros(6)))


@eqx.filter_jit
def _reference_flexion(model: Model, joint: str):
    j = model.joint(joint)
    q_ref = reference_pose(model, joint)
    x0, res0 = _newton(model, j, q_ref)(q_ref[j.distal], joint_angles_displacements(model, j, q_ref)[0][0])
    return x0, res0, joint_angles_displacements(model, j, q_ref)[0][0]


@eqx.filter_jit
def _path(model: Model, joint: str, x0, up, down, target):
    j = model.joint(joint)
    q_ref = reference_pose(model, joint)
    solve = _newton(model, j, q_ref)

    def cont(x, t):
        x, r = solve(x, t)
        return x, x

    _, xu = jax.lax.scan(cont, x0, up)
    _, xd = jax.lax.scan(cont, x0, down)
    grid = jnp.concatenate([up, down])
    xs = jnp.concatenate([xu, xd])
    nearest = jnp.argmin(jnp.abs(grid[None, :] - target[:, None]), axis=1)
    x, res = jax.lax.map(lambda a: solve(*a), (xs[nearest], target))
    q = jnp.broadcast_to(q_ref, (target.shape[0],) + q_ref.shape).at[:, j.distal].set(x)
    ang, disp = joint_angles_displacements(model, j, q)
    return q, ang, disp, res


@float64
def mechanism_path(model: Model, joint: str, flexion_deg) -> MechanismPath:
    """The passive 1-DoF motion of the model's parallel mechanism at ``joint``
    ("knee" or "ankle") over the flexion angles ``flexion_deg`` (degrees; the clinical
    sign of :mod:`gojax.kinematics`: knee flexion +, ankle dorsiflexion +)."""
    j = model.joint(joint)
    if j.n_equations != 5:
        raise InputError(
            f"the {joint} of this model has {j.n_equations} equations; a passive path needs a 1-DoF "
            "mechanism (5 equations), such as a P joint"
        )
    target = np.atleast_1d(np.asarray(flexion_deg, dtype=float))
    if target.ndim != 1 or not np.all(np.isfinite(target)):
        raise InputError("flexion_deg must be a finite angle or 1-D array of angles in degrees")
    # assemble the mechanism at its reference flexion (the reference pose is exact for presets)
    x0, res0, fe0 = _reference_flexion(model, joint)
    fe0 = float(fe0)
    if not float(res0) < 1e-9:
        raise InputError(
            f"the {joint} mechanism cannot be assembled near its reference pose (max residual {float(res0):.2e}): "
            f"check its constants with gj.mechanism_constants(model, {joint!r})"
        )
    lo, hi = min(target.min(), fe0), max(target.max(), fe0)
    up = fe0 + np.arange(0, int(np.ceil(hi - fe0)) + 2, dtype=float)
    down = fe0 - np.arange(1, int(np.ceil(fe0 - lo)) + 2, dtype=float)
    q, ang, disp, res = _path(model, joint, x0, jnp.asarray(up), jnp.asarray(down), jnp.asarray(target))
    res = np.asarray(res)
    return MechanismPath(
        flexion=target,
        angles=np.asarray(ang),
        displacements=np.asarray(disp),
        q=np.asarray(q),
        converged=res < 1e-9,
        residual=res,
    )


@float64
def path_transforms(model: Model, joint: str, q_static, flexion_deg):
    """Rigid transforms ``(R [N, 3, 3], t [N, 3])`` that carry the distal segment of
    ``joint`` from its pose in ``q_static`` (laboratory frame) to the mechanism's
    passive-path pose at each flexion angle, the proximal segment staying at its pose
    in ``q_static``. Used to generate motions that satisfy a mechanism exactly."""
    j = model.joint(joint)
    path = mechanism_path(model, joint, flexion_deg)
    if not np.all(path.converged):
        bad = path.flexion[~path.converged]
        raise InputError(f"the {joint} mechanism has no passive pose at flexion {bad[:5]} degrees")
    q_static = np.asarray(q_static, float)
    R0, _ = frames.segment_frame(jnp.asarray(q_static[j.proximal]), "uv")
    R0, o0 = np.asarray(R0), q_static[j.proximal, 6:9]
    qd = path.q[:, j.distal]
    lab = lambda x: np.einsum("ij,nj->ni", R0, x)  # noqa: E731
    u, rP, rD, w = lab(qd[:, 0:3]), lab(qd[:, 3:6]) + o0, lab(qd[:, 6:9]) + o0, lab(qd[:, 9:12])
    M_lab = np.stack([u, rP - rD, w], -1)
    s = q_static[j.distal]
    M_static = np.stack([s[0:3], s[3:6] - s[6:9], s[9:12]], -1)
    R = M_lab @ np.linalg.inv(M_static)
    t = rP - np.einsum("nij,j->ni", R, s[3:6])
    return R, t
