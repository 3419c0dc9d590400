"""Marker sets: which label is which anatomical landmark, and which markers ride on which segment.

A :class:`MarkerSet` is declarative data:

* ``landmarks``: anatomical role -> label template (or a tuple of alternative templates,
  the first one present in a trial wins). The roles are those model construction uses
  (see :data:`ROLES`): pelvis ``RASIS``, ``LASIS``, ``RPSIS``, ``LPSIS``, ``SACRUM``;
  thigh ``GT`` (greater trochanter), ``LFE``/``MFE`` (lateral/medial femoral epicondyle);
  shank ``FH`` (fibular head), ``TT`` (tibial tuberosity), ``LM``/``MM`` (lateral/medial
  malleolus); foot ``CAL`` (calcaneus), ``MH1``/``MH5`` (first/fifth metatarsal head),
  ``TOE``. Protocols without medial markers (Plug-in Gait, CGM, Helen Hayes, Codamotion)
  also name ``THI`` (the lateral thigh marker or wand) and ``TIB`` (the lateral shank marker
  or wand), and a knee alignment device ``KAX``, ``KD1``, ``KD2`` (thigh, static only).
* ``segments``: segment name -> label templates of every marker fixed to it
  (technical markers and clusters, plus anatomical markers on the skin of that
  segment). The markers of a model are those of this list that are present both in
  the static trial and in the dynamic trial.

Templates use ``{side}`` for the modelled limb's prefix and ``{R}``/``{L}`` for the right
and left prefixes (pelvis markers), taken from ``prefixes`` (e.g. ``{"right": "R.", "left":
"L."}``). Labels are matched exactly first, then case-insensitively and ignoring a
``Subject:`` prefix (:func:`match_labels`).

A protocol that no built-in set (:data:`gojax.subject.MARKERSETS`) describes is written
as a TOML or JSON file read by :func:`load_markerset` (see :data:`MAPPING_EXAMPLE`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .._config import float64
from .._errors import InputError, MarkerSetError

__all__ = [
    "MAPPING_EXAMPLE",
    "MarkerSet",
    "LATERAL_REQUIRED",
    "REQUIRED",
    "ROLE_MEANINGS",
    "ROLES",
    "ResolvedMarkerSet",
    "SEGMENT_NAMES",
    "load_markerset",
    "markerset_from_dict",
    "match_labels",
    "missing_required",
    "protocol_of",
    "to_toml",
]

#: Segment names, in the model's order (foot, shank, thigh, pelvis).
SEGMENT_NAMES = ("foot", "shank", "thigh", "pelvis")

#: Anatomical roles per segment.
ROLES = {
    "pelvis": ("RASIS", "LASIS", "RPSIS", "LPSIS", "SACRUM"),
    "thigh": ("GT", "LFE", "MFE", "THI", "KAX", "KD1", "KD2"),
    "shank": ("FH", "TT", "LM", "MM", "TIB"),
    "foot": ("CAL", "MH1", "MH5", "TOE"),
}
_ALL_ROLES = tuple(r for rs in ROLES.values() for r in rs)

#: What each role is, for messages and written files.
ROLE_MEANINGS = {
    "RASIS": "right anterior superior iliac spine",
    "LASIS": "left anterior superior iliac spine",
    "RPSIS": "right posterior superior iliac spine",
    "LPSIS": "left posterior superior iliac spine",
    "SACRUM": "sacrum (midway between the PSIS)",
    "GT": "greater trochanter",
    "LFE": "lateral femoral epicondyle (knee marker)",
    "MFE": "medial femoral epicondyle",
    "THI": "lateral thigh marker or wand",
    "KAX": "knee alignment device, axis marker",
    "KD1": "knee alignment device, first marker",
    "KD2": "knee alignment device, second marker",
    "FH": "head of the fibula",
    "TT": "tibial tuberosity",
    "LM": "lateral malleolus (ankle marker)",
    "MM": "medial malleolus",
    "TIB": "lateral shank marker or wand",
    "CAL": "calcaneus (heel)",
    "MH1": "first metatarsal head",
    "MH5": "fifth metatarsal head",
    "TOE": "forefoot (toe) marker",
}

#: Landmark roles without which a static cannot be calibrated (alternatives: any one of each tuple).
REQUIRED = (("RASIS",), ("LASIS",), ("RPSIS", "SACRUM"), ("LFE",), ("MFE",), ("LM",), ("MM",), ("MH1", "MH5", "TOE"))

#: The same for a protocol without medial markers (Plug-in Gait-like knee and ankle centres
#: from the lateral marker, the thigh or shank marker and the knee or ankle width).
LATERAL_REQUIRED = (
    ("RASIS",),
    ("LASIS",),
    ("RPSIS", "LPSIS", "SACRUM"),
    ("LFE",),
    ("THI", "KAX"),
    ("LM",),
    ("TIB",),
    ("MH1", "MH5", "TOE"),
)


def protocol_of(roles) -> str:
    """The protocol family of a set of landmark roles: ``"medial"`` (both epicondyles and both
    malleoli: the landmark construction), ``"lateral-only"`` (lateral knee and ankle markers
    without a medial one: the Plug-in Gait construction), or ``"incomplete"``."""
    roles = set(roles)
    if {"LFE", "MFE", "LM", "MM"} <= roles:
        return "medial"
    if {"LFE", "LM"} <= roles:
        return "lateral-only"
    return "incomplete"


MAPPING_EXAMPLE = """\
# my_lab.toml : a gojax marker set (pass it with markerset="my_lab.toml" or --markerset my_lab.toml)
name = "my-lab"
[prefixes]            # {side} becomes the modelled limb's prefix, {R}/{L} the right/left ones
right = "R"
left = "L"
[landmarks]           # anatomical role = label (or a list of alternatives)
RASIS = "{R}ASI"
LASIS = "{L}ASI"
RPSIS = "{R}PSI"      # or SACRUM = "SACR"
LPSIS = "{L}PSI"
LFE = "{side}KNE"     # lateral femoral epicondyle
MFE = "{side}KNM"     # medial femoral epicondyle (static only is fine)
LM = "{side}ANK"      # lateral malleolus
MM = "{side}MED"      # medial malleolus (static only is fine)
CAL = "{side}HEE"
TOE = "{side}TOE"     # or MH1 = ..., MH5 = ... (metatarsal heads)
[segments]            # every marker fixed to each segment (at least 3 per segment in the trial)
pelvis = ["{R}ASI", "{L}ASI", "{R}PSI", "{L}PSI"]
thigh = ["{side}THI", "{side}KNE", "{side}KNM", "{side}THI2"]
shank = ["{side}TIB", "{side}ANK", "{side}MED", "{side}TIB2"]
foot = ["{side}HEE", "{side}TOE", "{side}MT5"]
"""


def _norm(label: str) -> str:
    """Label key for loose matching: no ``Subject:`` prefix, upper case, stripped."""
    s = str(label).strip()
    if ":" in s:
        s = s.split(":")[-1]
    return s.strip().upper()


@float64
def match_labels(wanted, available) -> dict:
    """``{wanted_label: available_label}`` for every wanted label found among ``available``:
    exact match first, then ignoring case and a ``Subject:`` prefix."""
    available = list(available)
    exact = set(available)
    loose = {}
    for a in available:
        loose.setdefault(_norm(a), a)
    out = {}
    for w in wanted:
        if w in exact:
            out[w] = w
        elif _norm(w) in loose:
            out[w] = loose[_norm(w)]
    return out


def _as_tuple(x) -> tuple:
    if isinstance(x, str):
        return (x,)
    return tuple(str(v) for v in x)


def _entries(v) -> tuple:
    """A segment's marker list: each entry a label template or a tuple of alternatives."""
    if isinstance(v, str):
        return (v,)
    return tuple(v)


