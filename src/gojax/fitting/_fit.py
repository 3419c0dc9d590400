"""Calibration of parallel-mechanism constants by gradient through the solver.

The constants of a model's parallel mechanisms (P joints: ligament attachment points and
lengths, sphere centres and radii, plane points and normals) are fitted to a subject's
data by gradient-based least squares, differentiating through the whole-trial
constrained solve (:func:`gojax.solve`) by the implicit function theorem on the KKT
conditions of every frame, never by unrolling the solver's iterations.

Two kinds of data ("losses"):

``"markers"``
    the marker residual of the whole-trial solve: the mean over frames of
    ``sum_j w_j |r_Mj - N(n_j) Q|^2`` (mm^2), every trial's frames pooled (frames are
    independent, so several trials are one batch).
:class:`PathTarget`
    a reference motion: the mechanism's passive 1-DoF path (:func:`passive_path`)
    should reproduce given JCS angles (degrees) and displacements (mm) over a range
    of flexion angles, e.g. the path of another published mechanism
    (:meth:`PathTarget.from_model`).

Parametrisation (scaled parameters ``p``, every unit about one millimetre): constants
stay physically valid by construction,

* a point (sphere centre, plane point, ligament attachment, spherical-joint centre) is
  ``start + b tanh(p / b)`` (mm, in its segment's anatomical frame, see
  :mod:`gojax.mechanisms`), ``b = bound_mm * shank length / 0.40 m``: it stays within
  ``b`` of its starting value, inside the segment;
* a length or radius is ``start * exp(p / start)``: always > 0 (one unit of p is 1 mm
  near the start);
* a unit normal is ``normalise(start + NORMAL_UNIT * (p1 t1 + p2 t2))`` with ``t1, t2``
  orthonormal to the starting normal: always a unit vector, two parameters (one unit
  of p is about 1 degree of tilt), no spurious scale direction.

Loss = data term + ``regularisation * sum(((value - prior) / scale)^2)`` with
``scale = 1 mm`` for points, lengths and radii and ``NORMAL_UNIT`` (1 degree) for the
components of normals; ``prior`` is the literature preset of the model given (or
``prior=``).

Optimiser: :class:`optimistix.LevenbergMarquardt` (default) on the residual vector,
driven step by step (``init``/``step``/``terminate``) inside one jitted loop with a host
callback printing a progress bar with the loss. The problem is a nonlinear least
squares problem whose Jacobian is exact and cheap (forward mode through the implicit
function), so Levenberg-Marquardt converges in a few steps where a quasi-Newton
method on the scalar loss needs tens; ``optimizer="bfgs"`` (:class:`optimistix.BFGS`)
is available for comparison. scipy is not used (it is only a development dependency).

Identifiability: the eigen-decomposition of the Gauss-Newton Hessian ``2 J^T J`` of the
data loss at the optimum, in the scaled parameters, flags the directions the data do
not determine (moving the constants 1 mm along them changes the RMS residual by less
than ``null_tol``, default 0.01 mm), separates the exact gauges of the sphere-on-plane
contacts (the plane point within its plane, and along the normal against the radius)
from what the observed 1-DoF motion leaves undetermined, and names the constants
dominated by them (:class:`Identifiability`).

Every frame's solve starts from a fixed initial guess during a calibration, so that the
loss is a deterministic, continuous function of the constants: by default the solution
of the same model with spherical knee and ankle (``initial="spherical"``: on real data
Newton's method started from the markers can land a parallel mechanism on a wrong
assembly branch), or the marker-based guess of :func:`gojax.solve` (``"markers"``).
Frames not solved with the starting constants are left out and reported; a step with
which another frame fails is rejected (a large constant residual, ``FAIL_PENALTY_MM``).

Differentiation. :func:`implicit_solution` is a ``jax.custom_jvp`` rule: for ``x``
solving ``G(x, theta) = 0``, ``dx = -G_x^{-1} G_theta dtheta``. Being a JVP it gives
forward mode (the least-squares Jacobian) and, since it is linear in ``dtheta``, JAX
transposes it for reverse mode. The solver's own ``jax.custom_vjp``
(:func:`gojax.solver._implicit_q`) gives the same gradients (tests check both against
central finite differences).
"""

from __future__ import annotations

import fnmatch
import functools
import inspect
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ..kinematics import _passive as passive
from ..kinematics._jcs import joint_angles_displacements
from ..model._mechanisms import REFERENCE_SHANK_LENGTH, mechanism_constants, with_mechanism_constants
from ..model._model import SHANK, Model, _frame_markers
from .._config import float64
from ..solver import Solver, implicit_solution, solve_arrays
from ..data._trial import Trial
from ..solver import as_marker_array

__all__ = [
    "NORMAL_UNIT",
    "CalibrationHistory",
    "Identifiability",
    "PathTarget",
    "calibrate",
    "calibrate_files",
    "Parametrisation",
    "marker_loss",
    "parametrisation",
    "passive_path",
    "resolve_params",
    "solve_differentiable",
]

#: One scaled unit of a normal's tilt (radians): 1 degree.
NORMAL_UNIT = float(np.deg2rad(1.0))
#: Residual (mm) given to a frame that the solver could not solve with the trial
#: constants although it could with the starting ones: a large, constant loss, so that
#: the optimiser rejects the step instead of dropping frames to lower the loss.
FAIL_PENALTY_MM = 1.0e3
#: A passive-path pose is converged when every equation is below this.
PATH_TOL = 1e-9

_KINDS = {
    "centre": "point",
    "point": "point",
    "origin": "point",
    "insertion": "point",
    "centre_proximal": "point",
    "centre_distal": "point",
    "normal": "normal",
    "radius": "length",
    "length": "length",
}
_SIZE = {"point": 3, "normal": 2, "length": 1}
_AXES = ("x", "y", "z")


# --------------------------------------------------------------------------- implicit differentiation


@float64
def solve_differentiable(model: Model, settings: Solver, markers, q_init=None):
    """``(q [F, S, 12], sol)`` of :func:`gojax.solver.solve_arrays`, whose ``q`` is
    differentiable in both modes; frames that did not converge have ``q`` set to 0 and
    zero derivative (check ``sol.converged``)."""
    sol = solve_arrays(model, settings, markers, q_init)
    return jnp.where(sol.converged[:, None, None], sol.q, 0.0), sol


@float64
def marker_loss(model: Model, markers, settings: Solver | None = None):
    """Mean over converged frames of ``sum_j w_j |r_j|^2`` (mm^2) of the whole-trial solve,
    differentiable with respect to the model (jit-friendly; ``markers [F, M, 3]`` metres,
    NaN missing). Uses the solver's own custom VJP (reverse mode only)."""
    settings = settings or Solver()
    sol = solve_arrays(model, settings, markers, None)
    sq = jnp.where(jnp.isfinite(sol.marker_residual), sol.marker_residual, 0.0) ** 2
    w = model.marker_weights[None, :]
    per_frame = jnp.sum(w * sq, axis=-1) * 1e6
    ok = sol.converged
    return jnp.sum(jnp.where(ok, per_frame, 0.0)) / jnp.maximum(jnp.sum(ok), 1)


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class _Const:
    joint: str
    name: str

    @property
    def kind(self) -> str:
        what = self.name.partition("_")[2]
        return _KINDS[what]

    @property
    def size(self) -> int:
        return _SIZE[self.kind]

    @property
    def key(self) -> str:
        return f"{self.joint}.{self.name}"

    def labels(self) -> list[str]:
        if self.kind == "point":
            return [f"{self.key}[{a}]" for a in _AXES]
        if self.kind == "normal":
            return [f"{self.key}[tilt1]", f"{self.key}[tilt2]"]
        return [self.key]


