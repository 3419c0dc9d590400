"""C3D point data read from the file's own bytes when ezc3d's frame layout is wrong.

A C3D data block holds, per frame, ``4 x POINT:USED`` point values followed by the frame's analog
samples; the header's word 3 says how many analog samples a frame holds. ezc3d sizes a frame from
the parameters instead (``ANALOG:USED x round(ANALOG:RATE / POINT:RATE)``). Some writers leave the
two inconsistent: Motion Analysis EVaRT writes 17 analog samples per 60 Hz frame with
``ANALOG:RATE`` 1000 (ezc3d reads 16), BTS writes 6 analog words per frame with ``ANALOG:USED`` 0
(ezc3d reads none). ezc3d then reads every frame after the first at a wrong offset, and the markers
look scrambled (each marker's mean near the lab's middle, spread across the volume). The data
follow the header (frames of that size fill the file exactly), so this module reads the points
with the header's layout: 2-byte integers times POINT:SCALE when the scale is positive, 4-byte
floats when it is negative; byte order and float format from the processor type (84 Intel,
85 DEC: VAX F-floats, 86 MIPS: big-endian IEEE).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

__all__: list[str] = []


def _dec_floats(data: bytes) -> np.ndarray:
    """DEC (VAX F) 4-byte floats -> float64: the two 16-bit words swapped give IEEE bits of 4x the value."""
    b = np.frombuffer(data, dtype=np.uint8).reshape(-1, 4)[:, [2, 3, 0, 1]]
    return np.frombuffer(b.tobytes(), dtype="<f4").astype(float) / 4.0


def header_layout(path: Path) -> dict | None:
    """What the header says about the data block: ``processor`` (byte 4 of the parameter
    section: 84 Intel, 85 DEC, 86 MIPS), ``order`` (its byte order for :mod:`struct`),
    ``param_at`` (the parameter section's first byte), ``points``, ``analog_per_frame``,
    ``first``, ``last`` (frame numbers), ``data_block``, ``float`` (negative scale: 4-byte
    floats); None where unreadable."""
    try:
        raw = path.read_bytes()
        param_at = max(raw[0] - 1, 0) * 512
        processor = raw[param_at + 3]
        order = ">" if processor == 86 else "<"
        n_points, n_analog, first, last = struct.unpack(order + "HHHH", raw[2:10])
        scale_bytes = raw[12:16]
        if processor == 85:
            negative = bool(scale_bytes[1] & 0x80)
        else:
            negative = struct.unpack(order + "f", scale_bytes)[0] < 0
        data_block = struct.unpack(order + "H", raw[16:18])[0]
    except (IndexError, struct.error, OSError):
        return None
    return {
        "processor": processor,
        "order": order,
        "param_at": param_at,
        "points": n_points,
        "analog_per_frame": n_analog,
        "first": first,
        "last": last,
        "data_block": data_block,
        "float": negative,
    }


def ezc3d_analog_per_frame(c3d) -> int:
    """Analog samples per frame as ezc3d laid the frames out (channels x samples per point frame)."""
    h = c3d["header"]
    rate = float(h["points"]["frame_rate"])
    per = round(float(h["analogs"]["frame_rate"]) / rate) if rate > 0 else 0
    return int(h["analogs"]["size"]) * int(per)


def layout_mismatch(path: Path, c3d) -> dict | None:
    """The header's layout when ezc3d sized the frames differently from it and the header's layout
    fills the file (its frames end in the file's last 512-byte block) where ezc3d's would leave
    a block or more unread; else None (ezc3d's reading stands)."""
    lay = header_layout(path)
    ez_analog = ezc3d_analog_per_frame(c3d)
    if lay is None or lay["analog_per_frame"] == ez_analog:
        return None
    shape = np.asarray(c3d["data"]["points"]).shape
    width = 4 if lay["float"] else 2
    at = max(lay["data_block"] - 1, 0) * 512
    size = path.stat().st_size
    header_left = size - (at + shape[2] * (4 * lay["points"] + lay["analog_per_frame"]) * width)
    ezc3d_left = size - (at + shape[2] * (4 * lay["points"] + ez_analog) * width)
    if lay["points"] != shape[1] or not 0 <= header_left < 512 or 0 <= ezc3d_left < 512:
        return None
    return lay


def read_points(path: Path, lay: dict, n_frames: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Points ``[F, M, 3]`` (file units) and residual words ``[F, M]`` (negative: point invalid),
    read with the header's layout ``lay`` (:func:`header_layout`); ``scale`` is POINT:SCALE
    (multiplies integer data)."""
    raw = path.read_bytes()
    m, a = lay["points"], lay["analog_per_frame"]
    per_frame = 4 * m + a
    at = max(lay["data_block"] - 1, 0) * 512
    if lay["float"]:
        data = raw[at : at + 4 * per_frame * n_frames]
        if lay["processor"] == 85:
            values = _dec_floats(data)
        else:
            values = np.frombuffer(data, dtype=(">" if lay["processor"] == 86 else "<") + "f4").astype(float)
        values = values.reshape(n_frames, per_frame)[:, : 4 * m].reshape(n_frames, m, 4)
        return values[..., :3], values[..., 3]
    dtype = (">" if lay["processor"] == 86 else "<") + "i2"
    values = np.frombuffer(raw[at : at + 2 * per_frame * n_frames], dtype=dtype).astype(float)
    values = values.reshape(n_frames, per_frame)[:, : 4 * m].reshape(n_frames, m, 4)
    return values[..., :3] * abs(scale), values[..., 3]


def c3d_points(path: Path, c3d, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The points ``[F, M, 3]`` (file units; a copy) and which are invalid ``[F, M]`` (negative
    residual word): ezc3d's, or read from the bytes with the header's layout (with a warning)
    when ezc3d sized the frames differently and the header's layout fills the file
    (:func:`layout_mismatch`)."""
    import warnings

    points = np.asarray(c3d["data"]["points"], dtype=float)  # [4, M, F]
    n_markers, n_frames = points.shape[1], points.shape[2]
    lay = layout_mismatch(path, c3d)
    ez = np.transpose(points[:3], (2, 1, 0))
    if lay is not None:
        scale = c3d["parameters"].get("POINT", {}).get("SCALE", {}).get("value", [1.0])
        xyz, res = read_points(path, lay, n_frames, float(np.ravel(scale)[0]) if np.size(scale) else 1.0)
        warnings.warn(
            f"{where}the header says each frame holds {lay['analog_per_frame']} analog samples but the ANALOG "
            f"parameters say {ezc3d_analog_per_frame(c3d)} (a writer's quirk, seen in Motion Analysis and BTS "
            "files): the points were read with the header's frame layout, which fills the file (in the "
            "parameters' layout they would scramble after the first frame).",
            stacklevel=4,
        )
        return np.array(xyz), res < 0
    xyz = ez.copy()
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=float)
    invalid = np.zeros((n_frames, n_markers), bool)
    if residuals.size == n_frames * n_markers:
        invalid = residuals.reshape(n_markers, n_frames).T < 0
    return xyz, invalid
