"""Marker sets: which label is which anatomical landmark, and which markers ride on which segment.

A :class:`MarkerSet` is declarative data:

* ``landmarks``: anatomical role -> label template (or a tuple of alternative templates,
  the first one present in a trial wins). The roles are those model construction uses
  (see :data:`ROLES`): pelvis ``RASIS``, ``LASIS``, ``RPSIS``, ``LPSIS``, ``SACRUM``;
  thigh ``GT`` (greater trochanter), ``LFE``/``MFE`` (lateral/medial femoral epicondyle);
  shank ``FH`` (fibular head), ``TT`` (tibial tuberosity), ``LM``/``MM`` (lateral/medial
  malleolus); foot ``CAL`` (calcaneus), ``MH1``/``MH5`` (first/fifth metatarsal head),
  ``TOE``.
* ``segments``: segment name -> label templates of every marker fixed to it
  (technical markers and clusters, plus anatomical markers on the skin of that
  segment). The markers of a model are those of this list that are present both in
  the static trial and in the dynamic trial.

Templates use ``{side}`` for the modelled limb's prefix and ``{R}``/``{L}`` for the right
and left prefixes (pelvis markers), taken from ``prefixes`` (e.g. ``{"right": "R.", "left":
"L."}``). Labels are matched exactly first, then case-insensitively and ignoring a
``Subject:`` prefix.

Built-in sets (:data:`MARKERSETS`) cover the protocols of the shared sample data:
``"opensim-gait2354"`` (OpenSim subject01: ``R.ASIS``, ``R.Knee.Lat``...),
``"plug-in-gait"`` (Vicon Plug-in-Gait / CGM and the IST sample: ``RASI``, ``RTHI``,
``RLFC``/``RKNE``, ``RLMA``/``RANK``...), ``"isb"`` (ISB/Qualisys names: ``R_IAS``,
``R_FLE``, ``R_FAL``...) and ``"cast"`` (CAST-style clusters with ISB landmarks, the
biobuddy sample: ``RASIS``, ``RTHI1``-``3``, ``RLEG1``-``3``, ``RLFE``, ``RSPH``...).
:func:`detect_markerset` picks the set that fits a trial's labels; anything else is
described by a TOML or JSON file read by :func:`load_markerset` (see
:data:`MAPPING_EXAMPLE`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from .._errors import MarkerSetError
from .._config import float64

__all__ = [
    "MARKERSETS",
    "MAPPING_EXAMPLE",
    "MarkerSet",
    "MarkerSetError",
    "ResolvedMarkerSet",
    "ROLES",
    "SEGMENT_NAMES",
    "detect_markerset",
    "get_markerset",
    "load_markerset",
    "match_labels",
]

#: Segment names, in the model's order (foot, shank, thigh, pelvis).
SEGMENT_NAMES = ("foot", "shank", "thigh", "pelvis")

#: Anatomical roles per segment.
ROLES = {
    "pelvis": ("RASIS", "LASIS", "RPSIS", "LPSIS", "SACRUM"),
    "thigh": ("GT", "LFE", "MFE"),
    "shank": ("FH", "TT", "LM", "MM"),
    "foot": ("CAL", "MH1", "MH5", "TOE"),
}
_ALL_ROLES = tuple(r for rs in ROLES.values() for r in rs)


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
    """

    name: str
    side: str
    landmarks: dict
    segments: dict
    missing: tuple = ()
    unknown: tuple = ()
    rename: dict = field(default_factory=dict)

    @property
    def segment_of(self) -> dict:
        """label -> segment name."""
        return {lab: s for s, labs in self.segments.items() for lab in labs}

    def labels(self) -> tuple:
        return tuple(lab for s in SEGMENT_NAMES for lab in self.segments.get(s, ()))


@dataclass(frozen=True)
class MarkerSet:
    """A declarative marker protocol (see the module docstring)."""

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
        object.__setattr__(self, "segments", {k: tuple(_as_tuple(e) for e in _entries(v)) for k, v in self.segments.items()})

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
            raise ValueError(f"side must be 'right' or 'left', got {side!r}")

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
            segs = {s: tuple(dict.fromkeys(self._fill(a[0], side) for a in self.segments.get(s, ()))) for s in SEGMENT_NAMES}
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


