"""The jobs' progress board: one bar of finished jobs, and what each running job does.

On a terminal the bar's text lists the running jobs and their phases ("fitting",
"predicting") since when; in a log (no terminal) it shows nothing and the runner writes
one line per finished job, with the seconds of each of its phases as seen here (the last
ends when the executor hands the outcome over, within its half-second poll).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

from tqdm import tqdm

__all__ = ["JobBoard"]


class JobBoard:
    """The progress bar of the jobs ``names``, and where the runner's lines go (:attr:`say`)."""

    def __init__(self, names: Sequence[str], log: Callable[[str], object]) -> None:
        self.names = names
        self.bar = tqdm(total=len(names), desc="jobs", unit="job", disable=None, file=sys.stderr)
        #: Where the runner's lines go (above the bar on a terminal).
        self.say = tqdm.write if not self.bar.disable and log is print else log
        self._phases: dict[int, list[tuple[str, float, str]]] = {}  # name, monotonic, clock

    def begin(self, position: int, phase: str) -> None:
        """Job ``position`` begins ``phase``."""
        self._phases.setdefault(position, []).append(
            (phase, time.monotonic(), time.strftime("%H:%M:%S"))
        )
        self._show()

    def end(self, position: int) -> list[tuple[str, float]]:
        """Count job ``position`` as finished; its phases, each with its seconds, in order."""
        steps = self._phases.pop(position, [])
        self._show(refresh=False)
        self.bar.update(1)  # draws the bar with the new text
        if not steps:
            return []
        ends = [t for _, t, _ in steps[1:]] + [time.monotonic()]  # each ends as the next begins
        return [(name, end - t) for (name, t, _), end in zip(steps, ends, strict=True)]

    def close(self) -> None:
        """Close the bar."""
        self.bar.close()

    def _show(self, refresh: bool = True) -> None:
        if self.bar.disable:
            return
        text = "; ".join(
            f"{self.names[k]} {steps[-1][0]} since {steps[-1][2]}"
            for k, steps in sorted(self._phases.items())
        )
        self.bar.set_postfix_str(text, refresh=refresh)
