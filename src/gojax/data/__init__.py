"""Trials and files: :class:`Trial`, C3D/TRC/MOT readers, force plates, events, laboratory axes, output files.
"""

from ._io import AxesGuess, ForcePlate, FORCE_EXTENSIONS, TRIAL_EXTENSIONS, TrialFileError, detect_axes, detect_heel_strikes, length_scale, load_force_plates, load_trial, to_standard_frame
from ._outputs import ANGLE_COLUMNS, DISPLACEMENT_COLUMNS, OUTCOME_KEYS, plot_angles, summarise, write_csv, write_mot, write_trial_outputs
from ._trial import Trial

__all__ = ['AxesGuess', 'ForcePlate', 'FORCE_EXTENSIONS', 'TRIAL_EXTENSIONS', 'TrialFileError', 'detect_axes', 'detect_heel_strikes', 'length_scale', 'load_force_plates', 'load_trial', 'to_standard_frame', 'ANGLE_COLUMNS', 'DISPLACEMENT_COLUMNS', 'OUTCOME_KEYS', 'plot_angles', 'summarise', 'write_csv', 'write_mot', 'write_trial_outputs', 'Trial']
