"""Compiled programs kept between calls and between processes.

The first call of :func:`gojax.solve` for a model traces and compiles the solver (several
seconds on a CPU). Two caches keep that work:

- JAX's persistent compilation cache (:func:`enable_compilation_cache`): compiled XLA
  executables on disk, keyed by the lowered program, so a later process skips the XLA
  compilation but still traces and lowers the program (seconds for a parallel mechanism);
- gojax's program cache (:func:`run_program`): traced programs, keyed by what determines
  them (gojax's source, the JAX version and flags, the structure and static settings of
  the model and solver, the shapes of the arrays), in memory and, when the persistent
  cache is on, serialised by :mod:`jax.export` in its ``gojax-programs`` sub-folder, so that
  a later process loads a program in milliseconds instead of tracing it (seconds), and
  JAX's cache serves its compilation.

Each stored program is noted under a label that says what it is for (the joint model of each
limb, the settings, the frames: :func:`gojax.solver.program_label`), so that a process can load
a program ahead, before it has built the model it needs (:func:`preload_programs`; ``gojax
solve`` does it in a second thread while it reads and calibrates). A program is only ever used
for the exact key it was stored under.

Each program is compiled at one of two levels (tiered compilation, :mod:`gojax._tiers`): *quick*
(XLA's CPU backend at LLVM ``-O0``: about 40 % less compile time, a solve 5-6x slower) while few
frames have been solved with it, and *optimised* (XLA's default) once they would have paid for
its compilation, or once it is ready (compiled in this process, or stored by an earlier one).
Both compile the same exported program.

``benchmarks/bench_compile.py`` and ``benchmarks/bench_process.py`` measure both.
:func:`enable_compilation_cache` (or :func:`gojax.configure`) turns the disk caches on; the
``gojax`` command line uses ``~/.cache/gojax/jax`` unless ``GOJAX_CACHE_DIR`` says otherwise
(empty: off). A changed gojax or JAX writes new entries; the caches are capped in size.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from . import _tiers
from ._program_keys import program_key
from ._tiers import QUICK_OPTIONS, TIER_FRAMES, TIERS_INDEX

__all__ = [
    "enable_compilation_cache",
    "default_cache_dir",
    "memory_maps",
    "release_compiled_if_needed",
    "run_program",
    "program_folder",
    "PROGRAMS_MAX_BYTES",
    "PROGRAM_LOAD_EVENT",
    "PROGRAM_INDEX",
    "preload_programs",
    "QUICK_OPTIONS",
    "TIER_FRAMES",
    "TIERS_INDEX",
    "use_quick",
]

#: The :mod:`jax.monitoring` event of a program loaded from disk (seconds), beside JAX's compile events.
PROGRAM_LOAD_EVENT = "/gojax/program_load_duration"

#: Size cap of the on-disk program cache (the oldest programs go first).
PROGRAMS_MAX_BYTES = 1024**3
_PROGRAMS: dict[str, Callable] = {}


def default_cache_dir() -> Path:
    """``$GOJAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/gojax/jax``, else ``~/.cache/gojax/jax``."""
    env = os.environ.get("GOJAX_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "gojax" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None, *, max_size_bytes: int = 2 * 1024**3) -> Path:
    """Keep compiled programs in ``path`` (default :func:`default_cache_dir`) and reuse them.

    Every program is cached, however quick its compilation (the model building of a P
    model compiles some forty small functions). Returns the folder.
    """
    folder = Path(path).expanduser() if path is not None else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_compilation_cache_max_size", int(max_size_bytes))
    return folder


def memory_maps() -> tuple[int, int] | None:
    """``(memory mappings of this process, the kernel's limit vm.max_map_count)``, or None
    where ``/proc`` does not tell (not Linux)."""
    try:
        with open("/proc/self/maps", "rb") as f:
            n = sum(1 for _ in f)
        with open("/proc/sys/vm/max_map_count") as f:
            return n, int(f.read().strip())
    except (OSError, ValueError):
        return None


def release_compiled_if_needed(fraction: float = 0.5) -> bool:
    """Drop JAX's in-memory compiled programs when this process holds more than ``fraction``
    of the kernel's limit on memory mappings; returns whether it did.

    XLA's CPU backend maps a few thousand memory regions for every compiled solver (gojax's
    P models about 3,000). A process that compiles many (a study over many models and trial
    lengths, a test session) reaches the Linux limit (``vm.max_map_count``, 65,530 by
    default), and the next compilation then dies with a segmentation fault inside XLA.
    Dropping JAX's caches (:func:`jax.clear_caches`) and gojax's compiled programs (which
    :func:`run_program` keeps itself: :func:`jax.clear_caches` alone leaves them) unmaps them;
    later calls compile again (or load from the persistent cache, :func:`enable_compilation_cache`).
    The study functions call this between models; a long-running program of one's own can call
    it between trials.
    """
    import gc

    maps = memory_maps()
    if maps is None or maps[0] <= fraction * maps[1]:
        return False
    jax.clear_caches()
    _PROGRAMS.clear()
    gc.collect()
    return True


# --------------------------------------------------------------------------- the program cache


def program_folder() -> Path | None:
    """The folder of serialised programs: ``gojax-programs`` inside JAX's persistent cache
    folder, or None when that cache is off (programs are then kept in memory only)."""
    base = jax.config.jax_compilation_cache_dir
    if not base or "://" in str(base):
        return None
    return Path(base) / "gojax-programs"


#: The first byte of a stored program: whether it calls LAPACK (the fallback methods' factorisations).
_LAPACK, _NO_LAPACK = b"L", b"-"


def _load(path: Path):
    """``(exported program, whether it calls LAPACK)`` stored at ``path`` (None when there is
    none, or it is damaged: then deleted)."""
    from jax import export

    try:
        blob = path.read_bytes()
    except FileNotFoundError:
        return None
    try:
        if blob[:1] not in (_LAPACK, _NO_LAPACK):
            raise ValueError("not a gojax program entry")
        exported = export.deserialize(bytearray(blob[1:]))
    except Exception as e:  # noqa: BLE001 - a damaged or foreign entry is replaced, never trusted
        warnings.warn(
            f"gojax: the cached program {path.name} could not be loaded ({e}); tracing it again", stacklevel=3
        )
        path.unlink(missing_ok=True)
        return None
    os.utime(path)  # recently used: pruned last
    return exported, blob[:1] == _LAPACK


#: XLA options of every program this module compiles: no YNNPACK fusions (XLA's offload of small
#: dots, reductions and elementwise operations to the YNNPACK library, on by default in jaxlib
#: 0.10). On the solver's per-frame 3x3 and 6x6 algebra, batched over a chunk of frames, the
#: YNNPACK kernels take longer than XLA's own loops: 1000 hard synthetic PPS frames in 33 ms
#: instead of 53 ms, OpenSim's subject01 (both legs, PPS, one 256-frame chunk) in 19 ms instead
#: of 30 ms, the same ``q`` (to 1e-12, ``tests/test_cache.py``; jaxlib 0.10.2, ``benchmarks/bench_real.py``).
#: A jaxlib without the option compiles without it.
COMPILER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}
_options_known = True


def _compile(lowered, quick: bool = False):
    """``lowered.compile()`` with :data:`COMPILER_OPTIONS` where this jaxlib knows them, and
    :data:`QUICK_OPTIONS` for a ``quick`` program."""
    global _options_known
    extra = _tiers.QUICK_OPTIONS if quick else {}
    if _options_known:
        try:
            return lowered.compile(compiler_options={**COMPILER_OPTIONS, **extra})
        except Exception as e:  # noqa: BLE001 - JaxRuntimeError's module moves between JAX versions
            if "No such compile option" not in str(e):
                raise
            _options_known = False
    return lowered.compile(compiler_options=extra) if extra else lowered.compile()


def _lowered(program, avals, lapack: bool):
    """``program`` (a :func:`jax.jit` function) lowered for ``avals``. Lowering a call of an
    exported program sets up JAX's CPU LAPACK kernels, whatever the program: that imports
    scipy, a third of a second of a warm ``gojax solve``. For a program without a LAPACK call
    (``lapack`` false: the main solver's), that set-up is skipped during its lowering."""
    if not lapack:
        try:
            from jax._src.export import _export

            setup = _export._ensure_backends_initialized
        except (ImportError, AttributeError):  # another JAX: its own set-up stays
            lapack = True
    if lapack:
        return program.lower(*avals)
    _export._ensure_backends_initialized = lambda platforms: None
    try:
        return program.lower(*avals)
    finally:
        _export._ensure_backends_initialized = setup


def _lowered_exported(exported, lapack: bool):
    """The call of an exported program, lowered for its own inputs (:func:`_lowered`)."""
    avals = [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=a.weak_type) for a in exported.in_avals]
    return _lowered(jax.jit(exported.call), avals, lapack)


