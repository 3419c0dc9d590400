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

from dataclasses import dataclass, field, replace

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ..geometry import _frames as frames

from ..geometry import _natural as natural
from ._primitives import Joint, Ligament, SphereOnPlane, Spherical
from ._model import FOOT, SHANK, THIGH, Model
from .._config import float64

__all__ = [
    "Contact",
    "LigamentSpec",
    "MechanismPreset",
    "PRESETS",
    "REFERENCE_SHANK_LENGTH",
    "preset",
    "mechanism_joint",
    "mechanism_constants",
    "with_mechanism_constants",
]

#: Shank length (m) of the specimens the presets describe, for scaling to a subject.
#: The sources do not state it; 0.40 m is an adult tibia (knee centre to ankle centre).
REFERENCE_SHANK_LENGTH = 0.40


@dataclass(frozen=True)
class Contact:
    """A sphere of one segment on a plane of the other (mm, anatomical frames).

    ``sphere_on`` is "proximal" or "distal": the segment that carries the sphere
    centre; the plane point and its unit normal (pointing towards the sphere) belong
    to the other segment.
    """

    name: str
    sphere_on: str
    centre: tuple
    point: tuple
    normal: tuple
    radius: float | None = None


@dataclass(frozen=True)
class LigamentSpec:
    """A ligament of constant length from ``origin`` (on ``origin_on``) to ``insertion`` (mm)."""

    name: str
    origin_on: str
    origin: tuple
    insertion: tuple
    length: float | None = None


