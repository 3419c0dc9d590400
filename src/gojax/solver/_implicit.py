"""Implicit differentiation: the one rule by which a solved quantity becomes differentiable.

For ``x`` solving ``G(x, theta) = 0`` (found by any means, its iterations never
unrolled), ``dx = -G_x^{-1} G_theta dtheta``. :func:`implicit_solution` is a
``jax.custom_jvp`` rule: forward mode directly and, being linear in ``dtheta``, reverse
mode by JAX's transposition. :func:`gojax.solve` passes each frame's ``[q, lambda]``
through it on the frame's KKT conditions; mechanism fitting passes passive-path poses
through it on their closure equations.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["implicit_solution"]


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def implicit_solution(residual, x, theta, mask):
    """``x`` (a root of ``residual(x, theta) = 0``) as a differentiable function of ``theta``.

    Args:
        residual: ``residual(x, theta) -> [n]`` with ``x [n]`` (a hashable callable).
        x: the root.
        theta: a pytree of the quantities to differentiate by.
        mask: bool scalar; False gives a zero derivative (a root that was not found).

    Use under ``jax.vmap`` for many independent roots.
    """
    return x


@implicit_solution.defjvp
def _implicit_solution_jvp(residual, primals, tangents):
    x, theta, mask = primals
    _, dtheta, _ = tangents
    A = jax.jacfwd(residual, argnums=0)(x, theta)
    ok = mask & jnp.all(jnp.isfinite(A))
    A = jnp.where(ok, A, jnp.eye(A.shape[0], dtype=A.dtype))
    _, dG = jax.jvp(lambda th: residual(x, th), (theta,), (dtheta,))
    dx = -jnp.linalg.solve(A, jnp.where(ok, dG, 0.0))
    return x, jnp.where(ok, dx, 0.0)
