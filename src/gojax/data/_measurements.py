"""Subject measurements of the Plug-in Gait / CGM family: where labs write them and what to assume.

Clinical protocols that place only lateral knee and ankle markers (Plug-in Gait, CGM,
Helen Hayes) take the joint centres from the subject's anthropometric measurements
(Davis et al. 1991; Vicon Plug-in Gait reference guide):

* leg length (ASIS to medial malleolus through the knee), per side;
* knee width (across the epicondyles) and ankle width (across the malleoli), per side;
* ASIS-trochanter distance, per side (regressed from leg length when absent);
* inter-ASIS distance (measured from the markers when absent);
* marker diameter.

:class:`SubjectMeasurements` holds them **in metres** (``None`` when unknown). They are read
from the C3D ``PROCESSING`` group (where Vicon Nexus writes ``RLegLength``,
``RKneeWidth``, ``InterAsisDistance``, ``RAsisTrocanterDistance``, ``MarkerDiameter``...),
from a Vicon ``.mp`` file (``$RLegLength = 1040`` lines) or ``.vsk`` file (``<Parameter
NAME="RightLegLength" VALUE="1040"/>``), all in millimetres, by :func:`read_measurements`.
Names are recognised with any side spelling (``R``/``L``, ``Right``/``Left``, first or
last, ``_`` or no separator) and any case.

:meth:`SubjectMeasurements.complete` fills what is missing with stated defaults (see
:data:`DEFAULTS_TEXT`) and returns the warnings that name the measurements to provide.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from .._errors import InputError, TrialFileError

__all__ = [
    "DEFAULT_MARKER_DIAMETER_M",
    "DEFAULTS_TEXT",
    "SubjectMeasurements",
    "asis_trochanter_regression",
    "read_measurements",
    "read_processing",
]

#: Plug-in Gait's default marker diameter (m): 14 mm.
DEFAULT_MARKER_DIAMETER_M = 0.014

#: How missing measurements are filled (:meth:`SubjectMeasurements.complete`).
DEFAULTS_TEXT = (
    "leg length: ASIS to knee marker plus knee marker to ankle marker in the static (the clinical "
    "ASIS-malleolus measure taken on the markers); ASIS-trochanter distance: Davis et al. 1991 / "
    "Plug-in Gait regression 0.1288 leg length - 48.56 mm; inter-ASIS distance: between the ASIS "
    "markers; knee and ankle widths: typical adult bicondylar and bimalleolar breadths, 100 mm and "
    "70 mm for a 0.90 m leg, scaled by leg length (they set the joint centres' depth: 10 mm of width "
    "error moves the centre 5 mm); marker diameter: 14 mm"
)

_TYPICAL_KNEE_WIDTH_M = 0.100
_TYPICAL_ANKLE_WIDTH_M = 0.070
_TYPICAL_LEG_LENGTH_M = 0.90

#: measurement key (lower case, no side) -> field name.
_QUANTITIES = {
    "leglength": "leg_length",
    "kneewidth": "knee_width",
    "anklewidth": "ankle_width",
    "asistrocanterdistance": "asis_trochanter",
    "asistrochanterdistance": "asis_trochanter",
    "asistotrocantermeasure": "asis_trochanter",
    "asistotrochantermeasure": "asis_trochanter",
    "interasisdistance": "inter_asis",
    "interasismeasure": "inter_asis",
    "markerdiameter": "marker_diameter",
    "tibialtorsion": "tibial_torsion",
    "bodymass": "body_mass",
    "height": "height",
}
_PER_SIDE = ("leg_length", "knee_width", "ankle_width", "asis_trochanter", "tibial_torsion")
#: fields that are angles (degrees) or masses (kg), not lengths.
_NOT_LENGTHS = ("tibial_torsion", "body_mass")


def asis_trochanter_regression(leg_length_m: float) -> float:
    """ASIS-trochanter distance (m) from leg length (m): ``0.1288 LegLength - 48.56`` mm
    (Davis et al. 1991, as in the Plug-in Gait reference guide)."""
    return 1e-3 * (0.1288 * 1e3 * leg_length_m - 48.56)


def _side_dict(v=None) -> dict:
    return {"right": v, "left": v}


@dataclass(frozen=True)
class SubjectMeasurements:
    """A subject's Plug-in Gait measurements, metres (``None`` when unknown).

    Attributes:
        leg_length, knee_width, ankle_width, asis_trochanter: ``{"right": m, "left": m}``.
        inter_asis, marker_diameter: metres.
        tibial_torsion: ``{"right": deg, "left": deg}`` (read for reports; not applied).
        body_mass (kg), height (m): read for reports.
        sources: per filled field, where its value came from (for ``summary.json``).
    """

    leg_length: dict = field(default_factory=_side_dict)
    knee_width: dict = field(default_factory=_side_dict)
    ankle_width: dict = field(default_factory=_side_dict)
    asis_trochanter: dict = field(default_factory=_side_dict)
    inter_asis: float | None = None
    marker_diameter: float | None = None
    tibial_torsion: dict = field(default_factory=_side_dict)
    body_mass: float | None = None
    height: float | None = None
    sources: dict = field(default_factory=dict)

    @classmethod
    def from_values(cls, values: dict, source: str = "given") -> SubjectMeasurements:
        """From ``{name: value}`` in **millimetres** (degrees, kg), names as Vicon writes them
        (``RKneeWidth``, ``LeftLegLength``, ``$InterAsisDistance``, ``MeanLegLength``...);
        unknown names are ignored."""
        out: dict = {
            f.name: (_side_dict() if f.name in _PER_SIDE else None) for f in fields(cls) if f.name != "sources"
        }
        sources: dict = {}
        mean_leg = None
        for name, value in values.items():
            parsed = _parse_name(str(name))
            try:
                v = float(np.ravel(value)[0]) if not isinstance(value, (int, float)) else float(value)
            except (TypeError, ValueError, IndexError):
                continue
            if parsed is None or not np.isfinite(v):
                continue
            fname, side = parsed
            if fname == "mean_leg_length":
                mean_leg = v
                continue
            v = v if fname in _NOT_LENGTHS else 1e-3 * v
            if fname in _PER_SIDE:
                for s in ("right", "left") if side is None else (side,):
                    out[fname][s] = v
                    sources[f"{fname}.{s}"] = source
            elif side is None:
                out[fname] = v
                sources[fname] = source
        if mean_leg is not None:
            for s in ("right", "left"):
                if out["leg_length"][s] is None:
                    out["leg_length"][s] = 1e-3 * mean_leg
                    sources[f"leg_length.{s}"] = source
        return cls(**out, sources=sources)

    def merged(self, other: SubjectMeasurements) -> SubjectMeasurements:
        """These measurements, with the ones they lack taken from ``other``."""
        kw, sources = {}, dict(other.sources)
        sources.update(self.sources)
        for f in fields(self):
            if f.name == "sources":
                continue
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, dict):
                kw[f.name] = {s: (a[s] if a.get(s) is not None else b.get(s)) for s in ("right", "left")}
            else:
                kw[f.name] = a if a is not None else b
        return replace(self, **kw, sources=sources)

    def missing(self, side: str) -> list:
        """The measurements the Plug-in Gait construction of ``side`` uses that are unknown."""
        out = [
            n for n in ("leg_length", "knee_width", "ankle_width", "asis_trochanter") if getattr(self, n)[side] is None
        ]
        return out + [n for n in ("inter_asis", "marker_diameter") if getattr(self, n) is None]

    def complete(self, side: str, *, leg_length_estimate=None, inter_asis_estimate=None):
        """``(values, notes)``: the measurements of ``side`` in metres, every missing one filled
        by the stated default (:data:`DEFAULTS_TEXT`), and one note naming those to provide.

        ``values`` has ``leg_length, knee_width, ankle_width, asis_trochanter, inter_asis,
        marker_diameter`` and ``sources`` (name -> "given source" or "default ...").
        ``leg_length_estimate`` / ``inter_asis_estimate`` (m) are the marker-based defaults.
        """
        if side not in ("right", "left"):
            raise InputError(f"side must be 'right' or 'left', got {side!r}")
        miss = self.missing(side)
        v = {n: getattr(self, n)[side] for n in ("leg_length", "knee_width", "ankle_width", "asis_trochanter")}
        v["inter_asis"], v["marker_diameter"] = self.inter_asis, self.marker_diameter
        src = {n: self.sources.get(f"{n}.{side}", self.sources.get(n, "given")) for n in v if v[n] is not None}
        if v["leg_length"] is None:
            if leg_length_estimate is None or not np.isfinite(leg_length_estimate):
                raise InputError("leg length unknown and no static markers to estimate it: give it (--leg-length, mm)")
            v["leg_length"], src["leg_length"] = float(leg_length_estimate), "default: ASIS-knee-ankle markers"
        if v["asis_trochanter"] is None:
            v["asis_trochanter"] = asis_trochanter_regression(v["leg_length"])
            src["asis_trochanter"] = "default: regression on leg length (Davis 1991)"
        scale = v["leg_length"] / _TYPICAL_LEG_LENGTH_M
        if v["knee_width"] is None:
            v["knee_width"], src["knee_width"] = _TYPICAL_KNEE_WIDTH_M * scale, "default: typical adult, scaled"
        if v["ankle_width"] is None:
            v["ankle_width"], src["ankle_width"] = _TYPICAL_ANKLE_WIDTH_M * scale, "default: typical adult, scaled"
        if v["inter_asis"] is None and inter_asis_estimate is not None:
            v["inter_asis"], src["inter_asis"] = float(inter_asis_estimate), "default: between the ASIS markers"
        if v["marker_diameter"] is None:
            v["marker_diameter"], src["marker_diameter"] = DEFAULT_MARKER_DIAMETER_M, "default: 14 mm"
        notes = []
        # the regressions (ASIS-trochanter, inter-ASIS from markers) are Plug-in Gait's own
        # behaviour; the widths and leg length are what a user should measure
        ask = [n for n in miss if n in ("leg_length", "knee_width", "ankle_width", "marker_diameter")]
        if ask:
            opts = {
                "leg_length": "--leg-length",
                "knee_width": "--knee-width",
                "ankle_width": "--ankle-width",
                "marker_diameter": "--marker-diameter",
            }
            given = ", ".join(f"{n.replace('_', ' ')} {1e3 * v[n]:.0f} mm" for n in ask)
            notes.append(
                f"Plug-in Gait construction ({side}): no measured {', '.join(n.replace('_', ' ') for n in ask)}; "
                f"using defaults ({given}). Provide them ({', '.join(opts[n] for n in ask)} in mm, or "
                "--subject FILE.mp/.vsk, or the C3D PROCESSING group) for joint centres within a few mm."
            )
        values = dict(v, sources=src)
        return values, notes

    def info(self) -> dict:
        """JSON-friendly description (lengths in mm)."""
        out = {}
        for f in fields(self):
            if f.name == "sources":
                continue
            a = getattr(self, f.name)
            k = 1.0 if f.name in _NOT_LENGTHS else 1e3
            if isinstance(a, dict):
                out[f.name] = {s: (None if x is None else k * x) for s, x in a.items()}
            else:
                out[f.name] = None if a is None else k * a
        out["sources"] = dict(self.sources)
        return out


_SIDE_WORDS = {"right": "right", "left": "left", "r": "right", "l": "left"}


def _parse_name(name: str):
    """``(field, side or None)`` for a Vicon measurement name, or None."""
    s = re.sub(r"[\s_$.\-]", "", name.strip()).lower()
    if ":" in s:
        s = s.split(":")[-1]
    if s == "meanleglength":
        return ("mean_leg_length", None)
    if s in _QUANTITIES:
        return (_QUANTITIES[s], None)
    for word in ("right", "left", "r", "l"):
        if s.startswith(word) and s[len(word) :] in _QUANTITIES:
            return (_QUANTITIES[s[len(word) :]], _SIDE_WORDS[word])
        if s.endswith(word) and s[: -len(word)] in _QUANTITIES:
            return (_QUANTITIES[s[: -len(word)]], _SIDE_WORDS[word])
    return None


def _read_mp(path: Path) -> dict:
    """``{name: value}`` of a Vicon ``.mp`` file (``$Name = value`` lines)."""
    values = {}
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        m = re.match(r"\s*\$?([A-Za-z][\w]*)\s*=\s*([-+0-9.eE]+)", line)
        if m:
            values[m.group(1)] = float(m.group(2))
    return values


def _read_vsk(path: Path) -> dict:
    """``{name: value}`` of the ``Parameter`` elements of a Vicon ``.vsk`` (XML) file."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise TrialFileError(f"{path}: cannot parse this VSK (XML) file ({e}); export it again from Nexus") from None
    values = {}
    for el in root.iter():
        if el.tag.split("}")[-1].lower() != "parameter":
            continue
        attrs = {k.lower(): v for k, v in el.attrib.items()}
        name, value = attrs.get("name"), attrs.get("value")
        if name is None or value is None:
            continue
        try:
            values[name] = float(value)
        except ValueError:
            continue
    return values


