"""Tests of gojax.data's readers: C3D/TRC/MOT readers, heel strikes, lab-axis detection.

Small files are written into tmp_path by the tests themselves; the real sample trials
are read from ../shared/data beside the project (skipped when absent).
"""

from __future__ import annotations

import itertools
import warnings
from pathlib import Path

import ezc3d
import numpy as np
import pytest
from ezc3d import ezc3d as ezc3d_swig

from gojax import Trial
from gojax.data import (
    AxesGuess,
    ForcePlate,
    TrialFileError,
    detect_axes,
    detect_heel_strikes,
    load_force_plates,
    load_trial,
    to_standard_frame,
)
from gojax.data._c3d import _event_key

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def data_file(*parts: str) -> Path:
    """A file of ../shared/data; skips the test with a message when it is absent."""
    p = DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared sample data not found at {p.resolve()} (the real trials live in ../shared/data)")
    return p


# --------------------------------------------------------------------------- writers for small test files

TRC_KEYS = "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames"


def trc_text(labels, rows, *, rate="100.00", units="mm", n_frames=None, trailing_tab=True) -> str:
    """A TRC file's text; ``rows`` are lists of cells after Frame# and Time (strings or numbers)."""
    n_frames = len(rows) if n_frames is None else n_frames
    end = "\t" if trailing_tab else ""
    lines = [
        "PathFileType\t4\t(X/Y/Z)\ttest.trc",
        TRC_KEYS,
        f"{rate}\t{rate}\t{n_frames}\t{len(labels)}\t{units}\t{rate}\t1\t{n_frames}",
        "Frame#\tTime\t" + "\t\t\t".join(labels) + "\t\t" + end,
        "\t\t" + "\t".join(f"{a}{k + 1}" for k in range(len(labels)) for a in "XYZ") + end,
        "",
    ]
    for k, (t, cells) in enumerate(rows):
        lines.append(f"{k + 1}\t{t}\t" + "\t".join(str(c) for c in cells) + end)
    return "\n".join(lines) + "\n"


def write_c3d(
    path: Path,
    points: np.ndarray,
    labels,
    *,
    rate: float = 100.0,
    units: str | None = "mm",
    residuals: np.ndarray | None = None,
    first_frame0: int | None = None,
    params: dict | None = None,
    events=(),
) -> Path:
    """A C3D written with ezc3d; ``points`` ``[F, M, 3]`` in the file's units, residuals ``[F, M]``."""
    c = ezc3d.c3d()
    f, m, _ = points.shape
    c["parameters"]["POINT"]["RATE"]["value"] = [float(rate)]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    data = np.ones((4, m, f))
    data[:3] = np.transpose(points, (2, 1, 0))
    c["data"]["points"] = data
    if residuals is not None:
        c["data"]["meta_points"]["residuals"] = residuals.T[None].astype(float)
    if units is not None:
        c.add_parameter("POINT", "UNITS", [units])
    if first_frame0 is not None:
        c["header"]["points"]["first_frame"] = first_frame0
    for (group, name), value in (params or {}).items():
        c.add_parameter(group, name, value)
    for time, context, label in events:
        c.add_event(time, context=context, label=label)
    c.write(str(path))
    return path


def _int_param(c, group: str, name: str, value) -> None:
    """Set an INT parameter (ezc3d's add_parameter stores integer arrays as floats)."""
    c["parameters"][group][name] = {
        "type": ezc3d_swig.INT,
        "value": np.asarray(value, dtype=int),
        "description": "",
        "is_locked": False,
    }


