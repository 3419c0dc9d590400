"""Issue 14, the readers: damaged copies of the shared trials are refused with a message that
names the real cause, or read exactly; never padded, shifted or misnamed. Each test builds
its damaged input from ../shared/data into tmp_path."""

import re
import struct
import warnings

import ezc3d
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gojax as gj
from conftest import shared_data
from gojax import TrialFileError, load_trial


def _walk_lines():
    return shared_data("opensim_gait2354_subject01", "subject01_walk1.trc").read_text().splitlines()


def _col(lines, label, axis=0):
    """0-based cell index of ``label``'s coordinate ``axis`` in a data row."""
    labels = [c for c in lines[3].split("\t")[2:] if c.strip()]
    return 2 + 3 * labels.index(label) + axis


def _write(path, lines, end="\n"):
    path.write_text("\n".join(lines) + end, encoding="utf-8")
    return path


def _edit_rows(lines, rows, edit):
    """A copy of the TRC ``lines`` with ``edit(cells)`` applied to the data rows ``rows`` (0-based)."""
    out = list(lines)
    for r in rows:
        cells = out[6 + r].split("\t")
        out[6 + r] = "\t".join(edit(cells))
    return out


@pytest.fixture(scope="module")
def walk():
    return load_trial(shared_data("opensim_gait2354_subject01", "subject01_walk1.trc"))


# --------------------------------------------------------------------------- TRC: cells


def test_a_cell_deleted_from_every_row_is_refused_not_shifted(tmp_path):
    """The issue's case: one cell of a non-model marker (L.Bicep Y) deleted from every row of
    subject01's walk. The file has a trailing tab, so the row still has 125 cells = 2 + 3 x 41:
    only the blank last cell shows the shift."""
    lines = _walk_lines()
    k = _col(lines, "L.Bicep", 1)
    bad = _write(tmp_path / "deleted.trc", _edit_rows(lines, range(151), lambda c: c[:k] + c[k + 1 :]))
    with pytest.raises(TrialFileError) as e:
        load_trial(bad)
    msg = str(e.value)
    assert "line 7 has 125 cells where the header's lines have 126" in msg
    assert "does not pad or shift" in msg and "units" not in msg  # a removed cell is not a units mismatch


@pytest.mark.parametrize("rows", [[40], [0, 150]])
def test_two_cells_deleted_or_one_inserted_in_some_rows(tmp_path, rows):
    lines = _walk_lines()
    k = _col(lines, "R.Shank.Front", 2)
    bad = _write(tmp_path / "two.trc", _edit_rows(lines, rows, lambda c: c[:k] + c[k + 2 :]))
    with pytest.raises(TrialFileError, match=rf"line {7 + rows[0]} has 124 cells where 125 \(Frame#, Time and 3 x 41"):
        load_trial(bad)
    ins = _write(tmp_path / "ins.trc", _edit_rows(lines, rows, lambda c: c[:k] + ["12.5"] + c[k:]))
    with pytest.raises(TrialFileError, match=rf"line {7 + rows[0]} has 127 cells with values beyond the 125"):
        load_trial(ins)
    blank = _write(tmp_path / "ins_blank.trc", _edit_rows(lines, rows, lambda c: c[:k] + [""] + c[k:]))
    with pytest.raises(TrialFileError, match=rf"line {7 + rows[0]} has 127 cells with values beyond"):
        load_trial(blank)


def test_an_inserted_blank_cell_before_a_blank_last_marker_is_refused(tmp_path):
    """The last marker (Top.Head) blank in a row and an empty cell inserted earlier: the row has
    an extra empty cell at its end, which could pass for a trailing tab; refused."""
    lines = _walk_lines()
    k = _col(lines, "L.Bicep", 0)

    def edit(c):
        c = c[:-4] + ["", "", "", ""]  # Top.Head blank (and the trailing tab)
        return c[:k] + [""] + c[k:]

    bad = _write(tmp_path / "ins.trc", _edit_rows(lines, [10], edit))
    with pytest.raises(TrialFileError, match=r"line 17 has 127 cells where the header's lines have 126"):
        load_trial(bad)


def test_a_short_row_in_a_small_file_is_refused(tmp_path):
    """A row that stops early (its last marker's cells left out) is not padded with blanks."""
    lines = _walk_lines()[:12]
    lines[2] = lines[2].replace("151", "6")
    cut = _edit_rows(lines, [3], lambda c: c[:-7])  # Top.Head's cells and the trailing tab gone
    with pytest.raises(TrialFileError, match=r"line 10 has 119 cells where 125 .* a cell is missing"):
        load_trial(_write(tmp_path / "short.trc", cut))