@dataclass(frozen=True)
class MechanismPreset:
    """A joint mechanism given as data, with its source."""

    name: str
    joint: str
    contacts: tuple = ()
    ligaments: tuple = ()
    spherical_centre: tuple | None = None  # a spherical joint at this point (common frame, mm)
    source: str = ""
    published: dict = field(default_factory=dict)

    @property
    def n_equations(self) -> int:
        return len(self.contacts) + len(self.ligaments) + (3 if self.spherical_centre is not None else 0)

    def derived(self) -> MechanismPreset:
        """Radii and lengths computed at the reference pose where they are ``None``."""
        cs = []
        for c in self.contacts:
            n = np.asarray(c.normal, float)
            if not np.linalg.norm(n) > 1e-9:
                raise ValueError(f"{self.name}: contact {c.name!r} has a zero normal; give a unit vector towards the sphere")
            n = n / np.linalg.norm(n)
            r = c.radius
            if r is None:
                r = float(np.dot(np.subtract(c.centre, c.point), n))
            cs.append(replace(c, normal=tuple(n), radius=r))
        ls = [
            replace(g, length=float(np.linalg.norm(np.subtract(g.origin, g.insertion))) if g.length is None else g.length)
            for g in self.ligaments
        ]
        out = replace(self, contacts=tuple(cs), ligaments=tuple(ls))
        out.validate()
        return out

    def validate(self, scale: float = 1.0):
        """Raise ValueError for constants that cannot describe a joint."""
        far = 150.0 * scale
        for c in self.contacts:
            if c.sphere_on not in ("proximal", "distal"):
                raise ValueError(f"{self.name}: contact {c.name!r}: sphere_on must be 'proximal' or 'distal'")
            if c.radius is not None and not c.radius > 0:
                raise ValueError(f"{self.name}: contact {c.name!r} has radius {c.radius} mm; it must be > 0")
            for what, p in (("centre", c.centre), ("point", c.point)):
                if np.linalg.norm(p) > far:
                    raise ValueError(
                        f"{self.name}: contact {c.name!r} {what} {tuple(np.round(p, 1))} mm lies "
                        f"{np.linalg.norm(p):.0f} mm from the joint centre, outside the segment (> {far:.0f} mm); "
                        "constants are in millimetres, relative to the joint centre"
                    )
        for g in self.ligaments:
            if g.origin_on not in ("proximal", "distal"):
                raise ValueError(f"{self.name}: ligament {g.name!r}: origin_on must be 'proximal' or 'distal'")
            for what, p in (("origin", g.origin), ("insertion", g.insertion)):
                if np.linalg.norm(p) > far:
                    raise ValueError(
                        f"{self.name}: ligament {g.name!r} {what} lies {np.linalg.norm(p):.0f} mm from the joint "
                        f"centre, outside the segment (> {far:.0f} mm); constants are in millimetres"
                    )
            if g.length is not None:
                d = float(np.linalg.norm(np.subtract(g.origin, g.insertion)))
                if not g.length > 0:
                    raise ValueError(f"{self.name}: ligament {g.name!r} has length {g.length} mm; it must be > 0")
                if abs(g.length - d) > 0.25 * d:
                    raise ValueError(
                        f"{self.name}: ligament {g.name!r} of length {g.length:.1f} mm cannot reach between its "
                        f"attachments, {d:.1f} mm apart at the reference pose; fix the length or the points"
                    )

    def scaled(self, s: float) -> MechanismPreset:
        """Every point, radius and length multiplied by ``s`` (normals unchanged)."""
        sc = lambda p: tuple(s * np.asarray(p, float))  # noqa: E731
        return replace(
            self,
            contacts=tuple(replace(c, centre=sc(c.centre), point=sc(c.point), radius=None if c.radius is None else s * c.radius) for c in self.contacts),
            ligaments=tuple(replace(g, origin=sc(g.origin), insertion=sc(g.insertion), length=None if g.length is None else s * g.length) for g in self.ligaments),
            spherical_centre=None if self.spherical_centre is None else sc(self.spherical_centre),
        )

    def mirrored(self) -> MechanismPreset:
        """The preset of the other side: Z components negated."""
        m = lambda p: tuple(np.asarray(p, float) * np.array([1.0, 1.0, -1.0]))  # noqa: E731
        return replace(
            self,
            contacts=tuple(replace(c, centre=m(c.centre), point=m(c.point), normal=m(c.normal)) for c in self.contacts),
            ligaments=tuple(replace(g, origin=m(g.origin), insertion=m(g.insertion)) for g in self.ligaments),
            spherical_centre=None if self.spherical_centre is None else m(self.spherical_centre),
        )

    def without(self, *names: str) -> MechanismPreset:
        """The preset with some contacts or ligaments removed (a pathology, say)."""
        known = {c.name for c in self.contacts} | {g.name for g in self.ligaments}
        unknown = sorted(set(names) - known)
        if unknown:
            raise KeyError(f"{self.name} has no {unknown}; it has {sorted(known)}")
        return replace(
            self,
            contacts=tuple(c for c in self.contacts if c.name not in names),
            ligaments=tuple(g for g in self.ligaments if g.name not in names),
        )


# --------------------------------------------------------------------------- published presets

_FEIKES = MechanismPreset(
    name="feikes2003",
    joint="knee",
    contacts=(
        Contact("medial", "proximal", (-5.0, 0.6, -22.3), (-5.0, -20.2, -22.3), (0.0, 1.0, 0.0)),
        Contact("lateral", "proximal", (5.0, -0.6, 22.3), (5.0, -20.2, 22.3), (0.0, 1.0, 0.0)),
    ),
    ligaments=(
        LigamentSpec("ACL", "proximal", (-27.8, 12.7, 5.0), (0.0, -15.2, 0.0)),
        LigamentSpec("PCL", "proximal", (-20.6, -4.3, -15.7), (-30.3, -23.7, -2.4)),
        LigamentSpec("MCL", "proximal", (-9.7, 10.2, -42.3), (1.2, -67.2, -3.6)),
    ),
    source="Feikes, O'Connor & Zavatsky 2003, J Biomech 36:125 (right knee, mm; femur points relative to "
    "the femoral knee centre, tibia points relative to the tibial knee centre; plateau normals (0, 1, 0))",
    published={"medial_radius": 20.8, "lateral_radius": 19.6, "ACL_length": 39.70, "PCL_length": 25.44, "MCL_length": 87.22},
)

