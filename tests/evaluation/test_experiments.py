"""The experiment runner (evaluation.experiments) on its tiny preset and small custom ones."""

from __future__ import annotations

import csv
import dataclasses
import inspect
import json
import re

import numpy as np
import pytest

import forward_models
from evaluation import experiments, jobs
from evaluation.__main__ import main
from evaluation.results import ResultRow

# one training push more than the test pushes is enough for Stationary and the oracle
SMALL = experiments.Preset(3, 1, ("Stationary",))


def quiet(_: str) -> None:
    pass


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    lines: list[str] = []
    rows = experiments.run("tiny", experiments=("P1-box", "P2"), out=out, log=lines.append)
    return out / "tiny", rows, lines


def test_table_plots_and_pictures_are_written(tiny_run):
    root, rows, lines = tiny_run
    assert all(isinstance(r, ResultRow) for r in rows)
    assert [(r.experiment, r.model) for r in rows] == [
        (e, m) for e in ("P1-box", "P2") for m in ("Stationary", "KDEF-Gq", "oracle")
    ]
    for r in rows:
        assert np.isfinite(r.norm) and r.n_pushes == 2 and r.tuned_parameters is None
    # Stationary against its own start is 1 by construction (up to the settling)
    assert all(abs(r.norm - 1.0) < 0.1 for r in rows if r.model == "Stationary")
    with open(root / "table.csv") as fh:
        table = list(csv.DictReader(fh))
    # P2 reuses P1-polyflap's choice of bandwidth: that job ran too (one fold: its row)
    source = ("P1-polyflap", "KDEF-Gq")
    assert [(t["experiment"], t["model"]) for t in table] == [
        source,
        *[(r.experiment, r.model) for r in rows],
    ]
    assert float(table[1]["norm"]) == rows[0].norm  # full precision
    assert (root / "table.md").read_text().count("\n") == len(rows) + 1 + 2
    for name in ("P1-box.png", "P2.png", "P1-box_pictures.png", "P2_pictures.png"):
        assert (root / name).stat().st_size > 1000
    report = (root / "REPORT.md").read_text()
    assert "H1" in report and "H2" in report and "H3" in report
    assert "—, not run" in report  # P3 and P3B were not run: their cells are marked
    assert any("results in" in line for line in lines)
    assert (root / "seed0" / "data" / "P1-box_pool.h5").exists()


def test_a_rerun_reuses_every_result(tiny_run, monkeypatch):
    root, rows, _ = tiny_run
    before = {p.name: p.read_text() for p in (root / "scores").glob("*.json")}
    assert len(before) == len(rows) + 1  # and P2's selection source, P1-polyflap KDEF-Gq

    def refuse(*args, **kwargs):
        raise AssertionError("a finished result was computed again")

    monkeypatch.setattr(forward_models, "make", refuse)
    again = experiments.run(
        "tiny", experiments=("P1-box", "P2"), out=root.parent, workers=1, log=quiet
    )
    assert again == rows
    assert before == {p.name: p.read_text() for p in (root / "scores").glob("*.json")}
    (name,) = [n for n in before if n.startswith("P1-box__KDEF-Gq__")]
    record = json.loads(before[name])
    assert record["model"] == "KDEF-Gq" and name == f"P1-box__KDEF-Gq__{record['key']}.json"
    predictor = record["produced_by"]["predictor"]
    assert predictor["name"] == "KDEF-Gq"  # with every hyperparameter, defaults too
    assert predictor["params"]["info"] == "G" and predictor["params"]["n_kernels"] == 24


def test_running_one_experiment_keeps_the_others_in_the_table(tiny_run, monkeypatch):
    root, rows, _ = tiny_run
    monkeypatch.setattr(forward_models, "make", lambda *a, **k: pytest.fail("recomputed"))
    p1 = experiments.run(
        "tiny", experiments=("P1-box",), out=root.parent, workers=1, pictures=False, log=quiet
    )
    assert {r.experiment for r in p1} == {"P1-box"}
    with open(root / "table.csv") as fh:
        table = [(row["experiment"], row["model"]) for row in csv.DictReader(fh)]
    # P2's stored rows stay, and the P1-polyflap row P2's selection made
    assert table == [("P1-polyflap", "KDEF-Gq"), *[(r.experiment, r.model) for r in rows]]


