"""``gojax solve``: calibrate a model on a static and solve trials; one folder of results per trial and model.

Both limbs with one pelvis by default (``--side both``, :func:`gojax.subject._bilateral.calibrate_limbs`)
where the static and the trial have the markers of both; where one of them lacks a limb's markers,
the limb it has, with a note naming the missing limb and its markers (an explicit ``--side both``
then is an error). ``--side right`` or ``--side left`` solves that limb alone, as a single limb.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .._errors import CommandLineError
from ._outcome import check_writable, edge_frames, exit_status, mm, remove_previous, unsolved_frames, write_in_place
from ._progress import Progress
from ._subject import subject_measurements, vendor_comparison, write_vendor_figure

__all__ = ["solve"]


def _functional_labels(resolved, segment: str):
    """Technical markers of a segment (its markers that are not landmarks), or all of them."""
    landmarks = set(resolved.landmarks.values())
    labs = list(resolved.segments.get(segment, ()))
    tech = [x for x in labs if x not in landmarks]
    return tech if len(tech) >= 3 else labs


def _functional(args, side: str, markerset, said: str = ""):
    """The functional hip centre and knee axis of ``side`` ("both": ``{"right": ..., "left": ...}``)."""
    from ..subject import detect_markerset, load_standard, rename_labels, sara_axis, score_centre

    if side == "both":
        return {s: _functional(args, s, markerset, f"{s} ") for s in ("right", "left")}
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
            f"functional {said}{key.replace('_', ' ')} from {Path(path).name}: {len(p)} {prox} and {len(d)} {dist} "
            f"markers, range {res.range_deg:.0f} deg, residual {res.rms_mm:.1f} mm"
        )
        out[key] = res
    return out


def _normative(args):
    """The ``--normative`` CSV, read (None without one); a bad file stops the command before any solve."""
    if not getattr(args, "normative", None):
        return None
    from ..study import read_normative

    if not Path(args.normative).is_file():
        raise CommandLineError(f"--normative {args.normative}: no such file")
    try:
        return read_normative(args.normative)
    except (ValueError, OSError) as e:
        raise CommandLineError(f"--normative {args.normative}: {e}") from None


def _write_outputs(folder, args, model, trial, sol, kin, summary, title, normative=None, plot=True):
    """The result files of one trial and model (the angles figure with ``plot``), and with
    ``--report`` (or ``--normative``) its gait report."""
    from ..data import write_trial_outputs
    from ..view import write_scene

    write_trial_outputs(folder, model, trial, sol, kin, summary, plot=plot)
    write_scene(folder, model, trial, sol, summary=summary, kinematics=kin)  # scene.npz, for `gojax view`
    if getattr(args, "report", False) or getattr(args, "normative", None):
        from ..study import write_gait_report

        write_gait_report(Path(folder) / "report", model, trial, sol.q, kin, normative=normative, title=title)


def solve(args) -> int:
    import warnings

    shown = set()

    def show(message, category, filename, lineno, file=None, line=None):
        # once per text: calibrating each model repeats the static's warnings (and a filter change
        # inside the library resets Python's own once-per-location registry)
        if str(message) not in shown:
            shown.add(str(message))
            print(f"gojax solve: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = show
        return _solve_batch(args)


def _other(side: str) -> str:
    return "left" if side == "right" else "right"


def _limbs_of_static(args, static, markerset) -> tuple[str, dict]:
    """The limbs to solve with this static: ``args.side``, or for both limbs (the default) "both"
    where it has the landmarks of both, else the limb it has (printing a note; an error for an
    explicit ``--side both``); and ``{side: what the static lacks}`` of a limb left out. Prints the
    marker set's reading of the labels."""
    from ..subject import detect_markerset, static_limbs

    name = Path(args.static).name
    if args.side in ("right", "left"):
        # a static without its landmarks fails here, once; the label -> role mapping in one line
        found = detect_markerset(static, args.side, markerset)
        print(f"marker set {found.name!r} ({found.protocol}): {found.one_line()}")
        return args.side, {}
    found, lacking = static_limbs(static, markerset)
    for side, what in lacking.items():
        if args.side == "both":
            raise CommandLineError(
                f"--side both: the static {name} lacks {what}, so the {side} limb cannot be modelled; "
                f"--side {_other(side)} solves the {_other(side)} limb alone"
            )
        print(
            f"note: the static {name} lacks {what}: the {_other(side)} limb alone is solved "
            f"(--side {_other(side)}; --side both to require both limbs)"
        )
    first = next(iter(found.values()))
    roles = {lab: r for ms in found.values() for lab, r in ms.roles.items()}
    print(f"marker set {first.name!r} ({first.protocol}): " + " ".join(f"{lab}={r}" for lab, r in roles.items()))
    return ("both" if len(found) == 2 else next(iter(found))), {s: f"the static lacks {w}" for s, w in lacking.items()}


