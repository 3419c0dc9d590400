"""Joint coordinate systems, joint angles and displacements, passive paths of mechanisms, gait events."""

from ._events import CYCLE_PERCENT, SOURCES, GaitCycle, GaitEvents, cycle_curves, gait_events
from ._jcs import (
    ANGLE_NAMES,
    DISPLACEMENT_NAMES,
    JointKinematics,
    joint_angles_displacements,
    joint_axes,
    joint_kinematics,
    joint_matrix,
    segment_frames,
)
from ._passive import (
    PATH_CHUNK,
    MechanismPath,
    mechanism_path,
    path_transforms,
    reference_pose,
    relative_motion_jacobian,
)
from ._pelvis import MIN_TRAVEL_M, PELVIS_ANGLE_NAMES, foot_progression, pelvis_angles, progression_frame
from ._plate_events import COP_MAX_DISTANCE_M, PLATE_THRESHOLD_N, plate_contacts

__all__ = [
    "GaitEvents",
    "GaitCycle",
    "gait_events",
    "cycle_curves",
    "plate_contacts",
    "CYCLE_PERCENT",
    "PLATE_THRESHOLD_N",
    "COP_MAX_DISTANCE_M",
    "SOURCES",
    "pelvis_angles",
    "foot_progression",
    "progression_frame",
    "PELVIS_ANGLE_NAMES",
    "MIN_TRAVEL_M",
    "JointKinematics",
    "joint_kinematics",
    "joint_angles_displacements",
    "joint_matrix",
    "joint_axes",
    "segment_frames",
    "ANGLE_NAMES",
    "DISPLACEMENT_NAMES",
    "MechanismPath",
    "mechanism_path",
    "reference_pose",
    "relative_motion_jacobian",
    "path_transforms",
    "PATH_CHUNK",
]
