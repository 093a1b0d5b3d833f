"""Parameterisations of rigid transforms and the kernel distances of Kopicki et al. §8.2.

The KDE/KDEF learners encode every rigid transform ``T`` (a pose ``(..., 7)``, see
:mod:`push_envs.poses`) as a parameter vector and compare vectors with a distance
``d(x, x̂, h)`` inside the kernel ``K = exp(-d / 2)`` (eq. 16). The paper studies three
variants, named by the letter that ends a model name (``KDEF-GAEq``):

========  ======  ===  ==========================================  =======================
name      letter  dim  vector                                      distance (bandwidth len)
========  ======  ===  ==========================================  =======================
euler     e       6    ``[x, y, z, roll, pitch, yaw]``             Gaussian, eq. 17 (6)
quat      q       7    ``[x, y, z, qx, qy, qz, qw]``, ``qw >= 0``  Gaussian, eq. 17 (7)
vmf       v       7    same as ``quat``                            Gauss + vMF, eq. 18 (4)
========  ======  ===  ==========================================  =======================

Bandwidths. In eq. 17 the diagonal bandwidth ``H = diag(h)`` is a matrix of *variances*
(units m² for positions, rad² for Euler angles, 1 for quaternion components), so
``d_N = Σ_i (x_i - x̂_i)² / h_i``. In eq. 19 ``h^(q)`` multiplies the distance: it is a
*concentration* (the vMF κ, dimensionless), not a variance; for a small rotation angle
``φ`` between ``q`` and ``q̂``, ``d_V ≈ h^(q) φ² / 4``, like a Gaussian on ``φ`` with variance
``4 / h^(q)``.
"""

from __future__ import annotations

import abc
import warnings
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from push_envs.poses import POSE_DIM, canonical_quaternion

__all__ = [
    "EULER",
    "PARAMETERISATIONS",
    "QUAT",
    "VMF",
    "EulerParameterisation",
    "Parameterisation",
    "QuatParameterisation",
    "VMFParameterisation",
    "gauss_vmf_distance",
    "gaussian_distance",
    "get_parameterisation",
    "vmf_distance",
]


# ----------------------------------------------------------------------------------------
# Distances (eqs. 17-19)
# ----------------------------------------------------------------------------------------
def _as_last(x: ArrayLike, name: str, size: int | None = None) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0:
        raise ValueError(f"{name} has shape (), expected (..., D)")
    if size is not None and arr.shape[-1] != size:
        raise ValueError(f"{name} has shape {arr.shape}, expected (..., {size})")
    return arr


def _check_positive(h: NDArray[np.float64], name: str) -> None:
    if not np.all(h > 0.0):  # also rejects NaN
        raise ValueError(f"{name} must be positive and finite, got {h}")


