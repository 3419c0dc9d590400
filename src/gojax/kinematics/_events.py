"""Gait events of every side of a model: heel strikes and toe offs, and the gait cycles between them.

:func:`gait_events` finds, for each side the model has (its side for one limb, right and left for
both), the heel strikes (foot strikes, initial contacts) and toe offs (foot offs) of a solved trial,
in seconds on the trial's time base, from the first of these sources that gives a complete cycle
(two strikes) for that side:

1. **file events**: the trial's own events (``Trial.events``, from a C3D EVENT group), keys such as
   ``"Right Foot Strike"``, ``"Left Foot Off"``, ``"Right foot strike"``, ``"RHS"``, ``"LTO"``,
   ``"Right Heel Strike"``, ``"Left Toe Off"``, ``"Right Initial Contact"`` (case and separators
   ignored);
2. **force plates**: each contact on a plate (its vertical force above a threshold, with the rules
   of :func:`gojax.detect_heel_strikes`) is a strike where the force rises and a foot off where it
   falls; it belongs to the side whose foot is over the plate at the strike: with the plate's corners,
   the foot whose ankle centre (or the midpoint of ankle centre and forefoot) lies inside them; without
   corners (an OpenSim ``.mot`` file), the foot whose ankle centre is nearest the centre of pressure
   of the contact's first 50 ms, within :data:`~gojax.kinematics.COP_MAX_DISTANCE_M`. A contact that no foot or both feet
   could have made is left out (and said so in :attr:`GaitEvents.notes`); so is a contact already
   under way at the plate's first sample (its strike was not seen);
3. **kinematics** (Zeni et al. 2008, with the ankle centre for the heel and the toe markers): the
   strike where the ankle centre is farthest anterior of the pelvis centre (the midpoint of the hip
   centres) along the walking direction, the toe off where it is farthest posterior. The walking
   direction is the first column of the trial's progression frame
   (:func:`gojax.kinematics.progression_frame`, the same as ``joint_kinematics(model, q).progression``):
   the pelvis's travel, so a walk along -X (or along any horizontal direction) is handled, and a
   treadmill walk uses the pelvis's anterior axis. An extreme is kept only where the signal is a local
   extreme inside the trial, in an excursion that crosses both the 25 % and the 75 % levels of its
   range (no edge of the trial is taken for an event); its time is refined by a parabola through
   three frames.

A source that gives only one strike for a side is used only where no other gives two. Toe offs come
from the first source, in the same order, that has any for that side (it may differ from the strikes'
source; both are stated). Where file events or plates give the strikes and the kinematics are
available, a span between two consecutive strikes that holds a kinematic strike well inside it (a
strike missed, e.g. a foot that landed beside the plates) is not a cycle.

:func:`cycle_curves` normalises any signal to each complete cycle (0-100 %, 101 points).

Everything is numpy on the host, times in seconds, positions in metres.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .._config import float64
from .._errors import InputError
from ..model._bilateral import limb_indices
from ..model._model import Model
from ._pelvis import progression_frame
from ._plate_events import PLATE_THRESHOLD_N, _plate_events

__all__ = [
    "GaitEvents",
    "GaitCycle",
    "gait_events",
    "cycle_curves",
    "CYCLE_PERCENT",
    "SOURCES",
]

#: The 101 points (0, 1, ..., 100 % of the gait cycle) of :func:`cycle_curves`.
CYCLE_PERCENT = np.linspace(0.0, 100.0, 101)
#: The sources of events, in their order of preference.
SOURCES = ("file events", "force plates", "kinematics (Zeni)")
_MIN_EXCURSION_M = 0.10  # ankle-pelvis excursion below which a trial is not a walk
_EVENT_KEY = re.compile(
    r"(?i)^\s*(?P<side>right|left|r|l)[\s_.:-]*"
    r"(?:(?P<strike>foot[\s_-]*strike|heel[\s_-]*strike|initial[\s_-]*contact|foot[\s_-]*contact|fs|hs|ic)"
    r"|(?P<off>foot[\s_-]*off|toe[\s_-]*off|fo|to))\s*$"
)


class GaitCycle(NamedTuple):
    """One complete gait cycle of one side: from a heel strike to the next (s), with the first toe off
    between them (s, NaN where none was found) and that toe off as a percentage of the cycle."""

    start: float
    end: float
    toe_off: float
    toe_off_percent: float


@dataclass(frozen=True)
class GaitEvents:
    """Heel strikes and toe offs of each side of a trial, and where they came from.

    Attributes:
        strikes: side -> ``[n]`` heel-strike times (s), sorted, inside the trial.
        toe_offs: side -> ``[m]`` toe-off times (s), sorted, inside the trial.
        source: side -> the strikes' source, one of :data:`SOURCES` or ``"none"``.
        toe_off_source: side -> the toe offs' source, one of :data:`SOURCES` or ``"none"``.
        notes: side -> what was passed over or left out, in words (e.g. a plate contact no foot made).
        not_cycles: side -> ``((start, end), ...)`` pairs of consecutive strikes that are not a cycle
            (a strike was missed between them; see the module docstring).
    """

    strikes: dict
    toe_offs: dict
    source: dict
    toe_off_source: dict = field(default_factory=dict)
    notes: dict = field(default_factory=dict)
    not_cycles: dict = field(default_factory=dict)

    @property
    def sides(self) -> tuple[str, ...]:
        """The sides, in the model's order ("right" before "left")."""
        return tuple(self.strikes)

    def cycles(self, side: str) -> tuple[GaitCycle, ...]:
        """The complete cycles of ``side`` (strike to next strike), with the toe off inside each."""
        if side not in self.strikes:
            raise InputError(f"no events for side {side!r}; the sides are {list(self.sides)}")
        hs = np.asarray(self.strikes[side], float)
        to = np.asarray(self.toe_offs.get(side, ()), float)
        skip = {(float(a), float(b)) for a, b in self.not_cycles.get(side, ())}
        out = []
        for a, b in zip(hs[:-1], hs[1:]):
            if (float(a), float(b)) in skip:
                continue
            inside = to[(to > a) & (to < b)]
            t = float(inside[0]) if inside.size else np.nan
            out.append(GaitCycle(float(a), float(b), t, 100.0 * (t - a) / (b - a)))
        return tuple(out)

    def spans(self, side: str) -> np.ndarray:
        """``[n_cycles, 2]`` (start, end) times (s) of the complete cycles of ``side``, for :func:`cycle_curves`."""
        return np.asarray([(c.start, c.end) for c in self.cycles(side)], float).reshape(-1, 2)

    def describe(self, side: str) -> str:
        """One line for a report: the number of cycles and the sources, e.g.
        ``"2 cycles; strikes: file events, toe offs: force plates"``."""
        n = len(self.cycles(side))
        src, tsrc = self.source.get(side, "none"), self.toe_off_source.get(side, "none")
        what = f"{n} cycle{'s' if n != 1 else ''}" if n else f"no complete cycle ({len(self.strikes[side])} strike(s))"
        srcs = f"strikes: {src}" + (f", toe offs: {tsrc}" if tsrc != src else "")
        return f"{what}; {srcs}"


