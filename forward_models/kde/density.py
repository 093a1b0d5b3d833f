"""Kernel sets of the KDE/KDEF learners (Kopicki et al. §8.2): bandwidths, top-r, densities.

A :class:`KernelSet` holds the ``M`` training pairs ``(x̂_j, ŷ_j)`` of one factor, encoded
in a rotation parameterisation (``x`` is several poses side by side, ``y`` one or more), and
the diagonal bandwidths of eq. 15. Conventions:

- **Bandwidths** follow :mod:`forward_models.parameterisation`: Gaussian entries are
  *variances*, the vMF entry ``h^(q)`` a *concentration*. Silverman's multivariate rule of
  thumb (Scott & Sain 2004) gives a per-dimension standard deviation
  ``s_i = σ_i (4 / ((d + 2) M))^{1 / (d + 4)}`` with ``d`` the dimension of the joint
  ``(x, y)`` space and ``σ_i`` the robust spread ``min(std, IQR / 1.349)`` of component
  ``i`` (docs/design-notes.md, "KDE bandwidths: robust Silverman"); the bandwidth scale
  ``θ`` multiplies ``s_i`` (so variances scale by ``θ²``). For vMF rotations the four
  quaternion components share one ``s_q`` (the root mean of their variances) and
  ``h^(q) = 1 / s_q²``, because for unit quaternions
  ``d_V = 2 h^(q) (1 - |q·q̂|) = h^(q) |q - q̂|²``: the same width as a Gaussian of
  variance ``s_q²`` on each component. Each ``σ_i`` is floored (:data:`STD_FLOOR`) so a
  constant input (the table height) does not produce a zero bandwidth.
- **Top-r** (Fig. 8 "only the r kernels with the highest weights"): ``x`` is scaled so the
  Euclidean distance is the kernel distance (``x / sqrt(h)``; for vMF quaternions
  ``sqrt(h^(q)) q``, exact while ``q·q̂ >= 0``, which the canonical sign makes the usual
  case) and a :class:`scipy.spatial.cKDTree` returns the ``r`` nearest; their weights are
  then recomputed with the exact distance of the parameterisation.
- **Far queries**: kernels whose input distance exceeds :data:`FAR_DISTANCE_PER_DIM` times
  the input dimension (on average more than 6 bandwidths per dimension) get weight zero;
  a query with no kernel left has no usable kernel in this factor.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from forward_models.parameterisation import Parameterisation

__all__ = [
    "FAR_DISTANCE_PER_DIM",
    "KIND_EULER",
    "KIND_QUAT",
    "KIND_VMF",
    "KernelSet",
    "TopKernels",
    "kind_of",
    "log_product",
    "silverman_factor",
    "support_weights",
]

KIND_EULER, KIND_QUAT, KIND_VMF = 0, 1, 2
FAR_DISTANCE_PER_DIM = 36.0
"""A kernel is unusable beyond ``36 * dim(x)`` input distance (6 bandwidths per dimension)."""

STD_FLOOR = {"position": 1e-4, "angle": 1e-3, "quaternion": 5e-4}
"""Smallest data standard deviation used by Silverman's rule: metres, radians, unitless."""

LOG_WEIGHT_FLOOR = math.log(1e-8)
"""Kernels weighted below ``1e-8`` of the best one are dropped from a factor's mixture."""


def kind_of(param: Parameterisation) -> int:
    """The numba kernel code of a parameterisation."""
    return {"euler": KIND_EULER, "quat": KIND_QUAT, "vmf": KIND_VMF}[param.name]


def silverman_factor(d: int, m: int) -> float:
    """Silverman's multivariate rule of thumb ``(4 / ((d + 2) m))^{1 / (d + 4)}``."""
    return float((4.0 / ((d + 2) * max(m, 1))) ** (1.0 / (d + 4)))


def _floors(param: Parameterisation) -> NDArray[np.float64]:
    rot = STD_FLOOR["angle"] if param.name == "euler" else STD_FLOOR["quaternion"]
    return np.array([STD_FLOOR["position"]] * 3 + [rot] * (param.dim - 3))


def pose_bandwidths(
    param: Parameterisation, values: NDArray[np.float64], factor: float
) -> NDArray[np.float64]:
    """Bandwidths ``(P, bandwidth_dim)`` of ``P`` encoded poses ``values`` ``(M, P, dim)``."""
    q25, q75 = np.percentile(values, [25.0, 75.0], axis=0)
    spread = np.minimum(values.std(axis=0), (q75 - q25) / 1.349)  # robust: min(σ, IQR/1.349)
    std = np.maximum(spread, _floors(param)) * factor  # (P, dim)
    if param.name == "vmf":
        s_q = np.sqrt(np.mean(std[:, 3:] ** 2, axis=1, keepdims=True))
        return np.concatenate([std[:, :3] ** 2, 1.0 / s_q**2], axis=1)
    return std**2


