"""Trials and files: :class:`Trial`, C3D/TRC/MOT readers, force plates, events, laboratory axes, output files.

Everything the readers return is in SI units on the file's own time base:

* markers in metres, ``NaN`` where a marker is missing (negative C3D residual, blank
  TRC cell, or an exact ``(0, 0, 0)`` point, which motion-capture software writes
  for "not seen");
* time in seconds; for a C3D the first frame is the file's own first frame number
  (``TRIAL:ACTUAL_START_FIELD`` when present, else the header's), so C3D event times
  and force-plate samples line up with the markers without any shift;
* forces in newtons, centres of pressure and plate corners in metres, in the
  laboratory frame of the file.

The laboratory frame is left as recorded (Y up in OpenSim TRC files, Z up in most
C3D files). :func:`detect_axes` guesses the vertical and walking directions and
:func:`to_standard_frame` rotates a trial into the package's frame: X anterior
(walking direction), Y up, Z to the right.

Problems with a file raise :class:`~gojax.TrialFileError` (a ``ValueError``) with a
message that names the file, the problem and a fix; a missing file raises
``FileNotFoundError``. Nothing is guessed silently: a truncated C3D, a TRC whose
header cannot be read or unknown length units are errors, not warnings.
"""

from .._errors import TrialFileError
from ._axes import AxesGuess, detect_axes, to_standard_frame
from ._events import detect_heel_strikes
from ._figures import SIDE_COLOURS, FigurePool, FigureWorker, plot_bilateral_angles
from ._files import FORCE_EXTENSIONS, TRIAL_EXTENSIONS
from ._forces import COP_MIN_FORCE_N, ForcePlate, load_force_plates
from ._load import load_trial
from ._measurements import SubjectMeasurements, read_measurements, read_processing
from ._outputs import (
    ANGLE_COLUMNS,
    BILATERAL_ANGLE_COLUMNS,
    BILATERAL_DISPLACEMENT_COLUMNS,
    DISPLACEMENT_COLUMNS,
    OUTCOME_KEYS,
    angles_figure,
    mask_unconverged,
    plot_angles,
    summarise,
    write_csv,
    write_mot,
    write_trial_outputs,
)
from ._trial import Trial
from ._units import length_scale

__all__ = [
    "ANGLE_COLUMNS",
    "BILATERAL_ANGLE_COLUMNS",
    "BILATERAL_DISPLACEMENT_COLUMNS",
    "SIDE_COLOURS",
    "plot_bilateral_angles",
    "COP_MIN_FORCE_N",
    "DISPLACEMENT_COLUMNS",
    "FORCE_EXTENSIONS",
    "OUTCOME_KEYS",
    "TRIAL_EXTENSIONS",
    "AxesGuess",
    "FigureWorker",
    "FigurePool",
    "ForcePlate",
    "SubjectMeasurements",
    "Trial",
    "TrialFileError",
    "detect_axes",
    "detect_heel_strikes",
    "length_scale",
    "load_force_plates",
    "load_trial",
    "angles_figure",
    "mask_unconverged",
    "plot_angles",
    "read_measurements",
    "read_processing",
    "summarise",
    "to_standard_frame",
    "write_csv",
    "write_mot",
    "write_trial_outputs",
]
