"""The exit status of the ``gojax`` command, and its text for ``--help`` (imports nothing: the
parser's help needs it before any sub-command runs)."""

__all__ = ["EXIT_ERROR", "EXIT_NOTHING", "EXIT_OK", "EXIT_PARTIAL", "EXIT_STATUS_HELP"]

#: Every requested trial and model solved every frame of the trial's solvable interval (the
#: frames at the trial's start and end without enough markers are reported, see _outcome.edge_frames).
EXIT_OK = 0
#: A command-line or input error stopped the command before anything was solved (nothing written).
EXIT_ERROR = 2
#: Some frames, trials or models could not be solved, or converged with an implausible fit
#: (:func:`gojax.check_fit`); the results of the rest are written.
EXIT_PARTIAL = 3
#: Nothing could be solved: no frame of any trial and model converged.
EXIT_NOTHING = 4

EXIT_STATUS_HELP = (
    f"exit status: {EXIT_OK} when every trial and model was solved in every frame from the first to the last "
    "one with enough markers (frames before or after, the subject out of view, are reported); "
    f"{EXIT_PARTIAL} when some frames, trials or models could not be solved, or converged with an "
    "implausible fit (markers that do not match the static: result 4 in frames.csv; results are written for "
    f"the rest, and the console says which); {EXIT_NOTHING} when nothing could be solved (no frame "
    f"converged); {EXIT_ERROR} for a command-line or input error that stopped the command before "
    "solving (a missing file, an unreadable static, a bad option)."
)
