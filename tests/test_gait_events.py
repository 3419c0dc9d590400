"""Gait events of both sides (gojax.kinematics.gait_events) and cycle normalisation (cycle_curves).

References: a synthetic walk whose strikes and toe offs are known exactly (walking along +X, -X and an
oblique direction); the gait events the capture software stored in a C3D (ezc3d's Qualisys sample) and
the force-plate strikes that subject01's README gives (0.618 s and 1.853 s, right)."""

import warnings

import numpy as np
import pytest

import gojax as gj
from conftest import shared_data
from gojax.kinematics import cycle_curves, gait_events, plate_contacts

RATE = 100.0
STRIDE = 1.1  # s
TOE_OFF = 0.6  # fraction of the cycle
UP = np.array([0.0, 1.0, 0.0])


def _offset(t, first_strike):
    """Ankle minus pelvis along the walking direction (m): +0.35 at each strike (t = first_strike + k STRIDE),
    -0.35 at each toe off (TOE_OFF later), a cosine of a phase warped so that both are exact extremes."""
    p = np.mod((t - first_strike) / STRIDE, 1.0)
    s = np.where(p < TOE_OFF, 0.5 * p / TOE_OFF, 0.5 + 0.5 * (p - TOE_OFF) / (1 - TOE_OFF))
    return 0.35 * np.cos(2 * np.pi * s)


FIRST = {"right": 0.23, "left": 0.78}  # the first strikes (s)


def _walk(model, heading_deg, first=FIRST, seconds=3.4):
    """``(q [F, S, 12], time)``: the pelvis walks at 1.2 m/s along ``heading_deg`` (0: +X, 180: -X) in
    gojax's Y-up frame, each ankle at :func:`_offset` ahead of it."""
    t = np.arange(0.0, seconds, 1.0 / RATE)
    h = np.radians(heading_deg)
    d = np.array([np.cos(h), 0.0, -np.sin(h)])  # horizontal, walking direction
    right = np.cross(d, UP)
    centre = np.array([0.3, 0.9, -0.2]) + 1.2 * t[:, None] * d
    q = np.zeros((t.size, model.n_segments, 12))
    q[:, :] = np.concatenate([d, [0, 0, 0], [0, -0.3, 0], right])  # shank, thigh: finite, unused
    for side in ("right", "left") if model.side == "both" else (model.side,):
        foot, _, _, pelvis = gj.model.limb_indices(model, side)
        ankle = centre + _offset(t, first[side])[:, None] * d + (0.1 if side == "right" else -0.1) * right - 0.82 * UP
        q[:, foot, 0:3] = UP
        q[:, foot, 3:6] = ankle
        q[:, foot, 6:9] = ankle + 0.15 * d - 0.05 * UP
        q[:, foot, 9:12] = right
        q[:, pelvis] = np.concatenate(
            [np.broadcast_to(d, centre.shape), centre + 0.17 * UP, centre, np.broadcast_to(right, centre.shape)], -1
        )
    return q, t


def _truth(first, t_end, offset=0.0):
    return np.array(
        [first + offset + k * STRIDE for k in range(-2, 10) if 0.02 < first + offset + k * STRIDE < t_end - 0.02]
    )


@pytest.fixture(scope="module")
def both():
    return gj.study.synthetic.subject_model("SSS", "both")


@pytest.mark.parametrize("heading", [0.0, 180.0, 35.0])
def test_kinematic_events_of_a_known_walk_in_any_direction(both, heading):
    q, t = _walk(both, heading)
    ev = gait_events(both, q, t)
    assert ev.sides == ("right", "left")
    for side, first in (("right", 0.23), ("left", 0.78)):
        assert ev.source[side] == ev.toe_off_source[side] == "kinematics (Zeni)"
        np.testing.assert_allclose(ev.strikes[side], _truth(first, t[-1]), atol=0.3 / RATE)
        np.testing.assert_allclose(ev.toe_offs[side], _truth(first, t[-1], TOE_OFF * STRIDE), atol=0.3 / RATE)
        cycles = ev.cycles(side)
        assert len(cycles) == len(ev.strikes[side]) - 1 >= 2
        np.testing.assert_allclose([c.toe_off_percent for c in cycles], 100 * TOE_OFF, atol=0.5)
        np.testing.assert_allclose(ev.spans(side)[:, 1] - ev.spans(side)[:, 0], STRIDE, atol=0.3 / RATE)
    # the walking direction decides: read the other way, strikes and toe offs swap
    P = gj.kinematics.progression_frame(q[:, 3])[0]
    flipped = gait_events(both, q, t, progression=-P)
    np.testing.assert_allclose(flipped.strikes["right"], ev.toe_offs["right"], atol=1e-9)


