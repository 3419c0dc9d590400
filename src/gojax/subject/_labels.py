"""Labels as labs write them: each marker label read as an anatomical role.

:func:`read_labels` reads every label of a trial as a role of :data:`gojax.subject.ROLES`
(``RASIS``, ``LFE``, ``LM``, ... and the technical markers ``THI``/``TIB``, the knee
alignment device ``KAX``/``KD1``/``KD2``), whatever the lab's spelling:

* a subject prefix (``Matt:RASI``); in a file with several subjects, the one whose labels
  make the most complete lower-limb set is kept and the others are ignored;
* case and separators (space, ``_``, ``.``, ``-``): ``r asis``, ``R_ASIS``, ``R.ASIS``;
* the side written first or last, glued or not (``R``, ``L``, ``Right``, ``Left``, ``RT``,
  ``LT``; the French ``D``/``G`` for *droite*/*gauche* when asked, or when the labels use
  no R/L side and pair every D label with a G one);
* a table of synonyms per role (:data:`SYNONYMS`: ``ASI``, ``IAS``, ``ASIS`` are all the
  anterior superior iliac spine; ``KNE``, ``LFE``, ``FLE``, ``LFC``, ``Knee`` the lateral
  femoral epicondyle; ...).

Labels that are a capture program's outputs or virtual points (``RKneeAngles``,
``*Moment``, ``*Power``, ``*Force``, Plug-in Gait's segment points ``PELO``/``RFEA``/...,
joint centres ``RKJC``/``r hip``, ``V*`` virtual markers, centres of mass) are ignored, with
the reason. A label written twice (the second copy read as ``RKNE_2``, see
:func:`gojax.load_trial`) is resolved to the copy with data. Two labels read as one role:
the more explicit one wins (``r knee 1`` over ``r knee``, a joint centre written by BTS).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["LabelMap", "LabelRole", "SYNONYMS", "read_labels"]

# role -> (segment, sided): the pelvis's sided roles are written RASIS/LASIS etc. once sided
_ROLE_SEGMENT = {
    "ASIS": "pelvis",
    "PSIS": "pelvis",
    "SACRUM": "pelvis",
    "GT": "thigh",
    "LFE": "thigh",
    "MFE": "thigh",
    "THI": "thigh",
    "KAX": "thigh",
    "KD1": "thigh",
    "KD2": "thigh",
    "FH": "shank",
    "TT": "shank",
    "LM": "shank",
    "MM": "shank",
    "TIB": "shank",
    "CAL": "foot",
    "MH1": "foot",
    "MH5": "foot",
    "TOE": "foot",
}

#: Synonyms per role: label body (upper case, separators removed, side removed) ->
#: ``(role, strength)``. Strength 2: an explicit landmark name; 1: a plain word that may
#: also name something else (``Knee`` is Codamotion's lateral knee marker, but BTS writes
#: its computed knee centre ``r knee`` too). ``pelvis``/``thigh``/``shank``/``foot`` as a role:
#: a technical marker (cluster, wand) of that segment.
SYNONYMS: dict[str, tuple[str, int]] = {}


def _add(role: str, strength: int, *keys: str):
    for k in keys:
        SYNONYMS[k] = (role, strength)


_add("ASIS", 2, "ASI", "IAS", "ASIS", "SIAS")
_add("PSIS", 2, "PSI", "IPS", "PSIS", "SIPS")
_add("SACRUM", 2, "SACR", "SACRUM", "VSAC", "S2", "SAC", "SACRAL", "VSACRAL")
_add("GT", 2, "GT", "GRT", "GTR", "TROCH", "FTC", "TROCHANTER", "GTROCH")
_add("LFE", 2, "KNE", "LFE", "FLE", "LFC", "KNEELAT", "LATKNEE", "LKNE", "KNEELATERAL", "LATERALKNEE", "LEPI")
_add("LFE", 2, "KNEE1")  # BTS Davis protocol: knee 1 is the lateral femoral epicondyle
_add("LFE", 1, "KNEE")
_add("MFE", 2, "KNM", "MFE", "FME", "MFC", "KNEEMED", "MKNEE", "MEDKNEE", "MKNE", "MKN", "KNEEMEDIAL", "MEPI")
_add("FH", 2, "FH", "FAX", "FIBHEAD", "HFB", "FIB")
_add("FH", 2, "KNEE2")  # BTS Davis protocol: knee 2 is the head of the fibula
_add("TT", 2, "TT", "TTB", "TTC", "TUB", "TIBTUB")
_add("LM", 2, "ANK", "LM", "FAL", "LMA", "MALL", "LANK", "ANKLAT", "ANKLELAT", "LATANKLE", "LATMALL", "LMAL")
_add("LM", 1, "ANKLE")
_add("MM", 2, "MED", "MM", "TAM", "MMA", "MANKLE", "MAL", "ANM", "MANK", "ANKMED", "ANKLEMED", "MEDANKLE")
_add("MM", 2, "MEDMALL", "MMAL", "SPH")
_add("CAL", 2, "HEE", "CAL", "FCC", "HEEL", "CALC")
_add("MH1", 2, "MH1", "FM1", "MT1", "PM1", "FMH", "MTH1", "MET1", "MFH1", "TOEMED")
_add("MH5", 2, "MH5", "FM5", "MT5", "VMH", "PM5", "MTH5", "MET5", "MFH5", "TOELAT")
_add("TOE", 2, "TOE", "TOETIP", "HLX", "HALLUX", "TO", "MET")  # MET: BTS's forefoot marker, metatarsal unsaid
_add("THI", 2, "THI", "THIWAND", "THIGHWAND", "TW")
_add("THI", 1, "ANTFEM", "BAR1")  # BTS Davis protocol: bar 1 is the thigh wand
_add("THI", 0, "THIGH")  # a plain "thigh" marker: the trochanter in some protocols, a wand in others
_add("TIB", 2, "TIB", "SHA", "TIBWAND", "SHANKWAND", "SW")
_add("TIB", 1, "ANTTIB", "BAR2")  # bar 2: the shank wand
_add("TIB", 0, "SHANK")
_add("KAX", 2, "KAX")
_add("KD1", 2, "KD1")
_add("KD2", 2, "KD2")
# French labels (droite/gauche sides): epine iliaque antero/postero-superieure, condyle externe/interne,
# malleole externe/interne, talon (heel), cuisse (thigh), tibia, tuberosite tibiale anterieure
_add("ASIS", 2, "EIAS")
_add("PSIS", 2, "EIPS")
_add("LFE", 2, "CDE", "CONDE", "CONDEXT", "CONDYLEEXT", "EPICONDE")
_add("MFE", 2, "CDI", "CONDI", "CONDINT", "CONDYLEINT", "EPICONDI")
_add("LM", 2, "MALE", "MALLE", "MALEXT", "MALLEXT")
_add("MM", 2, "MALI", "MALLI", "MALINT", "MALLINT")
_add("TT", 2, "TTA")
_add("CAL", 2, "TLN", "TALON")
_add("THI", 1, "CSS", "CUISSE")
_add("TIB", 1, "TIBIA")  # (not "TB": R + TTB, the tibial tuberosity, reads as RT + TB)
_add("pelvis", 1, "SACWAND", "PELVISWAND", "PELWAND")
_add("thigh", 1, "POSTFEM", "THIGHUPPER", "THIGHFRONT", "THIGHREAR", "LATFEM")
_add("shank", 1, "POSTTIB", "SHANKUPPER", "SHANKFRONT", "SHANKREAR", "LATTIB")
_add("foot", 1, "DFT", "MIDFOOT", "MIDFOOTSUP", "MIDFOOTLAT", "MT2", "MH2", "FM2", "NAV")

# bodies followed by a number: numbered technical markers of a segment (TH1-4, THIGH_1, LEG1...)
_NUMBERED = {
    "TH": "thigh",
    "THI": "thigh",
    "THIGH": "thigh",
    "FEM": "thigh",
    "SH": "shank",
    "SHA": "shank",
    "SHANK": "shank",
    "TIB": "shank",
    "LEG": "shank",
    "FOOT": "foot",
    "FT": "foot",
    "PEL": "pelvis",
}

_SIDES = {"R": "right", "RT": "right", "RIGHT": "right", "L": "left", "LT": "left", "LEFT": "left"}
_FRENCH = {"D": "right", "DROIT": "right", "DROITE": "right", "G": "left", "GAUCHE": "left"}

# capture-program outputs and virtual points, by the label without its side
_OUTPUT_WORDS = re.compile(r"(ANGLES?|MOMENTS?|POWERS?|FORCES?|REACTION|COM|CENTREOFMASS|CENTEROFMASS|COG)$")
_JOINT_CENTRE = re.compile(r"^(HIP|HJC|KJC|AJC|[A-Z]*JC|[A-Z]*JOINTCENT(RE|ER))$")
_PIG_SEGMENT_POINT = re.compile(r"^(PEL|HED|TRX|CSP|[RL](FE|TI|FO|TO|HU|RA|HN))[OAPL]$")


@dataclass(frozen=True)
class LabelRole:
    """One label read as a role.

    Attributes:
        label: the label as written in the file.
        role: a role of :data:`gojax.subject.ROLES` (pelvis roles sided: ``RASIS``...), or a
            segment name (``"thigh"``...) for a technical marker of that segment.
        segment: the segment it rides on.
        side: "right", "left", or None (midline: the sacrum).
        strength: 2 for an explicit landmark name, 1 for a plain word (see :data:`SYNONYMS`).
        index: the number written after the name (``TH2`` -> 2), or None.
        template: the label without subject prefix, ``{side}`` where the side is written
            (``"{side}ASI"``, ``"{side} knee 1"``, ``"MT1{side}"``).
        side_text: the side as written (``"R"``, ``"r"``, ``"D"``...), "" when none.
    """

    label: str
    role: str
    segment: str
    side: str | None
    strength: int = 2
    index: int | None = None
    template: str = ""
    side_text: str = ""


@dataclass(frozen=True)
class LabelMap:
    """A trial's labels read as roles (see :func:`read_labels`).

    Attributes:
        labels: every label, as given.
        roles: label -> :class:`LabelRole`, for the labels that got a role.
        ignored: label -> why it has no role (an output, a virtual point, another subject,
            a duplicate, no side, a role held by another label, no data).
        unknown: labels that read as no lower-limb role (upper body, a lab's own names).
        subject: the subject prefix kept ("" when the labels have none).
        french: whether D/G were read as right/left.
        notes: what was decided (duplicates, subjects), for the user.
    """

    labels: tuple
    roles: dict
    ignored: dict
    unknown: tuple
    subject: str = ""
    french: bool = False
    notes: tuple = ()

    def landmarks(self, side: str) -> dict:
        """role -> label for the limb ``side`` (pelvis roles of both sides, the sacrum)."""
        out = {}
        for lab, r in self.roles.items():
            if r.role in ("pelvis", "thigh", "shank", "foot"):
                continue
            if r.segment == "pelvis" or r.side == side:
                out[r.role] = lab
        return out

    def segment_labels(self, side: str) -> dict:
        """segment -> labels of every marker on it, for the limb ``side`` (landmarks first)."""
        out = {s: [] for s in ("foot", "shank", "thigh", "pelvis")}
        for lab, r in sorted(self.roles.items(), key=lambda kv: (kv[1].role in out, kv[1].index or 0)):
            if r.segment == "pelvis" or r.side == side:
                out[r.segment].append(lab)
        return {s: tuple(v) for s, v in out.items()}

    def describe(self) -> dict:
        """label -> role (technical markers: ``"thigh marker"``...), every label with a role."""
        return {lab: (f"{r.role} marker" if r.role == r.segment else r.role) for lab, r in self.roles.items()}

    def one_line(self) -> str:
        """The mapping in one line: ``RASI=RASIS LASI=LASIS RKNE=LFE ...``."""
        return " ".join(f"{lab}={role.replace(' marker', '')}" for lab, role in self.describe().items())


def _tokens(text: str) -> list[str]:
    return [t for t in re.split(r"[\s_.\-]+", text.strip().upper()) if t]


def _body(key: str):
    """``(role, strength, index)`` of a label body (upper case, no separators, no side), or None."""
    if not key:
        return None
    if key in SYNONYMS:
        return (*SYNONYMS[key], None)
    m = re.fullmatch(r"([A-Z]+?)(\d+)", key)
    if m:
        base, num = m.group(1), int(m.group(2))
        if base in _NUMBERED:
            return _NUMBERED[base], 1, num
        if base in SYNONYMS and SYNONYMS[base][0] not in ("pelvis", "thigh", "shank", "foot"):
            return (*SYNONYMS[base], num)  # TT2, ...: a landmark written with a number
    return None


def _parse(rest: str, french: bool):
    """The reading ``(side, role, strength, index, template, side_text)`` of a label without its
    subject prefix, or None. ``template`` is the label with ``{side}`` where the side is written,
    ``side_text`` the side as written (``"R"``, ``"r"``, ``"Right"``...)."""
    sides = {**_SIDES, **(_FRENCH if french else {})}
    toks = _tokens(rest)
    if not toks:
        return None
    raw = rest.strip()
    esc = raw.replace("{", "{{").replace("}", "}}")
    cands = []  # (side word, body key, side at the start?)
    if len(toks) > 1 and toks[0] in sides:
        cands.append((toks[0], "".join(toks[1:]), True))
    if len(toks) > 1 and toks[-1] in sides:
        cands.append((toks[-1], "".join(toks[:-1]), False))
    joined = "".join(toks)
    for word in sorted(sides, key=len, reverse=True):  # glued first: RASI, RightKnee, LTHI
        if toks[0].startswith(word) and len(toks[0]) > len(word):
            cands.append((word, joined[len(word) :], True))
    cands.append((None, joined, True))
    if french:  # glued last: MT1D, GTG
        for word in sorted(_FRENCH, key=len, reverse=True):
            if toks[-1].endswith(word) and len(toks[-1]) > len(word):
                cands.append((word, joined[: -len(word)], False))
    for word, key, first in cands:
        hit = _body(key)
        if hit is None:
            continue
        if word is None:
            return None, hit[0], hit[1], hit[2], esc, ""
        n = len(word)
        text = raw[:n] if first else raw[-n:]
        template = "{side}" + esc[n:] if first else esc[:-n] + "{side}"
        return sides[word], hit[0], hit[1], hit[2], template, text
    return None


def _why_ignored(rest: str, labels_upper: set) -> str | None:
    """Why a label (without subject prefix) is an output or virtual point, or None."""
    key = "".join(_tokens(rest))
    toks = _tokens(rest)
    body = key
    for word in ("RIGHT", "LEFT", "R", "L"):
        if toks and toks[0] == word and len(toks) > 1:
            body = "".join(toks[1:])
            break
        if key.startswith(word) and _OUTPUT_WORDS.search(key[len(word) :]):
            body = key[len(word) :]
            break
    if _OUTPUT_WORDS.search(body):
        return "a computed output (angles, moments, powers, forces or a centre of mass), not a marker"
    if _JOINT_CENTRE.fullmatch(body):
        return "a joint centre computed by the capture software, not a marker"
    stem = key[:-1]
    if _PIG_SEGMENT_POINT.fullmatch(key) or (
        len(key) >= 4 and all(stem + c in labels_upper for c in "OAPL") and key[-1] in "OAPL"
    ):
        return "a Plug-in Gait segment point (origin/anterior/lateral/proximal), an output, not a marker"
    return None


def _visible(visible, label) -> float:
    if visible is None:
        return 1.0
    return float(visible.get(label, 1.0))


def _duplicates(labels, visible, notes: list) -> dict:
    """label -> reason, for the copies of a label written twice that are not used."""
    out = {}
    groups: dict[str, list] = {}
    present = set(labels)
    for lab in labels:
        m = re.fullmatch(r"(.+)_(\d+)", lab)
        base = m.group(1) if m and m.group(1) in present and int(m.group(2)) >= 2 else lab
        groups.setdefault(base, []).append(lab)
    for base, copies in groups.items():
        if len(copies) < 2:
            continue
        most = max(_visible(visible, c) for c in copies)
        best = next(c for c in copies if _visible(visible, c) >= 0.9 * most)  # the first with (about) most data
        why = "the copy with data" if most > 0 and _visible(visible, copies[0]) < 0.9 * most else "the first copy"
        for c in copies:
            if c != best:
                out[c] = f"a second copy of {base!r}: {best!r} is used ({why})"
        notes.append(f"{base!r} appears {len(copies)} times ({', '.join(copies)}): using {best!r}, {why}")
    return out


def _auto_french(rests) -> bool:
    """D/G read as sides when no label reads with an R/L side and D/G pair up."""
    if any((p := _parse(r, False)) and p[0] is not None for r in rests):
        return False
    sided = {}
    for r in rests:
        p = _parse(r, True)
        if p and p[0] is not None:
            sided.setdefault(p[1], set()).add(p[0])
    return sum(1 for v in sided.values() if v == {"right", "left"}) >= 2


_COMPLETE = ("ASIS", "SACRUM/PSIS", "LFE", "LM", "CAL/TOE/MH1/MH5")


def _completeness(roles: list) -> int:
    """How complete a lower-limb set the readings make (per side, the roles of :data:`_COMPLETE`)."""
    n = 0
    for side in ("right", "left"):
        have = {r.role for r in roles if r.side == side or r.side is None}
        have |= {"ASIS" for r in roles if r.role == ("RASIS" if side == "right" else "LASIS")}
        have |= {"PSIS" for r in roles if r.role in ("RPSIS", "LPSIS")}
        n += sum(any(a in have for a in group.split("/")) for group in _COMPLETE)
    return n


def read_labels(labels, visible: Mapping | None = None, *, french: bool | None = None) -> LabelMap:
    """Read a trial's labels as anatomical roles (see the module's description).

    Args:
        labels: the trial's labels (a :class:`~gojax.Trial` works too: its labels, and the
            fraction of frames where each marker has data).
        visible: label -> fraction of frames with data (0 to 1); labels without data get no
            role, and duplicates resolve to the copy with data. None: every label has data.
        french: read D/G as right/left (*droite*/*gauche*); None: only when the labels use no
            R/L side and pair D with G.

    Returns:
        A :class:`LabelMap`.
    """
    if hasattr(labels, "labels") and hasattr(labels, "markers"):
        trial = labels
        labels = list(trial.labels)
        if visible is None:
            ok = np.all(np.isfinite(np.asarray(trial.markers)), axis=-1)
            visible = dict(zip(labels, ok.mean(axis=0) if ok.size else np.zeros(len(labels))))
    labels = [str(x) for x in labels]
    notes: list = []
    ignored = _duplicates(labels, visible, notes)
    split = {lab: (lab.rsplit(":", 1) if ":" in lab else ["", lab]) for lab in labels}
    upper = {"".join(_tokens(rest)) for _, rest in split.values()}
    rests = [split[lab][1] for lab in labels if lab not in ignored]
    if french is None:
        french = _auto_french(rests)
        if french:
            notes.append("labels read with D/G as right/left (droite/gauche)")
    readings: dict[str, LabelRole] = {}
    unknown = []
    joint_centres = []
    for lab in labels:
        if lab in ignored:
            continue
        subj, rest = split[lab]
        why = _why_ignored(rest, upper)
        p = None if why else _parse(rest, french)
        if why is None and p is None and re.fullmatch(r"V[._]?[A-Z].+", rest.strip().upper()):
            why = "a virtual point (V... label) computed by the capture software, not a marker"
        if why:
            ignored[lab] = why
            if "joint centre" in why:
                joint_centres.append(lab)
            continue
        if p is None:
            unknown.append(lab)
            continue
        side, role, strength, index, template, side_text = p
        segment = _ROLE_SEGMENT.get(role, role)
        if segment == role and role != "SACRUM" and side is None:
            ignored[lab] = f"reads as {role} marker but says no side (R/L)"
            continue
        if role in ("ASIS", "PSIS"):
            if side is None:
                ignored[lab] = f"reads as {role} but says no side (R/L)"
                continue
            role = ("R" if side == "right" else "L") + role
        elif role == "SACRUM":
            side = None
        elif side is None:
            ignored[lab] = f"reads as {role} but says no side (R/L)"
            continue
        if _visible(visible, lab) <= 0:
            ignored[lab] = f"reads as {role} but has no data in this trial"
            continue
        readings[lab] = LabelRole(lab, role, segment, side, strength, index, template, side_text)
    # subjects: keep the one whose labels make the most complete lower-limb set
    subjects: dict[str, list] = {}
    for lab, r in readings.items():
        subjects.setdefault(split[lab][0], []).append(r)
    subject = ""
    if subjects:
        subject = max(subjects, key=lambda s: (_completeness(subjects[s]), len(subjects[s])))
    others = [lab for lab in labels if split[lab][0] != subject and lab not in ignored]
    if others:
        names = sorted({split[lab][0] or "(no prefix)" for lab in others})
        notes.append(
            f"{len(others)} label(s) of other subjects ignored ({', '.join(names)}): subject "
            f"{subject or '(no prefix)'!r} has the most complete lower-limb set"
        )
        for lab in others:
            ignored[lab] = f"another subject ({split[lab][0] or 'no prefix'}); {subject!r} is used"
            readings.pop(lab, None)
        unknown = [u for u in unknown if u not in others]
    # one label per landmark role and limb: the most explicit, then the one with most data
    chosen: dict = {}
    for lab, r in readings.items():
        if r.role == r.segment:  # technical markers: every one is kept
            continue
        key = (r.role, r.side)
        old = chosen.get(key)
        if old is None or (r.strength, _visible(visible, lab)) > (old.strength, _visible(visible, old.label)):
            chosen[key] = r
    roles = {}
    for lab, r in readings.items():
        if r.role in ("THI", "TIB") and chosen[(r.role, r.side)].label != lab:
            roles[lab] = replace(r, role=r.segment)  # another marker of the wand or cluster
            continue
        if r.role != r.segment and chosen[(r.role, r.side)].label != lab:
            why = f"also reads as {r.role} but {chosen[(r.role, r.side)].label!r} is more explicit"
            if joint_centres:
                why += f" (the file also has joint centres such as {joint_centres[0]!r}: probably a computed point)"
            ignored[lab] = why
            continue
        roles[lab] = r
    return LabelMap(
        labels=tuple(labels),
        roles=roles,
        ignored={lab: ignored[lab] for lab in labels if lab in ignored},
        unknown=tuple(unknown),
        subject=subject,
        french=bool(french),
        notes=tuple(notes),
    )
