"""Compile-time benchmark: the first ``gj.solve`` call with and without JAX's persistent
compilation cache.

    python benchmarks/bench_compile.py                        # PPS, 1000 frames, noise 1 mm, STA 5 mm
    python benchmarks/bench_compile.py --method kkt --model SSS

Each run is a fresh Python process that imports jax and gojax (timed: "import s"), builds
the model (``gj.synthetic.subject_model``, timed apart: for a parallel-mechanism model it
compiles a few small functions of its own), then calls ``gj.solve`` on the whole trial twice
(each blocked on). "first solve s" is the first call (tracing, lowering to StableHLO, XLA
compilation or a cache read, and the solve); "second solve s" the second (the solve alone).
The runs, in order:

1. ``no cache``: the persistent cache disabled (no ``JAX_COMPILATION_CACHE_DIR`` in the
   environment, no cache directory configured);
2. ``cold cache``: ``jax.config.update("jax_compilation_cache_dir", DIR)`` on an empty
   directory, with ``jax_persistent_cache_min_compile_time_secs = 0`` and
   ``jax_persistent_cache_min_entry_size_bytes = -1`` (so that every compiled function is
   written, not only those that took more than 1 s);
3. ``warm cache``: a second process with the same settings on the now filled directory
   (``--warm-runs`` of them);
4. ``warm cache, env vars``: the same directory configured only through the environment
   (``JAX_COMPILATION_CACHE_DIR``, ``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0``,
   ``JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES=-1``), no code change at all.

Inside each process, ``jax.monitoring`` listeners count the persistent-cache hits and misses
and sum the tracing, lowering and XLA-compile (or cache read) durations of the two solve
calls; the cache directory is listed after each run (files and bytes), so that a cache that
is not written or not hit shows up in the table. The persistent cache stores only XLA's
compiled executables: tracing and lowering are paid in every new process.

Writes ``benchmarks/results/compile.json`` and ``compile.md`` (or ``--out DIR``) and prints
the Markdown table.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import os
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
# No jax here at module level: the worker times its own import of jax and gojax.

TRACE = "/jax/core/compile/jaxpr_trace_duration"
LOWER = "/jax/core/compile/jaxpr_to_mlir_module_duration"
BACKEND = "/jax/core/compile/backend_compile_duration"
HITS = "/jax/compilation_cache/cache_hits"
MISSES = "/jax/compilation_cache/cache_misses"
CACHE_ENV = {
    "JAX_COMPILATION_CACHE_DIR": None,
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "-1",
}


def cache_listing(path):
    """``{"files": n, "bytes": b, "entries": [(name, bytes), ...]}`` of a cache directory."""
    if not path or not Path(path).is_dir():
        return {"files": 0, "bytes": 0, "entries": []}
    entries = sorted(((p.name, p.stat().st_size) for p in Path(path).rglob("*") if p.is_file()), key=lambda e: -e[1])
    return {"files": len(entries), "bytes": sum(b for _, b in entries), "entries": entries}


# --------------------------------------------------------------------------- worker


def compile_worker(spec):
    t0 = time.perf_counter()
    import jax

    if spec.get("cache_via") == "config":
        jax.config.update("jax_compilation_cache_dir", spec["cache_dir"])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    import gojax as gj  # noqa: F401

    import_seconds = time.perf_counter() - t0

    events, durations = {}, {}

    def on_event(name, **kw):
        events[name] = events.get(name, 0) + 1

    def on_duration(name, secs, **kw):
        durations[name] = durations.get(name, 0.0) + secs

    jax.monitoring.register_event_listener(on_event)
    jax.monitoring.register_event_duration_secs_listener(on_duration)

    from bench_peers import load_problem, memory_status, solver_settings, source_digest

    t0 = time.perf_counter()
    model, markers = load_problem(spec)
    settings = solver_settings(spec.get("method"), spec.get("batching"))
    model_seconds = time.perf_counter() - t0
    model_events, model_durations = dict(events), dict(durations)
    events.clear()
    durations.clear()

    t0 = time.perf_counter()
    sol = gj.solve(model, markers, settings)
    jax.block_until_ready(sol.q)
    first = time.perf_counter() - t0
    first_events, first_durations = dict(events), dict(durations)
    t0 = time.perf_counter()
    sol = gj.solve(model, markers, settings)
    jax.block_until_ready(sol.q)
    second = time.perf_counter() - t0
    import numpy as np

    return {
        "error": None,
        "method": settings.method,
        "batching": settings.batching,
        "cache_dir_in_effect": jax.config.jax_compilation_cache_dir,
        "import_seconds": import_seconds,
        "model_seconds": model_seconds,
        "first_solve_seconds": first,
        "second_solve_seconds": second,
        "compile_seconds": max(first - second, 0.0),
        "trace_seconds": first_durations.get(TRACE, 0.0),
        "lower_seconds": first_durations.get(LOWER, 0.0),
        "backend_seconds": first_durations.get(BACKEND, 0.0),
        "cache_hits": first_events.get(HITS, 0),
        "cache_misses": first_events.get(MISSES, 0),
        "events_first_solve": first_events,
        "durations_first_solve": first_durations,
        "events_second_solve": dict(events),
        "events_model_build": model_events,
        "durations_model_build": model_durations,
        "converged": int(np.sum(np.asarray(sol.converged))),
        "n_frames": int(sol.q.shape[0]),
        "max_constraint_residual": float(np.nanmax(np.asarray(sol.constraint_residual))),
        "memory": memory_status(),
        "gojax_source": source_digest(),
    }


def _finish(out_dir, result: dict) -> int:
    # like bench_peers.worker_finish, which cannot be imported before the timed import of jax
    (Path(out_dir) / "result.json").write_text(json.dumps(result, default=str))
    return 0 if not result.get("error") else 1


def worker(args):
    spec = json.loads(args.worker)
    if spec.get("timeout"):  # leave a Python stack on stderr shortly before the parent kills us
        faulthandler.dump_traceback_later(max(1.0, float(spec["timeout"]) - 5.0), exit=False)
    try:
        if spec["task"] == "data":
            from bench_peers import data_worker

            return _finish(args.worker_out, data_worker(spec))
        return _finish(args.worker_out, compile_worker(spec))
    except Exception as exc:  # noqa: BLE001 -- report, never hide
        return _finish(args.worker_out, {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()})


# --------------------------------------------------------------------------- benchmark


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="PPS", help="joint model, ankle-knee-hip (default PPS)")
    p.add_argument("--frames", type=int, default=1000, help="frames of the synthetic trial (default 1000)")
    p.add_argument("--noise-mm", type=float, default=1.0, help="marker noise SD in mm (default 1)")
    p.add_argument("--sta-mm", type=float, default=5.0, help="peak soft-tissue artefact in mm (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--method", default=None, help="gojax method (default: SolverSettings()'s)")
    p.add_argument("--batching", default=None, help="gojax batching (default: SolverSettings()'s)")
    p.add_argument("--warm-runs", type=int, default=1, help="processes on the warm cache configured by config.update (default 1)")
    p.add_argument("--no-env-run", action="store_true", help="skip the run configured by environment variables only")
    p.add_argument("--cache-dir", type=Path, default=None,
                   help="cache directory to use (must be empty or absent; default: a fresh temporary one, removed afterwards)")
    p.add_argument("--keep-cache", action="store_true", help="do not delete the temporary cache directory")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds before a run is declared hung (default 300)")
    p.add_argument("--retries", type=int, default=1, help="re-runs of a run that hung or crashed (default 1)")
    p.add_argument("--out", type=Path, default=HERE / "results", help="output folder (default benchmarks/results)")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--worker-out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker(args)

    import datetime as _dt

    from bench_core import CpuMeter, _json_safe, _loadavg, machine_info
    from bench_peers import child_env, digest_check, run_child, save_trial_markers

    t_start = time.perf_counter()
    started = _dt.datetime.now().astimezone()
    load_start = _loadavg()
    meter = CpuMeter()
    tmp_parent = tempfile.mkdtemp(prefix="gojax-compile-")
    if args.cache_dir is not None:
        cache_dir = args.cache_dir
        if cache_dir.exists() and any(cache_dir.iterdir()):
            p.error(f"--cache-dir {cache_dir} is not empty: the first cached run must start cold")
    else:
        cache_dir = Path(tmp_parent) / "jax-cache"
    rows = []
    try:
        data = Path(tmp_parent) / "markers.npy"
        print(f"{args.model}: generating the {args.frames}-frame trial ...", flush=True)
        data_info = save_trial_markers(__file__, data, args.model, args.frames, args.noise_mm, args.sta_mm, args.seed,
                                       timeout=args.timeout, retries=args.retries)
        base = {"task": "compile", "data": str(data), "joints": args.model, "method": args.method, "batching": args.batching}
        no_cache_env = child_env(unset=CACHE_ENV)
        runs = [("no cache", dict(base, cache_via=None), no_cache_env)]
        runs.append(("cold cache", dict(base, cache_via="config", cache_dir=str(cache_dir)), no_cache_env))
        for k in range(max(0, args.warm_runs)):
            runs.append((f"warm cache{f' #{k + 1}' if args.warm_runs > 1 else ''}",
                         dict(base, cache_via="config", cache_dir=str(cache_dir)), no_cache_env))
        if not args.no_env_run:
            env = child_env(set_vars={**CACHE_ENV, "JAX_COMPILATION_CACHE_DIR": str(cache_dir)})
            runs.append(("warm cache, env vars", dict(base, cache_via="env", cache_dir=str(cache_dir)), env))
        for name, spec, env in runs:
            before = cache_listing(cache_dir)
            t0 = time.perf_counter()
            res, _, attempts = run_child(__file__, spec, args.timeout, args.retries, env=env, label=name)
            wall = time.perf_counter() - t0
            after = cache_listing(cache_dir)
            res = res or {"error": f"hung or crashed in all {len(attempts)} attempts"}
            res.update(run=name, cache_via=spec.get("cache_via"), process_wall_seconds=wall, attempts=attempts,
                       cache_files_before=before["files"], cache_files_after=after["files"],
                       cache_bytes_after=after["bytes"], cache_entries_after=after["entries"][:20])
            rows.append(res)
            if res.get("error"):
                print(f"  {name}: FAILED: {res['error']}", flush=True)
            else:
                print(f"  {name}: import {res['import_seconds']:.2f} s, first solve {res['first_solve_seconds']:.2f} s, "
                      f"second {res['second_solve_seconds']:.3f} s, cache hits {res['cache_hits']} misses {res['cache_misses']}, "
                      f"cache files {before['files']} -> {after['files']}", flush=True)
    finally:
        if not args.keep_cache:
            shutil.rmtree(tmp_parent, ignore_errors=True)
    checks = []
    ok = {r["run"]: r for r in rows if not r.get("error")}
    for r in rows:
        if r.get("error"):
            checks.append(f"{r['run']}: failed ({r['error']})")
        elif any(a["status"] != "ok" for a in r["attempts"]):
            checks.append(f"{r['run']}: an attempt hung or crashed; the numbers are from a clean attempt")
        elif r["converged"] < r["n_frames"]:
            checks.append(f"{r['run']}: {r['n_frames'] - r['converged']} frames not converged")
    cold = ok.get("cold cache")
    if cold is not None and cold["cache_files_after"] == 0:
        checks.append("cold cache: nothing was written to the cache directory")
    for name, r in ok.items():
        if name.startswith("warm") and r["cache_hits"] == 0:
            checks.append(f"{name}: no persistent-cache hit")
        if name.startswith("warm") and r["cache_misses"] > 0:
            checks.append(f"{name}: {r['cache_misses']} persistent-cache misses on a warm cache")
    if "no cache" in ok and (ok["no cache"]["cache_hits"] or ok["no cache"]["cache_misses"]):
        checks.append("no cache: the persistent cache was used")
    # an edit of gojax between two runs changes the compiled program, hence the cache key: a miss then is expected
    checks += [c + " (a warm-cache miss is then expected)" for c in digest_check(rows)]
    info = machine_info()
    info["loadavg_start"], info["loadavg_end"] = load_start, _loadavg()
    info["other_cpu_fraction_during"] = meter.other_fraction()
    res = {
        "benchmark": "compile",
        "date": started.isoformat(timespec="seconds"),
        "machine": info,
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k not in ("worker", "worker_out")},
        "data": data_info,
        "rows": rows,
        "checks": checks,
        "total_wall_seconds": time.perf_counter() - t_start,
    }
    md = to_markdown(res)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "compile.json").write_text(json.dumps(_json_safe(res), indent=2) + "\n")
    (args.out / "compile.md").write_text(md)
    print()
    print(md)
    print(f"wrote {args.out / 'compile.json'} and {args.out / 'compile.md'} ({res['total_wall_seconds']:.0f} s)")
    return 0


def to_markdown(res) -> str:
    c, m = res["config"], res["machine"]
    meth = next((r for r in res["rows"] if not r.get("error")), {})
    other = m.get("other_cpu_fraction_during")
    lines = [
        f"### Compile-time benchmark, {res['date'][:10]}",
        "",
        f"Synthetic {c['model']} trial, {c['frames']} frames (noise {c['noise_mm']:g} mm, STA {c['sta_mm']:g} mm, seed {c['seed']}), "
        f"gojax {meth.get('method')}/{meth.get('batching')}; every row a fresh Python process, in this order. "
        f"Machine: {m['cpu_model']}, {m['cpus_usable'] or m['cpu_count']} CPUs; jax {m['jax']} ({m['jax_backend']}); "
        f"gojax {m['gojax']} at {m['git_commit']}{' (src modified)' if m['src_modified'] else ''}. Other processes used "
        f"{'–' if other is None else f'{100 * other:.0f}'}% of the CPUs.",
        "",
        "| run | import s | model s | first solve s | second solve s | first − second s | trace s | lower s | "
        "XLA compile or cache read s | cache hits | cache misses | cache files before → after | cache MiB | process s |",
        "|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for r in res["rows"]:
        if r.get("error"):
            lines.append(f"| {r['run']} | FAILED: {r['error'][:100]} |" + " |" * 12)
            continue
        lines.append(
            f"| {r['run']} | {r['import_seconds']:.2f} | {r['model_seconds']:.2f} | {r['first_solve_seconds']:.2f} | "
            f"{r['second_solve_seconds']:.3f} | {r['compile_seconds']:.2f} | {r['trace_seconds']:.2f} | {r['lower_seconds']:.2f} | "
            f"{r['backend_seconds']:.2f} | {r['cache_hits']} | {r['cache_misses']} | {r['cache_files_before']} → "
            f"{r['cache_files_after']} | {r['cache_bytes_after'] / 2**20:.1f} | {r['process_wall_seconds']:.1f} |")
    lines += ["", "trace/lower/XLA: summed `jax.monitoring` durations of the first solve call (jaxpr tracing, lowering to "
              "StableHLO, XLA compilation or, on a hit, reading the cached executable); cache hits/misses: persistent-cache "
              "events during that call; model s: `subject_model` plus loading the markers (its own compilations are not "
              "counted in the solve columns)."]
    if res["checks"]:
        lines += ["", "**Checks failed:**", ""] + [f"- {x}" for x in res["checks"]]
    else:
        lines += ["", "Checks: the cold run wrote the cache, every warm run hit it with no miss, the uncached run did not "
                      "touch it, every frame converged."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
