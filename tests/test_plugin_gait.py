"""Plug-in Gait joint centres, subject measurement readers, and the comparison with Vicon's own angles."""

from __future__ import annotations

import numpy as np
import pytest

import gojax as gj
from conftest import shared_data
from gojax.data import SubjectMeasurements, read_measurements, read_processing
from gojax.data._measurements import asis_trochanter_regression
from gojax.study._vendor import compare_vendor_angles, read_vendor_angles
from gojax.subject import calibrate_static, load_standard
from gojax.subject._plugin_gait import chord_centre, davis_hip_centres, kad_knee_marker, register_points

PIG09 = ("protocols", "vicon_pig_sample09")


# -- the construction against closed-form and published cases


def test_chord_closed_form():
    # K at the origin, H straight above at distance L, thigh marker T lateral (+x): J is on the
    # Thales circle of KH, |J - K| = d, on the side away from T: J = (-d sqrt(1 - d^2/L^2), d^2/L, 0)
    L, d = 0.40, 0.0575
    J = chord_centre(np.zeros(3), np.array([0.0, L, 0.0]), np.array([0.05, 0.2, 0.0]), d)
    np.testing.assert_allclose(J, [-d * np.sqrt(1 - d**2 / L**2), d**2 / L, 0.0], atol=1e-12)
    # the right angle and the distance hold for any configuration
    rng = np.random.default_rng(0)
    K, H, T = rng.normal(size=(3, 20, 3))
    J = chord_centre(K, H, T, 0.3)
    np.testing.assert_allclose(np.linalg.norm(J - K, axis=-1), 0.3, atol=1e-12)
    np.testing.assert_allclose(np.sum((H - J) * (K - J), -1), 0.0, atol=1e-12)


def test_chord_matches_pycgm_published_example():
    # pyCGM's findJointC docstring (cadop/pyCGM, pyCGM.py): THI, HJC, KNE, delta 59.5 mm
    a = np.array([468.14532471, 325.09780884, 673.12591553])
    b = np.array([355.90861996, 365.38260964, 940.6974861])
    c = np.array([452.35180664, 329.0609436, 524.77893066])
    J = chord_centre(c, b, a, 59.5)
    np.testing.assert_allclose(J, [396.25286248, 347.91367254, 518.63620527], atol=1e-6)


def test_davis_hip_centre_matches_pycgm_published_example():
    # pyCGM's hipJointCenter docstring: MeanLegLength 940, ASIS-trochanter 72.512, inter-ASIS
    # 215.909 mm, marker radius 7 mm; pelvis origin and axis points (x anterior, y left, z up)
    o = np.array([251.60830688, 391.74131775, 1032.89349365])
    ax = {
        "x": np.array([251.74063624, 392.72694721, 1032.78850073]) - o,
        "y": np.array([250.61711554, 391.87232862, 1032.8741063]) - o,
        "z": np.array([251.60295336, 391.84795134, 1033.88777762]) - o,
    }
    lm = {
        "RASIS": 1e-3 * (o - 100 * ax["y"]),
        "LASIS": 1e-3 * (o + 100 * ax["y"]),
        "SACRUM": 1e-3 * (o - 150 * ax["x"]),
    }
    lm = {k: v[None] for k, v in lm.items()}
    right, left = davis_hip_centres(lm, (0.940, 0.940), (0.072512, 0.072512), 0.215908996582031, 0.007)
    np.testing.assert_allclose(1e3 * right[0], [308.38050352, 322.80342433, 937.98979092], atol=2e-3)
    np.testing.assert_allclose(1e3 * left[0], [182.57097799, 339.43231799, 935.52900136], atol=2e-3)


