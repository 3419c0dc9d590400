"""Core benchmark: every gojax method (and batching) on a synthetic gait trial, against a
per-frame SLSQP reference.

    python benchmarks/bench_core.py                      # 1000-frame UHS trial, noise 2 mm, STA 10 mm
    python benchmarks/bench_core.py --frames 200 --model SSS --slsqp-frames 10
    python benchmarks/bench_core.py --quick              # 100 frames, 1 repeat, 5 SLSQP frames, batching map

Rows: ``auto`` (``gj.Solver()``: rigid SQP, with the KKT-Newton and augmented-Lagrangian
fallbacks where a frame needs them), ``sqp`` (rigid SQP alone), and ``kkt`` and ``al`` (one
per-frame method alone) under every ``--batchings``. Each row runs in a fresh Python process
(``_harness.run_worker``: cold compile, killed and retried if it hangs) and is timed by
``_harness.time_call``: the first ``gj.solve`` call, then the fastest of ``--repeats`` more.
A sample of frames is then solved one at a time by scipy's SLSQP (``reference_slsqp.py``).

Writes ``benchmarks/results/core.json`` and ``core.md`` (or ``--out DIR``) and prints the
Markdown table. See ``benchmarks/README.md`` for the meaning of every column.
"""

from __future__ import annotations

import faulthandler
import hashlib
import sys
import tempfile
from pathlib import Path

import numpy as np

import _harness as h
import _problems as pb
import gojax as gj

BATCHINGS = ("vmap", "map", "scan")
#: the row every other row's q is compared with (the first row that ran, when it did not)
REFERENCE = ("kkt", "map")
QUICK = {"frames": 100, "repeats": 1, "slsqp_frames": 5, "batchings": "map", "busy_retries": 0}


def configurations(methods, batchings):
    """``(method, batching)`` rows: kkt and al under every batching, the others once (batching
    is a field of the per-frame methods only)."""
    for m in methods:
        yield from ((m, b) for b in batchings) if m in ("kkt", "al") else [(m, None)]


def gojax_task(spec):
    """Worker task: time one method on the whole trial; q comes back as an array."""
    model, markers = pb.load_problem(spec)
    solver = pb.solver_for(spec["method"], spec["batching"])
    sol, row = pb.time_solve(
        lambda: gj.solve(model, markers, solver), solver, markers.shape[0], repeats=spec["repeats"]
    )
    row.update(method=spec["method"], batching=spec["batching"], converged_fraction=row["converged"] / row["n_frames"])
    return row, {"q": np.asarray(sol.q)}


def measure(args, spec):
    """One row: in this process (``--in-process``) or in a fresh one. A worker timed while
    other processes used more than ``BUSY_FRACTION`` of the CPUs is run again up to
    ``--busy-retries`` times and the least disturbed run kept. Returns ``(row, q or None)``."""
    name = f"{spec['method']}/{spec['batching'] or '–'}"
    if args.in_process:
        row, arrays = gojax_task(spec)
        return dict(row, error=None, attempts=[]), arrays["q"]
    attempts, best = [], None
    for attempt in range(1 + max(0, args.busy_retries)):
        row, arrays, tries = h.run_worker(__file__, spec, timeout=args.timeout, retries=args.retries, label=name)
        attempts += tries
        if row is None or row.get("error"):
            best = best or (row or {"error": f"hung or crashed in all {len(tries)} attempts"}, None)
            break
        if best is None or (row["other_cpu_fraction"] or 0) < (best[0]["other_cpu_fraction"] or 0):
            best = (row, arrays["q"])
        if (row["other_cpu_fraction"] or 0) <= h.BUSY_FRACTION or attempt == args.busy_retries:
            break
        print(
            f"  {name}: other processes used {100 * row['other_cpu_fraction']:.0f}% of the CPUs; re-running", flush=True
        )
    row, q = best
    return dict(row, method=spec["method"], batching=spec["batching"], attempts=attempts), q


