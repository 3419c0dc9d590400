"""Tables and figures of the study (the seed paper's Tables 1-2 and Figures 1-3).

A comparison of both limbs (``side="both"``) gets one of each per side: ``table1_right.csv``,
``table1_left.csv`` ..., ``figure1_right.png`` ..., ``validation_right.csv`` ...; a single limb's
keep their names (``table1.csv``, ``figure1.png``, ``validation.csv``).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .._config import float64
from ._compare import ANGLE_COLUMNS, CYCLE, DISPLACEMENT_COLUMNS, ModelComparison, Validation, side_columns

__all__ = ["write_tables", "write_figures", "write_validation", "markdown_table"]

COLOURS = {
    "SSS": "#1f77b4",
    "USS": "#ff7f0e",
    "PSS": "#2ca02c",
    "SHS": "#d62728",
    "SPS": "#9467bd",
    "UHS": "#8c564b",
    "PPS": "#e377c2",
}
STYLES = {"SSS": "-", "USS": "--", "PSS": "-.", "SHS": ":", "SPS": "-", "UHS": "--", "PPS": "-."}
AXIS_LABELS = {
    "FE": "flexion(+)/extension(-)",
    "AA": "adduction(+)/abduction(-)",
    "IER": "internal(+)/external(-) rotation",
    "LM": "lateral(+)/medial(-)",
    "AP": "anterior(+)/posterior(-)",
    "PD": "proximal(+)/distal(-)",
}


@float64
def markdown_table(header, rows, digits=2) -> str:
    """A Markdown table; ``rows`` are ``(name, [values])``."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, vals in rows:
        out.append("| " + " | ".join([name] + [f"{v:.{digits}f}" if np.isfinite(v) else "n/a" for v in vals]) + " |")
    return "\n".join(out) + "\n"


