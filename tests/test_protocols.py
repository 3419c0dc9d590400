"""Other labs' files end to end: every protocol folder of ``../shared/data/protocols/`` solved with
``gojax solve`` out of the box (no marker set, no measurements, no units given).

Acceptance (issue 13), checked on each run's ``summary.json``: every frame with enough markers
converged (the only unconverged frames are those where a segment has fewer than 3 visible
markers: the subject out of view, a marker lost), max |Phi| <= 1e-10, marker RMS under 20 mm,
and at least the frames that were solved when these tests were written (a regression to
"too few markers everywhere" fails).

Issue 14, no false alarm: the fit check (:func:`gojax.check_fit`) flags no frame of these
undamaged trials unless the frame's angles leave the path of the frames around it by more than
5 degrees (the issue's own criterion for a wrong frame), which only a glitch in the file's markers
does (BTS ``dynamic.C3D`` frame 41: the sacrum's first sample as it comes into view, 60 mm
closer to the ASIS than in the other frames; its angles 11 deg off the next frames' path).

The default suite runs one cheap model (SSS) per folder; ``-m slow`` runs all seven joint models on
every folder. The French protocol (Biogesta) has no pelvis and no malleolus markers: it gets the
message that says so.
"""

import json

import numpy as np
import pytest

from conftest import shared_data
from gojax import JOINT_MODELS, MarkerSetError, load_trial
from gojax.cli._main import main
from gojax.cli._outcome import EXIT_OK, EXIT_PARTIAL
from gojax.solver import IMPLAUSIBLE, SUCCESS

# folder, static file (None: "-"), trial file, frames converged at least (SSS, measured: minus ~5 %)
PROTOCOLS = [
    ("vicon_pig_sample09", None, "PlugInC3D.c3d", 160),
    ("vicon_pig_sublabels_sample04", None, "sub_labels.c3d", 210),
    ("vicon_pig_analysis_sample23", None, "Vicon_analysis.c3d", 355),
    ("pig_lowerbody_sample14", None, "sample14.c3d", 100),
    ("helen_hayes_mac_sample06", None, "newwalk.c3d", 120),
    ("helen_hayes_evart_sample11", None, "evart.c3d", 190),
    ("mac_fullbody_sample00", None, "Walk1.c3d", 143),
    ("bts_static_dynamic_sample28", "standing.C3D", "dynamic.C3D", 125),
    ("codamotion_wands_sample00", None, "codamotion_gaitwands_20150204.c3d", 1130),
]
IDS = [p[0] for p in PROTOCOLS]


def _solve(folder, static, trial, models, out, capsys):
    """``gojax solve`` in-process; the exit status and the summaries per model."""
    st = "-" if static is None else str(shared_data("protocols", folder, static))
    tr = str(shared_data("protocols", folder, trial))
    # the right limb, whose frames the expectations count (the command's default, both limbs, also
    # loses the frames where the left leg is out of view)
    argv = ["solve", st, tr, "--model", ",".join(models), "--side", "right", "--out", str(out), "--no-plot", "--quiet"]
    rc = main(argv)
    cap = capsys.readouterr()
    summaries = {}
    for m in models:
        p = (out / m if len(models) > 1 else out) / "summary.json"
        assert p.exists(), f"{folder} {m}: no summary.json\n{cap.err[-3000:]}"
        summaries[m] = json.loads(p.read_text())
    return rc, summaries, cap


def _accept(folder, model, s, min_frames):
    too_few = (s["outcomes"].get("too_few_markers") or {}).get("count", 0)
    what = f"{folder} {model}"
    assert s["frames_not_converged"] == too_few, f"{what}: frames with enough markers not converged: {s['outcomes']}"
    assert s["converged_frames"] >= min_frames, f"{what}: only {s['converged_frames']} frames solved"
    assert s["max_constraint_residual"] <= 1e-10, what
    assert s["marker_rms_mm"] < 20.0, what


def _expected_exit(summaries) -> int:
    """0 when every run solved every frame between its first and last frame with enough markers
    (frames before and after: the subject out of view) with a plausible fit; 3 when a gap inside
    left frames unsolved or a frame is flagged implausible."""
    inside = [
        s["frames_not_converged"] - s["frames_outside_view"]["leading"] - s["frames_outside_view"]["trailing"]
        for s in summaries.values()
    ]
    flagged = [s["implausible_frames"] for s in summaries.values()]
    return EXIT_PARTIAL if any(n > 0 for n in inside + flagged) else EXIT_OK


def _path_departure_deg(angles, usable, f, half=4):
    """How far (deg, the largest over the 9 angles) frame ``f``'s angles ``[F, 9]`` are from the
    quadratic in time through the usable frames within ``half`` frames of it (``f`` left out)."""
    near = [g for g in range(f - half, f + half + 1) if g != f and 0 <= g < len(angles) and usable[g]]
    if len(near) < 3:
        return np.inf
    t = np.asarray(near, float) - f
    coef = np.polynomial.polynomial.polyfit(t, angles[near], 2)  # [3, 9]
    return float(np.max(np.abs(angles[f] - coef[0])))


