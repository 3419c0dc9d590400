"""Core benchmark: every solver method x batching on a synthetic gait trial, against a
per-frame SLSQP reference.

    python benchmarks/bench_core.py                      # 1000-frame UHS trial, noise 2 mm, STA 10 mm
    python benchmarks/bench_core.py --frames 200 --model SSS --slsqp-frames 10

Writes ``benchmarks/results/core.json`` and ``benchmarks/results/core.md`` (or
``--out DIR``) and prints the Markdown table. See ``benchmarks/README.md`` for the
meaning of every column.
"""

from __future__ import annotations

import argparse
import faulthandler
import hashlib
import datetime as _dt
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import gojax as gj  # noqa: E402
from gojax.initial import initial_guess  # noqa: E402
from reference_slsqp import SlsqpReference  # noqa: E402

METHODS = ("sqp", "kkt", "al", "auto")
BATCHINGS = ("vmap", "map", "scan")
REFERENCE = ("kkt", "map")
CONSTRAINT_TOL = 1e-10
#: a timing is flagged when other processes used more than this fraction of the CPUs meanwhile
BUSY_FRACTION = 0.10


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
        out = subprocess.run(["git", *args], cwd=HERE, capture_output=True, text=True, timeout=10)
        return out.stdout.strip() if out.returncode == 0 else None
    except Exception:  # noqa: BLE001
        return None


def _loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


class CpuMeter:
    """CPU time used by *other* processes over a window, as a fraction of the machine:
    (busy CPU seconds from /proc/stat - this process's CPU seconds) / (wall * CPUs).
    None where /proc/stat is unavailable."""

    def __init__(self):
        self.start()

    @staticmethod
    def _busy():
        try:
            parts = Path("/proc/stat").read_text().splitlines()[0].split()
        except (OSError, IndexError):
            return None
        v = [int(x) for x in parts[1:]]
        busy = sum(v[:8]) - v[3] - v[4]  # user nice system idle iowait irq softirq steal
        return busy / os.sysconf("SC_CLK_TCK")

    @staticmethod
    def _own():
        ru, rc = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return ru.ru_utime + ru.ru_stime + rc.ru_utime + rc.ru_stime

    def start(self):
        self.t, self.busy, self.own = time.perf_counter(), self._busy(), self._own()

    def other_fraction(self):
        busy = self._busy()
        if busy is None or self.busy is None:
            return None
        wall = time.perf_counter() - self.t
        ncpu = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        return max(0.0, (busy - self.busy) - (self._own() - self.own)) / max(wall * ncpu, 1e-9)


def machine_info():
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = None
    dirty = _git("status", "--porcelain", "--", "src")
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": affinity,
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": _version("jaxlib"),
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "jax_enable_x64": bool(jax.config.jax_enable_x64),
        "numpy": np.__version__,
        "scipy": _version("scipy"),
        "optimistix": _version("optimistix"),
        "equinox": _version("equinox"),
        "gojax": gj.__version__,
        "git_commit": _git("rev-parse", "--short", "HEAD"),
        "src_modified": bool(dirty) if dirty is not None else None,
    }


# --------------------------------------------------------------------------- helpers


def _fmax(x):
    x = np.asarray(x, dtype=float)
    return float(np.nanmax(x)) if np.any(np.isfinite(x)) else float("nan")


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if np.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _sample_frames(n_frames, n_sample):
    n = max(0, min(n_sample, n_frames))
    if n == 0:
        return np.zeros(0, dtype=int)
    return np.unique(np.linspace(0, n_frames - 1, n).round().astype(int))


# --------------------------------------------------------------------------- benchmark


