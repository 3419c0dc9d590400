"""The measurement harness of every benchmark script: clocks, timings, workers, options, results.

One definition of each measurement, so that the scripts' numbers mean the same thing:

* **wall time**: :func:`time.perf_counter` around the call, after blocking on its JAX
  results (:func:`block`), so that asynchronous dispatch is not mistaken for speed.
* **timings** (:func:`time_call`): ``warmup`` untimed calls (the first one's seconds are kept:
  it includes tracing and compilation), then ``repeats`` timed calls; median, min, max and
  every call's seconds are reported. "compile s" in the tables is the first call minus the
  fastest timed call.
* **CPU time**, **other processes' CPU share** and **peak memory**: the meters of
  ``_machine.py`` (:class:`CpuMeter`, :func:`memory`), with the machine's description
  (:func:`machine`); they are re-exported here. A timing is *disturbed* when the other
  processes' share exceeds :data:`BUSY_FRACTION`.

Workers: :func:`run_worker` runs ``python SCRIPT --worker SPEC --worker-out DIR`` in a fresh
process, kills it after a timeout (its Python stack is kept: a hang of XLA's thread pool
has happened, see README "Known problems") and retries it; :func:`worker_main` is the
worker's side. Results: :class:`Run` writes ``benchmarks/results/NAME.json`` (with the
machine, the command line and the options) and ``NAME.md``, and prints the Markdown.

Only the standard library is imported here at module level (numpy and jax inside the
functions), so that ``bench_compile.py`` can time its own first import of jax.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import faulthandler
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

from _machine import (
    BLAS_VARS,
    HERE,
    ROOT,
    CpuMeter,
    cpu_seconds,
    loadavg,
    machine,
    memory,
    source_digest,
    usable_cpus,
)

__all__ = [
    "BLAS_VARS",
    "BUSY_FRACTION",
    "HERE",
    "RESULTS",
    "ROOT",
    "CpuMeter",
    "Run",
    "Timed",
    "attempt_check",
    "block",
    "busy_check",
    "checks_lines",
    "child_env",
    "cpu_seconds",
    "digest_check",
    "failed_row",
    "fmt",
    "json_safe",
    "loadavg",
    "machine",
    "machine_line",
    "memory",
    "options",
    "parse",
    "parser",
    "run_worker",
    "source_digest",
    "table",
    "time_call",
    "usable_cpus",
    "worker_main",
]

RESULTS = HERE / "results"
#: a timing is *disturbed* when other processes used more than this fraction of the CPUs meanwhile
BUSY_FRACTION = 0.10


# --------------------------------------------------------------------------- timing


def block(x):
    """``x`` once its JAX arrays are computed (``jax.block_until_ready``; anything else as is)."""
    if "jax" in sys.modules:
        import jax

        return jax.block_until_ready(x)
    return x


@dataclasses.dataclass
class Timed:
    """The outcome of :func:`time_call`. ``first_seconds``: the first warm-up call (None
    without warm-up); ``seconds`` and ``other_cpu``: per timed call; ``result``: the fastest
    timed call's return value."""

    first_seconds: float | None
    seconds: list
    other_cpu: list
    result: object = dataclasses.field(repr=False)

    @property
    def median(self) -> float:
        return statistics.median(self.seconds)

    @property
    def min(self) -> float:
        return min(self.seconds)

    @property
    def max(self) -> float:
        return max(self.seconds)

    @property
    def compile_seconds(self):
        """First call minus the fastest timed one (tracing and compilation), None without warm-up."""
        return None if self.first_seconds is None else max(self.first_seconds - self.min, 0.0)

    @property
    def disturbed(self) -> bool:
        """Every timed call ran while other processes used more than :data:`BUSY_FRACTION`."""
        return all((x or 0.0) > BUSY_FRACTION for x in self.other_cpu)

    def as_dict(self) -> dict:
        return {
            "first_seconds": self.first_seconds,
            "compile_seconds": self.compile_seconds,
            "median_seconds": self.median,
            "min_seconds": self.min,
            "max_seconds": self.max,
            "all_seconds": list(self.seconds),
            "other_cpu_fraction": list(self.other_cpu),
            "disturbed": self.disturbed,
        }


