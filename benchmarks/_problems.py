"""What the benchmark scripts solve, shared: synthetic trials, gojax solvers by name, the
summary of a :class:`gojax.Solution` and its checks, timed solves.

The measurements themselves (clocks, meters, workers, results) are in :mod:`_harness`.
gojax and jax are imported inside the functions: ``bench_compile.py`` times their import.
"""

from __future__ import annotations

import time

import numpy as np

import _harness as h

#: a frame is feasible when max abs Phi <= this (mixed units: m, m², unitless); gj.Solver()'s default
CONSTRAINT_TOL = 1e-10
#: gojax's methods by name (``--method``): ``auto`` is ``gj.Solver()`` (rigid SQP, then the
#: KKT-Newton and augmented-Lagrangian fallbacks where a frame needs them); ``sqp``, ``kkt``
#: and ``al`` run one method with no fallback.
METHODS = ("auto", "sqp", "kkt", "al")


# --------------------------------------------------------------------------- options


def add_trial_arguments(p, *, model="PPS", frames=1000, noise_mm=1.0, sta_mm=5.0, several=False):
    """``--model`` (``--models`` with ``several``), ``--frames`` (unless None), ``--noise-mm``, ``--sta-mm``, ``--seed``."""
    if several:
        p.add_argument(
            "--models", default=model, help=f"joint models, ankle-knee-hip, comma-separated (default {model})"
        )
    else:
        p.add_argument("--model", default=model, help=f"joint model, ankle-knee-hip (default {model})")
    if frames is not None:
        p.add_argument("--frames", type=int, default=frames, help=f"frames of the synthetic trial (default {frames})")
    p.add_argument("--noise-mm", type=float, default=noise_mm, help=f"marker noise SD in mm (default {noise_mm:g})")
    p.add_argument("--sta-mm", type=float, default=sta_mm, help=f"peak soft-tissue artefact in mm (default {sta_mm:g})")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and the artefact (default 0)")


def add_solver_arguments(p, *, several=False):
    """``--method`` (one of :data:`METHODS`; with ``several`` a comma list or ``all``) and ``--batching``."""
    what = "a comma list of " if several else "one of "
    p.add_argument(
        "--method",
        default="auto",
        help=f"gojax method: {what}{', '.join(METHODS)}"
        + (" or all" if several else "")
        + " (default auto, i.e. gj.Solver())",
    )
    p.add_argument(
        "--batching",
        default=None,
        help="batching of the per-frame methods kkt and al (vmap, map, scan; default KKTNewton's: map)",
    )


# --------------------------------------------------------------------------- solvers


def solver_for(method: str | None = None, batching: str | None = None, compilation: str = "optimised"):
    """The :class:`gojax.Solver` named by ``method`` (:data:`METHODS`); ``batching`` goes to
    the per-frame methods (KKT-Newton, augmented Lagrangian: the main one, or auto's fallbacks).
    ``compilation`` (:attr:`gojax.Solver.compilation`): "optimised" by default, the programs a
    tiered solve (the default) runs once they have paid for their compilation, which is what a
    timing after compilation measures; "tiered" for a first call as a user's."""
    import gojax as gj

    kw = {} if batching is None else {"batching": batching}
    method = method or "auto"
    c = {"compilation": compilation}
    if method == "auto":
        return gj.Solver(fallback=(gj.KKTNewton(**kw), gj.AugmentedLagrangian(**kw)), **c) if kw else gj.Solver(**c)
    if method == "sqp":
        return gj.Solver(fallback=(), **c)
    if method == "kkt":
        return gj.Solver(method=gj.KKTNewton(**kw), fallback=(), **c)
    if method == "al":
        return gj.Solver(method=gj.AugmentedLagrangian(**kw), fallback=(), **c)
    raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")


def resolve_methods(text) -> list:
    """``--method`` as a list of names: "all" is :data:`METHODS`, else a comma list."""
    if not text:
        return ["auto"]
    names = list(METHODS) if text == "all" else [m.strip() for m in text.split(",") if m.strip()]
    for m in names:
        solver_for(m)  # an unknown name fails here, before any worker starts
    return names


def describe_solver(solver) -> dict:
    """The settings of a :class:`gojax.Solver`, for the JSON and the tables."""
    return {
        "solver_method": type(solver.method).__name__,
        "solver_batching": getattr(solver.method, "batching", None),
        "solver_fallback": [type(f).__name__ for f in solver.fallback],
        "solver_padding": {"frames": solver.padding.frames, "marker_slots": solver.padding.marker_slots},
        "solver_compilation": solver.compilation,
    }