def test_a_different_custom_preset_or_seed_computes_its_own(tmp_path):
    first = experiments.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    bigger = experiments.Preset(3, 2, ("Stationary",))
    second = experiments.run(
        bigger, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet
    )
    assert [r.n_pushes for r in first] == [1, 1] and [r.n_pushes for r in second] == [2, 2]
    scores = tmp_path / "custom" / "scores"
    assert len(list(scores.glob("P1-box__Stationary__*.json"))) == 2
    # the first preset's results are still there, under their own key
    again = experiments.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    assert again == first
    # another seed: its own pushes in its own data folder, its own scores
    other = experiments.run(
        SMALL, experiments=("P1-box",), out=tmp_path, seed=1, pictures=False, log=quiet
    )
    for seed in (0, 1):
        assert (tmp_path / "custom" / f"seed{seed}" / "data" / "P1-box_pool.h5").exists()
    assert len(list(scores.glob("P1-box__Stationary__*.json"))) == 3
    assert other[0].norm != first[0].norm


def test_keys_cover_what_produces_a_result():
    exp, other = experiments.EXPERIMENTS["P1-box"], experiments.EXPERIMENTS["P2"]
    quick = experiments.PRESETS["quick"]
    key = experiments._key(exp, quick, 0, "PyBullet")[0]
    assert key == experiments._key(exp, quick, 0, "PyBullet")[0] and len(key) == 12
    changed = [
        experiments._key(other, quick, 0, "PyBullet")[0],
        experiments._key(exp, quick, 1, "PyBullet")[0],
        experiments._key(exp, experiments.PRESETS["paper"], 0, "PyBullet")[0],
        experiments._key(exp, quick, 0, "KDEF-GAq")[0],
        experiments._key(exp, quick, 0, "KDEF-GAq-mean")[0],
        experiments._key(exp, quick, 0, "oracle")[0],
    ]
    assert len({key, *changed}) == 7
    grid = {**quick.model_params["PyBullet"], "friction_grid": (0.25,)}
    retuned = dataclasses.replace(quick, model_params={**quick.model_params, "PyBullet": grid})
    assert experiments._key(exp, retuned, 0, "PyBullet")[0] != key
    # a predictor's key ignores the settings of the others
    assert experiments._key(exp, retuned, 0, "KDEF-GAq")[0] == changed[3]


def test_a_changed_default_changes_the_key(monkeypatch):
    import forward_models

    exp, quick = experiments.EXPERIMENTS["P1-box"], experiments.PRESETS["quick"]
    key = experiments._key(exp, quick, 0, "KDEF-GAq")[0]
    real = forward_models.registry.resolved_params
    monkeypatch.setattr(
        forward_models.registry,
        "resolved_params",
        lambda name, **kw: (
            {**real(name, **kw), "n_kernels": 7} if "KDE" in name else real(name, **kw)
        ),
    )
    assert experiments._key(exp, quick, 0, "KDEF-GAq")[0] != key
    assert "workers" not in experiments._key(exp, quick, 0, "PyBullet")[1]["predictor"]["params"]


def test_an_unreadable_score_file_is_named(tmp_path):
    experiments.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    (path,) = (tmp_path / "custom" / "scores").glob("P1-box__Stationary__*.json")
    for text in ("{not json", json.dumps({"model": "Stationary"})):
        path.write_text(text)
        with pytest.raises(ValueError, match=r"P1-box__Stationary__.*delete it to recompute"):
            experiments.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    path.unlink()
    rows = experiments.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    assert rows[0].model == "Stationary" and path.exists()


@pytest.fixture
def terrains(monkeypatch):
    """The terrain of every metric call the runner makes (in this process)."""
    seen: list[str] = []
    metric = experiments.normalised_error

    def spy(*args, **kwargs):
        seen.append(kwargs["terrain"])
        return metric(*args, **kwargs)

    monkeypatch.setattr(experiments, "normalised_error", spy)
    return seen


