"""The grid's pieces one at a time: presets, folds, result keys, predictors, selection."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import forward_models
from evaluation import blocks, data, grid, jobs, presets


def test_keys_cover_what_produces_a_result():
    exp, other = blocks.EXPERIMENTS["P1-box"], blocks.EXPERIMENTS["P2"]
    quick = presets.PRESETS["quick"]
    key = grid.cell_key(exp, quick, 0, "PyBullet")[0]
    assert key == grid.cell_key(exp, quick, 0, "PyBullet")[0] and len(key) == 12
    changed = [
        grid.cell_key(other, quick, 0, "PyBullet")[0],
        grid.cell_key(exp, quick, 1, "PyBullet")[0],
        grid.cell_key(exp, presets.PRESETS["paper"], 0, "PyBullet")[0],
        grid.cell_key(exp, quick, 0, "KDEF-GAq")[0],
        grid.cell_key(exp, quick, 0, "KDEF-GAq-mean")[0],
        grid.cell_key(exp, quick, 0, "oracle")[0],
    ]
    assert len({key, *changed}) == 7
    one = {**quick.model_params["PyBullet"], "friction_grid": (0.25,)}
    retuned = dataclasses.replace(quick, model_params={**quick.model_params, "PyBullet": one})
    assert grid.cell_key(exp, retuned, 0, "PyBullet")[0] != key
    # a predictor's key ignores the settings of the others
    assert grid.cell_key(exp, retuned, 0, "KDEF-GAq")[0] == changed[3]


def test_a_changed_default_changes_the_key(monkeypatch):
    import forward_models

    exp, quick = blocks.EXPERIMENTS["P1-box"], presets.PRESETS["quick"]
    key = grid.cell_key(exp, quick, 0, "KDEF-GAq")[0]
    real = forward_models.registry.resolved_params
    monkeypatch.setattr(
        forward_models.registry,
        "resolved_params",
        lambda name, **kw: (
            {**real(name, **kw), "n_kernels": 7} if "KDE" in name else real(name, **kw)
        ),
    )
    assert grid.cell_key(exp, quick, 0, "KDEF-GAq")[0] != key
    assert "workers" not in grid.cell_key(exp, quick, 0, "PyBullet")[1]["predictor"]["params"]


def test_a_changed_library_object_changes_the_keys_of_its_blocks(monkeypatch):
    """Results of an object whose description changed are recomputed, the others kept."""
    from push_envs import objects

    quick = presets.PRESETS["quick"]
    p2, box = blocks.EXPERIMENTS["P2"], blocks.EXPERIMENTS["P1-box"]
    before = [grid.cell_key(exp, quick, 0, "KDEF-GAq")[0] for exp in (p2, box)]
    assert grid.cell_key(p2, quick, 0, "KDEF-GAq")[1]["objects"] == {
        "polyflap": objects.get("polyflap").digest()
    }
    heavier = dataclasses.replace(objects.get("polyflap"), part_densities=(400.0, 1000.0))
    assert heavier.digest() != objects.get("polyflap").digest()
    monkeypatch.setitem(objects._CACHE, "polyflap", heavier)
    after = [grid.cell_key(exp, quick, 0, "KDEF-GAq")[0] for exp in (p2, box)]
    assert after[0] != before[0] and after[1] == before[1]


def test_relabel_replaces_only_a_leading_predictor_name():
    names = ("KDEF-GAq", "KDEF-GAq")
    text = "KDEF-GAq: 12 predicted step(s) of this rollout ..."
    assert jobs.relabel(text, "KDEF-GAq-mean", names) == (
        "KDEF-GAq-mean: 12 predicted step(s) of this rollout ..."
    )
    assert jobs.relabel("overflow in KDEF-GAq: x", "v", names) == "overflow in KDEF-GAq: x"
    # an alias label: the model's own name is "LWPR-G"
    assert jobs.relabel("LWPR-G: 2 of 9", "LWPR-Ge", ("LWPR-Ge", "LWPR-G")) == ("LWPR-Ge: 2 of 9")


def test_presets_give_each_predictor_its_settings():
    quick = presets.PRESETS["quick"]
    # the values of the issue figures: changing them changes the figures
    physics = {
        "restitution_grid": (0.125, 0.25),
        "friction_grid": (0.25, 0.5),
        "finger_friction_grid": (0.25, 0.5),
        "max_tuning_pushes": 10,
    }
    engine = grid.build_predictor("PyBullet", quick, workers=3)
    assert {k: engine.get_params()[k] for k in physics} == physics
    assert engine.workers == 3  # the runner's processes: it takes a workers parameter
    assert grid.build_predictor("LWPR-G", quick, workers=3).epochs == 2
    paper = presets.PRESETS["paper"]
    assert grid.build_predictor("LWPR-G", paper, workers=1).epochs == 5
    assert grid.build_predictor("PyBullet", paper, workers=1).get_params()["friction_grid"] is None
    modular = grid.build_predictor("PyBullet", quick, workers=1, n_objects=2)
    assert isinstance(modular, forward_models.ModularPredictor)
    assert modular.base_params == {**physics, "workers": 1}
    # no workers for a predictor without that parameter (make refuses unknown ones)
    assert "workers" not in grid.build_predictor("KDEF-GAq", quick, workers=3).get_params()


def test_variant_labels_build_their_predictor(monkeypatch):
    quick = presets.PRESETS["quick"]
    preset = dataclasses.replace(quick, models=(*quick.models, "KDEF-GAq-mean"))
    model = grid.build_predictor("KDEF-GAq-mean", preset, workers=1)
    assert model.name == "KDEF-GAq" and model.point_estimate == "mean"
    assert grid.build_predictor("KDEF-GAq", preset, workers=1).point_estimate == "mode"
    # a variant's own parameters win over the preset's, its own workers over the runner's
    monkeypatch.setitem(presets.VARIANTS, "PyBullet-1", ("PyBullet", {"workers": 1}))
    monkeypatch.setitem(presets.VARIANTS, "PyBullet-few", ("PyBullet", {"max_tuning_pushes": 2}))
    assert grid.build_predictor("PyBullet-1", preset, workers=2).workers == 1
    few = grid.build_predictor("PyBullet-few", preset, workers=2)
    assert few.max_tuning_pushes == 2 and few.friction_grid == (0.25, 0.5)


def test_several_training_objects_pool_or_run_modular(tmp_path):
    exp = blocks.EXPERIMENTS["P3B"]
    preset = presets.PRESETS["tiny"]
    train, test = data.block_datasets(exp, preset, tmp_path, seed=0, workers=1)
    assert sorted(o.name for o in train.objects) == ["box", "cylinder"]
    assert len(train) == 6 and len(test) == 2 and test.obj.name == "double_cylinder"
    single = grid.build_predictor("KDEF-Gq", preset, workers=1, n_objects=2)
    assert isinstance(single, forward_models.ModularPredictor) and single.base == "KDEF-Gq"
    pooled = grid.build_predictor("KDEF-GAq", preset, workers=1, n_objects=2)
    assert pooled.name == "KDEF-GAq"  # its contact experts pool every object
    pose0 = np.stack([e.object_poses[0] for e in test])
    with pytest.warns(forward_models.KeptStillWarning):  # six pushes leave steps uncovered
        pred = single.fit(train).predict_rollout(pose0, test.stack("finger_poses"), obj=test.obj)
    assert pred.shape == test.stack("object_poses").shape and np.isfinite(pred).all()


def test_groups_expand_to_their_blocks():
    assert blocks.expand_experiments(["P1"]) == ("P1-polyflap", "P1-box", "P1-cylinder")
    assert blocks.expand_experiments(["P2", "P1-box", "P2"]) == ("P2", "P1-box")
    assert blocks.expand_experiments(["P1U"]) == ("P1U-upright", "P1U-side")
    every = blocks.expand_experiments(blocks.EXPERIMENTS)
    assert every == tuple(blocks.EXPERIMENTS)
    for group, names in blocks.GROUPS.items():
        assert all(blocks.EXPERIMENTS[b].group == group for b in names)
    assert blocks.GROUPS["P2"] == ("P2", "P2-ideal")
    with pytest.raises(ValueError, match=r"unknown experiments \['P4'\]; valid: .*P1-box"):
        blocks.expand_experiments(["P4"])
    for name, exp in blocks.EXPERIMENTS.items():
        assert exp.world == ("ideal" if name.endswith("-ideal") else "realistic")


def test_folds_test_every_pushed_once_and_hold_out_the_test_size():
    exp = blocks.EXPERIMENTS["P1-box"]
    paper = presets.PRESETS["paper"]
    assert presets.pool_size(paper, exp) == 500  # 400 training + 50 hold-out + 50 test
    tested = []
    for k in range(10):
        train, test = presets.fold_indices(paper, exp, k)
        assert len(test) == 50 and len(train) == 450 and not set(train) & set(test)
        tested += test
    assert sorted(tested) == list(range(500))
    # KDE-family selection holds out the size of the test set from each fold's 450
    model = grid.build_predictor("KDEF-GAq", paper, workers=1, exp=exp)
    assert model.select_fraction * 450 == pytest.approx(50)
    # without folds: the preset's default fraction
    assert grid.build_predictor("KDEF-GAq", paper, workers=1).select_fraction == 0.2
    polyflap = blocks.EXPERIMENTS["P1-polyflap"]
    assert presets.pool_size(paper, polyflap) == 880
    assert paper.size(blocks.EXPERIMENTS["P1C-box"]) == (400, 50)  # its data block's


def test_ideal_blocks_leave_the_engine_out():
    quick = presets.PRESETS["quick"]
    assert "PyBullet" in quick.models_of(blocks.EXPERIMENTS["P2"])
    assert "PyBullet" not in quick.models_of(blocks.EXPERIMENTS["P2-ideal"])
    # and so are the predictors built on it, there the world
    assert "Hybrid-GA" in quick.models_of(blocks.EXPERIMENTS["P2"])
    assert "Hybrid-GA" not in quick.models_of(blocks.EXPERIMENTS["P2-ideal"])
    assert quick.models_of(blocks.EXPERIMENTS["P1U-side"]) == (
        "Stationary",
        "KDEF-GAq",
        "PyBullet",
        "Hybrid-GA",
        "PE-GA",
        "oracle",
    )


def test_paper_preset_has_every_table3_predictor_in_p1():
    paper = presets.PRESETS["paper"]
    p1 = paper.models_of(blocks.EXPERIMENTS["P1-box"])
    table3 = [n for n in forward_models.available() if n not in ("Modular", "Stationary")]
    assert sorted(set(p1) - {"Stationary"}) == sorted(table3)
    assert paper.size(blocks.EXPERIMENTS["P1-cylinder"]) == (200, 25)
    assert paper.size(blocks.EXPERIMENTS["P3-ideal"]) == (900, 200)
    assert paper.folds == 10


def test_a_choice_reused_is_the_fit_that_chose_it(tmp_path):
    """Fitting with the chosen value gives the model that chose it: reuse changes nothing."""
    exp, preset = blocks.EXPERIMENTS["P1-box"], presets.Preset(8, 3, ("KDEF-GAq",))
    train, test = data.block_datasets(exp, preset, tmp_path, seed=0, workers=1)
    chooser = forward_models.make("KDEF-GAq").fit(train)
    chosen = chooser.selected_params_
    assert set(chosen) == {"bandwidth_scale"}
    fixed = forward_models.make("KDEF-GAq", **chosen).fit(train)
    pose0 = np.stack([e.object_poses[0] for e in test])
    finger = test.stack("finger_poses")
    with pytest.warns(forward_models.KeptStillWarning):  # eight pushes leave steps uncovered
        chosen_rollouts = chooser.predict_rollout(pose0, finger, random_state=0)
        fixed_rollouts = fixed.predict_rollout(pose0, finger, random_state=0)
    np.testing.assert_array_equal(chosen_rollouts, fixed_rollouts)


def test_what_each_predictor_chooses():
    choose = jobs.selects_hyperparameters
    assert choose("KDEF-GAq", {}) and choose("KDE-Ge", {})
    assert not choose("KDEF-GAq", {"bandwidth_scale": 0.5})
    assert not choose("LWPR-G", {}) and choose("LWPR-G", {"init_D": "select"})
    assert choose("PyBullet", {}) and not choose("Stationary", {}) and not choose("oracle", {})
    one = {k: (0.5,) for k in ("restitution_grid", "friction_grid", "finger_friction_grid")}
    assert not choose("PyBullet", one)


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 60), st.integers(1, 20), st.integers(2, 10))
def test_folds_partition_any_pool(n_train, n_test, folds):
    exp = blocks.EXPERIMENTS["P1-box"]
    preset = presets.Preset(n_train, n_test, ("Stationary",), folds=folds)
    n_pool = presets.pool_size(preset, exp)
    assert n_pool == n_train + 2 * n_test
    tested: list[int] = []
    for k in range(folds):
        train, test = presets.fold_indices(preset, exp, k)
        assert not set(train) & set(test) and sorted(train + test) == list(range(n_pool))
        tested += test
    assert sorted(tested) == list(range(n_pool))  # each push tested once
    one = presets.Preset(n_train, n_test, ("Stationary",), folds=1)
    train, test = presets.fold_indices(one, exp, 0)
    assert train == list(range(n_train)) and test == list(range(n_train, n_train + n_test))


def test_models_chooses_the_presets_labels_and_any_other_known_one():
    quick = presets.PRESETS["quick"]
    only = presets.only_models(quick, ["KDEF-GAq", "KDEF-GAq-mean", "oracle"])
    # the preset's own keep their order and blocks; a variant runs where the default list does
    assert only.models == ("KDEF-GAq", "oracle", "KDEF-GAq-mean")
    assert only.models_of(blocks.EXPERIMENTS["P1U-side"]) == ("KDEF-GAq", "oracle")
    assert grid.build_predictor("KDEF-GAq-mean", only, 1).point_estimate == "mean"
    with pytest.raises(ValueError, match=r"unknown predictors \['Bogus'\]; valid: .*KDEF-GAq-mean"):
        presets.only_models(quick, ["Bogus"])


def test_the_blocks_push_the_polyflap_on_the_papers_sides() -> None:
    p1, p2, p3 = (blocks.EXPERIMENTS[n] for n in ("P1-polyflap", "P2", "P3"))
    assert p1.train_kwargs["push_side"] == p1.test_kwargs["push_side"] == "forward"
    assert p2.train_kwargs["push_side"] == "forward"
    assert p2.test_kwargs["push_side"] == "backward"
    assert p3.train_kwargs["push_side"] == "forward" and "push_side" not in p3.test_kwargs
    for name in ("P2-ideal", "P3-ideal"):
        assert blocks.EXPERIMENTS[name].train_kwargs["push_side"] == "forward"
    assert "forward pushes" in p1.title and "forward -> backward" in p2.title
    assert "forward pushes" in p3.title