def _p_joints(model: Model) -> list[str]:
    return [j.name for j in model.joints if j.kind == "P"]


@float64
def resolve_params(model: Model, params) -> tuple[str, ...]:
    """The constants named by ``params`` as ``"joint.constant"`` keys, in order.

    Each entry is a whole mechanism (``"knee"``, ``"ankle"``), a single constant
    (``"knee.ACL_length"``), an element (``"knee.ACL"``: its origin, insertion and
    length; ``"knee.medial"``: a contact's centre, point, normal and radius) or a glob
    (``"knee.*_length"``). Names are those of :func:`gojax.mechanism_constants`.
    """
    if isinstance(params, str):
        params = (params,)
    params = tuple(params)
    if not params:
        raise ValueError("params is empty: name a mechanism ('knee', 'ankle') or constants ('knee.ACL_length')")
    out: list[str] = []
    for entry in params:
        joint, _, pattern = str(entry).partition(".")
        if joint not in model.joint_names:
            raise KeyError(f"model has no joint {joint!r}; it has {model.joint_names}")
        if joint not in _p_joints(model):
            raise ValueError(
                f"the {joint} of this model is a {model.joint(joint).kind} joint: only parallel mechanisms (P) have "
                f"constants to calibrate (this model's P joints: {_p_joints(model) or 'none'}; use e.g. joints='PPS')"
            )
        names = [n for n in mechanism_constants(model, joint) if n.partition("_")[2] in _KINDS]
        if not pattern:
            hit = names
        elif pattern in names:
            hit = [pattern]
        else:
            hit = [n for n in names if n.startswith(pattern + "_")] or [n for n in names if fnmatch.fnmatchcase(n, pattern)]
        if not hit:
            raise KeyError(f"{joint} has no constant matching {pattern!r}; valid names: {names}")
        out += [f"{joint}.{n}" for n in hit if f"{joint}.{n}" not in out]
    return tuple(out)


def _tangents(n) -> np.ndarray:
    n = np.asarray(n, float)
    n = n / np.linalg.norm(n)
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2])


class Parametrisation(eqx.Module):
    """Where every calibrated constant sits in the flat vector of scaled parameters ``p``,
    and how ``p`` maps to valid constants (see the module docstring). ``p = 0`` is the
    starting model. Build one with :func:`parametrisation`."""

    consts: tuple = eqx.field(static=True)
    start: tuple
    prior: tuple
    tangent: tuple
    bound: jax.Array

    @property
    def n(self) -> int:
        return sum(c.size for c in self.consts)

    def labels(self) -> list[str]:
        return [lab for c in self.consts for lab in c.labels()]

    def values(self, p) -> list:
        out, k = [], 0
        b = self.bound
        for c, v0, T in zip(self.consts, self.start, self.tangent):
            pi = p[k : k + c.size]
            k += c.size
            if c.kind == "point":
                out.append(v0 + b * jnp.tanh(pi / b))
            elif c.kind == "length":
                out.append(v0 * jnp.exp(pi[0] / v0))
            else:
                n = v0 + NORMAL_UNIT * (pi @ T)
                out.append(n / jnp.linalg.norm(n))
        return out

    def scaled_deviation(self, p):
        """``(value - prior) / scale`` of every component, flat (scaled units)."""
        parts = []
        for c, v, pr in zip(self.consts, self.values(p), self.prior):
            s = NORMAL_UNIT if c.kind == "normal" else 1.0
            parts.append(jnp.atleast_1d((v - pr) / s))
        return jnp.concatenate(parts)

    def apply(self, model: Model, p) -> Model:
        by_joint: dict = {}
        for c, v in zip(self.consts, self.values(p)):
            by_joint.setdefault(c.joint, {})[c.name] = v
        for joint, changes in by_joint.items():
            model = with_mechanism_constants(model, joint, **changes)
        return model


@float64
def parametrisation(model: Model, params=("knee",), prior: Model | None = None, bound_mm: float = 20.0) -> Parametrisation:
    """The physical parametrisation of ``params`` (see :func:`resolve_params`) around
    ``model``'s constants: ``par.apply(model, p)`` is the model with constants ``p``
    (jit- and grad-friendly), ``par.values(p)`` the constants (mm), ``par.labels()`` the
    names of the ``par.n`` scalar parameters. For custom losses::

        from gojax.fitting._fit import parametrisation
        par = parametrisation(model, "knee")
        g = jax.grad(lambda p: my_loss(par.apply(model, p)))(jnp.zeros(par.n))
    """
    return _make_layout(model, resolve_params(model, params), model if prior is None else prior, bound_mm)


def _make_layout(model: Model, keys, prior: Model, bound_mm: float) -> Parametrisation:
    consts = tuple(_Const(*k.split(".", 1)) for k in keys)
    start, pri, tang = [], [], []
    cache, cache_p = {}, {}
    for c in consts:
        if c.joint not in cache:
            cache[c.joint] = {k: np.asarray(v, float) for k, v in mechanism_constants(model, c.joint).items()}
            try:
                cache_p[c.joint] = {k: np.asarray(v, float) for k, v in mechanism_constants(prior, c.joint).items()}
            except (KeyError, ValueError) as e:
                raise ValueError(f"prior model has no {c.joint} mechanism to regularise towards: {e}") from None
        v0 = cache[c.joint][c.name]
        if c.name not in cache_p[c.joint]:
            raise KeyError(f"prior model's {c.joint} has no constant {c.name!r}")
        start.append(jnp.asarray(v0))
        pri.append(jnp.asarray(cache_p[c.joint][c.name]))
        tang.append(jnp.asarray(_tangents(v0) if c.kind == "normal" else np.zeros((2, 3))))
    scale = float(model.length[SHANK]) / REFERENCE_SHANK_LENGTH
    return Parametrisation(consts=consts, start=tuple(start), prior=tuple(pri), tangent=tuple(tang), bound=jnp.asarray(bound_mm * scale))


# --------------------------------------------------------------------------- differentiable passive path


def _path_G(joint, x, theta):
    model, target = theta
    j = model.joint(joint)
    q_base = passive.reference_pose(model, joint)
    return passive._equations(model, j, q_base, None)(x, target)


def _grid_sizes(flexion, margin_deg: float):
    f = np.asarray(flexion, float)
    n_up = int(math.ceil(max(float(f.max()), 0.0) + margin_deg)) + 2
    n_down = int(math.ceil(max(-float(f.min()), 0.0) + margin_deg)) + 2
    return n_up, n_down


def _passive_path_arrays(model: Model, joint: str, flexion, n_up: int, n_down: int):
    ms = jax.lax.stop_gradient(model)
    j = ms.joint(joint)
    q_ref_s = passive.reference_pose(ms, joint)
    newton = passive._newton(ms, j, q_ref_s)
    fe0 = joint_angles_displacements(ms, j, q_ref_s)[0][0]
    x0, _ = newton(q_ref_s[j.distal], fe0)
    dtype = x0.dtype
    up = fe0 + jnp.arange(n_up, dtype=dtype)
    down = fe0 - jnp.arange(1, n_down + 1, dtype=dtype)

    def cont(x, t):
        x, _ = newton(x, t)
        return x, x

    _, xu = jax.lax.scan(cont, x0, up)
    _, xd = jax.lax.scan(cont, x0, down)
    grid = jnp.concatenate([up, down])
    xs = jnp.concatenate([xu, xd])
    nearest = jnp.argmin(jnp.abs(grid[None, :] - flexion[:, None]), axis=1)
    x, res = jax.lax.map(lambda a: newton(*a), (xs[nearest], flexion))
    ok = res < PATH_TOL
    x = jax.vmap(lambda xf, t, okf: implicit_solution(functools.partial(_path_G, joint), xf, (model, t), okf))(x, flexion, ok)
    jd = model.joint(joint)
    q_ref = passive.reference_pose(model, joint)
    q = jnp.broadcast_to(q_ref, (flexion.shape[0],) + q_ref.shape).at[:, jd.distal].set(x)
    ang, disp = joint_angles_displacements(model, jd, q)
    return ang, disp, q, res