def _scales(param: Parameterisation, h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-component multipliers ``(P, dim)`` turning kernel distance into Euclidean."""
    if param.name == "vmf":
        return np.concatenate([1.0 / np.sqrt(h[:, :3]), np.repeat(np.sqrt(h[:, 3:]), 4, 1)], 1)
    return 1.0 / np.sqrt(h)


def pose_distance(
    param: Parameterisation, x: NDArray, xhat: NDArray, h: NDArray
) -> NDArray[np.float64]:
    """Kernel distance summed over poses: ``x``, ``xhat`` ``(..., P*dim)``, ``h`` ``(P, bw)``."""
    p = h.shape[0]
    xs = x.reshape(*x.shape[:-1], p, param.dim)
    xh = xhat.reshape(*xhat.shape[:-1], p, param.dim)
    return np.sum(param.distance(xs, xh, h), axis=-1)


class TopKernels:
    """The ``r`` best kernels of ``n`` queries in one factor.

    Attributes:
        index: ``(n, r)`` kernel indices (``-1`` where unusable).
        log_weight: ``(n, r)`` normalised log weights (``-inf`` where unusable), sorted
            best first.
        count: ``(n,)`` number of usable kernels (0: the query is far from all data).
        best_distance: ``(n,)`` kernel distance ``d`` (eq. 17-19, summed over the input
            dimensions) of the nearest kernel; ``inf`` where none is usable.
    """

    __slots__ = ("best_distance", "count", "index", "log_weight")

    def __init__(
        self, index: NDArray, log_weight: NDArray, count: NDArray, best_distance: NDArray
    ) -> None:
        self.index = index
        self.log_weight = log_weight
        self.count = count
        self.best_distance = best_distance


class KernelSet:
    """The kernels of one factor: centres, bandwidths and a KD-tree on scaled inputs.

    Args:
        param: the rotation parameterisation.
        x: ``(M, Px*dim)`` encoded input centres.
        y: ``(M, Py*dim)`` encoded output centres.
        hx: ``(Px, bandwidth_dim)`` input bandwidths.
        hy: ``(Py, bandwidth_dim)`` output bandwidths.
    """

    def __init__(
        self,
        param: Parameterisation,
        x: NDArray[np.float64],
        y: NDArray[np.float64],
        hx: NDArray[np.float64],
        hy: NDArray[np.float64],
    ) -> None:
        self.param = param
        self.x = np.ascontiguousarray(x, dtype=np.float64)
        self.y = np.ascontiguousarray(y, dtype=np.float64)
        self.hx = np.asarray(hx, dtype=np.float64)
        self.hy = np.asarray(hy, dtype=np.float64)
        self.y_mask = np.ones((self.hy.shape[0], param.dim))  # output components scored
        self.x_scale = _scales(param, self.hx).reshape(-1)
        self.tree = cKDTree(self.x * self.x_scale, balanced_tree=False, compact_nodes=False)
        self.far = FAR_DISTANCE_PER_DIM * self.x.shape[1]

    @classmethod
    def fit(
        cls,
        param: Parameterisation,
        x_poses: NDArray[np.float64],
        y_poses: NDArray[np.float64],
        bandwidth_scale: float,
    ) -> KernelSet:
        """Kernels from training poses ``x_poses`` ``(M, Px, 7)``, ``y_poses`` ``(M, Py, 7)``."""
        m = len(x_poses)
        x = param.encode(x_poses)
        y = param.encode(y_poses)
        d = (x_poses.shape[1] + y_poses.shape[1]) * param.dim
        factor = silverman_factor(d, m) * bandwidth_scale
        hx = pose_bandwidths(param, x, factor)
        hy = pose_bandwidths(param, y, factor)
        return cls(param, x.reshape(m, -1), y.reshape(m, -1), hx, hy)

    def __len__(self) -> int:
        return len(self.x)

    def arrays(self, prefix: str) -> dict[str, NDArray]:
        """Plain arrays for saving."""
        return {
            f"{prefix}x": self.x,
            f"{prefix}y": self.y,
            f"{prefix}hx": self.hx,
            f"{prefix}hy": self.hy,
        }

    @classmethod
    def from_arrays(cls, param: Parameterisation, arrays: dict, prefix: str) -> KernelSet:
        """The kernel set saved by :meth:`arrays` under ``prefix``."""
        return cls(
            param,
            arrays[f"{prefix}x"],
            arrays[f"{prefix}y"],
            arrays[f"{prefix}hx"],
            arrays[f"{prefix}hy"],
        )

    def top(
        self, xq: NDArray[np.float64], r: int, *, log_weight_floor: float = LOG_WEIGHT_FLOOR
    ) -> TopKernels:
        """The ``r`` most weighted kernels of encoded queries ``xq`` ``(n, Px*dim)``."""
        n = len(xq)
        r = max(1, min(r, len(self)))
        if n == 0:
            return TopKernels(
                np.zeros((0, r), np.int64), np.zeros((0, r)), np.zeros(0, np.int64), np.zeros(0)
            )
        _, idx = self.tree.query(
            xq * self.x_scale, k=r, distance_upper_bound=math.sqrt(self.far) * 1.01
        )
        idx = idx.reshape(n, r)
        valid = idx < len(self)
        safe = np.where(valid, idx, 0)
        d = pose_distance(self.param, xq[:, None, :], self.x[safe], self.hx)
        logw = np.where(valid & (d <= self.far), -0.5 * d, -np.inf)
        order = np.argsort(-logw, axis=1, kind="stable")
        logw = np.take_along_axis(logw, order, 1)
        idx = np.take_along_axis(safe, order, 1)
        best = logw[:, :1]
        usable = np.isfinite(best)
        best_distance = np.where(usable[:, 0], -2.0 * best[:, 0], np.inf)
        logw = np.where(usable & (logw >= best + log_weight_floor), logw, -np.inf)
        shifted = np.where(np.isfinite(logw), np.exp(logw - np.where(usable, best, 0.0)), 0.0)
        norm = np.where(usable, best + np.log(np.maximum(shifted.sum(1, keepdims=True), 1e-300)), 0)
        logw = logw - norm
        count = np.isfinite(logw).sum(axis=1)
        idx = np.where(np.isfinite(logw), idx, -1)
        return TopKernels(idx, logw, count, best_distance)


# --------------------------------------------------------------------------- numba kernels
@numba.njit(cache=True, inline="always")
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):  # scalar-last Hamilton product
    return (
        a3 * b0 + a0 * b3 + a1 * b2 - a2 * b1,
        a3 * b1 - a0 * b2 + a1 * b3 + a2 * b0,
        a3 * b2 + a0 * b1 - a1 * b0 + a2 * b3,
        a3 * b3 - a0 * b0 - a1 * b1 - a2 * b2,
    )


@numba.njit(cache=True, inline="always")
def _rotate(q0, q1, q2, q3, v0, v1, v2):
    # v + 2 w (u x v) + 2 u x (u x v), u = (q0, q1, q2), w = q3
    c0 = q1 * v2 - q2 * v1
    c1 = q2 * v0 - q0 * v2
    c2 = q0 * v1 - q1 * v0
    d0 = q1 * c2 - q2 * c1
    d1 = q2 * c0 - q0 * c2
    d2 = q0 * c1 - q1 * c0
    return v0 + 2 * (q3 * c0 + d0), v1 + 2 * (q3 * c1 + d1), v2 + 2 * (q3 * c2 + d2)


@numba.njit(cache=True)
def decode_candidate(c, kind, out):
    """Candidate vector ``c`` (dim) to pose ``out`` (7,), unit canonical quaternion."""
    out[0] = c[0]
    out[1] = c[1]
    out[2] = c[2]
    if kind == KIND_EULER:
        hr, hp, hy = 0.5 * c[3], 0.5 * c[4], 0.5 * c[5]
        # R = Rz(yaw) Ry(pitch) Rx(roll): q = qz * qy * qx
        a = _qmul(0.0, 0.0, math.sin(hy), math.cos(hy), 0.0, math.sin(hp), 0.0, math.cos(hp))
        q = _qmul(a[0], a[1], a[2], a[3], math.sin(hr), 0.0, 0.0, math.cos(hr))
        q0, q1, q2, q3 = q
    else:
        q0, q1, q2, q3 = c[3], c[4], c[5], c[6]
        nrm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        q0, q1, q2, q3 = q0 / nrm, q1 / nrm, q2 / nrm, q3 / nrm
    if q3 < 0 or (q3 == 0 and (q0 < 0 or (q0 == 0 and (q1 < 0 or (q1 == 0 and q2 < 0))))):
        q0, q1, q2, q3 = -q0, -q1, -q2, -q3
    out[3] = q0
    out[4] = q1
    out[5] = q2
    out[6] = q3


@numba.njit(cache=True)
def _encode_conjugated(t, q, frame, kind, out):
    """Encode ``F^{-1} Y F`` for motion ``Y = (t, q)`` and frame ``F`` (7,) into ``out``."""
    p0, p1, p2 = frame[0], frame[1], frame[2]
    f0, f1, f2, f3 = frame[3], frame[4], frame[5], frame[6]
    # rotation conj(F) q F, translation R_F^T (R_Y p_F + t - p_F)
    a = _qmul(-f0, -f1, -f2, f3, q[0], q[1], q[2], q[3])
    r0, r1, r2, r3 = _qmul(a[0], a[1], a[2], a[3], f0, f1, f2, f3)
    v = _rotate(q[0], q[1], q[2], q[3], p0, p1, p2)
    w = _rotate(-f0, -f1, -f2, f3, v[0] + t[0] - p0, v[1] + t[1] - p1, v[2] + t[2] - p2)
    out[0] = w[0]
    out[1] = w[1]
    out[2] = w[2]
    if r3 < 0 or (r3 == 0 and (r0 < 0 or (r0 == 0 and (r1 < 0 or (r1 == 0 and r2 < 0))))):
        r0, r1, r2, r3 = -r0, -r1, -r2, -r3
    if kind == KIND_EULER:
        # extrinsic xyz angles from the rotation matrix
        m20 = 2 * (r0 * r2 - r3 * r1)
        m21 = 2 * (r1 * r2 + r3 * r0)
        m22 = 1 - 2 * (r0 * r0 + r1 * r1)
        m10 = 2 * (r0 * r1 + r3 * r2)
        m00 = 1 - 2 * (r1 * r1 + r2 * r2)
        roll = math.atan2(m21, m22)
        pitch = math.asin(min(1.0, max(-1.0, -m20)))
        yaw = math.atan2(m10, m00)
        out[3] = roll if roll > -math.pi else math.pi
        out[4] = pitch
        out[5] = yaw if yaw > -math.pi else math.pi
    else:
        out[3] = r0
        out[4] = r1
        out[5] = r2
        out[6] = r3


@numba.njit(cache=True)
def log_product_one(cand, i, frames, counts, yhat, logw, hinv, tau, kind, pose, enc, bound):
    """:func:`log_product` of one candidate ``cand`` ``(D,)`` of query ``i``.

    ``pose`` ``(7,)`` and ``enc`` ``(P, D)`` are scratch arrays. Every factor's log density is at most 0 (normalised weights, ``d >= 0``, ``tau >= 0``), so the sum
    over the factors seen so far bounds the total from above: once it falls below
    ``bound`` the evaluation stops and returns that partial sum (still ``< bound``, so a
    comparison against ``bound`` is decided exactly as with the full sum). Pass ``-inf``
    for the exact value.
    """
    dim = cand.shape[0]
    nf, npose = frames.shape[1], frames.shape[2]
    decode_candidate(cand, kind, pose)
    t = pose[:3]
    q = pose[3:]
    total = 0.0
    for f in range(nf):
        k = counts[i, f]
        if k == 0:
            continue
        for p in range(npose):
            _encode_conjugated(t, q, frames[i, f, p], kind, enc[p])
        best = -np.inf
        acc = 0.0
        for j in range(k):
            d = 0.0
            for p in range(npose):
                off = p * dim
                if kind == KIND_VMF:
                    for e in range(3):
                        z = enc[p, e] - yhat[i, f, j, off + e]
                        d += z * z * hinv[f, p, e]
                    dot = 0.0
                    for e in range(3, 7):
                        dot += enc[p, e] * yhat[i, f, j, off + e]
                    d += 2.0 * hinv[f, p, 3] * max(1.0 - abs(dot), 0.0)
                else:
                    for e in range(dim):
                        z = enc[p, e] - yhat[i, f, j, off + e]
                        d += z * z * hinv[f, p, e]
            v = logw[i, f, j] - 0.5 * d
            if v > best:
                acc = acc * math.exp(best - v) + 1.0
                best = v
            else:
                acc += math.exp(v - best)
        total += tau[i, f] * (best + math.log(acc))
        if total < bound:
            return total
    return total


@numba.njit(cache=True)
def log_product(cand, frames, counts, yhat, logw, hinv, tau, kind):
    """Log of the tempered product of factor densities for every candidate (the DE objective).

    Args:
        cand: ``(n, S, D)`` candidate object motions in the parameterisation.
        frames: ``(n, F, P, 7)`` frames of each factor's ``P`` output poses (object frame).
        counts: ``(n, F)`` usable kernels per factor (0: the factor is off); the kernels
            of a factor are sorted best first, so the first ``counts`` are used.
        yhat: ``(n, F, r, P*D)`` output centres of each factor's top kernels.
        logw: ``(n, F, r)`` their normalised log weights.
        hinv: ``(F, P, D)`` inverse variances (vMF: ``[1/h_p (3), h_q, 0...]``).
        tau: ``(n, F)`` exponent of each factor's density, its support weight in
            ``[0, 1]`` (:func:`support_weights`).
        kind: parameterisation code.

    Returns:
        ``(n, S)``: ``sum_f tau_f logsumexp_j (log w_fj - d(y_f, ŷ_fj) / 2)`` over active factors,
        ``y_f = F^{-1} y F`` the candidate seen from the factor's frame (eq. 1).
    """
    n, s, dim = cand.shape
    out = np.zeros((n, s))
    pose = np.empty(7)
    enc = np.empty((frames.shape[2], dim))
    for i in range(n):
        for c in range(s):
            out[i, c] = log_product_one(
                cand[i, c], i, frames, counts, yhat, logw, hinv, tau, kind, pose, enc, -np.inf
            )
    return out


def support_weights(
    best_distance: NDArray[np.float64], x_dim: int, radius: float | None
) -> NDArray[np.float64]:
    """Support weights ``tau`` ``(n,)`` in ``[0, 1]`` of a factor's queries.

    ``delta = best_distance / x_dim`` is the nearest kernel's squared distance per input
    dimension, in bandwidths (the caller passes distances in the bandwidths of
    ``theta = 1``; inside the training data ``delta`` is well below the trusted region). A
    factor is trusted fully while ``delta <= (radius / 2)^2``, not at all beyond
    ``radius^2``, and linearly in between; its log density is multiplied by ``tau``.
    Without this, the ``r`` nearest kernels of a query far from the data (a novel action)
    give as sharp a conditional as a query inside it, and the product compromises with a
    factor that knows nothing there (docs/design-notes.md, "KDEF support tempering").

    Args:
        best_distance: ``(n,)`` kernel distance of each query's nearest kernel, summed over
            the input dimensions (``inf``: no usable kernel).
        x_dim: the factor's encoded input dimension.
        radius: ``support_radius`` in bandwidths (RMS per input dimension); ``None``
            keeps every factor at full weight (the paper).

    Returns:
        ``(n,)`` weights ``tau``; with ``radius=None`` 1 where a kernel is usable, else 0.
    """
    d = np.asarray(best_distance, dtype=np.float64)
    if radius is None:
        return np.where(np.isfinite(d), 1.0, 0.0)
    delta = d / max(x_dim, 1)
    lo, hi = (0.5 * radius) ** 2, radius**2
    return np.clip((hi - delta) / (hi - lo), 0.0, 1.0)


def inverse_variances(param: Parameterisation, hy: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(P, dim)`` multipliers for :func:`log_product` from bandwidths ``hy`` ``(P, bw)``."""
    out = np.zeros((hy.shape[0], param.dim))
    if param.name == "vmf":
        out[:, :3] = 1.0 / hy[:, :3]
        out[:, 3] = hy[:, 3]
    else:
        out[:] = 1.0 / hy
    return out


@numba.njit(cache=True)
def map_to_object(samples, frames, kind):
    """Encoded object motions ``F y_f F^{-1}`` of factor-frame samples ``(n, S, D)``.

    ``frames`` ``(n, S, 7)`` are each sample's factor frame ``F`` in the object frame;
    the result is in the parameterisation, quaternions unit and canonical.
    """
    n, s, dim = samples.shape
    out = np.empty((n, s, dim))
    pose = np.empty(7)
    inv = np.empty(7)
    for i in range(n):
        for c in range(s):
            decode_candidate(samples[i, c], kind, pose)
            f = frames[i, c]
            # F^{-1} = (-R^T p, conj(q)); then F y F^{-1} = G^{-1} y G with G = F^{-1}
            v = _rotate(-f[3], -f[4], -f[5], f[6], f[0], f[1], f[2])
            inv[0], inv[1], inv[2] = -v[0], -v[1], -v[2]
            inv[3], inv[4], inv[5], inv[6] = -f[3], -f[4], -f[5], f[6]
            _encode_conjugated(pose[:3], pose[3:], inv, kind, out[i, c])
    return out
