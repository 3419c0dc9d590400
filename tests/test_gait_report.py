"""The one-page gait report (gojax.study.write_gait_report) of subject01's walk, solved with both limbs.

One solve for the module (about 20 s with its compilation); the page is checked through its Figure:
15 panels, their titles and units, a line per side, the toe-off lines, a normative band from a CSV
written here; the files: a PDF and a PNG of the page's size. The events of the solved walk are
checked against subject01's README (right heel strikes at 0.618 s and 1.853 s from the force plates)."""

import matplotlib.colors
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from PIL import Image

import gojax as gj
from conftest import shared_data
from gojax.kinematics import gait_events
from gojax.study import GAIT_PANELS, SIDE_COLOURS, gait_report_figure, read_normative, write_gait_report

PANEL_TITLES = [p[1] if p else None for row in GAIT_PANELS for p in row]


@pytest.fixture(scope="module")
def walk():
    d = shared_data("opensim_gait2354_subject01")
    static = gj.load_trial(d / "subject01_static.trc")
    walk = gj.load_trial(d / "subject01_walk1.trc")
    cal = gj.calibrate_static(static, "SSS", "both", labels=walk.labels)
    trial = cal.prepare(walk)
    sol = gj.solve(cal.model, trial)
    plates = gj.load_force_plates(d / "subject01_walk_grf.mot")
    return cal, trial, np.asarray(sol.q), plates


@pytest.fixture(scope="module")
def events(walk):
    cal, trial, q, plates = walk
    return gait_events(cal.model, q, trial.time, events=trial.events, plates=plates)


def _normative_csv(path):
    pct = np.arange(0, 101, 5)
    rows = ["# made-up curves for the test", "variable,percent,mean,sd"]
    rows += [f"knee_FE,{p},{30 + 25 * np.sin(np.pi * p / 100):.3f},5" for p in pct]
    rows += [f"hip_FE,{p},{30 * np.cos(2 * np.pi * p / 100):.3f},4" for p in pct]
    path.write_text("\n".join(rows) + "\n")
    return path


def _side_lines(ax, colour):
    """The solid and the dashed vertical (toe-off) lines of one colour in a panel."""
    lines = [ln for ln in ax.get_lines() if ln.get_color() == colour]
    solid = [ln for ln in lines if ln.get_linestyle() == "-"]
    toe = [ln for ln in lines if ln.get_linestyle() == "--"]
    return solid, toe


def test_events_of_the_solved_walk_match_the_readme(walk, events):
    cal, trial, q, _ = walk
    assert events.source["right"] == "force plates"
    np.testing.assert_allclose(events.strikes["right"], [0.618, 1.853], atol=0.002)
    assert events.source["left"] == "kinematics (Zeni)"  # one left strike on the plates
    kin = gait_events(cal.model, q, trial.time)  # Zeni with the solved ankle centres: within two frames
    np.testing.assert_allclose(kin.strikes["right"], [0.618, 1.853], atol=2 / trial.rate)


def test_bilateral_page(walk, events, tmp_path):
    cal, trial, q, _ = walk
    norm_path = _normative_csv(tmp_path / "norm.csv")
    fig = gait_report_figure(cal.model, trial, q, events=events, normative=norm_path, title="subject01")
    axes = fig.axes
    assert len(axes) == 15
    for ax, title, panel in zip(axes, PANEL_TITLES, [p for row in GAIT_PANELS for p in row]):
        if title is None:  # the foot-progression row's two other panels: legend and notes, no axes drawn
            assert not ax.axison
            continue
        assert ax.get_title() == title
        assert ax.get_ylabel() == f"deg ({panel[2]})" and ax.get_xlim() == (0.0, 100.0)
        for side in ("right", "left"):
            solid, toe = _side_lines(ax, SIDE_COLOURS[side])
            assert len(solid) == 1 and solid[0].get_xydata().shape == (101, 2), (title, side)
            assert np.isfinite(solid[0].get_ydata()).all()
            mean_toe_off = np.mean([c.toe_off_percent for c in events.cycles(side)])
            assert len(toe) == 1 and toe[0].get_xdata()[0] == pytest.approx(mean_toe_off)
        grey = [
            c for c in ax.collections if isinstance(c, PolyCollection) and np.allclose(c.get_facecolor()[0][:3], 0.8)
        ]
        if panel[0] in ("hip_FE", "knee_FE"):  # the normative band: mean +/- sd of the file
            ys = grey[0].get_paths()[0].vertices[:, 1]
            sd = 4.0 if panel[0] == "hip_FE" else 5.0
            mean = read_normative(norm_path)[panel[0]].mean
            assert ys.max() == pytest.approx(mean.max() + sd, abs=1e-3) and ys.min() == pytest.approx(
                mean.min() - sd, abs=1e-3
            )
        else:
            assert not grey
    # one right cycle: a realistic knee (swing peak 50-75 deg at 60-85 % of the cycle)
    knee = _side_lines(axes[6], SIDE_COLOURS["right"])[0][0].get_ydata()
    assert 50 < knee.max() < 75 and 60 <= np.argmax(knee) <= 85
    text = " ".join(" ".join(t.get_text().split()) for ax in axes for t in [*ax.texts, *fig.texts])
    for words in ("SSS", "force plates", "kinematics (Zeni)", "degrees", "norm.csv", "one cycle: no SD band"):
        assert words in text

    paths = write_gait_report(tmp_path / "sub01", cal.model, trial, q, events=events, normative=norm_path)
    assert [p.name for p in paths] == ["sub01.pdf", "sub01.png"]
    assert paths[0].read_bytes()[:5] == b"%PDF-" and paths[0].stat().st_size > 20_000
    with Image.open(paths[1]) as im:
        assert im.size == (1240, 1753)
    assert paths[1].stat().st_size > 100_000