# --------------------------------------------------------------------------- file events


def _file_events(events, side: str):
    """(strikes, toe offs) of ``side`` in a ``{name: times}`` dict, by the key patterns of the module docstring."""
    hs, to = [], []
    for key, times in (events or {}).items():
        m = _EVENT_KEY.match(str(key))
        if not m or not m.group("side").lower().startswith(side[0]):
            continue
        (hs if m.group("strike") else to).extend(np.ravel(np.asarray(times, float)).tolist())
    return np.asarray(hs, float), np.asarray(to, float)


# --------------------------------------------------------------------------- kinematics (Zeni)


def _extremes(t, x, sign):
    """Times of the maxima (``sign`` +1) or minima (-1) of ``x``, one per excursion beyond the 75 %
    level of its range (between crossings of the 25 % level), interior local extremes only, refined
    by a parabola."""
    y = sign * x
    ok = np.isfinite(y)
    lo_v, hi_v = np.percentile(y[ok], [2, 98])
    lo, hi = lo_v + 0.25 * (hi_v - lo_v), lo_v + 0.75 * (hi_v - lo_v)
    out, state, best = [], "start", None
    n = len(y)

    def close(i):
        if 0 < i < n - 1 and ok[i - 1] and ok[i + 1] and y[i] >= y[i - 1] and y[i] >= y[i + 1]:
            y0, y1, y2 = y[i - 1], y[i], y[i + 1]
            den = y0 - 2 * y1 + y2
            off = float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5)) if den != 0 else 0.0
            out.append(t[i] + off * (t[i + 1] - t[i]) if off >= 0 else t[i] + off * (t[i] - t[i - 1]))

    for i in range(n):
        if not ok[i]:
            continue
        if y[i] > hi and state != "high":
            state, best = "high", i
        elif state == "high":
            if y[i] > y[best]:
                best = i
            if y[i] < lo:
                close(best)
                state = "low"
        elif y[i] < lo:
            state = "low"
    if state == "high":
        close(best)  # an excursion cut by the trial's end: kept only where its top is a local maximum inside
    return np.asarray(out, float)