def test_trailing_tabs_and_no_trailing_tabs_read_the_same(tmp_path, walk):
    """No false alarm: the same walk without trailing tabs, and with a final tab added."""
    lines = _walk_lines()
    no_tab = [line.rstrip("\t") for line in lines]
    np.testing.assert_array_equal(load_trial(_write(tmp_path / "a.trc", no_tab)).markers, walk.markers)
    extra = lines[:6] + [line + "\t" for line in lines[6:]]  # data rows with one more trailing tab
    np.testing.assert_array_equal(load_trial(_write(tmp_path / "b.trc", extra)).markers, walk.markers)


def test_whitespace_separated_rows_with_collapsed_blanks_are_refused(tmp_path, walk):
    """The issue's second case: a space-separated TRC with a marker blank for 30 frames. The full
    rows read exactly; the rows whose blank cells collapsed are refused, naming the first."""
    lines = _walk_lines()
    spaced = lines[:6] + [" ".join(c for c in line.split("\t") if c) for line in lines[6:]]
    np.testing.assert_array_equal(load_trial(_write(tmp_path / "sp.trc", spaced)).markers, walk.markers)
    k = _col(lines, "R.Thigh.Front")
    gap = _edit_rows(lines, range(40, 70), lambda c: c[:k] + ["", "", ""] + c[k + 3 :])
    spaced = gap[:6] + [" ".join(c for c in line.split("\t") if c) for line in gap[6:]]
    with pytest.raises(TrialFileError) as e:
        load_trial(_write(tmp_path / "sp_gap.trc", spaced))
    assert "line 47 is separated by spaces and has 122 values where 125" in str(e.value)
    assert "NaN" in str(e.value)  # the fix: write missing samples as NaN (or use tabs)
    nan = gap[:6] + [" ".join(c or "NaN" for c in line.split("\t")[:125]) for line in gap[6:]]
    got = load_trial(_write(tmp_path / "sp_nan.trc", nan))
    j = walk.labels.index("R.Thigh.Front")
    assert np.isnan(got.markers[40:70, j]).all() and np.array_equal(got.markers[:40], walk.markers[:40])


def test_a_truncated_trc_is_refused_at_its_last_line(tmp_path, walk):
    text = shared_data("opensim_gait2354_subject01", "subject01_walk1.trc").read_text()
    last = text.rstrip("\n").rfind("\n")
    for cut in (last + 40, len(text.rstrip("\n")) - 4):  # inside the last row; inside its last number
        p = tmp_path / "cut.trc"
        p.write_text(text[:cut])
        with pytest.raises(TrialFileError, match=r"ends in the middle of line 157 .* truncated"):
            load_trial(p)
    p.write_text(text[: last + 1])  # cut at a line end: 150 whole rows, and NumFrames says 151
    with pytest.warns(UserWarning, match="NumFrames says 151 but the file has 150"):
        np.testing.assert_array_equal(load_trial(p).markers, walk.markers[:150])


def test_a_latin1_byte_is_read_and_binary_is_not_text(tmp_path, walk):
    data = shared_data("opensim_gait2354_subject01", "subject01_walk1.trc").read_bytes()
    p = tmp_path / "latin1.trc"
    p.write_bytes(data.replace(b"Top.Head", "Tête".encode("latin-1")))
    t = load_trial(p)
    assert t.labels[-1] == "Tête" and np.array_equal(t.markers, walk.markers)
    p.write_bytes(data.replace(b"Top.Head", "Tête".encode()))
    assert load_trial(p).labels[-1] == "Tête"
    c3d = shared_data("c3dorg_ist_static_gait", "Static_Pose.c3d")
    p.write_bytes(c3d.read_bytes())
    with pytest.raises(TrialFileError, match="not a text file"):
        load_trial(p)


# --------------------------------------------------------------------------- units messages


def _set_units(lines, units):
    out = list(lines)
    vals = out[2].split("\t")
    vals[4] = units
    out[2] = "\t".join(vals)
    return out


def test_unknown_and_impossible_units_name_the_option_and_the_argument(tmp_path):
    lines = _walk_lines()
    with pytest.raises(TrialFileError) as e:
        load_trial(_write(tmp_path / "u.trc", _set_units(lines, "inches")))
    assert "--units mm on the command line" in str(e.value) and "load_trial(path, units='mm')" in str(e.value)
    with pytest.raises(TrialFileError) as e:
        load_trial(_write(tmp_path / "m.trc", _set_units(lines, "m")))  # mm values declared as metres
    assert re.search(r"reach \d+ m after converting from 'm'", str(e.value))
    assert "--units mm" in str(e.value) and "units='mm'" in str(e.value)


