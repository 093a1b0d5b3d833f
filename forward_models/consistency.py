"""Geometric contact consistency of a predicted step: the finger never ends inside the object.

A learned one-step model can leave the object lagging behind the finger, and fed back over
a rollout the lag grows until the finger is deep inside the predicted object, which no real
push allows. :func:`separate_finger` resolves such an overlap the way position-based
dynamics resolves a constraint: the object is moved out of the finger sphere along the
surface normal at the closest point (beyond the paper; the figures are in
docs/design-notes.md, "Rollouts that respect the finger").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from push_envs.geometry import closest_points
from push_envs.objects import ObjectSpec
from push_envs.poses import relative, to_matrix
from push_envs.scene import FINGER_TIP_RADIUS

__all__ = ["separate_finger"]


def separate_finger(
    obj: ObjectSpec,
    object_poses: NDArray[np.float64],
    finger_poses: NDArray[np.float64],
    *,
    tip_radius: float = FINGER_TIP_RADIUS,
    iterations: int = 3,
) -> NDArray[np.float64]:
    """Object poses ``(n, 7)`` moved out of the finger tip sphere.

    Where the sphere of radius ``tip_radius`` about a finger centre overlaps the object at
    its predicted pose by ``p > 0``, the object is translated by ``p`` along the inward
    surface normal at the closest point (in 3-D, away from the finger); its orientation is
    kept. The projection is repeated up to ``iterations`` times, for an overlap at an edge
    or corner, where one move can bring another face into the sphere. Rows without
    overlap are returned bit for bit.

    Args:
        obj: the object (its convex ``parts``).
        object_poses: ``(n, 7)`` predicted object poses (frame O).
        finger_poses: ``(n, 7)`` finger poses at the same time (the tip-sphere centre).
        tip_radius: finger tip radius (metres).
        iterations: most projection passes.

    Returns:
        ``(n, 7)`` object poses, a new array.
    """
    from push_envs._poses_jit import retreat_rows

    out = np.array(object_poses, dtype=np.float64, copy=True)
    for _ in range(iterations):
        local = relative(out, finger_poses)[:, :3]  # finger centres in the object frame
        _, distance, normal = closest_points(obj.parts, local)  # outward unit normals
        overlap = tip_radius - distance
        if not (overlap > 0.0).any():
            break
        # compiled, as _retreat_reference (~30 us of scipy calls a pass) does it bit for bit
        if retreat_rows(out, normal, overlap) >= 0:
            raise ValueError("Found zero norm quaternions in `quat`.")  # scipy's words
    return out


def _retreat_reference(
    out: NDArray[np.float64], normal: NDArray[np.float64], overlap: NDArray[np.float64]
) -> None:
    """The object poses ``out`` moved by ``overlap`` along ``-normal`` (object frame), in place.

    The slow twin of :func:`push_envs._poses_jit.retreat_rows`.
    """
    inside = overlap > 0.0
    rotation = to_matrix(out[inside])[:, :3, :3]
    normal_world = np.einsum("nij,nj->ni", rotation, normal[inside])
    out[inside, :3] -= overlap[inside, None] * normal_world