# --------------------------------------------------------------------------- built-in sets

_OPENSIM = MarkerSet(
    name="opensim-gait2354",
    description="OpenSim gait2354 example (subject01): R.ASIS, V.Sacral, R.Thigh.*, R.Knee.Lat/Med, "
    "R.Shank.*, R.Ankle.Lat/Med, R.Heel, R.Midfoot.*, R.Toe.*",
    prefixes={"right": "R.", "left": "L."},
    landmarks={
        "RASIS": "{R}ASIS",
        "LASIS": "{L}ASIS",
        "SACRUM": ("V.Sacral", "Sacral"),
        "LFE": "{side}Knee.Lat",
        "MFE": "{side}Knee.Med",
        "LM": "{side}Ankle.Lat",
        "MM": "{side}Ankle.Med",
        "CAL": "{side}Heel",
        "MH1": "{side}Toe.Med",
        "MH5": "{side}Toe.Lat",
        "TOE": "{side}Toe.Tip",
    },
    segments={
        "pelvis": ("{R}ASIS", "{L}ASIS", ("V.Sacral", "Sacral")),
        "thigh": ("{side}Thigh.Upper", "{side}Thigh.Front", "{side}Thigh.Rear", "{side}Knee.Lat", "{side}Knee.Med"),
        "shank": ("{side}Shank.Upper", "{side}Shank.Front", "{side}Shank.Rear", "{side}Ankle.Lat", "{side}Ankle.Med"),
        "foot": ("{side}Heel", "{side}Midfoot.Sup", "{side}Midfoot.Lat", "{side}Toe.Tip", "{side}Toe.Lat", "{side}Toe.Med"),
    },
)

_PIG = MarkerSet(
    name="plug-in-gait",
    description="Vicon Plug-in-Gait / CGM-like labels (RASI, RPSI or SACR, RTHI, RKNE, RTIB, RANK, RHEE, "
    "RTOE) and the IST C3D sample (VSAC, RGRT, RLFC/RMFC, RTTB, RSHA, RLMA/RMMA, RCAL, RPM1)",
    prefixes={"right": "R", "left": "L"},
    landmarks={
        "RASIS": "{R}ASI",
        "LASIS": "{L}ASI",
        "RPSIS": "{R}PSI",
        "LPSIS": "{L}PSI",
        "SACRUM": ("VSAC", "SACR", "SACRUM"),
        "GT": ("{side}GRT", "{side}GTR"),
        "LFE": ("{side}LFC", "{side}KNE", "{side}LKNE"),
        "MFE": ("{side}MFC", "{side}KNM", "{side}MKNE", "{side}MKN"),
        "TT": ("{side}TTB", "{side}TTC"),
        "LM": ("{side}LMA", "{side}ANK", "{side}LANK"),
        "MM": ("{side}MMA", "{side}MED", "{side}MANK", "{side}ANM"),
        "CAL": ("{side}CAL", "{side}HEE"),
        "MH1": ("{side}PM1", "{side}MT1", "{side}FMH"),
        "MH5": ("{side}MT5", "{side}VMH", "{side}PM5"),
        "TOE": "{side}TOE",
    },
    segments={
        "pelvis": ("{R}ASI", "{L}ASI", "{R}PSI", "{L}PSI", ("VSAC", "SACR", "SACRUM")),
        "thigh": (("{side}GRT", "{side}GTR"), "{side}THI", ("{side}LFC", "{side}KNE"), ("{side}MFC", "{side}KNM")),
        "shank": (("{side}TTB", "{side}TTC"), ("{side}SHA", "{side}TIB"), ("{side}LMA", "{side}ANK"), ("{side}MMA", "{side}MED")),
        "foot": (("{side}CAL", "{side}HEE"), ("{side}PM1", "{side}MT1"), "{side}TOE", "{side}DFT"),
    },
)

