"""OpenSim 4.6 inverse kinematics against gojax on OpenSim's subject01 walk, side by side.

    pip install ".[opensim]"                 # gojax plus OpenSim 4.6 from PyPI (optional)
    python benchmarks/bench_opensim.py       # OpenSim IK + gojax SSS and PPS, in one process
    python benchmarks/bench_opensim.py --model PPS --method kkt --repeats 5
    python benchmarks/bench_opensim.py --quick                 # SSS, 1 repeat, 2 copies

Both solve the frames of ``subject01_walk1.trc`` inside the ``time_range`` of OpenSim's own
``subject01_Setup_IK.xml`` (0.4-1.6 s: 73 frames at 60 Hz), read from ``../shared/data`` beside
the project (the script says so and exits when it is absent; nothing is copied).

OpenSim (when ``import opensim`` works; otherwise the script says why and runs the gojax half):

* ``InverseKinematicsTool.run()`` on a temporary copy of the setup whose model, marker and
  output paths are absolute (outputs go to a temporary folder): the whole tool, i.e. loading
  the scaled gait2354 model and the TRC, solving and writing the .mot and marker-error .sto;
* the raw solver loop: ``InverseKinematicsSolver`` with the tool's own ``MarkersReference`` and
  coordinate references (``populateReferences``), ``assemble`` at the first frame, then
  ``track`` frame after frame; only ``assemble`` and ``track`` are timed.

gojax: the real-data pipeline of ``gojax solve`` (``gj.calibrate_static`` on the static trial
with the walk's labels, ``Calibration.prepare``, ``gj.solve``), timed per joint model with
``gj.Solver(compilation="optimised")`` (the default solver's optimised programs; or ``--method``); first call (compilation + solve) and the fastest of
``--repeats`` later calls (``_harness.time_call``), results ready. ``gj.solve`` pads a trial's
frames to a bucket length and every segment's markers to 8 slots, so that trials share
compiled programs; the same solve without padding
(``gj.Solver(padding=gj.Padding(frames=False, marker_slots=0))``) is timed too, and so is
one ``gj.solve`` call on ``--copies`` copies of the walk as a list of trials.

Writes ``benchmarks/results/opensim.json`` and ``opensim.md`` (or ``--out DIR``) and prints the
Markdown table. See the "bench_opensim.py" section of ``benchmarks/README.md``.
"""

from __future__ import annotations

import dataclasses
import faulthandler
import sys
import time
from pathlib import Path

import numpy as np

import _harness as h
import _problems as pb
import gojax as gj
from _opensim import DATA, MODEL, SETUP, STATIC, TIME_TOL, WALK, import_opensim, opensim_half, parse_setup, rms_mm

QUICK = {"model": "SSS", "repeats": 1, "busy_retries": 0, "copies": 2}


def _nanmax(x):
    x = np.asarray(x, dtype=float)
    return float(np.nanmax(x)) if np.any(np.isfinite(x)) else float("nan")


# --------------------------------------------------------------------------- gojax


def _row(jm, c, name, sols, calibrate_s, t: h.Timed, first_timing) -> dict:
    """A table row: the outcome of the solutions (pooled over their frames; marker and
    constraint figures over the converged frames) and their timing."""

    def cat(field):
        return np.concatenate([np.asarray(getattr(s, field)) for s in sols])

    ok, q = cat("converged"), cat("q")
    mr_all, cr_all = cat("marker_residual"), cat("constraint_residual")
    mr, cr = mr_all[ok], cr_all[ok]
    return {
        "model": jm,
        "variant": name,
        "trials": len(sols),
        "frames": int(q.shape[0]),
        "frames_solved": int(np.sum(np.all(np.isfinite(q), axis=(1, 2)))),
        "converged": int(ok.sum()),
        "used_fallback": int(np.sum(cat("used_fallback"))),
        "max_steps": int(np.max(cat("steps"))),
        "max_constraint_residual": _nanmax(cr) if cr.size else None,
        "max_constraint_residual_all_frames": _nanmax(cr_all),
        "marker_rms_mm_all_frames": rms_mm(mr_all**2),
        "markers": list(c.model.marker_labels),
        "n_markers": int(c.model.n_markers),
        "n_coordinates": int(c.model.n_segments * 12),
        "n_constraints": int(c.model.n_constraints),
        "marker_rms_mm": rms_mm(mr**2),
        "marker_max_mm": 1e3 * _nanmax(mr),
        "frame_rms_mm_max": 1e3 * _nanmax(np.sqrt(np.nanmean(mr**2, axis=1))) if mr.size else float("nan"),
        "calibrate_s": calibrate_s,
        "hip_centre_method": c.hip_centre_method,
        "knee_axis_method": c.knee_axis_method,
        "marker_weights": sorted({float(x) for x in np.asarray(c.model.marker_weights)}),
        "first_call_s": t.first_seconds,
        "compile_s": t.compile_seconds,
        "first_call_timing": first_timing,
        "solve_s": t.min,
        "all_s": t.seconds,
        "other_cpu_fraction": t.other_cpu,
        "disturbed": t.disturbed,
        "ms_per_frame": 1e3 * t.min / q.shape[0],
        "report": [x.report() for x in sols],
    }


