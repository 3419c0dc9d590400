"""The compiled programs of :func:`gojax.solve`: what each computes, how it is labelled in the
program cache, which build it takes, and the two programs of a staged model.

A model with a parallel mechanism starts every frame from a few steps of its spherical version
(:attr:`Solver.staged`). On one device, :func:`gojax.solve` runs this spherical first stage and
the solve from it as two programs (:func:`staged_solve`), the same computation as
:func:`gojax.solver.solve_arrays` in one: XLA compiles each program on about one core, so while
it compiles the solve's program (traced first), a second thread traces and compiles the first
stage's on the other core (a first ``gojax solve --model PPS``, both limbs, compiles in about
1 s less).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import threading
import time
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._cache import PROGRAM_LOAD_EVENT, prepare_program, ready_program, run_program, use_quick
from .._memo import IdentityMemo
from ..model._model import Model
from ._core import solve_arrays, start_arrays
from ._results import _SOLUTION_ARRAYS, Solution
from ._settings import RigidSQP, Solver
from ._side_by_side import side_by_side

__all__ = ["program_label", "main_program_labels", "staged_solve", "solve_calls"]

_COMPILE_EVENTS = (
    PROGRAM_LOAD_EVENT,
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
_compile_clock = threading.local()
_listening = False


def _listen_for_compilation():
    global _listening
    if _listening:
        return
    from jax import monitoring

    def on_event(event, duration, **_):
        if event in _COMPILE_EVENTS:
            _compile_clock.seconds = getattr(_compile_clock, "seconds", 0.0) + float(duration)

    monitoring.register_event_duration_secs_listener(on_event)
    _listening = True


def _solve_program(static, dynamic) -> tuple:
    (model_static, solver), (model_arrays, markers, q_init) = static, dynamic
    sol = solve_arrays(eqx.combine(model_arrays, model_static), solver, markers, q_init)
    return tuple(getattr(sol, f) for f in _SOLUTION_ARRAYS)


def _solve_chunk(
    model: Model, solver: Solver, markers, q_init, sharding, label: str | None = None, quick: bool = False
) -> Solution:
    """:func:`solve_arrays` on concrete arrays; on one device, by a program of the program
    cache (:func:`gojax.solver.run_program`: no tracing when it was compiled before, in this
    process or, with the persistent cache on, in an earlier one), noted under ``label``
    (:func:`program_label`, made once by the caller for all its chunks); ``quick``: its quick
    program, unless the optimised one is ready (:func:`_quick`)."""
    if sharding is not None:  # frames split across devices: one block of frames (RigidSQP.chunk_frames)
        solver = _one_block(solver)
        return solve_arrays(model, solver, jax.device_put(jnp.asarray(markers), sharding), q_init)
    arrays, static = model_parts(model, solver)
    out = run_program("solve", _solve_program, static, (arrays, markers, q_init), label=label, quick=quick)
    return Solution(**dict(zip(_SOLUTION_ARRAYS, out)))


def solve_calls(model: Model, solver: Solver, markers, q_init, chunk: int, label: str, quick: bool, workers: int):
    """:func:`_solve_chunk` of every ``chunk`` frames of ``markers`` (and ``q_init``) on one
    device, ``workers`` calls side by side (:func:`gojax.solver.side_by_side`): the program is
    made ready first, in this thread (its compilation counted there). Returns the calls' solutions."""
    arrays, static = model_parts(model, solver)

    def inputs(a):  # device arrays: from numpy, a call would not run beside another
        q = None if q_init is None else q_init[a : a + chunk]
        return jax.tree_util.tree_leaves((arrays, jax.device_put(markers[a : a + chunk]), q))

    dynamic = (arrays, markers[:chunk], None if q_init is None else q_init[:chunk])
    program = prepare_program("solve", _solve_program, static, dynamic, label=label, quick=quick)
    outs = side_by_side(lambda a: program(*inputs(a)), range(0, markers.shape[0], chunk), workers)
    return [Solution(**dict(zip(_SOLUTION_ARRAYS, out))) for out in outs]


def _one_block(solver: Solver) -> Solver:
    """``solver`` with its rigid-SQP methods' "auto" blocks of frames made one block: a block
    loop over frames sharded across devices would take every device's frames in turn."""

    def one(method):
        if isinstance(method, RigidSQP) and method.chunk_frames == "auto":
            return dataclasses.replace(method, chunk_frames=None)
        return method

    return dataclasses.replace(
        solver,
        method=one(solver.method),
        fallback=tuple(one(m) for m in solver.fallback),
        spherical_start=one(solver.spherical_start),
    )


def program_label(joint_models: dict, solver: Solver, frames: int, started: bool = False, stage: str = "solve") -> str:
    """What a program of :func:`solve` is for, as the program cache notes it
    (:func:`gojax.solver.preload_programs`): the joint model of each limb (``{side: "PPS"}``, as
    :attr:`Model.joint_models`), the settings of the program (those of the main program:
    ``solver`` without its fallbacks), its frames, whether it takes a ``q_init``, and its
    stage ("solve"; "start": the spherical first stage of a staged model, :func:`staged_solve`)."""
    limbs = ",".join(f"{side}:{joint_models[side]}" for side in sorted(joint_models))
    return f"{stage} {limbs} {frames} frames{' q_init' if started else ''} {_digest(solver)}"