def _calls_lapack(exported) -> bool:
    """Whether an exported program calls one of JAX's LAPACK kernels (a custom call whose target
    is ``lapack_...``). Its serialised module holds every string of it, those targets and the
    source locations alike: without the word it calls none, which is the main solver's case and
    takes microseconds to see; with it, the module's text says whether a call targets one
    (printing it takes 0.15 s for an SSS solver and 0.5 s for a PPS one)."""
    if b"lapack" not in exported.mlir_module_serialized:
        return False
    return "custom_call @lapack" in exported.mlir_module()


def _entry(folder: Path, name: str, key: str) -> Path:
    """The file of the program ``name``, ``key`` in the program folder."""
    return folder / f"{Path(name).name}-{key[:40]}.bin"


def _store(path: Path, exported, lapack: bool) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write((_LAPACK if lapack else _NO_LAPACK) + exported.serialize())
        os.replace(tmp, path)  # atomic: another process reads the whole file or none
    except Exception as e:  # noqa: BLE001 - a cache that cannot be written costs time, not results
        print(f"gojax: could not store a compiled program in {path.parent} ({e})", file=sys.stderr)
        return
    _prune(path.parent, PROGRAMS_MAX_BYTES)


def _prune(folder: Path, max_bytes: int) -> None:
    files = sorted(folder.glob("*.bin"), key=lambda f: f.stat().st_mtime, reverse=True)
    total = 0
    for f in files:
        total += f.stat().st_size
        if total > max_bytes:
            f.unlink(missing_ok=True)


