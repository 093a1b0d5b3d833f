"""Push worlds: registered Gymnasium environments in which a finger pushes an object.

Importing the package registers one environment per library object::

    import gymnasium as gym
    import push_envs

    env = gym.make("push_envs/PushBox-v0", reality="realistic")

and one push-to-goal environment per object (``push_envs.goal_env.PushGoalEnv``, for
goal-conditioned RL such as SB3's ``HerReplayBuffer``)::

    env = gym.make("push_envs/PushBoxGoal-v0", reward_type="dense")
"""

from __future__ import annotations

import gymnasium as gym

from push_envs import objects
from push_envs.cone import ConePush, sample_cone_push
from push_envs.objects import ObjectSpec
from push_envs.policy import ConePushPolicy

__all__ = [
    "ENV_IDS",
    "ENV_OF_OBJECT",
    "GOAL_ENV_IDS",
    "GOAL_ENV_OF_OBJECT",
    "ConePush",
    "ConePushPolicy",
    "ObjectSpec",
    "objects",
    "sample_cone_push",
]

EPISODE_STEPS = 150

_ENV_OBJECTS = {
    "push_envs/PushPolyflap-v0": "polyflap",
    "push_envs/PushBox-v0": "box",
    "push_envs/PushCylinder-v0": "cylinder",
    "push_envs/PushLFlap-v0": "lflap",
    "push_envs/PushDoubleCylinder-v0": "double_cylinder",
}
ENV_IDS: tuple[str, ...] = tuple(_ENV_OBJECTS)
ENV_OF_OBJECT: dict[str, str] = {name: env_id for env_id, name in _ENV_OBJECTS.items()}
"""The push environment id of each library object."""

_GOAL_ENV_OBJECTS = {
    env_id.removesuffix("-v0") + "Goal-v0": name for env_id, name in _ENV_OBJECTS.items()
}
GOAL_ENV_IDS: tuple[str, ...] = tuple(_GOAL_ENV_OBJECTS)
GOAL_ENV_OF_OBJECT: dict[str, str] = {name: env_id for env_id, name in _GOAL_ENV_OBJECTS.items()}
"""The push-to-goal environment id of each library object."""

_ENTRY_POINTS = dict.fromkeys(_ENV_OBJECTS, "push_envs.env:PushEnv")
_ENTRY_POINTS.update(dict.fromkeys(_GOAL_ENV_OBJECTS, "push_envs.goal_env:PushGoalEnv"))

for _env_id, _object_name in {**_ENV_OBJECTS, **_GOAL_ENV_OBJECTS}.items():
    if _env_id not in gym.registry:
        gym.register(
            id=_env_id,
            entry_point=_ENTRY_POINTS[_env_id],
            kwargs={"object_name": _object_name},
            max_episode_steps=EPISODE_STEPS,
        )
