"""Labels as labs write them: the label normaliser (read_labels), protocol detection from the
roles, `gojax markers` and the marker-set files it writes.

The expected roles of the shared trials come from ../shared/data/README.md and from the labels
themselves (vendor conventions: Plug-in Gait RKNE = lateral knee, RANK = lateral malleolus...),
not from running the code.
"""

import warnings

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gojax as gj
from conftest import shared_data
from gojax import subject
from gojax.cli import main
from gojax.subject import _markersets as ms


def _trial(*parts, units=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gj.load_trial(shared_data(*parts), units=units)


# (folder, file, units, expected right-limb role -> label, roles that must be absent, protocol)
SHARED = [
    (
        "protocols/vicon_pig_sample09",
        "PlugInC3D.c3d",
        None,
        {
            "RASIS": "RASI",
            "LASIS": "LASI",
            "SACRUM": "SACR",
            "THI": "RTHI",
            "LFE": "RKNE",
            "TIB": "RTIB",
            "LM": "RANK",
            "CAL": "RHEE",
            "TOE": "RTOE",
        },
        ("MFE", "MM"),
        "lateral-only",
    ),
    (
        "protocols/vicon_pig_sublabels_sample04",
        "sub_labels.c3d",
        None,
        {"RASIS": "Matt:RASI", "SACRUM": "Matt:SACR", "LFE": "Matt:RKNE", "LM": "Matt:RANK", "THI": "Matt:RTHI"},
        ("MM", "KAX", "CAL"),  # RMAL, RKAX and RHEE are labelled but hold no data in this trial
        "lateral-only",
    ),
    (
        "protocols/vicon_pig_analysis_sample23",
        "Vicon_analysis.c3d",
        None,
        {"RASIS": "RASI", "SACRUM": "SACR", "LFE": "RKNE", "LM": "RANK", "TIB": "RTIB", "TOE": "RTOE"},
        ("MFE", "MM"),
        "lateral-only",
    ),
    (
        "protocols/pig_lowerbody_sample14",
        "sample14.c3d",
        None,
        {"SACRUM": "SACR", "RASIS": "RASI", "THI": "RTHI", "LFE": "RKNE", "TIB": "RTIB", "LM": "RANK", "TOE": "RTOE"},
        ("MFE", "MM", "CAL"),  # RHEE is never visible in this trial
        "lateral-only",
    ),
    (
        "protocols/helen_hayes_mac_sample06",
        "newwalk.c3d",
        None,
        {"RASIS": "RASI", "SACRUM": "VSAC", "THI": "RTHI", "LFE": "RKNE", "TIB": "RSHA", "LM": "RANK", "CAL": "RHEE"},
        ("MFE", "MM"),
        "lateral-only",
    ),
    (
        "protocols/helen_hayes_evart_sample11",
        "evart.c3d",
        None,
        {"RASIS": "RASI", "SACRUM": "VSAC", "LFE": "RKNE", "TIB": "RSHA", "LM": "RANK", "TOE": "RTOE"},
        ("MFE", "MM"),
        "lateral-only",
    ),
    (
        "protocols/mac_fullbody_sample00",
        "Walk1.c3d",
        None,
        {"RASIS": "RASI", "SACRUM": "VSAC", "LFE": "RKNE", "LM": "RANK", "TOE": "R.TO", "TIB": "RSHA"},
        ("MFE", "MM"),
        "lateral-only",
    ),
    (
        "protocols/bts_static_dynamic_sample28",
        "standing.C3D",
        "mm",
        {"RASIS": "r asis", "SACRUM": "sacrum", "LFE": "r knee 1", "LM": "r mall", "TOE": "r met", "CAL": "r heel"},
        ("MFE", "MM"),
        "lateral-only",
    ),
    (
        "protocols/bts_static_dynamic_sample28",
        "dynamic.C3D",
        "mm",
        {"RASIS": "r asis", "SACRUM": "sacrum", "LFE": "r knee 1", "LM": "r mall", "TOE": "r met"},
        ("MFE", "MM", "CAL"),
        "lateral-only",
    ),
    (
        "protocols/codamotion_wands_sample00",
        "codamotion_gaitwands_20150204.c3d",
        None,
        {
            "RASIS": "R.ASIS",
            "RPSIS": "R.PSIS",
            "LPSIS": "L.PSIS",
            "THI": "R.Ant.Fem.",
            "LFE": "R.Knee",
            "TIB": "R.Ant.Tib.",
            "LM": "R.Ankle",
            "CAL": "R.Heel",
            "TOE": "R.Toe",
        },
        ("MFE", "MM"),
        "lateral-only",
    ),
    (
        "c3dorg_ist_static_gait",
        "Static_Pose.c3d",
        None,
        {"RASIS": "RASI", "RPSIS": "RPSI", "SACRUM": "VSAC", "GT": "RGRT", "LFE": "RLFC", "MFE": "RMFC"}
        | {"TT": "RTTB", "LM": "RLMA", "MM": "RMMA", "CAL": "RCAL", "MH1": "RPM1", "TOE": "RTOE"},
        (),
        "medial",
    ),
    (
        "c3dorg_ist_static_gait",
        "Gait_with_EMG.c3d",
        None,
        {"RASIS": "RASI", "LFE": "RLFC", "LM": "RLMA", "THI": "RTHI", "TIB": "RSHA"},
        ("MFE", "MM"),
        "lateral-only",
    ),
    (
        "ezc3d_qualisys_isb",
        "Qualisys.c3d",
        None,
        {"RASIS": "R_IAS", "LPSIS": "L_IPS", "GT": "R_FTC", "LFE": "R_FLE", "MFE": "R_FME", "FH": "R_FAX"}
        | {"TT": "R_TTC", "LM": "R_FAL", "MM": "R_TAM", "CAL": "R_FCC", "MH1": "R_FM1", "MH5": "R_FM5"},
        (),
        "medial",
    ),
    (
        "biobuddy_functional_ECH",
        "anat_pose_ECH.c3d",
        None,
        {"RASIS": "RASIS", "GT": "RGT", "LFE": "RLFE", "MFE": "RMFE", "LM": "RLM", "MM": "RSPH", "TT": "RTT2"},
        (),
        "medial",
    ),
    (
        "opensim_gait2354_subject01",
        "subject01_static.trc",
        None,
        {"RASIS": "R.ASIS", "SACRUM": "V.Sacral", "LFE": "R.Knee.Lat", "MFE": "R.Knee.Med", "LM": "R.Ankle.Lat"}
        | {"MM": "R.Ankle.Med", "CAL": "R.Heel", "TOE": "R.Toe.Tip", "MH1": "R.Toe.Med", "MH5": "R.Toe.Lat"},
        (),
        "medial",
    ),
]


@pytest.mark.parametrize("folder, file, units, expected, absent, protocol", SHARED, ids=[s[1] for s in SHARED])
def test_shared_trials_read_as_roles(folder, file, units, expected, absent, protocol):
    trial = _trial(folder, file, units=units)
    lmap = subject.read_labels(trial)
    found = lmap.landmarks("right")
    for role, label in expected.items():
        assert found.get(role) == label, (role, found.get(role), label)
    for role in absent:
        assert role not in found, (role, found[role])
    assert ms.protocol_of(found) == protocol
    # the left limb reads the same way (L for R) wherever the right did
    left = lmap.landmarks("left")
    for role in ("LFE", "LM"):
        assert role in left and left[role] != found[role]
    # no label is both used and ignored; every label is accounted for once
    assert not set(lmap.roles) & set(lmap.ignored)
    assert not set(lmap.unknown) & (set(lmap.roles) | set(lmap.ignored))
    assert set(lmap.roles) | set(lmap.ignored) | set(lmap.unknown) == set(trial.labels)


def test_pig_outputs_and_virtual_points_are_ignored():
    lmap = subject.read_labels(_trial("protocols", "vicon_pig_sample09", "PlugInC3D.c3d"))
    for lab in ("PELO", "PELA", "PELL", "PELP", "RFEO", "RTIO", "RFOO", "LTOL"):
        assert "Plug-in Gait segment point" in lmap.ignored[lab]
    assert "RCLA" in lmap.unknown  # a clavicle marker, not a PiG output
    lmap = subject.read_labels(_trial("protocols", "mac_fullbody_sample00", "Walk1.c3d"))
    for lab in ("VPEL", "VRHI", "VRTO", "VMID"):
        assert "virtual" in lmap.ignored[lab]
    # the reader renames the empty second copies RKNE_2, RANK_2: the copies with data are used
    assert lmap.landmarks("right")["LFE"] == "RKNE" and "second copy" in lmap.ignored["RKNE_2"]
    assert any("RKNE" in n and "appears 2 times" in n for n in lmap.notes)


def test_two_subjects_keep_the_complete_one():
    lmap = subject.read_labels(_trial("protocols", "vicon_pig_sublabels_sample04", "sub_labels.c3d"))
    assert lmap.subject == "Matt"
    assert "another subject" in lmap.ignored["RK"]
    assert any("other subjects" in n for n in lmap.notes)


def test_bts_joint_centres_and_numbered_landmarks():
    lmap = subject.read_labels(_trial("protocols", "bts_static_dynamic_sample28", "standing.C3D", units="mm"))
    assert "joint centre" in lmap.ignored["r hip"]
    assert "'r knee 1'" in lmap.ignored["r knee"] and "'r mall'" in lmap.ignored["r ankle"]
    assert lmap.landmarks("right")["FH"] == "r knee 2"
    assert lmap.landmarks("right")["THI"] == "r bar 1" and lmap.roles["r thigh"].role == "thigh"


# -- made-up variants


def test_outputs_by_name():
    labels = ["RKneeAngles", "LHipMoment", "RAnklePower", "LGroundReactionForce", "RKJC", "LHJC", "CentreOfMass"]
    labels += ["Body_CoM", "RASI"]
    lmap = subject.read_labels(labels)
    assert set(lmap.ignored) == set(labels) - {"RASI"}
    assert lmap.landmarks("right") == {"RASIS": "RASI"}


def test_duplicates_resolve_to_the_copy_with_data():
    lmap = subject.read_labels(["RKNE", "RKNE_2", "RANK"], visible={"RKNE": 0.0, "RKNE_2": 0.9, "RANK": 1.0})
    assert lmap.landmarks("right")["LFE"] == "RKNE_2"
    assert "'RKNE_2' is used (the copy with data)" in lmap.ignored["RKNE"]
    # both with data: the first copy
    lmap = subject.read_labels(["RKNE", "RKNE_2"], visible={"RKNE": 0.8, "RKNE_2": 0.81})
    assert lmap.landmarks("right")["LFE"] == "RKNE"


def test_french_sides_only_when_told_or_unambiguous():
    pairs = ["MT1D", "MT1G", "GTD", "GTG", "MT5D", "MT5G"]
    assert subject.read_labels(pairs).french
    assert subject.read_labels(pairs).landmarks("left")["GT"] == "GTG"
    assert not subject.read_labels(pairs, french=False).roles
    # a file that writes R/L sides: D and G are not sides
    lmap = subject.read_labels(["RASI", "LASI", "RKNE", "GTD", "GTG"])
    assert not lmap.french and "GTD" in lmap.unknown


def test_a_side_is_needed():
    lmap = subject.read_labels(["KNE", "ASIS", "SACR"])
    assert "no side" in lmap.ignored["KNE"] and "no side" in lmap.ignored["ASIS"]
    assert lmap.landmarks("right") == {"SACRUM": "SACR"}


# every spelling of a known label reads as the same role and side
KNOWN = [
    ("ASI", "RASIS"),
    ("IAS", "RASIS"),
    ("ASIS", "RASIS"),
    ("PSIS", "RPSIS"),
    ("KNE", "LFE"),
    ("FLE", "LFE"),
    ("LFC", "LFE"),
    ("Knee_Lat", "LFE"),
    ("LatKnee", "LFE"),
    ("KNM", "MFE"),
    ("MFC", "MFE"),
    ("Knee_Med", "MFE"),
    ("MKnee", "MFE"),
    ("ANK", "LM"),
    ("FAL", "LM"),
    ("LMA", "LM"),
    ("MALL", "LM"),
    ("MED", "MM"),
    ("TAM", "MM"),
    ("MMA", "MM"),
    ("MAnkle", "MM"),
    ("HEE", "CAL"),
    ("FCC", "CAL"),
    ("Heel", "CAL"),
    ("TOE", "TOE"),
    ("MT1", "MH1"),
    ("FM1", "MH1"),
    ("MT_1", "MH1"),
    ("MT5", "MH5"),
    ("FM5", "MH5"),
    ("GT", "GT"),
    ("GRT", "GT"),
    ("TROCH", "GT"),
    ("FTC", "GT"),
    ("THI", "THI"),
    ("TIB", "TIB"),
    ("SHA", "TIB"),
    ("KAX", "KAX"),
    ("KD1", "KD1"),
]


@settings(max_examples=300, deadline=None)
@given(
    known=st.sampled_from(KNOWN),
    right=st.booleans(),
    side_word=st.sampled_from(["R", "Right", "RT"]),
    side_last=st.booleans(),
    sep=st.sampled_from(["", " ", "_", ".", "-"]),
    case=st.sampled_from(["same", "upper", "lower"]),
    prefix=st.sampled_from(["", "Matt:", "Subject 01:"]),
)
def test_any_spelling_of_a_known_label_reads_the_same(known, right, side_word, side_last, sep, case, prefix):
    body, role = known
    word = side_word if right else {"R": "L", "Right": "Left", "RT": "LT"}[side_word]
    if side_last and not sep:
        sep = "_"  # a side glued after the name is read only for French D/G
    label = f"{body}{sep}{word}" if side_last else f"{word}{sep}{body}"
    label = {"same": label, "upper": label.upper(), "lower": label.lower()}[case]
    lmap = subject.read_labels([prefix + label])
    side = "right" if right else "left"
    if role in ("RASIS", "RPSIS"):
        role = ("R" if right else "L") + role[1:]
    assert lmap.landmarks(side) == {role: prefix + label}, (prefix + label, lmap.ignored, lmap.unknown)


@settings(max_examples=100, deadline=None)
@given(
    order=st.permutations(["RASI", "LASI", "SACR", "RTHI", "RKNE", "RTIB", "RANK", "RHEE", "RTOE", "RKneeAngles"]),
    prefix=st.sampled_from(["", "P1:"]),
)
def test_reading_does_not_depend_on_label_order(order, prefix):
    lmap = subject.read_labels([prefix + x for x in order])
    assert {r: lab.removeprefix(prefix) for r, lab in lmap.landmarks("right").items()} == {
        "RASIS": "RASI",
        "LASIS": "LASI",
        "SACRUM": "SACR",
        "THI": "RTHI",
        "LFE": "RKNE",
        "TIB": "RTIB",
        "LM": "RANK",
        "CAL": "RHEE",
        "TOE": "RTOE",
    }


# -- detection, marker-set files, gojax markers


def test_detection_gives_the_protocol_and_the_mapping():
    r = gj.detect_markerset(_trial("protocols", "vicon_pig_sample09", "PlugInC3D.c3d"), "right")
    assert r.protocol == "lateral-only" and r.name == "detected"
    assert r.roles["RKNE"] == "LFE" and r.roles["RTHI"] == "THI"
    assert "RKNE=LFE" in r.one_line() and "\n" not in r.one_line()
    assert "PELO" in r.ignored and "LKNE" in r.ignored  # an output; the other limb
    assert ms.missing_required(r) == []
    miss = subject.missing_by_model(r.landmarks)
    assert set(miss) == set(gj.JOINT_MODELS) and all(v == [] for v in miss.values())
    miss = subject.missing_by_model(set(r.landmarks) - {"THI", "TIB"}, {"thigh": 2, "shank": 1})
    # the thigh's 2 markers and the virtual hip centre make 3
    assert miss["SSS"] == ["TIB", "THI/KAX", "shank: 1 marker(s) + the virtual knee centre, 3 needed"]


def test_builtin_sets_still_win_on_their_files():
    r = gj.detect_markerset(_trial("c3dorg_ist_static_gait", "Static_Pose.c3d"), "right")
    assert r.name == "ist" and r.protocol == "medial"
    with pytest.raises(gj.MarkerSetError, match="now called 'ist'"):
        subject.get_markerset("plug-in-gait")


def test_biogesta_is_not_guessed_and_its_marker_set_file_resolves(tmp_path):
    trial = _trial("protocols", "biogesta_marche_sample30", "marche281.c3d")
    with pytest.raises(gj.MarkerSetError) as e:
        gj.detect_markerset(trial, "right")
    msg = str(e.value)
    assert "roles not found: RASIS, LASIS" in msg and "LFE" in msg
    assert "gojax markers FILE --write my_lab.toml" in msg and "--markerset my_lab.toml" in msg
    # the lab's own names (French): condyle externe/interne, tibia, talon, cuisse, grand trochanter
    p = tmp_path / "biogesta.toml"
    p.write_text(
        'name = "biogesta"\n[prefixes]\nright = "D"\nleft = "G"\n[landmarks]\n'
        'GT = "GT{side}"\nLFE = "CDE{side}"\nMFE = "CDI{side}"\nCAL = "TLN{side}"\nMH1 = "MT1{side}"\n'
        'MH5 = "MT5{side}"\n[segments]\nthigh = ["GT{side}", "CSS{side}", "CDE{side}", "CDI{side}"]\n'
        'shank = ["TB{side}"]\nfoot = ["TLN{side}", "MT1{side}", "MT5{side}"]\n'
    )
    for side, s in (("right", "D"), ("left", "G")):
        r = gj.detect_markerset(trial, side, markerset=str(p), require_landmarks=False)
        assert r.landmarks == {
            "GT": f"GT{s}",
            "LFE": f"CDE{s}",
            "MFE": f"CDI{s}",
            "CAL": f"TLN{s}",
            "MH1": f"MT1{s}",
            "MH5": f"MT5{s}",
        }
        assert r.segments["thigh"] == (f"GT{s}", f"CSS{s}", f"CDE{s}", f"CDI{s}")
        # the trial has no pelvis marker and no malleolus: calibration still says what it lacks
        assert ms.missing_required(r) == ["RASIS", "LASIS", "RPSIS/SACRUM", "LM", "MM"]


def test_gojax_markers_writes_a_set_that_reads_back(tmp_path, capsys):
    path = shared_data("protocols", "codamotion_wands_sample00", "codamotion_gaitwands_20150204.c3d")
    out = tmp_path / "coda.toml"
    assert main(["markers", str(path), "--write", str(out)]) == 0
    text = capsys.readouterr().out
    assert "protocol lateral-only" in text and "R.Knee=LFE" in text and "Marker56: no lower-limb role" in text
    m = gj.load_markerset(out)
    trial = _trial("protocols", "codamotion_wands_sample00", "codamotion_gaitwands_20150204.c3d")
    for side in ("right", "left"):
        again = gj.detect_markerset(trial, side, markerset=str(out))
        auto = gj.detect_markerset(trial, side)
        assert again.landmarks == auto.landmarks and again.protocol == "lateral-only"
        assert {k: set(v) for k, v in again.segments.items()} == {k: set(v) for k, v in auto.segments.items()}
    assert ms.markerset_from_dict(m.to_dict()).resolve("left").landmarks["LFE"] == "L.Knee"


def test_gojax_markers_on_the_french_trial_says_how(tmp_path, capsys):
    path = shared_data("protocols", "biogesta_marche_sample30", "marche281.c3d")
    out = tmp_path / "fr.toml"
    assert main(["markers", str(path), "--write", str(out)]) == 0
    cap = capsys.readouterr()
    assert "no protocol recognised" in cap.out and "fill in RASIS" in cap.out
    assert f"gojax markers {path} --write my_lab.toml" in cap.err
    m = gj.load_markerset(out)  # the written file parses; the roles it found are in it
    # French words read as roles (condyle externe/interne, talon, cuisse); no pelvis, no malleolus
    assert m.resolve("right").landmarks == {
        "MH1": "MT1D",
        "MH5": "MT5D",
        "GT": "GTD",
        "CAL": "TLND",
        "MFE": "CDID",
        "LFE": "CDED",
        "THI": "CSSD",
    }
    assert '# RASIS = ""' in out.read_text() and '# LM = ""' in out.read_text()


def test_french_anatomical_labels():
    """A made-up French lower-limb set: EIAS/EIPS (epines iliaques), condyles externe/interne,
    malleoles externe/interne, talon, with the side last (D/G) or first."""
    labels = ["EIASD", "EIASG", "EIPSD", "EIPSG", "CDED", "CDID", "MALED", "MALID", "TLND", "MT1D", "MT5D"]
    labels += ["G_CDE", "G_CDI", "G_MALE", "G_MALI", "G_TLN"]
    lmap = subject.read_labels(labels)
    right = lmap.landmarks("right")
    assert right == {
        "RASIS": "EIASD",
        "LASIS": "EIASG",
        "RPSIS": "EIPSD",
        "LPSIS": "EIPSG",
        "LFE": "CDED",
        "MFE": "CDID",
        "LM": "MALED",
        "MM": "MALID",
        "CAL": "TLND",
        "MH1": "MT1D",
        "MH5": "MT5D",
    }
    left = lmap.landmarks("left")
    assert {left[r] for r in ("LFE", "MFE", "LM", "MM", "CAL")} == {"G_CDE", "G_CDI", "G_MALE", "G_MALI", "G_TLN"}
    assert left["LM"] == "G_MALE" and left["MM"] == "G_MALI"
