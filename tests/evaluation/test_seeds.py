"""P1 over several collection seeds: the table, the cache, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation import seeds


def test_tiny_run_writes_the_table_and_reuses_finished_scores(tmp_path, monkeypatch):
    rows = seeds.run_seeds(
        "box", "ideal", [0, 1], n_train=3, n_test=2, models=["Stationary", "oracle"], out=tmp_path
    )
    assert set(rows) == {"Stationary", "oracle"} and set(rows["oracle"]) == {0, 1}
    assert rows["Stationary"][0].norm == pytest.approx(1.0, abs=1e-12)  # ideal: exactly 1
    table = (tmp_path / "box_ideal_3x2" / "table.md").read_text()
    norms = np.array([rows["oracle"][s].norm for s in (0, 1)])
    se = norms.std(ddof=1) / np.sqrt(2)
    assert f"| oracle | {norms[0]:.3f} | {norms[1]:.3f} | {norms.mean():.3f} ± {se:.3f} |" in table

    def no_recompute(*args, **kwargs):
        raise AssertionError("a finished score was recomputed")

    monkeypatch.setattr(seeds, "_score", no_recompute)
    again = seeds.run_seeds(
        "box", "ideal", [0, 1], n_train=3, n_test=2, models=["Stationary", "oracle"], out=tmp_path
    )
    assert again == rows


def test_unknown_object_lists_the_valid_ones(tmp_path):
    with pytest.raises(ValueError, match="unknown object 'teapot'; valid: "):
        seeds.run_seeds("teapot", "ideal", [0], out=tmp_path)


def test_a_changed_default_hyperparameter_changes_the_key(monkeypatch):
    import forward_models

    assert "workers" not in seeds._params("PyBullet") and seeds._params("oracle") == {}
    before = seeds._params("KDEF-Gq")
    real = forward_models.registry.resolved_params
    monkeypatch.setattr(
        forward_models.registry,
        "resolved_params",
        lambda name, **kw: {**real(name), "n_kernels": 7},
    )
    after = seeds._params("KDEF-Gq")
    assert before["n_kernels"] == 24 and after["n_kernels"] == 7


def test_transfer_experiment_trains_on_one_kind_and_tests_on_another(tmp_path):
    rows = seeds.run_transfer_seeds(
        "P3", "ideal", [0], n_train=2, n_test=2, models=["Stationary", "oracle"], out=tmp_path
    )
    folder = tmp_path / "P3_ideal_2x2"
    from push_envs.data import PushDataset

    train = PushDataset.load(folder / "seed0" / "train.h5")
    test = PushDataset.load(folder / "seed0" / "test.h5")
    assert train.obj.name == "polyflap" and test.obj.name == "box"
    assert rows["Stationary"][0].experiment == "P3"
    assert rows["Stationary"][0].norm == pytest.approx(1.0, abs=1e-12)  # scored on the box
    assert "P3.A shape transfer" in (folder / "table.md").read_text()
    with pytest.raises(ValueError, match="unknown experiment 'P9'; valid: "):
        seeds.run_transfer_seeds("P9", "ideal", [0], out=tmp_path)