def test_davis_hip_centre_hand_computed():
    # ISB pelvis aligned with the lab (x anterior, y up, z right), origin 0; mm:
    # C = 0.115 * 900 - 15.3 = 88.2; X = -(70 + 7) cos 0.314 + 88.2 cos 0.5 sin 0.314
    lm = {"RASIS": np.array([[0, 0, 0.115]]), "LASIS": np.array([[0, 0, -0.115]]), "SACRUM": np.array([[-0.15, 0, 0]])}
    right, left = davis_hip_centres(lm, (0.9, 0.9), (0.070, 0.070), 0.230, 0.007)
    C = 88.2
    x = -77 * np.cos(0.314) + C * np.cos(0.5) * np.sin(0.314)
    y = -77 * np.sin(0.314) - C * np.cos(0.5) * np.cos(0.314)
    z = 115 - C * np.sin(0.5)
    np.testing.assert_allclose(1e3 * right[0], [x, y, z], atol=1e-3)
    np.testing.assert_allclose(1e3 * left[0], [x, y, -z], atol=1e-3)
    # by hand: x = -77 * 0.95110 + 88.2 * 0.87758 * 0.30887, y = -77 * 0.30887 - 88.2 * 0.87758 * 0.95110,
    # z = 115 - 88.2 * 0.47943
    np.testing.assert_allclose(1e3 * right[0], [-49.33, -97.40, 72.71], atol=0.01)
    assert asis_trochanter_regression(0.9) == pytest.approx(1e-3 * (0.1288 * 900 - 48.56))


def test_kad_knee_marker():
    # three orthogonal arms of length a from the vertex (the origin): tips on the axes; the device
    # axis is KAX's arm, and the knee point lies beyond the vertex by the skin distance
    a = 0.1
    kax, kd1, kd2 = a * np.array([1.0, 0, 0]), a * np.array([0, 1.0, 0]), a * np.array([0, 0, 1.0])
    towards = np.array([-1.0, -1.0, -1.0])  # the limb: on the vertex side of the tips' triangle
    p = kad_knee_marker(kax[None], kd1[None], kd2[None], towards[None], 0.009)
    np.testing.assert_allclose(p[0], [-0.009, 0, 0], atol=1e-12)  # vertex + unit(vertex - KAX) * skin


