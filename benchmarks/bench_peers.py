"""Peer benchmark: gojax's whole-trial solve against two per-frame scipy solvers, side by side.

    python benchmarks/bench_peers.py                          # SSS and PPS, 1000 frames, noise 1 mm, STA 5 mm
    python benchmarks/bench_peers.py --method all             # every gojax method (auto, sqp, kkt, al)
    python benchmarks/bench_peers.py --method kkt --models PPS --peer-frames 10
    python benchmarks/bench_peers.py --quick                  # SSS, 100 frames, 1 repeat, 3 peer frames

For each joint model (default SSS and PPS) it builds
``gj.synthetic.walking_trial(joints=MODEL, n_frames=1000, noise_mm=1, sta_mm=5, seed=0)`` and,
each in a fresh Python process (``_harness.run_worker``: killed and retried if it hangs):

* gojax (``--method``: ``auto``, i.e. ``gj.Solver()``, by default; ``all`` or a comma list for
  several): the first ``gj.solve`` call on the whole trial (compile + solve), then the fastest
  of ``--repeats`` further calls (``_harness.time_call``), the converged count and the max
  constraint residual;
* scipy SLSQP, one frame at a time (``reference_slsqp.SlsqpReference``), on
  ``--peer-frames`` evenly spaced frames;
* scipy ``least_squares`` (MINPACK Levenberg-Marquardt) on the markers plus a quadratic
  penalty ``sqrt(mu) Phi`` for an increasing penalty sequence, each stage warm-started from
  the last (``--penalties``, default 1e4, 1e7, 1e10, 1e13, 1e16;
  ``reference_slsqp.PenaltyReference``), on the same frames. A finite penalty leaves
  ``Phi ~ lambda / mu``: the constraint residual it reaches is reported, never assumed.

Both scipy peers start from gojax's marker-based initial guess and get their gradients and
Jacobians from JAX (jitted once; that compile time is reported apart from ms/frame). They
run with ``OPENBLAS_NUM_THREADS=1`` (``--blas-threads``): on a 2-CPU machine shared with
other processes, multi-threaded OpenBLAS made a 90x48 SVD take 50 ms instead of 0.4 ms.

Reported: ms/frame (mean and median over the sampled frames for the peers; the whole-trial
solve time / frames for gojax), the relative objective difference
``(f_gojax - f_peer) / f_peer`` on the sampled frames (> 0: gojax higher), max |q - q_peer|,
and the speed ratios peer ms/frame / gojax ms/frame (mean- and median-based).

Writes ``benchmarks/results/peers.json`` and ``peers.md`` (or ``--out DIR``) and prints the
Markdown table.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

import _harness as h
import _problems as pb
import gojax as gj

DEFAULT_PENALTIES = "1e4,1e7,1e10,1e13,1e16"
QUICK = {"models": "SSS", "frames": 100, "repeats": 1, "peer_frames": 3}
PEER_NAMES = {"slsqp": "scipy SLSQP (per frame)", "penalty": "scipy least_squares + penalty (per frame)"}


# --------------------------------------------------------------------------- worker tasks


def gojax_task(spec):
    model, markers = pb.load_problem(spec)
    solver = pb.solver_for(spec["method"], spec.get("batching"))
    sol, row = pb.time_solve(
        lambda: gj.solve(model, markers, solver), solver, markers.shape[0], repeats=spec["repeats"]
    )
    return dict(row, method=spec["method"], batching=spec.get("batching"), memory=h.memory()), {"q": np.asarray(sol.q)}


def peer_task(spec):
    from reference_slsqp import PenaltyReference, SlsqpReference

    model, markers = pb.load_problem(spec)
    frames = np.asarray(spec["frames"], dtype=int)
    q0, determined = pb.initial_guesses(model, markers[frames])
    if spec["task"] == "slsqp":
        ref = SlsqpReference(model)
        kw = {"ftol": spec["ftol"], "maxiter": spec["maxiter"]}
    else:
        ref = PenaltyReference(model)
        kw = {
            "penalties": spec["penalties"],
            "method": spec["lsq_method"],
            "tol": spec["tol"],
            "max_nfev": spec["max_nfev"],
        }
    meter = h.CpuMeter()
    out = [ref.solve(markers[k], q0[i], **kw) for i, k in enumerate(frames)]
    other = meter.other_fraction()
    infos = [dict(info, frame=int(k)) for (_, _, info), k in zip(out, frames)]
    secs, nit = np.array([i["seconds"] for i in infos]), np.array([i["nit"] for i in infos])
    cres = np.array([i["constraint_residual"] for i in infos])
    messages = [i["message"] for i in infos]
    row = {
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
        "feasible": int(np.sum(cres <= pb.CONSTRAINT_TOL)),
        "max_constraint_residual": float(cres.max()),
        "median_constraint_residual": float(np.median(cres)),
        "messages": {m: messages.count(m) for m in sorted(set(messages))},
        "initial_pose_determined": int(np.sum(np.all(determined, axis=-1))),
        "per_frame": infos,
        "objective": [f for _, f, _ in out],
        "other_cpu_fraction": other,
        "cpu_seconds": meter.cpu(),
        "blas_env": {v: os.environ.get(v) for v in h.BLAS_VARS},
        "gojax_source": h.source_digest(),
    }
    return row, {"q": np.stack([q for q, _, _ in out])}


TASKS = {"data": pb.data_task, "gojax": gojax_task, "slsqp": peer_task, "penalty": peer_task}


# --------------------------------------------------------------------------- benchmark


def objectives(model, markers, q):
    """``f(q)`` per frame: ``1/2 sum_j w_j |m_j - N(n_j) Q|^2`` (NaN markers: weight 0)."""
    m = np.asarray(markers, dtype=float)
    vis = np.all(np.isfinite(m), axis=-1)
    w = np.where(vis, np.asarray(model.marker_weights, dtype=float)[None, :], 0.0)
    r = np.where(vis[..., None], m, 0.0) - np.asarray(gj.model_markers(model, np.asarray(q, dtype=float)))
    return 0.5 * np.sum(w[..., None] * r**2, axis=(-1, -2))


def _stats(x):
    x = np.asarray(x, dtype=float)
    return {"min": float(np.min(x)), "median": float(np.median(x)), "max": float(np.max(x))} if x.size else None


def _worker_row(args, spec, label, env=None):
    row, arrays, attempts = h.run_worker(
        __file__, spec, timeout=args.timeout, retries=args.retries, env=env, label=label
    )
    row = row or {"error": f"hung or crashed in all {len(attempts)} attempts"}
    return dict(row, attempts=attempts), arrays


def run_model(args, joints, workdir):
    data = Path(workdir) / f"{joints}.npy"
    print(f"{joints}: generating the {args.frames}-frame trial ...", flush=True)
    data_info = pb.save_trial_markers(__file__, data, args, joints, args.frames, timeout=args.timeout)
    markers = np.load(data)
    model = gj.synthetic.subject_model(joints, "right")
    F = markers.shape[0]
    base = {"data": str(data), "joints": joints}
    gojax_rows, qs = [], {}
    for method in pb.resolve_methods(args.method):
        label = f"{joints} gojax {method}"
        row, arrays = _worker_row(
            args, dict(base, task="gojax", method=method, batching=args.batching, repeats=args.repeats), label
        )
        gojax_rows.append(dict(row, method=method))
        if not row.get("error"):
            qs[len(gojax_rows) - 1] = arrays["q"]
            print(
                f"  {label}: compile {row['compile_seconds']:.2f} s, solve {row['solve_seconds']:.3f} s "
                f"({row['ms_per_frame']:.3f} ms/frame), converged {row['converged']}/{F}, "
                f"max|Phi| {row['max_constraint_residual']:.1e}",
                flush=True,
            )

    frames = pb.sample_frames(F, args.peer_frames)
    specs = []
    if frames.size and "slsqp" in args.peers:
        specs.append(dict(base, task="slsqp", frames=frames.tolist(), ftol=args.slsqp_ftol, maxiter=args.slsqp_maxiter))
    if frames.size and "penalty" in args.peers:
        specs.append(
            dict(
                base,
                task="penalty",
                frames=frames.tolist(),
                penalties=[float(x) for x in args.penalties.split(",")],
                lsq_method=args.lsq_method,
                tol=args.lsq_tol,
                max_nfev=args.lsq_max_nfev,
            )
        )
    peers = []
    for spec in specs:
        label = f"{joints} {spec['task']} ({frames.size} frames)"
        print(f"  {label} ...", flush=True)
        row, arrays = _worker_row(args, spec, label, env=h.child_env(args.blas_threads))
        row = dict(
            row,
            solver=spec["task"],
            options={k: v for k, v in spec.items() if k not in ("data", "joints", "frames", "task")},
        )
        if not row.get("error"):
            row["q"] = arrays["q"]
            print(
                f"  {label}: {row['ms_per_frame']:.1f} ms/frame mean, {row['ms_per_frame_median']:.1f} median, "
                f"max|Phi| {row['max_constraint_residual']:.1e}",
                flush=True,
            )
        peers.append(row)

    pairs = []  # agreement and speed ratios, per (gojax row, peer)
    f_gojax = {i: objectives(model, markers[frames], q[frames]) for i, q in qs.items()}
    for peer in (x for x in peers if not x.get("error")):
        f_peer = np.asarray(peer["objective"], dtype=float)
        for i, row in ((i, r) for i, r in enumerate(gojax_rows) if i in qs):
            pairs.append(
                {
                    "gojax_method": row["method"],
                    "gojax_row": i,
                    "peer": peer["solver"],
                    "rel_objective_diff": _stats((f_gojax[i] - f_peer) / np.abs(f_peer)),
                    "max_abs_dq": float(np.nanmax(np.abs(qs[i][frames] - peer["q"]))),
                    "speed_ratio_mean": peer["ms_per_frame"] / row["ms_per_frame"],
                    "speed_ratio_median": peer["ms_per_frame_median"] / row["ms_per_frame"],
                }
            )
    for peer in peers:
        peer.pop("q", None)
    return {
        "model": joints,
        "frames": F,
        "n_markers": model.n_markers,
        "n_coordinates": 12 * model.n_segments,
        "n_constraints": model.n_constraints,
        "data": data_info,
        "peer_frames": frames.tolist(),
        "gojax": gojax_rows,
        "peers": peers,
        "pairs": pairs,
    }


def checks_for(results):
    checks, notes = [], []
    for r in results:
        for row in r["gojax"]:
            name = f"{r['model']} gojax {row['method']}"
            checks += [c for c in [h.attempt_check(name, row["attempts"])] if c]
            checks += [f"{name}: failed ({row['error']})"] if row.get("error") else pb.summary_checks(name, row)
        for p in r["peers"]:
            name, n = f"{r['model']} {p['solver']}", len(r["peer_frames"])
            checks += [c for c in [h.attempt_check(name, p["attempts"])] if c]
            if p.get("error"):
                checks.append(f"{name}: failed ({p['error']})")
                continue
            if p["success"] < n:
                checks.append(f"{name}: scipy reported failure on {n - p['success']} of {n} frames {p['messages']}")
            if p["solver"] == "slsqp" and p["feasible"] < n:
                checks.append(f"{name}: max |Phi| > {pb.CONSTRAINT_TOL:g} on {n - p['feasible']} of {n} frames")
            if p["solver"] == "penalty":
                notes.append(
                    f"{name}: a quadratic penalty is never exactly feasible; with penalties "
                    f"{p['options']['penalties']} it reached max |Phi| {p['max_constraint_residual']:.1e} "
                    f"(median {p['median_constraint_residual']:.1e}), {p['feasible']} of {n} frames "
                    f"<= {pb.CONSTRAINT_TOL:g}"
                )
        checks += h.digest_check(r["gojax"] + r["peers"])
        checks += [
            f"{r['model']}: {c}"
            for c in h.busy_check(
                [(f"gojax {x['method']}", x.get("other_cpu_fraction")) for x in r["gojax"]]
                + [(x["solver"], x.get("other_cpu_fraction")) for x in r["peers"]]
            )
        ]
    return checks, notes


# --------------------------------------------------------------------------- Markdown

COLUMNS = [
    "model",
    "solver",
    "frames timed",
    "compile s",
    "solve s",
    "ms/frame mean",
    "ms/frame median",
    "iterations mean",
    "converged",
    "max abs Phi",
]
PAIR_COLUMNS = [
    "model",
    "gojax",
    "peer",
    "rel Δf min",
    "rel Δf median",
    "rel Δf max",
    "max abs Δq",
    "× (mean)",
    "× (median)",
]


def _gojax_cells(model, row):
    return [
        model,
        f"gojax {row['method']}",
        f"{row['n_frames']} (whole trial)",
        f"{row['compile_seconds']:.2f}",
        f"{row['solve_seconds']:.3f}",
        f"{row['ms_per_frame']:.3f}",
        "–",
        f"{row['mean_steps']:.2f}",
        f"{row['converged']}/{row['n_frames']}",
        h.fmt(row["max_constraint_residual"], ".1e"),
    ]


def _peer_cells(model, p):
    n = len(p["frames"])
    feasible = f" ({p['feasible']} with abs Phi <= {pb.CONSTRAINT_TOL:g})" if p["feasible"] < n else ""
    return [
        model,
        PEER_NAMES.get(p["solver"], p["solver"]),
        f"{n} (one by one)",
        f"{p['compile_seconds']:.2f}",
        "–",
        f"{p['ms_per_frame']:.2f}",
        f"{p['ms_per_frame_median']:.2f}",
        f"{p['mean_iterations']:.1f}",
        f"{p['success']}/{n}{feasible}",
        f"{p['max_constraint_residual']:.1e}",
    ]


def to_markdown(res) -> str:
    o = res["options"]
    body = []
    for r in res["models"]:
        body += [
            h.failed_row([r["model"], f"gojax {x['method']}"], x["error"], len(COLUMNS))
            if x.get("error")
            else _gojax_cells(r["model"], x)
            for x in r["gojax"]
        ]
        body += [
            h.failed_row([r["model"], PEER_NAMES.get(x["solver"], x["solver"])], x["error"], len(COLUMNS))
            if x.get("error")
            else _peer_cells(r["model"], x)
            for x in r["peers"]
        ]
    pairs = [
        [
            r["model"],
            x["gojax_method"],
            x["peer"],
            *(f"{x['rel_objective_diff'][k]:.1e}" for k in ("min", "median", "max")),
            f"{x['max_abs_dq']:.1e}",
            f"{x['speed_ratio_mean']:.0f}",
            f"{x['speed_ratio_median']:.0f}",
        ]
        for r in res["models"]
        for x in r["pairs"]
    ]
    lines = [
        f"### Peer benchmark, {res['date'][:10]}",
        "",
        f"Synthetic trials ({', '.join(r['model'] for r in res['models'])}), {o['frames']} frames, noise {o['noise_mm']:g} mm, "
        f"STA {o['sta_mm']:g} mm, seed {o['seed']}. gojax: first call, then fastest of {o['repeats']} whole-trial solves. "
        f"scipy peers on {o['peer_frames']} evenly spaced frames, from gojax's marker-based initial guess, BLAS threads "
        f"{o['blas_threads'] or 'unset'}; SLSQP ftol {o['slsqp_ftol']:g}; least_squares ({o['lsq_method']}) with penalties "
        f"{o['penalties']}. scipy {res['machine']['scipy']}. {h.machine_line(res['machine'])}",
        "",
        *h.table(COLUMNS, body, "ll" + "r" * (len(COLUMNS) - 2)),
        "",
        "Agreement and speed on the sampled frames (rel Δf = (f_gojax − f_peer) / f_peer; × = peer ms/frame ÷ gojax ms/frame):",
        "",
        *h.table(PAIR_COLUMNS, pairs, "lll" + "r" * (len(PAIR_COLUMNS) - 3)),
    ]
    lines += [""] + [f"- {x}" for x in res["notes"]] if res["notes"] else []
    lines += h.checks_lines(
        res["checks"],
        f"Checks: every gojax frame converged with max abs Phi <= {pb.CONSTRAINT_TOL:g}; "
        "every scipy run succeeded; no process hung; no timing disturbed by other processes.",
    )
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = h.parser(__doc__, timeout=300.0, repeats=3)
    pb.add_trial_arguments(p, model="SSS,PPS", frames=1000, noise_mm=1.0, sta_mm=5.0, several=True)
    pb.add_solver_arguments(p, several=True)
    add = p.add_argument
    add("--peer-frames", type=int, default=40, help="evenly spaced frames solved by each scipy peer (40; 0 skips)")
    add("--peers", default="slsqp,penalty", help="scipy peers to run (default slsqp,penalty)")
    add("--slsqp-ftol", type=float, default=1e-15)
    add("--slsqp-maxiter", type=int, default=1000)
    add("--penalties", default=DEFAULT_PENALTIES, help=f"increasing penalties of least_squares ({DEFAULT_PENALTIES})")
    add("--lsq-method", default="lm", help="least_squares method: lm (default), trf, dogbox")
    add("--lsq-tol", type=float, default=1e-15, help="ftol = xtol = gtol of each least_squares stage (1e-15)")
    add("--lsq-max-nfev", type=int, default=1000, help="residual evaluations per penalty stage (1000)")
    add("--blas-threads", type=int, default=1, help="BLAS/OpenMP threads of the scipy peers (1; 0: environment's)")
    args = h.parse(p, argv, QUICK)
    gj.configure(x64=True)
    if args.worker:
        return h.worker_main(args, TASKS)

    run = h.Run("peers", args)
    with tempfile.TemporaryDirectory(prefix="gojax-peers-") as workdir:
        results = [run_model(args, m.strip(), workdir) for m in args.models.split(",") if m.strip()]
    checks, notes = checks_for(results)
    run.finish({"constraint_tol": pb.CONSTRAINT_TOL, "models": results, "checks": checks, "notes": notes}, to_markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
