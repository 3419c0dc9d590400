"""Reading recorded trials: marker trajectories (C3D, TRC) and ground reaction forces (C3D, MOT).

Everything returned is in SI units on the file's own time base:

* markers in metres, ``NaN`` where a marker is missing (negative C3D residual, blank
  TRC cell, or an exact ``(0, 0, 0)`` point, which motion-capture software writes
  for "not seen");
* time in seconds; for a C3D the first frame is the file's own first frame number
  (``TRIAL:ACTUAL_START_FIELD`` when present, else the header's), so C3D event times
  and force-plate samples line up with the markers without any shift;
* forces in newtons, centres of pressure and plate corners in metres, in the
  laboratory frame of the file.

The laboratory frame is left as recorded (Y up in OpenSim TRC files, Z up in most
C3D files). :func:`detect_axes` guesses the vertical and walking directions and
:func:`to_standard_frame` rotates a trial into the package's frame: X anterior
(walking direction), Y up, Z to the right.

Problems with a file raise :class:`TrialFileError` (a ``ValueError``) with a message
that names the file, the problem and a fix; a missing file raises
``FileNotFoundError``. Nothing is guessed silently: a truncated C3D, a TRC whose
header cannot be read or unknown length units are errors, not warnings.
"""

from __future__ import annotations

import math
import re
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._trial import Trial
from .._errors import TrialFileError

__all__ = [
    "AxesGuess",
    "ForcePlate",
    "FORCE_EXTENSIONS",
    "TRIAL_EXTENSIONS",
    "TrialFileError",
    "detect_axes",
    "detect_heel_strikes",
    "length_scale",
    "load_force_plates",
    "load_trial",
    "to_standard_frame",
]

#: File extensions :func:`load_trial` reads (case-insensitive).
TRIAL_EXTENSIONS = (".c3d", ".trc")
#: File extensions :func:`load_force_plates` reads (case-insensitive).
FORCE_EXTENSIONS = (".c3d", ".mot", ".sto")

#: Centres of pressure are set to NaN where the vertical force is below this (N): they are meaningless there.
COP_MIN_FORCE_N = 10.0

_LENGTH_UNITS = {
    "m": 1.0,
    "meter": 1.0,
    "meters": 1.0,
    "metre": 1.0,
    "metres": 1.0,
    "cm": 1e-2,
    "centimeter": 1e-2,
    "centimeters": 1e-2,
    "centimetre": 1e-2,
    "centimetres": 1e-2,
    "mm": 1e-3,
    "millimeter": 1e-3,
    "millimeters": 1e-3,
    "millimetre": 1e-3,
    "millimetres": 1e-3,
}

_FORCE_UNITS = {"n": 1.0, "newton": 1.0, "newtons": 1.0, "kn": 1e3}

# Markers farther than this from the origin after conversion (m) mean the units are wrong.
_MAX_PLAUSIBLE_M = 100.0


# --------------------------------------------------------------------------- public data types


@dataclass(frozen=True)
class ForcePlate:
    """Ground reaction force of one force plate (or one force set of an OpenSim ``.mot`` file).

    Attributes:
        name: ``"FP1"``, ``"FP2"``... for a C3D; the column prefix for a ``.mot``
            (e.g. ``"ground_force"`` and ``"1_ground_force"``).
        rate: sampling rate in Hz.
        time: ``[N]`` seconds, on the same time base as the markers of the same file.
        force: ``[N, 3]`` newtons in the laboratory frame, as stored (ezc3d for a C3D:
            the reaction on the subject, vertical component positive under load in the
            sample files; no sign is changed here).
        cop: ``[N, 3]`` centre of pressure in metres in the laboratory frame, NaN where the
            vertical force is below :data:`COP_MIN_FORCE_N`; ``None`` when the file has none.
        corners: ``[4, 3]`` plate corners in metres in the laboratory frame, or ``None``.
        vertical_axis: index (0, 1, 2) of the laboratory axis normal to the plate (from the
            corners) or, without corners, the axis carrying the largest force.
    """

    name: str
    rate: float
    time: np.ndarray
    force: np.ndarray
    cop: np.ndarray | None
    corners: np.ndarray | None
    vertical_axis: int

    @property
    def vertical_force(self) -> np.ndarray:
        """``[N]`` force along :attr:`vertical_axis`, signed so that load is positive (N)."""
        fv = np.asarray(self.force[:, self.vertical_axis], dtype=float)
        return fv * _load_sign(fv)


class AxesGuess(NamedTuple):
    """The laboratory axes of a trial, as guessed by :func:`detect_axes`.

    ``vertical, forward, forward_sign = guess[:3]``.

    Attributes:
        vertical: index of the lab axis closest to the vertical.
        forward: index of the horizontal lab axis closest to the walking (anterior) direction.
        forward_sign: +1 or -1, the sign of the walking direction along ``forward``.
        vertical_sign: +1 when "up" is the positive direction of ``vertical``.
        confident: False when the cues were weak or disagreed (check the result by eye).
        reason: which cues decided, for reports.
    """

    vertical: int
    forward: int
    forward_sign: int
    vertical_sign: int
    confident: bool
    reason: str