def test_warnings_name_the_row_and_the_metric_gets_the_terrain(tmp_path, monkeypatch, terrains):
    monkeypatch.setitem(experiments.VARIANTS, "Stationary-b", ("Stationary", {}))
    rollout = forward_models.Stationary._rollout

    def still(self, *args, **kwargs):
        poses, unsupported = rollout(self, *args, **kwargs)
        unsupported[0] += 3  # the base class warns "<paper name>: 3 predicted step(s) ..."
        return poses, unsupported

    monkeypatch.setattr(forward_models.Stationary, "_rollout", still)
    preset = experiments.Preset(3, 1, ("Stationary", "Stationary-b"))
    rows = experiments.run(
        preset, experiments=("P1-box",), out=tmp_path, workers=1, pictures=False, log=quiet
    )  # one worker: the jobs run in this process, where the spies are
    assert [r.model for r in rows] == ["Stationary", "Stationary-b", "oracle"]
    assert rows[0].warnings[0].startswith("Stationary: 3 predicted step(s)")
    assert rows[1].warnings == ("Stationary-b" + rows[0].warnings[0][len("Stationary") :],)
    assert terrains == ["flat"] * 3


def test_relabel_replaces_only_a_leading_predictor_name():
    names = ("KDEF-GAq", "KDEF-GAq")
    text = "KDEF-GAq: 12 predicted step(s) of this rollout ..."
    assert jobs.relabel(text, "KDEF-GAq-mean", names) == (
        "KDEF-GAq-mean: 12 predicted step(s) of this rollout ..."
    )
    assert jobs.relabel("overflow in KDEF-GAq: x", "v", names) == "overflow in KDEF-GAq: x"
    # an alias label: the model's own name is "LWPR-G"
    assert jobs.relabel("LWPR-G: 2 of 9", "LWPR-Ge", ("LWPR-Ge", "LWPR-G")) == ("LWPR-Ge: 2 of 9")


def test_one_default_experiment_list_and_cli_help(monkeypatch, capsys):
    assert experiments.DEFAULT_EXPERIMENTS == tuple(experiments.EXPERIMENTS)
    default = inspect.signature(experiments.run).parameters["experiments"].default
    assert default is experiments.DEFAULT_EXPERIMENTS
    calls = []
    monkeypatch.setattr(experiments, "run", lambda *a, **k: calls.append((a, k)))
    assert main(["run"]) == 0
    assert calls[0][0] == ("quick",)
    assert calls[0][1]["experiments"] == experiments.DEFAULT_EXPERIMENTS
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # as wrapped at any width
    for word in ("--preset", "tiny", "--seed", "seed<k>", "--workers", "processes"):
        assert word in text
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "experiments P1 P1U P2 P3 P3B P1C" in " ".join(capsys.readouterr().out.split())


def test_bad_names_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown preset"):
        experiments.run("huge", out=tmp_path)
    with pytest.raises(ValueError, match="unknown experiments"):
        experiments.run("tiny", experiments=("P4",), out=tmp_path)
    with pytest.raises(SystemExit):
        main(["run", "--preset", "huge"])
    typo = experiments.Preset(3, 1, ("Stationary",), model_params={"Pybullet": {}})
    with pytest.raises(ValueError, match=r"model_params for unknown predictors \['Pybullet'\]"):
        experiments.run(typo, out=tmp_path)
    with pytest.raises(ValueError, match="'oracle'"):
        experiments.run(experiments.Preset(3, 1, ("oracle",)), out=tmp_path)


