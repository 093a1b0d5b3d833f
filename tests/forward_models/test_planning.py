"""MPPI and CEM over forward models: closed loops in a toy numpy world, the cost, the contract."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forward_models import NotFittedError, RolloutInfo, Stationary
from forward_models.base import BaseForwardModel
from forward_models.planning import (
    CEM,
    MAX_STEP,
    MPPI,
    PushGoalCost,
    colored_noise,
    shift_plans,
)
from push_envs.data import PushContext, PushDataset, PushEpisode
from push_envs.geometry import closest_points
from push_envs.objects import get as get_object
from push_envs.poses import planar_yaw, relative
from push_envs.scene import FINGER_TIP_RADIUS

BOX = get_object("box")  # 60 (x) x 80 (y) x 120 (z) mm
FINGER_Z = 0.03
PLANNERS = [MPPI, CEM]


class FollowFinger(BaseForwardModel):
    """Once the finger has touched it, the object translates exactly by the finger's step."""

    def __init__(self) -> None:
        pass

    def _fit(self, dataset: PushDataset) -> None:
        pass

    def _step(self, object_pose, finger_pose, finger_next, obj, rng, sample):
        out = object_pose.copy()
        out[:, :3] += finger_next[:, :3] - finger_pose[:, :3]
        return out


class PushOnly(FollowFinger):
    """A frictionless push: the touched object moves by the finger's step along the normal.

    Only a step into the object moves it: no pulling, no dragging sideways.
    """

    def _step(self, object_pose, finger_pose, finger_next, obj, rng, sample):
        out = object_pose.copy()
        _, distance, normal = closest_points(obj.parts, relative(object_pose, finger_pose)[:, :3])
        inward = -Rotation.from_quat(object_pose[:, 3:]).apply(normal)[:, :2]
        step = finger_next[:, :2] - finger_pose[:, :2]
        amount = np.maximum(np.einsum("ni,ni->n", step, inward), 0.0)
        amount[distance > FINGER_TIP_RADIUS + 1e-3] = 0.0
        out[:, :2] += amount[:, None] * inward
        return out


class Spy:
    """A ForwardModel wrapper recording every predict_rollout call."""

    def __init__(self, model: BaseForwardModel, *, is_density: bool = False) -> None:
        self.model = model
        self.is_density = is_density
        self.is_fitted = True
        self.objects_ = model.objects_
        self.terrain_ = model.terrain_
        self.calls: list[dict[str, Any]] = []

    def fit(self, dataset):
        return self

    def predict_rollout(self, object_pose0, finger_poses, **kwargs):
        self.calls.append(
            {"pose0": np.shape(object_pose0), "finger": np.shape(finger_poses), **kwargs}
        )
        kwargs.pop("n_samples", None)
        return self.model.predict_rollout(object_pose0, finger_poses, **kwargs)


class Anonymous:
    """A fitted forward model that does not say which object it was fitted on."""

    is_density = False
    is_fitted = True
    objects_ = ()
    terrain_ = None

    def fit(self, dataset):
        return self

    def predict_rollout(self, object_pose0, finger_poses, **kwargs):
        raise AssertionError("not called")


class PredictOnly:
    """Something with predict_rollout but none of a fitted model's attributes."""

    def predict_rollout(self, object_pose0, finger_poses, **kwargs):
        raise AssertionError("not called")


def _tiny_dataset() -> PushDataset:
    pose = BOX.rest_pose()
    finger = np.tile([-0.07, 0.0, FINGER_Z, 0.0, 0.0, 0.0, 1.0], (3, 1))
    objects = np.tile(pose, (3, 1))
    episode = PushEpisode(finger, objects, objects, np.zeros(3, bool), PushContext(obj=BOX))
    return PushDataset((episode,))


@pytest.fixture(scope="module")
def toy() -> FollowFinger:
    return FollowFinger().fit(_tiny_dataset())


@pytest.fixture(scope="module")
def push_only() -> PushOnly:
    return PushOnly().fit(_tiny_dataset())


def _finger(x: float, y: float) -> np.ndarray:
    return np.array([x, y, FINGER_Z, 0.0, 0.0, 0.0, 1.0])