@dataclass(frozen=True)
class ResolvedMarkerSet:
    """A marker set made concrete for one limb and (optionally) one trial's labels.

    Attributes:
        name: the marker set's name.
        side: "right" or "left".
        landmarks: role -> label (only roles present in the trial when resolved against one).
        segments: segment name -> labels of the markers fixed to it (present ones).
        missing: labels the set expects that the trial lacks (first alternative of each).
        unknown: trial labels that the set does not use.
        rename: trial label -> canonical label (where they differ only by case or prefix).
        protocol: "medial", "lateral-only" or "incomplete" (:func:`protocol_of` its landmarks).
        roles: trial label -> role (``"RASIS"``, ``"LFE"``, ``"thigh marker"``...), every label used.
        ignored: trial label -> why it is not used (outputs, virtual points, duplicates, ...).
        notes: what was decided while reading the labels.
    """

    name: str
    side: str
    landmarks: dict
    segments: dict
    missing: tuple = ()
    unknown: tuple = ()
    rename: dict = field(default_factory=dict)
    protocol: str = ""
    roles: dict = field(default_factory=dict)
    ignored: dict = field(default_factory=dict)
    notes: tuple = ()

    def __post_init__(self):
        if not self.protocol:
            object.__setattr__(self, "protocol", protocol_of(self.landmarks))
        if not self.roles:
            inv = {lab: r for r, lab in self.landmarks.items()}
            back = {v: k for k, v in self.rename.items()}
            roles = {}
            for s in SEGMENT_NAMES:
                for lab in self.segments.get(s, ()):
                    roles[back.get(lab, lab)] = inv.get(lab, f"{s} marker")
            object.__setattr__(self, "roles", roles)

    def one_line(self) -> str:
        """The label -> role mapping in one line: ``RASI=RASIS RKNE=LFE RTHI=THI ...``."""
        return " ".join(f"{lab}={role}" for lab, role in self.roles.items())

    @property
    def segment_of(self) -> dict:
        """label -> segment name."""
        return {lab: s for s, labs in self.segments.items() for lab in labs}

    def labels(self) -> tuple:
        return tuple(lab for s in SEGMENT_NAMES for lab in self.segments.get(s, ()))