@float64
def passive_path(model: Model, joint: str, flexion_deg, margin_deg: float = 15.0):
    """Differentiable passive path of a 1-DoF mechanism (jit-friendly).

    The same poses as :func:`gojax.mechanism_path` (proximal segment held in its
    anatomical frame; distal segment solving its rigid-body equations, the mechanism's 5
    and ``FE = target``; continuation in 1-degree steps from the reference flexion), but
    as JAX arrays differentiable with respect to the model's constants (forward and
    reverse mode, :func:`implicit_solution`). ``flexion_deg`` must be concrete (it sets
    the continuation grid); the reference flexion must lie within ``margin_deg`` of 0.

    Returns ``(angles [N, 3] deg, displacements [N, 3] mm, q [N, S, 12], residual [N])``;
    a pose is converged where ``residual < 1e-9``.
    """
    j = model.joint(joint)
    if j.n_equations != 5:
        raise ValueError(f"the {joint} has {j.n_equations} equations; a passive path needs a 1-DoF mechanism (5)")
    f = np.atleast_1d(np.asarray(flexion_deg, float))
    n_up, n_down = _grid_sizes(f, margin_deg)
    return _passive_path_jit(model, joint, jnp.asarray(f), n_up, n_down)


_passive_path_jit = eqx.filter_jit(_passive_path_arrays)


@dataclass(frozen=True)
class PathTarget:
    """A reference motion for a mechanism's passive path (the ``loss`` of :func:`calibrate`).

    The loss is the mean over the flexion angles of
    ``angle_weight^2 |AA, IER - reference|^2 (deg^2) + displacement_weight^2 |LM, AP, PD - reference|^2 (mm^2)``
    (FE equals the target by construction).

    Attributes:
        joint: "knee" or "ankle".
        flexion: ``[N]`` flexion angles (degrees, clinical sign).
        angles: ``[N, 3]`` reference JCS angles (deg); displacements: ``[N, 3]`` (mm).
        angle_weight, displacement_weight: residual weights per degree and per mm.
        source: a description for reports.
    """

    joint: str
    flexion: np.ndarray
    angles: np.ndarray
    displacements: np.ndarray
    angle_weight: float = 1.0
    displacement_weight: float = 1.0
    source: str = ""

    @classmethod
    def from_model(cls, model: Model, joint: str, flexion_deg, **kw) -> PathTarget:
        """The passive path of ``model``'s mechanism at ``joint`` (e.g. a model with the
        Di Gregorio 2007 ankle) as the target."""
        from ..kinematics._passive import mechanism_path

        path = mechanism_path(model, joint, flexion_deg)
        if not np.all(path.converged):
            raise ValueError(f"the reference {joint} mechanism has no passive pose at {path.flexion[~path.converged]} deg")
        return cls(joint, path.flexion, path.angles, path.displacements, source=kw.pop("source", "model"), **kw)


# --------------------------------------------------------------------------- problems (residual functions)


class _MarkerProblem(eqx.Module):
    model: Model
    layout: Parametrisation
    markers: jax.Array
    q_init: jax.Array
    use: jax.Array
    reg: jax.Array
    settings: Solver = eqx.field(static=True)


class _PathProblem(eqx.Module):
    model: Model
    layout: Parametrisation
    flexion: jax.Array
    angles: jax.Array
    displacements: jax.Array
    weights: jax.Array
    use: jax.Array
    reg: jax.Array
    joint: str = eqx.field(static=True)
    n_up: int = eqx.field(static=True)
    n_down: int = eqx.field(static=True)


def _residuals(p, prob):
    """Residual vector ``[data, failure penalty, regularisation]`` and diagnostics."""
    model = prob.layout.apply(prob.model, p)
    use = prob.use
    n_use = jnp.maximum(jnp.sum(use), 1)
    if isinstance(prob, _MarkerProblem):
        q, sol = solve_differentiable(model, prob.settings, prob.markers, prob.q_init)
        ok = sol.converged & use
        visible = jnp.all(jnp.isfinite(prob.markers), axis=-1) & ok[:, None]
        m = jnp.where(visible[..., None], prob.markers, 0.0)
        pred = jax.vmap(lambda qq: _frame_markers(model, qq))(q)
        sw = jnp.sqrt(jnp.where(visible, model.marker_weights[None, :], 0.0))
        r = 1e3 * sw[..., None] * (m - pred)  # mm
        frame_sq = jnp.sum(r**2, axis=(1, 2))
        data = r.reshape(-1) / jnp.sqrt(n_use)
        failed = use & ~sol.converged
        diag = {"frame_sq": frame_sq, "n_visible": jnp.sum(visible, -1), "converged": sol.converged}
    else:
        ang, disp, _, res = _passive_path_arrays(model, prob.joint, prob.flexion, prob.n_up, prob.n_down)
        conv = res < PATH_TOL
        ok = conv & use
        da = (ang - prob.angles)[:, 1:] * prob.weights[0]
        dd = (disp - prob.displacements) * prob.weights[1]
        r = jnp.where(ok[:, None], jnp.concatenate([da, dd], axis=-1), 0.0)
        data = r.reshape(-1) / jnp.sqrt(n_use)
        failed = use & ~conv
        diag = {"angle_error": jnp.where(ok[:, None], ang - prob.angles, jnp.nan),
                "displacement_error": jnp.where(ok[:, None], disp - prob.displacements, jnp.nan),
                "converged": conv}
    pen = jnp.where(failed, FAIL_PENALTY_MM, 0.0) / jnp.sqrt(n_use)
    reg = prob.reg * prob.layout.scaled_deviation(p)
    out = jnp.concatenate([data, pen, reg])
    diag.update(data_loss=jnp.sum(data**2), reg_loss=jnp.sum(reg**2), n_failed=jnp.sum(failed))
    return out, diag


def _n_data(prob) -> int:
    if isinstance(prob, _MarkerProblem):
        return int(np.prod(prob.markers.shape))
    return int(prob.flexion.shape[0]) * 5


class _ScalarLoss(eqx.Module):
    """``0.5 * sum(residuals^2)`` for minimisers (BFGS)."""

    def __call__(self, p, prob):
        r, aux = _residuals(p, prob)
        return 0.5 * jnp.sum(r**2), aux


def _make_solver(optimizer, rtol, atol):
    if isinstance(optimizer, (optx.AbstractLeastSquaresSolver, optx.AbstractMinimiser)):
        return optimizer
    name = str(optimizer).lower().replace("_", "-")
    if name in ("lm", "levenberg-marquardt"):
        return optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    if name == "dogleg":
        return optx.Dogleg(rtol=rtol, atol=atol)
    if name == "bfgs":
        return optx.BFGS(rtol=rtol, atol=atol)
    raise ValueError(f"unknown optimizer {optimizer!r}: 'levenberg-marquardt' (default), 'dogleg', 'bfgs', or an optimistix solver")