def run_gojax(model, trial, method, batching, repeats):
    settings = gj.SolverSettings(method=method, batching=batching)
    t0 = time.perf_counter()
    meter = CpuMeter()
    try:
        sol, timing = gj.timed_solve(model, trial, settings, repeats=repeats)
    except Exception as exc:  # noqa: BLE001 -- report, never hide
        return {"method": method, "batching": batching, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(), "wall_seconds": time.perf_counter() - t0}, None
    F = sol.n_frames
    steps = np.asarray(sol.steps)
    res = np.asarray(sol.result)
    row = {
        "method": method,
        "batching": batching,
        "error": None,
        "compile_seconds": timing.compile_seconds,
        "solve_seconds": timing.solve_seconds,
        "ms_per_frame": 1e3 * timing.solve_seconds / F,
        "frames_per_second": F / timing.solve_seconds,
        "max_steps": int(steps.max()),
        "mean_steps": float(steps.mean()),
        "converged_fraction": float(np.mean(np.asarray(sol.converged))),
        "n_not_converged": int(np.sum(~np.asarray(sol.converged))),
        "result_counts": {gj.RESULT_NAMES[c]: int(np.sum(res == c)) for c in np.unique(res)},
        "fallback_frames": int(np.sum(np.asarray(sol.used_fallback))),
        "max_constraint_residual": _fmax(sol.constraint_residual),
        "marker_rms_mm": float(1e3 * np.sqrt(np.nanmean(np.asarray(sol.marker_residual) ** 2))),
        "wall_seconds": time.perf_counter() - t0,
        "other_cpu_fraction": meter.other_fraction(),
    }
    return row, np.asarray(sol.q)


def _trial(args):
    return gj.synthetic.walking_trial(
        joints=args.model, n_frames=args.frames, noise_mm=args.noise_mm, sta_mm=args.sta_mm, seed=args.seed
    )


def worker(args):
    """``--worker METHOD:BATCHING``: one configuration, results to ``--worker-out``."""
    method, batching = args.worker.split(":")
    out = Path(args.worker_out)
    if args.timeout:
        # if XLA wedges, leave a Python stack in stderr before the parent kills us
        faulthandler.dump_traceback_later(max(1.0, args.timeout - 5.0), exit=False)
    model, trial, _ = _trial(args)
    row, q = run_gojax(model, trial, method, batching, args.repeats)
    if q is not None:
        np.save(out / "q.npy", q)
    (out / "row.json").write_text(json.dumps(_json_safe(row)))
    return 0 if row["error"] is None else 1


def _tail(text, n=3000):
    if text is None:
        return ""
    if isinstance(text, bytes):
        text = text.decode(errors="replace")
    return text[-n:]


def _one_isolated_attempt(args, method, batching):
    with tempfile.TemporaryDirectory(prefix="gojax-bench-") as tmp:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", f"{method}:{batching}", "--worker-out", tmp,
               "--frames", str(args.frames), "--model", args.model, "--noise-mm", str(args.noise_mm),
               "--sta-mm", str(args.sta_mm), "--seed", str(args.seed), "--repeats", str(args.repeats),
               "--timeout", str(args.timeout)]
        t0 = time.perf_counter()
        row, q, proc = None, None, None
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout or None)
            stderr = _tail(proc.stderr)
        except subprocess.TimeoutExpired as exc:  # the child is killed by subprocess.run
            stderr = _tail(exc.stderr)
        wall = time.perf_counter() - t0
        if proc is None:
            status = "timeout"
        else:
            rp = Path(tmp) / "row.json"
            if rp.exists():
                row = json.loads(rp.read_text())
                if (Path(tmp) / "q.npy").exists():
                    q = np.load(Path(tmp) / "q.npy")
            status = "ok" if (proc.returncode == 0 and row is not None and q is not None) else "error"
    attempt = {"status": status, "wall_seconds": wall, "returncode": None if proc is None else proc.returncode,
               "other_cpu_fraction": None if row is None else row.get("other_cpu_fraction"),
               "stderr_tail": stderr if status != "ok" else ""}
    return row, q, attempt


