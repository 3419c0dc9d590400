"""``gojax warmup``: compile, once, the programs that ``gojax solve`` runs for each joint model."""

from __future__ import annotations

import time

from .._errors import CommandLineError

__all__ = ["warmup"]


def warmup(args) -> int:
    from ..model import JOINT_MODELS
    from ..solver import program_folder, warm_up
    from ..study.synthetic import subject_model

    models = JOINT_MODELS if args.models == "all" else tuple(m.strip().upper() for m in args.models.split(","))
    unknown = [m for m in models if m not in JOINT_MODELS]
    if unknown:
        raise CommandLineError(f"unknown joint model(s) {unknown}: choose among {', '.join(JOINT_MODELS)} or 'all'")
    sides = ("right", "left") if args.side == "both" else (args.side,)
    folder = program_folder()
    if folder is None:
        raise CommandLineError(
            "the compilation cache is off (GOJAX_CACHE_DIR is empty), so nothing would be kept for later "
            "commands; unset GOJAX_CACHE_DIR or set it to a folder"
        )
    print(f"gojax warmup: {len(models)} joint model(s) x {len(sides)} side(s), programs kept in {folder.parent}")
    t0 = time.perf_counter()
    for side in sides:
        for m in models:
            seconds = warm_up(subject_model(m, side), fallback=not args.no_fallback)
            parts = ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items())
            print(f"  {m} {side}: {parts}", flush=True)
    print(f"done in {time.perf_counter() - t0:.0f} s: gojax solve now loads these programs instead of compiling them")
    return 0