def _closed_loop(planner, world, finger_xy, goal, steps, tolerance=0.02):
    """Run the planner against ``world`` (no PyBullet); steps taken to the goal, or None."""
    finger, pose = _finger(*finger_xy), BOX.rest_pose()
    actions = []
    for t in range(steps):
        action = planner.act(np.concatenate([finger, pose]), goal)
        assert action.shape == (3,) and action.dtype == np.float64
        assert np.abs(action).max() <= MAX_STEP and action[2] == 0.0
        actions.append(action)
        nxt = finger.copy()
        nxt[:3] += action
        # contact decided afresh at every step, as the model env does
        pose = world.predict_rollout(pose, np.stack([finger, nxt]))[-1]
        finger = nxt
        if np.linalg.norm(pose[:2] - np.asarray(goal)[:2]) < tolerance:
            return t + 1, np.array(actions)
    return None, np.array(actions)


# --------------------------------------------------------------------- closed loops
@pytest.mark.parametrize("planner_cls", PLANNERS)
@pytest.mark.parametrize(
    ("finger_xy", "goal"),
    [
        ((-0.07, 0.0), (0.12, 0.0, 0.0)),
        ((-0.07, 0.0), (0.08, 0.08, 0.0)),
        ((0.0, -0.08), (-0.05, 0.1, 0.3)),
    ],
)
def test_reaches_the_goal_in_a_toy_world(toy, planner_cls, finger_xy, goal):
    steps, _ = _closed_loop(planner_cls(toy, seed=0), toy, finger_xy, goal, steps=60)
    assert steps is not None and steps <= 60


@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_goes_around_the_object_when_the_goal_is_behind_it(push_only, planner_cls):
    # the finger starts on the goal's side and the object cannot be pulled
    steps, actions = _closed_loop(
        planner_cls(push_only, seed=0), push_only, (-0.07, 0.0), (-0.15, 0.0, 0.0), steps=100
    )
    assert steps is not None
    assert (-0.07 + np.cumsum(actions[:, 0])).max() > 0.03  # past the box's far (+x) face


# --------------------------------------------------------------------- determinism
@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_the_same_seed_gives_bitwise_identical_actions(toy, planner_cls):
    goal = (0.1, 0.05, 0.0)
    _, a = _closed_loop(planner_cls(toy, seed=3), toy, (-0.07, 0.0), goal, steps=8, tolerance=0)
    _, b = _closed_loop(planner_cls(toy, seed=3), toy, (-0.07, 0.0), goal, steps=8, tolerance=0)
    _, c = _closed_loop(planner_cls(toy, seed=4), toy, (-0.07, 0.0), goal, steps=8, tolerance=0)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_reset_clears_the_warm_start_and_reseeds(toy, planner_cls):
    obs = np.concatenate([_finger(-0.07, 0.0), BOX.rest_pose()])
    goal = (0.1, 0.0, 0.0)
    planner = planner_cls(toy, seed=5)
    first = [planner.act(obs, goal) for _ in range(3)]
    planner.reset(seed=5)
    again = [planner.act(obs, goal) for _ in range(3)]
    assert np.array_equal(first, again)


# --------------------------------------------------------------------- model calls
@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_each_iteration_is_one_batched_rollout(toy, planner_cls):
    spy = Spy(toy)
    planner = planner_cls(spy, horizon=6, n_candidates=16, n_iterations=2, seed=0)
    obs = np.concatenate([_finger(-0.07, 0.0), BOX.rest_pose()])
    for _ in range(3):
        planner.act(obs, (0.1, 0.0, 0.0))
    assert len(spy.calls) == 3 * 2
    assert planner.stats.model_calls == 6 and planner.stats.rollouts == 6 * 16
    assert planner.stats.control_steps == 3 and planner.stats.optimisations == 3
    for call in spy.calls:
        assert call["pose0"] == (7,) and call["finger"] == (16, 7, 7)
        assert call["return_info"] is True and call.get("n_samples") is None


@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_replan_every_executes_several_steps_of_one_plan(toy, planner_cls):
    spy = Spy(toy)
    planner = planner_cls(spy, horizon=8, n_candidates=8, n_iterations=1, replan_every=3, seed=0)
    obs = np.concatenate([_finger(-0.07, 0.0), BOX.rest_pose()])
    actions = [planner.act(obs, (0.1, 0.0, 0.0)) for _ in range(3)]
    assert len(spy.calls) == 1
    assert np.array_equal(np.array(actions), planner.last_plan[:3])
    planner.act(obs, (0.1, 0.0, 0.0))
    assert len(spy.calls) == 2


