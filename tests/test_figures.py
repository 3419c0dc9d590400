"""The angles figure drawn by the worker process (:class:`gojax.data.FigureWorker`) is the figure
drawn in the command's own process, and a figure that cannot be drawn is said, never lost."""

import numpy as np
import pytest

from gojax._drawing import ANGLE_LAYOUTS
from gojax.data import FigurePool, FigureWorker, plot_bilateral_angles
from gojax.data._figures import angle_panels


def _angles(n=120, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    names = [f"{j}_{a}" for j in ("hip", "knee", "ankle") for a in ("FE", "AA", "IER")]
    names += ["pelvis_tilt", "pelvis_obliquity", "pelvis_rotation"]
    angles = {
        f"{s}_{c}": 20 * np.sin(3 * t + k) + rng.normal(size=n) for s in ("right", "left") for k, c in enumerate(names)
    }
    angles["left_knee_FE"][40:55] = np.nan  # a run not solved: a grey band
    return t, angles


def test_the_worker_draws_the_same_figure_as_this_process(tmp_path):
    pytest.importorskip("matplotlib")
    t, angles = _angles()
    here = plot_bilateral_angles(tmp_path / "here.png", t, angles, title="trial: PPS", label="gojax PPS")
    worker = FigureWorker()
    assert worker._proc is not None  # the process started
    worker.draw(tmp_path / "worker.png", t, *angle_panels(angles, True, "trial: PPS", "gojax PPS"))
    assert worker.close() == {}
    assert (tmp_path / "worker.png").read_bytes() == here.read_bytes()  # the same pixels and metadata


def _variants():
    """Figures that differ in every way the panels' reuse could leak: lengths, limits, runs not
    solved (and none), a locked angle, one limb and both, with and without a title."""
    t, a = _angles(120, seed=1)
    t2, b = _angles(75, seed=2)
    b = {k: 5 * v - 40 for k, v in b.items()}  # other y limits
    for side in ("right", "left"):  # locked: drawn flat on a 4 deg range
        b[f"{side}_knee_AA"] = np.full(75, 3.2) + 1e-3 * np.sin(np.arange(75))
    a2 = dict(a)
    a2["right_hip_FE"] = np.full(120, np.nan)  # a whole curve unsolved
    one = {k[len("right_") :]: v for k, v in b.items() if k.startswith("right_")}
    solved = {k: np.nan_to_num(v) for k, v in a.items()}
    solved2 = {k: np.nan_to_num(v) for k, v in _angles(120, seed=3)[1].items()}
    huge = dict(solved2)  # angles of 1e7 deg: matplotlib's own axis, with its power of ten, in two panels
    huge["right_knee_FE"] = huge["left_knee_FE"] = 1e7 + 1e6 * np.sin(t)
    return [
        (t, angle_panels(a, True, "first: PPS", "gojax PPS")),
        (t2, angle_panels(b, True, "second: SSS", "gojax SSS")),
        (t, angle_panels(a2, True, "", "gojax")),
        (t2, angle_panels(one, False, "one limb", "gojax")),
        (t, angle_panels(a, True, "first: PPS", "gojax PPS")),  # the first again, after the others
        (t2, angle_panels(one, False, "", "gojax")),
        (t2, angle_panels(one, False, "one limb", "gojax")),  # one limb again: its colour, not the next
        # both limbs solved throughout, twice on the same time axis (the second over the time axis
        # kept with the background), then a trial with a band on that time axis (drawn under it)
        (t, angle_panels(solved, True, "solved: PPS", "gojax PPS")),
        (t, angle_panels(solved2, True, "solved again: SSS", "gojax SSS")),
        (t, angle_panels(a, True, "first: PPS", "gojax PPS")),
        (t, angle_panels(solved2, True, "solved again: SSS", "gojax SSS")),
        (t, angle_panels(huge, True, "huge: SSS", "gojax SSS")),
        (t, angle_panels(solved2, True, "solved again: SSS", "gojax SSS")),  # the angle axes as before
    ]


def test_panels_drawn_again_give_the_figure_drawn_on_new_panels(tmp_path):
    """`plot_panels` draws every figure of a layout on the same panels; each must be the figure that
    panels built for it alone give, byte for byte."""
    pytest.importorskip("matplotlib")
    from gojax import _drawing

    variants = _variants()
    again = []
    _drawing._KEPT_PANELS.clear()
    for k, (t, panels) in enumerate(variants):  # one after the other, on the panels kept
        again.append(_drawing.plot_panels(tmp_path / f"again{k}.png", t, *panels).read_bytes())
    assert len(_drawing._KEPT_PANELS) == 4  # both limbs and one, with and without a title: reused
    for k, (t, panels) in enumerate(variants):
        _drawing._KEPT_PANELS.clear()  # new panels for this figure alone
        new = _drawing.plot_panels(tmp_path / f"new{k}.png", t, *panels).read_bytes()
        assert again[k] == new, f"figure {k} differs when drawn on panels drawn before"
    assert len({again[0], again[1], again[2]}) == 3  # the figures do differ (the check can fail)


def test_figures_drawn_over_the_kept_background_are_the_figures_drawn_whole(tmp_path):
    """The panels' fixed part (backgrounds, titles) is drawn once and every figure is drawn over
    its pixels; each figure must be the one matplotlib draws whole on a blank canvas, pixel for
    pixel (an artist drawn over a fixed one, or a fixed one missing, would differ)."""
    pytest.importorskip("matplotlib")
    from PIL import Image

    from gojax import _drawing

    _drawing._KEPT_PANELS.clear()
    for k, (t, (rows, curves, title, size)) in enumerate(_variants()):
        over = _drawing.plot_panels(tmp_path / f"over{k}.png", t, rows, curves, title, size)
        whole = _drawing._panels(rows, size, bool(title)).draw(tmp_path / f"whole{k}.png", t, curves, title, whole=True)
        a, b = (np.asarray(Image.open(p).convert("RGBA")) for p in (over, whole))
        assert a.shape == b.shape and np.array_equal(a, b), f"figure {k}: {(a != b).any(-1).sum()} pixels differ"
        fresh = _drawing._Panels(rows, size, bool(title))  # never warmed: drawn whole from the start
        c = np.asarray(Image.open(fresh.draw(tmp_path / f"fresh{k}.png", t, curves, title, whole=True)).convert("RGBA"))
        assert np.array_equal(a, c), f"figure {k} differs from the one drawn on new panels"
        assert (a[..., :3] < 128).any(-1).sum() > 20000  # curves, ticks and titles were drawn (the check can fail)


def test_the_worker_prepares_panels_and_draws_the_same_figures(tmp_path):
    pytest.importorskip("matplotlib")
    from gojax import _drawing

    variants = [_variants()[k] for k in (0, 1, 4)]  # both limbs, titled: the panels prepared, drawn again
    worker = FigureWorker(prepare=[(*_drawing.ANGLE_LAYOUTS[True], True)])
    for k, (t, panels) in enumerate(variants):
        worker.draw(tmp_path / f"worker{k}.png", t, *panels)
    assert worker.close() == {}
    for k, (t, panels) in enumerate(variants):
        _drawing._KEPT_PANELS.clear()
        here = _drawing.plot_panels(tmp_path / f"here{k}.png", t, *panels)
        assert (tmp_path / f"worker{k}.png").read_bytes() == here.read_bytes(), k


def test_a_figure_rendered_before_its_folder_exists_is_saved_into_it(tmp_path):
    """`gojax solve` has the figure drawn while it writes the results: rendered first, saved once
    the folder is in place (the same bytes as drawn here), or discarded (nothing written, nothing
    said); with the process gone, a rendered figure is drawn here when saved."""
    pytest.importorskip("matplotlib")
    t, angles = _angles()
    panels = angle_panels(angles, True, "trial: PPS", "gojax PPS")
    here = plot_bilateral_angles(tmp_path / "here.png", t, angles, title="trial: PPS", label="gojax PPS")
    worker = FigureWorker(prepare=[(*ANGLE_LAYOUTS[True], True)])
    kept, dropped = worker.render(t, *panels), worker.render(t, *panels)
    folder = tmp_path / "results"
    folder.mkdir()  # after the figures were sent
    worker.save(kept, folder / "angles.png")
    worker.discard(dropped)
    late = worker.render(t, *panels)
    worker._proc.kill()  # the process dies with a figure rendered and not yet saved
    worker._proc.wait()
    worker.save(late, folder / "late.png")
    assert worker.close() == {}
    assert (folder / "angles.png").read_bytes() == here.read_bytes()
    assert (folder / "late.png").read_bytes() == here.read_bytes()
    assert sorted(p.name for p in folder.iterdir()) == ["angles.png", "late.png"]


def test_a_pool_deals_the_figures_to_its_processes(tmp_path):
    """`gojax solve` with many figures draws them on two processes: dealt out in turn, each the
    figure drawn here, and a figure one process cannot write is said."""
    pytest.importorskip("matplotlib")
    from gojax import _drawing

    variants = [_variants()[k] for k in (0, 1, 4)]
    pool = FigurePool.for_angles(True)
    pool.add_process()
    assert pool.processes == 2
    tickets = [pool.render(t, *panels) for t, panels in variants]
    assert [k for k, _ in tickets] == [0, 1, 0]  # in turn
    for k, ticket in enumerate(tickets):
        pool.save(ticket, tmp_path / f"pool{k}.png")
    bad = tmp_path / "no such folder" / "angles.png"
    pool.draw(bad, variants[0][0], *variants[0][1])  # the second process's figure
    failed = pool.close()
    assert list(failed) == [str(bad)] and "No such file or directory" in failed[str(bad)], failed
    for k, (t, panels) in enumerate(variants):
        _drawing._KEPT_PANELS.clear()
        here = _drawing.plot_panels(tmp_path / f"here{k}.png", t, *panels)
        assert (tmp_path / f"pool{k}.png").read_bytes() == here.read_bytes(), k


def test_a_figure_that_cannot_be_drawn_is_said(tmp_path):
    t, angles = _angles()
    worker = FigureWorker()
    bad = tmp_path / "no such folder" / "angles.png"
    worker.draw(bad, t, *angle_panels(angles, True))
    worker.draw(tmp_path / "good.png", t, *angle_panels(angles, True))
    failed = worker.close()
    assert list(failed) == [str(bad)] and "No such file or directory" in failed[str(bad)], failed
    assert (tmp_path / "good.png").exists()


def test_figures_are_drawn_here_when_the_worker_dies(tmp_path):
    t, angles = _angles()
    worker = FigureWorker()
    worker.draw(tmp_path / "a.png", t, *angle_panels(angles, True))
    worker._proc.kill()  # before or after it drew a.png: either way both figures exist
    worker._proc.wait()
    worker.draw(tmp_path / "b.png", t, *angle_panels(angles, True))
    assert worker.close() == {}
    assert (tmp_path / "a.png").exists() and (tmp_path / "b.png").exists()


def test_the_command_says_which_figure_it_could_not_draw(tmp_path, monkeypatch, capsys):
    """`gojax solve` reports a figure that could not be drawn as an error and exits non-zero,
    the other result files written."""
    from conftest import shared_data
    from gojax.cli._main import main

    folder = shared_data("opensim_gait2354_subject01")
    close = FigureWorker.close

    def failing_close(self):  # the worker ends as it does, and answers a failure
        close(self)
        return {str(tmp_path / "angles.png"): "OSError: disk full"}

    monkeypatch.setattr(FigureWorker, "close", failing_close)
    rc = main(
        ["solve", str(folder / "subject01_static.trc"), str(folder / "subject01_walk1.trc"), "--model", "SSS",
         "--side", "right", "--out", str(tmp_path), "--quiet"]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert rc != 0 and "cannot draw the angles figure: OSError: disk full" in err, err
    assert (tmp_path / "angles.csv").exists() and (tmp_path / "summary.json").exists()


@pytest.mark.parametrize("cores", [2, 4])
def test_a_session_draws_its_figures_on_two_processes_where_cores_are_spare(tmp_path, monkeypatch, cores):
    """`gojax solve` with at least MANY_FIGURES trial x model results starts a second figure
    process on a host of more than FIGURE_CORES cores (one on two cores), and every result
    folder gets its figure."""
    import shutil

    from conftest import shared_data
    from gojax import solver
    from gojax.cli import _solve
    from gojax.cli._main import main

    folder = shared_data("opensim_gait2354_subject01")
    for name in ("a", "b"):
        shutil.copy(folder / "subject01_walk1.trc", tmp_path / f"{name}.trc")
    added = []
    monkeypatch.setattr(FigurePool, "add_process", lambda self, add=FigurePool.add_process: added.append(add(self)))
    monkeypatch.setattr(solver, "host_cores", lambda: cores)
    assert _solve.MANY_FIGURES <= 4 and _solve.FIGURE_CORES == 2
    rc = main(
        ["solve", str(folder / "subject01_static.trc"), str(tmp_path / "a.trc"), str(tmp_path / "b.trc"),
         "--model", "SSS,USS", "--side", "right", "--out", str(tmp_path / "out"), "--quiet"]
    )  # fmt: skip
    assert rc == 0 and len(added) == (1 if cores > 2 else 0)
    figures = sorted(p.relative_to(tmp_path / "out").as_posix() for p in (tmp_path / "out").rglob("angles.png"))
    assert figures == ["a/SSS/angles.png", "a/USS/angles.png", "b/SSS/angles.png", "b/USS/angles.png"], figures


@pytest.mark.parametrize("side", [None, "right"])
def test_the_command_prepares_the_panels_of_the_figures_it_draws(tmp_path, monkeypatch, side):
    """The figure process builds and draws the panels of the figures to come before they come:
    those of both limbs by default, of one with --side right (panels prepared for the other
    layout cost a figure's time and the first figure waits for its own)."""
    from conftest import shared_data
    from gojax.cli._main import main

    folder = shared_data("opensim_gait2354_subject01")
    prepared, drawn = [], []
    monkeypatch.setattr(
        FigurePool,
        "__init__",
        lambda self, prepare=(), init=FigurePool.__init__: (prepared.extend(prepare), init(self, prepare))[1],
    )
    monkeypatch.setattr(
        FigurePool, "render", lambda self, *job, render=FigurePool.render: (drawn.append(job[1]), render(self, *job))[1]
    )
    args = ["solve", str(folder / "subject01_static.trc"), str(folder / "subject01_walk1.trc"), "--model", "SSS"]
    rc = main(args + ["--out", str(tmp_path), "--quiet"] + ([] if side is None else ["--side", side]))
    assert rc == 0 and len(drawn) == 1
    assert [rows for rows, _, _ in prepared] == drawn  # the layout prepared is the one drawn
    assert len(drawn[0]) == (4 if side is None else 3)  # both limbs (with the pelvis) by default
    pools = [FigurePool.for_side(s) for s in (None, "both", "left")]
    layouts = [p._prepare for p in pools]
    assert all(p.close() == {} for p in pools)
    assert layouts[0] == layouts[1] != layouts[2]


@pytest.mark.parametrize("shape", [(1, 1), (7, 5), (1150, 1300)])
def test_png_files_are_read_back_by_pillow_as_the_pixels_written(tmp_path, shape):
    """The figures' own PNG writer (unfiltered rows, zlib level 1): Pillow checks every chunk's
    CRC, reads the pixels written, bit for bit, and the resolution."""
    from PIL import Image

    from gojax._drawing import png_bytes

    rgba = np.random.default_rng(shape[0]).integers(0, 256, size=(*shape, 4), dtype=np.uint8)
    path = tmp_path / "image.png"
    path.write_bytes(png_bytes(rgba, 100.0))
    Image.open(path).verify()  # every chunk's CRC and the stream's end
    with Image.open(path) as im:
        assert im.mode == "RGBA" and im.size == (shape[1], shape[0])
        assert np.array_equal(np.asarray(im), rgba)
        assert np.allclose(im.info["dpi"], 100.0, atol=1e-3)


def test_a_figure_that_cannot_be_drawn_says_why_and_leaves_the_panels_as_built(tmp_path):
    """A curve without one of the panels' angles is refused by its own error (the missing angle's
    name), not by the drawing's clean-up, and the panels draw the next figure as new ones do."""
    pytest.importorskip("matplotlib")
    from gojax import _drawing

    t, angles = _angles()
    rows, curves, title, size = angle_panels(angles, True, "trial: PPS", "gojax PPS")
    _drawing._KEPT_PANELS.clear()
    _drawing.plot_panels(tmp_path / "before.png", t, rows, curves, title, size)
    broken = [(label, colour, {k: v for k, v in a.items() if k != "knee_AA"}) for label, colour, a in curves]
    with pytest.raises(KeyError, match="knee_AA"):
        _drawing.plot_panels(tmp_path / "broken.png", t, rows, broken, title, size)
    after = _drawing.plot_panels(tmp_path / "after.png", t, rows, curves, title, size)
    assert after.read_bytes() == (tmp_path / "before.png").read_bytes()


def _pixels(path_or_bytes):
    import io

    from PIL import Image

    data = path_or_bytes.read_bytes() if hasattr(path_or_bytes, "read_bytes") else path_or_bytes
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(int)


@pytest.mark.parametrize(
    "style",
    [{}, {"ytick.direction": "in", "ytick.major.size": 6.0}, {"ytick.labelsize": 13, "axes.labelpad": 10.0}],
    ids=["default", "ticks-in", "large-labels"],
)
def test_the_angle_axes_are_drawn_as_matplotlibs_own_axes(tmp_path, monkeypatch, style):
    """Each panel's angle axis is drawn by gojax's AngleAxis (grid lines, marks, tick labels and
    the row's label, from the axis's locator and formatter): the figure must be the one drawn
    with matplotlib's own y axes (its ticks, their places, labels and the label placed beside
    them), pixel for pixel, under matplotlibrc's tick styles too; angles of 1e7 deg (a power of
    ten over the axis) are drawn by matplotlib's axis in both."""
    pytest.importorskip("matplotlib")
    import matplotlib

    from gojax import _drawing, _panel_drawing

    variants = [_variants()[k] for k in (0, 1, 3, 11)]  # both limbs, other limits and a locked angle, one limb, huge
    with matplotlib.rc_context(style):
        drawn = {}
        for reference in (False, True):
            monkeypatch.setattr(_panel_drawing.AngleAxis, "matplotlib_axis", reference)
            _drawing._KEPT_PANELS.clear()
            drawn[reference] = [
                _drawing.plot_panels(tmp_path / f"{reference}{k}.png", t, *p).read_bytes()
                for k, (t, p) in enumerate(variants)
            ]
    _drawing._KEPT_PANELS.clear()
    for k, (ours, theirs) in enumerate(zip(drawn[False], drawn[True])):
        diff = np.abs(_pixels(ours) - _pixels(theirs)).max(-1)
        assert not diff.any(), f"figure {k}: {(diff > 0).sum()} pixels differ, by up to {diff.max()}"
    shifted = np.abs(_pixels(drawn[False][0])[:, 1:] - _pixels(drawn[True][0])[:, :-1]).max(-1)
    assert (shifted > 8).sum() > 10000  # a figure one pixel off is caught (the check can fail)


def test_text_drawn_from_kept_glyphs_is_matplotlibs_text_byte_for_byte(tmp_path, monkeypatch):
    """The figures' text (tick labels, titles, legends, the rotated axis labels) is blended from
    glyph images kept per position within a pixel (gojax._panel_drawing.glyph_canvas): every
    figure must be the one matplotlib's own renderer draws, byte for byte, figures drawn after
    others (glyphs taken from those) included; and the check that chooses the kept glyphs refuses
    a renderer that draws its text one pixel off."""
    matplotlib = pytest.importorskip("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg

    from gojax import _drawing, _panel_drawing

    canvas = _panel_drawing.glyph_canvas()
    if canvas is FigureCanvasAgg:
        pytest.skip(f"matplotlib {matplotlib.__version__} draws text another way: the figures use its own renderer")
    variants = _variants()
    drawn = {}
    for kept in (True, False):
        monkeypatch.setattr(_panel_drawing, "_CANVAS", canvas if kept else FigureCanvasAgg)
        _drawing._KEPT_PANELS.clear()
        drawn[kept] = [
            _drawing.plot_panels(tmp_path / f"{kept}{k}.png", t, *p).read_bytes() for k, (t, p) in enumerate(variants)
        ]
    _drawing._KEPT_PANELS.clear()
    assert len(_panel_drawing._GLYPHS) > 50  # glyphs were kept, and drawn again from there
    for k, (ours, theirs) in enumerate(zip(drawn[True], drawn[False])):
        assert ours == theirs, f"figure {k} differs from matplotlib's own text"
    t, panels = variants[0]  # another font after these figures: its own glyphs, not the kept ones
    with matplotlib.rc_context({"font.family": "serif"}):
        serif = {}
        for kept in (True, False):
            monkeypatch.setattr(_panel_drawing, "_CANVAS", canvas if kept else FigureCanvasAgg)
            _drawing._KEPT_PANELS.clear()
            serif[kept] = _drawing.plot_panels(tmp_path / f"serif{kept}.png", t, *panels).read_bytes()
    _drawing._KEPT_PANELS.clear()
    assert serif[True] == serif[False] != drawn[False][0]
    renderer = type(canvas(matplotlib.figure.Figure()).get_renderer())
    assert renderer is not RendererAgg and _panel_drawing._same_pixels(RendererAgg, renderer)

    class OnePixelOff(RendererAgg):
        def draw_text(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
            return super().draw_text(gc, x + 1, y, s, prop, angle, ismath, mtext)

    assert not _panel_drawing._same_pixels(RendererAgg, OnePixelOff)
