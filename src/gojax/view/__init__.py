"""The interactive 3-D view of a solved trial: one self-contained HTML page, no server.

:func:`build_scene` computes, in Python, every position the page draws (metres in the laboratory
frame; joint angles in degrees; ligament length errors in millimetres) as numpy arrays, a
:class:`Scene`; :func:`write_scene` saves it as ``scene.npz`` in a result folder of ``gojax solve``
and :func:`read_scene` reads it back; :func:`page` writes the HTML of one or two scenes (side by side
or overlaid), with three.js (MIT licence) inlined. :func:`view` does all in one call.

The sub-package is callable: ``gojax.view(model, trial, sol)`` is :func:`gojax.view.view`.
"""

import sys
import types

from ._html import page, write_page
from ._scene import SCENE_FILE, Scene, build_scene, read_scene, write_scene
from ._view import view

__all__ = ["view", "Scene", "build_scene", "write_scene", "read_scene", "page", "write_page", "SCENE_FILE"]


class _CallableModule(types.ModuleType):
    """``gojax.view`` is both this sub-package and the function :func:`view` (importing the
    sub-package binds the name ``gojax.view`` to it, whatever the top level held before)."""

    def __call__(self, *args, **kwargs):
        return view(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