def test_presets_give_each_predictor_its_settings():
    quick = experiments.PRESETS["quick"]
    # the values of the issue figures: changing them changes the figures
    physics = {
        "restitution_grid": (0.125, 0.25),
        "friction_grid": (0.25, 0.5),
        "finger_friction_grid": (0.25, 0.5),
        "max_tuning_pushes": 10,
    }
    engine = experiments._model("PyBullet", quick, workers=3)
    assert {k: engine.get_params()[k] for k in physics} == physics
    assert engine.workers == 3  # the runner's processes: it takes a workers parameter
    assert experiments._model("LWPR-G", quick, workers=3).epochs == 2
    paper = experiments.PRESETS["paper"]
    assert experiments._model("LWPR-G", paper, workers=1).epochs == 5
    assert experiments._model("PyBullet", paper, workers=1).get_params()["friction_grid"] is None
    modular = experiments._model("PyBullet", quick, workers=1, n_objects=2)
    assert isinstance(modular, forward_models.ModularPredictor)
    assert modular.base_params == {**physics, "workers": 1}
    # no workers for a predictor without that parameter (make refuses unknown ones)
    assert "workers" not in experiments._model("KDEF-GAq", quick, workers=3).get_params()


def test_variant_labels_build_their_predictor(monkeypatch):
    quick = experiments.PRESETS["quick"]
    preset = dataclasses.replace(quick, models=(*quick.models, "KDEF-GAq-mean"))
    model = experiments._model("KDEF-GAq-mean", preset, workers=1)
    assert model.name == "KDEF-GAq" and model.point_estimate == "mean"
    assert experiments._model("KDEF-GAq", preset, workers=1).point_estimate == "mode"
    # a variant's own parameters win over the preset's, its own workers over the runner's
    monkeypatch.setitem(experiments.VARIANTS, "PyBullet-1", ("PyBullet", {"workers": 1}))
    monkeypatch.setitem(
        experiments.VARIANTS, "PyBullet-few", ("PyBullet", {"max_tuning_pushes": 2})
    )
    assert experiments._model("PyBullet-1", preset, workers=2).workers == 1
    few = experiments._model("PyBullet-few", preset, workers=2)
    assert few.max_tuning_pushes == 2 and few.friction_grid == (0.25, 0.5)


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
    preset = experiments.Preset(4, 1, ("Stationary", "PyBullet"), model_params={"PyBullet": grid})
    rows = experiments.run(
        preset, experiments=("P3B",), out=tmp_path, workers=1, pictures=False, log=quiet
    )
    assert [r.model for r in rows] == ["Stationary", "PyBullet", "oracle"]
    tuned = rows[1].tuned_parameters
    assert tuned is not None and set(tuned) == {"box", "cylinder"}  # one engine per object
    assert tuned["box"]["friction"] == 0.5 and np.isfinite(rows[1].norm)
    (path,) = (tmp_path / "custom" / "scores").glob("P3B__PyBullet__*.json")
    assert json.loads(path.read_text())["tuned_parameters"] == tuned


def test_a_failing_predictor_is_recorded_and_the_others_go_on(tmp_path, monkeypatch):
    preset = experiments.Preset(3, 1, ("KDEF-Gq", "Stationary"))

    def boom(self, dataset):
        raise ValueError("boom")

    lines: list[str] = []
    with monkeypatch.context() as patch:
        patch.setattr(forward_models.KDEF, "_fit", boom)
        rows = experiments.run(
            preset,
            experiments=("P1-box",),
            out=tmp_path,
            workers=1,
            pictures=False,
            log=lines.append,
        )  # one worker: the jobs run in this process, where the patch is
    assert [r.model for r in rows] == ["Stationary", "oracle"]
    root = tmp_path / "custom"
    (failed,) = [line for line in lines if "FAILED" in line]
    assert failed.startswith("  P1-box KDEF-Gq: FAILED while fitting (ValueError: boom)")
    assert "- P1-box KDEF-Gq: ValueError: boom" in (root / "table.md").read_text()
    (trace,) = (root / "scores").glob("P1-box__KDEF-Gq__*.failed.txt")
    assert "Traceback" in trace.read_text() and "boom" in trace.read_text()
    again = experiments.run(
        preset, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet
    )
    assert [r.model for r in again] == ["KDEF-Gq", "Stationary", "oracle"]  # retried
    assert "Failed" not in (root / "table.md").read_text() and not trace.exists()