def _kinematic_events(q, time, foot, pelvis, direction):
    """(strikes, toe offs, note) of one side by Zeni's method."""
    x = (q[:, foot, 3:6] - q[:, pelvis, 6:9]) @ direction
    ok = np.isfinite(x)
    if ok.sum() < 5:
        return np.array([]), np.array([]), "fewer than 5 solved frames"
    span = np.ptp(x[ok])
    if span < _MIN_EXCURSION_M:
        return (
            np.array([]),
            np.array([]),
            f"the ankle moves {100 * span:.1f} cm along the walking direction relative to the pelvis: not a walk",
        )
    return _extremes(time, x, +1.0), _extremes(time, x, -1.0), ""


# --------------------------------------------------------------------------- gait_events


def _model_sides(model: Model) -> tuple[str, ...]:
    return ("right", "left") if model.side == "both" else (model.side,)


@float64
def gait_events(
    model: Model,
    q,
    time,
    *,
    events=None,
    plates=None,
    progression=None,
    plates_rotation=None,
    plate_threshold_n: float = PLATE_THRESHOLD_N,
    sources=SOURCES,
) -> GaitEvents:
    """Heel strikes and toe offs of every side of ``model`` in a solved trial (see the module docstring).

    Args:
        model: the solved model, one limb or both (:func:`gojax.model.bilateral_model`).
        q: ``[F, S, 12]`` natural coordinates (m), NaN where unsolved (``Solution.q``).
        time: ``[F]`` seconds, the trial's time base (``trial.time``).
        events: the trial's events ``{name: times in s}`` (``trial.events``), or None.
        plates: :class:`gojax.ForcePlate` list (:func:`gojax.load_force_plates`) on the same time base, or None.
        progression: ``[3, 3]`` progression frame (columns walking direction, up, right, in q's laboratory
            coordinates); default :func:`gojax.kinematics.progression_frame` of the pelvis.
        plates_rotation: ``[3, 3]`` rotation taking the plates' laboratory coordinates to q's
            (new = R @ old): the ``R`` of :func:`gojax.load_standard` when the markers were turned to the
            standard frame and the plates were read from the raw file. Default: the same frame.
        plate_threshold_n: vertical force (N) above which a plate is loaded.
        sources: the sources allowed, among :data:`SOURCES` (their order of preference stays that one),
            e.g. ``("force plates",)`` for the plates' events alone.

    Returns:
        :class:`GaitEvents`, its sides in the model's order.

    Raises:
        InputError: ``q``, ``time`` or ``progression`` of the wrong shape, a time that does not increase,
            an unknown source.
    """
    q = np.asarray(q, float)
    t = np.asarray(time, float)
    if q.ndim != 3 or q.shape[1:] != (model.n_segments, 12):
        raise InputError(f"q must have shape [frames, {model.n_segments}, 12] for this model, got {q.shape}")
    if t.shape != (q.shape[0],):
        raise InputError(f"time must have shape ({q.shape[0]},) (one time per frame of q), got {t.shape}")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise InputError("time must increase strictly")
    bad = [x for x in sources if x not in SOURCES]
    if bad or not sources:
        raise InputError(f"sources must name some of {SOURCES}, got {tuple(sources)}")
    sides = _model_sides(model)
    limbs = {s: limb_indices(model, s) for s in sides}
    half = 0.5 * (np.median(np.diff(t)) if t.size > 1 else 0.0)
    t0, t1 = t[0] - half, t[-1] + half

    def inside(x):
        x = np.asarray(x, float)
        return np.sort(x[np.isfinite(x) & (x >= t0) & (x <= t1)])

    notes = {s: [] for s in sides}
    plate_ev = {}
    if plates and "force plates" in sources:
        plate_ev, plate_notes = _plate_events(plates, plates_rotation, q, t, limbs, plate_threshold_n)
        for s in sides:
            notes[s] += plate_notes
    direction = None
    if "kinematics (Zeni)" not in sources:
        pass
    elif progression is not None:
        P = np.asarray(progression, float)
        if P.shape != (3, 3):
            raise InputError(f"progression must be a [3, 3] frame (columns walking, up, right), got {P.shape}")
        direction = P[:, 0]
    else:
        pelvis = limbs[sides[0]][3]
        P, why = progression_frame(q[:, pelvis])
        if P is None:
            for s in sides:
                notes[s].append(f"no kinematic events: {why}")
        else:
            direction = P[:, 0]

    strikes, offs, source, off_source, not_cycles = {}, {}, {}, {}, {}
    for s in sides:
        cands = []
        if events and "file events" in sources:
            cands.append(("file events", *_file_events(events, s)))
        if s in plate_ev:
            cands.append(("force plates", *plate_ev[s]))
        kin_hs = None
        if direction is not None:
            foot, _, _, pelvis = limbs[s]
            kin_hs, kin_to, why = _kinematic_events(q, t, foot, pelvis, direction)
            if why:
                notes[s].append(f"no kinematic events: {why}")
            cands.append(("kinematics (Zeni)", kin_hs, kin_to))
        cands = [(name, inside(h), inside(o)) for name, h, o in cands]
        chosen = next((c for c in cands if c[1].size >= 2), None) or next((c for c in cands if c[1].size), None)
        for name, h, _ in cands:
            if chosen is not None and name != chosen[0] and h.size and SOURCES.index(name) < SOURCES.index(chosen[0]):
                notes[s].append(f"{name}: {h.size} strike(s), no complete cycle; passed over")
        src, hs = (chosen[0], chosen[1]) if chosen else ("none", np.array([]))
        off_c = next((c for c in cands if c[2].size), None)
        strikes[s], source[s] = hs, src
        offs[s], off_source[s] = (off_c[2], off_c[0]) if off_c else (np.array([]), "none")
        bad = []
        if src != "kinematics (Zeni)" and kin_hs is not None and kin_hs.size:
            for a, b in zip(hs[:-1], hs[1:]):
                m = 0.25 * (b - a)
                if np.any((kin_hs > a + m) & (kin_hs < b - m)):
                    bad.append((float(a), float(b)))
                    notes[s].append(
                        f"{a:.3f}-{b:.3f} s is not one cycle: the kinematics show a strike inside (one was missed)"
                    )
        not_cycles[s] = tuple(bad)
    return GaitEvents(
        strikes=strikes,
        toe_offs=offs,
        source=source,
        toe_off_source=off_source,
        notes={s: tuple(dict.fromkeys(n)) for s, n in notes.items()},
        not_cycles=not_cycles,
    )


