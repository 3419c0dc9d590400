"""OpenSim TRC marker trials (tab-separated text)."""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np

from .._errors import TrialFileError
from ._markers import _missing_to_nan, _unique_labels
from ._trial import Trial
from ._units import _check_plausible, length_scale

__all__: list[str] = []


def _split_row(line: str) -> list[str]:
    """Cells of a TRC line: tab-separated (blank cells kept), or whitespace-separated without tabs."""
    line = line.rstrip("\r\n")
    return line.split("\t") if "\t" in line else line.split()


def _read_text(path: Path, where: str, fix: str) -> str:
    """The file's text: UTF-8 (with or without a byte-order mark), else Latin-1 (labels such as
    ``Genou_Médial`` written by Windows software); TrialFileError for binary content (NUL bytes)."""
    raw = path.read_bytes()
    if b"\x00" in raw[:65536]:
        raise TrialFileError(f"{where}not a text file (it holds NUL bytes), so not a TRC." + fix)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _row_cells(line: str, n_cols: int, header_width: int, n_markers: int, where: str, lineno: int) -> list[str]:
    """The ``n_cols`` cells of a data row, or TrialFileError when they cannot be placed exactly.

    A tab-separated row must have ``n_cols`` cells (Frame#, Time, 3 per marker), plus only
    empty cells after them (trailing tabs). A row of another width than the header's lines is
    accepted only when its last coordinate cell holds a value: a row that ends in a blank
    cell at another width could be a missing sample or a deleted or inserted cell, and gojax
    never pads or shifts cells to guess which. A whitespace-separated row (no tab) must hold
    exactly ``n_cols`` values: its blank cells would have collapsed.
    """
    expected = f"{n_cols} (Frame#, Time and 3 x {n_markers} coordinates, as the header on lines 4-5 names them)"
    never = " gojax does not pad or shift cells: it would put values in the wrong markers."
    if "\t" not in line:
        cells = line.split()
        if len(cells) != n_cols:
            raise TrialFileError(
                f"{where}line {lineno} is separated by spaces and has {len(cells)} values where {expected} are "
                "expected: in a space-separated row, blank cells (missing samples) collapse, so which value "
                "belongs to which marker cannot be told." + never + " Export the file with tabs (blank cells "
                "for missing samples) or write missing samples as NaN."
            )
        return cells
    cells = line.rstrip("\r\n").split("\t")
    if len(cells) < n_cols:
        raise TrialFileError(
            f"{where}line {lineno} has {len(cells)} cells where {expected} are expected: a cell is missing "
            "(deleted, or the row cut short)." + never + " Re-export the file, or repair the row (a blank "
            "cell, between two tabs, for each missing coordinate)."
        )
    extra = [c for c in cells[n_cols:] if c.strip()]
    if extra:
        raise TrialFileError(
            f"{where}line {lineno} has {len(cells)} cells with values beyond the {n_cols} expected "
            f"(Frame#, Time and 3 x {n_markers} coordinates): a cell was inserted, or the header names too few "
            "markers." + never + " Re-export the file, or repair the row."
        )
    if len(cells) != max(header_width, n_cols) and not cells[n_cols - 1].strip():
        raise TrialFileError(
            f"{where}line {lineno} has {len(cells)} cells where the header's lines have {header_width}, and its "
            f"last coordinate (cell {n_cols}) is blank: a missing sample cannot be told from a deleted or "
            "inserted cell." + never + " Re-export the file with the same number of cells on every line."
        )
    return cells[:n_cols]


def _parse_float(cell: str, where: str, lineno: int) -> float:
    cell = cell.strip()
    if not cell or cell.lower() in ("nan", "-nan", "na", "n/a"):
        return math.nan
    try:
        return float(cell)
    except ValueError:
        raise TrialFileError(
            f"{where}line {lineno}: {cell!r} is not a number; the TRC data rows must hold Frame#, Time and "
            "X Y Z per marker (tab separated, blank cells for missing samples)."
        ) from None


