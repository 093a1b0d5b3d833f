"""MPPI and CEM repeat the actions recorded from the planners of commit 92d99c6.

Bit for bit on the machine that recorded them; to 1e-12 m on any (a CPU with other vector
units rounds numpy's reductions differently in the last bits).

``data/planner_actions.json`` holds, for each case, the planar actions ``(steps, 2)`` (m)
that ``MPPI`` or ``CEM`` (``seed=11`` and the case's keyword arguments) chose in a closed
loop in ``push_envs/PushBoxGoal-v0`` (reset with the case's seed), planning with
``Stationary`` or the world's own physics (``evaluation.oracle.TruePhysics``, ideal world)
fitted on the six box pushes of the ``box_pushes`` fixture; the last plan's cost and the
planner's counters ``[model_calls, rollouts, optimisations]``. The cases cover the
defaults, ``replan_every > 1``, one and two optimiser iterations and white noise.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import push_envs  # noqa: F401  (registers the envs)
from evaluation.oracle import TruePhysics
from forward_models import Stationary
from forward_models.planning import CEM, MPPI
from push_envs.data import PushDataset

REFERENCE = json.loads((Path(__file__).parent / "data" / "planner_actions.json").read_text())
PLANNERS = {"MPPI": MPPI, "CEM": CEM}


def _model(name: str, data: PushDataset) -> Any:
    if name == "oracle":
        return TruePhysics(reality="ideal").fit(data)
    assert name == "Stationary"
    return Stationary().fit(data)


@pytest.fixture(scope="module")
def goal_env():
    env = gym.make(REFERENCE["env"])
    yield env
    env.close()


@pytest.mark.parametrize("case", REFERENCE["cases"], ids=[c["name"] for c in REFERENCE["cases"]])
def test_the_recorded_actions_are_reproduced_exactly(box_pushes, goal_env, case):
    planner_cls = PLANNERS[case["planner"]]
    planner = planner_cls(
        _model(case["model"], box_pushes), seed=REFERENCE["planner_seed"], **case["kwargs"]
    )
    obs, _ = goal_env.reset(seed=case["env_seed"])
    actions = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # kept-still steps of a model
        for _ in range(len(case["actions_xy"])):
            action = planner.act(obs)
            assert action[2] == 0.0
            actions.append(action[:2])
            obs, *_ = goal_env.step(action)
    expected = np.array(case["actions_xy"])
    # the same arithmetic gives the same bits on one machine; another CPU's vector units
    # round numpy's reductions differently by ~1e-17 m, which the loop does not amplify here
    np.testing.assert_allclose(np.array(actions), expected, rtol=0, atol=1e-12)
    assert planner.last_cost == pytest.approx(case["last_cost"], rel=1e-9)
    stats = planner.stats
    assert [stats.model_calls, stats.rollouts, stats.optimisations] == case["stats"]
