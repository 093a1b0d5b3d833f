"""The runner: a preset's blocks as one resumable grid of jobs, scored, stored and reported.

``python -m evaluation run --preset quick`` (or :func:`run`) collects the pushes of each
block (:mod:`evaluation.data`), then runs the grid of jobs (:mod:`evaluation.grid`; block x
predictor x cross-validation fold) on an executor (:mod:`evaluation.executors`: this
process, a local process pool, or Ray). Each job fits one predictor on its training
pushes and rolls it out over its test pushes from their first observed pose and the
known finger trajectory. Into ``out/<preset>/`` (``custom`` for a :class:`Preset`) go:

- ``seed<k>/data/*.h5``: the datasets of seed ``k`` (an interrupted collection resumes, a
  larger preset extends it);
- ``scores/``, the results store (:class:`evaluation.store.Store`; its files are
  :mod:`evaluation.cell_files`, all small): one table row per cell, each fold's scores as
  soon as it finishes, the choices of hyperparameters that other jobs reuse, the failures;
- the published page, written from the store alone (:func:`evaluation.publish.publish`,
  which ``python -m evaluation report --preset ...`` runs again): ``table.csv`` and
  ``table.md`` (normalised error E_av^norm, mean and standard error over every test push
  of every fold, E_av in millimetres, penetration and kept-still fractions, per block and
  predictor; the ``oracle`` row is the world's own physics, the floor no predictor can
  beat), the figures, the picture strips, ``REPORT.md`` and ``timing.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from evaluation import cell_files
from evaluation.blocks import DEFAULT_EXPERIMENTS, EXPERIMENTS, expand_experiments
from evaluation.board import JobBoard
from evaluation.data import BlockData, collect_block, terrain_of
from evaluation.executors import Executor, make_executor
from evaluation.folder_lock import holding
from evaluation.grid import Cell, Job, cells_of, choosers, engine_choice
from evaluation.jobs import JobOutput, fit_and_predict
from evaluation.presets import PRESETS, Preset, check_preset, only_models, preset_named
from evaluation.results import ResultRow
from evaluation.scores import kept_still_of, merge_scores
from evaluation.store import Store
from evaluation.timing import record_yardstick, today

__all__ = ["JOB_WORKERS", "run", "run_grid"]

#: Processes one job may start itself: each job runs on one core, the executor runs
#: jobs side by side (no result depends on it).
JOB_WORKERS = 1


def run(
    preset: str | Preset = "quick",
    *,
    experiments: Sequence[str] = DEFAULT_EXPERIMENTS,
    models: Sequence[str] | None = None,
    out: str | Path = "results",
    seed: int = 0,
    workers: int = 2,
    executor: str = "local",
    address: str | None = None,
    pictures: bool = True,
    log: Callable[[str], object] = print,
) -> list[ResultRow]:
    """Run the blocks of a preset; returns their table rows (also written to ``out``).

    Args:
        preset: a :data:`~evaluation.presets.PRESETS` name or a :class:`Preset`.
        experiments: block or group names (:data:`evaluation.blocks.EXPERIMENTS`,
            :data:`evaluation.blocks.GROUPS`).
        models: only these labels (``None``: all the preset's;
            :func:`~evaluation.presets.only_models`).
        out: results directory (``out/<preset name>/``, ``out/custom/`` for a
            :class:`Preset`).
        seed: seed of the pushes (training ``seed``, separate test sets ``seed + 1``,
            the ``k``-th of several training objects ``seed + 2 + k``).
        workers: processes for collecting pushes and running jobs (the CPUs of a local
            Ray); no result depends on it.
        executor: ``"local"`` or ``"ray"`` (:mod:`evaluation.executors`).
        address: a Ray cluster's address (``None``: a local Ray).
        pictures: render the predicted-vs-actual pictures.
        log: where progress lines go (one per finished job).

    Returns:
        One row per block and predictor (in the order of ``experiments``, then of the
        preset's models; a convergence block's rows by size).

    Raises:
        ValueError: for an unknown preset, experiment, predictor or ``model_params``
            predictor, or an unreadable result file (naming it).
    """
    from evaluation.publish import publish, run_title

    label, spec = preset_named(preset, PRESETS)
    blocks = expand_experiments(experiments)
    check_preset(spec)
    if models is not None:
        spec = only_models(spec, models)
    pool = make_executor(executor, workers=workers, address=address)
    root = Path(out) / label
    # one run at a time in a folder: a second waits, then reuses every stored result
    running = f"the {label} preset's {', '.join(blocks)}" + (
        f" for {', '.join(models)}" if models is not None else ""
    )
    with holding(root, log, what=running):
        store = Store(root / "scores")
        record_yardstick(store, log)

        datas: dict[str, BlockData] = {}
        data_root = root / f"seed{seed}" / "data"

        def block_cells(name: str) -> list[Cell]:
            exp = EXPERIMENTS[name]
            n_train, n_test = spec.size(exp)
            folds = spec.folds_of(exp)
            log(
                f"{exp.title}: {n_train} training, {n_test} test pushes"
                + (f", {folds}-fold cross-validation" if folds > 1 else "")
            )
            datas[name] = collect_block(exp, spec, data_root, seed, workers)
            terrain_of(datas[name].test)  # one terrain, checked before any fit
            cell_files.write_pictured_pushes(store, exp, spec, seed, datas[name].test)
            return cells_of(exp, spec, seed, JOB_WORKERS, datas[name])

        cells = [cell for name in blocks for cell in block_cells(name)]
        run_grid(cells, datas, store, pool, block_cells, log)
        rows = [c.row for c in cells if c.row is not None]
        publish(root, spec, seed=seed, title=run_title(label, seed), pictures=pictures)
        log(f"results in {root}/ (table.md, table.csv, REPORT.md, timing.md, figures)")
        return rows


def run_grid(
    cells: Sequence[Cell],
    datas: Mapping[str, BlockData],
    store: Store,
    executor: Executor,
    cells_for: Callable[[str], list[Cell]],
    log: Callable[[str], object] = print,
) -> None:
    """Run the jobs of ``cells`` that ``store`` lacks; fill in each cell's row or error.

    A cell whose choice of hyperparameters comes from another cell's fold 0 (its
    ``produced_by["selection"]``) waits for that choice, which is made first (or read from
    the store); ``cells_for(block)`` gives the cells of a block not among ``cells`` whose
    choice is reused. A cell that fails is recorded in the store
    (:func:`evaluation.cell_files.save_failure`).
    """
    pending = _pending(cells, store)

    # the cells whose choice of hyperparameters others reuse (a block not run: its fold 0)
    sources = choosers([c for c, _ in pending], cells, cells_for)
    selections: dict[str, Mapping[str, Any]] = {}
    first: list[tuple[Cell, Job]] = []
    for source in {id(c): c for c in sources.values()}.values():
        chosen = cell_files.load_selection(store, source) or engine_choice(source)
        if chosen is not None:
            selections[source.stem] = chosen
        else:
            first.append((source, source.jobs[0]))

    choosing = {id(j) for _, j in first}
    later = [(c, j) for c, j in pending if id(j) not in choosing]
    total = sum(len(c.jobs) for c in cells)
    if len(pending) < total:
        log(f"{total - len(pending)} of the {total} jobs' results are stored: reused")
    board = JobBoard(len(first) + len(later), log)
    runner = _Runner(executor, datas, store, board)
    try:
        # first the jobs that choose, then the others with the choice fixed
        for cell, output in runner.run(first):
            selections[cell.stem] = output.selected
            cell_files.save_selection(store, cell, output.selected)
        for _ in runner.run(_with_choices(later, sources, selections, board, store)):
            pass
    finally:
        board.close()
    for cell in cells:  # a cell whose jobs were all on disk already
        if cell.row is None and cell.error is None and len(cell.outputs) == len(cell.jobs):
            runner.finish(cell)


def _with_choices(
    jobs: Sequence[tuple[Cell, Job]],
    sources: Mapping[int, Cell],
    selections: Mapping[str, Mapping[str, Any]],
    board: JobBoard,
    store: Store,
) -> list[tuple[Cell, Job]]:
    """``jobs`` with the hyperparameters their cell's chooser chose fixed in their spec.

    A job whose cell failed, or whose chooser failed, does not run (its cell says why, and
    so does its failure record; the board counts it as done).
    """
    rest: list[tuple[Cell, Job]] = []
    for cell, job in jobs:
        if cell.error is not None:
            board.skip(1)
            continue
        chooser = sources.get(id(cell))
        if chooser is not None and not (chooser is cell and job is cell.jobs[0]):
            if chooser.stem not in selections:
                cell.error = f"its model selection ({chooser.exp.name} {chooser.label}) failed"
                cell_files.save_failure(store, cell, job.name, cell.error, "")
                board.skip(1)
                continue
            fixed = {**job.spec.params, **selections[chooser.stem]}
            job = replace(job, spec=replace(job.spec, params=fixed))
        rest.append((cell, job))
    return rest


def _pending(cells: Sequence[Cell], store: Store) -> list[tuple[Cell, Job]]:
    """The jobs of ``cells`` not on disk; finished rows and folds are loaded."""
    pending = []
    for cell in cells:
        stored = cell_files.stored_cell(store, cell.exp, cell.label, cell.stem, cell.key)
        if stored is not None:
            cell.row = stored.row
            continue
        for job in cell.jobs:
            done = cell_files.load_fold(store, job, cell.key) if job.fold >= 0 else None
            if done is None:
                pending.append((cell, job))
            else:
                cell.outputs[job.fold] = done
    return pending


# ----------------------------------------------------------------------- running jobs
class _Runner:
    """Runs jobs on an executor, storing each output as it ends and each finished row."""

    def __init__(
        self,
        pool: Executor,
        datas: Mapping[str, BlockData],
        store: Store,
        board: JobBoard,
    ) -> None:
        self.pool, self.datas, self.store, self.board = pool, datas, store, board

    def run(self, pending: Sequence[tuple[Cell, Job]]) -> Iterable[tuple[Cell, JobOutput]]:
        """Run ``pending``; yields each finished job's cell and output (failures: none)."""
        if not pending:
            return
        args = [
            (
                job.spec,
                *self.pool.ship(self.datas[job.exp.name], job.train, job.test),
                cell_files.kept_positions(cell, job),
            )
            for cell, job in pending
        ]
        board, say = self.board, self.board.say

        def on_phase(position: int, phase: str) -> None:
            board.begin(pending[position][1].name, phase)

        for outcome in self.pool.run(fit_and_predict, args, on_phase=on_phase):
            cell, job = pending[outcome.position]
            place, phases = board.end(job.name)
            if outcome.error is not None:
                cell.error = str(outcome.error)
                cell_files.save_failure(self.store, cell, job.name, cell.error, outcome.trace)
                where = f" while {phases[-1][0]}" if phases else ""
                trace = self.store.path(f"{cell.stem}.failed.json")
                say(f"  {job.name}: FAILED{where} ({cell.error}); traceback in {trace} [{place}]")
                continue
            cell.outputs[job.fold] = replace(outcome.value, finished=today())
            if job.fold >= 0 and not job.exp.curve:
                cell_files.save_fold(self.store, job, cell.key, cell.outputs[job.fold])
            line = f"  {job.name}: done in {outcome.value.seconds:.0f} s"
            if phases:
                line += f" ({', '.join(f'{name} {t:.0f} s' for name, t in phases)})"
            if math.isfinite(outcome.value.peak_mb):
                line += f", peak {outcome.value.peak_mb:.0f} MB"
            if len(cell.outputs) == len(cell.jobs) and cell.error is None:
                row = self.finish(cell)
                line += f"; E_norm {row.norm:.3f} +/- {row.norm_se:.3f}"
                if len(cell.jobs) > 1:
                    line += f" over its {len(cell.jobs)} jobs ({row.seconds:.0f} s)"
            say(f"{line} [{place}]")
            yield cell, outcome.value

    def finish(self, cell: Cell) -> ResultRow:
        """Merge, store and keep the row of a cell whose jobs all finished."""
        row = merged_row(cell)
        cell_files.save_cell(self.store, cell, row, cell_files.merged_pictured(cell))
        cell.row = row
        return row


def merged_row(cell: Cell) -> ResultRow:
    """The row of a cell whose jobs all finished: the metric over all its test pushes.

    Its folds are consecutive in the block's test set, so their scores put together in
    fold order are the test set's (:func:`evaluation.scores.merge_scores`).
    """
    outputs = [cell.outputs[k] for k in sorted(cell.outputs)]
    scores = [o.scores for o in outputs]
    tuned: Mapping[str, Any] | None = outputs[0].tuned_parameters
    if len(outputs) > 1 and tuned is not None:
        tuned = {f"fold {k}": cell.outputs[k].tuned_parameters for k in sorted(cell.outputs)}
    return ResultRow.from_error(
        cell.exp.name,
        cell.label,
        merge_scores(scores),
        seconds=sum(o.seconds for o in outputs),
        kept_still_fraction=kept_still_of(scores),
        n_train=outputs[0].n_train,
        warnings=[w for o in outputs for w in o.warnings],
        tuned_parameters=tuned,
    )
