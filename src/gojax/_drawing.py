"""Drawing of the angles figure (``angles.png``) with numpy and matplotlib alone, below every layer
(it imports no JAX, and of gojax only :mod:`gojax._panel_drawing`, loaded by its path when this
file runs as a script): :mod:`gojax.data` draws with it, and
:class:`gojax._figure_processes.FigureWorker` runs this file as a script in a second process, which
draws the figures of a command on another core while the command goes on (``gojax solve`` starts
it before it imports JAX).

As a script it reads pickled messages from its standard input until it closes: ``("prepare",
(rows, size, titled))``, the panels of figures to come, built and drawn once; ``("render", (ticket,
(time, rows, curves, title, size)))``, a figure drawn with :func:`plot_panels` into memory;
``("save", (ticket, path))``, that figure written into ``path`` and answered on its standard
output with a pickled ``(path, None)`` or ``(path, message)``; ``("discard", ticket)``. Only a
save is answered.
"""

from __future__ import annotations

import os
import pickle
import sys
import threading
from pathlib import Path

import numpy as np

if __package__:
    from ._panel_drawing import AngleAxis, glyph_canvas
else:  # the figure process's script (gojax._figure_processes): no package, so the sibling file by its path
    import importlib.util

    _spec = importlib.util.spec_from_file_location("_panel_drawing", Path(__file__).with_name("_panel_drawing.py"))
    _parts = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_parts)
    AngleAxis, glyph_canvas = _parts.AngleAxis, _parts.glyph_canvas

__all__ = ["plot_panels", "png_bytes", "frame_ranges", "ANGLE_LAYOUTS"]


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


def png_bytes(rgba, dpi: float) -> bytes:
    """A PNG file of the image ``rgba [H, W, 4]`` (uint8) at ``dpi``: every row unfiltered (PNG
    filter type 0), deflated at zlib level 1. Written here, not by Pillow (matplotlib's writer),
    because Pillow chooses a filter for every row by trying each one, two thirds of its 45 ms for
    a figure of both limbs at zlib level 1; unfiltered, the figure (flat colours, antialiased
    lines) deflates as small (320 against 315 kB) in 15 ms. The format: the PNG specification's
    chunks IHDR, pHYs, tEXt (Software), IDAT, IEND, each with its CRC-32
    (``tests/test_figures.py`` reads the file back with Pillow)."""
    import struct
    import zlib

    rgba = np.ascontiguousarray(rgba, dtype=np.uint8)
    h, w = rgba.shape[:2]
    rows = np.zeros((h, 1 + 4 * w), np.uint8)  # each row: its filter type (0), then its pixels
    rows[:, 1:] = rgba.reshape(h, 4 * w)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    per_metre = int(dpi / 0.0254 + 0.5)
    return b"".join(
        [
            b"\x89PNG\r\n\x1a\n",
            chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)),  # 8-bit RGBA, not interlaced
            chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1)),
            chunk(b"tEXt", b"Software\x00gojax, drawn with matplotlib"),
            chunk(b"IDAT", zlib.compress(rows.tobytes(), 1)),
            chunk(b"IEND", b""),
        ]
    )


#: The rows and the size (inches) of the angles figure of one limb (False) and of both limbs (True).
ANGLE_LAYOUTS = {False: (("hip", "knee", "ankle"), (13, 9)), True: (("pelvis", "hip", "knee", "ankle"), (13, 11.5))}


