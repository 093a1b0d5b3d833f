"""One planned episode in a goal env: its result, its arrays, and the push it records."""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from push_envs.data import PushContext, PushEpisode

if TYPE_CHECKING:
    import gymnasium as gym

    from evaluation.store import Store
    from forward_models.planning import RecedingHorizonAgent

__all__ = ["EpisodeResult", "episode_push", "goal_context", "read_episode", "run_episode"]


@dataclass(frozen=True)
class EpisodeResult:
    """One planned episode.

    Attributes:
        model: the planner's model label.
        episode: index of the seeded goal.
        success: the true object pose came within the env's thresholds of the goal.
        steps: control steps taken.
        position_error: final distance of the true object position to the goal (m).
        yaw_error: final absolute yaw error of the true pose (rad).
        seconds_per_step: the planner's wall time per control step (s).
        unsupported_fraction: of the candidate rollouts' predicted steps, the fraction the
            model could not support (it kept the object still there).
    """

    model: str
    episode: int
    success: bool
    steps: int
    position_error: float
    yaw_error: float
    seconds_per_step: float
    unsupported_fraction: float = 0.0


def run_episode(
    env: gym.Env[Any, Any],
    planner: RecedingHorizonAgent,
    label: str,
    episode: int,
    env_seed: int,
    max_steps: int,
) -> tuple[EpisodeResult, dict[str, NDArray[Any]]]:
    """Plan one episode in the goal env ``env`` from ``reset(seed=env_seed)``.

    Returns:
        The result, and the trajectory: ``actions`` ``(T, 3)`` (m per step),
        ``finger_poses``, ``object_poses`` (observed) and ``object_poses_true``, each
        ``(T+1, 7)``, ``contacts`` ``(T+1,)`` and the ``goal`` ``(3,)`` ``(x, y, yaw)``.
    """
    goal_env: Any = env.unwrapped  # a PushGoalEnv
    obs, info = env.reset(seed=env_seed)
    planner.reset(seed=env_seed)
    actions: list[NDArray[np.float64]] = []
    finger, observed = [obs["observation"][:7]], [obs["observation"][7:]]
    true, contacts = [info["object_pose_true"]], [info["contact"]]
    seconds = 0.0
    rollouts0, unsupported0 = planner.stats.rollouts, planner.stats.unsupported_steps
    success = bool(info["is_success"])
    for _ in range(max_steps):
        if success:
            break
        t0 = time.perf_counter()
        action = planner.act(obs)
        seconds += time.perf_counter() - t0
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(action)
        finger.append(obs["observation"][:7])
        observed.append(obs["observation"][7:])
        true.append(info["object_pose_true"])
        contacts.append(info["contact"])
        success = bool(info["is_success"])
        if terminated or truncated:
            break
    steps = len(actions)
    predicted = (planner.stats.rollouts - rollouts0) * planner.horizon
    unsupported = planner.stats.unsupported_steps - unsupported0
    result = EpisodeResult(
        model=label,
        episode=episode,
        success=success,
        steps=steps,
        position_error=float(info["position_error"]),
        yaw_error=float(info["yaw_error"]),
        seconds_per_step=seconds / max(steps, 1),
        unsupported_fraction=float(unsupported / predicted) if predicted else 0.0,
    )
    trajectory = {
        "actions": np.asarray(actions, dtype=np.float64).reshape(-1, 3),
        "finger_poses": np.asarray(finger, dtype=np.float64),
        "object_poses": np.asarray(observed, dtype=np.float64),
        "object_poses_true": np.asarray(true, dtype=np.float64),
        "contacts": np.asarray(contacts, dtype=bool),
        "goal": np.asarray(goal_env.goal_pose, dtype=np.float64),
    }
    return result, trajectory


def goal_context(env: gym.Env[Any, Any]) -> PushContext:
    """The :class:`PushContext` of the pushes a goal env's episodes record.

    Raises:
        ValueError: ``env`` is no push-to-goal env of :mod:`push_envs`.
    """
    from push_envs.data import context_of
    from push_envs.goal_env import PushGoalEnv

    if not isinstance(env.unwrapped, PushGoalEnv):
        raise ValueError(
            f"expected a push_envs goal environment, got {type(env.unwrapped).__name__}"
        )
    return context_of(env)


def episode_push(
    trajectory: Mapping[str, NDArray[Any]], context: PushContext, seed: int
) -> PushEpisode:
    """The push an episode recorded (:func:`run_episode`'s arrays), in ``context``."""
    return PushEpisode(
        finger_poses=trajectory["finger_poses"],
        object_poses=trajectory["object_poses"],
        object_poses_true=trajectory["object_poses_true"],
        contacts=trajectory["contacts"],
        context=context,
        seed=int(seed),
    )


def read_episode(store: Store, stem: str, key: str) -> EpisodeResult | None:
    """A stored episode of these settings (``None``: not there, or of others).

    Its arrays (``.npz``, written before the record) must be there; they are read, and
    checked, where they are used.
    """
    data = store.read_json(f"{stem}.json", key=key, what="episode file")
    if data is None or not store.path(f"{stem}.npz").is_file():
        return None
    try:
        return EpisodeResult(**data["result"])
    except (KeyError, TypeError) as err:
        raise ValueError(
            f"episode file {str(store.path(stem + '.json'))!r} is unreadable ({err}); "
            "delete it to recompute it"
        ) from err