def gojax_half(data: Path, args, time_range, progress=print) -> dict:
    """Calibrate on the static, solve the walk's frames in ``time_range`` with ``gj.solve``."""
    import jax

    solver = pb.solver_for(args.method)
    unpadded = dataclasses.replace(solver, padding=gj.Padding(frames=False, marker_slots=0))
    trial, _, axes = gj.load_standard(data / WALK)
    static, _, _ = gj.load_standard(data / STATIC)
    t0, t1 = time_range
    sel = np.flatnonzero((trial.time >= t0 - TIME_TOL) & (trial.time <= t1 + TIME_TOL))
    out = {
        "frame_times": trial.time[sel],
        "first_frame": int(sel[0]),
        "last_frame": int(sel[-1]),
        "axes": axes.reason,
        "method": args.method,
        "solver": pb.describe_solver(solver),
        "rows": [],
    }
    # (row name, solver, copies): copies > 1 is one gj.solve call on a list of that many copies of the walk (a lab
    # solving many trials at once), timed per frame of all copies and pooled over them
    variants = [("gj.solve", solver, 1)] + ([("gj.solve, unpadded", unpadded, 1)] if not args.no_unpadded else [])
    variants += [(f"gj.solve, {args.copies} trials in one call", solver, args.copies)] if args.copies > 1 else []
    for jm in args.models:
        a = time.perf_counter()
        c = gj.calibrate_static(static, jm, labels=trial.labels)
        calibrate_s = time.perf_counter() - a
        tr = c.prepare(trial).frames(int(sel[0]), int(sel[-1]) + 1)
        for name, s, copies in variants:
            progress(f"gojax {jm} {name}: solving {copies * tr.n_frames} frames (1 + {args.repeats} calls) ...")
            jax.clear_caches()  # cold compile for every row (SSS and the first stage of PPS share a program)
            first = []

            def call(model=c.model, tr=tr, s=s, copies=copies, first=first):
                sols = gj.solve(model, [tr] * copies, s) if copies > 1 else [gj.solve(model, tr, s)]
                if not first:
                    first.append(sols[0].timing)
                return sols

            t = h.time_call(call, warmup=1, repeats=args.repeats, busy_retries=args.busy_retries)
            out["rows"].append(_row(jm, c, name, t.result, calibrate_s, t, first[0]))
    return out


# --------------------------------------------------------------------------- report


def _ratio(x):
    if x is None or not np.isfinite(x):
        return "–"
    return f"{x:.0f}" if x >= 10 else f"{x:.1f}" if x >= 1 else f"{x:.2f}" if x >= 0.1 else f"{x:.3f}"


COLUMNS = [
    "solver",
    "model",
    "markers",
    "frames",
    "converged",
    "max abs Phi",
    "first call s",
    "best s",
    "ms/frame",
    "marker RMS mm (own markers)",
    "marker RMS mm (gojax's markers)",
    "max frame RMS mm",
    "OpenSim tool ÷ this",
    "OpenSim solver ÷ this",
]


