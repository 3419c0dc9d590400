"""Solver benchmark on the shared real trials and on a hard synthetic trial, per joint model (issue 15).

    python benchmarks/bench_real.py                       # every trial below, all seven models, 5 timed calls
    python benchmarks/bench_real.py --models PPS --trials synthetic
    python benchmarks/bench_real.py --trials subject01,ist --repeats 10
    python benchmarks/bench_real.py --quick               # SSS and PPS, 2 timed calls, 200 synthetic frames

Trials (``--trials``; the real ones are read from ``../shared/data``, ``--data``; when that folder
is absent they are skipped with a message and the synthetic rows still run):

* ``subject01``: OpenSim's gait2354 subject01, ``subject01_static.trc`` + ``subject01_walk1.trc``;
* ``ist``: c3d.org's Innovative Sports Training pair, ``Static_Pose.c3d`` + ``Gait_with_EMG.c3d``;
* ``isb``: the ISB-labelled Qualisys walk ``Qualisys.c3d``, no static: calibrated on the walk's own
  quiet window (``calibrate_static``'s ``frames="auto"`` on a dynamic trial, as ``tests/test_real_data.py``);
* the protocol folders of ``../shared/data/protocols/`` (as ``tests/test_protocols.py`` runs them
  through ``gojax solve``): the trial itself as static except BTS (``standing.C3D``); Vicon sample 09
  with its measurement file ``42798.mp``, the others with what their C3D's PROCESSING group holds.
  Biogesta (French labels) has no pelvis and no malleolus markers: no model can be built, and its
  rows say so;
* ``synthetic``: ``gj.synthetic.walking_trial(joints="PPS", n_frames=1000, noise_mm=2, sta_mm=10,
  seed=0)`` (the hard case of the issue) and the easy one (noise 1 mm, artefact 5 mm), each solved
  by the synthetic subject's model of every joint model (``gj.synthetic.subject_model``): only PPS
  is the generating model.

Path: the public one. subject01, IST and ISB: ``model = gj.build_model(static, joints=m,
labels=trial.labels)`` on the file, the trial from ``gj.load_standard`` (as
``tests/test_one_path.py``); the protocols, whose lateral-only markers need virtual joint-centre
markers: ``cal = gj.calibrate_static(static, m, labels=trial.labels, measurements=...)``,
``trial = cal.prepare(trial)`` (as ``gojax solve``); then ``gj.solve(model, trial)`` with the
default ``gj.Solver()``'s optimised programs (``gj.Solver(compilation="optimised")``: what its
tiered compilation runs once a program has paid for itself). One untimed first call (tracing, compilation or a program-cache hit),
then ``--repeats`` timed calls (``_harness.time_call``: ``jax.block_until_ready`` on the result).

Per (trial, model): frames, frames with too few markers, converged (of the frames with markers),
frames the fallback methods re-solved (``Solution.used_fallback``), iterations (``Solution.steps``
over the frames with markers: median, 99th and 99.9th percentile (nearest rank) and max), max |Phi|
and marker RMS over the converged frames, ms per frame (timed calls' median and min over all the
trial's frames) and the first call's compile seconds (``Solution.timing.compile_seconds``).

What ``Solution.steps`` counts (``gojax/solver/_core.py``): the iterations of the main method
(rigid SQP) plus, on a frame the fallback re-solved, the fallback's. For a model with a parallel
mechanism (P), the spherical first stage (``Solver.spherical_start``: up to 5 rigid-SQP steps with
spherical knee and ankle) is *not* counted: its steps are dropped.

Compiled programs are shared: ``gj.solve`` pads every trial to 256-frame chunks and 8 marker slots
per segment, so one program per joint model serves all trials; the rows run model by model, and only
a model's first row (and a row whose fallback runs for the first time) compiles. Between models,
``gojax.solver.release_compiled_if_needed()`` drops compiled programs if the process nears the
kernel's limit on memory maps. No persistent cache (as the other benchmarks).

Writes ``benchmarks/results/real.json`` (every number, per-row warnings and step histograms, the
machine) and ``real.md`` (the tables, also printed), or ``--out DIR``.
"""

from __future__ import annotations

import faulthandler
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import _harness as h
import gojax as gj

