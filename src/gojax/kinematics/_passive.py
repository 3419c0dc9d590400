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

from .._config import float64
from .._errors import InputError
from ..geometry import _frames as frames
from ..geometry import _natural as natural
from ..model._model import Model
from ._jcs import joint_angles_displacements  # LAPACK-free (inverse3): the path programs need none

__all__ = [
    "PATH_CHUNK",
    "MechanismPath",
    "mechanism_path",
    "reference_pose",
    "relative_motion_jacobian",
    "path_transforms",
]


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


def _gauss_solve(A, b):
    """``A^-1 b`` for a small square ``A`` by Gauss-Jordan elimination with partial pivoting,
    in plain XLA operations. Not ``jnp.linalg.solve``: on the CPU that is a LAPACK custom
    call (getrf/trsm) that fans its batch out onto XLA's intra-op thread pool and waits for
    it; run from a worker of that same pool (which XLA does once the arrays are large
    enough for their kernels to be parallelised), every worker can end up waiting on tasks
    that no free worker will run: a deadlock (see :func:`mechanism_path`)."""
    n = A.shape[0]
    rows = jnp.arange(n)
    M = jnp.concatenate([A, b[:, None]], axis=1)

    def eliminate(k, M):
        p = jnp.argmax(jnp.where(rows >= k, jnp.abs(M[:, k]), -1.0))
        rk, rp = M[k], M[p]
        M = M.at[k].set(rp).at[p].set(rk)
        f = jnp.where(rows == k, 0.0, M[:, k] / M[k, k])
        return M - f[:, None] * M[k][None, :]

    M = jax.lax.fori_loop(0, n, eliminate, M)
    return M[:, n] / jnp.diagonal(M[:, :n])


#: Newton's iterations on the path equations: at most this many steps, stopping at |equation| <= atol.
_MAX_STEPS, _ATOL = 40, 1e-13


def _newton(model, j, q_base):
    fn = _equations(model, j, q_base, None)

    def solve(x0, target):
        def f(x):
            return fn(x, target)

        def step(state):
            x, k, _ = state
            r = f(x)
            dx = _gauss_solve(jax.jacfwd(f)(x), r)
            x = jnp.where(jnp.all(jnp.isfinite(dx)), x - dx, x)
            return x, k + 1, jnp.max(jnp.abs(f(x)))

        def going(state):
            _, k, res = state
            return (k < _MAX_STEPS) & (res > _ATOL)

        x, _, res = jax.lax.while_loop(going, step, (x0, 0, jnp.max(jnp.abs(f(x0)))))
        return x, res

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
    fe0 = joint_angles_displacements(model, j, q_ref)[0][0]
    x0, res0 = _newton(model, j, q_ref)(q_ref[j.distal], fe0)
    return x0, res0, fe0


@eqx.filter_jit
def _continuation(model: Model, joint: str, x0, grid, restart):
    """The distal segment's coordinates ``[G, 12]`` along ``grid [G]`` (degrees), continued
    from step to step in one sequential scan, restarting from ``x0`` where ``restart``."""
    j = model.joint(joint)
    solve = _newton(model, j, reference_pose(model, joint))

    def cont(x, a):
        t, again = a
        x, _ = solve(jnp.where(again, x0, x), t)
        return x, x

    return jax.lax.scan(cont, x0, (grid, restart))[1]


@eqx.filter_jit
def _path_chunk(model: Model, joint: str, grid, xs, target):
    """Poses, angles, displacements and residuals at ``target [C]`` (degrees), each solved
    from the nearest continuation pose. ``C`` is fixed (:data:`PATH_CHUNK`), so that one
    compiled program serves paths of any length."""
    j = model.joint(joint)
    q_ref = reference_pose(model, joint)
    solve = _newton(model, j, q_ref)
    nearest = jnp.argmin(jnp.abs(grid[None, :] - target[:, None]), axis=1)
    x, res = jax.vmap(solve)(xs[nearest], target)
    q = jnp.broadcast_to(q_ref, (target.shape[0],) + q_ref.shape).at[:, j.distal].set(x)
    ang, disp = joint_angles_displacements(model, j, q)
    return q, ang, disp, res


