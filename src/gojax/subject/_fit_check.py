"""The public fit check of a solved trial against its static calibration, for one limb or both
(the checks themselves: :mod:`gojax.subject._plausibility`)."""

from __future__ import annotations

from ._bilateral import combined_fit_check
from ._plausibility import FitCheck, check_limb

__all__ = ["check_fit"]


def check_fit(calibration, trial, solution) -> FitCheck:
    """Check a solved trial against its static calibration (:mod:`gojax.subject._plausibility`).

    Args:
        calibration: the :class:`~gojax.subject.Calibration` whose ``model`` solved ``trial``,
            or the :class:`~gojax.subject.BilateralCalibration` of both limbs.
        trial: the solved :class:`~gojax.Trial` (prepared: :meth:`Calibration.prepare`), metres.
        solution: its :class:`~gojax.Solution` (only its ``result`` codes are used: which frames
            converged).

    Returns:
        A :class:`FitCheck`: per-frame result codes (``IMPLAUSIBLE`` for converged frames that
        fail the check), the measures, the thresholds used and the findings per segment.
        :meth:`FitCheck.apply` puts its codes into the solution; :meth:`FitCheck.warning`
        says what was found in words.
    """
    if getattr(calibration, "side", None) == "both":
        return combined_fit_check(
            {side: check_limb(cal, trial, solution, side) for side, cal in calibration.sides.items()},
            calibration,
        )
    return check_limb(calibration, trial, solution)