_ISB = MarkerSet(
    name="isb",
    description="ISB / Qualisys names (R_IAS, R_IPS, R_FTC, R_FLE, R_FME, R_FAX, R_TTC, R_FAL, R_TAM, "
    "R_FCC, R_FM1, R_FM5, wands)",
    prefixes={"right": "R_", "left": "L_"},
    landmarks={
        "RASIS": "{R}IAS",
        "LASIS": "{L}IAS",
        "RPSIS": "{R}IPS",
        "LPSIS": "{L}IPS",
        "GT": "{side}FTC",
        "LFE": "{side}FLE",
        "MFE": "{side}FME",
        "FH": "{side}FAX",
        "TT": "{side}TTC",
        "LM": "{side}FAL",
        "MM": "{side}TAM",
        "CAL": "{side}FCC",
        "MH1": "{side}FM1",
        "MH5": "{side}FM5",
    },
    segments={
        "pelvis": ("{R}IAS", "{L}IAS", "{R}IPS", "{L}IPS"),
        "thigh": ("{side}FTC", "{side}WAND1", "{side}FLE", "{side}FME"),
        "shank": ("{side}FAX", "{side}TTC", "{side}WAND2", "{side}FAL", "{side}TAM"),
        "foot": ("{side}FCC", "{side}FM1", "{side}FM5"),
    },
)

_CAST = MarkerSet(
    name="cast",
    description="CAST-style 3-marker thigh and leg clusters with ISB landmarks (biobuddy sample: RASIS, "
    "RPSIS, RGT, RTHI1-3, RLFE, RMFE, RLEG1-3, RTT2, RLM, RSPH, RCAL, RMFH1, RMFH5)",
    prefixes={"right": "R", "left": "L"},
    landmarks={
        "RASIS": "{R}ASIS",
        "LASIS": "{L}ASIS",
        "RPSIS": "{R}PSIS",
        "LPSIS": "{L}PSIS",
        "GT": "{side}GT",
        "LFE": "{side}LFE",
        "MFE": "{side}MFE",
        "TT": "{side}TT2",
        "LM": "{side}LM",
        "MM": ("{side}SPH", "{side}MM"),
        "CAL": "{side}CAL",
        "MH1": "{side}MFH1",
        "MH5": "{side}MFH5",
    },
    segments={
        "pelvis": ("{R}ASIS", "{L}ASIS", "{R}PSIS", "{L}PSIS"),
        "thigh": ("{side}THI1", "{side}THI2", "{side}THI3", "{side}GT", "{side}LFE", "{side}MFE"),
        "shank": ("{side}LEG1", "{side}LEG2", "{side}LEG3", "{side}TT2", "{side}LM", ("{side}SPH", "{side}MM")),
        "foot": ("{side}CAL", "{side}MFH1", "{side}MFH5"),
    },
)

#: The built-in marker sets, by name.
MARKERSETS = {m.name: m for m in (_OPENSIM, _PIG, _ISB, _CAST)}

#: Landmark roles without which a static cannot be calibrated (alternatives: any one of each tuple).
REQUIRED = (("RASIS",), ("LASIS",), ("RPSIS", "SACRUM"), ("LFE",), ("MFE",), ("LM",), ("MM",), ("MH1", "MH5", "TOE"))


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
        raise MarkerSetError(f"{where}: a marker set needs [landmarks] and [segments] tables.\nExample mapping:\n{MAPPING_EXAMPLE}")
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
        raise MarkerSetError(f"marker set file {p} cannot be parsed ({e}).\nExample mapping:\n{MAPPING_EXAMPLE}") from None
    return markerset_from_dict(d, where=str(p))


def missing_required(resolved: ResolvedMarkerSet) -> list:
    """Required landmark roles (see :data:`REQUIRED`) that ``resolved`` lacks, as role names."""
    return ["/".join(alts) for alts in REQUIRED if not any(a in resolved.landmarks for a in alts)]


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

