"""Vectorised rigid-body pose algebra on arrays of shape ``(..., 7)``.

A *pose* (or rigid transform) is a float64 array ``[x, y, z, qx, qy, qz, qw]``: a position
in metres followed by a scalar-last unit quaternion, the layout of PyBullet and of
:class:`scipy.spatial.transform.Rotation`. Batches lead, so one push is ``(T+1, 7)`` and a
batch of pushes ``(B, T+1, 7)``; every function here accepts a single pose ``(7,)`` as well
and broadcasts leading dimensions with numpy rules.

Read as a homogeneous matrix, pose ``a`` of frame ``A`` in frame ``I`` is ``T^{I,A}``, the map
taking coordinates in ``A`` to coordinates in ``I``. Then

* ``compose(a, b)`` is ``T_a T_b`` (apply ``b``, then ``a``);
* ``inverse(a)`` is ``T_a^{-1}``;
* ``relative(a, b)`` is ``T_a^{-1} T_b = T^{A,B}``, the pose of ``B`` expressed in ``A``.

The rotation arithmetic is that of :class:`~scipy.spatial.transform.Rotation`, vectorised
over the flattened batch in :func:`compose_reference`, :func:`inverse_reference` and
:func:`relative_reference`. :func:`compose`, :func:`inverse` and :func:`relative` run it as
compiled loops over the rows (:mod:`push_envs._poses_jit`), bit for bit the same, since
the dozen numpy calls of the vectorised form cost ~70 us however small the batch
(docs/design-notes.md, "Pose algebra: compiled kernels"). Functions that return poses
return *canonical* quaternions (see :func:`canonical_quaternion`), so equal rotations
give bitwise-comparable output.

The algebra functions check only the trailing dimension (naming the offending argument) and
treat quaternions as rotations (scipy normalises them). Use :func:`validate_poses` at public
API boundaries to reject NaN and non-unit quaternions with a clear message.

The motions of eq. (1) of Kopicki et al., expressed in the body frame of the moving
object, are built on this algebra in :mod:`push_envs.motions`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = [
    "as_poses",
    "canonical_quaternion",
    "compose",
    "compose_reference",
    "from_matrix",
    "identity_pose",
    "inverse",
    "inverse_reference",
    "mean_pose",
    "normalise_quaternions",
    "planar_yaw",
    "relative",
    "relative_reference",
    "to_matrix",
    "transform_points",
    "validate_poses",
    "wrap_angle",
]

POSE_DIM = 7
"""Length of a pose vector ``[x, y, z, qx, qy, qz, qw]``."""


# ----------------------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------------------
def _format_index(index: tuple[int, ...]) -> str:
    return str(index[0]) if len(index) == 1 else str(index)


def as_poses(poses: ArrayLike, name: str) -> NDArray[np.float64]:
    """Convert to float64 and check the trailing dimension is 7 (no value checks)."""
    try:
        arr = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} could not be converted to a float64 array: {exc}") from exc
    if arr.ndim == 0 or arr.shape[-1] != POSE_DIM:
        raise ValueError(f"{name} has shape {arr.shape}, expected (..., {POSE_DIM})")
    return arr


def _rotations(quats: NDArray[np.float64]) -> Rotation:
    """A flat :class:`Rotation` stack from quaternions of shape ``(N, 4)``, ``N >= 1``."""
    return Rotation.from_quat(quats)


def _apply(rot: Rotation, vectors: NDArray[np.float64]) -> NDArray[np.float64]:
    """``rot.apply`` on a private copy (scipy's Cython ``apply`` rejects read-only views)."""
    return rot.apply(np.array(vectors, dtype=np.float64))


def _unit(quats: NDArray[np.float64]) -> NDArray[np.float64]:
    # a zero quaternion becomes NaN here and is rejected by Rotation.from_quat below
    with np.errstate(invalid="ignore", divide="ignore"):
        return quats / np.linalg.norm(quats, axis=-1, keepdims=True)


def _quat_multiply(qa: NDArray[np.float64], qb: NDArray[np.float64]) -> NDArray[np.float64]:
    """Hamilton product of scalar-last quaternions ``(..., 4)``.

    Written out as numpy broadcasts because ``Rotation.__mul__`` costs microseconds per
    element, which dominated composing the frames of a large dataset
    (docs/design-notes.md, "Pose algebra: written-out quaternion product"). The slow twin
    in the tests is ``Rotation.as_matrix`` products.
    """
    x1, y1, z1, w1 = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    x2, y2, z2, w2 = qb[..., 0], qb[..., 1], qb[..., 2], qb[..., 3]
    return np.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        axis=-1,
    )