def _progress_callback(show, k, n, loss, data, reg, failed, accepted, t_ref=[0.0]):  # noqa: B006 - a clock
    if not bool(show):
        return
    k, n = int(k), int(n)
    if k == 0:
        t_ref[0] = time.perf_counter()
    width = 24
    done = int(round(width * (k + 1) / max(n, 1)))
    bar = "#" * done + "-" * (width - done)
    extra = f" ({int(failed)} frames failing)" if int(failed) else ""
    print(
        f"calibrate [{bar}] {k + 1:3d}/{n} loss {float(loss):.6e} (data {float(data):.4e}, reg {float(reg):.3e})"
        f"{' ' if bool(accepted) else ' rejected'}{extra} {time.perf_counter() - t_ref[0]:6.1f} s",
        file=sys.stdout,
        flush=True,
    )


def _run(solver, fn, p0, prob, steps: int, progress: bool):
    """Optimise inside one jitted loop: ``solver.init`` then ``solver.step`` / ``terminate``
    until done or ``steps``; records the loss after every step."""
    n_data = _n_data(prob)
    n_pen = int(prob.use.shape[0])
    # frames (path poses) solvable with the starting constants, as this very code solves them
    _, aux_start = _residuals(p0, prob)
    prob = eqx.tree_at(lambda pr: pr.use, prob, prob.use & aux_start["converged"])
    least_squares = isinstance(solver, optx.AbstractLeastSquaresSolver)
    f_struct, aux_struct = eqx.filter_eval_shape(fn, p0, prob)
    options = {}
    state = solver.init(fn, p0, prob, options, f_struct, aux_struct, frozenset())

    # the solver state holds non-array parts (a Jacobian operator's jaxpr) that stay the same
    # from step to step: carry the arrays, close over the rest (as optimistix does)
    dyn_state, static_state = eqx.partition(state, eqx.is_array)

    def cond(carry):
        k, y, dyn, done, hist = carry
        return (k < steps) & ~done

    def body(carry):
        k, y, dyn, done, hist = carry
        state = eqx.combine(dyn, static_state)
        n_acc = state.num_accepted_steps if hasattr(state, "num_accepted_steps") else k
        y, state, _ = solver.step(fn, y, prob, options, state, frozenset())
        done, result = solver.terminate(fn, y, prob, options, state, frozenset())
        if least_squares:
            r = state.f_info.residual
        else:
            r = _residuals(y, prob)[0]
        data = jnp.sum(r[:n_data] ** 2)
        pen = jnp.sum(r[n_data : n_data + n_pen] ** 2)
        reg = jnp.sum(r[n_data + n_pen :] ** 2)
        loss = data + pen + reg
        failed = jnp.round(pen / (FAIL_PENALTY_MM**2) * jnp.maximum(jnp.sum(prob.use), 1))
        accepted = (state.num_accepted_steps > n_acc) if hasattr(state, "num_accepted_steps") else jnp.array(True)
        accepted = accepted | (k == 0)
        hist = {
            "loss": hist["loss"].at[k].set(loss),
            "data": hist["data"].at[k].set(data),
            "reg": hist["reg"].at[k].set(reg),
            "accepted": hist["accepted"].at[k].set(accepted),
        }
        jax.debug.callback(_progress_callback, progress, k, steps, loss, data, reg, failed, accepted, ordered=True)
        dyn, _ = eqx.partition(state, eqx.is_array)
        return k + 1, y, dyn, done, hist

    hist0 = {
        "loss": jnp.full(steps, jnp.nan),
        "data": jnp.full(steps, jnp.nan),
        "reg": jnp.full(steps, jnp.nan),
        "accepted": jnp.zeros(steps, bool),
    }
    k, y, dyn, done, hist = jax.lax.while_loop(cond, body, (0, p0, dyn_state, jnp.array(False), hist0))
    # residuals, diagnostics and Jacobian of the data residuals (Gauss-Newton Hessian,
    # identifiability) at the start and at the optimum: one traced copy, mapped twice
    def evaluate(yy):
        r, lin, aux = jax.linearize(lambda z: _residuals(z, prob), yy, has_aux=True)
        J = jax.vmap(lin, out_axes=1)(jnp.eye(yy.shape[0], dtype=yy.dtype))[:n_data]
        return jnp.sum(r**2), aux, J

    loss01, aux01, J01 = jax.lax.map(evaluate, jnp.stack([p0, y]))
    first = jax.tree_util.tree_map(lambda a: a[0], (loss01, aux01))
    last = jax.tree_util.tree_map(lambda a: a[1], (loss01, aux01))
    return y, k, done, hist, J01[1], first, last, prob.use


_run_jit = eqx.filter_jit(_run)


# --------------------------------------------------------------------------- identifiability


@dataclass(frozen=True)
class Identifiability:
    """Eigen-analysis of the Gauss-Newton Hessian ``2 J^T J`` of the data loss at the optimum,
    in the scaled parameters (about 1 mm each).

    Attributes:
        labels: the scalar parameters (``"knee.ACL_origin[x]"``: components in the segment's
            anatomical frame, X anterior, Y proximal, Z lateral; normals as two tilts).
        eigenvalues: ``[P]`` descending (loss units per scaled unit^2).
        eigenvectors: ``[P, P]``, column k for eigenvalue k.
        sensitivity_mm: ``[P]`` RMS marker residual (mm; for a path, RMS of the deg and mm
            components) caused by moving the constants one scaled unit along each
            eigenvector from a perfect fit.
        null: ``[P]`` bool, the eigen-directions the data do not determine
            (``sensitivity_mm < null_tol``). With ~1 mm of marker noise over a few hundred
            frames, such a direction is uncertain by several millimetres.
        null_fraction: per scalar parameter, its share in the undetermined directions
            (0: determined; 1: not at all).
        gauge_fraction: per scalar parameter, its share in the *exact* gauges of
            sphere-on-plane contacts (see ``explanations``), a part of ``null_fraction``.
        alone_sensitivity_mm: per constant, the sensitivity of its least sensitive
            component when it alone is calibrated (the others fixed).
        not_identifiable: constants with a component whose null fraction >= 0.5.
        partly_identifiable: constants with a component whose null fraction is in [0.05, 0.5).
        identifiable: the others.
        n_gauge: how many undetermined directions are exact contact gauges.
        explanations: why the undetermined directions are undetermined.
        null_tol: the threshold (mm per scaled unit).
    """

    labels: tuple
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    sensitivity_mm: np.ndarray
    null: np.ndarray
    null_fraction: dict
    gauge_fraction: dict
    alone_sensitivity_mm: dict
    not_identifiable: tuple
    partly_identifiable: tuple
    identifiable: tuple
    n_gauge: int
    explanations: tuple
    null_tol: float

    @property
    def n_null(self) -> int:
        return int(np.sum(self.null))

    def split(self, delta) -> tuple[float, float]:
        """Norms of a scaled-parameter vector ``delta`` (e.g. estimate minus truth, see
        :meth:`CalibrationHistory.to_scaled`) in the determined and in the undetermined
        directions."""
        c = self.eigenvectors.T @ np.asarray(delta, float)
        return float(np.linalg.norm(c[~self.null])), float(np.linalg.norm(c[self.null]))

    def summary(self) -> str:
        s = self.sensitivity_mm
        lines = [
            f"identifiability: {len(s)} parameters, {len(s) - self.n_null} determined, {self.n_null} not determined by "
            f"the data (RMS change < {self.null_tol:g} per unit; {self.n_gauge} of them exact contact gauges); "
            f"sensitivities {s[0]:.3g} ... {s[-1]:.2g} per unit"
        ]
        if self.identifiable:
            lines.append("  identifiable: " + ", ".join(self.identifiable))
        if self.partly_identifiable:
            lines.append("  partly identifiable: " + ", ".join(self.partly_identifiable))
        if self.not_identifiable:
            lines.append("  not identifiable: " + ", ".join(self.not_identifiable))
        lines += ["  " + e for e in self.explanations]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "labels": list(self.labels),
            "eigenvalues": [float(x) for x in self.eigenvalues],
            "sensitivity_per_unit": [float(x) for x in self.sensitivity_mm],
            "null_directions": int(self.n_null),
            "gauge_directions": int(self.n_gauge),
            "null_tol": self.null_tol,
            "null_fraction": {k: float(v) for k, v in self.null_fraction.items()},
            "gauge_fraction": {k: float(v) for k, v in self.gauge_fraction.items()},
            "alone_sensitivity_per_unit": {k: float(v) for k, v in self.alone_sensitivity_mm.items()},
            "identifiable": list(self.identifiable),
            "partly_identifiable": list(self.partly_identifiable),
            "not_identifiable": list(self.not_identifiable),
            "explanations": list(self.explanations),
        }


