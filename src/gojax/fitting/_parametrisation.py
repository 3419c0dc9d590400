"""Scaled parameters of a mechanism's constants, and the bounded maps that keep them valid.

A fit moves a flat vector ``p`` of scaled parameters (every unit about one millimetre),
``p = 0`` being the starting model. Each constant (names of
:func:`gojax.model.mechanism_constants`, mm in its segment's anatomical frame) is a map of
its own parameters that stays physically valid whatever ``p`` is:

* a point (sphere centre, plane point, ligament attachment, spherical-joint centre) is
  ``start + b tanh(p / b)`` (mm), ``b = bound_mm * shank length / 0.40 m`` (the shank of the
  fitted mechanisms' limb; the mean of both shanks when a model of both limbs has mechanisms
  of both sides fitted): it stays within ``b`` of its starting value in each coordinate, inside
  its segment;
* a length or radius is ``start * exp(p / start)``: always > 0 (one unit of ``p`` is 1 mm
  near the start);
* a unit normal is ``normalise(start + NORMAL_UNIT * (p1 t1 + p2 t2))`` with ``t1, t2``
  orthonormal to the starting normal: always a unit vector, two parameters (one unit is
  about 1 degree of tilt), no spurious scale direction.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._config import float64
from .._errors import FittingError
from ..model import REFERENCE_SHANK_LENGTH, Model, is_bilateral, mechanism_constants, with_mechanism_constants

__all__ = ["NORMAL_UNIT", "Parametrisation", "parametrisation", "resolve_params", "tangents"]

#: One scaled unit of a normal's tilt (radians): 1 degree.
NORMAL_UNIT = float(np.deg2rad(1.0))

# what a constant is, from the part of its name after the element: "ACL_origin" -> point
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


@dataclass(frozen=True)
class Constant:
    """One fitted constant: ``joint`` ("knee", "ankle"; "right_knee" ... in a model of both
    limbs) and ``name`` ("ACL_origin")."""

    joint: str
    name: str

    @property
    def kind(self) -> str:
        """ "point", "normal" or "length" (lengths and radii)."""
        return _KINDS[self.name.partition("_")[2]]

    @property
    def size(self) -> int:
        """How many scaled parameters it has (3, 2 or 1)."""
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
    (``"knee.*_length"``). Names are those of :func:`gojax.model.mechanism_constants`. In a
    model of both limbs (:func:`gojax.model.bilateral_model`) a joint is named with its side:
    ``"right_knee"``, ``"left_knee.ACL_length"``.

    Raises:
        FittingError: an entry that names no joint, a joint that is not a parallel
            mechanism, or no constant of it.
    """
    params = (params,) if isinstance(params, str) else tuple(params)
    if not params:
        raise FittingError("params is empty: name a mechanism ('knee', 'ankle') or constants ('knee.ACL_length')")
    out: list[str] = []
    for entry in params:
        joint, _, pattern = str(entry).partition(".")
        if joint not in model.joint_names:
            sided = [f"{s}_{joint}" for s in ("right", "left") if f"{s}_{joint}" in model.joint_names]
            hint = (
                f": this model has both limbs, name the side ({' or '.join(repr(x) for x in sided)})"
                if is_bilateral(model) and sided
                else ""
            )
            raise FittingError(f"model has no joint {joint!r}{hint}; it has {model.joint_names}")
        if joint not in _p_joints(model):
            raise FittingError(
                f"the {joint} of this model is a {model.joint(joint).kind} joint: only parallel mechanisms (P) have "
                f"constants to fit (this model's P joints: {_p_joints(model) or 'none'}; use e.g. joints='PPS')"
            )
        names = [n for n in mechanism_constants(model, joint) if n.partition("_")[2] in _KINDS]
        if not pattern:
            hit = names
        elif pattern in names:
            hit = [pattern]
        else:
            hit = [n for n in names if n.startswith(pattern + "_")] or [
                n for n in names if fnmatch.fnmatchcase(n, pattern)
            ]
        if not hit:
            raise FittingError(f"{joint} has no constant matching {pattern!r}; valid names: {names}")
        out += [f"{joint}.{n}" for n in hit if f"{joint}.{n}" not in out]
    return tuple(out)


def tangents(n) -> np.ndarray:
    """``[2, 3]``: two orthonormal vectors orthogonal to the direction ``n``."""
    n = np.asarray(n, float)
    n = n / np.linalg.norm(n)
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2])


