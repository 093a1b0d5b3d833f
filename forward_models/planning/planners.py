"""``MPPI(model)`` and ``CEM(model)``: a receding-horizon agent with the matching optimiser.

Each builds a :class:`~forward_models.planning.RecedingHorizonAgent` around an
:class:`~forward_models.planning.MPPIOptimiser` or a
:class:`~forward_models.planning.CEMOptimiser` bounded by ``+/- max_step`` per axis, with
the defaults tuned for pushing an object to a goal 10-20 cm away at 15 Hz.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from forward_models.contract import ForwardModel
from forward_models.planning.agent import RecedingHorizonAgent
from forward_models.planning.cem import CEMOptimiser
from forward_models.planning.cost import PlanningCost
from forward_models.planning.mppi import MPPIOptimiser
from push_envs.env import PushEnv
from push_envs.objects import ObjectSpec
from push_envs.validation import check_scalar

__all__ = ["CEM", "MPPI"]


def MPPI(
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
    max_step: float = PushEnv.MAX_STEP,
    orientation: str | ArrayLike | None = None,
) -> RecedingHorizonAgent:
    """Sampling MPC: perturb the warm-started plan, average the candidates by ``exp(-cost / T)``.

    At each re-optimisation the previous mean plan, shifted by the executed steps, is
    perturbed ``n_iterations`` times by Gaussian noise (temporally correlated with
    ``noise_beta > 0``), every candidate is clipped to the action bounds and rolled out
    with one batched ``predict_rollout`` call, and the mean becomes the softmin-weighted
    average of the candidates (:class:`~forward_models.planning.MPPIOptimiser`). The first
    candidate of each iteration is the mean itself, so a good plan is never lost to the
    noise. The finger moves in the table plane only (its z displacement is 0: it stays at
    its push height).

    Args:
        model: a fitted forward model (:class:`~forward_models.FittedForwardModel`; density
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

    Returns:
        The agent; its ``last_cost`` is the lowest candidate cost of the last iteration
        and ``last_terms`` that candidate's cost terms.
    """
    optimiser = MPPIOptimiser(
        bounds=_bounds(max_step),
        n_candidates=n_candidates,
        n_iterations=n_iterations,
        noise_std=noise_std,
        noise_beta=noise_beta,
        temperature=temperature,
    )
    return RecedingHorizonAgent(
        model,
        optimiser,
        horizon=horizon,
        replan_every=replan_every,
        obj=obj,
        cost=cost,
        seed=seed,
        orientation=orientation,
    )


def CEM(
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
    max_step: float = PushEnv.MAX_STEP,
    orientation: str | ArrayLike | None = None,
) -> RecedingHorizonAgent:
    """Sampling MPC: refit a Gaussian over plans to the elite candidates (iCEM).

    Each of ``n_iterations`` iterations samples ``n_candidates`` plans around the mean
    with colored noise (the kept elites and the mean itself included, both from the
    previous re-optimisation, shifted), clips them to the action bounds, rolls all of them
    out in one batched ``predict_rollout`` call, and moves the mean and standard deviation
    toward those of the ``n_elites`` cheapest candidates, smoothed by ``alpha``
    (:class:`~forward_models.planning.CEMOptimiser`). The plan executed is the best
    candidate seen (iCEM), so it is one that was actually evaluated. The finger moves in
    the table plane only (z displacement 0: it keeps its push height).

    Args:
        model: a fitted forward model (:class:`~forward_models.FittedForwardModel`; density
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

    Returns:
        The agent; its ``last_cost`` is the lowest cost seen in the last re-optimisation
        (the executed plan's) and ``last_terms`` that plan's cost terms.
    """
    optimiser = CEMOptimiser(
        bounds=_bounds(max_step),
        n_candidates=n_candidates,
        n_iterations=n_iterations,
        n_elites=n_elites,
        noise_beta=noise_beta,
        keep_elites_fraction=keep_elites_fraction,
        alpha=alpha,
        noise_std=noise_std,
    )
    return RecedingHorizonAgent(
        model,
        optimiser,
        horizon=horizon,
        replan_every=replan_every,
        obj=obj,
        cost=cost,
        seed=seed,
        orientation=orientation,
    )


def _bounds(max_step: float) -> tuple[float, float]:
    step = check_scalar(max_step, "max_step", float, min_val=0.0, include_boundaries="neither")
    return -step, step
