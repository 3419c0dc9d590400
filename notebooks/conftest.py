"""The notebooks run under nbmake as slow extras (``python -m pytest -m slow notebooks``):
what they show is checked by the tests themselves (``tests/test_cli_compare.py`` compares the
seven models on the real trials, ``tests/test_study.py`` runs the synthetic validation), and
executing a notebook takes two to three minutes of the 15-minute default suite."""

import pytest


def pytest_collection_modifyitems(config, items):
    for item in items:
        if str(item.fspath).endswith(".ipynb"):
            item.add_marker(pytest.mark.slow)
