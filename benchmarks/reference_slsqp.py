"""Independent per-frame reference solvers: scipy's SLSQP, and scipy's least_squares
with a quadratic penalty on the constraints, on one frame at a time.

For one frame, minimise

    f(q) = 1/2 sum_j w_j |m_j - N(n_j) Q_seg(j)|^2      subject to  Phi(q) = 0

with :func:`scipy.optimize.minimize` (``method="SLSQP"``), the objective gradient and
the constraint Jacobian being supplied by JAX (exact, not finite differences). This is
the counterpart of the seed paper's per-frame ``fmincon`` (SQP) solution, and shares
nothing with gojax's solver except the model itself (``gj.model_markers`` and
``gj.constraints``): no optimistix, no KKT-Newton, no batching.

The second reference, :class:`PenaltyReference` / :func:`solve_frame_penalty`, is the
classic unconstrained alternative: :func:`scipy.optimize.least_squares` on the stacked
residual vector ``[sqrt(w_j) (m_j - N(n_j) Q_seg(j)); sqrt(mu) Phi(q)]``, i.e. it minimises
``f(q) + mu/2 |Phi(q)|^2``, for an increasing sequence of penalties ``mu`` (each stage
warm-started from the previous one). A finite penalty cannot satisfy ``Phi = 0`` exactly:
the constraint residual it reaches is reported, never assumed.

Missing markers (NaN) get weight 0. The jitted functions are built and compiled once
per model (:class:`SlsqpReference`, :class:`PenaltyReference`); :func:`solve_frame_slsqp`
and :func:`solve_frame_penalty` keep a small cache of them keyed by the model object.

Dependencies: numpy, scipy, jax and gojax only, so that tests can import it with
``sys.path.insert(0, <benchmarks dir>)``. The references jit their own JAX functions, so
float64 must be JAX's default: call ``gj.configure(x64=True)`` first (they refuse otherwise).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

import gojax as gj

__all__ = [
    "SlsqpReference",
    "solve_frame_slsqp",
    "PenaltyReference",
    "solve_frame_penalty",
    "DEFAULT_PENALTIES",
    "frame_weights",
]


def frame_weights(model: gj.Model, markers_frame) -> tuple[np.ndarray, np.ndarray]:
    """``(markers with NaN replaced by 0 [M, 3], weights [M])``: the model's marker
    weights, 0 where a marker is missing (any NaN coordinate)."""
    m = np.asarray(markers_frame, dtype=float)
    if m.shape != (model.n_markers, 3):
        raise ValueError(
            f"markers_frame must have shape ({model.n_markers}, 3) in the model's marker order, got {m.shape}"
        )
    visible = np.all(np.isfinite(m), axis=-1)
    w = np.where(visible, np.asarray(model.marker_weights, dtype=float), 0.0)
    w = np.where(w > 0, w, 0.0)
    return np.where(visible[:, None], m, 0.0), w


class _FrameReference:
    """What both references share: the model's sizes, the jitted objective ``f`` and the
    warm-up that compiles every jitted function once (``compile_seconds``)."""

    def __init__(self, model: gj.Model):
        if not jax.config.jax_enable_x64:
            raise RuntimeError("the scipy references compute in float64: call gj.configure(x64=True) first")
        self.model = model
        self.n_segments = model.n_segments
        self.n_q = 12 * model.n_segments
        self.n_constraints = model.n_constraints
        S = model.n_segments

        def objective(x, m, w):
            r = m - gj.model_markers(model, x.reshape(S, 12))
            return 0.5 * jnp.sum(w[:, None] * r**2)

        self._f = jax.jit(objective)
        self._build(model, S, objective)
        t0 = time.perf_counter()
        x, m, w = np.zeros(self.n_q), np.zeros((model.n_markers, 3)), np.ones(model.n_markers)
        jax.block_until_ready(self._f(x, m, w))
        self._warm_up(x, m, w)
        self.compile_seconds = time.perf_counter() - t0

    def _build(self, model, S, objective):
        raise NotImplementedError

    def _warm_up(self, x, m, w):
        raise NotImplementedError

    def _start(self, markers_frame, q0):
        """``(markers, weights, x0)`` of one frame (see :func:`frame_weights`), ``q0`` checked."""
        m, w = frame_weights(self.model, markers_frame)
        x0 = np.asarray(q0, dtype=float).reshape(-1)
        if x0.shape != (self.n_q,):
            raise ValueError(f"q0 must have shape ({self.n_segments}, 12), got {np.shape(q0)}")
        return m, w, x0

    def objective(self, q, markers_frame) -> float:
        """The (unpenalised) ``f(q)`` of one frame (``q`` [S, 12], markers [M, 3] in metres, NaN = missing)."""
        m, w = frame_weights(self.model, markers_frame)
        return float(self._f(np.asarray(q, dtype=float).reshape(-1), m, w))


class SlsqpReference(_FrameReference):
    """Per-frame SLSQP reference for one model; the JAX functions are jitted once here.

    Example::

        ref = SlsqpReference(model)
        q, f, info = ref.solve(markers[k], q0[k])
    """

    def _build(self, model, S, objective):
        def cons(x):
            return gj.constraints(model, x.reshape(S, 12))

        self._f_and_grad = jax.jit(jax.value_and_grad(objective))
        self._cons_and_jac = jax.jit(lambda x: (cons(x), jax.jacfwd(cons)(x)))

    def _warm_up(self, x, m, w):
        jax.block_until_ready(self._f_and_grad(x, m, w))
        jax.block_until_ready(self._cons_and_jac(x))

    def solve(self, markers_frame, q0, ftol: float = 1e-15, maxiter: int = 1000):
        """Solve one frame from ``q0`` [S, 12].

        Returns:
            ``(q [S, 12], objective, info)``; ``info`` is a dict with ``success``,
            ``status`` and ``message`` (scipy's), ``nit``, ``nfev``, ``njev``,
            ``constraint_residual`` (max |Phi| at the solution) and ``seconds``
            (wall time of the SLSQP call, JAX evaluations included).
        """
        m, w, x0 = self._start(markers_frame, q0)

        def fun(x):
            f, g = self._f_and_grad(x, m, w)
            return float(f), np.asarray(g, dtype=float)

        # constraint value and Jacobian come from one jitted call; memoise on x
        cache = {"x": None, "c": None, "J": None}

        def _cj(x):
            if cache["x"] is None or not np.array_equal(cache["x"], x):
                c, J = self._cons_and_jac(x)
                cache["x"], cache["c"], cache["J"] = np.array(x, copy=True), np.asarray(c, float), np.asarray(J, float)
            return cache["c"], cache["J"]

        constraint = {"type": "eq", "fun": lambda x: _cj(x)[0], "jac": lambda x: _cj(x)[1]}
        t0 = time.perf_counter()
        res = scipy.optimize.minimize(
            fun,
            x0,
            jac=True,
            method="SLSQP",
            constraints=[constraint],
            options={"ftol": ftol, "maxiter": maxiter},
        )
        seconds = time.perf_counter() - t0
        x = np.asarray(res.x, dtype=float)
        phi = np.asarray(self._cons_and_jac(x)[0], dtype=float)
        info = {
            "success": bool(res.success),
            "status": int(res.status),
            "message": str(res.message),
            "nit": int(res.nit),
            "nfev": int(res.nfev),
            "njev": int(res.njev),
            "constraint_residual": float(np.max(np.abs(phi))),
            "seconds": seconds,
        }
        return x.reshape(self.n_segments, 12), float(self._f(x, m, w)), info


_CACHE: dict[tuple[type, int], tuple[gj.Model, _FrameReference]] = {}
_CACHE_SIZE = 16


def _reference_for(cls, model: gj.Model):
    """The ``cls`` reference of ``model``, built once (a small cache keyed by class and id();
    the model is kept alive in the entry so that its id cannot be reused)."""
    hit = _CACHE.get((cls, id(model)))
    if hit is not None and hit[0] is model:
        return hit[1]
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    ref = cls(model)
    _CACHE[(cls, id(model))] = (model, ref)
    return ref


def solve_frame_slsqp(model: gj.Model, markers_frame, q0, ftol: float = 1e-15, maxiter: int = 1000):
    """Solve one frame with SLSQP: ``(q [S, 12], objective, info)``.

    ``markers_frame`` is ``[M, 3]`` in metres in the model's marker order (NaN where
    missing: weight 0), ``q0`` the ``[S, 12]`` starting point. See
    :meth:`SlsqpReference.solve` for ``info``. The jitted JAX functions are built once
    per model object and cached.
    """
    return _reference_for(SlsqpReference, model).solve(markers_frame, q0, ftol=ftol, maxiter=maxiter)


# --------------------------------------------------------------------------- quadratic penalty + least_squares

#: The default increasing penalty sequence of :class:`PenaltyReference` (``mu``; the
#: objective is in m^2, the constraints in mixed units m, m^2 and unitless).
DEFAULT_PENALTIES = (1e4, 1e7, 1e10, 1e13, 1e16)


class PenaltyReference(_FrameReference):
    """Per-frame quadratic-penalty reference for one model: scipy's ``least_squares`` on
    ``r(q) = [sqrt(w) (m - N Q); sqrt(mu) Phi(q)]`` (``1/2 |r|^2 = f(q) + mu/2 |Phi(q)|^2``),
    with the Jacobian from JAX (``jacfwd``), jitted once here.

    Example::

        ref = PenaltyReference(model)
        q, f, info = ref.solve(markers[k], q0[k], penalties=(1e4, 1e7, 1e10, 1e13, 1e16))
    """

    def _build(self, model, S, objective):
        def residuals(x, m, sw, smu):
            q = x.reshape(S, 12)
            r = sw[:, None] * (m - gj.model_markers(model, q))
            return jnp.concatenate([r.reshape(-1), smu * gj.constraints(model, q)])

        self._r = jax.jit(residuals)
        self._J = jax.jit(jax.jacfwd(residuals))
        self._phi = jax.jit(lambda x: gj.constraints(model, x.reshape(S, 12)))

    def _warm_up(self, x, m, w):
        jax.block_until_ready(self._r(x, m, w, 1.0))
        jax.block_until_ready(self._J(x, m, w, 1.0))
        jax.block_until_ready(self._phi(x))

    def solve(
        self,
        markers_frame,
        q0,
        penalties=DEFAULT_PENALTIES,
        method: str = "lm",
        tol: float = 1e-15,
        max_nfev: int | None = 1000,
    ):
        """Solve one frame from ``q0`` [S, 12] with an increasing penalty sequence.

        Args:
            penalties: a penalty ``mu`` or an increasing sequence of them; each stage
                starts from the previous stage's solution.
            method: ``least_squares``'s method: "lm" (MINPACK's Levenberg-Marquardt, the
                fastest here), "trf" or "dogbox".
            tol: ``ftol``, ``xtol`` and ``gtol`` of every stage (below machine epsilon,
                scipy disables that test and the stage runs until the others stop it).
            max_nfev: residual evaluations per stage (None: scipy's default).

        Returns:
            ``(q [S, 12], objective, info)``: ``objective`` is the *unpenalised* ``f(q)``;
            ``info`` has ``success`` (every stage ended with status > 0), ``status`` and
            ``message`` (last stage), ``nfev`` and ``njev`` (summed over stages), ``nit``
            (the same as ``njev``: one Jacobian per iteration), ``constraint_residual``
            (max |Phi| at the end), ``penalties``, ``stages`` (per stage: penalty,
            constraint residual, objective, nfev, njev, status) and ``seconds`` (wall time
            of all ``least_squares`` calls, JAX evaluations included).
        """
        m, w, x = self._start(markers_frame, q0)
        sw = np.sqrt(w)
        mus = [float(p) for p in np.atleast_1d(np.asarray(penalties, dtype=float))]
        if not mus or any(p <= 0 for p in mus):
            raise ValueError(f"penalties must be positive, got {penalties!r}")
        stages, nfev, njev, ok = [], 0, 0, True
        tol_kw = {"ftol": tol, "xtol": tol, "gtol": tol}
        seconds = 0.0
        res = None
        for mu in mus:
            smu = float(np.sqrt(mu))  # a Python float, as in _warm_up: no retrace
            fun = lambda x_, smu=smu: np.asarray(self._r(x_, m, sw, smu), dtype=float)  # noqa: E731
            jac = lambda x_, smu=smu: np.asarray(self._J(x_, m, sw, smu), dtype=float)  # noqa: E731
            t0 = time.perf_counter()
            with _quiet_tolerance_warnings():
                res = scipy.optimize.least_squares(fun, x, jac=jac, method=method, max_nfev=max_nfev, **tol_kw)
            seconds += time.perf_counter() - t0
            x = np.asarray(res.x, dtype=float)
            phi = np.asarray(self._phi(x), dtype=float)
            nfev += int(res.nfev)
            njev += int(res.njev or 0)
            ok &= bool(res.status > 0)
            stages.append(
                {
                    "penalty": mu,
                    "constraint_residual": float(np.max(np.abs(phi))),
                    "objective": float(self._f(x, m, w)),
                    "nfev": int(res.nfev),
                    "njev": int(res.njev or 0),
                    "status": int(res.status),
                }
            )
        info = {
            "success": ok,
            "status": int(res.status),
            "message": str(res.message),
            "nit": njev,
            "nfev": nfev,
            "njev": njev,
            "constraint_residual": stages[-1]["constraint_residual"],
            "penalties": mus,
            "stages": stages,
            "seconds": seconds,
        }
        return x.reshape(self.n_segments, 12), float(self._f(x, m, w)), info


class _quiet_tolerance_warnings:
    """scipy warns when a tolerance is below machine epsilon ("effectively disables ...")."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.filterwarnings("ignore", message=".*machine epsilon.*")
        return self

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def solve_frame_penalty(model: gj.Model, markers_frame, q0, penalty=DEFAULT_PENALTIES, **options):
    """Solve one frame with scipy's ``least_squares`` and a quadratic constraint penalty:
    ``(q [S, 12], objective, info)``.

    ``penalty`` is one ``mu`` or an increasing sequence (default :data:`DEFAULT_PENALTIES`),
    each stage warm-started from the last; ``objective`` is the unpenalised ``f(q)`` and
    ``info["constraint_residual"]`` the max |Phi| it reached (a finite penalty leaves it
    at roughly ``|lambda| / mu``). On the synthetic PPS trial, max |Phi| was about 6e-13 after
    ``mu = 1e12`` (objective 3e-9 below the constrained optimum, relatively: the mechanism
    constraints have large multipliers), 6e-15 after ``1e14`` and 2e-16 (round-off) after
    ``1e16``, the default sequence's last stage; Levenberg-Marquardt coped with the
    conditioning, but its ``q`` then agrees with the constrained optimum only to ~1e-9. ``options``
    (``method``, ``tol``, ``max_nfev``) and ``info``: see :meth:`PenaltyReference.solve`.
    """
    return _reference_for(PenaltyReference, model).solve(markers_frame, q0, penalties=penalty, **options)
