"""The runner: a preset's blocks as one resumable grid of jobs, scored, stored and reported.

``python -m evaluation run --preset quick`` (or :func:`run`) collects the pushes of each
block (:mod:`evaluation.data`), then runs the grid of jobs (:mod:`evaluation.grid`; block x
predictor x cross-validation fold) on an executor (:mod:`evaluation.executors`: this
process, a local process pool, or Ray). Each job fits one predictor on its training
pushes and rolls it out over its test pushes from their first observed pose and the
known finger trajectory. Into ``out/<preset>/`` (``custom`` for a :class:`Preset`) go:

- ``seed<k>/data/*.h5``: the datasets of seed ``k`` (an interrupted collection resumes, a
  larger preset extends it);
- ``scores/``, the results store (:class:`evaluation.store.Store`):
  ``<block>__<label>__<key>.json`` and ``.npy``, one table row and its rollouts per cell;
  ``folds/...``: each cross-validation fold's rollouts as soon as it finishes;
  ``selection/...``: the hyperparameters a P1 block's fold 0 chose, for the jobs that
  reuse them; ``<stem>.failed.txt``: the traceback of a cell whose job raised;
- ``table.csv`` and ``table.md``: normalised error E_av^norm (mean and standard error over
  every test push of every fold), E_av in millimetres, penetration and kept-still
  fractions, per block and predictor; the ``oracle`` row is the world's own physics
  (:mod:`evaluation.oracle`), the floor no predictor can beat;
- ``<block>.png`` and the paper's figures (:mod:`evaluation.figures`),
  ``<block>_pictures.png`` (:func:`evaluation.pictures.picture_strip`) and ``REPORT.md``
  (:mod:`evaluation.report`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from evaluation.blocks import DEFAULT_EXPERIMENTS, EXPERIMENTS, Experiment, expand_experiments
from evaluation.board import JobBoard
from evaluation.data import BlockData, collect_block, terrain_of
from evaluation.executors import Executor, make_executor
from evaluation.folder_lock import holding
from evaluation.grid import Cell, Job, cell_key, cells_of, choosers, engine_choice
from evaluation.jobs import JobOutput, fit_and_predict
from evaluation.presets import (
    PICTURE_MODELS,
    PRESETS,
    Preset,
    check_preset,
    only_models,
    preset_named,
)
from evaluation.results import (
    ResultRow,
    kept_still_fraction,
    read_score,
    write_score,
    write_table,
)
from evaluation.store import Store
from forward_models.contract import RolloutInfo
from forward_models.metrics import normalised_error
from push_envs.data import PushDataset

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
    label, spec = preset_named(preset, PRESETS)
    blocks = expand_experiments(experiments)
    check_preset(spec)
    if models is not None:
        spec = only_models(spec, models)
    pool = make_executor(executor, workers=workers, address=address)
    root = Path(out) / label
    # one run at a time in a folder: a second waits, then reuses every stored result
    with holding(root, log):
        store = Store(root / "scores")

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
            return cells_of(exp, spec, seed, JOB_WORKERS, datas[name])

        cells = [cell for name in blocks for cell in block_cells(name)]
        rollouts = run_grid(cells, datas, store, pool, block_cells, log)
        rows = [c.row for c in cells if c.row is not None]
        failed = {(c.exp.name, c.label): c.error for c in cells if c.error is not None}
        # the table shows every result of these settings on disk, also of blocks not run now
        every: list[ResultRow] = []
        for name in EXPERIMENTS:
            if name in blocks:
                every += [r for r in rows if r.experiment == name]
            else:
                every += _stored_rows(EXPERIMENTS[name], spec, seed, store)
        write_table([r for r in every if not EXPERIMENTS[r.experiment].curve], root, failed=failed)
        figures = _figures(every, blocks, datas, rollouts, root, pictures)
        from evaluation.report_settings import ReportSettings, write_run_report

        settings = ReportSettings.of(
            title=f"Kopicki et al. reproduced: the {label} preset, seed {seed}",
            expected_models={
                name: spec.models_of(exp) for name, exp in EXPERIMENTS.items() if not exp.curve
            },
            failed=failed,
            figures=figures,
            folder=root,
        )
        write_run_report(every, root, settings)
        log(f"results in {root}/ (table.md, table.csv, REPORT.md, figures)")
        return rows


def run_grid(
    cells: Sequence[Cell],
    datas: Mapping[str, BlockData],
    store: Store,
    executor: Executor,
    cells_for: Callable[[str], list[Cell]],
    log: Callable[[str], object] = print,
) -> dict[tuple[str, str], NDArray[np.float64]]:
    """Run the jobs of ``cells`` that ``store`` lacks; fill in each cell's row or error.

    A cell whose choice of hyperparameters comes from another cell's fold 0 (its
    ``produced_by["selection"]``) waits for that choice, which is made first (or read from
    the store); ``cells_for(block)`` gives the cells of a block not among ``cells`` whose
    choice is reused.

    Returns:
        ``{(block, label): rollouts (K, T+1, 7)}`` of every finished cell.
    """
    rollouts: dict[tuple[str, str], NDArray[np.float64]] = {}
    pending = _pending(cells, store, rollouts)

    # the cells whose choice of hyperparameters others reuse (a block not run: its fold 0)
    sources = choosers([c for c, _ in pending], cells, cells_for)
    selections: dict[str, Mapping[str, Any]] = {}
    first: list[tuple[Cell, Job]] = []
    for source in {id(c): c for c in sources.values()}.values():
        chosen = _load_selection(store, source) or engine_choice(source)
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
    runner = _Runner(executor, datas, store, rollouts, board)
    try:
        # first the jobs that choose, then the others with the choice fixed
        for cell, output in runner.run(first):
            selections[cell.stem] = output.selected
            _save_selection(store, cell, output.selected)
        for _ in runner.run(_with_choices(later, sources, selections, board)):
            pass
    finally:
        board.close()
    for cell in cells:  # a cell whose jobs were all on disk already
        if cell.row is None and cell.error is None and len(cell.outputs) == len(cell.jobs):
            runner.finish(cell)
    return rollouts


def _with_choices(
    jobs: Sequence[tuple[Cell, Job]],
    sources: Mapping[int, Cell],
    selections: Mapping[str, Mapping[str, Any]],
    board: JobBoard,
) -> list[tuple[Cell, Job]]:
    """``jobs`` with the hyperparameters their cell's chooser chose fixed in their spec.

    A job whose cell failed, or whose chooser failed, does not run (its cell says why; the
    board counts it as done).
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
                board.skip(1)
                continue
            fixed = {**job.spec.params, **selections[chooser.stem]}
            job = replace(job, spec=replace(job.spec, params=fixed))
        rest.append((cell, job))
    return rest


