"""The cross-entropy method with iCEM's improvements (Pinneri et al., 2020), as an optimiser."""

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

__all__ = ["CEMOptimiser"]


class CEMOptimiser:
    """Refit a Gaussian over action sequences to the elite candidates (iCEM).

    Each of ``n_iterations`` iterations samples candidates around the mean with colored
    noise, the kept elites and the mean itself included, clips them to ``bounds``,
    evaluates all of them with one objective call, and moves the mean and standard
    deviation toward those of the ``n_elites`` cheapest candidates (smoothed by
    ``alpha``). The result's plan is the cheapest candidate seen (iCEM), so it is one that
    was actually evaluated; its warm start is the final mean with the kept elites.

    Args:
        bounds: ``(low, high)`` the action bounds, scalars or ``(D,)`` (the action's unit).
        n_candidates: candidates per iteration (kept elites and the mean included).
        n_iterations: iterations (objective calls) per optimisation.
        n_elites: candidates the Gaussian is refitted to.
        noise_beta: colored-noise exponent of the samples along time (0 white, 2 red).
        keep_elites_fraction: fraction of the elites carried to the next iteration and,
            in the warm start, to the next optimisation.
        alpha: momentum of the mean and standard deviation updates (the weight of the old
            value).
        noise_std: the standard deviation each optimisation starts from (the action's unit).
    """

    def __init__(
        self,
        *,
        bounds: tuple[ArrayLike, ArrayLike],
        n_candidates: int = 64,
        n_iterations: int = 3,
        n_elites: int = 8,
        noise_beta: float = 2.0,
        keep_elites_fraction: float = 0.3,
        alpha: float = 0.1,
        noise_std: float = 0.005,
    ) -> None:
        self.bounds = bounds
        self.n_candidates = check_scalar(n_candidates, "n_candidates", int, min_val=1)
        self.n_iterations = check_scalar(n_iterations, "n_iterations", int, min_val=1)
        self.n_elites = check_scalar(n_elites, "n_elites", int, min_val=1)
        self.noise_beta = check_scalar(noise_beta, "noise_beta", float, min_val=0.0)
        self.keep_elites_fraction = check_scalar(
            keep_elites_fraction, "keep_elites_fraction", float, min_val=0.0, max_val=1.0
        )
        self.alpha = check_scalar(
            alpha, "alpha", float, min_val=0.0, max_val=1.0, include_boundaries="left"
        )
        self.noise_std = check_scalar(noise_std, "noise_std", float, min_val=0.0)
        if self.n_elites > self.n_candidates:
            raise ValueError(
                f"n_elites ({self.n_elites}) must not exceed n_candidates ({self.n_candidates})"
            )
        self._low, self._high = check_bounds(bounds)
        self._n_keep = round(self.keep_elites_fraction * self.n_elites)

    def optimise(
        self, objective: Objective, warm_start: WarmStart, rng: np.random.Generator
    ) -> OptimiserResult:
        """Minimise ``objective`` over sequences shaped like ``warm_start.mean`` ``(H, D)``.

        Args:
            objective: costs ``(N,)`` of ``(N, H, D)`` candidates; called once per iteration.
            warm_start: the mean to sample around and the elites to evaluate again.
            rng: the generator every draw comes from.

        Returns:
            The cheapest candidate seen, its cost and where it was found; the warm start
            is the final mean and the ``round(keep_elites_fraction * n_elites)`` best
            elites of the last iteration.
        """
        n = self.n_candidates
        mean = warm_start.mean
        horizon, dims = mean.shape
        std = np.full((horizon, dims), self.noise_std)
        kept = warm_start.elites
        best_plan, best_cost = mean, np.inf
        found_at: tuple[int, int] | None = None
        for call in range(self.n_iterations):
            fixed = np.concatenate([kept, mean[None]])[:n]
            noise = colored_noise(self.noise_beta, (n - len(fixed), horizon, dims), rng)
            candidates = self._clip(np.concatenate([fixed, mean + std * noise]))
            costs = evaluate(objective, candidates)
            order = np.argsort(costs, kind="stable")
            elites = candidates[order[: self.n_elites]]
            if costs[order[0]] < best_cost:
                best_cost = float(costs[order[0]])
                best_plan = candidates[order[0]]
                found_at = (call, int(order[0]))
            mean = self.alpha * mean + (1 - self.alpha) * elites.mean(axis=0)
            std = self.alpha * std + (1 - self.alpha) * elites.std(axis=0)
            kept = elites[: self._n_keep]
        return OptimiserResult(best_plan.copy(), float(best_cost), found_at, WarmStart(mean, kept))

    def _clip(self, actions: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.clip(actions, self._low, self._high)