def test_the_synthetic_subjects_strikes_repeat_at_its_cadence():
    model, trial, truth = gj.study.synthetic.walking_trial("SSS", 400, "both", cadence_hz=0.9)
    ev = gait_events(model, truth.q, trial.time)
    r, left = ev.strikes["right"], ev.strikes["left"]
    assert len(r) == len(left) == 4 and len(ev.cycles("right")) == 3
    np.testing.assert_allclose(np.diff(r), 1 / 0.9, atol=1e-3)  # one stride per 1/cadence
    np.testing.assert_allclose(left - r, 0.5 / 0.9, atol=1e-3)  # the left half a cycle later


def test_single_limb_model_has_its_side_only():
    left = gj.study.synthetic.subject_model("SSS", "left")
    q, t = _walk(left, 180.0)
    ev = gait_events(left, q, t)
    assert ev.sides == ("left",)
    np.testing.assert_allclose(ev.strikes["left"], _truth(0.78, t[-1]), atol=0.3 / RATE)
    with pytest.raises(gj.InputError, match="no events for side 'right'"):
        ev.cycles("right")


def test_file_events_first_then_the_next_source_per_side(both):
    q, t = _walk(both, 180.0)
    events = {
        "Right Foot Strike": [0.24, 1.34, 2.44, 9.0],  # 9.0 s: outside the trial, dropped
        "RTO": [0.90, 2.0],
        "Left foot strike": [0.80],  # one strike: no cycle, the kinematics give the left's
        "General Event": [1.0],
    }
    ev = gait_events(both, q, t, events=events)
    assert ev.source == {"right": "file events", "left": "kinematics (Zeni)"}
    assert ev.toe_off_source == {"right": "file events", "left": "kinematics (Zeni)"}
    np.testing.assert_allclose(ev.strikes["right"], [0.24, 1.34, 2.44])
    assert [round(c.toe_off_percent, 3) for c in ev.cycles("right")] == [60.0, 60.0]
    assert any("file events: 1 strike(s)" in n for n in ev.notes["left"])
    assert "2 cycles; strikes: file events" in ev.describe("right")
    # a strike missed in the file: the span holds a kinematic strike, it is not a cycle
    ev = gait_events(both, q, t, events={"Right Foot Strike": [0.24, 2.44]})
    assert ev.cycles("right") == () and ev.not_cycles["right"] == ((0.24, 2.44),)
    assert "no complete cycle" in ev.describe("right")


def test_no_walk_no_events(both):
    q, t = _walk(both, 0.0)
    q[:, :, 3:9] = q[:1, :, 3:9]  # standing still
    ev = gait_events(both, q, t)
    assert ev.source == {"right": "none", "left": "none"} and ev.cycles("right") == ()
    assert any("no kinematic events" in n for n in ev.notes["right"])


def test_cycle_curves_interpolate_each_cycle_and_fill_nothing():
    t = np.arange(0.0, 3.0, 0.01)
    v = np.stack([t, t**2], -1)
    c = cycle_curves(t, v, [0.5, 1.5, 2.7, 3.5])  # the last cycle ends after the data: left out
    assert c.shape == (2, 101, 2)
    p = np.linspace(0, 1, 101)
    np.testing.assert_allclose(c[0, :, 0], 0.5 + p, atol=1e-12)
    np.testing.assert_allclose(c[1, :, 1], (1.5 + 1.2 * p) ** 2, atol=1e-4)  # linear between 10 ms frames
    np.testing.assert_allclose(cycle_curves(t, t, np.array([[0.5, 1.5]]))[0], 0.5 + p, atol=1e-12)
    v[100, 0] = np.nan  # t = 1.0 s: 50 % of the first cycle
    c = cycle_curves(t, v, [0.5, 1.5])
    assert np.isnan(c[0, 50, 0]) and np.isfinite(c[0, [48, 52], 0]).all() and np.isfinite(c[0, :, 1]).all()
    assert cycle_curves(t, v, [0.5]).shape == (0, 101, 2)


def _marker_q(trial, model, pelvis, feet):
    """q with only what gait_events reads: pelvis (rP above rD, u anterior, w right) and each foot's rP."""

    def mean(*labels):
        return np.nanmean(trial.select(list(labels)), 1)

    q = np.full((trial.n_frames, model.n_segments, 12), np.nan)
    centre = mean(*pelvis["all"])
    ant = mean(*pelvis["front"]) - mean(*pelvis["back"])
    right = mean(pelvis["right"]) - mean(pelvis["left"])
    q[:, 3] = np.concatenate(
        [ant / np.linalg.norm(ant, axis=1, keepdims=True), centre + [0, 0.17, 0], centre, right], 1
    )
    for side, (ankle, fore) in feet.items():
        foot = gj.model.limb_indices(model, side)[0]
        q[:, foot, 3:6], q[:, foot, 6:9] = mean(*ankle), mean(*fore)
    return q