# --------------------------------------------------------------------------- small helpers


def length_scale(units: str, *, where: str = "") -> float:
    """Metres per unit for ``"mm"``, ``"cm"`` or ``"m"`` (and spelled-out forms); TrialFileError otherwise."""
    key = str(units).strip().lower()
    if key not in _LENGTH_UNITS:
        raise TrialFileError(
            f"{where}unknown length units {units!r}: gojax reads mm, cm or m. "
            "Pass the right one with load_trial(path, units='mm') (or 'cm', 'm'), or fix the file's units."
        )
    return _LENGTH_UNITS[key]


def _check_path(path, extensions: tuple[str, ...], what: str) -> Path:
    """The path as a Path, FileNotFoundError if absent, TrialFileError for an unsupported extension."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{what} file not found: {p} (absolute: {p.absolute()})")
    if p.is_dir():
        raise TrialFileError(f"{p} is a folder; give the path of a {what} file ({', '.join(extensions)})")
    if p.suffix.lower() not in extensions:
        raise TrialFileError(
            f"{p}: unsupported file type {p.suffix or '(no extension)'!r} for a {what}; "
            f"supported: {', '.join(extensions)}. Export the trial in one of these formats."
        )
    return p


def _missing_to_nan(markers: np.ndarray) -> np.ndarray:
    """NaN for non-finite coordinates and for exact (0, 0, 0) points (the usual "not seen")."""
    out = np.array(markers, dtype=float)
    bad = ~np.all(np.isfinite(out), axis=-1) | np.all(out == 0.0, axis=-1)
    out[bad] = np.nan
    return out


def _check_plausible(markers_m: np.ndarray, where: str, units: str) -> None:
    """TrialFileError when converted coordinates are far too large; a warning when far too small."""
    finite = markers_m[np.isfinite(markers_m)]
    if finite.size == 0:
        return
    big = float(np.max(np.abs(finite)))
    if big > _MAX_PLAUSIBLE_M:
        raise TrialFileError(
            f"{where}marker coordinates reach {big:.0f} m after converting from {units!r}: the file's units "
            "are wrong (millimetres labelled as metres?). Pass the right ones with load_trial(path, units='mm')."
        )
    if markers_m.shape[1] >= 3:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            extent = np.nanmax(markers_m, axis=1) - np.nanmin(markers_m, axis=1)  # [F, 3]
            typical = np.nanmedian(np.nanmax(extent, axis=1))
        if np.isfinite(typical) and typical < 0.01:
            warnings.warn(
                f"{where}the markers span only {typical * 1000:.1f} mm within a frame after converting from "
                f"{units!r}: are these metres labelled as millimetres? Pass units='m' if so.",
                stacklevel=3,
            )


def _unique_labels(labels: list[str], where: str) -> tuple[str, ...]:
    """Stripped labels, empty ones named ``point_<k>``, duplicates suffixed ``_2``, ``_3``... (with a warning)."""
    out: list[str] = []
    seen: set[str] = set()
    renamed = []
    stripped = [str(x).strip() for x in labels]
    taken = set(stripped)
    for k, lab in enumerate(stripped):
        if not lab:
            lab = f"point_{k + 1}"
            renamed.append((f"(empty #{k + 1})", lab))
        if lab in seen:
            n = 2
            while f"{lab}_{n}" in seen or f"{lab}_{n}" in taken:
                n += 1
            renamed.append((lab, f"{lab}_{n}"))
            lab = f"{lab}_{n}"
        seen.add(lab)
        out.append(lab)
    if renamed:
        warnings.warn(
            f"{where}empty or duplicated marker labels renamed: "
            + ", ".join(f"{a} -> {b}" for a, b in renamed)
            + ". Fix the labels in the capture software to silence this.",
            stacklevel=3,
        )
    return tuple(out)


# --------------------------------------------------------------------------- C3D


def _read_c3d(path: Path, *, forceplates: bool = False):
    """``ezc3d.c3d`` of the file; TrialFileError (with ezc3d's reason) when it cannot be read."""
    import ezc3d

    try:
        return ezc3d.c3d(str(path), extract_forceplat_data=forceplates)
    except Exception as exc:  # ezc3d raises OSError, RuntimeError, ValueError... depending on the damage
        raise TrialFileError(
            f"{path}: cannot read this C3D file ({type(exc).__name__}: {exc}). It is corrupt, truncated or not "
            "a C3D; export it again from the capture software (or check it opens in Mokka or ezc3d)."
        ) from exc


def _c3d_header_frames(path: Path) -> int | None:
    """Number of frames the C3D header announces, read from the file's own bytes (None if unreadable).

    ezc3d rewrites its header copy and POINT:FRAMES to the frames it managed to read, so a
    truncated file cannot be recognised from them. The header's words 4 and 5 hold the first
    and last frame numbers; the processor type (byte 4 of the parameter section) gives the
    byte order (86 = MIPS, big-endian).
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(512)
            param_block = head[0]
            fh.seek(max(param_block - 1, 0) * 512)
            param_head = fh.read(4)
        order = ">" if len(param_head) == 4 and param_head[3] == 86 else "<"
        first, last = struct.unpack(order + "HH", head[6:10])
    except (OSError, IndexError, struct.error):
        return None
    return last - first + 1 if last >= first else None


def _param(c3d, group: str, name: str, default=None):
    """Value of parameter ``group:name`` of an ezc3d object, or ``default``."""
    params = c3d["parameters"]
    if group in params and name in params[group]:
        return params[group][name]["value"]
    return default


def _c3d_labels(c3d, n_points: int) -> list[str]:
    """POINT:LABELS then LABELS2, LABELS3... (files with more than 255 points), ``n_points`` of them."""
    labels = list(_param(c3d, "POINT", "LABELS", []) or [])
    k = 2
    while (more := _param(c3d, "POINT", f"LABELS{k}")) is not None:
        labels.extend(list(more))
        k += 1
    if len(labels) < n_points:
        labels.extend([""] * (n_points - len(labels)))
    return labels[:n_points]


def _c3d_non_markers(c3d) -> set[str]:
    """Labels of points that are model outputs (angles, forces, moments, powers...), not markers."""
    out: set[str] = set()
    for name in ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS"):
        vals = _param(c3d, "POINT", name)
        if vals is not None and not isinstance(vals, np.ndarray):
            out.update(str(v).strip() for v in vals if str(v).strip())
    return out


def _c3d_first_frame(c3d, where: str) -> int:
    """The file's first frame number, 1-based (TRIAL:ACTUAL_START_FIELD when present, else the header)."""
    header_first = int(c3d["header"]["points"]["first_frame"]) + 1  # ezc3d reports it 0-based
    asf = _param(c3d, "TRIAL", "ACTUAL_START_FIELD")
    if asf is None or np.size(asf) == 0:
        return header_first
    words = [int(round(float(w))) & 0xFFFF for w in np.ravel(asf)[:2]]  # two 16-bit words, low first
    first = words[0] + (words[1] << 16 if len(words) > 1 else 0)
    if first < 1:
        return header_first
    if first != header_first and header_first <= 65535:
        warnings.warn(
            f"{where}TRIAL:ACTUAL_START_FIELD says the first frame is {first} but the header says "
            f"{header_first}; using ACTUAL_START_FIELD.",
            stacklevel=3,
        )
    return first


def _event_key(context: str, label: str) -> str:
    """``"Right Foot Strike"`` from context and label; ``LHS``/``RTO``-style labels without context are spelled out."""
    context, label = context.strip(), label.strip()
    if context:
        return f"{context} {label}" if label else context
    m = re.fullmatch(r"(?i)(L|R|Left|Right)[ _.-]?(HS|FS|IC|TO|FO)", label)
    if m:
        side = "Left" if m.group(1).upper().startswith("L") else "Right"
        kind = "Foot Strike" if m.group(2).upper() in ("HS", "FS", "IC") else "Foot Off"
        return f"{side} {kind}"
    return label or "Event"


def _c3d_events(c3d, where: str) -> dict[str, np.ndarray]:
    """EVENT group -> ``{"Right Foot Strike": sorted seconds, ...}`` (TIMES is [2, n]: minutes, seconds)."""
    labels = _param(c3d, "EVENT", "LABELS")
    times = _param(c3d, "EVENT", "TIMES")
    if labels is None or times is None:
        return {}
    labels = [str(x) for x in labels]
    used = _param(c3d, "EVENT", "USED")
    n = int(np.ravel(used)[0]) if used is not None and np.size(used) else len(labels)
    times = np.asarray(times, dtype=float)
    if times.ndim == 1 and times.size == 2 * n:
        times = times.reshape(n, 2).T
    if times.ndim != 2 or times.shape[0] != 2 or times.shape[1] < n or len(labels) < n:
        raise TrialFileError(
            f"{where}the EVENT group is inconsistent (USED={n}, {len(labels)} labels, TIMES of shape "
            f"{times.shape}, expected [2, {n}]); fix or delete the events in the capture software."
        )
    contexts = [str(x) for x in (_param(c3d, "EVENT", "CONTEXTS") or [])]
    contexts += [""] * (n - len(contexts))
    seconds = 60.0 * times[0, :n] + times[1, :n]
    events: dict[str, list[float]] = {}
    for ctx, lab, t in zip(contexts[:n], labels[:n], seconds):
        events.setdefault(_event_key(ctx, lab), []).append(float(t))
    return {k: np.sort(np.asarray(v)) for k, v in events.items()}


def _load_c3d(path: Path, name: str, units: str | None) -> Trial:
    """Trial from a C3D file (see :func:`load_trial`)."""
    where = f"{path}: "
    c3d = _read_c3d(path)
    points = np.asarray(c3d["data"]["points"], dtype=float)  # [4, M, F]
    if points.ndim != 3 or points.shape[0] < 3:
        raise TrialFileError(f"{where}unexpected point data of shape {points.shape} from ezc3d")
    n_markers, n_frames = points.shape[1], points.shape[2]
    hdr = c3d["header"]["points"]
    expected = _c3d_header_frames(path)
    if n_frames == 0:
        raise TrialFileError(f"{where}the file holds no frames of marker data; record or export the trial again.")
    if expected is not None and n_frames < expected:
        raise TrialFileError(
            f"{where}truncated C3D: the header announces {expected} frames but only {n_frames} could be read. "
            "Copy or export the file again."
        )
    if n_markers == 0:
        raise TrialFileError(f"{where}the file holds no marker trajectories (POINT:USED is 0).")
    rate = float(np.ravel(_param(c3d, "POINT", "RATE", [hdr["frame_rate"]]))[0])
    if not (math.isfinite(rate) and rate > 0):
        rate = float(hdr["frame_rate"])
    if not (math.isfinite(rate) and rate > 0):
        raise TrialFileError(f"{where}POINT:RATE is {rate}, not a positive frame rate; fix the file's rate.")
    if units is None:
        file_units = _param(c3d, "POINT", "UNITS")
        if not file_units or not str(file_units[0]).strip():
            raise TrialFileError(
                f"{where}the file does not say its length units (POINT:UNITS is missing or empty); "
                "pass them with load_trial(path, units='mm') (or 'cm', 'm')."
            )
        units = str(file_units[0]).strip()
    scale = length_scale(units, where=where)

    xyz = np.transpose(points[:3], (2, 1, 0))  # [F, M, 3]
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=float)
    if residuals.size == n_frames * n_markers:
        xyz = xyz.copy()
        xyz[residuals.reshape(n_markers, n_frames).T < 0] = np.nan
    markers = _missing_to_nan(xyz) * scale
    _check_plausible(markers, where, units)

    labels = [s.strip() for s in _c3d_labels(c3d, n_markers)]
    skip = _c3d_non_markers(c3d)
    keep = [i for i, lab in enumerate(labels) if lab not in skip or not lab]
    if not keep:
        raise TrialFileError(f"{where}every point is a model output (angles, forces...): there are no markers.")
    markers = markers[:, keep]
    labels_t = _unique_labels([labels[i] for i in keep], where)

    first = _c3d_first_frame(c3d, where)
    time = (first - 1 + np.arange(n_frames)) / rate
    events = _c3d_events(c3d, where)
    outside = sum(int(np.sum((v < time[0] - 0.5 / rate) | (v > time[-1] + 0.5 / rate))) for v in events.values())
    if outside:
        warnings.warn(
            f"{where}{outside} event(s) lie outside the trial's time span {time[0]:.3f}-{time[-1]:.3f} s "
            "(events of the untrimmed capture?).",
            stacklevel=3,
        )
    return Trial(markers, labels_t, rate, time, events, name)


