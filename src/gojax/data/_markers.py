"""Marker data as read from a file: missing samples to NaN, labels made unique."""

from __future__ import annotations

import warnings

import numpy as np

__all__: list[str] = []


def _missing_to_nan(markers: np.ndarray) -> np.ndarray:
    """NaN for non-finite coordinates and for exact (0, 0, 0) points (the usual "not seen")."""
    out = np.array(markers, dtype=float)
    bad = ~np.all(np.isfinite(out), axis=-1) | np.all(out == 0.0, axis=-1)
    out[bad] = np.nan
    return out


def _unique_labels(labels: list[str], where: str) -> tuple[str, ...]:
    """Stripped labels, empty ones named ``point_<k>``, duplicates suffixed ``_2``, ``_3``... (with a warning)."""
    out: list[str] = []
    seen: set[str] = set()
    renamed = []
    stripped = [str(x).strip() for x in labels]
    taken = set(stripped)
    for k, lab in enumerate(stripped):
        if not lab:
            lab = f"point_{k + 1}"
            renamed.append((f"(empty #{k + 1})", lab))
        if lab in seen:
            n = 2
            while f"{lab}_{n}" in seen or f"{lab}_{n}" in taken:
                n += 1
            renamed.append((lab, f"{lab}_{n}"))
            lab = f"{lab}_{n}"
        seen.add(lab)
        out.append(lab)
    if renamed:
        warnings.warn(
            f"{where}empty or duplicated marker labels renamed: "
            + ", ".join(f"{a} -> {b}" for a, b in renamed)
            + ". Fix the labels in the capture software to silence this.",
            stacklevel=3,
        )
    return tuple(out)
