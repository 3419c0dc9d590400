"""Gradient benchmark: cost of a gradient through the whole-trial solve, and its accuracy.

    python benchmarks/bench_gradient.py                       # PPS, 200 frames, noise 1 mm, STA 5 mm, knee + ankle
    python benchmarks/bench_gradient.py --frames 1000 --fd none
    python benchmarks/bench_gradient.py --fd full             # central FD of every scalar parameter (slow)

For a synthetic trial it times, on the same jitted loss (the mean over frames of the
weighted squared marker residuals, mm^2, of ``gojax.solver.solve_arrays`` with ``gj.Solver()``,
or ``--solver kkt``: ``gj.Solver(method=gj.KKTNewton(), fallback=())``; see
``gojax.fitting.marker_loss``):

* ``forward``: the loss alone (one whole-trial solve);
* ``value_and_grad``: the loss and its gradient with respect to every fitted constant
  (the scaled parameters of ``gojax.fitting.parametrisation``), in reverse mode through the
  one implicit-differentiation rule ``gojax.solver.implicit_solution`` (the KKT conditions of
  every frame, one linear solve per frame);
* ``jacobian``: the fit's residual vector and its full Jacobian (one column per parameter) in
  forward mode through the same rule (what one Levenberg-Marquardt step of
  ``gojax.fitting.fit_mechanism`` costs).

Each timing is the best of ``--repeats`` calls after compilation, interleaved so that load
from other processes affects all alike. The acceptance check is value_and_grad / forward <= 3
with ``--solver kkt`` (the implicit rule reuses the KKT-Newton solve's per-frame linear
algebra); the default solver's rigid-segment SQP forward solve is so much cheaper (about 1 ms
for 50 SPS frames, against 40 ms for KKT-Newton) that its ratio is near 10, although its
value_and_grad is cheaper than the KKT-Newton forward solve alone.

``--fd directional`` (default) compares, for every constant, the derivative along a random
direction of that constant's parameters with a central finite difference (step ``--fd-step``
scaled units, ~mm); ``--fd full`` does it for every scalar parameter. The errors are relative
to the finite difference, with the largest gradient component as the floor
(``|g - fd| / max(|fd|, 1e-3 max|fd|)``) so that exactly-zero components (contact gauges) do not
divide by zero.

Writes ``benchmarks/results/gradient.json`` and ``gradient.md`` (or ``--out DIR``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import gojax as gj
from gojax.fitting import marker_loss, parametrisation
from gojax.fitting._losses import MarkerProblem, residuals
from gojax.solver import as_marker_array

HERE = Path(__file__).resolve().parent


def build(frames, model_name, noise, sta, seed, params):
    model, trial, truth = gj.synthetic.walking_trial(
        joints=model_name, n_frames=frames, noise_mm=noise, sta_mm=sta, seed=seed
    )
    markers = jnp.asarray(as_marker_array(trial, model))
    par = parametrisation(model, params)
    return model, markers, par


def timed(fn, *a, repeats=5):
    out = fn(*a)
    jax.block_until_ready(out)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*a))
        best = min(best, time.perf_counter() - t0)
    return out, best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--model", default="PPS")
    ap.add_argument("--noise-mm", type=float, default=1.0)
    ap.add_argument("--sta-mm", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--params", default="knee,ankle", help="comma-separated (see gojax.fitting.resolve_params)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--fd", choices=("none", "directional", "full"), default="directional")
    ap.add_argument("--fd-step", type=float, default=1e-4)
    ap.add_argument(
        "--solver",
        choices=("default", "kkt"),
        default="default",
        help="default: gj.Solver(); kkt: KKT-Newton alone (lax.map)",
    )
    ap.add_argument("--no-jacobian", action="store_true", help="skip the forward-mode Jacobian timing")
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args(argv)
    params = tuple(p for p in args.params.split(",") if p)
    gj.configure(x64=True)  # the jitted losses below run outside gojax's float64 guard
    solver = gj.Solver() if args.solver == "default" else gj.Solver(method=gj.KKTNewton(), fallback=())

    t0 = time.perf_counter()
    model, markers, par = build(args.frames, args.model, args.noise_mm, args.sta_mm, args.seed, params)
    print(
        f"{args.model}, {args.frames} frames, noise {args.noise_mm} mm, STA {args.sta_mm} mm: {par.n} parameters "
        f"({len(par.consts)} constants), built in {time.perf_counter() - t0:.1f} s",
        flush=True,
    )

    def loss(p):
        return marker_loss(par.apply(model, p), markers, solver)

    f_fwd = jax.jit(loss)
    f_vg = jax.jit(jax.value_and_grad(loss))
    p0 = jnp.zeros(par.n)
    t0 = time.perf_counter()
    jax.block_until_ready(f_fwd(p0))
    c_fwd = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(f_vg(p0))
    c_vg = time.perf_counter() - t0
    # interleaved timing
    t_fwd, t_vg = np.inf, np.inf
    for _ in range(args.repeats):
        _, t = timed(f_fwd, p0, repeats=1)
        t_fwd = min(t_fwd, t)
        _, t = timed(f_vg, p0, repeats=1)
        t_vg = min(t_vg, t)
    row = {
        "forward_s": t_fwd,
        "value_and_grad_s": t_vg,
        "ratio": t_vg / t_fwd,
        "compile_forward_s": c_fwd,
        "compile_value_and_grad_s": c_vg,
    }
    limit = "(acceptance <= 3)" if args.solver == "kkt" else "(acceptance with --solver kkt only)"
    print(f"forward {t_fwd:.3f} s, value_and_grad {t_vg:.3f} s: ratio {t_vg / t_fwd:.2f} {limit}", flush=True)

    if not args.no_jacobian:
        use = jnp.ones(markers.shape[0], bool)
        prob = MarkerProblem(
            model=model,
            layout=par,
            markers=markers,
            q_init=jnp.full((markers.shape[0], model.n_segments, 12), jnp.nan),
            use=use,
            reg=jnp.asarray(0.0),
            solver=solver,
        )

        def jac(p):
            r, lin, _ = jax.linearize(lambda z: residuals(z, prob), p, has_aux=True)
            return r, jax.vmap(lin, out_axes=1)(jnp.eye(p.shape[0]))

        f_jac = jax.jit(jac)
        t0 = time.perf_counter()
        (r, J) = f_jac(p0)
        jax.block_until_ready(J)
        c_jac = time.perf_counter() - t0
        _, t_jac = timed(f_jac, p0, repeats=args.repeats)
        g_vjp = np.asarray(f_vg(p0)[1])
        g_jvp = np.asarray(2.0 * J.T @ r)  # d/dp sum r^2 (no regularisation)
        agree = float(np.max(np.abs(g_vjp - g_jvp)) / np.max(np.abs(g_vjp)))
        row.update(
            jacobian_s=t_jac, jacobian_ratio=t_jac / t_fwd, compile_jacobian_s=c_jac, reverse_vs_forward_mode=agree
        )
        print(
            f"forward-mode Jacobian ({par.n} columns) {t_jac:.3f} s = {t_jac / t_fwd:.2f} x forward; "
            f"its gradient vs reverse mode's: max rel diff {agree:.1e}",
            flush=True,
        )

    fd = None
    if args.fd != "none":
        g = np.asarray(f_vg(p0)[1])
        h = args.fd_step
        rng = np.random.default_rng(0)
        rows = []
        if args.fd == "full":
            dirs = [(lab, np.eye(par.n)[i]) for i, lab in enumerate(par.labels())]
        else:
            dirs, k = [], 0
            for c in par.consts:
                d = np.zeros(par.n)
                v = rng.normal(size=c.size)
                d[k : k + c.size] = v / np.linalg.norm(v)
                dirs.append((c.key, d))
                k += c.size
        t0 = time.perf_counter()
        for name, d in dirs:
            dj = jnp.asarray(d)
            fdv = (float(f_fwd(p0 + h * dj)) - float(f_fwd(p0 - h * dj))) / (2 * h)
            rows.append((name, float(g @ d), fdv))
        gmax = max(abs(r[2]) for r in rows)
        errs = [abs(a - b) / max(abs(b), 1e-3 * gmax) for _, a, b in rows]
        fd = {
            "mode": args.fd,
            "step": h,
            "max_rel_error": float(max(errs)),
            "median_rel_error": float(np.median(errs)),
            "seconds": time.perf_counter() - t0,
            "rows": [{"name": n, "grad": a, "fd": b, "rel_error": e} for (n, a, b), e in zip(rows, errs)],
        }
        worst = int(np.argmax(errs))
        print(
            f"central FD ({args.fd}, step {h}): max rel error {max(errs):.2e} ({rows[worst][0]}), median "
            f"{np.median(errs):.2e}, over {len(rows)} derivatives",
            flush=True,
        )

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "config": vars(args),
        "n_parameters": par.n,
        "constants": [c.key for c in par.consts],
        "timing": row,
        "fd": fd,
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "jax": jax.__version__,
            "device": str(jax.devices()[0]),
            "load_average": os.getloadavg(),
        },
    }
    (out / "gradient.json").write_text(json.dumps(result, indent=2))
    md = [
        "| trial | parameters | forward s | value_and_grad s | ratio | forward-mode Jacobian s | FD max rel error |",
        "|---|---|---|---|---|---|---|",
        f"| {args.model} {args.frames} frames, noise {args.noise_mm} mm, STA {args.sta_mm} mm | {par.n} | {t_fwd:.3f} | "
        f"{t_vg:.3f} | {t_vg / t_fwd:.2f} | {row.get('jacobian_s', float('nan')):.3f} | "
        f"{'-' if fd is None else format(fd['max_rel_error'], '.1e') + ' (' + fd['mode'] + ')'} |",
    ]
    (out / "gradient.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    ok = (args.solver != "kkt" or row["ratio"] <= 3.0) and (fd is None or fd["max_rel_error"] <= 1e-5)
    print("checks:", "passed" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
