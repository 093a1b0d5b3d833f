"""The peak memory of a job: what the log line beside its seconds states.

:class:`PeakMemory` samples this process's resident set size (``/proc/self/statm``, Linux)
from a thread while its block runs, so a pool worker's figure is of the job, not of every
job the worker ran before (``ru_maxrss`` is the process's whole-life peak; it stands in
where ``/proc`` is missing). Child processes (the engine's grid-search pool) are not
counted.
"""

from __future__ import annotations

import os
import sys
import threading
from types import TracebackType

__all__ = ["PeakMemory", "resident_mb"]

_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096
_INTERVAL = 0.05  # s between samples: a fit allocates over seconds, not milliseconds


def resident_mb() -> float:
    """This process's resident memory now (MB).

    Its peak so far where ``/proc`` is missing; NaN where ``resource`` is too (Windows).
    """
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * _PAGE / 1e6
    except (OSError, IndexError, ValueError):
        try:
            import resource  # POSIX only
        except ImportError:
            return float("nan")
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak / 1e6 if sys.platform == "darwin" else peak / 1e3  # bytes / kB


class PeakMemory:
    """``with PeakMemory() as m: ...`` then ``m.peak_mb``: the largest resident size seen (MB)."""

    def __init__(self) -> None:
        self.peak_mb = resident_mb()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def _sample(self) -> None:
        while not self._stop.wait(_INTERVAL):
            self.peak_mb = max(self.peak_mb, resident_mb())

    def __enter__(self) -> PeakMemory:
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stop.set()
        self._thread.join()
        self.peak_mb = max(self.peak_mb, resident_mb())
