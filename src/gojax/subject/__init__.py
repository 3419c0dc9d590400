"""A subject's model: marker sets and protocols, static calibration, functional joint centres and axes.

:func:`build_model` (or :func:`calibrate_static`, which says how) turns a static trial into a
:class:`~gojax.model.Model`: the landmarks found through a :class:`MarkerSet` (built in,
:data:`MARKERSETS`, or a mapping file), the segments' natural coordinates from the
Harrington hip centres and the epicondyle and malleolar landmarks (or the functional
:func:`score_centre` and :func:`sara_axis`), the markers' coordinates averaged over the
static, the joints' constants at the reference pose. :func:`select_markers` and
:func:`check_trial` fit a model to a dynamic trial's markers. Metres, laboratory frame
X anterior, Y up, Z right (:func:`load_standard`).
"""

from .._errors import MarkerSetError, SubjectError
from ._bilateral import PELVIS_MARKER_WEIGHT, BilateralCalibration, calibrate_limbs, combined_fit_check, static_limbs
from ._calibration import build_model, calibrate_static
from ._detection import detect_markerset, get_markerset, markerset_from_labels
from ._fit_check import check_fit
from ._functional import (
    FunctionalAxis,
    FunctionalCentre,
    SegmentPoses,
    register,
    sara_axis,
    score_centre,
    segment_poses,
)
from ._labels import LabelMap, LabelRole, read_labels
from ._landmarks import DELP_SUBTALAR_AXIS, harrington_hip_centres
from ._marker_checks import check_trial, select_markers
from ._markersets import (
    MAPPING_EXAMPLE,
    ROLES,
    SEGMENT_NAMES,
    MarkerSet,
    ResolvedMarkerSet,
    load_markerset,
    match_labels,
    protocol_of,
)
from ._mechanism_alignment import align_mechanisms
from ._plausibility import FitCheck
from ._protocols import MARKERSETS, missing_by_model
from ._static import Calibration
from ._trials import conform_labels, load_standard, quiet_window, rename_labels

__all__ = [
    # marker sets
    "MarkerSet",
    "ResolvedMarkerSet",
    "MARKERSETS",
    "MAPPING_EXAMPLE",
    "ROLES",
    "SEGMENT_NAMES",
    "detect_markerset",
    "get_markerset",
    "load_markerset",
    "match_labels",
    "markerset_from_labels",
    "missing_by_model",
    "protocol_of",
    # labels as labs write them
    "read_labels",
    "LabelMap",
    "LabelRole",
    # trials
    "load_standard",
    "rename_labels",
    "conform_labels",
    "quiet_window",
    # static calibration
    "build_model",
    "calibrate_static",
    "Calibration",
    "BilateralCalibration",
    "PELVIS_MARKER_WEIGHT",
    "calibrate_limbs",
    "static_limbs",
    "combined_fit_check",
    "harrington_hip_centres",
    "DELP_SUBTALAR_AXIS",
    "align_mechanisms",
    "select_markers",
    "check_trial",
    # is a converged fit plausible?
    "check_fit",
    "FitCheck",
    # functional calibration
    "score_centre",
    "sara_axis",
    "FunctionalCentre",
    "FunctionalAxis",
    "SegmentPoses",
    "register",
    "segment_poses",
    # errors
    "MarkerSetError",
    "SubjectError",
]