DATA = h.ROOT / ".." / "shared" / "data"
QUICK = {"models": "SSS,PPS", "repeats": 2, "frames": 200}
#: issue 15's acceptance figures
HARD_SOLVE_MS = 40.0  # the PPS hard synthetic trial (1000 frames), whole-trial solve after compile
HARD_ITERATIONS = 12  # for 99.9 % of its frames
REAL_MS_PER_FRAME = 0.06  # every real trial, every model
CONSTRAINT_TOL = 1e-10
OPTIMISED = gj.Solver(compilation="optimised")  # the timed programs: those a tiered solve runs once they pay
SYNTHETIC = {"hard": (2.0, 10.0), "easy": (1.0, 5.0)}  # noise mm, artefact mm

#: name -> (folder under ``--data``, static (None: the trial itself), trial, builder, measurement file)
#: builder "model": gj.build_model on the files; "calibration": gj.calibrate_static + Calibration.prepare
REAL = {
    "subject01": ("opensim_gait2354_subject01", "subject01_static.trc", "subject01_walk1.trc", "model", None),
    "ist": ("c3dorg_ist_static_gait", "Static_Pose.c3d", "Gait_with_EMG.c3d", "model", None),
    "isb": ("ezc3d_qualisys_isb", None, "Qualisys.c3d", "model", None),
    "vicon_pig_sample09": ("protocols/vicon_pig_sample09", None, "PlugInC3D.c3d", "calibration", "42798.mp"),
    "vicon_pig_sublabels_sample04": (
        "protocols/vicon_pig_sublabels_sample04",
        None,
        "sub_labels.c3d",
        "calibration",
        None,
    ),
    "vicon_pig_analysis_sample23": (
        "protocols/vicon_pig_analysis_sample23",
        None,
        "Vicon_analysis.c3d",
        "calibration",
        None,
    ),
    "pig_lowerbody_sample14": ("protocols/pig_lowerbody_sample14", None, "sample14.c3d", "calibration", None),
    "helen_hayes_mac_sample06": ("protocols/helen_hayes_mac_sample06", None, "newwalk.c3d", "calibration", None),
    "helen_hayes_evart_sample11": ("protocols/helen_hayes_evart_sample11", None, "evart.c3d", "calibration", None),
    "mac_fullbody_sample00": ("protocols/mac_fullbody_sample00", None, "Walk1.c3d", "calibration", None),
    "bts_static_dynamic_sample28": (
        "protocols/bts_static_dynamic_sample28",
        "standing.C3D",
        "dynamic.C3D",
        "calibration",
        None,
    ),
    "codamotion_wands_sample00": (
        "protocols/codamotion_wands_sample00",
        None,
        "codamotion_gaitwands_20150204.c3d",
        "calibration",
        None,
    ),
    "biogesta_marche_sample30": ("protocols/biogesta_marche_sample30", None, "marche281.c3d", "calibration", None),
}
#: what the tests expect of a folder that cannot be built (the reason is the error gojax gives)
EXPECTED_TO_FAIL = {
    "biogesta_marche_sample30": "no pelvis and no malleolus markers (tests/test_protocols.py): no lower-limb model"
}


# --------------------------------------------------------------------------- trials


def _warning_texts(caught) -> list:
    return sorted({f"{type(w.message).__name__}: {w.message}" for w in caught})


def load_real(args, name):
    """``{"name", "trial", "static", "files", ...}`` of a real trial, or ``{"name", "skipped": why}``."""
    folder, static, trial, builder, mp = REAL[name]
    base = Path(args.data) / folder
    files = [f for f in (static, trial, mp) if f]
    missing = [f for f in files if not (base / f).exists()]
    if missing:
        return {"name": name, "skipped": f"not found: {', '.join(missing)} in {base}"}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tr, _, axes = gj.load_standard(base / trial)
    return {
        "name": name,
        "kind": "real",
        "trial": tr,
        "static_path": base / (static or trial),
        "trial_path": base / trial,
        "builder": builder,
        "measurements": None if mp is None else gj.read_measurements(base / mp),
        "measurement_file": mp,
        "description": f"{folder}: {static or '(its own quiet window)'} + {trial}",
        "axes": axes.reason,
        "load_warnings": _warning_texts(caught),
    }


