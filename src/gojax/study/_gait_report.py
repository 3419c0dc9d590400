"""A one-page gait report per trial: the classic gait-laboratory page of kinematics over the gait cycle.

:func:`write_gait_report` draws, on one A4 page (PDF and PNG; :func:`gait_report_figure` gives the ``Figure``), five rows (pelvis, hip, knee, ankle,
foot progression) by three columns (sagittal, frontal, transverse) of angles in degrees against the
percentage of the gait cycle (heel strike to the next heel strike of the same side): for each side
the mean over its complete cycles with a band of one standard deviation, the mean toe off as a
vertical dashed line, and optionally a grey normative band (:func:`read_normative`).

Normative file (CSV, UTF-8, comma-separated; ``#`` starts a comment line)::

    variable,percent,mean,sd
    hip_FE,0,32.1,5.2
    hip_FE,2,31.5,5.1
    ...

one row per variable and percentage of the gait cycle (0-100, at least two per variable, any spacing,
drawn as given and never extrapolated), ``mean`` and ``sd`` (>= 0) in degrees, in the conventions of the
page (the signs printed on every panel). The variables are :data:`NORMATIVE_VARIABLES`: ``pelvis_tilt``,
``pelvis_obliquity``, ``pelvis_rotation``, ``hip_FE``, ``hip_AA``, ``hip_IER``, ``knee_FE`` ...
``ankle_IER`` and ``foot_progression``; a file need not hold all of them. One band serves both sides.
gojax ships no normative data.
"""

from __future__ import annotations

import csv
import math
import textwrap
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._config import float64
from .._errors import InputError
from ..data import SIDE_COLOURS  # the customary colours: right green, left red
from ..kinematics._events import CYCLE_PERCENT, GaitEvents, cycle_curves, gait_events
from ..kinematics._jcs import joint_kinematics

__all__ = [
    "write_gait_report",
    "gait_report_figure",
    "read_normative",
    "Normative",
    "NORMATIVE_VARIABLES",
    "GAIT_PANELS",
    "SIDE_COLOURS",
]

#: The page, row by row (sagittal, frontal, transverse): (variable, title, sign); None: no angle there.
GAIT_PANELS = (
    (
        ("pelvis_tilt", "Pelvic tilt", "anterior tilt +"),
        ("pelvis_obliquity", "Pelvic obliquity", "up +"),
        ("pelvis_rotation", "Pelvic rotation", "forward (internal) +"),
    ),
    (
        ("hip_FE", "Hip flexion/extension", "flexion +"),
        ("hip_AA", "Hip ab/adduction", "adduction +"),
        ("hip_IER", "Hip rotation", "internal +"),
    ),
    (
        ("knee_FE", "Knee flexion/extension", "flexion +"),
        ("knee_AA", "Knee ab/adduction", "adduction (varus) +"),
        ("knee_IER", "Knee rotation", "internal +"),
    ),
    (
        ("ankle_FE", "Ankle dorsi/plantarflexion", "dorsiflexion +"),
        ("ankle_AA", "Ankle inversion/eversion", "inversion +"),
        ("ankle_IER", "Ankle rotation", "internal +"),
    ),
    (None, None, ("foot_progression", "Foot progression", "toe-in +")),
)
NORMATIVE_VARIABLES = tuple(p[0] for row in GAIT_PANELS for p in row if p)
_PAGE_IN = (8.27, 11.69)  # A4 portrait
_PNG_DPI = 150  # 1240 x 1753 pixels


class Normative(NamedTuple):
    """Normative curve of one variable: ``percent`` ``[n]`` (% gait cycle, increasing), ``mean`` and
    ``sd`` ``[n]`` (degrees)."""

    percent: np.ndarray
    mean: np.ndarray
    sd: np.ndarray


