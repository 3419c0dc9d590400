"""Mechanism constants fitted to a subject's data by gradient through the solver.

The constants of a model's parallel mechanisms (P joints: ligament attachment points and
lengths, sphere centres and radii, plane points and normals; mm, in each segment's
anatomical frame, see :mod:`gojax.model`) are fitted by least squares,
differentiating through every frame's constrained solve by the implicit function
theorem (the one rule :func:`gojax.solver.implicit_solution`), never by unrolling the
solver's iterations.

- :func:`fit_mechanism`: the fit, on marker trials (``loss="markers"``: the weighted
  squared marker residuals of the whole-trial solve, mm^2) or on a reference passive path
  (a :class:`PathTarget`: JCS angles in degrees and displacements in mm of another
  mechanism, say); returns the fitted model and a :class:`FitHistory`. A model of both limbs
  (:func:`gojax.model.bilateral_model`) names its mechanisms with their side: ``"right_knee"``;
- :func:`fit_mechanism_files`: the same from a static and dynamic trial files, writing
  JSON results and a figure (``gojax fit``);
- :func:`parametrisation`, :class:`Parametrisation`, :func:`resolve_params`: the scaled
  parameters (about 1 mm each) and the bounded maps that keep every constant physically
  valid (points within a bound, positive lengths, unit normals);
- :func:`marker_loss`, :func:`passive_path`: differentiable building blocks for a loss
  of your own;
- :class:`Identifiability`: which constants the data determine, at the optimum.

Loss = data term + ``regularisation * sum(((value - prior) / scale)^2)`` with
``scale = 1 mm`` for points, lengths and radii and ``NORMAL_UNIT`` (1 degree) for the
components of normals; ``prior`` is the starting model (or ``prior=``). The optimiser is
:class:`optimistix.LevenbergMarquardt` by default, inside one jitted loop.
"""

from ._files import fit_mechanism_files
from ._fit import fit_mechanism
from ._history import FitHistory
from ._identifiability import Identifiability
from ._losses import marker_loss
from ._parametrisation import NORMAL_UNIT, Parametrisation, parametrisation, resolve_params
from ._paths import PathTarget, passive_path

__all__ = [
    "fit_mechanism",
    "fit_mechanism_files",
    "FitHistory",
    "Identifiability",
    "PathTarget",
    "passive_path",
    "marker_loss",
    "parametrisation",
    "Parametrisation",
    "resolve_params",
    "NORMAL_UNIT",
]
