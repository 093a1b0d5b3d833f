"""The job grid: one table cell per block and predictor, one job per fold of a cell.

A :class:`Cell` is one row of the table (a block x a predictor label; a convergence
block has one cell per training size); its :class:`Job` s fit and predict one fold each
(one job without folds). Each cell carries the :func:`cell_key` of everything that
produces it (the block's definition, its sizes and folds, the seed, the predictor's
registered name and resolved hyperparameters, how it selects them), under which the
runner stores its results (:mod:`evaluation.store`): a rerun skips what is done, and a run
that differs in any of these computes its own.

Model selection, as the paper did it (``Preset.reuse_selection``): fold 0 of each P1 block
chooses each predictor's hyperparameters on held-out pushes of its training set; its other
folds, and every block that names it (``Experiment.select_from``), fit with that choice
fixed (:func:`selection_of` says which, as part of the key).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from evaluation.blocks import ENGINE, EXPERIMENTS, Experiment
from evaluation.data import BlockData
from evaluation.jobs import JobOutput, JobSpec, build, selects_hyperparameters
from evaluation.presets import (
    NO_RESULT_SETTINGS,
    Preset,
    fold_indices,
    job_params,
    model_settings,
)
from evaluation.results import ResultRow
from evaluation.store import result_key
from forward_models.base import BaseForwardModel
from forward_models.metrics import DEFAULT_RANGE_MEASURE

__all__ = [
    "Cell",
    "Job",
    "build_predictor",
    "cell_key",
    "cells_of",
    "chooser_of",
    "choosers",
    "engine_choice",
    "selection_of",
    "shares_engine_search",
]


@dataclass(frozen=True)
class Job:
    """One job of the grid and where its output goes."""

    exp: Experiment
    label: str
    fold: int  # -1: the whole test set at once (no folds)
    n_train: int | None  # a convergence point's training size
    stem: str  # file stem of the row
    spec: JobSpec
    train: tuple[int, ...]  # indices into the block's training pool
    test: tuple[int, ...]  # indices into the block's test set

    @property
    def name(self) -> str:
        """How the logs name the job: ``"P1-box KDEF-GAq fold 2"``."""
        where = f" fold {self.fold}" if self.fold >= 0 else ""
        size = f" n={self.n_train}" if self.n_train is not None else ""
        return f"{self.exp.name} {self.label}{where}{size}"


@dataclass
class Cell:
    """One table cell (block x predictor): its jobs and their outputs so far."""

    exp: Experiment
    label: str
    key: str
    produced_by: dict[str, Any]
    stem: str
    n_train: int | None = None
    jobs: list[Job] = field(default_factory=list)
    outputs: dict[int, JobOutput] = field(default_factory=dict)
    row: ResultRow | None = None
    error: str | None = None


def build_predictor(
    label: str,
    preset: Preset,
    workers: int,
    n_objects: int = 1,
    exp: Experiment | None = None,
) -> BaseForwardModel:
    """The unfitted predictor ``label`` of ``preset`` on ``exp``, for ``n_objects`` objects.

    ``exp=None``: the preset's own settings, as on a block without folds.
    """
    registered, params = job_params(label, preset, exp, workers)
    return build(JobSpec(label, registered, params), n_objects)[0]


def cell_key(
    exp: Experiment, preset: Preset, seed: int, label: str, n_train: int | None = None
) -> tuple[str, dict[str, Any]]:
    """Short hash of what produces ``label``'s result on ``exp``, and that (JSON-ready).

    The predictor enters with every hyperparameter it resolves to (its defaults too), so
    a changed default recomputes; :data:`~evaluation.presets.NO_RESULT_SETTINGS` (``workers``,
    ``n_scenes``) are left out: they change no result.
    ``n_train`` is a convergence point's training size.
    """
    import forward_models

    registered, params = job_params(label, preset, exp, workers=1)
    resolved = forward_models.registry.resolved_params(registered, **params)
    for setting in NO_RESULT_SETTINGS:  # how the work is spread, not what it computes
        resolved.pop(setting, None)
    n, m = preset.size(exp)
    produced_by: dict[str, Any] = {
        "experiment": {k: v for k, v in asdict(exp).items() if k != "subtitle"},
        "n_train": n,
        "n_test": m,
        "folds": preset.folds_of(exp),
        "seed": seed,
        "predictor": {"name": registered, "params": resolved},
        # a library object whose description changed (its friction, its mass) recomputes
        "objects": object_digests(exp),
        # the range the errors are divided by (scores and every selection inside fit)
        "metric": {"range_measure": DEFAULT_RANGE_MEASURE},
    }
    if n_train is not None:
        produced_by["curve_n_train"] = n_train
    produced_by["selection"] = selection_of(exp, preset, seed, label)
    return result_key(produced_by)


def object_digests(exp: Experiment) -> dict[str, str]:
    """``{object name: ObjectSpec.digest()}`` of every object ``exp`` pushes."""
    import gymnasium as gym

    from push_envs import objects
    from push_envs.data.collect import resolve_env_id

    envs = (exp.train_env,) if isinstance(exp.train_env, str) else exp.train_env
    names = {gym.spec(resolve_env_id(e)).kwargs["object_name"] for e in (*envs, exp.test_env)}
    return {name: objects.get(name).digest() for name in sorted(names)}


def selection_of(exp: Experiment, preset: Preset, seed: int, label: str) -> Any:
    """How ``label`` chooses its hyperparameters on ``exp`` (part of its key).

    ``None``: it chooses nothing; ``"own"``: every job on its own training pushes;
    ``"fold 0"``: fold 0 chooses and the other folds reuse the choice; ``{"from": block,
    "key": ...}``: the choice of that P1 block's cell (its fold 0) is reused;
    ``{"engine_from": key}``: a predictor built on the tuned engine takes the engine's
    grid search from the block's engine cell (:func:`shares_engine_search`).
    """
    registered, params = model_settings(label, preset)
    if not selects_hyperparameters(registered, params):
        return None
    if shares_engine_search(exp, preset, label):
        return {"engine_from": cell_key(exp, preset, seed, ENGINE)[0]}
    if not preset.reuse_selection:
        return "own"
    if exp.select_from is not None:
        source = EXPERIMENTS[exp.select_from]
        if label in preset.models_of(source):
            return {"from": source.name, "key": cell_key(source, preset, seed, label)[0]}
        return "own"
    return "fold 0" if preset.folds_of(exp) > 1 else "own"


_ENGINE_SEARCH = (
    "restitution_grid",
    "friction_grid",
    "finger_friction_grid",
    "max_tuning_pushes",
    "solver_iterations",
    "random_state",
)
"""What decides the tuned engine's grid search (its tuning pushes and its grids)."""