def test_a_density_model_gets_its_arg_max_and_a_seed_from_the_planner(toy):
    runs = []
    for _ in range(2):
        spy = Spy(toy, is_density=True)
        CEM(spy, horizon=5, n_candidates=8, n_elites=2, n_iterations=2, seed=1).act(
            np.concatenate([_finger(-0.07, 0.0), BOX.rest_pose()]), (0.1, 0.0, 0.0)
        )
        assert all(c.get("n_samples") is None for c in spy.calls)
        runs.append([c["random_state"] for c in spy.calls])
    assert all(isinstance(s, int) for s in runs[0]) and runs[0] == runs[1]


@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_inspection_attributes(toy, planner_cls):
    planner = planner_cls(toy, horizon=7, n_candidates=10, seed=0)
    assert planner.last_plan is None
    planner.act(np.concatenate([_finger(-0.07, 0.0), BOX.rest_pose()]), (0.1, 0.0, 0.0))
    assert planner.last_plan.shape == (7, 3) and np.all(planner.last_plan[:, 2] == 0)
    assert np.abs(planner.last_plan).max() <= MAX_STEP
    assert np.isfinite(planner.last_cost)
    assert planner.last_cost == pytest.approx(sum(planner.last_terms.values()))
    assert set(planner.last_terms) >= {"goal", "contact", "prepush", "unsupported"}


def test_works_with_a_model_that_never_moves_the_object():
    model = Stationary().fit(_tiny_dataset())
    planner = MPPI(model, seed=0)
    action = planner.act(np.concatenate([_finger(-0.07, 0.0), BOX.rest_pose()]), (0.1, 0.0, 0.0))
    assert action[0] > 0  # contact and pre-push terms draw the finger to the object


# --------------------------------------------------------------------- goal-env observations
@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_goal_env_dict_observations(toy, planner_cls):
    finger, pose = _finger(-0.07, 0.0), BOX.rest_pose()
    yaw = 0.4
    obs = {
        "observation": np.concatenate([finger, pose]),
        "achieved_goal": np.array([0.0, 0.0, 1.0, 0.0]),
        "desired_goal": np.array([0.1, 0.05, np.cos(yaw), np.sin(yaw)]),
    }
    from_dict = planner_cls(toy, seed=2).act(obs)
    from_vector = planner_cls(toy, seed=2).act(obs["observation"], (0.1, 0.05, yaw))
    np.testing.assert_allclose(from_dict, from_vector, atol=1e-15)
    # goal= overrides desired_goal
    overridden = planner_cls(toy, seed=2).act(obs, goal=(-0.1, 0.0, 0.0))
    assert not np.allclose(overridden, from_dict)


# --------------------------------------------------------------------- the cost
def _pose(x, y, yaw=0.0, z=0.06):
    return np.array([x, y, z, *Rotation.from_euler("z", yaw).as_quat()])


def _traj(*poses):
    return np.stack(poses)[None]  # (1, T+1, 7)


def test_a_pose_at_the_goal_costs_only_the_action_and_contact_terms():
    cost = PushGoalCost()
    goal = np.array([0.1, 0.0, 0.3])
    at_goal = _pose(0.1, 0.0, 0.3)
    objects = _traj(at_goal, at_goal, at_goal)
    # the finger 1 cm from the box's -x face (rotated with the box), moving 5 mm then 0
    direction = np.array([np.cos(0.3), np.sin(0.3)])
    start = at_goal[:2] - direction * (0.03 + FINGER_TIP_RADIUS + 0.015)
    fingers = [
        np.array([*(start + direction * s), FINGER_Z, 0, 0, 0, 1]) for s in (0, 0.005, 0.005)
    ]
    terms = cost.terms(objects, _traj(*fingers), goal, None, obj=BOX)
    assert terms["action"][0] == pytest.approx(0.005**2)
    assert terms["contact"][0] == pytest.approx(cost.contact_weight * 0.01)
    for name in ("goal", "running", "prepush", "penetration", "unsupported"):
        assert terms[name][0] == pytest.approx(0.0, abs=1e-12), name
    total = cost(objects, _traj(*fingers), goal, None, obj=BOX)
    assert total[0] == pytest.approx(0.005**2 + cost.contact_weight * 0.01)


