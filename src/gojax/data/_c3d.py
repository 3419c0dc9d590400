"""C3D marker trials, read with ezc3d: points, labels, first frame, parameters and the EVENT group."""

from __future__ import annotations

import math
import re
import struct
import warnings
from pathlib import Path

import numpy as np

from .._errors import TrialFileError
from ._markers import _missing_to_nan, _unique_labels
from ._trial import Trial
from ._units import _check_plausible, length_scale

__all__: list[str] = []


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
    words = [round(float(w)) & 0xFFFF for w in np.ravel(asf)[:2]]  # two 16-bit words, low first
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
