"""The Plug-in Gait / CGM joint centres for protocols without medial markers, and the virtual
landmarks and points that let the seven joint models and the JCS work as with medial markers.

Plug-in Gait, CGM, Helen Hayes and Codamotion protocols place only lateral knee and ankle
markers. The joint centres then follow the published construction (Davis et al. 1991, Hum
Mov Sci 10:575; Kadaba et al. 1990; the Vicon Plug-in Gait reference guide; the formulas as
implemented openly in pyCGM, cadop/pyCGM, and pyCGM2, Leboeuf et al.):

* **hip centre** (:func:`davis_hip_centres`), in the pelvis frame (origin mid-ASIS, x anterior,
  y up, z right here), mm: ``C = 0.115 L - 15.3`` (L the mean leg length), ``theta = 0.5``,
  ``beta = 0.314`` rad, ``X = (-AT - r) cos(beta) + C cos(theta) sin(beta)``,
  ``Y = (-AT - r) sin(beta) - C cos(theta) cos(beta)``, ``Z = +-(IAD / 2 - C sin(theta))``,
  with AT the ASIS-trochanter distance (``0.1288 L - 48.56`` when not measured), IAD the
  inter-ASIS distance and r the marker radius; or Harrington et al. 2007 (``hip="harrington"``);
* **knee centre** (:func:`chord_centre`, Vicon's "chord" function): the point J in the plane of the
  hip centre H, the knee marker K and the thigh marker T, on the side of line KH away from T, at
  ``|J - K| = (KneeWidth + MarkerDiameter) / 2`` with a right angle ``H-J-K``;
* **ankle centre**: the same from the knee centre, the ankle marker and the tibia marker with
  ``(AnkleWidth + MarkerDiameter) / 2``;
* a **knee alignment device** (KAX, KD1, KD2: the tips of three orthogonal arms of equal length)
  replaces the knee marker by the point on the device's axis at the skin (:func:`kad_knee_marker`)
  and the thigh marker by KAX, so that the device sets the knee axis (pyCGM2's KAD calibration).

The chord construction makes ``K - J`` perpendicular to the thigh's long axis, so Plug-in
Gait's knee flexion axis is ``K - J``; the medial epicondyle is then the virtual landmark
``2 J - K`` (the lateral marker mirrored through the centre along the axis), and the medial
malleolus likewise (:func:`plugin_gait_landmarks`). The static's epicondyle midpoint and
axis are then exactly Plug-in Gait's knee centre and axis.

Protocols with two markers on a segment (Plug-in Gait's thigh: THI, KNE) get the proximal joint
centre as a third, virtual marker of the segment, as Plug-in Gait defines its segments (thigh
from hip centre, thigh and knee markers; shank from knee centre, tibia and ankle markers;
foot from ankle centre and toe marker): :class:`VirtualPoint` places it in every frame of a
trial by rigid registration of the proximal segment's static points (Soederkvist & Wedin 1993).
Metres, laboratory frame, throughout.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, replace

import numpy as np

from .._errors import SubjectError
from ..data import Trial
from ._landmarks import harrington_hip_centres, pelvis_axes, side_sign, unit
from ._markersets import ResolvedMarkerSet

__all__ = [
    "VIRTUAL_PREFIX",
    "VirtualPoint",
    "add_virtual_points",
    "lateral_only",
    "virtual_points",
    "chord_centre",
    "davis_hip_centres",
    "kad_knee_marker",
    "plugin_gait_landmarks",
    "register_points",
]

#: Label prefix of the virtual landmarks and joint centres gojax adds to a trial.
VIRTUAL_PREFIX = "virtual_"

_THETA, _BETA = 0.500000178813934, 0.314000427722931
#: Base plate between the KAD's axis point and the skin (m), as pyCGM2 assumes.
KAD_BASE_PLATE_M = 0.002


def davis_hip_centres(lm: dict, leg_length, asis_trochanter, inter_asis, marker_radius: float):
    """Right and left hip centres ``[F, 3]`` (m) by the Davis et al. 1991 / Plug-in Gait regression.

    Args:
        lm: roles RASIS, LASIS and SACRUM or RPSIS+LPSIS -> ``[F, 3]`` (m).
        leg_length: ``(right, left)`` leg lengths (m); their mean enters ``C``.
        asis_trochanter: ``(right, left)`` ASIS-trochanter distances (m).
        inter_asis: inter-ASIS distance (m); None: between the ASIS markers (their mean over frames).
        marker_radius: m.
    """
    origin, x, y, z, pw, _ = pelvis_axes(lm)
    if inter_asis is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            inter_asis = float(np.nanmean(pw))
    L = 1e3 * 0.5 * (leg_length[0] + leg_length[1])
    C = 0.115 * L - 15.3
    r, aa = 1e3 * marker_radius, 1e3 * inter_asis / 2.0
    out = []
    for at, sgn in ((asis_trochanter[0], 1.0), (asis_trochanter[1], -1.0)):
        at = 1e3 * at
        hx = (-at - r) * np.cos(_BETA) + C * np.cos(_THETA) * np.sin(_BETA)
        hy = (-at - r) * np.sin(_BETA) - C * np.cos(_THETA) * np.cos(_BETA)
        hz = sgn * (aa - C * np.sin(_THETA))
        out.append(origin + 1e-3 * (hx * x + hy * y + hz * z))
    return out[0], out[1]


def chord_centre(joint_marker, proximal_centre, stick_marker, offset):
    """Vicon's chord function: the joint centre ``[F, 3]`` (m).

    The point J in the plane of ``joint_marker`` K, ``proximal_centre`` H and ``stick_marker`` T,
    on the side of line KH away from T, with ``|J - K| = offset`` and ``(H - J) . (K - J) = 0``
    (Plug-in Gait's knee and ankle centres; ``offset`` = (width + marker diameter) / 2, m).
    Closed form (pyCGM2's ``VCMJointCentre`` with no offset angle): with ``X = H - K`` and
    ``E = unit(X x (X x (T - K)))``, ``J = K + offset (offset / |X|^2) X + offset sqrt(1 - offset^2 / |X|^2) E``.
    """
    K, H, T = (np.asarray(a, float) for a in (joint_marker, proximal_centre, stick_marker))
    X = H - K
    P = np.cross(X, T - K)
    E = unit(np.cross(X, P))
    x2 = np.sum(X * X, -1, keepdims=True)
    m = np.clip(1.0 - offset**2 / x2, 0.0, None)
    return K + offset * (offset / x2) * X + offset * np.sqrt(m) * E


def kad_knee_marker(kax, kd1, kd2, towards, skin: float):
    """The knee point ``[F, 3]`` (m) that a knee alignment device marks: on the device's axis
    (through KAX and the arms' common vertex O), ``skin`` (m) beyond O towards the knee.

    KAX, KD1, KD2 are the tips of three orthogonal arms of equal length a (pairwise
    ``a sqrt 2`` apart); O lies ``a / sqrt 3`` from the tips' centroid along the triangle's
    normal, on the side of ``towards`` (the hip centre: the device is on the lateral knee).
    """
    kax, kd1, kd2 = (np.asarray(a, float) for a in (kax, kd1, kd2))
    a = np.mean(
        [np.linalg.norm(kax - kd1, axis=-1), np.linalg.norm(kax - kd2, axis=-1), np.linalg.norm(kd1 - kd2, axis=-1)],
        axis=0,
    )
    a = a[..., None] / np.sqrt(2.0)
    n = unit(np.cross(kd2 - kd1, kax - kd1))
    centroid = (kax + kd1 + kd2) / 3.0
    o1, o2 = centroid + n * a / np.sqrt(3.0), centroid - n * a / np.sqrt(3.0)
    towards = np.asarray(towards, float)
    closer = np.linalg.norm(o1 - towards, axis=-1, keepdims=True) <= np.linalg.norm(
        o2 - towards, axis=-1, keepdims=True
    )
    vertex = np.where(closer, o1, o2)
    return vertex + unit(vertex - kax) * skin


def _stick(static: Trial, candidates, proximal, joint_marker, lateral, what: str, notes: list):
    """The technical marker whose offset from the line proximal-joint marker points most laterally
    (Plug-in Gait's thigh or tibia wand), ``[F, 3]``; a point 0.1 m lateral of the joint marker
    when none is lateral (anterior wands, clusters)."""
    best, best_cos = None, 0.0
    for lab in candidates:
        p = static.select([lab])[:, 0]
        d = unit(proximal - joint_marker)
        off = p - joint_marker
        off = off - np.sum(off * d, -1, keepdims=True) * d
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            c = float(np.nanmean(np.sum(unit(off) * lateral, -1)))
        if np.isfinite(c) and c > best_cos:
            best, best_cos = lab, c
    if best is not None and best_cos >= 0.7:
        return static.select([best])[:, 0], best
    notes.append(
        f"no lateral {what} marker among {list(candidates)}: the {what} plane of the chord construction "
        "taken through the pelvis's lateral axis"
    )
    return joint_marker + 0.1 * lateral, "pelvis lateral axis"


def _find_kad(labels, side: str):
    """Labels of the knee alignment device's KAX, KD1, KD2 for ``side`` (any case, subject prefix), or None."""
    s = "R" if side == "right" else "L"
    found = {}
    for lab in labels:
        key = re.sub(r"[\s_.\-]", "", str(lab).split(":")[-1]).upper()
        for k in ("KAX", "KD1", "KD2"):
            if key in (s + k, k + s):
                found[k] = lab
    return tuple(found[k] for k in ("KAX", "KD1", "KD2")) if len(found) == 3 else None


def plugin_gait_landmarks(
    static: Trial, lm: dict, side: str, values: dict, tech: dict, hip: str, notes: list, lm_labels=None
) -> dict:
    """Plug-in Gait joint centres and virtual medial landmarks in every frame of ``static``.

    Args:
        static: the trial (m), labels as resolved.
        lm: landmark roles -> ``[F, 3]`` (pelvis, LFE, LM at least).
        side: "right" or "left".
        values: the side's measurements (m; :meth:`~gojax.data.SubjectMeasurements.complete`), plus
            ``"other_leg_length"`` and ``"other_asis_trochanter"`` for the hip regression.
        tech: ``{"thigh": labels, "shank": labels}`` of the technical markers (wand candidates).
        hip: "davis" or "harrington".
        notes: appended with what was decided.
        lm_labels: role -> label (the knee alignment device's KAX, KD1, KD2 roles when named).

    Returns:
        ``{"HJC", "KJC", "AJC", "MFE", "MM": [F, 3]}`` (only the knee or the ankle part when the
        static has the medial epicondyle or malleolus), ``"knee_stick"``, ``"ankle_stick"``, ``"kad"``.
    """
    lm_labels = lm_labels or {}
    sgn = side_sign(side)
    _, _, _, z, _, _ = pelvis_axes(lm)
    lateral = sgn * z
    radius = 0.5 * values["marker_diameter"]
    if hip == "harrington":
        hr, hl, _, _ = harrington_hip_centres(lm)
    else:
        legs = (values["leg_length"], values["other_leg_length"])
        ats = (values["asis_trochanter"], values["other_asis_trochanter"])
        if side == "left":
            legs, ats = legs[::-1], ats[::-1]
        hr, hl = davis_hip_centres(lm, legs, ats, values["inter_asis"], radius)
    out = {"HJC": hr if side == "right" else hl, "kad": None}
    if "MFE" in lm:
        out["KJC"] = 0.5 * (lm["LFE"] + lm["MFE"])
    else:
        kad = (
            tuple(lm_labels[k] for k in ("KAX", "KD1", "KD2"))
            if all(k in lm_labels for k in ("KAX", "KD1", "KD2"))
            else None
        )
        kad = kad or _find_kad(static.labels, side)
        knee_offset = 0.5 * (values["knee_width"] + values["marker_diameter"])
        kne = lm.get("LFE", np.full_like(out["HJC"], np.nan))
        stick, stick_label = _stick(static, tech.get("thigh", ()), out["HJC"], kne, lateral, "thigh", notes)
        if kad is not None and np.isfinite(static.select(list(kad))).all(-1).all(-1).any():
            kax, kd1, kd2 = (static.select([lab])[:, 0] for lab in kad)
            kad_kne = kad_knee_marker(kax, kd1, kd2, out["HJC"], radius + KAD_BASE_PLATE_M)
            seen = np.all(np.isfinite(kad_kne), -1, keepdims=True)  # frames with the device; the others: KNE, THI
            kne, stick = np.where(seen, kad_kne, kne), np.where(seen, kax, stick)
            stick_label = f"{kad[0]} (where the device is seen), else {stick_label}"
            out["kad"] = list(kad)
            notes.append(f"knee alignment device {list(kad)} sets the knee axis")
        out["KJC"] = chord_centre(kne, out["HJC"], stick, knee_offset)
        out["LFE"] = kne
        out["MFE"] = 2.0 * out["KJC"] - kne
        out["knee_stick"] = stick_label
    if "MM" in lm:
        out["AJC"] = 0.5 * (lm["LM"] + lm["MM"])
    else:
        ankle_offset = 0.5 * (values["ankle_width"] + values["marker_diameter"])
        stick, stick_label = _stick(static, tech.get("shank", ()), out["KJC"], lm["LM"], lateral, "tibia", notes)
        out["AJC"] = chord_centre(lm["LM"], out["KJC"], stick, ankle_offset)
        out["MM"] = 2.0 * out["AJC"] - lm["LM"]
        out["ankle_stick"] = stick_label
    return out


def register_points(source_static, target_static, source_trial) -> np.ndarray:
    """``target_static [T, 3]`` carried into each frame of a trial by the rigid transform that best
    maps ``source_static [S, 3]`` onto ``source_trial [F, S, 3]`` (least squares over the visible
    source points; NaN in frames with fewer than 3). Returns ``[F, T, 3]``."""
    a = np.asarray(source_static, float)
    b = np.asarray(source_trial, float)
    vis = np.all(np.isfinite(b), -1) & np.all(np.isfinite(a), -1)[None]  # [F, S]
    w = vis.astype(float)
    n = w.sum(1, keepdims=True)  # [F, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        a0 = np.where(vis[..., None], a[None], 0.0)
        b0 = np.where(vis[..., None], b, 0.0)
        ca = a0.sum(1) / n
        cb = b0.sum(1) / n
    H = np.einsum("fs,fsi,fsj->fij", w, a0 - ca[:, None], b0 - cb[:, None])
    H = np.where(np.isfinite(H), H, 0.0)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("fij,fjk->fik", U, Vt)))
    D = np.zeros_like(H)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.einsum("fji,fjk,fkl->fil", Vt, D, np.transpose(U, (0, 2, 1)))  # V D U^T
    t = np.asarray(target_static, float)
    out = np.einsum("fij,tj->fti", R, t) + (cb - np.einsum("fij,fj->fi", R, ca))[:, None]
    out[n[:, 0] < 3] = np.nan
    return out


@dataclass(frozen=True)
class VirtualPoint:
    """A joint centre carried as a virtual marker: its static position and that of the proximal
    segment's points (``source_labels``), metres, laboratory frame of the static."""

    label: str
    source_labels: tuple
    source_static: np.ndarray
    point_static: np.ndarray

    def in_trial(self, trial: Trial) -> np.ndarray:
        """The point in every frame of ``trial`` ``[F, 3]`` (it must hold ``source_labels``)."""
        missing = [lab for lab in self.source_labels if lab not in trial.labels]
        if missing:
            raise SubjectError(
                f"virtual point {self.label!r} is placed from {list(self.source_labels)}; trial {trial.name!r} lacks "
                f"{missing}"
            )
        src = trial.select(list(self.source_labels))
        return register_points(self.source_static, self.point_static[None], src)[:, 0]


def add_virtual_points(trial: Trial, points) -> Trial:
    """``trial`` with the :class:`VirtualPoint` s added as markers, in order (a later point may be
    placed from an earlier one); points already in the trial are recomputed."""
    for vp in points:
        pos = vp.in_trial(trial)
        labels = [lab for lab in trial.labels if lab != vp.label]
        keep = [trial.labels.index(lab) for lab in labels]
        markers = np.concatenate([trial.markers[:, keep], pos[:, None]], axis=1)
        trial = Trial(markers, tuple(labels) + (vp.label,), trial.rate, trial.time, dict(trial.events), trial.name)
    return trial


#: The distal segment that carries each virtual point, and the proximal segment it is placed from.
#: ``AJC_medial`` (the medial malleolus, on the ankle axis) gives a two-marker foot (HEE, TOE) its
#: rotation about the heel-toe line, as Plug-in Gait takes the foot's from the ankle flexion axis.
_CHAIN = (
    ("HJC", "thigh", "pelvis"),
    ("KJC", "shank", "thigh"),
    ("AJC", "foot", "shank"),
    ("AJC_medial", "foot", "shank"),
)


def _technical(resolved: ResolvedMarkerSet, segment: str, labels) -> tuple:
    """Wand candidates of ``segment``: the THI / TIB role's label when the marker set names one
    (the lateral thigh or shank marker), else the segment's markers that are not landmarks."""
    role = {"thigh": "THI", "shank": "TIB"}[segment]
    if role in resolved.landmarks and resolved.landmarks[role] in labels:
        return (resolved.landmarks[role],)
    landmarks = set(resolved.landmarks.values())
    return tuple(x for x in resolved.segments.get(segment, ()) if x not in landmarks and x in labels)


def lateral_only(static: Trial, resolved: ResolvedMarkerSet, measurements, hip: str, notes: list):
    """The Plug-in Gait construction on a static that lacks the medial epicondyle or malleolus.

    Adds to ``static`` the virtual landmarks (``virtual_MFE``, ``virtual_MM``; ``virtual_LFE`` from
    a knee alignment device) and joint centres (``virtual_HJC``, ``virtual_KJC``, ``virtual_AJC``)
    in every frame, maps the roles to them in ``resolved``, and makes each joint centre a marker of
    the distal segment when that segment has fewer than 3 markers of its own.

    Args:
        measurements: a :class:`~gojax.data.SubjectMeasurements` (None: defaults, with a warning).
        hip: "davis" or "harrington" (the hip regression).

    Returns:
        ``(static, resolved, hip_centre [F, 3], info)``; ``info`` (JSON-friendly) says which
        measurements (mm) and which wand markers were used.
    """
    from ..data import SubjectMeasurements

    side = resolved.side
    other = "left" if side == "right" else "right"
    meas = measurements if measurements is not None else SubjectMeasurements()
    lm = {r: static.select([lab])[:, 0] for r, lab in resolved.landmarks.items()}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        asis = lm["RASIS"] if side == "right" else lm["LASIS"]
        leg_est = float(
            np.nanmedian(np.linalg.norm(asis - lm["LFE"], axis=-1) + np.linalg.norm(lm["LFE"] - lm["LM"], axis=-1))
        )
        iad_est = float(np.nanmedian(np.linalg.norm(lm["RASIS"] - lm["LASIS"], axis=-1)))
    values, mnotes = meas.complete(side, leg_length_estimate=leg_est, inter_asis_estimate=iad_est)
    ov, _ = meas.complete(other, leg_length_estimate=leg_est, inter_asis_estimate=iad_est)
    values = dict(values, other_leg_length=ov["leg_length"], other_asis_trochanter=ov["asis_trochanter"])
    for n in mnotes:
        warnings.warn(n, stacklevel=4)
    notes.extend(mnotes)
    tech = {s: _technical(resolved, s, static.labels) for s in ("thigh", "shank")}
    pig = plugin_gait_landmarks(static, lm, side, values, tech, hip, notes, resolved.landmarks)

    lacking = [n for r, n in (("MFE", "epicondyle"), ("MM", "malleolus")) if r not in resolved.landmarks]
    new = {}
    for key in ("HJC", "KJC", "AJC"):
        new[VIRTUAL_PREFIX + key] = pig[key]
    new[VIRTUAL_PREFIX + "AJC_medial"] = pig["MM"] if "MM" in pig else lm["MM"]
    landmarks = dict(resolved.landmarks)
    for role in ("MFE", "MM"):
        if role not in resolved.landmarks:
            new[VIRTUAL_PREFIX + role] = pig[role]
            landmarks[role] = VIRTUAL_PREFIX + role
    if pig.get("kad"):
        new[VIRTUAL_PREFIX + "LFE"] = pig["LFE"]
        landmarks["LFE"] = VIRTUAL_PREFIX + "LFE"
    labels = [lab for lab in static.labels if lab not in new]
    keep = [static.labels.index(lab) for lab in labels]
    markers = np.concatenate([static.markers[:, keep]] + [v[:, None] for v in new.values()], axis=1)
    static = Trial(markers, tuple(labels) + tuple(new), static.rate, static.time, dict(static.events), static.name)

    segments = dict(resolved.segments)
    carried = []
    for key, seg, _ in _CHAIN:
        own = [x for x in segments.get(seg, ()) if not x.startswith(VIRTUAL_PREFIX)]
        if len(own) < 3:
            segments[seg] = tuple(segments.get(seg, ())) + (VIRTUAL_PREFIX + key,)
            carried.append(f"{key} on the {seg}")
    if carried:
        notes.append(
            "segments with fewer than 3 markers carry the proximal joint centre as a virtual marker "
            f"(as Plug-in Gait defines its segments): {', '.join(carried)}"
        )
    resolved = replace(resolved, landmarks=landmarks, segments=segments)
    info = {
        "hip_regression": hip,
        "measurements_mm": {
            k: 1e3 * float(v) for k, v in values.items() if k not in ("sources",) and isinstance(v, (int, float))
        },
        "measurement_sources": values["sources"],
        "knee_wand": pig.get("knee_stick"),
        "ankle_wand": pig.get("ankle_stick"),
        "knee_alignment_device": pig.get("kad"),
        "virtual_landmarks": [r for r in ("LFE", "MFE", "MM") if landmarks.get(r, "").startswith(VIRTUAL_PREFIX)],
        "virtual_markers": carried,
    }
    notes.append(
        f"no medial {' or '.join(lacking)} marker: Plug-in Gait joint centres "
        f"({hip} hip, chord knee and ankle; knee width {1e3 * values['knee_width']:.0f} mm, ankle width "
        f"{1e3 * values['ankle_width']:.0f} mm, marker {1e3 * values['marker_diameter']:.0f} mm)"
    )
    return static, resolved, pig["HJC"], info


def virtual_points(static: Trial, resolved: ResolvedMarkerSet, wanted, frames) -> tuple:
    """The :class:`VirtualPoint` s of the model's virtual joint-centre markers (those among ``wanted``),
    each placed from the model markers of its proximal segment, in chain order; static positions
    are the means over ``frames``."""
    seg_of = resolved.segment_of
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for key, _, prox in _CHAIN:
            label = VIRTUAL_PREFIX + key
            if label not in wanted:
                continue
            src = tuple(lab for lab in wanted if seg_of.get(lab) == prox)
            if len(src) < 3:
                raise SubjectError(
                    f"the virtual {key} is placed from the {prox}'s markers, which are {list(src)} (at least 3 "
                    f"needed): add a technical marker to the {prox}"
                )
            pos = np.nanmean(static.select(list(src) + [label])[frames], axis=0)
            out.append(VirtualPoint(label, src, pos[:-1], pos[-1]))
    return tuple(out)