def write_c3d_with_plate(path: Path, *, first_frame0: int = 99, n_frames: int = 50, plate_type: int = 2) -> Path:
    """A C3D at 100 Hz (mm) with one type-2 plate at 1000 Hz, loaded (700 N) from 0.2 to 0.35 s after start,
    its centre of pressure 100 mm along +X from the plate centre."""
    c = ezc3d.c3d()
    ratio = 10
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ["A", "B"]
    pts = np.ones((4, 2, n_frames))
    pts[:3] = 500.0 + np.arange(6 * n_frames).reshape(3, 2, n_frames)
    c["data"]["points"] = pts
    c.add_parameter("POINT", "UNITS", ["mm"])
    c["header"]["points"]["first_frame"] = first_frame0
    n = n_frames * ratio
    t = np.arange(n) / 1000.0
    fz = np.where((t > 0.2) & (t < 0.35), 700.0, 0.0)
    analogs = np.zeros((1, 6, n))
    analogs[0, 2] = fz
    analogs[0, 4] = -fz * 100.0  # My = -Fz * x_cop (N mm) -> CoP x = +100 mm
    c["parameters"]["ANALOG"]["RATE"]["value"] = [1000.0]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = ["Fx", "Fy", "Fz", "Mx", "My", "Mz"]
    c["data"]["analogs"] = analogs
    c.add_parameter("ANALOG", "UNITS", ["N"] * 3 + ["Nmm"] * 3)
    c.add_parameter("FORCE_PLATFORM", "USED", 1)
    _int_param(c, "FORCE_PLATFORM", "TYPE", [plate_type])
    _int_param(c, "FORCE_PLATFORM", "ZERO", [0, 0])
    _int_param(c, "FORCE_PLATFORM", "CHANNEL", np.arange(1, 7).reshape(6, 1))
    corners = np.array([[500, 500, 0], [0, 500, 0], [0, 0, 0], [500, 0, 0]], float).T.reshape(3, 4, 1)
    c.add_parameter("FORCE_PLATFORM", "CORNERS", corners)
    c.add_parameter("FORCE_PLATFORM", "ORIGIN", np.zeros((3, 1)))
    c.write(str(path))
    return path


# --------------------------------------------------------------------------- TRC, small files


def test_trc_by_hand_gap_units_time(tmp_path):
    rows = [
        (1.50, [100, 200, 300, 400, 500, 600, 700, 800, 900]),
        (1.51, [101, 201, 301, "", "", "", 701, 801, 901]),  # B missing: blank cells
        (1.52, [102, 202, 302, 0, 0, 0, 702, 802, 902]),  # B at exact zero: missing
        (1.53, [103, 203, 303, 403, 503, 603, "", "", ""]),  # C missing (a short row is refused: test_trust_readers)
    ]
    p = tmp_path / "tiny.trc"
    p.write_text(trc_text(["A", "B", "C"], rows))
    tr = load_trial(p)
    assert isinstance(tr, Trial)
    assert tr.name == "tiny"
    assert tr.labels == ("A", "B", "C")
    assert tr.rate == 100.0
    assert tr.markers.shape == (4, 3, 3)
    np.testing.assert_allclose(tr.time, [1.50, 1.51, 1.52, 1.53])
    np.testing.assert_allclose(tr.markers[0], [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]])
    missing = np.isnan(tr.markers).all(axis=-1)
    assert missing.tolist() == [[False] * 3, [False, True, False], [False, True, False], [False, False, True]]
    assert np.isnan(tr.markers).sum() == 3 * missing.sum()  # whole points, never single coordinates
    assert tr.events == {}
    assert load_trial(p, name="other").name == "other"


@pytest.mark.parametrize("units,scale", [("mm", 1e-3), ("cm", 1e-2), ("m", 1.0), ("millimeters", 1e-3), ("M", 1.0)])
def test_trc_units(tmp_path, units, scale):
    p = tmp_path / "u.trc"
    p.write_text(trc_text(["A"], [(0.0, [1.0, 2.0, 3.0]), (0.01, [1.5, 2.5, 3.5])], units=units))
    np.testing.assert_allclose(load_trial(p).markers[1, 0], np.array([1.5, 2.5, 3.5]) * scale)


def test_trc_units_override_and_unknown(tmp_path):
    p = tmp_path / "u.trc"
    p.write_text(trc_text(["A"], [(0.0, [1.0, 2.0, 3.0])], units="furlongs"))
    with pytest.raises(TrialFileError, match=r"(?s)unknown length units 'furlongs'.*units='mm'"):
        load_trial(p)
    np.testing.assert_allclose(load_trial(p, units="cm").markers[0, 0], [0.01, 0.02, 0.03])


def test_trc_without_trailing_tabs_and_space_separated(tmp_path):
    p = tmp_path / "nt.trc"
    p.write_text(trc_text(["A", "B"], [(0.0, [1, 2, 3, 4, 5, 6])], trailing_tab=False))
    np.testing.assert_allclose(load_trial(p).markers[0], [[0.001, 0.002, 0.003], [0.004, 0.005, 0.006]])
    text = trc_text(["A"], [(0.0, [1, 2, 3]), (0.01, [4, 5, 6])]).splitlines()
    text[5:] = ["1 0.00 1 2 3", "2 0.01 4 5 6"]  # data rows separated by spaces
    p.write_text("\n".join(text) + "\n")
    np.testing.assert_allclose(load_trial(p).markers[:, 0, 0], [0.001, 0.004])