def run_slsqp(args, model, markers, frames):
    """SLSQP on ``frames``, re-run (``--busy-retries``) while disturbed; the least disturbed run is kept."""
    from reference_slsqp import SlsqpReference

    # this process has no parent to kill it: if the eager initial guess wedges XLA, say so and exit
    if args.timeout:
        faulthandler.dump_traceback_later(args.timeout * (1 + max(0, args.busy_retries)), exit=True)
    ref, best = SlsqpReference(model), None
    q0, determined = pb.initial_guesses(model, markers[frames])
    for attempt in range(1 + max(0, args.busy_retries)):
        meter = h.CpuMeter()
        out = [
            ref.solve(markers[k], q0[i], ftol=args.slsqp_ftol, maxiter=args.slsqp_maxiter) for i, k in enumerate(frames)
        ]
        other = meter.other_fraction()
        if best is None or (other or 0) < (best[1] or 0):
            best = (out, other)
        if (other or 0) <= h.BUSY_FRACTION or attempt == args.busy_retries:
            break
        print(f"  SLSQP: other processes used {100 * other:.0f}% of the CPUs; re-running", flush=True)
    faulthandler.cancel_dump_traceback_later()
    out, other = best
    info = [
        dict(i, frame=int(k), initial_pose_determined=bool(np.all(d)))
        for (_, _, i), k, d in zip(out, frames, determined)
    ]
    secs, nit = np.array([i["seconds"] for i in info]), np.array([i["nit"] for i in info])
    cres = np.array([i["constraint_residual"] for i in info])
    messages = [i["message"] for i in info]
    return (
        ref,
        np.stack([q for q, _, _ in out]),
        np.array([f for _, f, _ in out]),
        {
            "frames": frames.tolist(),
            "ftol": args.slsqp_ftol,
            "maxiter": args.slsqp_maxiter,
            "compile_seconds": ref.compile_seconds,
            "ms_per_frame": 1e3 * float(secs.mean()),
            "ms_per_frame_median": 1e3 * float(np.median(secs)),
            "ms_per_frame_max": 1e3 * float(secs.max()),
            "frames_per_second": 1.0 / float(secs.mean()),
            "max_steps": int(nit.max()),
            "mean_steps": float(nit.mean()),
            "mean_nfev": float(np.mean([i["nfev"] for i in info])),
            "converged_fraction": float(np.mean(np.array([i["success"] for i in info]) & (cres <= pb.CONSTRAINT_TOL))),
            "max_constraint_residual": float(cres.max()),
            "messages": {m: messages.count(m) for m in sorted(set(messages))},
            "per_frame": info,
            "other_cpu_fraction": other,
        },
    )


def compare_with_slsqp(rows, qs, q_ref, ref, markers, frames, q_s, f_s, slsqp):
    """Every gojax row against SLSQP on its frames: objective difference, q difference, speed."""
    for row in rows:
        q = qs.get((row["method"], row["batching"]))
        if q is None:
            continue
        rel = (np.array([ref.objective(q[k], markers[k]) for k in frames]) - f_s) / np.abs(f_s)
        row.update(
            rel_objective_diff_vs_slsqp=float(np.nanmax(rel)),  # > 0: gojax higher somewhere
            rel_objective_diff_vs_slsqp_min=float(np.nanmin(rel)),
            max_dq_vs_slsqp=float(np.nanmax(np.abs(q[frames] - q_s))),
            speedup_vs_slsqp=slsqp["ms_per_frame"] / row["ms_per_frame"],
            speedup_vs_slsqp_median=slsqp["ms_per_frame_median"] / row["ms_per_frame"],
        )
    if q_ref is not None:
        rel = (np.array([ref.objective(q_ref[k], markers[k]) for k in frames]) - f_s) / np.abs(f_s)
        slsqp["max_dq_vs_ref"] = float(np.nanmax(np.abs(q_s - q_ref[frames])))
        slsqp["rel_objective_diff_ref_minus_slsqp"] = {
            "min": float(rel.min()),
            "median": float(np.median(rel)),
            "max": float(rel.max()),
        }