def run_gojax_isolated(args, method, batching):
    """Run one configuration in a fresh Python process.

    A process that makes no progress for ``args.timeout`` s is killed and the
    configuration retried (``args.retries`` times); one timed while other processes
    used more than ``BUSY_FRACTION`` of the CPUs is re-run (``args.busy_retries``
    times) and the least disturbed run kept. Returns ``(row, q)``; every attempt is
    recorded in ``row["attempts"]``."""
    attempts, best = [], None
    failures = busy_reruns = 0
    while True:
        row, q, attempt = _one_isolated_attempt(args, method, batching)
        attempts.append(attempt)
        if attempt["status"] == "ok":
            other = row.get("other_cpu_fraction") or 0.0
            if best is None or other < (best[0].get("other_cpu_fraction") or 0.0):
                best = (row, q)
            if other <= BUSY_FRACTION or busy_reruns >= args.busy_retries:
                break
            busy_reruns += 1
            print(f"  {method:4s}/{batching:4s}  other processes used {100 * other:.0f}% of the CPUs; re-running", flush=True)
            continue
        if row is not None and row.get("error"):
            best = (row, None)  # a genuine exception in the solver: retrying will not help
            break
        failures += 1
        what = "hung" if attempt["status"] == "timeout" else f"crashed (rc {attempt['returncode']})"
        print(f"  {method:4s}/{batching:4s}  attempt {len(attempts)} {what} after {attempt['wall_seconds']:.0f} s", flush=True)
        if failures > args.retries:
            break
    if best is None:
        last = attempts[-1]
        what = (f"hung: killed after {args.timeout:.0f} s" if last["status"] == "timeout"
                else f"worker crashed (rc {last['returncode']})")
        best = ({"method": method, "batching": batching, "error": f"{what}, {len(attempts)} attempt(s)"}, None)
    row, q = best
    for k in ("max_steps", "n_not_converged", "fallback_frames"):
        if row.get(k) is not None:
            row[k] = int(row[k])
    row["attempts"] = attempts
    return row, q