def time_call(fn, *, warmup=1, repeats=3, max_seconds=None, busy_retries=0, wait_seconds=5.0, seconds_of=None) -> Timed:
    """Time ``fn()``: ``warmup`` untimed calls, then ``repeats`` (at least 1) timed calls, each
    blocked on (:func:`block`) and watched by a :class:`CpuMeter`.

    ``max_seconds``: stop after the timed call that brings their total past it.
    ``busy_retries``: up to this many more calls, ``wait_seconds`` apart, while every timed
    call so far was disturbed (other processes only ever slow a call down, so the fastest
    is the figure to keep). ``seconds_of(result)``: the seconds to record instead of the
    call's wall time (a part timed inside ``fn``)."""
    first = None
    for k in range(warmup):
        t0 = time.perf_counter()
        block(fn())
        if k == 0:
            first = time.perf_counter() - t0
    n = max(1, repeats)
    seconds, others, best = [], [], None
    while len(seconds) < n or (len(seconds) < n + busy_retries and all((x or 0.0) > BUSY_FRACTION for x in others)):
        if len(seconds) >= n:
            time.sleep(wait_seconds)
        meter = CpuMeter()
        t0 = time.perf_counter()
        out = block(fn())
        s = time.perf_counter() - t0 if seconds_of is None else seconds_of(out)
        others.append(meter.other_fraction())
        if best is None or s < min(seconds):
            best = out
        seconds.append(s)
        if max_seconds is not None and sum(seconds) >= max_seconds:
            break
    return Timed(first, seconds, others, best)


# --------------------------------------------------------------------------- workers


def child_env(blas_threads: int | None = None, set_vars: dict | None = None, unset=()) -> dict:
    """A child's environment: this one, ``blas_threads`` (if > 0) in :data:`BLAS_VARS`,
    ``set_vars`` added, ``unset`` removed."""
    env = dict(os.environ)
    for v in BLAS_VARS if blas_threads else ():
        env[v] = str(blas_threads)
    for k in unset:
        env.pop(k, None)
    env.update(set_vars or {})
    return env


def _tail(text, n=3000) -> str:
    if isinstance(text, bytes):
        text = text.decode(errors="replace")
    return (text or "")[-n:]


def run_worker(script, spec: dict, *, timeout: float, retries: int = 1, env=None, label: str = ""):
    """Run ``python SCRIPT --worker JSON --worker-out DIR`` in a fresh process and time it.

    The worker (:func:`worker_main`) writes ``DIR/result.json`` (``"error"`` set if it
    caught an exception) and maybe ``DIR/arrays.npz``. A process still running after
    ``timeout`` s (0: none) is killed, its faulthandler stack kept, and run again up to
    ``retries`` times; an exception in the worker is not retried.

    Returns ``(result or None, arrays, attempts)``; an attempt records its status ("ok",
    "timeout", "error"), wall seconds, the CPU seconds of the child (from ``RUSAGE_CHILDREN``),
    return code and, unless ok, the tail of its stderr."""
    import numpy as np

    attempts = []
    for _ in range(1 + max(0, retries)):
        with tempfile.TemporaryDirectory(prefix="gojax-bench-") as tmp:
            cmd = [sys.executable, str(Path(script).resolve()), "--worker", json.dumps(dict(spec, timeout=timeout))]
            meter, proc = CpuMeter(), None
            try:
                proc = subprocess.run(
                    cmd + ["--worker-out", tmp], capture_output=True, text=True, timeout=timeout or None, env=env
                )
                stderr = proc.stderr
            except subprocess.TimeoutExpired as exc:  # subprocess.run has killed the child
                stderr = exc.stderr
            result, arrays = None, {}
            if proc is not None and (Path(tmp) / "result.json").exists():
                result = json.loads((Path(tmp) / "result.json").read_text())
                if (Path(tmp) / "arrays.npz").exists():
                    with np.load(Path(tmp) / "arrays.npz") as z:
                        arrays = {k: z[k] for k in z.files}
        ok = proc is not None and proc.returncode == 0 and result is not None and not result.get("error")
        status = "ok" if ok else "timeout" if proc is None else "error"
        attempts.append(
            {
                "status": status,
                "wall_seconds": meter.wall(),
                "cpu_seconds": meter.cpu()["children"],
                "returncode": None if proc is None else proc.returncode,
                "stderr_tail": "" if ok else _tail(stderr),
            }
        )
        if ok:
            return result, arrays, attempts
        if result is not None and result.get("error"):
            print(f"  {label}: FAILED: {result['error']}", flush=True)
            return result, arrays, attempts
        what = f"hung (killed after {meter.wall():.0f} s)" if proc is None else f"crashed (rc {proc.returncode})"
        print(f"  {label}: attempt {len(attempts)} {what}", flush=True)
    return None, {}, attempts