# --------------------------------------------------------------------------- TRC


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


# --------------------------------------------------------------------------- public loaders


def load_trial(path, *, name: str | None = None, units: str | None = None) -> Trial:
    """Marker trajectories of a C3D or TRC file, in metres, on the file's own time base.

    Args:
        path: a ``.c3d`` (read with ezc3d) or ``.trc`` (OpenSim text) file.
        name: the trial's name for reports (default: the file name without extension).
        units: override the file's length units (``"mm"``, ``"cm"`` or ``"m"``), for files
            that state them wrongly or not at all.

    Returns:
        A :class:`~gojax.trial.Trial`: markers ``[F, M, 3]`` in metres in the file's lab frame
        (NaN where missing: negative C3D residual, blank TRC cell or exact zero point), labels
        stripped of whitespace (duplicates made unique with a warning), the rate in Hz, time
        in seconds (C3D: ``(first_frame - 1 + k) / rate``; TRC: the Time column) and, for a
        C3D, the events of its EVENT group keyed ``"<context> <label>"`` (e.g.
        ``"Right Foot Strike"``; Qualisys-style ``LHS``/``RTO`` labels without context become
        ``"Left Foot Strike"``/``"Right Foot Off"``), as sorted arrays of seconds on the same
        time base. C3D points listed as model outputs (POINT:ANGLES, FORCES, MOMENTS,
        POWERS, SCALARS, REACTIONS) are not markers and are left out.

    Raises:
        FileNotFoundError: no file at ``path``.
        TrialFileError: unsupported extension, corrupt or truncated C3D, malformed TRC,
            unknown units, no frames or no markers.
    """
    p = _check_path(path, TRIAL_EXTENSIONS, "marker trial")
    name = p.stem if name is None else str(name)
    if p.suffix.lower() == ".c3d":
        return _load_c3d(p, name, units)
    return _load_trc(p, name, units)