def run_slsqp(model, markers, frames, ftol, maxiter):
    ref = SlsqpReference(model)
    w = np.broadcast_to(np.asarray(model.marker_weights, dtype=float), markers.shape[:2])
    w = np.where(np.all(np.isfinite(markers), axis=-1), w, 0.0)
    q0, determined = initial_guess(model, jnp.asarray(np.nan_to_num(markers)), jnp.asarray(w))
    q0, determined = np.asarray(q0), np.asarray(determined)
    out = {"frames": frames.tolist(), "q": [], "objective": [], "info": []}
    for k in frames:
        q, f, info = ref.solve(markers[k], q0[k], ftol=ftol, maxiter=maxiter)
        info["frame"] = int(k)
        info["initial_pose_determined"] = bool(np.all(determined[k]))
        out["q"].append(q)
        out["objective"].append(f)
        out["info"].append(info)
    out["q"] = np.stack(out["q"]) if len(frames) else np.zeros((0, model.n_segments, 12))
    out["objective"] = np.asarray(out["objective"])
    out["compile_seconds"] = ref.compile_seconds
    out["ref"] = ref
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=1000, help="frames of the synthetic trial (default 1000)")
    p.add_argument("--model", default="UHS", help="joint model, ankle-knee-hip (default UHS)")
    p.add_argument("--noise-mm", type=float, default=2.0, help="marker noise SD in mm (default 2)")
    p.add_argument("--sta-mm", type=float, default=10.0, help="peak soft-tissue artefact in mm (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=3, help="timed solves after the first; best is kept (default 3)")
    p.add_argument("--slsqp-frames", type=int, default=30, help="evenly spaced frames solved by SLSQP (default 30; 0 skips)")
    p.add_argument("--slsqp-ftol", type=float, default=1e-15)
    p.add_argument("--slsqp-maxiter", type=int, default=1000)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--batchings", default=",".join(BATCHINGS))
    p.add_argument("--out", type=Path, default=HERE / "results", help="output folder (default benchmarks/results)")
    p.add_argument("--timeout", type=float, default=120.0,
                   help="seconds before a configuration's process is declared hung and killed (default 120; 0: none)")
    p.add_argument("--retries", type=int, default=1, help="re-runs of a configuration that hung or crashed (default 1)")
    p.add_argument("--busy-retries", type=int, default=1,
                   help="re-runs of a timing disturbed by other processes (> 10%% of the CPUs); the least disturbed is kept (default 1)")
    p.add_argument("--in-process", action="store_true",
                   help="run every configuration in this process (no timeout, no isolation)")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--worker-out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker(args)

    t_start = time.perf_counter()
    started = _dt.datetime.now().astimezone()
    load_start = _loadavg()
    probe = CpuMeter()
    time.sleep(1.0)
    other_at_start = probe.other_fraction()
    run_meter = CpuMeter()
    model, trial, _truth = _trial(args)
    markers = trial.select(model.marker_labels)
    F = markers.shape[0]
    print(f"gojax core benchmark: {args.model}, {F} frames, noise {args.noise_mm} mm, STA {args.sta_mm} mm, "
          f"{model.n_markers} markers, {12 * model.n_segments} coordinates, {model.n_constraints} constraints", flush=True)

    rows, qs = [], {}
    for method in args.methods.split(","):
        for batching in args.batchings.split(","):
            if args.in_process:
                row, q = run_gojax(model, trial, method, batching, args.repeats)
            else:
                row, q = run_gojax_isolated(args, method, batching)
            rows.append(row)
            if q is not None:
                qs[(method, batching)] = q
            bad = [a["status"] for a in row.get("attempts", []) if a["status"] != "ok"]
            note = f"  (attempts that failed first: {bad})" if bad and not row["error"] else ""
            if row["error"]:
                print(f"  {method:4s}/{batching:4s}  FAILED: {row['error']}", flush=True)
            else:
                print(f"  {method:4s}/{batching:4s}  compile {row['compile_seconds']:6.2f} s  solve {row['solve_seconds']:7.3f} s  "
                      f"converged {row['converged_fraction']:.3f}  max|Phi| {row['max_constraint_residual']:.1e}{note}", flush=True)

    q_ref = qs.get(REFERENCE)
    for row in rows:
        q = qs.get((row["method"], row["batching"]))
        row["max_dq_vs_ref"] = float(np.nanmax(np.abs(q - q_ref))) if (q is not None and q_ref is not None) else float("nan")

    # ---------------------------------------------------------------- SLSQP reference
    frames = _sample_frames(F, args.slsqp_frames)
    slsqp = None
    if frames.size:
        print(f"  SLSQP on {frames.size} frames ...", flush=True)
        # this process has no parent to kill it: if the (eager) initial guess wedges XLA, say so and exit
        if args.timeout:
            faulthandler.dump_traceback_later(args.timeout * (1 + max(0, args.busy_retries)), exit=True)
        slsqp_others, s, slsqp_other = [], None, None
        for _ in range(1 + max(0, args.busy_retries)):
            slsqp_meter = CpuMeter()
            s_try = run_slsqp(model, markers, frames, args.slsqp_ftol, args.slsqp_maxiter)
            other = slsqp_meter.other_fraction()
            slsqp_others.append(other)
            if s is None or (other or 0.0) < (slsqp_other or 0.0):
                s, slsqp_other = s_try, other
            if (other or 0.0) <= BUSY_FRACTION:
                break
            print(f"  SLSQP: other processes used {100 * other:.0f}% of the CPUs; re-running", flush=True)
        faulthandler.cancel_dump_traceback_later()
        ref = s.pop("ref")
        secs = np.array([i["seconds"] for i in s["info"]])
        nit = np.array([i["nit"] for i in s["info"]])
        cres = np.array([i["constraint_residual"] for i in s["info"]])
        ok = np.array([i["success"] for i in s["info"]]) & (cres <= CONSTRAINT_TOL)
        f_s = s["objective"]
        slsqp = {
            "frames": s["frames"],
            "ftol": args.slsqp_ftol,
            "maxiter": args.slsqp_maxiter,
            "compile_seconds": s["compile_seconds"],
            "ms_per_frame": 1e3 * float(secs.mean()),
            "ms_per_frame_median": 1e3 * float(np.median(secs)),
            "ms_per_frame_max": 1e3 * float(secs.max()),
            "frames_per_second": 1.0 / float(secs.mean()),
            "max_steps": int(nit.max()),
            "mean_steps": float(nit.mean()),
            "mean_nfev": float(np.mean([i["nfev"] for i in s["info"]])),
            "converged_fraction": float(ok.mean()),
            "max_constraint_residual": float(cres.max()),
            "messages": {m: int(sum(i["message"] == m for i in s["info"])) for m in sorted({i["message"] for i in s["info"]})},
            "objective": f_s.tolist(),
            "per_frame": s["info"],
            "other_cpu_fraction": slsqp_other,
            "other_cpu_fraction_attempts": slsqp_others,
        }
        if q_ref is not None:
            slsqp["max_dq_vs_ref"] = float(np.nanmax(np.abs(s["q"] - q_ref[frames])))
        # every gojax row against SLSQP on the same frames
        for row in rows:
            q = qs.get((row["method"], row["batching"]))
            if q is None:
                row.update(rel_objective_diff_vs_slsqp=float("nan"), speedup_vs_slsqp=float("nan"))
                continue
            f_g = np.array([ref.objective(q[k], markers[k]) for k in frames])
            rel = (f_g - f_s) / np.abs(f_s)
            row["rel_objective_diff_vs_slsqp"] = float(np.nanmax(rel))  # > 0: gojax worse somewhere
            row["rel_objective_diff_vs_slsqp_min"] = float(np.nanmin(rel))
            row["max_dq_vs_slsqp"] = float(np.nanmax(np.abs(q[frames] - s["q"])))
            row["speedup_vs_slsqp"] = slsqp["ms_per_frame"] / row["ms_per_frame"]
            row["speedup_vs_slsqp_median"] = slsqp["ms_per_frame_median"] / row["ms_per_frame"]
        if q_ref is not None:
            f_ref = np.array([ref.objective(q_ref[k], markers[k]) for k in frames])
            rel = (f_ref - f_s) / np.abs(f_s)
            slsqp["rel_objective_diff_ref_minus_slsqp"] = {
                "min": float(np.min(rel)), "median": float(np.median(rel)), "max": float(np.max(rel))
            }

    load_end = _loadavg()
    info = machine_info()
    info["loadavg_start"], info["loadavg_end"] = load_start, load_end
    info["other_cpu_fraction_before"] = other_at_start
    info["other_cpu_fraction_during"] = run_meter.other_fraction()
    checks = []
    for row in rows:
        name = f"{row['method']}/{row['batching']}"
        bad = [a for a in row.get("attempts", []) if a["status"] != "ok"]
        if row["error"]:
            checks.append(f"{name}: failed ({row['error']})")
            continue
        if bad:
            checks.append(f"{name}: {len(bad)} of {len(row['attempts'])} attempts " + ", ".join(
                f"{'hung (killed after %.0f s)' % a['wall_seconds'] if a['status'] == 'timeout' else 'crashed'}" for a in bad)
                + "; the numbers are from a clean attempt in a fresh process")
        if row["converged_fraction"] < 1.0:
            checks.append(f"{name}: {row['n_not_converged']} frames not converged {row['result_counts']}")
        if not row["max_constraint_residual"] <= CONSTRAINT_TOL:
            checks.append(f"{name}: max constraint residual {row['max_constraint_residual']:.2e} > {CONSTRAINT_TOL:g}")
    if slsqp is not None and slsqp["converged_fraction"] < 1.0:
        checks.append(f"SLSQP: converged on {slsqp['converged_fraction']:.0%} of its frames {slsqp['messages']}")
    busy = [(f"{r['method']}/{r['batching']}", r.get("other_cpu_fraction")) for r in rows]
    if slsqp is not None:
        busy.append(("SLSQP", slsqp["other_cpu_fraction"]))
    busy = [(n, x) for n, x in busy if x is not None and x > BUSY_FRACTION]
    if busy:
        checks.append("other processes used the CPUs while timing ("
                      + ", ".join(f"{n}: {100 * x:.0f}%" for n, x in busy) + "); those timings are inflated")

    result = {
        "benchmark": "core",
        "date": started.isoformat(timespec="seconds"),
        "machine": info,
        "config": {
            "model": args.model, "frames": F, "noise_mm": args.noise_mm, "sta_mm": args.sta_mm, "seed": args.seed,
            "repeats": args.repeats, "isolated_processes": not args.in_process, "timeout_seconds": args.timeout,
            "retries": args.retries, "n_markers": model.n_markers, "n_coordinates": 12 * model.n_segments,
            "n_constraints": model.n_constraints,
            "markers_sha256": hashlib.sha256(np.ascontiguousarray(markers, dtype=np.float64).tobytes()).hexdigest(),
            "reference": "/".join(REFERENCE), "constraint_tol": CONSTRAINT_TOL,
        },
        "rows": [{k: v for k, v in r.items() if k != "traceback"} | ({"traceback": r["traceback"]} if r.get("traceback") else {}) for r in rows],
        "slsqp": slsqp,
        "checks": checks,
        "total_wall_seconds": time.perf_counter() - t_start,
    }
    md = to_markdown(result)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "core.json").write_text(json.dumps(_json_safe(result), indent=2) + "\n")
    (args.out / "core.md").write_text(md)
    print()
    print(md)
    print(f"wrote {args.out / 'core.json'} and {args.out / 'core.md'} ({result['total_wall_seconds']:.0f} s)")
    return 0


