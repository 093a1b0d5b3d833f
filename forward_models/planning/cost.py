"""Costs of candidate pushes for the sampling planners, vectorised over candidates.

A cost maps the predicted object poses and the finger trajectories of ``N`` candidates to
``N`` numbers, lower is better (:class:`PlanningCost`). :class:`PushGoalCost` is the one
for pushing an object to a planar goal pose; every term is expressed in metres of
goal-position error, so the weights read as "how many metres of error is this worth".
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from forward_models.contract import RolloutInfo
from push_envs.contact import finger_gap
from push_envs.objects import ObjectSpec
from push_envs.poses import planar_yaw, to_matrix, wrap_angle
from push_envs.scene import FINGER_TIP_RADIUS
from push_envs.terrain import Terrain

__all__ = ["DecomposedCost", "PlanningCost", "PushGoalCost"]


class PlanningCost(Protocol):
    """What a planner's ``cost=`` must be: ``(N,)`` costs of ``N`` candidate rollouts.

    Args:
        object_poses: ``(N, H+1, 7)`` predicted object poses (frame O); row 0 is the
            observed pose.
        finger_poses: ``(N, H+1, 7)`` the candidates' finger trajectories.
        goal: ``(3,)`` planar goal ``[x, y, yaw]`` (m, m, rad), or ``(2,)`` (position only).
        info: the rollout's :class:`~forward_models.contract.RolloutInfo`, or ``None`` when the
            model did not report one.
        obj: the pushed object.
        rest_orientation: ``(4,)`` quaternion from which yaw is measured (the object's rest
            orientation, as :class:`push_envs.PushGoalEnv` does).
        terrain: the ground (``None``: the flat table).
    """

    def __call__(
        self,
        object_poses: NDArray[np.float64],
        finger_poses: NDArray[np.float64],
        goal: NDArray[np.float64],
        info: RolloutInfo | None,
        *,
        obj: ObjectSpec,
        rest_orientation: NDArray[np.float64] | None = None,
        terrain: Terrain | None = None,
    ) -> NDArray[np.float64]:
        """``(N,)`` costs."""
        ...


@runtime_checkable
class DecomposedCost(PlanningCost, Protocol):
    """A :class:`PlanningCost` that also returns its terms (as :class:`PushGoalCost` does).

    ``terms`` takes ``__call__``'s arguments and returns the weighted terms, each ``(N,)``,
    keyed by name; their sum is the cost. A planner records the chosen plan's terms.
    """

    def terms(
        self,
        object_poses: NDArray[np.float64],
        finger_poses: NDArray[np.float64],
        goal: NDArray[np.float64],
        info: RolloutInfo | None,
        *,
        obj: ObjectSpec,
        rest_orientation: NDArray[np.float64] | None = None,
        terrain: Terrain | None = None,
    ) -> dict[str, NDArray[np.float64]]:
        """The weighted terms, each ``(N,)``, keyed by name."""
        ...


SUCCESS_DISTANCE = 0.02
"""The goal envs' success tolerance on the position (m), ``PushGoalEnv.DISTANCE_THRESHOLD``."""
SUCCESS_YAW = float(np.deg2rad(15.0))
"""The goal envs' success tolerance on the yaw (rad), ``PushGoalEnv.YAW_THRESHOLD``."""


