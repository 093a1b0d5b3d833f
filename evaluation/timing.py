"""What a study cost: job seconds and peak memory per block and predictor family.

A long study runs over several days and machines, and this machine's speed varies up to
2x between days, so a job's seconds mean little without a yardstick of its day. The
runner therefore measures one at the start of every run day (:func:`record_yardstick`:
the seconds per push of collecting a few realistic box pushes in one process, a fixed
amount of the same physics every study uses) and each job records the day it finished.
:func:`write_timing` writes ``timing.md``: per block and family the jobs, their seconds
and hours, the largest peak memory and the days they ran; the yardsticks of those days;
and, if ``python -m evaluation project`` left its estimate in the folder
(``projection.json``), the estimate beside what the jobs took.
"""

from __future__ import annotations

import json
import platform
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path

from evaluation.blocks import EXPERIMENTS
from evaluation.cell_files import JobFigures, StoredCell
from evaluation.store import Store

__all__ = [
    "PROJECTION_FILE",
    "YARDSTICK_PUSHES",
    "family",
    "record_yardstick",
    "today",
    "write_timing",
]

YARDSTICK_PUSHES = 6
"""Pushes collected by a day's yardstick (a few seconds)."""
PROJECTION_FILE = "projection.json"
"""The projection command's estimate, in the run's folder."""


def today() -> str:
    """The UTC date, ``YYYY-MM-DD``."""
    return datetime.now(timezone.utc).strftime("%Y-%m-%d")


def family(label: str) -> str:
    """A predictor label's family: ``"KDEF-GAq"`` -> ``"KDEF"``, ``"PyBullet"`` -> itself."""
    return label.split("-")[0]


def record_yardstick(store: Store, log: Callable[[str], object] = print) -> None:
    """Measure and keep today's yardstick in ``store`` (once a day and machine)."""
    from push_envs.data import collect

    host = platform.node() or "machine"
    name = f"yardsticks/{today()}__{host}.json"
    if store.path(name).exists():
        return
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        collect(
            "PushBox-v0",
            YARDSTICK_PUSHES,
            seed=12345,
            path=Path(tmp) / "yardstick.h5",
            progress=False,
            reality="realistic",
        )
        seconds = time.perf_counter() - t0
    record = {"day": today(), "host": host, "seconds_per_push": seconds / YARDSTICK_PUSHES}
    store.write_json(name, record)
    log(f"today's yardstick: {record['seconds_per_push']:.2f} s per collected push")


def _against_projection(
    stored: Mapping[str, Sequence[tuple[str, StoredCell]]], path: Path
) -> list[str]:
    """The projection's job seconds per block beside the finished jobs' (none: no lines)."""
    if not path.is_file():
        return []
    try:
        estimate = json.loads(path.read_text())
        blocks = {str(k): float(v) for k, v in estimate["blocks"].items()}
        day, workers = str(estimate["day"]), int(estimate["workers"])
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{str(path)!r} is not a projection ({err}); delete it") from None
    lines = [
        f"The projection (`python -m evaluation project`, {day}, {workers} workers) beside "
        "the finished jobs:",
        "",
        "| block | projected job seconds | finished jobs' seconds | finished cells |",
        "| --- | --- | --- | --- |",
    ]
    for name, projected in blocks.items():
        cells = stored.get(name, ())
        took = sum(j.seconds for _, c in cells for j in c.jobs)
        lines.append(f"| {name} | {projected:.0f} | {took:.0f} | {len(cells)} |")
    lines += [
        "",
        f"Projected in all: {sum(blocks.values()):.0f} job seconds and "
        f"{float(estimate['collection']):.0f} s of collection, "
        f"{float(estimate['total']) / 3600:.2f} h on {workers} workers.",
        "",
    ]
    return lines


def write_timing(
    stored: Mapping[str, Sequence[tuple[str, StoredCell]]],
    folds: Mapping[str, Sequence[tuple[str, JobFigures]]],
    store: Store,
    folder: str | Path,
) -> Path:
    """Write ``folder/timing.md``; returns its path.

    Args:
        stored: per block, its finished cells (:func:`evaluation.cell_files.stored_rows`).
        folds: per block, the finished folds of its unfinished cells, by label
            (:func:`evaluation.cell_files.finished_folds`): a run in progress counts them.
        store: the results store (its yardsticks, its size).
        folder: the page's folder (``projection.json`` is read from it).
    """
    lines = [
        "# What the study cost",
        "",
        "Job seconds are wall-clock seconds of fitting and predicting, one core per job; "
        "peak memory is the largest of a job's process.",
        "",
        "| block | family | cells finished | jobs finished | job seconds | job hours "
        "| peak memory | days |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    total = 0.0
    days: set[str] = set()
    for name in EXPERIMENTS:
        by_family: dict[str, list[JobFigures]] = {}
        cells: dict[str, int] = {}
        for _, cell in stored.get(name, ()):
            fam = family(cell.row.model)
            by_family.setdefault(fam, []).extend(cell.jobs)
            cells[fam] = cells.get(fam, 0) + 1
        for label, job in folds.get(name, ()):  # the finished folds of unfinished cells
            by_family.setdefault(family(label), []).append(job)
        for fam, jobs in by_family.items():
            seconds = sum(j.seconds for j in jobs)
            peaks = [j.peak_mb for j in jobs if j.peak_mb == j.peak_mb]
            ran = sorted({j.finished for j in jobs if j.finished})
            days.update(ran)
            total += seconds
            peak = f"{max(peaks):.0f} MB" if peaks else "-"
            lines.append(
                f"| {name} | {fam} | {cells.get(fam, 0)} | {len(jobs)} | {seconds:.0f} | "
                f"{seconds / 3600:.2f} | {peak} | {', '.join(ran) or '-'} |"
            )
    lines += ["", f"All jobs: {total:.0f} job seconds ({total / 3600:.2f} job hours).", ""]
    yardsticks = [store.read_json(n) for n in store.names("yardsticks/*.json")]
    if yardsticks:
        lines += [
            "Yardsticks (seconds per collected realistic box push, one process):",
            "",
            "| day | machine | s per push |",
            "| --- | --- | --- |",
        ]
        for y in yardsticks:
            if y is not None:
                lines.append(f"| {y['day']} | {y['host']} | {float(y['seconds_per_push']):.2f} |")
        lines.append("")
    lines += _against_projection(stored, Path(folder) / PROJECTION_FILE)
    files = [p for p in store.root.rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    lines.append(
        f"The results store (`{store.root.name}/`, what this page is written from): "
        f"{len(files)} files, {size / 1e6:.1f} MB."
    )
    path = Path(folder) / "timing.md"
    path.write_text("\n".join(lines) + "\n")
    return path
