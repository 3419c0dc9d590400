"""Result files of a solved trial, readable by spreadsheets, OpenSim and plotting tools.

Per trial (:func:`write_trial_outputs`):

``angles.csv``
    ``time`` (s), then ``hip_FE, hip_AA, hip_IER, knee_FE, knee_AA, knee_IER, ankle_FE,
    ankle_AA, ankle_IER`` in degrees (clinical signs of :mod:`gojax.kinematics`: flexion,
    dorsiflexion, adduction, inversion and internal rotation positive, either side).
``displacements.csv``
    ``time``, then ``knee_LM, knee_AP, knee_PD, ankle_LM, ankle_AP, ankle_PD, hip_LM, hip_AP,
    hip_PD`` in millimetres (lateral, anterior, proximal positive; exactly 0 for S, U and H
    joints; hip relative to its mean).
``frames.csv``
    per frame: ``time, result`` (code), ``status`` (its meaning, :data:`gojax.RESULT_NAMES`),
    ``constraint_residual``, ``marker_rms_mm``, ``visible_markers``.
``q.npz``
    ``q [F, 4, 12]`` natural coordinates (m), ``time``, ``result``, ``constraint_residual``,
    ``marker_residual [F, M]`` (m), ``marker_labels``, ``segment_names``.
``kinematics.mot``
    OpenSim storage (``inDegrees=yes``) with gait2354-style column names for the modelled side
    ``s`` (``r``/``l``): ``hip_flexion_s``, ``hip_adduction_s``, ``hip_rotation_s``,
    ``knee_angle_s`` (= -knee_FE: OpenSim's knee angle is negative in flexion),
    ``knee_adduction_s``, ``knee_rotation_s``, ``ankle_angle_s`` (dorsiflexion +),
    ``subtalar_angle_s`` (= ankle_AA, inversion +), ``ankle_rotation_s``, then the joint
    displacements in metres ``knee_LM_s`` ... ``hip_PD_s``. The JCS definitions are those of
    gojax, not of an OpenSim model: the names are for convenience.
``angles.png``
    the nine angles against time.
``summary.json``
    frames, converged_fraction, result counts and the frames of each outcome,
    max_constraint_residual, marker_rms_mm (overall, ``per_marker``, ``per_segment``),
    solve_seconds, compile_seconds, the calibration and the trial's gaps.

Both limbs (a model of :func:`gojax.model.bilateral_model`, ``side`` "both"):
``angles.csv`` has :data:`BILATERAL_ANGLE_COLUMNS`: per side (``right_``, then ``left_``) the nine
joint angles, the pelvis angles ``pelvis_tilt``, ``pelvis_obliquity``, ``pelvis_rotation`` and the
``foot_progression`` angle (degrees, :mod:`gojax.kinematics._pelvis`); ``displacements.csv`` has
:data:`BILATERAL_DISPLACEMENT_COLUMNS` (``right_knee_LM`` ...); together they are every column of
:meth:`gojax.JointKinematics.table`. ``kinematics.mot`` has the names above with the suffix ``_r``
or ``_l`` for each side (``hip_flexion_r`` ... ``hip_flexion_l`` ..., ``pelvis_tilt_r``,
``foot_progression_l``, ``knee_LM_r``: the pelvis and foot progression columns keep gojax's names,
being per side), ``q.npz`` the seven segments, ``angles.png`` both sides on the same panels
(right green, left red) with a pelvis row above the hip, knee and ankle rows, and
``summary.json`` ``"side": "both"``, ``joint_models`` (per side) and ``marker_rms_mm_per_side``
(each limb's foot, shank, thigh and pelvis markers, as a single-limb solve's ``marker_rms_mm``).

Frames that did not converge (or could not be solved: too few markers) are kept as rows,
with empty cells (CSV) or NaN (``.mot``, ``q.npz``: their q, constraint and marker residuals
too, so that no diverged iterate is mistaken for a result), and listed in ``summary.json``
and ``frames.csv``: no frame is dropped. The summary's statistics (marker RMS, largest
constraint residual) are over the converged frames, with the count of those that were not
(``frames_not_converged``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np

from .._drawing import frame_ranges
from ..kinematics import PELVIS_ANGLE_NAMES, joint_kinematics
from ..model import is_bilateral, limb_indices, segment_marker_rms
from ..solver import IMPLAUSIBLE, NONFINITE, NOT_CONVERGED, RESULT_NAMES, SUCCESS, TOO_FEW_MARKERS
from ._figures import angle_panels, plot_angles, plot_bilateral_angles

#: Result codes whose frames have a solution (kept in the files): converged, and converged with an
#: implausible fit (:func:`gojax.check_fit`; flagged, not hidden).
SOLVED_CODES = (SUCCESS, IMPLAUSIBLE)

__all__ = [
    "ANGLE_COLUMNS",
    "BILATERAL_ANGLE_COLUMNS",
    "BILATERAL_DISPLACEMENT_COLUMNS",
    "DISPLACEMENT_COLUMNS",
    "OUTCOME_KEYS",
    "angles_figure",
    "mask_unconverged",
    "plot_angles",
    "plot_bilateral_angles",
    "summarise",
    "write_csv",
    "write_mot",
    "write_trial_outputs",
]

ANGLE_COLUMNS = tuple(f"{j}_{a}" for j in ("hip", "knee", "ankle") for a in ("FE", "AA", "IER"))
DISPLACEMENT_COLUMNS = tuple(f"{j}_{d}" for j in ("knee", "ankle", "hip") for d in ("LM", "AP", "PD"))
_LIMB_ANGLES = ANGLE_COLUMNS + tuple(f"pelvis_{n}" for n in PELVIS_ANGLE_NAMES) + ("foot_progression",)
#: ``angles.csv``'s columns for both limbs (degrees): per side, the joint angles, the pelvis angles
#: and the foot progression angle.
BILATERAL_ANGLE_COLUMNS = tuple(f"{s}_{c}" for s in ("right", "left") for c in _LIMB_ANGLES)
#: ``displacements.csv``'s columns for both limbs (mm).
BILATERAL_DISPLACEMENT_COLUMNS = tuple(f"{s}_{c}" for s in ("right", "left") for c in DISPLACEMENT_COLUMNS)

_MOT_ANGLES = {
    "hip_FE": ("hip_flexion", 1.0),
    "hip_AA": ("hip_adduction", 1.0),
    "hip_IER": ("hip_rotation", 1.0),
    "knee_FE": ("knee_angle", -1.0),
    "knee_AA": ("knee_adduction", 1.0),
    "knee_IER": ("knee_rotation", 1.0),
    "ankle_FE": ("ankle_angle", 1.0),
    "ankle_AA": ("subtalar_angle", 1.0),
    "ankle_IER": ("ankle_rotation", 1.0),
}


#: Short names of the solver's result codes in ``summary.json``.
OUTCOME_KEYS = {
    SUCCESS: "converged",
    NOT_CONVERGED: "not_converged",
    NONFINITE: "nonfinite",
    TOO_FEW_MARKERS: "too_few_markers",
    IMPLAUSIBLE: "implausible",
}


def mask_unconverged(sol):
    """``sol`` with NaN q, constraint residual, marker residual and multipliers in every frame
    whose result is neither SUCCESS nor IMPLAUSIBLE (converged with an implausible fit, flagged by
    :func:`gojax.check_fit`: kept, its code says so); result codes, steps and timing kept.

    :func:`gojax.joint_kinematics` takes q only: give it ``mask_unconverged(sol).q`` so that
    frames that did not converge get NaN angles rather than the angles of their last
    iterate. The command line writes its files from the masked solution. Applying it twice
    changes nothing.
    """
    ok = np.isin(np.asarray(sol.result), SOLVED_CODES)

    def nan_where_not_ok(x):
        x = np.array(x, dtype=float)
        x[~ok] = np.nan
        return x

    return dataclasses.replace(
        sol,
        q=nan_where_not_ok(sol.q),
        constraint_residual=nan_where_not_ok(sol.constraint_residual),
        marker_residual=nan_where_not_ok(sol.marker_residual),
        multipliers=nan_where_not_ok(sol.multipliers),
    )


def _fmt(x: float, digits: int = 6) -> str:
    return "" if not math.isfinite(x) else f"{x:.{digits}f}"


def _rows(data, digits, separator: str, missing: str):
    """The lines of the table ``data [F, C]``, column ``c`` with ``digits[c]`` decimals and
    ``missing`` for a value that is not finite. A row of finite values is formatted by one
    ``%`` of the whole row (Python floats: a third of the time of one format per value, itself
    three times as fast as numpy's); the text is the same."""
    row_format = separator.join(f"%.{d}f" for d in digits)
    for row, finite in zip(data.tolist(), np.isfinite(data).all(1).tolist()):
        if finite:
            yield row_format % tuple(row)
        else:
            yield separator.join(f"%.{d}f" % x if math.isfinite(x) else missing for x, d in zip(row, digits))


def write_csv(path, time, columns: dict, digits: int = 6) -> Path:
    """A CSV file: ``time`` then ``columns`` (name -> ``[F]``); NaN becomes an empty cell."""
    path = Path(path)
    names = list(columns)
    data = np.column_stack([np.asarray(time, float)] + [np.asarray(columns[n], float) for n in names])
    with path.open("w", encoding="utf-8", newline="") as f:
        f.write(",".join(["time"] + names) + "\n")
        for line in _rows(data, [6] + [digits] * len(names), ",", ""):  # time to the µs
            f.write(line + "\n")
    return path


def write_mot(path, time, columns: dict, name: str = "gojax", in_degrees: bool = True) -> Path:
    """An OpenSim storage file (``.mot``): header, ``endheader``, tab-separated table (NaN as ``NaN``)."""
    path = Path(path)
    names = list(columns)
    data = np.column_stack([np.asarray(time, float)] + [np.asarray(columns[n], float) for n in names])
    lines = [
        str(name),
        "version=1",
        f"nRows={data.shape[0]}",
        f"nColumns={data.shape[1]}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        "endheader",
        "\t".join(["time"] + names),
    ]
    lines += _rows(data, [8] * data.shape[1], "\t", "NaN")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _tables(kin, ok, both: bool = False):
    """``(angles, displacements)``: the columns of ``angles.csv`` and ``displacements.csv``, NaN
    where ``ok`` is False (and where ``kin`` lacks a column)."""
    cols = kin.table() if both else kin.table(("hip", "knee", "ankle"))
    names = (BILATERAL_ANGLE_COLUMNS, BILATERAL_DISPLACEMENT_COLUMNS) if both else (ANGLE_COLUMNS, DISPLACEMENT_COLUMNS)
    out = []
    for columns in names:
        table = {}
        for c in columns:
            v = np.asarray(cols.get(c, np.full(ok.shape, np.nan)), float).copy()
            v[~ok] = np.nan
            table[c] = v
        out.append(table)
    return tuple(out)


def _mot_columns(angles: dict, disps: dict, side: str, prefix: str = "") -> tuple[dict, dict]:
    """One limb's ``kinematics.mot`` columns (suffix ``_r`` or ``_l``), ``(angles, displacements)``,
    from the ``angles.csv`` and ``displacements.csv`` columns named ``prefix + "hip_FE"`` ...:
    OpenSim's names and signs for the joint angles (degrees), then the pelvis and foot progression
    angles where ``angles`` has them; the displacements in metres."""
    s = "r" if side == "right" else "l"
    mot = {f"{_MOT_ANGLES[c][0]}_{s}": _MOT_ANGLES[c][1] * angles[prefix + c] for c in ANGLE_COLUMNS}
    mot.update({f"{c}_{s}": angles[prefix + c] for c in _LIMB_ANGLES[len(ANGLE_COLUMNS) :] if prefix + c in angles})
    return mot, {f"{c}_{s}": 1e-3 * disps[prefix + c] for c in DISPLACEMENT_COLUMNS}


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def summarise(
    model,
    trial,
    sol,
    *,
    calibration=None,
    gaps: dict | None = None,
    extra: dict | None = None,
) -> dict:
    """The ``summary.json`` content of a solved trial (JSON-friendly; NaN as null).

    Its statistics (``marker_rms_mm``, per marker and segment, ``max_marker_error_mm``,
    ``max_constraint_residual``) are over the converged frames only (those converged with an
    implausible fit included: ``implausible_frames`` counts them); ``frames_not_converged``
    counts the others (null statistics when no frame converged).

    Args:
        model: the solved :class:`~gojax.Model`.
        trial: the solved :class:`Trial`.
        sol: its :class:`~gojax.Solution`; its :attr:`~gojax.Solution.timing` (seconds,
            compile seconds, whether the spherical first stage ran) is written, null when
            it has none (a solution from inside ``jax.jit``).
        calibration: an object whose ``info()`` is written under ``"calibration"``.
        gaps: the marker gaps of the trial (``frames_with_missing_markers``, ``missing_frames``,
            ``longest_gap_frames``, ``segment_short_frames``).
        extra: more keys, written last.
    """
    timing = getattr(sol, "timing", None)
    sol = mask_unconverged(sol)
    res = np.asarray(sol.result)
    F = int(res.size)
    mr = np.asarray(sol.marker_residual)
    cr = np.asarray(sol.constraint_residual)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        per_marker = {lab: _num(1e3 * np.sqrt(np.nanmean(mr[:, k] ** 2))) for k, lab in enumerate(model.marker_labels)}
        overall = _num(1e3 * np.sqrt(np.nanmean(mr**2))) if np.isfinite(mr).any() else None
        max_marker = _num(1e3 * np.nanmax(mr)) if np.isfinite(mr).any() else None
        max_cr = _num(np.nanmax(cr)) if np.isfinite(cr).any() else None
    outcomes = {}
    for code, meaning in RESULT_NAMES.items():
        fr = np.flatnonzero(res == code)
        if fr.size:
            outcomes[OUTCOME_KEYS.get(code, str(code))] = {
                "code": int(code),
                "count": int(fr.size),
                "frames": frame_ranges(fr) if code != SUCCESS else None,
                "meaning": meaning,
            }
    time = np.asarray(trial.time if hasattr(trial, "time") else np.arange(F), float)
    out = {
        "trial": getattr(trial, "name", "trial"),
        "model": model.joint_model,
        "side": model.side,
        "frames": F,
        "time_range_s": [_num(time[0]), _num(time[-1])] if F else None,
        "rate_hz": _num(getattr(trial, "rate", float("nan"))),
        "converged_fraction": float(np.mean(res == SUCCESS)) if F else 0.0,
        "converged_frames": int(np.sum(res == SUCCESS)),
        "frames_not_converged": int(np.sum(~np.isin(res, SOLVED_CODES))),
        "implausible_frames": int(np.sum(res == IMPLAUSIBLE)),
        "statistics_over": "converged frames",
        "outcomes": outcomes,
        "max_constraint_residual": max_cr,
        "marker_rms_mm": overall,
        "max_marker_error_mm": max_marker,
        "marker_rms_mm_per_marker": per_marker,
        "marker_rms_mm_per_segment": {k: _num(v) for k, v in segment_marker_rms(model, mr).items()},
        "markers": list(model.marker_labels),
        "solve_seconds": None if timing is None else _num(timing.solve_seconds),
        "compile_seconds": None if timing is None else _num(timing.compile_seconds),
        "staged_solve": None if timing is None else bool(timing.staged),
        "fallback_frames": None if timing is None else int(timing.fallback_frames),
    }
    if is_bilateral(model):
        out["joint_models"] = dict(model.joint_models)
        seg = np.asarray(model.marker_segment, int)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out["marker_rms_mm_per_side"] = {
                side: _num(1e3 * np.sqrt(np.nanmean(x**2))) if np.isfinite(x).any() else None
                for side in ("right", "left")
                for x in [mr[:, np.isin(seg, limb_indices(model, side))]]
            }
    if gaps is not None:
        out["gaps"] = {
            "frames_with_missing_markers": gaps["frames_with_missing_markers"],
            "missing_frames_per_marker": gaps["missing_frames"],
            "longest_gap_frames": gaps["longest_gap_frames"],
            "segments_with_too_few_markers": {k: frame_ranges(v) for k, v in gaps["segment_short_frames"].items()},
        }
    if calibration is not None:
        out["calibration"] = calibration.info()
        sets = [c.markerset for c in getattr(calibration, "sides", {}).values()] or [
            getattr(calibration, "markerset", None)
        ]
        if all(getattr(ms, "roles", None) for ms in sets):  # how the labels were read: label -> role, the rest
            roles = {lab: r for ms in sets for lab, r in ms.roles.items()}
            out["calibration"]["protocol"] = sets[0].protocol
            out["calibration"]["marker_roles"] = roles
            # a label one limb does not use (the other limb's markers) is used when the other limb reads it
            out["calibration"]["labels_not_used"] = {
                lab: why
                for lab, why in sets[0].ignored.items()
                if lab not in roles and all(lab in ms.ignored for ms in sets)
            }
    if extra:
        out.update(extra)
    return out


def _figure_titles(model, trial) -> dict:
    limb = "both limbs" if is_bilateral(model) else f"{model.side} limb"
    return {
        "title": f"{getattr(trial, 'name', '')}: {model.joint_model} model, {limb}",
        "label": f"gojax {model.joint_model}",
    }


def angles_figure(model, trial, sol, kin=None) -> tuple:
    """``(time, rows, curves, title, size)``: what the ``angles.png`` of
    :func:`write_trial_outputs` draws, for a :class:`~gojax.data.FigureWorker` (``render(*this)``);
    ``sol`` and ``kin`` as for :func:`write_trial_outputs`."""
    sol = mask_unconverged(sol)
    if kin is None:
        kin = joint_kinematics(model, sol.q)
    ok = np.isin(np.asarray(sol.result), SOLVED_CODES)
    both = is_bilateral(model)
    angles, _ = _tables(kin, ok, both)
    return (np.asarray(trial.time, float), *angle_panels(angles, both, **_figure_titles(model, trial)))


def write_trial_outputs(
    out_dir, model, trial, sol, kin=None, summary: dict | None = None, *, plot: bool = True
) -> dict:
    """Write every result file of one solved trial into ``out_dir`` (created); returns name -> path.

    Frames that did not converge are NaN in every file (see :func:`mask_unconverged`); ``kin``
    should come from the masked q (it is computed so when None)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sol = mask_unconverged(sol)
    if kin is None:
        kin = joint_kinematics(model, sol.q)
    res = np.asarray(sol.result)
    ok = np.isin(res, SOLVED_CODES)
    time = np.asarray(trial.time, float)
    both = is_bilateral(model)
    angles, disps = _tables(kin, ok, both)
    paths = {}
    paths["angles.csv"] = write_csv(out / "angles.csv", time, angles)
    paths["displacements.csv"] = write_csv(out / "displacements.csv", time, disps)
    mr = np.asarray(sol.marker_residual)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rms = 1e3 * np.sqrt(np.nanmean(mr**2, axis=1))
    vis = np.isfinite(mr).sum(1)
    with (out / "frames.csv").open("w", encoding="utf-8") as f:
        f.write("time,result,status,constraint_residual,marker_rms_mm,visible_markers\n")
        cr = np.asarray(sol.constraint_residual)
        for k in range(len(res)):
            status = RESULT_NAMES.get(int(res[k]), "unknown").split(" (")[0].replace(",", ";")
            f.write(
                f"{time[k]:.6f},{int(res[k])},{status},{'' if not np.isfinite(cr[k]) else f'{cr[k]:.3e}'},"
                f"{_fmt(rms[k], 3)},{int(vis[k])}\n"
            )
    paths["frames.csv"] = out / "frames.csv"
    # not compressed: float64 coordinates shrink by 6 % under zlib, which took 4.7 ms instead of
    # 0.3 ms for a trial of 151 frames with both limbs (np.load reads either)
    np.savez(
        out / "q.npz",
        q=np.asarray(sol.q),
        time=time,
        result=res,
        constraint_residual=np.asarray(sol.constraint_residual),
        marker_residual=mr,
        marker_labels=np.array(model.marker_labels),
        segment_names=np.array(model.segment_names),
    )
    paths["q.npz"] = out / "q.npz"
    limbs = [(side, f"{side}_") for side in ("right", "left")] if both else [(model.side, "")]
    columns = [_mot_columns(angles, disps, side, prefix) for side, prefix in limbs]
    mot = {k: v for a, _ in columns for k, v in a.items()}  # the angles of each side, then the displacements
    mot.update({k: v for _, d in columns for k, v in d.items()})
    paths["kinematics.mot"] = write_mot(
        out / "kinematics.mot", time, mot, name=f"gojax {model.joint_model} {getattr(trial, 'name', '')}"
    )
    if plot:
        paths["angles.png"] = (plot_bilateral_angles if both else plot_angles)(
            out / "angles.png", time, angles, **_figure_titles(model, trial)
        )
    if summary is not None:
        (out / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
        paths["summary.json"] = out / "summary.json"
    return paths
