"""A static's hip centre and knee axis: the Harrington regression and the epicondyles, or the
functional results (SCoRE centre, SARA axis) that replace them. Metres, laboratory frame."""

from __future__ import annotations

import numpy as np

from .._errors import InputError, SubjectError
from ..data import Trial
from ._functional import FunctionalAxis, FunctionalCentre
from ._landmarks import knee_centre_axis, unit

__all__ = ["FUNCTIONAL_KEYS", "check_functional", "hip_centre", "knee_centre_and_axis"]

#: The joint features that functional results can replace.
FUNCTIONAL_KEYS = ("hip_centre", "knee_axis")


def _functional_hip(func, static: Trial, frames) -> np.ndarray:
    """The hip centre ``[F, 3]`` in the static frames from a SCoRE result or a fixed point ``[3]``."""
    if isinstance(func, FunctionalCentre):
        try:
            return func.in_trial(static)[frames]
        except KeyError as e:
            raise SubjectError(f"functional hip centre: {e.args[0]}") from None
    c = np.asarray(func, float)
    if c.shape != (3,):
        raise SubjectError("functional hip_centre must be a SCoRE result (gj.score_centre) or a point [3] in metres")
    return np.broadcast_to(c, (len(frames), 3))


def _functional_knee(func, static: Trial, frames):
    """A point and a direction ``[F, 3]`` of the knee axis in the static frames, from a SARA result or
    a fixed ``(point [3], direction [3])`` pair."""
    if isinstance(func, FunctionalAxis):
        try:
            p, d = func.in_trial(static)
        except KeyError as e:
            raise SubjectError(f"functional knee axis: {e.args[0]}") from None
        return p[frames], d[frames]
    try:
        p, d = (np.asarray(x, float) for x in func)
    except (TypeError, ValueError):
        raise SubjectError(
            "functional knee_axis must be a SARA result (gj.sara_axis) or a (point [3], direction [3]) pair in metres"
        ) from None
    return np.broadcast_to(p, (len(frames), 3)), np.broadcast_to(unit(d), (len(frames), 3))


def check_functional(functional: dict | None) -> dict:
    """``functional`` as a dict, refusing keys other than :data:`FUNCTIONAL_KEYS`."""
    functional = dict(functional or {})
    unknown = sorted(set(functional) - set(FUNCTIONAL_KEYS))
    if unknown:
        raise InputError(f"functional accepts 'hip_centre' and 'knee_axis', got {unknown}")
    return functional


def hip_centre(harrington, functional: dict, static: Trial, frames, notes: list, method: str = "harrington"):
    """The hip centre ``[F, 3]`` of the static frames and its method (``method``, the regression
    that gave ``harrington``: "harrington" or "davis"; or "score").

    ``harrington`` is the regression's centre of the modelled side; a functional
    ``"hip_centre"`` replaces it (and a note says how far apart they are).
    """
    if functional.get("hip_centre") is None:
        return harrington, method
    hip = _functional_hip(functional["hip_centre"], static, frames)
    d = 1e3 * np.nanmean(np.linalg.norm(hip - harrington, axis=-1))
    notes.append(f"functional (SCoRE) hip centre, {d:.1f} mm from the {method.capitalize()} regression")
    return hip, "score"


def knee_centre_and_axis(lm: dict, side: str, functional: dict, static: Trial, frames, notes: list):
    """The knee centre and axis ``[F, 3]`` of the static frames and their method.

    "epicondyles": the epicondyles' midpoint and axis (to the right, not unit). "sara": the
    functional axis (unit, turned to the right) and the projection of the epicondyles'
    midpoint on it (a note says how far both moved).
    """
    kjc, kaxis = knee_centre_axis(lm, side)
    if functional.get("knee_axis") is None:
        return kjc, kaxis, "epicondyles"
    p, d = _functional_knee(functional["knee_axis"], static, frames)
    d = unit(d)
    d = np.where(np.sum(d * kaxis, -1, keepdims=True) < 0, -d, d)
    kjc_f = p + np.sum((kjc - p) * d, -1, keepdims=True) * d
    ang = np.degrees(np.arccos(np.clip(np.abs(np.nanmean(np.sum(unit(kaxis) * d, -1))), -1, 1)))
    dist = 1e3 * np.nanmean(np.linalg.norm(kjc_f - kjc, axis=-1))
    notes.append(
        f"functional (SARA) knee axis, {ang:.1f} deg from the epicondyle axis, knee centre moved {dist:.1f} mm"
    )
    return kjc_f, d, "sara"
