"""Where the finger meets the object: the one gap function every layer uses.

The finger's tip is a sphere of radius :data:`push_envs.scene.FINGER_TIP_RADIUS` around
the finger's frame A; the object is the union of its convex parts. :func:`finger_gap` is
the distance between the two surfaces (negative where they overlap), measured in the
object's frame with exact closest points; :func:`touching` says where it is at most
:data:`CONTACT_DISTANCE`. The environments (the push's approach, the goal task's start),
the predictors (no prediction before first contact), the metric and the planning cost
all ask these two.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from push_envs.geometry import closest_points, signed_distance_lower_bound
from push_envs.objects import ObjectSpec
from push_envs.poses import relative
from push_envs.scene import FINGER_TIP_RADIUS

__all__ = ["CONTACT_DISTANCE", "finger_gap", "touching"]

CONTACT_DISTANCE = 1e-3
"""Largest gap (m) between the finger tip and the object's surface that counts as contact."""
_UPRIGHT = np.array([0.0, 0.0, 0.0, 1.0])


def finger_gap(
    obj: ObjectSpec,
    object_poses: ArrayLike,
    finger: ArrayLike,
    *,
    tip_radius: float = FINGER_TIP_RADIUS,
    exact_within: float | None = None,
) -> NDArray[np.float64]:
    """Gap (m) between the finger tip's sphere and the object, negative where they overlap.

    Args:
        obj: the object.
        object_poses: ``(..., 7)`` object poses in frame O.
        finger: ``(..., 3)`` tip centres or ``(..., 7)`` finger poses in frame O
            (broadcast against ``object_poses``).
        tip_radius: the tip sphere's radius (m).
        exact_within: compute exactly only the gaps of at most this (m); a larger gap is
            returned as a lower bound (the object's plane distances), which decides
            ``gap <= exact_within`` exactly at a fraction of the cost. ``None``: every
            gap exact.

    Returns:
        ``(...,)`` gaps in metres.
    """
    poses = np.asarray(object_poses, dtype=np.float64)
    tip = np.asarray(finger, dtype=np.float64)
    if tip.shape[-1] == 3:  # a centre: the finger's orientation plays no part
        tip = np.concatenate([tip, np.broadcast_to(_UPRIGHT, (*tip.shape[:-1], 4))], axis=-1)
    shape = np.broadcast_shapes(poses.shape[:-1], tip.shape[:-1])
    if not np.prod(shape, dtype=int):
        return np.empty(shape)
    local = relative(poses, tip).reshape(-1, 7)[:, :3]  # the tip centre in the object frame
    if exact_within is None:
        gap = closest_points(obj.parts, local)[1] - tip_radius
    else:
        gap = signed_distance_lower_bound(obj.parts, local) - tip_radius
        near = gap <= exact_within
        if near.any():
            gap[near] = closest_points(obj.parts, local[near])[1] - tip_radius
    return gap.reshape(shape)


def touching(
    obj: ObjectSpec,
    object_poses: ArrayLike,
    finger: ArrayLike,
    *,
    contact_distance: float = CONTACT_DISTANCE,
    tip_radius: float = FINGER_TIP_RADIUS,
) -> NDArray[np.bool_]:
    """Whether the finger touches the object (gap at most ``contact_distance``), ``(...,)``.

    A finger centre inside the object counts as contact.
    """
    gap = finger_gap(
        obj, object_poses, finger, tip_radius=tip_radius, exact_within=contact_distance
    )
    return gap <= contact_distance
