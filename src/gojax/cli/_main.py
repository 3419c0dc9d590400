"""Command-line interface: ``gojax demo``, ``solve``, ``compare`` and ``calibrate``."""

from __future__ import annotations

import argparse
import os
import json
import sys
import time
from pathlib import Path

import numpy as np
from .._errors import CommandLineError

__all__ = ["main"]


def _demo(args) -> int:
    from gojax.study._demo import run_demo

    run_demo(args.out, n_frames=args.frames, noise_mm=args.noise, sta_mm=args.sta, true_model=args.true_model)
    return 0


def _compare(args) -> int:
    from gojax import report, study

    for p in [args.static] + list(args.trials):
        if not Path(p).exists():
            raise CommandLineError(f"no such file: {p}")
    models = tuple(m.strip().upper() for m in args.models.split(",")) if args.models != "all" else None
    kw = {"models": models} if models else {}
    t0 = time.perf_counter()
    comp = study.compare_models(args.static, list(args.trials), side=args.side, markerset=args.markerset,
                                progress=lambda m: print("  " + m, flush=True), **kw)
    tables = report.write_tables(comp, args.out)
    report.write_figures(comp, args.out)
    print("Table 1. RMS differences between joint rotations (deg)")
    print(tables["table1"])
    print("Table 2. RMS differences between joint displacements (mm)")
    print(tables["table2"])
    for name, (n, source) in comp.cycles.items():
        print(f"{name}: {n} gait cycle(s) from {source}" if n else f"{name}: no complete gait cycle found; the whole trial was time-normalised")
    bad = {(t, m): s.report() for t, ms in comp.solutions.items() for m, s in ms.items() if not bool(np.all(np.asarray(s.converged)))}
    for (t, m), rep in bad.items():
        print(f"  warning: {m} on {t}: {rep}")
    summary = {"models": list(comp.models), "cycles": comp.cycles, "table1": comp.table1, "table2": comp.table2,
               "seconds": time.perf_counter() - t0}
    (Path(args.out) / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    print(f"wrote table1/table2 (.csv, .md), figure1-3.png and summary.json to {args.out}/")
    return 0


def _calibrate(args) -> int:
    from gojax.fitting._fit import calibrate_files

    for p in [args.static] + list(args.trials):
        if not Path(p).exists():
            raise CommandLineError(f"no such file: {p}")
    params = tuple(x.strip() for x in args.params.split(",") if x.strip())
    calibrate_files(args.static, list(args.trials), model=args.model, params=params, out=args.out, side=args.side,
                    steps=args.steps, regularisation=args.regularisation, markerset=args.markerset)
    print(f"wrote the calibrated constants, residuals and loss history to {args.out}/")
    return 0


class _Progress:
    """A minimal progress bar on stderr (one line, redrawn on a terminal)."""

    def __init__(self, total: int, quiet: bool = False):
        self.total, self.done, self.quiet = total, 0, quiet
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def show(self, what: str, final: bool = False):
        if self.quiet or not (self.tty or final):
            return
        width = 24
        filled = int(round(width * self.done / max(self.total, 1)))
        bar = "#" * filled + "-" * (width - filled)
        line = f"[{bar}] {self.done}/{self.total} {what} ({time.perf_counter() - self.t0:.0f} s)"
        if self.tty:
            print("\r" + line[:150].ljust(150), end="", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)

    def step(self, what: str):
        self.done += 1
        self.show(what, final=True)

    def close(self):
        if not self.quiet and self.tty:
            print(file=sys.stderr)


def _functional_labels(resolved, segment: str):
    """Technical markers of a segment (its markers that are not landmarks), or all of them."""
    landmarks = set(resolved.landmarks.values())
    labs = list(resolved.segments.get(segment, ()))
    tech = [x for x in labs if x not in landmarks]
    return tech if len(tech) >= 3 else labs


def _functional(args, side: str, markerset):
    import gojax as gj
    from gojax.subject._static import load_standard, rename_labels
    from gojax.subject._markersets import detect_markerset

    out = {}
    for key, path, prox, dist, fn in (
        ("hip_centre", args.hip_functional, "pelvis", "thigh", gj.score_centre),
        ("knee_axis", args.knee_functional, "thigh", "shank", gj.sara_axis),
    ):
        if not path:
            continue
        trial, _, _ = load_standard(path, units=args.units)
        r = detect_markerset(trial.labels, side, markerset, require_landmarks=False)
        trial = rename_labels(trial, r.rename)
        p, d = _functional_labels(r, prox), _functional_labels(r, dist)
        res = fn(trial, p, d)
        print(f"functional {key.replace('_', ' ')} from {Path(path).name}: {len(p)} {prox} and {len(d)} {dist} "
              f"markers, range {res.range_deg:.0f} deg, residual {res.rms_mm:.1f} mm")
        out[key] = res
    return out


def _solve(args) -> int:
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"gojax solve: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = show
        return _solve_batch(args)


def _solve_batch(args) -> int:
    import jax

    import gojax as gj
    from gojax.subject._static import SubjectError, calibrate_static, check_trial, load_standard
    from gojax.data._outputs import summarise, write_trial_outputs

    models = [m.strip().upper() for m in args.model.split(",") if m.strip()]
    if args.model.strip().lower() == "all":
        models = list(gj.JOINT_MODELS)
    for m in models:
        gj.parse_joint_model(m)
    if args.side not in ("right", "left"):
        raise CommandLineError(f"--side must be right or left, got {args.side!r}")
    paths = [Path(p) for p in args.trials]
    no_static = args.static in ("-", "none", "NONE")
    for p in ([] if no_static else [Path(args.static)]) + paths:
        if not p.exists():
            raise CommandLineError(f"no such file: {p}")
    markerset = args.markerset
    if markerset and Path(markerset).suffix.lower() in (".toml", ".json") and not Path(markerset).exists():
        raise CommandLineError(f"no such marker set file: {markerset}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CommandLineError(f"cannot create the output folder {out}: {e.strerror or e}") from None
    static = None
    if not no_static:
        static, _, axes = load_standard(args.static, units=args.units)
        if not axes.confident:
            print(f"gojax solve: warning: lab axes of {Path(args.static).name} uncertain: {axes.reason}", file=sys.stderr)
        from gojax.subject._markersets import detect_markerset

        detect_markerset(static.labels, args.side, markerset)  # a static without its landmarks fails here, once
    functional = _functional(args, args.side, markerset)

    names = [p.stem for p in paths]
    dup = {n for n in names if names.count(n) > 1}
    folder_names = [f"{k:02d}_{n}" if n in dup else n for k, n in enumerate(names)]
    bar = _Progress(len(paths) * len(models), args.quiet)
    failures, rows = [], []
    print(f"gojax {gj.__version__} solve: {len(paths)} trial(s) x {len(models)} model(s), {args.side} limb, "
          f"static: {'none (quiet window of each trial)' if no_static else Path(args.static).name}")
    bar.show("loading")
    for p, folder in zip(paths, folder_names):
        try:
            trial, _, axes = load_standard(p, units=args.units)
            if not axes.confident:
                print(f"gojax solve: warning: lab axes of {p.name} uncertain: {axes.reason}", file=sys.stderr)
        except (FileNotFoundError, ValueError) as e:
            failures.append((p.name, str(e)))
            for _ in models:
                bar.step(f"{p.name}: failed")
            continue
        for m in models:
            bar.show(f"{p.name} {m}")
            try:
                cal = calibrate_static(trial if static is None else static, m, args.side, markerset, functional,
                                labels=trial.labels, mechanism_reference=args.mechanism_reference)
                tr = cal.prepare(trial)
                model = cal.model
                gaps = check_trial(model, tr)
                sol = gj.solve(model, tr)
                timing = {"compile_seconds": sol.timing.compile_seconds, "solve_seconds": sol.timing.solve_seconds,
                          "seconds": sol.timing.seconds, "staged": sol.timing.staged}
                kin = gj.joint_kinematics(model, sol.q)
                extra = {"axes": axes.reason, "axes_confident": bool(axes.confident), "file": str(p)}
                summary = summarise(model, tr, sol, timing=timing, calibration=cal, gaps=gaps, extra=extra)
                d = out
                if len(paths) > 1:
                    d = d / folder
                if len(models) > 1:
                    d = d / m
                write_trial_outputs(d, model, tr, sol, kin, summary, plot=not args.no_plot)
                rows.append((p.name, m, summary, d))
            except (SubjectError, KeyError, ValueError) as e:
                msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
                failures.append((f"{p.name} {m}", msg))
            except OSError as e:  # writing the results
                failures.append((f"{p.name} {m}", f"cannot write the results: {e}"))
            bar.step(f"{p.name} {m}")
    bar.close()
    if rows:
        print(f"{'trial':24} {'model':5} {'frames':>6} {'converged':>9} {'max |Phi|':>9} {'marker RMS':>10} "
              f"{'solve s':>7} {'compile s':>9}")
    for name, m, s, d in rows:
        cr = s["max_constraint_residual"]
        print(f"{name[:24]:24} {m:5} {s['frames']:>6} {s['converged_fraction']:>9.1%} "
              f"{(f'{cr:.1e}' if cr is not None else 'n/a'):>9} "
              f"{(s['marker_rms_mm'] or float('nan')):>7.2f} mm {s['solve_seconds']:>7.3f} {s['compile_seconds']:>9.2f}")
        for v in s["outcomes"].values():
            if v["frames"]:
                shown = ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in v["frames"][:8])
                print(f"  warning: {v['count']} frame(s) {v['meaning']}: {shown}{' ...' if len(v['frames']) > 8 else ''} "
                      "(kept as empty rows; see frames.csv)")
        short = s.get("gaps", {}).get("segments_with_too_few_markers", {})
        if short:
            desc = ", ".join(f"{seg} {sum(b - a + 1 for a, b in fr)}" for seg, fr in short.items())
            print(f"  warning: frames with fewer than 3 visible markers on a segment: {desc}")
        longest = s.get("gaps", {}).get("longest_gap_frames", {})
        if longest:
            lab, n = max(longest.items(), key=lambda kv: kv[1])
            if n > 1:
                print(f"  note: longest gap {n} frames ({lab}); "
                      f"{s['gaps']['frames_with_missing_markers']} frame(s) miss at least one marker")
        print(f"  -> {d}")
    for what, msg in failures:
        print(f"gojax solve: error: {what}: {msg}", file=sys.stderr)
    return 2 if failures else 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gojax", description="Lower-limb multibody kinematics optimisation")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="the seven-model study on the package's own synthetic subject")
    d.add_argument("--out", default="gojax-demo", help="folder for the tables, figures and summary.json")
    d.add_argument("--frames", type=int, default=300)
    d.add_argument("--noise", type=float, default=1.0, help="marker noise, mm")
    d.add_argument("--sta", type=float, default=10.0, help="soft-tissue artefact amplitude, mm")
    d.add_argument("--true-model", default="PPS", help="the joint model that generates the true motion")
    d.set_defaults(func=_demo)
    c = sub.add_parser("compare", help="the seed paper's study: Tables 1-2 and Figures 1-3 on your trials")
    c.add_argument("static")
    c.add_argument("trials", nargs="+")
    c.add_argument("--side", default="right", choices=("right", "left"))
    c.add_argument("--out", default="gojax-compare")
    c.add_argument("--models", default="all", help="comma-separated joint models (default: the seven)")
    c.add_argument("--markerset", default=None, help="built-in marker set name or a TOML/JSON mapping file")
    c.set_defaults(func=_compare)
    k = sub.add_parser("calibrate", help="fit parallel-mechanism constants to trials by gradient through the solver")
    k.add_argument("static")
    k.add_argument("trials", nargs="+")
    k.add_argument("--model", default="PPS")
    k.add_argument("--params", default="knee", help="mechanisms or constants, e.g. knee or knee.ACL_length,ankle")
    k.add_argument("--side", default="right", choices=("right", "left"))
    k.add_argument("--steps", type=int, default=30)
    k.add_argument("--regularisation", type=float, default=1.0)
    k.add_argument("--markerset", default=None)
    k.add_argument("--out", default="gojax-calibrate")
    k.set_defaults(func=_calibrate)
    s = sub.add_parser(
        "solve",
        help="calibrate on a static trial and solve C3D/TRC trials; writes angles, displacements, q, .mot, figure",
        description="Calibrate a model on STATIC (use '-' when there is none: a quiet window of each trial "
        "calibrates it) and solve every TRIAL. Writes angles.csv, displacements.csv, frames.csv, q.npz, "
        "kinematics.mot, angles.png and summary.json (one sub-folder per trial and per model when several).",
    )
    s.add_argument("static", help="static trial (C3D or TRC), or '-' for none")
    s.add_argument("trials", nargs="+", help="dynamic trials (C3D or TRC)")
    s.add_argument("--model", default="PPS", help="joint model (ankle, knee, hip), e.g. PPS; comma-separated list or 'all'")
    s.add_argument("--side", default="right", help="right or left")
    s.add_argument("--out", default="gojax_results", help="output folder")
    s.add_argument("--markerset", default=None, help="built-in marker set (opensim-gait2354, plug-in-gait, isb, cast) "
                   "or a TOML/JSON mapping file (default: detected)")
    s.add_argument("--units", default=None, help="override the files' length units (mm, cm, m)")
    s.add_argument("--hip-functional", default=None, help="functional hip trial: SCoRE hip centre")
    s.add_argument("--knee-functional", default=None, help="functional knee trial: SARA knee axis")
    s.add_argument("--mechanism-reference", default="static", choices=("static", "frames"),
                   help="reference pose of P mechanisms: the static (default) or coinciding segment frames")
    s.add_argument("--no-plot", action="store_true", help="do not draw angles.png")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_solve)
    return p


def console_main() -> int:
    """The ``gojax`` command: :func:`main` with JAX's persistent compilation cache on
    (each command is a fresh process; it reuses the solvers earlier runs compiled) in
    :func:`gojax.solver.default_cache_dir`, unless ``GOJAX_CACHE_DIR`` is set empty."""
    from .._config import configure

    cache = os.environ.get("GOJAX_CACHE_DIR", None) != ""
    try:
        configure(x64=True, cache=cache)
    except OSError as e:  # an unwritable home: run without the cache
        configure(x64=True, cache=False)
        print(f"gojax: compilation cache off ({e})", file=sys.stderr)
    return main()


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (CommandLineError, FileNotFoundError, KeyError, ValueError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"gojax {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console_main())
