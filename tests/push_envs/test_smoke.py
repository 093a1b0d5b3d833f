"""A quick end-to-end push in every registered env (the full suite lives beside it)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import push_envs


@pytest.mark.parametrize("env_id", push_envs.ENV_IDS)
def test_cone_push_moves_the_object(env_id: str) -> None:
    env = gym.make(env_id)
    policy = push_envs.ConePushPolicy(env)
    obs, info = env.reset(seed=0)
    start = info["object_pose_true"].copy()
    steps = 0
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        steps += 1
    env.close()
    assert steps == 150 and truncated and not terminated
    assert isinstance(reward, float)
    # a 20-30 cm push toward the object moves it by centimetres, not micrometres
    assert np.linalg.norm(info["object_pose_true"][:2] - start[:2]) > 0.01