@pytest.mark.parametrize("declared,factor,fix", [("cm", "10x too large", "--units mm"), ("m", None, None)])
def test_a_static_with_the_wrong_units_is_a_units_problem(tmp_path, declared, factor, fix):
    """subject01's static (mm) declared as cm: the sizes are 9.8x the middle of the plausible
    range, which the old hint (over 10x) called a landmark-label problem."""
    static = shared_data("opensim_gait2354_subject01", "subject01_static.trc")
    lines = static.read_text().splitlines()
    p = _write(tmp_path / "static_cm.trc", _set_units(lines, declared))
    if factor is None:  # mm as metres: the reader refuses the coordinates themselves
        with pytest.raises(TrialFileError, match="--units mm"):
            load_trial(p)
        return
    with pytest.raises(gj.SubjectError) as e:
        gj.calibrate_static(p, "SSS")
    msg = str(e.value)
    assert factor in msg and "mm declared as cm" in msg and fix in msg and "units='mm'" in msg
    assert "landmark" not in msg.lower()


def test_a_c3d_static_in_metres_declared_as_mm_is_a_units_problem(tmp_path):
    c = ezc3d.c3d(str(shared_data("c3dorg_ist_static_gait", "Static_Pose.c3d")))
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    p = tmp_path / "static_mm.c3d"
    c.write(str(p))
    with pytest.raises(gj.SubjectError) as e:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "the markers span only 1.8 mm": metres labelled as mm
            gj.calibrate_static(p, "SSS")
    msg = str(e.value)
    assert "1000x too small" in msg and "m declared as mm" in msg and "--units m " in msg
    assert "landmark" not in msg.lower()


def test_a_trial_in_other_units_than_the_static(tmp_path):
    static = shared_data("opensim_gait2354_subject01", "subject01_static.trc")
    walk = _write(tmp_path / "walk_cm.trc", _set_units(_walk_lines(), "cm"))
    trial = gj.subject.load_standard(walk)[0]
    cal = gj.calibrate_static(static, "SSS", labels=trial.labels)
    tr = cal.prepare(trial)
    with pytest.raises(gj.SubjectError) as e:
        gj.subject.check_trial(cal.model, tr)
    msg = str(e.value)
    assert "units do not match" in msg and "--units" in msg and "load_trial(path, units=" in msg


# --------------------------------------------------------------------------- C3D


@pytest.fixture(scope="module")
def gait_c3d():
    p = shared_data("c3dorg_ist_static_gait", "Gait_with_EMG.c3d")
    return p.read_bytes(), load_trial(p)


@pytest.mark.parametrize("last", [60000, 300, 100])
def test_a_corrupt_last_frame_word_is_not_truncation(tmp_path, gait_c3d, last):
    """The header's last-frame word (bytes 8-9) overwritten: POINT:FRAMES and the file's bytes
    still say 134 frames; all are read, with a warning that names the corrupt word."""
    data, good = gait_c3d
    bad = bytearray(data)
    bad[8:10] = struct.pack("<H", last)
    p = tmp_path / "corrupt.c3d"
    p.write_bytes(bytes(bad))
    with pytest.warns(UserWarning, match=r"corrupt C3D header") as w:
        t = load_trial(p)
    assert "truncat" not in str(w[0].message) or "not a truncated" in str(w[0].message)
    assert str(last) in str(w[0].message)
    assert t.n_frames == 134
    np.testing.assert_array_equal(t.markers, good.markers)


@pytest.mark.parametrize("keep", [0.5, 0.9, -100])
def test_a_truncated_c3d_says_truncated(tmp_path, gait_c3d, keep):
    data, _ = gait_c3d
    n = int(len(data) * keep) if keep > 0 else len(data) + keep
    p = tmp_path / "cut.c3d"
    p.write_bytes(data[:n])
    with pytest.raises(TrialFileError, match=r"truncated C3D: the header announces 134 frames .* ends early"):
        load_trial(p)


@pytest.mark.parametrize("keep", [600, 6767, 16383])
def test_a_c3d_cut_inside_its_parameters_is_refused_before_ezc3d(tmp_path, gait_c3d, keep):
    """Cut inside its parameter section (16384 bytes for this file), a C3D made ezc3d loop
    without end (6767 bytes) or crash the process: gojax refuses it from its own bytes first."""
    data, _ = gait_c3d
    p = tmp_path / "cut.c3d"
    p.write_bytes(data[:keep])
    with pytest.raises(TrialFileError, match=rf"truncated C3D: the file has {keep} bytes.* announce 16384"):
        load_trial(p)