def _bad_header_variants():
    good = trc_text(["A", "B"], [(0.0, [1, 2, 3, 4, 5, 6])]).splitlines()

    def edit(i, new):
        lines = list(good)
        lines[i] = new
        return "\n".join(lines) + "\n"

    return {
        "too short": ("PathFileType\t4\n", r"only 1 line"),
        "no PathFileType": (edit(0, "Hello\tworld"), r"PathFileType"),
        "missing DataRate": (edit(1, good[1].replace("DataRate", "Rate", 1)), r"lacks the key 'DataRate'"),
        "rate not a number": (edit(2, good[2].replace("100.00", "fast", 1)), r"not a number"),
        "zero rate": (edit(2, good[2].replace("100.00", "0", 1)), r"not a positive frame rate"),
        "no Frame# line": (edit(3, "Time\tA\t\t\tB"), r"Frame#"),
        "label/xyz mismatch": (edit(4, "\t\tX1\tY1\tZ1"), r"line 5 has 3 coordinate names"),
        "values beyond columns": (edit(6, good[6] + "\t7\t8"), r"values beyond the 8 expected"),
        "text in a cell": (edit(6, good[6].replace("4", "four", 1)), r"line 7: 'four' is not a number"),
    }


@pytest.mark.parametrize("case", list(_bad_header_variants()))
def test_trc_malformed(tmp_path, case):
    text, message = _bad_header_variants()[case]
    p = tmp_path / "bad.trc"
    p.write_text(text)
    with pytest.raises(TrialFileError, match=message):
        load_trial(p)


def test_trc_zero_frames_and_bad_time(tmp_path):
    p = tmp_path / "empty.trc"
    p.write_text(trc_text(["A"], []))
    with pytest.raises(TrialFileError, match="zero frames"):
        load_trial(p)
    p.write_text(trc_text(["A"], [(0.1, [1, 2, 3]), (0.0, [1, 2, 3])]))
    with pytest.raises(TrialFileError, match="does not increase"):
        load_trial(p)
    p.write_text(trc_text(["A"], [(0.0, [1, 2, 3]), (0.01, [1, 2, 3])], n_frames=5))
    with pytest.warns(UserWarning, match="NumFrames says 5"):
        assert load_trial(p).n_frames == 2


def test_trc_in_metres_labelled_mm_is_refused_the_other_way_round(tmp_path):
    # mm written as "m": coordinates of 1500 m are impossible -> error, not silent data
    p = tmp_path / "mm_as_m.trc"
    p.write_text(trc_text(["A", "B", "C"], [(0.0, [1500, 900, 100, 1400, 100, 200, 1000, 50, 300])], units="m"))
    with pytest.raises(TrialFileError, match="units"):
        load_trial(p)


# --------------------------------------------------------------------------- C3D, small files


def test_c3d_round_trip_missing_units_labels(tmp_path):
    rng = np.random.default_rng(0)
    f, m = 6, 4
    pts = 100.0 + 1000.0 * rng.random((f, m, 3))  # mm
    res = np.zeros((f, m))
    res[2, 1] = -1.0  # missing by residual
    pts[4, 2] = 0.0  # missing as an exact zero point
    p = write_c3d(
        tmp_path / "rt.c3d",
        pts,
        ["RASI", "LASI", "RASI", "LKneeAngles"],
        rate=50.0,
        residuals=res,
        first_frame0=9,
        params={("POINT", "ANGLES"): ["LKneeAngles"]},
    )
    with pytest.warns(UserWarning, match="RASI -> RASI_2"):
        tr = load_trial(p)
    assert tr.labels == ("RASI", "LASI", "RASI_2")  # the model output LKneeAngles is not a marker
    assert tr.rate == 50.0
    assert tr.markers.shape == (f, 3, 3)
    np.testing.assert_allclose(tr.time, (9 + np.arange(f)) / 50.0)  # header first frame 10 (1-based)
    expected = pts[:, :3] / 1000.0
    expected[2, 1] = np.nan
    expected[4, 2] = np.nan
    np.testing.assert_allclose(tr.markers, expected, rtol=1e-6)  # C3D stores float32
    assert np.isnan(tr.markers).sum() == 6


