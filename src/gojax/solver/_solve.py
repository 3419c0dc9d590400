""":func:`solve`: the one entry point of multibody kinematics optimisation.

``gj.solve(model, trial)`` gives the best answer gojax knows, for every model and input:

1. the trial's markers in the model's order; model markers that the trial lacks are
   missing in every frame (and a warning names them);
2. for a model with a parallel mechanism, a few first steps with spherical knee and ankle
   that start the final solve (:attr:`Solver.staged`; on one device, a program of its own
   that XLA compiles beside the final solve's: ``gojax.solver._programs.staged_solve``), so
   that no frame lands on a wrong assembly branch;
3. the frames in which a segment has fewer than three visible markers left out (reported as
   ``TOO_FEW_MARKERS``, not solved), the others spread over calls of a fixed number of frames
   (:class:`Padding`, each call padded; at least one call per core, run side by side:
   :func:`gojax.solver.frame_rows`, :func:`gojax.solver.side_by_side`) and the markers laid out
   in fixed slots per segment, so that trials of any length and marker set share one compiled
   program per joint model, kept by the program cache (:func:`gojax.solver.run_program`: traced
   once per process, and with the persistent cache on, loaded by later processes instead of
   traced; :func:`warm_up`);
4. the fast method on every frame and, outside ``jax.jit``, the fallback methods, each a
   program compiled and run only on the frames the methods before it left, each frame
   started from the solution of the nearest converged frame of its trial (inside
   ``jax.jit``, under ``lax.cond``, from the frame's own start);
5. a :class:`Solution` with per-frame result codes and its :class:`Timing`.

The same function solves a list of trials (one model, or one per trial): the frames of
every trial of one model go along one padded frame axis, sharded over ``devices``.
``q`` is differentiable (forward and reverse mode) in the model's constants and the
markers by implicit differentiation, whichever path ran.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from jaxtyping import Array, Float

from .._config import float64
from .._errors import InputError
from ..model._model import Model
from ._core import is_staged, solve_arrays
from ._initial import frames_with_enough_markers
from ._markers import as_marker_array
from ._padding import frame_rows, pad_markers, padded_model
from ._programs import (
    _compile_clock,
    _listen_for_compilation,
    _main_settings,
    _quick,
    _solve_chunk,
    counted_rows,
    program_label,
    solve_calls,
    staged_solve,
)
from ._results import _SOLUTION_ARRAYS, SUCCESS, TOO_FEW_MARKERS, Solution, Timing
from ._settings import RigidSQP, Solver
from ._side_by_side import host_workers
from ._sqp import block_frames
from ._trial_frames import nearest_converged, with_unsolved_frames

__all__ = ["solve", "warm_up", "frame_sharding", "FALLBACK_CHUNK", "FALLBACK_SQP_CHUNK", "fallback_chunk"]

#: Frames per call of a per-frame fallback method (the frames that need one, padded to a multiple of it).
FALLBACK_CHUNK = 16
#: Frames per call of a fallback :class:`RigidSQP` (its frames step in lock-step, and a step
#: costs nearly as much for 16 frames as for 64).
FALLBACK_SQP_CHUNK = 64


def fallback_chunk(method) -> int:
    """Frames per call of the fallback program of ``method``."""
    return FALLBACK_SQP_CHUNK if isinstance(method, RigidSQP) else FALLBACK_CHUNK


def frame_sharding(devices=None) -> NamedSharding:
    """Sharding of an array's leading (frame) axis over ``devices`` (default: all)."""
    devices = list(jax.devices() if devices is None else devices)
    return NamedSharding(Mesh(np.asarray(devices), ("frames",)), PartitionSpec("frames"))


@functools.cache
def _default_solver() -> Solver:
    """``Solver()``, one object for every call without settings: the host work that depends only
    on the model and the settings is then kept between calls (:mod:`gojax._memo`)."""
    return Solver()


def _traced(*trees) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


