"""Laboratory axes of a trial: :func:`detect_axes` guesses the vertical and walking directions,
:func:`to_standard_frame` rotates the trial into X anterior, Y up, Z to the right.
"""

from __future__ import annotations

import re
import warnings
from typing import NamedTuple

import numpy as np

from .._errors import InputError
from ._trial import Trial

__all__ = ["AxesGuess", "detect_axes", "to_standard_frame"]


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
    for _label_core, sides in sorted(by_core.items()):
        if "R" in sides and "L" in sides:
            groups["right"].append(sides["R"])
            groups["left"].append(sides["L"])
    return groups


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


def _dominant_axis(vec: np.ndarray) -> tuple[int, int, float]:
    """The laboratory axis (0, 1, 2) a vector points most along, its sign (+1/-1) and the
    fraction of the vector's length along it (1: exactly along the axis)."""
    axis = int(np.argmax(np.abs(vec)))
    return axis, (1 if vec[axis] > 0 else -1), float(abs(vec[axis]) / np.linalg.norm(vec))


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
        raise InputError(f"trial {trial.name!r}: no frame with visible markers, the axes cannot be guessed")
    geo_v = int(np.argmax(extent))
    ranked = np.sort(extent)
    geo_margin = ranked[-1] / max(ranked[-2], 1e-9)
    geo_sign = 1 if median[geo_v] >= 0 else -1

    # --- vertical: label cue
    pelvis = groups["asis"] + groups["post"]
    feet = groups["heel"] + groups["toe"]
    up_vec = _mean_difference(markers, pelvis, feet)
    if np.all(np.isfinite(up_vec)) and np.linalg.norm(up_vec) > 0.2:
        vertical, vertical_sign, strength = _dominant_axis(up_vec)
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
        forward, forward_sign, along = _dominant_axis(disp_h)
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
                raise InputError(msg)
            warnings.warn(msg, stacklevel=2)
    if axes.vertical == axes.forward or not (0 <= axes.vertical < 3 and 0 <= axes.forward < 3):
        raise InputError(f"vertical and forward axes must be two different axes among 0, 1, 2, got {axes[:2]}")
    x = np.zeros(3)
    x[axes.forward] = 1.0 if axes.forward_sign >= 0 else -1.0
    y = np.zeros(3)
    y[axes.vertical] = 1.0 if axes.vertical_sign >= 0 else -1.0
    R = np.stack([x, y, np.cross(x, y)])
    rotated = Trial(trial.markers @ R.T, trial.labels, trial.rate, trial.time, dict(trial.events), trial.name)
    return rotated, R
