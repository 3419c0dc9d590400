"""The multibody model: joint constraint primitives, parallel mechanisms and their presets, joint models
by name (SSS ... PPS), and :class:`Model`, the segments, markers and joints as one differentiable pytree.
"""

from ._bilateral import BILATERAL_SEGMENTS, LEFT_LIMB, RIGHT_LIMB, bilateral_model, is_bilateral, limb_indices
from ._groups import PrimitiveGroup, joint_constraint_values, primitive_groups
from ._joint_models import JOINT_MODELS, build_joints, parse_joint_model, spherical_version
from ._mechanisms import mechanism_constants, mechanism_joint, with_mechanism_constants
from ._model import (
    FOOT,
    PELVIS,
    SEGMENTS,
    SHANK,
    THIGH,
    Model,
    constraints,
    hinge_joint,
    marker_residuals,
    model_markers,
    segment_marker_rms,
    spherical_joint,
    universal_joint,
)
from ._presets import DEFAULT_PRESETS, PRESETS, REFERENCE_SHANK_LENGTH, Contact, LigamentSpec, MechanismPreset, preset
from ._primitives import AxisAngle, Joint, JointConstraint, Ligament, SphereOnPlane, SphereOnSphere, Spherical

__all__ = [
    "PrimitiveGroup",
    "primitive_groups",
    "joint_constraint_values",
    "bilateral_model",
    "is_bilateral",
    "limb_indices",
    "BILATERAL_SEGMENTS",
    "RIGHT_LIMB",
    "LEFT_LIMB",
    "JOINT_MODELS",
    "parse_joint_model",
    "build_joints",
    "spherical_version",
    "mechanism_joint",
    "mechanism_constants",
    "with_mechanism_constants",
    "Model",
    "SEGMENTS",
    "FOOT",
    "SHANK",
    "THIGH",
    "PELVIS",
    "constraints",
    "model_markers",
    "marker_residuals",
    "spherical_joint",
    "universal_joint",
    "hinge_joint",
    "segment_marker_rms",
    "Contact",
    "LigamentSpec",
    "MechanismPreset",
    "PRESETS",
    "DEFAULT_PRESETS",
    "REFERENCE_SHANK_LENGTH",
    "preset",
    "JointConstraint",
    "Spherical",
    "AxisAngle",
    "SphereOnPlane",
    "Ligament",
    "SphereOnSphere",
    "Joint",
]