def test_register_points_recovers_a_rigid_motion():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(4, 3))
    pt = rng.normal(size=(2, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    t = rng.normal(size=3)
    moved = (src @ R.T + t)[None].repeat(3, 0)
    moved[1, 0] = np.nan  # 3 visible points still place it
    moved[2, :2] = np.nan  # 2 do not
    out = register_points(src, pt, moved)
    np.testing.assert_allclose(out[0], pt @ R.T + t, atol=1e-12)
    np.testing.assert_allclose(out[1], pt @ R.T + t, atol=1e-12)
    assert np.isnan(out[2]).all()


# -- measurement readers


def test_mp_reader_on_the_shared_file():
    m = read_measurements(shared_data(*PIG09, "42798.mp"))
    assert m.leg_length == {"right": pytest.approx(1.040), "left": pytest.approx(1.040)}
    assert m.knee_width == {"right": pytest.approx(0.101), "left": pytest.approx(0.097)}
    assert m.ankle_width == {"right": pytest.approx(0.072), "left": pytest.approx(0.071)}
    assert m.asis_trochanter["right"] == pytest.approx(0.075)
    assert m.inter_asis == pytest.approx(0.230)
    assert m.tibial_torsion["right"] == pytest.approx(-26.0)  # degrees, not scaled
    assert m.marker_diameter is None


def test_mp_and_vsk_written_here(tmp_path):
    mp = tmp_path / "s.mp"
    mp.write_text(
        "$LeftLegLength = 880\n$RightLegLength = 890 \n$RKneeWidth = 99.5\n$MarkerDiameter = 14\n$Other = 3\n"
    )
    m = read_measurements(mp)
    assert m.leg_length == {"right": pytest.approx(0.890), "left": pytest.approx(0.880)}
    assert m.knee_width["right"] == pytest.approx(0.0995) and m.knee_width["left"] is None
    assert m.marker_diameter == pytest.approx(0.014)
    vsk = tmp_path / "s.vsk"
    vsk.write_text(
        '<?xml version="1.0"?><KinematicModel><Parameters>'
        '<Parameter NAME="RightAnkleWidth" VALUE="70"/><Parameter NAME="MeanLegLength" VALUE="910"/>'
        '<Parameter NAME="InterAsisDistance" VALUE="240" PRIOR="0"/></Parameters></KinematicModel>'
    )
    v = read_measurements(vsk)
    assert v.ankle_width["right"] == pytest.approx(0.070)
    assert v.leg_length == {"right": pytest.approx(0.910), "left": pytest.approx(0.910)}
    merged = m.merged(v)  # m's values win, v fills the rest
    assert merged.leg_length["right"] == pytest.approx(0.890) and merged.ankle_width["right"] == pytest.approx(0.07)
    with pytest.raises(gj.InputError, match=r"\.mp or \.vsk"):
        read_measurements(tmp_path / "s.mp").merged(read_measurements(_touch(tmp_path / "x.txt")))


def _touch(p):
    p.write_text("")
    return p


def test_processing_group_written_here(tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ["A"]
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c.add_parameter("PROCESSING", "RLegLength", [905.0])
    c.add_parameter("PROCESSING", "LKneeWidth", [98.0])
    c.add_parameter("PROCESSING", "InterAsisDistance", [235.0])
    c.add_parameter("PROCESSING", "MarkerDiameter", [16.0])
    pts = np.zeros((4, 1, 5))
    pts[3] = 1
    c["data"]["points"] = pts
    path = tmp_path / "p.c3d"
    c.write(str(path))
    m = read_processing(path)
    assert m.leg_length["right"] == pytest.approx(0.905) and m.leg_length["left"] is None
    assert m.knee_width["left"] == pytest.approx(0.098)
    assert m.inter_asis == pytest.approx(0.235) and m.marker_diameter == pytest.approx(0.016)
    assert m.sources["inter_asis"] == "C3D PROCESSING group"


def test_defaults_are_stated():
    values, notes = SubjectMeasurements().complete("right", leg_length_estimate=0.9, inter_asis_estimate=0.25)
    assert values["knee_width"] == pytest.approx(0.100) and values["ankle_width"] == pytest.approx(0.070)
    assert values["asis_trochanter"] == pytest.approx(asis_trochanter_regression(0.9))
    assert values["marker_diameter"] == pytest.approx(0.014) and values["inter_asis"] == pytest.approx(0.25)
    assert len(notes) == 1 and "--knee-width" in notes[0] and "--leg-length" in notes[0]
    given = SubjectMeasurements.from_values(
        {"RLegLength": 900, "RKneeWidth": 100, "RAnkleWidth": 70, "MarkerDiameter": 14}
    )
    assert given.complete("right")[1] == []  # nothing to ask for


# -- vicon_pig_sample09 end to end: gojax SSS against Vicon's Plug-in Gait angles in the same file


@pytest.fixture(scope="module")
def sample09():
    path = shared_data(*PIG09, "PlugInC3D.c3d")
    trial, _, _ = load_standard(path)
    meas = read_measurements(shared_data(*PIG09, "42798.mp")).merged(read_processing(path))
    cal = calibrate_static(trial, "SSS", "right", labels=trial.labels, measurements=meas)
    tr = cal.prepare(trial)
    sol = gj.solve(cal.model, tr)
    kin = gj.joint_kinematics(cal.model, sol.q)
    return cal, sol, compare_vendor_angles(kin.angles, read_vendor_angles(path, "right"))


def test_sample09_solves_with_virtual_landmarks(sample09):
    cal, sol, _ = sample09
    assert cal.plugin_gait is not None and cal.hip_centre_method == "davis"
    assert set(cal.plugin_gait["virtual_landmarks"]) == {"MFE", "MM"}
    assert cal.plugin_gait["knee_wand"] == "RTHI" and cal.plugin_gait["ankle_wand"] == "RTIB"
    res = np.asarray(sol.result)
    enough = res != 3  # frames where every segment has 3 markers (the walk leaves the volume)
    assert enough.sum() > 150 and np.all(res[enough] == 0)
    assert np.nanmax(np.asarray(sol.constraint_residual)[enough]) <= 1e-10
    assert 1e3 * np.sqrt(np.nanmean(np.asarray(sol.marker_residual)[enough] ** 2)) < 20


def test_sample09_flexion_matches_vicon_plug_in_gait(sample09):
    _, _, stats = sample09
    for joint in ("hip", "knee", "ankle"):
        s = stats[f"{joint}_FE"]
        assert s["frames"] > 150
        assert s["r"] >= 0.95, (joint, s)
        assert s["rms_after_offset_deg"] <= 5.0, (joint, s)
    # abduction and rotation: reported; the hip's follow PiG closely, the knee's offset is the tibial torsion
    assert stats["hip_AA"]["r"] > 0.9 and stats["hip_IER"]["r"] > 0.9
