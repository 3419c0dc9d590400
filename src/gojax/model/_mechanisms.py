"""Parallel mechanisms (P joints): ligaments of constant length and sphere-on-plane contacts.

A preset is *data*: points, unit normals, radii and lengths, in millimetres, each in
the anatomical frame of the segment it belongs to, with its source. The anatomical
frame of a segment in a joint is

* the proximal segment (thigh at the knee, shank at the ankle): its Buv frame
  (X = u anterior, Y proximal, Z lateral) with origin at its distal point rD;
* the distal shank: its Buv frame, origin rP (the knee centre);
* the distal foot: its Buw frame turned by -90 degrees about Z (X anterior,
  Y superior, Z lateral), origin rP (the ankle centre).

At the mechanism's *reference pose* the two frames coincide, which is how the
published constants are given (Feikes et al. 2003; Di Gregorio et al. 2007). Radii
and lengths left as ``None`` are derived at that pose, so that the reference pose
satisfies every equation. Constants are converted to natural coordinates with
``n = B^-1 x`` (plus (0, -1, 0) when x is relative to rD), scaled to the subject by
the ratio of its shank length to :data:`REFERENCE_SHANK_LENGTH`, and mirrored
(Z -> -Z) for a left limb.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._config import float64
from .._errors import InputError, UnknownNameError
from ..geometry import _frames as frames
from ..geometry import _natural as natural
from ..geometry._namespace import host_float, namespace
from ._model import FOOT, SHANK, THIGH, Model
from ._presets import MechanismPreset, preset
from ._primitives import Joint, Ligament, SphereOnPlane, Spherical

__all__ = [
    "mechanism_joint",
    "mechanism_constants",
    "with_mechanism_constants",
]

# --------------------------------------------------------------------------- conversion to natural coordinates


def _role_frame(model_or_geom, segment: int, role: str, is_foot: bool):
    """(B matrix, origin shift n0, axis permutation) of a segment's anatomical frame."""
    L, a, b, g = model_or_geom
    kind = "uw" if is_foot else "uv"
    B = frames.b_matrix(L[segment], a[segment], b[segment], g[segment], kind)
    shift = np.asarray(natural.DISTAL) if role == "proximal" else np.zeros(3)
    return B, shift


def _to_buw_axes(x):
    # anatomical (X anterior, Y superior, Z lateral) -> foot Buw axes (X superior, Y posterior, Z lateral)
    return namespace(x).stack([x[..., 1], -x[..., 0], x[..., 2]], -1)


def _from_buw_axes(p):
    return namespace(p).stack([-p[..., 1], p[..., 0], p[..., 2]], -1)


def _point_to_natural(x_m, geom, segment, role, is_foot, direction=False):
    B, shift = _role_frame(geom, segment, role, is_foot)
    x = host_float(x_m)
    if is_foot:
        x = _to_buw_axes(x)
    n = natural.solve3(B, x)
    return n if direction else n + shift


def _natural_to_point(n, geom, segment, role, is_foot, direction=False):
    B, shift = _role_frame(geom, segment, role, is_foot)
    n = host_float(n)
    x = B @ (n if direction else n - shift)
    return _from_buw_axes(x) if is_foot else x


def _segments(joint: str):
    if joint == "knee":
        return THIGH, SHANK, False
    if joint == "ankle":
        return SHANK, FOOT, True
    raise InputError(f"parallel mechanisms are defined for the 'knee' and the 'ankle', not {joint!r}")


@float64
def mechanism_joint(preset_: MechanismPreset | str, geometry, side: str = "right", scale: float = 1.0) -> Joint:
    """A P joint from a preset, for a model whose segment shapes are ``geometry``
    ``(L, alpha, beta, gamma)`` arrays ``[S]``; ``scale`` multiplies every constant
    (subject size), ``side="left"`` mirrors it."""
    p = preset(preset_) if isinstance(preset_, str) else preset_.derived()
    p.validate()
    if side == "left":
        p = p.mirrored()
    p = p.scaled(scale)
    prox, dist, foot_is_distal = _segments(p.joint)
    geom = tuple(host_float(x) for x in geometry)
    role_seg = {"proximal": prox, "distal": dist}
    other = {"proximal": "distal", "distal": "proximal"}

    def conv(x_mm, role, direction=False):
        seg = role_seg[role]
        is_foot = foot_is_distal and role == "distal"
        x = host_float(x_mm) * (1.0 if direction else 1e-3)
        return _point_to_natural(x, geom, seg, role, is_foot, direction)

    cons, names = [], []
    if p.spherical_centre is not None:
        cons.append(Spherical(prox, dist, conv(p.spherical_centre, "proximal"), conv(p.spherical_centre, "distal")))
        names.append("spherical")
    for c in p.contacts:
        plane_role = other[c.sphere_on]
        cons.append(
            SphereOnPlane(
                sphere_segment=role_seg[c.sphere_on],
                plane_segment=role_seg[plane_role],
                centre=conv(c.centre, c.sphere_on),
                plane_point=conv(c.point, plane_role),
                normal=conv(c.normal, plane_role, direction=True),
                radius=1e-3 * c.radius,
            )
        )
        names.append(c.name)
    for g in p.ligaments:
        ins_role = other[g.origin_on]
        cons.append(
            Ligament(
                origin_segment=role_seg[g.origin_on],
                insertion_segment=role_seg[ins_role],
                origin=conv(g.origin, g.origin_on),
                insertion=conv(g.insertion, ins_role),
                length=1e-3 * g.length,
            )
        )
        names.append(g.name)
    return Joint(name=p.joint, kind="P", proximal=prox, distal=dist, constraints=tuple(cons), names=tuple(names))


