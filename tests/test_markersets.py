"""Marker sets: built-in protocols, detection, user mapping files and their error messages."""

import json

import pytest

import gojax as gj
from conftest import shared_data
from gojax import subject
from gojax.subject import _markersets as ms

OPENSIM_LABELS = [
    "R.ASIS",
    "L.ASIS",
    "V.Sacral",
    "R.Thigh.Upper",
    "R.Thigh.Front",
    "R.Thigh.Rear",
    "R.Knee.Lat",
    "R.Knee.Med",
    "R.Shank.Upper",
    "R.Shank.Front",
    "R.Shank.Rear",
    "R.Ankle.Lat",
    "R.Ankle.Med",
    "R.Heel",
    "R.Midfoot.Sup",
    "R.Midfoot.Lat",
    "R.Toe.Tip",
    "R.Toe.Lat",
    "R.Toe.Med",
    "Sternum",
    "Top.Head",
]
PIG_IST_LABELS = [
    "ROFF",
    "RASI",
    "LASI",
    "VSAC",
    "RPSI",
    "LPSI",
    "RGRT",
    "RTHI",
    "RLFC",
    "RTTB",
    "RSHA",
    "RLMA",
    "RPM1",
    "RCAL",
    "RTOE",
    "LGRT",
    "LTHI",
    "LLFC",
    "LTTB",
    "LSHA",
    "LLMA",
    "LPM1",
    "LCAL",
    "LTOE",
    "RMFC",
    "LMFC",
    "RMMA",
    "LMMA",
]
PIG_VICON_LABELS = ["LASI", "RASI", "SACR", "RTHI", "RKNE", "RKNM", "RTIB", "RANK", "RMED", "RHEE", "RTOE"]
ISB_LABELS = [
    "L_IAS",
    "L_IPS",
    "R_IPS",
    "R_IAS",
    "R_FTC",
    "R_WAND1",
    "R_FLE",
    "R_FME",
    "R_FAX",
    "R_TTC",
    "R_WAND2",
    "R_FAL",
    "R_TAM",
    "R_FCC",
    "R_FM1",
    "R_FM5",
    "L_FTC",
    "L_FLE",
    "L_FME",
    "L_FAL",
    "L_TAM",
    "L_FCC",
    "L_FM1",
    "L_FM5",
    "CV7",
]
CAST_LABELS = [
    "RASIS",
    "LASIS",
    "RPSIS",
    "LPSIS",
    "RGT",
    "RLFE",
    "RMFE",
    "RLM",
    "RSPH",
    "RCAL",
    "RMFH5",
    "RMFH1",
    "RTT2",
    "RTHI1",
    "RTHI2",
    "RTHI3",
    "RLEG1",
    "RLEG2",
    "RLEG3",
    "C7",
    "T10",
]


@pytest.mark.parametrize(
    "labels, expected, thigh",
    [
        (
            OPENSIM_LABELS,
            "opensim-gait2354",
            {"R.Thigh.Upper", "R.Thigh.Front", "R.Thigh.Rear", "R.Knee.Lat", "R.Knee.Med"},
        ),
        (PIG_IST_LABELS, "ist", {"RGRT", "RTHI", "RLFC", "RMFC"}),
        (PIG_VICON_LABELS, "ist", {"RTHI", "RKNE", "RKNM"}),
        (ISB_LABELS, "isb", {"R_FTC", "R_WAND1", "R_FLE", "R_FME"}),
        (CAST_LABELS, "cast", {"RTHI1", "RTHI2", "RTHI3", "RGT", "RLFE", "RMFE"}),
    ],
)
def test_builtin_sets_are_detected(labels, expected, thigh):
    r = gj.detect_markerset(labels, "right")
    assert r.name == expected
    assert set(r.segments["thigh"]) == thigh
    for role in ("RASIS", "LASIS", "LFE", "MFE", "LM", "MM"):
        assert role in r.landmarks
    # each marker is on exactly one segment
    labs = r.labels()
    assert len(labs) == len(set(labs))
    # non-lower-limb labels are reported as unknown, never assigned
    for extra in ("Sternum", "Top.Head", "ROFF", "CV7", "C7", "T10"):
        if extra in labels:
            assert extra in r.unknown and extra not in labs


