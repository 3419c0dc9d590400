"""Peer benchmark: gojax's whole-trial solve against two per-frame scipy solvers, side by side.

    python benchmarks/bench_peers.py                          # SSS and PPS, 1000 frames, noise 1 mm, STA 5 mm
    python benchmarks/bench_peers.py --method all             # every gojax method (gojax.solver.METHODS)
    python benchmarks/bench_peers.py --method kkt --models PPS --peer-frames 10

For each joint model (default SSS and PPS) it builds
``gj.synthetic.walking_trial(joints=MODEL, n_frames=1000, noise_mm=1, sta_mm=5, seed=0)`` and,
each in a fresh Python process (killed and retried if it hangs, see README "Known problems"):

* gojax (``--method``, default: ``SolverSettings()``'s default; ``all`` or a comma list for
  several): the first ``gj.solve`` call on the whole trial (compile + solve), then the best
  of ``--repeats`` further calls (``jax.block_until_ready``), the converged count and the
  max constraint residual;
* scipy SLSQP, one frame at a time (``reference_slsqp.SlsqpReference``), on
  ``--peer-frames`` evenly spaced frames;
* scipy ``least_squares`` (MINPACK Levenberg-Marquardt) on the markers plus a quadratic
  penalty ``sqrt(mu) Phi`` for an increasing penalty sequence, each stage warm-started from
  the last (``--penalties``, default 1e4, 1e7, 1e10, 1e13, 1e16;
  ``reference_slsqp.PenaltyReference``), on the same frames. A finite penalty leaves
  ``Phi ~ lambda / mu``: the constraint residual it reaches is reported, never assumed.

Both scipy peers start from gojax's marker-based initial guess and get their gradients and
Jacobians from JAX (jitted once; that compile time is reported apart from ms/frame). They
run with ``OPENBLAS_NUM_THREADS=1`` (``--blas-threads``): on this 2-CPU machine, shared
with other processes, multi-threaded OpenBLAS made a 90x48 SVD take 50 ms instead of
0.4 ms and SLSQP 10-30x slower.

Reported: ms/frame (mean and median over the sampled frames for the peers; the whole-trial
solve time / frames for gojax), the relative objective difference
``(f_gojax - f_peer) / f_peer`` on the sampled frames (> 0: gojax higher), max |q - q_peer|,
and the speed ratios peer ms/frame / gojax ms/frame (mean- and median-based).

Writes ``benchmarks/results/peers.json`` and ``peers.md`` (or ``--out DIR``) and prints the
Markdown table. This module also holds the subprocess helpers that ``bench_scaling.py`` and
``bench_compile.py`` import (``run_child``, ``save_trial_markers``, ``memory_status``).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import faulthandler
import json
import os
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

from bench_core import BUSY_FRACTION, CpuMeter, _json_safe, _loadavg, _sample_frames, _tail, machine_info  # noqa: E402

CONSTRAINT_TOL = 1e-10
DEFAULT_PENALTIES = "1e4,1e7,1e10,1e13,1e16"
BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


# --------------------------------------------------------------------------- shared helpers (imported by the other scripts)


def memory_status() -> dict:
    """This process's memory, MiB: ``peak_rss`` (VmHWM, /proc/self/status), ``rss`` (VmRSS)
    and ``ru_maxrss`` (getrusage, the same peak on Linux)."""
    out = {}
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            key, _, val = line.partition(":")
            if key in ("VmHWM", "VmRSS"):
                out["peak_rss_mib" if key == "VmHWM" else "rss_mib"] = int(val.split()[0]) / 1024.0
    except OSError:
        pass
    out["ru_maxrss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def source_digest() -> str:
    """SHA-256 (first 12 hex digits) of gojax's own source files, as imported by this process:
    a benchmark whose rows saw different digests ran while the sources were being edited."""
    import hashlib

    import gojax

    h = hashlib.sha256()
    for f in sorted(Path(gojax.__file__).resolve().parent.rglob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def digest_check(rows) -> list:
    """A "Checks failed" line when the rows saw different gojax sources."""
    seen = sorted({r.get("gojax_source") for r in rows if r.get("gojax_source")})
    if len(seen) > 1:
        return [f"gojax's sources changed while the benchmark ran ({len(seen)} versions: {', '.join(seen)}); "
                "rows measured on different versions are not comparable"]
    return []


def child_env(blas_threads: int | None = None, set_vars: dict | None = None, unset=()) -> dict:
    """The environment of a child process: ``blas_threads`` (if > 0) in the BLAS/OpenMP
    thread variables, ``set_vars`` added, ``unset`` removed."""
    env = dict(os.environ)
    if blas_threads:
        for v in BLAS_VARS:
            env[v] = str(blas_threads)
    for k in unset:
        env.pop(k, None)
    env.update(set_vars or {})
    return env


def run_child(script, spec: dict, timeout: float, retries: int, env=None, label: str = ""):
    """Run ``python SCRIPT --worker JSON --worker-out DIR`` in a fresh process.

    The worker writes ``DIR/result.json`` (a dict; ``"error"`` set if it caught an
    exception) and optionally ``DIR/arrays.npz``. A process still running after
    ``timeout`` seconds is killed (its faulthandler stack kept) and the run retried up to
    ``retries`` times; a genuine exception is not retried.

    Returns ``(result or None, arrays dict, attempts list)``."""
    attempts = []
    for _ in range(1 + max(0, retries)):
        with tempfile.TemporaryDirectory(prefix="gojax-bench-") as tmp:
            spec_run = dict(spec, timeout=timeout)
            cmd = [sys.executable, str(Path(script).resolve()), "--worker", json.dumps(spec_run), "--worker-out", tmp]
            t0 = time.perf_counter()
            proc = None
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout or None, env=env)
                stderr = _tail(proc.stderr)
            except subprocess.TimeoutExpired as exc:  # subprocess.run kills the child
                stderr = _tail(exc.stderr)
            wall = time.perf_counter() - t0
            result, arrays = None, {}
            rp = Path(tmp) / "result.json"
            if proc is not None and rp.exists():
                result = json.loads(rp.read_text())
                ap = Path(tmp) / "arrays.npz"
                if ap.exists():
                    with np.load(ap) as z:
                        arrays = {k: z[k] for k in z.files}
        if proc is None:
            status = "timeout"
        elif proc.returncode == 0 and result is not None and not result.get("error"):
            status = "ok"
        else:
            status = "error"
        attempts.append({"status": status, "wall_seconds": wall, "returncode": None if proc is None else proc.returncode,
                         "stderr_tail": "" if status == "ok" else stderr})
        if status == "ok":
            return result, arrays, attempts
        if result is not None and result.get("error"):
            print(f"  {label}: FAILED: {result['error']}", flush=True)
            return result, arrays, attempts  # an exception in the worker: retrying will not help
        what = f"hung (killed after {wall:.0f} s)" if status == "timeout" else f"crashed (rc {proc.returncode})"
        print(f"  {label}: attempt {len(attempts)} {what}", flush=True)
    return None, {}, attempts


def worker_start(spec: dict):
    """In a worker: leave a Python stack on stderr shortly before the parent kills us."""
    if spec.get("timeout"):
        faulthandler.dump_traceback_later(max(1.0, float(spec["timeout"]) - 5.0), exit=False)


def worker_finish(out_dir, result: dict, arrays: dict | None = None) -> int:
    out = Path(out_dir)
    if arrays:
        np.savez(out / "arrays.npz", **arrays)
    (out / "result.json").write_text(json.dumps(_json_safe(result)))
    return 0 if not result.get("error") else 1


def trial_markers(joints, n_frames, noise_mm, sta_mm, seed, tile=None):
    """Markers ``[F, M, 3]`` (metres, in the model's marker order) of a synthetic gait trial.

    ``tile=None``: ``gj.synthetic.walking_trial(joints, n_frames, noise_mm, sta_mm, seed)``
    itself. ``tile=T``: one noise-free ``T``-frame trial (with its STA, seed ``seed``)
    repeated to ``n_frames`` frames, each repetition getting its own white noise
    (``numpy.random.default_rng([seed, k])``); with the default 100 Hz and 0.9 Hz cadence a
    1000-frame tile is exactly 9 gait cycles, so the tiles join without a jump. (For the
    parallel-mechanism models, ``walking_trial`` recompiles its passive-path solve for
    every new ``n_frames`` (13-23 s here), and with 10,000 or 100,000 frames it did not
    return.)
    Returns ``(markers, labels, info)``."""
    import gojax as gj

    if tile is None or n_frames <= 0:
        model, trial, _ = gj.synthetic.walking_trial(joints=joints, n_frames=n_frames, noise_mm=noise_mm, sta_mm=sta_mm,
                                                     seed=seed)
        return np.asarray(trial.select(model.marker_labels), dtype=float), model.marker_labels, {"tiled": False}
    model, trial, _ = gj.synthetic.walking_trial(joints=joints, n_frames=tile, noise_mm=0.0, sta_mm=sta_mm, seed=seed)
    base = np.asarray(trial.select(model.marker_labels), dtype=float)
    n_tiles = -(-n_frames // tile)
    out = np.empty((n_tiles * tile,) + base.shape[1:])
    for k in range(n_tiles):
        noise = np.random.default_rng([seed, k]).normal(scale=1e-3 * noise_mm, size=base.shape)
        out[k * tile:(k + 1) * tile] = base + noise
    return out[:n_frames], model.marker_labels, {"tiled": True, "tile": tile, "n_tiles": n_tiles}


def save_trial_markers(script, path, joints, n_frames, noise_mm, sta_mm, seed, tile=None, timeout=600.0, retries=1):
    """Generate :func:`trial_markers` in a fresh process (it can hang, see README) and save
    them to ``path`` (``.npy``, in the model's marker order). Returns the info dict."""
    spec = {"task": "data", "path": str(path), "joints": joints, "n_frames": n_frames, "noise_mm": noise_mm,
            "sta_mm": sta_mm, "seed": seed, "tile": tile}
    t0 = time.perf_counter()
    res, _, attempts = run_child(script, spec, timeout, retries, label=f"data {joints} {n_frames}")
    if res is None or res.get("error"):
        raise RuntimeError(f"could not generate the {joints} trial: {res and res.get('error')} {attempts[-1]['stderr_tail'][-1500:]}")
    res["wall_seconds"] = time.perf_counter() - t0
    res["attempts"] = len(attempts)
    return res


def data_worker(spec):
    t0 = time.perf_counter()
    markers, labels, info = trial_markers(spec["joints"], spec["n_frames"], spec["noise_mm"], spec["sta_mm"], spec["seed"],
                                          spec.get("tile"))
    np.save(spec["path"], markers)
    return {"error": None, "shape": list(markers.shape), "labels": list(labels), "seconds": time.perf_counter() - t0, **info}


def load_problem(spec):
    """``(model, markers)`` in a worker, from ``spec["joints"]`` and ``spec["data"]``."""
    import gojax as gj

    model = gj.synthetic.subject_model(spec["joints"], "right")
    markers = np.load(spec["data"], mmap_mode="r")
    n = spec.get("n_frames")
    markers = np.array(markers[:n] if n else markers, dtype=float)
    if markers.shape[1] != model.n_markers:
        raise ValueError(f"markers have {markers.shape[1]} markers, the {spec['joints']} model {model.n_markers}")
    return model, markers


def solver_settings(method=None, batching=None):
    import gojax as gj

    kw = {k: v for k, v in (("method", method), ("batching", batching)) if v}
    return gj.SolverSettings(**kw)


def resolve_methods(text):
    """``None``/"" -> [None] (the settings default); "all" -> gojax.solver.METHODS; else a comma
    list, in which "default" stands for the settings default."""
    import gojax as gj

    if not text:
        return [None]
    if text == "all":
        return list(gj.solver.METHODS)
    return [None if m.strip() == "default" else m.strip() for m in text.split(",") if m.strip()]


def solution_summary(sol) -> dict:
    import gojax as gj

    res = np.asarray(sol.result)
    cres = np.asarray(sol.constraint_residual, dtype=float)
    steps = np.asarray(sol.steps)
    mr = np.asarray(sol.marker_residual, dtype=float)
    return {
        "n_frames": int(res.shape[0]),
        "converged": int(np.sum(np.asarray(sol.converged))),
        "result_counts": {gj.RESULT_NAMES.get(int(c), str(int(c))): int(np.sum(res == c)) for c in np.unique(res)},
        "fallback_frames": int(np.sum(np.asarray(sol.used_fallback))) if hasattr(sol, "used_fallback") else None,
        "max_constraint_residual": float(np.nanmax(cres)) if np.any(np.isfinite(cres)) else None,
        "max_steps": int(steps.max()),
        "mean_steps": float(steps.mean()),
        "marker_rms_mm": float(1e3 * np.sqrt(np.nanmean(mr**2))) if np.any(np.isfinite(mr)) else None,
    }


def timed_solves(model, markers, settings, repeats, max_timed_seconds=None):
    """First ``gj.solve`` call, then up to ``repeats`` more (stopping early once their total
    exceeds ``max_timed_seconds``); every call is blocked on. Returns
    ``(solution, first_seconds, [later seconds])``."""
    import jax

    import gojax as gj

    t0 = time.perf_counter()
    sol = gj.solve(model, markers, settings)
    jax.block_until_ready(sol.q)
    first = time.perf_counter() - t0
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        sol = gj.solve(model, markers, settings)
        jax.block_until_ready(sol.q)
        times.append(time.perf_counter() - t0)
        if max_timed_seconds is not None and sum(times) >= max_timed_seconds:
            break
    return sol, first, times


# --------------------------------------------------------------------------- workers


def gojax_worker(spec):
    model, markers = load_problem(spec)
    settings = solver_settings(spec.get("method"), spec.get("batching"))
    meter = CpuMeter()
    sol, first, times = timed_solves(model, markers, settings, spec["repeats"])
    best = min(times)
    F = markers.shape[0]
    row = {
        "error": None,
        "method": settings.method,
        "batching": settings.batching,
        "first_call_seconds": first,
        "compile_seconds": max(first - best, 0.0),
        "solve_seconds": best,
        "solve_seconds_all": times,
        "ms_per_frame": 1e3 * best / F,
        "frames_per_second": F / best,
        "other_cpu_fraction": meter.other_fraction(),
        "memory": memory_status(),
        "gojax_source": source_digest(),
        **solution_summary(sol),
    }
    return row, {"q": np.asarray(sol.q)}


def peer_worker(spec):
    import jax.numpy as jnp

    from gojax.initial import initial_guess
    from reference_slsqp import PenaltyReference, SlsqpReference, frame_weights

    model, markers = load_problem(spec)
    frames = np.asarray(spec["frames"], dtype=int)
    mk = markers[frames]
    w = np.stack([frame_weights(model, m)[1] for m in mk])
    q0, determined = initial_guess(model, jnp.asarray(np.nan_to_num(mk)), jnp.asarray(w))
    q0, determined = np.asarray(q0), np.asarray(determined)
    if spec["task"] == "slsqp":
        ref = SlsqpReference(model)
        solve = lambda m, q: ref.solve(m, q, ftol=spec["ftol"], maxiter=spec["maxiter"])  # noqa: E731
    else:
        ref = PenaltyReference(model)
        solve = lambda m, q: ref.solve(m, q, penalties=spec["penalties"], method=spec["lsq_method"],  # noqa: E731
                                       tol=spec["tol"], max_nfev=spec["max_nfev"])
    meter = CpuMeter()
    qs, fs, infos = [], [], []
    for k, m, q_start in zip(frames, mk, q0):
        q, f, info = solve(m, q_start)
        info["frame"] = int(k)
        qs.append(q)
        fs.append(f)
        infos.append(info)
    other = meter.other_fraction()
    secs = np.array([i["seconds"] for i in infos])
    cres = np.array([i["constraint_residual"] for i in infos])
    nit = np.array([i["nit"] for i in infos])
    row = {
        "error": None,
        "solver": spec["task"],
        "frames": frames.tolist(),
        "compile_seconds": ref.compile_seconds,
        "ms_per_frame": 1e3 * float(secs.mean()),
        "ms_per_frame_median": 1e3 * float(np.median(secs)),
        "ms_per_frame_max": 1e3 * float(secs.max()),
        "ms_per_frame_min": 1e3 * float(secs.min()),
        "mean_iterations": float(nit.mean()),
        "max_iterations": int(nit.max()),
        "mean_nfev": float(np.mean([i["nfev"] for i in infos])),
        "success": int(sum(i["success"] for i in infos)),
        "feasible": int(np.sum(cres <= CONSTRAINT_TOL)),
        "max_constraint_residual": float(cres.max()),
        "median_constraint_residual": float(np.median(cres)),
        "messages": {msg: int(sum(i["message"] == msg for i in infos)) for msg in sorted({i["message"] for i in infos})},
        "initial_pose_determined": int(np.sum(np.all(determined, axis=-1))),
        "per_frame": infos,
        "objective": fs,
        "other_cpu_fraction": other,
        "blas_env": {v: os.environ.get(v) for v in BLAS_VARS},
        "gojax_source": source_digest(),
    }
    return row, {"q": np.stack(qs), "objective": np.asarray(fs)}


def worker(args):
    spec = json.loads(args.worker)
    worker_start(spec)
    try:
        if spec["task"] == "data":
            return worker_finish(args.worker_out, data_worker(spec))
        if spec["task"] == "gojax":
            row, arrays = gojax_worker(spec)
        else:
            row, arrays = peer_worker(spec)
        return worker_finish(args.worker_out, row, arrays)
    except Exception as exc:  # noqa: BLE001 -- report, never hide
        return worker_finish(args.worker_out, {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()})


# --------------------------------------------------------------------------- benchmark


def objectives(model, markers, q):
    """``f(q)`` per frame: ``1/2 sum_j w_j |m_j - N(n_j) Q|^2`` (NaN markers: weight 0)."""
    import gojax as gj

    m = np.asarray(markers, dtype=float)
    vis = np.all(np.isfinite(m), axis=-1)
    w = np.where(vis, np.asarray(model.marker_weights, dtype=float)[None, :], 0.0)
    r = np.where(vis[..., None], m, 0.0) - np.asarray(gj.model_markers(model, np.asarray(q, dtype=float)))
    return 0.5 * np.sum(w[..., None] * r**2, axis=(-1, -2))


def _stats(x):
    x = np.asarray(x, dtype=float)
    return {"min": float(np.min(x)), "median": float(np.median(x)), "max": float(np.max(x))} if x.size else None


def run_model(args, joints, workdir):
    import gojax as gj

    data = Path(workdir) / f"{joints}.npy"
    print(f"{joints}: generating the {args.frames}-frame trial ...", flush=True)
    data_info = save_trial_markers(__file__, data, joints, args.frames, args.noise_mm, args.sta_mm, args.seed,
                                   timeout=args.timeout, retries=args.retries)
    markers = np.load(data)
    model = gj.synthetic.subject_model(joints, "right")
    F = markers.shape[0]
    base = {"data": str(data), "joints": joints}
    gojax_rows, qs = [], {}
    for method in resolve_methods(args.method):
        spec = dict(base, task="gojax", method=method, batching=args.batching, repeats=args.repeats)
        label = f"{joints} gojax {method or 'default'}"
        row, arrays, attempts = run_child(__file__, spec, args.timeout, args.retries, label=label)
        row = row or {"error": f"hung or crashed in all {len(attempts)} attempts"}
        row.setdefault("method", method or "(default)")
        row["requested_method"] = method
        row["attempts"] = attempts
        gojax_rows.append(row)
        if not row.get("error"):
            qs[len(gojax_rows) - 1] = arrays["q"]
            print(f"  {label}: {row['method']}/{row['batching']} compile {row['compile_seconds']:.2f} s, solve "
                  f"{row['solve_seconds']:.3f} s ({row['ms_per_frame']:.3f} ms/frame), converged {row['converged']}/{F}, "
                  f"max|Phi| {row['max_constraint_residual']:.1e}", flush=True)

    frames = _sample_frames(F, args.peer_frames)
    peers = []
    peer_specs = []
    if frames.size and "slsqp" in args.peers:
        peer_specs.append(dict(base, task="slsqp", frames=frames.tolist(), ftol=args.slsqp_ftol, maxiter=args.slsqp_maxiter))
    if frames.size and "penalty" in args.peers:
        pens = [float(x) for x in args.penalties.split(",")]
        peer_specs.append(dict(base, task="penalty", frames=frames.tolist(), penalties=pens, lsq_method=args.lsq_method,
                               tol=args.lsq_tol, max_nfev=args.lsq_max_nfev))
    env = child_env(args.blas_threads)
    for spec in peer_specs:
        label = f"{joints} {spec['task']} ({frames.size} frames)"
        print(f"  {label} ...", flush=True)
        row, arrays, attempts = run_child(__file__, spec, args.timeout, args.retries, env=env, label=label)
        row = row or {"error": f"hung or crashed in all {len(attempts)} attempts", "solver": spec["task"]}
        row["attempts"] = attempts
        row["options"] = {k: v for k, v in spec.items() if k not in ("data", "joints", "frames", "task", "timeout")}
        if not row.get("error"):
            row["q"] = arrays["q"]
            print(f"  {label}: {row['ms_per_frame']:.1f} ms/frame mean, {row['ms_per_frame_median']:.1f} median, "
                  f"max|Phi| {row['max_constraint_residual']:.1e}", flush=True)
        peers.append(row)

    # agreement and speed ratios, per (gojax row, peer) pair
    pairs = []
    f_gojax = {i: objectives(model, markers[frames], q[frames]) for i, q in qs.items()}
    for p in peers:
        if p.get("error"):
            continue
        f_peer = np.asarray(p["objective"], dtype=float)
        for i, row in enumerate(gojax_rows):
            if i not in qs:
                continue
            rel = (f_gojax[i] - f_peer) / np.abs(f_peer)
            pairs.append({
                "gojax_method": row["method"], "gojax_row": i, "peer": p["solver"],
                "rel_objective_diff": _stats(rel),
                "max_abs_dq": float(np.nanmax(np.abs(qs[i][frames] - p["q"]))),
                "speed_ratio_mean": p["ms_per_frame"] / row["ms_per_frame"],
                "speed_ratio_median": p["ms_per_frame_median"] / row["ms_per_frame"],
            })
    for p in peers:
        p.pop("q", None)
    return {
        "model": joints, "frames": F, "n_markers": model.n_markers, "n_coordinates": 12 * model.n_segments,
        "n_constraints": model.n_constraints, "data": data_info, "peer_frames": frames.tolist(),
        "gojax": gojax_rows, "peers": peers, "pairs": pairs,
    }


def checks_for(results):
    checks, notes = [], []
    for r in results:
        for row in r["gojax"]:
            name = f"{r['model']} gojax {row.get('method')}"
            bad = [a for a in row.get("attempts", []) if a["status"] != "ok"]
            if row.get("error"):
                checks.append(f"{name}: failed ({row['error']})")
                continue
            if bad:
                checks.append(f"{name}: {len(bad)} of {len(row['attempts'])} attempts "
                              + ", ".join("hung" if a["status"] == "timeout" else "crashed" for a in bad)
                              + "; the numbers are from a clean attempt in a fresh process")
            if row["converged"] < row["n_frames"]:
                checks.append(f"{name}: {row['n_frames'] - row['converged']} frames not converged {row['result_counts']}")
            if not (row["max_constraint_residual"] is not None and row["max_constraint_residual"] <= CONSTRAINT_TOL):
                checks.append(f"{name}: max constraint residual {row['max_constraint_residual']} > {CONSTRAINT_TOL:g}")
        for p in r["peers"]:
            name = f"{r['model']} {p.get('solver')}"
            if p.get("error"):
                checks.append(f"{name}: failed ({p['error']})")
                continue
            n = len(p["frames"])
            if p["success"] < n:
                checks.append(f"{name}: scipy reported failure on {n - p['success']} of {n} frames {p['messages']}")
            if p["solver"] == "slsqp" and p["feasible"] < n:
                checks.append(f"{name}: max |Phi| > {CONSTRAINT_TOL:g} on {n - p['feasible']} of {n} frames")
            if p["solver"] == "penalty":
                notes.append(f"{name}: a quadratic penalty is never exactly feasible; with penalties "
                             f"{p['options']['penalties']} it reached max |Phi| {p['max_constraint_residual']:.1e} "
                             f"(median {p['median_constraint_residual']:.1e}), {p['feasible']} of {n} frames <= {CONSTRAINT_TOL:g}")
        checks += digest_check(r["gojax"] + r["peers"])
        busy = [(f"gojax {row.get('method')}", row.get("other_cpu_fraction")) for row in r["gojax"]]
        busy += [(p.get("solver"), p.get("other_cpu_fraction")) for p in r["peers"]]
        busy = [(n, x) for n, x in busy if x is not None and x > BUSY_FRACTION]
        if busy:
            checks.append(f"{r['model']}: other processes used the CPUs while timing ("
                          + ", ".join(f"{n}: {100 * x:.0f}%" for n, x in busy) + "); those timings are inflated")
    return checks, notes


# --------------------------------------------------------------------------- Markdown


def _g(x, fmt):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return format(x, fmt)


PEER_NAMES = {"slsqp": "scipy SLSQP (per frame)", "penalty": "scipy least_squares + penalty (per frame)"}


def to_markdown(res) -> str:
    c, m = res["config"], res["machine"]
    lines = [
        f"### Peer benchmark, {res['date'][:10]}",
        "",
        f"Synthetic trials ({', '.join(r['model'] for r in res['models'])}), {c['frames']} frames, noise {c['noise_mm']:g} mm, "
        f"STA {c['sta_mm']:g} mm, seed {c['seed']}. gojax: first call, then best of {c['repeats']} whole-trial solves. "
        f"scipy peers on {c['peer_frames']} evenly spaced frames, from gojax's marker-based initial guess, "
        f"BLAS threads {c['blas_threads'] or 'unset'}; SLSQP ftol {c['slsqp_ftol']:g}; least_squares ({c['lsq_method']}) "
        f"with penalties {c['penalties']}. Machine: {m['cpu_model']}, {m['cpus_usable'] or m['cpu_count']} CPUs; "
        f"jax {m['jax']} ({m['jax_backend']}), scipy {m['scipy']}; gojax {m['gojax']} at {m['git_commit']}"
        f"{' (src modified)' if m['src_modified'] else ''}. Other processes used "
        f"{_g(None if m.get('other_cpu_fraction_during') is None else 100 * m['other_cpu_fraction_during'], '.0f')}% of the CPUs.",
        "",
        "| model | solver | frames timed | compile s | solve s | ms/frame mean | ms/frame median | iterations mean | "
        "converged | max abs Phi |",
        "|---|---|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for r in res["models"]:
        for row in r["gojax"]:
            name = f"gojax {row.get('method')}/{row.get('batching', '')}"
            if row.get("error"):
                lines.append(f"| {r['model']} | {name} | FAILED: {row['error'][:100]} |" + " |" * 7)
                continue
            lines.append(
                f"| {r['model']} | {name} | {row['n_frames']} (whole trial) | {row['compile_seconds']:.2f} | "
                f"{row['solve_seconds']:.3f} | {row['ms_per_frame']:.3f} | – | {row['mean_steps']:.2f} | "
                f"{row['converged']}/{row['n_frames']} | {_g(row['max_constraint_residual'], '.1e')} |")
        for p in r["peers"]:
            name = PEER_NAMES.get(p.get("solver"), p.get("solver"))
            if p.get("error"):
                lines.append(f"| {r['model']} | {name} | FAILED: {p['error'][:100]} |" + " |" * 7)
                continue
            n = len(p["frames"])
            conv = f"{p['success']}/{n}" + (f" ({p['feasible']} with abs Phi <= {CONSTRAINT_TOL:g})" if p["feasible"] < n else "")
            lines.append(
                f"| {r['model']} | {name} | {n} (one by one) | {p['compile_seconds']:.2f} | – | {p['ms_per_frame']:.2f} | "
                f"{p['ms_per_frame_median']:.2f} | {p['mean_iterations']:.1f} | {conv} | {p['max_constraint_residual']:.1e} |")
    lines += [
        "",
        "Agreement and speed on the sampled frames (rel Δf = (f_gojax − f_peer) / f_peer; × = peer ms/frame ÷ gojax ms/frame):",
        "",
        "| model | gojax | peer | rel Δf min | rel Δf median | rel Δf max | max abs Δq | × (mean) | × (median) |",
        "|---|---|---|--:|--:|--:|--:|--:|--:|",
    ]
    for r in res["models"]:
        for pr in r["pairs"]:
            d = pr["rel_objective_diff"]
            lines.append(f"| {r['model']} | {pr['gojax_method']} | {pr['peer']} | {d['min']:.1e} | {d['median']:.1e} | "
                         f"{d['max']:.1e} | {pr['max_abs_dq']:.1e} | {pr['speed_ratio_mean']:.0f} | {pr['speed_ratio_median']:.0f} |")
    if res["notes"]:
        lines += [""] + [f"- {x}" for x in res["notes"]]
    if res["checks"]:
        lines += ["", "**Checks failed:**", ""] + [f"- {x}" for x in res["checks"]]
    else:
        lines += ["", f"Checks: every gojax frame converged with max abs Phi <= {CONSTRAINT_TOL:g}; every scipy run succeeded; "
                      "no process hung; no timing disturbed by other processes."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", default="SSS,PPS", help="joint models, comma-separated (default SSS,PPS)")
    p.add_argument("--frames", type=int, default=1000, help="frames of each synthetic trial (default 1000)")
    p.add_argument("--noise-mm", type=float, default=1.0, help="marker noise SD in mm (default 1)")
    p.add_argument("--sta-mm", type=float, default=5.0, help="peak soft-tissue artefact in mm (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--method", default=None,
                   help="gojax method(s): one, a comma list ('default' = SolverSettings()'s), or 'all' "
                        "(gojax.solver.METHODS); default: SolverSettings()'s")
    p.add_argument("--batching", default=None, help="gojax batching (default: SolverSettings()'s)")
    p.add_argument("--repeats", type=int, default=3, help="timed gojax solves after the first; best is kept (default 3)")
    p.add_argument("--peer-frames", type=int, default=40, help="evenly spaced frames solved by each scipy peer (default 40; 0 skips)")
    p.add_argument("--peers", default="slsqp,penalty", help="scipy peers to run (default slsqp,penalty)")
    p.add_argument("--slsqp-ftol", type=float, default=1e-15)
    p.add_argument("--slsqp-maxiter", type=int, default=1000)
    p.add_argument("--penalties", default=DEFAULT_PENALTIES,
                   help=f"increasing penalty sequence of the least_squares peer (default {DEFAULT_PENALTIES})")
    p.add_argument("--lsq-method", default="lm", help="least_squares method: lm (default), trf, dogbox")
    p.add_argument("--lsq-tol", type=float, default=1e-15, help="ftol = xtol = gtol of each least_squares stage (default 1e-15)")
    p.add_argument("--lsq-max-nfev", type=int, default=1000, help="residual evaluations per penalty stage (default 1000)")
    p.add_argument("--blas-threads", type=int, default=1,
                   help="OPENBLAS/OMP/MKL_NUM_THREADS of the scipy peers' processes (default 1; 0 leaves the environment alone)")
    p.add_argument("--timeout", type=float, default=300.0,
                   help="seconds before a child process is declared hung and killed (default 300; 0: none)")
    p.add_argument("--retries", type=int, default=1, help="re-runs of a child that hung or crashed (default 1)")
    p.add_argument("--out", type=Path, default=HERE / "results", help="output folder (default benchmarks/results)")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--worker-out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker(args)

    t_start = time.perf_counter()
    started = _dt.datetime.now().astimezone()
    load_start = _loadavg()
    meter = CpuMeter()
    results = []
    with tempfile.TemporaryDirectory(prefix="gojax-peers-") as workdir:
        for joints in [m.strip() for m in args.models.split(",") if m.strip()]:
            results.append(run_model(args, joints, workdir))
    info = machine_info()
    info["loadavg_start"], info["loadavg_end"] = load_start, _loadavg()
    info["other_cpu_fraction_during"] = meter.other_fraction()
    checks, notes = checks_for(results)
    res = {
        "benchmark": "peers",
        "date": started.isoformat(timespec="seconds"),
        "machine": info,
        "config": {
            "frames": args.frames, "noise_mm": args.noise_mm, "sta_mm": args.sta_mm, "seed": args.seed,
            "method": args.method, "batching": args.batching, "repeats": args.repeats, "peer_frames": args.peer_frames,
            "peers": args.peers, "slsqp_ftol": args.slsqp_ftol, "slsqp_maxiter": args.slsqp_maxiter,
            "penalties": args.penalties, "lsq_method": args.lsq_method, "lsq_tol": args.lsq_tol,
            "lsq_max_nfev": args.lsq_max_nfev, "blas_threads": args.blas_threads, "timeout_seconds": args.timeout,
            "retries": args.retries, "constraint_tol": CONSTRAINT_TOL,
        },
        "models": results,
        "checks": checks,
        "notes": notes,
        "total_wall_seconds": time.perf_counter() - t_start,
    }
    md = to_markdown(res)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "peers.json").write_text(json.dumps(_json_safe(res), indent=2) + "\n")
    (args.out / "peers.md").write_text(md)
    print()
    print(md)
    print(f"wrote {args.out / 'peers.json'} and {args.out / 'peers.md'} ({res['total_wall_seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
