"""``python -m gojax.cli``: the ``gojax`` command."""

import sys

from ._main import console_main

sys.exit(console_main())