def _opensim_rows(o) -> list:
    t, s = o["tool"], o["solver"]
    tool_ms, solver_ms, common = t["ms_per_frame"], s["ms_per_frame"], o.get("marker_rms_mm_gojax_markers")
    desc = f"gait2354 scaled, {o['nq']} coordinates"
    return [
        [
            "OpenSim `InverseKinematicsTool.run()` (whole tool, files)",
            desc,
            o["n_markers"],
            t["frames"],
            t["frames"],
            "–",
            f"{t['first_s']:.3f}",
            f"{t['best_s']:.3f}",
            f"{tool_ms:.2f}",
            h.fmt(t["marker_rms_mm_from_sto"], ".2f"),
            h.fmt(common, ".2f"),
            h.fmt(s["frame_rms_mm_max"], ".1f"),
            "1.0",
            _ratio(solver_ms / tool_ms),
        ],
        [
            "OpenSim `InverseKinematicsSolver` assemble + track",
            desc,
            o["n_markers"],
            o["frames"],
            o["frames"],
            "–",
            f"{s['first_s']:.3f}",
            f"{s['best_s']:.3f}",
            f"{solver_ms:.2f}",
            f"{s['marker_rms_mm']:.2f}",
            h.fmt(common, ".2f"),
            f"{s['frame_rms_mm_max']:.1f}",
            _ratio(tool_ms / solver_ms),
            "1.0",
        ],
    ]


def _gojax_cells(r, tool_ms, solver_ms) -> list:
    ms = r["ms_per_frame"]
    return [
        f"gojax `{r['variant']}`",
        f"{r['model']}, {r['n_coordinates']} coordinates, {r['n_constraints']} constraints",
        r["n_markers"],
        r["frames"],
        r["converged"],
        h.fmt(r["max_constraint_residual"], ".1e"),
        f"{r['first_call_s']:.2f}",
        f"{r['solve_s']:.3f}",
        f"{ms:.2f}",
        f"{r['marker_rms_mm']:.2f}",
        f"{r['marker_rms_mm']:.2f}",
        f"{r['frame_rms_mm_max']:.1f}",
        _ratio(tool_ms / ms if tool_ms else None),
        _ratio(solver_ms / ms if solver_ms else None),
    ]


def _opensim_note(res, o) -> str:
    t, s = o["tool"], o["solver"]
    return (
        f"OpenSim: the scaled gait2354 model ({o['nq']} coordinates, both legs, pelvis and torso, {o['n_constraints']} "
        f"kinematic constraints) with Setup_IK.xml's {o['n_markers']} weighted marker tasks (weights 0.1-10) and "
        f"{o['n_coordinate_tasks']} coordinate tasks (subtalar and mtp held at their defaults, weight 1000), accuracy "
        f'{o["info"]["accuracy"]}. "Converged" counts the frames solved without an exception (OpenSim raises when a '
        f"frame fails to assemble or track); it has no constraint residual (joint coordinates, no kinematic constraints "
        f"in this model). Each frame is solved by Simbody's assembler warm-started from the previous frame, one after "
        f"another, on one thread. The tool timing ({t['ms_per_frame']:.2f} ms/frame) includes loading the model and the "
        f"TRC and writing the .mot and .sto (log level {res['opensim_log_level']!r}, so no per-frame log lines); the "
        f"solver loop ({s['ms_per_frame']:.2f} ms/frame) times only `assemble` ({1e3 * s['assemble_s']:.1f} ms, first "
        f"frame) and `track` (the rest). Its marker RMS is over the {o['n_markers']} markers, unweighted, as in the "
        f"tool's marker-error file; the column \"gojax's markers\" recomputes it on the markers of gojax's model. The "
        f"tool's .mot differs from the `subject01_walk1_ik.mot` shipped with the data by at most "
        f"{h.fmt(t['max_abs_diff_vs_shipped_ik_mot'], '.2g')} (deg or m)."
    )