def test_left_side_resolution():
    r = gj.detect_markerset(PIG_IST_LABELS, "left")
    assert r.side == "left"
    assert r.landmarks["LFE"] == "LLFC" and r.landmarks["MM"] == "LMMA"
    # the pelvis keeps both sides' markers
    assert set(r.segments["pelvis"]) == {"RASI", "LASI", "RPSI", "LPSI", "VSAC"}
    assert all(x.startswith("L") for x in r.segments["thigh"])


def test_loose_matching_case_and_subject_prefix():
    labels = ["Subject01:" + x.lower() for x in PIG_IST_LABELS]
    r = gj.detect_markerset(labels, "right")
    assert r.name == "ist"
    assert r.rename["Subject01:rasi"] == "RASI"
    assert r.landmarks["LFE"] == "RLFC"  # canonical names
    assert subject.match_labels(["RASI", "XYZ"], ["subj:RASI", "rasi"]) == {"RASI": "subj:RASI"}


def test_missing_landmark_message_lists_missing_unknown_and_example():
    # without the lateral knee markers too, neither construction can be built
    labels = [x for x in PIG_IST_LABELS if x not in ("RMFC", "RLFC")]
    with pytest.raises(gj.MarkerSetError) as e:
        gj.detect_markerset(labels, "right")
    msg = str(e.value)
    assert "RLFC" in msg and "RMFC" in msg  # missing
    assert "ROFF" in msg  # unknown
    assert "[landmarks]" in msg and "[segments]" in msg  # how to write a mapping
    assert "gojax markers FILE --write" in msg
    assert isinstance(e.value, ValueError)


def test_without_medial_markers_the_lateral_only_construction_is_chosen():
    labels = [x for x in PIG_IST_LABELS if x not in ("RMFC", "RMMA")]
    r = gj.detect_markerset(labels, "right")
    assert r.protocol == "lateral-only" and r.name == "detected"
    assert r.landmarks["LFE"] == "RLFC" and r.landmarks["LM"] == "RLMA"
    assert r.landmarks["THI"] == "RTHI" and r.landmarks["TIB"] == "RSHA"
    assert "MFE" not in r.landmarks and "MM" not in r.landmarks


def test_no_set_fits():
    with pytest.raises(gj.MarkerSetError, match="no built-in marker set fits") as e:
        gj.detect_markerset(["M1", "M2", "M3", "FOO", "BAR"], "right")
    assert "FOO" in str(e.value) and "prefixes" in str(e.value)


MAPPING = {
    "name": "my-lab",
    "prefixes": {"right": "R", "left": "L"},
    "landmarks": {
        "RASIS": "{R}AS",
        "LASIS": "{L}AS",
        "SACRUM": "SAC",
        "LFE": "{side}KL",
        "MFE": "{side}KM",
        "LM": "{side}AL",
        "MM": "{side}AM",
        "TOE": "{side}TO",
        "CAL": "{side}HE",
    },
    "segments": {
        "pelvis": ["{R}AS", "{L}AS", "SAC"],
        "thigh": ["{side}T1", "{side}T2", "{side}T3", "{side}KL", "{side}KM"],
        "shank": ["{side}S1", "{side}S2", "{side}S3", "{side}AL", "{side}AM"],
        "foot": ["{side}HE", "{side}TO", "{side}F5"],
    },
}
MY_LABELS = [
    "RAS",
    "LAS",
    "SAC",
    "RT1",
    "RT2",
    "RT3",
    "RKL",
    "RKM",
    "RS1",
    "RS2",
    "RS3",
    "RAL",
    "RAM",
    "RHE",
    "RTO",
    "RF5",
]