def test_subject01_plates_and_kinematics_give_the_readme_strikes(both):
    d = shared_data("opensim_gait2354_subject01")
    walk = gj.load_trial(d / "subject01_walk1.trc")
    plates = gj.load_force_plates(d / "subject01_walk_grf.mot")
    pelvis = {"all": ("R.ASIS", "L.ASIS", "V.Sacral"), "front": ("R.ASIS", "L.ASIS"), "back": ("V.Sacral",)}
    pelvis |= {"right": "R.ASIS", "left": "L.ASIS"}
    feet = {"right": (("R.Heel",), ("R.Toe.Tip",)), "left": (("L.Heel",), ("L.Toe.Tip",))}  # Zeni's heel markers
    q = _marker_q(walk, both, pelvis, feet)
    ev = gait_events(both, q, walk.time, plates=plates)
    # no plate corners in a .mot: the side is the foot nearest the centre of pressure
    assert ev.source["right"] == "force plates"
    np.testing.assert_allclose(ev.strikes["right"], [0.618, 1.853], atol=0.002)  # the README's
    assert len(ev.cycles("right")) == 1 and 55 < ev.cycles("right")[0].toe_off_percent < 70
    assert ev.source["left"] == "kinematics (Zeni)"  # one left plate strike: no left cycle from the plates
    for p in plates:  # the contacts' strikes are detect_heel_strikes'
        np.testing.assert_allclose([c[0] for c in plate_contacts(p)], gj.detect_heel_strikes(p), atol=1e-12)
    kin = gait_events(both, q, walk.time)  # Zeni alone: within two frames (60 Hz) of the plates
    np.testing.assert_allclose(kin.strikes["right"], [0.618, 1.853], atol=2 / walk.rate)
    np.testing.assert_allclose(kin.strikes["left"][:1], [1.245], atol=2 / walk.rate)


def test_qualisys_plates_sides_and_the_files_own_events(both):
    f = shared_data("ezc3d_qualisys_isb", "Qualisys.c3d")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial, R, _ = gj.load_standard(f)  # Z up in the file, Y up here: the plates need R
    plates = gj.load_force_plates(f)
    pelvis = {"all": ("R_IAS", "L_IAS", "R_IPS", "L_IPS"), "front": ("R_IAS", "L_IAS"), "back": ("R_IPS", "L_IPS")}
    pelvis |= {"right": "R_IAS", "left": "L_IAS"}
    feet = {
        s: ((f"{s[0].upper()}_FAL", f"{s[0].upper()}_TAM"), (f"{s[0].upper()}_FM1", f"{s[0].upper()}_FM5"))
        for s in ("right", "left")
    }
    q = _marker_q(trial, both, pelvis, feet)
    file = trial.events  # the capture software's, one full cycle per side
    ev = gait_events(both, q, trial.time, events=file, plates=plates, plates_rotation=R)
    assert ev.source == {"right": "file events", "left": "file events"}
    np.testing.assert_allclose(ev.strikes["right"], file["Right Foot Strike"])
    # the plates alone: FP1 is the left foot's, FP2 the right's, at the file's strikes and foot offs
    pl = gait_events(both, q, trial.time, plates=plates, plates_rotation=R, sources=("force plates",))
    assert pl.source == {"right": "force plates", "left": "force plates"}
    np.testing.assert_allclose(pl.strikes["left"], [3.59], atol=0.01)
    np.testing.assert_allclose(pl.strikes["right"], [4.05], atol=0.01)
    np.testing.assert_allclose(pl.toe_offs["right"], [4.65], atol=0.015)
    np.testing.assert_allclose(pl.toe_offs["left"], [4.16], atol=0.025)
    pl = gait_events(both, q, trial.time, plates=plates, plates_rotation=R)  # one strike each: Zeni's cycles
    assert pl.source == {"right": "kinematics (Zeni)", "left": "kinematics (Zeni)"}
    assert any("force plates: 1 strike(s)" in n for n in pl.notes["right"])
    # the plates read in the file's frame but q in gojax's: no foot is on them, and the notes say so
    wrong = gait_events(both, q, trial.time, plates=plates)
    assert any("plates_rotation" in n for n in wrong.notes["right"])
    # Zeni with the ankle centre: within 50 ms of the file's strikes (it comes 30-40 ms early here)
    kin = gait_events(both, q, trial.time)
    np.testing.assert_allclose(kin.strikes["right"], file["Right Foot Strike"], atol=0.05)
    np.testing.assert_allclose(kin.strikes["left"], file["Left Foot Strike"], atol=0.05)
    np.testing.assert_allclose(kin.toe_offs["right"], file["Right Foot Off"], atol=0.05)
