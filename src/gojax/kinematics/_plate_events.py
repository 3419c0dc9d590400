"""Gait events from force plates: the foot contacts of each plate and the side that made each
(see :mod:`gojax.kinematics._events`, which uses them). Positions in metres, times in seconds.

The plates are read duck-typed (``name``, ``rate``, ``time``, ``vertical_force``, ``vertical_axis``,
``corners``, ``cop`` of :class:`gojax.ForcePlate`): the data layer sits above this one.
"""

from __future__ import annotations

import numpy as np

__all__ = ["plate_contacts", "PLATE_THRESHOLD_N", "COP_MAX_DISTANCE_M"]

#: Vertical force (N) above which a plate is loaded by a foot.
PLATE_THRESHOLD_N = 20.0
#: Without plate corners, the farthest (m, horizontal) an ankle centre may be from a contact's centre of pressure.
COP_MAX_DISTANCE_M = 0.30
_MAX_BELOW_M, _MAX_ABOVE_M = 0.05, 0.25  # the ankle centre's height above a plate's surface at a strike on it


def _runs(mask):
    d = np.diff(np.concatenate([[False], mask, [False]]).astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _crossing(time, fv, i, threshold):
    """Time where the force crosses ``threshold`` between samples i-1 and i."""
    f0, f1 = fv[i - 1], fv[i]
    frac = 1.0 if not np.isfinite(f0) or f1 == f0 else float(np.clip((threshold - f0) / (f1 - f0), 0.0, 1.0))
    return time[i - 1] + frac * (time[i] - time[i - 1])


def plate_contacts(plate, threshold_n=PLATE_THRESHOLD_N, *, min_contact_s=0.05, min_gap_s=0.05):
    """Foot contacts of one :class:`gojax.ForcePlate`: ``[(strike, off), ...]``, the times (s) where the
    vertical force rises through and falls through ``threshold_n`` newtons (``off`` NaN where the contact
    lasts past the last sample); the same rules as
    :func:`gojax.detect_heel_strikes` (short gaps filled, short contacts dropped, a contact under way at
    the first sample left out)."""
    fv = np.nan_to_num(np.asarray(plate.vertical_force, float), nan=-np.inf)
    time = np.asarray(plate.time, float)
    loaded = fv > threshold_n
    dt = 1.0 / float(plate.rate)
    runs = _runs(loaded)
    for (_, stop), (start, _) in zip(runs[:-1], runs[1:]):
        if (start - stop) * dt < min_gap_s:
            loaded[stop:start] = True
    out = []
    for start, stop in _runs(loaded):
        if (stop - start) * dt < min_contact_s or start == 0:
            continue
        on = _crossing(time, fv, start, threshold_n)
        off = _crossing(time, -fv, stop, -threshold_n) if stop < len(fv) else np.nan
        out.append((on, off))
    return out


def _inside(poly, p):
    """Whether the 2-D point ``p`` is inside the convex polygon ``poly [n, 2]`` (either winding)."""
    e = np.roll(poly, -1, 0) - poly
    c = e[:, 0] * (p[1] - poly[:, 1]) - e[:, 1] * (p[0] - poly[:, 0])
    return bool(np.all(c >= 0) or np.all(c <= 0))


def _plate_events(plates, rotation, q, time, limbs, threshold_n):
    """{side: (strikes, offs)} from the plates, and notes about the contacts left out."""
    R = np.eye(3) if rotation is None else np.asarray(rotation, float)
    got = {s: ([], []) for s in limbs}
    notes = []
    for plate in plates:
        up = R[:, int(plate.vertical_axis)]
        # two horizontal axes of the plate's plane, in q's frame
        a = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        H = np.stack([a, np.cross(up, a)])  # [2, 3]
        corners3 = None if plate.corners is None else np.asarray(plate.corners, float) @ R.T
        if corners3 is not None and not np.all(np.isfinite(corners3)):
            corners3 = None
        corners = None if corners3 is None else corners3 @ H.T
        cop3 = None if plate.cop is None else np.asarray(plate.cop, float) @ R.T
        cop = None if cop3 is None else cop3 @ H.T
        surface = corners3.mean(0) @ up if corners3 is not None else None
        if surface is None and cop3 is not None and np.isfinite(cop3).any():
            surface = np.nanmedian(cop3 @ up)
        ptime = np.asarray(plate.time, float)
        for on, off in plate_contacts(plate, threshold_n):
            if not (time[0] <= on <= time[-1]):
                notes.append(f"{plate.name}: a contact at {on:.3f} s, outside the solved frames")
                continue
            feet = {}
            for s, (foot, _, _, _) in limbs.items():
                ankle = np.array([np.interp(on, time, q[:, foot, 3 + k]) for k in range(3)])
                fore = np.array([np.interp(on, time, q[:, foot, 6 + k]) for k in range(3)])
                height = ankle @ up - surface if surface is not None else 0.0
                if not (-_MAX_BELOW_M <= height <= _MAX_ABOVE_M):  # not standing on this plate's surface
                    ankle = np.full(3, np.nan)
                feet[s] = (H @ ankle, H @ (0.5 * (ankle + fore)))
            near = None
            if cop is not None:
                sel = (ptime >= on) & (ptime <= on + 0.05)
                c = cop[sel]
                c = c[np.all(np.isfinite(c), -1)]
                near = c.mean(0) if c.size else None
            if corners is not None:
                over = [s for s, pts in feet.items() if all(np.isfinite(p).all() for p in pts)]
                over = [s for s in over if any(_inside(corners, p) for p in feet[s])]
                if len(over) > 1 and near is not None:
                    over = [min(over, key=lambda s: np.linalg.norm(feet[s][0] - near))]
            elif near is not None:
                d = {s: np.linalg.norm(p[0] - near) for s, p in feet.items() if np.isfinite(p[0]).all()}
                ranked = sorted(d, key=d.get)
                over = ranked[:1] if ranked and d[ranked[0]] <= COP_MAX_DISTANCE_M else []
                if len(ranked) > 1 and over and d[ranked[1]] - d[ranked[0]] < 0.1:
                    over = ranked
            else:
                notes.append(f"{plate.name}: a contact at {on:.3f} s, with neither corners nor centre of pressure")
                continue
            if len(over) != 1:
                why = (
                    "no foot could have made (are the plates in q's laboratory frame? see plates_rotation)"
                    if not over
                    else "either foot could have made"
                )
                notes.append(f"{plate.name}: a contact at {on:.3f} s that {why}, left out")
                continue
            got[over[0]][0].append(on)
            if np.isfinite(off):
                got[over[0]][1].append(off)
    return {s: (np.asarray(h), np.asarray(o)) for s, (h, o) in got.items()}, notes