def _gojax_notes(rows) -> list:
    r = rows[0]
    return [
        f"gojax: natural-coordinate right-limb model (pelvis, thigh, shank, foot; {r['n_coordinates']} coordinates) "
        f"calibrated on `subject01_static.trc` (hip centre: {r['hip_centre_method']}, knee axis: {r['knee_axis_method']}), "
        f"its own {r['n_markers']} markers ({', '.join(r['markers'])}), marker weights "
        f"{', '.join(f'{w:g}' for w in r['marker_weights'])}; all frames solved in one batched call; marker RMS pooled "
        f"over its markers and the converged frames; max abs Phi over the converged frames (mixed units: m, m², "
        f"unitless). Calibration took "
        + ", ".join(f"{x['model']} {x['calibrate_s']:.2f} s" for x in rows if x["variant"] == "gj.solve")
        + " (not in ms/frame). Compile = first call − best: "
        + ", ".join(f"{x['model']} {x['variant']} {x['compile_s']:.1f} s" for x in rows)
        + ".",
        "`gj.solve` (what `gojax solve` runs) pads the frames to a bucket length (at most 1/8 more) and every "
        "segment's markers to 8 slots, so that trials of other lengths and marker sets share its compiled programs, "
        "and solves the padding too; `unpadded` is the same call with `gj.Padding(frames=False, marker_slots=0)`. For "
        "a P model it solves a spherical-joint stage first, then the model; the frames the rigid SQP does not converge "
        "on are solved again by the KKT-Newton and augmented-Lagrangian fallbacks: "
        + "; ".join(
            f"{x['model']} {x['variant']}: {x['used_fallback']} frame(s) needed them, max {x['max_steps']} steps"
            for x in rows
        )
        + ".",
    ]


def markdown(res: dict) -> str:
    m, o, g = res["machine"], res.get("opensim"), res["gojax"]
    tr = res["time_range"]
    body = _opensim_rows(o) if o else []
    tool_ms, solver_ms = (o["tool"]["ms_per_frame"], o["solver"]["ms_per_frame"]) if o else (None, None)
    body += [_gojax_cells(r, tool_ms, solver_ms) for r in g["rows"]]
    lines = [
        f"### OpenSim 4.6 IK vs gojax, OpenSim subject01 walk, {res['date'][:10]}",
        "",
        f"`subject01_walk1.trc`, frames {g['first_frame']}-{g['last_frame']} (t = {tr[0]}-{tr[1]} s, Setup_IK.xml's "
        f"time_range; {len(g['frame_times'])} frames). OpenSim {m['opensim'] or 'not installed'}. Times: best of "
        f"{res['options']['repeats']} after a first call; gojax method {g['method']} ({g['solver']['solver_method']}, "
        f"fallback {g['solver']['solver_fallback']}). Load average {m['loadavg_start']} at start, {m['loadavg_end']} at "
        f"end. {h.machine_line(m)}",
        "",
        *h.table(COLUMNS, body, "ll" + "r" * (len(COLUMNS) - 2)),
        "",
    ]
    notes = [_opensim_note(res, o)] if o else []
    if not o and res.get("opensim_absent"):
        why = res["opensim_absent"]
        hint = (
            ""
            if why.startswith("OpenSim IK failed") or why == "--no-opensim"
            else ' (install it with `pip install ".[opensim]"`)'
        )
        notes.append(f"OpenSim not run: {why}{hint}.")
    notes += _gojax_notes(g["rows"]) if g["rows"] else []
    failed = [r for r in g["rows"] if r["converged"] < r["frames"]]
    if failed:
        notes.append(
            "Not every frame converged: "
            + "; ".join(
                f"gojax {r['model']} {r['variant']}: {r['frames'] - r['converged']} frame(s) (over all frames: marker RMS "
                f"{h.fmt(r['marker_rms_mm_all_frames'], '.1f')} mm, max abs Phi "
                f"{h.fmt(r['max_constraint_residual_all_frames'], '.1e')})"
                for r in failed
            )
            + "."
        )
    notes.append(
        "The two are different models and problems: the marker RMS values measure each model's fit to its own "
        "markers and are not a ranking of accuracy. Ratios are OpenSim ms/frame ÷ gojax ms/frame (> 1: gojax faster)."
    )
    if res.get("busy_warnings"):
        notes.append("Timings disturbed by other processes: " + "; ".join(res["busy_warnings"]) + ".")
    return "\n".join(lines + [f"- {n}" for n in notes]) + "\n"