def _fallback_settings(solver: Solver, model: Model, started: bool = True) -> list[Solver]:
    """The settings of the fallback programs of ``model``, one per fallback method, run in turn on
    the frames the previous ones left (outside ``jax.jit``; a method whose frames all converged
    before it is neither compiled nor run). ``started``: every frame has a start (a converged
    neighbour's solution, or ``q_init``), so no frame takes the spherical first stage, which is
    then left out of the program (KKT-Newton for one limb with PSS: 4.8 s of compilation
    instead of 7.4 s)."""
    staged = "never" if started or not is_staged(model, solver) else solver.staged
    main = _main_settings(solver)  # without fallbacks, compiled as tiered, any number of workers
    return [dataclasses.replace(main, method=m, staged=staged) for m in solver.fallback]


def _concrete(
    model: Model, solver: Solver, markers: np.ndarray, q_init, sharding, chunk: int, starts=(0,), positions=None
) -> tuple[Solution, int]:
    """The solve of concrete (padded) arrays, ``chunk`` frames per call of one compiled
    program (``markers`` has a multiple of ``chunk`` frames), then the fallback methods on
    the frames that need them (``starts``: the first frame of each trial in ``markers``;
    ``positions``: each frame's place in its trial, :func:`nearest_converged`).
    Returns the solution and the number of frames the fallback re-solved."""
    main = _main_settings(solver)
    if sharding is None and q_init is None and is_staged(model, main):  # two programs (staged_solve)
        parts = staged_solve(model, main, markers, chunk, solver.compilation, _workers(solver))
        return _fallback(model, solver, _join(parts, True), markers, q_init, starts, positions)
    label = program_label(model.joint_models, main, chunk, q_init is not None)  # once: it reads every joint
    if sharding is None:  # calls side by side, on the host's cores
        quick = _quick(solver.compilation, label, counted_rows(markers, chunk))
        parts = solve_calls(model, main, markers, q_init, chunk, label, quick, _workers(solver))
    else:  # dispatched asynchronously, one after the other, each over the devices
        parts = [
            _solve_chunk(
                model, main, markers[a : a + chunk], None if q_init is None else q_init[a : a + chunk], sharding
            )
            for a in range(0, markers.shape[0], chunk)
        ]
    return _fallback(model, solver, _join(parts, sharding is None), markers, q_init, starts, positions)


def _join(parts: list[Solution], host: bool) -> Solution:
    """The chunks' solutions along the frame axis: on the host (numpy, so that no small
    program is compiled for each trial length) or, for sharded arrays, on the devices."""
    if host:
        return jax.tree_util.tree_map(lambda *x: np.concatenate([np.asarray(a) for a in x]), *parts)
    return parts[0] if len(parts) == 1 else jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *parts)


def _to_resolve(result: np.ndarray) -> np.ndarray:
    """The frames a fallback method takes on: not converged, and with markers."""
    return (result != SUCCESS) & (result != TOO_FEW_MARKERS)


def _fallback(
    model, solver: Solver, sol: Solution, markers: np.ndarray, q_init, starts=(0,), positions=None
) -> tuple[Solution, int]:
    """Re-solve the frames that ``sol`` did not converge on (and that have markers) with
    ``solver.fallback`` (:func:`_fallback_round`), :data:`FALLBACK_CHUNK` frames per call of
    each method's compiled program.

    Each starts from the solution of the nearest converged frame of its trial (``starts``: the
    first frame of each trial in ``markers``; ``positions``: each frame's place in its trial,
    where frames were left out): where the fast method's Gauss-Newton steps do
    not converge (large multipliers: their neglected curvature), the fallback's Newton steps
    converge quadratically from there, while from the frame's own guess they can wander onto
    another assembly of a parallel mechanism. A frame of a trial without a converged frame
    starts from ``q_init`` or, without it, from its own guess. The frames still unconverged go
    again, in rounds, while the nearest converged frame of some of them is a nearer one than
    they started from (a run of hard frames is solved from its ends inwards). Returns the
    solution and the number of frames the fallback re-solved."""
    res = np.asarray(sol.result)
    need = np.flatnonzero(_to_resolve(res))
    if need.size == 0 or not solver.fallback:
        return sol, 0
    used = np.zeros(res.size, bool)
    tried = np.full(res.size, -2)  # the frame each one last started from (-1: its own guess)
    while need.size:
        near = nearest_converged(res == SUCCESS, starts, positions)[need]
        fresh = near != tried[need]  # a start not tried yet
        need, near = need[fresh], near[fresh]
        if need.size == 0:
            break
        tried[need], used[need] = near, True
        sol = _fallback_round(model, solver, sol, markers, q_init, need, near)
        res = np.asarray(sol.result)
        need = need[res[need] != SUCCESS]
    return sol, int(used.sum())


