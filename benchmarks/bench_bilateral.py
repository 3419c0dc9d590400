"""Both lower limbs in one model against one limb: solve time of the bilateral model (issue 16).

    python benchmarks/bench_bilateral.py                  # PPS, 1000 frames, 5 timed rounds
    python benchmarks/bench_bilateral.py --model SSS --repeats 9
    python benchmarks/bench_bilateral.py --quick          # 200 frames, 2 rounds: the script works

The trial: ``gj.synthetic.walking_trial(joints=MODEL, n_frames=1000, side="both", noise_mm=2,
sta_mm=10, seed=0)``, the hard case of ``bench_real.py`` with both limbs (the right limb's markers
are the ``side="right"`` trial's, to the bit; the left limb moves half a gait cycle later, on the
same pelvis). Three rows, each ``gj.solve`` with the default ``gj.Solver()`` (its optimised programs:
``compilation="optimised"``) on that same trial:

* ``single right``: ``gj.synthetic.subject_model(MODEL, "right")`` (4 segments; it takes the right
  limb's and the pelvis's markers, the others are not the model's);
* ``single left``: ``subject_model(MODEL, "left")``, the other limb alone;
* ``bilateral``: ``subject_model(MODEL, "both")`` (7 segments, :func:`gojax.model.bilateral_model`).

One untimed first call per row (tracing, compilation; its seconds and
``Solution.timing.compile_seconds`` reported), then ``--repeats`` timed *rounds*, each timing one
call of every row in turn (``_harness.time_call``, blocked on the result), so that load from other
processes falls on the rows alike; the figure per row is the median over the rounds (min too).
Ratio = bilateral median / single-right median (issue 16's target: <= 2.5), and bilateral /
(single right + single left), the two limbs solved apart.

Per row, from the fastest call's :class:`gojax.Solution` (``bench_real.solution_row``): converged
frames, frames the fallback re-solved, iterations (``Solution.steps``: median, nearest-rank 99th
and 99.9th percentile, max; a P model's spherical first stage not counted), max |Phi| and marker RMS.

Writes ``benchmarks/results/bilateral.json`` and ``bilateral.md`` (also printed), or ``--out DIR``.
Timings on a shared machine are indicative: the "other processes" share of the CPUs is recorded
per call and a row whose every call was disturbed is flagged.
"""

from __future__ import annotations

import faulthandler
import sys
import time

import numpy as np
from bench_real import CONSTRAINT_TOL, solution_row

import _harness as h
import gojax as gj

QUICK = {"repeats": 2, "frames": 200}
#: issue 16's acceptance figure: the bilateral solve within this factor of the single-limb one
TARGET_RATIO = 2.5
NOISE_MM, STA_MM = 2.0, 10.0
ROWS = (("single right", "right"), ("single left", "left"), ("bilateral", "both"))


def _timed(first_seconds, calls) -> h.Timed:
    """The rounds' calls of one row as one :class:`_harness.Timed` (the fastest call's result kept)."""
    seconds = [c.seconds[0] for c in calls]
    best = calls[int(np.argmin(seconds))].result
    return h.Timed(first_seconds, seconds, [c.other_cpu[0] for c in calls], best)


def measure(args) -> dict:
    t0 = time.perf_counter()
    _, trial, _ = gj.synthetic.walking_trial(
        joints=args.model, n_frames=args.frames, side="both", noise_mm=NOISE_MM, sta_mm=STA_MM, seed=args.seed
    )
    generation = time.perf_counter() - t0
    models = {name: gj.synthetic.subject_model(args.model, side) for name, side in ROWS}
    timings = {name: [] for name, _ in ROWS}

    def caller(name):
        def call():
            sol = gj.solve(models[name], trial, gj.Solver(compilation="optimised"))
            timings[name].append(sol.timing)
            return sol

        return call

    first = {}
    for name, _ in ROWS:  # first calls: compile
        print(f"  {name}: first call (compiles) ...", flush=True)
        w = h.time_call(caller(name), warmup=0, repeats=1)
        first[name] = w.seconds[0]
    rounds = {name: [] for name, _ in ROWS}
    for r in range(args.repeats):
        for name, _ in ROWS:
            rounds[name].append(h.time_call(caller(name), warmup=0, repeats=1))
        print(
            f"  round {r + 1}/{args.repeats}: "
            + ", ".join(f"{n} {1e3 * rounds[n][-1].seconds[0]:.1f} ms" for n, _ in ROWS),
            flush=True,
        )
    rows = []
    for name, side in ROWS:
        t = _timed(first[name], rounds[name])
        m = models[name]
        row = {
            "row": name,
            "side": side,
            "segments": m.n_segments,
            "markers": m.n_markers,
            "constraints": m.n_constraints,
            "unknowns": 12 * m.n_segments,
            **solution_row(t.result),
            "first_call_seconds": t.first_seconds,
            "compile_seconds": timings[name][0].compile_seconds,
            "first_call_timing": timings[name][0],
            "solve_ms_median": 1e3 * t.median,
            "solve_ms_min": 1e3 * t.min,
            "ms_per_frame_median": 1e3 * t.median / args.frames,
            "timed_seconds": t.seconds,
            "other_cpu_fraction": t.other_cpu,
            "disturbed": t.disturbed,
            "gojax_source": h.source_digest(),
        }
        rows.append(row)
        print(
            f"  {name:12}: {row['converged']}/{row['frames_with_markers']} converged, fallback "
            f"{row['fallback_frames']}, iterations median {row['iterations_median']:g} p99.9 {row['iterations_p999']} "
            f"max {row['iterations_max']}, {row['solve_ms_median']:.1f} ms median, compile "
            f"{row['compile_seconds']:.1f} s",
            flush=True,
        )
    by = {r["row"]: r for r in rows}
    ratio = by["bilateral"]["solve_ms_median"] / by["single right"]["solve_ms_median"]
    ratio_min = by["bilateral"]["solve_ms_min"] / by["single right"]["solve_ms_min"]
    apart = by["bilateral"]["solve_ms_median"] / (
        by["single right"]["solve_ms_median"] + by["single left"]["solve_ms_median"]
    )
    return {
        "trial": {
            "description": f"gj.synthetic.walking_trial(joints={args.model!r}, n_frames={args.frames}, side='both', "
            f"noise_mm={NOISE_MM:g}, sta_mm={STA_MM:g}, seed={args.seed})",
            "frames": args.frames,
            "labels": len(trial.labels),
            "generation_seconds": generation,
        },
        "rows": rows,
        "ratio_median": ratio,
        "ratio_min": ratio_min,
        "ratio_to_both_apart": apart,
    }


