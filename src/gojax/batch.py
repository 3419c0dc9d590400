"""Many trials in one call, with frames sharded over the available devices.

:func:`solve_many` is :func:`gojax.solve` for a study: a list of trials of one subject (one
:class:`~gojax.Model`), or of several subjects (one model per trial). The trials of one
model are solved together, in one compiled call of the fast path (:mod:`gojax.sqp`), their
frames laid out along one frame axis that is split over the devices (:func:`jax.devices`:
the CPU, or every GPU) with :class:`jax.sharding.NamedSharding`. Models of one structure
(same joints, marker set and segment count; different constants) share that compiled
solver: the frame axis is padded to one of a few lengths (:func:`frame_bucket`), so that a
study compiles a handful of shapes, not one per trial. Each frame's iterations do not
depend on the other frames, so the sharded result equals the single-device one
(``tests/test_batch.py`` checks it on two CPU devices). Frames the fast path does not
converge on are re-solved by the KKT/augmented-Lagrangian fallback, as in
:func:`gojax.solve`.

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

__all__ = ["solve_many", "frame_sharding", "frame_bucket"]


def frame_sharding(devices=None) -> NamedSharding:
    """Sharding of an array's leading (frame) axis over ``devices`` (default: all)."""
    devices = list(jax.devices() if devices is None else devices)
    return NamedSharding(Mesh(np.asarray(devices), ("frames",)), PartitionSpec("frames"))


def frame_bucket(n_frames: int, multiple: int = 1) -> int:
    """The padded length of a frame axis of ``n_frames``: the smallest ``k 2^e >= n_frames``
    with ``k`` in 8..15 (at most 1/8 padding; 8 lengths per doubling, so that calls of any
    length share a few compiled solvers), rounded up to a multiple of ``multiple`` (the
    device count)."""
    n = max(int(n_frames), 1)
    step = 1 << max(0, n.bit_length() - 4)  # 2^e with n / 2^e in [8, 16)
    padded = -(-n // step) * step
    return -(-padded // multiple) * multiple


def _same_model(a: Model, b: Model) -> bool:
    if a is b:
        return True
    try:
        return bool(eqx.tree_equal(a, b))
    except (TypeError, ValueError):  # different structures or shapes
        return False


def solve_many(
    models: Model | Sequence[Model],
    trials: Sequence,
    settings: SolverSettings | None = None,
    *,
    devices=None,
) -> list[Solution]:
    """Solve many trials; returns one :class:`Solution` per trial, in the order given.

    Args:
        models: one model for every trial, or one model per trial (a list; trials of the
            same model, by identity or equal constants, are solved in one call).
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
    model_list = [models] * len(trials) if isinstance(models, Model) else list(models)
    if len(model_list) != len(trials):
        raise ValueError(f"{len(model_list)} models for {len(trials)} trials")
    markers = [np.asarray(as_marker_array(t, m)) for t, m in zip(trials, model_list)]
    groups: list[tuple[Model, list[int]]] = []
    for k, m in enumerate(model_list):
        for rep, members in groups:
            if _same_model(m, rep):
                members.append(k)
                break
        else:
            groups.append((m, [k]))
    sharding = frame_sharding(devices)
    out: list[Solution | None] = [None] * len(trials)
    for model, members in groups:
        for k, sol in zip(members, _solve_one_model(model, [markers[k] for k in members], settings, sharding)):
            out[k] = sol
    return out


def _solve_one_model(model: Model, markers: list[np.ndarray], settings: SolverSettings, sharding) -> list[Solution]:
    """Every frame of every trial of one model along one padded, sharded frame axis."""
    counts = [m.shape[0] for m in markers]
    total = sum(counts)
    allm = np.full((frame_bucket(total, sharding.mesh.size),) + markers[0].shape[1:], np.nan)
    allm[:total] = np.concatenate(markers)
    sol = _solve_arrays(model, _with(settings, method="sqp"), jax.device_put(jnp.asarray(allm), sharding), None)
    if settings.method == "auto":
        sol = _fallback_where_needed(model, settings, jnp.asarray(allm), None, sol)
    bounds = np.cumsum([0] + counts)
    return [_slice(sol, bounds[k], bounds[k + 1]) for k in range(len(markers))]


def _slice(sol: Solution, a: int, b: int) -> Solution:
    return jax.tree_util.tree_map(lambda x: x[a:b], sol)