def test_ctrl_c_ends_with_one_line_saying_the_run_resumes(monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiments, "run", interrupted)
    assert main(["run", "--out", "somewhere"]) == 130
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [
        "interrupted: finished results are saved in somewhere/; run the same command again "
        "to resume"
    ]


# ------------------------------------------------------------ blocks, folds and the grid
CV = experiments.Preset(
    6,
    2,
    ("Stationary", "KDEF-Gq"),
    folds=3,
    block_models={"P1C": ("KDEF-Gq",)},
    curve=(3,),
)


def test_groups_expand_to_their_blocks():
    assert experiments.expand_experiments(["P1"]) == ("P1-polyflap", "P1-box", "P1-cylinder")
    assert experiments.expand_experiments(["P2", "P1-box", "P2"]) == ("P2", "P1-box")
    assert experiments.expand_experiments(["P1U"]) == ("P1U-upright", "P1U-side")
    every = experiments.expand_experiments(experiments.EXPERIMENTS)
    assert every == tuple(experiments.EXPERIMENTS)
    for group, blocks in experiments.GROUPS.items():
        assert all(experiments.EXPERIMENTS[b].group == group for b in blocks)
    assert experiments.GROUPS["P2"] == ("P2", "P2-ideal")
    with pytest.raises(ValueError, match=r"unknown experiments \['P4'\]; valid: .*P1-box"):
        experiments.expand_experiments(["P4"])
    for name, exp in experiments.EXPERIMENTS.items():
        assert exp.world == ("ideal" if name.endswith("-ideal") else "realistic")


def test_folds_test_every_pushed_once_and_hold_out_the_test_size():
    exp = experiments.EXPERIMENTS["P1-box"]
    paper = experiments.PRESETS["paper"]
    assert experiments.pool_size(paper, exp) == 500  # 400 training + 50 hold-out + 50 test
    tested = []
    for k in range(10):
        train, test = experiments.fold_indices(paper, exp, k)
        assert len(test) == 50 and len(train) == 450 and not set(train) & set(test)
        tested += test
    assert sorted(tested) == list(range(500))
    # KDE-family selection holds out the size of the test set from each fold's 450
    model = experiments._model("KDEF-GAq", paper, workers=1, exp=exp)
    assert model.select_fraction * 450 == pytest.approx(50)
    # without folds: the preset's default fraction
    assert experiments._model("KDEF-GAq", paper, workers=1).select_fraction == 0.2
    polyflap = experiments.EXPERIMENTS["P1-polyflap"]
    assert experiments.pool_size(paper, polyflap) == 880
    assert paper.size(experiments.EXPERIMENTS["P1C-box"]) == (400, 50)  # its data block's


def test_ideal_blocks_leave_the_engine_out():
    quick = experiments.PRESETS["quick"]
    assert "PyBullet" in quick.models_of(experiments.EXPERIMENTS["P2"])
    assert "PyBullet" not in quick.models_of(experiments.EXPERIMENTS["P2-ideal"])
    assert quick.models_of(experiments.EXPERIMENTS["P1U-side"]) == (
        "Stationary",
        "KDEF-GAq",
        "PyBullet",
    )


def test_paper_preset_has_every_table3_predictor_in_p1():
    paper = experiments.PRESETS["paper"]
    p1 = paper.models_of(experiments.EXPERIMENTS["P1-box"])
    table3 = [n for n in forward_models.available() if n not in ("Modular", "Stationary")]
    assert sorted(set(p1) - {"Stationary"}) == sorted(table3)
    assert paper.size(experiments.EXPERIMENTS["P1-cylinder"]) == (200, 25)
    assert paper.size(experiments.EXPERIMENTS["P3-ideal"]) == (900, 200)
    assert paper.folds == 10


def _cv_run(tmp_path, workers=1, log=quiet, **kwargs):
    # one worker unless told: the jobs run in this process, where a test's spies are
    return experiments.run(
        CV,
        experiments=("P1-box", "P1C-box"),
        out=tmp_path,
        pictures=False,
        log=log,
        workers=workers,
        **kwargs,
    )


