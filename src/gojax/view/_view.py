"""``gojax.view(model, trial, sol)``: the page of a solved trial, in one call."""

from __future__ import annotations

from pathlib import Path

from .._errors import InputError
from ._html import page
from ._scene import Scene, build_scene

__all__ = ["view"]


def _as_scene(x, calibration=None) -> Scene:
    if isinstance(x, Scene):
        return x
    if isinstance(x, tuple) and len(x) in (3, 4):
        return build_scene(*x[:3], calibration=x[3] if len(x) == 4 else calibration)
    raise InputError(f"compare= takes a Scene or a (model, trial, sol) tuple, got {type(x).__name__}")


def view(
    model,
    trial,
    sol,
    *,
    calibration=None,
    compare=None,
    overlay: bool = False,
    path=None,
    title: str | None = None,
) -> str:
    """The interactive 3-D page of a solved trial: one self-contained HTML file (no server, opens
    offline) that plays the measured and model markers, the segments' natural coordinates and
    anatomical frames, the joint centres and JCS axes, the ligaments (coloured by their length error,
    mm) and contact spheres and planes of parallel mechanisms, with the joint-angle curves (degrees)
    below and the frames not converged or flagged implausible marked on the time line.

    Args:
        model, trial, sol: as :func:`gojax.view.build_scene` takes them (``sol`` a
            :class:`~gojax.Solution` or ``q [F, S, 12]``).
        calibration: the calibration that built ``model``: the page then names each label's role
            and says why the trial's other labels are not used.
        compare: a second result of the same trial (another model), as a :class:`Scene` or a
            ``(model, trial, sol)`` tuple: shown side by side, or in the same view with ``overlay``.
        overlay: draw ``compare`` in the same view as the first (its model markers pink, its other
            layers faded) instead of beside it.
        path: also write the page there (UTF-8).
        title: the page's title (default: the trial's name and the joint model).

    Returns:
        The page, as a string of HTML.
    """
    scenes = [build_scene(model, trial, sol, calibration=calibration, title=title)]
    if compare is not None:
        scenes.append(_as_scene(compare))
    elif overlay:
        raise InputError("overlay=True needs a second result to overlay: pass compare=(model, trial, sol)")
    html = page(scenes, overlay=overlay)
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(html, encoding="utf-8")
    return html
