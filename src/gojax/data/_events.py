"""Gait events from force plates: foot contacts (heel strikes) where the vertical force rises."""

from __future__ import annotations

import itertools

import numpy as np

from ._forces import ForcePlate

__all__ = ["detect_heel_strikes"]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the True runs of a boolean array (stop exclusive)."""
    padded = np.concatenate([[False], mask, [False]])
    d = np.diff(padded.astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def detect_heel_strikes(
    plate: ForcePlate, threshold_n: float = 20.0, *, min_contact_s: float = 0.05, min_gap_s: float = 0.05
) -> np.ndarray:
    """Times (s) at which the vertical force rises through ``threshold_n`` newtons: foot contacts.

    The vertical force is :attr:`ForcePlate.vertical_force` (signed so that load is
    positive). Contacts shorter than ``min_contact_s`` and unloaded gaps shorter than
    ``min_gap_s`` are noise and are ignored. A plate already loaded at its first sample
    gives no contact there (the strike was not seen). Times are interpolated linearly
    between the two samples that straddle the threshold, on the plate's time base.
    """
    fv = np.nan_to_num(plate.vertical_force, nan=-np.inf)
    time = np.asarray(plate.time, dtype=float)
    loaded = fv > threshold_n
    dt = 1.0 / plate.rate
    # Fill short unloaded gaps inside a contact, then drop short contacts.
    runs = _runs(loaded)
    for (_, stop), (start, _) in itertools.pairwise(runs):
        if (start - stop) * dt < min_gap_s:
            loaded[stop:start] = True
    for start, stop in _runs(loaded):
        if (stop - start) * dt < min_contact_s:
            loaded[start:stop] = False
    starts = [s for s, _ in _runs(loaded) if s > 0]
    out = []
    for i in starts:
        f0, f1 = fv[i - 1], fv[i]
        frac = 1.0 if not np.isfinite(f0) or f1 == f0 else float(np.clip((threshold_n - f0) / (f1 - f0), 0.0, 1.0))
        out.append(time[i - 1] + frac * (time[i] - time[i - 1]))
    return np.asarray(out, dtype=float)
