"""Imports run one way: push_envs <- forward_models <- evaluation.

Every import statement of every module is read from its source, those inside functions
and ``TYPE_CHECKING`` blocks included, so a lazy import that points up a layer fails too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYERS = ("push_envs", "forward_models", "evaluation")  # each may import those before it


def _modules() -> list[Path]:
    return sorted(p for layer in LAYERS for p in (ROOT / layer).rglob("*.py"))


def _imported_packages(source: str, package: tuple[str, ...]) -> set[str]:
    """Top-level package names of every import in ``source``, a module of ``package``."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # from . import x, from ..y import z: inside this package
                base = package[: len(package) - node.level + 1]
                found.add(base[0] if base else "")
            elif node.module:
                found.add(node.module.split(".")[0])
    return found


def test_the_scan_sees_lazy_relative_and_type_checking_imports():
    source = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    import evaluation.metrics\n"
        "def f():\n    from forward_models.kde import KDE\n"
        "class C:\n    def g(self):\n        from .sibling import x\n"
    )
    assert _imported_packages(source, ("push_envs", "data")) == {
        "typing",
        "evaluation",
        "forward_models",
        "push_envs",
    }


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_imports_a_higher_layer(path):
    layer = LAYERS.index(path.relative_to(ROOT).parts[0])
    higher = set(LAYERS[layer + 1 :])
    package = path.relative_to(ROOT).with_suffix("").parts[:-1]
    upward = _imported_packages(path.read_text(), package) & higher
    assert not upward, f"{path.relative_to(ROOT)} imports {sorted(upward)}, a layer above it"
