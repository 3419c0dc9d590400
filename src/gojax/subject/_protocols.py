"""The built-in marker sets: the protocols of the shared sample data.

* ``"opensim-gait2354"``: OpenSim subject01 (``R.ASIS``, ``R.Knee.Lat``...);
* ``"ist"``: the c3d.org Innovative Sports Training sample (``RASI``, ``RPSI``, ``VSAC``,
  ``RGRT``, ``RTHI``, ``RLFC``/``RMFC``, ``RTTB``, ``RSHA``, ``RLMA``/``RMMA``, ``RCAL``,
  ``RPM1``): Plug-in Gait-like names plus medial condyles and malleoli. (0.2.0 called it
  ``"plug-in-gait"``, which it is not: real Plug-in Gait places no medial marker.)
* ``"isb"``: ISB / Qualisys names (``R_IAS``, ``R_FLE``, ``R_FAL``...);
* ``"cast"``: CAST-style clusters with ISB landmarks, the biobuddy sample (``RASIS``,
  ``RTHI1``-``3``, ``RLEG1``-``3``, ``RLFE``, ``RSPH``...).

Labels that none of these fits are read role by role (:func:`gojax.subject.read_labels`):
Plug-in Gait, CGM, Helen Hayes, Codamotion and BTS Davis files, with lateral knee and
ankle markers only, are the ``"lateral-only"`` family (:func:`protocol_of`).
:func:`missing_by_model` says what each joint model lacks.
"""

from __future__ import annotations

from ._markersets import MarkerSet, protocol_of

__all__ = ["MARKERSETS", "RENAMED", "missing_by_model"]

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
        "foot": (
            "{side}Heel",
            "{side}Midfoot.Sup",
            "{side}Midfoot.Lat",
            "{side}Toe.Tip",
            "{side}Toe.Lat",
            "{side}Toe.Med",
        ),
    },
)

_IST = MarkerSet(
    name="ist",
    description="the c3d.org Innovative Sports Training sample (RASI, RPSI, VSAC, RGRT, RTHI, RLFC/RMFC, "
    "RTTB, RSHA, RLMA/RMMA, RCAL, RPM1) and Plug-in Gait-like labels with medial markers (RKNM, RMED)",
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
        "shank": (
            ("{side}TTB", "{side}TTC"),
            ("{side}SHA", "{side}TIB"),
            ("{side}LMA", "{side}ANK"),
            ("{side}MMA", "{side}MED"),
        ),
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
MARKERSETS = {m.name: m for m in (_OPENSIM, _IST, _ISB, _CAST)}

#: Old built-in names -> why they are gone and what to use.
RENAMED = {
    "plug-in-gait": "the built-in set called 'plug-in-gait' in gojax 0.2.0 was the IST sample's protocol (with "
    "medial markers) and is now called 'ist'; real Plug-in Gait / CGM / Helen Hayes files (lateral knee and "
    "ankle markers only) are detected without --markerset",
}

_PELVIS = ("RASIS", "LASIS", "RPSIS/LPSIS/SACRUM")
_PROXIMAL_CENTRE = {"thigh": "hip centre", "shank": "knee centre", "foot": "ankle centre"}


def _joint_needs(joint: str, protocol: str) -> tuple:
    """Landmark roles (``"A/B"``: either) that one joint of a model needs, for a protocol family."""
    lateral = protocol == "lateral-only"
    if joint == "hip":  # Harrington (medial) or Davis (lateral-only) hip centre: the pelvis frame
        return _PELVIS
    if joint == "knee":  # centre and axis: the epicondyles, or the lateral marker and the thigh marker (or KAD)
        return ("LFE", "THI/KAX") if lateral else ("LFE", "MFE")
    # ankle: the malleoli, or the lateral malleolus and the shank marker; the foot needs a forefoot marker
    return ("LM", "TIB", "MH1/MH5/TOE") if lateral else ("LM", "MM", "MH1/MH5/TOE")


def missing_by_model(roles, segment_counts: dict | None = None, models=None) -> dict:
    """What each joint model lacks, given the landmark roles found (and the number of markers
    on each segment): ``{model: [missing items]}``, an empty list when it can be built.

    Every model needs the pelvis (both ASIS and a PSIS or the sacrum), the knee centre and
    axis, the ankle centre and a forefoot marker; a protocol without medial markers
    (:func:`protocol_of` ``"lateral-only"``) builds the knee and ankle from the lateral
    marker, the thigh or shank marker and the knee or ankle width (Plug-in Gait); each
    segment needs 3 markers tracked in the trial (in such a protocol, a thigh, shank or foot with
    fewer carries its proximal joint centre as a virtual marker: 2 of its own suffice).
    """
    from ..model import JOINT_MODELS

    roles = set(roles)
    protocol = protocol_of(roles)
    out = {}
    for model in models or JOINT_MODELS:
        miss = []
        for joint in ("ankle", "knee", "hip"):  # the same landmarks for S, U, H and P joints
            for need in _joint_needs(joint, protocol):
                if not any(a in roles for a in need.split("/")) and need not in miss:
                    miss.append(need)
        for seg, n in (segment_counts or {}).items():
            # lateral-only: a segment with fewer than 3 markers carries its proximal joint centre (Plug-in Gait)
            virtual = _PROXIMAL_CENTRE.get(seg) if protocol == "lateral-only" and n < 3 else None
            if n + (virtual is not None) < 3:
                miss.append(f"{seg}: {n} marker(s){f' + the virtual {virtual}' if virtual else ''}, 3 needed")
        out[model] = miss
    return out
