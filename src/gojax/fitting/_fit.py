""":func:`fit_mechanism`: a model's mechanism constants fitted to data by gradient through the solver."""

from __future__ import annotations

import math
import time

import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._config import float64
from .._errors import FittingError, InputError
from ..model import Model, mechanism_constants
from ..solver import Solver
from ._history import FitHistory, residual_summary
from ._identifiability import identifiability as identifiability_at
from ._loop import optimiser, run
from ._losses import ScalarLoss, marker_problem, path_problem, residuals
from ._parametrisation import parametrisation
from ._paths import PathTarget

__all__ = ["fit_mechanism"]


@float64
def fit_mechanism(
    model: Model,
    trials=None,
    params=("knee",),
    loss="markers",
    regularisation: float = 1.0,
    steps: int = 30,
    optimizer="levenberg-marquardt",
    *,
    prior: Model | None = None,
    solver: Solver | None = None,
    initial: str = "spherical",
    bound_mm: float = 20.0,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    progress: bool = True,
    identifiability: bool = True,
    null_tol: float = 0.01,
) -> tuple[Model, FitHistory]:
    """Fit parallel-mechanism constants to data by gradient through the solver.

    Args:
        model: the starting model (its P constants are the starting values, and the
            regularisation prior unless ``prior`` is given).
        trials: for ``loss="markers"``: a :class:`~gojax.Trial` or ``[F, M, 3]`` marker
            array (metres), or a list of them; ignored for a :class:`PathTarget`.
        params: what to fit (see :func:`resolve_params`): ``("knee",)``,
            ``("knee.ACL_length", "knee.PCL")``, ``("ankle",)``, ``"knee.*_length"``...; for a
            model of both limbs (:func:`gojax.model.bilateral_model`) the joints carry their
            side: ``("right_knee",)``, ``"left_knee.ACL_length"``. Every frame is then one
            solve of both limbs, so fitting one limb's constants moves the shared pelvis too.
        loss: ``"markers"`` (mean over frames of the weighted squared marker residuals,
            mm^2) or a :class:`PathTarget` (passive path against a reference motion).
        regularisation: lambda of ``lambda * sum(((value - prior) / scale)^2)`` (scale 1 mm,
            1 degree for normals); 0 for none.
        steps: maximum optimiser steps (each is one whole-trial solve and its Jacobian).
        optimizer: "levenberg-marquardt" (default), "dogleg", "bfgs" or an optimistix
            least-squares solver or minimiser.
        prior: model whose constants the regularisation pulls towards (default ``model``).
        solver: the :class:`~gojax.Solver` of every solve (default ``gj.Solver()``, as
            :func:`gojax.solve`). Its ``staged`` field is not used: ``initial`` decides.
        initial: initial guess of every frame's solve: "spherical" (default: the solution
            of the same model with spherical knee and ankle, computed once; a parallel
            mechanism has several assembly branches and a solve started from the markers
            can land on a wrong one on real data) or "markers" (the marker-based guess).
            Either is fixed during the fit, so the loss is a deterministic, continuous
            function of the constants.
        bound_mm: how far (mm, scaled by shank length / 0.40 m) a point may move from its
            starting value.
        rtol, atol: the optimiser's stopping tolerances (on the parameters, ~mm, and residuals).
        progress: print a progress bar with the loss after every step.
        identifiability: compute the :class:`Identifiability` at the optimum.
        null_tol: a direction of the constants is "not determined by the data" when moving
            them 1 mm (scaled unit) along it changes the RMS marker residual (path residual)
            by less than this (mm; deg or mm).

    Returns:
        ``(fitted_model, history)``: the model with the fitted constants and a
        :class:`FitHistory` (``print(history.summary())``).

    Frames that the solver cannot solve with the starting constants are excluded from the
    loss and reported; a step with which other frames would fail is rejected.

    Raises:
        InputError: arguments of the wrong kind or value.
        FittingError: ``params`` that name nothing to fit, a path target for another
            joint, no frame solvable with the starting constants.
    """
    t0 = time.perf_counter()
    if not isinstance(model, Model):
        raise InputError(
            f"gj.fit_mechanism fits the mechanism constants of a Model (got {type(model).__name__}); to build a model "
            "from a static trial use gj.build_model(static, joints=..., side=...)"
        )
    solver = Solver() if solver is None else solver
    if not isinstance(solver, Solver):
        raise InputError(f"solver must be a gj.Solver, got {type(solver).__name__}")
    if not regularisation >= 0:
        raise InputError(f"regularisation must be >= 0, got {regularisation}")
    if int(steps) < 1:
        raise InputError("steps must be >= 1")
    layout = parametrisation(model, params, prior, bound_mm)
    keys = layout.keys
    reg = jnp.asarray(math.sqrt(float(regularisation)))
    opt = optimiser(optimizer, rtol, atol)

    if isinstance(loss, PathTarget):
        kind, what = "path", "reference path"
        prob, names, bounds = path_problem(model, layout, loss, reg)
    elif isinstance(loss, str) and loss == "markers":
        kind, what = "markers", "observed motion"
        prob, names, bounds = marker_problem(model, layout, trials, solver, initial, reg)
    else:
        raise InputError(f"unknown loss {loss!r}: 'markers' or a gj.PathTarget")

    fn = ScalarLoss() if isinstance(opt, optx.AbstractMinimiser) else residuals
    if progress:
        n_items = int(prob.use.shape[0])
        print(
            f"fit_mechanism: {layout.n} parameters ({len(keys)} constants: {', '.join(keys[:6])}"
            f"{' ...' if len(keys) > 6 else ''}), {n_items} {'frames' if kind == 'markers' else 'path poses'}, "
            "compiling...",
            flush=True,
        )
    p0 = jnp.zeros(layout.n)
    y, k, done, hist, J, aux0, aux1, use = run(opt, fn, p0, prob, int(steps), jnp.asarray(bool(progress)))
    use = np.asarray(use)
    if not use.any():
        raise FittingError(
            "no frame could be solved with the starting constants: check the model and the trials"
            + (" (try initial='spherical')" if kind == "markers" and initial == "markers" else "")
        )
    y = np.asarray(y)
    n_steps = int(k)
    fitted = layout.apply(model, jnp.asarray(y))

    conv1 = np.asarray(aux1["converged"])
    excluded = {name: np.flatnonzero(~use[a:b]).tolist() for name, (a, b) in zip(names, bounds)}
    failed = {name: np.flatnonzero(use[a:b] & ~conv1[a:b]).tolist() for name, (a, b) in zip(names, bounds)}
    valid = layout.validity(y)
    valid["all_frames_solved" if kind == "markers" else "path_assembles"] = not any(failed.values())
    ident = None
    if identifiability:
        solved = use & conv1
        if kind == "markers":  # observations per frame: visible markers, or a path pose's 5 residuals
            n_obs = float(np.mean(np.asarray(aux1["n_visible"])[solved])) if solved.any() else 1.0
        else:
            n_obs = 5.0
        fixed = {j: mechanism_constants(model, j) for j in {c.joint for c in layout.consts}}
        ident = identifiability_at(layout, J, y, n_obs, null_tol, what, fixed)
    history = FitHistory(
        params=keys,
        loss=np.asarray(hist["loss"])[:n_steps],
        data_loss=np.asarray(hist["data"])[:n_steps],
        reg_loss=np.asarray(hist["reg"])[:n_steps],
        accepted=np.asarray(hist["accepted"])[:n_steps],
        initial=layout.constants(np.zeros(layout.n)),
        final=layout.constants(y),
        prior={c.key: np.asarray(v) for c, v in zip(layout.consts, layout.prior)},
        initial_loss=float(aux0["data_loss"]),
        final_loss=float(aux1["data_loss"]),
        before=residual_summary(kind, aux0, use, names, bounds),
        after=residual_summary(kind, aux1, use, names, bounds),
        excluded_frames=excluded,
        failed_frames=failed,
        identifiability=ident,
        valid=valid,
        converged=bool(done),
        n_steps=n_steps,
        seconds=time.perf_counter() - t0,
        optimizer=type(opt).__name__,
        regularisation=float(regularisation),
        loss_kind=kind,
        layout=layout,
    )
    if progress:
        print(history.summary(), flush=True)
    return fitted, history