def _gauges(layout: Parametrisation, p, fixed: dict) -> tuple[np.ndarray, list[str]]:
    """Exact null directions of sphere-on-plane contacts in the scaled parameters at ``p``:
    ``(C - A).n - r`` depends on the plane point A only through ``A.n + r``, so A moving
    within its plane, and A moving along n with r reduced as much, change nothing."""
    p = np.asarray(p, float)
    offs, k = {}, 0
    for c in layout.consts:
        offs[c.key] = (k, c)
        k += c.size
    vals = {c.key: np.asarray(v) for c, v in zip(layout.consts, layout.values(jnp.asarray(p)))}
    b = float(layout.bound)
    cols, names = [], []
    for key, (k, c) in offs.items():
        if c.kind != "point" or not c.name.endswith("_point"):
            continue
        elem = c.name[: -len("_point")]
        nkey = f"{c.joint}.{elem}_normal"
        n = vals[nkey] if nkey in vals else np.asarray(fixed[c.joint][f"{elem}_normal"], float)
        n = n / np.linalg.norm(n)
        dv_dp = 1.0 / np.cosh(p[k : k + 3] / b) ** 2  # d value / d p of the point, per component
        T = _tangents(n)
        moves = [T[0], T[1]]
        rkey = f"{c.joint}.{elem}_radius"
        for m_i, move in enumerate(moves + ([n] if rkey in offs else [])):
            g = np.zeros(layout.n)
            g[k : k + 3] = move / dv_dp
            if m_i == 2:  # A along n, r reduced by as much: (C - A).n - r unchanged
                kr, cr = offs[rkey]
                r0 = float(np.asarray(layout.start[layout.consts.index(cr)]))
                g[kr] = -1.0 / np.exp(p[kr] / r0)
            cols.append(g)
        names.append(f"{c.joint}.{elem}")
    return (np.stack(cols, axis=1) if cols else np.zeros((layout.n, 0))), names


def _identifiability(layout: Parametrisation, J, p, n_obs: float, null_tol: float, what: str, fixed_normals: dict) -> Identifiability:
    J = np.asarray(J, float)
    H = 2.0 * J.T @ J
    ev, V = np.linalg.eigh(H)
    order = np.argsort(ev)[::-1]
    ev, V = np.clip(ev[order], 0.0, None), V[:, order]
    labels = layout.labels()
    sens = np.sqrt(ev / 2.0 / max(n_obs, 1e-12))
    null = sens < null_tol
    Vn = V[:, null]
    frac = np.sum(Vn**2, axis=1)
    # exact gauges of the contacts, within the undetermined space
    G, gauge_names = _gauges(layout, p, fixed_normals)
    if G.shape[1] and Vn.shape[1]:
        Gp = Vn @ (Vn.T @ G)  # the part of each gauge inside the undetermined space (all of it, for exact gauges)
        U, sv, _ = np.linalg.svd(Gp, full_matrices=False)
        Ug = U[:, sv > 1e-6 * max(sv.max(), 1e-300)]
    else:
        Ug = np.zeros((layout.n, 0))
    gfrac = np.sum(Ug**2, axis=1)
    rest = Vn - Ug @ (Ug.T @ Vn)
    if rest.size:
        Ur, sr, _ = np.linalg.svd(rest, full_matrices=False)
        Ur = Ur[:, sr > 1e-6]
    else:
        Ur = np.zeros((layout.n, 0))
    owner = [c for c in layout.consts for _ in range(c.size)]
    null_fraction = dict(zip(labels, frac))
    gauge_fraction = dict(zip(labels, gfrac))
    not_id, partly, ident, alone = [], [], [], {}
    k = 0
    for c in layout.consts:
        blk = H[k : k + c.size, k : k + c.size]
        alone[c.key] = float(np.sqrt(max(np.linalg.eigvalsh(blk).min(), 0.0) / 2.0 / max(n_obs, 1e-12)))
        k += c.size
        f = max(null_fraction[lab] for lab in c.labels())
        (not_id if f >= 0.5 else partly if f >= 0.05 else ident).append(c.key)
    explanations = []
    if Ug.shape[1]:
        explanations.append(
            f"{Ug.shape[1]} exact gauges of the sphere-on-plane contacts {', '.join(gauge_names)}: (C - A).n - r = 0 "
            "sees the plane point A only through A.n + r, so A within its plane, and A along the normal against the "
            "radius, change nothing"
        )
    if Ur.shape[1]:
        rest_frac = np.sum(Ur**2, axis=1)
        share: dict = {}
        for i, c in enumerate(owner):
            share[c.key] = max(share.get(c.key, 0.0), rest_frac[i])
        worst = sorted(share, key=share.get, reverse=True)
        worst = [key for key in worst if share[key] >= 0.05]
        explanations.append(
            f"{Ur.shape[1]} directions that the {what} does not determine (a 1-DoF path fixes a curve of relative "
            "poses, not every constant: the constants can change together, along these directions, leaving the "
            "motion unchanged to first order; e.g. a ligament whose attachment moves along its own path stays "
            "the same length); most affected: " + ", ".join(f"{key} ({share[key]:.2f})" for key in worst[:12])
        )
    return Identifiability(
        labels=tuple(labels),
        eigenvalues=ev,
        eigenvectors=V,
        sensitivity_mm=sens,
        null=null,
        null_fraction=null_fraction,
        gauge_fraction=gauge_fraction,
        alone_sensitivity_mm=alone,
        not_identifiable=tuple(not_id),
        partly_identifiable=tuple(partly),
        identifiable=tuple(ident),
        n_gauge=int(Ug.shape[1]),
        explanations=tuple(explanations),
        null_tol=null_tol,
    )


# --------------------------------------------------------------------------- history