@dataclass(frozen=True)
class PushGoalCost:
    """Push the object to a planar goal pose; every term in metres of goal error.

    ``cost = goal + running + action + contact + prepush + penetration + unsupported``,
    each ``(N,)``; :meth:`terms` returns them separately (for debugging and plots).

    Attributes:
        position_weight: per metre of the final predicted distance of the object's
            position to the goal: the unit every other weight is relative to.
        yaw_length: metres per radian of the final yaw error (wrapped to ``[-pi, pi]``):
            the goal envs' success tolerances in ratio (2 cm per 15 degrees), so each
            error counts in units of what success allows; 45 degrees weigh as 6 cm.
        running_weight: times the mean goal distance (position and yaw) over the predicted
            steps: prefers plans that make progress early (and so are robust to being cut
            short by replanning).
        action_weight: per m^2 of the summed squared finger displacements (1/m): a small
            preference for short, smooth paths; a full-speed 15-step plan costs 3 mm.
        contact_weight: per metre of gap between the finger sphere and the object at the
            end of the plan: keeps the finger in contact, and draws it to the object
            when no candidate moves it.
        prepush_weight: per metre between the final finger position and the *pre-push
            point*, ``object_xy - u * (r(u) + tip_radius)`` with ``u`` the unit vector from
            the predicted final object position to the goal and ``r(u)`` the object's
            footprint extent opposite ``u``: brings the finger behind the object, even
            around it, before it pushes. Larger than ``contact_weight`` so that the far
            side wins over the nearest face.
        prepush_fade: metres; within this distance of the goal the pre-push term fades
            linearly to 0 (its direction is undefined at the goal).
        penetration_weight: per metre of predicted ground penetration beyond
            ``penetration_tolerance``: the lowest object vertex below the ground.
        penetration_tolerance: metres of penetration that are free (as the metrics'
            3 mm plausibility threshold, above PyBullet's contact margin).
        unsupported_weight: per predicted step the model could not support
            (``RolloutInfo.unsupported_steps``; it kept the object still there).
        tip_radius: the finger tip sphere's radius (m).
    """

    position_weight: float = 1.0
    yaw_length: float = SUCCESS_DISTANCE / SUCCESS_YAW
    running_weight: float = 0.2
    action_weight: float = 1.0
    contact_weight: float = 0.2
    prepush_weight: float = 0.5
    prepush_fade: float = 0.02
    penetration_weight: float = 10.0
    penetration_tolerance: float = 0.003
    unsupported_weight: float = 0.01
    tip_radius: float = FINGER_TIP_RADIUS

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(
                    f"PushGoalCost.{f.name} must be a finite number >= 0, got {value!r}"
                )
        if self.prepush_fade == 0:
            raise ValueError("PushGoalCost.prepush_fade must be > 0")

    def __call__(
        self,
        object_poses: NDArray[np.float64],
        finger_poses: NDArray[np.float64],
        goal: NDArray[np.float64],
        info: RolloutInfo | None,
        *,
        obj: ObjectSpec,
        rest_orientation: NDArray[np.float64] | None = None,
        terrain: Terrain | None = None,
    ) -> NDArray[np.float64]:
        """``(N,)`` total costs (see :class:`PlanningCost` for the arguments)."""
        terms = self.terms(
            object_poses,
            finger_poses,
            goal,
            info,
            obj=obj,
            rest_orientation=rest_orientation,
            terrain=terrain,
        )
        return np.sum(list(terms.values()), axis=0)

    def terms(
        self,
        object_poses: NDArray[np.float64],
        finger_poses: NDArray[np.float64],
        goal: NDArray[np.float64],
        info: RolloutInfo | None,
        *,
        obj: ObjectSpec,
        rest_orientation: NDArray[np.float64] | None = None,
        terrain: Terrain | None = None,
    ) -> dict[str, NDArray[np.float64]]:
        """The weighted terms, each ``(N,)``, keyed by name (their sum is the cost)."""
        poses = np.asarray(object_poses, dtype=np.float64)
        finger = np.asarray(finger_poses, dtype=np.float64)
        g = np.asarray(goal, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[-1] != 7 or finger.shape != poses.shape:
            raise ValueError(
                f"object_poses {poses.shape} and finger_poses {finger.shape} must both be (N, H+1, 7)"
            )
        if g.shape not in ((2,), (3,)):
            raise ValueError(f"goal has shape {g.shape}, expected (3,) [x, y, yaw] or (2,)")

        # goal distance at every step: position, plus yaw error scaled to a length
        distance = np.linalg.norm(poses[..., :2] - g[:2], axis=-1)  # (N, H+1)
        if g.shape == (3,) and self.yaw_length > 0:
            yaw = planar_yaw(poses, rest_orientation)
            distance = distance + self.yaw_length * np.abs(wrap_angle(yaw - g[2]))
        terms = {
            "goal": self.position_weight * distance[:, -1],
            "running": self.running_weight * distance[:, 1:].mean(axis=1),
        }
        steps = np.diff(finger[..., :3], axis=1)
        terms["action"] = self.action_weight * np.square(steps).sum(axis=(1, 2))

        final_obj, final_finger = poses[:, -1], finger[:, -1]
        apart = finger_gap(obj, final_obj, final_finger, tip_radius=self.tip_radius)
        terms["contact"] = self.contact_weight * np.maximum(apart, 0.0)

        vertices_t = np.ascontiguousarray(np.asarray(obj.vertices).T)  # (3, V)
        to_goal = g[:2] - final_obj[:, :2]
        gap = np.linalg.norm(to_goal, axis=1)
        u = to_goal / np.maximum(gap, 1e-9)[:, None]
        # footprint extent opposite u: max over vertices of (R v)_xy . (-u) = v . (R_xy^T (-u))
        planar_rot = to_matrix(final_obj)[:, :2, :3]  # (N, 2, 3)
        extent = np.max(np.einsum("nij,ni->nj", planar_rot, -u) @ vertices_t, axis=1)
        prepush = final_obj[:, :2] - u * (extent + self.tip_radius)[:, None]
        fade = np.minimum(gap / self.prepush_fade, 1.0)
        terms["prepush"] = (
            self.prepush_weight * fade * np.linalg.norm(final_finger[:, :2] - prepush, axis=1)
        )

        q = poses[..., 3:7]
        if terrain is None or terrain.is_flat:
            # only the vertices' heights: the third row of R, from the quaternion
            x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
            row = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
            depth = -(row @ vertices_t + poses[..., 2:3])  # (N, H+1, V)
        else:
            world = (
                to_matrix(poses)[..., :3, :3] @ vertices_t + poses[..., :3, None]
            )  # (N, H+1, 3, V)
            depth = terrain.height(np.moveaxis(world[..., :2, :], -2, -1)) - world[..., 2, :]
        worst = depth.reshape(len(poses), -1).max(axis=1)
        terms["penetration"] = self.penetration_weight * np.maximum(
            worst - self.penetration_tolerance, 0.0
        )
        unsupported = (
            np.zeros(len(poses))
            if info is None
            else np.asarray(info.unsupported_steps, dtype=np.float64).reshape(len(poses))
        )
        terms["unsupported"] = self.unsupported_weight * unsupported
        return terms