@dataclass(frozen=True)
class MarkerSet:
    """A declarative marker protocol: the label of each landmark role and the markers of each
    segment, as label templates (``{side}``, ``{R}``, ``{L}``; see :data:`MAPPING_EXAMPLE`)."""

    name: str
    landmarks: Mapping
    segments: Mapping
    prefixes: Mapping = field(default_factory=lambda: {"right": "R", "left": "L"})
    description: str = ""

    def __post_init__(self):
        bad = sorted(set(self.landmarks) - set(_ALL_ROLES))
        if bad:
            raise MarkerSetError(
                f"marker set {self.name!r}: unknown landmark roles {bad}; the roles are {list(_ALL_ROLES)}\n"
                f"Example mapping:\n{MAPPING_EXAMPLE}"
            )
        bad = sorted(set(self.segments) - set(SEGMENT_NAMES))
        if bad:
            raise MarkerSetError(
                f"marker set {self.name!r}: unknown segments {bad}; the segments are {list(SEGMENT_NAMES)}"
            )
        for side in ("right", "left"):
            if side not in self.prefixes:
                raise MarkerSetError(f"marker set {self.name!r}: prefixes must give 'right' and 'left'")
        object.__setattr__(self, "landmarks", {k: _as_tuple(v) for k, v in self.landmarks.items()})
        object.__setattr__(
            self, "segments", {k: tuple(_as_tuple(e) for e in _entries(v)) for k, v in self.segments.items()}
        )

    # -- templates
    def _fill(self, template: str, side: str) -> str:
        try:
            return template.format(side=self.prefixes[side], R=self.prefixes["right"], L=self.prefixes["left"])
        except (KeyError, IndexError, ValueError) as e:
            raise MarkerSetError(
                f"marker set {self.name!r}: bad label template {template!r} ({e}); use {{side}}, {{R}} or {{L}}"
            ) from None

    def _check_side(self, side: str):
        if side not in ("right", "left"):
            raise InputError(f"side must be 'right' or 'left', got {side!r}")

    def expected_labels(self, side: str = "right") -> tuple:
        """Every label this set would use for the limb (first alternative of each landmark)."""
        self._check_side(side)
        out = []
        for s in SEGMENT_NAMES:
            for alts in self.segments.get(s, ()):
                lab = self._fill(alts[0], side)
                if lab not in out:
                    out.append(lab)
        for alts in self.landmarks.values():
            lab = self._fill(alts[0], side)
            if lab not in out:
                out.append(lab)
        return tuple(out)

    def candidate_labels(self, side: str = "right") -> tuple:
        """Every label this set recognises for the limb (all alternatives)."""
        out = list(self.expected_labels(side))
        for alts in list(self.landmarks.values()) + [a for v in self.segments.values() for a in v]:
            for t in alts:
                lab = self._fill(t, side)
                if lab not in out:
                    out.append(lab)
        return tuple(out)

    def resolve(self, side: str = "right", labels=None) -> ResolvedMarkerSet:
        """Concrete labels for one limb; with a trial's ``labels``, only those present
        (matched loosely, see :func:`match_labels`), with the missing and unknown ones."""
        self._check_side(side)
        if labels is None:
            lm = {r: self._fill(alts[0], side) for r, alts in self.landmarks.items()}
            segs = {
                s: tuple(dict.fromkeys(self._fill(a[0], side) for a in self.segments.get(s, ()))) for s in SEGMENT_NAMES
            }
            return ResolvedMarkerSet(self.name, side, lm, segs)
        labels = list(labels)
        found = match_labels(self.candidate_labels(side), labels)
        rename = {v: k for k, v in found.items() if v != k}
        lm, missing = {}, []
        for r, alts in self.landmarks.items():
            cands = [self._fill(t, side) for t in alts]
            hit = next((c for c in cands if c in found), None)
            if hit is not None:
                lm[r] = hit
        for group in REQUIRED:
            if not any(g in lm for g in group):
                missing += [self._fill(self.landmarks[g][0], side) for g in group if g in self.landmarks]
        segs = {}
        for s in SEGMENT_NAMES:
            labs = []
            for alts in self.segments.get(s, ()):
                cands = [self._fill(t, side) for t in alts]
                hit = next((c for c in cands if c in found), None)
                if hit is None:
                    if cands[0] not in missing:
                        missing.append(cands[0])
                elif hit not in labs:
                    labs.append(hit)
            segs[s] = tuple(labs)
        # a landmark present in the trial rides on its segment even if not listed there
        seg_of_role = {r: s for s, rs in ROLES.items() for r in rs}
        for r, lab in lm.items():
            if not any(lab in v for v in segs.values()):
                segs[seg_of_role[r]] = segs[seg_of_role[r]] + (lab,)
        used = set(found.values())
        unknown = tuple(x for x in labels if x not in used)
        return ResolvedMarkerSet(self.name, side, lm, segs, tuple(missing), unknown, rename)

    def score(self, labels, side: str = "right") -> float:
        """Fraction of this set's entries (segment markers and landmarks, any alternative)
        found among ``labels``."""
        self._check_side(side)
        entries = {}
        for alts in [a for v in self.segments.values() for a in v] + list(self.landmarks.values()):
            cands = tuple(self._fill(t, side) for t in alts)
            entries.setdefault(cands[0], set()).update(cands)
        found = set(match_labels([c for cs in entries.values() for c in cs], labels))
        hits = sum(1 for cs in entries.values() if cs & found)
        return hits / max(len(entries), 1)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "prefixes": dict(self.prefixes),
            "landmarks": {k: (v[0] if len(v) == 1 else list(v)) for k, v in self.landmarks.items()},
            "segments": {k: [a[0] if len(a) == 1 else list(a) for a in v] for k, v in self.segments.items()},
        }


