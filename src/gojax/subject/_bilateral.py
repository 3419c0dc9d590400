"""Both lower limbs calibrated on one static, with one pelvis (:func:`calibrate_static` with ``side="both"``).

Each limb is calibrated as in the single-limb case (its landmarks, its joint centres, its joint
model), on the same static frames where the static is a static; a dynamic trial without a static
calibrates each limb on its own quiet window (its mid-stance). The two are then joined by
:func:`gojax.model.bilateral_model`: the pelvis (its shape, markers and pose) is the right
calibration's, and the left hip centre, found in the left calibration's pelvis, is carried into
that pelvis through the pelvis's orthonormal frame (the two pelvises are the same landmarks; on
common frames they coincide and the hip point is unchanged to rounding). The joined model weights
the pelvis markers :data:`PELVIS_MARKER_WEIGHT` (the pelvis follows its bony markers, not the two
thighs' soft tissue).

:func:`calibrate_limbs` is the forgiving form (``gojax solve``'s default): both limbs where the
static and the trial's labels have the markers of both, else the one limb they have, with what the
other lacks in words. :func:`static_limbs` says which limbs a static has the landmarks of.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from .._config import float64
from .._errors import InputError, MarkerSetError, SubjectError
from ..data import Trial
from ..geometry import point, point_coordinates, segment_frame
from ..model import (
    BILATERAL_SEGMENTS,
    FOOT,
    LEFT_LIMB,
    PELVIS,
    RIGHT_LIMB,
    SHANK,
    THIGH,
    Model,
    Spherical,
    bilateral_model,
)
from ..solver import IMPLAUSIBLE
from ._detection import get_markerset
from ._labels import read_labels
from ._marker_checks import select_markers
from ._markersets import match_labels
from ._plausibility import FitCheck
from ._plugin_gait import VIRTUAL_PREFIX
from ._protocols import MARKERSETS
from ._static import Calibration, _resolve, calibrate_limb, prepared_trial
from ._trials import centroid_travel, rename_labels

__all__ = [
    "BilateralCalibration",
    "PELVIS_MARKER_WEIGHT",
    "calibrate_limbs",
    "combined_fit_check",
    "per_side",
    "static_limbs",
]

_SIDES = ("right", "left")


def per_side(value, what: str) -> dict:
    """``{"right": ..., "left": ...}`` from one value for both sides or a mapping with those keys."""
    if isinstance(value, Mapping) and set(value) & {"right", "left"}:
        unknown = sorted(set(value) - {"right", "left"})
        if unknown or set(value) != {"right", "left"}:
            raise InputError(
                f"{what} for both limbs: give one value, or a mapping with the keys 'right' and 'left' "
                f"(got the keys {sorted(value)})"
            )
        return dict(value)
    return {"right": value, "left": value}


@dataclass(frozen=True)
class BilateralCalibration:
    """A model of both lower limbs and how it was obtained.

    Attributes:
        model: the seven-segment :class:`~gojax.model.Model` (:func:`gojax.model.bilateral_model`).
        right, left: each limb's single-limb :class:`~gojax.subject.Calibration` (its landmarks,
            joint centres, marker spreads and notes); ``right.model`` and ``left.model`` are the
            single-limb models that were joined.
        joints: ``{"right": ..., "left": ...}`` the joint model of each limb.
        q_ref: ``[7, 12]`` reference pose (m, laboratory frame): the right calibration's foot,
            shank, thigh and pelvis, then the left one's thigh, shank and foot.
    """

    model: Model
    right: Calibration
    left: Calibration
    joints: dict
    q_ref: np.ndarray

    side = "both"

    @property
    def sides(self) -> dict:
        """``{"right": Calibration, "left": Calibration}``."""
        return {"right": self.right, "left": self.left}

    @property
    def markerset(self):
        """The right limb's resolved marker set (the pelvis and right limb roles)."""
        return self.right.markerset

    @property
    def static_name(self) -> str:
        return self.right.static_name

    @property
    def notes(self) -> tuple:
        return tuple(dict.fromkeys(self.right.notes + self.left.notes))

    @property
    def marker_spread_mm(self) -> dict:
        return {**self.left.marker_spread_mm, **self.right.marker_spread_mm}

    @property
    def virtual(self) -> tuple:
        seen, out = set(), []
        for vp in self.right.virtual + self.left.virtual:
            if vp.label not in seen:
                seen.add(vp.label)
                out.append(vp)
        return tuple(out)

    @property
    def plugin_gait(self):
        return self.right.plugin_gait

    def model_for(self, labels) -> Model:
        """The model restricted to the markers among ``labels`` (a trial's labels)."""
        return select_markers(self.model, labels)

    def prepare(self, trial: Trial) -> Trial:
        """``trial`` with its labels renamed to the model's and the virtual joint-centre markers of
        both limbs added (see :meth:`gojax.subject.Calibration.prepare`)."""
        return prepared_trial(trial, self.model, self.virtual)

    def info(self) -> dict:
        """JSON-friendly description: each limb's :meth:`~gojax.subject.Calibration.info`, and the
        markers whose least-squares weight is not 1."""
        weights = zip(self.model.marker_labels, np.asarray(self.model.marker_weights).tolist())
        return {
            "side": "both",
            "joints": dict(self.joints),
            "static": self.static_name,
            "markerset": self.markerset.name,
            "marker_weights": {lab: w for lab, w in weights if w != 1.0},
            "right": self.right.info(),
            "left": self.left.info(),
            "notes": list(self.notes),
        }


