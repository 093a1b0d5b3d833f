"""Motions of a rigid body between two poses, in its own frame (eq. 1 of Kopicki et al.).

Learning uses motions expressed in the body frame of the moving object,
``T_body^{X_t,X_{t+1}} = (T^{I,X_t})^{-1} T_in^{X_t,X_{t+1}} T^{I,X_t}``: :func:`body_motion`
and :func:`apply_body_motion` go between two poses and such a motion,
:func:`similarity_transform` and :func:`inertial_from_body` between the inertial and the
body frame. Poses as in :mod:`push_envs.poses`: ``(..., 7)``, scalar-last quaternions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from push_envs.poses import as_poses, compose, inverse, relative

__all__ = [
    "apply_body_motion",
    "body_motion",
    "inertial_from_body",
    "inertial_motion",
    "similarity_transform",
]


def body_motion(pose_t: ArrayLike, pose_t1: ArrayLike) -> NDArray[np.float64]:
    """Motion ``T^{X_t,X_{t+1}}`` of a body between two poses, in the body frame at ``t``.

    This is the learning representation of Kopicki et al. (Section 4, eq. 1):
    ``T_body = (T^{I,X_t})^{-1} T_in T^{I,X_t} = (T^{I,X_t})^{-1} T^{I,X_{t+1}}``, i.e.
    ``relative(pose_t, pose_t1)``. Because the inertial frame cancels, the same physical
    motion seen from any world frame (a push here, or the same push shifted and turned on
    the table) gives the same vector, which is what lets a learner generalise across
    inertial frames.

    Args:
        pose_t: Poses ``(..., 7)`` of frame ``X_t`` in the inertial frame ``I``.
        pose_t1: Poses ``(..., 7)`` of frame ``X_{t+1}`` in ``I``, broadcast against
            ``pose_t``.

    Returns:
        Body-frame motions ``(..., 7)``; exact inverse of :func:`apply_body_motion`.
    """
    return relative(pose_t, pose_t1)


def apply_body_motion(pose_t: ArrayLike, motion: ArrayLike) -> NDArray[np.float64]:
    """Advance poses by a body-frame motion: ``T^{I,X_{t+1}} = T^{I,X_t} T^{X_t,X_{t+1}}``.

    Args:
        pose_t: Poses ``(..., 7)`` at time ``t`` in the inertial frame.
        motion: Body-frame motions ``(..., 7)`` as returned by :func:`body_motion`.

    Returns:
        Poses ``(..., 7)`` at time ``t+1`` (``compose(pose_t, motion)``).
    """
    return compose(pose_t, motion)


def inertial_motion(pose_t: ArrayLike, pose_t1: ArrayLike) -> NDArray[np.float64]:
    """Motion ``T_in^{X_t,X_{t+1}}`` in the inertial frame: ``T^{I,X_{t+1}} (T^{I,X_t})^{-1}``.

    It is the world-frame displacement that, left-multiplied, carries ``pose_t`` to
    ``pose_t1``: ``compose(inertial_motion(a, b), a) == b``. Unlike :func:`body_motion` it
    changes when the whole scene is moved.

    Args:
        pose_t: Poses ``(..., 7)`` at time ``t``.
        pose_t1: Poses ``(..., 7)`` at time ``t+1``, broadcast against ``pose_t``.

    Returns:
        Inertial-frame motions ``(..., 7)``.
    """
    return compose(pose_t1, inverse(pose_t))


def similarity_transform(pose_frame: ArrayLike, transform: ArrayLike) -> NDArray[np.float64]:
    """Eq. (1): express an inertial-frame transform in a body frame.

    ``T_body = (T^{I,X})^{-1} T_in T^{I,X}``. Learning in the body frame of the object
    makes the training vectors independent of where the push happened in the world, which
    Kopicki et al. call critical to generalisation across inertial frames.
    ``similarity_transform(pose_t, inertial_motion(pose_t, pose_t1))`` equals
    ``body_motion(pose_t, pose_t1)``.

    Args:
        pose_frame: ``T^{I,X}``, poses ``(..., 7)`` of the body frame in the inertial frame.
        transform: ``T_in``, transforms ``(..., 7)`` in the inertial frame.

    Returns:
        ``T_body``, transforms ``(..., 7)`` in the body frame; inverse of
        :func:`inertial_from_body`.
    """
    pose_frame = as_poses(pose_frame, "pose_frame")
    transform = as_poses(transform, "transform")
    return compose(inverse(pose_frame), compose(transform, pose_frame))


def inertial_from_body(pose_frame: ArrayLike, transform: ArrayLike) -> NDArray[np.float64]:
    """Inverse of eq. (1): ``T_in = T^{I,X} T_body (T^{I,X})^{-1}``.

    Used at prediction time to turn a predicted body-frame motion back into the inertial
    frame.

    Args:
        pose_frame: ``T^{I,X}``, poses ``(..., 7)`` of the body frame in the inertial frame.
        transform: ``T_body``, transforms ``(..., 7)`` in the body frame.

    Returns:
        ``T_in``, transforms ``(..., 7)`` in the inertial frame.
    """
    pose_frame = as_poses(pose_frame, "pose_frame")
    transform = as_poses(transform, "transform")
    return compose(pose_frame, compose(transform, inverse(pose_frame)))