def main(argv=None) -> int:
    p = h.parser(__doc__.split("\n\n")[0], repeats=3, busy_retries=3)
    add = p.add_argument
    add("--model", default="SSS,PPS", help="gojax joint models (ankle, knee, hip), comma-separated (SSS,PPS)")
    add("--method", default="auto", choices=pb.METHODS, help="gojax method (default auto, i.e. gj.Solver())")
    add("--no-unpadded", action="store_true", help="skip the unpadded rows")
    add("--copies", type=int, default=14, help="copies of the walk solved as a list in one call (14; < 2: none)")
    add("--no-opensim", action="store_true", help="run the gojax half only")
    add("--opensim-log", default="error", help="OpenSim log level while timing (error; info prints every frame)")
    add("--data", default=str(DATA), help="folder of subject01's files (../shared/data/opensim_gait2354_subject01)")
    add("--timeout", type=float, default=900.0, help="abort with a Python stack dump after this many seconds (900)")
    args = h.parse(p, argv, QUICK)
    gj.configure(x64=True)

    data = Path(args.data)
    if h.missing_shared_data("bench_opensim", data, (STATIC, WALK, MODEL, SETUP)):
        return 0
    faulthandler.dump_traceback_later(args.timeout, exit=True)
    args.models = [m.strip().upper() for m in args.model.split(",") if m.strip()]
    for m in args.models:
        gj.parse_joint_model(m)
    osim, why = (None, "--no-opensim") if args.no_opensim else import_opensim()
    if osim is None and not args.no_opensim:
        print(
            f"bench_opensim: OpenSim is not available ({why}): skipping the OpenSim half, running gojax only; "
            'install it with `pip install ".[opensim]"` (PyPI wheels for CPython 3.11-3.13 on Linux x86_64)',
            flush=True,
        )
    run = h.Run("opensim", args)
    info = parse_setup(data)
    res = {
        "opensim_log_level": args.opensim_log,
        "data": str(data),
        "time_range": info["time_range"],
        "opensim": None,
        "opensim_absent": why,
    }
    busy = []
    if osim is not None:
        print(f"OpenSim {osim.GetVersionAndDate()}: IK on {WALK}, t = {info['time_range']} s ...", flush=True)
        try:
            res["opensim"] = opensim_half(osim, data, args.repeats, args.busy_retries, args.opensim_log)
            res["opensim_absent"] = None
        except Exception as e:  # noqa: BLE001  (report it, still run gojax)
            res["opensim_absent"] = f"OpenSim IK failed: {type(e).__name__}: {e}"
            print(res["opensim_absent"], flush=True)
    o = res["opensim"]
    for what, d in (("OpenSim tool", o["tool"]), ("OpenSim solver", o["solver"])) if o else ():
        if d["disturbed"]:
            busy.append(f"{what}: other processes used at least {100 * min(d['other_cpu_fraction']):.0f}% of the CPUs")
    g = res["gojax"] = gojax_half(data, args, info["time_range"], progress=lambda s: print(s, flush=True))
    busy += [
        f"gojax {r['model']} {r['variant']}: other processes used at least {100 * min(r['other_cpu_fraction']):.0f}% "
        "of the CPUs"
        for r in g["rows"]
        if r["disturbed"]
    ]
    if o is not None:
        if not np.allclose(o["frame_times"], g["frame_times"], atol=1e-3):
            raise RuntimeError("OpenSim and gojax solved different frames")
        common = [k for k, n in enumerate(o["markers"]) if g["rows"] and n in g["rows"][0]["markers"]]
        o["gojax_markers_in_opensim"] = [o["markers"][k] for k in common]
        o["marker_rms_mm_gojax_markers"] = rms_mm(o["_sq"][:, common]) if common else None
        for r in g["rows"]:
            r["speed_ratio_vs_opensim_tool"] = o["tool"]["ms_per_frame"] / r["ms_per_frame"]
            r["speed_ratio_vs_opensim_solver"] = o["solver"]["ms_per_frame"] / r["ms_per_frame"]
        o.pop("_sq")
    res["busy_warnings"] = busy
    faulthandler.cancel_dump_traceback_later()
    run.finish(res, markdown, opensim=osim.GetVersionAndDate() if osim is not None else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
