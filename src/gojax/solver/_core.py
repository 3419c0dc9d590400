"""The jitted whole-trial solve of one marker array: the computation behind :func:`gojax.solve`.

For every frame, minimise ``f(Q) = 1/2 sum_j w_j |r_Mj - N(n_j) Q_seg(j)|^2`` subject to
``Phi(Q) = 0`` (rigid-body and joint constraints), all frames of a trial in one call, by
the :class:`~gojax.Solver`'s method, then its fallback methods on the frames not yet
converged. Every Jacobian comes from autodiff; per-frame outcomes are result codes.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from .._errors import InputError
from ..model._joint_models import spherical_version
from ..model._model import Model, _frame_markers
from ._implicit import implicit_solution
from ._initial import check_segments_have_markers, initial_pose
from ._moments import marker_moments
from ._newton import batched, kkt_residual
from ._results import NONFINITE, SUCCESS, TOO_FEW_MARKERS, Solution
from ._settings import RigidSQP, Solver
from ._sqp import constraint_violation, solve_sqp

__all__ = ["solve_arrays", "start_arrays", "take_where", "is_staged"]


def is_staged(model: Model, solver: Solver) -> bool:
    """Whether :func:`solve_arrays` starts from the spherical first stage (the frames that no
    ``q_init`` starts)."""
    if solver.staged == "auto":
        return any(j.kind == "P" for j in model.joints)
    return solver.staged == "always"


def _spherical_start(model: Model, solver: Solver, q0, m, weights, moments, frame_ok):
    """A few steps of ``model`` with spherical knee and ankle from ``q0``
    (:attr:`Solver.spherical_start`) on the frames ``frame_ok``: the start of the final solve
    (frames whose steps failed keep ``q0``)."""
    lam0 = jnp.zeros((q0.shape[0], 0), q0.dtype)  # unused by the rigid SQP
    start = spherical_version(model)
    q, _, code, _ = _run_method(
        start, solver, solver.spherical_start, q0, lam0, m, weights, moments, multipliers=False, active=frame_ok
    )
    return jnp.where((code != NONFINITE)[:, None, None], q, q0)


def _kkt_G(x, theta):
    model, m, w = theta
    return kkt_residual(model, x, m, w)


def take_where(need, first, second):
    """Per frame, the second method's ``(q, lam, code, steps)`` where ``need``, else the
    first's; steps add up."""
    (q, lam, code, steps), (q2, lam2, code2, steps2) = first, second
    return (
        jnp.where(need[:, None, None], q2, q),
        jnp.where(need[:, None], lam2, lam),
        jnp.where(need, code2, code),
        jnp.where(need, steps + steps2, steps),
    )


def _run_method(model, solver: Solver, method, q0, lam0, m, weights, moments, multipliers: bool = True, active=None):
    """``(q, multipliers, code, steps)`` of ``method`` from ``q0``; the rigid SQP skips the
    multipliers (zeros) with ``multipliers=False``, and iterates only on the frames ``active``
    (None: all; the others, frames without markers or padding, are returned unsolved)."""
    if isinstance(method, RigidSQP):
        return solve_sqp(
            model,
            q0,
            m,
            weights,
            constraint_tol=solver.constraint_tol,
            step_tol=method.step_tol,
            max_steps=method.max_steps,
            chunk_frames=method.chunk_frames,
            max_step=method.max_step,
            newton_below=method.newton_below,
            moments=moments,
            multipliers=multipliers,
            active=active,
        )
    return batched(model, method, solver.constraint_tol, q0, lam0, m, weights)


def _frames_to_solve(model: Model, markers, q_init, frame_ok=None):
    """What :func:`solve_arrays` iterates on (``model`` and ``markers`` without gradients):
    ``(visible, m, weights, moments, q0, frame_ok, given)``: the visible markers, the markers
    and weights solved (NaN as weight 0), their moments, the start of every frame (``q_init``
    where it gives one, else the marker-based guess), the frames whose pose the markers
    determine, and those ``q_init`` starts (None without it). Given ``frame_ok`` (with a
    ``q_init`` for every frame: :func:`start_arrays`), the marker-based guess is not made.
    Frames whose pose cannot be determined are solved on a harmless stand-in (the first
    determined frame) and reported as TOO_FEW_MARKERS, so that no NaN enters the batched solve."""
    F = markers.shape[0]
    visible = jnp.all(jnp.isfinite(markers), axis=-1)
    weights = jnp.where(visible, model.marker_weights[None, :], 0.0)
    weights = jnp.where(weights > 0, weights, 0.0)
    m = jnp.where(visible[..., None], markers, 0.0)
    check_segments_have_markers(model)
    moments = marker_moments(model, m, weights)
    if frame_ok is not None:  # every frame started by the caller, who knows the frames solved
        q0, given = jax.lax.stop_gradient(q_init), jnp.ones(F, bool)
        frame_ok = jax.lax.stop_gradient(frame_ok)
    else:
        q0, determined = initial_pose(model, moments)
        frame_ok = jnp.all(determined, axis=-1)
        given = None  # the frames that q_init starts
        if q_init is not None:
            q_init = jax.lax.stop_gradient(q_init)
            given = jnp.all(jnp.isfinite(q_init), axis=(-1, -2))
            q0 = jnp.where(given[:, None, None], q_init, q0)
    q_stand_in = q0[jnp.argmax(frame_ok)]
    q0 = jnp.where(frame_ok[:, None, None], q0, q_stand_in)
    m_stand_in = _frame_markers(model, q_stand_in)
    m = jnp.where(frame_ok[:, None, None], m, m_stand_in)
    weights = jnp.where(frame_ok[:, None], weights, model.marker_weights[None, :])
    moments_stand_in = marker_moments(model, m_stand_in[None], model.marker_weights[None, :])
    moments = jax.tree_util.tree_map(
        lambda a, b: jnp.where(frame_ok.reshape((F,) + (1,) * (a.ndim - 1)), a, b), moments, moments_stand_in
    )  # the moments of the markers solved (stand-ins included), computed once
    return visible, m, weights, moments, q0, frame_ok, given


