"""The project's one policy for worker processes: spawned, never forked.

A forked child copies its parent as it is, numba's worker threads and PyBullet's
clients included, in whatever state they are at that moment; a spawned child starts a
fresh interpreter and imports what it needs. Every pool of the project (collection, the
engine's grid search, the experiment runner) takes its context from :func:`pool_context`,
so the three agree, and a pool works the same on Linux, macOS and Windows.
"""

from __future__ import annotations

import multiprocessing
from multiprocessing.context import SpawnContext

__all__ = ["pool_context"]


def pool_context() -> SpawnContext:
    """The multiprocessing context every worker pool uses (``"spawn"``)."""
    return multiprocessing.get_context("spawn")