def load_synthetic(args, case):
    noise, sta = SYNTHETIC[case]
    t0 = time.perf_counter()
    _, trial, _ = gj.synthetic.walking_trial(
        joints="PPS", n_frames=args.frames, noise_mm=noise, sta_mm=sta, seed=args.seed
    )
    return {
        "name": f"synthetic PPS {case}",
        "kind": "synthetic",
        "trial": trial,
        "case": case,
        "noise_mm": noise,
        "sta_mm": sta,
        "description": f"gj.synthetic.walking_trial(joints='PPS', n_frames={args.frames}, noise_mm={noise:g}, "
        f"sta_mm={sta:g}, seed={args.seed})",
        "generation_seconds": time.perf_counter() - t0,
    }


def build(case, joints):
    """``(model, trial to solve, build info)`` of one trial and joint model (the public path)."""
    if case["kind"] == "synthetic":
        return gj.synthetic.subject_model(joints, "right"), case["trial"], {"builder": "gj.synthetic.subject_model"}
    trial = case["trial"]
    if case["builder"] == "model":
        model = gj.build_model(case["static_path"], joints=joints, labels=trial.labels)
        return model, trial, {"builder": "gj.build_model"}
    cal = gj.calibrate_static(case["static_path"], joints, labels=trial.labels, measurements=case["measurements"])
    info = {"builder": "gj.calibrate_static + Calibration.prepare", "calibration_notes": list(cal.notes)}
    return cal.model, cal.prepare(trial), info


# --------------------------------------------------------------------------- one row


def _nearest_rank(x, pct):
    return int(np.percentile(x, pct, method="inverted_cdf")) if x.size else None


def solution_row(sol) -> dict:
    """The figures of one :class:`gojax.Solution` (see the module docstring)."""
    res = np.asarray(sol.result)
    steps = np.asarray(sol.steps)
    ok = np.asarray(sol.converged)
    fb = np.asarray(sol.used_fallback)
    solved = res != gj.solver.TOO_FEW_MARKERS
    s = steps[solved]
    cres = np.asarray(sol.constraint_residual, dtype=float)[ok]
    mr = np.asarray(sol.marker_residual, dtype=float)[ok]
    values, counts = np.unique(s, return_counts=True)
    return {
        "frames": int(res.size),
        "too_few_markers": int(np.sum(~solved)),
        "frames_with_markers": int(np.sum(solved)),
        "converged": int(np.sum(ok)),
        "converged_fraction": float(np.sum(ok) / max(1, np.sum(solved))),
        "converged_without_fallback": int(np.sum(ok & ~fb)),
        "fallback_frames": int(np.sum(fb)),
        "result_counts": {gj.RESULT_NAMES.get(int(c), str(int(c))): int(np.sum(res == c)) for c in np.unique(res)},
        "iterations_median": float(np.median(s)) if s.size else None,
        "iterations_p99": _nearest_rank(s, 99.0),
        "iterations_p999": _nearest_rank(s, 99.9),
        "iterations_max": int(s.max()) if s.size else None,
        "iterations_mean": float(s.mean()) if s.size else None,
        "frames_within_hard_iterations": float(np.mean(s <= HARD_ITERATIONS)) if s.size else None,
        "iterations_histogram": {int(v): int(c) for v, c in zip(values, counts)},
        "max_constraint_residual": float(cres.max()) if cres.size else None,
        "marker_rms_mm": float(1e3 * np.sqrt(np.nanmean(mr**2))) if np.any(np.isfinite(mr)) else None,
    }


def run_row(args, case, joints) -> dict:
    row = {"trial": case["name"], "model": joints}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            model, trial, info = build(case, joints)
        except Exception as e:  # noqa: BLE001 -- report it, go on with the other rows
            why = EXPECTED_TO_FAIL.get(case["name"])
            return dict(row, skipped=f"{type(e).__name__}: {e}", expected=why is not None, expected_reason=why)
        row.update(info, n_markers=model.n_markers, n_constraints=model.n_constraints)
        timings = []

        def call():
            sol = gj.solve(model, trial, OPTIMISED)
            timings.append(sol.timing)
            return sol

        try:
            t = h.time_call(call, warmup=1, repeats=args.repeats, busy_retries=args.busy_retries)
        except Exception as e:  # noqa: BLE001 -- a failed solve is a row of the table, not the end of the run
            return dict(row, error=f"{type(e).__name__}: {e}", warnings=_warning_texts(caught))
    sol, first = t.result, timings[0]
    row.update(solution_row(sol))
    F = row["frames"]
    row.update(
        first_call_seconds=t.first_seconds,
        compile_seconds=first.compile_seconds,
        first_call_timing=first,
        fastest_call_timing=timings[1 + int(np.argmin(t.seconds))],
        timed_seconds=t.seconds,
        ms_per_frame_median=1e3 * t.median / F,
        ms_per_frame_min=1e3 * t.min / F,
        ms_per_frame_with_markers_median=1e3 * t.median / max(1, row["frames_with_markers"]),
        solve_ms_median=1e3 * t.median,
        solve_ms_min=1e3 * t.min,
        other_cpu_fraction=t.other_cpu,
        disturbed=t.disturbed,
        warnings=_warning_texts(caught),
        gojax_source=h.source_digest(),
    )
    return row