def _solve_batch(args) -> int:
    # the angles figures are drawn by another process, on another core: its matplotlib import
    # and its drawing overlap this one's work (drawn here if it cannot start). The command line
    # starts it before it imports JAX (gojax.cli.console_main); started here otherwise, with its
    # panels built at once for the limbs asked for (both, unless a side is given).
    figures = getattr(args, "figure_worker", None)
    if figures is None and not args.no_plot:
        from .._figure_processes import FigurePool

        figures = FigurePool.for_side(getattr(args, "side", None))
    from ..solver import host_cores

    preload = _Preload(args)
    many = len(args.trials) * max(1, len(preload.models)) >= MANY_FIGURES
    if figures is not None and many and host_cores() > FIGURE_CORES:
        figures.add_process()  # a session on a host with cores to spare: its figures on a second process too
    try:
        return _solve_all(args, figures)
    finally:
        preload.stop()
        if figures is not None:
            figures.close()  # after an error: every figure sent is finished before the command ends


#: Figures from which ``gojax solve`` draws on two processes instead of one (each costs its start:
#: about 1.2 s of CPU), on a host of more than :data:`FIGURE_CORES` cores.
MANY_FIGURES = 4
#: The cores up to which one figure process draws every figure of a session. On two, one process
#: keeps up with the solving (a figure of both limbs takes about 70 ms of CPU; a trial and model
#: solved, checked and written, 100 ms or more) and a second one takes its start from the
#: solving: measured on the 2-core machine, the session of ``benchmarks/bench_process.py``
#: (10 trials x 7 models) took 10.96-11.84 s with one figure process against 11.61-12.14 s with
#: two, and 1.5-1.9 s less CPU (runs alternated, gojax 4175867).
FIGURE_CORES = 2


class _Preload:
    """The solver programs that the command will run, loaded in other threads while it reads and
    calibrates (:func:`gojax.solver.preload_programs`; where earlier commands stored them: a warm
    cache), for the joint models of ``--model`` and the limbs of ``--side`` (both by default: a
    static with one limb's markers makes that guess useless, not wrong), in the order the command
    needs them, by up to :data:`PRELOAD_THREADS` threads (one per core). XLA's reading of a
    compiled program leaves Python's lock free, so it overlaps this thread's work and the other
    readings; a program the solve needs while it is being loaded is waited for, not loaded twice."""

    def __init__(self, args):
        import threading
        from collections import deque

        from ..model import JOINT_MODELS
        from ..solver import host_cores, main_program_labels

        self.models = [m for m in _model_names(args.model) if m in JOINT_MODELS]
        sides = (args.side,) if args.side in ("right", "left") else ("right", "left")
        self._labels = deque(main_program_labels([{s: m for s in sides} for m in self.models]))
        self._quick = None if compilation(args) == "tiered" else False  # the level the solves will take
        self._stopped = threading.Event()
        threads = max(1, min(PRELOAD_THREADS, host_cores(), len(self._labels)))
        self._threads = [threading.Thread(target=self._run, name="gojax-preload", daemon=True) for _ in range(threads)]
        for thread in self._threads:
            thread.start()

    def _run(self) -> None:
        from ..solver import preload_programs

        while not self._stopped.is_set():
            try:
                label = self._labels.popleft()  # the next one the command needs (deque: one taker each)
            except IndexError:
                return
            try:
                preload_programs([label], self._quick)
            except Exception:  # noqa: BLE001 - the solve loads the program itself, and reports what fails
                pass

    def stop(self) -> None:
        """No further program; wait for those being loaded (none is left half-made at exit)."""
        self._stopped.set()
        for thread in self._threads:
            thread.join()


#: The threads that load a command's programs at most (:class:`_Preload`), one per core below that.
PRELOAD_THREADS = 2


def compilation(args) -> str:
    """How the command's solver programs are compiled (:attr:`gojax.Solver.compilation`): tiered
    for one trial (quick programs first: a first run compiles about 40 % faster, and a short
    trial's solve is a small part of the command), optimised for several (a session, whose
    solves pay for the optimised programs at once)."""
    return "tiered" if len(args.trials) == 1 else "optimised"


def _model_names(option: str) -> list[str]:
    """The joint models of ``--model``: the seven for ``all``, else as written (upper case,
    unchecked)."""
    if option.strip().lower() == "all":
        from ..model import JOINT_MODELS

        return list(JOINT_MODELS)
    return [m.strip().upper() for m in option.split(",") if m.strip()]