# ------------------------------------------------------------------------ the store
def _fold_name(job: Job) -> str:
    return f"folds/{job.stem}.fold{job.fold}"


def _save_fold(store: Store, job: Job, key: str, out: JobOutput) -> None:
    """One fold's output, the array first and the record last (its presence means done)."""
    store.write_array(f"{_fold_name(job)}.npy", out.predicted)
    record = {
        "fold": job.fold,
        "unsupported_steps": out.unsupported_steps.tolist(),
        "seconds": out.seconds,
        "warnings": list(out.warnings),
        "tuned_parameters": out.tuned_parameters,
        "n_train": out.n_train,
    }
    store.write_json(f"{_fold_name(job)}.json", record, key=key)


def _load_fold(store: Store, job: Job, key: str) -> JobOutput | None:
    """A finished fold's output (``None``: not there, or of other settings)."""
    what = "fold file"
    meta = store.read_json(f"{_fold_name(job)}.json", key=key, what=what)
    if meta is None or meta.get("fold") != job.fold:
        return None
    predicted = store.read_array(f"{_fold_name(job)}.npy", what=what)
    if predicted is None:
        return None
    return JobOutput(
        predicted=predicted,
        unsupported_steps=np.asarray(meta["unsupported_steps"], dtype=np.int64),
        seconds=float(meta["seconds"]),
        warnings=tuple(meta["warnings"]),
        tuned_parameters=meta["tuned_parameters"],
        n_train=int(meta["n_train"]),
    )