@dataclass
class CalibrationHistory:
    """What :func:`calibrate` did.

    Attributes:
        params: the calibrated constants (``"joint.constant"`` keys).
        loss, data_loss, reg_loss: ``[steps]`` after every optimiser step (at the last
            accepted point): total, data term (mm^2, or deg^2 + mm^2 for a path) and
            regularisation.
        accepted: ``[steps]`` whether the step was accepted.
        initial, final, prior: constants ``{key: value}`` (mm; unit normals).
        initial_loss, final_loss: data term before and after.
        before, after: per-trial (or path) residual summaries (see ``summary``).
        excluded_frames: ``{trial: [frames]}`` frames the solver could not solve with the
            starting constants, left out of the loss (or path targets not converged).
        failed_frames: frames that converged at the start but not with the final constants.
        identifiability: an :class:`Identifiability` (None when not computed).
        valid: ``{check: bool}``, whether the final constants are physically valid.
        converged: the optimiser's stopping rule was met before ``steps``.
        n_steps, seconds, optimizer, regularisation, loss_kind.
    """

    params: tuple
    loss: np.ndarray
    data_loss: np.ndarray
    reg_loss: np.ndarray
    accepted: np.ndarray
    initial: dict
    final: dict
    prior: dict
    initial_loss: float
    final_loss: float
    before: dict
    after: dict
    excluded_frames: dict
    failed_frames: dict
    identifiability: Identifiability | None
    valid: dict
    converged: bool
    n_steps: int
    seconds: float
    optimizer: str
    regularisation: float
    loss_kind: str
    _layout: Parametrisation | None = field(default=None, repr=False)

    def to_scaled(self, constants: dict) -> np.ndarray:
        """The scaled parameter vector (0 at the starting constants) of ``constants``
        (``{key: value}``, mm; e.g. the true constants of a synthetic subject), inverse of the
        parametrisation (normals: their tilts, projected on the two tangents)."""
        lay = self._layout
        out = []
        for c, v0, T in zip(lay.consts, lay.start, lay.tangent):
            v, v0 = np.asarray(constants[c.key], float), np.asarray(v0, float)
            if c.kind == "point":
                b = float(lay.bound)
                out.append(b * np.arctanh(np.clip((v - v0) / b, -1 + 1e-15, 1 - 1e-15)))
            elif c.kind == "length":
                out.append(np.atleast_1d(v0 * np.log(float(v) / v0)))
            else:
                n = v / np.linalg.norm(v)
                n = n / np.dot(n, v0)  # on the tangent plane of the starting normal
                out.append((np.asarray(T) @ (n - v0)) / NORMAL_UNIT)
        return np.concatenate(out)

    def changes(self) -> dict:
        """``{key: final - initial}`` (mm; normals: angle in degrees)."""
        out = {}
        for k, a in self.initial.items():
            b = self.final[k]
            if k.endswith("_normal"):
                out[k] = float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))
            else:
                out[k] = np.asarray(b) - np.asarray(a)
        return out

    def summary(self) -> str:
        lines = [
            f"calibrated {len(self.params)} constants ({self.loss_kind} loss, {self.optimizer}, regularisation "
            f"{self.regularisation:g}) in {self.n_steps} steps, {self.seconds:.1f} s"
            + ("" if self.converged else " (step limit reached)"),
            f"data loss {self.initial_loss:.4g} -> {self.final_loss:.4g}",
        ]
        for name in self.before:
            b, a = self.before[name], self.after[name]
            if "rms_mm" in b:
                lines.append(f"  {name}: marker RMS {b['rms_mm']:.3f} -> {a['rms_mm']:.3f} mm "
                             f"({a['n_converged']}/{a['n_frames']} frames converged)")
            else:
                lines.append(f"  {name}: path RMS {b['angle_rms_deg']:.3f} -> {a['angle_rms_deg']:.3f} deg, "
                             f"{b['displacement_rms_mm']:.3f} -> {a['displacement_rms_mm']:.3f} mm")
        ex = {k: v for k, v in self.excluded_frames.items() if v}
        if ex:
            lines.append("  excluded (not solvable with the starting constants): "
                         + "; ".join(f"{k}: {len(v)} frames {v[:8]}" for k, v in ex.items()))
        fa = {k: v for k, v in self.failed_frames.items() if v}
        if fa:
            lines.append("  failing with the final constants: " + "; ".join(f"{k}: {v[:8]}" for k, v in fa.items()))
        bad = [k for k, v in self.valid.items() if not v]
        lines.append("  mechanism valid" if not bad else f"  INVALID: {bad}")
        for k, d in self.changes().items():
            if k.endswith("_normal"):
                lines.append(f"  {k}: tilted {d:.2f} deg")
            else:
                d = np.atleast_1d(d)
                lines.append(f"  {k}: {np.round(np.atleast_1d(self.initial[k]), 2).tolist()} -> "
                             f"{np.round(np.atleast_1d(self.final[k]), 2).tolist()} (change {np.linalg.norm(d):.2f} mm)")
        if self.identifiability is not None:
            lines.append(self.identifiability.summary())
        return "\n".join(lines)

    def to_dict(self) -> dict:
        tolist = lambda d: {k: np.asarray(v).tolist() for k, v in d.items()}  # noqa: E731
        return {
            "params": list(self.params),
            "loss_kind": self.loss_kind,
            "optimizer": self.optimizer,
            "regularisation": self.regularisation,
            "steps": self.n_steps,
            "converged": self.converged,
            "seconds": self.seconds,
            "loss": [float(x) for x in self.loss],
            "data_loss": [float(x) for x in self.data_loss],
            "reg_loss": [float(x) for x in self.reg_loss],
            "accepted": [bool(x) for x in self.accepted],
            "initial_loss": self.initial_loss,
            "final_loss": self.final_loss,
            "constants_mm": {"initial": tolist(self.initial), "final": tolist(self.final), "prior": tolist(self.prior)},
            "before": self.before,
            "after": self.after,
            "excluded_frames": self.excluded_frames,
            "failed_frames": self.failed_frames,
            "valid": self.valid,
            "identifiability": None if self.identifiability is None else self.identifiability.to_dict(),
        }

    def plot(self, path=None):
        """Figure of the loss history (saved to ``path`` when given); returns the figure."""
        import matplotlib

        if path is not None:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.5))
        k = np.arange(1, len(self.loss) + 1)
        ax.semilogy(k, self.loss, "-", color="0.6", lw=1)
        ax.semilogy(k[self.accepted], self.loss[self.accepted], "o", ms=4, label="total (accepted steps)")
        pos = lambda x: np.where(np.asarray(x) > 0, x, np.nan)  # noqa: E731 - log axis: zeros left out
        ax.semilogy(k, pos(self.data_loss), "--", lw=1, label="data term")
        if np.nanmax(self.reg_loss) > 0:
            ax.semilogy(k, pos(self.reg_loss), ":", lw=1, label="regularisation")
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.set_xlabel("optimiser step")
        ax.set_ylabel("loss (mm$^2$)" if self.loss_kind == "markers" else "loss (deg$^2$ + mm$^2$)")
        ax.set_title(f"calibration of {len(self.params)} constants ({self.optimizer})", fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=120)
            plt.close(fig)
        return fig


# --------------------------------------------------------------------------- calibrate


from ..model._joint_models import spherical_version  # noqa: E402


def _initial_poses(model: Model, markers, settings: Solver, initial: str):
    """``[F, S, 12]`` initial guess of every frame (NaN: use the marker-based guess)."""
    F = markers.shape[0]
    if initial == "markers":
        return jnp.full((F, model.n_segments, 12), jnp.nan)
    if initial == "spherical":
        sol = solve_arrays(spherical_version(model), settings, markers, None)
        return jnp.where(sol.converged[:, None, None], sol.q, jnp.nan)
    raise ValueError(f"initial must be 'spherical' or 'markers', got {initial!r}")



def _marker_arrays(model: Model, trials):
    if isinstance(trials, (Trial, np.ndarray)) or (hasattr(trials, "shape") and not isinstance(trials, (list, tuple))):
        trials = [trials]
    if trials is None or len(trials) == 0:
        raise ValueError("loss='markers' needs trials: one or more gj.Trial (or [F, M, 3] marker arrays in metres)")
    arrays, names = [], []
    for i, t in enumerate(trials):
        arrays.append(np.asarray(as_marker_array(t, model), float))
        base = getattr(t, "name", None) or f"trial {i}"
        name = base if base not in names else f"{base} ({i})"
        names.append(name)
    return arrays, names


