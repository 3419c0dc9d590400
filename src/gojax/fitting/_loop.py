"""The optimiser loop of a fit: optimistix driven step by step inside one jitted loop.

The problem is a nonlinear least-squares problem whose Jacobian is exact and cheap
(forward mode through the implicit function of every frame's solve), so
:class:`optimistix.LevenbergMarquardt` (the default) converges in a few steps where a
quasi-Newton method on the scalar loss needs tens; :class:`optimistix.Dogleg` and
:class:`optimistix.BFGS` (on ``0.5 |r|^2``) are there for comparison. The loop calls the
optimiser's ``init``/``step``/``terminate`` under ``lax.while_loop``, records the loss after
every step and, through a host callback, prints a progress bar.
"""

from __future__ import annotations

import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from .._errors import InputError
from ._losses import FAIL_PENALTY_MM, n_data, residuals

__all__ = ["optimiser", "run", "evaluate", "loop"]


def optimiser(optimizer, rtol: float, atol: float):
    """The optimistix solver named by ``optimizer`` ("levenberg-marquardt", "dogleg", "bfgs"),
    or ``optimizer`` itself when it is an optimistix least-squares solver or minimiser."""
    if isinstance(optimizer, (optx.AbstractLeastSquaresSolver, optx.AbstractMinimiser)):
        return optimizer
    name = str(optimizer).lower().replace("_", "-")
    if name in ("lm", "levenberg-marquardt"):
        return optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    if name == "dogleg":
        return optx.Dogleg(rtol=rtol, atol=atol)
    if name == "bfgs":
        return optx.BFGS(rtol=rtol, atol=atol)
    raise InputError(
        f"unknown optimizer {optimizer!r}: 'levenberg-marquardt' (default), 'dogleg', 'bfgs', or an optimistix solver"
    )


class _Clock:
    start = 0.0


def _progress(show, k, n, loss, data, reg, failed, accepted):
    if not bool(show):
        return
    k, n = int(k), int(n)
    if k == 0:
        _Clock.start = time.perf_counter()
    width = 24
    done = int(round(width * (k + 1) / max(n, 1)))
    bar = "#" * done + "-" * (width - done)
    extra = f" ({int(failed)} frames failing)" if int(failed) else ""
    print(
        f"fit_mechanism [{bar}] {k + 1:3d}/{n} loss {float(loss):.6e} (data {float(data):.4e}, reg {float(reg):.3e})"
        f"{' ' if bool(accepted) else ' rejected'}{extra} {time.perf_counter() - _Clock.start:6.1f} s",
        file=sys.stdout,
        flush=True,
    )


def _evaluate(y, prob):
    """Diagnostics at ``y`` and the Jacobian of the data residuals there (the Gauss-Newton
    Hessian and the identifiability use it)."""
    nd = n_data(prob)
    _, lin, aux = jax.linearize(lambda z: residuals(z, prob), y, has_aux=True)
    return aux, jax.vmap(lin, out_axes=1)(jnp.eye(y.shape[0], dtype=y.dtype))[:nd]


evaluate = eqx.filter_jit(_evaluate)


def _loop(solver, fn, p0, prob, steps: int, progress):
    """``solver.init`` then ``solver.step`` / ``terminate`` under ``lax.while_loop`` until done
    or ``steps``: ``(p, n_steps, converged, history)``."""
    nd = n_data(prob)
    n_pen = int(prob.use.shape[0])
    least_squares = isinstance(solver, optx.AbstractLeastSquaresSolver)
    f_struct, aux_struct = eqx.filter_eval_shape(fn, p0, prob)
    options = {}
    state = solver.init(fn, p0, prob, options, f_struct, aux_struct, frozenset())
    # the solver state holds non-array parts (a Jacobian operator's jaxpr) that stay the same
    # from step to step: carry the arrays, close over the rest (as optimistix does)
    dyn_state, static_state = eqx.partition(state, eqx.is_array)
    counts_accepted = hasattr(state, "num_accepted_steps")

    def cond(carry):
        k, _, _, done, _ = carry
        return (k < steps) & ~done

    def body(carry):
        k, y, dyn, _, hist = carry
        state = eqx.combine(dyn, static_state)
        n_acc = state.num_accepted_steps if counts_accepted else k
        y, state, _ = solver.step(fn, y, prob, options, state, frozenset())
        done, _ = solver.terminate(fn, y, prob, options, state, frozenset())
        r = state.f_info.residual if least_squares else residuals(y, prob)[0]
        data = jnp.sum(r[:nd] ** 2)
        pen = jnp.sum(r[nd : nd + n_pen] ** 2)
        reg = jnp.sum(r[nd + n_pen :] ** 2)
        loss = data + pen + reg
        failed = jnp.round(pen / (FAIL_PENALTY_MM**2) * jnp.maximum(jnp.sum(prob.use), 1))
        accepted = ((state.num_accepted_steps > n_acc) if counts_accepted else jnp.array(True)) | (k == 0)
        hist = {
            "loss": hist["loss"].at[k].set(loss),
            "data": hist["data"].at[k].set(data),
            "reg": hist["reg"].at[k].set(reg),
            "accepted": hist["accepted"].at[k].set(accepted),
        }
        jax.debug.callback(_progress, progress, k, steps, loss, data, reg, failed, accepted, ordered=True)
        dyn, _ = eqx.partition(state, eqx.is_array)
        return k + 1, y, dyn, done, hist

    nan = jnp.full(steps, jnp.nan)
    hist0 = {"loss": nan, "data": nan, "reg": nan, "accepted": jnp.zeros(steps, bool)}
    k, y, _, done, hist = jax.lax.while_loop(cond, body, (0, p0, dyn_state, jnp.array(False), hist0))
    return y, k, done, hist


loop = eqx.filter_jit(_loop)


def run(solver, fn, p0, prob, steps: int, progress):
    """Optimise: ``solver.init`` then ``solver.step`` / ``terminate`` until done or ``steps``.

    Returns ``(p, n_steps, converged, history, J, diagnostics at p0, diagnostics at p, use)``:
    ``J`` is the Jacobian of the data residuals at ``p`` and ``use`` the frames (path poses)
    solvable with the starting constants, the only ones in the loss.

    Two compiled programs, each holding one copy of the whole-trial solve (which is what takes
    long to compile): the optimiser's loop, and :func:`evaluate`, which finds the frames
    solvable at the start and gives the diagnostics and the Jacobian at the start and at the
    optimum (three calls of one program).
    """
    start, _ = evaluate(p0, prob)
    prob = eqx.tree_at(lambda pr: pr.use, prob, prob.use & start["converged"])
    y, k, done, hist = loop(solver, fn, p0, prob, steps, progress)
    first, _ = evaluate(p0, prob)
    last, J = evaluate(y, prob)
    return y, k, done, hist, J, first, last, prob.use
