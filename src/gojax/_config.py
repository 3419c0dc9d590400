"""Process-wide settings, changed only by an explicit call, and the float64 guard.

Importing gojax changes nothing global. Every public function that computes with JAX
runs under :func:`float64` (``jax.enable_x64(True)`` for the call only), so it computes in
float64 whatever the process's setting. :func:`configure` is the explicit call that makes
float64 the process default and turns on the persistent compilation cache; the
``gojax`` command line makes it.
"""

from __future__ import annotations

import functools
import os

__all__ = ["float64", "configure", "version"]


def float64(fn):
    """Run ``fn`` with JAX's 64-bit types enabled (for the call only)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        import jax

        with jax.enable_x64(True):
            return fn(*args, **kwargs)

    return wrapper


def configure(
    *,
    x64: bool = True,
    cache: bool | str | os.PathLike = False,
    cpu_devices: int | None = None,
    single_thread_eigen: bool = True,
    quick_compile: bool = True,
    ynnpack_fusions: bool = False,
):
    """Set the process-wide options that gojax never sets on import.

    Args:
        x64: make float64 JAX's default for the whole process (``jax_enable_x64``), so
            that your own JAX code on gojax's results stays in float64.
        cache: True (the default folder, :func:`gojax.solver.default_cache_dir`) or a folder:
            keep compiled programs on disk and reuse them in later processes.
        cpu_devices: split the CPU into this many JAX devices (before JAX starts its
            backend), so that :func:`gojax.solve` on a list of trials shards over them.
        single_thread_eigen: add ``--xla_cpu_multi_thread_eigen=false`` to ``XLA_FLAGS``
            (before JAX starts its backend; unless the flag is set already). XLA's
            multi-threaded Eigen pool on the CPU has wedged (hung forever) on vmapped
            graphs with nested while loops; this costs some speed on the CPU only.
        quick_compile: add ``--xla_cpu_use_fusion_emitters=false`` to ``XLA_FLAGS`` (before
            JAX starts its backend; unless the flag is set already; jaxlib 0.10 or newer,
            which knows the flag). XLA's newer CPU fusion emitters take about twice as long
            to compile gojax's solvers, which run as fast or faster with the older ones, to
            the same result (measured with ``benchmarks/bench_compile.py``).
        ynnpack_fusions: False (default): add ``--xla_cpu_experimental_ynn_fusion_type=`` to
            ``XLA_FLAGS`` (before JAX starts its backend; unless the flag is set already; jaxlib
            0.10.2 or newer, known to have it), so that XLA compiles no YNNPACK fusion. On the
            small batched algebra of gojax's solvers and of the gradients through them, XLA's
            own kernels are quicker: a value and gradient of 200 PPS frames 89 ms instead of
            121 ms (``benchmarks/bench_gradient.py``, jaxlib 0.10.2), the same results to rounding. The
            programs of :func:`gojax.solve` are compiled without YNNPACK fusions in any case
            (:data:`gojax._cache.COMPILER_OPTIONS`).

    Flags that go into ``XLA_FLAGS`` take effect only when called before JAX's first
    computation in the process.
    """
    if single_thread_eigen:
        _add_xla_flag("xla_cpu_multi_thread_eigen", "false")
    if quick_compile and _jaxlib_at_least(0, 10):
        _add_xla_flag("xla_cpu_use_fusion_emitters", "false")
    if not ynnpack_fusions and _jaxlib_at_least(0, 10, 2):
        _add_xla_flag("xla_cpu_experimental_ynn_fusion_type", "")
    if cpu_devices is not None:
        _add_xla_flag("xla_force_host_platform_device_count", str(int(cpu_devices)))
    import jax

    if x64:
        jax.config.update("jax_enable_x64", True)
    if cache:
        from ._cache import enable_compilation_cache

        return enable_compilation_cache(None if cache is True else cache)
    return None


def _add_xla_flag(name: str, value: str) -> None:
    """Append ``--name=value`` to ``XLA_FLAGS``, unless the user's flags name it already."""
    flags = os.environ.get("XLA_FLAGS", "")
    if name not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --{name}={value}".strip()


def _jaxlib_at_least(major: int, minor: int, patch: int = 0) -> bool:
    """Whether the installed jaxlib is at least ``major.minor.patch`` (read from its metadata,
    without importing it: XLA aborts on a flag it does not know, so a flag is only added where
    known)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as _version

    try:
        parts = _version("jaxlib").split(".")
        digits = "".join(c for c in (parts[2] if len(parts) > 2 else "0") if c.isdigit()) or "0"
        return (int(parts[0]), int(parts[1]), int(digits)) >= (major, minor, patch)
    except (PackageNotFoundError, ValueError, IndexError):
        return False


def version() -> str:
    """The installed gojax's version (its package metadata)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as _version

    try:
        return _version("gojax")
    except PackageNotFoundError:  # a source tree that was not installed
        return "unknown"