#: Flexion angles solved per compiled call of :func:`mechanism_path` (the last chunk is padded).
PATH_CHUNK = 2048


@float64
def mechanism_path(
    model: Model, joint: str, flexion_deg, *, chunk: int | None = PATH_CHUNK, progress=None
) -> MechanismPath:
    """The passive 1-DoF motion of the model's parallel mechanism at ``joint``
    ("knee" or "ankle") over the flexion angles ``flexion_deg`` (degrees; the clinical
    sign of :mod:`gojax.kinematics`: knee flexion +, ankle dorsiflexion +).

    The mechanism is continued from its reference flexion in 1-degree steps (one sequential
    scan over a grid padded to a multiple of 64 steps), then every requested angle is
    solved by Newton's method from the nearest grid pose, ``chunk`` angles per compiled
    call (the last chunk padded): the compiled programs do not depend on the number of
    angles, one compilation serves any length, and a long path is interruptible
    (Ctrl-C) between chunks. ``chunk=None`` solves all the angles in one call.

    Args:
        progress: optional ``progress(done, total)`` called after each chunk (angles).

    The Newton steps solve their 12x12 systems in plain XLA operations, not LAPACK: on the
    CPU, XLA runs LAPACK custom calls on its intra-op thread pool, and their batch loop
    (``ParallelBatchMap``) fans out onto that same pool and blocks; once the arrays are
    large enough (about 100,000 angles) for XLA to parallelise the other kernels, all the
    pool's workers can block there at once and the call never returns (it did, with every
    thread on a futex, for ``gj.synthetic.walking_trial(joints="PPS", n_frames=100000)``).
    """
    j = model.joint(joint)
    if j.n_equations != 5:
        raise InputError(
            f"the {joint} of this model has {j.n_equations} equations; a passive path needs a 1-DoF "
            "mechanism (5 equations), such as a P joint"
        )
    target = np.atleast_1d(np.asarray(flexion_deg, dtype=float))
    if target.ndim != 1 or not np.all(np.isfinite(target)):
        raise InputError("flexion_deg must be a finite angle or 1-D array of angles in degrees")
    if chunk is not None and (int(chunk) != chunk or chunk < 1):
        raise InputError(f"chunk must be a positive number of angles or None, got {chunk!r}")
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
    grid = np.concatenate([up, down])
    restart = np.zeros(grid.size, bool)
    restart[[0, up.size]] = True
    pad = -grid.size % 64  # grids of similar ranges share one compiled continuation
    grid, restart = np.concatenate([grid, np.full(pad, grid[-1])]), np.concatenate([restart, np.zeros(pad, bool)])
    grid_j = jnp.asarray(grid)
    xs = _continuation(model, joint, x0, grid_j, jnp.asarray(restart))
    n = target.size
    size = n if chunk is None else int(chunk)
    parts = []
    for start in range(0, n, size):
        t = target[start : start + size]
        t = np.concatenate([t, np.full(size - t.size, t[-1])])
        out = _path_chunk(model, joint, grid_j, xs, jnp.asarray(t))
        parts.append([np.asarray(a)[: min(size, n - start)] for a in out])
        if progress is not None:
            progress(min(start + size, n), n)
    q, ang, disp, res = (np.concatenate(a) for a in zip(*parts))
    return MechanismPath(
        flexion=target,
        angles=ang,
        displacements=disp,
        q=q,
        converged=res < 1e-9,
        residual=res,
    )


@float64
def path_transforms(model: Model, joint: str, q_static, flexion_deg, *, progress=None):
    """Rigid transforms ``(R [N, 3, 3], t [N, 3])`` that carry the distal segment of
    ``joint`` from its pose in ``q_static`` (laboratory frame) to the mechanism's
    passive-path pose at each flexion angle, the proximal segment staying at its pose
    in ``q_static``. Used to generate motions that satisfy a mechanism exactly.
    ``progress(done, total)``: as for :func:`mechanism_path`."""
    j = model.joint(joint)
    path = mechanism_path(model, joint, flexion_deg, progress=progress)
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
