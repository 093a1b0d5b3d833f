"""One KDE/KDEF step as arrays: the factors' kernels per query, candidates, densities.

A step of ``n`` queries is a :class:`StepProblem` (per factor and query: output frames,
the top-``r`` kernels' outputs and log weights, the support weight ``tau``; per factor: the
inverse bandwidths). :func:`step_objective` is the tempered log of eq. 9 over it;
:func:`draw` samples candidate motions from the factors (Fig. 8); :func:`importance_pool`
and :func:`mean_motion` are the importance-weighted draws of ``n_samples`` and of
``point_estimate="mean"``; :func:`env_output_mask` is what the environment expert scores.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from forward_models.kde.density import KernelSet, kind_of, log_product, map_to_object
from forward_models.parameterisation import Parameterisation
from push_envs.poses import mean_pose

__all__ = [
    "SAMPLE_POOL",
    "Factor",
    "Objective",
    "StepProblem",
    "draw",
    "env_output_mask",
    "importance_pool",
    "mean_motion",
    "project",
    "step_objective",
]

SAMPLE_POOL = 4
"""Proposals per population member when sampling."""

Objective = Callable[[NDArray[np.int64], NDArray[np.float64]], NDArray[np.float64]]
"""``objective(rows, candidates (m, P, D)) -> (m, P)`` log densities of a step problem."""


class Factor(NamedTuple):
    """One factor of a step's product: its kernels and, per query, input and frames."""

    kernels: KernelSet
    x: NDArray[np.float64]  # (n, Px, 7) input poses
    frames: NDArray[np.float64]  # (n, P, 7) output frames in the object frame
    on: NDArray[np.bool_]  # (n,) applicability


class StepProblem(NamedTuple):
    """The arrays of :func:`log_product` for ``n`` queries (the first five are per query)."""

    frames: NDArray[np.float64]  # (n, F, P, 7)
    counts: NDArray[np.int64]  # (n, F)
    yhat: NDArray[np.float64]  # (n, F, r, P*D)
    logw: NDArray[np.float64]  # (n, F, r)
    tau: NDArray[np.float64]  # (n, F) support weights
    hinv: NDArray[np.float64]  # (F, P, D)
    std: NDArray[np.float64]  # (F, D) output std of slot 0 (sampling)

    def rows(self, keep: NDArray[np.bool_]) -> StepProblem:
        """The problem of the queries ``keep``."""
        return StepProblem(
            self.frames[keep],
            self.counts[keep],
            self.yhat[keep],
            self.logw[keep],
            self.tau[keep],
            self.hinv,
            self.std,
        )

    @property
    def kernel_args(self) -> tuple[NDArray, ...]:
        """``(frames, counts, yhat, logw, hinv, tau)``, the order of :func:`log_product`."""
        return (self.frames, self.counts, self.yhat, self.logw, self.hinv, self.tau)


def project(param: Parameterisation, cand: NDArray[np.float64]) -> NDArray[np.float64]:
    """Candidates ``(..., D)`` back on the parameterisation's manifold (unit quaternions, w >= 0)."""
    if param.name == "euler":
        return cand
    q = cand[..., 3:]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., 3:4] < 0, -q, q)
    return np.concatenate([cand[..., :3], q], axis=-1)


def step_objective(param: Parameterisation, prob: StepProblem) -> Objective:
    """The tempered log of eq. 9 over ``prob``'s factors, as a function of candidates."""
    kind = kind_of(param)

    def objective(idx: NDArray[np.int64], cand: NDArray[np.float64]) -> NDArray[np.float64]:
        return log_product(
            np.ascontiguousarray(cand),
            prob.frames[idx],
            prob.counts[idx],
            prob.yhat[idx],
            prob.logw[idx],
            prob.hinv,
            prob.tau[idx],
            kind,
        )

    return objective


