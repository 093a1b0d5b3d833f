"""Conversion of Minari datasets recorded around a push env.

Record with ``minari.DataCollector(env, record_infos=True)`` to keep the true object
poses and contacts; without infos, only ideal-profile datasets convert (there the observed
pose is the true one).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from push_envs.cone import default_side
from push_envs.data.episode import PushContext, PushDataset, PushEpisode
from push_envs.objects import ObjectSpec

__all__ = ["from_minari"]


def _context_from_spec(dataset: Any, obj: ObjectSpec | None) -> PushContext:
    import push_envs
    from push_envs import objects

    spec = getattr(dataset, "env_spec", None) or getattr(dataset.spec, "env_spec", None)
    if spec is None:
        raise ValueError("the Minari dataset has no env spec; pass obj= and the settings")
    if isinstance(spec, str):
        spec = gym.envs.registration.EnvSpec.from_json(spec)
    kwargs = dict(spec.kwargs or {})
    if spec.id not in push_envs.ENV_IDS:
        raise ValueError(
            f"the Minari dataset was recorded in {spec.id!r}, not a push env {list(push_envs.ENV_IDS)}"
        )
    if obj is None:
        if "obj" in kwargs and isinstance(kwargs["obj"], ObjectSpec):
            obj = kwargs["obj"]
        else:
            obj = objects.get(kwargs.get("object_name", spec.id.split("/")[-1]))
    orientation = kwargs.get("orientation")
    if orientation is not None and not isinstance(orientation, str):
        orientation = [float(v) for v in np.asarray(orientation)]
    reality = kwargs.get("reality", "ideal")
    terrain = kwargs.get("terrain", "flat")
    return PushContext(
        obj=obj,
        env_id=spec.id,
        reality=reality if isinstance(reality, str) else reality.name,
        push_side=kwargs.get("push_side") or default_side(obj),
        terrain=terrain if isinstance(terrain, str) else terrain.name,
        orientation=orientation,
    )


def from_minari(dataset: Any, *, obj: ObjectSpec | None = None) -> PushDataset:
    """A :class:`PushDataset` from a ``minari.MinariDataset`` of a push env.

    Args:
        dataset: the Minari dataset (observations ``(T+1, 14)``: finger pose then observed
            object pose).
        obj: the pushed object, if the env spec does not name a library object.
    """
    context = _context_from_spec(dataset, obj)
    episodes = []
    for ep in dataset.iterate_episodes():
        obs = np.asarray(ep.observations, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != 14:
            raise ValueError(
                f"episode {ep.id}: observations have shape {obs.shape}, expected (T+1, 14)"
            )
        infos = ep.infos or {}
        if "object_pose_true" in infos:
            true = np.asarray(infos["object_pose_true"], dtype=np.float64)
        elif context.reality == "ideal":
            true = obs[:, 7:]
        else:
            raise ValueError(
                f"episode {ep.id} has no 'object_pose_true' infos and the env was realistic: "
                "record with minari.DataCollector(env, record_infos=True)"
            )
        contacts = (
            np.asarray(infos["contact"], dtype=bool)
            if "contact" in infos
            else np.zeros(len(obs), bool)
        )
        friction = infos.get("object_table_friction")
        episodes.append(
            PushEpisode(
                finger_poses=obs[:, :7],
                object_poses=obs[:, 7:],
                object_poses_true=true,
                contacts=contacts,
                context=context,
                object_table_friction=None if friction is None else float(np.asarray(friction)[0]),
            )
        )
    return PushDataset(tuple(episodes))
