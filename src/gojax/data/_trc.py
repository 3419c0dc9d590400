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
    try:
        text = path.read_text(encoding="utf-8-sig", errors="strict")
    except UnicodeDecodeError:
        raise TrialFileError(f"{where}not a text file, so not a TRC." + fix) from None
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

    times, rows = [], []
    for lineno, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = _split_row(line)
        extra = [c for c in cells[n_cols:] if c.strip()]
        if extra:
            raise TrialFileError(
                f"{where}line {lineno} has {len(cells)} cells with values beyond the {n_cols} expected "
                f"(Frame#, Time and 3 x {n_markers} coordinates)." + fix
            )
        cells = cells[:n_cols] + [""] * (n_cols - len(cells))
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