def main(argv=None):
    p = h.parser(__doc__, timeout=120.0, repeats=3, busy_retries=1)
    pb.add_trial_arguments(p, model="UHS", frames=1000, noise_mm=2.0, sta_mm=10.0)
    add = p.add_argument
    add("--slsqp-frames", type=int, default=30, help="evenly spaced frames solved by SLSQP (30; 0 skips)")
    add("--slsqp-ftol", type=float, default=1e-15)
    add("--slsqp-maxiter", type=int, default=1000)
    add("--methods", default="sqp,kkt,al,auto", help="gojax methods (default sqp,kkt,al,auto)")
    add("--batchings", default=",".join(BATCHINGS), help="batchings of kkt and al (default vmap,map,scan)")
    add("--in-process", action="store_true", help="every row in this process (no timeout, no isolation)")
    args = h.parse(p, argv, QUICK)
    gj.configure(x64=True)
    if args.worker:
        return h.worker_main(args, {"gojax": gojax_task})

    run = h.Run("core", args)
    markers, _, _ = pb.trial_markers(args.model, args.frames, args.noise_mm, args.sta_mm, args.seed)
    model = gj.synthetic.subject_model(args.model, "right")
    F = markers.shape[0]
    print(
        f"gojax core benchmark: {args.model}, {F} frames, noise {args.noise_mm} mm, STA {args.sta_mm} mm, "
        f"{model.n_markers} markers, {12 * model.n_segments} coordinates, {model.n_constraints} constraints",
        flush=True,
    )
    rows, qs = [], {}
    with tempfile.TemporaryDirectory(prefix="gojax-core-") as tmp:
        np.save(Path(tmp) / "markers.npy", markers)
        base = {"task": "gojax", "joints": args.model, "data": str(Path(tmp) / "markers.npy"), "repeats": args.repeats}
        for method, batching in configurations(pb.resolve_methods(args.methods), args.batchings.split(",")):
            row, q = measure(args, dict(base, method=method, batching=batching))
            rows.append(row)
            name = f"{method:4s}/{batching or '–':4s}"
            if row.get("error"):
                print(f"  {name}  FAILED: {row['error']}", flush=True)
                continue
            qs[(method, batching)] = q
            print(
                f"  {name}  compile {row['compile_seconds']:6.2f} s  solve {row['solve_seconds']:7.3f} s  converged "
                f"{row['converged_fraction']:.3f}  max|Phi| {row['max_constraint_residual']:.1e}",
                flush=True,
            )
    reference = REFERENCE if REFERENCE in qs else next(iter(qs), None)
    q_ref = qs.get(reference)
    for row in rows:
        q = qs.get((row["method"], row["batching"]))
        row["max_dq_vs_ref"] = float(np.nanmax(np.abs(q - q_ref))) if q is not None else None

    frames, slsqp = pb.sample_frames(F, args.slsqp_frames), None
    if frames.size:
        print(f"  SLSQP on {frames.size} frames ...", flush=True)
        ref, q_s, f_s, slsqp = run_slsqp(args, model, markers, frames)
        slsqp["objective"] = f_s
        compare_with_slsqp(rows, qs, q_ref, ref, markers, frames, q_s, f_s, slsqp)

    checks = []
    for row in rows:
        name = f"{row['method']}/{row['batching'] or '–'}"
        checks += [c for c in [h.attempt_check(name, row["attempts"])] if c]
        checks += [f"{name}: failed ({row['error']})"] if row.get("error") else pb.summary_checks(name, row)
    if slsqp is not None and slsqp["converged_fraction"] < 1.0:
        checks.append(f"SLSQP: converged on {slsqp['converged_fraction']:.0%} of its frames {slsqp['messages']}")
    checks += h.busy_check(
        [(f"{r['method']}/{r['batching'] or '–'}", r.get("other_cpu_fraction")) for r in rows]
        + ([("SLSQP", slsqp["other_cpu_fraction"])] if slsqp else [])
    )
    checks += h.digest_check(rows)
    config = {
        "model": args.model,
        "frames": F,
        "noise_mm": args.noise_mm,
        "sta_mm": args.sta_mm,
        "seed": args.seed,
        "repeats": args.repeats,
        "n_markers": model.n_markers,
        "n_coordinates": 12 * model.n_segments,
        "n_constraints": model.n_constraints,
        "reference": "/".join(map(str, reference or ())),
        "markers_sha256": hashlib.sha256(np.ascontiguousarray(markers, dtype=np.float64).tobytes()).hexdigest(),
    }
    run.finish({"config": config, "rows": rows, "slsqp": slsqp, "checks": checks}, to_markdown)
    return 0


