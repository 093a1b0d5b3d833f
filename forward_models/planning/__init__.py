"""Sampling model-predictive control over any forward model: MPPI and CEM (iCEM).

A planner pushes an object to a planar goal pose ``(x, y, yaw)`` by planning the finger's
planar displacements over a receding horizon, scoring candidates with a fitted
:class:`~forward_models.ForwardModel` (one batched ``predict_rollout`` call per optimiser
iteration) and a :class:`PushGoalCost`::

    from forward_models.planning import CEM
    planner = CEM(model, seed=0)
    action = planner.act(observation, goal=(0.1, 0.05, 0.0))   # (3,) m, within +/-0.01

Speed: a control step costs ``n_iterations / replan_every`` batched rollouts of ``H`` steps
plus about a millisecond of planner work per iteration (sampling and the cost,
vectorised over candidates). The model dominates: where one batched step of a learned
model costs ~20 ms, a horizon-15 rollout costs ~0.3 s, so closing the loop at 15 Hz takes
a shorter horizon, fewer iterations or a larger ``replan_every``.
``python -m forward_models.planning bench`` times ``act`` per control step.
"""

from __future__ import annotations

from forward_models.planning._receding import MAX_STEP, WORKSPACE, PlannerStats
from forward_models.planning.cem import CEM
from forward_models.planning.cost import PlanningCost, PushGoalCost
from forward_models.planning.mppi import MPPI
from forward_models.planning.sampling import colored_noise, shift_plans

__all__ = [
    "CEM",
    "MAX_STEP",
    "MPPI",
    "WORKSPACE",
    "PlannerStats",
    "PlanningCost",
    "PushGoalCost",
    "colored_noise",
    "shift_plans",
]
