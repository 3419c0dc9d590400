"""The seven-model comparison of Duprey et al. (2010), validation against a known truth, the synthetic subject, demo.
"""

from ._compare import PAIRS, ANGLE_COLUMNS, DISPLACEMENT_COLUMNS, ModelComparison, Validation, compare_models, validate_models, gait_cycles, heel_strikes_from_markers, normalise_to_cycle
from ._demo import run_demo
from ._report import write_tables, write_figures, write_validation, markdown_table

__all__ = ['synthetic', 'PAIRS', 'ANGLE_COLUMNS', 'DISPLACEMENT_COLUMNS', 'ModelComparison', 'Validation', 'compare_models', 'validate_models', 'gait_cycles', 'heel_strikes_from_markers', 'normalise_to_cycle', 'run_demo', 'write_tables', 'write_figures', 'write_validation', 'markdown_table']
from . import synthetic
