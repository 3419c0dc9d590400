"""Both lower limbs calibrated on one static, with one pelvis (:func:`calibrate_static` with ``side="both"``).

Each limb is calibrated as in the single-limb case (its landmarks, its joint centres, its joint
model), on the same static frames where the static is a static; a dynamic trial without a static
calibrates each limb on its own quiet window (its mid-stance). The two are then joined by
:func:`gojax.model.bilateral_model`: the pelvis (its shape, markers and pose) is the right
calibration's, and the left hip centre, found in the left calibration's pelvis, is carried into
that pelvis through the pelvis's orthonormal frame (the two pelvises are the same landmarks; on
common frames they coincide and the hip point is unchanged to rounding).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from .._errors import InputError
from ..data import Trial
from ..geometry import point, point_coordinates, segment_frame
from ..model import LEFT_LIMB, PELVIS, RIGHT_LIMB, Model, Spherical, bilateral_model
from ._marker_checks import select_markers
from ._plugin_gait import VIRTUAL_PREFIX, add_virtual_points
from ._static import Calibration, calibrate_static
from ._trials import centroid_travel, conform_labels, rename_labels

__all__ = ["BilateralCalibration", "per_side"]


def per_side(value, what: str) -> dict:
    """``{"right": ..., "left": ...}`` from one value for both sides or a mapping with those keys."""
    if isinstance(value, Mapping) and set(value) & {"right", "left"}:
        unknown = sorted(set(value) - {"right", "left"})
        if unknown or set(value) != {"right", "left"}:
            raise InputError(
                f"{what} for both limbs: give one value, or a mapping with the keys 'right' and 'left' "
                f"(got the keys {sorted(value)})"
            )
        return dict(value)
    return {"right": value, "left": value}


@dataclass(frozen=True)
class BilateralCalibration:
    """A model of both lower limbs and how it was obtained.

    Attributes:
        model: the seven-segment :class:`~gojax.model.Model` (:func:`gojax.model.bilateral_model`).
        right, left: each limb's single-limb :class:`~gojax.subject.Calibration` (its landmarks,
            joint centres, marker spreads and notes); ``right.model`` and ``left.model`` are the
            single-limb models that were joined.
        joints: ``{"right": ..., "left": ...}`` the joint model of each limb.
        q_ref: ``[7, 12]`` reference pose (m, laboratory frame): the right calibration's foot,
            shank, thigh and pelvis, then the left one's thigh, shank and foot.
    """

    model: Model
    right: Calibration
    left: Calibration
    joints: dict
    q_ref: np.ndarray

    side = "both"

    @property
    def sides(self) -> dict:
        """``{"right": Calibration, "left": Calibration}``."""
        return {"right": self.right, "left": self.left}

    @property
    def markerset(self):
        """The right limb's resolved marker set (the pelvis and right limb roles)."""
        return self.right.markerset

    @property
    def static_name(self) -> str:
        return self.right.static_name

    @property
    def notes(self) -> tuple:
        return tuple(dict.fromkeys(self.right.notes + self.left.notes))

    @property
    def marker_spread_mm(self) -> dict:
        return {**self.left.marker_spread_mm, **self.right.marker_spread_mm}

    @property
    def virtual(self) -> tuple:
        seen, out = set(), []
        for vp in self.right.virtual + self.left.virtual:
            if vp.label not in seen:
                seen.add(vp.label)
                out.append(vp)
        return tuple(out)

    @property
    def plugin_gait(self):
        return self.right.plugin_gait

    def model_for(self, labels) -> Model:
        """The model restricted to the markers among ``labels`` (a trial's labels)."""
        return select_markers(self.model, labels)

    def prepare(self, trial: Trial) -> Trial:
        """``trial`` with its labels renamed to the model's and the virtual joint-centre markers of
        both limbs added (see :meth:`gojax.subject.Calibration.prepare`)."""
        real = [lab for lab in self.model.marker_labels if not lab.startswith(VIRTUAL_PREFIX)]
        src = [lab for vp in self.virtual for lab in vp.source_labels if not lab.startswith(VIRTUAL_PREFIX)]
        trial = conform_labels(trial, list(dict.fromkeys(real + src)))
        return add_virtual_points(trial, self.virtual) if self.virtual else trial

    def info(self) -> dict:
        """JSON-friendly description: each limb's :meth:`~gojax.subject.Calibration.info`."""
        return {
            "side": "both",
            "joints": dict(self.joints),
            "static": self.static_name,
            "markerset": self.markerset.name,
            "right": self.right.info(),
            "left": self.left.info(),
            "notes": list(self.notes),
        }


def _carried_hip(left_model: Model, q_left, q_right) -> Model:
    """The left model with its hip centre re-expressed in the right calibration's pelvis."""
    R_l, o_l = segment_frame(np.asarray(q_left[PELVIS], float), "uv")
    R_r, o_r = segment_frame(np.asarray(q_right[PELVIS], float), "uv")
    joints = []
    for j in left_model.joints:
        cons = []
        for c in j.constraints:
            if PELVIS in c.segments:
                if not (isinstance(c, Spherical) and c.proximal == PELVIS):
                    raise InputError(
                        f"the left {j.name} constrains the pelvis with a {type(c).__name__}: only a spherical "
                        "hip can share the pelvis of both limbs"
                    )
                p = point(np.asarray(q_left[PELVIS], float), np.asarray(c.proximal_point, float))
                local = R_l.T @ (p - o_l)
                c = replace(c, proximal_point=point_coordinates(np.asarray(q_right[PELVIS], float), R_r @ local + o_r))
            cons.append(c)
        joints.append(replace(j, constraints=tuple(cons)))
    return replace(left_model, joints=tuple(joints))


def calibrate_bilateral(static: Trial, joints, markerset, functional, *, frames, **options) -> BilateralCalibration:
    """Both limbs of ``static`` (a loaded :class:`~gojax.Trial`, metres), each by
    :func:`gojax.calibrate_static`; ``joints`` and ``functional`` are one value for both limbs or
    ``{"right": ..., "left": ...}``. See the module docstring."""

    joints = per_side(joints, "joints")
    functional = per_side(functional or {}, "functional")
    right = calibrate_static(static, joints["right"], "right", markerset, functional["right"], frames=frames, **options)
    left_frames = frames
    if isinstance(frames, str) and frames in ("auto", "all"):
        renamed = rename_labels(static, right.markerset.rename)
        pelvis = [right.markerset.landmarks[k] for k in ("RASIS", "LASIS")]
        if frames == "all" or centroid_travel(renamed, pelvis) <= 0.25:  # a static: the right one's frames
            left_frames = right.static_frames
    left = calibrate_static(
        static, joints["left"], "left", markerset, functional["left"], frames=left_frames, **options
    )
    left_model = _carried_hip(left.model, left.q_ref, right.q_ref)
    model = bilateral_model(right.model, left_model)
    q_ref = np.empty((7, 12))
    q_ref[list(RIGHT_LIMB)] = right.q_ref
    q_ref[list(LEFT_LIMB[:3])] = left.q_ref[:3]
    return BilateralCalibration(model=model, right=right, left=left, joints=joints, q_ref=q_ref)
