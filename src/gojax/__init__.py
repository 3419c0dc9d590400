"""gojax: lower-limb multibody kinematics optimisation in natural coordinates, in JAX.

Implements Duprey, Chèze & Dumas (2010): natural coordinates (Dumas & Chèze 2007),
rigid-body and joint constraints (spherical, universal, hinge, parallel mechanisms), a
marker least-squares objective solved over whole trials, and joint kinematics.

The sub-packages are the layers of the design, each importing only those above it here:

- :mod:`gojax.geometry`: natural coordinates, interpolation and B matrices, segment frames;
- :mod:`gojax.model`: joint primitives, mechanisms, joint models, :class:`Model`;
- :mod:`gojax.solver`: :func:`solve`, :class:`Solver` and its methods, :class:`Solution`;
- :mod:`gojax.kinematics`: joint coordinate systems, angles, displacements, passive paths;
- :mod:`gojax.data`: :class:`Trial`, file readers and writers, force plates, events, lab axes;
- :mod:`gojax.subject`: marker sets, static calibration (:func:`build_model`), functional methods;
- :mod:`gojax.fitting`: mechanism constants fitted through the solver (:func:`fit_mechanism`);
- :mod:`gojax.study`: the seven-model comparison, validation, the synthetic subject, the demo;
- :mod:`gojax.view`: the interactive 3-D page of a solved trial (``gojax.view(model, trial, sol)``);
- :mod:`gojax.cli`: the ``gojax`` command.

Importing gojax changes nothing global: every public computation runs in float64 by
itself, and :func:`configure` is the explicit call for process-wide settings (float64
as JAX's default, the persistent compilation cache).

Importing gojax is cheap (no JAX): each sub-package, and each name below that comes from
one, is imported on first use (``gojax.solve``, ``from gojax import Model``), so that the
``gojax`` command's help and errors do not wait for JAX.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from . import _config
from ._config import configure
from ._errors import (
    CommandLineError,
    Error,
    FittingError,
    InputError,
    MarkerSetError,
    SubjectError,
    TrialFileError,
    UnknownNameError,
)

if TYPE_CHECKING:  # for type checkers and IDEs: the names that __getattr__ imports on first use
    from . import cli, data, fitting, geometry, kinematics, model, solver, study, subject, view
    from .data import (
        ForcePlate,
        SubjectMeasurements,
        Trial,
        detect_axes,
        detect_heel_strikes,
        load_force_plates,
        load_trial,
        read_measurements,
        to_standard_frame,
        write_trial_outputs,
    )
    from .fitting import FitHistory, Identifiability, PathTarget, fit_mechanism, fit_mechanism_files, passive_path
    from .kinematics import JointKinematics, MechanismPath, joint_kinematics, mechanism_path
    from .model import (
        FOOT,
        JOINT_MODELS,
        PELVIS,
        PRESETS,
        SEGMENTS,
        SHANK,
        THIGH,
        AxisAngle,
        Joint,
        JointConstraint,
        Ligament,
        MechanismPreset,
        Model,
        SphereOnPlane,
        SphereOnSphere,
        Spherical,
        build_joints,
        constraints,
        hinge_joint,
        marker_residuals,
        mechanism_constants,
        model_markers,
        parse_joint_model,
        preset,
        spherical_joint,
        universal_joint,
        with_mechanism_constants,
    )
    from .solver import (
        RESULT_NAMES,
        AugmentedLagrangian,
        KKTNewton,
        MissingMarkersWarning,
        Padding,
        RigidSQP,
        Solution,
        Solver,
        Timing,
        enable_compilation_cache,
        solve,
    )
    from .study import compare_vendor_angles, read_vendor_angles, synthetic
    from .subject import (
        MARKERSETS,
        BilateralCalibration,
        Calibration,
        FitCheck,
        FunctionalAxis,
        FunctionalCentre,
        MarkerSet,
        build_model,
        calibrate_static,
        check_fit,
        check_trial,
        detect_markerset,
        load_markerset,
        load_standard,
        sara_axis,
        score_centre,
        select_markers,
    )

#: The layers, imported on first use as attributes (``gojax.solver``).
_SUBPACKAGES = ("geometry", "model", "solver", "kinematics", "data", "subject", "fitting", "study", "view", "cli")

#: sub-package -> the public names it gives the top level, imported on first use.
_EXPORTS = {
    "model": (
        "FOOT",
        "JOINT_MODELS",
        "PELVIS",
        "PRESETS",
        "SEGMENTS",
        "SHANK",
        "THIGH",
        "AxisAngle",
        "Joint",
        "JointConstraint",
        "Ligament",
        "MechanismPreset",
        "Model",
        "SphereOnPlane",
        "SphereOnSphere",
        "Spherical",
        "build_joints",
        "constraints",
        "hinge_joint",
        "marker_residuals",
        "mechanism_constants",
        "model_markers",
        "parse_joint_model",
        "preset",
        "spherical_joint",
        "universal_joint",
        "with_mechanism_constants",
    ),
    "solver": (
        "RESULT_NAMES",
        "AugmentedLagrangian",
        "KKTNewton",
        "MissingMarkersWarning",
        "Padding",
        "RigidSQP",
        "Solution",
        "Solver",
        "Timing",
        "enable_compilation_cache",
        "solve",
    ),
    "kinematics": (
        "JointKinematics",
        "MechanismPath",
        "joint_kinematics",
        "mechanism_path",
    ),
    "data": (
        "ForcePlate",
        "SubjectMeasurements",
        "Trial",
        "detect_axes",
        "detect_heel_strikes",
        "load_force_plates",
        "load_trial",
        "read_measurements",
        "to_standard_frame",
        "write_trial_outputs",
    ),
    "subject": (
        "MARKERSETS",
        "BilateralCalibration",
        "Calibration",
        "FitCheck",
        "FunctionalAxis",
        "FunctionalCentre",
        "MarkerSet",
        "build_model",
        "calibrate_static",
        "check_fit",
        "check_trial",
        "detect_markerset",
        "load_markerset",
        "load_standard",
        "sara_axis",
        "score_centre",
        "select_markers",
    ),
    "fitting": (
        "FitHistory",
        "Identifiability",
        "PathTarget",
        "fit_mechanism",
        "fit_mechanism_files",
        "passive_path",
    ),
    "study": (
        "compare_vendor_angles",
        "read_vendor_angles",
        "synthetic",
    ),
}
_LAZY = {name: package for package, names in _EXPORTS.items() for name in names}

__all__ = [
    # layers
    "geometry",
    "model",
    "solver",
    "kinematics",
    "data",
    "subject",
    "fitting",
    "study",
    "view",
    "cli",
    "synthetic",
    # configuration and errors
    "configure",
    "Error",
    "InputError",
    "UnknownNameError",
    "TrialFileError",
    "MarkerSetError",
    "SubjectError",
    "FittingError",
    "CommandLineError",
    # model
    "Model",
    "JointConstraint",
    "Spherical",
    "AxisAngle",
    "SphereOnPlane",
    "Ligament",
    "SphereOnSphere",
    "Joint",
    "JOINT_MODELS",
    "parse_joint_model",
    "build_joints",
    "MechanismPreset",
    "PRESETS",
    "preset",
    "mechanism_constants",
    "with_mechanism_constants",
    "constraints",
    "model_markers",
    "marker_residuals",
    "spherical_joint",
    "universal_joint",
    "hinge_joint",
    "SEGMENTS",
    "FOOT",
    "SHANK",
    "THIGH",
    "PELVIS",
    # solve
    "solve",
    "Solver",
    "RigidSQP",
    "KKTNewton",
    "AugmentedLagrangian",
    "Padding",
    "Solution",
    "Timing",
    "RESULT_NAMES",
    "MissingMarkersWarning",
    "enable_compilation_cache",
    # kinematics
    "joint_kinematics",
    "JointKinematics",
    "mechanism_path",
    "MechanismPath",
    # data
    "Trial",
    "load_trial",
    "load_force_plates",
    "ForcePlate",
    "detect_axes",
    "to_standard_frame",
    "detect_heel_strikes",
    "write_trial_outputs",
    "SubjectMeasurements",
    "read_measurements",
    "compare_vendor_angles",
    "read_vendor_angles",
    # subject
    "build_model",
    "calibrate_static",
    "Calibration",
    "BilateralCalibration",
    "load_standard",
    "select_markers",
    "check_trial",
    "check_fit",
    "FitCheck",
    "MarkerSet",
    "MARKERSETS",
    "detect_markerset",
    "load_markerset",
    "score_centre",
    "sara_axis",
    "FunctionalCentre",
    "FunctionalAxis",
    # fitting
    "fit_mechanism",
    "fit_mechanism_files",
    "FitHistory",
    "Identifiability",
    "PathTarget",
    "passive_path",
]


def __getattr__(name: str):
    """Import a sub-package or one of its public names on first use (PEP 562), and keep it."""
    if name in _SUBPACKAGES:
        value = importlib.import_module(f"{__name__}.{name}")
    elif name in _LAZY:
        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    elif name == "__version__":
        value = _config.version()
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | {"__version__"})
