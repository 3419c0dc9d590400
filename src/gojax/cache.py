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

__all__ = ["enable_compilation_cache", "default_cache_dir"]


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