def run_program(name: str, fn: Callable, static, dynamic, *, label: str | None = None, quick: bool = False) -> tuple:
    """``fn(static, dynamic)``, traced once per key and kept (see the module docstring).

    ``static`` holds everything that is not an array (settings, a model's structure:
    :func:`equinox.partition`'s second part); it must be hashable by its pytree structure
    and the ``repr`` of its leaves, which determine the program. ``dynamic`` is a pytree of
    arrays, the program's inputs. ``fn`` returns a flat tuple of arrays. One device only:
    a sharded call goes through :func:`jax.jit` itself.

    With the persistent cache on, the traced program is stored by :mod:`jax.export` (its
    StableHLO, a few hundred kB), and a later process loads it instead of tracing it; the
    XLA compilation of it is then served by JAX's persistent cache. (Serialising the
    compiled executable itself is not reliable on the CPU, measured with jaxlib 0.10.2: one
    compiled in a process that had loaded other executables, from JAX's cache or this one,
    refers to their kernels by name, and a later process that loads it fails with "Function
    iota.74_kernel not found".) ``label`` names what the program is for (see
    :func:`preload_programs`): the program stored last under a label is the one a later
    process can load ahead. A program that another thread is loading is waited for (the wait
    is counted as :data:`PROGRAM_LOAD_EVENT`), not loaded twice.

    ``quick``: the program compiled quickly (:data:`QUICK_OPTIONS`), unless its optimised one is
    ready (compiled in this process, or stored by an earlier one: :data:`TIERS_INDEX`); the
    caller decides by :func:`use_quick`. Both give the same results to rounding.
    """
    program, leaves = _program_of(name, fn, static, dynamic, label, quick)
    return program(*leaves)


