"""Whole-trial multibody kinematics optimisation.

For every frame, minimise ``f(Q) = 1/2 sum_j w_j |r_Mj - N(n_j) Q_seg(j)|^2`` subject
to ``Phi(Q) = 0`` (rigid-body and joint constraints). All frames of a trial are solved
together in one jitted call. Two methods, both built on optimistix:

``"kkt"``
    Newton's method on the KKT conditions ``[grad f + K^T lambda; Phi] = 0``
    (Dumas's scheme), through :func:`optimistix.root_find` with :class:`optimistix.Newton`.
    Quadratic convergence; needs a non-singular KKT matrix.
``"al"``
    Augmented Lagrangian: an outer loop on the multipliers (``lambda <- lambda + mu Phi``,
    ``mu`` growing) around :func:`optimistix.least_squares` with
    :class:`optimistix.GaussNewton` on ``[sqrt(w) (r_M - N Q); sqrt(mu) (Phi + lambda/mu)]``.
    Survives redundant constraints, where the KKT matrix is singular.
``"sqp"``
    Gauss-Newton sequential quadratic programming on the rigid-segment manifold, all
    frames in lock-step with a block-structured linear solve (:mod:`gojax.sqp`). The
    fastest by an order of magnitude; converges linearly, to the same point.
``"auto"`` (default)
    ``"sqp"``, then for the frames it did not converge on, KKT and, where KKT fails too
    (a singular KKT matrix, a poor start), the augmented Lagrangian. Called with concrete
    arrays, :func:`solve` runs (and compiles) the fallback only when some frame needs it.

Every Jacobian and Hessian comes from autodiff. Per-frame outcomes are reported as
result codes (see :data:`RESULT_NAMES`), never by an exception inside jit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .initial import check_segments_have_markers, initial_pose
from .moments import marker_moments
from .model import Model, _frame_constraints, _frame_markers
from .sqp import solve_sqp
from .trial import Trial, as_marker_array

__all__ = [
    "SolverSettings",
    "Solution",
    "solve",
    "RESULT_NAMES",
    "SUCCESS",
    "NOT_CONVERGED",
    "NONFINITE",
    "TOO_FEW_MARKERS",
]

SUCCESS, NOT_CONVERGED, NONFINITE, TOO_FEW_MARKERS = 0, 1, 2, 3
#: Meaning of the per-frame result codes of :class:`Solution`.
RESULT_NAMES = {
    SUCCESS: "converged",
    NOT_CONVERGED: "not converged within the step limit (constraint or stationarity tolerance not met)",
    NONFINITE: "non-finite iterate (singular system or divergence)",
    TOO_FEW_MARKERS: "a segment had fewer than 3 non-collinear visible markers in this frame (q is NaN)",
}

METHODS = ("auto", "sqp", "kkt", "al")
# "kkt+al": KKT, then the augmented Lagrangian where it failed (the fallback of "auto")
_INTERNAL_METHODS = ("kkt+al",)
BATCHINGS = ("vmap", "map", "scan")


class SolverSettings(eqx.Module):
    """Settings of :func:`solve` (all static: changing one recompiles).

    Attributes:
        method: "auto", "sqp", "kkt" or "al" (see the module docstring).
        batching: how frames are batched: "vmap" (all frames in lock-step),
            "map" (``lax.map``, one frame after another, or ``map_batch_size`` at a time),
            "scan" (``lax.scan``, each frame warm-started from the previous solution).
        constraint_tol: a frame converged when ``max |Phi| <=`` this (mixed units:
            m, m^2, unitless; see ``Model.constraint_names``).
        stationarity_tol: absolute tolerance of the KKT residual (Newton's stop rule).
        max_steps: Newton steps on the KKT conditions.
        sqp_step_tol: ``"sqp"`` stops a frame when its last step moved no segment by
            more than this (metres and radians); the error left in ``q`` is about 1/50
            of it, and the frame converged only if then ``max |Phi| <= constraint_tol``.
        sqp_max_steps: iterations of ``"sqp"``.
        sqp_max_step: the longest step of ``"sqp"``: a segment rotates by at most this
            (rad) and moves by at most this (m) per iteration.
        sqp_chunk_frames: ``"sqp"`` solves longer trials this many frames at a time
            (the fastest size on a CPU; None: all at once).
        al_outer_steps: multiplier updates of the augmented Lagrangian.
        al_inner_steps: Gauss-Newton steps per augmented-Lagrangian subproblem.
        al_penalty, al_penalty_growth, al_penalty_max: the penalty ``mu`` schedule.
        al_rtol, al_atol: Gauss-Newton tolerances of each subproblem (optimistix's
            Cauchy criterion on the step and the change of the objective).
        map_batch_size: frames per chunk with batching="map" (None: one at a time).
    """

    method: str = eqx.field(static=True, default="auto")
    batching: str = eqx.field(static=True, default="map")
    constraint_tol: float = eqx.field(static=True, default=1e-10)
    stationarity_tol: float = eqx.field(static=True, default=1e-12)
    max_steps: int = eqx.field(static=True, default=50)
    sqp_step_tol: float = eqx.field(static=True, default=1e-7)
    sqp_max_steps: int = eqx.field(static=True, default=30)
    sqp_max_step: float = eqx.field(static=True, default=0.05)
    sqp_chunk_frames: int | None = eqx.field(static=True, default=1024)
    al_outer_steps: int = eqx.field(static=True, default=30)
    al_inner_steps: int = eqx.field(static=True, default=50)
    al_penalty: float = eqx.field(static=True, default=1e6)
    al_penalty_growth: float = eqx.field(static=True, default=10.0)
    al_penalty_max: float = eqx.field(static=True, default=1e10)
    al_rtol: float = eqx.field(static=True, default=1e-8)
    al_atol: float = eqx.field(static=True, default=1e-12)
    map_batch_size: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if self.method not in METHODS + _INTERNAL_METHODS:
            raise ValueError(f"unknown method {self.method!r}; choose one of {METHODS}")
        if self.batching not in BATCHINGS:
            raise ValueError(f"unknown batching {self.batching!r}; choose one of {BATCHINGS}")


class Solution(eqx.Module):
    """Result of :func:`solve` for a trial of ``F`` frames.

    Attributes:
        q: ``[F, S, 12]`` natural coordinates (metres / unitless); NaN where
            ``result == TOO_FEW_MARKERS``.
        converged: ``[F]`` bool, ``result == SUCCESS``.
        result: ``[F]`` int result code (:data:`RESULT_NAMES`).
        steps: ``[F]`` Newton or Gauss-Newton steps taken.
        constraint_residual: ``[F]`` max ``|Phi|`` over all constraints.
        marker_residual: ``[F, M]`` measured-to-model distance (metres), NaN where missing.
        multipliers: ``[F, C]`` Lagrange multipliers of the constraints.
        used_fallback: ``[F]`` bool, frames solved by the augmented Lagrangian after KKT failed.
    """

    q: Float[Array, "F S 12"]
    converged: Bool[Array, " F"]
    result: Int[Array, " F"]
    steps: Int[Array, " F"]
    constraint_residual: Float[Array, " F"]
    marker_residual: Float[Array, "F M"]
    multipliers: Float[Array, "F C"]
    used_fallback: Bool[Array, " F"]

    @property
    def n_frames(self) -> int:
        return int(self.q.shape[0])

    def report(self) -> str:
        """A one-paragraph human summary of the outcome of every frame."""
        res = np.asarray(self.result)
        lines = [f"{self.n_frames} frames: {int(np.sum(res == SUCCESS))} converged"]
        for code, name in RESULT_NAMES.items():
            if code == SUCCESS:
                continue
            frames = np.flatnonzero(res == code)
            if frames.size:
                shown = ", ".join(map(str, frames[:10])) + (" ..." if frames.size > 10 else "")
                lines.append(f"{frames.size} frames {name}: {shown}")
        cr = np.asarray(self.constraint_residual)
        if np.any(np.isfinite(cr)):
            lines.append(f"max constraint residual {np.nanmax(cr):.2e}")
        mr = np.asarray(self.marker_residual)
        if np.any(np.isfinite(mr)):
            lines.append(f"marker RMS {1e3 * np.sqrt(np.nanmean(mr**2)):.2f} mm")
        return "; ".join(lines)


# --------------------------------------------------------------------------- frame solvers


def _objective(model: Model, q, m, w):
    r = m - _frame_markers(model, q)
    return 0.5 * jnp.sum(w[:, None] * r**2)


def _kkt_residual(model: Model, x, m, w):
    """KKT conditions of one frame, ``[grad_q (f + lambda . Phi); Phi]``, with
    ``x = [q (12 S), lambda (C)]``."""
    S = model.n_segments
    nq = 12 * S
    q, lam = x[:nq].reshape(S, 12), x[nq:]

    def lagrangian(qf):
        qf = qf.reshape(S, 12)
        return _objective(model, qf, m, w) + jnp.dot(lam, _frame_constraints(model, qf))

    return jnp.concatenate([jax.grad(lagrangian)(q.reshape(-1)), _frame_constraints(model, q)])


def _kkt_frame(model: Model, settings: SolverSettings, q0, lam0, m, w):
    S = model.n_segments
    nq = 12 * S

    def kkt(x, args):
        return _kkt_residual(model, x, m, w)

    x0 = jnp.concatenate([q0.reshape(-1), lam0])
    solver = optx.Newton(rtol=0.0, atol=settings.stationarity_tol)
    sol = optx.root_find(kkt, solver, x0, max_steps=settings.max_steps, throw=False)
    q, lam = sol.value[:nq].reshape(S, 12), sol.value[nq:]
    phi = _frame_constraints(model, q)
    finite = jnp.all(jnp.isfinite(sol.value))
    ok = (sol.result == optx.RESULTS.successful) & finite & (jnp.max(jnp.abs(phi)) <= settings.constraint_tol)
    code = jnp.where(ok, SUCCESS, jnp.where(finite, NOT_CONVERGED, NONFINITE))
    return q, lam, code, sol.stats["num_steps"]


def _al_frame(model: Model, settings: SolverSettings, q0, lam0, m, w):
    S = model.n_segments
    sw = jnp.sqrt(w)[:, None]

    def residuals(qf, args):
        lam, mu = args
        q = qf.reshape(S, 12)
        r = sw * (m - _frame_markers(model, q))
        phi = _frame_constraints(model, q)
        return jnp.concatenate([r.reshape(-1), jnp.sqrt(mu) * (phi + lam / mu)])

    solver = optx.GaussNewton(rtol=settings.al_rtol, atol=settings.al_atol)

    def cond(state):
        q, lam, mu, k, steps, err, inner_ok = state
        return (k < settings.al_outer_steps) & ((k == 0) | ((err > settings.constraint_tol) & jnp.isfinite(err)))

    def body(state):
        q, lam, mu, k, steps, err, inner_ok = state
        sol = optx.least_squares(
            residuals, solver, q, args=(lam, mu), max_steps=settings.al_inner_steps, throw=False
        )
        q = sol.value
        phi = _frame_constraints(model, q.reshape(S, 12))
        lam = lam + mu * phi
        mu = jnp.minimum(mu * settings.al_penalty_growth, settings.al_penalty_max)
        err = jnp.max(jnp.abs(phi))
        return q, lam, mu, k + 1, steps + sol.stats["num_steps"], err, sol.result == optx.RESULTS.successful

    dtype = q0.dtype
    init = (q0.reshape(-1), lam0, jnp.asarray(settings.al_penalty, dtype), 0, 0, jnp.asarray(jnp.inf, dtype), True)
    q, lam, _, _, steps, err, _ = jax.lax.while_loop(cond, body, init)
    finite = jnp.all(jnp.isfinite(q))
    ok = finite & (err <= settings.constraint_tol)
    code = jnp.where(ok, SUCCESS, jnp.where(finite, NOT_CONVERGED, NONFINITE))
    return q.reshape(S, 12), lam, code, steps


def _frame_method(name):
    return {"kkt": _kkt_frame, "al": _al_frame}[name]


def _batched(frame_fn, model, settings, q0, lam0, m, w):
    """Apply ``frame_fn`` to every frame with the chosen batching strategy."""
    fn = lambda q0_, lam0_, m_, w_: frame_fn(model, settings, q0_, lam0_, m_, w_)  # noqa: E731
    if settings.batching == "vmap":
        return jax.vmap(fn)(q0, lam0, m, w)
    if settings.batching == "map":
        return jax.lax.map(lambda a: fn(*a), (q0, lam0, m, w), batch_size=settings.map_batch_size)

    # scan: warm start every frame from the previous converged solution
    def step(carry, xs):
        q_prev, lam_prev, ok_prev = carry
        q0_, lam0_, m_, w_ = xs
        q_init = jnp.where(ok_prev, q_prev, q0_)
        lam_init = jnp.where(ok_prev, lam_prev, lam0_)
        out = fn(q_init, lam_init, m_, w_)
        return (out[0], out[1], out[2] == SUCCESS), out

    init = (q0[0], lam0[0], jnp.array(False))
    _, out = jax.lax.scan(step, init, (q0, lam0, m, w))
    return out


# --------------------------------------------------------------------------- implicit differentiation


@jax.custom_vjp
def _implicit_q(model: Model, m, w, q, lam, ok):
    """The solved ``q`` as a differentiable function of the model's constants and the
    markers, by implicit differentiation of the KKT conditions (the solver's iterations
    are not unrolled). Frames with ``ok == False`` get no gradient."""
    return q


def _implicit_fwd(model, m, w, q, lam, ok):
    return q, (model, m, w, q, lam, ok)


def _implicit_bwd(res, q_bar):
    model, m, w, q, lam, ok = res
    F, S = q.shape[0], model.n_segments
    x = jnp.concatenate([q.reshape(F, -1), lam], axis=-1)
    x = jnp.where(ok[:, None], x, 0.0)
    rhs = jnp.concatenate([q_bar.reshape(F, -1), jnp.zeros_like(lam)], axis=-1)
    rhs = jnp.where(ok[:, None], rhs, 0.0)

    def adjoint(xf, mf, wf, rf):
        A = jax.jacfwd(lambda xx: _kkt_residual(model, xx, mf, wf))(xf)  # symmetric KKT matrix
        return jnp.linalg.solve(A.T, rf)

    v = jax.vmap(adjoint)(x, m, w, rhs)
    v = jnp.where(ok[:, None] & jnp.all(jnp.isfinite(v), axis=-1, keepdims=True), v, 0.0)
    _, vjp = jax.vjp(lambda mo, mm, ww: jax.vmap(lambda xf, a, b: _kkt_residual(mo, xf, a, b))(x, mm, ww), model, m, w)
    model_bar, m_bar, w_bar = vjp(-v)
    zeros = lambda a: jnp.zeros_like(a)  # noqa: E731
    return model_bar, m_bar, w_bar, zeros(q), zeros(lam), None


_implicit_q.defvjp(_implicit_fwd, _implicit_bwd)


def _take_where(need, first, second):
    """Per frame, the second solver's ``(q, lam, code, steps)`` where ``need``, else the
    first's; steps add up."""
    (q, lam, code, steps), (q2, lam2, code2, steps2) = first, second
    return (
        jnp.where(need[:, None, None], q2, q),
        jnp.where(need[:, None], lam2, lam),
        jnp.where(need, code2, code),
        jnp.where(need, steps + steps2, steps),
    )


def _kkt_then_al(model, settings, q0, lam0, m, weights, frame_ok):
    q, lam, code, steps = _batched(_kkt_frame, model, settings, q0, lam0, m, weights)
    need = (code != SUCCESS) & frame_ok

    def run_al(_):
        return _take_where(need, (q, lam, code, steps), _batched(_al_frame, model, settings, q0, lam0, m, weights))

    return jax.lax.cond(jnp.any(need), run_al, lambda _: (q, lam, code, steps), None) + (need,)


@eqx.filter_jit
def _solve_arrays(model: Model, settings: SolverSettings, markers, q_init):
    differentiable = model
    model = jax.lax.stop_gradient(model)
    markers_diff = markers
    markers = jax.lax.stop_gradient(markers)
    F = markers.shape[0]
    visible = jnp.all(jnp.isfinite(markers), axis=-1)
    weights = jnp.where(visible, model.marker_weights[None, :], 0.0)
    weights = jnp.where(weights > 0, weights, 0.0)
    m = jnp.where(visible[..., None], markers, 0.0)
    check_segments_have_markers(model)
    moments = marker_moments(model, m, weights)
    q0, determined = initial_pose(model, moments)
    frame_ok = jnp.all(determined, axis=-1)
    if q_init is not None:
        q0 = jnp.where(jnp.all(jnp.isfinite(q_init), axis=(-1, -2))[:, None, None], q_init, q0)
    # Frames whose pose cannot be determined are solved on a harmless stand-in and
    # reported as TOO_FEW_MARKERS, so that no NaN enters the batched solve.
    q_stand_in = q0[jnp.argmax(frame_ok)]
    q0 = jnp.where(frame_ok[:, None, None], q0, q_stand_in)
    m_stand_in = _frame_markers(model, q_stand_in)
    m = jnp.where(frame_ok[:, None, None], m, m_stand_in)
    weights = jnp.where(frame_ok[:, None], weights, model.marker_weights[None, :])
    moments_stand_in = marker_moments(model, m_stand_in[None], model.marker_weights[None, :])
    moments = jax.tree_util.tree_map(
        lambda a, b: jnp.where(frame_ok.reshape((F,) + (1,) * (a.ndim - 1)), a, b), moments, moments_stand_in
    )  # the moments of the markers solved (stand-ins included), computed once
    lam0 = jnp.zeros((F, model.n_constraints), dtype=q0.dtype)

    fallback = jnp.zeros(F, dtype=bool)
    if settings.method == "al":
        q, lam, code, steps = _batched(_al_frame, model, settings, q0, lam0, m, weights)
    elif settings.method == "kkt":
        q, lam, code, steps = _batched(_kkt_frame, model, settings, q0, lam0, m, weights)
    elif settings.method in ("sqp", "auto"):
        q, lam, code, steps = solve_sqp(
            model, q0, m, weights,
            constraint_tol=settings.constraint_tol, step_tol=settings.sqp_step_tol, max_steps=settings.sqp_max_steps,
            chunk_frames=settings.sqp_chunk_frames, max_step=settings.sqp_max_step, moments=moments,
        )
    else:  # "kkt+al": KKT, then the augmented Lagrangian where KKT failed
        q, lam, code, steps, fallback = _kkt_then_al(model, settings, q0, lam0, m, weights, frame_ok)
    if settings.method == "auto":
        need = (code != SUCCESS) & frame_ok

        def run_fallback(_):
            return _take_where(need, (q, lam, code, steps), _kkt_then_al(model, settings, q0, lam0, m, weights, frame_ok)[:4])

        q, lam, code, steps = jax.lax.cond(jnp.any(need), run_fallback, lambda _: (q, lam, code, steps), None)
        fallback = need

    ok = (code == SUCCESS) & frame_ok
    m_diff = jnp.where(visible[..., None], markers_diff, 0.0)
    q = _implicit_q(differentiable, m_diff, weights, q, lam, ok)
    model = differentiable
    phi = jax.vmap(lambda qq: _frame_constraints(model, qq))(q)
    cres = jnp.max(jnp.abs(phi), axis=-1)
    mres = jnp.linalg.norm(m_diff - jax.vmap(lambda qq: _frame_markers(model, qq))(q), axis=-1)
    code = jnp.where(frame_ok, code, TOO_FEW_MARKERS)
    nan = jnp.nan
    q = jnp.where(frame_ok[:, None, None], q, nan)
    cres = jnp.where(frame_ok, cres, nan)
    mres = jnp.where(frame_ok[:, None] & visible, mres, nan)
    return Solution(
        q=q,
        converged=code == SUCCESS,
        result=code.astype(jnp.int32),
        steps=steps.astype(jnp.int32),
        constraint_residual=cres,
        marker_residual=mres,
        multipliers=lam,
        used_fallback=fallback,
    )


def solve(
    model: Model,
    trial: Trial | Any,
    settings: SolverSettings | None = None,
    *,
    method: str | None = None,
    batching: str | None = None,
    q_init=None,
) -> Solution:
    """Solve the multibody kinematics optimisation of every frame of a trial.

    Args:
        model: the kinematic model.
        trial: a :class:`~gojax.Trial` (markers matched to the model by label) or a
            marker array ``[F, M, 3]`` in metres, in the model's marker order, NaN
            where a marker is missing (that marker gets weight 0 in that frame).
        settings: solver settings; ``method`` and ``batching`` override theirs.
        q_init: optional ``[F, S, 12]`` initial guess (frames with NaN fall back to
            the marker-based guess).

    Returns:
        A :class:`Solution`; check ``converged`` or ``result`` per frame.
    """
    settings = settings or SolverSettings()
    if method is not None or batching is not None:
        settings = _with(settings, **({"method": method} if method else {}), **({"batching": batching} if batching else {}))
    markers = as_marker_array(trial, model)
    if q_init is not None:
        q_init = jnp.asarray(q_init, dtype=float)
        if q_init.shape != (markers.shape[0], model.n_segments, 12):
            raise ValueError(f"q_init must have shape {(markers.shape[0], model.n_segments, 12)}, got {q_init.shape}")
    markers = jnp.asarray(markers)
    if settings.method != "auto" or _traced(model, markers, q_init):
        return _solve_arrays(model, settings, markers, q_init)
    # "auto" with concrete arrays: the fast path for every frame, then the KKT/AL
    # fallback compiled and run only for the frames that need it.
    fast = _solve_arrays(model, _with(settings, method="sqp"), markers, q_init)
    return _fallback_where_needed(model, settings, markers, q_init, fast)


def _fallback_where_needed(model, settings, markers, q_init, fast: Solution) -> Solution:
    """Re-solve with KKT/AL the frames the fast path did not converge on (not those with
    too few markers), and merge them into ``fast``."""
    res = np.asarray(fast.result)
    need = np.flatnonzero((res != SUCCESS) & (res != TOO_FEW_MARKERS))
    if need.size == 0:
        return fast
    return _merge_fallback(model, settings, markers, q_init, fast, need)


def _traced(*trees) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


def _with(settings: SolverSettings, **changes) -> SolverSettings:
    return SolverSettings(**{**_settings_dict(settings), **changes})


def _bucket(n: int) -> int:
    """Fallback batches are padded to a power of two (at least 8), so that a trial's
    failing frames reuse a handful of compiled sizes."""
    return max(8, 1 << (int(n) - 1).bit_length())


def _merge_fallback(model, settings, markers, q_init, fast: Solution, need: np.ndarray) -> Solution:
    pad = np.concatenate([need, np.full(_bucket(need.size) - need.size, need[0])])
    sub_init = None if q_init is None else q_init[pad]
    slow = _solve_arrays(model, _with(settings, method="kkt+al"), markers[pad], sub_init)
    k = need.size
    idx = jnp.asarray(need)

    def put(a, b):
        return a.at[idx].set(b[:k])

    steps = put(fast.steps, fast.steps[idx] + slow.steps[:k])
    return Solution(
        q=put(fast.q, slow.q),
        converged=put(fast.converged, slow.converged),
        result=put(fast.result, slow.result),
        steps=steps,
        constraint_residual=put(fast.constraint_residual, slow.constraint_residual),
        marker_residual=put(fast.marker_residual, slow.marker_residual),
        multipliers=put(fast.multipliers, slow.multipliers),
        used_fallback=fast.used_fallback.at[idx].set(True),
    )


def _settings_dict(settings: SolverSettings) -> dict:
    import dataclasses

    return {f.name: getattr(settings, f.name) for f in dataclasses.fields(settings)}


@dataclass
class Timing:
    """Wall-clock timing of a solve: first call (compile + solve) and a repeated call."""

    compile_seconds: float
    solve_seconds: float


def timed_solve(model: Model, trial, settings: SolverSettings | None = None, repeats: int = 3):
    """Solve twice and return ``(solution, Timing)``: compile time is first-call minus
    steady-state; solve time is the best of ``repeats`` calls after compilation."""
    t0 = time.perf_counter()
    sol = solve(model, trial, settings)
    jax.block_until_ready(sol.q)
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        sol = solve(model, trial, settings)
        jax.block_until_ready(sol.q)
        best = min(best, time.perf_counter() - t0)
    return sol, Timing(compile_seconds=max(first - best, 0.0), solve_seconds=best)