def _constants(layout: Parametrisation, p) -> dict:
    return {c.key: np.asarray(v) for c, v in zip(layout.consts, layout.values(jnp.asarray(p)))}


def _validity(layout: Parametrisation, model: Model, p, prob_kind: str, conv_ok: bool) -> dict:
    vals = _constants(layout, p)
    ok_pos = all(float(np.min(v)) > 0 for c, v in zip(layout.consts, vals.values()) if c.kind == "length")
    ok_unit = all(abs(float(np.linalg.norm(v)) - 1.0) < 1e-9 for c, v in zip(layout.consts, vals.values()) if c.kind == "normal")
    b = float(layout.bound)
    ok_pts = all(
        float(np.max(np.abs(v - np.asarray(v0)))) <= b + 1e-9
        for c, v, v0 in zip(layout.consts, vals.values(), layout.start)
        if c.kind == "point"
    )
    return {
        "lengths_and_radii_positive": bool(ok_pos),
        "normals_unit": bool(ok_unit),
        "points_within_bounds": bool(ok_pts),
        ("all_frames_solved" if prob_kind == "markers" else "path_assembles"): bool(conv_ok),
    }


@float64
def calibrate(
    model: Model,
    trials=None,
    params=("knee",),
    loss="markers",
    regularisation: float = 1.0,
    steps: int = 30,
    optimizer="levenberg-marquardt",
    *,
    prior: Model | None = None,
    settings: Solver | None = None,
    initial: str = "spherical",
    bound_mm: float = 20.0,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    progress: bool = True,
    identifiability: bool = True,
    null_tol: float = 0.01,
):
    """Fit parallel-mechanism constants to data by gradient through the solver.

    Args:
        model: the starting model (its P constants are the starting values, and the
            regularisation prior unless ``prior`` is given).
        trials: for ``loss="markers"``: a :class:`~gojax.Trial` or ``[F, M, 3]`` marker
            array (metres), or a list of them; ignored for a :class:`PathTarget`.
        params: what to calibrate (see :func:`resolve_params`): ``("knee",)``,
            ``("knee.ACL_length", "knee.PCL")``, ``("ankle",)``, ``"knee.*_length"``...
        loss: ``"markers"`` (mean over frames of the weighted squared marker residuals,
            mm^2) or a :class:`PathTarget` (passive path against a reference motion).
        regularisation: lambda of ``lambda * sum(((value - prior) / scale)^2)`` (scale 1 mm,
            1 degree for normals); 0 for none.
        steps: maximum optimiser steps (each is one whole-trial solve and its Jacobian).
        optimizer: "levenberg-marquardt" (default), "dogleg", "bfgs" or an optimistix
            least-squares solver or minimiser.
        prior: model whose constants the regularisation pulls towards (default ``model``).
        settings: solver settings of every solve (default KKT, ``lax.map``).
        initial: initial guess of every frame's solve: "spherical" (default: the solution
            of the same model with spherical knee and ankle, computed once; a parallel
            mechanism has several assembly branches and Newton's method started from the
            markers can land on a wrong one on real data) or "markers" (the marker-based
            guess of :func:`gojax.solve`). Either is fixed during the calibration, so the
            loss is a deterministic, continuous function of the constants.
        bound_mm: how far (mm, scaled by shank length / 0.40 m) a point may move from its
            starting value.
        rtol, atol: the optimiser's stopping tolerances (on the parameters, ~mm, and residuals).
        progress: print a progress bar with the loss after every step.
        identifiability: compute the :class:`Identifiability` at the optimum.
        null_tol: a direction of the constants is "not determined by the data" when moving
            them 1 mm (scaled unit) along it changes the RMS marker residual (path residual)
            by less than this (mm; deg or mm).

    Returns:
        ``(calibrated_model, history)``: the model with the fitted constants and a
        :class:`CalibrationHistory` (``print(history.summary())``).

    Frames that the solver cannot solve with the starting constants are excluded from the
    loss and reported; a step with which other frames would fail is rejected.
    """
    t0 = time.perf_counter()
    if not isinstance(model, Model):
        raise TypeError(
            f"gj.calibrate fits the mechanism constants of a Model (got {type(model).__name__}); to build a model "
            "from a static trial use gj.build_model(static, joints=..., side=...) (gojax.calibration)"
        )
    settings = settings or Solver()
    if not regularisation >= 0:
        raise ValueError(f"regularisation must be >= 0, got {regularisation}")
    if int(steps) < 1:
        raise ValueError("steps must be >= 1")
    keys = resolve_params(model, params)
    layout = _make_layout(model, keys, prior if prior is not None else model, bound_mm)
    p0 = jnp.zeros(layout.n)
    reg = jnp.asarray(math.sqrt(float(regularisation)))
    solver = _make_solver(optimizer, rtol, atol)

    if isinstance(loss, PathTarget):
        kind = "path"
        if loss.joint not in {c.joint for c in layout.consts}:
            raise ValueError(f"the path target is for the {loss.joint} but params name only {sorted({c.joint for c in layout.consts})}")
        if model.joint(loss.joint).n_equations != 5:
            raise ValueError(f"the {loss.joint} is not a 1-DoF mechanism (5 equations); it has no passive path")
        flex = np.atleast_1d(np.asarray(loss.flexion, float))
        n_up, n_down = _grid_sizes(flex, 15.0)
        prob = _PathProblem(
            model=model, layout=layout, flexion=jnp.asarray(flex), angles=jnp.asarray(loss.angles, float),
            displacements=jnp.asarray(loss.displacements, float),
            weights=jnp.asarray([loss.angle_weight, loss.displacement_weight], float), use=jnp.ones(flex.shape[0], bool),
            reg=reg, joint=loss.joint, n_up=n_up, n_down=n_down,
        )
        names = [f"{loss.joint} path" + (f" vs {loss.source}" if loss.source else "")]
        bounds = [(0, len(flex))]
    elif isinstance(loss, str) and loss == "markers":
        kind = "markers"
        arrays, names = _marker_arrays(model, trials)
        markers = jnp.asarray(np.concatenate(arrays, axis=0))
        q_init = _initial_poses(model, markers, settings, initial)
        prob = _MarkerProblem(model=model, layout=layout, markers=markers, q_init=q_init,
                              use=jnp.ones(markers.shape[0], bool), reg=reg, settings=settings)
        edges = np.cumsum([0] + [a.shape[0] for a in arrays])
        bounds = list(zip(edges[:-1], edges[1:]))
    else:
        raise ValueError(f"unknown loss {loss!r}: 'markers' or a gj.PathTarget")

    fn = _ScalarLoss() if isinstance(solver, optx.AbstractMinimiser) else _residuals
    if progress:
        n_items = int(prob.use.shape[0])
        print(f"calibrate: {layout.n} parameters ({len(keys)} constants: {', '.join(keys[:6])}{' ...' if len(keys) > 6 else ''}), "
              f"{n_items} {'frames' if kind == 'markers' else 'path poses'}, compiling...", flush=True)
    y, k, done, hist, J, (l0, aux0), (l1, aux1), use = _run_jit(solver, fn, p0, prob, int(steps), jnp.asarray(bool(progress)))
    use = np.asarray(use)
    if not use.any():
        raise ValueError(
            "no frame could be solved with the starting constants: check the model and the trials"
            + (" (try initial='spherical')" if kind == "markers" and initial == "markers" else "")
        )
    y = np.asarray(y)
    n_steps = int(k)
    calibrated = layout.apply(model, jnp.asarray(y))

    def summarise(aux):
        conv = np.asarray(aux["converged"])
        out = {}
        for name, (a, b) in zip(names, bounds):
            sel = slice(a, b)
            u = use[sel]
            c = conv[sel] & u
            if kind == "markers":
                sq = np.asarray(aux["frame_sq"])[sel][c]
                nv = np.asarray(aux["n_visible"])[sel][c]
                rms = float(np.sqrt(sq.sum() / max(nv.sum(), 1)))
                out[name] = {"rms_mm": rms, "loss_mm2": float(sq.mean()) if sq.size else float("nan"),
                             "n_frames": int(b - a), "n_used": int(u.sum()), "n_converged": int(c.sum())}
            else:
                ae = np.asarray(aux["angle_error"])[c][:, 1:]
                de = np.asarray(aux["displacement_error"])[c]
                out[name] = {"angle_rms_deg": float(np.sqrt(np.mean(ae**2))), "displacement_rms_mm": float(np.sqrt(np.mean(de**2))),
                             "angle_max_deg": float(np.max(np.abs(ae))), "displacement_max_mm": float(np.max(np.abs(de))),
                             "n_frames": int(b - a), "n_used": int(u.sum()), "n_converged": int(c.sum())}
        return out

    before, after = summarise(aux0), summarise(aux1)
    conv1 = np.asarray(aux1["converged"])
    excluded = {name: np.flatnonzero(~use[a:b]).tolist() for name, (a, b) in zip(names, bounds)}
    failed = {name: np.flatnonzero(use[a:b] & ~conv1[a:b]).tolist() for name, (a, b) in zip(names, bounds)}
    valid = _validity(layout, calibrated, y, kind, not any(failed.values()))
    if kind == "markers":
        n_obs = float(np.mean(np.asarray(aux1["n_visible"])[use & conv1])) if (use & conv1).any() else 1.0
        what = "observed motion"
    else:
        n_obs = 5.0
        what = "reference path"
    fixed = {j: {k: np.asarray(v) for k, v in mechanism_constants(model, j).items()} for j in {c.joint for c in layout.consts}}
    ident = _identifiability(layout, J, y, n_obs, null_tol, what, fixed) if identifiability else None
    opt_name = type(solver).__name__
    history = CalibrationHistory(
        params=keys,
        loss=np.asarray(hist["loss"])[:n_steps],
        data_loss=np.asarray(hist["data"])[:n_steps],
        reg_loss=np.asarray(hist["reg"])[:n_steps],
        accepted=np.asarray(hist["accepted"])[:n_steps],
        initial=_constants(layout, np.zeros(layout.n)),
        final=_constants(layout, y),
        prior={c.key: np.asarray(v) for c, v in zip(layout.consts, layout.prior)},
        initial_loss=float(aux0["data_loss"]),
        final_loss=float(aux1["data_loss"]),
        before=before,
        after=after,
        excluded_frames=excluded,
        failed_frames=failed,
        identifiability=ident,
        valid=valid,
        converged=bool(done),
        n_steps=n_steps,
        seconds=time.perf_counter() - t0,
        optimizer=opt_name,
        regularisation=float(regularisation),
        loss_kind=kind,
        _layout=layout,
    )
    if progress:
        print(history.summary(), flush=True)
    return calibrated, history


