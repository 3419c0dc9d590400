"""The public entry points of model construction from a static trial: :func:`calibrate_static` and
:func:`build_model`, for one lower limb (:mod:`gojax.subject._static`) or both
(:mod:`gojax.subject._bilateral`)."""

from __future__ import annotations

from .._config import float64
from .._errors import InputError
from ..model import Model
from ._bilateral import BilateralCalibration, calibrate_bilateral
from ._static import Calibration, calibrate_limb, load_static

__all__ = ["calibrate_static", "build_model"]


@float64
def calibrate_static(
    static,
    joints="PPS",
    side: str = "right",
    markerset=None,
    functional: dict | None = None,
    *,
    labels=None,
    frames="auto",
    quiet_seconds: float = 0.1,
    units: str | None = None,
    weights: dict | None = None,
    mechanism_reference: str = "static",
    measurements=None,
    hip_regression: str = "davis",
) -> Calibration | BilateralCalibration:
    """Calibrate a lower-limb model (one limb, or both with one pelvis) on a static trial.

    Args:
        static: a :class:`~gojax.Trial` in metres (any right-handed lab frame) or a C3D/TRC
            path (loaded and rotated to X anterior, Y up, Z right). A dynamic trial works
            too: its quietest ``quiet_seconds`` window is used (no static available).
        joints: joint model string (ankle, knee, hip), one of :data:`gojax.JOINT_MODELS`, or a
            mapping; for ``side="both"``, one of these for both limbs or
            ``{"right": ..., "left": ...}``.
        side: "right", "left" or "both" (both lower limbs and one pelvis,
            :mod:`gojax.subject._bilateral`).
        markerset: a built-in marker set name, a mapping, a TOML/JSON file or a
            :class:`~gojax.MarkerSet` (default: detected from the labels).
        functional: ``{"hip_centre": gj.score_centre(...), "knee_axis": gj.sara_axis(...)}``
            (either optional) to replace the Harrington hip centre and the epicondyle axis; for
            ``side="both"``, ``{"right": {...}, "left": {...}}``.
        labels: keep only markers among these labels (the dynamic trial's; see
            :func:`gojax.select_markers`).
        frames: "auto" (all frames of a static, the quiet window of a dynamic trial), "all",
            "quiet", or frame indices.
        quiet_seconds: length (s) of the quiet window of a dynamic trial.
        units: length units override when ``static`` is a path.
        weights: optional per-marker weights ``{label: w}`` (default 1; with ``side="both"``, the
            pelvis markers' default is :data:`gojax.subject.PELVIS_MARKER_WEIGHT`).
        mechanism_reference: "static" (default): P mechanisms have their reference pose at
            the static (see :func:`align_mechanisms`); "frames": the published constants
            stay in each segment's anatomical frame (frames coincide at the reference).
        measurements: a :class:`~gojax.data.SubjectMeasurements` (leg length, knee and ankle
            widths...; :func:`gojax.read_measurements`) for a static without medial epicondyle
            or malleolus markers (Plug-in Gait, CGM, Helen Hayes): the joint centres then follow
            the Plug-in Gait construction (:mod:`gojax.subject._plugin_gait`), with virtual medial
            landmarks. A C3D static's PROCESSING group fills what it lacks; defaults (with a
            warning) the rest.
        hip_regression: for such a static, "davis" (Davis et al. 1991, Plug-in Gait's) or
            "harrington" (Harrington et al. 2007). Statics with medial markers keep Harrington.

    Raises:
        MarkerSetError: a landmark is missing (the message lists missing and unknown labels).
        SubjectError: implausible sizes (units), collinear markers, no usable frame.
        InputError: an unknown ``side``, ``frames``, ``functional`` key, weighted marker or
            ``mechanism_reference``.

    Returns:
        A :class:`~gojax.subject.Calibration` (one limb) or a
        :class:`~gojax.subject.BilateralCalibration` (``side="both"``): the model plus how it was
        obtained (:func:`build_model` returns the model alone).
    """
    options = dict(
        labels=labels, frames=frames, quiet_seconds=quiet_seconds, weights=weights,
        mechanism_reference=mechanism_reference, hip_regression=hip_regression,
    )  # fmt: skip
    if side == "both":
        static, measurements, _ = load_static(static, units, measurements)
        return calibrate_bilateral(static, joints, markerset, functional, measurements=measurements, **options)
    if side not in ("right", "left"):
        raise InputError(f"side must be 'right', 'left' or 'both', got {side!r}")
    return calibrate_limb(
        static, joints, side, markerset, functional, units=units, measurements=measurements, **options
    )


@float64
def build_model(static, joints="PPS", side: str = "right", **options) -> Model:
    """A lower-limb :class:`~gojax.Model` calibrated on a static trial (one limb, or both with
    ``side="both"``): the ``model`` of :func:`calibrate_static`, which documents the arguments
    (``markerset``, ``functional``, ``labels``, ``frames``, ``quiet_seconds``, ``units``,
    ``weights``, ``mechanism_reference``, ``measurements``, ``hip_regression``) and the errors.
    """
    return calibrate_static(static, joints, side, **options).model
