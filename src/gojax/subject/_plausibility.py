"""Is a converged fit plausible? The trial's markers against what the static calibration says they should do.

A frame can converge (constraints met, the optimum found) on markers that no rigid segment of
this subject could carry: a static of another subject or session, swapped or mislabelled
markers, a cluster that slipped. :func:`gojax.check_fit` compares the trial with its calibration,
segment by segment, independently of the joint model and of the solver:

``pattern``
    each segment's measured markers against their rigid pattern in the static: the static
    pattern (the markers at the reference pose) is fitted to the frame's visible measured
    markers of the segment by a rigid motion (least squares, Kabsch); the per-marker distance
    left is the pattern residual (mm). Rigid bodies leave only noise and soft-tissue artefact.
    A segment is checked where at least 3 of its measured markers are visible: with 2 the fit
    is free about their axis and leaves one number, their distance, which a wand's or the
    skin's motion along the pair changes as much as a damage does (20 mm over a few frames of
    swing in Plug-in Gait's thigh marker against the knee marker); a segment with fewer than 3
    measured markers is left unchecked (:attr:`FitCheck.unchecked`), and so are the lengths and
    joint gaps it would carry.

    The **virtual** markers (labels ``virtual_...``: the joint centres and landmarks that
    :meth:`Calibration.prepare` adds to lateral-only protocols such as Plug-in Gait) are not
    measured: each is computed, frame by frame, from the proximal segment's markers and a
    regression (Davis hip centre, chord knee and ankle centres). In the distal segment such a
    point moves with the joint's rotation whenever the regression misses the true centre (a
    20 mm miss and 40 degrees of hip flexion move it 14 mm), which is no marker's noise nor a
    damage. They take no part in the check, neither as a marker with a residual nor in a
    segment's fit: Plug-in Gait's thigh (THI, KNE), shank (TIB, ANK) and foot (TOE, HEE), with
    2 measured markers each, are unchecked; its pelvis is.
``length``
    the thigh and shank lengths (hip to knee centre, knee to ankle centre) that the trial's
    markers carry, against the static's: each joint centre is placed from the pattern fit of
    the segment on its other side (the hip centre from the pelvis, the knee centre from the
    shank for the thigh and from the thigh for the shank, the ankle centre from the foot).
``gap``
    each joint centre (hip, knee, ankle) as carried by the pattern fits of the segments on
    both of its sides: the distance between the two (mm) is 0 in the static; a segment whose
    markers turned it over (two markers swapped in a symmetric cluster) opens it wide.

The thresholds come from the data, never from constants tuned to cases. For every quantity
``x`` (one marker's pattern residual, one segment's length) with the walk's robust centre
``med(x)`` (median over the converged frames) and spread ``s_walk``, the larger of
``1.4826 MAD(x)`` and ``(P95(x) - P5(x)) / 3.29`` (both the standard deviation of normal data;
the second keeps a phase of the gait cycle that reaches further than the bulk, such as the
toes' flexion in push-off, inside the spread; a damage in fewer than 5 % of the frames leaves
it unchanged):

* the noise level ``s = sqrt(s_static^2 + s_walk^2 + s_floor^2)``: ``s_static`` is the
  static's own noise, the RMS variation of the marker in its segment over the static frames
  (:attr:`Calibration.marker_spread_mm`; for a length, the root sum of squares of its two
  carrier segments' median marker spreads), ``s_floor`` = :data:`FLOOR_MM` the resolution of
  an optical marker system;
* a **frame** is implausible where ``|x - med(x)| > K s`` (for the pattern residual, which is
  positive, ``x - med(x) > K s``): the frame is an outlier of the trial's own distribution;
* a **trial** is implausible where its centre is beyond the noise: ``med(x) > K s`` for a
  pattern residual or a joint gap (a rigid segment fits its static pattern, and its joint
  centres, to within its noise), or ``|med(L) - L_static| > K s`` for a length. Every converged frame is then implausible.

``K`` = :data:`K_SIGMA` (6: under normal noise a false alarm in about one frame in 10^9 per
quantity; the walk's spread includes its soft-tissue artefact, so real walking does not reach
it, and a mislabelled marker or another subject's static is tens of spreads off).

Both limbs (a :class:`~gojax.subject.BilateralCalibration`): each limb is checked as a single
limb, with its own calibration (its foot, shank, thigh and the pelvis), and the two are combined:
a frame implausible for either limb is implausible, and the findings name the limb ("the left
shank markers ..."; the segments ``"left_shank"``, the lengths ``"left_thigh"``, the joints
``"left_knee"``). The pelvis is in both limbs' checks; a pelvis finding the left limb's check
repeats is given once.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..model import BILATERAL_SEGMENTS, FOOT, PELVIS, SEGMENTS, SHANK, THIGH
from ..solver import IMPLAUSIBLE, SUCCESS
from ._pattern_fit import _carry, _kabsch, _robust, _robust_columns
from ._plugin_gait import VIRTUAL_PREFIX

__all__ = ["FLOOR_MM", "K_SIGMA", "FitCheck", "check_limb"]

#: Spreads (robust standard deviations) beyond which a frame or a trial is implausible.
K_SIGMA = 6.0
#: Resolution of an optical marker system (mm): the smallest noise level assumed.
FLOOR_MM = 0.5
_LIKELY_CAUSES = (
    "a static of another subject or session, swapped or mislabelled markers, a marker cluster that slipped or "
    "was re-attached, or a wrong --units"
)


@dataclass(frozen=True)
class FitCheck:
    """The plausibility of a solved trial (:func:`gojax.check_fit`).

    Attributes:
        result: ``[F]`` the solution's result codes with :data:`gojax.solver.IMPLAUSIBLE`
            where a converged frame is implausible.
        implausible: ``[F]`` bool, converged frames found implausible.
        trial_implausible: the trial as a whole is beyond the static (every converged frame flagged).
        pattern_mm: ``[F, M]`` each marker's rigid-pattern residual (mm; NaN where its
            segment has fewer than 3 visible measured markers, and for virtual markers).
        lengths_mm: ``{"thigh": [F], "shank": [F]}`` lengths carried by the trial's markers (mm).
        static_lengths_mm: the static's thigh and shank lengths (mm).
        gaps_mm: ``{"hip": [F], "knee": [F], "ankle": [F]}`` distance (mm) between the joint
            centre carried by the proximal and by the distal segment's pattern fit (0 in the static).
        thresholds: per quantity (a marker label or a segment length), its ``centre``,
            ``spread``, ``static``, ``noise`` and ``threshold`` (mm), as used.
        reasons: one dict per finding: ``segment``, ``markers``, ``check`` ("pattern",
            "length" or "gap"), ``scope`` ("trial" or "frames"), ``frames`` (count), ``value_mm``,
            ``threshold_mm`` and ``text``.
        unchecked: the segments with fewer than 3 measured (not virtual) markers, whose pattern,
            and the lengths and gaps they would carry, are not checked.
        sides: for both limbs, ``{"right": FitCheck, "left": FitCheck}`` each limb's own check
            (this one combines them: see the module docstring); ``{}`` for one limb.

    For both limbs the segment, length and joint names are prefixed by the limb
    (``"left_shank"``, ``lengths_mm["left_thigh"]``, ``gaps_mm["right_knee"]``; the pelvis is
    ``"pelvis"``), each finding has its ``side``, and ``pattern_mm``'s columns are the bilateral
    model's markers.
    """

    result: np.ndarray
    implausible: np.ndarray
    trial_implausible: bool
    pattern_mm: np.ndarray
    lengths_mm: dict
    static_lengths_mm: dict
    gaps_mm: dict
    thresholds: dict
    reasons: tuple
    unchecked: tuple = ()
    sides: dict = field(default_factory=dict)

    @property
    def n_implausible(self) -> int:
        return int(np.sum(self.implausible))

    def segments(self) -> list:
        """The segments named by the findings, in the model's order."""
        names = {r["segment"] for r in self.reasons}
        return [s for s in (BILATERAL_SEGMENTS if self.sides else SEGMENTS) if s in names]

    def warning(self) -> str:
        """One paragraph for a person: what was found, where, and the likely causes ("" when plausible)."""
        if not self.reasons:
            return ""
        head = (
            "the fit is implausible for the whole trial"
            if self.trial_implausible
            else f"{self.n_implausible} converged frame(s) have an implausible fit"
        )
        body = "; ".join(r["text"] for r in self.reasons[:8]) + (" ..." if len(self.reasons) > 8 else "")
        return f"{head}: {body}. Likely causes: {_LIKELY_CAUSES}"

    def info(self) -> dict:
        """JSON-friendly: counts, the findings and the thresholds (mm), for ``summary.json``."""
        return {
            "implausible_frames": self.n_implausible,
            "trial_implausible": self.trial_implausible,
            "warning": self.warning(),
            "findings": [dict(r) for r in self.reasons],
            "thresholds_mm": {k: {n: float(x) for n, x in v.items()} for k, v in self.thresholds.items()},
            "k_sigma": K_SIGMA,
            "floor_mm": FLOOR_MM,
            "unchecked_segments": list(self.unchecked),
        } | (
            {
                "sides": {
                    side: {"implausible_frames": c.n_implausible, "trial_implausible": c.trial_implausible}
                    for side, c in self.sides.items()
                }
            }
            if self.sides
            else {}
        )

    def apply(self, solution):
        """``solution`` with :attr:`result` as its result codes (``converged`` False where implausible)."""
        res = np.asarray(self.result)
        return dataclasses.replace(solution, result=res, converged=res == SUCCESS)


