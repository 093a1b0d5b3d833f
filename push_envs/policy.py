"""A plain ``action = policy(obs)`` loop over the env's cone push."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from push_envs.env import push_env_of

__all__ = ["ConePushPolicy"]


class ConePushPolicy:
    """Replays the planned displacements of the current episode's cone push.

    Example:
        >>> env = gym.make("push_envs/PushBox-v0")
        >>> policy = ConePushPolicy(env)
        >>> obs, info = env.reset(seed=0)
        >>> obs, *_ = env.step(policy(obs))

    Args:
        env: a push env (wrapped or not); the policy reads ``env.unwrapped.push``.
    """

    def __init__(self, env: gym.Env) -> None:
        self.env = env

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The push's next finger displacement ``(3,)`` (m); zeros after its last step."""
        base = push_env_of(self.env)
        push = getattr(base, "push", None)
        if push is None:
            raise RuntimeError("the env has no current push: call env.reset() first")
        t = base._t
        if t >= push.n_steps:
            return np.zeros(3)
        return push.actions[t]