def _toml(d):
    lines = [f'name = "{d["name"]}"']
    for table in ("prefixes", "landmarks", "segments"):
        lines.append(f"[{table}]")
        for k, v in d[table].items():
            lines.append(f"{k} = {json.dumps(v)}")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_user_mapping_file(tmp_path, suffix):
    p = tmp_path / ("lab" + suffix)
    p.write_text(_toml(MAPPING) if suffix == ".toml" else json.dumps(MAPPING))
    m = gj.load_markerset(p)
    assert m.name == "my-lab"
    r = gj.detect_markerset(MY_LABELS, "right", markerset=str(p))
    assert r.landmarks["LFE"] == "RKL" and r.landmarks["SACRUM"] == "SAC"
    assert r.segments["foot"] == ("RHE", "RTO", "RF5")
    # the same file, as a dict, and through get_markerset
    assert subject.get_markerset(MAPPING).resolve("right", MY_LABELS).segments == r.segments
    # round trip
    again = ms.markerset_from_dict(m.to_dict())
    assert again.resolve("left").landmarks["LFE"] == "LKL"


def test_example_mapping_parses():
    import tomllib

    m = ms.markerset_from_dict(tomllib.loads(subject.MAPPING_EXAMPLE))
    assert m.resolve("right").landmarks["LFE"] == "RKNE"


def test_bad_mapping_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[landmarks\nRASIS = 1\n")
    with pytest.raises(gj.MarkerSetError, match="cannot be parsed"):
        gj.load_markerset(bad)
    with pytest.raises(gj.MarkerSetError, match="unknown landmark roles"):
        ms.markerset_from_dict({**MAPPING, "landmarks": {"KNEE": "RKNE"}})
    with pytest.raises(gj.MarkerSetError, match="unknown segments"):
        ms.markerset_from_dict({**MAPPING, "segments": {"femur": ["RT1"]}})
    with pytest.raises(gj.MarkerSetError, match="unknown keys"):
        ms.markerset_from_dict({**MAPPING, "marker": {}})
    with pytest.raises(gj.MarkerSetError, match="bad label template"):
        ms.markerset_from_dict({**MAPPING, "segments": {"foot": ["{foot}X"]}}).resolve("right")
    with pytest.raises(FileNotFoundError):
        gj.load_markerset(tmp_path / "absent.toml")
    with pytest.raises(gj.MarkerSetError, match="unknown marker set"):
        subject.get_markerset("no-such-protocol")


@pytest.mark.parametrize(
    "folder, file, expected",
    [
        ("opensim_gait2354_subject01", "subject01_static.trc", "opensim-gait2354"),
        ("c3dorg_ist_static_gait", "Static_Pose.c3d", "ist"),
        ("ezc3d_qualisys_isb", "Qualisys.c3d", "isb"),
        ("biobuddy_functional_ECH", "anat_pose_ECH.c3d", "cast"),
    ],
)
def test_shared_files_are_detected(folder, file, expected):
    trial = gj.load_trial(shared_data(folder, file))
    for side in ("right", "left"):
        r = gj.detect_markerset(trial.labels, side)
        assert r.name == expected
        assert ms.missing_required(r) == []
        for seg in ("pelvis", "thigh", "shank", "foot"):
            assert len(r.segments[seg]) >= 3, (seg, r.segments[seg])


def test_walk_without_medial_markers_reads_as_lateral_only():
    trial = gj.load_trial(shared_data("c3dorg_ist_static_gait", "Gait_with_EMG.c3d"))
    r = gj.detect_markerset(trial.labels, "right")
    assert r.protocol == "lateral-only" and ms.missing_required(r) == []
    # forcing the IST set gives its segments, and says it lacks the medial landmarks
    with pytest.raises(gj.MarkerSetError) as e:
        gj.detect_markerset(trial.labels, "right", markerset="ist")
    assert "RMFC" in str(e.value) and "RMMA" in str(e.value)
    r = gj.detect_markerset(trial.labels, "right", markerset="ist", require_landmarks=False)
    assert set(r.segments["thigh"]) == {"RGRT", "RTHI", "RLFC"}
