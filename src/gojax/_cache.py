"""JAX's persistent compilation cache, for gojax's compiled solvers.

The first call of :func:`gojax.solve` for a model and a trial length traces and compiles
the solver (several seconds on a CPU). JAX can keep the compiled programs on disk, so that
a second process loads them instead (``benchmarks/bench_compile.py`` measures both).
:func:`enable_compilation_cache` turns that on; ``GOJAX_CACHE_DIR=<folder>`` in the
environment does the same when gojax is imported, and the ``gojax`` command line uses
``~/.cache/gojax/jax`` unless ``GOJAX_CACHE_DIR`` says otherwise (empty: off).

Entries are keyed by the program, the JAX/XLA versions and flags, so a changed gojax or
JAX writes new entries; the cache is capped at ``max_size_bytes``.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["enable_compilation_cache", "default_cache_dir", "memory_maps", "release_compiled_if_needed"]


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
    :func:`jax.clear_caches` unmaps them; later calls compile again (or load from the
    persistent cache, :func:`enable_compilation_cache`). The study functions call this
    between models; a long-running program of one's own can call it between trials.
    """
    import gc

    maps = memory_maps()
    if maps is None or maps[0] <= fraction * maps[1]:
        return False
    jax.clear_caches()
    gc.collect()
    return True