def _carried_hip(left_model: Model, q_left, q_right) -> Model:
    """The left model with its hip centre re-expressed in the right calibration's pelvis."""
    R_l, o_l = segment_frame(np.asarray(q_left[PELVIS], float), "uv")
    R_r, o_r = segment_frame(np.asarray(q_right[PELVIS], float), "uv")
    joints = []
    for j in left_model.joints:
        cons = []
        for c in j.constraints:
            if PELVIS in c.segments:
                if not (isinstance(c, Spherical) and c.proximal == PELVIS):
                    raise InputError(
                        f"the left {j.name} constrains the pelvis with a {type(c).__name__}: only a spherical "
                        "hip can share the pelvis of both limbs"
                    )
                p = point(np.asarray(q_left[PELVIS], float), np.asarray(c.proximal_point, float))
                local = R_l.T @ (p - o_l)
                c = replace(c, proximal_point=point_coordinates(np.asarray(q_right[PELVIS], float), R_r @ local + o_r))
            cons.append(c)
        joints.append(replace(j, constraints=tuple(cons)))
    return replace(left_model, joints=tuple(joints))


def _calibrate_limb(static: Trial, side: str, joints: dict, markerset, functional: dict, frames, right, **options):
    """One limb of ``static`` by :func:`calibrate_static`; the left one on the right one's static
    frames (``right``, its Calibration, when there is one) where the static is a static."""
    if side == "left" and right is not None and isinstance(frames, str) and frames in ("auto", "all"):
        renamed = rename_labels(static, right.markerset.rename)
        pelvis = [right.markerset.landmarks[k] for k in ("RASIS", "LASIS")]
        if frames == "all" or centroid_travel(renamed, pelvis) <= 0.25:  # a static: the right one's frames
            frames = right.static_frames
    return calibrate_limb(static, joints[side], side, markerset, functional[side], frames=frames, **options)


