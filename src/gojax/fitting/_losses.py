"""What a fit minimises: the residual vectors of the marker and the passive-path problems.

``"markers"``
    the marker residual of the whole-trial solve: the mean over frames of
    ``sum_j w_j |r_Mj - N(n_j) Q|^2`` (mm^2), the frames of every trial pooled (frames are
    independent, so several trials are one batch). ``q`` comes from
    :func:`gojax.solver.solve_arrays`, differentiable in the constants in both modes.
:class:`~gojax.fitting.PathTarget`
    the mechanism's passive path (:func:`~gojax.fitting.passive_path`) against reference
    JCS angles (deg) and displacements (mm).

The residual vector is ``[data, failure penalty, regularisation]``: a frame (path pose)
solved with the starting constants but not with the trial constants adds
``FAIL_PENALTY_MM``, a large constant, so that the optimiser rejects the step instead of
dropping frames to lower the loss; the regularisation is
``sqrt(lambda) (value - prior) / scale`` (see :meth:`Parametrisation.scaled_deviation`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._config import float64
from .._errors import FittingError, InputError
from ..model import Model, spherical_version
from ..model._model import _frame_markers
from ..solver import Solver, as_marker_array, solve, solve_arrays
from ._parametrisation import Parametrisation
from ._paths import PATH_TOL, PathTarget, grid_sizes, path_arrays

__all__ = [
    "FAIL_PENALTY_MM",
    "MarkerProblem",
    "PathProblem",
    "ScalarLoss",
    "marker_loss",
    "marker_problem",
    "n_data",
    "path_problem",
    "residuals",
]

#: Residual (mm) given to a frame that the solver could not solve with the trial constants
#: although it could with the starting ones.
FAIL_PENALTY_MM = 1.0e3


def _marker_residuals(model: Model, solver: Solver, markers, q_init):
    """``(r [F, M, 3] mm, visible [F, M], solution)``: ``sqrt(w_j) (r_Mj - N(n_j) Q)`` of every
    frame the solver converged on (0 elsewhere and for missing markers)."""
    sol = solve_arrays(model, solver, markers, q_init)
    q = jnp.where(sol.converged[:, None, None], sol.q, 0.0)  # no NaN of an unsolved frame enters
    visible = jnp.all(jnp.isfinite(markers), axis=-1) & sol.converged[:, None]
    m = jnp.where(visible[..., None], markers, 0.0)
    predicted = jax.vmap(lambda qf: _frame_markers(model, qf))(q)
    sw = jnp.sqrt(jnp.where(visible, model.marker_weights[None, :], 0.0))
    return 1e3 * sw[..., None] * (m - predicted), visible, sol


@float64
def marker_loss(model: Model, markers, solver: Solver | None = None):
    """Mean over converged frames of ``sum_j w_j |r_j|^2`` (mm^2) of the whole-trial solve of
    ``markers [F, M, 3]`` (metres, the model's order, NaN missing), each frame started from
    the marker-based guess; differentiable with respect to the model (forward and reverse
    mode) and jit-friendly. ``solver`` defaults to ``gj.Solver()``."""
    r, _, sol = _marker_residuals(model, Solver() if solver is None else solver, markers, None)
    return jnp.sum(r**2) / jnp.maximum(jnp.sum(sol.converged), 1)


class MarkerProblem(eqx.Module):
    """The marker problem: ``markers [F, M, 3]`` (m) of every trial, each frame's fixed
    initial guess ``q_init`` (NaN: the marker-based guess), the frames ``use``d."""

    model: Model
    layout: Parametrisation
    markers: jax.Array
    q_init: jax.Array
    use: jax.Array
    reg: jax.Array
    solver: Solver = eqx.field(static=True)


class PathProblem(eqx.Module):
    """The passive-path problem: reference ``angles`` and ``displacements`` at ``flexion``,
    ``weights`` (per degree, per mm), the poses ``use``d, the continuation grid sizes."""

    model: Model
    layout: Parametrisation
    flexion: jax.Array
    angles: jax.Array
    displacements: jax.Array
    weights: jax.Array
    use: jax.Array
    reg: jax.Array
    joint: str = eqx.field(static=True)
    n_up: int = eqx.field(static=True)
    n_down: int = eqx.field(static=True)


def residuals(p, prob):
    """Residual vector ``[data, failure penalty, regularisation]`` at ``p`` and diagnostics."""
    model = prob.layout.apply(prob.model, p)
    use = prob.use
    n_use = jnp.maximum(jnp.sum(use), 1)
    if isinstance(prob, MarkerProblem):
        r, visible, sol = _marker_residuals(model, prob.solver, prob.markers, prob.q_init)
        r = jnp.where(use[:, None, None], r, 0.0)
        converged = sol.converged
        diag = {"frame_sq": jnp.sum(r**2, axis=(1, 2)), "n_visible": jnp.sum(visible & use[:, None], -1)}
    else:
        ang, disp, _, res = path_arrays(model, prob.joint, prob.flexion, prob.n_up, prob.n_down)
        converged = res < PATH_TOL
        ok = converged & use
        da = (ang - prob.angles)[:, 1:] * prob.weights[0]
        dd = (disp - prob.displacements) * prob.weights[1]
        r = jnp.where(ok[:, None], jnp.concatenate([da, dd], axis=-1), 0.0)
        diag = {
            "angle_error": jnp.where(ok[:, None], ang - prob.angles, jnp.nan),
            "displacement_error": jnp.where(ok[:, None], disp - prob.displacements, jnp.nan),
        }
    data = r.reshape(-1) / jnp.sqrt(n_use)
    failed = use & ~converged
    pen = jnp.where(failed, FAIL_PENALTY_MM, 0.0) / jnp.sqrt(n_use)
    reg = prob.reg * prob.layout.scaled_deviation(p)
    diag.update(converged=converged, data_loss=jnp.sum(data**2), reg_loss=jnp.sum(reg**2))
    return jnp.concatenate([data, pen, reg]), diag


def n_data(prob) -> int:
    """Length of the data part of the residual vector."""
    if isinstance(prob, MarkerProblem):
        return int(np.prod(prob.markers.shape))
    return int(prob.flexion.shape[0]) * 5


class ScalarLoss(eqx.Module):
    """``0.5 * sum(residuals^2)``, for minimisers (BFGS)."""

    def __call__(self, p, prob):
        r, aux = residuals(p, prob)
        return 0.5 * jnp.sum(r**2), aux


def _marker_arrays(model: Model, trials) -> tuple[list[np.ndarray], list[str]]:
    if trials is None:
        trials = []
    elif not isinstance(trials, (list, tuple)):
        trials = [trials]
    if len(trials) == 0:
        raise InputError("loss='markers' needs trials: one or more gj.Trial (or [F, M, 3] marker arrays in metres)")
    arrays, names = [], []
    for i, t in enumerate(trials):
        arrays.append(np.asarray(as_marker_array(t, model), float))
        base = getattr(t, "name", None) or f"trial {i}"
        names.append(base if base not in names else f"{base} ({i})")
    return arrays, names


def _initial_poses(model: Model, markers, solver: Solver, initial: str):
    """``[F, S, 12]`` fixed initial guess of every frame (NaN rows: the marker-based guess)."""
    if initial == "markers":
        return jnp.full((markers.shape[0], model.n_segments, 12), jnp.nan)
    if initial == "spherical":
        first = solve(spherical_version(model), markers, solver)
        return jnp.where(first.converged[:, None, None], first.q, jnp.nan)
    raise InputError(f"initial must be 'spherical' or 'markers', got {initial!r}")


def marker_problem(model: Model, layout: Parametrisation, trials, solver: Solver, initial: str, reg):
    """``(MarkerProblem, trial names, [(first, end) frame of each trial])``."""
    arrays, names = _marker_arrays(model, trials)
    markers = jnp.asarray(np.concatenate(arrays, axis=0))
    prob = MarkerProblem(
        model=model,
        layout=layout,
        markers=markers,
        q_init=_initial_poses(model, markers, solver, initial),
        use=jnp.ones(markers.shape[0], bool),
        reg=reg,
        solver=solver,
    )
    edges = np.cumsum([0] + [a.shape[0] for a in arrays])
    return prob, names, list(zip(edges[:-1].tolist(), edges[1:].tolist()))


def path_problem(model: Model, layout: Parametrisation, target: PathTarget, reg):
    """``(PathProblem, [its name], [(0, N)])``."""
    fitted = sorted({c.joint for c in layout.consts})
    if target.joint not in fitted:
        raise FittingError(f"the path target is for the {target.joint} but params name only {fitted}")
    if model.joint(target.joint).n_equations != 5:
        raise FittingError(f"the {target.joint} is not a 1-DoF mechanism (5 equations); it has no passive path")
    flex = np.atleast_1d(np.asarray(target.flexion, float))
    n_up, n_down = grid_sizes(flex, 15.0)
    prob = PathProblem(
        model=model,
        layout=layout,
        flexion=jnp.asarray(flex),
        angles=jnp.asarray(target.angles, float),
        displacements=jnp.asarray(target.displacements, float),
        weights=jnp.asarray([target.angle_weight, target.displacement_weight], float),
        use=jnp.ones(flex.shape[0], bool),
        reg=reg,
        joint=target.joint,
        n_up=n_up,
        n_down=n_down,
    )
    name = f"{target.joint} path" + (f" vs {target.source}" if target.source else "")
    return prob, [name], [(0, len(flex))]
