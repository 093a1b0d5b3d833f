"""Recorded pushes: typed containers, HDF5 storage and collection.

``PushDataset`` / ``PushEpisode`` / ``PushContext`` hold the data
(:mod:`push_envs.data.episode`), :mod:`push_envs.data.hdf5` documents the file schema,
and :func:`collect` records cone pushes with ``gym.make``.
"""

from push_envs.data.collect import collect, context_of, episode_seeds, record_push
from push_envs.data.episode import PushContext, PushDataset, PushEpisode
from push_envs.data.hdf5 import DatasetFileError

__all__ = [
    "DatasetFileError",
    "PushContext",
    "PushDataset",
    "PushEpisode",
    "collect",
    "context_of",
    "episode_seeds",
    "record_push",
]
