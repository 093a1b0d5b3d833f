"""The experiment runner (evaluation.experiments) on its tiny preset."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import forward_models
from evaluation import experiments
from evaluation.__main__ import main


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    lines: list[str] = []
    rows = experiments.run("tiny", experiments=("P1", "P2"), out=out, log=lines.append)
    return out / "tiny", rows, lines


def test_table_plots_and_pictures_are_written(tiny_run):
    root, rows, lines = tiny_run
    assert {(r["experiment"], r["model"]) for r in rows} == {
        (e, m) for e in ("P1", "P2") for m in ("Stationary", "KDEF-Gq", "oracle")
    }
    for r in rows:
        assert np.isfinite(r["norm"]) and r["n_pushes"] == 2
    # Stationary against its own start is 1 by construction (up to the settling)
    assert all(abs(r["norm"] - 1.0) < 0.1 for r in rows if r["model"] == "Stationary")
    with open(root / "table.csv") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == len(rows)
    assert float(table[0]["norm"]) == pytest.approx(rows[0]["norm"])
    assert (root / "table.md").read_text().count("\n") == len(rows) + 2
    for name in ("P1.png", "P2.png", "P1_pictures.png", "P2_pictures.png"):
        assert (root / name).stat().st_size > 1000
    assert any("results in" in line for line in lines)


def test_a_rerun_reuses_every_result(tiny_run, monkeypatch):
    root, rows, _ = tiny_run
    before = {p.name: p.read_text() for p in (root / "scores").glob("*.json")}

    def refuse(*args, **kwargs):
        raise AssertionError("a finished result was computed again")

    monkeypatch.setattr(forward_models, "make", refuse)
    again = experiments.run("tiny", experiments=("P1", "P2"), out=root.parent, log=lambda _: None)
    assert [r["norm"] for r in again] == [r["norm"] for r in rows]
    assert before == {p.name: p.read_text() for p in (root / "scores").glob("*.json")}
    assert json.loads(before["P1__KDEF-Gq.json"])["model"] == "KDEF-Gq"


def test_bad_names_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown preset"):
        experiments.run("huge", out=tmp_path)
    with pytest.raises(ValueError, match="unknown experiments"):
        experiments.run("tiny", experiments=("P4",), out=tmp_path)
    with pytest.raises(SystemExit):
        main(["run", "--preset", "huge"])


def test_variant_labels_build_their_predictor():
    preset = experiments.PRESETS["quick"]
    assert "KDEF-GAq-mean" in preset.models
    model = experiments._model("KDEF-GAq-mean", preset, workers=1)
    assert model.name == "KDEF-GAq" and model.point_estimate == "mean"
    assert experiments._model("KDEF-GAq", preset, workers=1).point_estimate == "mode"


def test_several_training_objects_pool_or_run_modular(tmp_path):
    exp = experiments.EXPERIMENTS["P3B"]
    preset = experiments.PRESETS["tiny"]
    train, test = experiments._datasets(exp, preset, tmp_path, seed=0, workers=1)
    assert sorted(o.name for o in train.objects) == ["box", "cylinder"]
    assert len(train) == 6 and len(test) == 2 and test.obj.name == "double_cylinder"
    single = experiments._model("KDEF-Gq", preset, workers=1, n_objects=2)
    assert isinstance(single, forward_models.ModularPredictor) and single.base == "KDEF-Gq"
    pooled = experiments._model("KDEF-GAq", preset, workers=1, n_objects=2)
    assert pooled.name == "KDEF-GAq"  # its contact experts pool every object
    pose0 = np.stack([e.object_poses[0] for e in test])
    pred = single.fit(train).predict_rollout(pose0, test.stack("finger_poses"), obj=test.obj)
    assert pred.shape == test.stack("object_poses").shape and np.isfinite(pred).all()


def test_p3b_runs_end_to_end_with_a_modular_engine(tmp_path):
    names = forward_models.TunedPyBullet().get_params()
    grid = {k: (0.5,) for k in names if k.endswith("_grid")}  # one combination
    preset = experiments.Preset(4, 1, ("Stationary", "PyBullet"), physics_grid=grid)
    rows = experiments.run(
        preset, experiments=("P3B",), out=tmp_path, workers=1, pictures=False, log=lambda _: None
    )
    assert [r["model"] for r in rows] == ["Stationary", "PyBullet", "oracle"]
    record = json.loads((tmp_path / "custom" / "scores" / "P3B__PyBullet.json").read_text())
    assert set(record) >= {"box", "cylinder"}  # one tuned engine per training object
    assert record["box"]["friction"] == 0.5 and np.isfinite(rows[1]["norm"])
