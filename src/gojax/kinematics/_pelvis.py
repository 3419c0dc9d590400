"""Pelvis angles and foot progression angles, relative to the laboratory and the walking direction.

Both are measured in the **progression frame** of the trial: X the walking direction (the
horizontal travel of the pelvis, from its first to its last solved frame; where the pelvis travels
less than :data:`MIN_TRAVEL_M`, as on a treadmill, the mean horizontal direction of the pelvis's
anterior axis instead), Y vertical, Z = X x Y (to the right of the walker). Vertical is the
laboratory's Y axis: gojax's standard laboratory frame (X anterior, Y up, Z right), to which
:func:`gojax.load_standard` and the command line turn every file. Where the pelvis's own Y axis is
more than 45 degrees from that vertical on average, the lab frame is not the standard one and the
angles are NaN, with a warning.

Pelvis angles (degrees), Baker's (2001) rotation-obliquity-tilt sequence, which gives the angles a
clinician reads off the pelvis in every posture: the pelvis's Buv frame (X = u anterior, Y = v
up, Z = w right) is ``R = Ry(rotation) Rx(obliquity) Rz(tilt)`` in the progression frame, so that

* **tilt**, about the pelvis's mediolateral axis: anterior tilt +;
* **obliquity**, about the floating anteroposterior axis: the side's iliac crest up +;
* **rotation**, about the vertical: the side's hemipelvis forward (internal rotation) +.

Obliquity and rotation are given per side (they change sign between right and left, as in Plug-in
Gait's report); tilt is the same for both.

Foot progression angle (degrees): the angle, about the vertical, between the walking direction
and the foot's long axis on the floor: toe-in (internal) +, toe-out (external) -. The long axis on
the floor is taken perpendicular to the foot's mediolateral axis ``w`` (the metatarsal heads, or
the malleoli, projected on the floor), not along ``rD - rP`` (ankle centre to forefoot): that axis
turns nearly vertical when the heel rises in push-off and swing (its floor projection, a few
millimetres long, then points anywhere), while ``w`` stays horizontal as the foot pitches.
"""

from __future__ import annotations

import warnings

import numpy as np
from jaxtyping import Array, Float

from ..geometry import _frames as frames

__all__ = ["progression_frame", "pelvis_angles", "foot_progression", "MIN_TRAVEL_M", "PELVIS_ANGLE_NAMES"]

#: Pelvis travel (m) below which the walking direction is the pelvis's mean anterior axis.
MIN_TRAVEL_M = 0.25
PELVIS_ANGLE_NAMES = ("tilt", "obliquity", "rotation")
_VERTICAL = np.array([0.0, 1.0, 0.0])


def _horizontal_unit(x):
    h = np.asarray(x, float) - np.dot(x, _VERTICAL) * _VERTICAL
    n = np.linalg.norm(h)
    return h / n if n > 1e-9 else None


def progression_frame(q_pelvis: Float[Array, "F 12"]):
    """The trial's progression frame: rotation ``[3, 3]`` (columns X walking direction, Y up, Z
    right, in laboratory coordinates), or None where it cannot be found (no solved frame, a
    pelvis not upright: see the module docstring), and the reason in words."""
    q = np.asarray(q_pelvis, float)
    ok = np.all(np.isfinite(q), -1)
    if not ok.any():
        return None, "no solved frame"
    R, origin = frames.segment_frame(q[ok], "uv")
    up = R[:, :, 1].mean(0)
    if np.dot(up, _VERTICAL) < np.cos(np.radians(45.0)) * np.linalg.norm(up):
        return None, (
            "the pelvis's vertical axis is more than 45 deg from the laboratory's Y axis: the trial is not in "
            "gojax's standard laboratory frame (X anterior, Y up); load it with gj.load_standard"
        )
    x = _horizontal_unit(origin[-1] - origin[0])
    if x is None or np.linalg.norm(origin[-1] - origin[0]) < MIN_TRAVEL_M:
        x = _horizontal_unit(R[:, :, 0].mean(0))
    if x is None:
        return None, "the pelvis's anterior axis is vertical"
    return np.stack([x, _VERTICAL, np.cross(x, _VERTICAL)], axis=-1), ""


def _in_frame(P, R):
    return np.einsum("ji,...jk->...ik", P, R)


def pelvis_angles(q_pelvis: Float[Array, "F 12"], side: str = "right", progression=None):
    """Pelvis tilt, obliquity and rotation ``[F, 3]`` (degrees) of ``side`` (see the module
    docstring), NaN where the pelvis is not solved. ``progression``: a ``[3, 3]`` frame (default:
    :func:`progression_frame` of these frames)."""
    q = np.asarray(q_pelvis, float)
    P = progression if progression is not None else _warned(progression_frame(q))
    out = np.full(q.shape[:-1] + (3,), np.nan)
    if P is None:
        return out
    R, _ = frames.segment_frame(q, "uv")
    R = _in_frame(P, R)
    with np.errstate(invalid="ignore"):
        rotation = np.arctan2(R[..., 0, 2], R[..., 2, 2])
        obliquity = np.arcsin(np.clip(R[..., 1, 2], -1.0, 1.0))  # the right side up: Z rises
        tilt = -np.arctan2(R[..., 1, 0], R[..., 1, 1])  # anterior tilt: X dips
    sign = 1.0 if side == "right" else -1.0
    return np.degrees(np.stack([tilt, sign * obliquity, sign * rotation], -1))


def foot_progression(q_foot: Float[Array, "F 12"], side: str = "right", progression=None):
    """Foot progression angle ``[F]`` (degrees, toe-in +) of ``side``'s foot in the progression
    frame ``[3, 3]`` (see the module docstring); NaN where the foot is not solved or no frame is
    given."""
    q = np.asarray(q_foot, float)
    if progression is None:
        return np.full(q.shape[:-1], np.nan)
    w = _in_frame(progression, q[..., 9:12, None])[..., 0]  # the foot's w, to the right for either side
    d = np.cross(np.array([0.0, 1.0, 0.0]), w)  # the foot's long axis on the floor (up x right = anterior)
    sign = 1.0 if side == "right" else -1.0
    with np.errstate(invalid="ignore"):
        return np.degrees(np.arctan2(-sign * d[..., 2], d[..., 0]))  # the right foot's toe-in points left (-Z)


def _warned(found):
    P, why = found
    if P is None and why != "no solved frame":
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.warn(f"pelvis and foot progression angles left NaN: {why}", stacklevel=3)
    return P
