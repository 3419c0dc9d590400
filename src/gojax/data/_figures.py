"""The angles figure of a solved trial (``angles.png``, :func:`gojax.data.write_trial_outputs`): one limb's
joint angles against time, or both limbs' on the same panels with the pelvis angles."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..kinematics import PELVIS_ANGLE_NAMES

__all__ = ["SIDE_COLOURS", "plot_angles", "plot_bilateral_angles"]


def _ranges(frames) -> list:
    """[[start, stop], ...] inclusive runs of consecutive frame indices."""
    frames = list(map(int, frames))
    out = []
    for f in frames:
        if out and f == out[-1][1] + 1:
            out[-1][1] = f
        else:
            out.append([f, f])
    return out


#: The titles of the nine panels of :func:`plot_angles`, per joint: FE, AA, IER (the pelvis: tilt,
#: obliquity, rotation, for :func:`plot_bilateral_angles`).
_PANEL_NAMES = {
    "pelvis": ("tilt: anterior (+) / posterior", "obliquity: up (+) / down", "rotation: internal (+) / external"),
    "hip": ("flexion (+) / extension", "adduction (+) / abduction", "internal (+) / external rotation"),
    "knee": ("flexion (+) / extension", "adduction (+) / abduction", "internal (+) / external rotation"),
    "ankle": ("dorsiflexion (+) / plantarflexion", "inversion (+) / eversion", "internal (+) / external rotation"),
}


def _missing_spans(t, missing) -> list:
    """``[(x0, x1), ...]``: the time spans (s) of the runs of ``missing`` frames, each from halfway
    to the previous frame to halfway to the next one (the trial's ends for runs at its ends)."""
    n = len(t)
    spans = []
    for a, b in _ranges(np.flatnonzero(missing)):
        x0 = 0.5 * (t[a - 1] + t[a]) if a > 0 else t[a]
        x1 = 0.5 * (t[b] + t[b + 1]) if b < n - 1 else t[b]
        spans.append((float(x0), float(x1)))
    return spans


def plot_angles(path, time, angles: dict, title: str = "", label: str = "gojax") -> Path:
    """A 3x3 figure of the joint angles (rows hip, knee, ankle; columns FE, AA, IER), PNG.

    ``time`` in s, ``angles`` maps ``hip_FE`` ... ``ankle_IER`` to degrees (NaN where not
    solved: grey bands). An angle that varies by less than 2 deg (locked by the joint model) is
    drawn flat on a 4 deg range. Drawn on matplotlib's Agg canvas without pyplot: no backend
    or global matplotlib state is changed."""
    return _plot_panels(path, time, ("hip", "knee", "ankle"), [(label, None, angles)], title, (13, 9))


#: The colours of the right and the left limb in :func:`plot_bilateral_angles` (gait reports' own).
SIDE_COLOURS = {"right": "#2ca02c", "left": "#d62728"}  # matplotlib's tab:green and tab:red


def plot_bilateral_angles(path, time, angles: dict, title: str = "", label: str = "gojax") -> Path:
    """A 4x3 figure of both limbs' angles on the same panels (right green, left red), PNG: rows
    pelvis (tilt, obliquity, rotation), hip, knee, ankle (FE, AA, IER).

    ``angles`` maps :data:`BILATERAL_ANGLE_COLUMNS` (``right_hip_FE`` ..., ``left_pelvis_tilt``
    ...) to degrees; otherwise as :func:`plot_angles` (grey bands where a limb is not solved)."""
    curves = []
    for side in ("right", "left"):
        n = len(side) + 1
        mine = {c[n:]: v for c, v in angles.items() if c.startswith(f"{side}_")}
        for k, a in enumerate(PELVIS_ANGLE_NAMES):
            mine[f"pelvis_{('FE', 'AA', 'IER')[k]}"] = mine.get(f"pelvis_{a}")
        curves.append((f"{label} {side}", SIDE_COLOURS[side], mine))
    return _plot_panels(path, time, ("pelvis", "hip", "knee", "ankle"), curves, title, (13, 11.5))


def _plot_panels(path, time, rows, curves, title: str, size) -> Path:
    """Panels of ``rows`` (joints, or "pelvis") x (FE, AA, IER): one line per curve ``(label,
    colour or None for matplotlib's first, {"hip_FE": [F] deg, ...})``, grey bands where a curve
    is NaN; see :func:`plot_angles`."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    # fixed margins: constrained_layout draws the figure several times over
    top = (0.93 if title else 0.96) if len(rows) == 3 else (0.94 if title else 0.965)
    fig.subplots_adjust(
        left=0.055, right=0.99, bottom=0.06 if len(rows) == 3 else 0.05, top=top, wspace=0.2, hspace=0.22
    )
    axes = fig.subplots(len(rows), 3, sharex=True)
    t = np.asarray(time, float)
    for r, j in enumerate(rows):
        for c, a in enumerate(("FE", "AA", "IER")):
            ax = axes[r, c]
            ys = []
            for label, colour, angles in curves:
                y = np.asarray(angles[f"{j}_{a}"], float)
                # snap=False: a flat line is not rounded to whole pixels, where rounding noise would make it jump
                ax.plot(t, y, lw=1.5, label=label, snap=False, **({"color": colour} if colour else {}))
                ys.append(y)
            y = np.concatenate(ys)
            finite = np.logical_and.reduce([np.isfinite(v) for v in ys])
            if finite.any() and not finite.all():  # one artist per panel for every unsolved run
                bands = [[(x0, 0.0), (x0, 1.0), (x1, 1.0), (x1, 0.0)] for x0, x1 in _missing_spans(t, ~finite)]
                ax.add_collection(
                    PolyCollection(
                        bands,
                        transform=ax.get_xaxis_transform(),
                        facecolors="0.85",
                        edgecolors="none",
                        label="not solved",
                    ),
                    autolim=False,
                )
            ax.ticklabel_format(axis="y", useOffset=False)
            fin = y[np.isfinite(y)]
            if fin.size and np.ptp(fin) < 2.0:  # a locked angle: show it flat, not its rounding noise
                mid = 0.5 * (fin.max() + fin.min())
                ax.set_ylim(mid - 2.0, mid + 2.0)
            ax.set_title(f"{j} {_PANEL_NAMES[j][c]}", fontsize=9, y=1.0)  # y: no search for a free place
            ax.set_ylabel("angle (deg)")
            ax.grid(alpha=0.3)
            if r == len(rows) - 1:
                ax.set_xlabel("time (s)")
            if r == 0 and c == 0:
                ax.legend(fontsize=8, loc="best")
    if t.size > 1:  # the whole trial, unsolved ends included (the bands do not widen the limits)
        lo, hi = float(np.min(t)), float(np.max(t))
        axes[0, 0].set_xlim(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=100)  # 1300 x 900 pixels (one limb)
    return Path(path)