def _plate_vertical_axis(corners: np.ndarray | None, force: np.ndarray) -> int:
    """Axis normal to the plate (from its corners), else the axis with the largest total |force|."""
    if corners is not None and np.all(np.isfinite(corners)):
        normal = np.cross(corners[0] - corners[1], corners[0] - corners[3])
        if np.linalg.norm(normal) > 0:
            return int(np.argmax(np.abs(normal)))
    return int(np.argmax(np.nansum(np.abs(force), axis=0)))


def _mask_cop(cop: np.ndarray, force: np.ndarray, vertical: int) -> np.ndarray:
    cop = np.array(cop, dtype=float)
    cop[~(np.abs(force[:, vertical]) >= COP_MIN_FORCE_N)] = np.nan
    return cop


def _c3d_force_plates(path: Path) -> list[ForcePlate]:
    where = f"{path}: "
    c3d = _read_c3d(path)
    used = _param(c3d, "FORCE_PLATFORM", "USED")
    if used is None or np.size(used) == 0 or int(np.ravel(used)[0]) == 0:
        return []
    try:
        c3d = _read_c3d(path, forceplates=True)
    except TrialFileError as exc:
        raise TrialFileError(
            f"{where}the markers can be read but ezc3d cannot compute the force plates "
            f"({exc.__cause__}): the plate type is unsupported or the FORCE_PLATFORM group is malformed. "
            "Export the forces to an OpenSim .mot file, or read the analog channels yourself."
        ) from exc.__cause__
    first = _c3d_first_frame(c3d, where)
    point_rate = float(np.ravel(_param(c3d, "POINT", "RATE", [c3d["header"]["points"]["frame_rate"]]))[0])
    rate = float(c3d["header"]["analogs"]["frame_rate"])
    if not (math.isfinite(rate) and rate > 0):
        raise TrialFileError(f"{where}the analog rate is {rate}: the force-plate signals cannot be timed.")
    t0 = (first - 1) / point_rate
    plates = []
    for k, pf in enumerate(c3d["data"]["platform"]):
        f_unit = str(pf["unit_force"]).strip()
        if f_unit.lower() not in _FORCE_UNITS:
            raise TrialFileError(f"{where}force plate {k + 1} has force units {f_unit!r}; gojax reads N or kN.")
        fscale = _FORCE_UNITS[f_unit.lower()]
        lscale = length_scale(pf["unit_position"], where=f"{where}force plate {k + 1}: ")
        force = np.asarray(pf["force"], dtype=float).T * fscale
        cop = np.asarray(pf["center_of_pressure"], dtype=float).T * lscale
        corners = np.asarray(pf["corners"], dtype=float).T * lscale
        vertical = _plate_vertical_axis(corners, force)
        time = t0 + np.arange(force.shape[0]) / rate
        plates.append(ForcePlate(f"FP{k + 1}", rate, time, force, _mask_cop(cop, force, vertical), corners, vertical))
    return plates