def test_c3d_actual_start_field_and_events(tmp_path):
    pts = 500.0 + np.zeros((60, 2, 3))
    pts[..., 2] = np.linspace(100, 1000, 2)
    p = write_c3d(
        tmp_path / "ev.c3d",
        pts,
        ["A", "B"],
        rate=100.0,
        first_frame0=6200,
        params={("TRIAL", "ACTUAL_START_FIELD"): [6201, 0]},
        events=[
            ([1, 2.3], "Right", "Foot Strike"),
            ([1, 2.1], "Right", "Foot Strike"),
            ([1, 2.2], "Left", "Foot Off"),
            ([1, 2.4], "", "LHS"),
        ],
    )
    tr = load_trial(p)
    np.testing.assert_allclose(tr.time[[0, -1]], [62.0, 62.59])
    assert set(tr.events) == {"Right Foot Strike", "Left Foot Off", "Left Foot Strike"}
    np.testing.assert_allclose(tr.events["Right Foot Strike"], [62.1, 62.3])  # 60 * min + s, sorted
    np.testing.assert_allclose(tr.events["Left Foot Off"], [62.2])
    np.testing.assert_allclose(tr.events["Left Foot Strike"], [62.4])


def test_c3d_actual_start_field_wins_over_header(tmp_path):
    p = write_c3d(
        tmp_path / "asf.c3d",
        np.full((5, 1, 3), 300.0),
        ["A"],
        first_frame0=0,
        params={("TRIAL", "ACTUAL_START_FIELD"): [70001 & 0xFFFF, 70001 >> 16]},
    )
    with pytest.warns(UserWarning, match="ACTUAL_START_FIELD says the first frame is 70001"):
        tr = load_trial(p)
    np.testing.assert_allclose(tr.time[0], 70000 / 100.0)


def test_event_key_names():
    assert _event_key(" Right ", " Foot Strike ") == "Right Foot Strike"
    assert _event_key("", "RHS") == "Right Foot Strike"
    assert _event_key("", "L_TO") == "Left Foot Off"
    assert _event_key("", "Event") == "Event"
    assert _event_key("General", "") == "General"


@pytest.mark.parametrize("units,scale", [("mm", 1e-3), ("cm", 1e-2), ("m", 1.0)])
def test_c3d_units(tmp_path, units, scale):
    pts = np.array([[[1.0, 2.0, 3.0], [1.5, 0.5, 1.25]]])
    p = write_c3d(tmp_path / "u.c3d", pts, ["A", "B"], units=units)
    np.testing.assert_allclose(load_trial(p).markers, pts * scale)


def test_c3d_unknown_or_missing_units(tmp_path):
    pts = np.array([[[100.0, 200.0, 300.0]]])
    p = write_c3d(tmp_path / "inch.c3d", pts, ["A"], units="in")
    with pytest.raises(TrialFileError, match="unknown length units 'in'"):
        load_trial(p)
    np.testing.assert_allclose(load_trial(p, units="mm").markers[0, 0], [0.1, 0.2, 0.3])
    p = write_c3d(tmp_path / "none.c3d", pts, ["A"], units=None)
    with pytest.raises(TrialFileError, match=r"(?s)POINT:UNITS.*units='mm'"):
        load_trial(p)


def test_c3d_random_bytes_and_empty(tmp_path):
    p = tmp_path / "random.c3d"
    p.write_bytes(np.random.default_rng(1).bytes(4096))
    with pytest.raises(TrialFileError, match=r"(?s)(cannot read this C3D|not a C3D file).*export it again"):
        load_trial(p)
    p.write_bytes(b"")
    with pytest.raises(TrialFileError, match="not a C3D file"):
        load_trial(p)


