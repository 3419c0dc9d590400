"""Choosing a trial's marker set: a built-in name, a mapping or file, the built-in set that fits its
labels, or a set read from the labels role by role (:func:`gojax.subject.read_labels`)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

from .._config import float64
from .._errors import MarkerSetError
from ._labels import LabelMap, read_labels
from ._markersets import (
    MAPPING_EXAMPLE,
    SEGMENT_NAMES,
    MarkerSet,
    ResolvedMarkerSet,
    load_markerset,
    markerset_from_dict,
    missing_required,
)
from ._protocols import MARKERSETS, RENAMED

__all__ = ["detect_markerset", "get_markerset", "markerset_from_labels"]

#: How to write a marker set from the command line (FILE: the trial).
HOW_TO_WRITE = (
    "Write your lab's marker set: `gojax markers FILE --write my_lab.toml` writes the roles it recognised, "
    "edit the file (role = label, for the roles it lacks), then pass it back with `--markerset my_lab.toml` "
    "(markerset='my_lab.toml' in Python)."
)


@float64
def get_markerset(spec) -> MarkerSet:
    """A :class:`MarkerSet` from a built-in name, a mapping, a TOML/JSON path or a MarkerSet."""
    if isinstance(spec, MarkerSet):
        return spec
    if isinstance(spec, Mapping):
        return markerset_from_dict(spec)
    if isinstance(spec, str) and spec in MARKERSETS:
        return MARKERSETS[spec]
    if isinstance(spec, str) and spec in RENAMED:
        raise MarkerSetError(f"unknown marker set {spec!r}: {RENAMED[spec]}")
    if isinstance(spec, (str, Path)) and (Path(spec).suffix.lower() in (".toml", ".json") or Path(spec).exists()):
        return load_markerset(spec)
    raise MarkerSetError(
        f"unknown marker set {spec!r}: give a built-in name ({', '.join(MARKERSETS)}) or a TOML/JSON mapping "
        f"file.\nExample mapping:\n{MAPPING_EXAMPLE}"
    )


def _esc(label: str) -> str:
    return label.replace("{", "{{").replace("}", "}}")


def markerset_from_labels(label_map: LabelMap, side: str | None = None, name: str = "detected") -> MarkerSet:
    """A :class:`MarkerSet` from labels read role by role (:func:`gojax.subject.read_labels`).

    Args:
        label_map: the trial's labels read as roles.
        side: "right" or "left": the labels of that limb (and the pelvis) as they are; None:
            label templates for both limbs (``{side}``, ``{R}``, ``{L}``), to write as a file.
        name: the set's name.
    """
    if side is not None:
        lm = {r: _esc(lab) for r, lab in label_map.landmarks(side).items()}
        segs = {s: tuple(_esc(x) for x in labs) for s, labs in label_map.segment_labels(side).items()}
        return MarkerSet(name, lm, segs, description=f"read from the labels, {side} limb")
    roles = list(label_map.roles.values())
    prefixes = {}
    for sd in ("right", "left"):
        texts = Counter(r.side_text for r in roles if r.side == sd)
        prefixes[sd] = texts.most_common(1)[0][0] if texts else ("R" if sd == "right" else "L")

    def template(r) -> str:
        if r.side is None or r.side_text != prefixes[r.side]:
            return _esc(r.label.rsplit(":", 1)[-1].strip())
        if r.segment == "pelvis":
            return r.template.replace("{side}", "{R}" if r.side == "right" else "{L}")
        return r.template

    lm, segs = {}, {s: [] for s in SEGMENT_NAMES}
    for r in sorted(roles, key=lambda r: r.side != "right"):  # right labels first: they name the templates
        t = template(r)
        if r.role != r.segment:
            lm.setdefault(r.role, t)
        if t not in segs[r.segment]:
            segs[r.segment].append(t)
    return MarkerSet(name, lm, {s: tuple(v) for s, v in segs.items()}, prefixes, description="read from the labels")


def _labels_and_visibility(labels):
    """``(labels, visible)`` from a list of labels or a Trial (fraction of frames with data per label)."""
    if hasattr(labels, "labels") and hasattr(labels, "markers"):
        import numpy as np

        ok = np.all(np.isfinite(np.asarray(labels.markers)), axis=-1)
        labs = list(labels.labels)
        return labs, dict(zip(labs, ok.mean(axis=0) if ok.size else np.zeros(len(labs))))
    return list(labels), None


def _with_reading(r: ResolvedMarkerSet, lmap: LabelMap) -> ResolvedMarkerSet:
    """``r`` with the reasons for the labels it does not use and the reading's notes."""
    used = set(r.roles)
    ignored = {lab: why for lab, why in lmap.ignored.items() if lab not in used}
    for lab in r.unknown:
        if lab not in ignored and lab not in used:
            other = lmap.roles.get(lab)
            if other is not None and other.side not in (None, r.side):
                ignored[lab] = f"a {other.side} limb marker ({other.role}): the {r.side} limb is modelled"
            else:
                ignored[lab] = "no lower-limb role" if lab in lmap.unknown else "not used by this marker set"
    order = {lab: k for k, lab in enumerate(lmap.labels)}
    roles = dict(sorted(r.roles.items(), key=lambda kv: order.get(kv[0], len(order))))
    return replace(
        r, roles=roles, ignored={lab: ignored[lab] for lab in lmap.labels if lab in ignored}, notes=lmap.notes
    )