def _broadcast_flat(*arrays: NDArray[np.float64]) -> tuple[tuple[int, ...], list[NDArray]]:
    """Broadcast pose arrays together; return the batch shape and ``(N, 7)`` views."""
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    flat = [np.broadcast_to(a, shape).reshape(-1, POSE_DIM) for a in arrays]
    return shape[:-1], flat


def _canonical_flat(quats: NDArray[np.float64]) -> NDArray[np.float64]:
    """Canonical sign for quaternions of shape ``(..., 4)`` (scalar last)."""
    # Components in the order (qw, qx, qy, qz): the first nonzero one is made positive.
    ordered = quats[..., [3, 0, 1, 2]]
    first = np.argmax(ordered != 0.0, axis=-1)
    lead = np.take_along_axis(ordered, first[..., None], axis=-1)[..., 0]
    # "+ 0.0" turns -0.0 into +0.0 so q and -q encode bitwise identically.
    return np.where((lead < 0.0)[..., None], -quats, quats) + 0.0


def _join(positions: NDArray[np.float64], quats: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.concatenate([positions, _canonical_flat(quats)], axis=-1)


# ----------------------------------------------------------------------------------------
# Validation and quaternion sign
# ----------------------------------------------------------------------------------------
def validate_poses(
    poses: ArrayLike, name: str = "poses", *, atol: float = 1e-6
) -> NDArray[np.float64]:
    """Check that ``poses`` is a finite array of poses with unit quaternions.

    Args:
        poses: Array-like of shape ``(..., 7)``, ``[x, y, z, qx, qy, qz, qw]`` with positions
            in metres.
        name: Name of the argument, used in error messages.
        atol: Tolerance on ``| |q| - 1 |``.

    Returns:
        ``poses`` as a float64 array of the same shape (no copy if it already is one).

    Raises:
        ValueError: If the array cannot be converted to float64, its shape is not
            ``(..., 7)``, it contains NaN or infinity, or a quaternion is not unit norm
            within ``atol``. The message names the argument and the first offending index,
            e.g. ``"finger_poses contains NaN at index (4, 2)"``.
    """
    arr = as_poses(poses, name)
    bad = ~np.isfinite(arr)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        value = arr[index]
        kind = "NaN" if np.isnan(value) else ("inf" if value > 0 else "-inf")
        n_bad = int(bad.sum())
        extra = f" ({n_bad} non-finite entries in total)" if n_bad > 1 else ""
        raise ValueError(f"{name} contains {kind} at index {_format_index(index)}{extra}")
    norms = np.linalg.norm(arr[..., 3:], axis=-1)
    off = np.abs(norms - 1.0) > atol
    if off.any():
        index = tuple(int(i) for i in np.argwhere(off)[0]) if off.ndim else ()
        where = f" at index {_format_index(index)}" if index else ""
        raise ValueError(
            f"{name} quaternion not unit norm (|q|={norms[index]:.6g}{where}, atol={atol:g})"
        )
    return arr


def normalise_quaternions(poses: ArrayLike) -> NDArray[np.float64]:
    """Return a copy of ``poses`` with each quaternion scaled to unit norm.

    Args:
        poses: Poses ``(..., 7)``; positions are left unchanged. The quaternion sign is kept.

    Returns:
        Poses ``(..., 7)``, float64.

    Raises:
        ValueError: If the shape is not ``(..., 7)`` or a quaternion has zero (or non-finite)
            norm.
    """
    arr = as_poses(poses, "poses").copy()
    norms = np.linalg.norm(arr[..., 3:], axis=-1, keepdims=True)
    bad = ~(np.isfinite(norms[..., 0]) & (norms[..., 0] > 0.0))
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0]) if bad.ndim else ()
        where = f" at index {_format_index(index)}" if index else ""
        raise ValueError(f"poses has a zero or non-finite quaternion norm{where}")
    arr[..., 3:] /= norms
    return arr


