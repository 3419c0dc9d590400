"""The ``gojax`` command: ``demo``, ``solve``, ``compare``, ``fit``, ``markers``, ``view`` and ``warmup``, one module each.

Building the parser imports no sub-command (nor JAX): each sub-command's module is imported
when it runs, so that ``--help`` and usage errors answer at once."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .._errors import Error
from ._exit import EXIT_STATUS_HELP
from ._subject import add_subject_options

__all__ = ["main", "console_main", "console_script", "build_parser"]


def _command(module: str, name: str):
    """The sub-command ``name`` of ``gojax.cli.<module>``, imported when called with the parsed arguments."""

    def run(args):
        return getattr(importlib.import_module(f"{__package__}.{module}"), name)(args)

    run.__name__ = run.__qualname__ = name
    run.__doc__ = f"``gojax {name}``: {__package__}.{module}.{name}, imported on call."
    return run


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gojax", description="Lower-limb multibody kinematics optimisation")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="the seven-model study on the package's own synthetic subject")
    d.add_argument("--out", default="gojax-demo", help="folder for the tables, figures and summary.json")
    d.add_argument("--frames", type=int, default=300)
    d.add_argument("--noise", type=float, default=1.0, help="marker noise, mm")
    d.add_argument("--sta", type=float, default=10.0, help="soft-tissue artefact amplitude, mm")
    d.add_argument("--true-model", default="PPS", help="the joint model that generates the true motion")
    d.set_defaults(func=_command("_study", "demo"))
    c = sub.add_parser("compare", help="the seed paper's study: Tables 1-2 and Figures 1-3 on your trials")
    c.add_argument("static")
    c.add_argument("trials", nargs="+")
    c.add_argument("--side", default="right", choices=("right", "left", "both"))
    c.add_argument("--out", default="gojax-compare")
    c.add_argument("--models", default="all", help="comma-separated joint models (default: the seven)")
    c.add_argument("--markerset", default=None, help="built-in marker set name or a TOML/JSON mapping file")
    c.set_defaults(func=_command("_study", "compare"))
    k = sub.add_parser(
        "fit", aliases=["calibrate"], help="fit parallel-mechanism constants to trials by gradient through the solver"
    )
    k.add_argument("static")
    k.add_argument("trials", nargs="+")
    k.add_argument("--model", default="PPS")
    k.add_argument("--params", default="knee", help="mechanisms or constants, e.g. knee or knee.ACL_length,ankle")
    k.add_argument("--side", default="right", choices=("right", "left", "both"))
    k.add_argument("--steps", type=int, default=30)
    k.add_argument("--regularisation", type=float, default=1.0)
    k.add_argument("--markerset", default=None)
    k.add_argument("--out", default="gojax-fit")
    k.set_defaults(func=_command("_fit", "fit"))
    s = sub.add_parser(
        "solve",
        help="calibrate on a static trial and solve C3D/TRC trials; writes angles, displacements, q, .mot, figure",
        description="Calibrate a model on STATIC (use '-' when there is none: a quiet window of each trial "
        "calibrates it) and solve every TRIAL, both limbs with one pelvis by default. Writes angles.csv, "
        "displacements.csv, frames.csv, q.npz, kinematics.mot, angles.png and summary.json, and with --report "
        "the one-page gait report (one sub-folder "
        "per trial and per model when several).",
        epilog=EXIT_STATUS_HELP,
    )
    s.add_argument("static", help="static trial (C3D or TRC), or '-' for none")
    s.add_argument("trials", nargs="+", help="dynamic trials (C3D or TRC)")
    s.add_argument(
        "--model", default="PPS", help="joint model (ankle, knee, hip), e.g. PPS; comma-separated list or 'all'"
    )
    s.add_argument(
        "--side",
        default=None,
        choices=("both", "right", "left"),
        help="both (one pelvis, both limbs), right or left; default: both where the static and the trial have "
        "the markers of both limbs, else the limb they have (with a note)",
    )
    s.add_argument("--out", default="gojax_results", help="output folder")
    s.add_argument(
        "--markerset",
        default=None,
        help="built-in marker set (opensim-gait2354, ist, isb, cast) or a TOML/JSON file (default: detected)",
    )
    s.add_argument("--units", default=None, help="override the files' length units (mm, cm, m)")
    s.add_argument("--hip-functional", default=None, help="functional hip trial: SCoRE hip centre")
    s.add_argument("--knee-functional", default=None, help="functional knee trial: SARA knee axis")
    s.add_argument(
        "--mechanism-reference",
        default="static",
        choices=("static", "frames"),
        help="reference pose of P mechanisms: the static (default) or coinciding segment frames",
    )
    s.add_argument("--no-plot", action="store_true", help="do not draw angles.png")
    s.add_argument(
        "--report",
        action="store_true",
        help="also write report.pdf and report.png: the one-page gait report (both sides over the gait cycle)",
    )
    s.add_argument(
        "--normative",
        default=None,
        help="a CSV of normative mean and SD per %% gait cycle (variable,percent,mean,sd) drawn as a grey band "
        "on the report (implies --report)",
    )
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    add_subject_options(s)
    s.set_defaults(func=_command("_solve", "solve"))
    mk = sub.add_parser(
        "markers",
        help="how gojax reads a trial's labels: protocol, role of every label, what each joint model lacks",
        description="Read FILE's labels as anatomical roles, print the detected protocol, the role of every "
        "label (and why the others are not used) and what each joint model lacks; --write FILE.toml writes "
        "an editable marker set that `gojax solve --markerset FILE.toml` takes back.",
    )
    mk.add_argument("file", help="a trial (C3D or TRC)")
    mk.add_argument("--side", default="both", choices=("right", "left", "both"))
    mk.add_argument("--write", default=None, metavar="FILE.toml", help="write the marker set as an editable TOML file")
    mk.add_argument("--markerset", default=None, help="check this marker set (built-in name or TOML/JSON file) instead")
    mk.add_argument("--units", default=None, help="the file's length units, when it does not say (mm, cm, m)")
    mk.set_defaults(func=_command("_markers", "markers"))
    v = sub.add_parser(
        "view",
        help="the interactive 3-D page of a solve's result: markers, segments, joints, mechanisms, angles",
        description="Write one self-contained HTML page (no server; opens offline) that plays a result folder "
        "of gojax solve: measured and model markers, natural coordinates and anatomical frames, joint centres "
        "and JCS axes, ligaments and contacts of parallel mechanisms, joint-angle curves. Two folders (two models "
        "of the same trial): side by side, or overlaid with --overlay.",
    )
    v.add_argument("out_dirs", nargs="+", metavar="OUT_DIR", help="result folder(s) of gojax solve (one or two)")
    v.add_argument("--overlay", action="store_true", help="draw the two results in one view")
    v.add_argument("-o", "--output", default=None, help="the HTML file (default: OUT_DIR/view.html)")
    v.set_defaults(func=_command("_view", "view"))
    w = sub.add_parser(
        "warmup",
        help="compile once the programs gojax solve runs for each joint model (later commands load them)",
        description="Trace and compile the solver programs of the joint models, for both limbs with one pelvis "
        "(what gojax solve runs by default) or a single limb (--side right, left; all: the three), and keep "
        "them in the compilation cache (GOJAX_CACHE_DIR, default ~/.cache/gojax/jax): the first "
        "gojax solve of each model then loads its program in about a second instead of compiling it. "
        "Any subject, marker set (up to 8 markers per segment) and trial length shares them. They are the "
        "optimised programs, which a command of one trial otherwise compiles only after its quick ones have "
        "solved gojax.solver.TIER_FRAMES frames.",
    )
    w.add_argument("--models", default="all", help="comma-separated joint models (default: the seven)")
    w.add_argument(
        "--side",
        default="both",
        choices=("both", "right", "left", "all"),
        help="both: the programs of both limbs on one pelvis (gojax solve's default); right, left: of a "
        "single limb (gojax solve --side right/left); all: the three",
    )
    w.add_argument(
        "--no-fallback",
        action="store_true",
        help="skip the fallback methods' programs (compiled later only if a trial has a frame that needs them)",
    )
    w.set_defaults(func=_command("_warmup", "warmup"))
    return p


def console_main() -> int:
    """The ``gojax`` command: :func:`main` with JAX's persistent compilation cache on
    (each command is a fresh process; it reuses the solvers earlier runs compiled) in
    :func:`gojax.solver.default_cache_dir`, unless ``GOJAX_CACHE_DIR`` is set empty.

    The arguments are parsed first: ``--help`` and usage errors exit before JAX is imported."""
    args = build_parser().parse_args()
    if args.command == "solve" and not args.no_plot:
        # the process that draws the angles figures, started before JAX is imported (its own
        # matplotlib import and its panels overlap this one's JAX import): see gojax solve
        from .._figure_processes import FigurePool

        args.figure_worker = FigurePool.for_side(args.side)
    from .._config import configure

    cache = os.environ.get("GOJAX_CACHE_DIR", None) != ""
    try:
        configure(x64=True, cache=cache)
    except OSError as e:  # an unwritable home: run without the cache
        configure(x64=True, cache=False)
        print(f"gojax: compilation cache off ({e})", file=sys.stderr)
    return _run(args)


def console_script() -> None:
    """The ``gojax`` script (and ``python -m gojax.cli``): :func:`console_main`, then the
    process ends at once with its exit status. Every result is written and closed by then; the
    interpreter's teardown that is skipped (the destructors of JAX's and XLA's objects and of
    the modules) takes a third to half a second of every command (measured with jaxlib
    0.10.2). JAX's pending effects are waited for and the output streams flushed first; an
    exception that escapes the command ends the process as usual, with its traceback."""
    status = console_main()
    if "jax" in sys.modules:
        sys.modules["jax"].effects_barrier()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said
            pass
    os._exit(status if isinstance(status, int) else 1)


def main(argv=None) -> int:
    """Run the ``gojax`` command on ``argv`` (default: ``sys.argv[1:]``) in this process's JAX
    settings; returns the exit status (errors of the input: 2, with the message on stderr)."""
    return _run(build_parser().parse_args(argv))


def _run(args) -> int:
    try:
        return args.func(args)
    except (Error, FileNotFoundError, KeyError, ValueError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"gojax {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console_main())