def _stored_row(store: Store, stem: str, key: str) -> tuple[ResultRow, NDArray[np.float64]] | None:
    """A finished row of these settings and its rollouts, or ``None``."""
    row = read_score(store, f"{stem}.json", key=key)
    if row is None:
        return None
    predicted = store.read_array(f"{stem}.npy", what="rollout file")
    if predicted is None:
        return None
    return row, predicted


def _stored_rows(exp: Experiment, preset: Preset, seed: int, store: Store) -> list[ResultRow]:
    """The finished rows of ``exp`` under these settings that are on disk (none: ``[]``)."""
    rows = []
    for label in preset.models_of(exp):
        if exp.curve:
            for name in store.names(f"{exp.name}__{label}__n*__*.json"):
                n = int(name.split("__")[2][1:])
                key, _ = cell_key(exp, preset, seed, label, n_train=n)
                rows += [r for r in [read_score(store, name, key=key)] if r is not None]
            continue
        key, _ = cell_key(exp, preset, seed, label)
        row = read_score(store, f"{exp.name}__{label}__{key}.json", key=key)
        rows += [] if row is None else [row]
    return rows


def _pending(
    cells: Sequence[Cell],
    store: Store,
    rollouts: dict[tuple[str, str], NDArray[np.float64]],
) -> list[tuple[Cell, Job]]:
    """The jobs of ``cells`` not on disk; finished rows and folds are loaded."""
    pending = []
    for cell in cells:
        stored = _stored_row(store, cell.stem, cell.key)
        if stored is not None:
            cell.row, rollouts[(cell.exp.name, cell.label)] = stored
            continue
        for job in cell.jobs:
            done = _load_fold(store, job, cell.key) if job.fold >= 0 else None
            if done is None:
                pending.append((cell, job))
            else:
                cell.outputs[job.fold] = done
    return pending


def _save_selection(store: Store, cell: Cell, selected: Mapping[str, Any]) -> None:
    """What ``cell``'s first job chose, for the jobs that reuse it (and a resumed run)."""
    store.write_json(f"selection/{cell.stem}.json", {"selected": selected}, key=cell.key)


def _load_selection(store: Store, cell: Cell) -> dict[str, Any] | None:
    """A stored choice of ``cell``'s first job (``None``: not made yet under its key)."""
    data = store.read_json(f"selection/{cell.stem}.json", key=cell.key, what="selection file")
    if data is None:
        return None
    # JSON has lists where the parameters had tuples (one-point grids)
    return {k: tuple(v) if isinstance(v, list) else v for k, v in data["selected"].items()}


