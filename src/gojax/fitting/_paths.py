"""The differentiable passive path of a 1-DoF mechanism, and a reference path to fit it to.

The poses are those of :func:`gojax.kinematics.mechanism_path` (proximal segment held in
its anatomical frame, distal segment solving its rigid-body equations, the mechanism's 5
and ``FE = target``, continued in 1-degree steps from the reference flexion), found with
the model's constants held fixed and then passed through
:func:`gojax.solver.implicit_solution` on those closure equations: the path is
differentiable in the constants (forward and reverse mode) and no Newton iteration is
unrolled.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._config import float64
from .._errors import FittingError, InputError
from ..kinematics import _passive as passive
from ..kinematics import joint_angles_displacements
from ..model import Model
from ..solver import implicit_solution

__all__ = ["PATH_TOL", "PathTarget", "grid_sizes", "passive_path", "path_arrays"]

#: A passive-path pose is converged when every equation is below this.
PATH_TOL = 1e-9


def _closure(joint: str, x, theta):
    """The distal segment's equations at the passive pose ``x`` for ``theta = (model, FE target)``."""
    model, target = theta
    q_base = passive.reference_pose(model, joint)
    return passive._equations(model, model.joint(joint), q_base, None)(x, target)


def grid_sizes(flexion, margin_deg: float) -> tuple[int, int]:
    """Continuation steps (1 degree each) above and below the reference flexion that cover
    ``flexion`` (degrees) when the reference flexion lies within ``margin_deg`` of 0."""
    f = np.asarray(flexion, float)
    n_up = int(math.ceil(max(float(f.max()), 0.0) + margin_deg)) + 2
    n_down = int(math.ceil(max(-float(f.min()), 0.0) + margin_deg)) + 2
    return n_up, n_down


def path_arrays(model: Model, joint: str, flexion, n_up: int, n_down: int):
    """``(angles [N, 3] deg, displacements [N, 3] mm, q [N, S, 12], residual [N])`` at the
    flexion angles ``flexion [N]`` (deg), on a continuation grid of ``n_up`` and ``n_down``
    1-degree steps from the reference flexion (traceable)."""
    fixed = jax.lax.stop_gradient(model)
    jd = model.joint(joint)
    x0, _, fe0 = passive._reference_flexion(fixed, joint)
    up = fe0 + jnp.arange(n_up, dtype=x0.dtype)
    down = fe0 - jnp.arange(1, n_down + 1, dtype=x0.dtype)
    grid = jnp.concatenate([up, down])
    restart = jnp.zeros(grid.shape[0], bool).at[jnp.asarray([0, n_up])].set(True)  # up from fe0, then down
    xs = passive._continuation(fixed, joint, x0, grid, restart)
    q_fixed, _, _, res = passive._path_chunk(fixed, joint, grid, xs, jnp.asarray(flexion, x0.dtype))
    ok = res < PATH_TOL
    x = jax.vmap(lambda xf, t, okf: implicit_solution(functools.partial(_closure, joint), xf, (model, t), okf))(
        q_fixed[:, jd.distal], flexion, ok
    )
    q_ref = passive.reference_pose(model, joint)
    q = jnp.broadcast_to(q_ref, (flexion.shape[0],) + q_ref.shape).at[:, jd.distal].set(x)
    ang, disp = joint_angles_displacements(model, jd, q)
    return ang, disp, q, res


_path_arrays_jit = eqx.filter_jit(path_arrays)


def _check_one_dof(model: Model, joint: str):
    j = model.joint(joint)
    if j.n_equations != 5:
        raise InputError(f"the {joint} has {j.n_equations} equations; a passive path needs a 1-DoF mechanism (5)")


@float64
def passive_path(model: Model, joint: str, flexion_deg, margin_deg: float = 15.0):
    """Differentiable passive path of a 1-DoF mechanism (jit-friendly).

    The same poses as :func:`gojax.mechanism_path`, but as JAX arrays differentiable with
    respect to the model's constants (forward and reverse mode). ``flexion_deg`` (degrees,
    the clinical sign) must be concrete: it sets the continuation grid; the reference
    flexion must lie within ``margin_deg`` of 0.

    Returns ``(angles [N, 3] deg, displacements [N, 3] mm, q [N, S, 12], residual [N])``;
    a pose is converged where ``residual < PATH_TOL`` (1e-9).
    """
    _check_one_dof(model, joint)
    f = np.atleast_1d(np.asarray(flexion_deg, float))
    return _path_arrays_jit(model, joint, jnp.asarray(f), *grid_sizes(f, margin_deg))


@dataclass(frozen=True)
class PathTarget:
    """A reference motion for a mechanism's passive path (a ``loss`` of :func:`fit_mechanism`).

    The loss is the mean over the flexion angles of
    ``angle_weight^2 |AA, IER - reference|^2 (deg^2) + displacement_weight^2 |LM, AP, PD - reference|^2 (mm^2)``
    (FE equals the target by construction).

    Attributes:
        joint: "knee" or "ankle".
        flexion: ``[N]`` flexion angles (degrees, clinical sign).
        angles: ``[N, 3]`` reference JCS angles (deg); displacements: ``[N, 3]`` (mm).
        angle_weight, displacement_weight: residual weights per degree and per mm.
        source: a description for reports.
    """

    joint: str
    flexion: np.ndarray
    angles: np.ndarray
    displacements: np.ndarray
    angle_weight: float = 1.0
    displacement_weight: float = 1.0
    source: str = ""

    @classmethod
    def from_model(cls, model: Model, joint: str, flexion_deg, **kw) -> PathTarget:
        """The passive path of ``model``'s mechanism at ``joint`` (e.g. a model with the
        Di Gregorio 2007 ankle) as the target."""
        path = passive.mechanism_path(model, joint, flexion_deg)
        if not np.all(path.converged):
            raise FittingError(
                f"the reference {joint} mechanism has no passive pose at {path.flexion[~path.converged]} deg"
            )
        return cls(joint, path.flexion, path.angles, path.displacements, source=kw.pop("source", "model"), **kw)