def canonical_quaternion(q: ArrayLike) -> NDArray[np.float64]:
    """Make the sign of quaternions canonical, so that ``q`` and ``-q`` map to the same array.

    Rule: ``qw >= 0``; if ``qw == 0`` the first nonzero of ``qx, qy, qz`` (in that order) is
    made positive. Negative zeros are replaced by ``+0.0``, so the result is bitwise
    identical for ``q`` and ``-q``. This is the same rule as scipy's
    ``Rotation.as_quat(canonical=True)``. The norm is not changed.

    Args:
        q: Quaternions ``(..., 4)`` scalar-last ``[qx, qy, qz, qw]``, or poses ``(..., 7)``
            (then only the quaternion part is changed).

    Returns:
        Array of the same shape, float64.

    Raises:
        ValueError: If the trailing dimension is neither 4 nor 7.
    """
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim >= 1 and arr.shape[-1] == 4:
        return _canonical_flat(arr)
    if arr.ndim >= 1 and arr.shape[-1] == POSE_DIM:
        return np.concatenate([arr[..., :3], _canonical_flat(arr[..., 3:])], axis=-1)
    raise ValueError(f"q has shape {arr.shape}, expected (..., 4) or (..., 7)")


# ----------------------------------------------------------------------------------------
# Pose algebra
# ----------------------------------------------------------------------------------------
def identity_pose(shape: int | Sequence[int] = ()) -> NDArray[np.float64]:
    """Identity poses ``[0, 0, 0, 0, 0, 0, 1]``.

    Args:
        shape: Batch shape; ``()`` gives a single pose.

    Returns:
        Array ``(*shape, 7)``, float64.
    """
    batch = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
    out = np.zeros((*batch, POSE_DIM), dtype=np.float64)
    out[..., 6] = 1.0
    return out