def prepare_program(
    name: str, fn: Callable, static, dynamic, *, label: str | None = None, quick: bool = False, then=None
) -> Callable:
    """Make ready, without running it, the program that :func:`run_program` with these
    arguments would run (``dynamic``'s leaves may be :class:`jax.ShapeDtypeStruct`): loaded or
    traced, and compiled. Returns it: a function of ``dynamic``'s leaves
    (``jax.tree_util.tree_leaves``), for calls that skip the program's look-up. ``then`` (a
    function of no argument), when given, is called once in this thread as soon as the program's
    tracing or loading is done, before its XLA compilation: another thread that it starts can
    then trace its own program while this one compiles (:func:`gojax.solver.solve` compiles the
    two programs of a staged model so)."""
    return _program_of(name, fn, static, dynamic, label, quick, then)[0]


def ready_program(name: str, static, dynamic, *, label: str | None = None, quick: bool = False) -> Callable | None:
    """The program that :func:`prepare_program` with these arguments would return, if it is
    ready in this process's memory; else None (nothing is loaded, traced or waited for). Lets a
    caller that would prepare programs on threads skip the threads when they are all ready."""
    _, _, _, quick, slot = _slot(name, static, dynamic, quick)
    program = _PROGRAMS.get(slot)
    if program is not None and not quick and label is not None:
        _tiers.LABELS_OPTIMISED.add(label)
    return program


def _slot(name, static, dynamic, quick):
    """``(leaves, treedef, key, quick, slot)`` of a program: its inputs' leaves and structure, its
    key, whether its quick build is taken (``quick`` asked and the optimised one not ready), and
    the entry of :data:`_PROGRAMS` that holds it."""
    leaves, treedef = jax.tree_util.tree_flatten(dynamic)
    key = program_key(name, static, treedef, leaves)
    quick = quick and not _tiers.optimised_ready(key, key in _PROGRAMS, program_folder())
    return leaves, treedef, key, quick, key + _tiers.QUICK_SLOT if quick else key


def _program_of(name, fn, static, dynamic, label, quick, then=None):
    leaves, treedef, key, quick, slot = _slot(name, static, dynamic, quick)
    t0 = time.perf_counter()
    with _key_lock(slot):
        program = _PROGRAMS.get(slot)
        if program is not None and time.perf_counter() - t0 > 1e-3:  # prepared by another thread meanwhile
            jax.monitoring.record_event_duration_secs(PROGRAM_LOAD_EVENT, time.perf_counter() - t0)
        if program is None:
            program = _PROGRAMS[slot] = _prepare(name, fn, static, treedef, leaves, key, label, quick, then)
            then = None
    if then is not None:
        then()
    if not quick and label is not None:
        _tiers.LABELS_OPTIMISED.add(label)
    return program, leaves


def _prepare(name: str, fn: Callable, static, treedef, leaves, key: str, label, quick: bool = False, then=None):
    """The compiled program of ``key`` (quick or optimised): loaded from the program cache, or
    traced (and stored); ``then`` is called between the two (:func:`prepare_program`)."""
    avals = [jax.ShapeDtypeStruct(np.shape(x), x.dtype, weak_type=bool(getattr(x, "weak_type", False))) for x in leaves]
    flat = jax.jit(lambda *xs: tuple(fn(static, jax.tree_util.tree_unflatten(treedef, xs))))
    folder = program_folder()
    if folder is None:
        lowered = flat.lower(*avals)
        if then is not None:
            then()
        return _compile(lowered, quick)
    from jax import export

    path = _entry(folder, name, key)
    with _EXPORT_LOCK:  # one thread at a time exports, deserialises or lowers an exported program
        t0 = time.perf_counter()
        loaded = _load(path)
        if loaded is not None:
            jax.monitoring.record_event_duration_secs(PROGRAM_LOAD_EVENT, time.perf_counter() - t0)
            exported, lapack = loaded
        else:
            # LAPACK calls (the fallback methods' factorisations) have no cross-version
            # guarantee; the key holds the exact jaxlib version, so none is needed here
            everything = [export.DisabledSafetyCheck.custom_call("ALL")]
            exported = export.export(flat, disabled_checks=everything)(*avals)
            lapack = _calls_lapack(exported)
            _store(path, exported, lapack)
        if label is not None:
            _remember(folder, label, name, key)
        # the program later processes load: one XLA compilation (or a read of JAX's cache)
        lowered = _lowered_exported(exported, lapack)
    if then is not None:
        then()
    program = _compile(lowered, quick)
    if not quick:
        _tiers.note_optimised(folder, key)
    return program