def _load_trc(path: Path, name: str, units: str | None) -> Trial:
    """Trial from an OpenSim TRC text file (see :func:`load_trial`)."""
    where = f"{path}: "
    fix = (
        " A TRC file starts with 5 header lines: 'PathFileType...', the keys (DataRate CameraRate NumFrames "
        "NumMarkers Units OrigDataRate OrigDataStartFrame OrigNumFrames), their values, 'Frame# Time "
        "<marker labels>', and 'X1 Y1 Z1 ...'; re-export the file (e.g. with OpenSim or the capture software)."
    )
    text = _read_text(path, where, fix)
    lines = text.splitlines()
    if len(lines) < 5:
        raise TrialFileError(f"{where}only {len(lines)} line(s), a TRC header alone has 5." + fix)
    if not lines[0].strip().lower().startswith("pathfiletype"):
        raise TrialFileError(f"{where}line 1 should start with 'PathFileType', got {lines[0][:40]!r}." + fix)
    keys = [k.strip() for k in _split_row(lines[1]) if k.strip()]
    vals = [v.strip() for v in _split_row(lines[2])]
    vals = vals[: len(keys)] + [""] * (len(keys) - len(vals))
    header = dict(zip(keys, vals))
    for required in ("DataRate", "NumMarkers", "Units"):
        if required not in header:
            raise TrialFileError(f"{where}the header (line 2) lacks the key {required!r}; it has {keys}." + fix)
    try:
        rate = float(header["DataRate"])
        num_markers = int(float(header["NumMarkers"]))
    except ValueError:
        raise TrialFileError(
            f"{where}DataRate {header['DataRate']!r} or NumMarkers {header['NumMarkers']!r} (line 3) is not a number."
            + fix
        ) from None
    if not (math.isfinite(rate) and rate > 0):
        raise TrialFileError(f"{where}DataRate is {rate}, not a positive frame rate." + fix)
    scale = length_scale(units if units is not None else header["Units"], where=where)

    label_cells = _split_row(lines[3])
    if len(label_cells) < 2 or not label_cells[0].strip().lower().startswith("frame"):
        raise TrialFileError(f"{where}line 4 should start with 'Frame#' and 'Time', got {lines[3][:40]!r}." + fix)
    labels = [c.strip() for c in label_cells[2:] if c.strip()]
    xyz_cells = [c.strip() for c in _split_row(lines[4]) if c.strip()]
    if xyz_cells and re.fullmatch(r"(?i)x\d+", xyz_cells[0]) and len(xyz_cells) != 3 * len(labels):
        raise TrialFileError(
            f"{where}line 4 names {len(labels)} markers but line 5 has {len(xyz_cells)} coordinate names "
            f"(expected {3 * len(labels)})." + fix
        )
    if not labels:
        raise TrialFileError(f"{where}line 4 names no markers." + fix)
    if num_markers != len(labels):
        warnings.warn(
            f"{where}NumMarkers says {num_markers} but line 4 names {len(labels)} markers; using the labels.",
            stacklevel=3,
        )
    n_markers = len(labels)
    n_cols = 2 + 3 * n_markers

    header_width = max(len(_split_row(lines[4])), len(label_cells)) if "\t" in lines[4] + lines[3] else n_cols
    times, rows = [], []
    unfinished = len(lines) if not text.endswith(("\n", "\r")) else None  # the line a truncation cut
    for lineno, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        if lineno == unfinished and "\t" in line and (n_cells := len(line.split("\t"))) < header_width:
            raise TrialFileError(
                f"{where}the file ends in the middle of line {lineno} (no end of line, {n_cells} "
                f"cells where the header's lines have {header_width}): a truncated copy? Its last value may be "
                "cut short, so gojax does not read it. Copy or export the file again, or delete the line."
            )
        cells = _row_cells(line, n_cols, header_width, n_markers, where, lineno)
        values = [_parse_float(c, where, lineno) for c in cells]
        times.append(values[1])
        rows.append(values[2:])
    if not rows:
        raise TrialFileError(f"{where}the file has a header but no data rows (zero frames).")
    time = np.asarray(times, dtype=float)
    if not np.all(np.isfinite(time)):
        bad = int(np.flatnonzero(~np.isfinite(time))[0])
        raise TrialFileError(f"{where}data row {bad + 1} has no Time value; every row needs its time in seconds.")
    if np.any(np.diff(time) <= 0):
        raise TrialFileError(f"{where}the Time column does not increase strictly; the rows are out of order.")
    if "NumFrames" in header:
        try:
            declared = int(float(header["NumFrames"]))
        except ValueError:
            declared = None
        if declared is not None and declared != len(rows):
            warnings.warn(
                f"{where}NumFrames says {declared} but the file has {len(rows)} data rows; using the rows.",
                stacklevel=3,
            )
    if len(time) > 2:
        dt = float(np.median(np.diff(time)))
        if abs(dt * rate - 1.0) > 0.05:
            warnings.warn(
                f"{where}DataRate is {rate} Hz but the Time column steps by {dt:.5f} s ({1 / dt:.2f} Hz).",
                stacklevel=3,
            )
    xyz = np.asarray(rows, dtype=float).reshape(len(rows), n_markers, 3)
    markers = _missing_to_nan(xyz) * scale
    _check_plausible(markers, where, header["Units"] if units is None else units)
    return Trial(markers, _unique_labels(labels, where), rate, time, {}, name)