_GASPARUTTO = MechanismPreset(
    name="gasparutto2015",
    joint="knee",
    contacts=(
        Contact("medial", "proximal", (0.2, 3.4, -23.2), (-2.1, -28.6, -19.1), (0.0675, 0.9896, -0.1273)),
        Contact("lateral", "proximal", (-3.3, 2.1, 26.2), (-2.8, -26.1, 24.4), (-0.0881, 0.9942, 0.0617)),
    ),
    ligaments=(
        LigamentSpec("ACL", "proximal", (-6.8, 7.5, 9.2), (12.8, -26.1, -0.1)),
        LigamentSpec("PCL", "proximal", (-2.7, -1.1, -2.2), (-25.9, -38.1, -3.5)),
        LigamentSpec("MCL", "proximal", (2.8, 5.8, -47.6), (2.1, -117.1, -5.8)),
    ),
    source="Gasparutto et al. 2015 / Sancisi et al. 2017 (right knee, mm, same frames as Feikes). Radii and "
    "lengths are derived from the points at the reference pose (published: radii 32.3 / 28.3, ACL 40.5, "
    "PCL 43.3, MCL 129.7 mm, which the published points reproduce only to 0.5 mm); the LCL of the source "
    "is left out, since with it the mechanism would have no degree of freedom.",
    published={"medial_radius": 32.3, "lateral_radius": 28.3, "ACL_length": 40.5, "PCL_length": 43.3, "MCL_length": 129.7},
)

_DG_TICAL = ((-0.007, 16.023, -26.644), (1.653, -17.121, -15.714))  # tibia, calcaneus (mm)
_DG_CAFIL = ((1.954, -1.809, 27.941), (-22.070, -16.800, 25.078))  # fibula, calcaneus (mm)

_DIGREGORIO = MechanismPreset(
    name="digregorio2007",
    joint="ankle",
    ligaments=(
        LigamentSpec("TiCaL", "proximal", *_DG_TICAL),
        LigamentSpec("CaFiL", "proximal", *_DG_CAFIL),
    ),
    spherical_centre=(1.553, 0.275, 9.531),
    source="Di Gregorio, Parenti-Castelli, O'Connor & Leardini 2007, Med Biol Eng Comput 45:305, second "
    "mechanism: a spherical joint plus the calcaneo-tibial and calcaneo-fibular ligaments (right ankle; "
    "foot points relative to the ankle centre rP_foot, tibia/fibula points relative to rD_shank)",
    published={"TiCaL_length": 34.94, "CaFiL_length": 28.46},
)


# Ankle of the seed's equation (6). Its constants are not published in a usable form, so
# this default geometry is built as follows (right ankle, mm, origin at the ankle centre,
# anatomical frames coinciding at the reference pose):
#  * both ligaments are Di Gregorio's TiCaL and CaFiL attachments, unchanged;
#  * the three contact points are placed anatomically: the medial malleolar facet of the
#    tibia (0, 10, -15), the tibial plafond over the lateral talar dome (0, 18, 10), and the
#    tip of the lateral malleolus (fibula) at (-4, -8, 26);
#  * every contact normal points at Di Gregorio's spherical-joint centre S (1.553, 0.275,
#    9.531): a sphere-on-plane contact whose normal line passes through S lets the talus
#    rotate about S to first order, so the three contacts together act, to first order, as
#    Di Gregorio's spherical joint, and with his two ligaments the mechanism has 1 DoF and
#    a passive path close to his;
#  * radii: 15 mm (medial talar facet), 20 mm (lateral talar dome), 8 mm (lateral
#    malleolus); the sphere centre (or, for the fibula, the plane point) lies one radius
#    from the contact point along the normal, so the reference pose satisfies every
#    equation exactly.
_DG_CENTRE = np.array([1.553, 0.275, 9.531])


