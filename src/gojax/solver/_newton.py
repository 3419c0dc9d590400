"""The per-frame methods, built on optimistix: Newton on the KKT conditions and the
augmented Lagrangian. Each solves one frame; :func:`batched` maps it over the frames."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..model._model import Model, _frame_constraints, _frame_markers
from ._results import NONFINITE, NOT_CONVERGED, SUCCESS
from ._settings import AugmentedLagrangian, KKTNewton

__all__ = ["kkt_residual", "kkt_frame", "al_frame", "batched"]


def _objective(model: Model, q, m, w):
    r = m - _frame_markers(model, q)
    return 0.5 * jnp.sum(w[:, None] * r**2)


def kkt_residual(
    model: Model, x: Float[Array, " N"], m: Float[Array, "M 3"], w: Float[Array, " M"]
) -> Float[Array, " N"]:
    """KKT conditions of one frame, ``[grad_q (f + lambda . Phi); Phi]``, with
    ``x = [q (12 S), lambda (C)]``, markers ``m`` (m) and weights ``w``."""
    S = model.n_segments
    nq = 12 * S
    q, lam = x[:nq].reshape(S, 12), x[nq:]

    def lagrangian(qf):
        qf = qf.reshape(S, 12)
        return _objective(model, qf, m, w) + jnp.dot(lam, _frame_constraints(model, qf))

    return jnp.concatenate([jax.grad(lagrangian)(q.reshape(-1)), _frame_constraints(model, q)])


def _code(ok, finite):
    return jnp.where(ok, SUCCESS, jnp.where(finite, NOT_CONVERGED, NONFINITE))


def kkt_frame(model: Model, method: KKTNewton, constraint_tol: float, q0, lam0, m, w):
    """One frame by :class:`optimistix.Newton` on :func:`kkt_residual`: ``(q, lam, code, steps)``."""
    import optimistix as optx  # on first use (a third of a second), as in _sqp

    S = model.n_segments
    nq = 12 * S
    x0 = jnp.concatenate([q0.reshape(-1), lam0])
    solver = optx.Newton(rtol=0.0, atol=method.stationarity_tol)
    sol = optx.root_find(lambda x, _: kkt_residual(model, x, m, w), solver, x0, max_steps=method.max_steps, throw=False)
    q, lam = sol.value[:nq].reshape(S, 12), sol.value[nq:]
    phi = _frame_constraints(model, q)
    finite = jnp.all(jnp.isfinite(sol.value))
    ok = (sol.result == optx.RESULTS.successful) & finite & (jnp.max(jnp.abs(phi)) <= constraint_tol)
    return q, lam, _code(ok, finite), sol.stats["num_steps"]


def al_frame(model: Model, method: AugmentedLagrangian, constraint_tol: float, q0, lam0, m, w):
    """One frame by the augmented Lagrangian around :class:`optimistix.GaussNewton`:
    ``(q, lam, code, steps)``."""
    import optimistix as optx  # on first use, as in _sqp

    S = model.n_segments
    sw = jnp.sqrt(w)[:, None]

    def residuals(qf, args):
        lam, mu = args
        q = qf.reshape(S, 12)
        r = sw * (m - _frame_markers(model, q))
        phi = _frame_constraints(model, q)
        return jnp.concatenate([r.reshape(-1), jnp.sqrt(mu) * (phi + lam / mu)])

    solver = optx.GaussNewton(rtol=method.rtol, atol=method.atol)

    def cond(state):
        q, lam, mu, k, steps, err = state
        return (k < method.outer_steps) & ((k == 0) | ((err > constraint_tol) & jnp.isfinite(err)))

    def body(state):
        q, lam, mu, k, steps, err = state
        sol = optx.least_squares(residuals, solver, q, args=(lam, mu), max_steps=method.inner_steps, throw=False)
        q = sol.value
        phi = _frame_constraints(model, q.reshape(S, 12))
        lam = lam + mu * phi
        mu = jnp.minimum(mu * method.penalty_growth, method.penalty_max)
        return q, lam, mu, k + 1, steps + sol.stats["num_steps"], jnp.max(jnp.abs(phi))

    dtype = q0.dtype
    init = (q0.reshape(-1), lam0, jnp.asarray(method.penalty, dtype), 0, 0, jnp.asarray(jnp.inf, dtype))
    q, lam, _, _, steps, err = jax.lax.while_loop(cond, body, init)
    finite = jnp.all(jnp.isfinite(q))
    return q.reshape(S, 12), lam, _code(finite & (err <= constraint_tol), finite), steps


def batched(model: Model, method: KKTNewton | AugmentedLagrangian, constraint_tol: float, q0, lam0, m, w):
    """Every frame by the per-frame ``method``, batched as ``method.batching`` says."""
    frame_fn = kkt_frame if isinstance(method, KKTNewton) else al_frame
    fn = lambda q0_, lam0_, m_, w_: frame_fn(model, method, constraint_tol, q0_, lam0_, m_, w_)  # noqa: E731
    if method.batching == "vmap":
        return jax.vmap(fn)(q0, lam0, m, w)
    if method.batching == "map":
        return jax.lax.map(lambda a: fn(*a), (q0, lam0, m, w), batch_size=method.map_batch_size)

    def step(carry, xs):  # scan: warm start every frame from the previous converged solution
        q_prev, lam_prev, ok_prev = carry
        q0_, lam0_, m_, w_ = xs
        out = fn(jnp.where(ok_prev, q_prev, q0_), jnp.where(ok_prev, lam_prev, lam0_), m_, w_)
        return (out[0], out[1], out[2] == SUCCESS), out

    _, out = jax.lax.scan(step, (q0[0], lam0[0], jnp.array(False)), (q0, lam0, m, w))
    return out
