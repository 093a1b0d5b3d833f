"""One run at a time in a results folder: a second one waits, then reuses what the first stored.

Two ``python -m evaluation run`` (or ``seeds``) processes with the same ``--out`` would
otherwise collect into the same HDF5 files and write the same result files at once. The
lock is an advisory ``flock`` on ``<folder>/.lock``, which names its holder; the operating
system drops it when the holder ends in any way (even killed), so a lock is never stale.
Where ``fcntl`` is missing (Windows) runs are not locked.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["LOCK_NAME", "holding"]

LOCK_NAME = ".lock"
"""The lock file in a results folder."""


@contextlib.contextmanager
def holding(
    folder: str | Path, log: Callable[[str], object] = print, *, what: str = ""
) -> Iterator[None]:
    """Hold ``folder``'s lock while the block runs; first wait while another process holds it.

    Args:
        folder: the results folder (created if needed).
        log: where the line saying whom this run waits for goes.
        what: what this run does (its preset, blocks and predictors), written in the lock
            file so that a run waiting for it says which jobs it waits for.
    """
    try:
        import fcntl
    except ImportError:  # Windows: no advisory locks here
        yield
        return
    path = Path(folder) / LOCK_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            log(
                f"waiting for the run holding {path} ({holder}) to finish; this one then "
                "goes on, reusing every result it stored"
            )
            fcntl.flock(fh, fcntl.LOCK_EX)
        fh.seek(0)
        fh.truncate()
        fh.write(
            f"pid {os.getpid()} on {socket.gethostname()}, since "
            f"{time.strftime('%Y-%m-%d %H:%M:%S')}" + (f", running {what}" if what else "") + "\n"
        )
        fh.flush()
        try:
            yield
        finally:
            fh.seek(0)
            fh.truncate()
            fcntl.flock(fh, fcntl.LOCK_UN)