def _sided(cal: Calibration, side: str) -> Calibration:
    """``cal`` with its virtual markers (the joint centres of a lateral-only protocol, such as Plug-in
    Gait's, :mod:`gojax.subject._plugin_gait`) named for its limb, ``virtual_AJC`` ->
    ``virtual_left_AJC``: both limbs' are in one trial and one model."""

    def named(lab: str) -> str:
        return f"{VIRTUAL_PREFIX}{side}_{lab[len(VIRTUAL_PREFIX) :]}" if lab.startswith(VIRTUAL_PREFIX) else lab

    if not any(lab.startswith(VIRTUAL_PREFIX) for lab in cal.model.marker_labels) and not cal.virtual:
        return cal
    ms = cal.markerset
    ms = replace(
        ms,
        landmarks={r: named(lab) for r, lab in ms.landmarks.items()},
        segments={seg: tuple(named(lab) for lab in labs) for seg, labs in ms.segments.items()},
        roles={named(lab): r for lab, r in ms.roles.items()},
    )
    virtual = tuple(
        replace(vp, label=named(vp.label), source_labels=tuple(named(lab) for lab in vp.source_labels))
        for vp in cal.virtual
    )
    return replace(
        cal,
        model=replace(cal.model, marker_labels=tuple(named(lab) for lab in cal.model.marker_labels)),
        markerset=ms,
        virtual=virtual,
        marker_spread_mm={named(lab): v for lab, v in cal.marker_spread_mm.items()},
    )


#: Weight of each pelvis marker in the bilateral model's least squares (every other marker's is 1;
#: ``weights={label: w}`` of :func:`gojax.calibrate_static` overrides it). The pelvis markers lie on
#: bone (ASIS, PSIS, sacrum), while the thighs' move with soft tissue (16 mm RMS on OpenSim's
#: subject01): at equal weights the two thighs pull the one pelvis 9-11 mm RMS off its three markers,
#: about 3 deg, and its obliquity has r = 0.35 with the inter-ASIS line's own (SSS, subject01); at 10,
#: the weight of OpenSim's shipped gait2354 setup for the same markers, 2-3 mm and r = 0.93
#: (tests/test_bilateral_real.py). The single-limb model keeps the seed's equal weights.
PELVIS_MARKER_WEIGHT = 10.0


def _pelvis_weighted(model: Model, weights: dict | None) -> Model:
    """``model`` with :data:`PELVIS_MARKER_WEIGHT` on its pelvis markers, except those that ``weights``
    (the caller's) sets and virtual points."""
    given = set(weights or ())
    pelvis = {
        lab: PELVIS_MARKER_WEIGHT
        for lab, s in zip(model.marker_labels, model.marker_segment)
        if s == PELVIS and lab not in given and not lab.startswith(VIRTUAL_PREFIX)
    }
    return model.with_weights(pelvis) if pelvis else model


def _joined(right: Calibration, left: Calibration, joints: dict, weights: dict | None) -> BilateralCalibration:
    right, left = _sided(right, "right"), _sided(left, "left")
    left_model = _carried_hip(left.model, left.q_ref, right.q_ref)
    model = _pelvis_weighted(bilateral_model(right.model, left_model), weights)
    q_ref = np.empty((7, 12))
    q_ref[list(RIGHT_LIMB)] = right.q_ref
    q_ref[list(LEFT_LIMB[:3])] = left.q_ref[:3]
    return BilateralCalibration(model=model, right=right, left=left, joints=joints, q_ref=q_ref)


@float64
def calibrate_bilateral(static: Trial, joints, markerset, functional, *, frames, **options) -> BilateralCalibration:
    """Both limbs of ``static`` (a loaded :class:`~gojax.Trial`, metres), each by
    :func:`gojax.calibrate_static`; ``joints`` and ``functional`` are one value for both limbs or
    ``{"right": ..., "left": ...}``. See the module docstring."""

    joints = per_side(joints, "joints")
    functional = per_side(functional or {}, "functional")
    right = _calibrate_limb(static, "right", joints, markerset, functional, frames, None, **options)
    left = _calibrate_limb(static, "left", joints, markerset, functional, frames, right, **options)
    return _joined(right, left, joints, options.get("weights"))