def test_c3d_truncated_is_an_error(tmp_path):
    pts = 100.0 + 1000.0 * np.random.default_rng(2).random((400, 10, 3))
    full = write_c3d(tmp_path / "full.c3d", pts, [f"M{k}" for k in range(10)])
    data = full.read_bytes()
    for n in (len(data) // 2, len(data) - 1000, 1000):
        cut = tmp_path / f"cut{n}.c3d"
        cut.write_bytes(data[:n])
        with pytest.raises(
            TrialFileError, match=r"truncated C3D: the (header announces 400 frames|file has 1000 bytes)|cannot read"
        ):
            load_trial(cut)
    assert load_trial(full).n_frames == 400
    # ezc3d itself returns the frames it could read without complaint
    assert ezc3d.c3d(str(tmp_path / f"cut{len(data) // 2}.c3d"))["data"]["points"].shape[2] < 400


def test_c3d_force_plate_units_time_cop(tmp_path):
    p = write_c3d_with_plate(tmp_path / "fp.c3d", first_frame0=99)
    tr = load_trial(p)
    (plate,) = load_force_plates(p)
    assert isinstance(plate, ForcePlate)
    assert plate.name == "FP1" and plate.rate == 1000.0 and plate.vertical_axis == 2
    assert plate.force.shape == (500, 3) and plate.time.shape == (500,)
    assert plate.time[0] == pytest.approx(tr.time[0]) == pytest.approx(0.99)  # same time base as the markers
    np.testing.assert_allclose(plate.force.max(axis=0), [0.0, 0.0, 700.0])
    np.testing.assert_allclose(plate.corners[0], [0.5, 0.5, 0.0])  # metres
    loaded = plate.force[:, 2] > 100
    np.testing.assert_allclose(plate.cop[loaded], np.tile([0.35, 0.25, 0.0], (loaded.sum(), 1)), atol=1e-9)
    assert np.isnan(plate.cop[~loaded]).all()  # no centre of pressure without load
    strikes = detect_heel_strikes(plate)
    np.testing.assert_allclose(strikes, [0.99 + 0.2], atol=0.002)


def test_c3d_unsupported_plate_type(tmp_path):
    p = write_c3d_with_plate(tmp_path / "fp5.c3d", plate_type=5)
    assert load_trial(p).n_frames == 50  # the markers are fine
    with pytest.raises(TrialFileError, match=r"(?s)cannot compute the force plates.*Type 5"):
        load_force_plates(p)


def test_c3d_without_plates(tmp_path):
    p = write_c3d(tmp_path / "nofp.c3d", np.full((3, 1, 3), 10.0), ["A"])
    assert load_force_plates(p) == []


# --------------------------------------------------------------------------- paths and extensions


def test_missing_file_and_bad_extension(tmp_path):
    missing = tmp_path / "nowhere" / "trial.c3d"
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_trial(missing)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_force_plates(missing)
    other = tmp_path / "trial.mat"
    other.write_bytes(b"x")
    with pytest.raises(TrialFileError, match=r"(?s)unsupported file type '.mat'.*\.c3d, \.trc"):
        load_trial(other)
    trc = tmp_path / "t.trc"
    trc.write_text(trc_text(["A"], [(0.0, [1, 2, 3])]))
    with pytest.raises(TrialFileError, match=r"\.c3d, \.mot, \.sto"):
        load_force_plates(trc)
    folder = tmp_path / "folder.c3d"
    folder.mkdir()
    with pytest.raises(TrialFileError, match="is a folder"):
        load_trial(folder)
    upper = tmp_path / "UPPER.TRC"
    upper.write_text(trc_text(["A"], [(0.0, [1, 2, 3])]))
    assert load_trial(upper).labels == ("A",)


# --------------------------------------------------------------------------- MOT and heel strikes


def _mot_text(names, rows, header=("name x", "version=1", "inDegrees=yes")) -> str:
    head = list(header) + [f"nRows={len(rows)}", f"nColumns={len(names)}", "endheader"]
    return "\n".join(head + ["\t".join(names)] + ["\t".join(f"{v:.6f}" for v in r) for r in rows]) + "\n"


def test_mot_force_sets(tmp_path):
    t = np.arange(0, 1.0, 0.01)
    fy = np.where((t > 0.3) & (t < 0.7), 800.0, 0.0)
    names = ["time"] + [f"{pre}ground_force_{k}{a}" for pre in ("", "1_") for k in "vp" for a in "xyz"]
    rows = [[ti, 10.0, f, 0.0, 0.4, 0.0, 0.1, 0.0, f / 2, 0.0, 0.6, 0.0, -0.1] for ti, f in zip(t, fy)]
    p = tmp_path / "grf.mot"
    p.write_text(_mot_text(names, rows))
    right, left = load_force_plates(p)
    assert (right.name, left.name) == ("ground_force", "1_ground_force")
    assert right.rate == pytest.approx(100.0) and right.vertical_axis == 1 and right.corners is None
    np.testing.assert_allclose(right.force[:, 1], fy)
    np.testing.assert_allclose(right.cop[fy > 0], np.tile([0.4, 0.0, 0.1], ((fy > 0).sum(), 1)))
    np.testing.assert_allclose(detect_heel_strikes(right), [0.30 + 20 / 800 * 0.01], atol=1e-9)
    np.testing.assert_allclose(detect_heel_strikes(left, threshold_n=20), [0.30 + 20 / 400 * 0.01], atol=1e-9)


def test_mot_errors(tmp_path):
    p = tmp_path / "bad.mot"
    p.write_text("time\tx\n0\t1\n")
    with pytest.raises(TrialFileError, match="endheader"):
        load_force_plates(p)
    p.write_text(_mot_text(["time", "knee_angle_r"], [[0.0, 1.0], [0.01, 2.0]]))
    with pytest.raises(TrialFileError, match="ground_force_vx"):
        load_force_plates(p)
    names = ["time"] + [f"ground_force_{k}{a}" for k in "vp" for a in "xyz"]
    p.write_text(_mot_text(names, [[0.0, 0, 700, 0, 400, 0, 100], [0.01, 0, 700, 0, 410, 0, 100]]))
    with pytest.raises(TrialFileError, match="millimetres"):
        load_force_plates(p)


def _plate(force_v, rate=1000.0, t0=0.0, axis=2):
    force = np.zeros((len(force_v), 3))
    force[:, axis] = force_v
    return ForcePlate("P", rate, t0 + np.arange(len(force_v)) / rate, force, None, None, axis)


def test_heel_strikes_noise_dropouts_sign():
    t = np.arange(3000) / 1000.0
    f = np.where((t >= 0.5) & (t < 1.1), 700.0, 0.0) + np.where((t >= 1.6) & (t < 2.2), 650.0, 0.0)
    f[300:302] = 40.0  # 2 ms spike: not a contact
    f[800:803] = 0.0  # 3 ms dropout inside a contact: not a new strike
    f[:50] = 300.0  # loaded at the first sample: strike not seen
    for sign in (1.0, -1.0):  # action or reaction force
        strikes = detect_heel_strikes(_plate(sign * f, t0=10.0))
        np.testing.assert_allclose(strikes, [10.5, 11.6], atol=1e-3)
    assert detect_heel_strikes(_plate(np.zeros(100))).size == 0
    assert detect_heel_strikes(_plate(f), threshold_n=1000.0).size == 0


# --------------------------------------------------------------------------- lab axes, synthetic


_BODY = {  # standard frame: X anterior, Y up, Z right (m)
    "RASI": (0.12, 1.00, 0.12),
    "LASI": (0.12, 1.00, -0.12),
    "RPSI": (-0.05, 1.05, 0.05),
    "LPSI": (-0.05, 1.05, -0.05),
    "RTHI": (0.05, 0.75, 0.15),
    "LTHI": (0.05, 0.75, -0.15),
    "RKNE": (0.05, 0.50, 0.10),
    "LKNE": (0.05, 0.50, -0.10),
    "RANK": (0.0, 0.08, 0.10),
    "LANK": (0.0, 0.08, -0.10),
    "RHEE": (-0.05, 0.04, 0.10),
    "LHEE": (-0.05, 0.04, -0.10),
    "RTOE": (0.15, 0.04, 0.10),
    "LTOE": (0.15, 0.04, -0.10),
}


def _body_trial(speed: float, labels=None) -> Trial:
    t = np.arange(200) / 100.0
    base = np.array(list(_BODY.values()))
    shift = np.stack([speed * t + 0.02 * np.sin(2 * np.pi * t), 0.01 * np.sin(4 * np.pi * t), 0 * t], axis=-1)
    markers = base[None] + shift[:, None] + np.array([0.5, 0.0, 0.3])
    return Trial(markers, tuple(labels or _BODY), 100.0, t)


def _proper_axis_rotations():
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            Q = np.zeros((3, 3))
            Q[range(3), perm] = signs
            if np.linalg.det(Q) > 0:
                out.append(Q)
    return out


ROTATIONS = _proper_axis_rotations()


def _in_lab(trial: Trial, Q: np.ndarray) -> Trial:
    return Trial(trial.markers @ Q.T, trial.labels, trial.rate, trial.time, {}, "lab")


def test_there_are_24_proper_axis_rotations():
    assert len(ROTATIONS) == 24


@pytest.mark.parametrize("speed", [1.2, 0.0], ids=["overground", "treadmill"])
def test_axes_recovered_for_every_lab_orientation(speed):
    std = _body_trial(speed)
    for Q in ROTATIONS:
        lab = _in_lab(std, Q)
        guess = detect_axes(lab)
        assert guess.confident, guess.reason
        back, R = to_standard_frame(lab)
        np.testing.assert_allclose(R @ Q, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(back.markers, std.markers, atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_axes_without_labels_overground():
    std = _body_trial(1.2, labels=[f"P{k}" for k in range(len(_BODY))])
    for Q in ROTATIONS:
        guess = detect_axes(_in_lab(std, Q))
        _, R = to_standard_frame(_in_lab(std, Q), guess)
        np.testing.assert_allclose(R @ Q, np.eye(3), atol=1e-12)
        assert guess.confident


def test_axes_uncertain_cloud_warns_or_raises():
    rng = np.random.default_rng(3)
    cloud = Trial(rng.normal(size=(20, 8, 3)), tuple(f"P{k}" for k in range(8)), 100.0)
    guess = detect_axes(cloud)
    assert not guess.confident
    with pytest.warns(UserWarning, match="uncertain"):
        to_standard_frame(cloud)
    with pytest.raises(ValueError, match="uncertain"):
        to_standard_frame(cloud, strict=True)


def test_to_standard_frame_explicit_axes():
    trial = Trial(np.array([[[1.0, 2.0, 3.0]]]), ("A",), 100.0)
    # Z up, walking along -Y: new X = -Y, new Y = Z, new Z = X x Y = -X
    moved, R = to_standard_frame(trial, AxesGuess(2, 1, -1, 1, True, "given"))
    np.testing.assert_allclose(R, [[0, -1, 0], [0, 0, 1], [-1, 0, 0]])
    np.testing.assert_allclose(moved.markers[0, 0], [-2.0, 3.0, -1.0])
    with pytest.raises(ValueError, match="two different axes"):
        to_standard_frame(trial, AxesGuess(1, 1, 1, 1, True, "given"))


# --------------------------------------------------------------------------- real sample data


def _height_check(trial: Trial, vertical: int):
    h = trial.markers[..., vertical]
    assert 0.0 <= np.nanpercentile(h, 1) and np.nanpercentile(h, 99) < 2.0
    assert np.nanmax(h) > 0.8  # pelvis height at least: not millimetres, not a shrunk body


def _assert_standard_body(trial: Trial):
    """In the standard frame pelvis markers are above the feet and right markers right of the left ones."""
    moved, R = to_standard_frame(trial, strict=True)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    labs = [x.upper() for x in moved.labels]

    def find(*names):
        return [i for i, x in enumerate(labs) if x in names]

    r, left = find("RASI", "R.ASIS", "R_IAS", "RASIS"), find("LASI", "L.ASIS", "L_IAS", "LASIS")
    assert r and left
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        z_r, z_l = np.nanmean(moved.markers[:, r, 2]), np.nanmean(moved.markers[:, left, 2])
        y_pelvis = np.nanmean(moved.markers[:, r + left, 1])
        y_all = np.nanmedian(moved.markers[..., 1])
    assert z_r - z_l > 0.15  # pelvis width, right is +Z
    assert y_pelvis > 0.8 and y_pelvis > y_all
    return moved


def test_opensim_trc_static():
    tr = load_trial(data_file("opensim_gait2354_subject01", "subject01_static.trc"))
    assert tr.markers.shape == (300, 49, 3) and tr.rate == 60.0
    assert {"R.Knee.Med", "L.Knee.Lat", "R.Ankle.Med", "V.Sacral", "Top.Head"} <= set(tr.labels)
    _height_check(tr, vertical=1)
    assert np.nanmax(tr.markers[..., 1]) == pytest.approx(1.8, abs=0.1)  # top of the head, Y up, mm -> m
    guess = detect_axes(tr)
    assert guess[:4] == (1, 0, 1, 1) and guess.confident, guess
    _assert_standard_body(tr)


def test_opensim_trc_walk():
    tr = load_trial(data_file("opensim_gait2354_subject01", "subject01_walk1.trc"))
    assert tr.markers.shape == (151, 41, 3) and tr.rate == 60.0
    assert not np.isnan(tr.markers).any()  # no gaps
    np.testing.assert_allclose(tr.time[[0, -1]], [0.0, 2.5])
    _height_check(tr, vertical=1)
    guess = detect_axes(tr)  # treadmill: decided by labels
    assert guess[:4] == (1, 0, 1, 1) and guess.confident, guess
    _assert_standard_body(tr)


def test_opensim_grf_mot():
    right, left = load_force_plates(data_file("opensim_gait2354_subject01", "subject01_walk_grf.mot"))
    assert (right.name, left.name) == ("ground_force", "1_ground_force")
    assert right.rate == pytest.approx(600.0) and right.force.shape == (1501, 3)
    assert right.vertical_axis == left.vertical_axis == 1
    assert 600 < np.nanmax(right.vertical_force) < 1200
    np.testing.assert_allclose(detect_heel_strikes(right), [0.618, 1.853], atol=0.005)
    assert np.nanmax(np.abs(right.cop)) < 2.0  # metres


def test_c3dorg_static_metres():
    p = data_file("c3dorg_ist_static_gait", "Static_Pose.c3d")
    tr = load_trial(p)
    assert tr.markers.shape == (120, 30, 3) and tr.rate == 60.0
    assert {"RMFC", "LMFC", "RMMA", "LMMA", "RASI", "VSAC"} <= set(tr.labels)
    raw = np.transpose(ezc3d.c3d(str(p))["data"]["points"][:3], (2, 1, 0))
    np.testing.assert_allclose(tr.markers, raw)  # already metres: unscaled
    _height_check(tr, vertical=2)
    guess = detect_axes(tr)
    assert guess[:4] == (2, 0, 1, 1) and guess.confident, guess
    _assert_standard_body(tr)


def test_c3dorg_gait_gaps_overground():
    p = data_file("c3dorg_ist_static_gait", "Gait_with_EMG.c3d")
    tr = load_trial(p)
    assert tr.markers.shape == (134, 24, 3) and tr.rate == 60.0
    c = ezc3d.c3d(str(p))
    gone = c["data"]["meta_points"]["residuals"][0].T < 0
    assert np.array_equal(np.isnan(tr.markers).all(axis=-1), gone)
    assert 0.98 <= 1.0 - gone.mean() < 1.0  # 99 % complete: the first frame is empty
    assert np.isnan(tr.markers[0]).all() and not np.isnan(tr.markers[1:]).any()
    _height_check(tr, vertical=2)
    guess = detect_axes(tr)
    assert guess[:4] == (2, 0, 1, 1) and guess.confident and "displacement" in guess.reason, guess
    moved = _assert_standard_body(tr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        x = np.nanmean(moved.markers[..., 0], axis=1)
    assert x[-1] - x[1] > 2.0  # walks 2.4 m along +X
    plates = load_force_plates(p)
    assert len(plates) == 2 and all(fp.vertical_axis == 2 and fp.rate == 1080.0 for fp in plates)


def test_qualisys_mm_events_plates():
    p = data_file("ezc3d_qualisys_isb", "Qualisys.c3d")
    tr = load_trial(p)
    assert tr.markers.shape == (340, 55, 3) and tr.rate == 200.0
    assert {"R_IAS", "L_IPS", "R_FLE", "R_FME", "R_FAL", "R_TAM", "R_FCC", "R_FM1", "R_FM5"} <= set(tr.labels)
    raw = np.transpose(ezc3d.c3d(str(p))["data"]["points"][:3], (2, 1, 0))
    np.testing.assert_allclose(tr.markers, raw / 1000.0)
    assert tr.time[0] == pytest.approx(3.52)  # header frame 705 (1-based) at 200 Hz
    _height_check(tr, vertical=2)
    counts = {k: len(v) for k, v in tr.events.items()}
    assert counts == {"Left Foot Strike": 2, "Right Foot Strike": 2, "Left Foot Off": 1, "Right Foot Off": 2}
    for times in tr.events.values():
        assert np.all((times >= tr.time[0]) & (times <= tr.time[-1]))
    guess = detect_axes(tr)
    assert guess[:4] == (2, 0, 1, 1) and guess.confident, guess
    _assert_standard_body(tr)

    plates = load_force_plates(p)
    assert len(plates) == 2
    strikes = np.concatenate([detect_heel_strikes(fp) for fp in plates])
    events = np.concatenate([tr.events["Left Foot Strike"], tr.events["Right Foot Strike"]])
    for fp in plates:
        assert fp.rate == 2000.0 and fp.vertical_axis == 2 and fp.time[0] == pytest.approx(tr.time[0])
        assert 600 < np.nanmax(fp.vertical_force) < 1200
    assert len(strikes) == 2
    for s in strikes:  # each plate's contact is one of the file's foot-strike events
        assert np.min(np.abs(events - s)) < 0.015


def test_qualisys_truncated_copy(tmp_path):
    data = data_file("ezc3d_qualisys_isb", "Qualisys.c3d").read_bytes()
    cut = tmp_path / "Qualisys_cut.c3d"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(TrialFileError, match=r"truncated C3D: the header announces 340 frames"):
        load_trial(cut)


@pytest.mark.parametrize("name", ["anat_pose_ECH.c3d", "static_lower_body.c3d", "right_hip.c3d", "right_knee.c3d"])
def test_biobuddy_mm(name):
    p = data_file("biobuddy_functional_ECH", name)
    tr = load_trial(p)
    assert tr.rate == 100.0
    raw = np.transpose(ezc3d.c3d(str(p))["data"]["points"][:3], (2, 1, 0))
    np.testing.assert_allclose(tr.markers, raw / 1000.0)  # mm -> m (NaN where ezc3d says missing)
    assert {"RASIS", "LPSIS", "RLFE", "RMFE", "RLM"} <= set(tr.labels)
    labelled = [i for i, x in enumerate(tr.labels) if not x.startswith("U")]
    _height_check(Trial(tr.markers[:, labelled], [tr.labels[i] for i in labelled], tr.rate), vertical=2)
    guess = detect_axes(tr)
    assert (guess.vertical, guess.vertical_sign) == (2, 1) and guess.confident, guess
    _assert_standard_body(tr)
