"""Choosing a trial's marker set: a built-in name, a mapping or file, or the built-in set that fits its labels."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .._config import float64
from .._errors import MarkerSetError
from ._markersets import (
    MAPPING_EXAMPLE,
    MarkerSet,
    ResolvedMarkerSet,
    load_markerset,
    markerset_from_dict,
    missing_required,
)
from ._protocols import MARKERSETS

__all__ = ["detect_markerset", "get_markerset"]


@float64
def get_markerset(spec) -> MarkerSet:
    """A :class:`MarkerSet` from a built-in name, a mapping, a TOML/JSON path or a MarkerSet."""
    if isinstance(spec, MarkerSet):
        return spec
    if isinstance(spec, Mapping):
        return markerset_from_dict(spec)
    if isinstance(spec, str) and spec in MARKERSETS:
        return MARKERSETS[spec]
    if isinstance(spec, (str, Path)) and (Path(spec).suffix.lower() in (".toml", ".json") or Path(spec).exists()):
        return load_markerset(spec)
    raise MarkerSetError(
        f"unknown marker set {spec!r}: give a built-in name ({', '.join(MARKERSETS)}) or a TOML/JSON mapping "
        f"file.\nExample mapping:\n{MAPPING_EXAMPLE}"
    )


@float64
def detect_markerset(labels, side: str = "right", markerset=None, require_landmarks: bool = True) -> ResolvedMarkerSet:
    """The marker set that fits ``labels`` (a trial's labels), resolved for one limb.

    Args:
        labels: the static trial's labels.
        side: "right" or "left".
        markerset: a name, mapping, file or :class:`MarkerSet` to use instead of detection.
        require_landmarks: raise when a landmark that calibration needs is missing.

    Raises:
        MarkerSetError: listing the missing and unknown labels, with an example mapping file.
    """
    labels = list(labels)
    if markerset is not None:
        best = get_markerset(markerset)
    else:
        scored = sorted(((m.score(labels, side), m.name) for m in MARKERSETS.values()), reverse=True)
        best = MARKERSETS[scored[0][1]]
        if scored[0][0] < 0.3:
            r = best.resolve(side, labels)
            raise MarkerSetError(
                f"no built-in marker set fits these labels (best: {best.name!r}, {scored[0][0]:.0%} of its labels "
                f"found). Missing {list(r.missing)}; unknown {list(r.unknown)}.\n"
                f"Describe your protocol in a TOML or JSON file and pass it as markerset=... (--markerset):\n"
                f"{MAPPING_EXAMPLE}"
            )
    r = best.resolve(side, labels)
    if require_landmarks:
        miss = missing_required(r)
        if miss:
            want = []
            for roles in miss:
                for role in roles.split("/"):
                    if role in best.landmarks:
                        want.append(f"{role}={best._fill(best.landmarks[role][0], side)}")
                    else:
                        want.append(role)
            raise MarkerSetError(
                f"the static lacks landmarks that the {side} model needs ({', '.join(miss)}; marker set "
                f"{best.name!r} expects {', '.join(want)}). Missing labels: {list(r.missing)}; labels in the "
                f"file that the set does not use: {list(r.unknown)}. Rename the markers, or write a mapping "
                f"file:\n{MAPPING_EXAMPLE}"
            )
    return r