def worker_main(args, tasks: dict) -> int:
    """The worker side of :func:`run_worker`: ``tasks[spec["task"]](spec)`` returns a result
    dict or ``(result, arrays)``; an exception becomes the result's ``"error"``. Nothing is
    imported before the task runs (``bench_compile.py`` times its first import of jax)."""
    spec = json.loads(args.worker)
    if spec.get("timeout"):  # leave a Python stack on stderr shortly before the parent kills us
        faulthandler.dump_traceback_later(max(1.0, float(spec["timeout"]) - 5.0), exit=False)
    out, arrays = Path(args.worker_out), None
    try:
        result = tasks[spec["task"]](spec)
        if isinstance(result, tuple):
            result, arrays = result
        result = {"error": None, **result}
    except Exception as exc:  # noqa: BLE001 -- report, never hide
        result = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    if arrays:
        import numpy as np

        np.savez(out / "arrays.npz", **arrays)
    (out / "result.json").write_text(json.dumps(json_safe(result)))
    return 0 if not result["error"] else 1


def attempt_check(name: str, attempts) -> str | None:
    """A "Checks failed" line when some attempt of a worker hung or crashed."""
    bad = [a for a in attempts or () if a["status"] != "ok"]
    if not bad:
        return None
    what = ", ".join(
        f"hung (killed after {a['wall_seconds']:.0f} s)" if a["status"] == "timeout" else "crashed" for a in bad
    )
    return f"{name}: {len(bad)} of {len(attempts)} attempts {what}; the numbers are from a clean attempt in a fresh process"


def busy_check(named_fractions) -> list:
    """A "Checks failed" line naming the ``(name, other-CPU fraction)`` pairs above :data:`BUSY_FRACTION`."""
    busy = [(n, x) for n, x in named_fractions if x is not None and x > BUSY_FRACTION]
    if not busy:
        return []
    shares = ", ".join(f"{n}: {100 * x:.0f}%" for n, x in busy)
    return [f"other processes used the CPUs while timing ({shares}); those timings are inflated"]


def digest_check(rows) -> list:
    """A "Checks failed" line when the rows saw different gojax sources (:func:`source_digest`)."""
    seen = sorted({r.get("gojax_source") for r in rows if r.get("gojax_source")})
    if len(seen) > 1:
        return [
            f"gojax's sources changed while the benchmark ran ({len(seen)} versions: {', '.join(seen)}); "
            "rows measured on different versions are not comparable"
        ]
    return []


# --------------------------------------------------------------------------- options


def parser(doc: str, *, timeout=None, repeats=None, busy_retries=None) -> argparse.ArgumentParser:
    """An argument parser with the options the scripts share: ``--quick`` and ``--out``;
    ``--repeats`` and ``--busy-retries`` where their defaults are given; for scripts with
    worker processes (``timeout`` given) ``--timeout``, ``--retries`` and the hidden
    ``--worker``/``--worker-out``."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    add = p.add_argument
    add("--quick", action="store_true", help="a short run (few frames and repeats) that checks the script works")
    add("--out", type=Path, default=RESULTS, help="output folder (default benchmarks/results)")
    if repeats is not None:
        add(
            "--repeats", type=int, default=repeats, help=f"timed calls after the first; the fastest is kept ({repeats})"
        )
    if busy_retries is not None:
        add(
            "--busy-retries",
            type=int,
            default=busy_retries,
            help=f"extra timed runs while every one so far was disturbed by other processes ({busy_retries})",
        )
    if timeout is not None:
        add(
            "--timeout",
            type=float,
            default=timeout,
            help=f"seconds before a worker is declared hung ({timeout:g}; 0: none)",
        )
        add("--retries", type=int, default=1, help="re-runs of a worker that hung or crashed (default 1)")
        add("--worker", help=argparse.SUPPRESS)
        add("--worker-out", help=argparse.SUPPRESS)
    return p


def parse(p: argparse.ArgumentParser, argv=None, quick: dict | None = None) -> argparse.Namespace:
    """Parse ``argv``; with ``--quick``, ``quick`` replaces the defaults (explicit options still win)."""
    if quick and "--quick" in (sys.argv[1:] if argv is None else argv):
        p.set_defaults(**quick)
    return p.parse_args(argv)


def options(args: argparse.Namespace) -> dict:
    """The options of a run, JSON-ready (worker plumbing left out)."""
    return {
        k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k not in ("worker", "worker_out")
    }


# --------------------------------------------------------------------------- results


def json_safe(x):
    """``x`` with numpy scalars and arrays, paths and dataclasses made JSON-ready (non-finite floats: None)."""
    import numpy as np

    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return json_safe(dataclasses.asdict(x))
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, (np.integer, np.bool_)):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


def fmt(x, spec: str) -> str:
    """``format(x, spec)``, or "–" for None and non-finite floats."""
    if x is None or (isinstance(x, (int, float)) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def machine_line(m: dict) -> str:
    """One Markdown sentence describing ``machine()``'s dict (with ``other_cpu_fraction_during``)."""
    other = m.get("other_cpu_fraction_during")
    return (
        f"Machine: {m['cpu_model']}, {m['cpus_usable'] or m['cpu_count']} CPUs, "
        f"{fmt(m.get('memory_total_mib') and m['memory_total_mib'] / 1024, '.0f')} GiB, {m['os']}; Python {m['python']}, "
        f"numpy {m['numpy']}, jax/jaxlib {m['jax']}/{m['jaxlib']} ({m['jax_backend']}, x64 {m['jax_enable_x64']}), "
        f"XLA_FLAGS {m['xla_flags'] or 'unset'}; gojax {m['gojax']} at {m['git_commit']}"
        f"{' (src modified)' if m['src_modified'] else ''}. Other processes used "
        f"{fmt(None if other is None else 100 * other, '.0f')}% of the CPUs during the run."
    )