def _read_mot_table(path: Path) -> tuple[list[str], np.ndarray]:
    """Column names and ``[rows, columns]`` values of an OpenSim .mot/.sto file."""
    where = f"{path}: "
    lines = path.read_text(errors="replace").splitlines()
    try:
        end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    except StopIteration:
        raise TrialFileError(
            f"{where}no 'endheader' line: not an OpenSim .mot/.sto file. Such a file has header lines, "
            "'endheader', a line of column names (time first) and the data rows."
        ) from None
    names_idx = next((i for i in range(end + 1, len(lines)) if lines[i].strip()), None)
    if names_idx is None:
        raise TrialFileError(f"{where}no column names after 'endheader'.")
    names = lines[names_idx].split()
    rows = []
    for lineno, ln in enumerate(lines[names_idx + 1 :], start=names_idx + 2):
        if not ln.strip():
            continue
        cells = ln.split()
        if len(cells) != len(names):
            raise TrialFileError(f"{where}line {lineno} has {len(cells)} values for {len(names)} columns.")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise TrialFileError(f"{where}line {lineno} holds a value that is not a number.") from None
    if not rows:
        raise TrialFileError(f"{where}no data rows (zero samples).")
    return names, np.asarray(rows, dtype=float)


def _mot_force_plates(path: Path) -> list[ForcePlate]:
    """Force sets ``<pre>force_v{x,y,z}`` (+ ``<pre>force_p{x,y,z}`` centre of pressure) of a .mot file."""
    where = f"{path}: "
    names, data = _read_mot_table(path)
    lower = [n.lower() for n in names]
    if "time" not in lower:
        raise TrialFileError(f"{where}no 'time' column; the first column of a .mot file is the time in seconds.")
    time = data[:, lower.index("time")]
    if len(time) > 1 and np.any(np.diff(time) <= 0):
        raise TrialFileError(f"{where}the time column does not increase strictly.")
    rate = (len(time) - 1) / (time[-1] - time[0]) if len(time) > 1 else math.nan
    col = {n: i for i, n in enumerate(names)}
    plates = []
    for n in names:
        m = re.fullmatch(r"(?P<pre>.*)force_(?P<mid>(?:[A-Za-z0-9]+_)?)vx", n)
        if not m:
            continue
        pre, mid = m.group("pre"), m.group("mid")
        fcols = [f"{pre}force_{mid}v{a}" for a in "xyz"]
        if not all(c in col for c in fcols):
            continue
        force = data[:, [col[c] for c in fcols]]
        pcols = [f"{pre}force_{mid}p{a}" for a in "xyz"]
        cop = data[:, [col[c] for c in pcols]] if all(c in col for c in pcols) else None
        vertical = _plate_vertical_axis(None, force)
        if cop is not None:
            loaded = np.abs(force[:, vertical]) >= COP_MIN_FORCE_N
            if np.any(loaded) and np.nanmax(np.abs(cop[loaded])) > 20.0:
                raise TrialFileError(
                    f"{where}the centre of pressure {pcols[0]}... reaches {np.nanmax(np.abs(cop[loaded])):.0f}: "
                    "OpenSim files are in metres and this looks like millimetres; convert the file to metres."
                )
            cop = _mask_cop(cop, force, vertical)
        plates.append(ForcePlate(f"{pre}force{('_' + mid.rstrip('_')) if mid else ''}", rate, time.copy(),
                                 force, cop, None, vertical))
    if not plates:
        raise TrialFileError(
            f"{where}no force columns: expected OpenSim names like ground_force_vx, ground_force_vy, "
            f"ground_force_vz (and ground_force_px... for the centre of pressure); the file has {names[:8]}..."
        )
    if not (math.isfinite(rate) and rate > 0):
        raise TrialFileError(f"{where}a single sample: the rate cannot be known.")
    return plates