def use_quick(label: str, frames: int) -> bool:
    """Whether a call that solves ``frames`` frames with the program of ``label`` takes its quick
    program (:mod:`gojax._tiers`; the frames are then counted, in the program folder when the
    persistent cache is on). :func:`run_program` takes the optimised program anyway where it is ready."""
    folder = program_folder()
    entry = _index(folder).get(label) if folder is not None else None
    stored = entry[1] if isinstance(entry, list) and len(entry) == 2 else None
    return _tiers.take_quick(label, frames, folder, stored)


#: Held while a thread exports, deserialises or lowers an exported program (:func:`_prepare`,
#: :func:`preload_programs`); XLA's compilations of the lowered programs run outside it, side by
#: side (the two programs of a staged solve). Without the lock, a preload of the program that
#: another gojax version stored under the label, while the solve loaded its own, crashed the
#: process with a segmentation fault in each of 3 tries (jaxlib 0.10.2; 7 commands alternating two
#: versions on one cache folder). With it (over the compilations too, until they were let run side
#: by side), in none of 2; since, in none of 18 (SSS and PPS, two versions alternated on one cache
#: folder). ``tests/test_cache.py`` checks the exclusion. Taken after a key's lock, never before.
_EXPORT_LOCK = threading.Lock()


_KEY_LOCKS: dict[str, threading.Lock] = {}
_KEY_LOCKS_LOCK = threading.Lock()


def _key_lock(key: str) -> threading.Lock:
    with _KEY_LOCKS_LOCK:
        return _KEY_LOCKS.setdefault(key, threading.Lock())


#: The file, in the program folder, of ``{label: [name, key]}``: the program stored last under each label.
PROGRAM_INDEX = "labels.json"


def _remember(folder: Path, label: str, name: str, key: str) -> None:
    """Note the program ``name``, ``key`` as the one of ``label`` (atomic; a write lost to another
    process costs a preload, not a result)."""
    index = _index(folder)
    if index.get(label) == [name, key]:
        return
    index[label] = [name, key]
    _tiers.write_json(folder / PROGRAM_INDEX, index)


def _index(folder: Path) -> dict:
    try:
        index = json.loads((folder / PROGRAM_INDEX).read_text())
        return index if isinstance(index, dict) else {}
    except (OSError, ValueError):
        return {}


def preload_programs(labels, quick: bool | None = None) -> list[str]:
    """Load and compile (or read from JAX's persistent cache), in this thread, the programs stored
    last under ``labels`` (:func:`run_program`), so that the calls that need them find them
    ready: a command can do this in a second thread while it reads its files, and XLA's part of
    the work leaves Python's lock free meanwhile. A label without a stored program, or whose
    program cannot be loaded, is skipped; a program is only ever used for the exact key it was
    stored under, so a label that now means another program costs time, never a result.
    ``quick``, the build to make ready (:func:`run_program`): True, the quick one unless the
    optimised one is noted as stored; False, the optimised one (then noted as compiled); None
    (default), the one a tiered call would take (:func:`use_quick`, without counting).
    Returns the labels whose programs were made ready."""
    folder = program_folder()
    if folder is None:
        return []
    index, tiers, ready = _index(folder), _tiers.read(folder), []
    for label in labels:
        entry = index.get(label)
        if not (isinstance(entry, list) and len(entry) == 2 and all(isinstance(x, str) for x in entry)):
            continue
        name, key = entry
        level_quick = _tiers.under_limit(tiers, label) if quick is None else quick
        level_quick = level_quick and not _tiers.optimised_ready(key, key in _PROGRAMS, folder, tiers)
        slot = key + _tiers.QUICK_SLOT if level_quick else key
        with _key_lock(slot):
            if slot not in _PROGRAMS:
                with _EXPORT_LOCK:
                    loaded = _load(_entry(folder, name, key))
                    if loaded is None:
                        continue
                    lowered = _lowered_exported(*loaded)
                _PROGRAMS[slot] = _compile(lowered, level_quick)
                if not level_quick:
                    _tiers.note_optimised(folder, key)
        ready.append(label)
    return ready
