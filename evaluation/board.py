"""The jobs' progress board: one bar for the run's jobs, and what each running job does.

On a terminal the bar's text lists the running jobs and their phases ("fitting",
"predicting") since when, cut to keep the bar within one line of the terminal's width; in
a log (no terminal, or one that reports no width) it shows nothing and the runner writes
one line per finished job, with the seconds of each of its phases as seen here (the last
ends when the executor hands the outcome over, within its half-second poll).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import TextIO

from tqdm import tqdm

__all__ = ["JobBoard", "terminal_width"]

_BAR_ROOM = 50  # columns the bar takes besides its text: "jobs:  12%|###   | 3/25 [00:10<...]"


def terminal_width(stream: TextIO) -> int | None:
    """The width (columns) of the terminal ``stream`` writes to; ``None`` if it is none or says none."""
    try:
        if not stream.isatty():
            return None
        columns = os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return None
    return columns if columns > 0 else None


class JobBoard:
    """One progress bar of the run's ``total`` jobs, and where the runner's lines go (:attr:`say`).

    Jobs are named (``"P1-box KDEF-GAq fold 1"``); :meth:`begin` records the phase a job
    begins, :meth:`end` counts it as finished and gives its place (``"job 57 of 189"``) and
    its phases' seconds.
    """

    def __init__(
        self, total: int, log: Callable[[str], object], stream: TextIO | None = None
    ) -> None:
        self.total, self.finished = total, 0
        stream = stream or sys.stderr
        self.width = terminal_width(stream)
        self.bar = tqdm(
            total=total,
            desc="jobs",
            unit="job",
            disable=self.width is None,
            file=stream,
            ncols=self.width,
        )
        #: Where the runner's lines go (above the bar on a terminal).
        self.say = tqdm.write if not self.bar.disable and log is print else log
        self._phases: dict[str, list[tuple[str, float, str]]] = {}  # name, monotonic, clock

    def begin(self, job: str, phase: str) -> None:
        """Job ``job`` begins ``phase``."""
        self._phases.setdefault(job, []).append(
            (phase, time.monotonic(), time.strftime("%H:%M:%S"))
        )
        self._show()

    def end(self, job: str) -> tuple[str, list[tuple[str, float]]]:
        """Count ``job`` as finished: ``("job k of N", its phases with their seconds)``."""
        steps = self._phases.pop(job, [])
        self.finished += 1
        self._show(refresh=False)
        self.bar.update(1)  # draws the bar with the new text
        place = f"job {self.finished} of {self.total}"
        if not steps:
            return place, []
        ends = [t for _, t, _ in steps[1:]] + [time.monotonic()]  # each ends as the next begins
        return place, [(name, end - t) for (name, t, _), end in zip(steps, ends, strict=True)]

    def skip(self, n: int) -> None:
        """Count ``n`` jobs that will not run (their cell failed before them)."""
        self.finished += n
        self.bar.update(n)

    def close(self) -> None:
        """Close the bar."""
        self.bar.close()

    def _show(self, refresh: bool = True) -> None:
        if self.bar.disable:
            return
        text = "; ".join(
            f"{name} {steps[-1][0]} since {steps[-1][2]}" for name, steps in self._phases.items()
        )
        self.bar.set_postfix_str(self._fitted(text), refresh=refresh)

    def _fitted(self, text: str) -> str:
        """``text`` cut to what fits beside the bar on one terminal line."""
        room = max(0, (self.width or 0) - _BAR_ROOM)
        return text if len(text) <= room else text[: max(0, room - 3)] + "..."
