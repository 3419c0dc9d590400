"""The angles figure of a solved trial (``angles.png``, :func:`gojax.data.write_trial_outputs`): one limb's
joint angles against time, or both limbs' on the same panels with the pelvis angles."""

from __future__ import annotations

from pathlib import Path

from .._drawing import ANGLE_LAYOUTS, plot_panels
from .._figure_processes import FigurePool, FigureWorker
from ..kinematics import PELVIS_ANGLE_NAMES

__all__ = ["SIDE_COLOURS", "plot_angles", "plot_bilateral_angles", "angle_panels", "FigureWorker", "FigurePool"]


def plot_angles(path, time, angles: dict, title: str = "", label: str = "gojax") -> Path:
    """A 3x3 figure of the joint angles (rows hip, knee, ankle; columns FE, AA, IER), PNG.

    ``time`` in s, ``angles`` maps ``hip_FE`` ... ``ankle_IER`` to degrees (NaN where not
    solved: grey bands). An angle that varies by less than 2 deg (locked by the joint model) is
    drawn flat on a 4 deg range. Drawn on matplotlib's Agg canvas without pyplot: no backend
    or global matplotlib state is changed."""
    return plot_panels(path, time, *angle_panels(angles, False, title, label))


#: The colours of the right and the left limb in :func:`plot_bilateral_angles` (gait reports' own).
SIDE_COLOURS = {"right": "#2ca02c", "left": "#d62728"}  # matplotlib's tab:green and tab:red


def plot_bilateral_angles(path, time, angles: dict, title: str = "", label: str = "gojax") -> Path:
    """A 4x3 figure of both limbs' angles on the same panels (right green, left red), PNG: rows
    pelvis (tilt, obliquity, rotation), hip, knee, ankle (FE, AA, IER).

    ``angles`` maps :data:`BILATERAL_ANGLE_COLUMNS` (``right_hip_FE`` ..., ``left_pelvis_tilt``
    ...) to degrees; otherwise as :func:`plot_angles` (grey bands where a limb is not solved)."""
    return plot_panels(path, time, *angle_panels(angles, True, title, label))


def angle_panels(angles: dict, bilateral: bool, title: str = "", label: str = "gojax") -> tuple:
    """The arguments after ``path`` and ``time`` of the figure's drawing
    (:func:`gojax._drawing.plot_panels`): ``(rows, curves, title, size)`` for
    :func:`plot_angles` (``bilateral`` False) or :func:`plot_bilateral_angles`; what a
    :class:`FigureWorker` is sent."""
    rows, size = ANGLE_LAYOUTS[bool(bilateral)]
    if not bilateral:
        return rows, [(label, None, angles)], title, size
    curves = []
    for side in ("right", "left"):
        n = len(side) + 1
        mine = {c[n:]: v for c, v in angles.items() if c.startswith(f"{side}_")}
        for k, a in enumerate(PELVIS_ANGLE_NAMES):
            mine[f"pelvis_{('FE', 'AA', 'IER')[k]}"] = mine.get(f"pelvis_{a}")
        curves.append((f"{label} {side}", SIDE_COLOURS[side], mine))
    return rows, curves, title, size