# --------------------------------------------------------------------------- Markdown


def _g(x, fmt):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return format(x, fmt)


def _pct(x):
    return None if x is None else 100.0 * x


def to_markdown(r) -> str:
    c, m, s = r["config"], r["machine"], r["slsqp"]
    lines = [
        f"### Core benchmark, {r['date'][:10]}",
        "",
        f"Synthetic {c['model']} trial, {c['frames']} frames, noise {c['noise_mm']:g} mm, STA {c['sta_mm']:g} mm "
        f"(seed {c['seed']}; {c['n_markers']} markers, {c['n_coordinates']} coordinates, {c['n_constraints']} constraints). "
        f"Machine: {m['cpu_model']}, {m['cpus_usable'] or m['cpu_count']} CPUs, {m['platform']}; "
        f"jax {m['jax']} ({m['jax_backend']}), optimistix {m['optimistix']}, scipy {m['scipy']}; "
        f"gojax {m['gojax']} at {m['git_commit']}{' (src modified)' if m['src_modified'] else ''}. "
        f"Other processes used {_g(_pct(m.get('other_cpu_fraction_during')), '.0f')}% of the CPUs during the run. "
        f"Solve = best of {c['repeats']}; max |q − q_ref| against {c['reference']}.",
        "",
        "| method | batching | compile s | solve s | ms/frame | frames/s | max steps | mean steps | converged | "
        "max abs Phi | max abs(q − q_ref) | max rel Δf vs SLSQP | × SLSQP speed |",
        "|---|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for row in r["rows"]:
        if row["error"]:
            lines.append(f"| {row['method']} | {row['batching']} | FAILED: {row['error'][:120]} |" + " |" * 10)
            continue
        lines.append(
            f"| {row['method']} | {row['batching']} | {row['compile_seconds']:.2f} | {row['solve_seconds']:.3f} | "
            f"{row['ms_per_frame']:.3f} | {row['frames_per_second']:.0f} | {row['max_steps']} | {row['mean_steps']:.2f} | "
            f"{row['converged_fraction']:.3f} | {row['max_constraint_residual']:.1e} | {_g(row.get('max_dq_vs_ref'), '.1e')} | "
            f"{_g(row.get('rel_objective_diff_vs_slsqp'), '.1e')} | {_g(row.get('speedup_vs_slsqp'), '.0f')} |"
        )
    if s is not None:
        rel = s.get("rel_objective_diff_ref_minus_slsqp", {})
        lines.append(
            f"| SLSQP (scipy, per frame) | {len(s['frames'])} frames | {s['compile_seconds']:.2f} | – | "
            f"{s['ms_per_frame']:.1f} | {s['frames_per_second']:.0f} | {s['max_steps']} | {s['mean_steps']:.1f} | "
            f"{s['converged_fraction']:.3f} | {s['max_constraint_residual']:.1e} | {_g(s.get('max_dq_vs_ref'), '.1e')} | 0 | 1 |"
        )
        lines += [
            "",
            f"SLSQP (ftol {s['ftol']:g}, maxiter {s['maxiter']}, from gojax's marker-based initial guess) on "
            f"{len(s['frames'])} evenly spaced frames: {s['ms_per_frame']:.1f} ms/frame mean, "
            f"{s['ms_per_frame_median']:.1f} median, {s['ms_per_frame_max']:.1f} max; "
            f"{s['mean_steps']:.1f} iterations and {s['mean_nfev']:.1f} objective evaluations per frame on average; "
            f"exit messages {s['messages']}. "
            + (f"Relative objective difference (kkt/map − SLSQP)/SLSQP over those frames: min {rel['min']:.1e}, "
               f"median {rel['median']:.1e}, max {rel['max']:.1e}." if rel else ""),
        ]
    if r["checks"]:
        lines += ["", "**Checks failed:**", ""] + [f"- {x}" for x in r["checks"]]
    else:
        lines += ["", f"Checks: every frame of every method converged, max |Phi| <= {c['constraint_tol']:g}."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
