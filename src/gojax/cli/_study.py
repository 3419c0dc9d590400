"""``gojax demo`` and ``gojax compare``: the seven-model study, on the synthetic subject or on your trials."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .._errors import CommandLineError

__all__ = ["demo", "compare"]


def demo(args) -> int:
    from ..study import run_demo

    run_demo(args.out, n_frames=args.frames, noise_mm=args.noise, sta_mm=args.sta, true_model=args.true_model)
    return 0


def compare(args) -> int:
    from .. import study

    for p in [args.static] + list(args.trials):
        if not Path(p).exists():
            raise CommandLineError(f"no such file: {p}")
    models = tuple(m.strip().upper() for m in args.models.split(",")) if args.models != "all" else None
    kw = {"models": models} if models else {}
    t0 = time.perf_counter()
    comp = study.compare_models(
        args.static,
        list(args.trials),
        side=args.side,
        markerset=args.markerset,
        progress=lambda m: print("  " + m, flush=True),
        **kw,
    )
    tables = study.write_tables(comp, args.out)
    study.write_figures(comp, args.out)
    for side in comp.sides:
        sfx = f"_{side}" if comp.side == "both" else ""
        limb = f", {side} limb" if comp.side == "both" else ""
        print(f"Table 1{limb}. RMS differences between joint rotations (deg)")
        print(tables[f"table1{sfx}"])
        print(f"Table 2{limb}. RMS differences between joint displacements (mm)")
        print(tables[f"table2{sfx}"])
    for name in comp.cycles:
        for side in comp.sides:
            n, source = comp.cycles_of(name, side)
            who = f"{name} ({side})" if comp.side == "both" else name
            print(
                f"{who}: {n} gait cycle(s) from {source}"
                if n
                else f"{who}: no complete gait cycle found; the whole trial was time-normalised"
            )
    bad = {
        (t, m): s.report()
        for t, ms in comp.solutions.items()
        for m, s in ms.items()
        if not bool(np.all(np.asarray(s.converged)))
    }
    for (t, m), rep in bad.items():
        print(f"  warning: {m} on {t}: {rep}")
    summary = {
        "side": comp.side,
        "models": list(comp.models),
        "cycles": comp.cycles,
        "table1": comp.table1,
        "table2": comp.table2,
        "seconds": time.perf_counter() - t0,
    }
    (Path(args.out) / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    what = (
        "table1/table2_right/_left (.csv, .md), figure1-3_right/_left.png"
        if comp.side == "both"
        else "table1/table2 (.csv, .md), figure1-3.png"
    )
    print(f"wrote {what} and summary.json to {args.out}/")
    return 0
