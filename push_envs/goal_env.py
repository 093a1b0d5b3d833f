"""Push-to-goal environments: push the object to a goal pose on the table.

They follow Gymnasium-Robotics' goal-conditioned convention (a ``Dict`` observation with
``observation``, ``achieved_goal`` and ``desired_goal``, and a vectorised
``compute_reward``), so Stable-Baselines3's ``HerReplayBuffer`` works with them unchanged.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from push_envs.cone import ConePush
from push_envs.contact import finger_gap
from push_envs.env import PushEnv
from push_envs.objects import ObjectSpec
from push_envs.poses import planar_yaw, wrap_angle
from push_envs.reality import RealityProfile
from push_envs.rendering import Camera
from push_envs.scene import FINGER_TIP_RADIUS
from push_envs.terrain import Terrain
from push_envs.validation import check_choice, check_scalar

__all__ = ["REWARD_TYPES", "PushGoalEnv"]

REWARD_TYPES = ("sparse", "dense")
FINGER_HEIGHT = 0.025
"""Default height (m) of the finger tip centre at the start: low, so a push slides the
object rather than toppling it (the tip's radius is 15 mm)."""
_RESET_OPTIONS = ("goal", "push")


def _goal_errors(
    achieved_goal: npt.ArrayLike, desired_goal: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and absolute yaw error (rad, in ``[0, pi]``), shape ``(...,)`` each.

    Args:
        achieved_goal: ``(..., 4)`` planar poses ``[x, y, cos(yaw), sin(yaw)]``.
        desired_goal: ``(..., 4)`` planar poses, broadcastable against ``achieved_goal``.
    """
    a = np.asarray(achieved_goal, dtype=np.float64)
    d = np.asarray(desired_goal, dtype=np.float64)
    position_error = np.linalg.norm(a[..., :2] - d[..., :2], axis=-1)
    # the angle between the two headings, from their (cos, sin): no wrapping needed
    sin_diff = a[..., 3] * d[..., 2] - a[..., 2] * d[..., 3]
    cos_diff = a[..., 2] * d[..., 2] + a[..., 3] * d[..., 3]
    return position_error, np.abs(np.arctan2(sin_diff, cos_diff))


def _planar_goal(x: float, y: float, yaw: float) -> np.ndarray:
    """The goal vector ``(4,)`` ``[x, y, cos(yaw), sin(yaw)]`` of a planar pose."""
    return np.array([x, y, np.cos(yaw), np.sin(yaw)])


# dict[str, Any], not dict[str, np.ndarray]: gymnasium types spaces.Dict as Space[dict[str, Space]]
class PushGoalEnv(gym.Env[dict[str, Any], np.ndarray]):
    """Push an object with a finger to a goal position and heading on the table.

    ## Description
    The scene, the object library, the reality profiles, the terrain and the finger control
    are those of :class:`~push_envs.env.PushEnv` (which this env runs inside it, as
    ``env.unwrapped.push_env``). Instead of replaying a planned push, an agent moves the
    finger freely to bring the object within ``distance_threshold`` (2 cm) and
    ``yaw_threshold`` (15 degrees) of a goal pose drawn at every reset. The observation
    follows Gymnasium-Robotics' goal-conditioned convention, so ``compute_reward`` can
    relabel goals (hindsight experience replay, e.g. SB3's ``HerReplayBuffer``).

    The *yaw* of an object pose is the angle about the table's z axis of its rotation
    relative to its rest orientation (the z angle of intrinsic z-y-x Euler angles of
    ``R @ R_rest.T``): exactly its heading while it slides flat, 0 at the start.

    ## Action Space
    ``Box(-0.01, 0.01, (3,), float64)``, as :class:`~push_envs.env.PushEnv`.

    | index | action | unit |
    |---|---|---|
    | 0-2 | finger tip displacement along x, y, z of frame O | m per step (1/15 s) |

    NaN, infinite, out-of-bounds or wrongly shaped actions raise ``ValueError``.

    ## Observation Space
    ``Dict`` of three ``float64`` boxes:

    | key | shape | content | unit |
    |---|---|---|---|
    | ``observation`` | (14,) | :class:`~push_envs.env.PushEnv`'s: finger pose, observed object pose ``[x, y, z, qx, qy, qz, qw]`` each | m, - |
    | ``achieved_goal`` | (4,) | observed object planar pose ``[x, y, cos(yaw), sin(yaw)]`` | m, - |
    | ``desired_goal`` | (4,) | goal planar pose ``[x, y, cos(yaw), sin(yaw)]`` | m, - |

    With ``reality="realistic"`` the observed object pose (and so ``achieved_goal``)
    carries tracking noise (2 mm, 1 degree); ``info["achieved_goal_true"]`` is the same
    vector from the true pose.

    ## Rewards
    ``compute_reward(achieved_goal, desired_goal, info)``, vectorised over leading batch
    dimensions and independent of ``info``, with position error ``d`` (m) and absolute
    yaw error ``e`` (rad):

    - ``"sparse"`` (default): ``0`` on success (``d <= distance_threshold`` and
      ``e <= yaw_threshold``), ``-1`` otherwise.
    - ``"dense"``: ``-(d + YAW_LENGTH * e)``, with ``YAW_LENGTH = 0.05`` m per rad (a
      45-degree error costs as much as a 3.9 cm one).

    The reward of :meth:`step` is computed from the *observed* ``achieved_goal``, so that
    rewards relabelled in hindsight from stored observations agree with the ones the
    agent got.

    ## Success
    ``info["is_success"]`` (``1.0`` or ``0.0``, as Gymnasium-Robotics' Fetch) uses the
    *true* object pose (``info["achieved_goal_true"]``), so a benchmark scores what the
    object did rather than what the tracker saw. In ``reality="ideal"`` the two coincide;
    in ``"realistic"`` they may disagree within the tracking noise near the thresholds.
    ``info["position_error"]`` (m) and ``info["yaw_error"]`` (rad) are the true errors.

    ## Starting State
    The object rests at the origin in its rest orientation (settled for 0.4 s), as in
    :class:`~push_envs.env.PushEnv`. The finger is at the start of a random cone push
    drawn from ``np_random`` (on the ``push_side`` of the object), lowered to
    ``finger_height`` (25 mm: a push there slides the object instead of toppling it) and
    backed off along the push until at least 1 cm clear of the object. The goal
    is drawn from ``np_random``: at a distance uniform in ``goal_distance`` (8-20 cm) from
    the object's start position in a uniformly random direction, with a yaw change uniform
    within ``+/-max_yaw_change`` (45 degrees). ``options={"goal": (x, y, yaw)}`` (m, m,
    rad) sets the goal instead; ``x`` and ``y`` must lie within ``+/-(WORKSPACE -
    GOAL_MARGIN)`` = 0.5 m. ``options={"push": push}`` sets the cone push whose start is
    the finger's start.

    ## Episode End
    Truncation after 150 steps (10 s at 15 Hz) through ``gym.make``'s time limit, and
    truncation when the object leaves the 1.2 m square around the origin or falls below
    the ground (``info["object_out_of_workspace"]``, what ``compute_truncated`` returns):
    leaving is not an end of the task, so an agent that bootstraps through truncations
    (SB3's ``TimeLimit.truncated``) gains nothing by shoving the object away to end its -1
    rewards early. Success does not end an episode, as in Fetch, unless
    ``terminate_on_success=True`` (as panda-gym's tasks): then ``compute_terminated``
    returns ``is_success``; otherwise it is always ``False``.

    ## Info
    The same keys at reset and at every step: :class:`~push_envs.env.PushEnv`'s
    (``object_pose_true`` (7,), ``finger_pose`` (7,), ``contact``, ``step``,
    ``object_table_friction``) and ``achieved_goal_true`` (4,), ``position_error`` (m),
    ``yaw_error`` (rad), ``is_success`` and ``object_out_of_workspace``.

    ## Arguments
    | argument | default | description |
    |---|---|---|
    | ``object_name`` | set by the id | library object (``push_envs.objects.names()``) |
    | ``obj`` | ``None`` | a custom ``ObjectSpec`` pushed instead (any id) |
    | ``reality`` | ``"ideal"`` | ``"ideal"`` or ``"realistic"`` |
    | ``push_side`` | ``"any"`` | side the finger starts on: ``"front"``, ``"back"``, ``"any"``, or an L's ``"forward"``/``"backward"`` |
    | ``terrain`` | ``"flat"`` | ``"flat"`` or ``"uneven"`` (ramp and bumps) |
    | ``orientation`` | ``None`` | rest orientation name (e.g. ``"side"``) or quaternion |
    | ``render_mode`` | ``None`` | ``None`` or ``"rgb_array"`` (the goal drawn as a ghost) |
    | ``camera`` | ``Camera()`` | the rendering camera |
    | ``reward_type`` | ``"sparse"`` | ``"sparse"`` or ``"dense"`` |
    | ``distance_threshold`` | ``0.02`` | success position tolerance (m) |
    | ``yaw_threshold`` | ``deg2rad(15)`` | success yaw tolerance (rad) |
    | ``goal_distance`` | ``(0.08, 0.20)`` | range of the random goal's distance (m) |
    | ``max_yaw_change`` | ``deg2rad(45)`` | half-range of the random goal's yaw change (rad) |
    | ``finger_height`` | ``0.025`` | finger tip centre height at the start (m); ``None``: the cone push's own |
    | ``terminate_on_success`` | ``False`` | end the episode (terminated) on success |

    ## Version History
    - v0: initial release.
    """

    metadata = PushEnv.metadata

    DISTANCE_THRESHOLD = 0.02
    """Default success tolerance on the position (m)."""
    YAW_THRESHOLD = float(np.deg2rad(15.0))
    """Default success tolerance on the yaw (rad)."""
    YAW_LENGTH = 0.05
    """Length (m per rad) that turns a yaw error into a distance in the dense reward."""
    GOAL_MARGIN = 0.1
    """Goals keep this far (m) inside the push env's workspace, so they are reachable."""
    START_CLEARANCE = 0.01
    """Least gap (m) between the finger tip and the object at the start."""

    def __init__(
        self,
        object_name: str = "box",
        *,
        obj: ObjectSpec | None = None,
        reality: str | RealityProfile = "ideal",
        push_side: str = "any",
        terrain: str | Terrain = "flat",
        orientation: str | npt.ArrayLike | None = None,
        render_mode: str | None = None,
        camera: Camera | None = None,
        reward_type: str = "sparse",
        distance_threshold: float = DISTANCE_THRESHOLD,
        yaw_threshold: float = YAW_THRESHOLD,
        goal_distance: tuple[float, float] = (0.08, 0.20),
        max_yaw_change: float = float(np.deg2rad(45.0)),
        finger_height: float | None = FINGER_HEIGHT,
        terminate_on_success: bool = False,
    ) -> None:
        self.reward_type = check_choice(reward_type, "reward_type", REWARD_TYPES)
        if not isinstance(terminate_on_success, (bool, np.bool_)):
            raise ValueError(
                f"terminate_on_success must be True or False, got {terminate_on_success!r}"
            )
        self.terminate_on_success = bool(terminate_on_success)
        self.distance_threshold = check_scalar(
            distance_threshold,
            "distance_threshold",
            float,
            min_val=0.0,
            include_boundaries="neither",
        )
        self.yaw_threshold = check_scalar(
            yaw_threshold,
            "yaw_threshold",
            float,
            min_val=0.0,
            max_val=np.pi,
            include_boundaries="right",
        )
        if not isinstance(goal_distance, (tuple, list)) or len(goal_distance) != 2:
            raise ValueError(
                f"goal_distance must be a pair (low, high) in m, got {goal_distance!r}"
            )
        low = check_scalar(goal_distance[0], "goal_distance[0]", float, min_val=0.0)
        high = check_scalar(
            goal_distance[1], "goal_distance[1]", float, min_val=low, max_val=self.goal_limit
        )
        self.goal_distance = (low, high)
        self.max_yaw_change = check_scalar(
            max_yaw_change, "max_yaw_change", float, min_val=0.0, max_val=np.pi
        )
        self.finger_height = (
            None
            if finger_height is None
            else check_scalar(finger_height, "finger_height", float, min_val=FINGER_TIP_RADIUS)
        )
        self.push_env = PushEnv(
            object_name,
            obj=obj,
            reality=reality,
            push_side=push_side,
            terrain=terrain,
            orientation=orientation,
            render_mode=render_mode,
            camera=camera,
        )
        self.render_mode = self.push_env.render_mode
        # yaw is measured from the rest orientation (push_envs.poses.planar_yaw)
        self._rest_quaternion = np.asarray(self.push_env.obj.orientation(orientation))

        self.action_space = self.push_env.action_space
        low_goal = np.array([-10.0, -10.0, -1.0, -1.0])
        self.observation_space = spaces.Dict(
            {
                "observation": self.push_env.observation_space,
                "achieved_goal": spaces.Box(low_goal, -low_goal, shape=(4,), dtype=np.float64),
                "desired_goal": spaces.Box(low_goal, -low_goal, shape=(4,), dtype=np.float64),
            }
        )
        self._goal = np.zeros(3)

    # ----------------------------------------------------------------- goals
    @property
    def goal_limit(self) -> float:
        """Largest ``|x|`` and ``|y|`` (m) of a goal position."""
        return PushEnv.WORKSPACE - self.GOAL_MARGIN

    @property
    def goal_pose(self) -> np.ndarray:
        """The current goal ``(3,)``: ``[x, y, yaw]`` (m, m, rad)."""
        return self._goal.copy()

    def planar_pose(self, pose: npt.ArrayLike) -> np.ndarray:
        """The goal vector ``(4,)`` ``[x, y, cos(yaw), sin(yaw)]`` of an object pose ``(7,)``."""
        p = np.asarray(pose, dtype=np.float64)
        return _planar_goal(p[0], p[1], float(planar_yaw(p, self._rest_quaternion)))

    def _draw_goal(self, start: np.ndarray) -> np.ndarray:
        x, y, cos_yaw, sin_yaw = start
        direction = self.np_random.uniform(-np.pi, np.pi)
        distance = self.np_random.uniform(*self.goal_distance)
        yaw = np.arctan2(sin_yaw, cos_yaw) + self.np_random.uniform(
            -self.max_yaw_change, self.max_yaw_change
        )
        return np.array(
            [
                x + distance * np.cos(direction),
                y + distance * np.sin(direction),
                wrap_angle(yaw),
            ]
        )

    def _checked_goal(self, goal: Any) -> np.ndarray:
        try:
            values = np.asarray(goal, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"options['goal'] must be 3 numbers (x, y, yaw) in m, m, rad, got {goal!r}"
            ) from None
        if values.shape != (3,):
            raise ValueError(
                f"options['goal'] must be 3 numbers (x, y, yaw) in m, m, rad, got shape {values.shape}"
            )
        limit = self.goal_limit  # the workspace less a margin
        x, y = (
            check_scalar(
                values[i].item(), f"options['goal'] {axis}", float, min_val=-limit, max_val=limit
            )
            for i, axis in enumerate("xy")
        )
        yaw = check_scalar(values[2].item(), "options['goal'] yaw", float)
        return np.array([x, y, wrap_angle(yaw)])

    # ----------------------------------------------------------------- goal-env API
    def compute_reward(
        self, achieved_goal: npt.ArrayLike, desired_goal: npt.ArrayLike, info: Any
    ) -> float | npt.NDArray[np.float64]:
        """Rewards of reaching ``achieved_goal`` when ``desired_goal`` was wanted.

        Args:
            achieved_goal: ``(..., 4)`` planar poses ``[x, y, cos(yaw), sin(yaw)]``.
            desired_goal: ``(..., 4)`` planar poses (broadcastable).
            info: ignored (accepted for the goal-env convention: a dict or a batch of them).

        Returns:
            A ``float`` for unbatched goals, otherwise ``(...,)`` float64: ``0`` / ``-1``
            (sparse) or ``-(position error + YAW_LENGTH * yaw error)`` (dense).
        """
        position_error, yaw_error = _goal_errors(achieved_goal, desired_goal)
        if self.reward_type == "sparse":
            success = (position_error <= self.distance_threshold) & (
                yaw_error <= self.yaw_threshold
            )
            reward = -(~success).astype(np.float64)
        else:
            reward = -(position_error + self.YAW_LENGTH * yaw_error)
        return float(reward) if reward.ndim == 0 else reward

    def compute_terminated(
        self, achieved_goal: npt.ArrayLike, desired_goal: npt.ArrayLike, info: dict[str, Any]
    ) -> bool:
        """Whether the task ended: on success with ``terminate_on_success``, else never."""
        return bool(self.terminate_on_success and info["is_success"])

    def compute_truncated(
        self, achieved_goal: npt.ArrayLike, desired_goal: npt.ArrayLike, info: dict[str, Any]
    ) -> bool:
        """Whether the episode is cut short: the object left the workspace or fell.

        The ``TimeLimit`` wrapper of ``gym.make`` truncates at 150 steps besides.
        """
        return bool(info["object_out_of_workspace"])

    # ----------------------------------------------------------------- gym API
    def _outputs(
        self, observation: np.ndarray, info: dict[str, Any], out_of_workspace: bool
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        desired = _planar_goal(*self._goal)
        achieved_true = self.planar_pose(info["object_pose_true"])
        position_error, yaw_error = _goal_errors(achieved_true, desired)
        success = position_error <= self.distance_threshold and yaw_error <= self.yaw_threshold
        info = {
            **info,
            "achieved_goal_true": achieved_true,
            "position_error": float(position_error),
            "yaw_error": float(yaw_error),
            "is_success": float(success),
            "object_out_of_workspace": out_of_workspace,
        }
        obs = {
            "observation": observation,
            "achieved_goal": self.planar_pose(observation[7:]),
            "desired_goal": desired,
        }
        return obs, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode; returns the ``Dict`` observation and the info dict.

        Args:
            seed: seeds ``np_random``, the one source of randomness of the episode.
            options: ``{"goal": (x, y, yaw)}`` (m, m, rad) sets the goal; ``{"push":
                ConePush}`` sets the push whose start is the finger's start.

        Raises:
            ValueError: an unknown option or an invalid goal.
        """
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - set(_RESET_OPTIONS)
        if unknown:
            raise ValueError(
                f"unknown reset options {sorted(unknown)}; valid: {list(_RESET_OPTIONS)}"
            )
        goal = self._checked_goal(options["goal"]) if "goal" in options else None
        # one generator for the scene, the observation noise and the goal: a seed fixes all
        self.push_env.np_random = self.np_random
        push = options.get("push")
        if push is None and self.finger_height is not None:
            push = self._low_push(self.push_env.sample_push(), self.finger_height)
        observation, info = self.push_env.reset(options=None if push is None else {"push": push})
        start = self.planar_pose(self.push_env.start_pose)
        self._goal = self._draw_goal(start) if goal is None else goal
        if self.render_mode is not None:
            self.push_env.set_ghosts(self._ghost_pose()[None])
        return self._outputs(observation, info, out_of_workspace=False)

    def step(
        self, action: npt.ArrayLike
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Move the finger target by ``action`` ``(3,)`` (m) and simulate one step.

        Returns:
            ``(observation, reward, terminated, False, info)``; the reward is
            ``compute_reward(observation["achieved_goal"], observation["desired_goal"], info)``.
        """
        observation, _, out_of_workspace, _, info = self.push_env.step(action)
        obs, info = self._outputs(observation, info, out_of_workspace)
        achieved, desired = obs["achieved_goal"], obs["desired_goal"]
        reward = float(self.compute_reward(achieved, desired, info))
        terminated = self.compute_terminated(achieved, desired, info)
        truncated = self.compute_truncated(achieved, desired, info)
        return obs, reward, terminated, truncated, info

    def _low_push(self, push: ConePush, height: float) -> ConePush:
        """``push`` started at ``height`` (m), backed off until clear of the object."""
        env = self.push_env
        pose = env._nominal_start_pose()
        start = np.array(push.start, dtype=np.float64)
        start[2] = height
        tip = env.finger_geometry.tip_radius
        for _ in range(50):
            # the gap's lower bound (exact for none): clear of the object by at least that
            gap = finger_gap(env.obj, pose, start, tip_radius=tip, exact_within=-np.inf)
            if gap > self.START_CLEARANCE:
                break
            start = start - push.direction * self.START_CLEARANCE
        return dataclasses.replace(push, start=start)

    def _ghost_pose(self) -> np.ndarray:
        """The object at rest at the goal ``(7,)``, for drawing it."""
        env = self.push_env
        x, y, yaw = self._goal
        pose = env.obj.rest_pose(env.orientation, xy=(x, y), yaw=yaw)
        pose[2] += float(env.terrain.height(pose[:2]))
        return pose

    def render(self) -> np.ndarray | None:
        """An ``(height, width, 3)`` uint8 RGB image with the goal as a translucent ghost of the object.

        ``None`` without a ``render_mode``. The camera looks between the object's start
        and the goal.
        """
        if self.render_mode is None:
            return self.push_env.render()  # warns and returns None
        start = self.push_env.start_pose[:3]
        target = np.array([*(0.5 * (start[:2] + self._goal[:2])), start[2]])
        scene = self.push_env.scene
        return self.push_env.camera.render_translucent(scene.client, target, scene.ghost_ids)

    def close(self) -> None:
        """Disconnect the PyBullet scene (a later use creates a new one)."""
        self.push_env.close()