def _fallback_round(model, solver: Solver, sol: Solution, markers, q_init, need, near) -> Solution:
    """The fallback methods on the frames ``need``, each started from the solution of frame
    ``near`` (-1: from ``q_init``, or its own guess), merged into ``sol``: the first method on
    every frame, each next one on the frames still not converged, from the same start (its
    steps added), as :func:`solve_arrays` chains them under ``lax.cond``."""
    q_sol = np.asarray(sol.q)
    q_own = np.full(q_sol[need].shape, np.nan) if q_init is None else np.asarray(q_init)[need]
    q_start = np.where((near >= 0)[:, None, None], q_sol[np.maximum(near, 0)], q_own)
    started = bool(np.all(np.isfinite(q_start)))
    slow, todo = None, np.arange(need.size)  # positions in ``need`` of the frames still to solve
    for settings in _fallback_settings(solver, model, started):
        part = _fallback_chunks(model, settings, markers[need[todo]], q_start[todo], solver.compilation)
        if slow is None:
            slow = part
        else:  # this method's results where it ran, the steps of the methods before it added
            steps_before = slow.steps[todo]
            for name in _SOLUTION_ARRAYS:
                getattr(slow, name)[todo] = getattr(part, name)
            slow.steps[todo] += steps_before
        todo = todo[_to_resolve(part.result)]
        if todo.size == 0:
            break
    host = isinstance(sol.q, np.ndarray)
    idx = need if host else jnp.asarray(need)

    def put(a, b):
        if host:
            a = a.copy()
            a[idx] = b
            return a
        return a.at[idx].set(b)

    return Solution(
        q=put(sol.q, slow.q),
        converged=put(sol.converged, slow.converged),
        result=put(sol.result, slow.result),
        steps=put(sol.steps, np.asarray(sol.steps)[need] + slow.steps),
        constraint_residual=put(sol.constraint_residual, slow.constraint_residual),
        marker_residual=put(sol.marker_residual, slow.marker_residual),
        multipliers=put(sol.multipliers, slow.multipliers),
        used_fallback=put(sol.used_fallback, np.ones(need.size, bool)),
    )


def _fallback_chunks(model, settings: Solver, markers, q_start, compilation: str = "tiered") -> Solution:
    """One fallback program (``settings``) on ``markers [k, M, 3]`` from ``q_start [k, S, 12]``,
    :func:`fallback_chunk` frames per call (the last call padded by repeating the first frame),
    compiled as ``compilation`` says (:attr:`Solver.compilation`): the ``k`` frames' solution,
    numpy arrays (writable).

    A fallback :class:`RigidSQP` is tiered as the main program (its quick build first: a cold
    ``gojax solve`` of Plug-in Gait sample 04, both limbs, PPS, 70 frames re-solved, took 14.0 s
    with it against 18.9 s with the optimised build, and 16.4 s with KKT-Newton as the first
    fallback). A tiered solve compiles the per-frame methods' programs optimised at once. Their
    frames are few and cost milliseconds each, so their quick builds save little: measured on 2026-12-18 (main programs
    quick in both), a cold ``gojax solve`` of Plug-in Gait sample 04 (both limbs, PPS, 63 frames
    re-solved) took 28.4-28.7 s with quick fallback programs and 28.5-28.6 s with optimised ones,
    and each later command 2.2-2.6 s more with the quick ones; the first ``gj.solve`` of
    Codamotion's trial (one limb, PSS, 234 frames re-solved) 10.8 s against 11.2 s, each later one
    2.16 s against 1.10 s."""
    k = markers.shape[0]
    chunk = fallback_chunk(settings.method)
    pad = np.concatenate([np.arange(k), np.zeros(-k % chunk, int)])
    label = program_label(model.joint_models, settings, chunk, True)
    if isinstance(settings.method, RigidSQP):  # tiered as the main program: its quick build compiles faster
        quick = _quick(compilation, label, k)
    else:  # a tiered solve takes the optimised build (see above)
        quick = compilation == "quick"
    parts = [
        _solve_chunk(
            model,
            settings,
            markers[pad[a : a + chunk]],
            q_start[pad[a : a + chunk]],
            None,
            label,
            quick,
        )
        for a in range(0, pad.size, chunk)
    ]
    return jax.tree_util.tree_map(lambda x: np.array(x[:k]), _join(parts, True))


