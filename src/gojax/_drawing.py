"""Drawing of the angles figure (``angles.png``) with numpy and matplotlib alone, below every layer
(it imports no JAX and no other gojax module): :mod:`gojax.data` draws with it, and
:class:`FigureWorker` runs this file as a script in a second process, which draws the figures of a
command on another core while the command goes on (``gojax solve`` starts it before it imports JAX).

As a script it reads pickled jobs ``(path, time, rows, curves, title, size)`` from its standard
input until it closes, draws each with :func:`plot_panels`, and answers each on its standard
output with a pickled ``(path, None)`` or ``(path, message)``.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np

__all__ = ["FigureWorker", "plot_panels", "frame_ranges"]


def frame_ranges(frames) -> list:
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
    for a, b in frame_ranges(np.flatnonzero(missing)):
        x0 = 0.5 * (t[a - 1] + t[a]) if a > 0 else t[a]
        x1 = 0.5 * (t[b] + t[b + 1]) if b < n - 1 else t[b]
        spans.append((float(x0), float(x1)))
    return spans


def plot_panels(path, time, rows, curves, title: str, size) -> Path:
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


class FigureWorker:
    """A process that draws angles figures while the command goes on (on another core: its
    matplotlib import and drawing overlap the command's JAX import and solving).

    ``draw(path, ...)`` sends a job (the arguments of :func:`plot_panels`); ``close()`` waits for
    every figure and returns ``{path: error message}`` of those that could not be drawn. When the
    process cannot be started (or dies), the figures are drawn in this process instead, so a
    figure is never lost without a message."""

    def __init__(self):
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-I", str(Path(__file__).resolve())],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,  # its errors come back as answers (or, if it dies, from here)
            )
        except OSError:
            self._proc = None
        self._sent = []
        self._failed = {}

    def draw(self, path, time, rows, curves, title, size) -> None:
        """Draw the figure of :func:`plot_panels` into ``path``, in the worker process (numpy
        arrays only cross over)."""
        curves = [
            (label, colour, {k: None if v is None else np.asarray(v, float) for k, v in angles.items()})
            for label, colour, angles in curves
        ]
        job = (str(path), np.asarray(time, float), tuple(rows), curves, title, tuple(size))
        if self._proc is not None:
            try:
                pickle.dump(job, self._proc.stdin)
                self._proc.stdin.flush()
                self._sent.append(job)
                return
            except OSError:  # the process died: this one draws from here on (the figures it left too)
                self._collect(self._stop())
        self._draw_here(job)

    def _draw_here(self, job) -> None:
        try:
            plot_panels(*job)
        except Exception as e:  # noqa: BLE001 - reported by close()
            self._failed[job[0]] = f"{type(e).__name__}: {e}"

    def _stop(self) -> dict:
        """End the process after its last figure: ``{path: None or error}`` of its answers."""
        proc, self._proc = self._proc, None
        answered = {}
        if proc is None:
            return answered
        try:
            proc.stdin.close()
        except OSError:
            pass
        try:
            while True:
                path, error = pickle.load(proc.stdout)
                answered[path] = error
        except (EOFError, pickle.UnpicklingError, OSError):
            pass
        proc.wait()
        proc.stdout.close()
        return answered

    def _collect(self, answered: dict) -> None:
        """The figures sent, after the process's ``answered``: its errors kept, those it did not
        answer (it ended before them) drawn here."""
        for job in self._sent:
            if job[0] not in answered:
                self._draw_here(job)
            elif answered[job[0]] is not None:
                self._failed[job[0]] = answered[job[0]]
        self._sent = []

    def close(self) -> dict:
        """Wait for every figure; ``{path: message}`` of those that could not be drawn."""
        self._collect(self._stop())
        return dict(self._failed)


def _serve() -> None:
    """The worker process: draw every job read from standard input, answer each."""
    import matplotlib  # noqa: F401 - imported before the first job arrives
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401

    out = sys.stdout.buffer
    while True:
        try:
            job = pickle.load(sys.stdin.buffer)
        except EOFError:
            return
        try:
            plot_panels(*job)
            error = None
        except Exception as e:  # noqa: BLE001 - answered to the command, which reports it
            error = f"{type(e).__name__}: {e}"
        pickle.dump((job[0], error), out)
        out.flush()


if __name__ == "__main__":
    _serve()
