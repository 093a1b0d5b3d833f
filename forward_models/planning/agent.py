"""The receding-horizon agent: a fitted forward model, a cost and an optimiser, over time.

The agent plans the finger's planar displacements ``(H, 2)`` (m per control step; the
finger keeps its height and orientation), executes the first ``replan_every`` of them,
then re-optimises from the new observation, warm-started by the optimiser's last solution
shifted by the executed steps. It owns what the optimiser does not know: the model (one
batched ``predict_rollout`` call per objective call), the cost, time and the counters.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.base import BaseForwardModel
from forward_models.contract import (
    FittedForwardModel,
    ForwardModel,
    NotFittedError,
    RolloutInfo,
    resolve_object,
)
from forward_models.planning.cost import DecomposedCost, PlanningCost, PushGoalCost
from forward_models.planning.optimiser import TrajectoryOptimiser, WarmStart
from push_envs.env import PushEnv
from push_envs.objects import ObjectSpec
from push_envs.poses import validate_poses
from push_envs.validation import check_scalar

__all__ = ["PlannerStats", "RecedingHorizonAgent"]

OBSERVATION_DIM = 14
ACTION_DIMS = 2  # planar finger displacements (x, y)


@dataclass
class PlannerStats:
    """What a planner did since it was built (not cleared by ``reset``).

    Attributes:
        control_steps: calls of ``act``.
        optimisations: receding-horizon re-optimisations (one per ``replan_every`` steps).
        model_calls: ``predict_rollout`` calls (one per optimiser iteration).
        rollouts: candidate rollouts predicted in total.
        unsupported_steps: predicted steps of those rollouts the model could not support
            (:attr:`forward_models.RolloutInfo.unsupported_steps`, summed).
    """

    control_steps: int = 0
    optimisations: int = 0
    model_calls: int = 0
    rollouts: int = 0
    unsupported_steps: int = 0


class RecedingHorizonAgent:
    """Push an object to a planar goal by re-optimising the finger's plan as it goes.

    :func:`~forward_models.planning.MPPI` and :func:`~forward_models.planning.CEM` build
    one with their optimiser; any :class:`~forward_models.planning.TrajectoryOptimiser`
    over ``(H, 2)`` sequences works.

    Args:
        model: a fitted forward model (:class:`~forward_models.FittedForwardModel`; density
            models are rolled out at their arg-max, with a seed from this agent).
        optimiser: minimises the cost over candidate plans ``(N, H, 2)`` (m per step) and
            keeps them within the action bounds.
        horizon: planned control steps ``H``.
        replan_every: control steps of a plan executed before re-optimising (1: every
            step), at most ``horizon``.
        obj: the pushed object (``None``: the model's one fitted object).
        cost: the cost of candidate rollouts (default :class:`PushGoalCost`).
        seed: the seed of the agent's generator, shared by the optimiser's draws and the
            model's seeds (no global state).
        orientation: the rest orientation yaw is measured from (a name of the object's
            rest orientations or a quaternion; ``None``: its default), as the goal envs'.

    Attributes:
        last_plan: ``(H, 3)`` the plan being executed (m per step), ``None`` before one.
        last_cost: the cost the optimiser reported for it (see each optimiser).
        last_terms: the terms of that cost (:meth:`PushGoalCost.terms`; empty for a cost
            without terms or when no candidate had a finite cost).
        stats: :class:`PlannerStats` counters.

    Raises:
        NotFittedError: the model is not fitted.
        ValueError: a model that is no :class:`~forward_models.FittedForwardModel`, a bad
            parameter, or no object to plan for.
    """

    def __init__(
        self,
        model: ForwardModel,
        optimiser: TrajectoryOptimiser,
        *,
        horizon: int = 15,
        replan_every: int = 1,
        obj: ObjectSpec | str | None = None,
        cost: PlanningCost | None = None,
        seed: int | None = None,
        orientation: str | ArrayLike | None = None,
    ) -> None:
        self.model = _fitted(model)
        self.optimiser = optimiser
        self.horizon = check_scalar(horizon, "horizon", int, min_val=1)
        self.replan_every = check_scalar(
            replan_every, "replan_every", int, min_val=1, max_val=self.horizon
        )
        if cost is not None and not callable(cost):
            raise ValueError(f"cost must be callable (a PlanningCost), got {type(cost).__name__}")
        self.cost: PlanningCost = PushGoalCost() if cost is None else cost
        self.obj = resolve_object(obj, self.model.objects_, _name(self.model))
        self.rest_orientation = self.obj.orientation(orientation)
        self.terrain = self.model.terrain_
        self.stats = PlannerStats()
        self.seed = seed
        self.reset(seed)

    # ----------------------------------------------------------------- public API
    def reset(self, seed: int | None = None) -> None:
        """Forget the warm start and any plan being executed; reseed if ``seed`` is given.

        Args:
            seed: a new seed for the agent's generator (``None``: keep the stream, or the
                constructor's seed on the first call).
        """
        if seed is not None or not hasattr(self, "_rng"):
            self._rng = np.random.default_rng(seed)
        self._plan: NDArray[np.float64] | None = None
        self._next_start: WarmStart | None = None
        self._executed = 0
        self.last_plan: NDArray[np.float64] | None = None
        self.last_cost: float = float("nan")
        self.last_terms: dict[str, float] = {}

    def act(
        self, observation: ArrayLike | Mapping[str, Any], goal: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """The finger displacement to apply now.

        Args:
            observation: the push envs' ``(14,)`` observation (finger pose, then observed
                object pose), or the goal envs' dict with ``observation`` ``(14,)`` and
                ``desired_goal`` ``(4,)`` ``[x, y, cos(yaw), sin(yaw)]``.
            goal: the object's planar goal ``(3,)`` ``[x, y, yaw]`` (m, m, rad), or
                ``(2,)`` to ignore the yaw; required with a ``(14,)`` observation, else it
                overrides ``desired_goal``.

        Returns:
            ``(3,)`` float64 action (m), within the optimiser's bounds; its z is 0.

        Raises:
            ValueError: a malformed observation or goal (NaN, wrong shape, outside the
                workspace, missing).
        """
        finger, object_pose, target = _parse(observation, goal)
        self.stats.control_steps += 1
        if self._plan is None or self._executed >= self.replan_every:
            if self._plan is None or self._next_start is None:
                start = WarmStart.zeros(self.horizon, ACTION_DIMS)
            else:
                start = self._next_start.shifted(self._executed)
            self._plan = self._optimise(start, finger, object_pose, target)
            self.stats.optimisations += 1
            self._executed = 0
            self.last_plan = np.concatenate([self._plan, np.zeros((self.horizon, 1))], axis=1)
        step = self._plan[self._executed]
        self._executed += 1
        return np.array([step[0], step[1], 0.0])

    # ----------------------------------------------------------------- planning
    def _optimise(
        self,
        start: WarmStart,
        finger: NDArray[np.float64],
        object_pose: NDArray[np.float64],
        goal: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """The plan ``(H, 2)`` to execute from this state; records its cost and terms."""
        terms_per_call: list[dict[str, NDArray[np.float64]]] = []

        def objective(actions: NDArray[np.float64]) -> NDArray[np.float64]:
            costs, terms = self._evaluate(actions, finger, object_pose, goal)
            terms_per_call.append(terms)
            return costs

        result = self.optimiser.optimise(objective, start, self._rng)
        plan = np.asarray(result.plan, dtype=np.float64)
        if plan.shape != (self.horizon, ACTION_DIMS):
            raise ValueError(
                f"the optimiser returned a plan of shape {plan.shape}, expected ({self.horizon}, {ACTION_DIMS})"
            )
        self._next_start = result.warm_start
        self.last_cost = float(result.cost)
        if result.found_at is None:
            self.last_terms = {}
        else:
            call, row = result.found_at
            self.last_terms = {k: float(v[row]) for k, v in terms_per_call[call].items()}
        return plan

    def _evaluate(
        self,
        actions: NDArray[np.float64],
        finger: NDArray[np.float64],
        object_pose: NDArray[np.float64],
        goal: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
        """Costs ``(N,)`` (and their terms, if the cost exposes them) of ``(N, H, 2)`` plans.

        One batched ``predict_rollout`` call: the finger trajectories start at the current
        finger pose and cumulate the planar displacements, at constant height and
        orientation.
        """
        n = len(actions)
        trajectories = np.empty((n, self.horizon + 1, 7))
        trajectories[:] = finger
        trajectories[:, 1:, :2] += np.cumsum(actions, axis=1)
        # seeded through the agent's generator, so models that draw (density models'
        # arg-max search, noisy physics) repeat under the same agent seed
        random_state = int(self._rng.integers(2**63 - 1))
        result = self.model.predict_rollout(
            object_pose, trajectories, obj=self.obj, random_state=random_state, return_info=True
        )
        self.stats.model_calls += 1
        self.stats.rollouts += n
        if isinstance(result, tuple):
            poses, info = result
        else:  # a ForwardModel that ignores return_info
            poses, info = result, None
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != trajectories.shape:
            raise ValueError(
                f"the model predicted rollouts of shape {poses.shape}, expected {trajectories.shape}"
            )
        info = info if isinstance(info, RolloutInfo) else None
        if info is not None:
            self.stats.unsupported_steps += int(np.sum(info.unsupported_steps))
        context: dict[str, Any] = {
            "obj": self.obj,
            "rest_orientation": self.rest_orientation,
            "terrain": self.terrain,
        }
        if isinstance(self.cost, DecomposedCost):
            terms: dict[str, NDArray[np.float64]] = self.cost.terms(
                poses, trajectories, goal, info, **context
            )
            costs = np.sum(list(terms.values()), axis=0)
        else:
            terms = {}
            costs = np.asarray(
                self.cost(poses, trajectories, goal, info, **context), dtype=np.float64
            )
        if costs.shape != (n,):
            raise ValueError(f"the cost returned shape {costs.shape}, expected ({n},)")
        return costs, terms


def _name(model: object) -> str:
    """The model's name in messages: the paper's for the library's predictors."""
    return model.name if isinstance(model, BaseForwardModel) else type(model).__name__


