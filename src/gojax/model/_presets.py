"""Parallel-mechanism presets as data: contacts, ligaments, their sources.

A preset gives points, unit normals, radii and lengths in millimetres, each in the anatomical
frame of the segment it belongs to (see :mod:`gojax.model` and ``_mechanisms.py`` for the
frames and the conversion to natural coordinates): Feikes et al. 2003 and Gasparutto et al.
2015 knees, Di Gregorio et al. 2007 and the seed's eq. (6) ankles.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .._config import float64
from .._errors import InputError, UnknownNameError

__all__ = [
    "Contact",
    "LigamentSpec",
    "MechanismPreset",
    "PRESETS",
    "DEFAULT_PRESETS",
    "REFERENCE_SHANK_LENGTH",
    "preset",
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
                raise InputError(
                    f"{self.name}: contact {c.name!r} has a zero normal; give a unit vector towards the sphere"
                )
            n = n / np.linalg.norm(n)
            r = c.radius
            if r is None:
                r = float(np.dot(np.subtract(c.centre, c.point), n))
            cs.append(replace(c, normal=tuple(n), radius=r))
        ls = [
            replace(
                g, length=float(np.linalg.norm(np.subtract(g.origin, g.insertion))) if g.length is None else g.length
            )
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
                raise InputError(f"{self.name}: contact {c.name!r}: sphere_on must be 'proximal' or 'distal'")
            if c.radius is not None and not c.radius > 0:
                raise InputError(f"{self.name}: contact {c.name!r} has radius {c.radius} mm; it must be > 0")
            for what, p in (("centre", c.centre), ("point", c.point)):
                if np.linalg.norm(p) > far:
                    raise InputError(
                        f"{self.name}: contact {c.name!r} {what} {tuple(np.round(p, 1))} mm lies "
                        f"{np.linalg.norm(p):.0f} mm from the joint centre, outside the segment (> {far:.0f} mm); "
                        "constants are in millimetres, relative to the joint centre"
                    )
        for g in self.ligaments:
            if g.origin_on not in ("proximal", "distal"):
                raise InputError(f"{self.name}: ligament {g.name!r}: origin_on must be 'proximal' or 'distal'")
            for what, p in (("origin", g.origin), ("insertion", g.insertion)):
                if np.linalg.norm(p) > far:
                    raise InputError(
                        f"{self.name}: ligament {g.name!r} {what} lies {np.linalg.norm(p):.0f} mm from the joint "
                        f"centre, outside the segment (> {far:.0f} mm); constants are in millimetres"
                    )
            if g.length is not None:
                d = float(np.linalg.norm(np.subtract(g.origin, g.insertion)))
                if not g.length > 0:
                    raise InputError(f"{self.name}: ligament {g.name!r} has length {g.length} mm; it must be > 0")
                if abs(g.length - d) > 0.25 * d:
                    raise InputError(
                        f"{self.name}: ligament {g.name!r} of length {g.length:.1f} mm cannot reach between its "
                        f"attachments, {d:.1f} mm apart at the reference pose; fix the length or the points"
                    )

    def scaled(self, s: float) -> MechanismPreset:
        """Every point, radius and length multiplied by ``s`` (normals unchanged)."""
        sc = lambda p: tuple(s * np.asarray(p, float))  # noqa: E731
        return replace(
            self,
            contacts=tuple(
                replace(c, centre=sc(c.centre), point=sc(c.point), radius=None if c.radius is None else s * c.radius)
                for c in self.contacts
            ),
            ligaments=tuple(
                replace(
                    g, origin=sc(g.origin), insertion=sc(g.insertion), length=None if g.length is None else s * g.length
                )
                for g in self.ligaments
            ),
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
            raise UnknownNameError(f"{self.name} has no {unknown}; it has {sorted(known)}")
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
    published={
        "medial_radius": 20.8,
        "lateral_radius": 19.6,
        "ACL_length": 39.70,
        "PCL_length": 25.44,
        "MCL_length": 87.22,
    },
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
    published={
        "medial_radius": 32.3,
        "lateral_radius": 28.3,
        "ACL_length": 40.5,
        "PCL_length": 43.3,
        "MCL_length": 129.7,
    },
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
    "Ligaments from Di Gregorio et al. 2007; contact geometry built by gojax (gojax/model/_presets.py): "
    "anatomical contact points, normals through Di Gregorio's spherical centre (first-order equivalent "
    "to his spherical joint), radii 15/20/8 mm, plane points placed so the reference pose is exact.",
)

PRESETS = {p.name: p for p in (_FEIKES, _GASPARUTTO, _DIGREGORIO, _DUPREY)}
DEFAULT_PRESETS = {"knee": "feikes2003", "ankle": "duprey2010"}


@float64
def preset(name: str) -> MechanismPreset:
    """A published (or documented default) mechanism preset by name, radii and lengths derived."""
    if name not in PRESETS:
        raise UnknownNameError(f"unknown mechanism preset {name!r}; available: {sorted(PRESETS)}")
    return PRESETS[name].derived()
