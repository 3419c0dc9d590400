"""OpenSim 4.6 inverse kinematics against gojax on OpenSim's subject01 walk, side by side.

    pip install ".[opensim]"                 # gojax plus OpenSim 4.6 from PyPI (optional)
    python benchmarks/bench_opensim.py       # OpenSim IK + gojax SSS and PPS, in one process
    python benchmarks/bench_opensim.py --model PPS --method kkt --repeats 5

Both solve the frames of ``subject01_walk1.trc`` inside the ``time_range`` of OpenSim's own
``subject01_Setup_IK.xml`` (0.4-1.6 s: 73 frames at 60 Hz), read from ``../shared/data`` beside
the project (the script says so and exits when it is absent; nothing is copied).

OpenSim (when ``import opensim`` works):

* ``InverseKinematicsTool.run()`` on a temporary copy of the setup whose model, marker and
  output paths are absolute (outputs go to a temporary folder): the whole tool, i.e. loading
  the scaled gait2354 model and the TRC, solving and writing the .mot and marker-error .sto;
* the raw solver loop: ``InverseKinematicsSolver`` with the tool's own ``MarkersReference`` and
  coordinate references (``populateReferences``), ``assemble`` at the first frame, then
  ``track`` frame after frame; only ``assemble`` and ``track`` are timed.

gojax: the real-data pipeline of ``gojax solve`` (``calibrate_static`` on the static trial with
the walk's labels, ``Calibration.prepare``, ``solve_staged``), timed per joint model with the
default settings (or ``--method``); first call (compilation + solve) and best of ``--repeats``
later calls, results ready. ``solve_staged`` by default pads a trial to a multiple of 512
frames so that every trial shares one compiled solver; the same solve without that padding
(``share_compilation=False``) is timed too.

Writes ``benchmarks/results/opensim.json`` and ``opensim.md`` (or ``--out DIR``) and prints the
Markdown table. See the "bench_opensim.py" section of ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import contextlib
import datetime as _dt
import faulthandler
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = ROOT / ".." / "shared" / "data" / "opensim_gait2354_subject01"
STATIC, WALK, MODEL, SETUP, REF_MOT = (
    "subject01_static.trc",
    "subject01_walk1.trc",
    "subject01_simbody.osim",
    "subject01_Setup_IK.xml",
    "subject01_walk1_ik.mot",
)
TIME_TOL = 1e-6  # s; TRC times are printed with 3 decimals, frames are 1/60 s apart


# --------------------------------------------------------------------------- machine


def _version(mod):
    try:
        return __import__(mod).__version__
    except Exception:  # noqa: BLE001
        return None


def _cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _git(*args):
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10)
        return out.stdout.strip() if out.returncode == 0 else None
    except Exception:  # noqa: BLE001
        return None


def _loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


class CpuMeter:
    """Fraction of the machine's CPUs used by *other* processes over a window:
    (busy CPU seconds from /proc/stat - this process's CPU seconds) / (wall * CPUs)."""

    def __init__(self):
        self.t, self.busy, self.own = time.perf_counter(), self._busy(), self._own()

    @staticmethod
    def _busy():
        try:
            v = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
        except (OSError, IndexError, ValueError):
            return None
        return (sum(v[:8]) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")  # all but idle and iowait

    @staticmethod
    def _own():
        ru = resource.getrusage(resource.RUSAGE_SELF)
        return ru.ru_utime + ru.ru_stime

    def other_fraction(self):
        busy = self._busy()
        if busy is None or self.busy is None:
            return None
        wall = time.perf_counter() - self.t
        ncpu = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        return max(0.0, (busy - self.busy) - (self._own() - self.own)) / max(wall * ncpu, 1e-9)


#: a timed call is "disturbed" when other processes used more than this fraction of the CPUs meanwhile
BUSY_FRACTION = 0.10


def timed_calls(fn, repeats: int, busy_retries: int, seconds_of=None, wait_s: float = 5.0) -> dict:
    """Call ``fn()`` ``repeats`` times, then up to ``busy_retries`` more times (``wait_s`` apart)
    while every call so far was disturbed by other processes. Returns every call's seconds
    (its wall time, or ``seconds_of(result)``), other-CPU fraction and result, and the best
    (fastest) call: other processes only ever slow a call down. ``disturbed``: every call was."""
    calls = []
    while len(calls) < max(1, repeats) or (
        len(calls) < max(1, repeats) + busy_retries and all((c["other"] or 0) > BUSY_FRACTION for c in calls)
    ):
        if len(calls) >= max(1, repeats):
            time.sleep(wait_s)
        meter = CpuMeter()
        t0 = time.perf_counter()
        out = fn()
        seconds = time.perf_counter() - t0 if seconds_of is None else seconds_of(out)
        calls.append({"seconds": seconds, "other": meter.other_fraction(), "result": out})
    clean = [c for c in calls if (c["other"] or 0) <= BUSY_FRACTION]
    best = min(calls, key=lambda c: c["seconds"])
    return {"best": best, "all_s": [c["seconds"] for c in calls], "other_cpu_fraction": [c["other"] for c in calls],
            "disturbed": not clean}


def machine_info(osim):
    import jax

    import gojax as gj

    dirty = _git("status", "--porcelain", "--", "src")
    return {
        "platform": platform.platform(),
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "jax": jax.__version__,
        "jaxlib": _version("jaxlib"),
        "jax_backend": jax.default_backend(),
        "jax_enable_x64": bool(jax.config.jax_enable_x64),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "optimistix": _version("optimistix"),
        "equinox": _version("equinox"),
        "opensim": (osim.GetVersionAndDate() if osim is not None else None),
        "gojax": gj.__version__,
        "git_commit": _git("rev-parse", "--short", "HEAD"),
        "src_modified": bool(dirty) if dirty is not None else None,
    }


def _json_safe(x):
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return _json_safe(x.tolist())
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _rms_mm(sq_m2):
    """Pooled RMS (mm) of squared marker errors in m^2 (NaN ignored)."""
    sq = np.asarray(sq_m2, dtype=float)
    return float(1e3 * np.sqrt(np.nanmean(sq))) if np.any(np.isfinite(sq)) else float("nan")


def _nanmax(x):
    x = np.asarray(x, dtype=float)
    return float(np.nanmax(x)) if np.any(np.isfinite(x)) else float("nan")


def _read_mot(path: Path) -> dict:
    lines = path.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    header = lines[k + 1].split()
    data = np.array([[float(x) for x in line.split()] for line in lines[k + 2 :] if line.strip()])
    return {h: data[:, i] for i, h in enumerate(header)}


# --------------------------------------------------------------------------- OpenSim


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
    return {"time_range": [t0, t1], "tasks": tasks, "accuracy": float(tool.findtext("accuracy")),
            "constraint_weight": tool.findtext("constraint_weight")}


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

    t = timed_calls(call, repeats, busy_retries)
    errors = next(out.glob("*_ik_marker_errors.sto"), None)
    return {"first_s": t["all_s"][0], "best_s": t["best"]["seconds"], "all_s": t["all_s"],
            "other_cpu_fraction": t["other_cpu_fraction"], "disturbed": t["disturbed"],
            "errors_file": _read_mot(errors) if errors else {}, "motion": _read_mot(out / "ik.mot")}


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
        return {"assemble_s": assemble_s, "track_s": track_s, "loop_s": assemble_s + track_s,
                "names": names, "sq": np.asarray(sq), "q": np.asarray(q)}

    # the busy check watches the whole call; the time reported is assemble + track only
    t = timed_calls(loop, repeats, busy_retries, seconds_of=lambda r: r["loop_s"])
    best = t["best"]["result"]
    return {
        "setup_s": setup_s,
        "frames": int(sel.size),
        "frame_times": times[sel],
        "first_s": t["all_s"][0],
        "best_s": best["loop_s"],
        "assemble_s": best["assemble_s"],
        "track_s": best["track_s"],
        "all_s": t["all_s"],
        "other_cpu_fraction": t["other_cpu_fraction"],
        "disturbed": t["disturbed"],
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
        "tool": {**tool, "ms_per_frame": 1e3 * tool["best_s"] / n, "frames": int(len(motion["time"])),
                 "marker_rms_mm_from_sto": (float(1e3 * np.sqrt(np.mean(err["marker_error_RMS"] ** 2)))
                                            if "marker_error_RMS" in err else None),
                 "marker_max_mm_from_sto": (float(1e3 * np.max(err["marker_error_max"]))
                                            if "marker_error_max" in err else None),
                 "max_abs_diff_vs_shipped_ik_mot": ref_diff},
        "solver": {k: v for k, v in sol.items() if k not in ("sq", "marker_names", "frame_times", "coordinates")}
        | {"ms_per_frame": 1e3 * sol["best_s"] / n,
           "marker_rms_mm": _rms_mm(sq),
           "marker_rms_mm_per_marker": {n: _rms_mm(sq[:, k]) for k, n in enumerate(sol["marker_names"])},
           "marker_max_mm": float(1e3 * np.sqrt(np.max(sq))),
           "frame_rms_mm_max": float(1e3 * np.sqrt(np.max(np.mean(sq, axis=1))))},
        "_sq": sq,
    }


# --------------------------------------------------------------------------- gojax


#: copies of the walk solved in one call for the throughput row (73 frames x 14 = 1022)
COPIES = 14


def gojax_half(data: Path, models, method, repeats: int, busy_retries: int, unpadded: bool, time_range,
               progress=print) -> dict:
    """Calibrate on the static, solve the walk's frames in ``time_range`` with ``solve_staged``."""
    import jax

    import gojax as gj
    from gojax import calibration as cal

    settings = gj.SolverSettings(method=method) if method else gj.SolverSettings()
    trial, _, axes = cal.load_standard(data / WALK)
    static, _, _ = cal.load_standard(data / STATIC)
    t0, t1 = time_range
    sel = np.flatnonzero((trial.time >= t0 - TIME_TOL) & (trial.time <= t1 + TIME_TOL))
    out = {"frame_times": trial.time[sel], "first_frame": int(sel[0]), "last_frame": int(sel[-1]),
           "axes": axes.reason, "settings": {"method": settings.method, "batching": settings.batching}, "rows": []}
    variants = [("solve_staged", True)] + ([("solve_staged, unpadded", False)] if unpadded else [])
    # throughput: the walk repeated COPIES times in one call (a lab solving many trials at once),
    # per frame of all copies; the copies are the same frames, so the marker RMS is the trial's
    variants.append((f"solve_staged, {COPIES} copies in one call", False))
    for jm in models:
        a = time.perf_counter()
        c = gj.calibrate_static(static, jm, labels=trial.labels)
        calibrate_s = time.perf_counter() - a
        tr0 = c.prepare(trial).frames(int(sel[0]), int(sel[-1]) + 1)
        for name, share in variants:
            tr = tr0
            if "copies" in name:
                tr = dataclasses.replace(tr0, markers=np.concatenate([tr0.markers] * COPIES),
                                         time=np.arange(COPIES * tr0.n_frames) / tr0.rate)
            progress(f"gojax {jm} {name}: solving {tr.n_frames} frames (1 + {repeats} calls) ...")
            jax.clear_caches()  # cold compile for every row (SSS and the first stage of PPS share a solver)

            def call(model=c.model, tr=tr, share=share):
                sol = cal.solve_staged(model, tr, settings, share_compilation=share)
                jax.block_until_ready(sol.q)
                return sol

            a = time.perf_counter()
            call()  # compilation + solve
            first = time.perf_counter() - a
            t = timed_calls(call, repeats, busy_retries)
            best, sol = t["best"]["seconds"], t["best"]["result"]
            ok = np.asarray(sol.converged)
            mr_all = np.asarray(sol.marker_residual)
            mr = mr_all[ok]  # marker and constraint figures over the converged frames
            cr_all = np.asarray(sol.constraint_residual)
            cr = cr_all[ok]
            out["rows"].append({
                "model": jm,
                "variant": name,
                "share_compilation": share,
                "frames": int(tr.n_frames),
                "frames_solved": int(np.sum(np.all(np.isfinite(np.asarray(sol.q)), axis=(1, 2)))),
                "converged": int(ok.sum()),
                "used_fallback": int(np.sum(np.asarray(sol.used_fallback))),
                "max_steps": int(np.max(np.asarray(sol.steps))),
                "max_constraint_residual": float(np.nanmax(cr)) if np.any(np.isfinite(cr)) else None,
                "max_constraint_residual_all_frames": float(np.nanmax(cr_all)) if np.any(np.isfinite(cr_all)) else None,
                "marker_rms_mm_all_frames": _rms_mm(mr_all**2),
                "markers": list(c.model.marker_labels),
                "n_markers": int(c.model.n_markers),
                "n_coordinates": int(c.model.n_segments * 12),
                "n_constraints": int(c.model.n_constraints),
                "marker_rms_mm": _rms_mm(mr**2),
                "marker_max_mm": 1e3 * _nanmax(mr),
                "frame_rms_mm_max": 1e3 * _nanmax(np.sqrt(np.nanmean(mr**2, axis=1))) if mr.size else float("nan"),
                "calibrate_s": calibrate_s,
                "hip_centre_method": c.hip_centre_method,
                "knee_axis_method": c.knee_axis_method,
                "marker_weights": sorted({float(x) for x in np.asarray(c.model.marker_weights)}),
                "first_call_s": first,
                "compile_s": max(first - best, 0.0),
                "solve_s": best,
                "all_s": t["all_s"],
                "other_cpu_fraction": t["other_cpu_fraction"],
                "disturbed": t["disturbed"],
                "ms_per_frame": 1e3 * best / tr.n_frames,
                "report": sol.report(),
            })
    return out


# --------------------------------------------------------------------------- report


def _f(x, fmt):
    return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, fmt)


def _ratio(x):
    if x is None or not np.isfinite(x):
        return "–"
    return f"{x:.0f}" if x >= 10 else f"{x:.1f}" if x >= 1 else f"{x:.2f}" if x >= 0.1 else f"{x:.3f}"


def markdown(res: dict) -> str:
    m, os_, gj_ = res["machine"], res.get("opensim"), res["gojax"]
    lines = [f"### OpenSim 4.6 IK vs gojax, OpenSim subject01 walk, {res['date'][:10]}", ""]
    tr = res["time_range"]
    lines.append(
        f"`subject01_walk1.trc`, frames {gj_['first_frame']}-{gj_['last_frame']} (t = {tr[0]}-{tr[1]} s, Setup_IK.xml's "
        f"time_range; {len(gj_['frame_times'])} frames). Machine: {m['cpu_model']}, {m['cpus_usable'] or m['cpu_count']} CPUs, "
        f"{m['platform']}; Python {m['python']}, numpy {m['numpy']}, jax {m['jax']} ({m['jax_backend']}, "
        f"x64 {m['jax_enable_x64']}), OpenSim {m['opensim'] or 'not installed'}; gojax {m['gojax']} at "
        f"{m['git_commit'] or 'an unknown commit'}{' (src modified)' if m['src_modified'] else ''}. Load average {res['loadavg_start']} at "
        f"start, {res['loadavg_end']} at end. Times: best of {res['repeats']} after a first call; gojax solver "
        f"settings: method {gj_['settings']['method']}, batching {gj_['settings']['batching']}."
    )
    lines.append("")
    lines.append("| solver | model | markers | frames | converged | max abs Phi | first call s | best s | ms/frame "
                 "| marker RMS mm (own markers) | marker RMS mm (gojax's markers) | max frame RMS mm "
                 "| OpenSim tool ÷ this | OpenSim solver ÷ this |")
    lines.append("|---|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|")
    tool_ms = solver_ms = None
    if os_:
        t, s = os_["tool"], os_["solver"]
        tool_ms, solver_ms = t["ms_per_frame"], s["ms_per_frame"]
        common = os_.get("marker_rms_mm_gojax_markers")
        model_desc = f"gait2354 scaled, {os_['nq']} coordinates"
        lines.append(f"| OpenSim `InverseKinematicsTool.run()` (whole tool, files) | {model_desc} | {os_['n_markers']} "
                     f"| {t['frames']} | {t['frames']} | – | {t['first_s']:.3f} | {t['best_s']:.3f} | {tool_ms:.2f} "
                     f"| {_f(t['marker_rms_mm_from_sto'], '.2f')} | {_f(common, '.2f')} | {_f(s['frame_rms_mm_max'], '.1f')} | 1.0 "
                     f"| {_ratio(solver_ms / tool_ms)} |")
        lines.append(f"| OpenSim `InverseKinematicsSolver` assemble + track | {model_desc} | {os_['n_markers']} "
                     f"| {os_['frames']} | {os_['frames']} | – | {s['first_s']:.3f} | {s['best_s']:.3f} | {solver_ms:.2f} "
                     f"| {s['marker_rms_mm']:.2f} | {_f(common, '.2f')} | {s['frame_rms_mm_max']:.1f} "
                     f"| {_ratio(tool_ms / solver_ms)} | 1.0 |")
    for r in gj_["rows"]:
        ms = r["ms_per_frame"]
        lines.append(
            f"| gojax `{r['variant']}` | {r['model']}, {r['n_coordinates']} coordinates, {r['n_constraints']} constraints "
            f"| {r['n_markers']} | {r['frames']} | {r['converged']} | {_f(r['max_constraint_residual'], '.1e')} "
            f"| {r['first_call_s']:.2f} | {r['solve_s']:.3f} | {ms:.2f} | {r['marker_rms_mm']:.2f} "
            f"| {r['marker_rms_mm']:.2f} | {r['frame_rms_mm_max']:.1f} "
            f"| {_ratio(tool_ms / ms if tool_ms else None)} | {_ratio(solver_ms / ms if solver_ms else None)} |"
        )
    lines.append("")
    notes = []
    if os_:
        t, s = os_["tool"], os_["solver"]
        notes.append(
            f"OpenSim: the scaled gait2354 model ({os_['nq']} coordinates, both legs, pelvis and torso, "
            f"{os_['n_constraints']} kinematic constraints) with Setup_IK.xml's {os_['n_markers']} weighted marker tasks "
            f"(weights 0.1-10) and {os_['n_coordinate_tasks']} coordinate tasks (subtalar and mtp held at their "
            f"defaults, weight 1000), accuracy {os_['info']['accuracy']}. \"Converged\" counts the frames solved without an "
            f"exception (OpenSim raises when a frame fails to assemble or track); it has no constraint residual "
            f"(joint coordinates, no kinematic constraints in this model). Each frame is solved by Simbody's assembler "
            f"warm-started from the previous frame, one after another, on one thread. The tool timing "
            f"({t['ms_per_frame']:.2f} ms/frame) includes loading the model and the TRC and writing the .mot and .sto "
            f"(log level {res['opensim_log_level']!r}, so no per-frame log lines); the solver loop "
            f"({s['ms_per_frame']:.2f} ms/frame) times only `assemble` ({1e3 * s['assemble_s']:.1f} ms, first frame) "
            f"and `track` (the rest). Its marker RMS is over the {os_['n_markers']} markers, unweighted, as in the "
            f"tool's marker-error file; the column \"gojax's markers\" recomputes it on the markers of gojax's model. "
            f"The tool's .mot differs from the `subject01_walk1_ik.mot` shipped with the data by at most "
            f"{_f(t['max_abs_diff_vs_shipped_ik_mot'], '.2g')} (deg or m)."
        )
    elif res.get("opensim_absent"):
        why = res["opensim_absent"]
        hint = "" if why.startswith("OpenSim IK failed") or why == "--no-opensim" else ' (install it with `pip install ".[opensim]"`)'
        notes.append(f"OpenSim not run: {why}{hint}.")
    if gj_["rows"]:
        r = gj_["rows"][0]
        notes.append(
            f"gojax: natural-coordinate right-limb model (pelvis, thigh, shank, foot; {r['n_coordinates']} coordinates) "
            f"calibrated on `subject01_static.trc` (hip centre: {r['hip_centre_method']}, knee axis: "
            f"{r['knee_axis_method']}), its own {r['n_markers']} markers ({', '.join(r['markers'])}), marker weights "
            f"{', '.join(f'{w:g}' for w in r['marker_weights'])}; all frames solved in one batched call; "
            f"marker RMS pooled over its markers and the converged frames; max abs Phi over the converged frames "
            f"(mixed units: m, m², unitless). Calibration took "
            + ", ".join(f"{x['model']} {x['calibrate_s']:.2f} s" for x in gj_["rows"] if x["variant"] == "solve_staged")
            + " (not in ms/frame). Compile = first call − best: "
            + ", ".join(f"{x['model']} {x['variant']} {x['compile_s']:.1f} s" for x in gj_["rows"]) + "."
        )
        notes.append(
            "`solve_staged` (what `gojax solve` runs) pads the frames to a multiple of 512 (one compiled solver for "
            "all trial lengths) and solves the padding too; `unpadded` is the same call with "
            "`share_compilation=False`. For a P model it solves an SSS stage first, then the model; when any frame "
            "fails Newton-KKT, the augmented-Lagrangian fallback runs (over every frame, padding included): "
            + "; ".join(f"{x['model']} {x['variant']}: {x['used_fallback']} frame(s) needed it, max {x['max_steps']} steps"
                        for x in gj_["rows"]) + "."
        )
    failed = [r for r in gj_["rows"] if r["converged"] < r["frames"]]
    if failed:
        notes.append("Not every frame converged: " + "; ".join(
            f"gojax {r['model']} {r['variant']}: {r['frames'] - r['converged']} frame(s) (over all frames: marker RMS "
            f"{_f(r['marker_rms_mm_all_frames'], '.1f')} mm, max abs Phi {_f(r['max_constraint_residual_all_frames'], '.1e')})"
            for r in failed) + ".")
    notes.append(
        "The two are different models and problems: the marker RMS values measure each model's fit to its own "
        "markers and are not a ranking of accuracy. Ratios are OpenSim ms/frame ÷ gojax ms/frame (> 1: gojax faster)."
    )
    busy = [x for x in res.get("busy_warnings", [])]
    if busy:
        notes.append("Timings disturbed by other processes: " + "; ".join(busy) + ".")
    lines += [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="SSS,PPS", help="gojax joint models (ankle, knee, hip), comma-separated (default SSS,PPS)")
    p.add_argument("--method", default=None, choices=("auto", "sqp", "kkt", "al"), help="gojax solver method (default: SolverSettings's)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls after the first (default 3)")
    p.add_argument("--busy-retries", type=int, default=3,
                   help="extra timed calls (5 s apart) while every call was disturbed by other processes (default 3)")
    p.add_argument("--no-unpadded", action="store_true", help="skip the share_compilation=False rows")
    p.add_argument("--no-opensim", action="store_true", help="run the gojax half only")
    p.add_argument("--opensim-log", default="error", help="OpenSim log level while timing (default error; info prints every frame)")
    p.add_argument("--data", default=str(DATA), help="folder with subject01's files (default ../shared/data/opensim_gait2354_subject01)")
    p.add_argument("--out", default=str(HERE / "results"), help="folder for opensim.json and opensim.md")
    p.add_argument("--timeout", type=float, default=900.0, help="abort with a Python stack dump after this many seconds")
    args = p.parse_args(argv)

    data = Path(args.data)
    missing = [f for f in (STATIC, WALK, MODEL, SETUP) if not (data / f).exists()]
    if missing:
        print(f"bench_opensim: skipped: shared data not found ({', '.join(missing)} missing in {data.resolve()}); "
              "the real trials live in ../shared/data beside the project")
        return 0
    faulthandler.dump_traceback_later(args.timeout, exit=True)
    models = [m.strip().upper() for m in args.model.split(",") if m.strip()]
    osim, why = (None, "--no-opensim") if args.no_opensim else import_opensim()

    import gojax as gj

    for m in models:
        gj.parse_joint_model(m)
    res = {"date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), "loadavg_start": _loadavg(),
           "repeats": args.repeats, "opensim_log_level": args.opensim_log, "data": str(data), "models": models}
    info = parse_setup(data)
    res["time_range"] = info["time_range"]
    res["machine"] = machine_info(osim)
    busy = []
    if osim is not None:
        print(f"OpenSim {osim.GetVersionAndDate()}: IK on {WALK}, t = {info['time_range']} s ...", flush=True)
        try:
            o = opensim_half(osim, data, args.repeats, args.busy_retries, args.opensim_log)
        except Exception as e:  # noqa: BLE001  (report it, still run gojax)
            o, why = None, f"OpenSim IK failed: {type(e).__name__}: {e}"
            print(why, flush=True)
        res["opensim"] = o
    if res.get("opensim") is not None:
        for what, d in (("OpenSim tool", o["tool"]), ("OpenSim solver", o["solver"])):
            if d["disturbed"]:
                busy.append(f"{what}: other processes used at least {100 * min(d['other_cpu_fraction']):.0f}% of the CPUs")
    else:
        res["opensim"] = None
        res["opensim_absent"] = why
        if osim is None:
            print(f"OpenSim absent ({why}); running the gojax half only", flush=True)
    g = gojax_half(data, models, args.method, args.repeats, args.busy_retries, not args.no_unpadded, info["time_range"],
                   progress=lambda s: print(s, flush=True))
    res["gojax"] = g
    for r in g["rows"]:
        if r["disturbed"]:
            busy.append(f"gojax {r['model']} {r['variant']}: other processes used at least "
                        f"{100 * min(r['other_cpu_fraction']):.0f}% of the CPUs")
    if res["opensim"] is not None:
        o = res["opensim"]
        if not np.allclose(o["frame_times"], g["frame_times"], atol=1e-3):
            raise RuntimeError("OpenSim and gojax solved different frames")
        common = [k for k, n in enumerate(o["markers"]) if g["rows"] and n in g["rows"][0]["markers"]]
        o["gojax_markers_in_opensim"] = [o["markers"][k] for k in common]
        o["marker_rms_mm_gojax_markers"] = _rms_mm(o["_sq"][:, common]) if common else None
        for r in g["rows"]:
            r["speed_ratio_vs_opensim_tool"] = o["tool"]["ms_per_frame"] / r["ms_per_frame"]
            r["speed_ratio_vs_opensim_solver"] = o["solver"]["ms_per_frame"] / r["ms_per_frame"]
        o.pop("_sq")
    res["loadavg_end"] = _loadavg()
    res["busy_warnings"] = busy
    faulthandler.cancel_dump_traceback_later()
    md = markdown(res)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "opensim.json").write_text(json.dumps(_json_safe(res), indent=2))
    (out / "opensim.md").write_text(md)
    print()
    print(md)
    print(f"wrote {out / 'opensim.json'} and {out / 'opensim.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
