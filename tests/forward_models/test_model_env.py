"""ModelEnv: a fitted forward model as a Gymnasium env (spaces, dynamics, errors, SB3)."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from numpy.typing import NDArray

import forward_models
from forward_models import BaseForwardModel, ModelEnv, NotFittedError, Stationary, StepResult
from forward_models.rollout import first_contact_mask
from push_envs import objects
from push_envs.data import PushContext, PushDataset
from push_envs.env import PushEnv
from push_envs.objects import ObjectSpec


class FollowFinger(BaseForwardModel):
    """Toy model: in contact, the object translates ``gain`` times as the finger does."""

    def __init__(self, *, gain: float = 1.0) -> None:
        self.gain = gain

    def _fit(self, dataset: PushDataset) -> None:
        pass

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> NDArray[np.float64]:
        out = object_pose.copy()
        out[:, :3] += self.gain * (finger_next[:, :3] - finger_pose[:, :3])
        return out


class Shift(BaseForwardModel):
    """Toy model without contact gating: every step adds ``dx`` to the object's x."""

    def __init__(self, *, dx: float = 0.0) -> None:
        self.dx = dx

    def _fit(self, dataset: PushDataset) -> None:
        pass

    def _rollout(self, pose0, finger, obj, n_samples, rng):
        out = np.repeat(pose0[:, None], finger.shape[1], axis=1)
        out[:, 1:, 0] += self.dx
        return out


def approach_actions(episode, n: int, speed: float = 0.008) -> np.ndarray:
    """``(n, 3)`` steps of ``speed`` m moving the finger straight at the object's centre."""
    d = episode.object_poses[0, :2] - episode.finger_poses[0, :2]
    a = np.zeros(3)
    a[:2] = speed * d / np.linalg.norm(d)
    return np.tile(a, (n, 1))


def run(env: ModelEnv, actions: np.ndarray, **reset_kwargs) -> np.ndarray:
    """The observations ``(len(actions)+1, 14)`` of one episode."""
    obs, _ = env.reset(**reset_kwargs)
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return np.array(out)


@pytest.fixture(scope="module")
def stationary(box_pushes):
    return Stationary().fit(box_pushes)


@pytest.fixture(scope="module")
def kdef(box_pushes):
    return forward_models.make("KDEF-Gq", bandwidth_scale=1.0).fit(box_pushes)


# ------------------------------------------------------------------------ spaces, checkers
def test_spaces_and_constants_match_push_env(stationary, box_pushes):
    env, real = ModelEnv(stationary, box_pushes), PushEnv("box")
    assert env.action_space == real.action_space
    assert env.observation_space == real.observation_space
    assert env.action_space.dtype == real.action_space.dtype == np.float64


def test_env_checkers_pass_stationary(stationary, box_pushes):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    gym_check_env(ModelEnv(stationary, box_pushes), skip_render_check=True)
    with warnings.catch_warnings():
        # SB3 recommends a [-1, 1] action box; the push env's is in metres on purpose
        warnings.simplefilter("ignore", UserWarning)
        sb3_check_env(ModelEnv(stationary, box_pushes))