def shares_engine_search(exp: Experiment, preset: Preset, label: str) -> bool:
    """Whether ``label`` is built on the tuned engine and can reuse the engine cell's search.

    True for a subclass of :class:`~forward_models.TunedPyBullet` other than the engine
    itself (``Hybrid-GA``) on a block that runs the engine with the same grid search
    (:data:`_ENGINE_SEARCH`), but for the convergence block (one engine cell per
    training size): the same search on the same pushes finds the same values,
    so it is run once, and the predictor is fitted with the engine's choice as one-point
    grids (its own choices, the residual's, it still makes).
    """
    import forward_models

    registered, params = model_settings(label, preset)
    cls = forward_models.registry.spec(registered).cls
    if registered == ENGINE or not issubclass(cls, forward_models.TunedPyBullet):
        return False
    if ENGINE not in preset.models_of(exp) or exp.curve:  # a curve: a search per size
        return False
    mine = forward_models.registry.resolved_params(registered, **params)
    engine_name, engine_params = model_settings(ENGINE, preset)
    engine = forward_models.registry.resolved_params(engine_name, **engine_params)
    return all(mine.get(k) == engine.get(k) for k in _ENGINE_SEARCH)


def chooser_of(cell: Cell, cells: Mapping[tuple[str, str], Cell]) -> Cell | None:
    """The cell whose first job makes ``cell``'s choice of hyperparameters (``None``: its own).

    Args:
        cell: a cell of the run.
        cells: ``{(block, label): cell}`` of the run and of the blocks whose choices
            it reuses.
    """
    how = cell.produced_by["selection"]
    if how == "fold 0":
        return cell
    if isinstance(how, dict) and "from" in how:
        return cells[(how["from"], cell.label)]
    if isinstance(how, dict) and "engine_from" in how:
        engine = cells[(cell.exp.name, ENGINE)]
        return chooser_of(engine, cells) or engine
    return None