def _settings_digest(solver: Solver) -> str:
    return hashlib.sha256(repr(solver).encode()).hexdigest()[:12]


#: :func:`_settings_digest` kept per distinct settings (compared as :func:`jax.jit` compares static
#: arguments, by ``==`` and ``hash``: the same program); equinox's ``repr`` takes a fifth of a
#: millisecond, and a call of :func:`gojax.solve` asks for two labels
_known_settings_digest = functools.lru_cache(maxsize=1024)(_settings_digest)


def _digest(solver: Solver) -> str:
    """12 hex digits of the SHA-256 of ``repr(solver)``."""
    try:
        return _known_settings_digest(solver)
    except TypeError:  # unhashable settings
        return _settings_digest(solver)


def main_program_labels(joint_models: Sequence[dict], solver: Solver | None = None) -> list[str]:
    """The labels (:func:`program_label`) of the main programs that :func:`solve` runs for models
    of these ``joint_models`` on one device, without a ``q_init``: what a command can hand to
    :func:`gojax.solver.preload_programs` before it has built its models."""
    solver = Solver() if solver is None else solver
    main, chunk = _main_settings(solver), solver.padding.chunk_frames
    labels = []
    for j in joint_models:
        if _staged_joints(j, main):
            labels += [program_label(j, main, chunk, stage="start"), program_label(j, _from_start(main), chunk, True)]
        else:
            labels.append(program_label(j, main, chunk))
    return labels


def _staged_joints(joint_models: dict, solver: Solver) -> bool:
    """:func:`is_staged` of a model of these joint models (``{side: "PPS"}``)."""
    if solver.staged == "auto":
        return any("P" in joints for joints in joint_models.values())
    return solver.staged == "always"


def _from_start(main: Solver) -> Solver:
    """The settings of the second program of a staged solve (:func:`staged_solve`)."""
    return dataclasses.replace(main, staged="never")


@IdentityMemo
def _main_settings(solver: Solver) -> Solver:
    """The settings of the main program: ``solver`` without its fallback methods (and with the
    default :attr:`Solver.compilation` and :attr:`Padding.workers`: how a program is compiled
    and how many of its calls run side by side are not part of what it is)."""
    return dataclasses.replace(
        solver, fallback=(), compilation="tiered", padding=dataclasses.replace(solver.padding, workers="auto")
    )


@IdentityMemo
def model_parts(model: Model, solver: Solver) -> tuple:
    """``(arrays, (static, solver))``: the model's arrays and the static part of a program of it
    with these settings (:func:`equinox.partition`), one object per model and settings, so that
    the program's key is found without flattening the model again (:mod:`gojax._memo`)."""
    arrays, static = eqx.partition(model, eqx.is_array)
    return arrays, (static, solver)