def test_a_file_that_is_not_a_c3d_is_refused_before_ezc3d(tmp_path):
    p = tmp_path / "walk.c3d"
    p.write_bytes(b"Name\tX\tY\tZ\n" * 100)
    with pytest.raises(TrialFileError, match="not a C3D file"):
        load_trial(p)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=st.integers(min_value=600, max_value=376575), last=st.one_of(st.none(), st.integers(0, 65535)))
def test_property_a_cut_or_miscounted_c3d_is_refused_or_read_whole(tmp_path, gait_c3d, n, last):
    """A C3D cut at a random byte, or with a random last-frame word: refused, or every one of
    its 134 frames read exactly (never fewer frames without an error)."""
    data, good = gait_c3d
    bad = bytearray(data[:n] if last is None else data)
    if last is not None:
        bad[8:10] = struct.pack("<H", last)
    p = tmp_path / "damaged.c3d"
    p.write_bytes(bytes(bad))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = load_trial(p)
    except TrialFileError:
        assert last is None  # a miscounted header alone never loses the file
        return
    assert t.n_frames == 134
    np.testing.assert_array_equal(t.markers, good.markers)


# --------------------------------------------------------------------------- property: random TRC damage

_SMALL_ROWS = 12


@pytest.fixture(scope="module")
def small_trc():
    """The first 12 frames of subject01's walk as TRC lines, and their markers (m)."""
    lines = _walk_lines()[: 6 + _SMALL_ROWS]
    lines[2] = re.sub(r"\b151\b", str(_SMALL_ROWS), lines[2])
    return lines


_DAMAGE = st.sampled_from(["delete", "insert_blank", "insert_number", "blank", "text", "number", "merge", "swap"])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    edits=st.lists(
        st.tuples(st.integers(0, _SMALL_ROWS - 1), _DAMAGE, st.integers(0, 124), st.floats(-2000, 2000)),
        min_size=1,
        max_size=4,
        unique_by=lambda e: e[0],  # one damage per row
    ),
    cut=st.one_of(st.none(), st.integers(1, 400)),
)
def test_property_random_trc_damage_is_refused_or_read_exactly(tmp_path, small_trc, edits, cut):
    """Random damage to random cells of a TRC (cells deleted, inserted, blanked, replaced by text
    or numbers, two merged, two swapped; the file cut short): either a TrialFileError, or every
    value read is the value written in that marker's own cells; a marker with a blank cell is
    missing (NaN) as a whole. Never a value from another cell."""
    lines = list(small_trc)
    expect = [line.split("\t") for line in lines[6:]]  # what each row's cells should read as
    if cut is not None:  # a cut is the last row's damage
        edits = [e for e in edits if e[0] != _SMALL_ROWS - 1]
    for row, kind, k, x in edits:
        c = lines[6 + row].split("\t")
        shifted = kind in ("delete", "insert_blank", "insert_number") or (kind == "merge" and k < 124)
        if kind == "delete":
            c = c[:k] + c[k + 1 :]
        elif kind == "insert_blank":
            c = c[:k] + [""] + c[k:]
        elif kind == "insert_number":
            c = c[:k] + [f"{x:.3f}"] + c[k:]
        elif kind == "blank":
            c[k] = ""
        elif kind == "text":
            c[k] = "1.2.3" if k % 2 else "abc"
        elif kind == "number":
            c[k] = f"{x:.6f}"
        elif kind == "merge":  # a tab become a space; merging the last value with the trailing tab is harmless
            c = c[:k] + [c[k] + " " + c[k + 1]] + c[k + 2 :]
        elif kind == "swap" and k >= 2:
            c[k], c[k + 1] = c[k + 1], c[k]  # a value change the reader cannot see: read as written
        expect[row] = None if shifted else c
        lines[6 + row] = "\t".join(c)
    text = "\n".join(lines) + "\n"
    if cut is not None:
        text = text[: len(text) - cut]
    p = tmp_path / "damaged.trc"
    p.write_text(text)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # NumFrames mismatch after a cut at a line end
            t = load_trial(p)
    except TrialFileError:
        return
    n = t.n_frames
    for f in range(n):
        cells = expect[f]
        if cells is None:
            pytest.fail(f"row {f}, whose cells were shifted by {edits}, was read")
        vals = np.array([float(v) if v.strip() else np.nan for v in cells[2:125]]).reshape(41, 3) * 1e-3
        whole = np.isfinite(vals).all(1) & ~(vals == 0).all(1)
        got = t.markers[f]
        assert np.array_equal(np.isnan(got).any(1), ~whole), f"frame {f}: missing markers differ"
        np.testing.assert_array_equal(got[whole], vals[whole])
    if cut is None:
        assert n == _SMALL_ROWS
