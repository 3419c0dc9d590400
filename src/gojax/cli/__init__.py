"""The ``gojax`` command line: one module per sub-command (``demo``, ``solve``, ``compare``, ``fit``)."""

from ._main import build_parser, console_main, main

__all__ = ["main", "console_main", "build_parser"]