def _progress(row):
    if row.get("skipped") or row.get("error"):
        what = f"skipped ({row['skipped'][:120]})" if row.get("skipped") else f"FAILED ({row['error'][:200]})"
        print(f"  {row['trial']:30} {row['model']}: {what}", flush=True)
        return
    print(
        f"  {row['trial']:30} {row['model']}: {row['converged']}/{row['frames_with_markers']} converged, "
        f"fallback {row['fallback_frames']}, iterations median {row['iterations_median']:g} "
        f"p99.9 {row['iterations_p999']} max {row['iterations_max']}, max|Phi| "
        f"{h.fmt(row['max_constraint_residual'], '.1e')}, {row['ms_per_frame_median']:.4f} ms/frame, "
        f"compile {row['compile_seconds']:.1f} s",
        flush=True,
    )


# --------------------------------------------------------------------------- acceptance and checks


def acceptance(rows, args) -> list:
    """Issue 15's two acceptance criteria, with the figures (met or not)."""
    out = []
    hard = next((r for r in rows if r["trial"] == "synthetic PPS hard" and r["model"] == "PPS"), None)
    if hard is not None and not hard.get("skipped") and not hard.get("error"):
        all_ok = hard["converged_without_fallback"] == hard["frames"]
        phi_ok = hard["max_constraint_residual"] is not None and hard["max_constraint_residual"] <= CONSTRAINT_TOL
        it_ok = hard["iterations_p999"] <= HARD_ITERATIONS
        ms_ok = hard["solve_ms_median"] <= HARD_SOLVE_MS
        scale = (
            "" if args.frames == 1000 else f"this run has {args.frames} frames, not 1000: not the criterion's trial; "
        )
        out.append(
            {
                "criterion": f"gj.solve, PPS, 1000 synthetic frames, noise 2 mm, artefact 10 mm: <= {HARD_SOLVE_MS:g} ms "
                f"after compile; every frame converged to max |Phi| <= {CONSTRAINT_TOL:g} without the fallback; "
                f"<= {HARD_ITERATIONS} iterations for 99.9 % of frames",
                "met": bool(all_ok and phi_ok and it_ok and ms_ok and args.frames == 1000),
                "figures": f"{scale}{hard['solve_ms_median']:.1f} ms median ({hard['solve_ms_min']:.1f} min) "
                f"[{'met' if ms_ok else 'not met'}]; {hard['converged_without_fallback']}/{hard['frames']} converged "
                f"without fallback, max |Phi| {h.fmt(hard['max_constraint_residual'], '.1e')} "
                f"[{'met' if all_ok and phi_ok else 'not met'}]; 99.9th percentile {hard['iterations_p999']} "
                f"iterations, {100 * hard['frames_within_hard_iterations']:.2f} % of frames within {HARD_ITERATIONS} "
                f"[{'met' if it_ok else 'not met'}]",
            }
        )
    real = [r for r in rows if r.get("kind") == "real" and "ms_per_frame_median" in r]
    if real:
        worst = max(real, key=lambda r: r["ms_per_frame_median"])
        over = [r for r in real if r["ms_per_frame_median"] > REAL_MS_PER_FRAME]
        out.append(
            {
                "criterion": f"every shared real trial, every model: solve <= {REAL_MS_PER_FRAME:g} ms per frame "
                "after compile (the figure per trial and model is in the table)",
                "met": not over,
                "figures": f"{len(real) - len(over)} of {len(real)} (trial, model) rows within; slowest "
                f"{worst['trial']} {worst['model']} {worst['ms_per_frame_median']:.3f} ms/frame; fastest "
                f"{min(r['ms_per_frame_median'] for r in real):.3f} ms/frame",
            }
        )
    return out