def gaussian_distance(x: ArrayLike, xhat: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
    """Squared Mahalanobis distance of a diagonal Gaussian kernel (eq. 17).

    ``d_N(x, x̂, h) = (x - x̂)^T H^{-1} (x - x̂)`` with ``H = diag(h)``.

    Args:
        x: Query vectors ``(..., D)``.
        xhat: Kernel centres ``(..., D)``, broadcast against ``x`` (e.g. ``x[:, None]``
            against ``xhat[None]`` for all query/kernel pairs).
        h: Bandwidth *variances* ``(..., D)`` (or ``(D,)``), the diagonal of ``H``, in the
            squared units of ``x``; must be positive.

    Returns:
        Distances of the broadcast batch shape ``(...)``, dimensionless.
    """
    x = _as_last(x, "x")
    xhat = _as_last(xhat, "xhat")
    h = _as_last(h, "h")
    _check_positive(h, "h")
    diff = x - xhat
    return np.sum(diff * diff / h, axis=-1)


def vmf_distance(q: ArrayLike, qhat: ArrayLike, h_q: ArrayLike) -> NDArray[np.float64]:
    """Von Mises-Fisher quaternion distance (eq. 19): ``2 h^(q) (1 - |q · q̂|)``.

    The absolute value makes ``q`` and ``-q`` (the same rotation) equally close. Inputs are
    assumed to be unit quaternions (they are not renormalised); the bracket is clipped at
    zero so rounding cannot make the distance negative.

    Args:
        q: Query quaternions ``(..., 4)``, scalar-last.
        qhat: Kernel quaternions ``(..., 4)``, broadcast against ``q``.
        h_q: Concentration ``h^(q)`` (dimensionless, larger is narrower), a scalar or an
            array broadcasting against the batch shape ``(...)``; must be positive.

    Returns:
        Distances of the broadcast batch shape ``(...)``.
    """
    q = _as_last(q, "q", 4)
    qhat = _as_last(qhat, "qhat", 4)
    h_q = np.asarray(h_q, dtype=np.float64)
    _check_positive(h_q, "h_q")
    dot = np.abs(np.sum(q * qhat, axis=-1))
    return 2.0 * h_q * np.maximum(1.0 - dot, 0.0)


def gauss_vmf_distance(x: ArrayLike, xhat: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
    """Product of a Gaussian position kernel and a vMF rotation kernel (eq. 18).

    ``d_NV(x, x̂, h) = d_N(p, p̂, h^(p)) + d_V(q, q̂, h^(q))`` with ``h = [h^(p); h^(q)]``.

    Args:
        x: Query poses ``(..., 7)``, ``[p (3), q (4)]``.
        xhat: Kernel poses ``(..., 7)``, broadcast against ``x``.
        h: Bandwidths ``(..., 4)``: three position variances ``h^(p)`` (m²) followed by the
            quaternion concentration ``h^(q)`` (dimensionless).

    Returns:
        Distances of the broadcast batch shape ``(...)``.
    """
    x = _as_last(x, "x", POSE_DIM)
    xhat = _as_last(xhat, "xhat", POSE_DIM)
    h = _as_last(h, "h", 4)
    return gaussian_distance(x[..., :3], xhat[..., :3], h[..., :3]) + vmf_distance(
        x[..., 3:], xhat[..., 3:], h[..., 3]
    )


# ----------------------------------------------------------------------------------------
# Parameterisations
# ----------------------------------------------------------------------------------------
def _as_poses(poses: ArrayLike, name: str = "poses") -> NDArray[np.float64]:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != POSE_DIM:
        raise ValueError(f"{name} has shape {arr.shape}, expected (..., {POSE_DIM})")
    return arr


class Parameterisation(abc.ABC):
    """A bijection between poses ``(..., 7)`` and parameter vectors ``(..., dim)``.

    Attributes:
        name: Long name (``"euler"``, ``"quat"``, ``"vmf"``).
        letter: The paper's one-letter suffix (``"e"``, ``"q"``, ``"v"``).
        dim: Length of a parameter vector.
        bandwidth_dim: Length of the bandwidth vector ``h`` taken by :meth:`distance`.
    """

    name: ClassVar[str]
    letter: ClassVar[str]
    dim: ClassVar[int]
    bandwidth_dim: ClassVar[int]

    @abc.abstractmethod
    def encode(self, poses: ArrayLike) -> NDArray[np.float64]:
        """Poses ``(..., 7)`` to parameter vectors ``(..., dim)``."""

    @abc.abstractmethod
    def decode(self, params: ArrayLike) -> NDArray[np.float64]:
        """Parameter vectors ``(..., dim)`` to poses ``(..., 7)`` with canonical quaternions."""

    @abc.abstractmethod
    def distance(self, x: ArrayLike, xhat: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
        """Kernel distance between encoded vectors, ``h`` of shape ``(..., bandwidth_dim)``."""

    def _check_params(self, params: ArrayLike) -> NDArray[np.float64]:
        arr = np.asarray(params, dtype=np.float64)
        if arr.ndim == 0 or arr.shape[-1] != self.dim:
            raise ValueError(f"params has shape {arr.shape}, expected (..., {self.dim})")
        return arr


_GIMBAL_BAND = 1e-6
"""Half-width (rad) of the band around pitch ±90° where Euler angles are recomputed."""

_GIMBAL_COS = 1e-14
"""Below this |cos(pitch)| a pose counts as exactly gimbal-locked (yaw set to 0)."""


def _unlock(angles: NDArray[np.float64], matrices: NDArray[np.float64]) -> NDArray[np.float64]:
    """Repair scipy's extrinsic-xyz angles ``(n, 3)`` near pitch ±90°.

    With ``R = Rz(yaw) Ry(pitch) Rx(roll)``, at pitch ``±π/2`` the rotation is
    ``Rz(yaw ∓ roll) Ry(±π/2)``: the combination ``roll ∓ yaw`` is well conditioned and
    scipy computes it accurately, while the other is fixed only by the small entries
    ``R10 = sin(yaw) cos(pitch)``, ``R00 = cos(yaw) cos(pitch)``. Inside its 1e-7 rad lock
    band scipy drops it (yaw = 0); here yaw is taken from those entries instead (its error
    ``~1e-16 / cos(pitch)`` is multiplied by ``cos(pitch)`` in ``R``) and roll from the
    conserved combination. Rows with ``|cos(pitch)| < _GIMBAL_COS`` keep scipy's answer.
    """
    out = angles.copy()
    cos_pitch = np.hypot(matrices[:, 0, 0], matrices[:, 1, 0])
    redo = cos_pitch >= _GIMBAL_COS
    sign = np.sign(angles[:, 1])  # +1: roll - yaw conserved; -1: roll + yaw conserved
    conserved = angles[:, 0] - sign * angles[:, 2]
    yaw = np.arctan2(matrices[:, 1, 0], matrices[:, 0, 0])
    roll = conserved + sign * yaw
    roll = np.mod(roll + np.pi, 2.0 * np.pi) - np.pi
    out[redo, 0] = roll[redo]
    out[redo, 2] = yaw[redo]
    return out


@dataclass(frozen=True)
class EulerParameterisation(Parameterisation):
    """Position and extrinsic x-y-z Euler angles: ``[x, y, z, roll, pitch, yaw]``.

    Convention: scipy's extrinsic ``"xyz"`` (lower case), i.e. rotate about the fixed world
    x axis by ``roll``, then about the fixed y axis by ``pitch``, then about the fixed z
    axis by ``yaw``: ``R = Rz(yaw) Ry(pitch) Rx(roll)``. Angles are in radians, ``roll`` and
    ``yaw`` in ``(-π, π]`` (``-π`` is mapped to ``π``) and ``pitch`` in ``[-π/2, π/2]``. For a
    pose resting on the table, ``yaw`` is the heading about the table normal.

    Gimbal lock: near ``pitch = ±π/2`` only ``roll ∓ yaw`` is well determined. scipy treats
    ``|pitch ∓ π/2| < 1e-7`` as locked and drops the other combination, which costs up to
    ``2e-7`` rad; within ``1e-6`` rad of the lock this class therefore takes ``yaw`` from the
    rotation matrix (``atan2(R10, R00)``) and ``roll`` from scipy's accurate ``roll ∓ yaw``,
    which keeps ``decode(encode(p))`` exact to ~1e-15. At exactly ``±π/2``
    (``|cos pitch| < 1e-14``) ``yaw`` is set to ``0`` and ``roll`` carries the whole rotation
    about the aligned x/z axis (``roll - yaw`` at ``+π/2``, ``roll + yaw`` at ``-π/2``),
    silently (no gimbal-lock warning).

    Note that the Gaussian distance on Euler vectors is, as in the paper, not wrapped: a yaw
    of ``π - ε`` and ``-π + ε`` are far apart.
    """

    name: ClassVar[str] = "euler"
    letter: ClassVar[str] = "e"
    dim: ClassVar[int] = 6
    bandwidth_dim: ClassVar[int] = 6
    seq: ClassVar[str] = "xyz"

    def encode(self, poses: ArrayLike) -> NDArray[np.float64]:
        """Poses ``(..., 7)`` to ``[x, y, z, roll, pitch, yaw]`` ``(..., 6)`` (m, rad)."""
        poses = _as_poses(poses)
        batch = poses.shape[:-1]
        flat = poses.reshape(-1, POSE_DIM)
        if flat.shape[0] == 0:
            return np.empty((*batch, self.dim))
        rot = Rotation.from_quat(flat[:, 3:])
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*[Gg]imbal lock.*")
            angles = rot.as_euler(self.seq)
        near = np.flatnonzero(np.abs(np.abs(angles[:, 1]) - np.pi / 2) < _GIMBAL_BAND)
        if near.size:
            angles[near] = _unlock(angles[near], rot[near].as_matrix())
        wrapped = angles[:, [0, 2]]
        angles[:, [0, 2]] = np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)
        return np.concatenate([flat[:, :3], angles], axis=-1).reshape(*batch, self.dim)

    def decode(self, params: ArrayLike) -> NDArray[np.float64]:
        """``[x, y, z, roll, pitch, yaw]`` ``(..., 6)`` to poses ``(..., 7)``."""
        params = self._check_params(params)
        batch = params.shape[:-1]
        flat = params.reshape(-1, self.dim)
        if flat.shape[0] == 0:
            return np.empty((*batch, POSE_DIM))
        quats = Rotation.from_euler(self.seq, flat[:, 3:]).as_quat()
        out = np.concatenate([flat[:, :3], canonical_quaternion(quats)], axis=-1)
        return out.reshape(*batch, POSE_DIM)

    def distance(self, x: ArrayLike, xhat: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
        """Gaussian distance (eq. 17); ``h`` are 6 variances (m², rad²)."""
        return gaussian_distance(x, xhat, _as_last(h, "h", self.bandwidth_dim))


@dataclass(frozen=True)
class QuatParameterisation(Parameterisation):
    """Position and canonical unit quaternion: ``[x, y, z, qx, qy, qz, qw]``.

    ``encode`` normalises the quaternion and makes its sign canonical (``qw >= 0``, ties
    broken on the first nonzero of ``qx, qy, qz``; see
    :func:`push_envs.poses.canonical_quaternion`), so ``q`` and ``-q`` encode
    identically and the Gaussian distance (eq. 17) on the vector is meaningful for
    rotations up to 180°. ``decode`` renormalises the quaternion (kernel means or optimiser
    candidates need not be unit) and returns it canonical.
    """

    name: ClassVar[str] = "quat"
    letter: ClassVar[str] = "q"
    dim: ClassVar[int] = 7
    bandwidth_dim: ClassVar[int] = 7

    def encode(self, poses: ArrayLike) -> NDArray[np.float64]:
        """Poses ``(..., 7)`` to canonical vectors ``(..., 7)``."""
        return self._normalised(_as_poses(poses), "poses")

    def decode(self, params: ArrayLike) -> NDArray[np.float64]:
        """Vectors ``(..., 7)`` to poses ``(..., 7)`` with unit canonical quaternions."""
        return self._normalised(self._check_params(params), "params")

    @staticmethod
    def _normalised(arr: NDArray[np.float64], name: str) -> NDArray[np.float64]:
        norms = np.linalg.norm(arr[..., 3:], axis=-1, keepdims=True)
        if not np.all(norms > 0.0):
            raise ValueError(f"{name} has a zero or non-finite quaternion norm")
        return np.concatenate([arr[..., :3], canonical_quaternion(arr[..., 3:] / norms)], -1)

    def distance(self, x: ArrayLike, xhat: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
        """Gaussian distance (eq. 17); ``h`` are 7 variances (m², then dimensionless)."""
        return gaussian_distance(x, xhat, _as_last(h, "h", self.bandwidth_dim))


@dataclass(frozen=True)
class VMFParameterisation(QuatParameterisation):
    """The ``quat`` vector layout paired with the Gaussian + von Mises-Fisher distance.

    Encoding and decoding are those of :class:`QuatParameterisation`; the kernel distance
    is eq. 18, whose rotation part ``2 h^(q) (1 - |q · q̂|)`` is sign-invariant on its own.
    """

    name: ClassVar[str] = "vmf"
    letter: ClassVar[str] = "v"
    dim: ClassVar[int] = 7
    bandwidth_dim: ClassVar[int] = 4

    def distance(self, x: ArrayLike, xhat: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
        """Eq. 18; ``h = [3 position variances (m²), quaternion concentration]``."""
        return gauss_vmf_distance(x, xhat, h)


EULER = EulerParameterisation()
QUAT = QuatParameterisation()
VMF = VMFParameterisation()

PARAMETERISATIONS: dict[str, Parameterisation] = {p.name: p for p in (EULER, QUAT, VMF)}
"""The three parameterisations by long name."""

_ALIASES: dict[str, Parameterisation] = {
    **PARAMETERISATIONS,
    **{p.letter: p for p in PARAMETERISATIONS.values()},
}


def get_parameterisation(name: str | Parameterisation) -> Parameterisation:
    """Look up a parameterisation by name.

    Args:
        name: ``"euler"``/``"e"``, ``"quat"``/``"q"`` or ``"vmf"``/``"v"`` (case
            insensitive), or a :class:`Parameterisation`, returned unchanged.

    Returns:
        The shared (immutable) parameterisation instance.

    Raises:
        ValueError: For any other name; the message lists the valid names.
    """
    if isinstance(name, Parameterisation):
        return name
    if isinstance(name, str):
        found = _ALIASES.get(name.strip().lower())
        if found is not None:
            return found
    valid = ", ".join(f"{p.name!r}/{p.letter!r}" for p in PARAMETERISATIONS.values())
    raise ValueError(f"unknown parameterisation {name!r}; valid names are {valid}")