class Parametrisation(eqx.Module):
    """Where every fitted constant sits in the flat vector of scaled parameters ``p``, and
    how ``p`` maps to valid constants (see the module docstring). ``p = 0`` is the starting
    model. Build one with :func:`parametrisation`.

    Attributes:
        consts: the fitted constants, in the order of their parameters.
        start, prior: their starting and prior values (mm; unit normals).
        tangent: per constant, ``[2, 3]`` tangents of the starting normal (zeros otherwise).
        bound: ``b`` (mm), how far a point may move from its start in each coordinate.
    """

    consts: tuple = eqx.field(static=True)
    start: tuple
    prior: tuple
    tangent: tuple
    bound: jax.Array

    @property
    def n(self) -> int:
        """Number of scalar parameters."""
        return sum(c.size for c in self.consts)

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(c.key for c in self.consts)

    def labels(self) -> list[str]:
        """Names of the scalar parameters (``"knee.ACL_origin[x]"``, ``"knee.medial_normal[tilt1]"``)."""
        return [lab for c in self.consts for lab in c.labels()]

    def values(self, p) -> list:
        """The constants (mm; unit normals) at the scaled parameters ``p``."""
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

    def constants(self, p) -> dict:
        """``{key: value}`` (numpy; mm, unit normals) at ``p``."""
        return {c.key: np.asarray(v) for c, v in zip(self.consts, self.values(jnp.asarray(p)))}

    def scaled(self, constants: dict) -> np.ndarray:
        """The scaled parameters of ``constants`` (``{key: value}``, mm; e.g. the true constants
        of a synthetic subject): the inverse of :meth:`values` (normals: their tilts, projected
        on the two tangents)."""
        out = []
        b = float(self.bound)
        for c, v0, T in zip(self.consts, self.start, self.tangent):
            v, v0 = np.asarray(constants[c.key], float), np.asarray(v0, float)
            if c.kind == "point":
                out.append(b * np.arctanh(np.clip((v - v0) / b, -1 + 1e-15, 1 - 1e-15)))
            elif c.kind == "length":
                out.append(np.atleast_1d(v0 * np.log(float(v) / v0)))
            else:
                n = v / np.linalg.norm(v)
                n = n / np.dot(n, v0)  # on the tangent plane of the starting normal
                out.append((np.asarray(T) @ (n - v0)) / NORMAL_UNIT)
        return np.concatenate(out)

    def scaled_deviation(self, p):
        """``(value - prior) / scale`` of every component, flat: scale 1 mm for points,
        lengths and radii, ``NORMAL_UNIT`` for the components of normals."""
        parts = []
        for c, v, pr in zip(self.consts, self.values(p), self.prior):
            s = NORMAL_UNIT if c.kind == "normal" else 1.0
            parts.append(jnp.atleast_1d((v - pr) / s))
        return jnp.concatenate(parts)

    def apply(self, model: Model, p) -> Model:
        """``model`` with the constants at ``p`` (jit- and grad-friendly)."""
        by_joint: dict = {}
        for c, v in zip(self.consts, self.values(p)):
            by_joint.setdefault(c.joint, {})[c.name] = v
        for joint, changes in by_joint.items():
            model = with_mechanism_constants(model, joint, **changes)
        return model

    def validity(self, p) -> dict:
        """``{check: bool}``: lengths and radii positive, normals unit, points within ``bound``."""
        vals = self.constants(p)
        b = float(self.bound)
        of = lambda kind: [(v, v0) for c, v, v0 in zip(self.consts, vals.values(), self.start) if c.kind == kind]  # noqa: E731
        return {
            "lengths_and_radii_positive": all(float(np.min(v)) > 0 for v, _ in of("length")),
            "normals_unit": all(abs(float(np.linalg.norm(v)) - 1.0) < 1e-9 for v, _ in of("normal")),
            "points_within_bounds": all(float(np.max(np.abs(v - np.asarray(v0)))) <= b + 1e-9 for v, v0 in of("point")),
        }


def _shank_length(model: Model, joints) -> float:
    """Length (m) of the shank of the limb whose mechanisms ``joints`` are (the shank among each
    joint's two segments: the knee's distal, the ankle's proximal); the mean over the limbs when
    ``joints`` span both limbs of a bilateral model."""
    shanks = set()
    for name in joints:
        j = model.joint(name)
        seg = [s for s in (j.proximal, j.distal) if model.kind_of(s) == "shank"]
        if not seg:
            raise FittingError(
                f"the {name} links no shank ({model.segment_names[j.proximal]}, "
                f"{model.segment_names[j.distal]}): its constants have no scale"
            )
        shanks.add(seg[0])
    return float(np.mean([float(model.length[s]) for s in sorted(shanks)]))


@float64
def parametrisation(
    model: Model, params=("knee",), prior: Model | None = None, bound_mm: float = 20.0
) -> Parametrisation:
    """The parametrisation of ``params`` (see :func:`resolve_params`) around ``model``'s
    constants, regularised towards ``prior``'s (default: ``model``'s).

    ``par.apply(model, p)`` is the model with constants ``p`` (jit- and grad-friendly),
    ``par.values(p)`` the constants (mm), ``par.labels()`` the names of the ``par.n`` scalar
    parameters. For a loss of your own::

        par = gojax.fitting.parametrisation(model, "knee")
        g = jax.grad(lambda p: my_loss(par.apply(model, p)))(jnp.zeros(par.n))

    Raises:
        FittingError: ``params`` names nothing fittable, or ``prior`` lacks a constant.
    """
    prior = model if prior is None else prior
    consts = tuple(Constant(*key.split(".", 1)) for key in resolve_params(model, params))
    start, pri, tang = [], [], []
    own, prior_own = {}, {}
    for c in consts:
        if c.joint not in own:
            own[c.joint] = mechanism_constants(model, c.joint)
            try:
                prior_own[c.joint] = mechanism_constants(prior, c.joint)
            except (KeyError, ValueError) as e:
                raise FittingError(f"prior model has no {c.joint} mechanism to regularise towards: {e}") from None
        if c.name not in prior_own[c.joint]:
            raise FittingError(f"prior model's {c.joint} has no constant {c.name!r}")
        v0 = np.asarray(own[c.joint][c.name], float)
        start.append(jnp.asarray(v0))
        pri.append(jnp.asarray(np.asarray(prior_own[c.joint][c.name], float)))
        tang.append(jnp.asarray(tangents(v0) if c.kind == "normal" else np.zeros((2, 3))))
    scale = _shank_length(model, {c.joint for c in consts}) / REFERENCE_SHANK_LENGTH
    return Parametrisation(
        consts=consts, start=tuple(start), prior=tuple(pri), tangent=tuple(tang), bound=jnp.asarray(bound_mm * scale)
    )