# --------------------------------------------------------------------------- Markdown

COLUMNS = [
    "method",
    "batching",
    "compile s",
    "solve s",
    "ms/frame",
    "frames/s",
    "max steps",
    "mean steps",
    "converged",
    "max abs Phi",
    "max abs(q − q_ref)",
    "max rel Δf vs SLSQP",
    "× SLSQP speed",
]


def _cells(row):
    return [
        row["method"],
        row["batching"] or "–",
        f"{row['compile_seconds']:.2f}",
        f"{row['solve_seconds']:.3f}",
        f"{row['ms_per_frame']:.3f}",
        f"{row['frames_per_second']:.0f}",
        row["max_steps"],
        f"{row['mean_steps']:.2f}",
        f"{row['converged_fraction']:.3f}",
        h.fmt(row["max_constraint_residual"], ".1e"),
        h.fmt(row.get("max_dq_vs_ref"), ".1e"),
        h.fmt(row.get("rel_objective_diff_vs_slsqp"), ".1e"),
        h.fmt(row.get("speedup_vs_slsqp"), ".0f"),
    ]


def to_markdown(r) -> str:
    c, s = r["config"], r["slsqp"]
    body = [
        h.failed_row([x["method"], x["batching"] or "–"], x["error"], len(COLUMNS)) if x.get("error") else _cells(x)
        for x in r["rows"]
    ]
    if s is not None:
        body.append(
            [
                "SLSQP (scipy, per frame)",
                f"{len(s['frames'])} frames",
                f"{s['compile_seconds']:.2f}",
                "–",
                f"{s['ms_per_frame']:.1f}",
                f"{s['frames_per_second']:.0f}",
                s["max_steps"],
                f"{s['mean_steps']:.1f}",
                f"{s['converged_fraction']:.3f}",
                f"{s['max_constraint_residual']:.1e}",
                h.fmt(s.get("max_dq_vs_ref"), ".1e"),
                "0",
                "1",
            ]
        )
    lines = [
        f"### Core benchmark, {r['date'][:10]}",
        "",
        f"Synthetic {c['model']} trial, {c['frames']} frames, noise {c['noise_mm']:g} mm, STA {c['sta_mm']:g} mm "
        f"(seed {c['seed']}; {c['n_markers']} markers, {c['n_coordinates']} coordinates, {c['n_constraints']} "
        f"constraints). Solve = fastest of {c['repeats']} after the first call; max |q − q_ref| against "
        f"{c['reference'] or '–'}. {h.machine_line(r['machine'])}",
        "",
        *h.table(COLUMNS, body, "ll" + "r" * (len(COLUMNS) - 2)),
    ]
    if s is not None:
        rel = s.get("rel_objective_diff_ref_minus_slsqp")
        lines += [
            "",
            f"SLSQP (ftol {s['ftol']:g}, maxiter {s['maxiter']}, from gojax's marker-based initial guess) on "
            f"{len(s['frames'])} evenly spaced frames: {s['ms_per_frame']:.1f} ms/frame mean, "
            f"{s['ms_per_frame_median']:.1f} median, {s['ms_per_frame_max']:.1f} max; {s['mean_steps']:.1f} iterations "
            f"and {s['mean_nfev']:.1f} objective evaluations per frame on average; exit messages {s['messages']}. "
            + (
                f"Relative objective difference ({c['reference']} − SLSQP)/SLSQP over those frames: min {rel['min']:.1e}, "
                f"median {rel['median']:.1e}, max {rel['max']:.1e}."
                if rel
                else ""
            ),
        ]
    lines += h.checks_lines(
        r["checks"], f"Checks: every frame of every method converged, max |Phi| <= {pb.CONSTRAINT_TOL:g}."
    )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