def read_processing(c3d_or_path) -> SubjectMeasurements:
    """The measurements in a C3D's ``PROCESSING`` group (mm; empty when it has none), and
    ``SEG:MARKER_DIAMETER`` (Vicon Workstation files) as the marker diameter when
    ``PROCESSING`` does not give one. ``c3d_or_path``: a path or an ``ezc3d.c3d``."""
    if isinstance(c3d_or_path, (str, Path)):
        from ._c3d import _read_c3d

        c3d = _read_c3d(Path(c3d_or_path))
    else:
        c3d = c3d_or_path
    params = c3d["parameters"]
    values = {}
    for name, p in params.get("PROCESSING", {}).items():
        if isinstance(p, dict) and "value" in p:
            val = p["value"]
            if isinstance(val, (list, tuple)) or np.size(val) == 0:
                continue
            values[name] = val
    m = SubjectMeasurements.from_values(values, source="C3D PROCESSING group")
    seg = params.get("SEG", {}).get("MARKER_DIAMETER")
    if m.marker_diameter is None and isinstance(seg, dict) and np.size(seg.get("value", [])):
        d = float(np.ravel(seg["value"])[0])
        if 3.0 <= d <= 40.0:
            m = replace(
                m, marker_diameter=1e-3 * d, sources={**m.sources, "marker_diameter": "C3D SEG:MARKER_DIAMETER"}
            )
    return m


def read_measurements(path) -> SubjectMeasurements:
    """Subject measurements from a Vicon ``.mp`` or ``.vsk`` file, or a C3D's ``PROCESSING`` group.

    Raises:
        FileNotFoundError: no such file.
        InputError: another kind of file.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"subject measurement file {p} does not exist")
    ext = p.suffix.lower()
    if ext == ".mp":
        return SubjectMeasurements.from_values(_read_mp(p), source=p.name)
    if ext == ".vsk":
        return SubjectMeasurements.from_values(_read_vsk(p), source=p.name)
    if ext == ".c3d":
        return read_processing(p)
    raise InputError(
        f"{p}: subject measurements are read from a Vicon .mp or .vsk file or a C3D's PROCESSING group, "
        f"not a {ext or 'suffix-less'} file; or give them as options (--leg-length, --knee-width, "
        "--ankle-width, --asis-trochanter, --marker-diameter, mm)"
    )
