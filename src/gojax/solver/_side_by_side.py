"""Calls of a compiled program run side by side, one per core of the host (:attr:`gojax.Padding.workers`).

A program's frames iterate block after block, and one call keeps a CPU's cores only partly
busy (on the 2-core machine XLA's two threads ran at about 50 % each during one call). A trial's
calls (:func:`gojax.solver.frame_rows` spreads its frames over them) are independent, and XLA's
CPU client runs calls made from different threads at the same time: so :func:`gojax.solve` makes
them from a pool of threads, one per core (measured on the 2-core machine, ``gj.solve`` with two
workers against one: 1000 hard synthetic PPS frames 41.9 -> 28.5 ms, subject01 PPS 13.0 -> 11.0
ms, IST SSS 7.4 -> 7.8 ms: the short trials gain little, each call having its fixed costs). A frame's result
does not depend on the call or the block it is solved in (each frame steps on its own, and
stops on its own), so the solution is the same bit for bit as one call after the other.
:func:`gojax.solve` runs only the rigid SQP's calls so: two calls of KKT-Newton's
``batching="vmap"`` program side by side hung in XLA's CPU runtime (jaxlib 0.10.2), where the rigid
SQP's ran about 36,000 solves side by side without one (``tests/test_side_by_side.py``).

Written here rather than taken from a library: the standard library's thread pool does the
work; what is gojax's is only that each thread takes the caller's float64 setting (JAX keeps it
per thread) and waits for its call to finish.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor

import jax

from ._settings import check_workers

__all__ = ["host_cores", "host_workers", "side_by_side", "MAX_AUTO_WORKERS"]

#: The most calls that "auto" (:attr:`gojax.Padding.workers`) runs side by side.
MAX_AUTO_WORKERS = 8

_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()


def host_cores() -> int:
    """The cores this process may run on (its CPU affinity; the machine's cores where that is unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def host_workers(workers: int | str) -> int:
    """How many calls run side by side for :attr:`gojax.Padding.workers`: "auto", the cores
    this process may run on (at most :data:`MAX_AUTO_WORKERS`) when JAX computes on the CPU, one
    on an accelerator (whose calls its device runs one after the other anyway); or the number given."""
    if workers == "auto":
        if jax.default_backend() != "cpu":
            return 1
        return max(1, min(host_cores(), MAX_AUTO_WORKERS))
    check_workers(workers)
    return workers


def _threads(n: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < n:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool, _pool_size = ThreadPoolExecutor(max_workers=n, thread_name_prefix="gojax call"), n
        return _pool


def side_by_side(call: Callable, items: Iterable, workers: int) -> list:
    """``[call(item) for item in items]``, at most ``workers`` of them at a time on threads of one
    pool (in this thread when one worker or one item), each waited for until its arrays are
    computed (:func:`jax.block_until_ready`), with the caller's float64 setting. Results in the
    order of ``items``; the first exception raised in a call is raised here."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        return [call(item) for item in items]
    x64 = bool(jax.config.jax_enable_x64)  # this thread's: gojax's float64 guard sets it per thread

    def run(item):
        with jax.enable_x64(x64):
            return jax.block_until_ready(call(item))

    return list(_threads(min(workers, len(items))).map(run, items))