def read_normative(path) -> dict[str, Normative]:
    """The normative curves of a CSV file (format in the module docstring): ``{variable: Normative}``.

    Raises:
        FileNotFoundError: no file at ``path``.
        InputError: a bad file (header, unknown variable, a value that is not a number, a negative SD, a
            percentage outside 0-100 or repeated, fewer than two rows for a variable), naming the line.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"normative file {p} not found")
    where = f"normative file {p}: "
    lines = [(i, ln) for i, ln in enumerate(p.read_text(encoding="utf-8-sig").splitlines(), 1)]
    lines = [(i, ln) for i, ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(f"{where}empty; expected a header 'variable,percent,mean,sd' and rows of data")
    rows = list(csv.reader([ln for _, ln in lines]))
    header = [h.strip().lower() for h in rows[0]]
    want = ["variable", "percent", "mean", "sd"]
    if sorted(header) != sorted(want):
        raise InputError(f"{where}line {lines[0][0]}: the header is {rows[0]}; it must name the columns {want}")
    col = {h: header.index(h) for h in want}
    got: dict[str, list] = {}
    for (lineno, _), row in zip(lines[1:], rows[1:]):
        if len(row) != len(header):
            raise InputError(f"{where}line {lineno} has {len(row)} values for {len(header)} columns")
        var = row[col["variable"]].strip()
        if var not in NORMATIVE_VARIABLES:
            raise InputError(f"{where}line {lineno}: unknown variable {var!r}; the variables are {NORMATIVE_VARIABLES}")
        try:
            pct, mean, sd = (float(row[col[k]]) for k in ("percent", "mean", "sd"))
        except ValueError:
            raise InputError(f"{where}line {lineno}: percent, mean and sd must be numbers, got {row}") from None
        if not all(math.isfinite(x) for x in (pct, mean, sd)):
            raise InputError(f"{where}line {lineno}: percent, mean and sd must be finite, got {row}")
        if not 0.0 <= pct <= 100.0:
            raise InputError(f"{where}line {lineno}: percent {pct} is outside 0-100 (% of the gait cycle)")
        if sd < 0:
            raise InputError(f"{where}line {lineno}: sd {sd} is negative")
        got.setdefault(var, []).append((pct, mean, sd, lineno))
    if not got:
        raise InputError(f"{where}a header but no rows of data")
    out = {}
    for var, vals in got.items():
        vals.sort()
        pct = np.array([v[0] for v in vals])
        if len(vals) < 2:
            raise InputError(f"{where}{var} has one row (line {vals[0][3]}); a curve needs at least two percentages")
        dup = np.flatnonzero(np.diff(pct) == 0)
        if dup.size:
            raise InputError(
                f"{where}{var} has percent {pct[dup[0]]} twice (lines {vals[dup[0]][3]}, {vals[dup[0] + 1][3]})"
            )
        out[var] = Normative(pct, np.array([v[1] for v in vals]), np.array([v[2] for v in vals]))
    return out


def _side_curves(time, columns, prefix, spans):
    """{variable: [n_cycles, 101]} of one side."""
    out = {}
    for var in NORMATIVE_VARIABLES:
        y = columns.get(prefix + var)
        out[var] = cycle_curves(time, np.asarray(y, float), spans) if y is not None else None
    return out


def _mean_sd(c):
    with warnings.catch_warnings():  # a percentage unsolved in every cycle: NaN, not a warning
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(c, 0)
        sd = np.nanstd(c, 0, ddof=1) if c.shape[0] > 1 else None
    return mean, sd


def _notes(model, events, sides, drawn, norm_name, width):
    lines = [f"Joint model: {model.joint_model} (ankle-knee-hip)."]
    for s in sides:
        n = len(events.cycles(s))
        line = f"{s.capitalize()}: {events.describe(s)}"
        if s in drawn:
            to = [c.toe_off_percent for c in events.cycles(s) if np.isfinite(c.toe_off_percent)]
            line += f"; toe off at {np.mean(to):.0f} %" if to else "; no toe off found"
            line += " (one cycle: no SD band)." if n == 1 else "."
        else:
            line += "; not drawn."
        lines.append(line)
        lines += [f"  {s}: {note}" for note in events.notes.get(s, ())[:3]]
    lines.append(
        "Angles in degrees, the sign on each panel. Hip, knee, ankle: joint coordinate systems (Grood & Suntay "
        "1983; Dumas & Cheze 2007: hip and knee ZXY, ankle ZYX); pelvis: Baker 2001, in the progression frame "
        "(walking direction, up, right); "
        "foot progression: the foot's long axis on the floor against the walking direction."
    )
    if norm_name:
        lines.append(f"Grey: normative mean +/- 1 SD ({norm_name}).")
    return "\n".join(textwrap.fill(ln, width, subsequent_indent="    ") for ln in lines)


@float64
def write_gait_report(
    path_stem,
    model,
    trial,
    q,
    kin=None,
    events=None,
    normative=None,
    colours=None,
    title: str = "",
) -> list[Path]:
    """The one-page gait report of a solved trial: ``<path_stem>.pdf`` and ``<path_stem>.png`` (A4, the
    PNG 1240 x 1753 pixels); the page of :func:`gait_report_figure`, which documents the arguments.
    ``path_stem``: the files' path without the extension (its folder must exist).

    Returns:
        ``[pdf_path, png_path]``.
    """
    fig = gait_report_figure(model, trial, q, kin, events, normative, colours, title)
    stem = Path(path_stem)
    out = [stem.with_name(stem.name + ".pdf"), stem.with_name(stem.name + ".png")]
    fig.savefig(out[0])
    fig.savefig(out[1], dpi=_PNG_DPI)
    return out


@float64
def gait_report_figure(model, trial, q, kin=None, events=None, normative=None, colours=None, title: str = ""):
    """The gait report's page as a matplotlib ``Figure`` (on an Agg canvas; no pyplot state is touched);
    see the module docstring for the page.

    Args:
        model: the solved model, one limb (one side drawn) or both.
        trial: the trial solved (its ``time`` and ``events``, ``name`` for the title).
        q: ``[F, S, 12]`` solved natural coordinates, one frame per frame of ``trial``.
        kin: :class:`gojax.JointKinematics` of ``q`` (default: :func:`gojax.joint_kinematics`); its
            ``table()`` columns (``"hip_FE"`` ... for one limb, ``"right_hip_FE"`` ... for both).
        events: :class:`gojax.kinematics.GaitEvents` (default: :func:`gojax.kinematics.gait_events` from
            the trial's own events, else the kinematics; compute them with the force plates to use those).
        normative: a normative CSV path or the dict of :func:`read_normative`, or None.
        colours: ``{"right": colour, "left": colour}`` to override :data:`SIDE_COLOURS`.
        title: the page's title (default: the trial's name).

    A side with no complete cycle is not drawn; the page says so. Nothing is drawn for an angle that
    is NaN over every cycle (a panel then says "no data").
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    q = np.asarray(q, float)
    time = np.asarray(trial.time, float)
    if q.ndim != 3 or q.shape[0] != time.shape[0]:
        raise InputError(
            f"q has shape {q.shape} for a trial of {time.shape[0]} frames: pass the q solved on this trial"
        )
    kin = joint_kinematics(model, q) if kin is None else kin
    if events is None:
        events = gait_events(model, q, time, events=trial.events)
    elif not isinstance(events, GaitEvents):
        raise InputError(f"events must be a GaitEvents (gojax.kinematics.gait_events), got {type(events).__name__}")
    model_sides = ("right", "left") if model.side == "both" else (model.side,)
    if events.sides != model_sides:
        raise InputError(f"the events are of the sides {events.sides} and the model of {model_sides}: use this model's")
    colours = {**SIDE_COLOURS, **(colours or {})}
    unknown = set(colours) - set(SIDE_COLOURS)
    if unknown:
        raise InputError(f"colours may name 'right' and 'left', not {sorted(unknown)}")
    norm_name = ""
    if normative is not None and not isinstance(normative, dict):
        norm_name = Path(normative).name
        normative = read_normative(normative)
    elif normative is not None:
        norm_name = "given"
    normative = normative or {}
    sides = events.sides
    both = model.side == "both"
    columns = kin.table()
    curves, drawn = {}, []
    for s in sides:
        spans = events.spans(s)
        if spans.shape[0]:
            curves[s] = _side_curves(time, columns, f"{s}_" if both else "", spans)
            drawn.append(s)

    fig = Figure(figsize=_PAGE_IN)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.09, right=0.985, bottom=0.045, top=0.905, wspace=0.34, hspace=0.42)
    axes = fig.subplots(5, 3)
    head = title or f"{getattr(trial, 'name', 'trial')}: gait kinematics"
    fig.suptitle(head, fontsize=12, y=0.985)
    fig.text(
        0.5,
        0.948,
        "x: % gait cycle (heel strike to heel strike); per side the mean over cycles, band +/- 1 SD;\n"
        "dashed vertical line: mean toe off. Columns: sagittal, frontal, transverse. Angles in degrees.",
        ha="center",
        va="center",
        fontsize=7.5,
    )
    for r, row in enumerate(GAIT_PANELS):
        for c, panel in enumerate(row):
            ax = axes[r, c]
            if panel is None:
                ax.set_axis_off()
                continue
            var, name, sign = panel
            norm = normative.get(var)
            if norm is not None:
                ax.fill_between(
                    norm.percent, norm.mean - norm.sd, norm.mean + norm.sd, color="0.8", lw=0, label="normative"
                )
            values = []
            for s in drawn:
                cc = curves[s][var]
                if cc is None or not np.isfinite(cc).any():
                    continue
                mean, sd = _mean_sd(cc)
                if sd is not None:
                    ax.fill_between(CYCLE_PERCENT, mean - sd, mean + sd, color=colours[s], alpha=0.2, lw=0)
                ax.plot(CYCLE_PERCENT, mean, color=colours[s], lw=1.4, label=s)
                values.append(mean[np.isfinite(mean)])
            for s in drawn:
                to = [x.toe_off_percent for x in events.cycles(s) if np.isfinite(x.toe_off_percent)]
                if to and values:
                    ax.axvline(float(np.mean(to)), color=colours[s], ls="--", lw=0.9, label=f"{s} toe off")
            if not values:
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", color="0.4")
            else:
                fin = np.concatenate(values)
                if np.ptp(fin) < 2.0 and norm is None:  # a locked angle: flat, not its rounding noise
                    ax.set_ylim(fin.mean() - 2.0, fin.mean() + 2.0)
            ax.axhline(0.0, color="0.5", lw=0.5)
            ax.set_xlim(0, 100)
            ax.set_xticks([0, 20, 40, 60, 80, 100])
            ax.set_title(name, fontsize=8.5, y=1.0)
            ax.set_ylabel(f"deg ({sign})", fontsize=7.5)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if r >= 3:
                ax.set_xlabel("% gait cycle", fontsize=7.5)
    legend_ax, notes_ax = axes[4, 0], axes[4, 1]  # the row's empty panels: the legend and the notes
    handles = [Line2D([], [], color=colours[s], lw=1.4, label=f"{s}: mean +/- 1 SD") for s in drawn]
    with_toe_off = [s for s in drawn if any(np.isfinite(c.toe_off_percent) for c in events.cycles(s))]
    handles += [Line2D([], [], color=colours[s], ls="--", lw=0.9, label=f"{s} toe off") for s in with_toe_off]
    if normative:
        handles.append(Line2D([], [], color="0.8", lw=6, label="normative +/- 1 SD"))
    box0, box1 = legend_ax.get_position(), notes_ax.get_position()
    x0, top = box0.x0 - 0.05, box0.y1 + 0.012
    if handles:
        legend_ax.legend(
            handles=handles,
            loc="upper left",
            bbox_to_anchor=(x0, top),
            bbox_transform=fig.transFigure,
            ncol=3,
            fontsize=6.5,
            frameon=False,
        )
    row = 6.5 * 1.7 / 72 / _PAGE_IN[1]  # a legend row's height, in figure units
    y = top - row * (-(-len(handles) // 3)) - 0.006
    for s in (s for s in sides if s not in drawn):
        legend_ax.text(
            x0,
            y,
            f"{s.upper()}: NO COMPLETE CYCLE, NOT DRAWN",
            color=colours[s],
            fontsize=7,
            va="top",
            transform=fig.transFigure,
        )
        y -= row
    width = int((box1.x1 - x0) * _PAGE_IN[0] * 72 / 3.9)  # characters of 6 pt monospace across the two panels
    notes_ax.text(
        x0,
        y - 0.006,
        _notes(model, events, sides, drawn, norm_name, width),
        fontsize=6,
        va="top",
        family="monospace",
        transform=fig.transFigure,
    )
    return fig
