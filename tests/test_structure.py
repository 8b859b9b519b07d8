"""The code's structure: modules talk through public names only, and `import algorithms` costs no torch."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("harness", "sweeps", "algorithms")

# Imports of private names still to remove, each in a module another change owns: (file, name). The list may only
# shrink: a new private import fails the test, and so does a fixed one left here (remove it, so it cannot come back).
PENDING: set[tuple[str, str]] = set()  # private imports still to fix: none left


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_from(node: ast.ImportFrom, path: Path) -> str:
    """The absolute module a `from ... import` names (relative imports resolved against `path`'s package)."""
    if not node.level:
        return node.module or ""
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    package = package[:len(package) - (node.level - 1)]
    return ".".join(package + ([node.module] if node.module else []))


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(source: str, path: Path) -> list[tuple[str, str]]:
    """(module imported from, name) for each `from <project module> import _name` in `source` (`__future__` and dunder
    names allowed: they are Python's, not a module's private helpers)."""
    found = []
    for node in ast.walk(ast.parse(source, filename=str(path))):
        if isinstance(node, ast.ImportFrom):
            target = _imported_from(node, path)
            if target.split(".")[0] in PACKAGES:
                found += [(target, alias.name) for alias in node.names if _is_private(alias.name)]
    return found


def test_the_checker_finds_private_imports_absolute_and_relative():
    here = REPO / "harness" / "report" / "explore.py"
    source = ("from __future__ import annotations\nfrom ..train import _comparable, episode_seed\nfrom . import _fmt, figures\n"
              "from .figures import __all__\nfrom harness.runner import _dedupe as dedupe\nfrom numpy import _core\n"
              "def f():\n    from algorithms.base import _hidden\n")
    assert private_imports(source, here) == [("harness.train", "_comparable"), ("harness.report", "_fmt"),
                                             ("harness.runner", "_dedupe"), ("algorithms.base", "_hidden")]
    assert private_imports("from .x import _y\n", REPO / "harness" / "report" / "__init__.py") == [("harness.report.x", "_y")]


def test_no_module_imports_another_modules_private_names():
    found = set()
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            found |= {(str(path.relative_to(REPO)), name) for _, name in private_imports(path.read_text(), path)}
    assert sorted(found - PENDING) == [], "imports of another module's private names (make the name public, or move the code)"
    assert sorted(PENDING - found) == [], "fixed: remove these from PENDING so that they cannot come back"


LAZY = """
import sys
import algorithms, algorithms.config, algorithms.notes
before = "torch" in sys.modules
names = [algorithms.ConfigError.__name__, algorithms.RECONSTRUCTION_NOTE[:6], algorithms.make_config.__name__, algorithms.make.__name__]
still = "torch" in sys.modules
registry = algorithms.REGISTRY
from algorithms import REGISTRY, Agent, get
print(before, still, "torch" in sys.modules, list(registry), REGISTRY is registry, get("td3") is algorithms.TD3,
      issubclass(algorithms.MultiTD3, Agent), algorithms.Agent is Agent)
"""


def test_import_algorithms_alone_imports_no_torch_until_an_algorithm_is_used():
    """A fresh process: `import algorithms` (its configs, errors and notes) leaves torch unimported; the first use of
    REGISTRY imports it, and every public name works as before."""
    proc = subprocess.run([sys.executable, "-c", LAZY], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import algorithms

    expected = f"False False True {list(algorithms.REGISTRY)} True True True True"  # the registry, whatever it holds
    assert proc.stdout.split() == expected.split()


def test_unknown_names_of_algorithms_are_attribute_errors():
    import algorithms

    with pytest.raises(AttributeError, match="module 'algorithms' has no attribute 'Nope'"):
        algorithms.Nope  # noqa: B018
    assert {"REGISTRY", "Agent", "TD3", "MultiTD3"} <= set(dir(algorithms))


def test_config_imports_neither_the_loop_nor_the_outside_runner():
    """harness.config validates every command's config; harness.train and harness.outside import it, so config must not
    import them back, not even lazily inside a function (that was the config -> outside -> train circle)."""
    tree = ast.parse((REPO / "harness" / "config.py").read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imported.add(("." * node.level) + (node.module or ""))
        elif isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
    assert not {m for m in imported if m.split(".")[-1] in ("train", "outside", "runner", "reproduce")}, imported
    assert ".outside_config" in imported  # the outside references' schema, torch-light and loop-free
