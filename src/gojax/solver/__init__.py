"""Multibody kinematics optimisation of whole trials: :func:`solve`, its settings and results.

:func:`solve` is the one entry point; a :class:`Solver` says how (a method object with its
strategy fields, the fallback methods, the staged start of parallel mechanisms, padding);
a :class:`Solution` holds per-frame results and result codes (:data:`RESULT_NAMES`).
Below it: marker moments, the marker-based initial guess, the rigid-segment SQP (its loop
carried by :func:`optimistix.root_find`), its joint Jacobians and its Newton steps (the
Lagrangian's curvature and the KKT system of the skeleton's tree), the optimistix
KKT-Newton and augmented-Lagrangian methods, the one
implicit-differentiation rule, the one padding rule (a trial's frames spread over calls that
run side by side on the host's cores), and the caches of compiled programs
(JAX's persistent compilation cache and gojax's program cache; :func:`warm_up` fills them) and
their tiered compilation (quick programs first, optimised ones once they pay: :func:`use_quick`).
"""

from .._cache import (
    QUICK_OPTIONS,
    TIER_FRAMES,
    default_cache_dir,
    enable_compilation_cache,
    memory_maps,
    preload_programs,
    prepare_program,
    program_folder,
    release_compiled_if_needed,
    run_program,
    use_quick,
)
from ._core import is_staged, solve_arrays, start_arrays, take_where
from ._implicit import implicit_solution
from ._initial import MIN_MARKERS, frames_with_enough_markers, initial_guess, initial_pose, kabsch_rotation
from ._joint_jacobians import group_jacobians, joint_groups, joint_jacobian
from ._markers import MissingMarkersWarning, as_marker_array
from ._moments import MarkerMoments, marker_moments
from ._newton import al_frame, batched, kkt_frame, kkt_residual
from ._padding import frame_rows, pad_markers, padded_model
from ._programs import main_program_labels, program_label
from ._results import IMPLAUSIBLE, NONFINITE, NOT_CONVERGED, RESULT_NAMES, SUCCESS, TOO_FEW_MARKERS, Solution, Timing
from ._settings import BATCHINGS, COMPILATIONS, AugmentedLagrangian, KKTNewton, Padding, RigidSQP, Solver
from ._side_by_side import MAX_AUTO_WORKERS, host_cores, host_workers, side_by_side
from ._solve import frame_sharding, solve, warm_up
from ._sqp import full_multipliers, marker_gradient_hessian, natural_marker_gradient, project_to_rigid, solve_sqp

__all__ = [
    # the entry point, its settings and results
    "solve", "warm_up", "Solver", "RigidSQP", "KKTNewton", "AugmentedLagrangian", "Padding", "BATCHINGS",
    "COMPILATIONS", "Solution", "Timing", "RESULT_NAMES", "SUCCESS", "NOT_CONVERGED", "NONFINITE", "IMPLAUSIBLE", "TOO_FEW_MARKERS",
    "MissingMarkersWarning",
    # the pieces below it
    "as_marker_array", "solve_arrays", "start_arrays", "is_staged", "take_where", "implicit_solution", "kkt_residual", "kkt_frame", "al_frame",
    "batched", "padded_model", "pad_markers", "frame_rows", "host_cores", "host_workers", "side_by_side", "MAX_AUTO_WORKERS", "frame_sharding", "MarkerMoments", "marker_moments",
    "MIN_MARKERS", "frames_with_enough_markers", "initial_guess", "initial_pose", "kabsch_rotation", "solve_sqp", "project_to_rigid",
    "full_multipliers", "joint_jacobian", "joint_groups", "group_jacobians", "marker_gradient_hessian", "natural_marker_gradient",
    # the compilation and program caches and the memory-map guard
    "enable_compilation_cache", "default_cache_dir", "run_program", "prepare_program", "program_folder", "memory_maps",
    "release_compiled_if_needed", "preload_programs", "program_label", "main_program_labels",
    "use_quick", "TIER_FRAMES", "QUICK_OPTIONS",
]  # fmt: skip
