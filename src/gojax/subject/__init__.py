"""A subject's model: marker sets and protocols, static calibration, functional joint centres and axes.
"""

from ._functional import FunctionalAxis, FunctionalCentre, SegmentPoses, register, sara_axis, score_centre, segment_poses
from ._markersets import MARKERSETS, MAPPING_EXAMPLE, MarkerSet, MarkerSetError, ResolvedMarkerSet, ROLES, SEGMENT_NAMES, detect_markerset, get_markerset, load_markerset, match_labels
from ._static import Calibration, SubjectError, DELP_SUBTALAR_AXIS, align_mechanisms, build_model, calibrate_static, check_trial, conform_labels, harrington_hip_centres, load_standard, quiet_window, rename_labels, select_markers

__all__ = ['FunctionalAxis', 'FunctionalCentre', 'SegmentPoses', 'register', 'sara_axis', 'score_centre', 'segment_poses', 'MARKERSETS', 'MAPPING_EXAMPLE', 'MarkerSet', 'MarkerSetError', 'ResolvedMarkerSet', 'ROLES', 'SEGMENT_NAMES', 'detect_markerset', 'get_markerset', 'load_markerset', 'match_labels', 'Calibration', 'SubjectError', 'DELP_SUBTALAR_AXIS', 'align_mechanisms', 'build_model', 'calibrate_static', 'check_trial', 'conform_labels', 'harrington_hip_centres', 'load_standard', 'quiet_window', 'rename_labels', 'select_markers']
