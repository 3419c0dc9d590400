"""Compile-time benchmark: the first ``gj.solve`` call with and without JAX's persistent
compilation cache.

    python benchmarks/bench_compile.py                        # PPS, 1000 frames, noise 1 mm, STA 5 mm
    python benchmarks/bench_compile.py --method kkt --model SSS
    python benchmarks/bench_compile.py --quick                # SSS, 100 frames

Each run is a fresh Python process (``_harness.run_worker``) that imports jax and gojax
(timed: "import s"), calls ``gj.configure(x64=True)``, builds the model
(``gj.synthetic.subject_model``, timed apart: for a parallel-mechanism model it compiles a few
small functions of its own), then calls ``gj.solve`` on the whole trial twice (each blocked
on). "first solve s" is the first call (tracing, lowering to StableHLO, XLA compilation or a
cache read, and the solve); "second solve s" the second (the solve alone). The solver is
``gj.Solver()``'s, tiered (``--compilation``): both calls take its quick program (XLA without
LLVM's optimisations) while the frames solved stay under ``gojax.solver.TIER_FRAMES``, so the
second call times the quick program; ``--compilation optimised`` times the optimised one, the
first call then compiling it. The runs, in order:

1. ``no cache``: the persistent cache disabled (no ``JAX_COMPILATION_CACHE_DIR`` in the
   environment, no cache directory configured); then ``no cache, newer XLA emitters``: the
   same with ``gj.configure(quick_compile=False)`` (XLA's newer CPU fusion emitters, which
   compile about twice as slowly; compare "first solve s" and "second solve s");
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
is not written or not hit shows up in the table. The persistent cache stores XLA's compiled
executables; gojax's program cache (``gojax-programs`` in the same folder) stores the traced
programs, so that a warm process neither traces nor lowers the solver (its loading time is
counted with the compilation).

Writes ``benchmarks/results/compile.json`` and ``compile.md`` (or ``--out DIR``) and prints
the Markdown table.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import _harness as h  # the standard library only: jax's first import is timed in the worker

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
QUICK = {"model": "SSS", "frames": 100}


def cache_listing(path):
    """``{"files": n, "bytes": b, "entries": [(name, bytes), ...]}`` of a cache directory."""
    if not path or not Path(path).is_dir():
        return {"files": 0, "bytes": 0, "entries": []}
    entries = sorted(((p.name, p.stat().st_size) for p in Path(path).rglob("*") if p.is_file()), key=lambda e: -e[1])
    return {"files": len(entries), "bytes": sum(b for _, b in entries), "entries": entries}


# --------------------------------------------------------------------------- worker


def compile_task(spec):
    t0 = time.perf_counter()
    import jax

    if spec.get("cache_via") == "config":
        jax.config.update("jax_compilation_cache_dir", spec["cache_dir"])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    import gojax as gj

    import_seconds = time.perf_counter() - t0
    gj.configure(x64=True, quick_compile=spec.get("quick_compile", True))
    events, durations = {}, {}

    def on_event(name, **kw):
        events[name] = events.get(name, 0) + 1

    def on_duration(name, secs, **kw):
        durations[name] = durations.get(name, 0.0) + secs

    jax.monitoring.register_event_listener(on_event)
    jax.monitoring.register_event_duration_secs_listener(on_duration)

    import _problems as pb

    t0 = time.perf_counter()
    model, markers = pb.load_problem(spec)
    solver = pb.solver_for(spec.get("method"), spec.get("batching"), spec.get("compilation", "tiered"))
    model_seconds = time.perf_counter() - t0
    model_events, model_durations = dict(events), dict(durations)
    events.clear()
    durations.clear()
    calls = []
    for _ in range(2):
        t0 = time.perf_counter()
        sol = h.block(gj.solve(model, markers, solver))
        calls.append((time.perf_counter() - t0, dict(events), dict(durations), sol.timing))
        events.clear()
        durations.clear()
    (first, first_events, first_durations, first_timing), (second, second_events, _, _) = calls
    return {
        **pb.describe_solver(solver),
        "method": spec.get("method"),
        "cache_dir_in_effect": jax.config.jax_compilation_cache_dir,
        "import_seconds": import_seconds,
        "model_seconds": model_seconds,
        "first_solve_seconds": first,
        "second_solve_seconds": second,
        "compile_seconds": max(first - second, 0.0),
        "first_call_timing": first_timing,
        "trace_seconds": first_durations.get(TRACE, 0.0),
        "lower_seconds": first_durations.get(LOWER, 0.0),
        "backend_seconds": first_durations.get(BACKEND, 0.0),
        "cache_hits": first_events.get(HITS, 0),
        "cache_misses": first_events.get(MISSES, 0),
        "events_first_solve": first_events,
        "durations_first_solve": first_durations,
        "events_second_solve": second_events,
        "events_model_build": model_events,
        "durations_model_build": model_durations,
        "memory": h.memory(),
        "cpu_seconds": h.cpu_seconds(),
        "gojax_source": h.source_digest(),
        **pb.solution_summary(sol),
    }


def tasks():
    import _problems as pb

    return {"data": pb.data_task, "compile": compile_task}


# --------------------------------------------------------------------------- benchmark


def plan(args, base, cache_dir):
    """``(name, spec, env)`` of every run, in order."""
    no_cache_env = h.child_env(unset=CACHE_ENV)
    cached = dict(base, cache_via="config", cache_dir=str(cache_dir))
    # the same without gj.configure's quick_compile (XLA's newer CPU fusion emitters): XLA_FLAGS unset
    newer_emitters_env = h.child_env(unset={**CACHE_ENV, "XLA_FLAGS": None})
    runs = [
        ("no cache", dict(base, cache_via=None), no_cache_env),
        ("no cache, newer XLA emitters", dict(base, cache_via=None, quick_compile=False), newer_emitters_env),
        ("cold cache", cached, no_cache_env),
    ]
    warm = max(0, args.warm_runs)
    runs += [(f"warm cache{f' #{k + 1}' if warm > 1 else ''}", cached, no_cache_env) for k in range(warm)]
    if not args.no_env_run:
        env = h.child_env(set_vars={**CACHE_ENV, "JAX_COMPILATION_CACHE_DIR": str(cache_dir)})
        runs.append(("warm cache, env vars", dict(base, cache_via="env", cache_dir=str(cache_dir)), env))
    return runs


def checks_for(rows) -> list:
    import _problems as pb

    checks, ok = [], {r["run"]: r for r in rows if not r.get("error")}
    for r in rows:
        checks += [c for c in [h.attempt_check(r["run"], r["attempts"])] if c]
        checks += [f"{r['run']}: failed ({r['error']})"] if r.get("error") else pb.summary_checks(r["run"], r)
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
    return checks + [c + " (a warm-cache miss is then expected)" for c in h.digest_check(rows)]


def main(argv=None):
    p = h.parser(__doc__, timeout=300.0)
    add = p.add_argument
    add("--warm-runs", type=int, default=1, help="processes on the warm cache set by config.update (default 1)")
    add("--no-env-run", action="store_true", help="skip the run configured by environment variables only")
    add("--cache-dir", type=Path, default=None, help="an empty cache folder (default: a temporary one, then removed)")
    add("--keep-cache", action="store_true", help="do not delete the temporary cache directory")
    add(
        "--compilation",
        default="tiered",
        choices=("tiered", "optimised", "quick"),
        help="gj.Solver(compilation=...): tiered (the default solver's: the first calls take the quick program), "
        "optimised or quick",
    )
    known, _ = p.parse_known_args(argv)
    if known.worker:  # before numpy, jax and gojax are imported: compile_task times their import
        return h.worker_main(known, tasks())
    import _problems as pb
    import gojax as gj

    pb.add_trial_arguments(p, model="PPS", frames=1000, noise_mm=1.0, sta_mm=5.0)
    pb.add_solver_arguments(p)
    args = h.parse(p, argv, QUICK)

    gj.configure(x64=True)
    run = h.Run("compile", args)
    tmp_parent = tempfile.mkdtemp(prefix="gojax-compile-")
    cache_dir = args.cache_dir or Path(tmp_parent) / "jax-cache"
    if cache_dir.exists() and any(cache_dir.iterdir()):
        p.error(f"--cache-dir {cache_dir} is not empty: the first cached run must start cold")
    rows = []
    try:
        data = Path(tmp_parent) / "markers.npy"
        print(f"{args.model}: generating the {args.frames}-frame trial ...", flush=True)
        data_info = pb.save_trial_markers(__file__, data, args, args.model, args.frames, timeout=args.timeout)
        base = {
            "task": "compile",
            "data": str(data),
            "joints": args.model,
            "method": args.method,
            "batching": args.batching,
            "compilation": args.compilation,
        }
        for name, spec, env in plan(args, base, cache_dir):
            before = cache_listing(cache_dir)
            res, _, attempts = h.run_worker(
                __file__, spec, timeout=args.timeout, retries=args.retries, env=env, label=name
            )
            after = cache_listing(cache_dir)
            res = dict(
                res or {"error": f"hung or crashed in all {len(attempts)} attempts"},
                run=name,
                cache_via=spec.get("cache_via"),
                process_wall_seconds=attempts[-1]["wall_seconds"],
                attempts=attempts,
                cache_files_before=before["files"],
                cache_files_after=after["files"],
                cache_bytes_after=after["bytes"],
                cache_entries_after=after["entries"][:20],
            )
            rows.append(res)
            if not res.get("error"):
                print(
                    f"  {name}: import {res['import_seconds']:.2f} s, first solve {res['first_solve_seconds']:.2f} s, "
                    f"second {res['second_solve_seconds']:.3f} s, cache hits {res['cache_hits']} misses "
                    f"{res['cache_misses']}, cache files {before['files']} -> {after['files']}",
                    flush=True,
                )
    finally:
        if not args.keep_cache:
            shutil.rmtree(tmp_parent, ignore_errors=True)
    run.finish({"data": data_info, "rows": rows, "checks": checks_for(rows)}, to_markdown)
    return 0


COLUMNS = [
    "run",
    "import s",
    "model s",
    "first solve s",
    "second solve s",
    "first − second s",
    "trace s",
    "lower s",
    "XLA compile or cache read s",
    "cache hits",
    "cache misses",
    "cache files before → after",
    "cache MiB",
    "process s",
]


def _cells(r):
    return [
        r["run"],
        f"{r['import_seconds']:.2f}",
        f"{r['model_seconds']:.2f}",
        f"{r['first_solve_seconds']:.2f}",
        f"{r['second_solve_seconds']:.3f}",
        f"{r['compile_seconds']:.2f}",
        f"{r['trace_seconds']:.2f}",
        f"{r['lower_seconds']:.2f}",
        f"{r['backend_seconds']:.2f}",
        r["cache_hits"],
        r["cache_misses"],
        f"{r['cache_files_before']} → {r['cache_files_after']}",
        f"{r['cache_bytes_after'] / 2**20:.1f}",
        f"{r['process_wall_seconds']:.1f}",
    ]


def to_markdown(res) -> str:
    o = res["options"]
    body = [h.failed_row([r["run"]], r["error"], len(COLUMNS)) if r.get("error") else _cells(r) for r in res["rows"]]
    solver = next((r for r in res["rows"] if not r.get("error")), {})
    lines = [
        f"### Compile-time benchmark, {res['date'][:10]}",
        "",
        f"Synthetic {o['model']} trial, {o['frames']} frames (noise {o['noise_mm']:g} mm, STA {o['sta_mm']:g} mm, seed "
        f"{o['seed']}), gojax {o['method']} ({solver.get('solver_method')}, fallback {solver.get('solver_fallback')}); "
        f"every row a fresh Python process, in this order. {h.machine_line(res['machine'])}",
        "",
        *h.table(COLUMNS, body, "l" + "r" * (len(COLUMNS) - 1)),
        "",
        "trace/lower/XLA: summed `jax.monitoring` durations of the first solve call (jaxpr tracing, lowering to StableHLO, "
        "XLA compilation or, on a hit, reading the cached executable); cache hits/misses: persistent-cache events during "
        "that call; model s: `subject_model` plus loading the markers (its own compilations are not counted in the solve "
        "columns).",
    ]
    lines += h.checks_lines(
        res["checks"],
        "Checks: the cold run wrote the cache, every warm run hit it with no miss, the "
        "uncached run did not touch it, every frame converged.",
    )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
