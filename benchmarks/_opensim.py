"""The OpenSim half of ``bench_opensim.py``: OpenSim 4.6 inverse kinematics on OpenSim's subject01
walk, timed as the whole ``InverseKinematicsTool`` and as the raw ``InverseKinematicsSolver``
loop (see that script's docstring and the "bench_opensim.py" section of ``benchmarks/README.md``).

``opensim`` is imported only by :func:`import_opensim` (it is optional); the names of subject01's
files in ``../shared/data`` and the time tolerance that picks frames are shared with the gojax half.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

import _harness as h

DATA = h.ROOT / ".." / "shared" / "data" / "opensim_gait2354_subject01"
STATIC, WALK, MODEL, SETUP, REF_MOT = (
    "subject01_static.trc",
    "subject01_walk1.trc",
    "subject01_simbody.osim",
    "subject01_Setup_IK.xml",
    "subject01_walk1_ik.mot",
)
TIME_TOL = 1e-6  # s; TRC times are printed with 3 decimals, frames are 1/60 s apart


def rms_mm(sq_m2):
    """Pooled RMS (mm) of squared marker errors in m^2 (NaN ignored)."""
    sq = np.asarray(sq_m2, dtype=float)
    return float(1e3 * np.sqrt(np.nanmean(sq))) if np.any(np.isfinite(sq)) else float("nan")


def _read_mot(path: Path) -> dict:
    lines = path.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    header = lines[k + 1].split()
    data = np.array([[float(x) for x in line.split()] for line in lines[k + 2 :] if line.strip()])
    return {name: data[:, i] for i, name in enumerate(header)}


def import_opensim():
    """``opensim`` or None (with the reason)."""
    try:
        import opensim as osim  # noqa: PLC0415
    except Exception as e:  # noqa: BLE001  (ImportError, or a broken native library)
        return None, f"{type(e).__name__}: {e}"
    osim.Logger.removeFileSink()  # else OpenSim writes opensim.log into the current folder
    return osim, None


def parse_setup(data: Path) -> dict:
    """Time range, accuracy and applied tasks of Setup_IK.xml (for the report)."""
    tool = ET.parse(data / SETUP).getroot().find("InverseKinematicsTool")
    t0, t1 = (float(x) for x in tool.findtext("time_range").split())
    tasks = {"markers": [], "coordinates": []}
    for t in tool.iter():
        if t.tag in ("IKMarkerTask", "IKCoordinateTask") and (t.findtext("apply") or "true").strip() == "true":
            tasks["markers" if t.tag == "IKMarkerTask" else "coordinates"].append(
                {"name": t.get("name"), "weight": float(t.findtext("weight") or 1.0)}
            )
    return {
        "time_range": [t0, t1],
        "tasks": tasks,
        "accuracy": float(tool.findtext("accuracy")),
        "constraint_weight": tool.findtext("constraint_weight"),
    }


def setup_copy(data: Path, tmp: Path) -> Path:
    """A copy of Setup_IK.xml in ``tmp`` with absolute model/marker paths and outputs in ``tmp``."""
    tree = ET.parse(data / SETUP)
    tool = tree.getroot().find("InverseKinematicsTool")

    def put(tag, value):
        el = tool.find(tag)
        if el is None:
            el = ET.SubElement(tool, tag)
        el.text = str(value)

    put("model_file", (data / tool.findtext("model_file").strip()).resolve())
    put("marker_file", (data / tool.findtext("marker_file").strip()).resolve())
    put("results_directory", tmp)
    put("output_motion_file", tmp / "ik.mot")
    coord = (tool.findtext("coordinate_file") or "").strip()
    if coord and coord.lower() != "unassigned":
        put("coordinate_file", (data / coord).resolve())
    path = tmp / "setup_ik.xml"
    tree.write(path)
    return path


@contextlib.contextmanager
def quiet_stdout(enabled: bool = True):
    """Send the process's C-level stdout to /dev/null (OpenSim prints a model summary on every
    ``InverseKinematicsTool.run()``, outside its logger)."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def run_opensim_tool(osim, setup: Path, out: Path, repeats: int, busy_retries: int) -> dict:
    """Time ``InverseKinematicsTool(setup).run()`` (construction from XML, model and TRC loading,
    solving, writing the .mot and the marker-error .sto)."""

    def call():
        if not osim.InverseKinematicsTool(str(setup)).run():
            raise RuntimeError("InverseKinematicsTool.run() returned False")

    t = h.time_call(call, warmup=0, repeats=repeats, busy_retries=busy_retries)
    errors = next(out.glob("*_ik_marker_errors.sto"), None)
    return {
        "first_s": t.seconds[0],
        "best_s": t.min,
        "all_s": t.seconds,
        "other_cpu_fraction": t.other_cpu,
        "disturbed": t.disturbed,
        "errors_file": _read_mot(errors) if errors else {},
        "motion": _read_mot(out / "ik.mot"),
    }


