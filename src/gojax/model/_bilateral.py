"""Both lower limbs in one model: one pelvis, and a thigh, shank and foot per side.

:func:`bilateral_model` joins two single-limb models (the seed's foot, shank, thigh and pelvis,
one calibrated as a right limb and one as a left limb on the same static) into one
seven-segment :class:`~gojax.model.Model`, in this order of ``q[..., i, :]``:

====  ===============  ======  ======
  i   segment          kind    side
====  ===============  ======  ======
  0   ``right_foot``   foot    right
  1   ``right_shank``  shank   right
  2   ``right_thigh``  thigh   right
  3   ``pelvis``       pelvis  (midline)
  4   ``left_thigh``   thigh   left
  5   ``left_shank``   shank   left
  6   ``left_foot``    foot    left
====  ===============  ======  ======

so that ``q[..., RIGHT_LIMB, :]`` and ``q[..., LEFT_LIMB, :]`` are each side in the single-limb
order (foot, shank, thigh, pelvis). The joints are named ``right_ankle`` ... ``left_hip``, each
keeping its anatomy ("ankle", "knee", "hip"), which sets its JCS sequence, and its side, which
sets its signs. The pelvis, its shape and its markers are the right model's; the left model's
hip constraints must refer to that pelvis (:func:`gojax.calibrate_static` with ``side="both"``
re-expresses them so); its own pelvis markers are left out (the same markers).

Nothing else changes: the solver, the Jacobians, the staged start of parallel mechanisms and
the implicit differentiation take a seven-segment model as they take a four-segment one.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from ._model import PELVIS, Model
from ._primitives import Joint, JointConstraint

__all__ = ["bilateral_model", "is_bilateral", "limb_indices", "BILATERAL_SEGMENTS", "RIGHT_LIMB", "LEFT_LIMB", "SIDES"]

SIDES = ("right", "left")
BILATERAL_SEGMENTS = ("right_foot", "right_shank", "right_thigh", "pelvis", "left_thigh", "left_shank", "left_foot")
_KINDS = ("foot", "shank", "thigh", "pelvis", "thigh", "shank", "foot")
_SIDES = ("right", "right", "right", "", "left", "left", "left")
#: Each side's segments of the bilateral model, in the single-limb order (foot, shank, thigh, pelvis).
RIGHT_LIMB = (0, 1, 2, 3)
LEFT_LIMB = (6, 5, 4, 3)


def limb_indices(model: Model, side: str) -> tuple[int, ...]:
    """The segments of ``side``'s limb in ``model``, in the single-limb order (foot, shank, thigh,
    pelvis): ``(0, 1, 2, 3)`` for a single-limb model of that side, :data:`RIGHT_LIMB` or
    :data:`LEFT_LIMB` for a bilateral one."""
    if side not in SIDES:
        raise InputError(f"side must be 'right' or 'left', got {side!r}")
    if is_bilateral(model):
        return RIGHT_LIMB if side == "right" else LEFT_LIMB
    if model.side != side:
        raise InputError(f"a {model.side} limb model has no {side} limb")
    return (0, 1, 2, 3)


def is_bilateral(model: Model) -> bool:
    """Whether ``model`` has both lower limbs (the segments of :func:`bilateral_model`)."""
    return tuple(model.segment_names) == BILATERAL_SEGMENTS


def _reindexed(c: JointConstraint, mapping: dict) -> JointConstraint:
    # every static int field of a built-in constraint is a segment index
    # (Spherical.proximal/distal, AxisAngle.segment_a/b, Ligament.origin/insertion_segment, ...)
    changes = {
        f.name: mapping[getattr(c, f.name)]
        for f in dataclasses.fields(c)
        if f.metadata.get("static") and isinstance(getattr(c, f.name), int) and not isinstance(getattr(c, f.name), bool)
    }
    if set(c.segments) - set(mapping):
        raise InputError(f"{type(c).__name__} refers to segments {c.segments} outside the limb")
    return dataclasses.replace(c, **changes)


def _limb_joint(j: Joint, side: str, mapping: dict) -> Joint:
    return dataclasses.replace(
        j,
        name=f"{side}_{j.name}",
        anatomy=j.role,
        proximal=mapping[j.proximal],
        distal=mapping[j.distal],
        constraints=tuple(_reindexed(c, mapping) for c in j.constraints),
    )


def bilateral_model(right: Model, left: Model) -> Model:
    """One model of both lower limbs from a right and a left single-limb model (see the module
    docstring: the segment order, the joint names, whose pelvis is kept).

    Raises:
        InputError: ``right`` is not a right limb model, ``left`` not a left one, either is not
            a single limb (foot, shank, thigh, pelvis), or a marker label is on both limbs.
    """
    for m, side in ((right, "right"), (left, "left")):
        if m.n_segments != 4 or m.side != side or is_bilateral(m):
            raise InputError(
                f"bilateral_model needs a {side} single-limb model (foot, shank, thigh, pelvis), got a "
                f"{m.side} model of segments {m.segment_names}"
            )
    maps = {"right": dict(zip(range(4), RIGHT_LIMB)), "left": dict(zip(range(4), LEFT_LIMB))}
    keep_left = [k for k, s in enumerate(left.marker_segment) if s != PELVIS]
    labels = list(right.marker_labels) + [left.marker_labels[k] for k in keep_left]
    twice = sorted({lab for lab in labels if labels.count(lab) > 1})
    if twice:
        raise InputError(f"markers {twice} belong to both limbs; a marker is on one segment")
    segment = [maps["right"][s] for s in right.marker_segment] + [
        maps["left"][left.marker_segment[k]] for k in keep_left
    ]
    coords = np.concatenate([np.asarray(right.marker_coords), np.asarray(left.marker_coords)[keep_left]])
    weights = np.concatenate([np.asarray(right.marker_weights), np.asarray(left.marker_weights)[keep_left]])

    def shape(name):
        r, lf = np.asarray(getattr(right, name)), np.asarray(getattr(left, name))
        return np.array([r[0], r[1], r[2], r[3], lf[2], lf[1], lf[0]], float)

    joints = [_limb_joint(j, "right", maps["right"]) for j in right.joints]
    joints += [_limb_joint(j, "left", maps["left"]) for j in left.joints]
    return Model(
        segment_names=BILATERAL_SEGMENTS,
        length=jnp.asarray(shape("length")),
        alpha=jnp.asarray(shape("alpha")),
        beta=jnp.asarray(shape("beta")),
        gamma=jnp.asarray(shape("gamma")),
        marker_labels=tuple(labels),
        marker_segment=tuple(int(s) for s in segment),
        marker_coords=jnp.asarray(coords),
        marker_weights=jnp.asarray(weights),
        joints=tuple(joints),
        side="both",
        segment_kinds=_KINDS,
        segment_sides=_SIDES,
    )