def checks_for(rows) -> list:
    checks = []
    for r in rows:
        name = f"{r['trial']} {r['model']}"
        if r.get("skipped"):
            if not r.get("expected"):
                checks.append(f"{name}: could not be built ({r['skipped'][:200]})")
            continue
        if r.get("error"):
            checks.append(f"{name}: gj.solve failed ({r['error'][:200]})")
            continue
        if r["converged"] < r["frames_with_markers"]:
            checks.append(f"{name}: {r['frames_with_markers'] - r['converged']} frames with markers not converged")
        if r["max_constraint_residual"] is not None and r["max_constraint_residual"] > CONSTRAINT_TOL:
            checks.append(f"{name}: max |Phi| {r['max_constraint_residual']:.1e} > {CONSTRAINT_TOL:g}")
    checks += h.busy_check(
        [(f"{r['trial']} {r['model']}", min(r["other_cpu_fraction"])) for r in rows if "other_cpu_fraction" in r]
    )
    checks += h.digest_check(rows)
    return checks


# --------------------------------------------------------------------------- Markdown

COLUMNS = [
    "trial",
    "model",
    "frames",
    "converged",
    "fallback",
    "iter. median",
    "p99",
    "p99.9",
    "max",
    "max abs Phi",
    "marker RMS mm",
    "ms/frame median",
    "ms/frame min",
    "compile s",
]


def _cells(r):
    few = f" (+{r['too_few_markers']} too few markers)" if r["too_few_markers"] else ""
    return [
        r["trial"],
        r["model"],
        f"{r['frames']}",
        f"{r['converged']}/{r['frames_with_markers']}{few}",
        f"{r['fallback_frames']}",
        f"{r['iterations_median']:g}",
        f"{r['iterations_p99']}",
        f"{r['iterations_p999']}",
        f"{r['iterations_max']}",
        h.fmt(r["max_constraint_residual"], ".1e"),
        h.fmt(r["marker_rms_mm"], ".2f"),
        f"{r['ms_per_frame_median']:.4f}",
        f"{r['ms_per_frame_min']:.4f}",
        f"{r['compile_seconds']:.2f}",
    ]


def to_markdown(res) -> str:
    o = res["options"]
    rows = [r for r in res["rows"] if not r.get("skipped")]
    skipped = {}
    for r in res["rows"]:
        if r.get("skipped"):
            skipped.setdefault((r["trial"], r["skipped"], r.get("expected_reason")), []).append(r["model"])
    lines = [
        f"### Real-trial benchmark, {res['date'][:10]}",
        "",
        f"`gj.solve(model, trial)` (default `gj.Solver()`, its optimised programs) on the shared real trials and synthetic PPS trials "
        f"({o['frames']} frames, seed {o['seed']}; hard: noise 2 mm, artefact 10 mm; easy: 1 mm, 5 mm), models "
        f"{', '.join(res['models'])}. One untimed first call, then {o['repeats']} timed calls: ms/frame = their median "
        f"(and min) ÷ the trial's frames. {h.machine_line(res['machine'])}",
        "",
        *h.table(
            COLUMNS,
            [
                h.failed_row([r["trial"], r["model"]], r["error"], len(COLUMNS)) if r.get("error") else _cells(r)
                for r in rows
            ],
            "ll" + "r" * (len(COLUMNS) - 2),
        ),
        "",
        "Columns: converged = converged / frames with markers (frames where a segment has fewer than 3 visible markers "
        "are reported, not solved); fallback = frames the fallback methods re-solved (`Solution.used_fallback`); "
        "iterations = `Solution.steps` over the frames with markers (median, nearest-rank 99th and 99.9th percentile, "
        "max): the rigid-SQP iterations plus, on a fallback frame, the fallback's; for a P model the spherical first "
        "stage's steps (at most 5 rigid-SQP steps) are not counted. max abs Phi (mixed units: m, m², unitless) and "
        "marker RMS over the converged frames. compile s = `Solution.timing.compile_seconds` of the row's first call: "
        "the trials share one compiled program per joint model (padding), so only a model's first row, or a row whose "
        "fallback runs for the first time, compiles.",
    ]
    if skipped:
        lines += ["", "Not solved (no model could be built):", ""]
        for (trial, why, expected), models in skipped.items():
            exp = f" Expected: {expected}." if expected else " Not expected."
            why = why if len(why) <= 300 else why[:300].rsplit(" ", 1)[0] + " … (the full message is in the JSON)."
            lines.append(f"- {trial} ({', '.join(models)}): {why}{exp}")
    if res.get("data_missing"):
        lines += ["", f"Real trials skipped: {res['data_missing']}"]
    if res["acceptance"]:
        lines += ["", "Acceptance (issue 15), as measured here:", ""]
        lines += [
            f"- {a['criterion']}: **{'met' if a['met'] else 'not met'}**. {a['figures']}." for a in res["acceptance"]
        ]
    lines += h.checks_lines(
        res["checks"],
        f"Checks: every frame with markers converged with max abs Phi <= {CONSTRAINT_TOL:g}; no timing disturbed "
        "by other processes; the same gojax sources throughout.",
    )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- main


