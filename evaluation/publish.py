"""A preset's published page, written from its results store alone.

:func:`publish` reads every finished cell of a preset's settings (:mod:`evaluation.cell_files`)
and writes, into the run's folder, ``table.md`` and ``table.csv``, a bar plot per block,
the paper's figures (:mod:`evaluation.figures`), the picture strips of each block's first
two test pushes (:func:`evaluation.pictures.picture_strip`, from the pushes and rollouts
the store keeps), ``REPORT.md`` (:mod:`evaluation.report`), ``timing.md``
(:mod:`evaluation.timing`) and ``summary.md`` (:mod:`evaluation.summary`). The runner ends
with it, and ``python -m evaluation report --preset <name>`` runs it again: the same store
gives the same files, byte for byte.
"""

from __future__ import annotations

from pathlib import Path

from evaluation import cell_files
from evaluation.blocks import EXPERIMENTS
from evaluation.presets import PICTURE_MODELS, Preset
from evaluation.results import write_table
from evaluation.store import Store

__all__ = ["publish", "run_title"]


def run_title(label: str, seed: int) -> str:
    """The heading of a preset run's report."""
    return f"Kopicki et al. reproduced: the {label} preset, seed {seed}"


def publish(
    root: str | Path,
    preset: Preset,
    *,
    seed: int = 0,
    title: str,
    pictures: bool = True,
) -> list[Path]:
    """Write the page of ``preset``'s results stored under ``root/scores``.

    Args:
        root: the run's folder (``<out>/<preset name>``).
        preset: the preset whose cells are published (other settings' files are left out).
        seed: the collection seed of the run.
        title: the report's heading.
        pictures: draw the picture strips.

    Returns:
        The files written.

    Raises:
        ValueError: naming the file, if a stored result is unreadable.
    """
    from evaluation.figures import block_bars, write_figures
    from evaluation.report_settings import ReportSettings, write_run_report
    from evaluation.summary import write_summary
    from evaluation.timing import write_timing

    root = Path(root)
    store = Store(root / "scores")
    stored = {
        name: cell_files.stored_rows(exp, preset, seed, store) for name, exp in EXPERIMENTS.items()
    }
    every = [cell.row for name in EXPERIMENTS for _, cell in stored[name]]
    failed = {
        (name, label): error
        for name, exp in EXPERIMENTS.items()
        for label, error in cell_files.failed_cells(exp, preset, seed, store).items()
    }
    table = [r for r in every if not EXPERIMENTS[r.experiment].curve]
    write_table(table, root, failed=failed)

    drawn: list[Path] = []
    for name, exp in EXPERIMENTS.items():
        rows = [cell.row for _, cell in stored[name]]
        if not rows or exp.curve:
            continue
        drawn.append(block_bars(rows, name, root / f"{name}.png"))
        if not pictures:
            continue
        pushes = cell_files.read_pictured_pushes(store, exp, preset, seed)
        chosen = {
            cell.row.model: cell.pictured
            for _, cell in stored[name]
            if cell.row.model in PICTURE_MODELS and cell.pictured is not None
        }
        if pushes is not None and len(pushes) and any(m != "Stationary" for m in chosen):
            from evaluation.pictures import picture_strip

            path = root / f"{name}_pictures.png"
            picture_strip(pushes, chosen, path, title=exp.title)
            drawn.append(path)
    figures = [*write_figures(every, root).values(), *drawn]

    settings = ReportSettings.of(
        title=title,
        expected_models={
            name: preset.models_of(exp) for name, exp in EXPERIMENTS.items() if not exp.curve
        },
        failed=failed,
        figures=figures,
        folder=root,
    )
    report = write_run_report(every, root, settings)
    folds = {
        name: cell_files.finished_folds(exp, preset, seed, store)
        for name, exp in EXPERIMENTS.items()
    }
    timing = write_timing(stored, folds, store, root)
    summary = write_summary(table, root)
    return [root / "table.md", root / "table.csv", *figures, report, timing, summary]
