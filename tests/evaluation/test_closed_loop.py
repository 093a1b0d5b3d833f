"""Learning by planning: the dataset grows by the executed episodes, resumes, refuses bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import forward_models
from evaluation import closed_loop
from evaluation.closed_loop import learn_by_planning, training_goal_seeds
from evaluation.plan_loop import run_plan_loop
from forward_models.planning import MPPI
from push_envs.data import PushDataset, collect

ROUNDS, PER_ROUND = 2, 2
HELDOUT = [11, 12]
MAX_STEPS = 3


@pytest.fixture(scope="module")
def train(tmp_path_factory) -> PushDataset:
    path = tmp_path_factory.mktemp("loop") / "train.h5"
    return collect("push_envs/PushBox-v0", 4, seed=3, path=path, progress=False)


@pytest.fixture
def env():
    env = gym.make("push_envs/PushBoxGoal-v0")
    yield env
    env.close()


def _planner(model):
    return MPPI(model, seed=0, horizon=3, n_candidates=6, n_iterations=1)


def _kde():
    return forward_models.make("KDE-Gq", bandwidth_scale=1.0, population=6, generations=4)


def _loop(train, env, store=None, log=lambda s: None, model=None, **kwargs):
    return learn_by_planning(
        _kde() if model is None else model,
        train,
        env,
        rounds=kwargs.pop("rounds", ROUNDS),
        episodes_per_round=kwargs.pop("episodes_per_round", PER_ROUND),
        heldout_seeds=kwargs.pop("heldout_seeds", HELDOUT),
        planner=_planner,
        max_steps=MAX_STEPS,
        store=store,
        log=log,
        **kwargs,
    )


def _table(result):
    return [
        (
            rnd.round,
            rnd.n_pushes,
            [
                (r.success, r.steps, r.position_error, r.yaw_error)
                for r in (*rnd.heldout, *rnd.training)
            ],
        )
        for rnd in result.rounds
    ]


def test_the_dataset_grows_by_exactly_the_executed_episodes(train, env, tmp_path):
    result = _loop(train, env, store=tmp_path)
    assert [rnd.round for rnd in result.rounds] == [0, 1, 2]
    assert [rnd.n_pushes for rnd in result.rounds] == [4, 6, 8]
    assert [len(rnd.training) for rnd in result.rounds] == [0, 2, 2]
    assert all(len(rnd.heldout) == len(HELDOUT) for rnd in result.rounds)
    data = result.dataset
    assert len(data) == len(train) + ROUNDS * PER_ROUND
    assert data.episodes[: len(train)] == train.episodes  # the given pushes, unchanged, first
    seeds = training_goal_seeds(0, ROUNDS, PER_ROUND)
    added = data.episodes[len(train) :]
    assert [ep.seed for ep in added] == [s for row in seeds for s in row]
    # each added push is the episode the env ran: replaying its actions gives its poses
    planned = sorted((tmp_path / "model").glob("round*/train__*.npz"))
    assert len(planned) == len(added)
    replay = gym.make("push_envs/PushBoxGoal-v0")
    try:
        for ep in added:
            (path,) = [
                p
                for p in planned
                if p.stem.split("__")[1] == str(_index(seeds, ep.seed))
                and p.parent.name == f"round{_round(seeds, ep.seed)}"
            ]
            actions = np.load(path)["actions"]
            assert ep.n_steps == len(actions)
            obs, info = replay.reset(seed=ep.seed)
            finger, true = [obs["observation"][:7]], [info["object_pose_true"]]
            for action in actions:
                obs, *_, info = replay.step(action)
                finger.append(obs["observation"][:7])
                true.append(info["object_pose_true"])
            assert np.array_equal(np.array(finger), ep.finger_poses)
            assert np.array_equal(np.array(true), ep.object_poses_true)
    finally:
        replay.close()
    # one object for the grown set (one ObjectSpec), and the datasets on disk agree
    assert len(data.objects) == 1
    on_disk = PushDataset.load(str(tmp_path / "model" / f"data_round{ROUNDS}.h5"))
    assert len(on_disk.objects) == 1
    assert [ep.seed for ep in on_disk] == [ep.seed for ep in data]
    for a, b in zip(on_disk, data, strict=True):
        assert np.array_equal(a.object_poses, b.object_poses)


def _round(seeds, seed):
    return next(r for r, row in enumerate(seeds) if seed in row)


def _index(seeds, seed):
    return seeds[_round(seeds, seed)].index(seed)


def test_held_out_goals_never_enter_training(train, env):
    result = _loop(train, env)
    added = {ep.seed for ep in result.dataset.episodes[len(train) :]}
    assert added and not added & set(HELDOUT)
    with pytest.raises(ValueError, match="overlap the held-out ones"):
        _loop(train, env, training_seeds=[[1, 11], [2, 3]])


def test_a_killed_loop_resumes_to_identical_results(train, env, tmp_path):
    whole = _loop(train, env, store=tmp_path / "whole")
    written: list[str] = []

    def kill_after_five(line: str) -> None:
        if "heldout" in line or "train" in line:
            written.append(line)
            if len(written) == 5:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _loop(train, env, store=tmp_path / "killed", log=kill_after_five)
    # a kill between an episode's arrays and its record: that episode is planned again
    (record,) = (tmp_path / "killed" / "model" / "round1").glob("heldout__0__*.json")
    record.unlink()
    lines: list[str] = []
    resumed = _loop(train, env, store=tmp_path / "killed", log=lines.append)
    planned = [line for line in lines if "heldout" in line or " train " in line]
    n_episodes = (ROUNDS + 1) * len(HELDOUT) + ROUNDS * PER_ROUND
    assert len(planned) == n_episodes - 5 + 1
    assert _table(resumed) == _table(whole)
    # a rerun of a finished loop plans and fits nothing
    lines.clear()
    again = _loop(train, env, store=tmp_path / "killed", log=lines.append)
    assert lines == [] and _table(again) == _table(whole)


def test_a_fit_function_is_refitted_each_round(train, env):
    sizes: list[int] = []

    def fit(dataset):
        sizes.append(len(dataset))
        return _kde().fit(dataset)

    _loop(train, env, model=fit)
    assert sizes == [4, 6, 8]


def test_a_model_more_pushes_cannot_change_is_fitted_once(train, env, monkeypatch):
    model = forward_models.make("Stationary")
    assert not model.learns_from_pushes and _kde().learns_from_pushes
    fits: list[int] = []
    real = type(model).fit

    def counting(self, dataset):
        fits.append(len(dataset))
        return real(self, dataset)

    monkeypatch.setattr(type(model), "fit", counting)
    result = _loop(train, env, model=model)
    assert fits == [4]  # round 0 only
    # every round still plans its training episodes, so its data grow as the others'
    assert [rnd.n_pushes for rnd in result.rounds] == [4, 6, 8] and len(result.dataset) == 8
    assert all(len(rnd.training) == PER_ROUND for rnd in result.rounds[1:])
    # and its held-out episodes are round 0's, as a refit would have planned them again
    monkeypatch.setattr(type(model), "learns_from_pushes", True)
    again = _loop(train, env, model=forward_models.make("Stationary"))
    assert fits == [4, 4, 6, 8]
    assert _table(again) == _table(result)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"rounds": 0}, "rounds must be an integer of at least 1, got 0"),
        ({"episodes_per_round": 0}, "episodes_per_round must be an integer of at least 1"),
        ({"rounds": 1.5}, "rounds must be an integer"),
        ({"heldout_seeds": []}, "heldout_seeds is empty"),
        ({"training_seeds": [[1, 2]]}, r"must hold 2 rounds of 2 seeds, got rounds of \[2\]"),
        ({"model": object()}, "cannot refit object"),
        ({"train": PushDataset(())}, "train must be a non-empty PushDataset"),
    ],
)
def test_bad_input_is_refused_before_any_episode(train, env, kwargs, message, monkeypatch):
    def no_episode(*args, **kw):
        raise AssertionError("an episode ran")

    monkeypatch.setattr(closed_loop, "run_episode", no_episode)
    args = {"train": train, **kwargs}
    with pytest.raises(ValueError, match=message):
        _loop(args.pop("train"), env, **args)


@pytest.mark.filterwarnings("ignore::forward_models.rollout.KeptStillWarning")
def test_a_fitted_model_is_cloned_not_refitted_in_place(train, env):
    fitted = _kde().fit(train)
    start, finger = train[0].object_poses[0], train[0].finger_poses
    before = fitted.predict_rollout(start, finger)
    _loop(train, env, model=fitted, rounds=1, episodes_per_round=1)
    assert np.array_equal(fitted.predict_rollout(start, finger), before)


def test_training_pushes_of_another_object_are_refused(env, tmp_path):
    cylinder = collect(
        "push_envs/PushCylinder-v0", 2, seed=0, path=tmp_path / "c.h5", progress=False
    )
    with pytest.raises(ValueError, match="not the same object"):
        _loop(cylinder, env)


def test_the_cli_loop_writes_its_tables_and_curve(tmp_path):
    results = run_plan_loop(
        "box",
        "ideal",
        ["Stationary"],
        rounds=1,
        episodes_per_round=1,
        preset="tiny",
        episodes=1,
        out=tmp_path,
        pictures=False,
        log=lambda s: None,
    )
    root = tmp_path / "plan" / "tiny" / "box_ideal_seed0"
    assert [rnd.n_pushes for rnd in results["Stationary"].rounds] == [6, 7]
    table = (root / "loop.md").read_text()
    assert "| Stationary | 0 | 6 | 0% [0, 79] |" in table
    assert "| Stationary | 1 | 7 | 0% [0, 79] |" in table
    assert (root / "loop.csv").read_text().count("\n") == 3
    assert (root / "learning_curve.png").stat().st_size > 0


def test_the_cli_refuses_a_round_count_below_one(tmp_path):
    with pytest.raises(ValueError, match="rounds must be an integer of at least 1"):
        run_plan_loop(
            "box",
            "ideal",
            ["Stationary"],
            rounds=0,
            episodes_per_round=1,
            preset="tiny",
            out=tmp_path,
        )
    assert not (tmp_path / "plan").exists()  # nothing collected
