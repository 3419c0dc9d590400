"""The marker-trial reader :func:`load_trial`: C3D or TRC by the file's extension."""

from __future__ import annotations

from ._c3d import _load_c3d
from ._files import TRIAL_EXTENSIONS, _check_path
from ._trc import _load_trc
from ._trial import Trial

__all__ = ["load_trial"]


def load_trial(path, *, name: str | None = None, units: str | None = None) -> Trial:
    """Marker trajectories of a C3D or TRC file, in metres, on the file's own time base.

    Args:
        path: a ``.c3d`` (read with ezc3d) or ``.trc`` (OpenSim text) file.
        name: the trial's name for reports (default: the file name without extension).
        units: override the file's length units (``"mm"``, ``"cm"`` or ``"m"``), for files
            that state them wrongly or not at all.

    Returns:
        A :class:`~gojax.data.Trial`: markers ``[F, M, 3]`` in metres in the file's lab frame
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