def _cut(sol: Solution, a: int, b: int, order: np.ndarray | None) -> Solution:
    """Frames ``a:b`` of ``sol``, markers back in the model's order; JAX arrays."""
    sol = jax.tree_util.tree_map(lambda x: x[a:b], sol)
    if order is not None:
        sol = dataclasses.replace(sol, marker_residual=sol.marker_residual[:, order])
    return jax.device_put(sol)  # every array in one transfer


@float64
def solve(
    model: Model | Sequence[Model],
    trial,
    solver: Solver | None = None,
    *,
    q_init: Float[Array, "F S 12"] | None = None,
    devices=None,
) -> Solution | list[Solution]:
    """Solve the multibody kinematics optimisation of every frame of a trial (or of many).

    Args:
        model: the kinematic model (or, with a list of trials, one model per trial).
        trial: a :class:`~gojax.Trial` (markers matched to the model by label), a marker
            array ``[F, M, 3]`` in metres in the model's marker order (NaN where a marker is
            missing), or a list of these.
        solver: a :class:`~gojax.Solver` (default ``gj.Solver()``).
        q_init: optional ``[F, S, 12]`` initial guess (frames with NaN use the marker-based
            guess; it replaces the spherical first stage of the frames it gives). One trial only.
        devices: with a list of trials, the devices to shard the frames over (default:
            :func:`jax.devices`).

    Returns:
        A :class:`Solution` (a list of them for a list of trials); check ``converged`` or
        ``result`` per frame, and ``timing``.

    Raises:
        InputError: markers of the wrong shape or units, a wrong ``q_init``.
    """
    solver = _default_solver() if solver is None else solver
    if not isinstance(solver, Solver):
        raise InputError(f"solver must be a gj.Solver, got {type(solver).__name__}")
    if isinstance(trial, (list, tuple)):
        if q_init is not None:
            raise InputError("q_init is for one trial; solve the trials one by one to start each from a guess")
        return _solve_many(model, list(trial), solver, devices)
    if not isinstance(model, Model):
        raise InputError(f"model must be a gj.Model for one trial, got {type(model).__name__}")
    markers = as_marker_array(trial, model)
    F = markers.shape[0]
    if q_init is not None:
        q_init = jnp.asarray(q_init, dtype=float)
        if q_init.shape != (F, model.n_segments, 12):
            raise InputError(f"q_init must have shape {(F, model.n_segments, 12)}, got {q_init.shape}")
    if _traced(model, markers, q_init):
        # inside jit/grad/vmap: one program, fallbacks under lax.cond, no padding
        return solve_arrays(model, solver, jnp.asarray(markers), q_init)
    return _solve_marker_arrays([model], [np.asarray(markers, float)], solver, devices, [q_init])[0]


