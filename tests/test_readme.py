"""Every example in the README runs: each ``python`` block is executed as it stands (from the
repository root, where ``../shared/data`` is the shared trials' folder), and each ``gojax``
command line of the command-line section parses with the real parser."""

import re
import shlex
from pathlib import Path

import pytest

from gojax.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.S)


def test_the_readme_has_examples():
    assert len(BLOCKS) >= 3
    first = [line for line in README.splitlines() if line.strip() and not line.startswith(("#", "```"))][:2]
    assert first[0].startswith('pip install ".[dev]" && gojax demo'), first  # install and run the main job
    assert first[1].startswith("python -m pytest -n 2"), first  # the tests, as .ci/run calls them
    assert "python -m pytest -n 2" in (ROOT / ".ci" / "run").read_text()


@pytest.mark.parametrize("k", range(len(BLOCKS)))
def test_python_example_runs(k, monkeypatch):
    monkeypatch.chdir(ROOT)
    exec(compile(BLOCKS[k], f"README.md python block {k}", "exec"), {"__name__": f"readme_{k}"})


def test_command_line_examples_parse():
    section = README.split("## Command line", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    commands = [line.split("#", 1)[0].strip() for line in section.splitlines() if line.strip().startswith("gojax ")]
    assert {c.split()[1] for c in commands} >= {"demo", "solve", "compare", "fit"}
    parser = build_parser()
    for line in commands:
        words = shlex.split(line)[1:]
        words = [w for w in words if not (w.startswith("[") or w.endswith("]") or w == "...")]  # optional parts
        args = parser.parse_args(words)
        assert callable(args.func), line