def choosers(
    pending: Sequence[Cell], cells: Sequence[Cell], cells_for: Callable[[str], list[Cell]]
) -> dict[int, Cell]:
    """``{id(cell): chooser}`` for the ``pending`` cells whose choice another cell's job makes.

    Args:
        pending: the cells with jobs to run.
        cells: every cell of the run.
        cells_for: the cells of a block not run whose choice is reused (its fold 0).
    """
    by_name = {(c.exp.name, c.label): c for c in cells if not c.exp.curve}
    sources: dict[int, Cell] = {}
    for cell in {id(c): c for c in pending}.values():
        how = cell.produced_by["selection"]
        engine_from = isinstance(how, dict) and "engine_from" in how
        owner = by_name[(cell.exp.name, ENGINE)] if engine_from else cell
        how = owner.produced_by["selection"]
        if isinstance(how, dict) and (how["from"], owner.label) not in by_name:
            by_name.update({(c.exp.name, c.label): c for c in cells_for(how["from"])})
        chooser = chooser_of(cell, by_name)
        if chooser is not None:
            sources[id(cell)] = chooser
    return sources


def engine_choice(cell: Cell) -> dict[str, Any] | None:
    """The one-point grids of a finished single-job engine cell's search (from its row).

    What a predictor that shares the engine's search is fitted with when the engine's
    row is stored but was not a chooser (a run before the predictor was added).
    """
    tuned = cell.row.tuned_parameters if cell.row is not None and cell.label == ENGINE else None
    if not tuned or "friction" not in tuned:  # folds: a "fold k" mapping, with its own file
        return None
    import forward_models

    return dict(forward_models.TunedPyBullet.grids_fixing(dict(tuned)))


def cells_of(
    exp: Experiment, preset: Preset, seed: int, workers: int, data: BlockData
) -> list[Cell]:
    """The cells of ``exp`` with the jobs each needs."""
    folds = preset.folds_of(exp)
    cells = []
    for label in preset.models_of(exp):
        registered, params = job_params(label, preset, exp, workers)
        spec = JobSpec(label, registered, params)
        if exp.curve:
            train, test = fold_indices(preset, exp, 0) if folds > 1 else _no_folds(data)
            for n in sorted({*(s for s in preset.curve if s < len(train)), len(train)}):
                key, produced_by = cell_key(exp, preset, seed, label, n_train=n)
                cell = Cell(exp, label, key, produced_by, f"{exp.name}__{label}__n{n}__{key}", n)
                cell.jobs.append(
                    Job(exp, label, 0, n, cell.stem, spec, tuple(train[:n]), tuple(test))
                )
                cells.append(cell)
            continue
        key, produced_by = cell_key(exp, preset, seed, label)
        cell = Cell(exp, label, key, produced_by, f"{exp.name}__{label}__{key}")
        if folds == 1:
            train, test = _no_folds(data)
            cell.jobs.append(Job(exp, label, -1, None, cell.stem, spec, tuple(train), tuple(test)))
        else:
            for k in range(folds):
                train, test = fold_indices(preset, exp, k)
                cell.jobs.append(
                    Job(exp, label, k, None, cell.stem, spec, tuple(train), tuple(test))
                )
        cells.append(cell)
    return cells


def _no_folds(data: BlockData) -> tuple[list[int], list[int]]:
    return list(range(len(data.train))), list(range(len(data.test)))