def _job_lines(lines):
    """The log's per-job lines, seconds left out, by job (a cell's last fold gives its row)."""
    jobs = [re.sub(r"\d+ s\b", "_ s", line) for line in lines if line.startswith("  ")]
    return {line.split(":")[0].strip(): line for line in jobs}


def test_cross_validation_scores_every_pool_push_once(tmp_path):
    rows = _cv_run(tmp_path)
    p1 = {r.model: r for r in rows if r.experiment == "P1-box"}
    assert set(p1) == {"Stationary", "KDEF-Gq", "oracle"}
    assert all(r.n_pushes == 10 for r in p1.values())  # 6 + 2 + 2: every push of the pool
    assert p1["KDEF-Gq"].n_train in (6, 7)  # the other folds
    # the merged row is the metric over the folds' rollouts put together
    scores = tmp_path / "custom" / "scores"
    (array,) = scores.glob("P1-box__KDEF-Gq__*.npy")
    pool = experiments._collect(
        experiments.EXPERIMENTS["P1-box"], CV, tmp_path / "custom" / "seed0" / "data", 0, 1
    ).test
    result = experiments.normalised_error(
        pool.stack("object_poses_true"),
        np.load(array),
        obj=pool.obj,
        finger_poses=pool.stack("finger_poses"),
        terrain="flat",
    )
    assert result.norm == pytest.approx(p1["KDEF-Gq"].norm)
    assert len(list((scores / "folds").glob("P1-box__KDEF-Gq__*.fold*.json"))) == 3
    # the convergence block: one row per size, fold 0's test pushes, not in the table
    curve = [r for r in rows if r.experiment == "P1C-box"]
    assert [(r.model, r.n_train) for r in curve] == [("KDEF-Gq", 3), ("KDEF-Gq", 6)]
    assert all(r.n_pushes == 4 for r in curve)
    table = (tmp_path / "custom" / "table.md").read_text()
    assert "P1C-box" not in table and "P1-box" in table


def test_a_killed_run_recomputes_nothing_that_finished(tmp_path, monkeypatch):
    real = experiments.fit_and_predict
    calls: list[str] = []

    def dies_on_the_fifth(spec, train, test):
        calls.append(spec.label)
        if len(calls) == 5:
            raise KeyboardInterrupt  # what Ctrl-C raises in the middle of a job
        return real(spec, train, test)

    monkeypatch.setattr(experiments, "fit_and_predict", dies_on_the_fifth)
    with pytest.raises(KeyboardInterrupt):
        _cv_run(tmp_path)
    folds = tmp_path / "custom" / "scores" / "folds"
    finished = sorted(p.name.split("__")[1] + p.suffixes[-2] for p in folds.glob("*.json"))
    # Stationary's three folds, then KDEF-Gq's first; the fifth job died
    assert finished == ["KDEF-Gq.fold0"] + [f"Stationary.fold{k}" for k in range(3)]
    rows_before = {p.name for p in (tmp_path / "custom" / "scores").glob("*.json")}
    assert any(n.startswith("P1-box__Stationary__") for n in rows_before)
    calls.clear()
    monkeypatch.setattr(
        experiments, "fit_and_predict", lambda *a: calls.append(a[0].label) or real(*a)
    )
    rows = _cv_run(tmp_path)
    # Stationary's cell and KDEF-Gq's first fold were on disk: not one of them again
    assert calls.count("Stationary") == 0
    assert calls.count("KDEF-Gq") == 2 + 2  # its two missing folds, two curve points
    assert calls.count("oracle") == 1
    assert rows == _cv_run(tmp_path)  # and a third run is all from disk


