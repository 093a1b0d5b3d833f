"""PyBullet without its C-level chatter: the one place the packages import it from.

PyBullet's C code writes ``pybullet build time: ...`` (to stderr) when the module is
first imported and ``argv[0]=`` (to stdout) whenever a client connects. Python-level
redirection cannot catch them, so :func:`silenced` points the file descriptors themselves
at ``/dev/null`` around the import and around :func:`connect`. The redirection is
process-wide while it lasts (microseconds to milliseconds): another thread's output in
that window is lost too.

Import as ``from push_envs._quiet import pybullet, bullet_client, connect``.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["bullet_client", "connect", "pybullet", "silenced"]


def _c_flush() -> None:
    """Flush C stdio buffers: a pipe's stdout is block-buffered and would print later."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to ask (e.g. Windows): nothing buffered
        pass


@contextmanager
def silenced(*fds: int) -> Iterator[None]:
    """Point file descriptors ``fds`` (default: 1, stdout) at ``/dev/null`` for the block.

    Python's and C's buffers are flushed first (their pending output still goes where it
    was going) and C's again before the descriptors are restored (the block's output is
    dropped). A descriptor that is not open is left alone.
    """
    targets = fds or (1,)
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    _c_flush()
    saved: list[tuple[int, int]] = []
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in targets:
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:
                continue
            os.dup2(null, fd)
        yield
    finally:
        _c_flush()
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(null)


with silenced(1, 2):
    import pybullet
    from pybullet_utils import bullet_client


def connect(connection_mode: int | None = None, **kwargs: Any) -> bullet_client.BulletClient:
    """A new :class:`~pybullet_utils.bullet_client.BulletClient` (default ``DIRECT``), quietly."""
    mode = pybullet.DIRECT if connection_mode is None else connection_mode
    with silenced(1):
        return bullet_client.BulletClient(connection_mode=mode, **kwargs)