def _frames_text(frames) -> str:
    frames = np.flatnonzero(frames)
    return ", ".join(map(str, frames[:6])) + (" ..." if frames.size > 6 else "")


def check_limb(calibration, trial, solution, side: str | None = None) -> FitCheck:
    """:func:`gojax.check_fit` of one limb's :class:`~gojax.subject.Calibration`; with ``side``, its
    segments, lengths and joints are named ``f"{side}_thigh"`` ... (the pelvis ``"pelvis"``)."""

    def seg(s: int) -> str:  # a segment's name in the findings
        return SEGMENTS[s] if side is None or s == PELVIS else f"{side}_{SEGMENTS[s]}"

    def named(x: str) -> str:  # a length's or a joint's
        return x if side is None else f"{side}_{x}"

    def said(x: str) -> str:  # in words
        return x.replace("_", " ")

    model = calibration.model
    labels = list(model.marker_labels)
    seg_of = np.asarray(model.marker_segment, int)
    q_ref = np.asarray(calibration.q_ref, float)
    coords = np.asarray(model.marker_coords, float)
    u, rP, rD, w = q_ref[seg_of, 0:3], q_ref[seg_of, 3:6], q_ref[seg_of, 6:9], q_ref[seg_of, 9:12]
    pattern = rP + coords[:, :1] * u + coords[:, 1:2] * (rP - rD) + coords[:, 2:3] * w  # [M, 3] m, static frame
    X = np.asarray(trial.select(labels), float)  # [F, M, 3] m
    vis = np.all(np.isfinite(X), -1)
    F = X.shape[0]
    res = np.asarray(solution.result).copy()
    ok = res == SUCCESS
    spread = {lab: float(calibration.marker_spread_mm.get(lab, 0.0)) for lab in labels}
    # virtual markers are computed from another segment's markers and a regression: not checked
    measured = np.array([not lab.startswith(VIRTUAL_PREFIX) for lab in labels], bool)

    e_mm = np.full((F, len(labels)), np.nan)
    fits = {}  # segment -> its motion (R, cp, cx) and the frames it has (>= 3 markers)
    markers_of = {s: np.flatnonzero((seg_of == s) & measured) for s in range(len(SEGMENTS))}  # measured ones
    unchecked = [seg(s) for s, idx in markers_of.items() if idx.size < 3]
    fitted = {s: idx for s, idx in markers_of.items() if idx.size >= 3}
    if fitted:  # every segment in one fit, its markers padded with invisible ones to the most
        k = max(idx.size for idx in fitted.values())
        P, Xs, V = (
            np.zeros((len(fitted), k, 3)),
            np.full((len(fitted), F, k, 3), np.nan),
            np.zeros((len(fitted), F, k), bool),
        )
        for i, idx in enumerate(fitted.values()):
            P[i, : idx.size], Xs[i, :, : idx.size], V[i, :, : idx.size] = pattern[idx], X[:, idx], vis[:, idx]
        e, R, cp, cx = _kabsch(P, Xs, V)
        for i, (s, idx) in enumerate(fitted.items()):
            e_mm[:, idx] = 1e3 * e[i, :, : idx.size]
            fits[s] = (R[i], cp[i], cx[i], np.isfinite(e[i]).any(1))

    thresholds, reasons = {}, []
    flag = np.zeros(F, bool)
    trial_bad = False
    # rigid patterns, per marker
    for s in range(len(SEGMENTS)):
        name = seg(s)
        idx = markers_of[s]
        trial_markers, frame_markers, frame_hits = [], [], np.zeros(F, bool)
        worst = (0.0, 0.0)
        column = np.where(ok[:, None], e_mm[:, idx], np.nan)
        centres, spreads = _robust_columns(column)
        for i, k in enumerate(idx):
            x = column[:, i]
            med, sd = float(centres[i]), float(spreads[i])
            if not np.isfinite(med):
                continue
            noise = float(np.sqrt(spread[labels[k]] ** 2 + sd**2 + FLOOR_MM**2))
            thr = K_SIGMA * noise
            thresholds[labels[k]] = {
                "centre": med,
                "spread": sd,
                "static": spread[labels[k]],
                "noise": noise,
                "threshold": thr,
            }
            if med > thr:
                trial_markers.append(labels[k])
                worst = max(worst, (med, thr))
            hit = np.isfinite(x) & (x - med > thr)
            if hit.any():
                frame_markers.append(labels[k])
                frame_hits |= hit
        if trial_markers:
            trial_bad = True
            reasons.append(
                {
                    "segment": name,
                    "markers": trial_markers,
                    "check": "pattern",
                    "scope": "trial",
                    "frames": int(ok.sum()),
                    "value_mm": worst[0],
                    "threshold_mm": worst[1],
                    "text": f"the {said(name)} markers {trial_markers} do not keep their rigid pattern of the static "
                    f"(median residual {worst[0]:.1f} mm against a noise threshold of {worst[1]:.1f} mm)",
                }
            )
        elif frame_hits.any():
            flag |= frame_hits
            reasons.append(
                {
                    "segment": name,
                    "markers": frame_markers,
                    "check": "pattern",
                    "scope": "frames",
                    "frames": int(frame_hits.sum()),
                    "value_mm": float(np.nanmax(e_mm[frame_hits][:, [labels.index(m) for m in frame_markers]])),
                    "threshold_mm": min(thresholds[m]["threshold"] for m in frame_markers),
                    "text": f"the {said(name)} markers {frame_markers} leave their rigid pattern of the static in "
                    f"{int(frame_hits.sum())} frame(s) ({_frames_text(frame_hits)})",
                }
            )
    # segment lengths: each end's joint centre carried by the segment on its other side
    hip, knee, ankle = q_ref[THIGH, 3:6], q_ref[THIGH, 6:9], q_ref[SHANK, 6:9]
    static_len = {
        named("thigh"): 1e3 * float(np.linalg.norm(hip - knee)),
        named("shank"): 1e3 * float(np.linalg.norm(knee - ankle)),
    }
    seg_noise = {}
    for s in range(len(SEGMENTS)):
        sp = [spread[labels[k]] for k in markers_of[s]]
        seg_noise[s] = float(np.median(sp)) if sp else 0.0
    lengths = {}
    for length, (a, pa), (b, pb) in (("thigh", (PELVIS, hip), (SHANK, knee)), ("shank", (THIGH, knee), (FOOT, ankle))):
        name = named(length)
        if a not in fits or b not in fits:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ca, cb = _carry(pa, *fits[a][:3]), _carry(pb, *fits[b][:3])
        L = 1e3 * np.linalg.norm(ca - cb, axis=-1)
        L[~(fits[a][3] & fits[b][3])] = np.nan
        lengths[name] = L
        x = np.where(ok, L, np.nan)
        med, sd = _robust(x)
        if not np.isfinite(med):
            continue
        static_sd = float(np.hypot(seg_noise[a], seg_noise[b]))
        noise = float(np.sqrt(static_sd**2 + sd**2 + FLOOR_MM**2))
        thr = K_SIGMA * noise
        thresholds[f"{name} length"] = {
            "centre": med,
            "spread": sd,
            "static": static_sd,
            "noise": noise,
            "threshold": thr,
            "static_length": static_len[name],
        }
        off = med - static_len[name]
        carriers = [said(seg(a)), said(seg(b))]
        markers = [lab for k, lab in enumerate(labels) if seg_of[k] in (a, b) and measured[k]]
        if abs(off) > thr:
            trial_bad = True
            reasons.append(
                {
                    "segment": name,
                    "markers": markers,
                    "check": "length",
                    "scope": "trial",
                    "frames": int(ok.sum()),
                    "value_mm": float(abs(off)),
                    "threshold_mm": thr,
                    "text": f"the {said(name)} is {med:.0f} mm long in this trial (from the {carriers[0]} and "
                    f"{carriers[1]} markers) and {static_len[name]:.0f} mm in the static "
                    f"({abs(off):.0f} mm {'longer' if off > 0 else 'shorter'}; threshold {thr:.1f} mm)",
                }
            )
        else:
            hit = np.isfinite(x) & (np.abs(x - med) > thr)
            if hit.any():
                flag |= hit
                reasons.append(
                    {
                        "segment": name,
                        "markers": markers,
                        "check": "length",
                        "scope": "frames",
                        "frames": int(hit.sum()),
                        "value_mm": float(np.nanmax(np.abs(x[hit] - med))),
                        "threshold_mm": thr,
                        "text": f"the {said(name)} length carried by the {carriers[0]} and {carriers[1]} markers "
                        f"jumps by more than {thr:.1f} mm in {int(hit.sum())} frame(s) ({_frames_text(hit)})",
                    }
                )
    # joint gaps: each joint centre as carried by the segments on both of its sides (0 in the static)
    gaps = {}
    for joint, a, b, centre in (
        ("hip", PELVIS, THIGH, hip),
        ("knee", THIGH, SHANK, knee),
        ("ankle", SHANK, FOOT, ankle),
    ):
        name = named(joint)
        if a not in fits or b not in fits:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            g = 1e3 * np.linalg.norm(_carry(centre, *fits[a][:3]) - _carry(centre, *fits[b][:3]), axis=-1)
        g[~(fits[a][3] & fits[b][3])] = np.nan
        gaps[name] = g
        x = np.where(ok, g, np.nan)
        med, sd = _robust(x)
        if not np.isfinite(med):
            continue
        noise = float(np.sqrt(seg_noise[a] ** 2 + seg_noise[b] ** 2 + sd**2 + FLOOR_MM**2))
        thr = K_SIGMA * noise
        thresholds[f"{name} gap"] = {
            "centre": med,
            "spread": sd,
            "static": float(np.hypot(seg_noise[a], seg_noise[b])),
            "noise": noise,
            "threshold": thr,
        }
        markers = [lab for k, lab in enumerate(labels) if seg_of[k] in (a, b) and measured[k]]
        pair = f"{said(seg(b))} and {said(seg(a))}"
        if med > thr:
            trial_bad = True
            reasons.append(
                {
                    "segment": seg(b),
                    "markers": markers,
                    "check": "gap",
                    "scope": "trial",
                    "frames": int(ok.sum()),
                    "value_mm": med,
                    "threshold_mm": thr,
                    "text": f"the {pair} markers place the {said(name)} centre {med:.0f} mm apart (median; "
                    f"threshold {thr:.1f} mm)",
                }
            )
        else:
            hit = np.isfinite(x) & (x - med > thr)
            if hit.any():
                flag |= hit
                reasons.append(
                    {
                        "segment": seg(b),
                        "markers": markers,
                        "check": "gap",
                        "scope": "frames",
                        "frames": int(hit.sum()),
                        "value_mm": float(np.nanmax(x[hit])),
                        "threshold_mm": thr,
                        "text": f"the {pair} markers place the {said(name)} centre more than {thr:.1f} mm "
                        f"apart in {int(hit.sum())} frame(s) ({_frames_text(hit)})",
                    }
                )
    implausible = ok & (True if trial_bad else flag)
    implausible = np.asarray(implausible, bool)
    res[implausible] = IMPLAUSIBLE
    return FitCheck(
        result=res,
        implausible=implausible,
        trial_implausible=bool(trial_bad),
        pattern_mm=e_mm,
        lengths_mm=lengths,
        static_lengths_mm=static_len,
        gaps_mm=gaps,
        thresholds=thresholds,
        reasons=tuple(reasons),
        unchecked=tuple(unchecked),
    )