def _solve_many(models, trials: list, solver: Solver, devices) -> list[Solution]:
    if not trials:
        return []
    model_list = [models] * len(trials) if isinstance(models, Model) else list(models)
    if len(model_list) != len(trials):
        raise InputError(f"{len(model_list)} models for {len(trials)} trials")
    markers = [np.asarray(as_marker_array(t, m), float) for t, m in zip(trials, model_list)]
    return _solve_marker_arrays(model_list, markers, solver, devices, [None] * len(trials))


def _solve_marker_arrays(model_list, markers: list, solver: Solver, devices, q_inits: list) -> list[Solution]:
    """Solve checked marker arrays (the models' order, metres), trials of one model together."""
    groups: list[tuple[Model, list[int]]] = []
    for k, m in enumerate(model_list):  # trials of one model share a call; a trial with a q_init has its own
        for rep, members in groups:
            if q_inits[k] is None and q_inits[members[0]] is None and _same_model(m, rep):
                members.append(k)
                break
        else:
            groups.append((m, [k]))
    sharding = frame_sharding(devices) if (devices is not None or len(jax.devices()) > 1) else None
    n_dev = 1 if sharding is None else sharding.mesh.size
    out: list[Solution | None] = [None] * len(markers)
    _listen_for_compilation()
    for model, members in groups:
        t0 = time.perf_counter()
        _compile_clock.seconds = 0.0
        index = order = None
        solve_model = model
        if solver.padding.marker_slots:
            solve_model, index = padded_model(model, solver.padding.marker_slots)
            order = np.argsort(np.where(index >= 0, index, np.iinfo(int).max))[: model.n_markers]
        counts = [markers[k].shape[0] for k in members]
        bounds = np.cumsum([0] + counts)  # each trial's first frame, and the end
        total = int(bounds[-1])
        m_cat = np.concatenate([markers[k] for k in members])
        # frames in which a segment has too few markers are not solved (TOO_FEW_MARKERS): a
        # trial's frames without enough markers cost no chunk (Plug-in Gait trials often have many)
        kept = np.flatnonzero(frames_with_enough_markers(model, m_cat))
        q0 = q_inits[members[0]]
        staged = False  # whether the spherical first stage ran: on the frames solved that q_init does not start
        if kept.size:
            rows, n, chunk = _frame_layout(solver, kept.size, n_dev, sharding is not None)
            m_all = pad_markers(m_cat[kept], index, n, rows)
            if q0 is not None:
                q0 = jnp.full((n,) + q0.shape[1:], jnp.nan).at[rows].set(jnp.asarray(q0)[kept])
            staged = is_staged(model, solver) and (q0 is None or not bool(np.all(np.isfinite(q0[rows]))))
            first_rows = np.concatenate([rows, [n]])[np.searchsorted(kept, bounds[:-1])]
            starts = tuple(int(b) for b in first_rows)  # each trial's first row
            positions = np.full(n, -1)
            positions[rows] = kept  # each row's frame; padding rows: their last frame's (never converged)
            positions = np.maximum.accumulate(positions)
            sol, n_fallback = _concrete(solve_model, solver, m_all, q0, sharding, chunk, starts, positions)
            jax.block_until_ready(sol.q)
            if sharding is None:  # the kept frames, in order (sharded: they are the first rows already)
                sol = jax.tree_util.tree_map(lambda a, r=rows: np.asarray(a)[r], sol)
        else:
            sol, n_fallback = None, 0
        if kept.size < total:
            width = model.n_markers if index is None else index.size
            sol = with_unsolved_frames(sol, kept, total, model.n_segments, width, model.n_constraints)
        timing = Timing(
            seconds=time.perf_counter() - t0,
            compile_seconds=getattr(_compile_clock, "seconds", 0.0),
            staged=staged,
            fallback_frames=n_fallback,
        )
        for j, k in enumerate(members):
            out[k] = dataclasses.replace(_cut(sol, bounds[j], bounds[j + 1], order), timing=timing)
    return out