def _write(path: Path, header, rows, digits):
    with open(path.with_suffix(".csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for name, vals in rows:
            w.writerow([name] + [f"{v:.6g}" for v in vals])
    path.with_suffix(".md").write_text(markdown_table(header, rows, digits))


def _suffix(comp_or_val, side) -> str:
    return f"_{side}" if comp_or_val.side == "both" else ""


@float64
def write_tables(comp: ModelComparison, out) -> dict:
    """``table1.csv/.md`` (deg) and ``table2.csv/.md`` (mm) in ``out`` (for both limbs
    ``table1_right`` ... ``table2_left``); returns the Markdown by file stem."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = {}
    for side in comp.sides:
        for which, stem in ((1, "table1"), (2, "table2")):
            name = stem + _suffix(comp, side)
            cols, rows = comp.table_rows(which, side)
            _write(out / name, ("pair",) + tuple(cols), rows, 2)
            md[name] = (out / f"{name}.md").read_text()
    return md


def _plot_panels(comp: ModelComparison, trial: str, panels, title, path, prefix=""):
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    nrow = 1 if len(panels) <= 3 else 2
    fig, axes = plt.subplots(nrow, 3, figsize=(13, 3.8 * nrow), squeeze=False, constrained_layout=True)
    for ax, col in zip(axes.ravel(), panels):
        for m in comp.models:
            y = comp.curves[trial][m][prefix + col]
            ax.plot(CYCLE, y, STYLES.get(m, "-"), color=COLOURS.get(m), lw=1.6, label=m)
        joint, axis = col.split("_")
        unit = "deg" if col in ANGLE_COLUMNS else "mm"
        ax.set_title(f"{prefix.replace('_', ' ')}{joint} {AXIS_LABELS[axis]}", fontsize=10)
        ax.set_xlabel("gait cycle (%)")
        ax.set_ylabel(f"{axis} ({unit})")
        ax.set_xlim(0, 100)
        ax.grid(alpha=0.3)
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center", title="model")
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


@float64
def write_figures(comp: ModelComparison, out, trial: str | None = None) -> list:
    """``figure1.png`` (hip rotations), ``figure2.png`` (knee rotations and displacements),
    ``figure3.png`` (ankle rotations and displacements): the models overlaid against the
    gait cycle, for one trial (default: the first); for both limbs ``figure1_right.png`` ...
    ``figure3_left.png``, each side over its own gait cycles."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    trial = trial or next(iter(comp.curves))
    paths = []
    for side in comp.sides:
        ncyc, source = comp.cycles_of(trial, side)
        limb = f"{side} limb, " if comp.side == "both" else ""
        where = (
            f"{trial}: {limb}mean of {ncyc} gait cycles ({source})"
            if ncyc
            else f"{trial}: {limb}whole trial, time-normalised"
        )
        specs = [
            ("figure1", [c for c in ANGLE_COLUMNS if c.startswith("hip")], f"Hip rotations, {where}"),
            (
                "figure2",
                [c for c in ANGLE_COLUMNS if c.startswith("knee")]
                + [c for c in DISPLACEMENT_COLUMNS if c.startswith("knee")],
                f"Knee rotations and displacements, {where}",
            ),
            (
                "figure3",
                [c for c in ANGLE_COLUMNS if c.startswith("ankle")]
                + [c for c in DISPLACEMENT_COLUMNS if c.startswith("ankle")],
                f"Ankle rotations and displacements, {where}",
            ),
        ]
        prefix = f"{side}_" if comp.side == "both" else ""
        for stem, panels, title in specs:
            path = out / f"{stem}{_suffix(comp, side)}.png"
            _plot_panels(comp, trial, panels, title, path, prefix)
            paths.append(path)
    return paths


@float64
def write_validation(val: Validation, out) -> str:
    """``validation.csv/.md`` (RMS error against the truth, deg and mm) and
    ``validation.png`` (the errors per model); returns the Markdown table. For both limbs,
    ``validation_right`` and ``validation_left`` (.csv/.md/.png), and the Markdown of both, each
    under a heading."""
    sides = ("right", "left") if val.side == "both" else (val.side,)
    md = []
    for side in sides:
        text = _write_validation_side(val, Path(out), side, sides)
        md.append(f"{side} limb\n\n{text}" if len(sides) > 1 else text)
    return "\n".join(md)


def _write_validation_side(val: Validation, out: Path, side: str, sides) -> str:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out.mkdir(parents=True, exist_ok=True)
    stem = "validation" + _suffix(val, side)
    cols = ANGLE_COLUMNS + DISPLACEMENT_COLUMNS
    keys = dict(zip(cols, side_columns(cols, side, sides)))
    rows = [(m, [val.errors[m][keys[c]] for c in cols]) for m in val.errors]
    _write(out / stem, ("model",) + cols, rows, 2)
    fig, axes = plt.subplots(1, 2, figsize=(14, 4.2), constrained_layout=True, gridspec_kw={"width_ratios": [9, 6]})
    for ax, group, unit in ((axes[0], ANGLE_COLUMNS, "deg"), (axes[1], DISPLACEMENT_COLUMNS, "mm")):
        x = np.arange(len(group))
        width = 0.8 / max(len(val.errors), 1)
        for k, m in enumerate(val.errors):
            ax.bar(
                x + (k - (len(val.errors) - 1) / 2) * width,
                [val.errors[m][keys[c]] for c in group],
                width,
                label=m,
                color=COLOURS.get(m),
            )
        ax.set_xticks(x, [c.replace("_", "\n") for c in group])
        ax.set_ylabel(f"RMS error against the truth ({unit})")
        ax.grid(axis="y", alpha=0.3)
    axes[1].legend(title="model", ncols=2, fontsize=8)
    limb = f", {side} limb" if len(sides) > 1 else ""
    fig.suptitle(f"Semi-synthetic validation: trial generated by the {val.true_model} model{limb}")
    fig.savefig(out / f"{stem}.png", dpi=110)
    plt.close(fig)
    return (out / f"{stem}.md").read_text()
