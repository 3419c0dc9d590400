"""The study of the seed paper: the seven joint models on the same trials.

:func:`compare_models` solves every model on every trial, normalises the joint
kinematics to the gait cycle, and gives the paper's Table 1 (RMS differences of joint
rotations, degrees) and Table 2 (RMS differences of joint displacements, mm) for its
twelve model pairs, averaged over trials as the paper averages its subjects. With
``side="both"`` every model is the seven-segment model of both lower limbs
(:func:`gojax.model.bilateral_model`), each side is normalised to its own gait cycles, and the
tables have one set of columns per side (``"right_knee_FE"`` ...; :meth:`ModelComparison.table_rows`
gives one side's).
:func:`validate_models` answers what the paper could not: on semi-synthetic trials with a
known true bone motion, how far each model is from the truth.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .._config import float64
from .._errors import InputError
from ..data import Trial
from ..kinematics._jcs import joint_kinematics
from ..model._bilateral import SIDES, limb_indices
from ..model._joint_models import JOINT_MODELS
from ..model._model import FOOT, PELVIS, Model
from ..solver import Solution, release_compiled_if_needed, solve

__all__ = [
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
    "side_columns",
]

#: The paper's twelve model pairs, in its order.
PAIRS = (
    ("USS", "SSS"),
    ("PSS", "SSS"),
    ("USS", "PSS"),
    ("SPS", "PPS"),
    ("SHS", "SSS"),
    ("SPS", "SSS"),
    ("SHS", "SPS"),
    ("PSS", "PPS"),
    ("UHS", "SSS"),
    ("PPS", "SSS"),
    ("UHS", "PPS"),
    ("PSS", "SPS"),
)
ANGLE_COLUMNS = tuple(f"{j}_{a}" for j in ("hip", "knee", "ankle") for a in ("FE", "AA", "IER"))
DISPLACEMENT_COLUMNS = tuple(f"{j}_{a}" for j in ("knee", "ankle") for a in ("LM", "AP", "PD"))
CYCLE = np.linspace(0.0, 100.0, 101)
_STUDY_SIDES = ("right", "left", "both")


def side_columns(columns, side: str, sides) -> tuple:
    """``columns`` as a comparison of ``sides`` names them: unchanged for one limb, prefixed
    ``"{side}_"`` for both (``"right_knee_FE"``)."""
    return tuple(columns) if len(sides) == 1 else tuple(f"{side}_{c}" for c in columns)


def _check_side(side):
    if side not in _STUDY_SIDES:
        raise InputError(f"side must be 'right', 'left' or 'both', got {side!r}")


# --------------------------------------------------------------------------- gait cycle


@float64
def heel_strikes_from_markers(q, time_s, side_sign: float = 1.0, min_gap_s: float = 0.6):
    """Heel strikes (s) from the solved kinematics, after Zeni et al. 2008: the instants
    where the ankle centre is farthest anterior of the pelvis (lab X anterior)."""
    q = np.asarray(q)
    x = q[:, FOOT, 3] - q[:, PELVIS, 6]
    ok = np.isfinite(x)
    if ok.sum() < 5:
        return np.array([])
    t = np.asarray(time_s)[ok]
    x = x[ok]
    # local maxima above the midline of the excursion
    mid = 0.5 * (np.nanmax(x) + np.nanmin(x))
    peaks = [i for i in range(1, len(x) - 1) if x[i] >= x[i - 1] and x[i] > x[i + 1] and x[i] > mid]
    out = []
    for i in peaks:
        if out and t[i] - out[-1] < min_gap_s:
            continue
        # parabolic refinement
        y0, y1, y2 = x[i - 1], x[i], x[i + 1]
        den = y0 - 2 * y1 + y2
        off = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        out.append(t[i] + off * (t[i + 1] - t[i]))
    return np.asarray(out)


@float64
def gait_cycles(trial: Trial, side: str, q=None) -> tuple[np.ndarray, str]:
    """Heel-strike times (s) of ``side`` and where they came from: the file's events,
    else the solved kinematics (``q``, Zeni's method)."""
    key = f"{side.capitalize()} Foot Strike"
    strikes = np.asarray(trial.events.get(key, []), float)
    t0, t1 = trial.time[0], trial.time[-1]
    strikes = strikes[(strikes >= t0) & (strikes <= t1)]
    if strikes.size >= 2:
        return np.sort(strikes), "events"
    if q is not None:
        hs = heel_strikes_from_markers(q, trial.time)
        if hs.size >= 2:
            return hs, "kinematics (Zeni)"
    return np.array([]), "none"


@float64
def normalise_to_cycle(time_s, values, strikes):
    """Mean over the complete gait cycles of ``values`` ``[F, k]``, on 0-100 % (101
    points); with fewer than two strikes, the whole trial is normalised instead.
    Returns ``(curve [101, k], n_cycles)``."""
    t = np.asarray(time_s)
    v = np.asarray(values, float)
    if v.ndim == 1:
        v = v[:, None]
    spans = list(zip(strikes[:-1], strikes[1:])) if len(strikes) >= 2 else [(t[0], t[-1])]
    curves = []
    for a, b in spans:
        pct = 100.0 * (t - a) / (b - a)
        sel = (pct >= -1e-9) & (pct <= 100 + 1e-9)
        if sel.sum() < 5:
            continue
        curves.append(np.stack([np.interp(CYCLE, pct[sel], v[sel, k]) for k in range(v.shape[1])], -1))
    if not curves:
        return np.full((CYCLE.size, v.shape[1]), np.nan), 0
    return np.nanmean(np.stack(curves), axis=0), (len(curves) if len(strikes) >= 2 else 0)


# --------------------------------------------------------------------------- comparison


@dataclass
class ModelComparison:
    """Result of :func:`compare_models`.

    Attributes:
        models: the joint models compared.
        curves: ``curves[trial][model][column]`` -> ``[101]`` over 0-100 % of the gait cycle
            (the columns of :meth:`gojax.JointKinematics.table`: ``"knee_FE"`` ... for one limb,
            ``"right_knee_FE"`` ... for both, each side over its own gait cycle).
        table1, table2: ``{pair: {column: RMS difference}}`` (deg / mm), plus "Average"; the
            columns are :data:`ANGLE_COLUMNS` and :data:`DISPLACEMENT_COLUMNS`, prefixed
            ``"right_"`` and ``"left_"`` for both limbs (:meth:`table_rows` gives one side's).
        solutions: ``solutions[trial][model]`` -> :class:`~gojax.Solution`.
        cycles: per trial, (number of cycles, their source); for both limbs, per trial
            ``{"right": (n, source), "left": (n, source)}`` (:meth:`cycles_of` reads either).
        seconds: per model, the solve time over all trials.
        side: "right", "left" or "both".
    """

    models: tuple
    curves: dict
    table1: dict
    table2: dict
    solutions: dict = field(repr=False, default_factory=dict)
    cycles: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    side: str = "right"

    @property
    def sides(self) -> tuple:
        """The limbs compared: ``(side,)``, or ``("right", "left")`` for both."""
        return SIDES if self.side == "both" else (self.side,)

    def _side(self, side):
        if side is None:
            if self.side == "both":
                raise InputError("this comparison has both limbs: name a side, 'right' or 'left'")
            return self.side
        if side not in self.sides:
            raise InputError(f"this comparison has the {' and '.join(self.sides)} limb(s), not {side!r}")
        return side

    def columns(self, which: int, side: str | None = None) -> tuple:
        """The keys of table ``which`` (1: angles, 2: displacements) for ``side`` (needed for both
        limbs; prefixed ``"right_"``/``"left_"`` then)."""
        cols = ANGLE_COLUMNS if which == 1 else DISPLACEMENT_COLUMNS
        return side_columns(cols, self._side(side), self.sides)

    def table_rows(self, which: int, side: str | None = None):
        """``(columns, [(pair, [values])])`` of table ``which`` (1: angles, deg; 2: displacements,
        mm) for ``side`` (needed for both limbs): the columns unprefixed (``"knee_FE"``)."""
        cols = ANGLE_COLUMNS if which == 1 else DISPLACEMENT_COLUMNS
        keys = self.columns(which, side)
        table = self.table1 if which == 1 else self.table2
        return cols, [(name, [table[name][c] for c in keys]) for name in table]

    def cycles_of(self, trial: str, side: str | None = None) -> tuple:
        """``(number of gait cycles, their source)`` of ``trial``'s ``side`` (needed for both limbs)."""
        side, c = self._side(side), self.cycles.get(trial)
        if c is None:
            return 0, "none"
        return c[side] if self.side == "both" else c


def _pair_name(a, b):
    return f"{a}-{b}"


def _rms_tables(curves: dict, models: Sequence[str], sides=("right",)):
    pairs = [p for p in PAIRS if p[0] in models and p[1] in models]
    if not pairs:
        pairs = [(a, b) for i, a in enumerate(models) for b in models[i + 1 :]]
    angle_cols = [c for s in sides for c in side_columns(ANGLE_COLUMNS, s, sides)]
    disp_cols = [c for s in sides for c in side_columns(DISPLACEMENT_COLUMNS, s, sides)]
    t1, t2 = {}, {}
    for a, b in pairs:
        for cols, table in ((angle_cols, t1), (disp_cols, t2)):
            row = {}
            for c in cols:
                vals = [np.sqrt(np.nanmean((curves[tr][a][c] - curves[tr][b][c]) ** 2)) for tr in curves]
                row[c] = float(np.nanmean(vals))
            table[_pair_name(a, b)] = row
    for table, cols in ((t1, angle_cols), (t2, disp_cols)):
        table["Average"] = {c: float(np.nanmean([table[p][c] for p in table])) for c in cols}
    return t1, t2


@float64
def compare_models(
    static,
    trials,
    models: Sequence[str] = JOINT_MODELS,
    side: str = "right",
    markerset=None,
    progress: Callable[[str], None] | None = None,
) -> ModelComparison:
    """Solve each joint model on each trial and compare them as the seed paper does.

    Args:
        static: the static trial (a :class:`~gojax.Trial` or a file path) from which
            each model is built (:func:`gojax.calibrate_static`, restricted to the
            markers of each trial), or a callable ``joints -> Model`` (e.g. a synthetic
            subject, ``lambda j: gj.synthetic.subject_model(j, "both")`` for both limbs). Every
            trial is solved with :func:`gojax.solve`.
        trials: one trial or a sequence of trials (Trial objects or paths).
        models: joint-model strings (default: the paper's seven).
        side: "right", "left" or "both" (each model the seven-segment model of both limbs, one
            solve per trial; each side's curves over its own gait cycles, tables per side).
        markerset: passed to :func:`gojax.build_model`.
        progress: called with a message after each solve.
    """
    _check_side(side)
    if isinstance(trials, (Trial, str)) or hasattr(trials, "__fspath__"):
        trials = [trials]
    trials = [_as_trial(t) for t in trials]
    names = _unique_names(trials)
    if callable(static) and not isinstance(static, Trial):

        def prepare(joints, trial):
            model = static(joints)
            if (side == "both") != (model.side == "both"):
                raise InputError(
                    f"compare_models(side={side!r}) was given a builder of {model.side} models: for side='both' "
                    "build models of both limbs (gj.synthetic.subject_model(joints, 'both'), gj.build_model(static, "
                    "joints, 'both')), for one side single-limb models"
                )
            return model, trial

    else:
        from ..subject import calibrate_static

        st = _as_trial(static)

        def prepare(joints, trial):
            cal = calibrate_static(st, joints, side, markerset, None, labels=trial.labels)
            return cal.model, cal.prepare(trial)

    curves = {n: {} for n in names}
    sols = {n: {} for n in names}
    cycles = {}
    seconds = {}
    for m in models:
        release_compiled_if_needed()  # XLA's compiled programs use memory maps: stay below the kernel's limit
        t0 = time.perf_counter()
        for name, tr in zip(names, trials):
            model, tr_m = prepare(m, tr)
            sol = solve(model, tr_m)
            sols[name][m] = sol
            curves[name][m], ncyc, source = _curves(model, sol, tr_m, side)
            cycles.setdefault(name, {s: (ncyc[s], source[s]) for s in SIDES} if side == "both" else (ncyc, source))
            if progress:
                progress(f"{m} on {name}: {sol.report()}")
        seconds[m] = time.perf_counter() - t0
    sides = SIDES if side == "both" else (side,)
    t1, t2 = _rms_tables(curves, list(models), sides)
    return ModelComparison(tuple(models), curves, t1, t2, sols, cycles, seconds, side)


def _column_side(column: str, sides) -> str:
    """The side whose gait cycles normalise ``column`` (for both limbs, from its prefix; the
    pelvis columns ``"right_pelvis_tilt"`` ... carry one too)."""
    if len(sides) == 1:
        return sides[0]
    return next((s for s in sides if column.startswith(s + "_")), sides[0])


def _curves(model: Model, sol: Solution, trial: Trial, side: str):
    """``(curves {column: [101]}, n cycles, source)`` of one solve; for both limbs, the cycles
    and sources are ``{side: ...}``, each side normalised to its own heel strikes (found on that
    limb's foot and the pelvis, :func:`gait_cycles`)."""
    kin = joint_kinematics(model, sol.q)
    cols = kin.table()
    q = np.asarray(sol.q)
    sides = SIDES if side == "both" else (side,)
    strikes, ncyc, source = {}, {}, {}
    for s in sides:
        strikes[s], source[s] = gait_cycles(trial, s, q[:, list(limb_indices(model, s))])
        ncyc[s] = normalise_to_cycle(trial.time, np.zeros(len(trial.time)), strikes[s])[1]
    ok = np.asarray(sol.converged)
    out = {}
    for c, v in cols.items():
        v = np.where(ok, v, np.nan)
        good = np.isfinite(v)
        if good.sum() >= 2 and not good.all():  # reported failures are interpolated over for the curve only
            v = np.interp(trial.time, trial.time[good], v[good])
        out[c] = normalise_to_cycle(trial.time, v, strikes[_column_side(c, sides)])[0][:, 0]
    if side != "both":
        return out, ncyc[side], source[side]
    return out, ncyc, source


def _as_trial(t):
    if isinstance(t, Trial):
        return t
    from ..data import load_trial, to_standard_frame  # noqa: PLC0415

    trial, _ = to_standard_frame(load_trial(t))
    return trial


def _unique_names(trials):
    names, seen = [], {}
    for t in trials:
        n = t.name
        seen[n] = seen.get(n, 0) + 1
        names.append(n if seen[n] == 1 else f"{n}_{seen[n]}")
    return names


# --------------------------------------------------------------------------- validation against a known truth


@dataclass
class Validation:
    """Result of :func:`validate_models`: each model's RMS error against the true bone
    motion, per joint and axis (``errors[model][column]``, degrees or mm; the columns
    prefixed ``"right_"``/``"left_"`` for both limbs, as :meth:`ModelComparison.columns`)."""

    true_model: str
    errors: dict
    comparison: ModelComparison
    truth_curves: dict
    side: str = "right"


@float64
def validate_models(
    true_model: str = "PPS",
    models: Sequence[str] = JOINT_MODELS,
    n_frames: int = 300,
    noise_mm: float = 1.0,
    sta_mm: float = 10.0,
    seed: int = 0,
    progress=None,
    side: str = "right",
) -> Validation:
    """Semi-synthetic validation: a trial generated by ``true_model`` (exact bone motion)
    with soft-tissue artefact and noise, solved with each of ``models`` built on the
    same subject; RMS error of every joint angle (deg) and displacement (mm) against
    the truth over the whole trial. ``side="both"``: the subject's two limbs
    (:func:`gojax.synthetic.walking_trial` with ``side="both"``), every model with both."""
    from . import synthetic  # noqa: PLC0415

    _check_side(side)
    true, trial, truth = synthetic.walking_trial(
        joints=true_model, n_frames=n_frames, noise_mm=noise_mm, sta_mm=sta_mm, seed=seed, side=side
    )
    true_cols = truth.angles

    def builder(joints):
        return synthetic.subject_model(joints, side)

    comp = compare_models(builder, [trial], models=models, side=side, progress=progress)
    keys = [c for s in comp.sides for which in (1, 2) for c in comp.columns(which, s)]
    errors = {}
    for m in models:
        sol = comp.solutions[trial.name][m]
        cols = joint_kinematics(builder(m), sol.q).table()
        ok = np.asarray(sol.converged)
        errors[m] = {c: float(np.sqrt(np.nanmean((cols[c][ok] - true_cols[c][ok]) ** 2))) for c in keys}
    truth_curves = {}
    for s in comp.sides:
        strikes, _ = gait_cycles(trial, s, truth.q[:, list(limb_indices(true, s))])
        for c, v in true_cols.items():
            if _column_side(c, comp.sides) == s:
                truth_curves[c] = normalise_to_cycle(trial.time, v, strikes)[0][:, 0]
    return Validation(true_model, errors, comp, truth_curves, side)