@float64
def warm_up(model: Model, solver: Solver | None = None, *, fallback: bool = True) -> dict[str, float]:
    """Trace and compile, or load from the caches, the programs :func:`solve` runs for
    ``model``: its chunk of :attr:`Padding.chunk_frames` frames and, with ``fallback``, each
    fallback method's chunk of :data:`FALLBACK_CHUNK` started frames (run only on frames the
    methods before it do not converge on). With the persistent cache on
    (:func:`gojax.configure`), later processes then load them: every model of the same joint
    model, side and marker slots shares them, whatever its subject, marker set or trial
    length. The programs run once on frames with every marker missing (nothing is solved).
    They are the optimised programs (:attr:`Solver.compilation`; the quick ones for
    ``compilation="quick"``), which a tiered solve then takes at once.

    Returns the seconds spent on each program (``{"solve": s, "fallback KKTNewton": s, ...}``).
    """
    solver = Solver() if solver is None else solver
    if solver.padding.marker_slots:
        model, _ = padded_model(model, solver.padding.marker_slots)
    chunks = {"solve": (_main_settings(solver), solver.padding.chunk_frames)}
    if fallback:
        for k, (method, settings) in enumerate(zip(solver.fallback, _fallback_settings(solver, model))):
            name = f"fallback {type(method).__name__}"
            chunks[name if name not in chunks else f"{name} ({k + 1})"] = (settings, fallback_chunk(method))
    seconds = {}
    quick = solver.compilation == "quick"
    for name, (settings, frames) in chunks.items():
        t0 = time.perf_counter()
        missing = np.full((frames, model.n_markers, 3), np.nan)
        if name == "solve" and is_staged(model, settings):  # its two programs, as solve runs them
            parts = staged_solve(model, settings, missing, frames, "quick" if quick else "optimised")
            jax.block_until_ready([p.q for p in parts])
        else:
            q_init = np.full((frames, model.n_segments, 12), np.nan) if name != "solve" else None
            label = program_label(model.joint_models, settings, frames, q_init is not None)
            jax.block_until_ready(_solve_chunk(model, settings, missing, q_init, None, label, quick).q)
        seconds[name] = time.perf_counter() - t0
    return seconds


def _frame_layout(solver: Solver, frames: int, n_dev: int, sharded: bool) -> tuple[np.ndarray, int, int]:
    """``(rows, n_rows, chunk)``: the row of each of ``frames`` frames (:func:`frame_rows`), the
    rows solved and the frames per call. With :attr:`Padding.frames`, calls of
    ``chunk_frames`` frames (times the number of devices), spread over at least
    :attr:`Padding.workers` calls side by side unless ``sharded`` (over ``n_dev`` devices);
    else the whole trial in one call, unpadded (but for the device count)."""
    if not solver.padding.frames:
        n = -(-frames // n_dev) * n_dev
        return np.arange(frames), n, n
    chunk = solver.padding.chunk_frames * n_dev
    workers = 1 if sharded else _workers(solver)
    if workers == 1:  # the calls run one after the other (sharded: each over the devices): filled in turn
        rows, n = frame_rows(frames, chunk, chunk)
    else:
        rows, n = frame_rows(frames, chunk, block_frames(solver.method.chunk_frames) or 1, workers)
    return rows, n, chunk


def _workers(solver: Solver) -> int:
    """How many calls of the main program run side by side on one device
    (:attr:`Padding.workers`): those of the rigid SQP only. A per-frame method's calls run one
    after the other: two calls of KKT-Newton's program with ``batching="vmap"`` side by side
    hung in XLA's CPU runtime (jaxlib 0.10.2, 2 cores: on the second solve of 120 frames),
    where the rigid SQP's ran about 36,000 solves side by side (70-300 frames; SSS, SHS and PPS)
    without one (the stress script is in ``tests/test_side_by_side.py``'s docstring)."""
    if not isinstance(solver.method, RigidSQP):
        return 1
    return host_workers(solver.padding.workers)


def _same_model(a: Model, b: Model) -> bool:
    if a is b:
        return True
    try:
        return bool(eqx.tree_equal(a, b))
    except (TypeError, ValueError):  # different structures or shapes
        return False
