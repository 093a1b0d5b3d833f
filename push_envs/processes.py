"""The project's one policy for worker processes: spawned, never forked.

A forked child copies its parent as it is, numba's worker threads and PyBullet's
clients included, in whatever state they are at that moment; a spawned child starts a
fresh interpreter and imports what it needs. Every pool of the project (collection, the
engine's grid search, the experiment runner) takes its context from :func:`pool_context`,
so the three agree, and a pool works the same on Linux, macOS and Windows.

The command lines also stop on SIGTERM (what ``kill``, a batch scheduler or a closing
terminal sends) as they stop on Ctrl-C (:func:`interrupt_on_sigterm`): their pools'
workers are terminated and the finished results stay on disk, instead of the parent
dying at once and leaving its workers to run their jobs out.
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
from multiprocessing.context import SpawnContext
from types import FrameType

__all__ = ["interrupt_on_sigterm", "pool_context"]


def pool_context() -> SpawnContext:
    """The multiprocessing context every worker pool uses (``"spawn"``)."""
    return multiprocessing.get_context("spawn")


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt(f"stopped by signal {signum}")


def interrupt_on_sigterm() -> None:
    """From now on, SIGTERM raises ``KeyboardInterrupt`` in this process's main thread.

    For command-line entry points only (a library leaves a user's signals alone); does
    nothing outside the main thread, where Python cannot set a handler.
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_interrupt)
