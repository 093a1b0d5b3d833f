"""A block over several collection seeds: the table, the store, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation import grid, runner, seeds
from evaluation.cli import main
from push_envs.data import PushDataset


def test_tiny_run_writes_the_table_and_reuses_finished_scores(tmp_path, monkeypatch):
    models = ["Stationary", "oracle"]
    kwargs = {"n_train": 3, "n_test": 2, "models": models, "out": tmp_path, "workers": 1}
    rows = seeds.run_seeds("P1-box", "ideal", [0, 1], **kwargs)
    assert set(rows) == {"Stationary", "oracle"} and set(rows["oracle"]) == {0, 1}
    # at most 1 with the peak range; exactly 1 where the box only moves away from its start
    assert 1.0 - 1e-4 < rows["Stationary"][0].norm <= 1.0 + 1e-12
    assert rows["oracle"][0].n_pushes == 2 and rows["oracle"][0].n_train == 3
    folder = tmp_path / "P1-box_ideal_3x2"
    table = (folder / "table.md").read_text()
    norms = np.array([rows["oracle"][s].norm for s in (0, 1)])
    se = norms.std(ddof=1) / np.sqrt(2)
    assert f"| oracle | {norms[0]:.3f} | {norms[1]:.3f} | {norms.mean():.3f} ± {se:.3f} |" in table
    # each seed's results are a store of the runner's own files
    assert len(list((folder / "seed1" / "scores").glob("P1-box__oracle__*.json"))) == 1

    def no_recompute(*args, **kwargs):
        raise AssertionError("a finished score was recomputed")

    monkeypatch.setattr(runner, "fit_and_predict", no_recompute)
    assert seeds.run_seeds("P1-box", "ideal", [0, 1], **kwargs) == rows


def test_the_ideal_world_keeps_the_engine_and_changes_the_key():
    realistic = seeds.seeds_block("P1-box", "realistic")
    ideal = seeds.seeds_block("P1-box", "ideal")
    assert realistic.world == "realistic" and ideal.world == "ideal"
    assert ideal.train_kwargs["reality"] == ideal.test_kwargs["reality"] == "ideal"
    preset = seeds.Preset(3, 2, ("PyBullet",), reuse_selection=False, ideal_engine=True)
    assert preset.models_of(ideal) == ("PyBullet",)
    keys = {grid.cell_key(b, preset, 0, "PyBullet")[0] for b in (realistic, ideal)}
    assert len(keys) == 2
    # each job chooses on its own training pushes: no other block's fold 0 is needed
    assert grid.cell_key(ideal, preset, 0, "PyBullet")[1]["selection"] == "own"
    assert seeds.default_sizes("P1-polyflap") == (700, 90)
    assert seeds.default_sizes("P3") == (400, 50)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (("P9", "ideal", [0]), r"unknown experiment 'P9'; valid: \['P1-polyflap'"),
        (("P1-box", "virtual", [0]), r"unknown reality 'virtual'; valid: \['realistic', 'ideal'\]"),
        (("P1-box", "ideal", []), "give at least one seed"),
    ],
)
def test_bad_arguments_are_refused_before_any_push(tmp_path, call, message):
    with pytest.raises(ValueError, match=message):
        seeds.run_seeds(*call, out=tmp_path)
    with pytest.raises(ValueError, match=r"unknown predictors \['Bogus'\]"):
        seeds.run_seeds("P1-box", "ideal", [0], models=["Bogus"], out=tmp_path)
    assert not any(tmp_path.iterdir())


def test_transfer_experiment_trains_on_one_kind_and_tests_on_another(tmp_path):
    rows = seeds.run_seeds(
        "P3",
        "ideal",
        [0],
        n_train=2,
        n_test=2,
        models=["Stationary", "oracle"],
        out=tmp_path,
        workers=1,
    )
    folder = tmp_path / "P3_ideal_2x2"
    data = folder / "seed0" / "data"
    train, test = PushDataset.load(data / "P3_train.h5"), PushDataset.load(data / "P3_test.h5")
    assert train.obj.name == "polyflap" and test.obj.name == "box"
    assert rows["Stationary"][0].experiment == "P3"
    assert 1.0 - 1e-4 < rows["Stationary"][0].norm <= 1.0 + 1e-12  # scored on the box
    assert "P3.A shape transfer" in (folder / "table.md").read_text()


def test_the_command_prints_the_table(tmp_path, capsys):
    args = ["seeds", "--experiment", "P1-box", "--reality", "ideal", "--seeds", "0"]
    args += ["--train", "3", "--test", "1", "--models", "Stationary", "--out", str(tmp_path)]
    assert main([*args, "--workers", "1"]) == 0
    assert "| Stationary | 1.000 |" in capsys.readouterr().out