def _geom(model: Model):
    return tuple(host_float(x) for x in (model.length, model.alpha, model.beta, model.gamma))


def _p_joint(model: Model, joint: str) -> tuple[int, Joint]:
    for k, j in enumerate(model.joints):
        if j.name == joint:
            if j.kind != "P":
                raise InputError(f"the {joint} of this model is a {j.kind} joint, not a parallel mechanism (P)")
            return k, j
    raise UnknownNameError(f"model has no joint {joint!r}; it has {model.joint_names}")


def _role_of(j: Joint, segment: int) -> str:
    return "proximal" if segment == j.proximal else "distal"


@float64
def mechanism_constants(model: Model, joint: str) -> dict:
    """The constants of a model's P joint, in millimetres, each in its segment's
    anatomical frame (see the module docstring), unit normals unitless:
    ``<contact>_centre``, ``<contact>_point``, ``<contact>_normal``, ``<contact>_radius``,
    ``<ligament>_origin``, ``<ligament>_insertion``, ``<ligament>_length``
    (and ``spherical_centre_proximal`` / ``_distal`` for a spherical joint)."""
    _, j = _p_joint(model, joint)
    geom = _geom(model)
    foot_distal = model.kind_of(j.distal) == "foot"

    def back(n, seg, direction=False):
        role = _role_of(j, seg)
        x = _natural_to_point(n, geom, seg, role, foot_distal and role == "distal", direction)
        return x if direction else 1e3 * x

    out = {}
    for name, c in zip(j.names, j.constraints):
        if isinstance(c, SphereOnPlane):
            out[f"{name}_centre"] = back(c.centre, c.sphere_segment)
            out[f"{name}_point"] = back(c.plane_point, c.plane_segment)
            out[f"{name}_normal"] = back(c.normal, c.plane_segment, direction=True)
            out[f"{name}_radius"] = 1e3 * c.radius
        elif isinstance(c, Ligament):
            out[f"{name}_origin"] = back(c.origin, c.origin_segment)
            out[f"{name}_insertion"] = back(c.insertion, c.insertion_segment)
            out[f"{name}_length"] = 1e3 * c.length
        elif isinstance(c, Spherical):
            out[f"{name}_centre_proximal"] = back(c.proximal_point, c.proximal)
            out[f"{name}_centre_distal"] = back(c.distal_point, c.distal)
    return out


_FIELDS = {
    SphereOnPlane: {
        "centre": ("centre", "sphere_segment", False),
        "point": ("plane_point", "plane_segment", False),
        "normal": ("normal", "plane_segment", True),
        "radius": ("radius", None, False),
    },
    Ligament: {
        "origin": ("origin", "origin_segment", False),
        "insertion": ("insertion", "insertion_segment", False),
        "length": ("length", None, False),
    },
    Spherical: {
        "centre_proximal": ("proximal_point", "proximal", False),
        "centre_distal": ("distal_point", "distal", False),
    },
}


@float64
def with_mechanism_constants(model: Model, joint: str, **changes) -> Model:
    """A new model whose P joint has the given constants replaced (names and units as in
    :func:`mechanism_constants`). Works on traced JAX values, so gradients flow through it.
    Normals are normalised. Concrete values are validated (positive lengths and radii,
    non-zero normals)."""
    k, j = _p_joint(model, joint)
    geom = _geom(model)
    foot_distal = model.kind_of(j.distal) == "foot"
    by_name = dict(zip(j.names, range(len(j.constraints))))
    cons = list(j.constraints)
    for key, value in changes.items():
        name, _, what = key.partition("_")
        if (
            name not in by_name
            or type(cons[by_name[name]]) not in _FIELDS
            or what not in _FIELDS[type(cons[by_name[name]])]
        ):
            valid = sorted(mechanism_constants(model, joint))
            raise UnknownNameError(f"{joint} has no constant {key!r}; valid names: {valid}")
        c = cons[by_name[name]]
        attr, seg_attr, direction = _FIELDS[type(c)][what]
        v = host_float(value)
        if not isinstance(v, jax.core.Tracer):
            vv = np.asarray(v)
            if what in ("radius", "length") and not np.all(vv > 0):
                raise InputError(f"{joint}.{key} = {vv} mm: it must be > 0")
            if what == "normal" and not np.linalg.norm(vv) > 1e-9:
                raise InputError(f"{joint}.{key} is a zero vector: give the unit normal of the plane")
            if what not in ("radius", "length", "normal") and np.linalg.norm(vv) > 150.0:
                raise InputError(
                    f"{joint}.{key} lies {np.linalg.norm(vv):.0f} mm from the joint centre, outside the segment (mm expected)"
                )
        if seg_attr is None:
            new = 1e-3 * v
        else:
            seg = getattr(c, seg_attr)
            role = _role_of(j, seg)
            if direction:
                v = v / namespace(v).linalg.norm(v)
            new = _point_to_natural(
                v if direction else 1e-3 * v, geom, seg, role, foot_distal and role == "distal", direction
            )
        new = new if isinstance(new, jax.core.Tracer) else jnp.asarray(new)  # a model holds JAX arrays
        c = eqx.tree_at(lambda x, attr=attr: getattr(x, attr), c, new)
        cons[by_name[name]] = c
    new_joint = eqx.tree_at(lambda x: x.constraints, j, tuple(cons))
    joints = list(model.joints)
    joints[k] = new_joint
    return eqx.tree_at(lambda m: m.joints, model, tuple(joints))
