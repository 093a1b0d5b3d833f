"""What a run's ``REPORT.md`` was written from, kept beside it so it can be written again.

The runner saves, next to ``table.csv``, the convergence rows the table leaves out
(``curves.csv``) and the report's settings (``report.json``: its title, world, expected
predictors, failed jobs and linked figures). ``python -m evaluation report --table
<run>/table.csv`` reads both and writes the same ``REPORT.md``; its flags override them.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from evaluation.blocks import EXPERIMENTS
from evaluation.report import DEFAULT_WORLD, write_report
from evaluation.results import ResultRow, write_rows
from push_envs.files import atomic_write

__all__ = ["CURVES_FILE", "SETTINGS_FILE", "ReportSettings", "write_run_report"]

SETTINGS_FILE = "report.json"
"""The report's settings, in the run's folder."""
CURVES_FILE = "curves.csv"
"""The convergence block's rows (the table's columns), in the run's folder."""


@dataclass(frozen=True)
class ReportSettings:
    """The arguments of :func:`evaluation.report.write_report` besides the rows.

    Attributes:
        title: the report's heading.
        world: what world the rows come from.
        expected_models: one list for every block, a list per block, or ``None``.
        failed: ``(block or None, model, error)`` of each failed job (``None``: every
            block of that model).
        z: standard errors a difference needs.
        figures: the linked image files, relative to the report's folder, in order.
    """

    title: str
    world: str = DEFAULT_WORLD
    expected_models: list[str] | dict[str, list[str]] | None = None
    failed: list[tuple[str | None, str, str]] = field(default_factory=list)
    z: float = 2.0
    figures: list[str] = field(default_factory=list)

    @classmethod
    def of(
        cls,
        *,
        title: str,
        expected_models: Sequence[str] | Mapping[str, Sequence[str]] | None,
        failed: Mapping[Any, str] | None,
        figures: Sequence[str | Path],
        folder: str | Path,
        world: str = DEFAULT_WORLD,
        z: float = 2.0,
    ) -> ReportSettings:
        """The settings of a report written into ``folder`` (figure paths made relative)."""
        expected: list[str] | dict[str, list[str]] | None
        if expected_models is None:
            expected = None
        elif isinstance(expected_models, Mapping):
            expected = {k: list(v) for k, v in expected_models.items()}
        else:
            expected = list(expected_models)
        jobs = [
            (key[0], key[1], text) if isinstance(key, tuple) else (None, key, text)
            for key, text in (failed or {}).items()
        ]
        names = [Path(os.path.relpath(f, folder)).as_posix() for f in figures]
        return cls(title, world, expected, jobs, float(z), names)

    def failed_jobs(self) -> dict[Any, str]:
        """``failed`` as :func:`~evaluation.report.write_report` takes it."""
        return {(m if b is None else (b, m)): text for b, m, text in self.failed}

    def save(self, folder: str | Path) -> Path:
        """Write ``folder/report.json``; returns its path."""
        path = Path(folder) / SETTINGS_FILE
        with atomic_write(path) as tmp:
            tmp.write_text(json.dumps(asdict(self), indent=1) + "\n")
        return path

    @classmethod
    def load(cls, folder: str | Path) -> ReportSettings | None:
        """The settings saved in ``folder``, or ``None`` if there are none.

        Raises:
            ValueError: naming the file, if it is not a report's settings.
        """
        path = Path(folder) / SETTINGS_FILE
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text())
            return cls(
                title=str(data["title"]),
                world=str(data["world"]),
                expected_models=data.get("expected_models"),
                failed=[(b, str(m), str(t)) for b, m, t in data.get("failed", [])],
                z=float(data.get("z", 2.0)),
                figures=[str(f) for f in data.get("figures", [])],
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{str(path)!r} is not a report's settings: {exc}") from None


def write_run_report(
    rows: Sequence[ResultRow], folder: str | Path, settings: ReportSettings
) -> Path:
    """A run's ``REPORT.md`` in ``folder``, with what writes it again beside it.

    ``rows``: every row of the run, the convergence block's too (they go to
    ``curves.csv``; the table has the others). Returns the report's path.
    """
    folder = Path(folder)
    write_rows([r for r in rows if EXPERIMENTS[r.experiment].curve], folder / CURVES_FILE)
    settings.save(folder)
    return write_report(
        rows,
        folder,
        title=settings.title,
        world=settings.world,
        expected_models=settings.expected_models,
        failed=settings.failed_jobs(),
        z=settings.z,
        figures=[folder / name for name in settings.figures],
    )
