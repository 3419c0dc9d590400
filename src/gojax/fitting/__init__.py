"""Fitting mechanism constants to a subject's data by gradient through the solver.
"""

from ._fit import NORMAL_UNIT, CalibrationHistory, Identifiability, PathTarget, calibrate, calibrate_files, Parametrisation, marker_loss, parametrisation, passive_path, resolve_params, solve_differentiable

__all__ = ['NORMAL_UNIT', 'CalibrationHistory', 'Identifiability', 'PathTarget', 'calibrate', 'calibrate_files', 'Parametrisation', 'marker_loss', 'parametrisation', 'passive_path', 'resolve_params', 'solve_differentiable']