def load_force_plates(path) -> list[ForcePlate]:
    """Ground reaction forces of a C3D (FORCE_PLATFORM group, via ezc3d) or an OpenSim ``.mot``/``.sto`` file.

    A C3D without force plates gives ``[]``. The plates' time is on the same base as
    :func:`load_trial`'s for the same C3D (first analog sample at the first marker frame).
    A ``.mot`` file gives one plate per force set ``<prefix>force_v{x,y,z}`` (OpenSim's
    ``ground_force_vx``... and ``1_ground_force_vx``...), in newtons and metres (OpenSim
    files are SI), on the file's time column, without corners.

    Raises:
        FileNotFoundError: no file at ``path``.
        TrialFileError: unsupported extension, unreadable file, unsupported plate type or units.
    """
    p = _check_path(path, FORCE_EXTENSIONS, "force")
    if p.suffix.lower() == ".c3d":
        return _c3d_force_plates(p)
    return _mot_force_plates(p)


def _load_sign(fv: np.ndarray) -> float:
    """+1 if the signal's load is positive (its largest excursion is positive), else -1."""
    finite = fv[np.isfinite(fv)]
    if finite.size == 0:
        return 1.0
    return 1.0 if finite.max() >= -finite.min() else -1.0


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the True runs of a boolean array (stop exclusive)."""
    padded = np.concatenate([[False], mask, [False]])
    d = np.diff(padded.astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def detect_heel_strikes(
    plate: ForcePlate, threshold_n: float = 20.0, *, min_contact_s: float = 0.05, min_gap_s: float = 0.05
) -> np.ndarray:
    """Times (s) at which the vertical force rises through ``threshold_n`` newtons: foot contacts.

    The vertical force is :attr:`ForcePlate.vertical_force` (signed so that load is
    positive). Contacts shorter than ``min_contact_s`` and unloaded gaps shorter than
    ``min_gap_s`` are noise and are ignored. A plate already loaded at its first sample
    gives no contact there (the strike was not seen). Times are interpolated linearly
    between the two samples that straddle the threshold, on the plate's time base.
    """
    fv = np.nan_to_num(plate.vertical_force, nan=-np.inf)
    time = np.asarray(plate.time, dtype=float)
    loaded = fv > threshold_n
    dt = 1.0 / plate.rate
    # Fill short unloaded gaps inside a contact, then drop short contacts.
    runs = _runs(loaded)
    for (_, stop), (start, _) in zip(runs[:-1], runs[1:]):
        if (start - stop) * dt < min_gap_s:
            loaded[stop:start] = True
    for start, stop in _runs(loaded):
        if (stop - start) * dt < min_contact_s:
            loaded[start:stop] = False
    starts = [s for s, _ in _runs(loaded) if s > 0]
    out = []
    for i in starts:
        f0, f1 = fv[i - 1], fv[i]
        frac = 1.0 if not np.isfinite(f0) or f1 == f0 else float(np.clip((threshold_n - f0) / (f1 - f0), 0.0, 1.0))
        out.append(time[i - 1] + frac * (time[i] - time[i - 1]))
    return np.asarray(out, dtype=float)


# --------------------------------------------------------------------------- lab axes

_SIDE = re.compile(r"(?i)^(right|left|r|l)(?:[._\- ]+)?(.+)$")
_UNLABELLED = re.compile(r"(?i)^(u\d+|\*\d+|unlab\w*|unnamed\w*|point_\d+|m\d{3})$")


def _core(label: str) -> tuple[str | None, str]:
    """(``"R"``/``"L"``/None, label without its side prefix), upper case."""
    m = _SIDE.match(label.strip())
    if m:
        return m.group(1)[0].upper(), m.group(2).upper()
    return None, label.strip().upper()


def _is_asis(core: str) -> bool:
    return core in ("ASIS", "ASI", "IAS", "SIAS")


def _is_posterior_pelvis(side: str | None, core: str) -> bool:
    if core in ("PSIS", "PSI", "IPS", "SIPS"):
        return True
    full = core if side is None else side + core
    return bool(re.fullmatch(r"V?[._]?SAC(R|RAL|RUM)?|MPSIS|S2", full))


def _is_heel(core: str) -> bool:
    return bool(re.search(r"HEE|HEEL|CAL|FCC", core))


def _is_toe(core: str) -> bool:
    return bool(re.search(r"TOE|MIDFOOT|^(FM|MT|MET|MH|MFH|PM|FMH|M)\d", core))


def _label_groups(labels: tuple[str, ...]) -> dict[str, list[int]]:
    """Indices of anterior/posterior pelvis, heel, toe and right/left pairs found by label."""
    groups: dict[str, list[int]] = {"asis": [], "post": [], "heel": [], "toe": [], "right": [], "left": []}
    parsed = [_core(lab) for lab in labels]
    for i, (side, core) in enumerate(parsed):
        if _is_asis(core):
            groups["asis"].append(i)
        elif _is_posterior_pelvis(side, core):
            groups["post"].append(i)
        elif _is_heel(core):
            groups["heel"].append(i)
        elif _is_toe(core):
            groups["toe"].append(i)
    by_core = {}
    for i, (side, core) in enumerate(parsed):
        if side is not None:
            by_core.setdefault(core, {})[side] = i
    for core, sides in sorted(by_core.items()):
        if "R" in sides and "L" in sides:
            groups["right"].append(sides["R"])
            groups["left"].append(sides["L"])
    return groups


def _mean_point(markers: np.ndarray, idx: list[int]) -> np.ndarray:
    """Mean over frames and the given markers (NaN-aware), ``[3]``; NaN if none."""
    if not idx:
        return np.full(3, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(markers[:, idx].reshape(-1, 3), axis=0)


def _mean_difference(markers: np.ndarray, a: list[int], b: list[int]) -> np.ndarray:
    """Mean over frames of (centroid of ``a`` - centroid of ``b``), ``[3]``."""
    if not a or not b:
        return np.full(3, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        d = np.nanmean(markers[:, a], axis=1) - np.nanmean(markers[:, b], axis=1)
        return np.nanmean(d, axis=0)


def _unit_or_nan(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if np.isfinite(n) and n > 0 else np.full(3, np.nan)


def detect_axes(trial: Trial) -> AxesGuess:
    """Guess which lab axis is vertical and which is the walking direction.

    Heuristics (documented because they can fail on unusual trials; check ``confident``):

    Vertical axis and sign:
      * labels: when pelvis markers (ASIS/PSIS/sacrum: ``RASI``, ``R.ASIS``, ``R_IAS``,
        ``V.Sacral``...) and foot markers (heel/toe/metatarsals: ``RHEE``, ``RCAL``,
        ``R_FCC``, ``R.Toe.Tip``, ``RMFH1``...) are found, vertical is the axis of the
        largest component of (pelvis - feet), up being the pelvis side;
      * geometry: otherwise (and as a check) vertical is the axis with the largest median
        over frames of the within-frame extent (max - min over markers; the body is tall),
        up being the side of the median coordinate (the floor is near the lab origin and
        the body above it). Unlabelled markers (``U12``, ``*34``...) are ignored.

    Forward axis and sign (among the two horizontal axes):
      * overground: when the marker centroid moves more than 0.3 m horizontally over the
        trial, forward is the axis of the largest displacement, with its sign;
      * otherwise (treadmill, static, functional trials) labels: the mean of the unit
        horizontal vectors heel -> toe, PSIS/sacrum -> ASIS and up x (left -> right) (the
        last assumes a right-handed lab frame, as C3D and OpenSim are);
      * otherwise the horizontal axis along which markers spread most within a frame, sign
        +1, and never ``confident``.

    ``confident`` is True when the deciding cue had a clear margin and no other cue
    disagreed.
    """
    markers = np.asarray(trial.markers, dtype=float)
    labelled = [i for i, lab in enumerate(trial.labels) if not _UNLABELLED.match(lab)]
    if len(labelled) < 3:
        labelled = list(range(markers.shape[1]))
    cloud = markers[:, labelled]
    groups = _label_groups(trial.labels)
    notes = []
    confident = True

    # --- vertical: geometric cue
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        extent = np.nanmedian(np.nanmax(cloud, axis=1) - np.nanmin(cloud, axis=1), axis=0)  # [3]
        median = np.nanmedian(cloud.reshape(-1, 3), axis=0)
    if not np.all(np.isfinite(extent)):
        raise ValueError(f"trial {trial.name!r}: no frame with visible markers, the axes cannot be guessed")
    geo_v = int(np.argmax(extent))
    ranked = np.sort(extent)
    geo_margin = ranked[-1] / max(ranked[-2], 1e-9)
    geo_sign = 1 if median[geo_v] >= 0 else -1

    # --- vertical: label cue
    pelvis = groups["asis"] + groups["post"]
    feet = groups["heel"] + groups["toe"]
    up_vec = _mean_difference(markers, pelvis, feet)
    if np.all(np.isfinite(up_vec)) and np.linalg.norm(up_vec) > 0.2:
        vertical = int(np.argmax(np.abs(up_vec)))
        vertical_sign = 1 if up_vec[vertical] > 0 else -1
        strength = abs(up_vec[vertical]) / np.linalg.norm(up_vec)
        notes.append(f"vertical from pelvis-feet labels ({strength:.2f} along axis {vertical})")
        if strength < 0.8:
            confident = False
        if geo_v != vertical:
            notes.append(f"marker extent disagrees (largest along axis {geo_v})")
            if geo_margin > 1.3:
                confident = False
    else:
        vertical, vertical_sign = geo_v, geo_sign
        notes.append(f"vertical from marker extent (x{geo_margin:.2f} the next axis), up from the median position")
        if geo_margin < 1.3 or abs(median[geo_v]) < 0.2 * extent[geo_v]:
            confident = False

    horizontal = [a for a in range(3) if a != vertical]
    up = np.zeros(3)
    up[vertical] = vertical_sign

    # --- forward: label cues (unit horizontal vectors)
    cues = []
    for what, vec in (
        ("heel->toe", _mean_difference(markers, groups["toe"], groups["heel"])),
        ("PSIS->ASIS", _mean_difference(markers, groups["asis"], groups["post"])),
        ("up x (left->right)", np.cross(up, _mean_difference(markers, groups["right"], groups["left"]))),
    ):
        vec = np.array(vec, dtype=float)
        vec[vertical] = 0.0
        u = _unit_or_nan(vec)
        if np.all(np.isfinite(u)):
            cues.append((what, u))
    label_dir = _unit_or_nan(np.sum([u for _, u in cues], axis=0)) if cues else np.full(3, np.nan)
    cues_agree = all(float(np.dot(u, label_dir)) > 0.5 for _, u in cues) if cues else False

    # --- forward: overground displacement of the centroid
    good = [i for i in labelled if np.mean(np.all(np.isfinite(markers[:, i]), axis=-1)) >= 0.9] or labelled
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centroid = np.nanmedian(markers[:, good], axis=1)  # [F, 3]
        q = max(1, len(centroid) // 4)
        disp = np.nanmedian(centroid[-q:], axis=0) - np.nanmedian(centroid[:q], axis=0)
    disp_h = np.where(np.isin(np.arange(3), horizontal), np.nan_to_num(disp), 0.0)

    if np.linalg.norm(disp_h) > 0.3:
        forward = int(np.argmax(np.abs(disp_h)))
        forward_sign = 1 if disp_h[forward] > 0 else -1
        along = abs(disp_h[forward]) / np.linalg.norm(disp_h)
        notes.append(f"forward from the centroid's displacement ({np.linalg.norm(disp_h):.2f} m, {along:.2f} along it)")
        if along < 0.9:
            confident = False
        if np.all(np.isfinite(label_dir)) and label_dir[forward] * forward_sign < 0.5:
            notes.append("the labels point another way (walking backwards, or mislabelled markers?)")
            confident = False
    elif np.all(np.isfinite(label_dir)):
        forward = int(horizontal[np.argmax(np.abs(label_dir[horizontal]))])
        forward_sign = 1 if label_dir[forward] > 0 else -1
        notes.append("forward from labels: " + ", ".join(w for w, _ in cues))
        if abs(label_dir[forward]) < 0.8 or not cues_agree:
            confident = False
    else:
        forward = int(horizontal[np.argmax(extent[horizontal])])
        forward_sign = 1
        notes.append("forward from the horizontal marker extent only (sign unknown)")
        confident = False

    return AxesGuess(vertical, forward, forward_sign, vertical_sign, bool(confident), "; ".join(notes))


def to_standard_frame(trial: Trial, axes: AxesGuess | None = None, *, strict: bool = False) -> tuple[Trial, np.ndarray]:
    """The trial rotated into X anterior (walking direction), Y up, Z to the right.

    Args:
        trial: markers in any axis-aligned right-handed lab frame.
        axes: the lab axes (default: :func:`detect_axes`); give them to override a wrong guess.
        strict: raise ``ValueError`` when the guess is not confident (default: warn).

    Returns:
        ``(rotated_trial, R)`` with ``R`` the ``[3, 3]`` proper rotation (det +1) such that
        new = ``R @ old`` for every marker position; its rows are the lab coordinates of the
        new X, Y and Z axes. Time, events and labels are unchanged.
    """
    if axes is None:
        axes = detect_axes(trial)
        if not axes.confident:
            msg = (
                f"trial {trial.name!r}: the lab axes are uncertain ({axes.reason}); check the result or pass "
                "axes=AxesGuess(...) explicitly"
            )
            if strict:
                raise ValueError(msg)
            warnings.warn(msg, stacklevel=2)
    if axes.vertical == axes.forward or not (0 <= axes.vertical < 3 and 0 <= axes.forward < 3):
        raise ValueError(f"vertical and forward axes must be two different axes among 0, 1, 2, got {axes[:2]}")
    x = np.zeros(3)
    x[axes.forward] = 1.0 if axes.forward_sign >= 0 else -1.0
    y = np.zeros(3)
    y[axes.vertical] = 1.0 if axes.vertical_sign >= 0 else -1.0
    R = np.stack([x, y, np.cross(x, y)])
    rotated = Trial(trial.markers @ R.T, trial.labels, trial.rate, trial.time, dict(trial.events), trial.name)
    return rotated, R
