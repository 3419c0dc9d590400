""":func:`fit_mechanism_files`: ``gojax fit STATIC TRIAL [TRIAL ...]``, from files to files."""

from __future__ import annotations

import json
from pathlib import Path

from .._config import float64
from ..data import Trial
from ..solver import Solver
from ..subject import calibrate_static, load_standard
from ._fit import fit_mechanism

__all__ = ["fit_mechanism_files"]

_FILES = ("constants.json", "residuals.json", "history.json", "loss_history.png")


@float64
def fit_mechanism_files(
    static,
    trials,
    model: str = "PPS",
    params=("knee",),
    out=None,
    side: str = "right",
    steps: int = 30,
    *,
    regularisation: float = 1.0,
    markerset=None,
    solver: Solver | None = None,
    initial: str = "spherical",
    progress: bool = True,
) -> dict:
    """Build a model from a static trial, fit its mechanism constants to the dynamic
    trials, write the results.

    Args:
        static: static trial (C3D/TRC path or :class:`~gojax.Trial`).
        trials: one or more dynamic trials (paths or Trials), rotated to the laboratory
            frame of :func:`gojax.subject.load_standard` and their labels matched to the
            model's.
        model: joint model string (ankle, knee, hip), e.g. "PPS" or "SPS" (for
            ``side="both"`` also ``{"right": ..., "left": ...}``).
        params: constants to fit (see :func:`resolve_params`; with ``side="both"`` the joints
            carry their side: ``("right_knee",)``).
        out: output folder (created): ``constants.json`` (fitted constants in mm,
            before / after / prior), ``residuals.json`` (marker RMS before and after, per
            trial), ``history.json`` (everything), ``loss_history.png`` (figure).
        side: "right", "left" or "both" (one model of both limbs,
            :func:`gojax.calibrate_static` with ``side="both"``).
        steps, regularisation, solver, initial, progress: as :func:`fit_mechanism`.
        markerset: the marker set of the static calibration (:func:`gojax.subject.calibrate_static`).

    Returns:
        A summary dict (the JSON contents and the paths written under ``"files"``), with the
        fitted model under ``"fitted_model"`` and the :class:`FitHistory` under ``"history"``.
    """
    if isinstance(trials, (str, Path, Trial)):
        trials = [trials]
    loaded = [load_standard(t)[0] for t in trials]
    common = set(loaded[0].labels).intersection(*(tr.labels for tr in loaded[1:]))
    cal = calibrate_static(static, model, side, markerset, labels=sorted(common))
    loaded = [cal.prepare(tr) for tr in loaded]
    fitted, history = fit_mechanism(
        cal.model,
        loaded,
        params=params,
        regularisation=regularisation,
        steps=steps,
        solver=solver,
        initial=initial,
        progress=progress,
    )
    record = history.to_dict()
    ident = history.identifiability
    result = {
        "model": model,
        "side": side,
        "static": str(getattr(static, "name", static)),
        "trials": [tr.name for tr in loaded],
        "params": list(history.params),
        "constants_mm": record["constants_mm"],
        "before": history.before,
        "after": history.after,
        "valid": history.valid,
        "identifiability": record["identifiability"],
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        consts = {
            "model": model,
            "side": side,
            "units": "mm (points in each segment's anatomical frame; unit normals)",
            "params": list(history.params),
            **record["constants_mm"],
            "not_identifiable": [] if ident is None else list(ident.not_identifiable),
        }
        residuals = {
            "before": history.before,
            "after": history.after,
            "excluded_frames": history.excluded_frames,
            "failed_frames": history.failed_frames,
        }
        (out / "constants.json").write_text(json.dumps(consts, indent=2))
        (out / "residuals.json").write_text(json.dumps(residuals, indent=2))
        (out / "history.json").write_text(json.dumps(record, indent=2))
        history.plot(out / "loss_history.png")
        result["files"] = [str(out / n) for n in _FILES]
    result["fitted_model"] = fitted
    result["history"] = history
    return result
