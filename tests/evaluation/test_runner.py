"""The experiment runner (evaluation.runner) on its tiny preset and small custom ones."""

from __future__ import annotations

import csv
import dataclasses
import inspect
import json
import os
import re
import shutil
import signal
import sys

import numpy as np
import pytest

import forward_models
from evaluation import blocks, data, grid, jobs, presets, runner, scores
from evaluation.cli import main
from evaluation.results import ResultRow
from push_envs.data import PushDataset

# one training push more than the test pushes is enough for Stationary and the oracle
SMALL = presets.Preset(3, 1, ("Stationary", "oracle"))


def quiet(_: str) -> None:
    pass


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    lines: list[str] = []
    rows = runner.run("tiny", experiments=("P1-box", "P2"), out=out, log=lines.append)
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
    # the report links every figure of its folder, the bars and picture strips included
    linked = set(re.findall(r"\]\(([^)]+\.png)\)", report))
    assert linked == {p.name for p in root.glob("*.png")}
    assert "—, not run" in report  # P3 and P3B were not run: their cells are marked
    assert any("results in" in line for line in lines)
    # each job's line gives its seconds and its peak memory
    assert any(re.search(r": done in \d+ s.*, peak \d+ MB", line) for line in lines)
    assert (root / "seed0" / "data" / "P1-box_pool.h5").exists()


def test_a_rerun_reuses_every_result(tiny_run, monkeypatch):
    root, rows, _ = tiny_run
    before = {p.name: p.read_text() for p in (root / "scores").glob("*.json")}
    assert len(before) == len(rows) + 1  # and P2's selection source, P1-polyflap KDEF-Gq

    def refuse(*args, **kwargs):
        raise AssertionError("a finished result was computed again")

    monkeypatch.setattr(runner, "fit_and_predict", refuse)
    again = runner.run("tiny", experiments=("P1-box", "P2"), out=root.parent, workers=1, log=quiet)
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
    monkeypatch.setattr(runner, "fit_and_predict", lambda *a, **k: pytest.fail("recomputed"))
    p1 = runner.run(
        "tiny", experiments=("P1-box",), out=root.parent, workers=1, pictures=False, log=quiet
    )
    assert {r.experiment for r in p1} == {"P1-box"}
    with open(root / "table.csv") as fh:
        table = [(row["experiment"], row["model"]) for row in csv.DictReader(fh)]
    # P2's stored rows stay, and the P1-polyflap row P2's selection made
    assert table == [("P1-polyflap", "KDEF-Gq"), *[(r.experiment, r.model) for r in rows]]


