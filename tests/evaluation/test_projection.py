"""The wall-time projection (evaluation.projection) on the tiny preset."""

from __future__ import annotations

import re

import pytest

from evaluation import blocks, projection


@pytest.mark.parametrize("workers", [1, 2])  # 2: timed on a pool, as the run's jobs run
def test_projection_times_the_sample_and_covers_every_block(tmp_path, workers):
    lines: list[str] = []
    result = projection.project("tiny", out=tmp_path, workers=workers, log=lines.append)
    assert set(result["fit"]) == set(result["fit_reusing"]) == {"Stationary", "KDEF-Gq", "oracle"}
    assert result["fit"]["KDEF-Gq"] > 0 and result["predict"]["KDEF-Gq"] > 0
    assert set(result["blocks"]) == set(blocks.EXPERIMENTS)
    assert all(seconds > 0 for seconds in result["blocks"].values())
    total = (sum(result["blocks"].values()) + result["collection"]) / workers
    assert result["total"] == pytest.approx(total)
    assert "projected wall time" in lines[-1]
    assert sum("KDEF-Gq" in line for line in lines) == 1  # one line per timed predictor
    assert f"Total on {workers} workers" in (tmp_path / "tiny" / "projection.md").read_text()


def test_an_untimed_predictor_takes_its_algorithms_mean():
    fit, predict = {"KDEF-Gq": 2.0, "KDEF-GAq": 4.0}, {"KDEF-Gq": 1.0, "KDEF-GAq": 3.0}
    assert projection._timed("KDEF-GAEq", fit, predict) == (3.0, 2.0)
    assert projection._timed("KDEF-Gq", fit, predict) == (2.0, 1.0)
    assert projection._timed("LWPR-G", fit, predict) == (None, None)


def test_bad_names_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        projection.project("huge", out=tmp_path)
    with pytest.raises(ValueError, match="unknown block 'P9'"):
        projection.project("tiny", sample="P9", out=tmp_path)


def test_the_runs_timing_puts_the_projection_beside_what_its_jobs_took(tmp_path):
    from evaluation import runner

    estimate = projection.project("tiny", out=tmp_path, workers=1, log=lambda _: None)
    models = ["Stationary", "oracle"]
    runner.run("tiny", experiments=("P1-box",), models=models, out=tmp_path, log=lambda _: None)
    timing = (tmp_path / "tiny" / "timing.md").read_text()
    assert "The projection (`python -m evaluation project`" in timing
    projected = f"| P1-box | {estimate['blocks']['P1-box']:.0f} | "
    assert projected in timing and timing.split(projected)[1].split("\n")[0].endswith(" | 2 |")
    assert "| P1-box | Stationary | 1 | 1 |" in timing  # the job table, by family
    assert re.search(r"The results store \(`scores/`.*\): \d+ files, \d+\.\d MB\.", timing)
    (tmp_path / "tiny" / "projection.json").write_text("{}")
    with pytest.raises(ValueError, match=r"projection.json' is not a projection"):
        runner.run("tiny", experiments=("P1-box",), models=models, out=tmp_path, log=print)
