"""Collecting cone pushes with ``gym.make``, serially or over worker processes."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from push_envs.data.episode import PushContext, PushDataset, PushEpisode
from push_envs.data.hdf5 import append_episode, check_context, read_collection, read_dataset
from push_envs.env import push_env_of
from push_envs.processes import pool_context
from push_envs.validation import check_scalar

__all__ = ["collect", "context_of", "episode_seeds", "record_push", "resolve_env_id"]


def episode_seeds(seed: int, n_pushes: int) -> list[int]:
    """Independent reset seeds of pushes ``0..n_pushes-1``, from one collection seed.

    Push ``i`` gets the same seed whatever ``n_pushes`` and the number of workers are, so
    results are identical serially and in parallel, and a collection can be extended.
    """
    children = np.random.SeedSequence(seed).spawn(n_pushes)
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


def context_of(env: gym.Env[Any, Any]) -> PushContext:
    """The :class:`PushContext` of the pushes ``env`` records: a push env or a goal env."""
    inner = getattr(env.unwrapped, "push_env", None)  # a goal env runs a push env inside
    base = push_env_of(env) if inner is None else inner
    orientation = base.orientation
    if orientation is not None and not isinstance(orientation, str):
        orientation = [float(v) for v in np.asarray(orientation)]
    return PushContext(
        obj=base.obj,
        env_id=env.spec.id if env.spec is not None else None,
        reality=base.reality.name,
        push_side=base.push_side,
        terrain=base.terrain.name,
        orientation=orientation,
    )


def record_push(
    env: gym.Env[Any, Any], seed: int, context: PushContext | None = None
) -> PushEpisode:
    """Run one cone push in ``env`` from ``reset(seed=seed)`` and record it."""
    from push_envs.policy import ConePushPolicy

    context = context or context_of(env)
    policy = ConePushPolicy(env)
    obs, info = env.reset(seed=seed)
    finger, observed, true, contacts = (
        [obs[:7]],
        [obs[7:]],
        [info["object_pose_true"]],
        [info["contact"]],
    )
    friction = info["object_table_friction"]
    push = push_env_of(env).current_push
    n_steps = push.n_steps
    for _ in range(n_steps):
        obs, _, terminated, _, info = env.step(policy(obs))
        finger.append(obs[:7])
        observed.append(obs[7:])
        true.append(info["object_pose_true"])
        contacts.append(info["contact"])
        if terminated:
            raise RuntimeError(f"push with seed {seed} left the workspace (object pose {true[-1]})")
    return PushEpisode(
        finger_poses=np.array(finger),
        object_poses=np.array(observed),
        object_poses_true=np.array(true),
        contacts=np.array(contacts),
        context=context,
        push=push,
        seed=seed,
        object_table_friction=float(friction),
    )


# ------------------------------------------------------------------ worker processes
_WORKER: dict[str, Any] = {}


def _worker_init(env_id: str, env_kwargs: dict[str, Any]) -> None:
    import push_envs  # noqa: F401  (registers the ids in a fresh interpreter)

    env = gym.make(env_id, **env_kwargs)
    _WORKER["env"] = env
    _WORKER["context"] = context_of(env)


def _worker_push(job: tuple[int, int]) -> tuple[int, dict[str, Any]]:
    index, seed = job
    ep = record_push(_WORKER["env"], seed, _WORKER["context"])
    # ship plain arrays back; the parent re-attaches its own context object
    return index, {
        "finger_poses": ep.finger_poses,
        "object_poses": ep.object_poses,
        "object_poses_true": ep.object_poses_true,
        "contacts": ep.contacts,
        "push": ep.push,
        "seed": ep.seed,
        "object_table_friction": ep.object_table_friction,
    }


def _run(
    env_id: str, env_kwargs: dict[str, Any], jobs: list[tuple[int, int]], workers: int
) -> Iterator[tuple[int, dict[str, Any]]]:
    if workers == 1:
        _worker_init(env_id, env_kwargs)
        try:
            for job in jobs:
                yield _worker_push(job)
        finally:
            _WORKER.pop("env").close()
        return
    with pool_context().Pool(workers, _worker_init, (env_id, env_kwargs)) as pool:
        yield from pool.imap(_worker_push, jobs)


def resolve_env_id(env_id: str) -> str:
    """The registered id of ``env_id`` (the ``push_envs/`` namespace may be left out).

    Raises:
        ValueError: for an id that is not registered, listing the push envs.
    """
    import push_envs

    if "/" not in env_id and f"push_envs/{env_id}" in push_envs.ENV_IDS:
        env_id = f"push_envs/{env_id}"
    if env_id not in gym.registry:
        raise ValueError(f"unknown env id {env_id!r}; push envs: {list(push_envs.ENV_IDS)}")
    return env_id


def _collection_record(
    env_id: str, n_pushes: int, seed: int, env_kwargs: dict[str, Any]
) -> dict[str, Any]:
    kwargs = {}
    for key, value in env_kwargs.items():
        if key == "obj":
            kwargs[key] = {"object": value.name, "meta": value.to_arrays()["meta"].item()}
        elif isinstance(value, np.ndarray):
            kwargs[key] = value.tolist()
        else:
            kwargs[key] = value
    return {
        "env_id": env_id,
        "seed": int(seed),
        "env_kwargs": json.loads(json.dumps(kwargs, default=str)),
    }


def collect(
    env_id: str,
    n_pushes: int,
    seed: int,
    *,
    path: str | Path | None = None,
    workers: int = 1,
    progress: bool | None = True,
    **env_kwargs: Any,
) -> PushDataset:
    """Record ``n_pushes`` random cone pushes in ``gym.make(env_id, **env_kwargs)``.

    Push ``i`` is ``reset(seed=episode_seeds(seed, n)[i])`` followed by its cone push, so
    the result is identical for any ``workers``.

    With ``path``, each completed push is appended to that HDF5 file at once. If the file
    already holds pushes of the same collection (same ``env_id``, ``seed`` and
    ``env_kwargs``), only the missing ones are run: an interrupted collection resumes
    where it stopped, and a larger ``n_pushes`` extends it.

    Args:
        env_id: a registered push env, e.g. ``"push_envs/PushBox-v0"`` (the namespace
            may be left out).
        n_pushes: number of pushes.
        seed: collection seed.
        path: optional HDF5 file to write (and resume from).
        workers: number of worker processes (1: in this process).
        progress: show a tqdm progress bar (``None``: only on a terminal).
        **env_kwargs: passed to ``gym.make`` (``reality``, ``push_side``, ``terrain``, ...).

    Returns:
        The dataset of pushes ``0..n_pushes-1``.
    """
    env_id = resolve_env_id(env_id)
    check_scalar(n_pushes, "n_pushes", int, min_val=1)
    check_scalar(workers, "workers", int, min_val=1)
    seeds = episode_seeds(seed, n_pushes)
    record = _collection_record(env_id, n_pushes, seed, env_kwargs)

    done: set[int] = set()
    if path is not None and Path(path).exists():
        stored, indices = read_collection(path)
        if stored != record:
            what = (
                "pushes saved outside collect()"
                if stored is None
                else f"a different collection ({stored})"
            )
            raise ValueError(
                f"{str(path)!r} holds {what}; this call is {record}. "
                "Use another path or the same arguments."
            )
        done = set(indices)
    jobs = [(i, s) for i, s in enumerate(seeds) if i not in done]

    # built first: a bad keyword is refused before any bar or worker
    probe = gym.make(env_id, **env_kwargs)
    try:
        context = context_of(probe)
    finally:
        probe.close()
    if done:
        check_context(path, context)  # type: ignore[arg-type]  # done implies a path
    results: dict[int, PushEpisode] = {}
    world = f"{context.reality}, {context.push_side} side"
    bar = tqdm(
        total=n_pushes,
        initial=n_pushes - len(jobs),
        disable=None if progress is None else not progress,
        desc=f"{env_id} ({world})",
        unit="push",
    )
    try:
        for index, fields in _run(env_id, env_kwargs, jobs, min(workers, max(len(jobs), 1))):
            episode = PushEpisode(context=context, **fields)
            if path is not None:
                append_episode(path, index, episode, record)
            results[index] = episode
            bar.update(1)
    finally:
        bar.close()

    if path is not None:
        dataset = read_dataset(path)
        if len(dataset) < n_pushes:
            raise RuntimeError(
                f"{str(path)!r} holds {len(dataset)} pushes after collection, expected {n_pushes}"
            )
        return dataset[:n_pushes]
    return PushDataset(tuple(results[i] for i in range(n_pushes)))
