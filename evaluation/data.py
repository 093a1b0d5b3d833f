"""A block's pushes: collected once with the push worlds, read back from HDF5 on a rerun.

:func:`collect_block` collects (or reads, or extends) the datasets of one block under a
run's data folder; :class:`BlockData` holds them with the files they came from, so a job
on another process can read its pushes from the files instead of receiving them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evaluation.blocks import Experiment
from evaluation.presets import Preset, fold_indices, pool_size
from push_envs.data import PushDataset, collect

__all__ = ["BlockData", "block_datasets", "collect_block", "fold0", "terrain_of"]


@dataclass(frozen=True)
class BlockData:
    """A block's pushes: its training and test datasets and the files they come from.

    ``train`` and ``test`` are the whole training pool and test set; under folds
    ``test`` is the pool too (each push is tested once, in its fold).
    """

    train: PushDataset
    test: PushDataset
    # (file, start, stop): the set is pushes start..stop-1 of its files, joined in order
    train_files: tuple[tuple[str, int, int], ...]
    test_files: tuple[tuple[str, int, int], ...]


def block_datasets(
    exp: Experiment, preset: Preset, root: Path, seed: int, workers: int
) -> tuple[PushDataset, PushDataset]:
    """Training and test pushes of ``exp`` (without folds; collected once, resumable)."""
    return fold0(collect_block(exp, preset, root, seed, workers), preset, exp)


def fold0(data: BlockData, preset: Preset, exp: Experiment) -> tuple[PushDataset, PushDataset]:
    """Fold 0's training and test pushes of a collected block (without folds: all of them)."""
    if preset.folds_of(exp) > 1:
        train, test = fold_indices(preset, exp, 0)
        return data.train.subset(train), data.test.subset(test)
    return data.train, data.test


def collect_block(
    exp: Experiment, preset: Preset, root: Path, seed: int, workers: int
) -> BlockData:
    """Collect (or read) the pushes of ``exp`` into ``root``."""
    root.mkdir(parents=True, exist_ok=True)
    name = exp.data_name

    def get(env_id: str, n: int, s: int, kwargs: dict[str, Any], tag: str) -> tuple[Any, ...]:
        path = root / f"{name}_{tag}.h5"
        # a progress bar on a terminal, none in logs
        pushes = collect(env_id, n, seed=s, path=path, workers=workers, progress=None, **kwargs)
        return pushes, (str(path), 0, n)

    n_train, n_test = preset.size(exp)
    if exp.same_pool:
        if not isinstance(exp.train_env, str):
            raise ValueError(f"{exp.name}: the test pushes can share the pool of one env only")
        pool, file = get(exp.train_env, pool_size(preset, exp), seed, exp.train_kwargs, "pool")
        if preset.folds_of(exp) > 1:
            return BlockData(pool, pool, (file,), (file,))
        train, test = pool.split(n_train)
        path = file[0]  # the test pushes follow the training ones in the pool's file
        return BlockData(train, test, ((path, 0, n_train),), ((path, n_train, len(pool)),))
    envs = (exp.train_env,) if isinstance(exp.train_env, str) else exp.train_env
    share = -(-n_train // len(envs))
    parts = [
        get(env, share, seed + 2 + k, exp.train_kwargs, f"train{k}")
        if len(envs) > 1
        else get(env, n_train, seed, exp.train_kwargs, "train")
        for k, env in enumerate(envs)
    ]
    test, test_file = get(exp.test_env, n_test, seed + 1, exp.test_kwargs, "test")
    train = PushDataset.concatenate(p[0] for p in parts)
    return BlockData(train, test, tuple(p[1] for p in parts), (test_file,))


def terrain_of(dataset: PushDataset) -> str:
    """The one terrain of ``dataset``'s pushes (their ``context.terrain``)."""
    terrains = sorted({c.terrain for c in dataset.contexts})
    if len(terrains) != 1:
        raise ValueError(f"a test set must have one terrain, got {terrains}")
    return terrains[0]
