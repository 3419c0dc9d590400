"""Which array library a geometry function computes with: numpy on the host, JAX in JAX.

Every geometry function is written once, on the array API that numpy and ``jax.numpy``
share, and computes with :func:`namespace` of its arguments. Under ``jax.jit``, ``grad`` or
``vmap`` (or given any JAX array) it is ``jax.numpy``, so the function traces into the
program as before. Given only numpy arrays and Python numbers (a model built from a static
trial, joint angles of a solved trial) it is numpy: JAX would run such code one operation at
a time, compiling a small program for each operation and shape on first use (seconds over a
command), where numpy computes the same formulas in microseconds.
"""

from __future__ import annotations

from types import ModuleType

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["namespace", "host_float"]


def namespace(*arrays) -> ModuleType:
    """``jax.numpy`` when any of ``arrays`` is a JAX array (tracers included), else ``numpy``."""
    for x in arrays:
        if isinstance(x, jax.Array):
            return jnp
    return np


def host_float(x):
    """``x`` to compute with on the host: a concrete value (a JAX array included) as a float64
    numpy array; a tracer (inside ``jax.jit``, ``grad``, ``vmap``) stays as it is."""
    if isinstance(x, jax.core.Tracer):
        return x
    return np.asarray(x, dtype=np.float64)
