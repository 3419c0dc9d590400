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

Each timing is :func:`_harness.time_call` (one warm-up call, then the fastest of
``--repeats`` timed calls, each watched by the harness's CPU meter). The acceptance check is value_and_grad / forward <= 3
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

Writes ``benchmarks/results/gradient.json`` and ``gradient.md`` (or ``--out DIR``), with the
machine's description, through :class:`_harness.Run`.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

import _harness as h
import gojax as gj
from gojax.fitting import marker_loss, parametrisation
from gojax.fitting._losses import MarkerProblem, residuals
from gojax.solver import as_marker_array

QUICK = {"frames": 50, "repeats": 2, "fd": "none"}


def build(frames, model_name, noise, sta, seed, params):
    model, trial, truth = gj.synthetic.walking_trial(
        joints=model_name, n_frames=frames, noise_mm=noise, sta_mm=sta, seed=seed
    )
    markers = jnp.asarray(as_marker_array(trial, model))
    par = parametrisation(model, params)
    return model, markers, par


def main(argv=None):
    ap = h.parser(__doc__.split("\n")[0], repeats=5)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--model", default="PPS")
    ap.add_argument("--noise-mm", type=float, default=1.0)
    ap.add_argument("--sta-mm", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--params", default="knee,ankle", help="comma-separated (see gojax.fitting.resolve_params)")
    ap.add_argument("--fd", choices=("none", "directional", "full"), default="directional")
    ap.add_argument("--fd-step", type=float, default=1e-4)
    ap.add_argument(
        "--solver",
        choices=("default", "kkt"),
        default="default",
        help="default: gj.Solver(); kkt: KKT-Newton alone (lax.map)",
    )
    ap.add_argument("--no-jacobian", action="store_true", help="skip the forward-mode Jacobian timing")
    args = h.parse(ap, argv, QUICK)
    gj.configure(x64=True)  # the jitted losses below run outside gojax's float64 guard
    run = h.Run("gradient", args)
    params = tuple(p for p in args.params.split(",") if p)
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
    fwd = h.time_call(lambda: f_fwd(p0), repeats=args.repeats)
    vg = h.time_call(lambda: f_vg(p0), repeats=args.repeats)
    row = {
        "forward_s": fwd.min,
        "value_and_grad_s": vg.min,
        "ratio": vg.min / fwd.min,
        "compile_forward_s": fwd.compile_seconds,
        "compile_value_and_grad_s": vg.compile_seconds,
        "forward": fwd.as_dict(),
        "value_and_grad": vg.as_dict(),
    }
    limit = "(acceptance <= 3)" if args.solver == "kkt" else "(acceptance with --solver kkt only)"
    print(f"forward {fwd.min:.3f} s, value_and_grad {vg.min:.3f} s: ratio {row['ratio']:.2f} {limit}", flush=True)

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
        jt = h.time_call(lambda: f_jac(p0), repeats=args.repeats)
        r, J = jt.result
        g_vjp = np.asarray(vg.result[1])
        g_jvp = np.asarray(2.0 * J.T @ r)  # d/dp sum r^2 (no regularisation)
        agree = float(np.max(np.abs(g_vjp - g_jvp)) / np.max(np.abs(g_vjp)))
        row.update(
            jacobian_s=jt.min,
            jacobian_ratio=jt.min / fwd.min,
            compile_jacobian_s=jt.compile_seconds,
            jacobian=jt.as_dict(),
            reverse_vs_forward_mode=agree,
        )
        print(
            f"forward-mode Jacobian ({par.n} columns) {jt.min:.3f} s = {jt.min / fwd.min:.2f} x forward; "
            f"its gradient vs reverse mode's: max rel diff {agree:.1e}",
            flush=True,
        )

    fd = None
    if args.fd != "none":
        g = np.asarray(vg.result[1])
        step = args.fd_step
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
            fdv = (float(f_fwd(p0 + step * dj)) - float(f_fwd(p0 - step * dj))) / (2 * step)
            rows.append((name, float(g @ d), fdv))
        gmax = max(abs(r[2]) for r in rows)
        errs = [abs(a - b) / max(abs(b), 1e-3 * gmax) for _, a, b in rows]
        fd = {
            "mode": args.fd,
            "step": step,
            "max_rel_error": float(max(errs)),
            "median_rel_error": float(np.median(errs)),
            "seconds": time.perf_counter() - t0,
            "rows": [{"name": n, "grad": a, "fd": b, "rel_error": e} for (n, a, b), e in zip(rows, errs)],
        }
        worst = int(np.argmax(errs))
        print(
            f"central FD ({args.fd}, step {step}): max rel error {max(errs):.2e} ({rows[worst][0]}), median "
            f"{np.median(errs):.2e}, over {len(rows)} derivatives",
            flush=True,
        )

    checks = []
    if args.solver == "kkt" and row["ratio"] > 3.0:
        checks.append(f"value_and_grad / forward = {row['ratio']:.2f} > 3 with --solver kkt")
    if fd is not None and fd["max_rel_error"] > 1e-5:
        checks.append(f"finite-difference max relative error {fd['max_rel_error']:.1e} > 1e-5")

    def markdown(res):
        t, f = res["timing"], res["fd"]
        lines = [f"# Gradient through the solver ({res['date']})", "", h.machine_line(res["machine"]), ""]
        lines += h.table(
            [
                "trial",
                "solver",
                "parameters",
                "forward s",
                "value_and_grad s",
                "ratio",
                "forward-mode Jacobian s",
                "FD max rel error",
            ],
            [
                [
                    f"{args.model} {args.frames} frames, noise {args.noise_mm} mm, STA {args.sta_mm} mm",
                    args.solver,
                    par.n,
                    h.fmt(t["forward_s"], ".4f"),
                    h.fmt(t["value_and_grad_s"], ".4f"),
                    h.fmt(t["ratio"], ".2f"),
                    h.fmt(t.get("jacobian_s"), ".4f"),
                    "-" if f is None else f"{f['max_rel_error']:.1e} ({f['mode']})",
                ]
            ],
            "lllrrrrr",
        )
        return "\n".join(lines + h.checks_lines(res["checks"], "All checks passed.")) + "\n"

    result = {
        "n_parameters": par.n,
        "constants": [c.key for c in par.consts],
        "timing": row,
        "fd": fd,
        "checks": checks,
    }
    run.finish(result, markdown)
    return 1 if checks else 0


if __name__ == "__main__":
    raise SystemExit(main())
