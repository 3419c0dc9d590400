"""The seven-model comparison of Duprey et al. (2010), validation against a known truth, the synthetic subject, demo,
the one-page gait report of a trial."""

from ._compare import (
    ANGLE_COLUMNS,
    CYCLE,
    DISPLACEMENT_COLUMNS,
    PAIRS,
    ModelComparison,
    Validation,
    compare_models,
    gait_cycles,
    heel_strikes_from_markers,
    normalise_to_cycle,
    validate_models,
)
from ._demo import run_demo
from ._gait_report import (
    GAIT_PANELS,
    NORMATIVE_VARIABLES,
    SIDE_COLOURS,
    Normative,
    gait_report_figure,
    read_normative,
    write_gait_report,
)
from ._report import markdown_table, write_figures, write_tables, write_validation
from ._vendor import compare_vendor_angles, plot_vendor_comparison, read_vendor_angles

__all__ = [
    "write_gait_report",
    "gait_report_figure",
    "read_normative",
    "Normative",
    "NORMATIVE_VARIABLES",
    "GAIT_PANELS",
    "SIDE_COLOURS",
    "synthetic",
    "compare_vendor_angles",
    "read_vendor_angles",
    "plot_vendor_comparison",
    "PAIRS",
    "CYCLE",
    "ANGLE_COLUMNS",
    "DISPLACEMENT_COLUMNS",
    "ModelComparison",
    "Validation",
    "compare_models",
    "validate_models",
    "gait_cycles",
    "heel_strikes_from_markers",
    "normalise_to_cycle",
    "run_demo",
    "write_tables",
    "write_figures",
    "write_validation",
    "markdown_table",
]
from . import synthetic
