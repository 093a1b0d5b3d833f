"""Model predictive path integral control (MPPI, Williams et al., 2017), as an optimiser."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.planning.optimiser import (
    Objective,
    OptimiserResult,
    WarmStart,
    check_bounds,
    evaluate,
)
from forward_models.planning.sampling import colored_noise
from push_envs.validation import check_scalar

__all__ = ["MPPIOptimiser"]


class MPPIOptimiser:
    """Perturb the mean sequence, average the candidates by ``exp(-cost / temperature)``.

    Each of ``n_iterations`` iterations perturbs the mean by Gaussian noise (temporally
    correlated with ``noise_beta > 0``), clips every candidate to ``bounds``, evaluates all
    of them with one objective call, and makes the mean the softmin-weighted average of
    the candidates. The first candidate of each iteration is the mean itself, so a good
    sequence is never lost to the noise. The result's plan is the final mean.

    Args:
        bounds: ``(low, high)`` the action bounds, scalars or ``(D,)`` (the action's unit).
        n_candidates: candidates per iteration.
        n_iterations: iterations (objective calls) per optimisation.
        noise_std: standard deviation of the perturbations (the action's unit).
        noise_beta: spectral exponent of the perturbations along time (0 white, 2 red).
        temperature: softmin temperature (the cost's unit), ``> 0``.
    """

    def __init__(
        self,
        *,
        bounds: tuple[ArrayLike, ArrayLike],
        n_candidates: int = 64,
        n_iterations: int = 2,
        noise_std: float = 0.005,
        noise_beta: float = 1.0,
        temperature: float = 0.003,
    ) -> None:
        self.bounds = bounds
        self.n_candidates = check_scalar(n_candidates, "n_candidates", int, min_val=1)
        self.n_iterations = check_scalar(n_iterations, "n_iterations", int, min_val=1)
        self.noise_std = check_scalar(noise_std, "noise_std", float, min_val=0.0)
        self.noise_beta = check_scalar(noise_beta, "noise_beta", float, min_val=0.0)
        self.temperature = check_scalar(
            temperature, "temperature", float, min_val=0.0, include_boundaries="neither"
        )
        self._low, self._high = check_bounds(bounds)

    def optimise(
        self, objective: Objective, warm_start: WarmStart, rng: np.random.Generator
    ) -> OptimiserResult:
        """Minimise ``objective`` over sequences shaped like ``warm_start.mean`` ``(H, D)``.

        Args:
            objective: costs ``(N,)`` of ``(N, H, D)`` candidates; called once per iteration.
            warm_start: the mean to perturb (its ``elites`` are not used).
            rng: the generator every draw comes from.

        Returns:
            The final mean; as its cost, the lowest candidate cost of the last iteration
            (the average itself is not evaluated). The warm start is the final mean.
        """
        n = self.n_candidates
        mean = warm_start.mean
        horizon, dims = mean.shape
        cost = float(np.inf)
        found_at: tuple[int, int] | None = None
        for call in range(self.n_iterations):
            noise = self.noise_std * colored_noise(self.noise_beta, (n, horizon, dims), rng)
            noise[0] = 0.0
            candidates = self._clip(mean + noise)
            costs = evaluate(objective, candidates)
            best = int(np.argmin(costs))
            cost, found_at = float(costs[best]), (call, best)
            if not np.isfinite(costs[best]):
                continue  # every candidate diverged: keep the mean
            weights = np.exp(-(costs - costs[best]) / self.temperature)
            weights /= weights.sum()
            mean = np.einsum("n,nti->ti", weights, candidates)
        return OptimiserResult(
            mean.copy(), cost, found_at, WarmStart(mean, np.zeros((0, horizon, dims)))
        )

    def _clip(self, actions: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.clip(actions, self._low, self._high)
