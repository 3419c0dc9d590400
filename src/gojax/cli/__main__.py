"""``python -m gojax.cli``: the ``gojax`` command."""

from ._main import console_script

console_script()
