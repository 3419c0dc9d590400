"""Two parts of the angles figure's panels (:mod:`gojax._drawing`) drawn in fewer steps than
matplotlib's own, for the figures of a session (70 for 10 trials x 7 models): the angle axis of
a panel (:class:`AngleAxis`) and the text of a figure, drawn from the glyph images kept
(:func:`glyph_canvas`). Together: 67-70 ms of CPU per figure of both limbs instead of 122-141 ms
(the 70 figures of ``benchmarks/bench_process.py``'s session drawn in one process, matplotlib
3.11.2), the same pixels. Numpy and matplotlib alone, below every layer: the figure processes
run :mod:`gojax._drawing` as a script, which loads this file by its path."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["AngleAxis", "glyph_canvas", "GLYPHS_KEPT"]


class AngleAxis:
    """The angle axis of one panel (its y axis), drawn with artists of its own instead of
    matplotlib's axis, which draws every tick as artists of its own (a mark, a grid line, a label)
    and places the axis label at every drawing: about half of a figure's time (YAxis.draw, 59 of
    112 ms per figure of both limbs, measured with matplotlib 3.11.2). Here the grid lines are
    one collection, the tick marks one line of tick markers, the tick labels texts kept from one
    figure to the next, and the label ("angle (deg)", left of the first column) is placed beside
    them as matplotlib places it; the ticks and their labels come from the axis's own locator and
    formatter, the sizes, pads and colours from matplotlibrc. The figure is the one matplotlib's
    axes draw, pixel for pixel (``tests/test_figures.py``, with matplotlibrc's tick styles too).
    Where the formatter would write an offset or a power of ten over the axis (angles beyond 1e6
    deg, or ranges below 1e-5 deg), matplotlib's own axis is drawn for that figure (:meth:`update`)."""

    #: over the time axis and its grid (1.5, drawn first: ``_Panels._keep_time_background``), under the curves (2)
    ZORDER = 1.6
    #: True: matplotlib's own axis for every panel (the reference ``tests/test_figures.py`` compares with)
    matplotlib_axis = False

    def __init__(self, ax, label: str):
        from matplotlib import lines, rcParams
        from matplotlib.collections import LineCollection
        from matplotlib.text import Text
        from matplotlib.transforms import IdentityTransform, blended_transform_factory

        self.ax, self.label = ax, label
        ax.yaxis.set_visible(False)
        size, direction = rcParams["ytick.major.size"], rcParams["ytick.direction"]
        marker, pad = {  # as matplotlib's ticks (Tick._apply_tickdir): the label's pad is outside the mark
            "out": (lines.TICKLEFT, size),
            "in": (lines.TICKRIGHT, 0.0),
            "inout": ("_", size / 2),
        }[direction]
        colour = rcParams["ytick.color"]
        self.grid = LineCollection(
            [],
            transform=ax.get_yaxis_transform(),
            colors=rcParams["grid.color"],
            linewidths=rcParams["grid.linewidth"],
            linestyles=rcParams["grid.linestyle"],
            alpha=0.3,  # the panels' grid (gojax._drawing: ax.grid(alpha=0.3))
            zorder=self.ZORDER,
        )
        self.marks = lines.Line2D(
            [],
            [],
            transform=ax.get_yaxis_transform(which="tick1"),
            marker=marker,
            linestyle="None",
            markersize=size,
            markeredgewidth=rcParams["ytick.major.width"],
            color=colour,
            zorder=self.ZORDER,
        )
        self._marked = bool(rcParams["ytick.left"])
        transform, va, ha = ax.get_yaxis_text1_transform(pad + rcParams["ytick.major.pad"])
        labelcolour = rcParams["ytick.labelcolor"]
        self._text = {
            "transform": transform,
            "verticalalignment": va,
            "horizontalalignment": ha,
            "fontsize": rcParams["ytick.labelsize"],
            "color": colour if labelcolour == "inherit" else labelcolour,
            "zorder": self.ZORDER,
            "clip_on": False,
        }
        self._labelled = bool(rcParams["ytick.labelleft"])
        self.texts = []  # the tick labels, as many as the most ticks drawn yet
        self.name = Text(
            0.0,
            0.5,
            label,
            transform=blended_transform_factory(IdentityTransform(), ax.transAxes),
            rotation="vertical",
            rotation_mode="anchor",
            verticalalignment="bottom",
            horizontalalignment="center",
            fontsize=rcParams["axes.labelsize"],
            fontweight=rcParams["axes.labelweight"],
            color=rcParams["axes.labelcolor"],
            zorder=self.ZORDER,
            clip_on=False,
            visible=bool(label),
        )
        self._labelpad = rcParams["axes.labelpad"]
        for artist in (self.grid, self.marks, self.name):
            ax.add_artist(artist)  # not in the data limits (add_artist leaves them out)
        self.marks.set_clip_on(False)  # add_artist clips to the panel: the marks are outside it
        self.name.set_clip_on(False)

    def update(self, renderer) -> None:
        """Set the ticks of the panel's limits as they stand (after its curves): the grid lines,
        marks and labels at the locator's ticks, the label beside them (as matplotlib's
        ``YAxis._update_label_position``: ``axes.labelpad`` left of the tick labels' boxes). Or
        show matplotlib's axis instead, with the label, where the formatter has an offset text
        (:meth:`restore` hides it again)."""
        ax = self.ax
        lo, hi = sorted(ax.get_ylim())
        tol = 1e-10 * (hi - lo)
        locs = [float(y) for y in ax.yaxis.get_major_locator()() if lo - tol <= y <= hi + tol]
        formatter = ax.yaxis.get_major_formatter()
        strings = formatter.format_ticks(locs)
        own = not (formatter.get_offset() or self.matplotlib_axis)
        for artist in (self.grid, self.marks, self.name, *self.texts):
            artist.set_visible(False)
        if not own:
            ax.yaxis.set_visible(True)
            ax.yaxis.label.set_text(self.label)
            return
        self.grid.set_segments([[(0.0, y), (1.0, y)] for y in locs])
        self.grid.set_visible(True)
        self.marks.set_data(np.zeros(len(locs)), locs)
        self.marks.set_visible(self._marked)
        while len(self.texts) < len(locs):
            self.texts.append(ax.add_artist(type(self.name)(0.0, 0.0, "", **self._text)))  # a Text
        for text, y, string in zip(self.texts, locs, strings):
            text.set_y(y)
            text.set_text(string)
            text.set_visible(self._labelled)
        if self.label:
            boxes = [t.get_window_extent(renderer) for t in self.texts[: len(locs)] if self._labelled]
            left = min([b.x0 for b in boxes] + [ax.bbox.x0])
            self.name.set_x(left - self._labelpad * ax.figure.dpi / 72)
            self.name.set_visible(True)

    def restore(self) -> None:
        """Hide matplotlib's axis again (after :meth:`update` showed it)."""
        self.ax.yaxis.set_visible(False)
        self.ax.yaxis.label.set_text("")


#: The glyph images a process keeps at most (about 100 bytes each; kept again from empty when full).
GLYPHS_KEPT = 50_000
_LAYOUTS: dict = {}  # (text, font file and size, features, language, hinting, dpi) -> ((font object, glyph, x, y), ...)
_GLYPHS: dict = {}  # (font object, size, dpi, glyph, matrix, x and y in 1/64 pixel mod 64, antialiased, hinting) -> image
_CANVAS = None


def glyph_canvas():
    """The Agg canvas class whose renderer draws text from kept glyph images, or matplotlib's own
    ``FigureCanvasAgg`` where that would not give the same pixels (checked once per process).

    Matplotlib 3.11 draws a text as glyphs, each shaped (``FT2Font._layout``), rendered by
    FreeType at its position to 1/64 pixel and blended onto the canvas: two fifths of a figure's
    drawing time (40 of 105 ms per figure of both limbs, measured with matplotlib 3.11.2), the
    same few glyphs (the digits of the tick labels) rendered again and again. The renderer here
    keeps the layout of each text and the image of each glyph at each position within its pixel
    (a glyph moved by whole pixels is the same image, moved), and blends the kept images as
    matplotlib does. It is taken only where matplotlib has that glyph-by-glyph drawing and draws
    sample texts at sample positions to the same pixels as matplotlib's own renderer; otherwise
    (another matplotlib) the figures are drawn by matplotlib's own."""
    global _CANVAS
    if _CANVAS is None:
        _CANVAS = _make_canvas()
    return _CANVAS


def _make_canvas():
    from matplotlib.backends import backend_agg
    from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg

    needed = (hasattr(RendererAgg, "_draw_text_glyphs_and_boxes"), hasattr(backend_agg, "RenderMode"))
    if not all(needed):
        return FigureCanvasAgg
    from matplotlib import rcParams
    from matplotlib.backends.backend_agg import RenderMode, get_hinting_flag
    from matplotlib.font_manager import findfont

    class GlyphRenderer(RendererAgg):
        """``RendererAgg`` whose ``draw_text`` blends kept glyph images (see :func:`glyph_canvas`)."""

        def draw_text(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
            if ismath:
                return super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)
            features = mtext.get_fontfeatures() if mtext is not None else None
            language = mtext.get_language() if mtext is not None else None
            flags = get_hinting_flag()
            size = prop.get_size_in_points()
            # the font file as matplotlibrc resolves the properties now, and what shapes its glyphs
            font_key = (findfont(prop), size, rcParams["text.hinting_factor"], rcParams["text.kerning_factor"])
            key = (s, font_key, features, language, flags, self.dpi)
            try:
                layout = _LAYOUTS.get(key)
            except TypeError:  # font features or a language that cannot be a key: matplotlib's own drawing
                return super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)
            if layout is None:
                font = self._prepare_font(prop)
                items = font._layout(s, flags=flags, features=features, language=language)
                layout = _LAYOUTS[key] = tuple((i.ft_object, i.glyph_index, i.x, i.y) for i in items)
            # as RendererAgg._draw_text_glyphs_and_boxes: y is downwards, the glyphs' offsets upwards
            cos, sin = math.cos(math.radians(angle)), math.sin(math.radians(angle))
            matrix = (0x10000 * np.array([[cos, -sin], [sin, cos]])).round().astype(int)
            mkey = tuple(matrix.ravel().tolist())
            antialiased = bool(gc.get_antialiased())
            height = self.height
            if len(_GLYPHS) > GLYPHS_KEPT:
                _GLYPHS.clear()
            for font, index, dx, dy in layout:
                ox = round(0x40 * (x + dx * cos - dy * sin))
                oy = round(0x40 * (height - y + dx * sin + dy * cos))
                gkey = (font, size, self.dpi, index, mkey, ox & 0x3F, oy & 0x3F, antialiased, flags)
                image = _GLYPHS.get(gkey)
                if image is None:  # rendered within its pixel (whole pixels of offset 0): moved below
                    font.set_size(size, self.dpi)
                    font._set_transform(matrix, [ox & 0x3F, oy & 0x3F])
                    bitmap = font._render_glyph(index, flags, RenderMode.NORMAL if antialiased else RenderMode.MONO)
                    buffer = np.array(bitmap.buffer, copy=True)
                    if not antialiased:
                        buffer *= 0xFF
                    image = _GLYPHS[gkey] = (buffer, bitmap.left, bitmap.top)
                buffer, left, top = image
                left, top = left + (ox >> 6), top + (oy >> 6)
                self._renderer.draw_text_image(buffer, left, int(height) - top + buffer.shape[0], 0, gc)
            return None

    class GlyphCanvas(FigureCanvasAgg):
        """``FigureCanvasAgg`` that draws with :class:`GlyphRenderer`."""

        def get_renderer(self):
            w, h = self.get_width_height(physical=True)
            key = (w, h, self.figure.dpi)
            if getattr(self, "_glyph_key", None) != key:
                self.renderer = GlyphRenderer(w, h, self.figure.dpi)
                self._glyph_key = key
            return self.renderer

    return GlyphCanvas if _same_pixels(RendererAgg, GlyphRenderer) else FigureCanvasAgg


def _same_pixels(reference, kept) -> bool:
    """Whether ``kept`` draws sample texts (the tick labels' glyphs, a rotated label, a title) at
    sample positions, twice over (the second time from kept glyphs, moved by whole pixels), to the
    pixels ``reference`` draws."""
    from matplotlib.backend_bases import GraphicsContextBase
    from matplotlib.font_manager import FontProperties

    samples = [
        ("\u22121.5 0 10.25 \u221290", 10.0, 0.0, 7.3, 21.7),
        ("angle (deg)", 10.0, 90.0, 30.55, 40.2),
        ("knee flexion (+) / extension", 9.0, 0.0, 3.0, 60.81),
    ]
    pixels = []
    for cls in (reference, kept):
        renderer = cls(160, 90, 100.0)
        gc = GraphicsContextBase()
        gc.set_foreground("black")
        for text, size, angle, x, y in samples:
            prop = FontProperties(size=size)
            for shift in (0.0, 11.0):  # the second time whole pixels away: from the glyphs kept
                renderer.draw_text(gc, x + shift, y + shift, text, prop, angle)
        pixels.append(np.asarray(renderer.buffer_rgba()).copy())
    return bool(pixels[0].any()) and np.array_equal(pixels[0], pixels[1])