def _lacking_message(r: ResolvedMarkerSet, best: MarkerSet, side: str) -> str:
    miss = missing_required(r)
    want = []
    for roles in miss:
        for role in roles.split("/"):
            if role in best.landmarks:
                want.append(f"{role}={best._fill(best.landmarks[role][0], side)}")
            else:
                want.append(role)
    return (
        f"the static lacks landmarks that the {side} model needs ({', '.join(miss)}; marker set "
        f"{best.name!r} expects {', '.join(want)}). Missing labels: {list(r.missing)}; labels in the "
        f"file that the set does not use: {list(r.unknown)}. Rename the markers, or write a mapping "
        f"file. {HOW_TO_WRITE}\n{MAPPING_EXAMPLE}"
    )


def _no_fit_message(lmap: LabelMap, side: str, best: str, score: float, unknown) -> str:
    found = lmap.landmarks(side)
    need = ("RASIS", "LASIS", "RPSIS/LPSIS/SACRUM", "LFE", "MFE or THI", "LM", "MM or TIB", "MH1/MH5/TOE")
    lacking = [n for n in need if not any(a in found for a in n.replace(" or ", "/").split("/"))]
    cannot = []
    if {"RASIS", "LASIS", "RPSIS/LPSIS/SACRUM"} & set(lacking):
        cannot.append("the pelvis and the hip centre (both ASIS and the sacrum or both PSIS)")
    if "LM" in lacking:
        cannot.append("the ankle centre (a malleolus; the lateral one at least)")
    if "LFE" in lacking:
        cannot.append("the knee centre (an epicondyle; the lateral one at least)")
    why = (
        f" Lacking {' and '.join(cannot)}, no lower-limb model can be built: if the file holds these landmarks "
        "under names gojax does not know, map them in a marker set file; if the protocol does not place them, "
        "the trial cannot be solved."
        if cannot
        else ""
    )
    return (
        f"no built-in marker set fits these labels (best: {best!r}, {score:.0%} of its labels found), and "
        f"they do not read as a lower-limb protocol: roles found for the {side} limb: "
        f"{', '.join(f'{lab}={r}' for r, lab in found.items()) or 'none'}; roles not found: {', '.join(lacking)}."
        f"{why} Unknown labels: {list(unknown)}. Nothing is guessed for such a protocol. {HOW_TO_WRITE} "
        f"A marker set file looks like this (the [prefixes] table gives the side prefixes):\n{MAPPING_EXAMPLE}"
    )


@float64
def detect_markerset(labels, side: str = "right", markerset=None, require_landmarks: bool = True) -> ResolvedMarkerSet:
    """The marker set that fits ``labels`` (a trial's labels), resolved for one limb.

    The built-in set (:data:`gojax.subject.MARKERSETS`) that fits the labels best, when it
    finds every landmark; otherwise the labels read role by role
    (:func:`gojax.subject.read_labels`): the landmark construction when both epicondyles
    and malleoli are there, the ``"lateral-only"`` (Plug-in Gait) family when only the lateral
    knee and ankle markers are (:attr:`ResolvedMarkerSet.protocol`).

    Args:
        labels: the static trial's labels, or the trial itself (then labels without data are
            left out and a label written twice resolves to the copy with data).
        side: "right" or "left".
        markerset: a name, mapping, file or :class:`MarkerSet` to use instead of detection.
        require_landmarks: raise when a landmark that calibration needs is missing.

    Returns:
        A :class:`ResolvedMarkerSet` whose ``roles`` (label -> role), ``ignored`` (label ->
        reason), ``protocol`` and ``notes`` say how the labels were read.

    Raises:
        MarkerSetError: listing the missing and unknown labels, with how to write a marker set.
    """
    labels, visible = _labels_and_visibility(labels)
    lmap = read_labels(labels, visible)
    if markerset is not None:
        best = get_markerset(markerset)
        r = best.resolve(side, labels)
    else:
        scored = sorted(((m.score(labels, side), m.name) for m in MARKERSETS.values()), reverse=True)
        best = MARKERSETS[scored[0][1]]
        builtin = best.resolve(side, labels) if scored[0][0] >= 0.3 else None
        if builtin is not None and builtin.protocol == "medial" and not missing_required(builtin):
            r = builtin
        else:
            gen = markerset_from_labels(lmap, side)
            r = gen.resolve(side, labels)
            complete = r.protocol != "incomplete" and not missing_required(r)
            if not complete and builtin is not None:
                r = builtin
            elif not complete and (require_landmarks or r.protocol == "incomplete"):
                raise MarkerSetError(_no_fit_message(lmap, side, best.name, scored[0][0], lmap.unknown))
            else:
                best = gen
    r = _with_reading(r, lmap)
    if require_landmarks and missing_required(r):
        raise MarkerSetError(_lacking_message(r, best, side))
    return r