def _contact_through_centre(name, sphere_on, contact_point, radius):
    a = np.asarray(contact_point, float)
    if sphere_on == "distal":  # sphere on the talus, plane on the tibia through `a`
        n = (_DG_CENTRE - a) / np.linalg.norm(_DG_CENTRE - a)
        return Contact(name, sphere_on, tuple(a + radius * n), tuple(a), tuple(n), radius)
    # sphere on the fibula centred at `a`, plane on the talus facing it
    n = (a - _DG_CENTRE) / np.linalg.norm(a - _DG_CENTRE)
    return Contact(name, sphere_on, tuple(a), tuple(a - radius * n), tuple(n), radius)


_DUPREY = MechanismPreset(
    name="duprey2010",
    joint="ankle",
    contacts=(
        _contact_through_centre("medial", "distal", (0.0, 10.0, -15.0), 15.0),
        _contact_through_centre("lateral", "distal", (0.0, 18.0, 10.0), 20.0),
        _contact_through_centre("fibular", "proximal", (-4.0, -8.0, 26.0), 8.0),
    ),
    ligaments=(
        LigamentSpec("TiCaL", "proximal", *_DG_TICAL),
        LigamentSpec("CaFiL", "proximal", *_DG_CAFIL),
    ),
    source="Structure of Duprey, Chèze & Dumas 2010 eq. (6): medial and lateral tibio-talar sphere-on-plane "
    "contacts, calcaneo-tibial and calcaneo-fibular ligaments, fibulo-talar sphere-on-plane contact. "
    "Ligaments from Di Gregorio et al. 2007; contact geometry built by gojax (gojax/mechanisms.py): "
    "anatomical contact points, normals through Di Gregorio's spherical centre (first-order equivalent "
    "to his spherical joint), radii 15/20/8 mm, plane points placed so the reference pose is exact.",
)

PRESETS = {p.name: p for p in (_FEIKES, _GASPARUTTO, _DIGREGORIO, _DUPREY)}
DEFAULT_PRESETS = {"knee": "feikes2003", "ankle": "duprey2010"}


@float64
def preset(name: str) -> MechanismPreset:
    """A published (or documented default) mechanism preset by name, radii and lengths derived."""
    if name not in PRESETS:
        raise KeyError(f"unknown mechanism preset {name!r}; available: {sorted(PRESETS)}")
    return PRESETS[name].derived()


# --------------------------------------------------------------------------- conversion to natural coordinates


def _role_frame(model_or_geom, segment: int, role: str, is_foot: bool):
    """(B matrix, origin shift n0, axis permutation) of a segment's anatomical frame."""
    L, a, b, g = model_or_geom
    kind = "uw" if is_foot else "uv"
    B = frames.b_matrix(L[segment], a[segment], b[segment], g[segment], kind)
    shift = jnp.asarray(natural.DISTAL) if role == "proximal" else jnp.zeros(3)
    return B, shift


def _to_buw_axes(x):
    # anatomical (X anterior, Y superior, Z lateral) -> foot Buw axes (X superior, Y posterior, Z lateral)
    return jnp.stack([x[..., 1], -x[..., 0], x[..., 2]], -1)


def _from_buw_axes(p):
    return jnp.stack([-p[..., 1], p[..., 0], p[..., 2]], -1)


def _point_to_natural(x_m, geom, segment, role, is_foot, direction=False):
    B, shift = _role_frame(geom, segment, role, is_foot)
    x = jnp.asarray(x_m, dtype=float)
    if is_foot:
        x = _to_buw_axes(x)
    n = jnp.linalg.solve(B, x)
    return n if direction else n + shift


def _natural_to_point(n, geom, segment, role, is_foot, direction=False):
    B, shift = _role_frame(geom, segment, role, is_foot)
    n = jnp.asarray(n, dtype=float)
    x = B @ (n if direction else n - shift)
    return _from_buw_axes(x) if is_foot else x