# ----------------------------------------------------------------------- running jobs
class _Runner:
    """Runs jobs on an executor, storing each output as it ends and each finished row."""

    def __init__(
        self,
        pool: Executor,
        datas: Mapping[str, BlockData],
        store: Store,
        rollouts: dict[tuple[str, str], NDArray[np.float64]],
        board: JobBoard,
    ) -> None:
        self.pool, self.datas, self.store, self.rollouts = pool, datas, store, rollouts
        self.board = board

    def run(self, pending: Sequence[tuple[Cell, Job]]) -> Iterable[tuple[Cell, JobOutput]]:
        """Run ``pending``; yields each finished job's cell and output (failures: none)."""
        if not pending:
            return
        args = [
            (job.spec, *self.pool.ship(self.datas[job.exp.name], job.train, job.test))
            for _, job in pending
        ]
        board, say = self.board, self.board.say

        def on_phase(position: int, phase: str) -> None:
            board.begin(pending[position][1].name, phase)

        for outcome in self.pool.run(fit_and_predict, args, on_phase=on_phase):
            cell, job = pending[outcome.position]
            place, phases = board.end(job.name)
            if outcome.error is not None:
                trace = f"{cell.stem}.failed.txt"
                self.store.write_text(trace, f"{job.name}\n{outcome.trace}")
                cell.error = str(outcome.error)
                where = f" while {phases[-1][0]}" if phases else ""
                say(
                    f"  {job.name}: FAILED{where} ({cell.error}); traceback in "
                    f"{self.store.path(trace)} [{place}]"
                )
                continue
            cell.outputs[job.fold] = outcome.value
            if job.fold >= 0 and not job.exp.curve:
                _save_fold(self.store, job, cell.key, outcome.value)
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
        row, pred = _merge(cell, self.datas[cell.exp.name].test)
        self.store.write_array(f"{cell.stem}.npy", pred)
        write_score(
            self.store, f"{cell.stem}.json", row, key=cell.key, produced_by=cell.produced_by
        )
        self.store.delete(f"{cell.stem}.failed.txt")
        cell.row, self.rollouts[(cell.exp.name, cell.label)] = row, pred
        return row


def _merge(cell: Cell, test: PushDataset) -> tuple[ResultRow, NDArray[np.float64]]:
    """The row of a cell whose jobs all finished: the metric over all its test pushes."""
    order = sorted(cell.outputs)
    indices = [i for k in order for i in next(j.test for j in cell.jobs if j.fold == k)]
    tested = test.subset(indices)
    predicted = np.concatenate([cell.outputs[k].predicted for k in order])
    unsupported = np.concatenate([cell.outputs[k].unsupported_steps for k in order])
    result = normalised_error(
        tested.stack("object_poses_true"),
        predicted,
        obj=tested.obj,
        finger_poses=tested.stack("finger_poses"),
        terrain=terrain_of(tested),
    )
    outputs = [cell.outputs[k] for k in order]
    tuned: Mapping[str, Any] | None = outputs[0].tuned_parameters
    if len(outputs) > 1 and tuned is not None:
        tuned = {f"fold {k}": cell.outputs[k].tuned_parameters for k in order}
    row = ResultRow.from_error(
        cell.exp.name,
        cell.label,
        result,
        seconds=sum(o.seconds for o in outputs),
        kept_still_fraction=kept_still_fraction(RolloutInfo(unsupported), predicted),
        n_train=outputs[0].n_train,
        warnings=[w for o in outputs for w in o.warnings],
        tuned_parameters=tuned,
    )
    # folds are consecutive, so the rollouts are in the order of the block's test set
    return row, predicted


# ---------------------------------------------------------------------------- figures
def _figures(
    rows: Sequence[ResultRow],
    blocks: Sequence[str],
    datas: Mapping[str, BlockData],
    rollouts: Mapping[tuple[str, str], NDArray[np.float64]],
    root: Path,
    pictures: bool,
) -> list[Path]:
    """Bars per block, the paper's figures and the picture strips; every file drawn.

    The paper's figures first (the report links them in this order), then per block run
    its bars and its picture strip.
    """
    from evaluation.figures import block_bars, write_figures

    drawn: list[Path] = []
    for name in blocks:
        exp = EXPERIMENTS[name]
        block_rows = [r for r in rows if r.experiment == name]
        if not block_rows or exp.curve:
            continue
        drawn.append(block_bars(block_rows, name, root / f"{name}.png"))
        if pictures:
            chosen = {
                label: rollouts[(name, label)]
                for label in PICTURE_MODELS
                if (name, label) in rollouts
            }
            if any(label != "Stationary" for label in chosen):
                from evaluation.pictures import picture_strip

                path = root / f"{name}_pictures.png"
                picture_strip(datas[name].test, chosen, path, title=exp.title)
                drawn.append(path)
    return [*write_figures(rows, root).values(), *drawn]
