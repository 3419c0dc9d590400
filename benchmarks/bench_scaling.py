"""Scaling benchmark: wall time and peak memory of the whole-trial solve against the number
of frames and the number of trials.

    python benchmarks/bench_scaling.py                              # PPS; 100 ... 100,000 frames; 1, 10, 100 trials
    python benchmarks/bench_scaling.py --sizes 100,1000,10000 --trials 1,10 --method kkt

Every measurement runs in a fresh Python process (killed and retried if it hangs, see
README "Known problems"), which reports its own peak resident memory (``VmHWM`` of
``/proc/self/status``; the RSS just before the first solve is reported too):

* ``frames``: one trial of N frames (``--sizes``, default 100, 1,000, 10,000, 100,000),
  solved in one ``gj.solve`` call;
* ``trials, one call each``: T trials of ``--trial-frames`` (1000) frames (``--trials``,
  default 1, 10, 100), one ``gj.solve`` call per trial (blocked on, one after another, the
  same compiled function for all);
* ``trials, concatenated``: the same T trials concatenated along the frame axis and solved
  in one call. That is the same data as ``frames`` with N = T x 1000, so where that size is
  in ``--sizes`` the row is reused rather than run twice.

Times: ``compile s`` is the first call minus the best later one; ``solve s`` the best of up
to ``--repeats`` later calls (fewer once their total passes ``--max-timed-seconds``). The
per-frame time of every row is compared with the 1,000-frame single-call row (ratio 1 =
linear scaling), and a power law ``t ~ N^k`` is fitted to the single-call rows.

The data: the first trial is a noise-free 1000-frame ``walking_trial`` (with its STA,
seed ``--seed``); longer trials and further trials repeat it with fresh white noise per
1000-frame tile (``bench_peers.trial_markers``). A 1000-frame tile is exactly 9 gait
cycles, so tiles join smoothly. ``walking_trial(n_frames=100000)`` itself is not used:
for PPS it recompiles its passive-mechanism solve for each new length (13-23 s), and with
10,000 and 100,000 frames it did not return here (the 100,000-frame process was wedged,
every XLA thread idle; see README).

Writes ``benchmarks/results/scaling.json`` and ``scaling.md`` (or ``--out DIR``) and
prints the Markdown table.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_core import BUSY_FRACTION, CpuMeter, _json_safe, _loadavg, machine_info  # noqa: E402
from bench_peers import (  # noqa: E402
    CONSTRAINT_TOL,
    digest_check,
    load_problem,
    memory_status,
    run_child,
    save_trial_markers,
    solution_summary,
    source_digest,
    solver_settings,
    timed_solves,
    worker_finish,
    worker_start,
)


# --------------------------------------------------------------------------- worker


def scale_worker(spec):
    import jax

    import gojax as gj

    T, L = spec["n_trials"], spec["trial_frames"]
    N = spec["n_frames"] if spec["layout"] == "single" else T * L
    model, markers = load_problem(dict(spec, n_frames=N))
    settings = solver_settings(spec.get("method"), spec.get("batching"))
    mem_before = memory_status()
    meter = CpuMeter()
    if spec["layout"] == "single":
        sol, first, times = timed_solves(model, markers, settings, spec["repeats"], spec["max_timed_seconds"])
        summary = solution_summary(sol)
        calls = 1
    else:  # one call per trial
        trials = [markers[k * L:(k + 1) * L] for k in range(T)]
        t0 = time.perf_counter()
        sol = gj.solve(model, trials[0], settings)
        jax.block_until_ready(sol.q)
        first_one = time.perf_counter() - t0
        times = []
        for _ in range(max(1, spec["repeats"])):
            t0 = time.perf_counter()
            sols = []
            for tr in trials:
                s = gj.solve(model, tr, settings)
                jax.block_until_ready(s.q)
                sols.append(s)
            times.append(time.perf_counter() - t0)
            if sum(times) >= spec["max_timed_seconds"]:
                break
        first = first_one  # the first call, on the first trial; compile = that minus a warm call on one trial
        per = [solution_summary(s) for s in sols]
        summary = {
            "n_frames": sum(p["n_frames"] for p in per),
            "converged": sum(p["converged"] for p in per),
            "result_counts": {k: sum(p["result_counts"].get(k, 0) for p in per) for k in {k for p in per for k in p["result_counts"]}},
            "max_constraint_residual": max((p["max_constraint_residual"] for p in per if p["max_constraint_residual"] is not None), default=None),
            "max_steps": max(p["max_steps"] for p in per),
            "mean_steps": float(np.mean([p["mean_steps"] for p in per])),
            "fallback_frames": sum(p["fallback_frames"] or 0 for p in per),
        }
        calls = T
    best = min(times)
    compile_seconds = max(first - best / calls, 0.0)
    mem_after = memory_status()
    return {
        "error": None,
        "layout": spec["layout"],
        "n_trials": T if spec["layout"] != "single" else 1,
        "frames_total": N,
        "calls": calls,
        "method": settings.method,
        "batching": settings.batching,
        "first_call_seconds": first,
        "compile_seconds": compile_seconds,
        "solve_seconds": best,
        "solve_seconds_all": times,
        "ms_per_frame": 1e3 * best / N,
        "frames_per_second": N / best,
        "peak_rss_mib": mem_after.get("peak_rss_mib", mem_after["ru_maxrss_mib"]),
        "rss_before_solve_mib": mem_before.get("rss_mib"),
        "memory_before": mem_before,
        "memory_after": mem_after,
        "other_cpu_fraction": meter.other_fraction(),
        "gojax_source": source_digest(),
        **summary,
    }


def worker(args):
    spec = json.loads(args.worker)
    worker_start(spec)
    try:
        if spec["task"] == "data":
            from bench_peers import data_worker

            return worker_finish(args.worker_out, data_worker(spec))
        return worker_finish(args.worker_out, scale_worker(spec))
    except Exception as exc:  # noqa: BLE001 -- report, never hide
        return worker_finish(args.worker_out, {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()})


# --------------------------------------------------------------------------- benchmark


def _ints(text):
    return [int(float(x)) for x in text.split(",") if x.strip()] if text else []


def plan(args):
    """Unique runs ``(layout, n_frames, n_trials)`` and the rows that show them."""
    L = args.trial_frames
    rows = [("frames", n, 1) for n in _ints(args.sizes)]
    rows += [("trials, one call each", T * L, T) for T in _ints(args.trials)]
    rows += [("trials, concatenated", T * L, T) for T in _ints(args.trials)]
    runs = {}
    for series, n, T in rows:
        if series == "trials, one call each" and T > 1:
            key = ("separate", n, T)
        else:  # one call on n frames (1 trial of 1000 frames "one call each" is the same thing)
            key = ("single", n, 1)
        runs.setdefault(key, []).append((series, n, T))
    return runs


def timeout_for(args, n_frames):
    return args.timeout + 1e-3 * args.timeout_ms_per_frame * n_frames * (1 + args.repeats)


def fit_power(rows):
    pts = sorted({(r["frames_total"], r["solve_seconds"]) for r in rows if not r.get("error") and r["layout"] == "single"})
    if len(pts) < 2:
        return None
    n, t = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    k, _ = np.polyfit(n, t, 1)
    big = [(a, b) for a, b in pts if a >= 1000]
    k_big = float(np.polyfit(np.log([p[0] for p in big]), np.log([p[1] for p in big]), 1)[0]) if len(big) >= 2 else None
    return {"exponent_all": float(k), "exponent_from_1000": k_big, "points": pts}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="PPS", help="joint model, ankle-knee-hip (default PPS)")
    p.add_argument("--sizes", default="100,1000,10000,100000", help="frames of the single trials (default 100,1000,10000,100000)")
    p.add_argument("--trials", default="1,10,100", help="numbers of trials (default 1,10,100; empty: none)")
    p.add_argument("--trial-frames", type=int, default=1000, help="frames per trial, and the tile length of the data (default 1000)")
    p.add_argument("--noise-mm", type=float, default=1.0, help="marker noise SD in mm (default 1)")
    p.add_argument("--sta-mm", type=float, default=5.0, help="peak soft-tissue artefact in mm (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--method", default=None, help="gojax method (default: SolverSettings()'s)")
    p.add_argument("--batching", default=None, help="gojax batching (default: SolverSettings()'s)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls after the first, at most (default 3)")
    p.add_argument("--max-timed-seconds", type=float, default=20.0,
                   help="stop repeating once the timed calls of a run took this long (default 20; at least one is made)")
    p.add_argument("--timeout", type=float, default=180.0,
                   help="seconds a run may take before it is declared hung, plus --timeout-ms-per-frame (default 180)")
    p.add_argument("--timeout-ms-per-frame", type=float, default=10.0,
                   help="extra timeout per frame and call, in ms (default 10)")
    p.add_argument("--retries", type=int, default=1, help="re-runs of a run that hung or crashed (default 1)")
    p.add_argument("--out", type=Path, default=HERE / "results", help="output folder (default benchmarks/results)")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--worker-out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker(args)

    t_start = time.perf_counter()
    started = _dt.datetime.now().astimezone()
    load_start = _loadavg()
    meter = CpuMeter()
    runs = plan(args)
    n_max = max(n for (_, n, _) in runs)
    rows = []
    with tempfile.TemporaryDirectory(prefix="gojax-scaling-") as workdir:
        data = Path(workdir) / "markers.npy"
        print(f"{args.model}: generating {n_max} frames ({args.trial_frames}-frame tiles) ...", flush=True)
        data_info = save_trial_markers(__file__, data, args.model, n_max, args.noise_mm, args.sta_mm, args.seed,
                                       tile=args.trial_frames, timeout=args.timeout + 300, retries=args.retries)
        for (layout, n, T), shows in sorted(runs.items(), key=lambda kv: (kv[0][0] != "single", kv[0][1], kv[0][2])):
            spec = {"task": "scale", "data": str(data), "joints": args.model, "layout": layout, "n_frames": n,
                    "n_trials": T, "trial_frames": args.trial_frames, "method": args.method, "batching": args.batching,
                    "repeats": args.repeats, "max_timed_seconds": args.max_timed_seconds}
            label = f"{layout} {n} frames" + (f" as {T} calls" if layout == "separate" else "")
            res, _, attempts = run_child(__file__, spec, timeout_for(args, n), args.retries, label=label)
            res = res or {"error": f"hung or crashed in all {len(attempts)} attempts", "layout": layout, "frames_total": n}
            res["attempts"] = attempts
            res["shown_as"] = shows
            rows.append(res)
            if not res.get("error"):
                print(f"  {label}: compile {res['compile_seconds']:.2f} s, solve {res['solve_seconds']:.3f} s "
                      f"({res['ms_per_frame']:.4f} ms/frame), peak RSS {res['peak_rss_mib']:.0f} MiB, "
                      f"converged {res['converged']}/{res['n_frames']}", flush=True)
    base = next((r for r in rows if not r.get("error") and r["layout"] == "single" and r["frames_total"] == args.trial_frames), None)
    if base is None:
        base = next((r for r in rows if not r.get("error") and r["layout"] == "single"), None)
    for r in rows:
        if not r.get("error") and base is not None:
            r["per_frame_ratio"] = r["ms_per_frame"] / base["ms_per_frame"]
    fit = fit_power(rows)
    checks = []
    for r in rows:
        name = f"{r['layout']} {r['frames_total']}"
        bad = [a for a in r.get("attempts", []) if a["status"] != "ok"]
        if r.get("error"):
            checks.append(f"{name}: failed ({r['error']})")
            continue
        if bad:
            checks.append(f"{name}: {len(bad)} of {len(r['attempts'])} attempts "
                          + ", ".join("hung" if a["status"] == "timeout" else "crashed" for a in bad)
                          + "; the numbers are from a clean attempt in a fresh process")
        if r["converged"] < r["n_frames"]:
            checks.append(f"{name}: {r['n_frames'] - r['converged']} frames not converged {r['result_counts']}")
        if not (r["max_constraint_residual"] is not None and r["max_constraint_residual"] <= CONSTRAINT_TOL):
            checks.append(f"{name}: max constraint residual {r['max_constraint_residual']} > {CONSTRAINT_TOL:g}")
        if (r.get("other_cpu_fraction") or 0) > BUSY_FRACTION:
            checks.append(f"{name}: other processes used {100 * r['other_cpu_fraction']:.0f}% of the CPUs; timing inflated")
    checks += digest_check(rows)
    info = machine_info()
    info["loadavg_start"], info["loadavg_end"] = load_start, _loadavg()
    info["other_cpu_fraction_during"] = meter.other_fraction()
    res = {
        "benchmark": "scaling",
        "date": started.isoformat(timespec="seconds"),
        "machine": info,
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k not in ("worker", "worker_out")},
        "data": data_info,
        "baseline": None if base is None else {"layout": base["layout"], "frames": base["frames_total"]},
        "power_law": fit,
        "rows": rows,
        "checks": checks,
        "total_wall_seconds": time.perf_counter() - t_start,
    }
    md = to_markdown(res)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scaling.json").write_text(json.dumps(_json_safe(res), indent=2) + "\n")
    (args.out / "scaling.md").write_text(md)
    print()
    print(md)
    print(f"wrote {args.out / 'scaling.json'} and {args.out / 'scaling.md'} ({res['total_wall_seconds']:.0f} s)")
    return 0


# --------------------------------------------------------------------------- Markdown


def _g(x, fmt):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return format(x, fmt)


def to_markdown(res) -> str:
    c, m = res["config"], res["machine"]
    meth = next((r for r in res["rows"] if not r.get("error")), {})
    lines = [
        f"### Scaling benchmark, {res['date'][:10]}",
        "",
        f"Synthetic {c['model']} trials (noise {c['noise_mm']:g} mm, STA {c['sta_mm']:g} mm, seed {c['seed']}; "
        f"{c['trial_frames']}-frame tiles with fresh noise each), gojax {meth.get('method')}/{meth.get('batching')}; "
        f"each row a fresh process; solve = best of up to {c['repeats']} calls after the first. "
        f"Machine: {m['cpu_model']}, {m['cpus_usable'] or m['cpu_count']} CPUs; jax {m['jax']} ({m['jax_backend']}); "
        f"gojax {m['gojax']} at {m['git_commit']}{' (src modified)' if m['src_modified'] else ''}. Other processes used "
        f"{_g(None if m.get('other_cpu_fraction_during') is None else 100 * m['other_cpu_fraction_during'], '.0f')}% of the CPUs.",
        "",
        "| series | trials | frames | run | calls | compile s | solve s | ms/frame | per-frame ÷ 1,000-frame call | frames/s | "
        "peak RSS MiB | RSS before solve MiB | converged | max abs Phi |",
        "|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    shown = []
    for i, r in enumerate(res["rows"]):
        r["run"] = i + 1
        for series, n, T in r.get("shown_as", [(r.get("layout"), r.get("frames_total"), r.get("n_trials"))]):
            shown.append((series, n, T, r))
    order = {"frames": 0, "trials, one call each": 1, "trials, concatenated": 2}
    for series, n, T, r in sorted(shown, key=lambda x: (order.get(x[0], 3), x[1])):
        if r.get("error"):
            lines.append(f"| {series} | {T} | {n:,} | {r['run']} | – | FAILED: {r['error'][:100]} |" + " |" * 8)
            continue
        calls = r["calls"]
        lines.append(
            f"| {series} | {T} | {n:,} | {r['run']} | {calls} | {r['compile_seconds']:.2f} | {r['solve_seconds']:.3f} | "
            f"{r['ms_per_frame']:.4f} | {_g(r.get('per_frame_ratio'), '.2f')} | {r['frames_per_second']:.0f} | "
            f"{r['peak_rss_mib']:.0f} | {_g(r.get('rss_before_solve_mib'), '.0f')} | {r['converged']}/{r['n_frames']} | "
            f"{_g(r['max_constraint_residual'], '.1e')} |")
    lines += ["", "run: the process that measured the row; rows with the same run number are the same measurement "
              "(one call on the same frames)."]
    fit = res.get("power_law")
    if fit:
        lines += ["", f"Power-law fit of the single-call solve times, t ~ N^k: k = {fit['exponent_all']:.2f} over all sizes"
                  + (f", {fit['exponent_from_1000']:.2f} from 1,000 frames up" if fit.get("exponent_from_1000") is not None else "")
                  + " (k = 1: linear)."]
    if res["checks"]:
        lines += ["", "**Checks failed:**", ""] + [f"- {x}" for x in res["checks"]]
    else:
        lines += ["", f"Checks: every frame converged with max abs Phi <= {CONSTRAINT_TOL:g}; no run hung; "
                      "no timing disturbed by other processes."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