def _assert_no_false_alarm(folder, model, s, out):
    """Issue 14 on an undamaged trial: every frame the fit check flags is one whose angles leave
    the path of the frames around it by more than 5 deg (a glitch of the file's markers, which the
    check must flag); none on a smooth path. Few such frames (a glitch is a frame, not a trial)."""
    what = f"{folder} {model}"
    fc = s["fit_check"]
    assert not fc["trial_implausible"], f"{what}: {fc['warning']}"
    assert "pelvis" not in fc["unchecked_segments"], what  # 3 measured markers in every protocol: checked
    res = np.genfromtxt(out / "frames.csv", delimiter=",", skip_header=1, usecols=1).astype(int)
    angles = np.genfromtxt(out / "angles.csv", delimiter=",", skip_header=1)[:, 1:]
    flagged = np.flatnonzero(res == IMPLAUSIBLE)
    assert flagged.size == s["implausible_frames"] <= 2, f"{what}: {fc['warning']}"
    usable = res == SUCCESS
    for f in flagged:
        dep = _path_departure_deg(angles, usable, f)
        assert dep > 5.0, f"{what}: frame {f} flagged on a smooth path ({dep:.1f} deg): {fc['warning']}"


def _row(folder, model, s):
    return (
        f"{folder:30} {model:4} {s['converged_frames']:5d}/{s['frames']:<5d} "
        f"{s['max_constraint_residual']:.1e} {s['marker_rms_mm']:6.2f} mm"
    )


@pytest.mark.parametrize("folder,static,trial,min_frames", PROTOCOLS, ids=IDS)
def test_protocol_solves_out_of_the_box(folder, static, trial, min_frames, tmp_path, capsys):
    rc, summaries, cap = _solve(folder, static, trial, ["SSS"], tmp_path, capsys)
    assert rc == _expected_exit(summaries), cap.err[-3000:]
    _accept(folder, "SSS", summaries["SSS"], min_frames)
    _assert_no_false_alarm(folder, "SSS", summaries["SSS"], tmp_path)
    with capsys.disabled():
        print("\n" + _row(folder, "SSS", summaries["SSS"]))


@pytest.mark.slow
@pytest.mark.parametrize("folder,static,trial,min_frames", PROTOCOLS, ids=IDS)
def test_protocol_all_seven_models(folder, static, trial, min_frames, tmp_path, capsys):
    models = list(JOINT_MODELS)
    rc, summaries, cap = _solve(folder, static, trial, models, tmp_path, capsys)
    assert rc == _expected_exit(summaries), cap.err[-3000:]
    rows = []
    for m in models:
        rows.append(_row(folder, m, summaries[m]))
    with capsys.disabled():
        print("\n" + "\n".join(rows))
    for m in models:
        _accept(folder, m, summaries[m], min_frames)
        _assert_no_false_alarm(folder, m, summaries[m], tmp_path / m)


def test_french_protocol_says_what_it_lacks(tmp_path, capsys):
    """Biogesta's French labels read as roles (CDE/CDI condyles, TLN heel, CSS thigh, TB tibia, MT1/MT5,
    GT), but the file has no pelvis marker (nothing between the trochanters and the trunk but hands
    and wrists) and no malleolus (the lowest shank marker, TB, is ~0.25 m above the floor): the
    message names the pelvis and the ankle as what no marker set can supply."""
    path = shared_data("protocols", "biogesta_marche_sample30", "marche281.c3d")
    tr = load_trial(path)
    z = np.nanmedian(tr.markers[:, :, 2], axis=0)  # Z up, m
    height = dict(zip(tr.labels, z))
    assert min(height["TBD"], height["TBG"]) > 0.2  # not malleoli (~0.07-0.09 m)
    # at the pelvis's height (ASIS ~0.9-1.0 m) only the trochanters, the hands and the wrists
    assert {lab for lab, h in height.items() if 0.85 < h < 1.05} <= {"GTD", "GTG", "MND", "MNG", "PGTD", "PGTG"}
    from gojax.subject import detect_markerset

    with pytest.raises(MarkerSetError) as e:
        detect_markerset(tr, "right")
    msg = str(e.value)
    for part in ("CDED=LFE", "CDID=MFE", "TLND=CAL", "the pelvis and the hip centre", "the ankle centre"):
        assert part in msg, part
    rc = main(["solve", "-", str(path), "--out", str(tmp_path), "--no-plot", "--quiet"])
    err = capsys.readouterr().err
    assert rc != EXIT_OK and "no lower-limb model can be built" in err


