"""Ground reaction forces: :class:`ForcePlate`, read from a C3D (via ezc3d) or an OpenSim ``.mot``/``.sto`` file."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._errors import TrialFileError
from ._c3d import _c3d_first_frame, _param, _read_c3d
from ._files import FORCE_EXTENSIONS, _check_path
from ._units import _FORCE_UNITS, length_scale

__all__ = ["COP_MIN_FORCE_N", "ForcePlate", "load_force_plates"]

#: Centres of pressure are set to NaN where the vertical force is below this (N): they are meaningless there.
COP_MIN_FORCE_N = 10.0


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


def _load_sign(fv: np.ndarray) -> float:
    """+1 if the signal's load is positive (its largest excursion is positive), else -1."""
    finite = fv[np.isfinite(fv)]
    if finite.size == 0:
        return 1.0
    return 1.0 if finite.max() >= -finite.min() else -1.0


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
        plates.append(
            ForcePlate(
                f"{pre}force{('_' + mid.rstrip('_')) if mid else ''}", rate, time.copy(), force, cop, None, vertical
            )
        )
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
