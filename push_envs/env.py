"""The Gymnasium push environment."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from push_envs import objects
from push_envs.cone import ConePush, default_side, object_side, sample_cone_push
from push_envs.objects import ObjectSpec
from push_envs.reality import RealityProfile, get_reality
from push_envs.rendering import Camera
from push_envs.scene import CONTROL_HZ, SETTLE_STEPS, FingerGeometry, PhysicalObject, PushScene
from push_envs.terrain import Terrain, get_terrain
from push_envs.validation import check_finger_action

__all__ = ["PushEnv", "push_env_of"]


class PushEnv(gym.Env[np.ndarray, np.ndarray]):
    """A finger pushes a rigid object across a table (Kopicki et al., Section 9.2).

    ## Description
    A sphere-tipped finger (tip radius 15 mm) moves along a planned trajectory and pushes
    an object from the library (or any :class:`~push_envs.objects.ObjectSpec`). The
    object may slide, rotate, tip or topple. Each episode is one push: by default a random
    cone push (paper Fig. 9) drawn at reset from ``np_random``, whose actions are in
    ``env.unwrapped.push.actions`` (or use :class:`push_envs.ConePushPolicy`). The env is
    meant for collecting pushes that forward models learn from; the reward is always 0.

    ## Action Space
    ``Box(-0.01, 0.01, (3,), float64)``: the finger's displacement over the next step.

    | index | action | unit |
    |---|---|---|
    | 0-2 | finger tip displacement along x, y, z of frame O | m per step (1/15 s) |

    The finger is driven stiffly to the accumulated target (within 1 mm) while its
    contacts are simulated. NaN, infinite, out-of-bounds or wrongly shaped actions raise
    ``ValueError``.

    ## Observation Space
    ``Box((14,), float64)``: poses ``[x, y, z, qx, qy, qz, qw]`` in frame O (the table
    surface, z up), metres, scalar-last unit quaternions.

    | index | observation | unit |
    |---|---|---|
    | 0-2 | finger tip centre position | m |
    | 3-6 | finger orientation quaternion | - |
    | 7-9 | observed object position (object frame origin: the centre of its volume) | m |
    | 10-13 | observed object orientation quaternion | - |

    With ``reality="realistic"`` the object pose is a tracked observation with noise;
    ``info["object_pose_true"]`` always holds the true pose.

    ## Reality profiles
    - ``"ideal"``: the simulated nominal object is the truth, observations are exact.
    - ``"realistic"``: (a) the true centre of mass is offset from the nominal one by 20%
      of the object's half-extent along its +x axis and 10% along +y; (b) anisotropic
      friction (1.0, 0.7, 1.0) in the object's frame; (c) each push draws the object-table
      friction uniformly within +/-10% of nominal; (d) observed object poses carry
      independent Gaussian tracking noise per frame, 2 mm per axis and 1 degree per
      rotation axis. These are fixed, not parameters.

    ## Starting State
    The object rests at the origin in its rest orientation (settled for 0.4 s before the
    episode starts); the finger is at the start of the episode's push, out of contact.

    ## Episode End
    Truncation after 150 steps (10 s at 15 Hz) through ``gym.make``'s time limit.
    Termination if the object leaves the 1.2 m square around the origin or falls below
    the ground.

    ## Info
    The same keys at reset and at every step (so ``minari.DataCollector`` can record
    them): ``object_pose_true`` (7,), ``finger_pose`` (7,), ``contact`` (the finger touches
    the object), ``step`` and ``object_table_friction`` (this push's friction). The push
    itself is ``env.unwrapped.push``.

    ## Arguments
    | argument | default | description |
    |---|---|---|
    | ``object_name`` | set by the id | library object (``push_envs.objects.names()``) |
    | ``obj`` | ``None`` | a custom ``ObjectSpec`` pushed instead (any id) |
    | ``reality`` | ``"ideal"`` | ``"ideal"`` or ``"realistic"`` |
    | ``push_side`` | ``None`` | ``"front"``, ``"back"``, ``"any"`` (object frame), or the paper's ``"forward"``/``"backward"`` of an L; ``None``: ``"forward"`` if the object has one, else ``"front"`` |
    | ``terrain`` | ``"flat"`` | ``"flat"`` or ``"uneven"`` (ramp and bumps) |
    | ``orientation`` | ``None`` | rest orientation name (e.g. ``"side"``) or quaternion |
    | ``render_mode`` | ``None`` | ``None`` or ``"rgb_array"`` (TinyRenderer, headless) |
    | ``camera`` | ``Camera()`` | the rendering camera |

    ## Version History
    - v0: initial release.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}  # noqa: RUF012

    MAX_STEP = 0.01
    """Largest finger displacement per control step and axis (m): the action's bound."""
    WORKSPACE = 0.6
    """An object whose ``|x|`` or ``|y|`` exceeds this (m) has left the workspace."""
    FLOOR = -0.1
    """An object below this height (m) has fallen off the table."""

    def __init__(
        self,
        object_name: str = "box",
        *,
        obj: ObjectSpec | None = None,
        reality: str | RealityProfile = "ideal",
        push_side: str | None = None,
        terrain: str | Terrain = "flat",
        orientation: str | npt.ArrayLike | None = None,
        render_mode: str | None = None,
        camera: Camera | None = None,
    ) -> None:
        if obj is not None and not isinstance(obj, ObjectSpec):
            raise ValueError(f"obj must be an ObjectSpec, got {type(obj).__name__}")
        self.obj = obj if obj is not None else objects.get(object_name)
        self.reality = get_reality(reality)
        if push_side is None:
            push_side = default_side(self.obj)
        object_side(self.obj, push_side)  # validates early
        self.push_side = push_side
        self.terrain = get_terrain(terrain)
        self.orientation = orientation
        self._rest_quaternion = self.obj.orientation(orientation)  # validates early
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: [None, 'rgb_array']")
        self.render_mode = render_mode
        self.camera = camera or Camera()
        self.finger_geometry = FingerGeometry()

        self.action_space = spaces.Box(-self.MAX_STEP, self.MAX_STEP, shape=(3,), dtype=np.float64)
        pose_low = np.array([-10.0, -10.0, -10.0, -1.0, -1.0, -1.0, -1.0])
        self.observation_space = spaces.Box(
            np.tile(pose_low, 2), -np.tile(pose_low, 2), shape=(14,), dtype=np.float64
        )
        self._scene: PushScene | None = None
        self.push: ConePush | None = None
        self.start_pose = self.obj.rest_pose(self._rest_quaternion)
        self._target = np.zeros(3)
        self._t = 0
        self._friction = self.obj.friction

    # ----------------------------------------------------------------- helpers
    @property
    def scene(self) -> PushScene:
        """The PyBullet scene of this env, created on first use."""
        if self._scene is None:
            self._scene = PushScene(self.terrain, self.finger_geometry)
        return self._scene

    def _nominal_start_pose(self) -> np.ndarray:
        pose = self.obj.rest_pose(self._rest_quaternion)
        if not self.terrain.is_flat:
            # drop it from just above the highest ground point under its footprint
            footprint = pose[:2] + self.obj.vertices[:, :2]
            pose[2] += float(self.terrain.height(footprint).max()) + 0.002
        return pose

    def sample_push(self) -> ConePush:
        """Draw a cone push of the object at its start pose from ``self.np_random``.

        Use it with ``env.reset(options={"push": push})``; its planned displacements are
        ``push.actions`` ``(150, 3)``.
        """
        return sample_cone_push(
            self.obj,
            self._nominal_start_pose(),
            self.np_random,
            side=self.push_side,
            terrain=self.terrain,
            tip_radius=self.finger_geometry.tip_radius,
        )

    def _observation(self, object_pose_observed: np.ndarray) -> np.ndarray:
        return np.concatenate([self.scene.finger_pose(), object_pose_observed])

    # ----------------------------------------------------------------- gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; returns the observation ``(14,)`` and the info dict.

        ``options={"push": push}`` runs that :class:`ConePush`; by default one is drawn.
        """
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"push"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; valid: ['push']")
        friction = self.reality.draw_friction(self.obj.friction, self.np_random)
        push = options.get("push")
        if push is None:
            push = self.sample_push()
        elif not isinstance(push, ConePush):
            raise ValueError(f"options['push'] must be a ConePush, got {type(push).__name__}")
        self.push = push
        physical = PhysicalObject(
            com_offset=tuple(self.reality.com_offset(self.obj.half_extents)),
            anisotropic_friction=self.reality.anisotropic_friction,
            friction=friction,
        )
        start = push.finger_positions[0]
        self.scene.load(self.obj, self._nominal_start_pose(), start, physical)
        for _ in range(SETTLE_STEPS):
            self.scene.step(start)
        self._target = start.copy()
        self._t = 0
        self.start_pose = self.scene.object_pose()
        self._friction = friction
        info = self._info(self.start_pose)
        observed = self.reality.observe(self.start_pose, self.np_random)
        return self._observation(observed), info

    def _info(self, true_pose: np.ndarray) -> dict[str, Any]:
        return {
            "object_pose_true": true_pose,
            "finger_pose": self.scene.finger_pose(),
            "contact": self.scene.in_contact(),
            "step": self._t,
            "object_table_friction": self._friction,
        }

    @property
    def current_push(self) -> ConePush:
        """The cone push of the current episode (drawn by :meth:`reset`)."""
        if self.push is None:
            raise RuntimeError("no push yet: call reset() first")
        return self.push

    def step(self, action: npt.ArrayLike) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move the finger target by ``action`` ``(3,)`` (m) and simulate one step.

        Returns ``(observation (14,), 0.0, terminated, False, info)``.
        """
        if self.push is None:
            raise RuntimeError("call reset() before step()")
        a = check_finger_action(action, self.MAX_STEP)
        self._target = self._target + a
        scene = self.scene
        scene.step(self._target)
        self._t += 1
        true_pose = scene.object_pose()
        finger_pose = scene.finger_pose()
        observed = self.reality.observe(true_pose, self.np_random)
        terminated = bool(abs(true_pose[:2]).max() > self.WORKSPACE or true_pose[2] < self.FLOOR)
        info = {
            "object_pose_true": true_pose,
            "finger_pose": finger_pose,
            "contact": scene.in_contact(),
            "step": self._t,
            "object_table_friction": self._friction,
        }
        return np.concatenate([finger_pose, observed]), 0.0, terminated, False, info

    def render(self) -> np.ndarray | None:
        """An ``(height, width, 3)`` uint8 RGB image (``None`` without a ``render_mode``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode='rgb_array'")
            return None
        # look a little ahead of the start, where pushed objects travel
        target = self.start_pose[:3] + np.array([0.07, 0.0, 0.0])
        return self.camera.render_translucent(self.scene.client, target, self.scene.ghost_ids)

    def set_ghosts(self, poses: npt.ArrayLike | None) -> None:
        """Draw translucent ghosts of the object at ``poses`` ``(K, 7)`` in later renders (``None`` clears)."""
        self.scene.set_ghosts(poses)

    def close(self) -> None:
        """Disconnect the PyBullet scene (a later use creates a new one)."""
        if self._scene is not None:
            self._scene.close()
            self._scene = None


def push_env_of(env: gym.Env[Any, Any]) -> PushEnv:
    """The :class:`PushEnv` under ``env``'s wrappers (``gym.make`` adds some).

    Raises:
        ValueError: ``env`` is not a push environment.
    """
    base = env.unwrapped
    if not isinstance(base, PushEnv):
        raise ValueError(f"expected a push_envs environment, got {type(base).__name__}")
    return base