def test_header_frame_layout_where_ezc3d_misreads():
    """Motion Analysis EVaRT writes 17 analog samples per frame with ANALOG:RATE 1000 at 60 Hz (ezc3d
    lays frames out with 16), BTS 6 analog words with ANALOG:USED 0: read with ezc3d's layout, every
    frame after the first is shifted and the markers scramble. The points are read with the header's
    layout: the pelvis stays rigid (inter-ASIS distance steady), as it is not in ezc3d's reading."""
    import ezc3d

    for folder, name, a, b in (
        ("helen_hayes_evart_sample11", "evart.c3d", "RASI", "LASI"),
        ("bts_static_dynamic_sample28", "dynamic.C3D", "r asis", "l asis"),
    ):
        path = shared_data("protocols", folder, name)
        with pytest.warns(UserWarning, match="read with the header's frame layout"):
            tr = load_trial(path)
        d = np.linalg.norm(tr.select([a])[:, 0] - tr.select([b])[:, 0], axis=-1)
        assert 0.18 < np.nanmedian(d) < 0.32 and np.nanstd(d) < 0.01, (name, np.nanmedian(d), np.nanstd(d))
        c = ezc3d.c3d(str(path))
        labels = [s.strip() for s in c["parameters"]["POINT"]["LABELS"]["value"]]
        p = np.asarray(c["data"]["points"])[:3]
        ez = np.linalg.norm(p[:, labels.index(a)] - p[:, labels.index(b)], axis=0)
        ez = ez[np.isfinite(ez) & (ez > 0)]
        assert np.std(ez) > 0.1e3  # mm: ezc3d's reading is not a rigid pelvis
        # the first frame is where both readings agree
        first = int(np.argmax(np.isfinite(d)))
        if first == 0:
            np.testing.assert_allclose(tr.select([a])[0, 0], p[:, labels.index(a), 0] * 1e-3, atol=1e-9)


def test_dec_floats_against_ezc3d():
    """DEC (VAX F) floats as the header of a DEC file stores its scale and frame rate: the same
    values as ezc3d's POINT:SCALE and POINT:RATE."""
    import ezc3d

    from gojax.data._c3d_layout import _dec_floats

    path = shared_data("protocols", "helen_hayes_evart_sample11", "evart.c3d")
    raw = path.read_bytes()
    c = ezc3d.c3d(str(path))
    assert raw[(raw[0] - 1) * 512 + 3] == 85  # a DEC file
    np.testing.assert_allclose(_dec_floats(raw[12:16]), c["parameters"]["POINT"]["SCALE"]["value"], rtol=1e-7)
    np.testing.assert_allclose(_dec_floats(raw[20:24]), c["parameters"]["POINT"]["RATE"]["value"], rtol=1e-7)


def test_missing_units_inferred_from_body_size():
    from gojax.data._units import infer_length_units

    rng = np.random.default_rng(0)
    body = rng.uniform(0.0, 1.0, size=(20, 12, 3)) * [0.4, 0.3, 0.95]  # a lower body in a frame, m
    for units, scale in (("mm", 1e3), ("cm", 1e2), ("m", 1.0)):
        with pytest.warns(UserWarning, match=f"read as {units}"):
            assert infer_length_units(body * scale) == units
    assert infer_length_units(body[:, :1] * 1e3) is None  # one marker: no size
    assert infer_length_units(body * 10e3) is None  # 10 m in mm, 100 m in cm: no body
    with pytest.warns(UserWarning, match="POINT:UNITS missing"):
        tr = load_trial(shared_data("protocols", "bts_static_dynamic_sample28", "standing.C3D"))
    asis = np.nanmedian(tr.select(["r asis"])[:, 0, 1])  # Y up
    assert 0.8 < asis < 1.1  # the ASIS's height, m: millimetres read as such


def test_lateral_only_plug_in_gait_both_limbs_parallel_mechanisms(tmp_path, capsys):
    """The default command (both limbs, PPS) on a lateral-only Plug-in Gait trial with default
    measurements, where the fast method's Gauss-Newton steps do not converge on a third of the
    frames (large marker residuals, large multipliers): every frame with markers is solved
    (exit 0; at b2e02a5, frame 184 was not, even after the fallback methods), and no re-solved
    frame sits on another assembly of the mechanisms than its neighbours. At 60 Hz a frame's
    marker RMS follows its neighbours' (by at most 0.4 mm on this trial); a frame on another
    assembly jumped 5 mm above both (frames 181-183 at b2e02a5, re-solved from their own start)."""
    tr = str(shared_data("protocols", "vicon_pig_sublabels_sample04", "sub_labels.c3d"))
    rc = main(["solve", "-", tr, "--model", "PPS", "--out", str(tmp_path), "--no-plot", "--quiet"])
    err = capsys.readouterr().err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert rc == EXIT_OK, err[-3000:]
    assert s["converged_frames"] == 219 and s["max_constraint_residual"] <= 1e-10, s["outcomes"]
    rms = np.genfromtxt(tmp_path / "frames.csv", delimiter=",", skip_header=1, usecols=4)
    above = rms[1:-1] - np.maximum(rms[:-2], rms[2:])  # NaN where a neighbour is unsolved
    assert np.nanmax(above) <= 1.5, (np.nanargmax(above) + 1, np.nanmax(above))
