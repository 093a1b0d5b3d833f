"""Push worlds: registered Gymnasium environments in which a finger pushes an object.

Importing the package registers one environment per library object::

    import gymnasium as gym
    import push_envs

    env = gym.make("push_envs/PushBox-v0", reality="realistic")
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

for _env_id, _object_name in _ENV_OBJECTS.items():
    if _env_id not in gym.registry:
        gym.register(
            id=_env_id,
            entry_point="push_envs.env:PushEnv",
            kwargs={"object_name": _object_name},
            max_episode_steps=EPISODE_STEPS,
        )
