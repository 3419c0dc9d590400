"""The ``gojax`` command line: one module per sub-command (``demo``, ``solve``, ``compare``, ``fit``)."""

from ._main import build_parser, console_main, console_script, main

__all__ = ["main", "console_main", "console_script", "build_parser"]
