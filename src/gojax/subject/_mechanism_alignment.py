"""Parallel mechanisms (P joints) placed at a subject's static pose."""

from __future__ import annotations

import numpy as np

from .._config import float64
from ..model import FOOT, Ligament, Model, SphereOnPlane, Spherical, mechanism_constants, with_mechanism_constants
from ._segments import anatomical_frame

__all__ = ["align_mechanisms"]


def _proximal_to_distal(x_mm, Rp, op, Rd, od, direction=False):
    """A point (mm) or a direction given in the proximal anatomical frame (rotation ``Rp``, origin
    ``op``, m) re-expressed in the distal one (``Rd``, ``od``)."""
    x = np.asarray(x_mm, float) * (1.0 if direction else 1e-3)
    lab = Rp @ x + (0.0 if direction else op)
    local = Rd.T @ (lab - (0.0 if direction else od))
    return local if direction else 1e3 * local


def _distal_constants(joint) -> list:
    """``(name, is_direction)`` of the constants of a P joint that its distal segment carries
    (see :func:`gojax.mechanism_constants`)."""
    out = []
    for name, c in zip(joint.names, joint.constraints):
        if isinstance(c, SphereOnPlane):
            if c.sphere_segment == joint.distal:
                out.append((f"{name}_centre", False))
            else:
                out += [(f"{name}_point", False), (f"{name}_normal", True)]
        elif isinstance(c, Ligament):
            out.append((f"{name}_insertion" if c.insertion_segment == joint.distal else f"{name}_origin", False))
        elif isinstance(c, Spherical):
            out.append((f"{name}_centre_distal", False))
    return out


@float64
def align_mechanisms(model: Model, q_ref) -> Model:
    """Place every P mechanism's reference pose at the static pose ``q_ref [4, 12]`` (m).

    The published constants (Feikes 2003, Di Gregorio 2007...) give the proximal and distal
    points in two anatomical frames that coincide at the mechanism's reference pose. A
    subject's anatomical frames built from skin landmarks do not coincide in the standing
    static (tibial torsion puts the malleolar axis 20-30 deg from the epicondyle axis; the
    foot's long axis is inclined), so keeping the distal constants in the distal frame
    forces the distal segment tens of millimetres away from its markers. Here the distal
    constants (points in mm, unit normals) are re-expressed so that, at ``q_ref``, they sit
    where the published configuration puts them relative to the *proximal* segment: every
    equation of the mechanism then holds exactly in the static pose, and the 1-DoF passive
    path starts from the subject's own neutral posture.
    """
    q_ref = np.asarray(q_ref, float)
    for j in model.joints:
        if j.kind != "P":
            continue
        frames = (
            anatomical_frame(q_ref[j.proximal], False),
            q_ref[j.proximal, 6:9],  # proximal anatomical origin: rD
            anatomical_frame(q_ref[j.distal], j.distal == FOOT),
            q_ref[j.distal, 3:6],  # distal anatomical origin: rP
        )
        consts = mechanism_constants(model, j.name)
        changes = {key: _proximal_to_distal(consts[key], *frames, direction=d) for key, d in _distal_constants(j)}
        model = with_mechanism_constants(model, j.name, **changes)
    return model
