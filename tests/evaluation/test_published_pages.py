"""The published results pages (docs/results/<preset>/) and the README's quotes of them."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from PIL import Image

from evaluation.presets import PRESETS
from evaluation.publish import publish, run_title
from evaluation.results import read_table
from evaluation.summary import SUMMARY_FILE, summary_markdown

REPO = Path(__file__).resolve().parents[2]
PAGES = REPO / "docs" / "results"
QUOTE = re.compile(r"<!-- summary:(\w+) -->\n(.*?)<!-- /summary:\1 -->", re.DOTALL)


def _quotes() -> dict[str, str]:
    return {m.group(1): m.group(2) for m in QUOTE.finditer((REPO / "README.md").read_text())}


def test_the_readme_quotes_the_quick_page():
    assert "quick" in _quotes()


@pytest.mark.parametrize("preset", sorted(_quotes()))
def test_the_readme_quotes_each_page_as_it_is(preset):
    page = PAGES / preset / SUMMARY_FILE
    assert page.is_file(), f"the README quotes {page}, which is not there"
    assert _quotes()[preset] == page.read_text(), (
        f"the README's summary of the {preset} page differs from {page}: copy it again "
        f"(python -m evaluation report --preset {preset} --out docs/results writes it)"
    )


@pytest.mark.parametrize("preset", ["quick"])
def test_a_page_is_its_store_written_out(preset, tmp_path):
    """Its files are what the committed store gives (text byte for byte, images in size)."""
    page = PAGES / preset
    copy = tmp_path / preset
    shutil.copytree(page / "scores", copy / "scores")
    publish(copy, PRESETS[preset], seed=0, title=run_title(preset, 0))
    written = sorted(p.name for p in copy.iterdir() if p.is_file())
    assert written == sorted(p.name for p in page.iterdir() if p.is_file() and p.name != ".lock")
    for name in written:
        if name.endswith(".png"):
            assert Image.open(copy / name).size == Image.open(page / name).size, name
        else:
            assert (copy / name).read_bytes() == (page / name).read_bytes(), name
    rows = read_table(page / "table.csv")
    assert (page / SUMMARY_FILE).read_text() == summary_markdown(rows)


@pytest.mark.slow
def test_the_quick_page_is_what_a_fresh_quick_run_gives(tmp_path):
    """The README's main job, run afresh (about 10 minutes on 2 cores), gives the page's table."""
    from evaluation import runner

    runner.run("quick", out=tmp_path, workers=2, log=lambda _: None)

    def cells(path: Path) -> list[tuple]:
        return [
            (r.experiment, r.model, r.norm, r.norm_se, r.avg_mm, r.n_pushes, r.n_train)
            for r in read_table(path)
        ]

    assert cells(tmp_path / "quick" / "table.csv") == cells(PAGES / "quick" / "table.csv")
    fresh = (tmp_path / "quick" / SUMMARY_FILE).read_text()
    assert fresh == (PAGES / "quick" / SUMMARY_FILE).read_text()