# --------------------------------------------------------------------------- files (gojax calibrate)


def _build_model_fn():
    try:
        from ..subject._static import build_model  # the colleague's model construction
    except ImportError as e:  # pragma: no cover - depends on the tree
        raise RuntimeError(f"gojax.calibration.build_model is not available ({e}); build the model yourself and call calibrate()") from e
    return build_model


@float64
def calibrate_files(
    static,
    trials,
    model: str = "PPS",
    params=("knee",),
    out=None,
    side: str = "right",
    steps: int = 30,
    *,
    regularisation: float = 1.0,
    markerset=None,
    settings: Solver | None = None,
    initial: str = "spherical",
    progress: bool = True,
) -> dict:
    """``gojax calibrate STATIC TRIAL [TRIAL ...]``: build a model from a static trial,
    calibrate its mechanism constants on the trials, write the results.

    Args:
        static: static trial (C3D/TRC path or :class:`~gojax.Trial`).
        trials: one or more dynamic trials (paths or Trials).
        model: joint model string (ankle, knee, hip), e.g. "PPS" or "SPS".
        params: constants to calibrate (see :func:`resolve_params`).
        out: output folder (created): ``constants.json`` (calibrated constants in mm,
            before / after / prior), ``residuals.json`` (marker RMS before and after, per
            trial), ``history.json`` (everything), ``loss_history.png`` (figure).
        side: "right" or "left".
        steps, regularisation, settings, initial, progress: as :func:`calibrate`.
        markerset: passed to the model construction.

    Returns:
        A summary dict (the JSON contents and the paths written), with the calibrated
        model under ``"model"`` and the history under ``"history"``.
    """
    from ..subject._static import load_standard, rename_labels

    if isinstance(trials, (str, Path, Trial)):
        trials = [trials]
    loaded = []
    for t in trials:
        tr, _, _ = load_standard(t)
        loaded.append(tr)
    common = set(loaded[0].labels)
    for tr in loaded[1:]:
        common &= set(tr.labels)
    rename, prepare = {}, None
    try:  # the static calibration, which also gives the marker set's renaming of the labels
        from ..subject._static import calibrate_static
    except ImportError:  # pragma: no cover - only build_model available
        calibrate_static = None
    if calibrate_static is not None:
        cal = calibrate_static(static, model, side, markerset, labels=sorted(common))
        base = cal.model
        rename = dict(cal.markerset.rename)
        prepare = getattr(cal, "prepare", None)
    else:  # pragma: no cover
        build_model = _build_model_fn()
        sig = inspect.signature(build_model).parameters
        kw = {"joints": model, "side": side, "markerset": markerset}
        if "trials" in sig:
            kw["trials"] = loaded
        elif "labels" in sig:
            kw["labels"] = sorted(common)
        base = build_model(static, **kw)
    loaded = [prepare(tr) if prepare is not None else rename_labels(tr, rename) for tr in loaded]
    calibrated, history = calibrate(base, loaded, params=params, regularisation=regularisation, steps=steps,
                                    settings=settings, initial=initial, progress=progress)
    result = {
        "model": model,
        "side": side,
        "static": str(getattr(static, "name", static)),
        "trials": [tr.name for tr in loaded],
        "params": list(history.params),
        "constants_mm": history.to_dict()["constants_mm"],
        "before": history.before,
        "after": history.after,
        "valid": history.valid,
        "identifiability": None if history.identifiability is None else history.identifiability.to_dict(),
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        consts = {
            "model": model, "side": side, "units": "mm (points in each segment's anatomical frame; unit normals)",
            "params": list(history.params), **history.to_dict()["constants_mm"],
            "not_identifiable": [] if history.identifiability is None else list(history.identifiability.not_identifiable),
        }
        (out / "constants.json").write_text(json.dumps(consts, indent=2))
        (out / "residuals.json").write_text(json.dumps({"before": history.before, "after": history.after,
                                                        "excluded_frames": history.excluded_frames,
                                                        "failed_frames": history.failed_frames}, indent=2))
        (out / "history.json").write_text(json.dumps(history.to_dict(), indent=2))
        history.plot(out / "loss_history.png")
        result["files"] = [str(out / n) for n in ("constants.json", "residuals.json", "history.json", "loss_history.png")]
    result["calibrated_model"] = calibrated
    result["history"] = history
    return result
