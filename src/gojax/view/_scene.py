"""The scene of a solved trial: every position the view draws, per frame, as plain numpy arrays.

A :class:`Scene` holds what the page plays, computed once in Python from the model and ``q``, so that
the page draws and never computes kinematics itself (what it shows is what gojax computed):

======================  ================  ==========================================================================
array                   shape             meaning (metres in the laboratory frame unless said)
======================  ================  ==========================================================================
``time``                ``[F]``           seconds (float64)
``result``              ``[F]``           the solver's result code per frame (:data:`gojax.RESULT_NAMES`)
``measured``            ``[F, M, 3]``     the trial's markers of the model's labels (NaN: missing)
``model``               ``[F, M, 3]``     the model's markers at ``q`` (NaN: frame not solved)
``unmatched``           ``[F, E, 3]``     the trial's markers that the model does not use
``rP``, ``rD``          ``[F, S, 3]``     each segment's proximal and distal points
``u``, ``w``            ``[F, S, 3]``     each segment's unit vectors u (at rP) and w (at rD)
``frame_origin``        ``[F, S, 3]``     origin of each segment's anatomical frame (rP)
``frame_axes``          ``[F, S, 3, 3]``  its X, Y, Z axes (rows; unit vectors): Buv, Buw for a foot
``joint_centre``        ``[F, J, 3]``     each joint's centre: the origin of its distal JCS frame
``jcs_axes``            ``[F, J, 3, 3]``  the JCS axes e1 (proximal Z), e2 (floating), e3 (distal long axis), rows
``ligament_origin``     ``[F, L, 3]``     each ligament's origin, on its origin segment
``ligament_insertion``  ``[F, L, 3]``     its insertion, on the other segment
``ligament_error``      ``[F, L]``        its length minus the model's constant length (mm)
``sphere_centre``       ``[F, K, 3]``     each contact sphere's centre
``sphere_radius``       ``[K]``           its radius (m)
``plane_point``         ``[F, P, 3]``     each contact plane's point nearest its sphere's centre (the contact point)
``plane_normal``        ``[F, P, 3]``     its unit normal
``centre``              ``[F, 3]``        the mean of the measured markers (what the camera follows)
``angles``              ``[F, A]``        joint angles (degrees, clinical signs of :mod:`gojax.kinematics`)
======================  ================  ==========================================================================

and ``meta``, a JSON-friendly dict of names (labels, segments, joints, ligaments, angles), the
marker-set check (labels the model does not use and why, each used label's role), the lab's up and
walking directions, the trial's rate and the meaning of the result codes.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._errors import InputError
from ..geometry import _natural as natural
from ..kinematics import joint_kinematics, segment_frames
from ..model import Ligament, SphereOnPlane, SphereOnSphere
from ..solver import RESULT_NAMES, SUCCESS, TOO_FEW_MARKERS, Solution

__all__ = ["Scene", "build_scene", "write_scene", "read_scene", "SCENE_FILE"]

#: The scene's file name in a result folder of ``gojax solve``.
SCENE_FILE = "scene.npz"
#: Arrays stored as float32 (what the page needs; the page gets float32 anyway).
_FLOAT32_EXCEPT = ("time",)
_ANGLES = ("FE", "AA", "IER")


@dataclass(frozen=True)
class Scene:
    """What the view plays of one solved trial (see the module docstring for every array).

    Attributes:
        arrays: name -> numpy array (float32, except ``time`` float64 and ``result`` int8).
        meta: names, the marker-set check and the trial's description (JSON-friendly).
    """

    arrays: dict
    meta: dict

    @property
    def n_frames(self) -> int:
        return int(self.arrays["time"].shape[0])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]


def _unit(x):
    with np.errstate(invalid="ignore", divide="ignore"):
        return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _q_and_result(sol, n_frames: int):
    """``q [F, S, 12]`` (NaN where a frame has no solution) and ``result [F]`` from a Solution or an array."""
    if isinstance(sol, Solution):
        from ..data import mask_unconverged

        sol = mask_unconverged(sol)
        q, result = np.asarray(sol.q, float), np.asarray(sol.result, int)
    else:
        q = np.asarray(sol, float)
        result = np.where(np.all(np.isfinite(q), axis=(-1, -2)), SUCCESS, TOO_FEW_MARKERS) if q.ndim == 3 else None
    if q.ndim != 3 or q.shape[-1] != 12:
        raise InputError(f"q must have shape [frames, segments, 12], got {q.shape}")
    if q.shape[0] != n_frames:
        raise InputError(f"the solution has {q.shape[0]} frames and the trial {n_frames}: give the trial it solved")
    return q, result


def _marker_check(model, trial, calibration, summary) -> tuple[list, dict]:
    """``([(label, why), ...] of the trial's labels the model does not use, {model label: role}``)."""
    roles, why = {}, {}
    if summary is not None:  # gojax solve's summary.json: how the labels were read
        cal = summary.get("calibration") or {}
        roles.update(cal.get("marker_roles") or {})
        why.update(cal.get("labels_not_used") or {})
    if calibration is not None:
        sides = getattr(calibration, "sides", None)
        sets = [c.markerset for c in sides.values()] if isinstance(sides, dict) else [calibration.markerset]
        for ms in sets:
            roles.update(getattr(ms, "roles", {}) or {})
            why.update(getattr(ms, "ignored", {}) or {})
    folded = {k.upper(): v for k, v in roles.items()}
    used = set(model.marker_labels)
    unmatched = [(lab, why.get(lab, "not a marker of the model")) for lab in trial.labels if lab not in used]
    role_of = {lab: roles.get(lab, folded.get(lab.upper(), "")) for lab in model.marker_labels}
    return unmatched, role_of


def _mechanisms(model, q):
    """Ligaments, spheres and planes of the model's joints at ``q`` (lab frame, metres; errors mm)."""
    lig = {"names": [], "origin": [], "insertion": [], "error": []}
    sph = {"names": [], "centre": [], "radius": []}
    pla = {"names": [], "point": [], "normal": []}
    for j in model.joints:
        labels = list(j.names) + [type(c).__name__ for c in j.constraints[len(j.names) :]]
        for name, c in zip(labels, j.constraints):
            key = f"{j.name}:{name}"
            if isinstance(c, Ligament):
                p = natural.point(q[:, c.origin_segment], np.asarray(c.origin, float))
                d = natural.point(q[:, c.insertion_segment], np.asarray(c.insertion, float))
                lig["names"].append(key)
                lig["origin"].append(p)
                lig["insertion"].append(d)
                lig["error"].append(1e3 * (np.linalg.norm(p - d, axis=-1) - float(c.length)))
            elif isinstance(c, SphereOnPlane):
                centre = natural.point(q[:, c.sphere_segment], np.asarray(c.centre, float))
                a = natural.point(q[:, c.plane_segment], np.asarray(c.plane_point, float))
                n = _unit(natural.direction(q[:, c.plane_segment], np.asarray(c.normal, float)))
                sph["names"].append(key)
                sph["centre"].append(centre)
                sph["radius"].append(float(c.radius))
                pla["names"].append(key)
                pla["point"].append(centre - np.sum((centre - a) * n, -1, keepdims=True) * n)
                pla["normal"].append(n)
            elif isinstance(c, SphereOnSphere):
                for side, seg, ctr, r in (
                    ("a", c.segment_a, c.centre_a, c.radius_a),
                    ("b", c.segment_b, c.centre_b, c.radius_b),
                ):
                    sph["names"].append(f"{key}:{side}")
                    sph["centre"].append(natural.point(q[:, seg], np.asarray(ctr, float)))
                    sph["radius"].append(float(r))
    return lig, sph, pla


def _stack(xs, F, tail):
    return np.stack(xs, axis=1) if xs else np.zeros((F, 0) + tail)


def _joint_axes(model, q, kin):
    """Joint centres ``[F, J, 3]`` (the distal segments' origins rP) and JCS axes ``[F, J, 3, 3]``
    (rows e1, e2, e3) of :func:`gojax.kinematics.joint_axes`, from the kinematics ``kin``."""
    F = q.shape[0]
    centres = [natural.split(q[:, j.distal])[1] for j in model.joints]
    return _stack(centres, F, (3,)), _stack([np.asarray(kin.axes[j.name]) for j in model.joints], F, (3, 3))


def _directions(kin) -> dict:
    """The lab's up, walking and right directions (unit, lab coordinates) for the camera presets:
    the trial's progression frame, or the standard frame's (X anterior, Y up, Z right)."""
    P = kin.progression if kin.progression is not None else np.eye(3)
    return {"forward": P[:, 0].tolist(), "up": P[:, 1].tolist(), "right": P[:, 2].tolist()}


def _angles(model, kin):
    names, cols, info = [], [], []
    for j in model.joints:
        a = np.asarray(kin.angles[j.name], float)
        for k, comp in enumerate(_ANGLES):
            names.append(f"{j.name}_{comp}")
            cols.append(a[:, k])
            info.append({"joint": j.name, "role": j.role, "side": model.side_of(j.distal), "component": comp})
    return names, cols, info


def build_scene(
    model, trial, sol, *, calibration=None, summary=None, title: str | None = None, kinematics=None
) -> Scene:
    """The :class:`Scene` of ``trial`` solved by ``model``.

    Args:
        model: the solved :class:`~gojax.Model` (one limb or both, :func:`gojax.model.bilateral_model`).
        trial: the solved :class:`~gojax.Trial` (its labels the model's: a calibration's ``prepare``).
        sol: its :class:`~gojax.Solution` (frames that did not converge are masked, as in the result
            files), or natural coordinates ``q [F, S, 12]`` (frames with NaN: not solved).
        calibration: the :class:`~gojax.Calibration` (or bilateral one) that built ``model``: the
            roles of the labels and why the others are not used (else "not a marker of the model").
        summary: or the ``summary.json`` of ``gojax solve`` (a dict), whose ``calibration`` says the same.
        title: the page's title (default: the trial's name and the joint model).
        kinematics: the :func:`~gojax.joint_kinematics` of the solution (its frames that did not
            converge masked, :func:`gojax.data.mask_unconverged`), when the caller has it: used,
            not computed again.

    Raises:
        InputError: ``sol`` does not have the trial's frames, or a shape is wrong.
        UnknownNameError: the trial lacks one of the model's labels.
    """
    F = trial.n_frames
    q, result = _q_and_result(sol, F)
    if q.shape[1] != model.n_segments:
        raise InputError(f"q has {q.shape[1]} segments, the model {model.n_segments}")
    if kinematics is not None and any(np.shape(a)[0] != F for a in kinematics.angles.values()):
        raise InputError("the kinematics given are not those of the trial's frames: give the solution's own")
    measured = trial.select(model.marker_labels)
    seg = np.asarray(model.marker_segment, int)
    model_m = natural.point(q[:, seg], np.asarray(model.marker_coords, float))
    unmatched, roles = _marker_check(model, trial, calibration, summary)
    extra = trial.select([lab for lab, _ in unmatched]) if unmatched else np.zeros((F, 0, 3))
    u, rP, rD, w = natural.split(q)
    R, origins = segment_frames(model, q)
    axes = np.swapaxes(R, -1, -2)  # rows: each frame's X, Y, Z axes
    lig, sph, pla = _mechanisms(model, q)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        kin = joint_kinematics(model, q) if kinematics is None else kinematics
        centre = np.nanmean(measured, axis=1)
    centres, jcs = _joint_axes(model, q, kin)
    good = np.all(np.isfinite(centre), -1)
    if good.any():  # frames with no marker at all: the camera holds the nearest frame's centre
        idx = np.flatnonzero(good)
        nearest = idx[np.clip(np.searchsorted(idx, np.arange(F)), 0, idx.size - 1)]
        centre = centre[nearest]
    else:
        centre = np.zeros((F, 3))
    angle_names, angle_cols, angle_info = _angles(model, kin)
    arrays = {
        "time": np.asarray(trial.time, float),
        "result": np.asarray(result, np.int8),
        "measured": measured,
        "model": model_m,
        "unmatched": extra,
        "rP": rP,
        "rD": rD,
        "u": u,
        "w": w,
        "frame_origin": origins,
        "frame_axes": axes,
        "joint_centre": centres,
        "jcs_axes": jcs,
        "ligament_origin": _stack(lig["origin"], F, (3,)),
        "ligament_insertion": _stack(lig["insertion"], F, (3,)),
        "ligament_error": _stack(lig["error"], F, ()),
        "sphere_centre": _stack(sph["centre"], F, (3,)),
        "sphere_radius": np.asarray(sph["radius"], float),
        "plane_point": _stack(pla["point"], F, (3,)),
        "plane_normal": _stack(pla["normal"], F, (3,)),
        "centre": centre,
        "angles": np.stack(angle_cols, axis=1) if angle_cols else np.zeros((F, 0)),
    }
    arrays = {k: v if k in _FLOAT32_EXCEPT or v.dtype == np.int8 else v.astype(np.float32) for k, v in arrays.items()}
    meta = {
        "title": title or f"{getattr(trial, 'name', 'trial')}: {model.joint_model}",
        "trial": getattr(trial, "name", "trial"),
        "model": model.joint_model,
        "side": model.side,
        "rate": float(trial.rate),
        "marker_labels": list(model.marker_labels),
        "marker_segment": [model.segment_names[s] for s in seg],
        "marker_roles": [roles[lab] for lab in model.marker_labels],
        "unmatched_labels": [lab for lab, _ in unmatched],
        "unmatched_why": [why for _, why in unmatched],
        "segment_names": list(model.segment_names),
        "joint_names": list(model.joint_names),
        "joint_kinds": [j.kind for j in model.joints],
        "ligament_names": lig["names"],
        "sphere_names": sph["names"],
        "plane_names": pla["names"],
        "angle_names": angle_names,
        "angle_info": angle_info,
        "result_names": {str(k): v for k, v in RESULT_NAMES.items()},
        "directions": _directions(kin),
    }
    return Scene(arrays=arrays, meta=meta)


def write_scene(
    folder, model, trial, sol, *, calibration=None, summary=None, title: str | None = None, kinematics=None
) -> Path:
    """Write the :class:`Scene` of a solved trial as ``folder/scene.npz`` (what ``gojax view`` reads);
    the arguments are those of :func:`build_scene`. Returns the file's path."""
    scene = build_scene(model, trial, sol, calibration=calibration, summary=summary, title=title, kinematics=kinematics)
    path = Path(folder) / SCENE_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    # not compressed: the scene's float64 arrays shrink by 13 % under zlib, which took 12.7 ms
    # instead of 1.0 ms for a trial of 151 frames with both limbs (70 scenes in a 10 x 7 session)
    np.savez(path, __meta__=np.array(json.dumps(scene.meta)), **scene.arrays)
    return path


def read_scene(path) -> Scene:
    """A :class:`Scene` from a ``scene.npz`` file, or from a result folder of ``gojax solve`` holding one.

    Raises:
        InputError: no scene there (a folder from a ``gojax solve`` that did not write one), or the file
            is not a scene.
    """
    p = Path(path)
    if p.is_dir():
        p = p / SCENE_FILE
    if not p.is_file():
        raise InputError(
            f"no {SCENE_FILE} in {p.parent}: give a result folder of `gojax solve` (which writes one per trial "
            "and model), or a scene file"
        )
    with np.load(p, allow_pickle=False) as z:
        if "__meta__" not in z.files:
            raise InputError(f"{p} is not a gojax scene (no __meta__ entry)")
        meta = json.loads(str(z["__meta__"]))
        arrays = {k: z[k] for k in z.files if k != "__meta__"}
    return Scene(arrays=arrays, meta=meta)