def run_opensim_solver(osim, setup: Path, repeats: int, busy_retries: int) -> dict:
    """Time the raw solver loop (``assemble`` at the first frame, then ``track`` per frame) with the
    tool's own references; best of ``repeats`` whole loops (a fresh solver and state each).
    Marker errors are computed after each frame, outside the timed calls."""
    tool = osim.InverseKinematicsTool(str(setup))
    t0 = time.perf_counter()
    model = osim.Model(tool.get_model_file())
    state0 = model.initSystem()
    mref, crefs = osim.MarkersReference(), osim.SimTKArrayCoordinateReference()
    tool.setModel(model)
    tool.populateReferences(mref, crefs)  # the tool's marker weights, units and coordinate tasks
    setup_s = time.perf_counter() - t0
    times = np.asarray(mref.getMarkerTable().getIndependentColumn(), dtype=float)
    sel = np.flatnonzero((times >= tool.getStartTime() - TIME_TOL) & (times <= tool.getEndTime() + TIME_TOL))

    def loop():
        state = osim.State(state0)
        solver = osim.InverseKinematicsSolver(model, mref, crefs, tool.get_constraint_weight())
        solver.setAccuracy(tool.get_accuracy())
        state.setTime(float(times[sel[0]]))
        a = time.perf_counter()
        solver.assemble(state)
        assemble_s = time.perf_counter() - a
        track_s, sq, q = 0.0, [], []
        names = [solver.getMarkerNameForIndex(j) for j in range(solver.getNumMarkersInUse())]
        for k, i in enumerate(sel):
            if k:
                state.setTime(float(times[i]))
                a = time.perf_counter()
                solver.track(state)
                track_s += time.perf_counter() - a
            e = osim.SimTKArrayDouble()
            solver.computeCurrentSquaredMarkerErrors(e)
            sq.append([e.getElt(j) for j in range(e.size())])
            q.append([state.getQ().get(j) for j in range(state.getNQ())])
        return {
            "assemble_s": assemble_s,
            "track_s": track_s,
            "loop_s": assemble_s + track_s,
            "names": names,
            "sq": np.asarray(sq),
            "q": np.asarray(q),
        }

    # the busy check watches the whole call; the time reported is assemble + track only
    t = h.time_call(loop, warmup=0, repeats=repeats, busy_retries=busy_retries, seconds_of=lambda r: r["loop_s"])
    best = t.result
    return {
        "setup_s": setup_s,
        "frames": int(sel.size),
        "frame_times": times[sel],
        "first_s": t.seconds[0],
        "best_s": best["loop_s"],
        "assemble_s": best["assemble_s"],
        "track_s": best["track_s"],
        "all_s": t.seconds,
        "other_cpu_fraction": t.other_cpu,
        "disturbed": t.disturbed,
        "marker_names": best["names"],
        "sq": best["sq"],
        "nq": int(state0.getNQ()),
        "n_coordinate_tasks": int(crefs.size()),
        "n_constraints": int(model.getConstraintSet().getSize()),
        "coordinates": [model.getCoordinateSet().get(j).getName() for j in range(model.getNumCoordinates())],
    }


def opensim_half(osim, data: Path, repeats: int, busy_retries: int, log_level: str) -> dict:
    """Both OpenSim timings, marker errors, and a check against the shipped IK result."""
    osim.Logger.setLevelString(log_level)
    with tempfile.TemporaryDirectory(prefix="gojax_bench_opensim_") as tmp, quiet_stdout(log_level != "info"):
        tmp = Path(tmp)
        setup = setup_copy(data, tmp)
        # the solver loop first: it also absorbs one-off costs (library loading) from neither timing
        sol = run_opensim_solver(osim, setup, repeats, busy_retries)
        tool = run_opensim_tool(osim, setup, tmp, repeats, busy_retries)
    n = sol["frames"]
    sq = sol["sq"]
    err = tool.pop("errors_file")
    motion = tool.pop("motion")
    ref = _read_mot(data / REF_MOT) if (data / REF_MOT).exists() else None
    ref_diff = None
    if ref is not None and len(ref["time"]) == len(motion["time"]):
        cols = [c for c in motion if c != "time" and c in ref]
        ref_diff = float(max(np.max(np.abs(motion[c] - ref[c])) for c in cols))
    return {
        "info": parse_setup(data),
        "frames": n,
        "frame_times": sol["frame_times"],
        "markers": sol["marker_names"],
        "n_markers": len(sol["marker_names"]),
        "nq": sol["nq"],
        "n_coordinate_tasks": sol["n_coordinate_tasks"],
        "n_constraints": sol["n_constraints"],
        "tool": {
            **tool,
            "ms_per_frame": 1e3 * tool["best_s"] / n,
            "frames": int(len(motion["time"])),
            "marker_rms_mm_from_sto": (
                float(1e3 * np.sqrt(np.mean(err["marker_error_RMS"] ** 2))) if "marker_error_RMS" in err else None
            ),
            "marker_max_mm_from_sto": (
                float(1e3 * np.max(err["marker_error_max"])) if "marker_error_max" in err else None
            ),
            "max_abs_diff_vs_shipped_ik_mot": ref_diff,
        },
        "solver": {k: v for k, v in sol.items() if k not in ("sq", "marker_names", "frame_times", "coordinates")}
        | {
            "ms_per_frame": 1e3 * sol["best_s"] / n,
            "marker_rms_mm": rms_mm(sq),
            "marker_rms_mm_per_marker": {n: rms_mm(sq[:, k]) for k, n in enumerate(sol["marker_names"])},
            "marker_max_mm": float(1e3 * np.sqrt(np.max(sq))),
            "frame_rms_mm_max": float(1e3 * np.sqrt(np.max(np.mean(sq, axis=1)))),
        },
        "_sq": sq,
    }
