"""The multibody model: joint constraint primitives, parallel mechanisms and their presets, joint models
by name (SSS ... PPS), and :class:`Model`, the segments, markers and joints as one differentiable pytree.
"""

from ._joint_models import JOINT_MODELS, parse_joint_model, build_joints, spherical_version
from ._mechanisms import Contact, LigamentSpec, MechanismPreset, PRESETS, REFERENCE_SHANK_LENGTH, preset, mechanism_joint, mechanism_constants, with_mechanism_constants
from ._model import Model, SEGMENTS, FOOT, SHANK, THIGH, PELVIS, constraints, model_markers, marker_residuals, spherical_joint, universal_joint, hinge_joint, segment_marker_rms
from ._primitives import JointConstraint, Spherical, AxisAngle, SphereOnPlane, Ligament, SphereOnSphere, Joint

__all__ = ['JOINT_MODELS', 'parse_joint_model', 'build_joints', 'spherical_version', 'Contact', 'LigamentSpec', 'MechanismPreset', 'PRESETS', 'REFERENCE_SHANK_LENGTH', 'preset', 'mechanism_joint', 'mechanism_constants', 'with_mechanism_constants', 'Model', 'SEGMENTS', 'FOOT', 'SHANK', 'THIGH', 'PELVIS', 'constraints', 'model_markers', 'marker_residuals', 'spherical_joint', 'universal_joint', 'hinge_joint', 'segment_marker_rms', 'JointConstraint', 'Spherical', 'AxisAngle', 'SphereOnPlane', 'Ligament', 'SphereOnSphere', 'Joint']
