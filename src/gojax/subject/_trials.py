"""Trials prepared for calibration: the package's laboratory frame, canonical labels, quiet windows."""

from __future__ import annotations

import warnings

import numpy as np

from .._config import float64
from .._errors import SubjectError
from ..data import Trial, detect_axes, load_trial, to_standard_frame
from ._markersets import match_labels

__all__ = ["conform_labels", "load_standard", "centroid_travel", "quiet_window", "rename_labels"]


@float64
def load_standard(path_or_trial, *, units: str | None = None, name: str | None = None):
    """A trial in the package's laboratory frame (X anterior, Y up, Z right), metres.

    Loads a C3D/TRC path with :func:`gojax.load_trial` (``units`` overrides the file's) and
    rotates it with :func:`gojax.to_standard_frame`. Returns ``(trial, R, axes)`` where
    ``R`` is the rotation applied and ``axes`` the :class:`~gojax.data.AxesGuess`.
    """
    trial = path_or_trial if isinstance(path_or_trial, Trial) else load_trial(path_or_trial, units=units, name=name)
    axes = detect_axes(trial)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rotated, R = to_standard_frame(trial, axes)
    return rotated, R, axes


@float64
def rename_labels(trial: Trial, rename: dict) -> Trial:
    """A copy of ``trial`` with labels renamed (``{old: new}``), e.g. a marker set's canonical names."""
    if not rename:
        return trial
    labels = tuple(rename.get(x, x) for x in trial.labels)
    return Trial(trial.markers, labels, trial.rate, trial.time, dict(trial.events), trial.name)


@float64
def conform_labels(trial: Trial, labels) -> Trial:
    """``trial`` with the labels that match ``labels`` loosely (case, ``Subject:`` prefix)
    renamed to exactly those."""
    found = match_labels(list(labels), trial.labels)
    return rename_labels(trial, {v: k for k, v in found.items() if v != k})


def _window_mean(x, n):
    """Means of ``x`` over every window of ``n`` consecutive frames, ``[F - n + 1]``."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    return (c[n:] - c[:-n]) / n


@float64
def quiet_window(trial: Trial, labels, seconds: float = 0.1, speed_labels=None, extension=None) -> np.ndarray:
    """Frame indices of a quiet window of ``seconds`` in which every one of ``labels`` is visible.

    Without ``extension``: the window where the markers ``speed_labels`` (default
    ``labels``) move least in the laboratory. With ``extension`` (``[F]`` knee flexion,
    degrees): among the windows where those markers move slowly (the foot flat: under
    0.15 m/s, or the slowest fifth), the one where the knee is most extended: in a walk,
    the mid-stance of the limb, the closest a walk comes to a standing static.

    Raises:
        SubjectError: no window of ``seconds`` shows every one of ``labels``.
    """
    m = trial.select(list(labels))
    vis = np.all(np.isfinite(m), axis=(1, 2))
    ms_ = trial.select(list(speed_labels)) if speed_labels is not None else m
    F = m.shape[0]
    n = int(max(1, min(F, round(seconds * trial.rate))))
    speed = np.zeros(F)
    if F > 1:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sp = np.nanmean(np.linalg.norm(np.diff(ms_, axis=0), axis=-1), axis=-1) * trial.rate
        speed[1:] = sp
        speed[0] = sp[0]
    speed = np.where(np.isfinite(speed), speed, 1e12)
    ok = _window_mean(vis.astype(float), n) > 1 - 1e-9
    if not ok.any():
        raise SubjectError(
            f"trial {trial.name!r} has no window of {seconds} s in which all of {list(labels)} are visible; "
            "calibrate on a static trial instead"
        )
    wspeed = np.where(ok, _window_mean(speed, n), np.inf)
    if extension is None:
        k = int(np.argmin(wspeed))
    else:
        ext = _window_mean(np.where(np.isfinite(extension), np.abs(extension), 1e3), n)
        slow = ok & ((wspeed < 0.15) | (wspeed <= np.quantile(wspeed[ok], 0.2)))
        k = int(np.argmin(np.where(slow, ext, np.inf)))
    return np.arange(k, k + n)


def centroid_travel(trial: Trial, labels) -> float:
    """How far (m) the centroid of ``labels`` travels over the trial: the largest range of its
    laboratory coordinates (0 with fewer than two frames where it is known)."""
    m = trial.select(list(labels))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        c = np.nanmean(m, axis=1)
        ok = np.all(np.isfinite(c), axis=-1)
        if ok.sum() < 2:
            return 0.0
        c = c[ok]
        span = np.nanmax(c, axis=0) - np.nanmin(c, axis=0)
    return float(np.max(span))