@pytest.mark.parametrize("executor", ["pool", "ray"])
def test_executors_give_identical_tables(tmp_path, executor):
    lines: dict[str, list[str]] = {"one": [], "two": []}
    sequential = _cv_run(tmp_path / "one", log=lines["one"].append)
    if executor == "pool":
        other = _cv_run(tmp_path / "two", workers=2, log=lines["two"].append)
    else:
        pytest.importorskip("ray")
        import ray

        try:
            other = _cv_run(tmp_path / "two", workers=2, executor="ray", log=lines["two"].append)
        finally:
            ray.shutdown()
    # every executor tells the runner what its jobs do: a fold's line has its phases
    one, two = _job_lines(lines["one"]), _job_lines(lines["two"])
    assert one.keys() == two.keys()
    for line in two.values():
        phases = "(simulating _ s)" if " oracle" in line else "(fitting _ s, predicting _ s)"
        assert f": done in _ s {phases}" in line, line
    # the cell's last job also gives the row (sequentially: fold 2, after 0 chose and 1)
    assert one["P1-box KDEF-Gq fold 2"].endswith(" over its 3 jobs (_ s)")
    assert "; E_norm " in one["P1-box KDEF-Gq fold 2"]

    def cells(rows):
        return [(r.experiment, r.model, r.n_train, r.norm, r.norm_se, r.avg_mm) for r in rows]

    assert cells(other) == cells(sequential)
    for name in ("P1-box__KDEF-Gq__*.npy", "P1C-box__KDEF-Gq__n3__*.npy"):
        (a,) = (tmp_path / "one" / "custom" / "scores").glob(name)
        (b,) = (tmp_path / "two" / "custom" / "scores").glob(name)
        np.testing.assert_array_equal(np.load(a), np.load(b))


def test_uneven_ground_block_scores_against_its_terrain(tmp_path, terrains):
    preset = experiments.Preset(3, 1, ("Stationary",))
    rows = experiments.run(
        preset, experiments=("P1U-side",), out=tmp_path, workers=1, pictures=False, log=quiet
    )
    assert [r.model for r in rows] == ["Stationary", "oracle"]
    assert terrains == ["uneven", "uneven"]
    (pushes,) = (tmp_path / "custom" / "seed0" / "data").glob("P1U-side_pool.h5")
    data = experiments.PushDataset.load(str(pushes))
    assert data.contexts[0].terrain == "uneven"


def test_unknown_executor_or_predictor_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"unknown executor 'slurm'; valid: \['local', 'ray'\]"):
        experiments.run("tiny", experiments=("P1-box",), out=tmp_path, executor="slurm")
    with pytest.raises(ValueError, match="--address is for the Ray executor"):
        experiments.run("tiny", experiments=("P1-box",), out=tmp_path, address="auto")
    with pytest.raises(ValueError, match=r"unknown predictors \['KDEF-GX'\] for this preset"):
        experiments.run("tiny", experiments=("P1-box",), out=tmp_path, models=["KDEF-GX"])
    typo = experiments.Preset(3, 1, ("Stationary", "KDEF-Gqq"))
    with pytest.raises(ValueError, match=r"unknown predictors \['KDEF-Gqq'\]; registered"):
        experiments.run(typo, out=tmp_path)
    with pytest.raises(ValueError, match=r"sizes for unknown experiments \['P9'\]"):
        experiments.run(
            experiments.Preset(3, 1, ("Stationary",), sizes={"P9": (1, 1)}), out=tmp_path
        )


# ---------------------------------------------------------- selection chosen once, reused
def _spy_specs(monkeypatch):
    real = experiments.fit_and_predict
    specs: list = []

    def spy(spec, train, test):
        specs.append(spec)
        return real(spec, train, test)

    monkeypatch.setattr(experiments, "fit_and_predict", spy)
    return specs