def test_a_different_custom_preset_or_seed_computes_its_own(tmp_path):
    first = runner.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    bigger = presets.Preset(3, 2, ("Stationary", "oracle"))
    second = runner.run(bigger, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    assert [r.n_pushes for r in first] == [1, 1] and [r.n_pushes for r in second] == [2, 2]
    scores = tmp_path / "custom" / "scores"
    assert len(list(scores.glob("P1-box__Stationary__*.json"))) == 2
    # the first preset's results are still there, under their own key
    again = runner.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    assert again == first
    # another seed: its own pushes in its own data folder, its own scores
    other = runner.run(
        SMALL, experiments=("P1-box",), out=tmp_path, seed=1, pictures=False, log=quiet
    )
    for seed in (0, 1):
        assert (tmp_path / "custom" / f"seed{seed}" / "data" / "P1-box_pool.h5").exists()
    assert len(list(scores.glob("P1-box__Stationary__*.json"))) == 3
    assert other[0].norm != first[0].norm


def test_an_unreadable_score_file_is_named(tmp_path):
    runner.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    (path,) = (tmp_path / "custom" / "scores").glob("P1-box__Stationary__*.json")
    for text in ("{not json", json.dumps({"model": "Stationary"})):
        path.write_text(text)
        with pytest.raises(ValueError, match=r"P1-box__Stationary__.*delete it to recompute"):
            runner.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    path.unlink()
    rows = runner.run(SMALL, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    assert rows[0].model == "Stationary" and path.exists()


@pytest.fixture
def terrains(monkeypatch):
    """The terrain of every metric call the runner makes (in this process)."""
    seen: list[str] = []
    metric = scores.normalised_error

    def spy(*args, **kwargs):
        seen.append(kwargs["terrain"])
        return metric(*args, **kwargs)

    monkeypatch.setattr(scores, "normalised_error", spy)
    return seen


def test_warnings_name_the_row_and_the_metric_gets_the_terrain(tmp_path, monkeypatch, terrains):
    monkeypatch.setitem(presets.VARIANTS, "Stationary-b", ("Stationary", {}))
    rollout = forward_models.Stationary._rollout

    def still(self, *args, **kwargs):
        poses, unsupported = rollout(self, *args, **kwargs)
        unsupported[0] += 3  # the base class warns "<paper name>: 3 predicted step(s) ..."
        return poses, unsupported

    monkeypatch.setattr(forward_models.Stationary, "_rollout", still)
    preset = presets.Preset(3, 1, ("Stationary", "Stationary-b", "oracle"))
    rows = runner.run(
        preset, experiments=("P1-box",), out=tmp_path, workers=1, pictures=False, log=quiet
    )  # one worker: the jobs run in this process, where the spies are
    assert [r.model for r in rows] == ["Stationary", "Stationary-b", "oracle"]
    assert rows[0].warnings[0].startswith("Stationary: 3 predicted step(s)")
    assert rows[1].warnings == ("Stationary-b" + rows[0].warnings[0][len("Stationary") :],)
    assert terrains == ["flat"] * 3


def test_one_default_experiment_list_and_cli_help(monkeypatch, capsys):
    assert blocks.DEFAULT_EXPERIMENTS == tuple(blocks.EXPERIMENTS)
    default = inspect.signature(runner.run).parameters["experiments"].default
    assert default is blocks.DEFAULT_EXPERIMENTS
    calls = []
    monkeypatch.setattr(runner, "run", lambda *a, **k: calls.append((a, k)))
    assert main(["run"]) == 0
    assert calls[0][0] == ("quick",)
    assert calls[0][1]["experiments"] == blocks.DEFAULT_EXPERIMENTS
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
        runner.run("huge", out=tmp_path)
    with pytest.raises(ValueError, match="unknown experiments"):
        runner.run("tiny", experiments=("P4",), out=tmp_path)
    with pytest.raises(SystemExit):
        main(["run", "--preset", "huge"])
    typo = presets.Preset(3, 1, ("Stationary",), model_params={"Pybullet": {}})
    with pytest.raises(ValueError, match=r"model_params for unknown predictors \['Pybullet'\]"):
        runner.run(typo, out=tmp_path)


def test_p3b_runs_end_to_end_with_a_modular_engine(tmp_path):
    names = forward_models.TunedPyBullet().get_params()
    grid = {k: (0.5,) for k in names if k.endswith("_grid")}  # one combination
    preset = presets.Preset(
        4, 1, ("Stationary", "PyBullet", "oracle"), model_params={"PyBullet": grid}
    )
    rows = runner.run(
        preset, experiments=("P3B",), out=tmp_path, workers=1, pictures=False, log=quiet
    )
    assert [r.model for r in rows] == ["Stationary", "PyBullet", "oracle"]
    tuned = rows[1].tuned_parameters
    assert tuned is not None and set(tuned) == {"box", "cylinder"}  # one engine per object
    assert tuned["box"]["friction"] == 0.5 and np.isfinite(rows[1].norm)
    (path,) = (tmp_path / "custom" / "scores").glob("P3B__PyBullet__*.json")
    assert json.loads(path.read_text())["tuned_parameters"] == tuned


def test_a_failing_predictor_is_recorded_and_the_others_go_on(tmp_path, monkeypatch):
    preset = presets.Preset(3, 1, ("KDEF-Gq", "Stationary", "oracle"))

    def boom(self, dataset):
        raise ValueError("boom")

    lines: list[str] = []
    with monkeypatch.context() as patch:
        patch.setattr(forward_models.KDEF, "_fit", boom)
        rows = runner.run(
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
    (trace,) = (root / "scores").glob("P1-box__KDEF-Gq__*.failed.json")
    record = json.loads(trace.read_text())
    assert record["error"] == "ValueError: boom" and record["job"] == "P1-box KDEF-Gq"
    assert "Traceback" in record["traceback"] and "boom" in record["traceback"]
    again = runner.run(preset, experiments=("P1-box",), out=tmp_path, pictures=False, log=quiet)
    assert [r.model for r in again] == ["KDEF-Gq", "Stationary", "oracle"]  # retried
    assert "Failed" not in (root / "table.md").read_text() and not trace.exists()


def test_ctrl_c_ends_with_one_line_saying_the_run_resumes(monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run", interrupted)
    assert main(["run", "--out", "somewhere"]) == 130
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [
        "interrupted: finished results are saved in somewhere/; run the same command again "
        "to resume"
    ]


# ------------------------------------------------------------ blocks, folds and the grid
CV = presets.Preset(
    6,
    2,
    ("Stationary", "KDEF-Gq", "oracle"),
    folds=3,
    block_models={"P1C": ("KDEF-Gq",)},
    curve=(3,),
)


def _cv_run(tmp_path, workers=1, log=quiet, experiments=("P1-box", "P1C-box"), **kwargs):
    # one worker unless told: the jobs run in this process, where a test's spies are
    return runner.run(
        CV,
        experiments=experiments,
        out=tmp_path,
        pictures=False,
        log=log,
        workers=workers,
        **kwargs,
    )


def _job_lines(lines):
    """The log's per-job lines by job, seconds and place left out.

    Executors finish in any order; a cell's last fold gives its row.
    """
    jobs = [re.sub(r"\d+ s\b", "_ s", line) for line in lines if line.startswith("  ")]
    jobs = [re.sub(r" \[job \d+ of \d+\]$", "", line) for line in jobs]
    return {line.split(":")[0].strip(): line for line in jobs}


def test_job_lines_count_the_run_and_a_rerun_says_what_it_reused(tmp_path):
    lines: list[str] = []
    _cv_run(tmp_path, log=lines.append)
    places = [re.search(r"\[job (\d+) of (\d+)\]$", line) for line in lines if "done in" in line]
    assert all(places)
    # one count over the whole run, the jobs that choose first included: 3 folds x 3
    # predictors of P1-box and the 2 points of the curve
    assert [int(p.group(1)) for p in places] == list(range(1, 12))
    assert {int(p.group(2)) for p in places} == {11}
    again: list[str] = []
    _cv_run(tmp_path, log=again.append)
    assert "11 of the 11 jobs' results are stored: reused" in again
    assert not any("done in" in line for line in again)


def test_cross_validation_scores_every_pool_push_once(tmp_path, monkeypatch):
    # (label, block, test pushes, rollouts) of every job (one worker: this process)
    scored: list = []
    job, score = runner.fit_and_predict, scores.score_pushes

    def spy_job(spec, train, test, keep):
        scored.append([spec.label])
        return job(spec, train, test, keep)

    def spy_score(test, predicted, unsupported, *, terrain):
        scored[-1] += [test, predicted]
        return score(test, predicted, unsupported, terrain=terrain)

    monkeypatch.setattr(runner, "fit_and_predict", spy_job)
    monkeypatch.setattr(jobs, "score_pushes", spy_score)
    rows = _cv_run(tmp_path)
    p1 = {r.model: r for r in rows if r.experiment == "P1-box"}
    assert set(p1) == {"Stationary", "KDEF-Gq", "oracle"}
    assert all(r.n_pushes == 10 for r in p1.values())  # 6 + 2 + 2: every push of the pool
    assert p1["KDEF-Gq"].n_train in (6, 7)  # the other folds
    # the merged row is the metric over the folds' rollouts put together
    kdef = [(t, p) for label, t, p in scored if label == "KDEF-Gq"][:3]  # the curve's after
    pool = data.collect_block(
        blocks.EXPERIMENTS["P1-box"], CV, tmp_path / "custom" / "seed0" / "data", 0, 1
    ).test
    np.testing.assert_array_equal(
        np.concatenate([t.stack("object_poses_true") for t, _ in kdef]),
        pool.stack("object_poses_true"),
    )
    result = scores.normalised_error(
        pool.stack("object_poses_true"),
        np.concatenate([p for _, p in kdef]),
        obj=pool.obj,
        finger_poses=pool.stack("finger_poses"),
        terrain="flat",
    )
    row = p1["KDEF-Gq"]
    assert row.norm == pytest.approx(result.norm, abs=1e-12)
    assert row.norm_se == pytest.approx(result.norm_se, abs=1e-12)
    assert row.avg_mm == pytest.approx(1e3 * result.avg, abs=1e-9)
    assert row.finger_inside_fraction == result.finger_inside_fraction
    assert row.penetration_fraction == result.penetration_fraction
    # a finished cell keeps its row and its pictured rollouts, not its folds
    store = tmp_path / "custom" / "scores"
    assert not list((store / "folds").glob("P1-box__KDEF-Gq__*"))
    (pictured,) = store.glob("P1-box__KDEF-Gq__*.pictured.npy")
    np.testing.assert_array_equal(np.load(pictured), kdef[0][1][:2])
    # the convergence block: one row per size, fold 0's test pushes, not in the table
    curve = [r for r in rows if r.experiment == "P1C-box"]
    assert [(r.model, r.n_train) for r in curve] == [("KDEF-Gq", 3), ("KDEF-Gq", 6)]
    assert all(r.n_pushes == 4 for r in curve)
    table = (tmp_path / "custom" / "table.md").read_text()
    assert "P1C-box" not in table and "P1-box" in table


def test_a_killed_run_recomputes_nothing_that_finished(tmp_path, monkeypatch):
    real = runner.fit_and_predict
    calls: list[str] = []

    def dies_on_the_fifth(spec, train, test, keep):
        calls.append(spec.label)
        if len(calls) == 5:
            raise KeyboardInterrupt  # what Ctrl-C raises in the middle of a job
        return real(spec, train, test, keep)

    monkeypatch.setattr(runner, "fit_and_predict", dies_on_the_fifth)
    with pytest.raises(KeyboardInterrupt):
        _cv_run(tmp_path)
    folds = tmp_path / "custom" / "scores" / "folds"
    finished = sorted(p.name.split("__")[1] + p.suffixes[-2] for p in folds.glob("*.json"))
    # Stationary's three folds made its cell (their files went into its row), then
    # KDEF-Gq's first fold finished; the fifth job died
    assert finished == ["KDEF-Gq.fold0"]
    rows_before = {p.name for p in (tmp_path / "custom" / "scores").glob("*.json")}
    assert any(n.startswith("P1-box__Stationary__") for n in rows_before)
    calls.clear()
    monkeypatch.setattr(runner, "fit_and_predict", lambda *a: calls.append(a[0].label) or real(*a))
    rows = _cv_run(tmp_path)
    # Stationary's cell and KDEF-Gq's first fold were on disk: not one of them again
    assert calls.count("Stationary") == 0
    assert calls.count("KDEF-Gq") == 2 + 2  # its two missing folds, two curve points
    assert calls.count("oracle") == 3  # one job per fold, as every predictor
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
        assert ": done in _ s (fitting _ s, predicting _ s)" in line, line
    # the cell's last job also gives the row (sequentially: fold 2, after 0 chose and 1)
    assert one["P1-box KDEF-Gq fold 2"].endswith(" over its 3 jobs (_ s)")
    assert "; E_norm " in one["P1-box KDEF-Gq fold 2"]

    def cells(rows):
        return [(r.experiment, r.model, r.n_train, r.norm, r.norm_se, r.avg_mm) for r in rows]

    assert cells(other) == cells(sequential)
    (a,) = (tmp_path / "one" / "custom" / "scores").glob("P1-box__KDEF-Gq__*.pictured.npy")
    (b,) = (tmp_path / "two" / "custom" / "scores").glob("P1-box__KDEF-Gq__*.pictured.npy")
    np.testing.assert_array_equal(np.load(a), np.load(b))


def test_uneven_ground_block_scores_against_its_terrain(tmp_path, terrains):
    preset = presets.Preset(3, 1, ("Stationary", "oracle"))
    rows = runner.run(
        preset, experiments=("P1U-side",), out=tmp_path, workers=1, pictures=False, log=quiet
    )
    assert [r.model for r in rows] == ["Stationary", "oracle"]
    assert terrains == ["uneven", "uneven"]
    (pushes,) = (tmp_path / "custom" / "seed0" / "data").glob("P1U-side_pool.h5")
    data = PushDataset.load(str(pushes))
    assert data.contexts[0].terrain == "uneven"


def test_unknown_executor_or_predictor_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"unknown executor 'slurm'; valid: \['local', 'ray'\]"):
        runner.run("tiny", experiments=("P1-box",), out=tmp_path, executor="slurm")
    with pytest.raises(ValueError, match="--address is for the Ray executor"):
        runner.run("tiny", experiments=("P1-box",), out=tmp_path, address="auto")
    with pytest.raises(ValueError, match=r"unknown predictors \['KDEF-GX'\]; valid"):
        runner.run("tiny", experiments=("P1-box",), out=tmp_path, models=["KDEF-GX"])
    typo = presets.Preset(3, 1, ("Stationary", "KDEF-Gqq"))
    with pytest.raises(ValueError, match=r"unknown predictors \['KDEF-Gqq'\]; registered"):
        runner.run(typo, out=tmp_path)
    with pytest.raises(ValueError, match=r"sizes for unknown experiments \['P9'\]"):
        runner.run(presets.Preset(3, 1, ("Stationary",), sizes={"P9": (1, 1)}), out=tmp_path)


# ---------------------------------------------------------- selection chosen once, reused
def _spy_specs(monkeypatch):
    real = runner.fit_and_predict
    specs: list = []

    def spy(spec, train, test, keep):
        specs.append(spec)
        return real(spec, train, test, keep)

    monkeypatch.setattr(runner, "fit_and_predict", spy)
    return specs


def test_fold_0_chooses_and_the_other_folds_and_blocks_reuse_it(tmp_path, monkeypatch):
    specs = _spy_specs(monkeypatch)
    preset = dataclasses.replace(CV, block_models={})
    runner.run(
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
    exp, p1 = blocks.EXPERIMENTS["P2"], blocks.EXPERIMENTS["P1-polyflap"]
    how = grid.cell_key(exp, preset, 0, "KDEF-Gq")[1]["selection"]
    assert how == {"from": "P1-polyflap", "key": grid.cell_key(p1, preset, 0, "KDEF-Gq")[0]}
    assert grid.cell_key(p1, preset, 0, "KDEF-Gq")[1]["selection"] == "fold 0"
    assert grid.cell_key(p1, preset, 0, "Stationary")[1]["selection"] is None
    # a rerun reads the choice back and computes nothing
    specs.clear()
    runner.run(preset, experiments=("P2",), out=tmp_path, workers=1, pictures=False, log=quiet)
    assert specs == []


def test_without_reuse_every_job_chooses_on_its_own(tmp_path, monkeypatch):
    specs = _spy_specs(monkeypatch)
    preset = dataclasses.replace(CV, block_models={}, reuse_selection=False)
    runner.run(preset, experiments=("P1-box",), out=tmp_path, workers=1, pictures=False, log=quiet)
    kdef = [s for s in specs if s.label == "KDEF-Gq"]
    assert len(kdef) == 3 and all("bandwidth_scale" not in s.params for s in kdef)
    exp = blocks.EXPERIMENTS["P1-box"]
    assert grid.cell_key(exp, preset, 0, "KDEF-Gq")[1]["selection"] == "own"
    assert not (tmp_path / "custom" / "scores" / "selection").exists()


def test_the_report_command_writes_the_runs_report_again(tiny_run, tmp_path, capsys):
    """From the run's table, curves and settings: the same REPORT.md, byte for byte."""
    import shutil

    root, _, _ = tiny_run
    copy = tmp_path / "run"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns("scores", "seed*"))
    written = (copy / "REPORT.md").read_bytes()
    (copy / "REPORT.md").unlink()
    main(["report", "--table", str(copy / "table.csv")])
    assert (copy / "REPORT.md").read_bytes() == written
    assert "report in" in capsys.readouterr().out
    # a flag still overrides what the run saved
    main(["report", "--table", str(copy / "table.csv"), "--title", "Mine", "--no-figures"])
    text = (copy / "REPORT.md").read_text()
    assert text.startswith("# Mine\n") and "## Figures" not in text


_CORNER = {  # one point of Table 2's grid and two tuning pushes: seconds, not minutes
    "restitution_grid": (0.125,),
    "friction_grid": (0.25, 0.5),
    "finger_friction_grid": (0.5,),
    "max_tuning_pushes": 2,
}


def test_a_hybrid_takes_the_engines_search_from_the_engine_cell(tmp_path, monkeypatch):
    specs = _spy_specs(monkeypatch)
    labels = ("PyBullet", "Hybrid-G", "Hybrid-GA")
    preset = presets.Preset(6, 2, labels, model_params=dict.fromkeys(labels, _CORNER))
    exp = blocks.EXPERIMENTS["P1-box"]
    engine_key = grid.cell_key(exp, preset, 0, "PyBullet")[0]
    for label in labels[1:]:
        assert grid.shares_engine_search(exp, preset, label)
        assert grid.cell_key(exp, preset, 0, label)[1]["selection"] == {"engine_from": engine_key}
    rows = runner.run(
        preset, experiments=("P1-box",), out=tmp_path, workers=1, pictures=False, log=quiet
    )
    # the engine searched its grid once; the hybrids were fitted with its choice
    engine_spec, *hybrid_specs = specs
    assert engine_spec.label == "PyBullet" and engine_spec.params["friction_grid"] == (0.25, 0.5)
    by_model = {r.model: r for r in rows}
    chosen = by_model["PyBullet"].tuned_parameters
    for spec in hybrid_specs:
        assert spec.params["friction_grid"] == (chosen["friction"],)
        assert by_model[spec.label].tuned_parameters == chosen
        assert np.isfinite(by_model[spec.label].norm)
    # another grid, or no engine in the block: a search of its own
    other = dataclasses.replace(preset, model_params={**preset.model_params, "Hybrid-G": {}})
    assert not grid.shares_engine_search(exp, other, "Hybrid-G")
    alone = presets.Preset(6, 2, ("Hybrid-G",))
    assert grid.cell_key(exp, alone, 0, "Hybrid-G")[1]["selection"] == "own"


def test_a_hybrid_added_later_reads_the_stored_engine_search(tmp_path, monkeypatch):
    specs = _spy_specs(monkeypatch)
    params = dict.fromkeys(("PyBullet", "Hybrid-G"), _CORNER)
    first = presets.Preset(6, 2, ("PyBullet",), model_params=params)
    run = dict(experiments=("P1-box",), out=tmp_path, workers=1, pictures=False, log=quiet)
    (engine,) = runner.run(first, **run)
    specs.clear()
    rows = runner.run(dataclasses.replace(first, models=("PyBullet", "Hybrid-G")), **run)
    assert [s.label for s in specs] == ["Hybrid-G"]  # the engine's row is reused
    assert specs[0].params["friction_grid"] == (engine.tuned_parameters["friction"],)
    assert rows[1].tuned_parameters == engine.tuned_parameters


def test_the_convergence_block_hybrid_searches_its_own_engine_grid():
    exp = blocks.EXPERIMENTS["P1C-box"]
    preset = presets.PRESETS["quick"]
    assert "Hybrid-GA" in preset.models_of(exp) and "PyBullet" in preset.models_of(exp)
    assert not grid.shares_engine_search(exp, preset, "Hybrid-GA")
    assert grid.shares_engine_search(blocks.EXPERIMENTS["P1-box"], preset, "Hybrid-GA")


# ------------------------------------------------------------------ the published page
def test_the_page_is_written_again_byte_for_byte_from_the_store_alone(tmp_path, capsys):
    models = ["Stationary", "oracle"]
    runner.run("tiny", experiments=("P1-box",), models=models, out=tmp_path / "run", log=quiet)
    root, copy = tmp_path / "run" / "tiny", tmp_path / "copy" / "tiny"
    shutil.copytree(root / "scores", copy / "scores")  # the store only: no datasets
    page = sorted(p.name for p in root.iterdir() if p.is_file() and p.name != ".lock")
    assert {"table.md", "REPORT.md", "timing.md", "summary.md", "P1-box_pictures.png"} <= set(page)
    out = str(tmp_path / "copy")
    assert main(["report", "--preset", "tiny", "--models", *models, "--out", out]) == 0
    assert "page in" in capsys.readouterr().out
    for name in page:
        assert (copy / name).read_bytes() == (root / name).read_bytes(), name
    assert not (copy / "seed0").exists()


def test_the_store_keeps_small_files_only(tiny_run):
    root, _, _ = tiny_run
    store = root / "scores"
    arrays = sorted(p.name.split("__")[1] for p in store.glob("*.npy"))
    with open(root / "table.csv") as fh:
        table = [row["model"] for row in csv.DictReader(fh)]
    # the pictured predictors' rollouts of the two pictured pushes, nothing else
    assert arrays == sorted(m for m in table if m in presets.PICTURE_MODELS)
    assert all(np.load(p).shape == (2, 151, 7) for p in store.glob("*.npy"))
    assert len(list(store.glob("pictured/*.h5"))) == 2 + 1  # P1-box, P2, P1-polyflap
    assert sum(p.stat().st_size for p in store.rglob("*") if p.is_file()) < 1_000_000


def test_report_of_a_preset_never_run_says_so(tmp_path, capsys):
    assert main(["report", "--preset", "tiny", "--out", str(tmp_path)]) == 2
    assert "no results store in" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def dies_on_later_folds(spec, train, test, keep):
    """A job that the system kills (as its out-of-memory killer would) on KDEF-Gq's folds 1, 2."""
    if spec.label == "KDEF-Gq" and 0 not in test.indices:
        os.kill(os.getpid(), signal.SIGKILL)
    return jobs.fit_and_predict(spec, train, test, keep)


@pytest.mark.skipif(sys.platform == "win32", reason="no SIGKILL")
def test_a_job_killed_by_the_system_fails_alone_and_a_rerun_redoes_only_it(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "fit_and_predict", dies_on_later_folds)  # runs in the pool
    lines: list[str] = []
    rows = _cv_run(tmp_path, workers=2, log=lines.append, experiments=("P1-box",))
    assert sorted(r.model for r in rows) == ["Stationary", "oracle"]  # the others went on
    (record,) = (tmp_path / "custom" / "scores").glob("P1-box__KDEF-Gq__*.failed.json")
    assert "exit code -9" in json.loads(record.read_text())["error"]
    assert "P1-box KDEF-Gq" in (tmp_path / "custom" / "table.md").read_text()  # listed failed
    assert sum("FAILED" in line for line in lines) == 2
    calls: list[str] = []
    real = jobs.fit_and_predict
    monkeypatch.setattr(runner, "fit_and_predict", lambda *a: calls.append(a[0].label) or real(*a))
    again = _cv_run(tmp_path, experiments=("P1-box",))
    assert calls == ["KDEF-Gq", "KDEF-Gq"]  # its two killed folds; fold 0 was stored
    assert [r.model for r in again] == ["Stationary", "KDEF-Gq", "oracle"]
    assert not record.exists()