@eqx.filter_jit
def start_arrays(model: Model, solver: Solver, markers: Float[Array, "F M 3"]):
    """The start ``[F, S, 12]`` of every frame of a staged model (:func:`is_staged`): the
    marker-based guess moved by the spherical first stage, from which :func:`solve_arrays`
    iterates when it is given no ``q_init``; and the frames whose pose the markers determine
    (``[F]`` bool). :func:`solve_arrays` of these (``q_init`` and ``frame_ok``), with
    ``staged="never"``, is the same solve in two programs (:func:`gojax.solver.solve` compiles
    them side by side)."""
    model, markers = jax.lax.stop_gradient(model), jax.lax.stop_gradient(markers)
    _, m, weights, moments, q0, frame_ok, _ = _frames_to_solve(model, markers, None)
    return _spherical_start(model, solver, q0, m, weights, moments, frame_ok), frame_ok


@eqx.filter_jit
def solve_arrays(
    model: Model,
    solver: Solver,
    markers: Float[Array, "F M 3"],
    q_init: Float[Array, "F S 12"] | None,
    frame_ok: Bool[Array, " F"] | None = None,
) -> Solution:
    """Solve every frame of ``markers`` (metres, the model's order, NaN missing), from the
    marker-based guess (for a staged model, :func:`is_staged`, moved by the spherical first
    stage), with ``solver.method`` and then, in turn, each of ``solver.fallback`` on the frames not yet
    converged (each under ``lax.cond``: it runs only when some frame needs it).

    ``q_init`` (NaN rows: the marker-based guess, moved by the spherical first stage for a
    staged model) only starts the iterations of the frames it gives; with ``frame_ok`` (the
    frames whose pose the markers determine, as :func:`start_arrays` gives them with its
    starts), every frame starts from ``q_init`` and no marker-based guess is made. The returned
    ``q`` is differentiable in the model's constants and the markers, by implicit
    differentiation of each frame's KKT conditions (:func:`implicit_solution`).
    """
    if frame_ok is not None and q_init is None:
        raise InputError("solve_arrays: frame_ok comes with the starts it belongs to; give q_init too")
    differentiable, markers_diff = model, markers
    model, markers = jax.lax.stop_gradient(model), jax.lax.stop_gradient(markers)
    F = markers.shape[0]
    visible, m, weights, moments, q0, frame_ok, given = _frames_to_solve(model, markers, q_init, frame_ok)
    if is_staged(model, solver):
        if given is None:
            q0 = _spherical_start(model, solver, q0, m, weights, moments, frame_ok)
        else:  # the frames with markers that q_init does not start, when there are any
            q0 = jax.lax.cond(
                jnp.all(given | ~frame_ok),
                lambda q: q,
                lambda q: jnp.where(  # the frames q_init starts take no spherical step
                    given[:, None, None], q, _spherical_start(model, solver, q, m, weights, moments, frame_ok & ~given)
                ),
                q0,
            )
    lam0 = jnp.zeros((F, model.n_constraints), dtype=q0.dtype)

    out = _run_method(model, solver, solver.method, q0, lam0, m, weights, moments, active=frame_ok)
    fallback = jnp.zeros(F, dtype=bool)
    for method in solver.fallback:
        need = (out[2] != SUCCESS) & frame_ok
        fallback = fallback | need
        first = out
        out = jax.lax.cond(
            jnp.any(need),
            lambda _, method=method, first=first, need=need: take_where(
                need, first, _run_method(model, solver, method, q0, lam0, m, weights, moments)
            ),
            lambda _, first=first: first,
            None,
        )
    q, lam, code, steps = out

    ok = (code == SUCCESS) & frame_ok
    m_diff = jnp.where(visible[..., None], markers_diff, 0.0)
    x = jnp.concatenate(
        [jnp.where(ok[:, None, None], q, 0.0).reshape(F, -1), jnp.where(ok[:, None], lam, 0.0)], axis=-1
    )
    x = jax.vmap(lambda xf, mf, wf, okf: implicit_solution(_kkt_G, xf, (differentiable, mf, wf), okf))(
        x, m_diff, weights, ok
    )
    q = jnp.where(ok[:, None, None], x[:, : 12 * model.n_segments].reshape(q.shape), q)
    model = differentiable
    cres = constraint_violation(model, q)
    mres = jnp.linalg.norm(m_diff - jax.vmap(lambda qq: _frame_markers(model, qq))(q), axis=-1)
    code = jnp.where(frame_ok, code, TOO_FEW_MARKERS)
    q = jnp.where(frame_ok[:, None, None], q, jnp.nan)
    cres = jnp.where(frame_ok, cres, jnp.nan)
    mres = jnp.where(frame_ok[:, None] & visible, mres, jnp.nan)
    lam = jnp.where(frame_ok[:, None], lam, jnp.nan)
    steps = jnp.where(frame_ok, steps, 0)  # the stand-in's steps are no frame's
    return Solution(
        q=q,
        converged=code == SUCCESS,
        result=code.astype(jnp.int32),
        steps=steps.astype(jnp.int32),
        constraint_residual=cres,
        marker_residual=mres,
        multipliers=lam,
        used_fallback=fallback & frame_ok,
    )
