"""Sampling model-predictive control over any forward model: MPPI and CEM (iCEM).

A planner pushes an object to a planar goal pose ``(x, y, yaw)`` by planning the finger's
planar displacements over a receding horizon, scoring candidates with a fitted
:class:`~forward_models.FittedForwardModel` (one batched ``predict_rollout`` call per
optimiser iteration) and a :class:`PushGoalCost`::

    from forward_models.planning import CEM
    planner = CEM(model, seed=0)
    action = planner.act(observation, goal=(0.1, 0.05, 0.0))   # (3,) m, within +/-0.01

The pieces compose (as mbrl-lib's ``TrajectoryOptimizerAgent`` wraps an optimiser): an
optimiser (:class:`MPPIOptimiser`, :class:`CEMOptimiser`) minimises a cost over action
sequences ``(N, H, 2)`` and knows nothing of models or time; the
:class:`RecedingHorizonAgent` owns the model, the cost, the warm starts and replanning.
``MPPI(model, ...)`` and ``CEM(model, ...)`` build an agent with the matching optimiser.

Speed: a control step costs ``n_iterations / replan_every`` batched rollouts of ``H`` steps
plus about a millisecond of planner work per iteration (sampling and the cost,
vectorised over candidates). The model dominates: where one batched step of a learned
model costs ~20 ms, a horizon-15 rollout costs ~0.3 s, so closing the loop at 15 Hz takes
a shorter horizon, fewer iterations or a larger ``replan_every``.
``python -m forward_models.planning bench`` times ``act`` per control step.

A planner written elsewhere takes :class:`GatedDynamics` (``dynamics(state, action) ->
next_state``, batched), which predicts what ``predict_rollout`` and these planners do.
"""

from __future__ import annotations

from forward_models.planning.agent import PlannerStats, RecedingHorizonAgent
from forward_models.planning.cem import CEMOptimiser
from forward_models.planning.cost import DecomposedCost, PlanningCost, PushGoalCost
from forward_models.planning.dynamics import STATE_DIM, GatedDynamics
from forward_models.planning.mppi import MPPIOptimiser
from forward_models.planning.optimiser import (
    Objective,
    OptimiserResult,
    TrajectoryOptimiser,
    WarmStart,
)
from forward_models.planning.planners import CEM, MPPI
from forward_models.planning.sampling import colored_noise, shift_plans
from push_envs.env import PushEnv

MAX_STEP: float = PushEnv.MAX_STEP
"""Bound (m per control step, per axis) of the push envs' action, ``PushEnv.MAX_STEP``."""

WORKSPACE: float = PushEnv.WORKSPACE
"""Largest ``|x|`` and ``|y|`` (m) of a goal: the push envs' workspace, ``PushEnv.WORKSPACE``."""

__all__ = [
    "CEM",
    "MAX_STEP",
    "MPPI",
    "STATE_DIM",
    "WORKSPACE",
    "CEMOptimiser",
    "DecomposedCost",
    "GatedDynamics",
    "MPPIOptimiser",
    "Objective",
    "OptimiserResult",
    "PlannerStats",
    "PlanningCost",
    "PushGoalCost",
    "RecedingHorizonAgent",
    "TrajectoryOptimiser",
    "WarmStart",
    "colored_noise",
    "shift_plans",
]
