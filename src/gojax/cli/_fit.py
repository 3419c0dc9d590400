"""``gojax fit``: parallel-mechanism constants fitted to trials by gradient through the solver."""

from __future__ import annotations

from pathlib import Path

from .._errors import CommandLineError

__all__ = ["fit"]


def fit(args) -> int:
    from ..fitting import fit_mechanism_files

    for p in [args.static] + list(args.trials):
        if not Path(p).exists():
            raise CommandLineError(f"no such file: {p}")
    params = tuple(x.strip() for x in args.params.split(",") if x.strip())
    fit_mechanism_files(
        args.static,
        list(args.trials),
        model=args.model,
        params=params,
        out=args.out,
        side=args.side,
        steps=args.steps,
        regularisation=args.regularisation,
        markerset=args.markerset,
    )
    print(f"wrote the fitted constants, residuals and loss history to {args.out}/")
    return 0