def table(header, rows, align: str) -> list:
    """Markdown table lines; ``align`` has one letter per column, "l" or "r"."""
    rule = "|" + "|".join("---" if a == "l" else "--:" for a in align) + "|"
    return ["| " + " | ".join(header) + " |", rule] + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]


def failed_row(cells, error: str, n_columns: int) -> list:
    """Table cells of a row whose measurement failed: ``cells``, then the error, then blanks."""
    return list(cells) + [f"FAILED: {error[:100]}"] + [""] * (n_columns - len(cells) - 1)


def missing_shared_data(script: str, data, files) -> bool:
    """Whether any of ``files`` is missing in the shared-data folder ``data``; if so, says that
    ``script`` is skipped and why (the real trials live in ../shared/data beside the project)."""
    from pathlib import Path

    missing = [f for f in files if not (Path(data) / f).exists()]
    if missing:
        print(
            f"{script}: skipped: shared data not found ({', '.join(missing)} missing in {Path(data).resolve()}); "
            "the real trials live in ../shared/data beside the project"
        )
    return bool(missing)


def checks_lines(checks, passed: str) -> list:
    """Markdown of the failed checks (never dropped), or ``passed`` when there are none."""
    if checks:
        return ["", "**Checks failed:**", ""] + [f"- {x}" for x in checks]
    return ["", passed]


class Run:
    """One benchmark run: its start, the load on the machine meanwhile, its results' files."""

    def __init__(self, name: str, args: argparse.Namespace):
        self.name, self.args = name, args
        self.started = _dt.datetime.now().astimezone()
        self.load_start = loadavg()
        self.meter = CpuMeter()

    def finish(self, result: dict, to_markdown, **machine_extra) -> dict:
        """Add the date, the command line, the options and the machine to ``result``, write
        ``NAME.json`` and ``NAME.md`` (``to_markdown(result)``) in ``--out``, print the Markdown."""
        info = machine(**machine_extra)
        info.update(
            loadavg_start=self.load_start,
            loadavg_end=loadavg(),
            other_cpu_fraction_during=self.meter.other_fraction(),
            cpu_seconds=self.meter.cpu(),
            memory=memory(),
        )
        full = {
            "benchmark": self.name,
            "date": self.started.isoformat(timespec="seconds"),
            "command": [sys.executable, *sys.argv],
            "options": options(self.args),
            "machine": info,
            **result,
            "total_wall_seconds": self.meter.wall(),
        }
        md = to_markdown(full)
        out = Path(self.args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{self.name}.json").write_text(json.dumps(json_safe(full), indent=2) + "\n")
        (out / f"{self.name}.md").write_text(md)
        print()
        print(md)
        print(
            f"wrote {out / (self.name + '.json')} and {out / (self.name + '.md')} ({full['total_wall_seconds']:.0f} s)"
        )
        return full