# --------------------------------------------------------------------------- cycle curves


@float64
def cycle_curves(time, values, strikes) -> np.ndarray:
    """``values`` normalised to each complete gait cycle: ``[n_cycles, 101, k]`` on 0, 1, ..., 100 %
    (:data:`CYCLE_PERCENT`) of the cycle, linearly interpolated in time.

    Args:
        time: ``[F]`` seconds.
        values: ``[F, k]`` (or ``[F]``, which gives ``[n_cycles, 101]``), NaN where unknown: a NaN
            frame makes the points of the cycle between its neighbours NaN (nothing is filled in).
        strikes: ``[n]`` sorted heel-strike times (s), a cycle between each two consecutive ones, or
            ``[n, 2]`` (start, end) spans (:meth:`GaitEvents.spans`). A cycle not wholly inside
            ``time`` is left out.

    Returns:
        ``[n_cycles, 101, k]`` (``n_cycles`` may be 0).
    """
    t = np.asarray(time, float)
    v = np.asarray(values, float)
    flat = v.ndim == 1
    v = v[:, None] if flat else v
    if v.ndim != 2 or v.shape[0] != t.shape[0]:
        raise InputError(f"values must be [frames, k] with {t.shape[0]} frames (one per time), got {v.shape}")
    s = np.asarray(strikes, float)
    spans = s.reshape(-1, 2) if s.ndim == 2 else np.stack([s[:-1], s[1:]], -1) if s.size >= 2 else np.zeros((0, 2))
    eps = 1e-9
    out = []
    for a, b in spans:
        if not (b > a and a >= t[0] - eps and b <= t[-1] + eps):
            continue
        when = a + CYCLE_PERCENT / 100.0 * (b - a)
        out.append(np.stack([np.interp(when, t, v[:, k]) for k in range(v.shape[1])], -1))
    curves = np.stack(out) if out else np.zeros((0, CYCLE_PERCENT.size, v.shape[1]))
    return curves[..., 0] if flat else curves
