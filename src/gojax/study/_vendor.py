"""gojax's joint angles against the vendor's own result in the same file (Vicon Plug-in Gait angles).

Vicon Nexus / Workstation write Plug-in Gait's joint angles into the C3D as points
(``RHipAngles``, ``RKneeAngles``, ``RAnkleAngles``, possibly with a subject prefix
``Matt:RKneeAngles``), degrees, components (x, y, z) =

* hip and knee: flexion +, adduction (knee varus) +, internal rotation +;
* ankle: dorsiflexion +, inversion +, internal rotation (foot progression relative to the tibia) +

for either side (Vicon Plug-in Gait reference guide), the same clinical signs as
:mod:`gojax.kinematics`. :func:`read_vendor_angles` reads them; :func:`compare_vendor_angles`
gives, per angle, Pearson's r, the RMS difference, the mean offset (gojax minus vendor) and
the RMS difference once that offset is removed, over the frames where both are known.

The two differ by construction even on the same joint centres: Plug-in Gait is a chain of
segments placed independently in each frame (no joint constraint; the foot from the ankle
centre, the toe marker and the tibia's ankle axis), with Euler sequences YXZ in each
proximal frame and its own tibial torsion and static offsets, whereas gojax's segments are
fitted together under the joint model and its angles follow the ISB / Grood & Suntay JCS.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .._errors import InputError

__all__ = ["VENDOR_ANGLE_POINTS", "compare_vendor_angles", "plot_vendor_comparison", "read_vendor_angles"]

#: gojax joint -> the Plug-in Gait point name (without side and subject prefix).
VENDOR_ANGLE_POINTS = {"hip": "HipAngles", "knee": "KneeAngles", "ankle": "AnkleAngles"}
_COMPONENTS = ("FE", "AA", "IER")


def read_vendor_angles(path, side: str = "right") -> dict:
    """Plug-in Gait angles of ``side`` in a C3D: ``{"hip": [F, 3], "knee": ..., "ankle": ...}``
    (degrees, NaN where missing: a negative residual or an exact 0 vector); only the joints
    the file has; ``{}`` when it has none."""
    from ..data._c3d import _c3d_labels, _read_c3d

    if side not in ("right", "left"):
        raise InputError(f"side must be 'right' or 'left', got {side!r}")
    c3d = _read_c3d(Path(path))
    pts = np.asarray(c3d["data"]["points"], float)  # [4, M, F]
    labels = [s.strip() for s in _c3d_labels(c3d, pts.shape[1])]
    res = np.asarray(c3d["data"]["meta_points"]["residuals"], float)
    prefix = "R" if side == "right" else "L"
    out = {}
    for joint, name in VENDOR_ANGLE_POINTS.items():
        want = (prefix + name).upper()
        hits = [i for i, lab in enumerate(labels) if lab.split(":")[-1].strip().upper() == want]
        if not hits:
            continue
        i = hits[0]
        a = pts[:3, i].T.copy()  # [F, 3]
        bad = np.all(a == 0, axis=-1)
        if res.shape == pts.shape[1:]:
            bad |= res[i] < 0
        a[bad] = np.nan
        out[joint] = a
    return out


def _stats(a, b) -> dict:
    ok = np.isfinite(a) & np.isfinite(b)
    n = int(ok.sum())
    if n < 3:
        return {"frames": n, "r": None, "rms_deg": None, "mean_offset_deg": None, "rms_after_offset_deg": None}
    a, b = a[ok], b[ok]
    d = a - b
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r = float(np.corrcoef(a, b)[0, 1]) if np.std(a) > 0 and np.std(b) > 0 else None
    return {
        "frames": n,
        "r": r,
        "rms_deg": float(np.sqrt(np.mean(d**2))),
        "mean_offset_deg": float(np.mean(d)),
        "rms_after_offset_deg": float(np.std(d)),
    }


def compare_vendor_angles(angles: dict, vendor: dict) -> dict:
    """Per angle (``"hip_FE"`` ... ``"ankle_IER"``): frames compared, Pearson's r, the RMS
    difference (deg), the mean offset gojax - vendor (deg) and the RMS difference after
    removing it (deg).

    Args:
        angles: gojax's angles, joint -> ``[F, 3]`` (FE, AA, IER; :func:`gojax.joint_kinematics`).
        vendor: the vendor's, joint -> ``[F, 3]`` in the same frames (:func:`read_vendor_angles`).
    """
    out = {}
    for joint in ("hip", "knee", "ankle"):
        if joint not in angles or joint not in vendor:
            continue
        a, b = np.asarray(angles[joint], float), np.asarray(vendor[joint], float)
        if a.shape != b.shape:
            raise InputError(f"{joint}: gojax angles {a.shape} and vendor angles {b.shape} are not the same frames")
        for k, c in enumerate(_COMPONENTS):
            out[f"{joint}_{c}"] = _stats(a[:, k], b[:, k])
    return out


def plot_vendor_comparison(path, time, angles: dict, vendor: dict, stats: dict, title: str = ""):
    """A 3 x 3 figure (``path``, PNG) of gojax's angles and the vendor's against time (s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 3, figsize=(12, 8), sharex=True)
    for i, joint in enumerate(("hip", "knee", "ankle")):
        for k, c in enumerate(_COMPONENTS):
            ax = axes[i, k]
            if joint in angles:
                ax.plot(time, np.asarray(angles[joint])[:, k], label="gojax")
            if joint in vendor:
                ax.plot(time, np.asarray(vendor[joint])[:, k], "--", label="vendor (Plug-in Gait)")
            s = stats.get(f"{joint}_{c}", {})
            if s.get("r") is not None:
                ax.set_title(
                    f"{joint} {c}: r {s['r']:.2f}, RMS {s['rms_after_offset_deg']:.1f} deg "
                    f"(offset {s['mean_offset_deg']:+.1f})",
                    fontsize=9,
                )
            else:
                ax.set_title(f"{joint} {c}", fontsize=9)
            if i == 2:
                ax.set_xlabel("time (s)")
            if k == 0:
                ax.set_ylabel("deg")
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
