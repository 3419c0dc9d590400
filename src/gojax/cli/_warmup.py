"""``gojax warmup``: compile, once, the programs that ``gojax solve`` runs for each joint model."""

from __future__ import annotations

import time

from .._errors import CommandLineError

__all__ = ["warmup"]

#: ``--side`` -> the limbs whose programs are compiled: "both" is one model of both limbs (what
#: ``gojax solve`` runs by default), "right" and "left" single limbs; their programs differ.
WARMUP_LIMBS = {"both": ("both",), "right": ("right",), "left": ("left",), "all": ("both", "right", "left")}


def _model(joint_model: str, limbs: str):
    """The synthetic subject's model of ``limbs`` ("both": its right and mirrored left limb on one pelvis)."""
    from ..model import bilateral_model
    from ..study.synthetic import subject_model

    if limbs == "both":
        return bilateral_model(subject_model(joint_model, "right"), subject_model(joint_model, "left"))
    return subject_model(joint_model, limbs)


def warmup(args) -> int:
    from ..model import JOINT_MODELS
    from ..solver import program_folder, warm_up

    models = JOINT_MODELS if args.models == "all" else tuple(m.strip().upper() for m in args.models.split(","))
    unknown = [m for m in models if m not in JOINT_MODELS]
    if unknown:
        raise CommandLineError(f"unknown joint model(s) {unknown}: choose among {', '.join(JOINT_MODELS)} or 'all'")
    if args.side not in WARMUP_LIMBS:
        raise CommandLineError(f"--side must be one of {', '.join(WARMUP_LIMBS)}, got {args.side!r}")
    sides = WARMUP_LIMBS[args.side]
    folder = program_folder()
    if folder is None:
        raise CommandLineError(
            "the compilation cache is off (GOJAX_CACHE_DIR is empty), so nothing would be kept for later "
            "commands; unset GOJAX_CACHE_DIR or set it to a folder"
        )
    said = {"both": "both limbs", "right": "right limb", "left": "left limb"}
    print(
        f"gojax warmup: {len(models)} joint model(s) x {' + '.join(said[s] for s in sides)}, "
        f"programs kept in {folder.parent}"
    )
    t0 = time.perf_counter()
    for side in sides:
        for m in models:
            seconds = warm_up(_model(m, side), fallback=not args.no_fallback)
            parts = ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items())
            print(f"  {m} {said[side]}: {parts}", flush=True)
    print(f"done in {time.perf_counter() - t0:.0f} s: gojax solve now loads these programs instead of compiling them")
    return 0
