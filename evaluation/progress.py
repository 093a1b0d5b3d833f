"""What a running job is doing, told to the process that runs the grid.

A job calls :func:`phase` as it moves on (``"fitting"``, ``"predicting"``); the executor
running it (:mod:`evaluation.executors`) decides where that goes by wrapping the job in
:func:`reporting`: a callback in this process, a queue to the parent from a pool worker, a
Ray queue from a Ray task. Outside an executor :func:`phase` does nothing, so a job
function stays an ordinary function to call directly.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

__all__ = ["Sink", "phase", "reporting"]

Sink = Callable[[int, str], object]
"""Takes a job's position in its executor's list and the name of the phase it begins."""

_sink: Sink | None = None
_position = -1


def phase(name: str) -> None:
    """Say that the running job now begins ``name`` (nothing outside :func:`reporting`)."""
    if _sink is None:
        return
    try:
        _sink(_position, name)
    except Exception:  # a lost progress message must never fail the job that sent it
        pass


@contextlib.contextmanager
def reporting(position: int, sink: Sink | None) -> Iterator[None]:
    """Within the block, :func:`phase` calls ``sink(position, name)``."""
    global _sink, _position
    saved = _sink, _position
    _sink, _position = sink, position
    try:
        yield
    finally:
        _sink, _position = saved
