"""The cross-entropy method with iCEM's improvements (Pinneri et al., 2020) over a forward model."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.base import ForwardModel
from forward_models.planning._receding import MAX_STEP, RecedingHorizonPlanner
from forward_models.planning.cost import PlanningCost
from forward_models.planning.sampling import colored_noise, shift_plans
from push_envs.objects import ObjectSpec
from push_envs.validation import check_scalar

__all__ = ["CEM"]


class CEM(RecedingHorizonPlanner):
    """Sampling MPC: refit a Gaussian over plans to the elite candidates (iCEM).

    Each re-optimisation starts from the previous mean plan shifted by the executed steps
    and the initial standard deviation, then repeats ``n_iterations`` times: sample
    candidates from the Gaussian with colored noise (``noise_beta``), add the mean itself
    and the elites kept from the previous iteration (at the first iteration: from the
    previous re-optimisation, shifted), clip to the action bounds, roll all of them out
    in one batched ``predict_rollout`` call, and move the mean and standard deviation
    toward those of the ``n_elites`` cheapest candidates (smoothed by ``alpha``). The plan
    executed is the best candidate seen (iCEM), so it is one that was actually evaluated.
    The finger moves in the table plane only (z displacement 0: it keeps its push height).

    Args:
        model: a fitted forward model (any :class:`~forward_models.ForwardModel`; density
            models are rolled out at their arg-max, with a seed from this planner).
        horizon: planned control steps; 15 (1 s at 15 Hz) reaches an object 10 cm away
            and still pushes it within the plan.
        n_candidates: candidates per iteration (kept elites and the mean included); 64
            matches the batch the models are benchmarked at.
        n_iterations: optimiser iterations (model calls) per re-optimisation; 3, iCEM's
            number with a warm start (the kept elites and the shifted mean carry most of
            the previous solution).
        n_elites: candidates the Gaussian is refitted to; 8 (1/8 of 64, iCEM's ~10%).
        noise_beta: colored-noise exponent of the samples along time; 2.0 (iCEM's value
            for manipulation): smooth finger paths that travel around an object.
        keep_elites_fraction: fraction of the elites carried to the next iteration and,
            shifted, to the next re-optimisation; 0.3 (iCEM's).
        alpha: momentum of the mean and standard deviation updates (the weight of the old
            value); 0.1 (iCEM's), nearly a plain CEM refit.
        noise_std: the standard deviation (m per step) each re-optimisation starts from;
            0.005, half the action bound (iCEM's 0.5 of the action range's half-width).
        replan_every: control steps of a plan executed before re-optimising (1: every step).
        obj: the pushed object (``None``: the model's one fitted object).
        cost: the cost of candidate rollouts (default :class:`PushGoalCost`).
        seed: the seed of the planner's own generator (no global state).
        max_step: the action bound (m per step, per axis), the push envs' ``MAX_STEP``.
        orientation: the rest orientation yaw is measured from (a name of the object's
            rest orientations or a quaternion; ``None``: its default), as the goal envs'.

    Attributes:
        last_plan: ``(H, 3)`` the plan being executed (m per step), ``None`` before one.
        last_cost: its cost (the lowest seen in the last re-optimisation).
        last_terms: its cost terms (:meth:`PushGoalCost.terms`).
        stats: :class:`PlannerStats` counters.
    """

    def __init__(
        self,
        model: ForwardModel,
        *,
        horizon: int = 15,
        n_candidates: int = 64,
        n_iterations: int = 3,
        n_elites: int = 8,
        noise_beta: float = 2.0,
        keep_elites_fraction: float = 0.3,
        alpha: float = 0.1,
        noise_std: float = 0.005,
        replan_every: int = 1,
        obj: ObjectSpec | str | None = None,
        cost: PlanningCost | None = None,
        seed: int | None = None,
        max_step: float = MAX_STEP,
        orientation: str | ArrayLike | None = None,
    ) -> None:
        self.n_elites = check_scalar(n_elites, "n_elites", int, min_val=1)
        self.noise_beta = check_scalar(noise_beta, "noise_beta", float, min_val=0.0)
        self.keep_elites_fraction = check_scalar(
            keep_elites_fraction, "keep_elites_fraction", float, min_val=0.0, max_val=1.0
        )
        self.alpha = check_scalar(
            alpha, "alpha", float, min_val=0.0, max_val=1.0, include_boundaries="left"
        )
        self.noise_std = check_scalar(noise_std, "noise_std", float, min_val=0.0)
        self._n_keep = round(self.keep_elites_fraction * self.n_elites)
        super().__init__(
            model,
            horizon=horizon,
            n_candidates=n_candidates,
            n_iterations=n_iterations,
            replan_every=replan_every,
            obj=obj,
            cost=cost,
            seed=seed,
            max_step=max_step,
            orientation=orientation,
        )
        if self.n_elites > self.n_candidates:
            raise ValueError(
                f"n_elites ({self.n_elites}) must not exceed n_candidates ({self.n_candidates})"
            )

    def _warm_start(self, shift: int | None) -> None:
        if shift is None or getattr(self, "_mean", None) is None:
            self._mean = np.zeros((self.horizon, 2))
            self._kept = np.zeros((0, self.horizon, 2))
        else:
            self._mean = shift_plans(self._mean, shift)
            self._kept = shift_plans(self._kept, shift)

    def _optimise(
        self,
        finger: NDArray[np.float64],
        object_pose: NDArray[np.float64],
        goal: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        n, h = self.n_candidates, self.horizon
        mean = self._mean
        std = np.full((h, 2), self.noise_std)
        kept = self._kept
        best_plan, best_cost = mean, np.inf
        for _ in range(self.n_iterations):
            fixed = np.concatenate([kept, mean[None]])[:n]
            noise = colored_noise(self.noise_beta, (n - len(fixed), h, 2), self._rng)
            candidates = self._clip(np.concatenate([fixed, mean + std * noise]))
            costs, terms = self._evaluate(candidates, finger, object_pose, goal)
            order = np.argsort(costs, kind="stable")
            elites = candidates[order[: self.n_elites]]
            if costs[order[0]] < best_cost:
                best_cost = float(costs[order[0]])
                best_plan = candidates[order[0]]
                self._record(costs, terms, int(order[0]))
            mean = self.alpha * mean + (1 - self.alpha) * elites.mean(axis=0)
            std = self.alpha * std + (1 - self.alpha) * elites.std(axis=0)
            kept = elites[: self._n_keep]
        self._mean = mean
        self._kept = kept
        return best_plan.copy()
