"""The view's page: one self-contained HTML file that plays one or two :class:`~gojax.view.Scene` s.

Everything is inside the file (it opens offline, from disk, with no server): the page
(``_static/view.html``), its script (``_static/view-layers.js``, ``view-charts.js``, ``view.js``), the 3-D library three.js (MIT licence,
``_static/three.gojax.min.js``, its licence ``_static/THREE-LICENSE`` copied into the page's source) and
the scenes' arrays, as float32 (``time`` float64, ``result`` int8) in base64 inside a JSON block.
"""

from __future__ import annotations

import base64
import json
import re
from importlib import resources
from pathlib import Path

import numpy as np

from .._errors import InputError
from ._scene import Scene

__all__ = ["page", "write_page"]

#: The page's own script, in three parts (the layers, the charts, the page), run in this order.
_SCRIPTS = ("view-layers.js", "view-charts.js", "view.js")
_DTYPES = {np.dtype(np.float32): "f4", np.dtype(np.float64): "f8", np.dtype(np.int8): "i1"}


def _static(name: str) -> str:
    return resources.files(__package__).joinpath("_static", name).read_text(encoding="utf-8")


def _encoded(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    if a.dtype not in _DTYPES:
        a = a.astype(np.float32)
    little = a.astype(a.dtype.newbyteorder("<"), copy=False)
    return {"dtype": _DTYPES[a.dtype], "shape": list(a.shape), "data": base64.b64encode(little.tobytes()).decode()}


def _script_safe(text: str) -> str:
    """Text that cannot close the ``<script>`` element it is written into."""
    return re.sub(r"</(script)", r"<\\/\1", text, flags=re.IGNORECASE)


def page(scenes, *, overlay: bool = False) -> str:
    """The HTML page (a string) that plays ``scenes`` (one :class:`Scene`, or two: side by side, or in
    one view with ``overlay=True``).

    Raises:
        InputError: no scene, more than two, or two of different frame counts (the page steps both
            by frame: give two results of the same trial).
    """
    from .._config import version

    scenes = [scenes] if isinstance(scenes, Scene) else list(scenes)
    if not 1 <= len(scenes) <= 2:
        raise InputError(f"the view shows one or two scenes (side by side or overlaid), got {len(scenes)}")
    counts = [s.n_frames for s in scenes]
    if len(set(counts)) > 1:
        raise InputError(
            f"the two scenes have {counts[0]} and {counts[1]} frames: the view steps both by frame, so give "
            "two results of the same trial (e.g. two models)"
        )
    data = {
        "overlay": bool(overlay),
        "scenes": [{"meta": s.meta, "arrays": {k: _encoded(v) for k, v in s.arrays.items()}} for s in scenes],
    }
    title = "  |  ".join(str(s.meta.get("title", "gojax view")) for s in scenes)
    html_escape = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}
    values = {
        "TITLE": "".join(html_escape.get(c, c) for c in title),
        "VERSION": version(),
        "THREE_LICENSE": _static("THREE-LICENSE").replace("--", "- -"),
        "DATA": _script_safe(json.dumps(data, separators=(",", ":"), allow_nan=False)),
        "THREE_JS": _script_safe(_static("three.gojax.min.js")),
        "VIEW_JS": _script_safe("\n".join(_static(f) for f in _SCRIPTS)),
    }
    # one pass, so that no inserted text is read again as a placeholder
    return re.sub(r"__GOJAX_([A-Z_]+?)__", lambda m: values[m.group(1)], _static("view.html"))


def write_page(path, scenes, *, overlay: bool = False) -> Path:
    """Write :func:`page` of ``scenes`` to ``path`` (UTF-8); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(page(scenes, overlay=overlay), encoding="utf-8")
    return p