# kept still on purpose: KDEF far from kernels
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
@pytest.mark.parametrize("sample", [False, True])
def test_env_checkers_pass_kdef(kdef, box_pushes, sample):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    gym_check_env(ModelEnv(kdef, box_pushes, sample=sample), skip_render_check=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        sb3_check_env(ModelEnv(kdef, box_pushes, sample=sample))


# ------------------------------------------------------------------------ dynamics
def test_reset_starts_from_a_recorded_push(stationary, box_pushes):
    env = ModelEnv(stationary, box_pushes)
    obs, info = env.reset(seed=0, options={"episode": 2})
    ep = box_pushes[2]
    np.testing.assert_array_equal(obs, np.concatenate([ep.finger_poses[0], ep.object_poses[0]]))
    assert info == {
        "step": 0,
        "object_pose": pytest.approx(ep.object_poses[0]),
        "episode_index": 2,
        "prediction_finite": True,
    }
    obs, info = env.reset(seed=5)
    i = info["episode_index"]
    assert 0 <= i < len(box_pushes)
    np.testing.assert_array_equal(obs[7:], box_pushes[i].object_poses[0])


def test_follow_finger_matches_predict_rollout(box_pushes):
    model = FollowFinger().fit(box_pushes)
    env = ModelEnv(model, box_pushes)
    ep = box_pushes[0]
    actions = approach_actions(ep, 12)
    observed = run(env, actions, seed=0, options={"episode": 0})
    finger = observed[:, :7]
    # the finger translates by the actions exactly, orientation kept
    np.testing.assert_allclose(finger[1:, :3] - finger[:-1, :3], actions, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(finger[:, 3:], np.tile(ep.finger_poses[0, 3:], (13, 1)))
    expected = model.predict_rollout(ep.object_poses[0], finger)
    np.testing.assert_allclose(observed[:, 7:], expected, rtol=0, atol=1e-12)
    # the push is not trivial: still before contact, then moving with the finger
    contact = first_contact_mask(ep.obj, observed[:, 7:], finger)
    first = int(np.argmax(contact))
    assert 0 < first < 11 and contact[first:].all()
    # (still up to the unit-quaternion normalisation of the model's outputs)
    still = np.tile(ep.object_poses[0], (first + 1, 1))
    np.testing.assert_allclose(observed[: first + 1, 7:], still, rtol=0, atol=1e-9)
    moved = observed[-1, 7:10] - observed[first, 7:10]
    np.testing.assert_allclose(moved, actions[first:].sum(axis=0), atol=1e-12)


def test_gating_is_the_rollouts(box_pushes):
    """After the first contact every step is predicted, in ModelEnv as in predict_rollout.

    Pushed three times as far as the finger moves, the object loses the finger after its
    first move; it keeps moving (the one-step model is asked at every step after the
    first touch, paper Section 8.3), and the episode is the rollout of its finger.
    """
    model = FollowFinger(gain=3.0).fit(box_pushes)
    ep = box_pushes[0]
    observed = run(ModelEnv(model, box_pushes), approach_actions(ep, 10), options={"episode": 0})
    finger = observed[:, :7]
    contact = first_contact_mask(ep.obj, observed[:, 7:], finger)
    first = int(np.argmax(contact))
    assert 0 < first < 8 and not contact[first + 1]
    moved = np.linalg.norm(np.diff(observed[:, 7:10], axis=0), axis=1)
    assert moved[first] > 0.02 and moved[first + 1] > 0.02
    np.testing.assert_array_equal(
        observed[:, 7:], model.predict_rollout(ep.object_poses[0], finger)
    )


@pytest.mark.parametrize("name", ["KDEF-Gq", "KDEF-GAEq", "LWPR-G", "Modular"])
def test_episodes_are_predict_rollout_of_their_finger(name, box_pushes):
    """Bitwise, with the contact gating, finger separation and one generator per episode."""
    params = (
        {"base": "KDEF-Gq", "base_params": {"bandwidth_scale": 1.0}} if name == "Modular" else {}
    )
    if name.startswith("KDEF"):
        params = {"bandwidth_scale": 1.0}
    if name.startswith("LWPR"):
        params = {"epochs": 1}
    model = forward_models.make(name, **params).fit(box_pushes)
    ep = box_pushes[0]
    actions = np.diff(ep.finger_poses[:41, :3], axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", forward_models.KeptStillWarning)  # far from kernels
        observed = run(ModelEnv(model, box_pushes), actions, seed=3, options={"episode": 0})
        expected = model.predict_rollout(observed[0, 7:], observed[:, :7])
    assert not np.array_equal(observed[-1, 7:], observed[0, 7:])  # the object moved
    np.testing.assert_array_equal(observed[:, 7:], expected)


def test_sampled_episodes_are_one_sample_of_predict_rollout(kdef, box_pushes):
    from gymnasium.utils import seeding

    actions = np.diff(box_pushes[0].finger_poses[:41, :3], axis=0)
    env = ModelEnv(kdef, box_pushes, sample=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", forward_models.KeptStillWarning)
        observed = run(env, actions, seed=11, options={"episode": 0})
        seed = int(seeding.np_random(11)[0].integers(2**63 - 1))  # the env's draw at reset
        expected = kdef.predict_rollout(
            observed[0, 7:], observed[:, :7], n_samples=1, random_state=seed
        )
    np.testing.assert_array_equal(observed[:, 7:], expected[0])


def test_a_step_kept_still_warns_at_the_callers_line(box_pushes):
    class Never(FollowFinger):
        def _step(self, object_pose, finger_pose, finger_next, obj, rng, sample):
            return StepResult(object_pose.copy(), np.ones(len(object_pose), dtype=bool))

    model = Never().fit(box_pushes)
    env = ModelEnv(model, box_pushes)
    env.reset(options={"episode": 0})
    actions = approach_actions(box_pushes[0], 12)
    with pytest.warns(forward_models.KeptStillWarning, match="Never: 1 predicted step") as got:
        for a in actions:
            env.step(a)
    assert {w.filename for w in got} == {__file__}


# kept still on purpose: KDEF far from kernels
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
def test_seeded_episodes_are_identical(kdef, box_pushes):
    # the recorded finger displacements, where the kernels support sampling
    actions = np.diff(box_pushes[0].finger_poses[:41, :3], axis=0)
    options = {"episode": 0}
    a = run(ModelEnv(kdef, box_pushes, sample=True), actions, seed=11, options=options)
    b = run(ModelEnv(kdef, box_pushes, sample=True), actions, seed=11, options=options)
    c = run(ModelEnv(kdef, box_pushes, sample=True), actions, seed=12, options=options)
    point = run(ModelEnv(kdef, box_pushes), actions, seed=12, options=options)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[-1, 7:], a[0, 7:])  # the object moved
    assert not np.allclose(a[-1, 7:], c[-1, 7:])  # the seed drives the draws
    assert not np.allclose(a[-1, 7:], point[-1, 7:])  # sampled, not the point estimate


def test_reward_and_termination_fns_are_used(stationary, box_pushes):
    calls = []

    def reward_fn(obs, action, next_obs):
        calls.append((obs, action, next_obs))
        return np.float32(next_obs[0] - obs[0])

    env = ModelEnv(
        stationary,
        box_pushes,
        reward_fn=reward_fn,
        termination_fn=lambda next_obs: np.bool_(
            next_obs[0] > box_pushes[1].finger_poses[0, 0] + 0.015
        ),
    )
    obs, _ = env.reset(options={"episode": 1})
    action = np.array([0.01, 0.0, 0.0])
    done = []
    for _ in range(3):
        _, reward, terminated, truncated, _ = env.step(action)
        assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
        assert reward == pytest.approx(0.01)
        done.append(terminated)
    assert done == [False, True, True]
    assert len(calls) == 3
    np.testing.assert_array_equal(calls[0][0], obs)
    np.testing.assert_array_equal(calls[0][1], action)


def test_default_reward_and_termination(box_pushes):
    env = ModelEnv(Shift(dx=0.25).fit(box_pushes), box_pushes)
    env.reset(options={"episode": 0})
    results = [env.step(np.zeros(3)) for _ in range(3)]
    assert [r[1] for r in results] == [0.0, 0.0, 0.0]
    assert [r[2] for r in results] == [False, False, True]  # x = 0.25, 0.5, 0.75
    nan_env = ModelEnv(Shift(dx=np.nan).fit(box_pushes), box_pushes)
    obs0, _ = nan_env.reset(options={"episode": 0})
    obs, _, terminated, _, info = nan_env.step(np.zeros(3))
    assert terminated and not info["prediction_finite"]
    np.testing.assert_array_equal(obs[7:], obs0[7:])  # the last finite pose


def test_truncation_at_max_episode_steps(stationary, box_pushes):
    env = ModelEnv(stationary, box_pushes, max_episode_steps=3)
    _, info = env.reset(seed=1)
    assert info["step"] == 0
    out = [env.step(np.zeros(3)) for _ in range(3)]
    assert [r[3] for r in out] == [False, False, True]
    assert [r[4]["step"] for r in out] == [1, 2, 3]
    env.reset()
    assert env.step(np.zeros(3))[3] is False


# ------------------------------------------------------------------------ errors
def test_bad_constructor_arguments(stationary, box_pushes):
    with pytest.raises(NotFittedError, match="not fitted"):
        ModelEnv(Stationary(), box_pushes)
    with pytest.raises(ValueError, match="PushDataset"):
        ModelEnv(stationary, list(box_pushes))
    with pytest.raises(ValueError, match="empty"):
        ModelEnv(stationary, PushDataset())
    with pytest.raises(ValueError, match="ForwardModel"):
        ModelEnv(object(), box_pushes)
    with pytest.raises(ValueError, match="density"):
        ModelEnv(stationary, box_pushes, sample=True)
    with pytest.raises(ValueError, match="max_episode_steps"):
        ModelEnv(stationary, box_pushes, max_episode_steps=0)
    with pytest.raises(ValueError, match="reward_fn"):
        ModelEnv(stationary, box_pushes, reward_fn=1.0)
    with pytest.raises(ValueError, match="obj"):
        ModelEnv(stationary, box_pushes, obj=[objects.get("box")])


def test_several_objects_need_obj(stationary, box_pushes):
    cylinder = dataclasses.replace(box_pushes[0], context=PushContext(objects.get("cylinder")))
    mixed = PushDataset((*box_pushes.episodes, cylinder))
    with pytest.raises(ValueError, match="pass obj="):
        ModelEnv(stationary, mixed)
    assert ModelEnv(stationary, mixed, obj="box").obj is box_pushes.obj


def test_bad_actions_and_options(stationary, box_pushes):
    env = ModelEnv(stationary, box_pushes)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))
    env.reset(seed=0)
    for action, message in [
        (np.zeros(2), "shape"),
        (np.array([np.nan, 0.0, 0.0]), "NaN or infinite"),
        (np.array([0.0, np.inf, 0.0]), "NaN or infinite"),
        (np.array([0.0, 0.0, 0.02]), "beyond"),
    ]:
        with pytest.raises(ValueError, match=message):
            env.step(action)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"push": None})
    for index in (-1, len(box_pushes), 1.0, True):
        with pytest.raises(ValueError, match="episode"):
            env.reset(options={"episode": index})


# ------------------------------------------------------------------------ stable-baselines3
def test_ppo_learns_in_model_env(stationary, box_pushes):
    from stable_baselines3 import PPO

    env = ModelEnv(stationary, box_pushes, reward_fn=lambda o, a, n: -float(np.sum(n[:3] ** 2)))
    agent = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
    agent.learn(total_timesteps=256)
    action, _ = agent.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action.astype(np.float64))
