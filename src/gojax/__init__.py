"""gojax: lower-limb multibody kinematics optimisation in natural coordinates, in JAX.

Implements Duprey, Chèze & Dumas (2010): natural coordinates (Dumas & Chèze 2007),
rigid-body and joint constraints (spherical, universal, hinge, parallel mechanisms),
a marker least-squares objective solved over whole trials, and joint kinematics.
float64 is enabled on import.

On the CPU, XLA's multi-threaded Eigen pool can wedge (hang forever) on vmapped graphs
with nested while loops, as seen here and reported upstream; gojax therefore adds
``--xla_cpu_multi_thread_eigen=false`` to ``XLA_FLAGS`` before JAX starts its backend,
unless that flag is already set or ``GOJAX_KEEP_XLA_FLAGS=1``. It costs some speed on
the CPU and nothing on a GPU.
"""

import os

if os.environ.get("GOJAX_KEEP_XLA_FLAGS") != "1" and "xla_cpu_multi_thread_eigen" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from . import frames, io, joint_models, joints, mechanisms, natural, passive, synthetic  # noqa: E402
from .io import TrialFileError, detect_axes, detect_heel_strikes, load_force_plates, load_trial, to_standard_frame  # noqa: E402
from .joint_models import JOINT_MODELS, build_joints, parse_joint_model  # noqa: E402
from .mechanisms import PRESETS, MechanismPreset, mechanism_constants, preset, with_mechanism_constants  # noqa: E402
from .passive import MechanismPath, mechanism_path  # noqa: E402
from .joints import AxisAngle, Joint, JointConstraint, Ligament, SphereOnPlane, SphereOnSphere, Spherical  # noqa: E402
from .kinematics import JointKinematics, joint_kinematics  # noqa: E402
from .model import (  # noqa: E402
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
    spherical_joint,
    universal_joint,
)
from .solver import RESULT_NAMES, Solution, SolverSettings, solve, timed_solve  # noqa: E402
from .trial import Trial  # noqa: E402
from .batch import solve_many  # noqa: E402
from .cache import enable_compilation_cache  # noqa: E402

if os.environ.get("GOJAX_CACHE_DIR") and not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    enable_compilation_cache()

__version__ = "0.1.0"

__all__ = [
    "enable_compilation_cache",
    "solve_many",
    "JOINT_MODELS",
    "MechanismPath",
    "MechanismPreset",
    "PRESETS",
    "TrialFileError",
    "build_joints",
    "detect_axes",
    "detect_heel_strikes",
    "io",
    "joint_models",
    "load_force_plates",
    "load_trial",
    "mechanism_constants",
    "mechanism_path",
    "mechanisms",
    "parse_joint_model",
    "passive",
    "preset",
    "to_standard_frame",
    "with_mechanism_constants",
    "AxisAngle",
    "FOOT",
    "Joint",
    "JointConstraint",
    "JointKinematics",
    "Ligament",
    "Model",
    "PELVIS",
    "RESULT_NAMES",
    "SEGMENTS",
    "SHANK",
    "Solution",
    "SolverSettings",
    "SphereOnPlane",
    "SphereOnSphere",
    "Spherical",
    "THIGH",
    "Trial",
    "constraints",
    "frames",
    "hinge_joint",
    "joint_kinematics",
    "joints",
    "marker_residuals",
    "model_markers",
    "natural",
    "solve",
    "spherical_joint",
    "synthetic",
    "timed_solve",
    "universal_joint",
]

from . import calibration, functional, markersets, outputs  # noqa: E402
from .calibration import Calibration, CalibrationError, build_model, calibrate_static, check_trial, load_standard, select_markers, solve_staged  # noqa: E402
from .functional import FunctionalAxis, FunctionalCentre, sara_axis, score_centre  # noqa: E402
from .markersets import MARKERSETS, MarkerSet, MarkerSetError, detect_markerset, load_markerset  # noqa: E402
from .outputs import write_trial_outputs  # noqa: E402

__all__ += [
    "Calibration",
    "CalibrationError",
    "FunctionalAxis",
    "FunctionalCentre",
    "MARKERSETS",
    "MarkerSet",
    "MarkerSetError",
    "build_model",
    "calibrate_static",
    "calibration",
    "check_trial",
    "detect_markerset",
    "functional",
    "load_markerset",
    "load_standard",
    "markersets",
    "outputs",
    "sara_axis",
    "score_centre",
    "select_markers",
    "solve_staged",
    "write_trial_outputs",
]

# mechanism calibration (gojax.calibrate); last, so that gj.calibrate is the mechanism calibration of the issue
from .calibrate import CalibrationHistory, Identifiability, PathTarget, calibrate, calibrate_files, passive_path  # noqa: E402
__all__ += ["CalibrationHistory", "Identifiability", "PathTarget", "calibrate", "calibrate_files", "passive_path"]
