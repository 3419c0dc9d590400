"""The package's shape: layers that import one way only, no import circle, small modules.

Every ``import`` of a gojax module inside ``src/gojax`` (at module level or inside a
function) must point to the same layer or a lower one, in this order (lowest first)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "src" / "gojax"
LAYERS = [
    "_errors",
    "_memo",
    "_tiers",
    "_program_keys",
    "_cache",
    "_config",
    "_panel_drawing",
    "_drawing",
    "_figure_processes",
    "geometry",
    "model",
    "solver",
    "kinematics",
    "data",
    "subject",
    "fitting",
    "study",
    "view",
    "cli",
]
MAX_LINES = 500


def _layer(module: str) -> str:
    """'gojax.solver._core' -> 'solver'; 'gojax' itself -> the top (the public API)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _modules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        name = ".".join(rel.parts)
        if name.endswith(".__init__"):
            name = name[: -len(".__init__")]
        yield name, path


def _imports(name: str, path: Path):
    """The gojax modules imported by one module, resolved to absolute names."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "gojax":
                continue
            modules = []
            for alias in node.names:  # `from . import _natural` imports a module (or a package)
                path = ROOT.parent / Path(*target.split("."), alias.name)
                if path.with_suffix(".py").exists() or (path / "__init__.py").exists():
                    modules.append(f"{target}.{alias.name}")
            if len(modules) < len(node.names):
                yield target  # names from the module itself
            yield from modules
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "gojax":
                    yield alias.name


def test_every_module_is_in_a_layer():
    known = set(LAYERS) | {"__init__", "__main__"}
    for name, _ in _modules():
        assert _layer(name) in known or name == "gojax", f"{name} is in no layer of {LAYERS}"


def test_imports_run_downward_only():
    wrong = []
    for name, path in _modules():
        src = _layer(name)
        if src in ("__init__", "__main__"):
            continue
        for target in _imports(name, path):
            dst = _layer(target)
            if dst == "__init__":
                wrong.append(f"{name} imports the top-level package gojax")
            elif LAYERS.index(dst) > LAYERS.index(src):
                wrong.append(f"{name} ({src}) imports {target} ({dst})")
    assert not wrong, "imports that run upward:\n" + "\n".join(wrong)


def test_no_import_circle_between_modules():
    graph = {name: {t for t in _imports(name, path)} for name, path in _modules()}
    names = set(graph)
    graph = {k: {t for t in v if t in names and t != k} for k, v in graph.items()}
    state: dict = {}

    def visit(n, stack):
        state[n] = 1
        for m in graph[n]:
            if state.get(m) == 1:
                cycle = stack[stack.index(m) :] + [m] if m in stack else [n, m]
                pytest.fail("import circle: " + " -> ".join(cycle))
            if not state.get(m):
                visit(m, stack + [m])
        state[n] = 2

    for n in sorted(graph):
        if not state.get(n):
            visit(n, [n])


def test_no_module_over_500_lines():
    long = {str(p.relative_to(ROOT)): n for _, p in _modules() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_sub_packages_re_export_their_private_modules():
    """Each sub-package's ``__init__`` names its public API in ``__all__``, and every name
    there exists."""
    import importlib

    for layer in LAYERS[2:]:
        pkg = importlib.import_module(f"gojax.{layer}")
        assert pkg.__all__, layer
        missing = [n for n in pkg.__all__ if not hasattr(pkg, n)]
        assert not missing, (layer, missing)


def test_importing_gojax_changes_nothing_global():
    """A fresh interpreter: importing gojax leaves JAX's x64 switch, XLA_FLAGS and the
    compilation cache as they were, yet gj.solve computes in float64."""
    import os
    import subprocess
    import sys

    code = (
        "import os, jax; before = os.environ.get('XLA_FLAGS'); import gojax as gj; "
        "assert os.environ.get('XLA_FLAGS') == before, 'XLA_FLAGS changed'; "
        "assert not jax.config.jax_enable_x64, 'x64 switched on'; "
        "assert not jax.config.jax_compilation_cache_dir, 'cache switched on'; "
        "model, trial, _ = gj.synthetic.walking_trial(joints='SSS', n_frames=8); "
        "sol = gj.solve(model, trial); assert sol.q.dtype.name == 'float64', sol.q.dtype; "
        "assert bool(sol.converged.all()); print('ok')"
    )
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("JAX_ENABLE_X64", "GOJAX_CACHE_DIR", "JAX_COMPILATION_CACHE_DIR")
    }
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


def test_top_level_names_are_imported_on_first_use():
    """``import gojax`` imports no JAX (the command's help answers at once), and every name of
    ``gojax.__all__`` resolves, each lazy one to the object its sub-package exports."""
    import subprocess
    import sys

    code = "import sys, gojax; print('jax' in sys.modules, 'numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["False", "False"], out.stderr[-2000:]
    import importlib

    import gojax as gj

    for name in gj.__all__:
        assert getattr(gj, name) is not None, name
    for package, names in gj._EXPORTS.items():
        pkg = importlib.import_module(f"gojax.{package}")
        for name in names:
            assert name in pkg.__all__, (package, name)
            assert getattr(gj, name) is getattr(pkg, name), name
    assert set(gj._LAZY) | set(gj._SUBPACKAGES) <= set(gj.__all__) | {"__version__"}
    with pytest.raises(AttributeError):
        gj.no_such_name  # noqa: B018
