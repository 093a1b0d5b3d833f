"""Model predictive path integral control (MPPI, Williams et al., 2017) over a forward model."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.base import ForwardModel
from forward_models.planning._receding import MAX_STEP, RecedingHorizonPlanner
from forward_models.planning.cost import PlanningCost
from forward_models.planning.sampling import colored_noise, shift_plans
from push_envs.objects import ObjectSpec
from push_envs.validation import check_scalar

__all__ = ["MPPI"]


class MPPI(RecedingHorizonPlanner):
    """Sampling MPC: perturb the warm-started plan, average the candidates by ``exp(-cost / T)``.

    At each re-optimisation the previous mean plan, shifted by the executed steps, is
    perturbed ``n_iterations`` times by Gaussian noise (temporally correlated with
    ``noise_beta > 0``), every candidate is clipped to the action bounds and rolled out
    with one batched ``predict_rollout`` call, and the mean becomes the softmin-weighted
    average of the candidates. The first candidate of each iteration is the mean itself,
    so a good plan is never lost to the noise. The finger moves in the table plane only
    (its z displacement is 0: it stays at its push height).

    Args:
        model: a fitted forward model (any :class:`~forward_models.ForwardModel`; density
            models are rolled out at their arg-max, with a seed from this planner).
        horizon: planned control steps; 15 (1 s at 15 Hz) reaches an object 10 cm away
            and still pushes it within the plan.
        n_candidates: candidates per iteration; 64 matches the batch the models are
            benchmarked at.
        n_iterations: optimiser iterations (model calls) per re-optimisation; 2: the warm
            start does most of the work, and the second iteration refines around the first
            one's average at the cost of one more batched rollout.
        replan_every: control steps of a plan executed before re-optimising (1: every step).
        noise_std: standard deviation of the perturbations (m per step); 0.005, half the
            action bound, explores the whole box after clipping within a few steps.
        noise_beta: spectral exponent of the perturbations along time (0 white, 2 red);
            1.0: correlated enough to move the finger somewhere in one plan, still
            able to turn.
        temperature: softmin temperature (metres of cost, the cost's unit); 0.003: a
            candidate 3 mm worse weighs ``1/e`` as much, so the average follows the few
            best candidates without collapsing onto one.
        obj: the pushed object (``None``: the model's one fitted object).
        cost: the cost of candidate rollouts (default :class:`PushGoalCost`).
        seed: the seed of the planner's own generator (no global state).
        max_step: the action bound (m per step, per axis), the push envs' ``MAX_STEP``.
        orientation: the rest orientation yaw is measured from (a name of the object's
            rest orientations or a quaternion; ``None``: its default), as the goal envs'.

    Attributes:
        last_plan: ``(H, 3)`` the last optimised plan (m per step), ``None`` before one.
        last_cost: the lowest candidate cost of the last iteration.
        last_terms: that candidate's cost terms (:meth:`PushGoalCost.terms`).
        stats: :class:`PlannerStats` counters.
    """

    def __init__(
        self,
        model: ForwardModel,
        *,
        horizon: int = 15,
        n_candidates: int = 64,
        n_iterations: int = 2,
        replan_every: int = 1,
        noise_std: float = 0.005,
        noise_beta: float = 1.0,
        temperature: float = 0.003,
        obj: ObjectSpec | str | None = None,
        cost: PlanningCost | None = None,
        seed: int | None = None,
        max_step: float = MAX_STEP,
        orientation: str | ArrayLike | None = None,
    ) -> None:
        self.noise_std = check_scalar(noise_std, "noise_std", float, min_val=0.0)
        self.noise_beta = check_scalar(noise_beta, "noise_beta", float, min_val=0.0)
        self.temperature = check_scalar(
            temperature, "temperature", float, min_val=0.0, include_boundaries="neither"
        )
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

    def _warm_start(self, shift: int | None) -> None:
        if shift is None or getattr(self, "_mean", None) is None:
            self._mean = np.zeros((self.horizon, 2))
        else:
            self._mean = shift_plans(self._mean, shift)

    def _optimise(
        self,
        finger: NDArray[np.float64],
        object_pose: NDArray[np.float64],
        goal: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        n, h = self.n_candidates, self.horizon
        mean = self._mean
        for _ in range(self.n_iterations):
            noise = self.noise_std * colored_noise(self.noise_beta, (n, h, 2), self._rng)
            noise[0] = 0.0
            candidates = self._clip(mean + noise)
            costs, terms = self._evaluate(candidates, finger, object_pose, goal)
            best = int(np.argmin(costs))
            self._record(costs, terms, best)
            if not np.isfinite(costs[best]):
                continue  # every candidate diverged: keep the mean
            weights = np.exp(-(costs - costs[best]) / self.temperature)
            weights /= weights.sum()
            mean = np.einsum("n,nti->ti", weights, candidates)
        self._mean = mean
        return mean.copy()