def _segments(joint: str):
    if joint == "knee":
        return THIGH, SHANK, False
    if joint == "ankle":
        return SHANK, FOOT, True
    raise ValueError(f"parallel mechanisms are defined for the 'knee' and the 'ankle', not {joint!r}")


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
    geom = tuple(jnp.asarray(x, dtype=float) for x in geometry)
    role_seg = {"proximal": prox, "distal": dist}
    other = {"proximal": "distal", "distal": "proximal"}

    def conv(x_mm, role, direction=False):
        seg = role_seg[role]
        is_foot = foot_is_distal and role == "distal"
        x = jnp.asarray(x_mm, dtype=float) * (1.0 if direction else 1e-3)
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
    return (model.length, model.alpha, model.beta, model.gamma)


def _p_joint(model: Model, joint: str) -> tuple[int, Joint]:
    for k, j in enumerate(model.joints):
        if j.name == joint:
            if j.kind != "P":
                raise ValueError(f"the {joint} of this model is a {j.kind} joint, not a parallel mechanism (P)")
            return k, j
    raise KeyError(f"model has no joint {joint!r}; it has {model.joint_names}")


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
    foot_distal = j.distal == FOOT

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
    SphereOnPlane: {"centre": ("centre", "sphere_segment", False), "point": ("plane_point", "plane_segment", False),
                    "normal": ("normal", "plane_segment", True), "radius": ("radius", None, False)},
    Ligament: {"origin": ("origin", "origin_segment", False), "insertion": ("insertion", "insertion_segment", False),
               "length": ("length", None, False)},
    Spherical: {"centre_proximal": ("proximal_point", "proximal", False), "centre_distal": ("distal_point", "distal", False)},
}


@float64
def with_mechanism_constants(model: Model, joint: str, **changes) -> Model:
    """A new model whose P joint has the given constants replaced (names and units as in
    :func:`mechanism_constants`). Works on traced JAX values, so gradients flow through it.
    Normals are normalised. Concrete values are validated (positive lengths and radii,
    non-zero normals)."""
    k, j = _p_joint(model, joint)
    geom = _geom(model)
    foot_distal = j.distal == FOOT
    by_name = dict(zip(j.names, range(len(j.constraints))))
    cons = list(j.constraints)
    for key, value in changes.items():
        name, _, what = key.partition("_")
        if name not in by_name or type(cons[by_name[name]]) not in _FIELDS or what not in _FIELDS[type(cons[by_name[name]])]:
            valid = sorted(mechanism_constants(model, joint))
            raise KeyError(f"{joint} has no constant {key!r}; valid names: {valid}")
        c = cons[by_name[name]]
        attr, seg_attr, direction = _FIELDS[type(c)][what]
        v = jnp.asarray(value, dtype=float)
        if not isinstance(v, jax.core.Tracer):
            vv = np.asarray(v)
            if what in ("radius", "length") and not np.all(vv > 0):
                raise ValueError(f"{joint}.{key} = {vv} mm: it must be > 0")
            if what == "normal" and not np.linalg.norm(vv) > 1e-9:
                raise ValueError(f"{joint}.{key} is a zero vector: give the unit normal of the plane")
            if what not in ("radius", "length", "normal") and np.linalg.norm(vv) > 150.0:
                raise ValueError(f"{joint}.{key} lies {np.linalg.norm(vv):.0f} mm from the joint centre, outside the segment (mm expected)")
        if seg_attr is None:
            new = 1e-3 * v
        else:
            seg = getattr(c, seg_attr)
            role = _role_of(j, seg)
            if direction:
                v = v / jnp.linalg.norm(v)
            new = _point_to_natural(v if direction else 1e-3 * v, geom, seg, role, foot_distal and role == "distal", direction)
        c = eqx.tree_at(lambda x: getattr(x, attr), c, new)
        cons[by_name[name]] = c
    new_joint = eqx.tree_at(lambda x: x.constraints, j, tuple(cons))
    joints = list(model.joints)
    joints[k] = new_joint
    return eqx.tree_at(lambda m: m.joints, model, tuple(joints))
