"""``gojax solve``'s subject measurements (``--subject``, ``--leg-length``...) and ``--compare-vendor``."""

from __future__ import annotations

from pathlib import Path

from .._errors import CommandLineError

__all__ = ["add_subject_options", "subject_measurements", "vendor_comparison", "write_vendor_figure"]

#: option -> (SubjectMeasurements name, per side)
_OPTIONS = {
    "leg_length": ("LegLength", True),
    "knee_width": ("KneeWidth", True),
    "ankle_width": ("AnkleWidth", True),
    "asis_trochanter": ("AsisTrocanterDistance", True),
    "inter_asis": ("InterAsisDistance", False),
    "marker_diameter": ("MarkerDiameter", False),
}


def add_subject_options(s) -> None:
    """The measurement and vendor-comparison options of ``gojax solve`` (an argparse parser)."""
    g = s.add_argument_group(
        "subject measurements (Plug-in Gait / CGM / Helen Hayes protocols without medial knee and ankle "
        "markers; mm; override --subject and the C3D PROCESSING group; for both limbs, a per-side option "
        "gives the same value to each side)"
    )
    g.add_argument("--subject", default=None, metavar="FILE", help="Vicon .mp or .vsk measurement file")
    g.add_argument("--leg-length", type=float, default=None, help="leg length, ASIS to medial malleolus (mm)")
    g.add_argument("--knee-width", type=float, default=None, help="knee width across the epicondyles (mm)")
    g.add_argument("--ankle-width", type=float, default=None, help="ankle width across the malleoli (mm)")
    g.add_argument("--asis-trochanter", type=float, default=None, help="ASIS-trochanter distance (mm)")
    g.add_argument("--inter-asis", type=float, default=None, help="inter-ASIS distance (mm)")
    g.add_argument("--marker-diameter", type=float, default=None, help="marker diameter (mm; default 14)")
    g.add_argument(
        "--hip-regression",
        default="davis",
        choices=("davis", "harrington"),
        help="hip centre regression of such protocols (default davis, as Plug-in Gait)",
    )
    s.add_argument(
        "--compare-vendor",
        action="store_true",
        help="compare the angles with the Plug-in Gait angles in the trial file (RKneeAngles...): r, RMS and "
        "mean offset per angle in summary.json and vendor_comparison.png (both limbs: per side, "
        "vendor_comparison_right.png and vendor_comparison_left.png)",
    )


def subject_measurements(args, calibration_file, side: str | None = None):
    """Options (for the modelled side ``side``, default ``args.side``; for "both", the same value
    for each side) over ``--subject`` over the calibration file's PROCESSING group."""
    from ..data import SubjectMeasurements, read_measurements, read_processing

    side = side or args.side or "right"
    prefixes = {"right": ("R",), "left": ("L",), "both": ("R", "L")}[side]
    given = {}
    for opt, (name, per_side) in _OPTIONS.items():
        v = getattr(args, opt, None)
        if v is None:
            continue
        if not 0 < v < 3000:
            raise CommandLineError(f"--{opt.replace('_', '-')} {v:g}: give it in millimetres (e.g. 101)")
        given.update({(pre + name) if per_side else name: v for pre in prefixes})
    m = SubjectMeasurements.from_values(given, source="command line")
    if getattr(args, "subject", None):
        p = Path(args.subject)
        if not p.exists():
            raise CommandLineError(f"no such subject measurement file: {p} (--subject)")
        m = m.merged(read_measurements(p))
    if calibration_file is not None and Path(calibration_file).suffix.lower() == ".c3d":
        m = m.merged(read_processing(calibration_file))
    return m


def _limb_angles(kin, side: str) -> dict:
    """``{"hip": [F, 3], ...}``: the joint angles of ``side`` in ``kin`` (both limbs: ``right_hip`` ...)."""
    if side == "both" or not any(j.startswith(f"{side}_") for j in kin.angles):
        return dict(kin.angles)
    return {j[len(side) + 1 :]: a for j, a in kin.angles.items() if j.startswith(f"{side}_")}


def vendor_comparison(path, side: str, kin):
    """``summary.json``'s ``vendor_comparison``: per angle r, RMS and offset against the Plug-in Gait
    angles in ``path``, or a note saying the file has none; and the vendor's angles.

    For both limbs (``side="both"``): ``{"right": {...}, "left": {...}}``, each side the file has
    the angles of (with a ``note`` naming a side it lacks), and ``{side: vendor angles}``."""
    from ..study._vendor import compare_vendor_angles, read_vendor_angles

    name = Path(path).name
    if side != "both":
        vendor = read_vendor_angles(path, side)
        if not vendor:
            return {"note": f"{name} holds no Plug-in Gait angles ({side} HipAngles, KneeAngles, AnkleAngles)"}, {}
        angles = _limb_angles(kin, side)
        return {"vendor": "Plug-in Gait angles in the file", "angles": compare_vendor_angles(angles, vendor)}, vendor
    out, vendors = {}, {}
    for s in ("right", "left"):
        vendor = read_vendor_angles(path, s)
        if vendor:
            vendors[s] = vendor
            angles = compare_vendor_angles(_limb_angles(kin, s), vendor)
            out[s] = {"vendor": "Plug-in Gait angles in the file", "angles": angles}
    lacking = [s for s in ("right", "left") if s not in vendors]
    if lacking:
        which = " and ".join(f"{'R' if s == 'right' else 'L'}HipAngles, ..." for s in lacking)
        out["note"] = f"{name} holds no Plug-in Gait angles of the {' and '.join(lacking)} limb ({which})"
    return out, vendors


def write_vendor_figure(folder, time, kin, vendor: dict, comparison: dict, title: str, side: str = "right") -> None:
    """``vendor_comparison.png`` in ``folder`` (nothing when the file had no vendor angles); for
    both limbs (``side="both"``, ``vendor`` and ``comparison`` per side: :func:`vendor_comparison`)
    ``vendor_comparison_right.png`` and ``vendor_comparison_left.png``, for the sides it has."""
    from ..study._vendor import plot_vendor_comparison

    if side != "both":
        if vendor:
            angles = _limb_angles(kin, side)
            plot_vendor_comparison(
                Path(folder) / "vendor_comparison.png", time, angles, vendor, comparison["angles"], title
            )
        return
    for s, v in vendor.items():
        plot_vendor_comparison(
            Path(folder) / f"vendor_comparison_{s}.png",
            time,
            _limb_angles(kin, s),
            v,
            comparison[s]["angles"],
            f"{title}, {s} limb",
        )
