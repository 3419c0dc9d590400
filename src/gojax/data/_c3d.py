"""C3D marker trials, read with ezc3d: points, labels, first frame, parameters and the EVENT group."""

from __future__ import annotations

import math
import re
import struct
import warnings
from pathlib import Path

import numpy as np

from .._errors import TrialFileError
from ._c3d_layout import c3d_points, header_layout
from ._markers import _missing_to_nan, _unique_labels
from ._trial import Trial
from ._units import _check_plausible, _units_fix, infer_length_units, length_scale

__all__: list[str] = []


def _check_sections(path: Path) -> None:
    """Refuse, before ezc3d reads it, a file whose header and parameter section are not whole.

    ezc3d trusts the section sizes a file announces: cut inside its parameter section, a
    C3D made it loop without end or crash the process (seen with the IST walk cut at 6767
    bytes and at other offsets). Checked here from the file's bytes: the header names its
    parameter block (byte 1) and data block (words 9), the parameter section its block count
    (its byte 3); both sections must lie within the file."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(512)
            if len(head) < 512 or head[1] != 0x50:  # every C3D's second byte is 80 ('P')
                raise TrialFileError(
                    f"{path}: not a C3D file, or its header is damaged (a C3D's first 512 bytes are its "
                    "header, whose second byte is 80); export it again from the capture software."
                )
            param_at = max(head[0] - 1, 0) * 512
            f.seek(param_at)
            param_head = f.read(4)
    except OSError as exc:
        raise TrialFileError(f"{path}: cannot read this file ({exc.strerror or exc})") from None
    lay = header_layout(path)
    n_blocks = param_head[2] if len(param_head) == 4 else 0
    need = max(param_at + 512 * max(n_blocks, 1), 0 if lay is None else max(lay["data_block"] - 1, 0) * 512)
    if len(param_head) < 4 or size < need:
        raise TrialFileError(
            f"{path}: truncated C3D: the file has {size} bytes, but its header and parameter section "
            f"announce {need} before the first frame (the file ends inside them). Copy or export it again."
        )


def _read_c3d(path: Path, *, forceplates: bool = False):
    """``ezc3d.c3d`` of the file; TrialFileError (with ezc3d's reason) when it cannot be read."""
    import ezc3d

    _check_sections(path)
    try:
        return ezc3d.c3d(str(path), extract_forceplat_data=forceplates)
    except Exception as exc:  # ezc3d raises OSError, RuntimeError, ValueError... depending on the damage
        raise TrialFileError(
            f"{path}: cannot read this C3D file ({type(exc).__name__}: {exc}). It is corrupt, truncated or not "
            "a C3D; export it again from the capture software (or check it opens in Mokka or ezc3d)."
        ) from exc


def _c3d_raw_frames(path: Path) -> tuple[int | None, int | None, int | None]:
    """Frame counts read from the file's own bytes: ``(header, parameter, bytes)``.

    ezc3d rewrites its header copy and POINT:FRAMES to the frames it managed to read, so a
    truncated file or a corrupt count cannot be recognised from them. Here: the header's
    words 4 and 5 (first and last frame numbers), POINT:FRAMES as stored in the parameter
    section, and how many whole frames the bytes after the data start hold (points: 4 values
    each, plus the analog samples of a frame; 2-byte integers, or 4-byte floats when the
    header's scale factor is negative). The processor type (byte 4 of the parameter section)
    gives the byte order (84 Intel, 85 DEC: little-endian, 86 MIPS: big-endian). None where
    unreadable.
    """
    lay = header_layout(path)
    if lay is None:
        return None, None, None
    raw = path.read_bytes()
    header = lay["last"] - lay["first"] + 1 if lay["last"] >= lay["first"] else None
    frame_bytes = (4 * lay["points"] + lay["analog_per_frame"]) * (4 if lay["float"] else 2)
    data_at = max(lay["data_block"] - 1, 0) * 512
    in_bytes = (len(raw) - data_at) // frame_bytes if frame_bytes and data_at <= len(raw) else None
    return header, _raw_point_frames(raw, lay["param_at"], lay["order"], lay["processor"]), in_bytes


def _raw_point_frames(raw: bytes, at: int, order: str, processor: int) -> int | None:
    """POINT:FRAMES as stored in the parameter section starting at byte ``at`` (None if absent)."""
    pos, end, point_id = at + 4, min(len(raw), at + 512 * max(raw[at + 2], 1)), None
    entries = []
    try:
        while pos + 2 <= end:
            n_char, gid = struct.unpack("bb", raw[pos : pos + 2])
            if n_char == 0:
                break
            name = raw[pos + 2 : pos + 2 + abs(n_char)].decode("latin-1").upper()
            off_at = pos + 2 + abs(n_char)
            offset = struct.unpack(order + "h", raw[off_at : off_at + 2])[0]
            if gid < 0 and name == "POINT":
                point_id = -gid
            elif gid > 0:
                entries.append((gid, name, off_at + 2))
            if offset <= 0:
                break
            pos = off_at + offset
        for gid, name, body in entries:
            if gid != point_id or name != "FRAMES":
                continue
            kind, n_dims = struct.unpack("bB", raw[body : body + 2])
            data = body + 2 + n_dims
            if kind == 2:
                value = struct.unpack(order + "H", raw[data : data + 2])[0]
            elif kind == 4 and processor != 85:
                value = struct.unpack(order + "f", raw[data : data + 4])[0]
            else:
                return None
            return int(value) if value > 0 else None
    except (IndexError, struct.error, UnicodeDecodeError):
        return None
    return None


def _check_frame_count(path: Path, n_frames: int, where: str) -> None:
    """TrialFileError for a truncated file; a warning for a corrupt frame count whose data are complete.

    Truncated: the file's bytes end before the frames its header and POINT:FRAMES announce.
    Corrupt count: the header and POINT:FRAMES disagree, one of them agrees with the frames
    the bytes hold and ezc3d read, and the other announces more: the data are all there.
    """
    header, param, in_bytes = _c3d_raw_frames(path)
    claims = [c for c in (header, param) if c is not None]
    if not claims or n_frames >= max(claims):
        if header is not None and param is not None and header != param and n_frames == param:
            warnings.warn(
                f"{where}corrupt C3D header: its first/last frame words announce {header} frames but "
                f"POINT:FRAMES and the data hold {n_frames}; read all {n_frames}.",
                stacklevel=4,
            )
        return
    announced = max(claims)
    if in_bytes is not None and in_bytes < announced and n_frames in claims and in_bytes >= n_frames:
        bad, word = (header, "the header's last-frame word") if n_frames == param else (param, "POINT:FRAMES")
        if bad == announced:
            warnings.warn(
                f"{where}corrupt C3D header (not a truncated file): {word} announces {bad} frames but the "
                f"file holds the data of {n_frames}, as its other frame count says; read all {n_frames}.",
                stacklevel=4,
            )
            return
    held = f" (its bytes hold {in_bytes})" if in_bytes is not None else ""
    raise TrialFileError(
        f"{where}truncated C3D: the header announces {announced} frames but only {n_frames} could be read"
        f"{held}: the file ends early. Copy or export the file again."
    )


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
    if n_frames == 0:
        raise TrialFileError(f"{where}the file holds no frames of marker data; record or export the trial again.")
    _check_frame_count(path, n_frames, where)
    if n_markers == 0:
        raise TrialFileError(f"{where}the file holds no marker trajectories (POINT:USED is 0).")
    rate = float(np.ravel(_param(c3d, "POINT", "RATE", [hdr["frame_rate"]]))[0])
    if not (math.isfinite(rate) and rate > 0):
        rate = float(hdr["frame_rate"])
    if not (math.isfinite(rate) and rate > 0):
        raise TrialFileError(f"{where}POINT:RATE is {rate}, not a positive frame rate; fix the file's rate.")
    xyz, invalid = c3d_points(path, c3d, where)  # [F, M, 3] file units; the header's layout where ezc3d's is wrong
    xyz[invalid] = np.nan
    labels = [s.strip() for s in _c3d_labels(c3d, n_markers)]
    skip = _c3d_non_markers(c3d)
    keep = [i for i, lab in enumerate(labels) if lab not in skip or not lab]
    if not keep:
        raise TrialFileError(f"{where}every point is a model output (angles, forces...): there are no markers.")
    xyz = _missing_to_nan(xyz[:, keep])
    if units is None:
        file_units = _param(c3d, "POINT", "UNITS")
        if not file_units or not str(file_units[0]).strip():
            units = infer_length_units(xyz, where)  # from the body's size, with a warning
            if units is None:
                raise TrialFileError(
                    f"{where}the file does not say its length units (POINT:UNITS is missing or empty) and the "
                    f"markers' spread does not tell them; pass them ({_units_fix('mm')}; or cm, m)."
                )
        else:
            units = str(file_units[0]).strip()
    scale = length_scale(units, where=where)
    markers = xyz * scale
    _check_plausible(markers, where, units)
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