#: The limb landmarks a model needs, in words (alternatives: "MFE or THI" for lateral-only protocols).
_LIMB_LANDMARKS = ("LFE", "MFE or THI", "LM", "MM or TIB", "MH1/MH5/TOE")


def _with_data(trial: Trial) -> list:
    ok = np.all(np.isfinite(np.asarray(trial.markers)), -1).any(0) if trial.n_frames else ()
    return [lab for lab, k in zip(trial.labels, ok) if k]


def _static_lacks(static: Trial, side: str, markerset, other: str | None) -> str:
    """What ``static`` lacks for ``side``'s limb, in words: the labels that the marker set (given, or
    the built-in one that the other limb was read with) expects there, else the landmark roles that
    its labels do not give."""
    labels = _with_data(static)
    name = markerset if markerset is not None else (other if other in MARKERSETS else None)
    if name is not None:
        try:
            missing = list(get_markerset(name).resolve(side, labels).missing)
        except MarkerSetError:
            missing = []
        if missing:
            more = f" and {len(missing) - 12} more" if len(missing) > 12 else ""
            return f"the {side} limb's markers {missing[:12]}{more} (marker set {get_markerset(name).name!r})"
    found = read_labels(labels).landmarks(side)
    lacking = [n for n in _LIMB_LANDMARKS if not any(a in found for a in n.replace(" or ", "/").split("/"))]
    return f"the {side} limb's landmarks {', '.join(lacking) or '(see the error of --side ' + side + ')'}"


def static_limbs(static: Trial, markerset=None) -> tuple[dict, dict]:
    """The limbs whose landmarks ``static`` (a loaded :class:`~gojax.Trial`) has.

    Returns:
        ``(found, lacking)``: ``{side: ResolvedMarkerSet}`` for each limb it has (the marker set
        resolved for that limb, as :func:`gojax.calibrate_static` reads it) and ``{side: what it
        lacks, in words}`` for the others (e.g. ``"the left limb's markers ['L.Knee.Lat', ...]"``).

    Raises:
        MarkerSetError: the right limb's error when it has neither limb's landmarks (its pelvis
            markers missing, or labels no marker set reads).
    """
    found, errors = {}, {}
    for side in _SIDES:
        try:
            found[side] = _resolve(static, side, markerset)[0]
        except MarkerSetError as e:
            errors[side] = e
    if not found:
        raise errors["right"]
    other = next(iter(found.values())).name
    return found, {side: _static_lacks(static, side, markerset, other) for side in errors}


def _trial_lacks(calibration: Calibration, labels, side: str, error: Exception) -> str:
    """What ``labels`` (a trial's) lack of ``side``'s limb as ``calibration`` (from the static alone)
    has it, in words: the segments left with fewer than 3 measured markers, and those markers."""
    model = calibration.model
    have = match_labels(list(model.marker_labels), list(labels))
    short = []
    for s, name in ((FOOT, "foot"), (SHANK, "shank"), (THIGH, "thigh")):
        labs = [
            lab
            for lab, k in zip(model.marker_labels, model.marker_segment)
            if k == s and not lab.startswith(VIRTUAL_PREFIX)
        ]
        n = sum(lab in have for lab in labs)
        if n < 3:
            short.append(f"{n} of the static's {side} {name} markers {labs}")
    if not short:
        return str(error)
    return f"the {side} limb's markers (the trial has {', '.join(short)}; at least 3 each)"


