"""The planning benchmark: end to end on the tiny preset, the cache, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evaluation import planning
from evaluation.store import Store


def test_tiny_benchmark_writes_table_and_pictures_and_reuses_episodes(tmp_path, monkeypatch):
    results = planning.run_plan(
        "box", "ideal", ["Stationary", "oracle"], preset="tiny", out=tmp_path, log=lambda s: None
    )
    root = tmp_path / "plan" / "tiny" / "box_ideal_seed0"
    assert set(results) == {"Stationary", "oracle"}
    for rows in results.values():
        (row,) = rows
        assert 1 <= row.steps <= planning.PLAN_PRESETS["tiny"].max_steps
        assert row.position_error > 0 and row.seconds_per_step > 0
    # the same goal for every model: both started from the same seeded episode
    a, b = (json.loads(p.read_text()) for p in sorted((root / "episodes").glob("*.json")))
    assert a["produced_by"]["seed"] == b["produced_by"]["seed"]
    table = (root / "plan.md").read_text()
    assert "| Stationary | 1 | 0% [0, 79] |" in table  # four steps reach no goal
    assert (root / "plan.csv").exists() and (root / "plan_pictures.png").stat().st_size > 0

    def no_rerun(*args, **kwargs):
        raise AssertionError("a finished episode was planned again")

    monkeypatch.setattr(planning, "run_episode", no_rerun)
    again = planning.run_plan(
        "box",
        "ideal",
        ["Stationary", "oracle"],
        preset="tiny",
        out=tmp_path,
        pictures=False,
        log=lambda s: None,
    )
    assert again == results


def test_wilson_interval_matches_the_textbook_formula():
    k, n, z = 7, 10, 1.959963984540054
    p = k / n
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z * (p * (1 - p) / n + z**2 / (4 * n**2)) ** 0.5 / (1 + z**2 / n)
    low, high = planning.wilson_interval(k, n)
    assert low == pytest.approx(centre - half, abs=1e-9)
    assert high == pytest.approx(centre + half, abs=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"obj": "teapot"}, "unknown object 'teapot'; valid: "),
        ({"reality": "dreamy"}, "unknown reality 'dreamy'"),
        ({"planner": "rrt"}, "unknown planner 'rrt'; valid: "),
        ({"preset": "huge"}, "unknown preset 'huge'; valid: "),
        ({"models": ["KDEF-XYZ"]}, r"unknown models \['KDEF-XYZ'\]"),
        ({"episodes": 0}, "episodes must be at least 1"),
        (
            {"train_side": "left"},
            r"unknown push_side 'left'; valid: \['front', 'back', 'any', 'forward', 'backward'\]",
        ),
    ],
)
def test_bad_input_names_the_problem(kwargs, message, tmp_path):
    args = {"obj": "box", "reality": "ideal", "models": ["Stationary"], "preset": "tiny"}
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        planning.run_plan(
            args.pop("obj"), args.pop("reality"), args.pop("models"), out=tmp_path, **args
        )


def test_a_corrupted_episode_file_names_itself(tmp_path):
    store = Store(tmp_path)
    store.write_arrays("x.npz", {"actions": np.zeros((2, 3))})
    store.write_json("x.json", {"result": {"model": "Stationary"}}, key="k")
    with pytest.raises(ValueError, match=r"episode file '.*x.json' is unreadable.*delete it"):
        planning.read_episode(store, "x", "k")
    assert planning.read_episode(store, "x", "another key") is None  # other settings
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"episode file '.*x.json' is unreadable.*delete it"):
        planning.read_episode(store, "x", "k")


def test_the_training_pushes_are_the_p1_pushes_of_the_object(tmp_path):
    """An L's P1 pushes are its forward ones; a box's come from the front (no suffix)."""
    folder = planning.plan_folder
    assert folder(tmp_path, "quick", "box", "ideal", 0).name == "box_ideal_seed0"
    assert folder(tmp_path, "quick", "polyflap", "ideal", 0).name == "polyflap_ideal_forward_seed0"
    assert folder(tmp_path, "quick", "box", "ideal", 0, "any").name == "box_ideal_any_seed0"
    with pytest.raises(ValueError, match="'box' has no forward side"):
        planning.run_plan("box", "ideal", ["Stationary"], train_side="forward", out=tmp_path)
    assert not any(tmp_path.iterdir())  # refused before any work
