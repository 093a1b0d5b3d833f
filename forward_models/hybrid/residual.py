"""Kernel regression of a residual that shrinks to zero away from its data.

:class:`KernelResidual` predicts a residual ``r(x)`` (the engine's error at a step) as

    r(x) = sum_i w_i r_i / (sum_i w_i + prior),   w_i = exp(-|x - x_i|^2 / (2 h^2)),

over the ``k`` training inputs nearest to ``x`` (inputs divided by their training
spread). ``prior`` is the weight of a zero residual: where the data have no kernel the
correction fades and the engine carries the step alone, which is what a physics-residual
model is for. Beyond ``support`` (the distance to the nearest training input that held-out
queries of the same data stay within, :func:`select_kernel_residual`) there is no
correction at all: a query from pushes unlike the training ones (another side of the
object, another object) gets the engine's step. A draw (``sample``) picks one
neighbour's residual with probability ``w_i / (sum w + prior)``, or none with the prior's
share: a draw from the kernel mixture.

Shapes: inputs ``(n, d)``, residuals ``(n, p)``; any units (each input dimension is
divided by its training standard deviation, so ``h`` is in spreads).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = ["KernelResidual", "ResidualFit", "select_kernel_residual"]

_MIN_SPREAD = 1e-9
"""An input dimension whose spread is below this is constant: it does not count."""


class KernelResidual:
    """Nadaraya-Watson regression over the ``k`` nearest inputs with a zero-residual prior.

    Args:
        inputs: ``(n, d)`` training inputs.
        residuals: ``(n, p)`` training residuals.
        bandwidth: kernel width ``h``, in training spreads of the inputs.
        prior: weight of the zero residual (``>= 0``).
        k: neighbours per query.
        support: no correction where the nearest training input is farther than this
            (in spreads; ``inf``: everywhere).
        mean, scale: ``(d,)`` centre and spread of the inputs (``None``: the training
            mean and per-dimension standard deviation).

    Raises:
        ValueError: on mismatched shapes, non-finite values, an empty training set or a
            non-positive bandwidth.
    """

    def __init__(
        self,
        inputs: NDArray[np.float64],
        residuals: NDArray[np.float64],
        *,
        bandwidth: float,
        prior: float,
        k: int = 32,
        support: float = np.inf,
        mean: NDArray[np.float64] | None = None,
        scale: NDArray[np.float64] | None = None,
    ) -> None:
        x = np.asarray(inputs, dtype=np.float64)
        y = np.asarray(residuals, dtype=np.float64)
        if x.ndim != 2 or y.ndim != 2 or len(x) != len(y):
            raise ValueError(
                f"inputs (n, d) and residuals (n, p) must have one row each, got {x.shape} "
                f"and {y.shape}"
            )
        if len(x) == 0:
            raise ValueError("a kernel residual needs at least one training row")
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise ValueError("the training inputs and residuals must be finite")
        if not bandwidth > 0 or not prior >= 0 or k < 1 or not support > 0:
            raise ValueError(
                "bandwidth and support must be > 0, prior >= 0 and k >= 1, got "
                f"{bandwidth}, {support}, {prior}, {k}"
            )
        if mean is None:
            mean = x.mean(axis=0)
        if scale is None:
            spread = x.std(axis=0)
            scale = np.where(spread > _MIN_SPREAD, spread, 1.0)
        self.mean = np.asarray(mean, dtype=np.float64)
        self.scale = np.asarray(scale, dtype=np.float64)
        if self.mean.shape != x.shape[1:] or self.scale.shape != x.shape[1:]:
            raise ValueError(f"mean and scale must have shape {x.shape[1:]}")
        if not (self.scale > 0).all():
            raise ValueError("every input scale must be positive")
        self.inputs = x
        self.residuals = y
        self.bandwidth = float(bandwidth)
        self.prior = float(prior)
        self.k = int(min(k, len(x)))
        self.support = float(support)
        self._tree = cKDTree((x - self.mean) / self.scale)

    @property
    def n_outputs(self) -> int:
        """Residual dimension ``p``."""
        return self.residuals.shape[1]

    def neighbours(self, x: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The ``k`` nearest training rows ``(m, k)`` and their squared distances ``(m, k)``.

        Each query's neighbours are searched on their own (a KD-tree), so a row's answer
        does not depend on the other rows of the call: a rollout is the same in any batch.
        """
        z = (np.asarray(x, dtype=np.float64) - self.mean) / self.scale
        dist, index = self._tree.query(z, k=self.k)
        dist, index = dist.reshape(len(z), self.k), index.reshape(len(z), self.k)
        return index.astype(np.int64), dist * dist

    def weights(self, dist: NDArray[np.float64], bandwidth: float | None = None) -> NDArray:
        """Kernel weights ``(m, k)`` of squared distances ``(m, k)`` (0 beyond the support)."""
        h = self.bandwidth if bandwidth is None else bandwidth
        w = np.exp(-0.5 * dist / (h * h))
        w[dist[:, 0] > self.support**2] = 0.0
        return w

    def predict(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The residual estimates ``(m, p)`` at inputs ``(m, d)``."""
        index, dist = self.neighbours(x)
        return _shrunk_mean(self.weights(dist), self.residuals[index], self.prior)

    def sample(self, x: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
        """One draw ``(m, p)`` per input from the kernel mixture (zero with the prior's share)."""
        index, dist = self.neighbours(x)
        w = self.weights(dist)
        total = w.sum(axis=1) + self.prior
        u = rng.random(len(w)) * total
        cum = np.cumsum(w, axis=1)
        pick = (cum < u[:, None]).sum(axis=1)  # k: the prior's share, a zero residual
        out = np.zeros((len(w), self.n_outputs))
        hit = pick < w.shape[1]
        hit[hit] = w[hit, pick[hit]] > 0  # no weight at all (beyond the support): none
        out[hit] = self.residuals[index[hit, pick[hit]]]
        return out

    # ----------------------------------------------------------------- storage
    def to_arrays(self, prefix: str) -> dict[str, NDArray]:
        """Plain arrays for an ``.npz`` (keys start with ``prefix``)."""
        return {
            prefix + "inputs": self.inputs,
            prefix + "residuals": self.residuals,
            prefix + "mean": self.mean,
            prefix + "scale": self.scale,
            prefix + "settings": np.array(
                [self.bandwidth, self.prior, self.k, self.support], dtype=np.float64
            ),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray], prefix: str) -> KernelResidual:
        """Rebuild from :meth:`to_arrays` (``ValueError`` on missing or inconsistent arrays)."""
        try:
            inputs, residuals = arrays[prefix + "inputs"], arrays[prefix + "residuals"]
            mean, scale = arrays[prefix + "mean"], arrays[prefix + "scale"]
            bandwidth, prior, k, support = (float(v) for v in arrays[prefix + "settings"])
        except (KeyError, ValueError, TypeError) as err:
            raise ValueError(
                f"the kernel residual's arrays are missing or malformed ({err})"
            ) from err
        return cls(
            inputs,
            residuals,
            bandwidth=bandwidth,
            prior=prior,
            k=int(k),
            support=support,
            mean=mean,
            scale=scale,
        )


def _shrunk_mean(w: NDArray, values: NDArray, prior: float) -> NDArray[np.float64]:
    """``sum_i w_i v_i / (sum_i w_i + prior)`` over axis 1: ``(m, k)``, ``(m, k, p)`` -> ``(m, p)``."""
    total = w.sum(axis=1) + prior
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.einsum("mk,mkp->mp", w, values) / total[:, None]
    return np.where(total[:, None] > 0, out, 0.0)


class ResidualFit(NamedTuple):
    """What :func:`select_kernel_residual` chose.

    Attributes:
        bandwidth, prior: the chosen settings.
        scores: ``(len(bandwidths), len(priors))`` held-out error of every pair, relative
            to predicting no residual (1: no better than the engine alone).
        support: the ``support_quantile`` of the held-out rows' distances to their
            nearest fitted row (in spreads).
    """

    bandwidth: float
    prior: float
    scores: NDArray[np.float64]
    support: float


def select_kernel_residual(
    inputs: NDArray[np.float64],
    residuals: NDArray[np.float64],
    held_out: NDArray[np.bool_],
    *,
    bandwidths: Sequence[float],
    priors: Sequence[float],
    k: int = 32,
    scale: NDArray[np.float64] | None = None,
    support_quantile: float = 1.0,
) -> ResidualFit:
    """Choose ``bandwidth`` and ``prior`` by the held-out rows' residual error.

    The error of a pair is the mean over held-out rows of ``sum_j ((r_hat - r) / s_j)^2``
    (``s``: the training residuals' spread per dimension), divided by the same sum for
    ``r_hat = 0``. Ties go to the first pair in grid order (bandwidths, then priors).

    Args:
        inputs: ``(n, d)`` all rows' inputs.
        residuals: ``(n, p)`` all rows' residuals.
        held_out: ``(n,)`` the rows scored (the rest is fitted on); whole pushes.
        bandwidths: the kernel widths searched.
        priors: the zero-residual weights searched.
        k: neighbours per query.
        scale: ``(d,)`` input spreads (``None``: per dimension, as :class:`KernelResidual`).
        support_quantile: the share of held-out rows the support keeps corrected; the
            pairs are scored with that support.
    """
    train = ~held_out
    if not train.any() or not held_out.any():
        raise ValueError("selecting a residual needs both fitted and held-out rows")
    base = KernelResidual(
        inputs[train], residuals[train], bandwidth=1.0, prior=0.0, k=k, scale=scale
    )
    index, dist = base.neighbours(inputs[held_out])
    support = float(np.sqrt(np.quantile(dist[:, 0], support_quantile)))
    base.support = max(support, np.finfo(float).tiny)
    target = residuals[held_out]
    spread = residuals[train].std(axis=0)
    spread = np.where(spread > 0, spread, 1.0)
    none = float(np.mean(np.sum((target / spread) ** 2, axis=1)))
    scores = np.full((len(bandwidths), len(priors)), np.nan)
    values = base.residuals[index]
    for i, h in enumerate(bandwidths):
        w = base.weights(dist, float(h))
        for j, prior in enumerate(priors):
            estimate = _shrunk_mean(w, values, float(prior))
            err = float(np.mean(np.sum(((estimate - target) / spread) ** 2, axis=1)))
            # held-out residuals all zero: an exact zero scores 0, anything else worse
            scores[i, j] = err / none if none > 0 else (0.0 if err == 0 else np.inf)
    best = np.unravel_index(int(np.nanargmin(scores)), scores.shape)
    return ResidualFit(
        float(bandwidths[int(best[0])]), float(priors[int(best[1])]), scores, base.support
    )