# --------------------------------------------------------------------------- data


def trial_markers(joints, n_frames, noise_mm, sta_mm, seed, tile=None):
    """Markers ``[F, M, 3]`` (metres, in the model's marker order) of a synthetic gait trial.

    ``tile=None``: ``gj.synthetic.walking_trial(joints, n_frames, noise_mm, sta_mm, seed)``
    itself. ``tile=T``: one noise-free ``T``-frame trial (with its STA, seed ``seed``)
    repeated to ``n_frames`` frames, each repetition with its own white noise
    (``numpy.random.default_rng([seed, k])``); at the default 100 Hz and 0.9 Hz cadence a
    1000-frame tile is exactly 9 gait cycles, so the tiles join without a jump. (For the
    parallel-mechanism models ``walking_trial`` recompiles its passive-path solve for each
    new ``n_frames``, and with 10,000 or 100,000 frames it did not return; see README.)
    Returns ``(markers, labels, info)``."""
    import gojax as gj

    if tile is None or n_frames <= 0:
        model, trial, _ = gj.synthetic.walking_trial(
            joints=joints, n_frames=n_frames, noise_mm=noise_mm, sta_mm=sta_mm, seed=seed
        )
        return np.asarray(trial.select(model.marker_labels), dtype=float), model.marker_labels, {"tiled": False}
    model, trial, _ = gj.synthetic.walking_trial(joints=joints, n_frames=tile, noise_mm=0.0, sta_mm=sta_mm, seed=seed)
    base = np.asarray(trial.select(model.marker_labels), dtype=float)
    n_tiles = -(-n_frames // tile)
    out = np.empty((n_tiles * tile,) + base.shape[1:])
    for k in range(n_tiles):
        noise = np.random.default_rng([seed, k]).normal(scale=1e-3 * noise_mm, size=base.shape)
        out[k * tile : (k + 1) * tile] = base + noise
    return out[:n_frames], model.marker_labels, {"tiled": True, "tile": tile, "n_tiles": n_tiles}


def data_task(spec) -> dict:
    """Worker task "data": :func:`trial_markers` saved to ``spec["path"]`` (``.npy``)."""
    import gojax as gj

    gj.configure(x64=True)
    t0 = time.perf_counter()
    markers, labels, info = trial_markers(
        spec["joints"], spec["n_frames"], spec["noise_mm"], spec["sta_mm"], spec["seed"], spec.get("tile")
    )
    np.save(spec["path"], markers)
    return {"shape": list(markers.shape), "labels": list(labels), "seconds": time.perf_counter() - t0, **info}


def save_trial_markers(script, path, args, joints, n_frames, tile=None, timeout=600.0) -> dict:
    """Generate :func:`trial_markers` (``args``: noise_mm, sta_mm, seed, retries) in a fresh
    process, with a timeout (it can hang, see README), into ``path``. Returns its info."""
    spec = {
        "task": "data",
        "path": str(path),
        "joints": joints,
        "n_frames": n_frames,
        "noise_mm": args.noise_mm,
        "sta_mm": args.sta_mm,
        "seed": args.seed,
        "tile": tile,
    }
    res, _, attempts = h.run_worker(
        script, spec, timeout=timeout, retries=args.retries, label=f"data {joints} {n_frames}"
    )
    if res is None or res.get("error"):
        tail = attempts[-1]["stderr_tail"][-1500:]
        raise RuntimeError(f"could not generate the {joints} trial: {res and res.get('error')} {tail}")
    return dict(res, wall_seconds=sum(a["wall_seconds"] for a in attempts), attempts=len(attempts))


def load_problem(spec, n_frames=None):
    """``(model, markers)`` in a worker: the synthetic subject's ``spec["joints"]`` model and
    the first ``n_frames`` (all: None) frames of ``spec["data"]``."""
    import gojax as gj

    model = gj.synthetic.subject_model(spec["joints"], "right")
    markers = np.load(spec["data"], mmap_mode="r")
    markers = np.array(markers[:n_frames] if n_frames else markers, dtype=float)
    if markers.shape[1] != model.n_markers:
        raise ValueError(f"markers have {markers.shape[1]} markers, the {spec['joints']} model {model.n_markers}")
    return model, markers


def sample_frames(n_frames: int, n_sample: int) -> np.ndarray:
    """Up to ``n_sample`` evenly spaced frame indices."""
    n = max(0, min(n_sample, n_frames))
    return np.unique(np.linspace(0, n_frames - 1, n).round().astype(int)) if n else np.zeros(0, dtype=int)


def initial_guesses(model, markers):
    """gojax's marker-based initial guess ``[F, S, 12]`` and, per frame and segment, whether
    the markers determined it (``[F, S]``): the start of the scipy references."""
    import jax.numpy as jnp

    from gojax.solver import initial_guess

    m = np.asarray(markers, dtype=float)
    visible = np.all(np.isfinite(m), axis=-1)
    w = np.where(visible, np.asarray(model.marker_weights, dtype=float)[None, :], 0.0)
    q0, determined = initial_guess(model, jnp.asarray(np.nan_to_num(m)), jnp.asarray(w))
    return np.asarray(q0), np.asarray(determined)


# --------------------------------------------------------------------------- solutions


def solution_summary(sols) -> dict:
    """Outcome of a :class:`gojax.Solution` (or of a list of them, pooled over their frames)."""
    import gojax as gj

    sols = sols if isinstance(sols, (list, tuple)) else [sols]

    def cat(name):  # [F] or [F, M] fields, frames of every solution in turn
        return np.concatenate([np.asarray(getattr(s, name)) for s in sols])

    res, steps = cat("result"), cat("steps")
    cres, mr = cat("constraint_residual").astype(float), cat("marker_residual").astype(float)
    return {
        "n_frames": int(res.shape[0]),
        "converged": int(np.sum(res == 0)),
        "result_counts": {gj.RESULT_NAMES.get(int(c), str(int(c))): int(np.sum(res == c)) for c in np.unique(res)},
        "fallback_frames": int(np.sum(cat("used_fallback"))),
        "max_constraint_residual": float(np.nanmax(cres)) if np.any(np.isfinite(cres)) else None,
        "max_steps": int(steps.max()),
        "mean_steps": float(steps.mean()),
        "marker_rms_mm": float(1e3 * np.sqrt(np.nanmean(mr**2))) if np.any(np.isfinite(mr)) else None,
    }


def summary_checks(name: str, row: dict) -> list:
    """ "Checks failed" lines of a :func:`solution_summary`: frames not converged, infeasible."""
    checks = []
    if row["converged"] < row["n_frames"]:
        checks.append(f"{name}: {row['n_frames'] - row['converged']} frames not converged {row['result_counts']}")
    if not (row["max_constraint_residual"] is not None and row["max_constraint_residual"] <= CONSTRAINT_TOL):
        checks.append(f"{name}: max constraint residual {row['max_constraint_residual']} > {CONSTRAINT_TOL:g}")
    return checks


def time_solve(solve, solver, n_frames: int, *, repeats: int, max_seconds=None):
    """Time ``solve()`` (gj.solve calls giving a Solution or a list) with
    :func:`_harness.time_call`: one warm-up call, then ``repeats`` timed ones.

    Returns ``(solution of the fastest call, row)``; the row has ``first_call_seconds``,
    ``compile_seconds`` (first − fastest), ``solve_seconds`` (fastest), their median and
    all, ms/frame, frames/s, the first call's :class:`gojax.Timing` (its own compile
    clock), the other processes' CPU share and this process's CPU seconds over all calls,
    the solver's settings, the solution's summary and the gojax source digest."""
    first = []

    def call():
        sol = solve()
        if not first:
            first.append([s.timing for s in sol] if isinstance(sol, list) else sol.timing)
        return sol

    meter = h.CpuMeter()
    t = h.time_call(call, warmup=1, repeats=repeats, max_seconds=max_seconds)
    return t.result, {
        "first_call_seconds": t.first_seconds,
        "compile_seconds": t.compile_seconds,
        "solve_seconds": t.min,
        "solve_seconds_median": t.median,
        "solve_seconds_all": t.seconds,
        "ms_per_frame": 1e3 * t.min / n_frames,
        "frames_per_second": n_frames / t.min,
        "first_call_timing": first[0],
        "timed_calls_other_cpu_fraction": t.other_cpu,
        "other_cpu_fraction": meter.other_fraction(),
        "cpu_seconds": meter.cpu(),
        "gojax_source": h.source_digest(),
        **describe_solver(solver),
        **solution_summary(t.result),
    }