def test_single_limb_and_a_side_without_a_cycle(walk, events):
    cal, trial, q, _ = walk
    right = cal.right.model  # one limb: columns "hip_FE" ..., one side drawn
    q_right = q[:, list(gj.model.limb_indices(cal.model, "right"))]
    fig = gait_report_figure(right, trial, q_right, colours={"right": "#0000ff"})
    for ax in (a for a, t in zip(fig.axes, PANEL_TITLES) if t):
        assert len(_side_lines(ax, "#0000ff")[0]) == 1 and not _side_lines(ax, SIDE_COLOURS["left"])[0]
    # both limbs, the left with one strike: said on the page, nothing drawn for it
    one = gait_events(
        cal.model,
        q,
        trial.time,
        events={"Right Foot Strike": [0.618, 1.853], "Left Foot Strike": [1.245]},
        sources=("file events",),
    )
    assert one.cycles("left") == ()
    fig = gait_report_figure(cal.model, trial, q, events=one)
    for ax in (a for a, t in zip(fig.axes, PANEL_TITLES) if t):
        assert len(_side_lines(ax, SIDE_COLOURS["right"])[0]) == 1
        assert not _side_lines(ax, SIDE_COLOURS["left"])[0] and not _side_lines(ax, SIDE_COLOURS["left"])[1]
    text = " ".join(" ".join(t.get_text().split()) for ax in fig.axes for t in ax.texts)
    assert "LEFT: NO COMPLETE CYCLE" in text and "no complete cycle (1 strike(s))" in text
    with pytest.raises(gj.InputError, match="colours may name"):
        gait_report_figure(cal.model, trial, q, events=one, colours={"middle": "k"})
    with pytest.raises(gj.InputError, match="the events are of the sides"):
        gait_report_figure(right, trial, q_right, events=one)
    with pytest.raises(gj.InputError, match="pass the q solved on this trial"):
        gait_report_figure(cal.model, trial, q[:10], events=one)


def test_several_cycles_give_a_band_per_side(tmp_path):
    model, trial, truth = gj.study.synthetic.walking_trial("SSS", 400, "both")  # no shared data needed
    fig = gait_report_figure(model, trial, truth.q)
    for ax in (a for a, t in zip(fig.axes, PANEL_TITLES) if t):
        for side in ("right", "left"):
            colour = matplotlib.colors.to_rgb(SIDE_COLOURS[side])
            bands = [c for c in ax.collections if np.allclose(c.get_facecolor()[0][:3], colour)]
            assert len(bands) == 1 and len(_side_lines(ax, SIDE_COLOURS[side])[0]) == 1
    text = " ".join(" ".join(t.get_text().split()) for ax in fig.axes for t in ax.texts)
    assert "Right: 3 cycles; strikes: kinematics (Zeni)" in text and "no SD band" not in text


@pytest.mark.parametrize(
    "body, message",
    [
        ("", "empty"),
        ("variable,pct,mean,sd\n", "the header is"),
        ("variable,percent,mean,sd\n", "no rows of data"),
        ("variable,percent,mean,sd\nhip_flexion,0,1,1\nhip_flexion,100,1,1\n", "unknown variable 'hip_flexion'"),
        ("variable,percent,mean,sd\nhip_FE,0,one,1\n", "line 2: percent, mean and sd must be numbers"),
        ("variable,percent,mean,sd\nhip_FE,0,1,-1\n", "sd -1.0 is negative"),
        ("variable,percent,mean,sd\nhip_FE,0,1,1\nhip_FE,101,1,1\n", "percent 101.0 is outside 0-100"),
        ("variable,percent,mean,sd\nhip_FE,0,1,1\n", "one row"),
        ("variable,percent,mean,sd\nhip_FE,0,1,1\nhip_FE,0,2,1\n", "percent 0.0 twice"),
        ("variable,percent,mean,sd\nhip_FE,0,1\n", "line 2 has 3 values"),
    ],
)
def test_read_normative_errors(tmp_path, body, message):
    p = tmp_path / "n.csv"
    p.write_text(body)
    with pytest.raises(gj.InputError, match=message):
        read_normative(p)


def test_read_normative_sorts_and_reads(tmp_path):
    p = tmp_path / "n.csv"
    p.write_text("mean,sd,variable,percent\n2,0.5,foot_progression,100\n1,0.5,foot_progression,0\n")
    n = read_normative(p)
    assert list(n) == ["foot_progression"]
    np.testing.assert_array_equal(n["foot_progression"].percent, [0, 100])
    np.testing.assert_array_equal(n["foot_progression"].mean, [1, 2])
    with pytest.raises(FileNotFoundError):
        read_normative(tmp_path / "absent.csv")