def draw(
    param: Parameterisation,
    prob: StepProblem,
    size: int,
    rng: np.random.Generator,
    *,
    proposal: NDArray[np.int64] | None = None,
) -> NDArray[np.float64]:
    """``(n, size, D)`` candidate object motions sampled from the factors (Fig. 8).

    Each candidate comes from a factor drawn among the active ones in proportion to
    their support weights (Fig. 8 draws uniformly: all weights 1), or from the factor
    ``proposal[i]`` of query ``i`` if given.
    """
    n = prob.counts.shape[0]
    dim = param.dim
    share = np.where(prob.counts > 0, prob.tau, 0.0)
    if proposal is not None:
        share = np.zeros_like(share)
        share[np.arange(n), proposal] = 1.0
    cs = np.cumsum(share, axis=1)
    u = rng.random((n, size)) * cs[:, -1:]
    f = np.minimum(np.sum(cs[:, None, :] <= u[..., None], axis=2), share.shape[1] - 1)
    ii = np.arange(n)[:, None]
    lw = prob.logw[ii, f]  # (n, size, r)
    gumbel = -np.log(-np.log(rng.random(lw.shape)))
    j = np.argmax(np.where(np.isfinite(lw), lw + gumbel, -np.inf), axis=2)
    mean = prob.yhat[ii, f, j, :dim]
    noise = rng.standard_normal((n, size, dim)) * prob.std[f]
    frame = np.ascontiguousarray(prob.frames[ii, f, 0])
    return map_to_object(np.ascontiguousarray(mean + noise), frame, kind_of(param))


def importance_pool(
    param: Parameterisation,
    population: int,
    prob: StepProblem,
    objective: Objective,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Draws ``(m, P, D)`` from the first active factor and their log weights ``(m, P)``.

    The proposal is the first active factor (the global one wherever it is on); its
    kernels share one bandwidth, so its normaliser cancels in the weights
    ``p(y) / p_1(y)``; draws the product rules out get weight 0 (``-inf``).
    """
    m = prob.counts.shape[0]
    first = np.argmax(prob.counts > 0, axis=1)
    pool = draw(param, prob, SAMPLE_POOL * population, rng, proposal=first)
    logp = objective(np.arange(m), pool)
    logq = np.empty_like(logp)
    for f in np.unique(first):
        rows = first == f
        logq[rows] = log_product(
            np.ascontiguousarray(pool[rows]),
            np.ascontiguousarray(prob.frames[rows, f : f + 1, :1]),
            np.ascontiguousarray(prob.counts[rows, f : f + 1]),
            np.ascontiguousarray(prob.yhat[rows, f : f + 1, :, : param.dim]),
            np.ascontiguousarray(prob.logw[rows, f : f + 1]),
            np.ascontiguousarray(prob.hinv[f : f + 1, :1]),
            np.ones((int(rows.sum()), 1)),
            kind_of(param),
        )
    logr = logp - logq
    return pool, np.where(np.isfinite(logr), logr, -np.inf)


def mean_motion(
    param: Parameterisation, pool: NDArray[np.float64], logr: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The product's mean motion ``(m, 7)`` from draws ``(m, P, D)`` and log weights.

    A row whose every draw the product rules out (all ``-inf``) falls back on the
    plain mean of its proposal draws.
    """
    top = logr.max(axis=1, keepdims=True)
    finite = np.isfinite(top)
    # a row of all -inf has no finite top to subtract (-inf - -inf is NaN): its
    # weights are the plain mean's
    weights = np.where(finite, np.exp(logr - np.where(finite, top, 0.0)), 1.0)
    return mean_pose(param.decode(pool), weights)


def env_output_mask(param: Parameterisation) -> NDArray[np.float64]:
    """``(1, dim)`` components of ``y_E`` the environment expert's density uses.

    A flat ground contact constrains the height and tilt of its point, not where it
    slides: the expert scores ``z`` and the tilt components (Euler roll and pitch; the
    quaternion's ``qx``, ``qy``) and ignores ``x``, ``y`` and the heading (yaw; ``qz``,
    ``qw``). Learned from pooled data those components are only the training prior of
    corner motions, which a product of N experts would count N times (docs/design-notes.md,
    "KDEF environment expert: output mask"). The vMF kernel has one rotation
    concentration, so for ``v`` the whole rotation stays in.
    """
    mask = np.zeros((1, param.dim))
    mask[0, 2] = 1.0
    if param.name == "euler":
        mask[0, 3:5] = 1.0
    elif param.name == "quat":
        mask[0, 3:5] = 1.0
    else:
        mask[0, 3] = 1.0  # inverse_variances puts the vMF concentration at index 3
    return mask
