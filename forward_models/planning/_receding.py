"""The receding-horizon machinery MPPI and CEM share.

A planner plans the finger's planar displacements ``(H, 2)`` (m per control step; the
finger keeps its height and orientation), executes the first ``replan_every`` of them,
then re-optimises from the new observation, warm-started by the previous plan shifted by
the executed steps. Every optimiser iteration evaluates all candidates with one batched
``predict_rollout`` call.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.base import ForwardModel, NotFittedError, RolloutInfo
from forward_models.planning.cost import PlanningCost, PushGoalCost
from push_envs.objects import ObjectSpec
from push_envs.objects import get as get_object
from push_envs.poses import validate_poses
from push_envs.terrain import Terrain
from push_envs.validation import check_scalar

MAX_STEP = 0.01
"""Bound (m per control step, per axis) of the push envs' action (``PushEnv.MAX_STEP``)."""

WORKSPACE = 0.6
"""Largest ``|x|`` and ``|y|`` (m) of a goal: the push envs' workspace (``PushEnv.WORKSPACE``)."""

OBSERVATION_DIM = 14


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


class RecedingHorizonPlanner:
    """Base class of :class:`~forward_models.planning.MPPI` and :class:`~forward_models.planning.CEM`.

    Subclasses implement :meth:`_warm_start` and :meth:`_optimise`.
    """

    def __init__(
        self,
        model: ForwardModel,
        *,
        horizon: int,
        n_candidates: int,
        n_iterations: int,
        replan_every: int,
        obj: ObjectSpec | str | None,
        cost: PlanningCost | None,
        seed: int | None,
        max_step: float,
        orientation: str | ArrayLike | None,
    ) -> None:
        if getattr(model, "is_fitted", True) is False:
            raise NotFittedError(
                f"the model {getattr(model, 'name', type(model).__name__)} is not fitted: "
                "call model.fit(dataset) before building a planner on it"
            )
        if not callable(getattr(model, "predict_rollout", None)):
            raise ValueError(
                f"model must be a forward model with predict_rollout, got {type(model).__name__}"
            )
        self.model = model
        self.horizon = check_scalar(horizon, "horizon", int, min_val=1)
        self.n_candidates = check_scalar(n_candidates, "n_candidates", int, min_val=1)
        self.n_iterations = check_scalar(n_iterations, "n_iterations", int, min_val=1)
        self.replan_every = check_scalar(
            replan_every, "replan_every", int, min_val=1, max_val=self.horizon
        )
        self.max_step = check_scalar(
            max_step, "max_step", float, min_val=0.0, include_boundaries="neither"
        )
        if cost is not None and not callable(cost):
            raise ValueError(f"cost must be callable (a PlanningCost), got {type(cost).__name__}")
        self.cost: PlanningCost = PushGoalCost() if cost is None else cost
        self.obj = self._resolve_object(model, obj)
        self.rest_orientation = self.obj.orientation(orientation)
        terrain = getattr(model, "terrain_", None)
        self.terrain: Terrain | None = terrain if isinstance(terrain, Terrain) else None
        self._is_density = bool(getattr(model, "is_density", False))
        self.stats = PlannerStats()
        self.seed = seed
        self.reset(seed)

    @staticmethod
    def _resolve_object(model: ForwardModel, obj: ObjectSpec | str | None) -> ObjectSpec:
        if isinstance(obj, ObjectSpec):
            return obj
        fitted = tuple(getattr(model, "objects_", ()) or ())
        if isinstance(obj, str):
            named = [o for o in fitted if o.name == obj]
            return named[0] if named else get_object(obj)
        if obj is not None:
            raise ValueError(
                f"obj must be an ObjectSpec, an object name or None, got {type(obj).__name__}"
            )
        if len(fitted) == 1:
            return fitted[0]
        if fitted:
            raise ValueError(
                f"the model was fitted on {[o.name for o in fitted]}: pass obj= to choose the pushed one"
            )
        raise ValueError("the model does not say which object it was fitted on: pass obj=")

    # ----------------------------------------------------------------- public API
    def reset(self, seed: int | None = None) -> None:
        """Forget the warm start and any plan being executed; reseed if ``seed`` is given.

        Args:
            seed: a new seed for the planner's generator (``None``: keep the stream, or
                the constructor's seed on the first call).
        """
        if seed is not None or not hasattr(self, "_rng"):
            self._rng = np.random.default_rng(seed)
        self._plan: NDArray[np.float64] | None = None
        self._executed = 0
        self.last_plan: NDArray[np.float64] | None = None
        self.last_cost: float = float("nan")
        self.last_terms: dict[str, float] = {}
        self._warm_start(None)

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
            ``(3,)`` float64 action (m), within ``+/- max_step`` per axis; its z is 0.

        Raises:
            ValueError: a malformed observation or goal (NaN, wrong shape, outside the
                workspace, missing).
        """
        finger, object_pose, target = self._parse(observation, goal)
        self.stats.control_steps += 1
        if self._plan is None or self._executed >= self.replan_every:
            self._warm_start(self._executed if self._plan is not None else None)
            self._plan = self._optimise(finger, object_pose, target)
            self.stats.optimisations += 1
            self._executed = 0
            self.last_plan = np.concatenate([self._plan, np.zeros((self.horizon, 1))], axis=1)
        step = self._plan[self._executed]
        self._executed += 1
        return np.array([step[0], step[1], 0.0])

    # ----------------------------------------------------------------- subclass hooks
    def _warm_start(self, shift: int | None) -> None:
        """Advance the optimiser's state by ``shift`` executed steps (``None``: forget it)."""
        raise NotImplementedError

    def _optimise(
        self,
        finger: NDArray[np.float64],
        object_pose: NDArray[np.float64],
        goal: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """The plan ``(H, 2)`` to execute from this state."""
        raise NotImplementedError

    # ----------------------------------------------------------------- shared machinery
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
        kwargs: dict[str, Any] = {"obj": self.obj, "return_info": True}
        # seeded through the planner's generator, so models that draw (density models'
        # arg-max search, noisy physics) repeat under the same planner seed
        kwargs["random_state"] = int(self._rng.integers(2**63 - 1))
        result = self.model.predict_rollout(object_pose, trajectories, **kwargs)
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
        terms_fn = getattr(self.cost, "terms", None)
        if callable(terms_fn):
            terms: dict[str, NDArray[np.float64]] = terms_fn(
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
        # a NaN cost (e.g. a diverged prediction) must never win
        costs = np.where(np.isfinite(costs), costs, np.inf)
        return costs, terms

    def _record(
        self, costs: NDArray[np.float64], terms: Mapping[str, NDArray[np.float64]], index: int
    ) -> None:
        self.last_cost = float(costs[index])
        self.last_terms = {k: float(v[index]) for k, v in terms.items()}

    def _clip(self, actions: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.clip(actions, -self.max_step, self.max_step)

    def _parse(
        self, observation: ArrayLike | Mapping[str, Any], goal: ArrayLike | None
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
                    raise ValueError(
                        "a dict observation without 'desired_goal' needs goal=(x, y, yaw)"
                    )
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
        finger = validate_poses(obs[:7], "observation finger pose", atol=1e-4)
        object_pose = validate_poses(obs[7:], "observation object pose", atol=1e-4)
        finger = finger.copy()
        object_pose = object_pose.copy()
        finger[3:] /= np.linalg.norm(finger[3:])
        object_pose[3:] /= np.linalg.norm(object_pose[3:])
        target = _finite(goal, "goal")
        if target.shape not in ((2,), (3,)):
            raise ValueError(
                f"goal has shape {target.shape}, expected (3,) [x, y, yaw] or (2,) [x, y]"
            )
        if np.abs(target[:2]).max() > WORKSPACE:
            raise ValueError(
                f"goal position {target[:2].tolist()} lies outside the workspace |x|, |y| <= {WORKSPACE} m"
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
