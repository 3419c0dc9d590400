"""The built-in marker sets: the protocols of the shared sample data.

* ``"opensim-gait2354"``: OpenSim subject01 (``R.ASIS``, ``R.Knee.Lat``...);
* ``"plug-in-gait"``: Vicon Plug-in-Gait / CGM and the IST sample (``RASI``, ``RTHI``,
  ``RLFC``/``RKNE``, ``RLMA``/``RANK``...);
* ``"isb"``: ISB / Qualisys names (``R_IAS``, ``R_FLE``, ``R_FAL``...);
* ``"cast"``: CAST-style clusters with ISB landmarks, the biobuddy sample (``RASIS``,
  ``RTHI1``-``3``, ``RLEG1``-``3``, ``RLFE``, ``RSPH``...).
"""

from __future__ import annotations

from ._markersets import MarkerSet

__all__ = ["MARKERSETS"]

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
MARKERSETS = {m.name: m for m in (_OPENSIM, _PIG, _ISB, _CAST)}