def _fitted(model: object) -> FittedForwardModel:
    """``model``, checked to be a fitted forward model."""
    unfitted = NotFittedError(
        f"the model {_name(model)} is not fitted: "
        "call model.fit(dataset) before building a planner on it"
    )
    if isinstance(model, FittedForwardModel):
        if not model.is_fitted:
            raise unfitted
        return model
    if isinstance(model, BaseForwardModel):  # its fit sets objects_ and terrain_
        raise unfitted
    raise ValueError(
        "model must be a fitted forward model (forward_models.FittedForwardModel: fit, "
        f"predict_rollout, objects_, terrain_, is_density, is_fitted), got {type(model).__name__}"
    )


def _parse(
    observation: ArrayLike | Mapping[str, Any], goal: ArrayLike | None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Finger pose ``(7,)``, object pose ``(7,)`` and goal ``(3,)`` or ``(2,)``."""
    if isinstance(observation, Mapping):
        if "observation" not in observation:
            raise ValueError(
                f"a dict observation needs the key 'observation', got keys {sorted(observation)}"
            )
        vector = observation["observation"]
        if goal is None:
            if "desired_goal" not in observation:
                raise ValueError("a dict observation without 'desired_goal' needs goal=(x, y, yaw)")
            desired = _finite(observation["desired_goal"], "desired_goal")
            if desired.shape != (4,):
                raise ValueError(
                    f"desired_goal has shape {desired.shape}, expected (4,) [x, y, cos(yaw), sin(yaw)]"
                )
            goal = np.array([desired[0], desired[1], np.arctan2(desired[3], desired[2])])
    else:
        vector = observation
        if goal is None:
            raise ValueError(
                "goal is required with a (14,) observation: pass goal=(x, y, yaw) in m, m, rad"
            )
    obs = _finite(vector, "observation")
    if obs.shape != (OBSERVATION_DIM,):
        raise ValueError(
            f"observation has shape {obs.shape}, expected ({OBSERVATION_DIM},): finger pose then object pose"
        )
    finger = validate_poses(obs[:7], "observation finger pose", atol=1e-4).copy()
    object_pose = validate_poses(obs[7:], "observation object pose", atol=1e-4).copy()
    finger[3:] /= np.linalg.norm(finger[3:])
    object_pose[3:] /= np.linalg.norm(object_pose[3:])
    target = _finite(goal, "goal")
    if target.shape not in ((2,), (3,)):
        raise ValueError(f"goal has shape {target.shape}, expected (3,) [x, y, yaw] or (2,) [x, y]")
    workspace = PushEnv.WORKSPACE
    if np.abs(target[:2]).max() > workspace:
        raise ValueError(
            f"goal position {target[:2].tolist()} lies outside the workspace |x|, |y| <= {workspace} m"
        )
    return finger, object_pose, target


def _finite(value: Any, name: str) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} could not be converted to a float64 array: {exc}") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values: {arr.tolist()}")
    return arr
