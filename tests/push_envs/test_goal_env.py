"""Tests of the push-to-goal environments: goal-env contract, goals, rewards, errors, HER.

Rewards and successes are checked against errors computed here from yaw angles and
offsets directly (not from the env's (cos, sin) arithmetic).
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import push_envs
from push_envs.goal_env import PushGoalEnv

GOAL_ENV_IDS = push_envs.GOAL_ENV_IDS
INFO_KEYS = {
    "object_pose_true",
    "finger_pose",
    "contact",
    "step",
    "object_table_friction",
    "achieved_goal_true",
    "position_error",
    "yaw_error",
    "is_success",
    "object_out_of_workspace",
}


def planar(x: float, y: float, yaw: float) -> np.ndarray:
    return np.array([x, y, math.cos(yaw), math.sin(yaw)])


def wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def make(reality: str = "ideal", **kwargs) -> PushGoalEnv:
    return PushGoalEnv("box", reality=reality, **kwargs)


# ----------------------------------------------------------------- registration
def test_one_goal_id_per_push_env():
    assert len(GOAL_ENV_IDS) == len(push_envs.ENV_IDS) == 5
    assert set(push_envs.GOAL_ENV_OF_OBJECT) == set(push_envs.ENV_OF_OBJECT)
    for name, env_id in push_envs.GOAL_ENV_OF_OBJECT.items():
        assert env_id == push_envs.ENV_OF_OBJECT[name].replace("-v0", "Goal-v0")
        assert env_id in GOAL_ENV_IDS
    assert "push_envs/PushBoxGoal-v0" in GOAL_ENV_IDS
    assert {"GOAL_ENV_IDS", "GOAL_ENV_OF_OBJECT"} <= set(push_envs.__all__)


@pytest.mark.parametrize("env_id", GOAL_ENV_IDS)
def test_checkers_pass(env_id):
    env = gym.make(env_id)
    assert env.spec is not None and env.spec.max_episode_steps == push_envs.EPISODE_STEPS
    assert isinstance(env.unwrapped, PushGoalEnv)
    name = env.unwrapped.push_env.obj.name
    assert push_envs.GOAL_ENV_OF_OBJECT[name] == env_id
    with warnings.catch_warnings():
        # SB3 recommends a [-1, 1] float32 action box; the push env's is metres per step
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=False)
    env.close()


def test_time_limit_truncates_at_150_steps():
    env = gym.make("push_envs/PushCylinderGoal-v0")
    env.reset(seed=0)
    for t in range(push_envs.EPISODE_STEPS):
        _, reward, terminated, truncated, _ = env.step(np.zeros(3))
        assert not terminated
        assert truncated == (t == push_envs.EPISODE_STEPS - 1)
        assert isinstance(reward, float)
    env.close()


# ----------------------------------------------------------------- determinism
def rollout(seed: int, reality: str = "realistic") -> list:
    env = make(reality)
    actions = np.random.default_rng(7).uniform(-0.01, 0.01, size=(25, 3))
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        out.append(env.step(a))
    env.close()
    return out


def flatten(record) -> list[np.ndarray]:
    arrays = []
    for item in record:
        if isinstance(item, dict):
            arrays += [np.atleast_1d(np.asarray(item[k])) for k in sorted(item)]
        else:
            arrays.append(np.atleast_1d(np.asarray(item)))
    return arrays


def test_seeded_episodes_are_bitwise_identical():
    a, b, other = rollout(3), rollout(3), rollout(4)
    for ra, rb in zip(a, b, strict=True):
        for xa, xb in zip(flatten(ra), flatten(rb), strict=True):
            assert xa.tobytes() == xb.tobytes()
    assert not np.array_equal(a[0][0]["desired_goal"], other[0][0]["desired_goal"])


# ----------------------------------------------------------------- goals
def test_random_goals_within_the_specified_ranges():
    env = PushGoalEnv("cylinder")
    env.reset(seed=11)
    distances, directions, yaw_changes = [], [], []
    for _ in range(60):
        obs, info = env.reset()
        start = info["achieved_goal_true"]
        goal = env.goal_pose
        np.testing.assert_array_equal(obs["desired_goal"], planar(*goal))
        offset = goal[:2] - start[:2]
        distances.append(np.linalg.norm(offset))
        directions.append(math.atan2(offset[1], offset[0]))
        yaw_changes.append(wrap(goal[2] - math.atan2(start[3], start[2])))
    distances, yaw_changes = np.array(distances), np.array(yaw_changes)
    assert distances.min() >= 0.08 - 1e-12 and distances.max() <= 0.20 + 1e-12
    assert np.abs(yaw_changes).max() <= np.deg2rad(45) + 1e-12
    # spread over the ranges, not stuck at a value
    assert distances.max() - distances.min() > 0.08
    assert yaw_changes.min() < -np.deg2rad(25) and yaw_changes.max() > np.deg2rad(25)
    quadrants = {int((d + np.pi) // (np.pi / 2)) for d in directions}
    assert quadrants == {0, 1, 2, 3}
    env.close()


def test_goal_option_sets_the_goal_and_wraps_yaw():
    env = make()
    obs, _ = env.reset(seed=0, options={"goal": (0.1, -0.05, 0.3)})
    np.testing.assert_allclose(env.goal_pose, [0.1, -0.05, 0.3])
    np.testing.assert_allclose(obs["desired_goal"], planar(0.1, -0.05, 0.3))
    env.reset(options={"goal": np.array([0.0, 0.2, 2 * np.pi + 0.1])})
    np.testing.assert_allclose(env.goal_pose, [0.0, 0.2, 0.1], atol=1e-12)
    env.close()


@pytest.mark.parametrize(
    ("goal", "match"),
    [
        ((np.nan, 0.0, 0.0), r"options\['goal'\] x must be finite"),
        ((0.0, 0.1, np.inf), r"options\['goal'\] yaw must be finite"),
        ((0.55, 0.0, 0.0), r"options\['goal'\] x must be a number in \[-0.5, 0.5\]"),
        ((0.0, -0.7, 0.0), r"options\['goal'\] y must be a number in \[-0.5, 0.5\]"),
        ((0.1, 0.1), r"3 numbers \(x, y, yaw\)"),
        ("far", r"3 numbers \(x, y, yaw\)"),
    ],
)
def test_bad_goal_options_raise(goal, match):
    env = make()
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"goal": goal})
    env.close()


def test_unknown_reset_option_lists_valid_ones():
    env = make()
    with pytest.raises(
        ValueError, match=r"unknown reset options \['target'\]; valid: \['goal', 'push'\]"
    ):
        env.reset(seed=0, options={"target": (0.1, 0.0, 0.0)})
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"reward_type": "shaped"},
            r"reward_type must be one of \['sparse', 'dense'\], got 'shaped'",
        ),
        ({"distance_threshold": -0.01}, "distance_threshold must be"),
        ({"yaw_threshold": float("nan")}, "yaw_threshold must be finite"),
        ({"goal_distance": (0.2, 0.1)}, r"goal_distance\[1\] must be"),
        ({"goal_distance": (0.1, 0.9)}, r"goal_distance\[1\] must be"),
        ({"goal_distance": 0.1}, "goal_distance must be a pair"),
        ({"max_yaw_change": 4.0}, "max_yaw_change must be"),
        ({"push_side": "top"}, "unknown push_side"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PushGoalEnv("box", **kwargs)


# ----------------------------------------------------------------- rewards
def random_goal_pairs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """Pairs whose errors straddle the thresholds, and those errors computed directly."""
    desired_yaw = rng.uniform(-np.pi, np.pi, n)
    yaw_offset = rng.uniform(-0.5, 0.5, n)
    distance = rng.uniform(0.0, 0.04, n)
    heading = rng.uniform(-np.pi, np.pi, n)
    desired_xy = rng.uniform(-0.3, 0.3, (n, 2))
    achieved_xy = desired_xy + distance[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
    achieved_yaw = desired_yaw + yaw_offset  # may leave (-pi, pi]: the env must not care
    achieved = np.column_stack([achieved_xy, np.cos(achieved_yaw), np.sin(achieved_yaw)])
    desired = np.column_stack([desired_xy, np.cos(desired_yaw), np.sin(desired_yaw)])
    return achieved, desired, distance, np.abs(yaw_offset)


def test_sparse_reward_is_vectorised_and_zero_exactly_within_thresholds():
    env = make()
    achieved, desired, distance, yaw_error = random_goal_pairs(np.random.default_rng(0), 2000)
    infos = np.array([{} for _ in range(len(achieved))])
    rewards = env.compute_reward(achieved, desired, infos)
    assert isinstance(rewards, np.ndarray) and rewards.shape == (2000,)
    assert rewards.dtype == np.float64
    loop = [env.compute_reward(a, d, {}) for a, d in zip(achieved, desired, strict=True)]
    assert all(isinstance(r, float) for r in loop)
    np.testing.assert_array_equal(rewards, loop)
    # away from the boundaries, where rounding could decide
    clear = (np.abs(distance - 0.02) > 1e-9) & (np.abs(yaw_error - np.deg2rad(15)) > 1e-9)
    expected = np.where((distance <= 0.02) & (yaw_error <= np.deg2rad(15)), 0.0, -1.0)
    np.testing.assert_array_equal(rewards[clear], expected[clear])
    assert set(np.unique(rewards)) == {0.0, -1.0}
    # any leading batch shape
    batched = env.compute_reward(achieved.reshape(40, 50, 4), desired.reshape(40, 50, 4), None)
    np.testing.assert_array_equal(batched, rewards.reshape(40, 50))


def test_dense_reward_is_distance_plus_scaled_yaw_error():
    env = make(reward_type="dense")
    achieved, desired, distance, yaw_error = random_goal_pairs(np.random.default_rng(1), 500)
    rewards = env.compute_reward(achieved, desired, [{}] * 500)
    np.testing.assert_allclose(
        rewards, -(distance + PushGoalEnv.YAW_LENGTH * yaw_error), atol=1e-12
    )
    assert env.compute_reward(planar(0.03, 0.04, 0.0), planar(0.0, 0.0, 0.5), {}) == pytest.approx(
        -(0.05 + 0.05 * 0.5)
    )
    env.reset(seed=0)
    obs, reward, *_, info = env.step(np.zeros(3))
    assert reward < 0
    assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    np.testing.assert_allclose(
        reward, -(info["position_error"] + PushGoalEnv.YAW_LENGTH * info["yaw_error"])
    )
    env.close()


def test_custom_thresholds():
    env = make(distance_threshold=0.05, yaw_threshold=np.deg2rad(40))
    assert env.compute_reward(planar(0.04, 0.0, 0.6), planar(0.0, 0.0, 0.0), {}) == 0.0
    assert env.compute_reward(planar(0.06, 0.0, 0.0), planar(0.0, 0.0, 0.0), {}) == -1.0
    assert env.compute_reward(planar(0.0, 0.0, 0.8), planar(0.0, 0.0, 0.0), {}) == -1.0


# ----------------------------------------------------------------- episodes
def test_goal_at_the_start_is_a_success_and_step_reward_matches():
    env = make()
    _, info = env.reset(seed=0)
    x, y, cos_yaw, sin_yaw = info["achieved_goal_true"]
    obs, info = env.reset(seed=0, options={"goal": (x, y, math.atan2(sin_yaw, cos_yaw))})
    assert info["is_success"] == 1.0 and info["position_error"] < 1e-9
    obs, reward, terminated, truncated, info = env.step(np.zeros(3))
    assert reward == 0.0 and info["is_success"] == 1.0
    assert terminated is False and truncated is False
    obs, _ = env.reset(seed=0, options={"goal": (x + 0.1, y, 0.0)})
    obs, reward, *_, info = env.step(np.zeros(3))
    assert reward == -1.0 and info["is_success"] == 0.0
    assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    env.close()


def test_is_success_uses_the_true_pose_and_reward_the_observed_one():
    env = make("realistic")
    obs, info = env.reset(seed=5)
    assert set(info) == INFO_KEYS
    rng = np.random.default_rng(0)
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-0.01, 0.01, 3))
        assert truncated is False
        assert set(info) == INFO_KEYS
        assert isinstance(reward, float) and isinstance(terminated, bool)
        assert isinstance(info["is_success"], float)
        # observed achieved goal: tracking noise; the true one in info
        assert not np.allclose(obs["achieved_goal"], info["achieved_goal_true"], atol=1e-4)
        true_reward = env.compute_reward(info["achieved_goal_true"], obs["desired_goal"], None)
        assert info["is_success"] == true_reward + 1.0
        assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    env.close()


@pytest.mark.parametrize("orientation", ["upright", "side"])
def test_achieved_goal_is_the_yaw_relative_to_the_rest_orientation(orientation):
    env = PushGoalEnv("cylinder", orientation=orientation)
    obs, info = env.reset(seed=2)
    # ideal reality: observed = true; at rest the yaw is 0 whatever the rest orientation
    pose = info["object_pose_true"]
    np.testing.assert_array_equal(obs["observation"][7:], pose)
    np.testing.assert_array_equal(obs["achieved_goal"], info["achieved_goal_true"])
    np.testing.assert_allclose(obs["achieved_goal"], [*pose[:2], 1.0, 0.0], atol=1e-3)
    # a rest pose turned by a known yaw reads back as that yaw
    turned = env.push_env.obj.rest_pose(orientation, xy=(0.1, -0.2), yaw=0.7)
    np.testing.assert_allclose(env.planar_pose(turned), planar(0.1, -0.2, 0.7), atol=1e-12)
    env.close()


def test_object_leaving_the_workspace_truncates_and_does_not_terminate():
    """Leaving is a cut, not an end of the task: bootstrapping sees no reward for it."""
    env = make()
    env.reset(seed=0)
    scene = env.push_env.scene
    scene.client.resetBasePositionAndOrientation(scene.object_id, [0.7, 0.0, 0.06], [0, 0, 0, 1])
    obs, reward, terminated, truncated, info = env.step(np.zeros(3))
    assert terminated is False and truncated is True and info["object_out_of_workspace"] is True
    assert reward == -1.0
    assert env.compute_truncated(obs["achieved_goal"], obs["desired_goal"], info) is True
    assert env.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info) is False
    env.close()


def test_success_terminates_only_when_asked():
    for flag in (False, True):
        env = make(terminate_on_success=flag)
        env.reset(seed=0, options={"goal": (0.0, 0.0, 0.0)})  # the goal at the start
        _, reward, terminated, truncated, info = env.step(np.zeros(3))
        assert info["is_success"] == 1.0 and reward == 0.0
        assert terminated is flag and truncated is False
        env.close()
    with pytest.raises(ValueError, match="terminate_on_success"):
        make(terminate_on_success="yes")


def test_sb3_sees_a_workspace_exit_as_a_timeout():
    from stable_baselines3.common.vec_env import DummyVecEnv

    vec = DummyVecEnv([lambda: make()])
    vec.seed(0)
    vec.reset()
    scene = vec.envs[0].unwrapped.push_env.scene
    scene.client.resetBasePositionAndOrientation(scene.object_id, [0.7, 0.0, 0.06], [0, 0, 0, 1])
    _, _, dones, infos = vec.step(np.zeros((1, 3)))
    assert dones[0] and infos[0]["TimeLimit.truncated"] is True
    vec.close()


def test_bad_actions_raise_as_in_the_push_env():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or infinite"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="beyond"):
        env.step(np.array([0.02, 0.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    env.close()


def test_render_draws_the_goal_ghost():
    env = make(render_mode="rgb_array")
    env.reset(seed=0, options={"goal": (0.12, 0.0, 0.5)})
    image = env.render()
    assert image is not None and image.shape == (360, 480, 3) and image.dtype == np.uint8
    scene = env.unwrapped.push_env.scene
    assert len(scene.ghost_ids) == 1  # the goal
    scene.set_ghosts(None)
    plain = env.render()
    ghost = np.abs(image.astype(int) - plain.astype(int)).sum(axis=2) > 30
    assert ghost.sum() > 500
    # green, and translucent: the grey table shows through (an opaque ghost has red < 60)
    r, g, b = (np.median(image[..., c][ghost]) for c in range(3))
    assert g > r + 40 and g > b + 40 and r > 80
    env.close()


# ----------------------------------------------------------------- HER
def test_sb3_her_replay_buffer_learns_a_few_steps():
    from stable_baselines3 import SAC, HerReplayBuffer

    env = gym.make("push_envs/PushBoxGoal-v0")
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=160,  # HER samples only finished episodes (150 steps)
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=250)
    buffer = model.replay_buffer
    assert isinstance(buffer, HerReplayBuffer)
    batch = buffer.sample(64)
    assert batch.observations["desired_goal"].shape == (64, 4)
    assert set(np.unique(batch.rewards.numpy())) <= {0.0, -1.0}
    env.close()


@pytest.mark.parametrize("env_id", GOAL_ENV_IDS)
def test_the_finger_starts_low_and_clear_of_the_object(env_id):
    from push_envs.geometry import signed_distance_lower_bound
    from push_envs.poses import relative

    env = gym.make(env_id)
    base = env.unwrapped
    for seed in range(6):
        _, info = env.reset(seed=seed)
        finger = info["finger_pose"]
        assert finger[2] == pytest.approx(base.finger_height, abs=2e-3)  # held stiffly
        assert not info["contact"]
        local = relative(info["object_pose_true"], finger)[:3]
        gap = signed_distance_lower_bound(base.push_env.obj.parts, local[None])[0]
        assert gap > base.push_env.finger_geometry.tip_radius
    env.close()
    # None keeps the cone push's own start height
    env = gym.make(env_id, finger_height=None)
    _, info = env.reset(seed=0)
    assert info["finger_pose"][2] == pytest.approx(env.unwrapped.push_env.push.start[2], abs=2e-3)
    env.close()


def test_the_planning_cost_weighs_yaw_by_the_success_tolerances():
    from forward_models.planning.cost import SUCCESS_DISTANCE, SUCCESS_YAW, PushGoalCost

    assert SUCCESS_DISTANCE == PushGoalEnv.DISTANCE_THRESHOLD
    assert SUCCESS_YAW == pytest.approx(PushGoalEnv.YAW_THRESHOLD, abs=1e-15)
    assert PushGoalCost().yaw_length == pytest.approx(0.02 / np.deg2rad(15))