def test_fold_0_chooses_and_the_other_folds_and_blocks_reuse_it(tmp_path, monkeypatch):
    specs = _spy_specs(monkeypatch)
    preset = dataclasses.replace(CV, block_models={})
    experiments.run(
        preset,
        experiments=("P1-polyflap", "P2"),
        out=tmp_path,
        workers=1,
        pictures=False,
        log=quiet,
    )
    kdef = [s for s in specs if s.label == "KDEF-Gq"]
    assert len(kdef) == 3 + 1  # three P1 folds, then P2
    assert "bandwidth_scale" not in kdef[0].params  # fold 0 chooses ("select")
    (stored,) = (tmp_path / "custom" / "scores" / "selection").glob("P1-polyflap__KDEF-Gq__*")
    chosen = json.loads(stored.read_text())["selected"]["bandwidth_scale"]
    assert chosen in forward_models.kde.model.BANDWIDTH_CANDIDATES
    assert [s.params["bandwidth_scale"] for s in kdef[1:]] == [chosen] * 3
    # Stationary chooses nothing: every job as the preset has it
    assert all(s.params == {} for s in specs if s.label == "Stationary")
    exp, p1 = experiments.EXPERIMENTS["P2"], experiments.EXPERIMENTS["P1-polyflap"]
    how = experiments._key(exp, preset, 0, "KDEF-Gq")[1]["selection"]
    assert how == {"from": "P1-polyflap", "key": experiments._key(p1, preset, 0, "KDEF-Gq")[0]}
    assert experiments._key(p1, preset, 0, "KDEF-Gq")[1]["selection"] == "fold 0"
    assert experiments._key(p1, preset, 0, "Stationary")[1]["selection"] is None
    # a rerun reads the choice back and computes nothing
    specs.clear()
    experiments.run(preset, experiments=("P2",), out=tmp_path, workers=1, pictures=False, log=quiet)
    assert specs == []


def test_without_reuse_every_job_chooses_on_its_own(tmp_path, monkeypatch):
    specs = _spy_specs(monkeypatch)
    preset = dataclasses.replace(CV, block_models={}, reuse_selection=False)
    experiments.run(
        preset, experiments=("P1-box",), out=tmp_path, workers=1, pictures=False, log=quiet
    )
    kdef = [s for s in specs if s.label == "KDEF-Gq"]
    assert len(kdef) == 3 and all("bandwidth_scale" not in s.params for s in kdef)
    exp = experiments.EXPERIMENTS["P1-box"]
    assert experiments._key(exp, preset, 0, "KDEF-Gq")[1]["selection"] == "own"
    assert not (tmp_path / "custom" / "scores" / "selection").exists()


def test_a_choice_reused_is_the_fit_that_chose_it(tmp_path):
    """Fitting with the chosen value gives the model that chose it: reuse changes nothing."""
    exp, preset = experiments.EXPERIMENTS["P1-box"], experiments.Preset(8, 3, ("KDEF-GAq",))
    train, test = experiments._datasets(exp, preset, tmp_path, seed=0, workers=1)
    chooser = forward_models.make("KDEF-GAq").fit(train)
    chosen = jobs.selected_params(chooser)
    assert set(chosen) == {"bandwidth_scale"}
    fixed = forward_models.make("KDEF-GAq", **chosen).fit(train)
    pose0 = np.stack([e.object_poses[0] for e in test])
    finger = test.stack("finger_poses")
    np.testing.assert_array_equal(
        chooser.predict_rollout(pose0, finger, random_state=0),
        fixed.predict_rollout(pose0, finger, random_state=0),
    )


def test_what_each_predictor_chooses():
    assert jobs.selectable("KDEF-GAq", {}) and jobs.selectable("KDE-Ge", {})
    assert not jobs.selectable("KDEF-GAq", {"bandwidth_scale": 0.5})
    assert not jobs.selectable("LWPR-G", {}) and jobs.selectable("LWPR-G", {"init_D": "select"})
    assert jobs.selectable("PyBullet", {}) and not jobs.selectable("Stationary", {})
    one = {k: (0.5,) for k in ("restitution_grid", "friction_grid", "finger_friction_grid")}
    assert not jobs.selectable("PyBullet", one)
    engine = forward_models.TunedPyBullet()
    engine.restitution_, engine.friction_, engine.finger_friction_ = 0.25, 0.5, 0.75
    assert jobs.selected_params(engine) == {
        "restitution_grid": (0.25,),
        "friction_grid": (0.5,),
        "finger_friction_grid": (0.75,),
    }