@pytest.mark.parametrize(
    ("yaw_deg", "goal_yaw_deg", "error_deg"), [(359.0, 0.0, 1.0), (-179.0, 179.0, 2.0)]
)
def test_yaw_errors_wrap_around(yaw_deg, goal_yaw_deg, error_deg):
    cost = PushGoalCost()
    pose = _pose(0.1, 0.0, np.deg2rad(yaw_deg))
    objects, fingers = _traj(pose, pose), _traj(_finger(-0.2, 0.0), _finger(-0.2, 0.0))
    goal = np.array([0.1, 0.0, np.deg2rad(goal_yaw_deg)])
    terms = cost.terms(objects, fingers, goal, None, obj=BOX)
    assert terms["goal"][0] == pytest.approx(cost.yaw_length * np.deg2rad(error_deg))
    # a position-only goal ignores the yaw
    plain = cost.terms(objects, fingers, goal[:2], None, obj=BOX)
    assert plain["goal"][0] == pytest.approx(0.0, abs=1e-12)


def test_unsupported_steps_cost_the_configured_penalty_each():
    cost = PushGoalCost(unsupported_weight=0.02)
    objects = np.repeat(_traj(_pose(0.0, 0.0), _pose(0.0, 0.0)), 2, axis=0)
    fingers = np.repeat(_traj(_finger(-0.05, 0.0), _finger(-0.045, 0.0)), 2, axis=0)
    goal = np.array([0.1, 0.0, 0.0])
    info = RolloutInfo(unsupported_steps=np.array([0, 3]))
    costs = cost(objects, fingers, goal, info, obj=BOX)
    assert costs[1] - costs[0] == pytest.approx(3 * 0.02)


def test_table_penetration_beyond_the_tolerance_is_penalised():
    cost = PushGoalCost()
    fingers = _traj(_finger(-0.2, 0.0), _finger(-0.2, 0.0))
    goal = np.array([0.1, 0.0, 0.0])
    resting = cost.terms(_traj(_pose(0, 0), _pose(0, 0)), fingers, goal, None, obj=BOX)
    slight = cost.terms(_traj(_pose(0, 0), _pose(0, 0, z=0.058)), fingers, goal, None, obj=BOX)
    sunk = cost.terms(_traj(_pose(0, 0), _pose(0, 0, z=0.05)), fingers, goal, None, obj=BOX)
    assert resting["penetration"][0] == 0.0 and slight["penetration"][0] == 0.0
    expected = cost.penetration_weight * (0.01 - cost.penetration_tolerance)
    assert sunk["penetration"][0] == pytest.approx(expected)


def test_the_pre_push_point_is_behind_the_object_opposite_the_goal():
    cost = PushGoalCost()
    goal = np.array([0.0, 0.15, 0.0])  # +y: the pre-push point is behind the -y face
    objects = _traj(_pose(0, 0), _pose(0, 0))
    behind = _finger(0.0, -(0.04 + FINGER_TIP_RADIUS))
    terms = cost.terms(objects, _traj(behind, behind), goal, None, obj=BOX)
    assert terms["prepush"][0] == pytest.approx(0.0, abs=1e-12)
    assert terms["contact"][0] == pytest.approx(0.0, abs=1e-12)
    front = _finger(0.0, 0.04 + FINGER_TIP_RADIUS)
    terms = cost.terms(objects, _traj(front, front), goal, None, obj=BOX)
    assert terms["prepush"][0] == pytest.approx(
        cost.prepush_weight * 2 * (0.04 + FINGER_TIP_RADIUS)
    )


def test_yaw_is_measured_from_the_rest_orientation():
    cylinder = get_object("cylinder")
    rest = cylinder.orientation("side")
    turned = (Rotation.from_euler("z", 0.7) * Rotation.from_quat(rest)).as_quat()
    pose = np.array([0, 0, 0.04, *turned])
    assert planar_yaw(pose, rest) == pytest.approx(0.7)
    assert planar_yaw(np.array([0, 0, 0.04, *rest]), rest) == pytest.approx(0.0, abs=1e-12)