class _Panels:
    """A figure of ``rows`` x (FE, AA, IER) panels with what does not depend on the data (margins,
    panel titles, axis labels, grids), drawn again and again: :meth:`draw` adds a trial's curves,
    saves the figure and takes them away. Building the panels and their ticks is about half the
    time of a figure drawn from nothing (0.37 of 0.83 s, measured with matplotlib 3.11); the
    figure drawn is the same, pixel for pixel (``tests/test_figures.py``)."""

    def __init__(self, rows, size, titled: bool):
        from matplotlib.figure import Figure

        self.rows = tuple(rows)
        fig = self.figure = Figure(figsize=size, dpi=100)  # 1300 x 900 pixels (one limb), whatever matplotlibrc says
        glyph_canvas()(fig)  # text drawn from kept glyph images, where that gives matplotlib's pixels
        # fixed margins: constrained_layout draws the figure several times over
        top = (0.93 if titled else 0.96) if len(rows) == 3 else (0.94 if titled else 0.965)
        fig.subplots_adjust(
            left=0.055, right=0.99, bottom=0.06 if len(rows) == 3 else 0.05, top=top, wspace=0.2, hspace=0.22
        )
        self.axes = fig.subplots(len(rows), 3, sharex=True)
        for r, j in enumerate(rows):
            for c in range(3):
                ax = self.axes[r, c]
                ax.ticklabel_format(axis="y", useOffset=False)
                ax.set_title(f"{j} {_PANEL_NAMES[j][c]}", fontsize=9, y=1.0)  # y: no search for a free place
                ax.grid(alpha=0.3)
                if r == len(rows) - 1:
                    ax.set_xlabel("time (s)")
                else:  # the time axis is drawn under the bottom row only; the rows above get its grid lines
                    ax.xaxis.set_visible(False)
        # the angle axes: drawn by AngleAxis (one label per row: every panel is in degrees)
        self._angle_axes = [AngleAxis(ax, "angle (deg)" if c == 0 else "") for (r, c), ax in np.ndenumerate(self.axes)]
        self._xlabels_placed = False
        # what every figure of the layout has, pixel for pixel: the background, the panels' own
        # backgrounds and their titles (a quarter of a figure's time); drawn once (_background)
        self._fixed = [fig.patch] + [a for ax in self.axes.flat for a in (ax.patch, ax.title)]
        self._background = None
        self._time_background, self._timeline = None, None  # see draw()

    def warm(self) -> None:
        """Draw the empty panels once (matplotlib's font and tick caches) and keep their fixed
        part's pixels, before a first figure (which otherwise is drawn whole, and keeps them)."""
        if self._background is None:
            self.figure.canvas.draw()
            self._place_xlabels()
            self._keep_background()

    def _keep_background(self) -> None:
        """Keep the pixels of the fixed artists alone (``_fixed``), drawn on nothing else, and
        take those artists out of the figure's drawing: :meth:`_render` starts every figure
        from these pixels. The other artists of the panels (axes, tick labels, frames, then
        each figure's curves) are drawn over them as :meth:`Figure.draw` orders them; no
        artist of one overlaps a fixed one (the titles sit above their panels, the tick
        labels beside and below), so the figure is the one drawn whole, pixel for pixel
        (``tests/test_figures.py``)."""
        canvas = self.figure.canvas
        renderer = canvas.get_renderer()
        renderer.clear()
        for a in self._fixed:  # in the order of Figure.draw: the figure's background, then each panel's own
            a.draw(renderer)
        self._background = canvas.copy_from_bbox(self.figure.bbox)
        for a in self._fixed:
            a.set_visible(False)

    def _keep_time_background(self, artists, timeline) -> None:
        """Keep the background with the time axis's ``artists`` drawn over it, for the next
        figures whose time axis has the same limits and ticks (``timeline``). They are drawn
        first in each panel in any case (the grid lines and the time axis, before the angle
        axis and the curves), and the "not solved" bands, which come before them, are never
        drawn over this background."""
        canvas = self.figure.canvas
        renderer = canvas.get_renderer()
        canvas.restore_region(self._background)
        for a in artists:
            a.draw(renderer)
        self._time_background = canvas.copy_from_bbox(self.figure.bbox)
        self._timeline = timeline

    def _render(self, path, whole: bool = False, background=None) -> None:
        """Write the figure as it stands into ``path`` (PNG): the kept background (or
        ``background``) and every artist but the fixed ones drawn over it; ``whole``: every
        artist drawn on a blank canvas instead (the reference the other must equal)."""

        canvas = self.figure.canvas
        if whole:
            for a in self._fixed:
                a.set_visible(True)
            try:
                canvas.draw()
                self._place_xlabels()
            finally:
                for a in self._fixed:
                    a.set_visible(self._background is None)
        else:
            renderer = canvas.get_renderer()
            canvas.restore_region(self._background if background is None else background)
            self.figure.draw(renderer)
        png = png_bytes(np.asarray(canvas.buffer_rgba()), self.figure.dpi)
        if isinstance(path, (str, os.PathLike)):
            Path(path).write_bytes(png)
        else:
            path.write(png)

    def _place_xlabels(self) -> None:
        """Keep the time labels where matplotlib's first drawing placed them. It places every
        axis label beside the boxes of its tick labels at every drawing (a fifth of a figure's
        time, for labels with no text too), and the time tick labels' boxes do not change: one
        line of digits, under panels of a fixed size. The y labels (one per row) stay placed at
        every drawing: their tick labels' widths change with the angles' range."""
        if self._xlabels_placed:
            return
        for ax in self.axes[-1]:
            label = ax.xaxis.label
            ax.xaxis.set_label_coords(*label.get_position(), transform=label.get_transform())
        self._xlabels_placed = True

    def draw(self, path, time, curves, title: str, whole: bool = False) -> Path:
        """Save the panels with ``curves`` (see :func:`plot_panels`) into ``path`` (``whole``: see
        :meth:`_render`); the panels are left as they were built, whatever happens."""
        from matplotlib import rcParams
        from matplotlib.collections import LineCollection, PolyCollection

        first = self._background is None  # no figure yet, nor warm(): drawn whole, then the background kept
        time_axes = [ax.xaxis for ax in self.axes[-1]]  # hidden where the background holds them: shown again
        added = []
        t = np.asarray(time, float)
        try:
            for r, j in enumerate(self.rows):
                for c, a in enumerate(("FE", "AA", "IER")):
                    ax = self.axes[r, c]
                    ys = []
                    for label, colour, angles in curves:
                        y = np.asarray(angles[f"{j}_{a}"], float)
                        # snap=False: a flat line is not rounded to whole pixels, where rounding noise would make it jump
                        # colour None: the cycle's first ("C0") for every figure, not the panel's next colour
                        added += ax.plot(t, y, lw=1.5, label=label, snap=False, color=colour or "C0")
                        ys.append(y)
                    y = np.concatenate(ys)
                    finite = np.logical_and.reduce([np.isfinite(v) for v in ys])
                    if finite.any() and not finite.all():  # one artist per panel for every unsolved run
                        bands = [[(x0, 0.0), (x0, 1.0), (x1, 1.0), (x1, 0.0)] for x0, x1 in _missing_spans(t, ~finite)]
                        added.append(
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
                        )
                    fin = y[np.isfinite(y)]
                    if fin.size and np.ptp(fin) < 2.0:  # a locked angle: show it flat, not its rounding noise
                        mid = 0.5 * (fin.max() + fin.min())
                        ax.set_ylim(mid - 2.0, mid + 2.0)
                    if r == 0 and c == 0:
                        added.append(ax.legend(fontsize=8, loc="best"))
            if t.size > 1:  # the whole trial, unsolved ends included (the bands do not widen the limits)
                lo, hi = float(np.min(t)), float(np.max(t))
                self.axes[0, 0].set_xlim(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
            renderer = self.figure.canvas.get_renderer()
            for axis in self._angle_axes:  # at the angle limits of this figure's curves
                axis.update(renderer)
            # the vertical grid lines of the rows above the bottom one, whose time axes are not drawn
            # (they had only tick marks and these lines to draw: about 8 % of a figure's time), at the
            # bottom row's time ticks, in the grid's style and place (under the curves)
            bottom = self.axes[-1, 0]
            left, right = sorted(bottom.get_xlim())
            ticks = [x for x in bottom.xaxis.get_majorticklocs() if left <= x <= right]
            grid = []
            for ax in self.axes[:-1].flat:
                lines = LineCollection(
                    [[(x, 0.0), (x, 1.0)] for x in ticks],
                    transform=ax.get_xaxis_transform(),
                    colors=rcParams["grid.color"],
                    linewidths=rcParams["grid.linewidth"],
                    linestyles=rcParams["grid.linestyle"],
                    alpha=0.3,
                    zorder=1.5,
                )
                grid.append(ax.add_collection(lines, autolim=False))
            added += grid
            if title:
                added.append(self.figure.suptitle(title))
            # the time axis (the bottom row's, with its grid lines, and the grid lines above) is
            # the last figure's where its limits and ticks are (every model's figure of a trial):
            # kept with the background, not drawn again, unless a band is drawn under it
            timeline = (tuple(bottom.get_xlim()), tuple(ticks))
            banded = any(isinstance(a, PolyCollection) for a in added)
            kept = not (whole or first or banded) and timeline == self._timeline
            for a in (grid + time_axes) if kept else ():
                a.set_visible(False)
            self._render(path, whole or first, self._time_background if kept else None)
            if first:
                self._keep_background()
            if not (whole or banded or kept):
                self._keep_time_background(grid + time_axes, timeline)
        finally:
            for a in time_axes:
                a.set_visible(True)
            for axis in self._angle_axes:
                axis.restore()
            for artist in added:
                artist.remove()
            for ax in self.axes.flat:  # limits from the next curves again, as on new panels
                ax.relim()
                ax.set_autoscale_on(True)
        return Path(path) if isinstance(path, (str, os.PathLike)) else path


_KEPT_PANELS: dict[tuple, _Panels] = {}
_PANELS_LOCK = threading.Lock()


def _panels(rows, size, titled: bool) -> _Panels:
    key = (tuple(rows), tuple(size), bool(titled))
    if key not in _KEPT_PANELS:
        _KEPT_PANELS[key] = _Panels(*key)
    return _KEPT_PANELS[key]


def plot_panels(path, time, rows, curves, title: str, size) -> Path:
    """A PNG at ``path`` (a file name, or a binary file object) of panels of ``rows`` (joints, or
    "pelvis") x (FE, AA, IER): one line per curve ``(label, colour or None for matplotlib's first "C0",
    {"hip_FE": [F] deg, ...})``, grey bands where a curve is NaN; see :func:`plot_angles`. The
    panels of a layout are built once per process and drawn again for every figure of that layout
    (one figure at a time)."""
    with _PANELS_LOCK:
        return _panels(rows, size, bool(title)).draw(path, time, curves, title)


def _serve() -> None:
    """The worker process: draw every figure sent, write it where and when it is saved, answer each save."""
    import io

    import matplotlib  # noqa: F401 - imported before the first job arrives
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401

    out = sys.stdout.buffer
    drawn = {}  # ticket -> (PNG bytes, None) or (None, error)
    while True:
        try:
            kind, body = pickle.load(sys.stdin.buffer)
        except EOFError:
            return
        if kind == "prepare":  # the panels of figures to come: built and drawn once now, no answer
            try:
                _panels(*body).warm()
            except Exception:  # noqa: BLE001 - the figures' own drawing reports what fails
                pass
        elif kind == "render":
            ticket, job = body
            try:
                png = io.BytesIO()
                plot_panels(png, *job)
                drawn[ticket] = (png.getvalue(), None)
            except Exception as e:  # noqa: BLE001 - answered when it is saved
                drawn[ticket] = (None, f"{type(e).__name__}: {e}")
        elif kind == "discard":
            drawn.pop(body, None)
        elif kind == "save":
            ticket, path = body
            png, error = drawn.pop(ticket, (None, "the figure was never sent to be drawn"))
            if error is None:
                try:
                    Path(path).write_bytes(png)
                except OSError as e:
                    error = f"{type(e).__name__}: {e}"
            pickle.dump((path, error), out)
            out.flush()


if __name__ == "__main__":
    _serve()