def checks_for(res) -> list:
    checks = []
    for r in res["rows"]:
        if r["converged"] < r["frames_with_markers"]:
            checks.append(f"{r['row']}: {r['frames_with_markers'] - r['converged']} frames not converged")
        if r["max_constraint_residual"] is not None and r["max_constraint_residual"] > CONSTRAINT_TOL:
            checks.append(f"{r['row']}: max |Phi| {r['max_constraint_residual']:.1e} > {CONSTRAINT_TOL:g}")
    checks += h.busy_check([(r["row"], min(r["other_cpu_fraction"])) for r in res["rows"]])
    checks += h.digest_check(res["rows"])
    return checks


COLUMNS = [
    "row",
    "segments",
    "converged",
    "fallback",
    "iter. median",
    "p99",
    "p99.9",
    "max",
    "max abs Phi",
    "marker RMS mm",
    "solve ms median",
    "solve ms min",
    "first call s",
    "compile s",
]


def _cells(r):
    return [
        r["row"],
        f"{r['segments']}",
        f"{r['converged']}/{r['frames_with_markers']}",
        f"{r['fallback_frames']}",
        f"{r['iterations_median']:g}",
        f"{r['iterations_p99']}",
        f"{r['iterations_p999']}",
        f"{r['iterations_max']}",
        h.fmt(r["max_constraint_residual"], ".1e"),
        h.fmt(r["marker_rms_mm"], ".2f"),
        f"{r['solve_ms_median']:.1f}",
        f"{r['solve_ms_min']:.1f}",
        f"{r['first_call_seconds']:.1f}",
        f"{r['compile_seconds']:.1f}",
    ]


def to_markdown(res) -> str:
    o = res["options"]
    met = res["ratio_median"] <= TARGET_RATIO
    scale = "" if o["frames"] == 1000 else f" (this run has {o['frames']} frames, not the criterion's 1000)"
    lines = [
        f"### Bilateral benchmark, {res['date'][:10]}",
        "",
        f"`gj.solve` (default `gj.Solver()`, its optimised programs) on {res['trial']['description']}: the {o['model']} model of one limb "
        f"and of both limbs on the same markers. One untimed first call per row, then {o['repeats']} timed rounds "
        f"(one call of every row per round). {h.machine_line(res['machine'])}",
        "",
        *h.table(COLUMNS, [_cells(r) for r in res["rows"]], "l" + "r" * (len(COLUMNS) - 1)),
        "",
        f"Ratio bilateral / single right: **{res['ratio_median']:.2f}** (medians; {res['ratio_min']:.2f} of the "
        f"minima); bilateral / (single right + single left): {res['ratio_to_both_apart']:.2f}.",
        "",
        f"- Issue 16: the bilateral solve within {TARGET_RATIO:g}x of the single-limb one, after compile: "
        f"**{'met' if met and not scale else 'not met' if not met else 'indicative'}**{scale}.",
        "",
        "Columns: as `bench_real.py` (iterations = `Solution.steps` over the frames: the main method's plus, on a "
        "fallback frame, the fallback's; a P model's spherical first stage not counted). first call s = the row's "
        "first call (tracing and compiling its programs, no persistent cache); compile s = that call's "
        "`Solution.timing.compile_seconds`.",
    ]
    lines += h.checks_lines(
        res["checks"],
        f"Checks: every frame converged with max abs Phi <= {CONSTRAINT_TOL:g}; no timing disturbed by other "
        "processes; the same gojax sources throughout.",
    )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = h.parser(__doc__, repeats=5)
    add = p.add_argument
    add("--model", default="PPS", help="joint model of both rows (default PPS)")
    add("--frames", type=int, default=1000, help="frames of the synthetic trial (default 1000)")
    add("--seed", type=int, default=0, help="seed of the noise and artefact (default 0)")
    add("--timeout", type=float, default=1800.0, help="abort with a Python stack dump after this many s (1800)")
    args = h.parse(p, argv, QUICK)
    gj.configure(x64=True)
    args.model = args.model.strip().upper()
    gj.parse_joint_model(args.model)
    faulthandler.dump_traceback_later(args.timeout, exit=True)
    run = h.Run("bilateral", args)
    print(f"bench_bilateral: {args.model}, {args.frames} frames, {args.repeats} rounds", flush=True)
    result = measure(args)
    faulthandler.cancel_dump_traceback_later()
    result["target_ratio"] = TARGET_RATIO
    result["met"] = bool(result["ratio_median"] <= TARGET_RATIO and args.frames == 1000)
    result["checks"] = checks_for(result)
    run.finish(result, to_markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
