"""The joint models of the seed paper, by name: ankle-knee-hip strings such as "PPS".

``S`` spherical, ``U`` universal (ankle), ``H`` hinge (knee), ``P`` parallel mechanism
(knee: Feikes et al. 2003 by default; ankle: the seed's equation (6) default geometry).
The hip is always spherical. A custom choice is a mapping ``{"ankle": ..., "knee": ...,
"hip": ...}`` whose values are letters, preset names, :class:`MechanismPreset` objects
or ready :class:`~gojax.Joint` objects.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from .._config import float64
from .._errors import InputError
from ..geometry import _natural as natural
from ..geometry._namespace import host_float
from ._mechanisms import mechanism_joint
from ._model import FOOT, PELVIS, SHANK, THIGH, Model, hinge_joint, spherical_joint, universal_joint
from ._presets import DEFAULT_PRESETS, PRESETS, REFERENCE_SHANK_LENGTH, MechanismPreset
from ._primitives import Joint, Spherical

__all__ = ["JOINT_MODELS", "parse_joint_model", "build_joints", "spherical_version"]

#: The seven joint models of the seed paper (letters: ankle, knee, hip).
JOINT_MODELS = ("SSS", "USS", "PSS", "SHS", "SPS", "UHS", "PPS")

_ALLOWED = {"ankle": "SUP", "knee": "SHP", "hip": "S"}


@float64
def parse_joint_model(joints) -> dict:
    """``"UHS"`` -> ``{"ankle": "U", "knee": "H", "hip": "S"}``; a mapping is validated
    and completed (missing joints are spherical)."""
    if isinstance(joints, Mapping):
        unknown = sorted(set(joints) - set(_ALLOWED))
        if unknown:
            raise InputError(f"unknown joints {unknown}: a lower-limb model has 'ankle', 'knee' and 'hip'")
        out = {"ankle": "S", "knee": "S", "hip": "S", **joints}
        for k, v in out.items():
            if isinstance(v, str) and len(v) == 1 and v.upper() not in _ALLOWED[k]:
                raise InputError(f"the {k} cannot be {v!r}; allowed letters: {', '.join(_ALLOWED[k])}")
            if isinstance(v, str) and len(v) > 1 and v not in PRESETS:
                raise InputError(f"unknown mechanism preset {v!r} for the {k}; available: {sorted(PRESETS)}")
        return {k: (v.upper() if isinstance(v, str) and len(v) == 1 else v) for k, v in out.items()}
    if not isinstance(joints, str) or len(joints) != 3:
        raise InputError(
            f"joints must be a 3-letter joint model (ankle, knee, hip) such as 'PPS', or a mapping; got {joints!r}"
        )
    ankle, knee, hip = joints.upper()
    if ankle not in _ALLOWED["ankle"] or knee not in _ALLOWED["knee"] or hip != "S":
        raise InputError(
            f"unsupported joint model {joints!r}: the ankle is S, U or P, the knee S, H or P and the hip S "
            f"(the paper's models are {', '.join(JOINT_MODELS)})"
        )
    return {"ankle": ankle, "knee": knee, "hip": hip}


@float64
def build_joints(joints, q_ref, hip_centre, side: str = "right", subtalar_axis=None, scale: float | None = None):
    """The ankle, knee and hip :class:`Joint` objects of a joint model.

    Args:
        joints: a model string ("PPS") or a mapping (see the module docstring).
        q_ref: ``[4, 12]`` reference (static) pose, laboratory frame (m).
        hip_centre: ``[3]`` hip centre at the reference pose (m).
        side: "right" or "left" (P constants are mirrored for a left limb).
        subtalar_axis: ``[3]`` unit direction of the foot's subtalar-like axis at the
            reference pose, laboratory frame, for a U ankle.
        scale: factor applied to P constants (default: shank length / 0.40 m).
    """
    kinds = parse_joint_model(joints)
    q_ref = host_float(q_ref)
    geometry = natural.geometry(q_ref)
    if scale is None:
        scale = float(geometry[0][SHANK]) / REFERENCE_SHANK_LENGTH
    out = []
    for name, prox, dist in (("ankle", SHANK, FOOT), ("knee", THIGH, SHANK), ("hip", PELVIS, THIGH)):
        k = kinds[name]
        if isinstance(k, Joint):
            out.append(k)
        elif isinstance(k, MechanismPreset) or k == "P" or (isinstance(k, str) and len(k) > 1):
            p = DEFAULT_PRESETS[name] if k == "P" else k
            out.append(mechanism_joint(p, geometry, side=side, scale=scale))
        elif k == "S":
            centre = hip_centre if name == "hip" else None
            out.append(spherical_joint(name, prox, dist, q_ref, centre=centre))
        elif k == "U":
            if subtalar_axis is None:
                raise InputError("a universal ankle needs the subtalar axis of the foot (subtalar_axis)")
            out.append(universal_joint(name, prox, dist, q_ref, np.asarray(subtalar_axis, float)))
        elif k == "H":
            out.append(hinge_joint(name, prox, dist, q_ref))
        else:  # pragma: no cover - parse_joint_model guards this
            raise InputError(f"cannot build a {k!r} {name}")
    return tuple(out)


@float64
def spherical_version(model: Model) -> Model:
    """The same model with spherical knee and ankle (``rD`` of the proximal on ``rP`` of the
    distal segment) and the same hip: the SSS model of a calibration whose joint centres
    are shared, used as the first stage of :func:`gojax.solve` for models with a parallel mechanism."""
    joints = []
    for j in model.joints:
        if j.role == "hip" or j.kind == "S":
            joints.append(j)
            continue
        s = Spherical(
            proximal=j.proximal, distal=j.distal, proximal_point=natural.DISTAL, distal_point=natural.PROXIMAL
        )
        joints.append(
            Joint(
                name=j.name,
                kind="S",
                proximal=j.proximal,
                distal=j.distal,
                constraints=(s,),
                names=("centre",),
                anatomy=j.anatomy,
            )
        )
    return dataclasses.replace(model, joints=tuple(joints))
