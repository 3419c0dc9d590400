"""``gojax solve``: calibrate a model on a static and solve trials; one folder of results per trial and model."""

from __future__ import annotations

import sys
from pathlib import Path

from .._errors import CommandLineError
from ._progress import Progress

__all__ = ["solve"]


def _functional_labels(resolved, segment: str):
    """Technical markers of a segment (its markers that are not landmarks), or all of them."""
    landmarks = set(resolved.landmarks.values())
    labs = list(resolved.segments.get(segment, ()))
    tech = [x for x in labs if x not in landmarks]
    return tech if len(tech) >= 3 else labs


def _functional(args, side: str, markerset):
    from ..subject import detect_markerset, load_standard, rename_labels, sara_axis, score_centre

    out = {}
    for key, path, prox, dist, fn in (
        ("hip_centre", args.hip_functional, "pelvis", "thigh", score_centre),
        ("knee_axis", args.knee_functional, "thigh", "shank", sara_axis),
    ):
        if not path:
            continue
        trial, _, _ = load_standard(path, units=args.units)
        r = detect_markerset(trial.labels, side, markerset, require_landmarks=False)
        trial = rename_labels(trial, r.rename)
        p, d = _functional_labels(r, prox), _functional_labels(r, dist)
        res = fn(trial, p, d)
        print(
            f"functional {key.replace('_', ' ')} from {Path(path).name}: {len(p)} {prox} and {len(d)} {dist} "
            f"markers, range {res.range_deg:.0f} deg, residual {res.rms_mm:.1f} mm"
        )
        out[key] = res
    return out


def solve(args) -> int:
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"gojax solve: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = show
        return _solve_batch(args)


def _solve_batch(args) -> int:
    from .._config import version
    from ..data import summarise, write_trial_outputs
    from ..kinematics import joint_kinematics
    from ..model import JOINT_MODELS, parse_joint_model
    from ..solver import solve as solve_trial
    from ..subject import SubjectError, calibrate_static, check_trial, detect_markerset, load_standard

    models = [m.strip().upper() for m in args.model.split(",") if m.strip()]
    if args.model.strip().lower() == "all":
        models = list(JOINT_MODELS)
    for m in models:
        parse_joint_model(m)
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
            print(
                f"gojax solve: warning: lab axes of {Path(args.static).name} uncertain: {axes.reason}", file=sys.stderr
            )
        detect_markerset(static.labels, args.side, markerset)  # a static without its landmarks fails here, once
    functional = _functional(args, args.side, markerset)

    names = [p.stem for p in paths]
    dup = {n for n in names if names.count(n) > 1}
    folder_names = [f"{k:02d}_{n}" if n in dup else n for k, n in enumerate(names)]
    bar = Progress(len(paths) * len(models), args.quiet)
    failures, rows = [], []
    print(
        f"gojax {version()} solve: {len(paths)} trial(s) x {len(models)} model(s), {args.side} limb, "
        f"static: {'none (quiet window of each trial)' if no_static else Path(args.static).name}"
    )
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
                cal = calibrate_static(
                    trial if static is None else static,
                    m,
                    args.side,
                    markerset,
                    functional,
                    labels=trial.labels,
                    mechanism_reference=args.mechanism_reference,
                )
                tr = cal.prepare(trial)
                model = cal.model
                gaps = check_trial(model, tr)
                sol = solve_trial(model, tr)
                timing = {
                    "compile_seconds": sol.timing.compile_seconds,
                    "solve_seconds": sol.timing.solve_seconds,
                    "seconds": sol.timing.seconds,
                    "staged": sol.timing.staged,
                }
                kin = joint_kinematics(model, sol.q)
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
        print(
            f"{'trial':24} {'model':5} {'frames':>6} {'converged':>9} {'max |Phi|':>9} {'marker RMS':>10} "
            f"{'solve s':>7} {'compile s':>9}"
        )
    for name, m, s, d in rows:
        cr = s["max_constraint_residual"]
        print(
            f"{name[:24]:24} {m:5} {s['frames']:>6} {s['converged_fraction']:>9.1%} "
            f"{(f'{cr:.1e}' if cr is not None else 'n/a'):>9} "
            f"{(s['marker_rms_mm'] or float('nan')):>7.2f} mm {s['solve_seconds']:>7.3f} {s['compile_seconds']:>9.2f}"
        )
        for v in s["outcomes"].values():
            if v["frames"]:
                shown = ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in v["frames"][:8])
                print(
                    f"  warning: {v['count']} frame(s) {v['meaning']}: {shown}{' ...' if len(v['frames']) > 8 else ''} "
                    "(kept as empty rows; see frames.csv)"
                )
        short = s.get("gaps", {}).get("segments_with_too_few_markers", {})
        if short:
            desc = ", ".join(f"{seg} {sum(b - a + 1 for a, b in fr)}" for seg, fr in short.items())
            print(f"  warning: frames with fewer than 3 visible markers on a segment: {desc}")
        longest = s.get("gaps", {}).get("longest_gap_frames", {})
        if longest:
            lab, n = max(longest.items(), key=lambda kv: kv[1])
            if n > 1:
                print(
                    f"  note: longest gap {n} frames ({lab}); "
                    f"{s['gaps']['frames_with_missing_markers']} frame(s) miss at least one marker"
                )
        print(f"  -> {d}")
    for what, msg in failures:
        print(f"gojax solve: error: {what}: {msg}", file=sys.stderr)
    return 2 if failures else 0