def _solve_all(args, figures) -> int:
    from .._config import version
    from ..data import angles_figure, mask_unconverged, summarise
    from ..kinematics import joint_kinematics
    from ..model import parse_joint_model
    from ..solver import IMPLAUSIBLE, Solver
    from ..solver import solve as solve_trial
    from ..subject import SubjectError, calibrate_limbs, calibrate_static, check_fit, check_trial, load_standard

    models = _model_names(args.model)
    if not models:
        raise CommandLineError(
            f"--model {args.model!r} names no joint model; give one (e.g. --model PPS), a comma-separated "
            "list (--model SSS,PPS) or --model all"
        )
    for m in models:
        parse_joint_model(m)
    if args.side not in (None, "both", "right", "left"):
        raise CommandLineError(f"--side must be both, right or left, got {args.side!r}")
    paths = [Path(p) for p in args.trials]
    no_static = args.static in ("-", "none", "NONE")
    for p in ([] if no_static else [Path(args.static)]) + paths:
        if not p.exists():
            raise CommandLineError(f"no such file: {p}")
    markerset = args.markerset
    if markerset and Path(markerset).suffix.lower() in (".toml", ".json") and not Path(markerset).exists():
        raise CommandLineError(f"no such marker set file: {markerset}")
    out = Path(args.out)
    check_writable(out)
    normative = _normative(args)
    static = None
    limbs = args.side if args.side in ("right", "left") else "both"  # without a static: each trial's own
    static_lacking = {}  # side -> what the static lacks, for a limb left out
    if not no_static:
        static, _, axes = load_standard(args.static, units=args.units)
        if not axes.confident:
            print(
                f"gojax solve: warning: lab axes of {Path(args.static).name} uncertain: {axes.reason}", file=sys.stderr
            )
        limbs, static_lacking = _limbs_of_static(args, static, markerset)
    functional = _functional(args, limbs, markerset)

    names = [p.stem for p in paths]
    dup = {n for n in names if names.count(n) > 1}
    folder_names = [f"{k:02d}_{n}" if n in dup else n for k, n in enumerate(names)]
    bar = Progress(len(paths) * len(models), args.quiet)
    solver = Solver(compilation=compilation(args))
    failures, rows = [], []
    calibrations = {}  # (model, the trial's labels) -> (Calibration, {side: what the labels lack}), with a static
    notes = set()  # the notes of a limb left out, printed once per trial
    solved_frames, incomplete, failed_runs = 0, 0, 0

    def destination(folder, m):
        d = out / folder if len(paths) > 1 else out
        return d / m if len(models) > 1 else d

    def failed(what, msg, folder, ms):
        nonlocal incomplete, failed_runs
        incomplete += len(ms)
        failed_runs += len(ms)
        gone = [remove_previous(destination(folder, m)) for m in ms]
        failures.append((what, msg + (" (a previous run's results there removed)" if any(gone) else "")))

    print(
        f"gojax {version()} solve: {len(paths)} trial(s) x {len(models)} model(s), "
        f"{'both limbs' if limbs == 'both' else f'{limbs} limb'}, "
        f"static: {'none (quiet window of each trial)' if no_static else Path(args.static).name}"
    )
    bar.show("loading")
    for p, folder in zip(paths, folder_names):
        try:
            trial, _, axes = load_standard(p, units=args.units)
            if not axes.confident:
                print(f"gojax solve: warning: lab axes of {p.name} uncertain: {axes.reason}", file=sys.stderr)
        except (FileNotFoundError, ValueError) as e:
            failed(p.name, str(e), folder, models)
            for _ in models:
                bar.step(f"{p.name}: failed")
            continue
        for m in models:
            bar.show(f"{p.name} {m}")
            figure = None  # the ticket of the angles figure the worker is drawing
            try:
                # one static calibrates each model once for every trial with the same labels
                key = None if static is None else (m, tuple(sorted(trial.labels)))
                cal, lacking = calibrations.get(key) or (None, {})
                if cal is None:
                    options = dict(
                        labels=trial.labels,
                        mechanism_reference=args.mechanism_reference,
                        measurements=subject_measurements(args, p if static is None else args.static, limbs),
                        hip_regression=getattr(args, "hip_regression", "davis"),
                    )
                    source = trial if static is None else static
                    if limbs == "both":  # both limbs where the trial (and the static) have them
                        cal, lacking = calibrate_limbs(source, m, markerset, functional, **options)
                    else:
                        cal = calibrate_static(source, m, limbs, markerset, functional, **options)
                    if key is not None:
                        calibrations[key] = (cal, lacking)
                # the static has both limbs (else `limbs` is one): what a limb lacks is the trial's
                for side, what in lacking.items():
                    if args.side == "both":
                        raise SubjectError(
                            f"--side both: {p.name} lacks {what}, so the {side} limb cannot be solved; "
                            f"--side {_other(side)} solves the {_other(side)} limb alone"
                        )
                    if (p, side) not in notes:
                        notes.add((p, side))
                        print(
                            f"note: {p.name} lacks {what}: the {cal.side} limb alone is solved "
                            f"(--side {cal.side}; --side both to require both limbs)"
                        )
                tr = cal.prepare(trial)
                model = cal.model
                gaps = check_trial(model, tr)
                sol = mask_unconverged(solve_trial(model, tr, solver))  # unconverged frames NaN everywhere
                unsolved = unsolved_frames(sol)
                fit = check_fit(cal, tr, sol)  # converged frames beyond the static: IMPLAUSIBLE (kept, flagged)
                sol = fit.apply(sol)
                kin = joint_kinematics(model, sol.q)
                if figures is not None:  # drawn by the worker while this one writes the results
                    figure = figures.render(*angles_figure(model, tr, sol, kin))
                extra = {"axes": axes.reason, "axes_confident": bool(axes.confident), "file": str(p)}
                if lacking or static_lacking:
                    extra["limbs_not_solved"] = {
                        **static_lacking,
                        **{s: f"the trial lacks {w}" for s, w in lacking.items()},
                    }
                extra["fit_check"] = fit.info()
                summary = summarise(model, tr, sol, calibration=cal, gaps=gaps, extra=extra)
                lead, trail = edge_frames(sol)
                summary["frames_outside_view"] = {"leading": lead, "trailing": trail}
                if getattr(args, "compare_vendor", False):
                    summary["vendor_comparison"], vendor = vendor_comparison(p, cal.side, kin)
                d = destination(folder, m)
                here = figures is None and not args.no_plot  # without the worker process: drawn here
                write_in_place(
                    d, _write_outputs, args, model, tr, sol, kin, summary, f"{p.name}: {m}", normative, plot=here
                )
                if figure is not None:  # written into the results, now in place
                    figures.save(figure, d / "angles.png")
                    figure = None
                if getattr(args, "compare_vendor", False) and not args.no_plot:
                    write_vendor_figure(
                        d, tr.time, kin, vendor, summary["vendor_comparison"], f"{p.name} {m}", cal.side
                    )
                rows.append((p.name, m, summary, d))
                solved_frames += summary["converged_frames"] + summary["implausible_frames"]
                incomplete += unsolved > 0 or fit.n_implausible > 0
            except (SubjectError, KeyError, ValueError) as e:
                msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
                failed(f"{p.name} {m}", msg, folder, [m])
            except OSError as e:  # writing the results
                failed(f"{p.name} {m}", f"cannot write the results: {e}", folder, [m])
            finally:
                if figure is not None:  # its trial's results were not written
                    figures.discard(figure)
            bar.step(f"{p.name} {m}")
    if figures is not None:
        bar.show("figures")
        for path, msg in figures.close().items():
            failures.append((path, f"cannot draw the angles figure: {msg}"))
            incomplete += 1
            failed_runs += 1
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
            f"{mm(s['marker_rms_mm'])} {s['solve_seconds']:>7.3f} {s['compile_seconds']:>9.2f}"
        )
        edges = s.get("frames_outside_view", {})
        if edges.get("leading") or edges.get("trailing"):
            print(
                f"  note: {edges['leading']} frame(s) at the start and {edges['trailing']} at the end have too few "
                "markers (subject out of view): outside the solved interval, not counted as unsolved"
            )
        if s.get("marker_rms_mm_per_side"):
            print(
                "  both limbs: marker RMS "
                + ", ".join(f"{k} {mm(v).strip()}" for k, v in s["marker_rms_mm_per_side"].items())
            )
        if s["frames_not_converged"] and s["converged_frames"]:
            print(f"  note: marker RMS and max |Phi| are over the {s['converged_frames']} converged frames")
        for key, v in s["outcomes"].items():
            if v["frames"] and key != "implausible":  # kept with values: said below
                shown = ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in v["frames"][:8])
                print(
                    f"  warning: {v['count']} frame(s) {v['meaning']}: {shown}{' ...' if len(v['frames']) > 8 else ''} "
                    "(kept as empty rows; see frames.csv)"
                )
        if s["fit_check"]["warning"]:
            print(f"  warning: {s['fit_check']['warning']} (values kept, result {IMPLAUSIBLE} in frames.csv)")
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
    status = exit_status(solved_frames, incomplete)
    runs = len(paths) * len(models)
    if status:
        print(
            f"gojax solve: {'nothing could be solved' if solved_frames == 0 else 'incomplete'}: "
            f"{runs - incomplete} of {runs} trial-model run(s) solved every frame with markers; "
            f"{failed_runs} failed, {incomplete - failed_runs} with unsolved or implausible frames (exit status {status})",
            file=sys.stderr,
        )
    return status