def counted_rows(markers: np.ndarray, chunk: int) -> int:
    """The frames that the compilation tiers count for calls of ``chunk`` frames of ``markers``
    (:func:`gojax.solver.use_quick`): the frames with a marker, padded to whole calls as if they
    filled the calls one after the other (at least one call), whatever the number of calls side
    by side (:func:`gojax.solver.frame_rows`), so that spreading a trial over the cores does not
    change when a program's optimised build is compiled."""
    solved = int(np.count_nonzero(np.isfinite(markers).any(axis=(1, 2))))
    return max(1, -(-solved // chunk)) * chunk


def _quick(compilation: str, label: str, frames: int) -> bool:
    """Whether a call of ``frames`` frames takes the quick program of ``label``
    (:attr:`Solver.compilation`; "tiered": :func:`gojax.solver.use_quick`, which counts them)."""
    if compilation == "tiered":
        return use_quick(label, frames)
    return compilation == "quick"


def _start_program(static, dynamic) -> tuple:
    (model_static, solver), (model_arrays, markers) = static, dynamic
    return start_arrays(eqx.combine(model_arrays, model_static), solver, markers)


def _from_start_program(static, dynamic) -> tuple:
    (model_static, solver), (model_arrays, markers, q_start, frame_ok) = static, dynamic
    sol = solve_arrays(eqx.combine(model_arrays, model_static), solver, markers, q_start, frame_ok)
    return tuple(getattr(sol, f) for f in _SOLUTION_ARRAYS)


def staged_solve(
    model: Model, main: Solver, markers: np.ndarray, chunk: int, compilation: str, workers: int = 1
) -> list[Solution]:
    """The solve of a staged model (:func:`gojax.solver.is_staged`) on one device, ``chunk``
    frames per call (``markers`` has a multiple of ``chunk`` frames; ``main``: the main
    program's settings, :func:`_main_settings`), ``workers`` calls side by side
    (:func:`gojax.solver.side_by_side`), as two programs: the spherical first stage
    (:func:`gojax.solver.start_arrays`, labelled "start") and :func:`solve_arrays` from its
    results (``q_init`` and ``frame_ok``, ``staged="never"``). The same solution as :func:`solve_arrays` of
    ``main`` without ``q_init`` (``tests/test_solver.py``). Programs already in memory are
    taken at once; otherwise both are made ready side by side (:func:`_prepare_two`, on two
    threads). Returns the chunks' solutions."""
    layouts, key = _staged_layouts(model, main), (chunk, markers.shape[1:], markers.dtype)
    layout = layouts.get(key) or layouts.setdefault(key, _staged_layout(model, main, chunk, markers))
    frames = markers.shape[0]
    counted = counted_rows(markers, chunk)
    quick_start, quick = (_quick(compilation, layout[k], counted) for k in ("label_start", "label"))
    start_args = ("start", layout["static_start"], layout["dynamic_start"], layout["label_start"], quick_start)
    solve_args = ("from-start", layout["static"], layout["dynamic"], layout["label"], quick)
    first, solve = (ready_program(n, s, d, label=lb, quick=qk) for n, s, d, lb, qk in (start_args, solve_args))
    if first is None or solve is None:  # not both in memory: prepared side by side
        first, solve = _prepare_two(start_args, solve_args)
    model_leaves = layout["model_leaves"]  # the programs' inputs: these, then the chunk's

    def call(a):  # both programs ready: called without their look-up
        m = jax.device_put(markers[a : a + chunk])  # (from numpy, a call would not run beside another)
        return solve(*model_leaves, m, *first(*model_leaves, m))

    outs = side_by_side(call, range(0, frames, chunk), workers)
    return [Solution(**dict(zip(_SOLUTION_ARRAYS, out))) for out in outs]


@IdentityMemo
def _staged_layouts(model: Model, main: Solver) -> dict:
    """:func:`_staged_layout` of this model and these settings, per chunk and marker layout
    (filled by :func:`staged_solve`)."""
    return {}


def _staged_layout(model: Model, main: Solver, chunk: int, markers: np.ndarray) -> dict:
    """What the two programs of :func:`staged_solve` are, apart from their chunk's markers: their
    labels, static parts, inputs' structure (:class:`jax.ShapeDtypeStruct`) and the model's arrays
    (the partition of :func:`model_parts`: one per model and settings). Made once per model,
    settings and marker layout, so the second program's settings are too: their object is part
    of its static part, which the program's key is found by."""
    from_start = _from_start(main)
    arrays, (static, _) = model_parts(model, main)
    m_aval = jax.ShapeDtypeStruct((chunk,) + markers.shape[1:], markers.dtype)
    q_aval = jax.ShapeDtypeStruct((chunk, model.n_segments, 12), np.float64)
    ok_aval = jax.ShapeDtypeStruct((chunk,), np.bool_)
    return {
        "label_start": program_label(model.joint_models, main, chunk, stage="start"),
        "label": program_label(model.joint_models, from_start, chunk, True),
        "static_start": (static, main),
        "dynamic_start": (arrays, m_aval),
        "static": (static, from_start),
        "dynamic": (arrays, m_aval, q_aval, ok_aval),
        "model_leaves": jax.tree_util.tree_leaves(arrays),
    }


def _prepare_two(start_args: tuple, solve_args: tuple) -> tuple:
    """The two programs of :func:`staged_solve` (each ``(name, static, dynamic, label, quick)``
    of :func:`gojax.solver.prepare_program`), made ready side by side: the second is traced or
    loaded first; while XLA compiles it, a second thread makes the first one ready (tracing it,
    then compiling it beside the other). The time until both are ready counts as the solve's
    compilation (:attr:`Timing.compile_seconds`)."""
    (name_start, static_start, dynamic_start, label_start, quick_start) = start_args
    (name, static, dynamic, label, quick) = solve_args
    failed, worked, ready = [], [], {}
    x64 = bool(jax.config.jax_enable_x64)  # this thread's: gojax's float64 guard sets it per thread

    def prepare_start():
        try:
            _compile_clock.seconds = 0.0  # this thread's own
            with jax.enable_x64(x64):
                ready["start"] = prepare_program(
                    name_start, _start_program, static_start, dynamic_start, label=label_start, quick=quick_start
                )
            worked.append(_compile_clock.seconds > 0.0)
        except BaseException as e:  # noqa: BLE001 - raised again in the caller's thread
            failed.append(e)

    worker = threading.Thread(target=prepare_start, name="gojax spherical start")
    before, t0 = getattr(_compile_clock, "seconds", 0.0), time.perf_counter()
    try:
        solve = prepare_program(name, _from_start_program, static, dynamic, label=label, quick=quick, then=worker.start)
    finally:
        if worker.ident is None:  # the preparation failed before it started the other thread
            worker.start()
        worker.join()
    if failed:
        raise failed[0]
    if worked[0] or getattr(_compile_clock, "seconds", 0.0) > before:  # a program loaded or compiled
        _compile_clock.seconds = before + time.perf_counter() - t0
    return ready["start"], solve
