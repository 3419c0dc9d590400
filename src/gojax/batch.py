"""Many trials in one call, with frames sharded over the available devices.

:func:`solve_many` is :func:`gojax.solve` for a study: a list of trials of one subject (one
:class:`~gojax.Model`), or of several subjects whose models share one structure (same
joints, marker set and segment count; different constants). All frames are solved in one
compiled call of the fast path (:mod:`gojax.sqp`), laid out along one frame axis that is
split over the devices (:func:`jax.devices`: the CPU, or every GPU) with
:class:`jax.sharding.NamedSharding`. Each frame's iterations do not depend on the other
frames, so the sharded result equals the single-device one (``tests/test_batch.py``
checks it on two CPU devices). Frames the fast path does not converge on are re-solved
by the KKT/augmented-Lagrangian fallback, as in :func:`gojax.solve`.

On a CPU, JAX exposes one device; ``XLA_FLAGS=--xla_force_host_platform_device_count=N``
(set before JAX starts) splits it into N, one per core.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .model import Model
from .solver import Solution, SolverSettings, _fallback_where_needed, _solve_arrays, _with
from .trial import as_marker_array

__all__ = ["solve_many", "frame_sharding"]


def frame_sharding(devices=None) -> NamedSharding:
    """Sharding of an array's leading (frame) axis over ``devices`` (default: all)."""
    devices = list(jax.devices() if devices is None else devices)
    return NamedSharding(Mesh(np.asarray(devices), ("frames",)), PartitionSpec("frames"))


def _stack_models(models: Sequence[Model]) -> Model:
    arrays = [eqx.filter(m, eqx.is_array) for m in models]
    statics = [eqx.filter(m, eqx.is_array, inverse=True) for m in models]
    s0 = jax.tree_util.tree_structure(arrays[0])
    for k, (a, st) in enumerate(zip(arrays, statics)):
        if jax.tree_util.tree_structure(a) != s0 or not eqx.tree_equal(st, statics[0]):
            raise ValueError(
                f"model {k} differs in structure from model 0 (joints, markers or labels); "
                "solve_many stacks models of one structure only: solve the others in another call"
            )
        shapes = [x.shape for x in jax.tree_util.tree_leaves(a)]
        if shapes != [x.shape for x in jax.tree_util.tree_leaves(arrays[0])]:
            raise ValueError(f"model {k} has constants of other shapes than model 0")
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *arrays)
    return eqx.combine(stacked, statics[0])


def solve_many(
    models: Model | Sequence[Model],
    trials: Sequence,
    settings: SolverSettings | None = None,
    *,
    devices=None,
) -> list[Solution]:
    """Solve many trials in one compiled call; returns one :class:`Solution` per trial.

    Args:
        models: one model for every trial, or one model per trial (same structure).
        trials: :class:`~gojax.Trial` objects or marker arrays ``[F_k, M, 3]`` (metres).
        settings: as for :func:`gojax.solve`; ``method`` "auto" (default) runs the fast
            path on every frame and the fallback where it is needed; "sqp" only the fast path.
        devices: devices to shard the frames over (default: :func:`jax.devices`).
    """
    settings = settings or SolverSettings()
    if settings.method not in ("auto", "sqp"):
        raise ValueError(f"solve_many runs the fast path (method 'auto' or 'sqp'), got {settings.method!r}")
    trials = list(trials)
    if not trials:
        return []
    per_trial = not isinstance(models, Model)
    model_list = list(models) if per_trial else [models] * len(trials)
    if len(model_list) != len(trials):
        raise ValueError(f"{len(model_list)} models for {len(trials)} trials")
    markers = [np.asarray(as_marker_array(t, m)) for t, m in zip(trials, model_list)]
    sharding = frame_sharding(devices)
    n_dev = sharding.mesh.size
    fast = _with(settings, method="sqp")

    if not per_trial:
        # one model: every frame of every trial along one axis
        counts = [m.shape[0] for m in markers]
        total = sum(counts)
        padded = -(-total // n_dev) * n_dev
        allm = np.full((padded,) + markers[0].shape[1:], np.nan)
        allm[:total] = np.concatenate(markers)
        mk = jax.device_put(jnp.asarray(allm), sharding)
        sol = _solve_arrays(models, fast, mk, None)
        sol = _with_fallback(models, settings, jnp.asarray(allm), sol)
        bounds = np.cumsum([0] + counts)
        return [_slice(sol, bounds[k], bounds[k + 1]) for k in range(len(trials))]

    # one model per trial: trials padded to one length, models stacked, vmapped
    F = max(m.shape[0] for m in markers)
    T = len(trials)
    Tp = -(-T // n_dev) * n_dev
    stack = np.full((Tp, F) + markers[0].shape[1:], np.nan)
    for k, m in enumerate(markers):
        stack[k, : m.shape[0]] = m
    stack[T:, :] = stack[0]  # padding trials: copies of the first one, dropped again
    model_stack = _stack_models(model_list + [model_list[0]] * (Tp - T))
    mk = jax.device_put(jnp.asarray(stack), sharding)
    sols = _solve_stacked(model_stack, fast, mk)
    out = []
    for k in range(T):
        sol_k = jax.tree_util.tree_map(lambda x: x[k], sols)
        sol_k = _with_fallback(model_list[k], settings, jnp.asarray(stack[k]), sol_k)
        out.append(_slice(sol_k, 0, markers[k].shape[0]))
    return out


@eqx.filter_jit
def _solve_stacked(model_stack: Model, settings: SolverSettings, markers):
    return eqx.filter_vmap(lambda m, x: _solve_arrays.__wrapped__(m, settings, x, None))(model_stack, markers)


def _with_fallback(model, settings, markers, sol: Solution) -> Solution:
    return _fallback_where_needed(model, settings, markers, None, sol) if settings.method == "auto" else sol


def _slice(sol: Solution, a: int, b: int) -> Solution:
    return jax.tree_util.tree_map(lambda x: x[a:b], sol)