def compose(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Compose rigid transforms, ``a ∘ b = T_a T_b``: apply ``b``, then ``a``.

    If ``b`` is the pose of frame ``B`` in frame ``A`` and ``a`` the pose of ``A`` in ``I``,
    the result is the pose of ``B`` in ``I``: ``p = p_a + R_a p_b``, ``R = R_a R_b``.

    Args:
        a: Poses ``(..., 7)``.
        b: Poses ``(..., 7)``, broadcast against ``a``.

    Returns:
        Poses of the broadcast shape ``(..., 7)`` with canonical quaternions.
    """
    from push_envs._poses_jit import on_rows

    return on_rows("compose", as_poses(a, "a"), as_poses(b, "b"), compose_reference)


def compose_reference(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """:func:`compose` with numpy and scipy: the slow twin of the compiled kernel."""
    batch, (fa, fb) = _broadcast_flat(as_poses(a, "a"), as_poses(b, "b"))
    if fa.shape[0] == 0:
        return np.empty((*batch, POSE_DIM))
    qa = _unit(fa[:, 3:])
    out = _join(fa[:, :3] + _apply(_rotations(qa), fb[:, :3]), _quat_multiply(qa, _unit(fb[:, 3:])))
    return out.reshape(*batch, POSE_DIM)


def inverse(a: ArrayLike) -> NDArray[np.float64]:
    """Invert rigid transforms: ``T_a^{-1}``, i.e. ``p = -R_a^T p_a``, ``R = R_a^T``.

    Args:
        a: Poses ``(..., 7)``.

    Returns:
        Poses ``(..., 7)`` with canonical quaternions.
    """
    from push_envs._poses_jit import on_rows

    a = as_poses(a, "a")
    return on_rows("inverse", a, a, lambda x, _: inverse_reference(x))


def inverse_reference(a: ArrayLike) -> NDArray[np.float64]:
    """:func:`inverse` with numpy and scipy: the slow twin of the compiled kernel."""
    a = as_poses(a, "a")
    batch = a.shape[:-1]
    flat = a.reshape(-1, POSE_DIM)
    if flat.shape[0] == 0:
        return np.empty((*batch, POSE_DIM))
    r_inv = _rotations(flat[:, 3:]).inv()
    out = _join(-_apply(r_inv, flat[:, :3]), r_inv.as_quat())
    return out.reshape(*batch, POSE_DIM)


def mean_pose(poses: ArrayLike, weights: ArrayLike | None = None) -> NDArray[np.float64]:
    """Weighted mean of poses over the second-to-last axis: ``(..., P, 7)`` -> ``(..., 7)``.

    Positions are averaged; the rotation is the weighted quaternion average of Markley et
    al. (2007), the eigenvector of ``sum_p w_p q_p q_p^T`` with the largest eigenvalue
    (sign-blind, and the same as :meth:`scipy.spatial.transform.Rotation.mean`, here
    batched over the leading axes).

    Args:
        poses: ``(..., P, 7)``.
        weights: ``(..., P)`` non-negative (each row with a positive sum); ``None`` for
            equal weights.

    Returns:
        ``(..., 7)`` poses with canonical unit quaternions.
    """
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-1] != POSE_DIM:
        raise ValueError(f"poses has shape {arr.shape}, expected (..., P, 7)")
    w = np.ones(arr.shape[:-1]) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != arr.shape[:-1]:
        raise ValueError(f"weights has shape {w.shape}, expected {arr.shape[:-1]}")
    total = w.sum(axis=-1, keepdims=True)
    if np.any(w < 0) or not np.all(total > 0):
        raise ValueError("weights must be non-negative with a positive sum per mean")
    w = w / total
    position = np.einsum("...p,...pk->...k", w, arr[..., :3])
    q = _unit(arr[..., 3:])
    _, vectors = np.linalg.eigh(np.einsum("...p,...pi,...pj->...ij", w, q, q))
    return _join(position, vectors[..., -1])


def relative(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Relative transform ``T^{A,B} = T_a^{-1} T_b`` (= ``compose(inverse(a), b)``).

    With ``a`` and ``b`` the poses of frames ``A`` and ``B`` in a common frame, the result
    is the pose of ``B`` expressed in ``A``, so ``compose(a, relative(a, b)) == b``.

    Args:
        a: Poses ``(..., 7)``.
        b: Poses ``(..., 7)``, broadcast against ``a``.

    Returns:
        Poses of the broadcast shape ``(..., 7)`` with canonical quaternions.
    """
    from push_envs._poses_jit import on_rows

    return on_rows("relative", as_poses(a, "a"), as_poses(b, "b"), relative_reference)


def relative_reference(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """:func:`relative` with numpy and scipy: the slow twin of the compiled kernel."""
    batch, (fa, fb) = _broadcast_flat(as_poses(a, "a"), as_poses(b, "b"))
    if fa.shape[0] == 0:
        return np.empty((*batch, POSE_DIM))
    qa_inv = _unit(fa[:, 3:]) * np.array([-1.0, -1.0, -1.0, 1.0])
    out = _join(
        _apply(_rotations(qa_inv), fb[:, :3] - fa[:, :3]), _quat_multiply(qa_inv, _unit(fb[:, 3:]))
    )
    return out.reshape(*batch, POSE_DIM)


def transform_points(pose: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Map points from the frame of ``pose`` to its parent frame: ``x' = R x + p``.

    Args:
        pose: Poses ``(..., 7)``.
        points: Points in metres, ``(..., N, 3)`` or ``(N, 3)``; the leading dimensions
            broadcast against those of ``pose``. A single point ``(3,)`` is also accepted.

    Returns:
        Points ``(..., N, 3)`` with the broadcast batch shape, or ``(..., 3)`` for a single
        point.

    Raises:
        ValueError: If ``pose`` is not ``(..., 7)`` or ``points`` is not ``(..., 3)``.

    Note:
        A ``(B, 7)`` pose with ``(B, 3)`` points is read as ``B`` poses each applied to the
        same ``B`` points (result ``(B, B, 3)``); pass ``points[:, None, :]`` to transform
        one point per pose.
    """
    pose = as_poses(pose, "pose")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 0 or pts.shape[-1] != 3:
        raise ValueError(f"points has shape {pts.shape}, expected (..., N, 3) or (3,)")
    single = pts.ndim == 1
    if single:
        pts = pts[None, :]
    matrices = _rotation_matrices(pose[..., 3:])
    out = np.einsum("...ij,...nj->...ni", matrices, pts) + pose[..., None, :3]
    return out[..., 0, :] if single else out


def _rotation_matrices(quats: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices ``(..., 3, 3)`` from quaternions ``(..., 4)``."""
    batch = quats.shape[:-1]
    flat = quats.reshape(-1, 4)
    if flat.shape[0] == 0:
        return np.empty((*batch, 3, 3))
    return _rotations(flat).as_matrix().reshape(*batch, 3, 3)


def to_matrix(poses: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous matrices of poses.

    Args:
        poses: Poses ``(..., 7)``.

    Returns:
        Array ``(..., 4, 4)`` with rotation block ``R`` and translation column ``p``.
    """
    poses = as_poses(poses, "poses")
    out = np.zeros((*poses.shape[:-1], 4, 4))
    out[..., :3, :3] = _rotation_matrices(poses[..., 3:])
    out[..., :3, 3] = poses[..., :3]
    out[..., 3, 3] = 1.0
    return out


def from_matrix(matrices: ArrayLike) -> NDArray[np.float64]:
    """Poses from homogeneous matrices (the inverse of :func:`to_matrix`).

    Args:
        matrices: Array ``(..., 4, 4)``; the rotation block is orthonormalised by scipy and
            the last row is ignored.

    Returns:
        Poses ``(..., 7)`` with canonical quaternions.
    """
    m = np.asarray(matrices, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (4, 4):
        raise ValueError(f"matrices has shape {m.shape}, expected (..., 4, 4)")
    batch = m.shape[:-2]
    flat = m.reshape(-1, 4, 4)
    if flat.shape[0] == 0:
        return np.empty((*batch, POSE_DIM))
    quats = Rotation.from_matrix(flat[:, :3, :3]).as_quat()
    return _join(flat[:, :3, 3], quats).reshape(*batch, POSE_DIM)


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64]:
    """Angles (rad) wrapped to ``[-pi, pi]``."""
    a = np.asarray(angle, dtype=np.float64)
    return np.arctan2(np.sin(a), np.cos(a))


def planar_yaw(poses: ArrayLike, rest_orientation: ArrayLike | None = None) -> NDArray[np.float64]:
    """Yaw (rad, in ``[-pi, pi]``) of poses about frame O's z axis, from a rest orientation.

    The z angle of ``R @ R_rest.T`` (intrinsic z-y-x Euler angles): the heading of an
    object sliding flat from its rest orientation, 0 at rest.

    Args:
        poses: ``(..., 7)`` poses.
        rest_orientation: ``(4,)`` rest quaternion ``[x, y, z, w]``; ``None``: identity.

    Returns:
        ``(...,)`` yaw angles.
    """
    p = as_poses(poses, "poses")
    q = p[..., 3:7]
    if rest_orientation is not None:
        rest = np.concatenate([np.zeros(3), np.asarray(rest_orientation, dtype=np.float64)])
        q = compose(p, inverse(rest))[..., 3:7]
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # the (1, 0) and (0, 0) entries of the rotation matrix, up to the same factor |q|^2
    return np.arctan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z)