def test_bad_cost_weights():
    with pytest.raises(ValueError, match="contact_weight"):
        PushGoalCost(contact_weight=-1.0)
    with pytest.raises(ValueError, match="prepush_fade"):
        PushGoalCost(prepush_fade=0.0)


# --------------------------------------------------------------------- sampling
def test_colored_noise_is_seeded_unit_variance_and_smoother_with_beta():
    rng = np.random.default_rng(0)
    white = colored_noise(0.0, (2000, 15, 2), rng)
    red = colored_noise(2.0, (2000, 15, 2), np.random.default_rng(0))
    assert red.shape == (2000, 15, 2)
    assert np.array_equal(red, colored_noise(2.0, (2000, 15, 2), np.random.default_rng(0)))
    assert white.std() == pytest.approx(1.0, rel=0.05)
    assert red.std() == pytest.approx(1.0, rel=0.15)

    def lag1(x):
        return np.mean(x[:, 1:] * x[:, :-1]) / np.mean(x * x)

    assert abs(lag1(white)) < 0.05 and lag1(red) > 0.5


def test_shift_plans():
    plans = np.arange(12.0).reshape(2, 3, 2)
    shifted = shift_plans(plans, 1)
    assert np.array_equal(shifted[:, :2], plans[:, 1:]) and np.all(shifted[:, 2] == 0)
    assert np.all(shift_plans(plans, 5) == 0)


# --------------------------------------------------------------------- bad input
@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_an_unfitted_model_is_refused(planner_cls):
    with pytest.raises(NotFittedError, match=r"fit\(dataset\)"):
        planner_cls(FollowFinger())
    assert issubclass(NotFittedError, ValueError)


@pytest.mark.parametrize("planner_cls", PLANNERS)
@pytest.mark.parametrize("name", ["horizon", "n_candidates", "n_iterations", "replan_every"])
def test_counts_below_one_are_refused(toy, planner_cls, name):
    with pytest.raises(ValueError, match=name):
        planner_cls(toy, **{name: 0})


def test_other_bad_parameters(toy):
    with pytest.raises(ValueError, match="n_elites"):
        CEM(toy, n_candidates=8, n_elites=9)
    with pytest.raises(ValueError, match="replan_every"):
        MPPI(toy, horizon=4, replan_every=5)
    with pytest.raises(ValueError, match="temperature"):
        MPPI(toy, temperature=0.0)
    with pytest.raises(ValueError, match=r"Anonymous was fitted on \[\]: pass obj="):
        MPPI(Anonymous())
    with pytest.raises(ValueError, match="max_step"):
        CEM(toy, max_step=0.0)


@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_a_model_without_the_fitted_attributes_is_refused(planner_cls):
    with pytest.raises(ValueError, match=r"FittedForwardModel.*got PredictOnly"):
        planner_cls(PredictOnly())
    with pytest.raises(ValueError, match="got list"):
        planner_cls([])


@pytest.mark.parametrize("planner_cls", PLANNERS)
def test_bad_observations_and_goals(toy, planner_cls):
    planner = planner_cls(toy, seed=0)
    obs = np.concatenate([_finger(-0.07, 0.0), BOX.rest_pose()])
    goal = (0.1, 0.0, 0.0)
    nan_obs = obs.copy()
    nan_obs[8] = np.nan
    cases = [
        ((nan_obs, goal), "observation contains NaN"),
        ((obs[:13], goal), r"observation has shape \(13,\)"),
        ((obs, (np.nan, 0.0, 0.0)), "goal contains NaN"),
        ((obs, (0.7, 0.0, 0.0)), "workspace"),
        ((obs, (0.1, 0.0, 0.0, 1.0, 2.0)), "goal has shape"),
        ((obs, None), "goal is required"),
        (({"observation": obs}, None), "desired_goal"),
        (({"desired_goal": np.array([0.1, 0, 1, 0])}, None), "'observation'"),
    ]
    for args, message in cases:
        with pytest.raises(ValueError, match=message):
            planner.act(*args)
    assert planner.stats.model_calls == 0
