"""Model construction from a static trial (Duprey et al. 2010; reference section 5).

:func:`build_model` turns a static trial (or a quiet window of a dynamic trial when there
is no static) into a :class:`~gojax.model.Model`:

* landmarks are found by label through a marker set (:func:`gojax.detect_markerset`);
* every static frame gives the natural coordinates of the four segments
  (``Q = [u, rP, rD, w]``, metres, laboratory frame; see
  :mod:`gojax.subject._segments` for each segment's definition) from the hip centre (Harrington et al. 2007 regression,
  or SCoRE), the knee centre and axis (epicondyles, or SARA), the ankle centre and
  malleolar axis, and the forefoot landmarks;
* ``L``, ``alpha``, ``beta``, ``gamma`` and every marker's natural coordinates are averaged
  over the static frames; the reference pose ``q_ref`` (mean landmarks, reshaped to the
  averaged geometry, joint centres shared) gives the joint constants
  (:func:`gojax.build_joints`; P mechanisms scaled by the shank length, the U ankle's
  subtalar axis from Delp 1990 in the foot's anatomical frame);
* P mechanisms get their reference pose at the static (:func:`align_mechanisms`), so that
  the 1-DoF passive path starts from the subject's neutral posture (:func:`gojax.solve`
  starts such models from a spherical-joint solve, on the anatomical assembly branch).

The public entry points are :func:`gojax.build_model` (the model) and
:func:`gojax.calibrate_static` (the model and how it was obtained), in
:mod:`gojax.subject._calibration`; this module calibrates one limb (:func:`calibrate_limb`). Errors that a user can fix (a missing
landmark, collinear markers, wrong units) raise :class:`~gojax.SubjectError` (or
:class:`~gojax.MarkerSetError`) with a message saying what to do.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._config import float64
from .._errors import InputError, MarkerSetError, SubjectError
from ..data import Trial
from ..geometry import geometry as segment_geometry
from ..geometry import point_coordinates
from ..model import FOOT, SEGMENTS, THIGH, Model, build_joints, parse_joint_model
from ._detection import detect_markerset
from ._joint_centres import check_functional, hip_centre, knee_centre_and_axis
from ._landmarks import ankle_centre, harrington_hip_centres, knee_centre_axis, unit
from ._marker_checks import select_markers
from ._markersets import SEGMENT_NAMES, ResolvedMarkerSet, match_labels, missing_required
from ._mechanism_alignment import align_mechanisms
from ._plugin_gait import VIRTUAL_PREFIX, add_virtual_points, lateral_only, virtual_points
from ._segments import (
    SEGMENT_INDEX,
    check_segments,
    check_sizes,
    landmark_segments,
    local_positions,
    reshape_chain,
    subtalar_axis,
)
from ._trials import centroid_travel, conform_labels, load_standard, quiet_window, rename_labels

__all__ = ["Calibration", "calibrate_limb", "load_static", "prepared_trial"]

#: The landmark roles whose visibility makes a frame usable for calibration.
_CALIBRATION_ROLES = ("RASIS", "LASIS", "RPSIS", "LPSIS", "SACRUM", "LFE", "MFE", "LM", "MM", "MH1", "MH5", "TOE")


def prepared_trial(trial: Trial, model: Model, virtual=()) -> Trial:
    """``trial`` with its labels renamed to ``model``'s (matched ignoring case and a ``Subject:``
    prefix) and the ``virtual`` joint-centre markers added from their source markers."""
    real = [lab for lab in model.marker_labels if not lab.startswith(VIRTUAL_PREFIX)]
    src = [lab for vp in virtual for lab in vp.source_labels if not lab.startswith(VIRTUAL_PREFIX)]
    trial = conform_labels(trial, list(dict.fromkeys(real + src)))
    return add_virtual_points(trial, virtual) if virtual else trial


@dataclass(frozen=True)
class Calibration:
    """A calibrated model and how it was obtained.

    Attributes:
        model: the :class:`~gojax.model.Model` (every static marker of the segments).
        markerset: the resolved marker set.
        side, joints: the limb and the joint model string.
        q_ref: ``[4, 12]`` reference pose (m), laboratory frame of the static.
        hip_centre: ``[3]`` hip centre at ``q_ref`` (m); hip_centre_method "harrington" or "score".
        knee_axis_method: "epicondyles" or "sara".
        pelvis_width, pelvis_depth: PW and PD (m) of the Harrington regression.
        static_name, static_frames: the trial and the frame indices that calibrated the model.
        marker_spread_mm: per marker, the RMS variation (mm) of its position in its
            segment over the static frames (0 for a perfectly still static).
        landmarks: per landmark role, its mean position ``[3]`` (m) over the static frames.
        notes: what was decided automatically (for reports).
        plugin_gait: how the Plug-in Gait construction was made (measurements in mm, wands,
            virtual landmarks) when the static lacks medial markers, else None.
        virtual: the :class:`~gojax.subject._plugin_gait.VirtualPoint` s (joint centres carried as
            markers of segments with fewer than 3 markers) that :meth:`prepare` adds to a trial.
    """

    model: Model
    markerset: ResolvedMarkerSet
    side: str
    joints: str
    q_ref: np.ndarray
    hip_centre: np.ndarray
    hip_centre_method: str
    knee_axis_method: str
    pelvis_width: float
    pelvis_depth: float
    static_name: str
    static_frames: np.ndarray
    marker_spread_mm: dict
    landmarks: dict = field(default_factory=dict)
    notes: tuple = ()
    plugin_gait: dict | None = None
    virtual: tuple = ()

    def model_for(self, labels) -> Model:
        """The model restricted to the markers among ``labels`` (a trial's labels)."""
        return select_markers(self.model, labels)

    def prepare(self, trial: Trial) -> Trial:
        """``trial`` with its labels renamed to the model's (matched ignoring case and a
        ``Subject:`` prefix) and the virtual joint-centre markers added (Plug-in Gait protocols
        with two markers on a segment), ready for :func:`gojax.solve`."""
        return prepared_trial(trial, self.model, self.virtual)

    def info(self) -> dict:
        """JSON-friendly description (sizes in mm)."""
        return {
            "markerset": self.markerset.name,
            "side": self.side,
            "joints": self.joints,
            "static": self.static_name,
            "static_frames": [int(self.static_frames[0]), int(self.static_frames[-1])]
            if len(self.static_frames)
            else [],
            "hip_centre_method": self.hip_centre_method,
            "knee_axis_method": self.knee_axis_method,
            "pelvis_width_mm": 1e3 * self.pelvis_width,
            "pelvis_depth_mm": 1e3 * self.pelvis_depth,
            "segment_lengths_mm": {n: 1e3 * float(v) for n, v in zip(SEGMENTS, np.asarray(self.model.length))},
            "marker_spread_mm": self.marker_spread_mm,
            "plugin_gait": self.plugin_gait,
            "notes": list(self.notes),
        }


def _landmark_series(static: Trial, resolved: ResolvedMarkerSet, frames=slice(None)) -> dict:
    """Landmark role -> ``[F, 3]`` positions (m) in the given frames of the static."""
    return {r: static.markers[frames, static.labels.index(lab)] for r, lab in resolved.landmarks.items()}


def _knee_flexion(static: Trial, resolved: ResolvedMarkerSet) -> np.ndarray:
    """Per-frame knee flexion ``[F]`` (degrees) from the landmarks: the angle between hip-knee and knee-ankle."""
    lm = _landmark_series(static, resolved)
    hr, hl, _, _ = harrington_hip_centres(lm)
    hip = hr if resolved.side == "right" else hl
    kjc, _ = knee_centre_axis(lm, resolved.side)
    a, b = unit(hip - kjc), unit(kjc - ankle_centre(lm))
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


def _static_frames(static: Trial, resolved: ResolvedMarkerSet, frames_opt, seconds: float, notes: list):
    """Indices of the static frames that calibrate the model (see :func:`build_model`'s ``frames``)."""
    required = [resolved.landmarks[r] for r in _CALIBRATION_ROLES if r in resolved.landmarks]
    vis = np.all(np.isfinite(static.select(required)), axis=(1, 2))
    if isinstance(frames_opt, str):
        if frames_opt not in ("auto", "all", "quiet"):
            raise InputError(f"frames must be 'auto', 'all', 'quiet' or frame indices, got {frames_opt!r}")
        mode = frames_opt
        if mode == "auto":
            moving = centroid_travel(static, [resolved.landmarks[k] for k in ("RASIS", "LASIS")])
            mode = "quiet" if moving > 0.25 else "all"
            if mode == "quiet":
                notes.append(
                    f"{static.name!r} is not a static (the pelvis moves {moving:.2f} m): calibrated on the "
                    f"{seconds:g} s window where the {resolved.side} limb moves least (mid-stance)"
                )
        if mode == "quiet":
            foot = [resolved.landmarks[r] for r in ("LM", "MM", "MH1", "MH5", "TOE", "CAL") if r in resolved.landmarks]
            flexion = _knee_flexion(static, resolved)
            idx = quiet_window(static, required, seconds, speed_labels=foot, extension=flexion)
        else:
            idx = np.flatnonzero(vis)
    else:
        idx = np.asarray(np.arange(static.n_frames)[frames_opt] if isinstance(frames_opt, slice) else frames_opt, int)
        idx = idx[vis[idx]]
    if idx.size == 0:
        lacking = [lab for lab in required if not np.any(np.all(np.isfinite(static.select([lab])[:, 0]), -1))]
        raise SubjectError(
            f"static {static.name!r}: no frame shows every calibration landmark at once"
            + (f" ({lacking} are never visible)" if lacking else "")
        )
    return idx


def _model_markers(static: Trial, resolved: ResolvedMarkerSet, labels):
    """The static's markers that the model keeps: those of the set's segments, restricted to
    ``labels`` (matched loosely) when given; at least 3 per segment in both."""
    seg_of = resolved.segment_of
    wanted = [lab for lab in resolved.labels() if lab in static.labels]
    if labels is None:
        return wanted
    keep = set(match_labels(wanted, list(labels)))  # canonical names the trial has (any case or prefix)
    wanted = [lab for lab in wanted if lab in keep]
    for seg in SEGMENT_NAMES:
        in_static = [lab for lab in resolved.segments.get(seg, ()) if lab in static.labels]
        both = [lab for lab in wanted if seg_of[lab] == seg]
        if len(both) < 3:
            raise SubjectError(
                f"the {seg} has {len(both)} marker(s) {both} in both the static and the trial (at least 3 "
                f"needed): the static's {seg} markers are {in_static}, the trial lacks "
                f"{[x for x in in_static if x not in both]}. Are the two files from the same protocol? "
                f"(marker set {resolved.name!r})"
            )
    return wanted


def _marker_coordinates(static: Trial, resolved: ResolvedMarkerSet, wanted, frames, q_frames, geom, notes: list):
    """Each kept marker's natural coordinates, averaged over the static frames, and its spread.

    Returns ``(labels, segment indices [M], coords [M, 3], spread_mm {label: RMS mm})``,
    leaving out (with a note) markers never visible in the static frames.
    """
    seg_of = resolved.segment_of
    m_static = static.select(wanted)[frames]  # [F, M, 3]
    seg_idx = np.array([SEGMENT_INDEX[seg_of[lab]] for lab in wanted], int)
    coords_f = point_coordinates(np.asarray(q_frames[:, seg_idx], float), np.asarray(m_static, float))  # [F, M, 3]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        coords = np.nanmean(coords_f, axis=0)
    never = [lab for lab, c in zip(wanted, coords) if not np.all(np.isfinite(c))]
    if never:
        keep_i = [i for i, lab in enumerate(wanted) if lab not in never]
        notes.append(f"markers never visible in the static frames, left out: {never}")
        wanted = [wanted[i] for i in keep_i]
        seg_idx, coords, coords_f = seg_idx[keep_i], coords[keep_i], coords_f[:, keep_i]
    # spread of each marker in its segment over the static (mm)
    # positions in the segment frames, every static frame at once (NaN where a marker is missing)
    local_f = local_positions(geom, seg_idx, coords_f)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        spread = np.sqrt(np.nanmean(np.sum((local_f - np.nanmean(local_f, 0)) ** 2, -1), 0))
    return wanted, seg_idx, coords, {lab: float(1e3 * s) for lab, s in zip(wanted, spread)}


def _marker_weights(wanted, weights: dict | None) -> np.ndarray:
    w = np.ones(len(wanted))
    if weights:
        unknown = sorted(set(weights) - set(wanted))
        if unknown:
            raise InputError(f"weights for markers that are not in the model: {unknown}; it has {wanted}")
        for k, v in weights.items():
            w[wanted.index(k)] = float(v)
    return w


def load_static(static, units: str | None, measurements):
    """``(trial, measurements, notes)``: ``static`` as a :class:`~gojax.Trial` in gojax's standard
    laboratory frame (a C3D/TRC path is loaded and turned; a Trial is kept as given), the subject
    measurements completed by a C3D's PROCESSING group, and a note where the lab axes are uncertain."""
    notes: list = []
    if not isinstance(static, Trial):
        path = Path(static)
        static, _, axes = load_standard(path, units=units)
        if not axes.confident:
            notes.append(f"lab axes of {path.name} uncertain: {axes.reason}")
        if path.suffix.lower() == ".c3d":
            from ..data import read_processing

            processing = read_processing(path)
            measurements = processing if measurements is None else measurements.merged(processing)
    return static, measurements, notes


@float64
def calibrate_limb(
    static,
    joints="PPS",
    side: str = "right",
    markerset=None,
    functional: dict | None = None,
    *,
    labels=None,
    frames="auto",
    quiet_seconds: float = 0.1,
    units: str | None = None,
    weights: dict | None = None,
    mechanism_reference: str = "static",
    measurements=None,
    hip_regression: str = "davis",
) -> Calibration:
    """Calibrate a single lower limb on a static trial (:func:`gojax.calibrate_static` with
    ``side="right"`` or ``"left"``).

    The arguments, the errors and the result are those of :func:`gojax.calibrate_static`.
    Returns:
        A :class:`Calibration`: the model plus how it was obtained.
    """
    if side not in ("right", "left"):
        raise InputError(f"side must be 'right' or 'left', got {side!r}")
    if mechanism_reference not in ("static", "frames"):
        raise InputError(f"mechanism_reference must be 'static' or 'frames', got {mechanism_reference!r}")
    kinds = parse_joint_model(joints)
    joints_str = joints if isinstance(joints, str) else "".join(str(kinds[k])[0] for k in ("ankle", "knee", "hip"))
    functional = check_functional(functional)
    if hip_regression not in ("davis", "harrington"):
        raise InputError(f"hip_regression must be 'davis' or 'harrington', got {hip_regression!r}")
    static, measurements, notes = load_static(static, units, measurements)
    resolved, lateral = _resolve(static, side, markerset)
    static = rename_labels(static, resolved.rename)
    pig_info = None
    if lateral:
        static, resolved, hip_pig, pig_info = lateral_only(static, resolved, measurements, hip_regression, notes)
        if labels is not None:
            labels = list(labels) + [lab for lab in static.labels if lab.startswith(VIRTUAL_PREFIX)]
    idx = _static_frames(static, resolved, frames, quiet_seconds, notes)

    # joint centres and segments in every static frame, then the averaged geometry
    lm = _landmark_series(static, resolved, idx)
    lm_mean = {r: np.nanmean(v, axis=0, keepdims=True) for r, v in lm.items()}
    hr, hl, pw, pd = harrington_hip_centres(lm)
    if lateral and hip_regression == "davis":
        hip, hip_method = hip_centre(hip_pig[idx], functional, static, idx, notes, method="davis")
    else:
        hip, hip_method = hip_centre(hr if side == "right" else hl, functional, static, idx, notes)
    kjc, kaxis, knee_method = knee_centre_and_axis(lm, side, functional, static, idx, notes)
    q_frames = landmark_segments(lm, side, hip, kjc, kaxis, pw)  # [F, 4, 12]
    geom_f = list(segment_geometry(np.asarray(q_frames, float)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        geom = [np.nanmean(g, axis=0) for g in geom_f]
    if not all(np.all(np.isfinite(g)) for g in geom):
        raise SubjectError(f"static {static.name!r}: a segment's axes are degenerate (coincident landmarks?)")
    check_sizes(geom, pw, f"static {static.name!r}")

    # reference pose from the mean landmarks, reshaped to the averaged geometry
    hip_m = np.nanmean(hip, axis=0, keepdims=True)
    kjc_m = np.nanmean(kjc, axis=0, keepdims=True)
    kax_m = np.nanmean(unit(kaxis), axis=0, keepdims=True)
    q_mean = landmark_segments(lm_mean, side, hip_m, kjc_m, kax_m, pw)[0]
    q_ref = reshape_chain(q_mean, geom, hip_m[0])
    hip_ref = q_ref[THIGH, 3:6].copy()

    wanted = _model_markers(static, resolved, labels)
    wanted, seg_idx, coords, spread_mm = _marker_coordinates(static, resolved, wanted, idx, q_frames, geom, notes)
    virtual = virtual_points(static, resolved, wanted, idx) if lateral else ()
    subtalar = subtalar_axis(q_ref[FOOT], side) if kinds["ankle"] == "U" else None
    joint_objs = build_joints(
        joints, np.asarray(q_ref, float), np.asarray(hip_ref, float), side=side, subtalar_axis=subtalar
    )
    model = Model.lower_limb(
        geom, wanted, seg_idx, coords, joint_objs, side=side, marker_weights=_marker_weights(wanted, weights)
    )
    if mechanism_reference == "static":
        model = align_mechanisms(model, q_ref)
    check_segments(model, "static " + repr(static.name))
    return Calibration(
        model=model,
        markerset=resolved,
        side=side,
        joints=joints_str,
        q_ref=q_ref,
        hip_centre=hip_ref,
        hip_centre_method=hip_method,
        knee_axis_method=knee_method,
        pelvis_width=pw,
        pelvis_depth=pd,
        static_name=static.name,
        static_frames=idx,
        marker_spread_mm=spread_mm,
        landmarks={r: np.nanmean(v, axis=0) for r, v in lm.items()},
        notes=tuple(notes),
        plugin_gait=pig_info,
        virtual=virtual,
    )


def _resolve(static: Trial, side: str, markerset):
    """The static's resolved marker set and whether it is lateral-only: it lacks only the medial
    epicondyle and/or malleolus among the required landmarks, and has the lateral ones (the
    Plug-in Gait construction then gives them). Raises the detection's error otherwise."""
    try:  # the trial itself: labels without data are left out (static-only markers listed in a walk)
        resolved = detect_markerset(static, side, markerset)
    except MarkerSetError:
        resolved = detect_markerset(static, side, markerset, require_landmarks=False)
        miss = missing_required(resolved)
        if not miss or not set(miss) <= {"MFE", "MM"} or not {"LFE", "LM"} <= set(resolved.landmarks):
            raise
    lateral = not {"MFE", "MM"} <= set(resolved.landmarks)
    if lateral and not {"LFE", "LM"} <= set(resolved.landmarks):
        raise MarkerSetError(
            f"static {static.name!r}: without a medial epicondyle or malleolus marker the knee and ankle centres "
            "are built from the lateral knee and ankle markers (Plug-in Gait), which it lacks too: "
            f"roles found {sorted(resolved.landmarks)}"
        )
    return resolved, lateral
