"""The machine a benchmark runs on: what it is (:func:`machine`) and what its CPUs and memory do
meanwhile (the meters).

* **CPU time** (:class:`CpuMeter`): :func:`resource.getrusage`, user + system, reported
  separately for ``RUSAGE_SELF`` (this process, every thread) and ``RUSAGE_CHILDREN`` (its
  child processes that have ended and been waited for; a child still running counts only
  once it has ended).
* **other processes' CPU share** (:meth:`CpuMeter.other_fraction`): the machine's busy CPU
  seconds (``/proc/stat``: all but idle and iowait) minus this process's and its ended
  children's CPU seconds, over wall seconds x usable CPUs. Children count as the
  benchmark's own work, never as load from others. ``_harness`` calls a timing *disturbed*
  when the share exceeds its ``BUSY_FRACTION``.
* **peak memory** (:func:`memory`): ``VmHWM`` of ``/proc/self/status``, the peak resident
  set of this process alone since it started (a worker process reports its own);
  ``RUSAGE_CHILDREN``'s ``ru_maxrss`` (the largest ended child) is given beside it.

The scripts reach these names through ``_harness`` (``h.memory``, ``h.CpuMeter``, ...). Only the
standard library is imported here at module level (numpy, jax and gojax inside the functions),
so that ``bench_compile.py`` can time its own first import of jax.
"""

from __future__ import annotations

import hashlib
import os
import platform
import resource
import subprocess
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: thread-count variables of BLAS and OpenMP (the scipy peers run with them set to 1)
BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


# --------------------------------------------------------------------------- machine


def _version(module: str):
    try:
        return __import__(module).__version__
    except Exception:  # noqa: BLE001 -- absent or broken: reported as None
        return None


def _proc_fields(path: str) -> dict:
    """``key: value`` lines of a /proc file (empty where it cannot be read)."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError:
        return {}
    return {k.strip(): v.strip() for k, _, v in (line.partition(":") for line in lines)}


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity), else the machine's count."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _git(*args):
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10)
        return out.stdout.strip() if out.returncode == 0 else None
    except Exception:  # noqa: BLE001
        return None


def loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def machine(**extra) -> dict:
    """The machine and software a result was measured on (imports numpy and jax)."""
    import jax
    import numpy as np

    cpu = next((v for k, v in _proc_fields("/proc/cpuinfo").items() if k.lower() == "model name"), None)
    mem_kib = _proc_fields("/proc/meminfo").get("MemTotal", "").split()
    dirty = _git("status", "--porcelain", "--", "src")
    return {
        "os": platform.platform(),
        "machine": platform.machine(),
        "cpu_model": cpu or platform.processor() or None,
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable_cpus(),
        "memory_total_mib": int(mem_kib[0]) / 1024.0 if mem_kib else None,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "jax": jax.__version__,
        "jaxlib": _version("jaxlib"),
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "jax_enable_x64": bool(jax.config.jax_enable_x64),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "blas_env": {v: os.environ.get(v) for v in BLAS_VARS},
        "scipy": _version("scipy"),
        "optimistix": _version("optimistix"),
        "equinox": _version("equinox"),
        "gojax": _version("gojax"),
        "git_commit": _git("rev-parse", "--short", "HEAD"),
        "src_modified": bool(dirty) if dirty is not None else None,
        **extra,
    }


def source_digest() -> str:
    """SHA-256 (12 hex digits) of gojax's source files as imported by this process: rows
    that saw different digests ran while the sources were being edited."""
    import gojax

    h = hashlib.sha256()
    for f in sorted(Path(gojax.__file__).resolve().parent.rglob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


# --------------------------------------------------------------------------- meters


def cpu_seconds() -> dict:
    """User + system CPU seconds of this process (``self``) and of its ended children (``children``)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"self": me.ru_utime + me.ru_stime, "children": kids.ru_utime + kids.ru_stime}


def _machine_busy_seconds():
    try:
        v = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]
    except (OSError, IndexError, ValueError):
        return None
    return (sum(v) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")  # user nice system (idle iowait) irq softirq steal


class CpuMeter:
    """Wall and CPU time over a window that starts at construction (see the module docstring)."""

    def __init__(self):
        self.t0, self.busy0, self.cpu0 = time.perf_counter(), _machine_busy_seconds(), cpu_seconds()

    def wall(self) -> float:
        return time.perf_counter() - self.t0

    def cpu(self) -> dict:
        """CPU seconds since the start: ``self`` and ``children`` (ended children only)."""
        now = cpu_seconds()
        return {k: now[k] - self.cpu0[k] for k in now}

    def other_fraction(self):
        """Share of the usable CPUs used by other processes since the start (None without /proc/stat)."""
        busy = _machine_busy_seconds()
        if busy is None or self.busy0 is None:
            return None
        own = sum(self.cpu().values())
        return max(0.0, busy - self.busy0 - own) / max(self.wall() * usable_cpus(), 1e-9)


def memory() -> dict:
    """MiB: ``peak_rss_mib`` (VmHWM: this process's peak), ``rss_mib`` (VmRSS: now),
    ``children_peak_rss_mib`` (ru_maxrss of the largest ended child; 0 without one)."""
    status = _proc_fields("/proc/self/status")

    def mib(key):
        v = status.get(key, "").split()
        return int(v[0]) / 1024.0 if v else None

    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return {"peak_rss_mib": mib("VmHWM"), "rss_mib": mib("VmRSS"), "children_peak_rss_mib": kids}