def _trial_names(text) -> list:
    names = list(REAL) + ["synthetic"]
    if text in ("all", ""):
        return names
    chosen = [t.strip() for t in text.split(",") if t.strip()]
    for t in chosen:
        if t not in names + ["real"]:
            raise SystemExit(f"bench_real: unknown trial {t!r}; choose among all, real, {', '.join(names)}")
    return [n for n in names if n in chosen or ("real" in chosen and n != "synthetic")]


def main(argv=None) -> int:
    p = h.parser(__doc__, repeats=5, busy_retries=0)
    add = p.add_argument
    add("--models", default="all", help="joint models, comma-separated, or all (default all seven)")
    add("--trials", default="all", help="trials: all (default), real, synthetic, or a comma list of names")
    add("--frames", type=int, default=1000, help="frames of the synthetic trials (default 1000)")
    add("--seed", type=int, default=0, help="seed of the synthetic trials' noise and artefact (default 0)")
    add("--data", default=str(DATA), help="the shared data folder (default ../shared/data beside the project)")
    add("--timeout", type=float, default=3600.0, help="abort with a Python stack dump after this many s (3600)")
    args = h.parse(p, argv, QUICK)
    gj.configure(x64=True)
    models = list(gj.JOINT_MODELS) if args.models.strip().lower() == "all" else []
    models = models or [m.strip().upper() for m in args.models.split(",") if m.strip()]
    for m in models:
        gj.parse_joint_model(m)
    names = _trial_names(args.trials)
    faulthandler.dump_traceback_later(args.timeout, exit=True)
    run = h.Run("real", args)

    data_missing = None
    if any(n in REAL for n in names) and not Path(args.data).is_dir():
        data_missing = f"shared data not found at {Path(args.data).resolve()} (the real trials live in ../shared/data)"
        print(f"bench_real: {data_missing}: real trials skipped, synthetic rows only", flush=True)
    cases = []
    for n in names:
        if n == "synthetic":
            for case in SYNTHETIC:
                print(f"generating synthetic PPS {case} ({args.frames} frames) ...", flush=True)
                cases.append(load_synthetic(args, case))
        elif data_missing is None:
            c = load_real(args, n)
            if c.get("skipped"):
                print(f"bench_real: {n}: skipped ({c['skipped']})", flush=True)
            cases.append(c)

    rows, released = [], []
    for joints in models:
        print(f"{joints}:", flush=True)
        for case in cases:
            if case.get("skipped"):
                row = {"trial": case["name"], "model": joints, "skipped": case["skipped"], "expected": False}
            else:
                row = dict(run_row(args, case, joints), kind=case["kind"])
            _progress(row)
            rows.append(row)
        released.append({"after": joints, "released": gj.solver.release_compiled_if_needed()})
    order = {c["name"]: k for k, c in enumerate(cases)}
    rows.sort(key=lambda r: (order[r["trial"]], models.index(r["model"])))
    faulthandler.cancel_dump_traceback_later()
    trials = [{k: v for k, v in c.items() if k not in ("trial", "measurements")} for c in cases]
    for c, t in zip(cases, trials):
        if "trial" in c:
            t.update(frames=c["trial"].markers.shape[0], rate_hz=c["trial"].rate, labels=len(c["trial"].labels))
    result = {
        "models": models,
        "trials": trials,
        "data_missing": data_missing,
        "rows": rows,
        "released_compiled": released,
        "steps_cover": "Solution.steps: rigid-SQP iterations plus, on a frame the fallback re-solved, the fallback's; "
        "a P model's spherical first stage (Solver.spherical_start) is not counted",
        "checks": checks_for(rows),
    }
    result["acceptance"] = acceptance(rows, args)
    run.finish(result, to_markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
