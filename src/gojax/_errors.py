"""The exceptions of gojax: one root, :class:`Error`, and one subclass per kind of problem.

Every message says what is wrong and how to fix it. Inside jitted code nothing is
raised: each frame gets a result code instead (:data:`gojax.RESULT_NAMES`).
"""

from __future__ import annotations

__all__ = [
    "Error",
    "InputError",
    "UnknownNameError",
    "TrialFileError",
    "MarkerSetError",
    "SubjectError",
    "FittingError",
    "CommandLineError",
]


class Error(Exception):
    """Root of every exception that gojax raises on purpose."""


class InputError(Error, ValueError):
    """An argument of the wrong shape, units or value (a marker array, settings, a model string)."""


class UnknownNameError(InputError, KeyError):
    """A name the model, trial, marker set or preset does not have (a marker label, a joint,
    a constant); the message lists the names it has."""

    def __str__(self) -> str:  # the message as written, not KeyError's quoted repr
        return str(self.args[0]) if self.args else ""


class TrialFileError(Error, ValueError):
    """A C3D/TRC/MOT file that cannot be read exactly as written; the message names the file and line."""


class MarkerSetError(Error, ValueError):
    """A trial's labels that no marker set fits, or a marker set file that cannot be used."""


class SubjectError(Error, ValueError):
    """A static or a trial that cannot give (or fit) a subject's model as it is: implausible sizes,
    collinear markers, units that differ from the static's, no usable frame."""


class FittingError(Error, ValueError):
    """Mechanism constants that cannot be fitted with the data and settings given."""


class CommandLineError(Error):
    """A command-line usage problem; the message names the option to change."""