def markerset_from_dict(d: Mapping, where: str = "mapping") -> MarkerSet:
    """A :class:`MarkerSet` from a dict with ``name``, ``prefixes``, ``landmarks``, ``segments``."""
    if not isinstance(d, Mapping):
        raise MarkerSetError(f"{where}: a marker set is a table with 'landmarks' and 'segments'")
    unknown = sorted(set(d) - {"name", "description", "prefixes", "landmarks", "segments"})
    if unknown:
        raise MarkerSetError(
            f"{where}: unknown keys {unknown}; a marker set has name, description, prefixes, landmarks, "
            f"segments.\nExample mapping:\n{MAPPING_EXAMPLE}"
        )
    if "landmarks" not in d or "segments" not in d:
        raise MarkerSetError(
            f"{where}: a marker set needs [landmarks] and [segments] tables.\nExample mapping:\n{MAPPING_EXAMPLE}"
        )
    prefixes = dict(d.get("prefixes", {"right": "R", "left": "L"}))
    return MarkerSet(
        name=str(d.get("name", where)),
        description=str(d.get("description", "")),
        prefixes=prefixes,
        landmarks=dict(d["landmarks"]),
        segments=dict(d["segments"]),
    )


@float64
def load_markerset(path) -> MarkerSet:
    """Read a marker set mapping from a ``.toml`` or ``.json`` file (see :data:`MAPPING_EXAMPLE`)."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"marker set file {p} does not exist")
    text = p.read_text(encoding="utf-8")
    try:
        if p.suffix.lower() == ".json":
            d = json.loads(text)
        else:
            import tomllib

            d = tomllib.loads(text)
    except Exception as e:  # noqa: BLE001 - any parse error is the user's file
        raise MarkerSetError(
            f"marker set file {p} cannot be parsed ({e}).\nExample mapping:\n{MAPPING_EXAMPLE}"
        ) from None
    return markerset_from_dict(d, where=str(p))


def missing_required(resolved: ResolvedMarkerSet) -> list:
    """Required landmark roles that ``resolved`` lacks, as role names: :data:`REQUIRED`, or
    :data:`LATERAL_REQUIRED` for a ``"lateral-only"`` protocol."""
    req = LATERAL_REQUIRED if resolved.protocol == "lateral-only" else REQUIRED
    return ["/".join(alts) for alts in req if not any(a in resolved.landmarks for a in alts)]


def _toml_value(v) -> str:
    # JSON strings and arrays of strings are TOML basic strings and arrays (TOML 1.0: mixed arrays)
    return json.dumps(v, ensure_ascii=False)


def to_toml(markerset: MarkerSet, comments: Mapping | None = None, missing=()) -> str:
    """``markerset`` as a TOML file that :func:`load_markerset` reads back (see
    :data:`MAPPING_EXAMPLE`). ``comments``: role or segment -> a comment written beside it
    (default: the role's meaning); ``missing``: roles written as commented lines to fill in.

    A small writer, not a dependency: the file has three flat tables of strings and arrays
    of strings, which JSON's string and array syntax writes as valid TOML.
    """
    comments = {**ROLE_MEANINGS, **dict(comments or {})}
    d = markerset.to_dict()

    def line(k, v):
        c = comments.get(k)
        return f"{k} = {_toml_value(v)}" + (f"  # {c}" if c else "")

    out = [
        "# gojax marker set: pass it with --markerset FILE (gojax solve) or markerset=FILE (Python)",
        f"name = {_toml_value(d['name'])}",
    ]
    if d.get("description"):
        out.append(f"description = {_toml_value(d['description'])}")
    out += ["", "[prefixes]  # {side} is the modelled limb's prefix, {R}/{L} the right/left ones"]
    out += [line(k, v) for k, v in d["prefixes"].items()]
    out += ["", "[landmarks]  # anatomical role = label (or a list of alternatives; the first present wins)"]
    out += [line(k, v) for k, v in d["landmarks"].items()]
    out += [f'# {k} = ""  # {ROLE_MEANINGS.get(k, "")}: give its label' for k in missing]
    out += ["", "[segments]  # every marker fixed to each segment (at least 3 per segment in the trial)"]
    out += [line(k, v) for k, v in d["segments"].items()]
    return "\n".join(out) + "\n"