@float64  # as every public computation, whatever the process default (gojax.configure)
def calibrate_limbs(
    static: Trial, joints, markerset=None, functional=None, *, labels=None, frames="auto", **options
) -> tuple:
    """Both limbs where ``static`` and ``labels`` (a trial's) have the markers of both, else the one
    limb they have: ``gojax solve``'s default.

    Each limb is calibrated by :func:`gojax.calibrate_static` (``options``: its keywords), as
    :func:`gojax.calibrate_static` with ``side="both"`` does; a limb is left out when the static lacks
    its landmarks (a :class:`~gojax.MarkerSetError` for it alone), or when the static calibrates it
    but ``labels`` lack its markers (too few on its thigh, shank or foot).

    Returns:
        ``(calibration, lacking)``: a :class:`BilateralCalibration` and ``{}``, or the one limb's
        :class:`~gojax.subject.Calibration` and ``{other side: what it lacks, in words}``.

    Raises:
        MarkerSetError, SubjectError: the right limb's error where neither limb can be calibrated,
            and any error of a limb that is not a lack of its markers (implausible sizes, no usable
            static frame...).
    """
    joints = per_side(joints, "joints")
    functional = per_side(functional or {}, "functional")
    cals, errors, lacking = {}, {}, {}
    for side in _SIDES:
        try:
            cals[side] = _calibrate_limb(
                static, side, joints, markerset, functional, frames, cals.get("right"), labels=labels, **options
            )
        except MarkerSetError as e:  # the static lacks this limb's landmarks
            errors[side] = e
        except SubjectError as e:
            if labels is None:
                raise
            try:  # calibrated on the static alone: the trial's labels lack this limb's markers
                alone = _calibrate_limb(
                    static, side, joints, markerset, functional, frames, cals.get("right"), **options
                )
            except (MarkerSetError, SubjectError):
                raise e from None
            errors[side] = e
            lacking[side] = _trial_lacks(alone, labels, side, e)
    if not cals:
        raise errors["right"]
    if len(cals) == 2:
        return _joined(cals["right"], cals["left"], joints, options.get("weights")), {}
    cal = next(iter(cals.values()))
    for s in errors:
        lacking.setdefault(s, _static_lacks(static, s, markerset, cal.markerset.name))
    return cal, lacking


def combined_fit_check(checks: dict, calibration: BilateralCalibration) -> FitCheck:
    """One :class:`~gojax.subject.FitCheck` of both limbs from each limb's own
    (``{"right": ..., "left": ...}``, :func:`gojax.check_fit` of ``calibration.right`` and ``.left``
    with the limb's names): a frame implausible for either limb is implausible; each finding gets
    its ``side``; a pelvis finding the left limb's check repeats (the same check, markers and
    frames) is given once (see :mod:`gojax.subject._plausibility`)."""
    right, left = checks["right"], checks["left"]
    implausible = right.implausible | left.implausible
    result = np.where(implausible, IMPLAUSIBLE, right.result)
    columns = {}
    for side in ("left", "right"):  # the pelvis markers' columns from the right limb's check
        for k, lab in enumerate(calibration.sides[side].model.marker_labels):
            columns[lab] = checks[side].pattern_mm[:, k]
    labels = calibration.model.marker_labels
    pattern = np.stack([columns[lab] for lab in labels], -1) if labels else np.zeros((result.size, 0))

    def same(r):  # a pelvis finding: the same markers and frames in either limb's check
        return (r["check"], r["scope"], tuple(r["markers"]), r["frames"])

    reasons = [dict(r, side="right") for r in right.reasons]
    seen = {same(r) for r in right.reasons if r["segment"] == "pelvis"}
    reasons += [dict(r, side="left") for r in left.reasons if not (r["segment"] == "pelvis" and same(r) in seen)]
    unchecked = set(right.unchecked) | set(left.unchecked)
    return FitCheck(
        result=result,
        implausible=implausible,
        trial_implausible=right.trial_implausible or left.trial_implausible,
        pattern_mm=pattern,
        lengths_mm={**right.lengths_mm, **left.lengths_mm},
        static_lengths_mm={**right.static_lengths_mm, **left.static_lengths_mm},
        gaps_mm={**right.gaps_mm, **left.gaps_mm},
        thresholds={**left.thresholds, **right.thresholds},
        reasons=tuple(reasons),
        unchecked=tuple(s for s in BILATERAL_SEGMENTS if s in unchecked),
        sides=dict(checks),
    )
