"""The README's Layout table names every public module of each package, and no other."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("push_envs", "forward_models", "evaluation")


def _layout_rows() -> dict[str, str]:
    """The Layout table's rows: first cell (``push_envs/``) -> second cell."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Layout", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 2 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells[1]
    return rows


def _public_modules(package: str) -> set[str]:
    """Modules and subpackages of ``package`` a reader imports (no ``_private``, no ``__main__``)."""
    folder = ROOT / package
    names = {p.stem for p in folder.glob("*.py") if not p.stem.startswith("_")}
    names |= {p.name + "/" for p in folder.iterdir() if (p / "__init__.py").exists()}
    return names


def test_the_table_has_a_row_per_package():
    assert {f"{p}/" for p in PACKAGES} <= set(_layout_rows())


@pytest.mark.parametrize("package", PACKAGES)
def test_the_table_names_every_public_module(package):
    cell = _layout_rows()[f"{package}/"]
    while "(" in cell:  # what a module holds is said in parentheses: not a module name
        cell = re.sub(r"\([^()]*\)", "", cell)
    named = set(re.findall(r"`([a-z_0-9]+/?)`", cell))
    assert named == _public_modules(package)
