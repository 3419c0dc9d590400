"""Scaling benchmark: wall time and peak memory of the whole-trial solve against the number
of frames and the number of trials.

    python benchmarks/bench_scaling.py                              # PPS; 100 ... 100,000 frames; 1, 10, 100 trials
    python benchmarks/bench_scaling.py --sizes 100,1000,10000 --trials 1,10 --method kkt
    python benchmarks/bench_scaling.py --quick                      # SSS; 100 and 200 frames; 1 and 2 trials of 100

Every measurement runs in a fresh Python process (``_harness.run_worker``: killed and
retried if it hangs), which reports its own peak resident memory (``VmHWM`` of
``/proc/self/status``, ``_harness.memory``; its RSS just before the first solve too):

* ``frames``: one trial of N frames (``--sizes``, default 100, 1,000, 10,000, 100,000),
  solved in one ``gj.solve`` call;
* ``trials, one call each``: T trials of ``--trial-frames`` (1000) frames (``--trials``,
  default 1, 10, 100), one ``gj.solve`` call per trial, one after another (the same
  compiled program for all);
* ``trials, one list call``: the same T trials as a list in one ``gj.solve(model, trials)``
  call, which concatenates them along one padded frame axis.

A series' one-trial row is the 1,000-frame ``frames`` row (the same call), so it is measured
once. Times (``_harness.time_call``): ``compile s`` is the first call minus the fastest later
one; ``solve s`` the fastest of up to ``--repeats`` later calls (fewer once their total passes
``--max-timed-seconds``). The per-frame time of every row is compared with the
``--trial-frames`` single call (ratio 1 = linear), and a power law ``t ~ N^k`` is fitted to
the single-call rows.

The data: a noise-free ``--trial-frames`` ``walking_trial`` (with its STA, seed ``--seed``),
repeated with fresh white noise per tile (``_problems.trial_markers``); a 1000-frame tile is
exactly 9 gait cycles, so tiles join smoothly. ``walking_trial(n_frames=100000)`` itself is
not used: for PPS it recompiles its passive-mechanism solve for each new length, and with
10,000 and 100,000 frames it did not return (see README).

Writes ``benchmarks/results/scaling.json`` and ``scaling.md`` (or ``--out DIR``) and
prints the Markdown table.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

import _harness as h
import _problems as pb
import gojax as gj

QUICK = {"model": "SSS", "sizes": "100,200", "trials": "1,2", "trial_frames": 100, "repeats": 1}
SERIES = {"single": "frames", "separate": "trials, one call each", "list": "trials, one list call"}


# --------------------------------------------------------------------------- worker


def scale_task(spec):
    T, L, layout = spec["n_trials"], spec["trial_frames"], spec["layout"]
    N = spec["n_frames"]
    model, markers = pb.load_problem(spec, N)
    solver = pb.solver_for(spec.get("method"), spec.get("batching"))
    trials = [markers[k * L : (k + 1) * L] for k in range(T)]
    mem_before = h.memory()
    if layout == "single":

        def solve():
            return gj.solve(model, markers, solver)
    elif layout == "separate":  # each call blocked on before the next

        def solve():
            return [h.block(gj.solve(model, tr, solver)) for tr in trials]
    else:

        def solve():
            return gj.solve(model, trials, solver)

    _, row = pb.time_solve(solve, solver, N, repeats=spec["repeats"], max_seconds=spec["max_timed_seconds"])
    calls = T if layout == "separate" else 1
    mem_after = h.memory()
    return dict(
        row,
        layout=layout,
        n_trials=T,
        frames_total=N,
        calls=calls,
        peak_rss_mib=mem_after["peak_rss_mib"],
        rss_before_solve_mib=mem_before["rss_mib"],
        memory_before=mem_before,
        memory_after=mem_after,
    )


# --------------------------------------------------------------------------- benchmark


def _ints(text):
    return [int(float(x)) for x in text.split(",") if x.strip()] if text else []


def plan(args):
    """Unique runs ``(layout, n_frames, n_trials)`` and the rows ``(series, frames, trials)`` they show."""
    L = args.trial_frames
    rows = [("single", n, 1) for n in _ints(args.sizes)]
    rows += [(layout, T * L, T) for layout in ("separate", "list") for T in _ints(args.trials)]
    runs = {}
    for layout, n, T in rows:
        key = (layout, n, T) if T > 1 else ("single", n, 1)  # one trial: the same call in every series
        runs.setdefault(key, []).append((SERIES[layout], n, T))
    return runs


def timeout_for(args, n_frames):
    return args.timeout + 1e-3 * args.timeout_ms_per_frame * n_frames * (1 + args.repeats)


def fit_power(rows):
    pts = sorted(
        {(r["frames_total"], r["solve_seconds"]) for r in rows if not r.get("error") and r["layout"] == "single"}
    )
    if len(pts) < 2:
        return None
    k = float(np.polyfit(np.log([a for a, _ in pts]), np.log([b for _, b in pts]), 1)[0])
    big = [(a, b) for a, b in pts if a >= 1000]
    k_big = float(np.polyfit(np.log([a for a, _ in big]), np.log([b for _, b in big]), 1)[0]) if len(big) >= 2 else None
    return {"exponent_all": k, "exponent_from_1000": k_big, "points": pts}


def main(argv=None):
    p = h.parser(__doc__, timeout=180.0, repeats=3)
    pb.add_trial_arguments(p, model="PPS", frames=None, noise_mm=1.0, sta_mm=5.0)  # sizes: --sizes and --trials
    pb.add_solver_arguments(p)
    add = p.add_argument
    add("--sizes", default="100,1000,10000,100000", help="frames of the single trials (100,1000,10000,100000)")
    add("--trials", default="1,10,100", help="numbers of trials (1,10,100; empty: none)")
    add("--trial-frames", type=int, default=1000, help="frames per trial, and the tile length of the data (1000)")
    add("--max-timed-seconds", type=float, default=20.0, help="stop repeating once the timed calls took this long (20)")
    add("--timeout-ms-per-frame", type=float, default=10.0, help="extra timeout per frame and call, in ms (10)")
    args = h.parse(p, argv, QUICK)
    gj.configure(x64=True)
    if args.worker:
        return h.worker_main(args, {"data": pb.data_task, "scale": scale_task})

    run = h.Run("scaling", args)
    runs = plan(args)
    n_max = max(n for (_, n, _) in runs)
    rows = []
    with tempfile.TemporaryDirectory(prefix="gojax-scaling-") as workdir:
        data = Path(workdir) / "markers.npy"
        print(f"{args.model}: generating {n_max} frames ({args.trial_frames}-frame tiles) ...", flush=True)
        data_info = pb.save_trial_markers(
            __file__, data, args, args.model, n_max, tile=args.trial_frames, timeout=args.timeout + 300
        )
        for (layout, n, T), shows in sorted(runs.items(), key=lambda kv: (kv[0][0] != "single", kv[0][0], kv[0][1])):
            spec = {
                "task": "scale",
                "data": str(data),
                "joints": args.model,
                "layout": layout,
                "n_frames": n,
                "n_trials": T,
                "trial_frames": args.trial_frames,
                "method": args.method,
                "batching": args.batching,
                "repeats": args.repeats,
                "max_timed_seconds": args.max_timed_seconds,
            }
            label = f"{SERIES[layout]}: {n} frames" + (f" as {T} trials" if T > 1 else "")
            res, _, attempts = h.run_worker(
                __file__, spec, timeout=timeout_for(args, n), retries=args.retries, label=label
            )
            res = res or {"error": f"hung or crashed in all {len(attempts)} attempts"}
            rows.append(dict(res, layout=layout, frames_total=n, n_trials=T, attempts=attempts, shown_as=shows))
            if not res.get("error"):
                print(
                    f"  {label}: compile {res['compile_seconds']:.2f} s, solve {res['solve_seconds']:.3f} s "
                    f"({res['ms_per_frame']:.4f} ms/frame), peak RSS {res['peak_rss_mib']:.0f} MiB, "
                    f"converged {res['converged']}/{res['n_frames']}",
                    flush=True,
                )
    ok = [r for r in rows if not r.get("error")]
    base = next(
        (r for r in ok if r["layout"] == "single" and r["frames_total"] == args.trial_frames),
        next((r for r in ok if r["layout"] == "single"), None),
    )
    for r in ok if base is not None else []:
        r["per_frame_ratio"] = r["ms_per_frame"] / base["ms_per_frame"]
    checks = []
    for r in rows:
        name = f"{SERIES[r['layout']]} {r['frames_total']}"
        checks += [c for c in [h.attempt_check(name, r["attempts"])] if c]
        checks += [f"{name}: failed ({r['error']})"] if r.get("error") else pb.summary_checks(name, r)
    checks += h.busy_check([(f"{SERIES[r['layout']]} {r['frames_total']}", r.get("other_cpu_fraction")) for r in rows])
    checks += h.digest_check(rows)
    baseline = None if base is None else {"layout": base["layout"], "frames": base["frames_total"]}
    run.finish(
        {"data": data_info, "baseline": baseline, "power_law": fit_power(rows), "rows": rows, "checks": checks},
        to_markdown,
    )
    return 0


# --------------------------------------------------------------------------- Markdown

COLUMNS = [
    "series",
    "trials",
    "frames",
    "run",
    "calls",
    "compile s",
    "solve s",
    "ms/frame",
    "per-frame ÷ baseline call",
    "frames/s",
    "peak RSS MiB",
    "RSS before solve MiB",
    "converged",
    "max abs Phi",
]


def _cells(series, n, T, i, r):
    return [
        series,
        T,
        f"{n:,}",
        i,
        r["calls"],
        f"{r['compile_seconds']:.2f}",
        f"{r['solve_seconds']:.3f}",
        f"{r['ms_per_frame']:.4f}",
        h.fmt(r.get("per_frame_ratio"), ".2f"),
        f"{r['frames_per_second']:.0f}",
        h.fmt(r["peak_rss_mib"], ".0f"),
        h.fmt(r.get("rss_before_solve_mib"), ".0f"),
        f"{r['converged']}/{r['n_frames']}",
        h.fmt(r["max_constraint_residual"], ".1e"),
    ]


def to_markdown(res) -> str:
    o, rows = res["options"], res["rows"]
    shown = sorted(
        ((series, n, T, i + 1, r) for i, r in enumerate(rows) for series, n, T in r["shown_as"]),
        key=lambda x: (list(SERIES.values()).index(x[0]), x[1]),
    )
    body = [
        h.failed_row([s, T, f"{n:,}", i], r["error"], len(COLUMNS)) if r.get("error") else _cells(s, n, T, i, r)
        for s, n, T, i, r in shown
    ]
    solver = next((r for r in rows if not r.get("error")), {})
    b = res["baseline"]
    lines = [
        f"### Scaling benchmark, {res['date'][:10]}",
        "",
        f"Synthetic {o['model']} trials (noise {o['noise_mm']:g} mm, STA {o['sta_mm']:g} mm, seed {o['seed']}; "
        f"{o['trial_frames']}-frame tiles with fresh noise each), gojax {o['method']} ({solver.get('solver_method')}, "
        f"fallback {solver.get('solver_fallback')}); each run a fresh process; solve = fastest of up to {o['repeats']} "
        f"calls after the first; baseline call: {b and b['frames']} frames. {h.machine_line(res['machine'])}",
        "",
        *h.table(COLUMNS, body, "l" + "r" * (len(COLUMNS) - 1)),
        "",
        "run: the process that measured the row; rows with the same run number are the same measurement.",
    ]
    fit = res.get("power_law")
    if fit:
        big = fit.get("exponent_from_1000")
        lines += [
            "",
            f"Power-law fit of the single-call solve times, t ~ N^k: k = {fit['exponent_all']:.2f} over all sizes"
            + (f", {big:.2f} from 1,000 frames up" if big is not None else "")
            + " (k = 1: linear).",
        ]
    lines += h.checks_lines(
        res["checks"],
        f"Checks: every frame converged with max abs Phi <= {pb.CONSTRAINT_TOL:g}; no run "
        "hung; no timing disturbed by other processes.",
    )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
