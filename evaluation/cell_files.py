"""The runner's files in its results store: what a cell, a fold and a block leave behind.

Every file is small, so that a results folder can be kept under version control and a
study continued on another machine from it (:mod:`evaluation.store` makes each write
atomic and names an unreadable file):

- ``<block>__<label>__<key>.json``: a finished cell, its :class:`ResultRow`, what produced
  it and each job's seconds and peak memory; ``.pictured.npy`` beside it: the predicted
  poses of the block's pictured test pushes (:data:`PICTURED_PUSHES`), for the predictors
  the pictures show (:data:`evaluation.presets.PICTURE_MODELS`);
- ``folds/<stem>.fold<k>.json``: a finished fold of a cell not yet finished (its scores,
  :class:`evaluation.scores.PushScores`), removed when the cell is;
- ``selection/<stem>.json``: the hyperparameters a cell's fold 0 chose, for the jobs that
  reuse them;
- ``pictured/<block>__<key>.h5``: the pictured test pushes themselves (HDF5, the dataset
  schema), so that pictures are drawn again without the block's datasets;
- ``<stem>.failed.json``: the job, the error and the traceback of a cell that failed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from evaluation.blocks import Experiment
from evaluation.grid import Cell, Job, cell_key, object_digests
from evaluation.jobs import JobOutput
from evaluation.presets import PICTURE_MODELS, Preset
from evaluation.results import ResultRow, write_score
from evaluation.scores import PushScores
from evaluation.store import Store, result_key
from push_envs.data import PushDataset
from push_envs.files import atomic_write

__all__ = [
    "PICTURED_PUSHES",
    "JobFigures",
    "StoredCell",
    "failed_cells",
    "finished_folds",
    "kept_positions",
    "load_fold",
    "load_selection",
    "merged_pictured",
    "pictured_here",
    "read_pictured_pushes",
    "save_cell",
    "save_failure",
    "save_fold",
    "save_selection",
    "stored_cell",
    "stored_rows",
    "write_pictured_pushes",
]

PICTURED_PUSHES = (0, 1)
"""The test pushes of a block drawn in its picture strip (indices into its test set)."""


@dataclass(frozen=True)
class JobFigures:
    """What a job cost: its fold (``-1``: none), seconds, peak memory (MB), UTC day it ended."""

    fold: int
    seconds: float
    peak_mb: float
    finished: str = ""


@dataclass(frozen=True)
class StoredCell:
    """A finished cell read back: its row, its jobs' costs and its pictured rollouts."""

    row: ResultRow
    jobs: tuple[JobFigures, ...]
    pictured: NDArray[np.float64] | None  # (P, T+1, 7); None: not a pictured predictor


def pictured_here(cell: Cell) -> bool:
    """Whether ``cell``'s rollouts of the pictured pushes are kept."""
    return _pictured(cell.exp, cell.label)


def _pictured(exp: Experiment, label: str) -> bool:
    return label in PICTURE_MODELS and not exp.curve


def kept_positions(cell: Cell, job: Job) -> tuple[int, ...]:
    """Positions in ``job``'s test pushes of the block's pictured pushes (if pictured)."""
    if not pictured_here(cell):
        return ()
    return tuple(p for p, index in enumerate(job.test) if index in PICTURED_PUSHES)


# ------------------------------------------------------------------------------ folds
def _fold_name(job: Job) -> str:
    return f"folds/{job.stem}.fold{job.fold}"


def save_fold(store: Store, job: Job, key: str, out: JobOutput) -> None:
    """One fold's output, its pictured rollouts first and the record last (it means done)."""
    if len(out.pictured):
        store.write_array(f"{_fold_name(job)}.pictured.npy", out.pictured)
    record = {
        "fold": job.fold,
        "scores": out.scores.to_json(),
        "n_pictured": len(out.pictured),
        "seconds": out.seconds,
        "peak_mb": _json_float(out.peak_mb),
        "finished": out.finished,
        "warnings": list(out.warnings),
        "tuned_parameters": out.tuned_parameters,
        "n_train": out.n_train,
    }
    store.write_json(f"{_fold_name(job)}.json", record, key=key)


def load_fold(store: Store, job: Job, key: str) -> JobOutput | None:
    """A finished fold's output (``None``: not there, or of other settings).

    Raises:
        ValueError: naming the file, if it is unreadable.
    """
    what, name = "fold file", f"{_fold_name(job)}.json"
    meta = store.read_json(name, key=key, what=what)
    if meta is None or meta.get("fold") != job.fold:
        return None
    try:
        scores = PushScores.from_json(meta["scores"])
        n_pictured = int(meta["n_pictured"])
        pictured = (
            store.read_array(f"{_fold_name(job)}.pictured.npy", what=what)
            if n_pictured
            else np.zeros((0, 0, 7))
        )
        if pictured is None:  # the record is written last: this one was edited
            raise ValueError("its pictured rollouts are missing")
        return JobOutput(
            scores=scores,
            pictured=pictured,
            seconds=float(meta["seconds"]),
            warnings=tuple(meta["warnings"]),
            tuned_parameters=meta["tuned_parameters"],
            n_train=int(meta["n_train"]),
            peak_mb=_read_float(meta.get("peak_mb")),
            finished=str(meta.get("finished", "")),
        )
    except (KeyError, TypeError, ValueError) as err:
        path = str(store.path(name))
        raise ValueError(
            f"{what} {path!r} is unreadable ({err}); delete it to recompute it"
        ) from None


def _delete_folds(store: Store, cell: Cell) -> None:
    for job in cell.jobs:
        if job.fold >= 0:
            store.delete(f"{_fold_name(job)}.json")
            store.delete(f"{_fold_name(job)}.pictured.npy")


# ------------------------------------------------------------------------------ cells
def save_cell(store: Store, cell: Cell, row: ResultRow, pictured: NDArray[np.float64]) -> None:
    """A finished cell: its pictured rollouts, then its row (last: it means done).

    Its fold files and any failure record go: the row holds what they held.
    """
    if pictured_here(cell):
        store.write_array(f"{cell.stem}.pictured.npy", pictured)
    jobs = [
        asdict(JobFigures(fold, out.seconds, _json_float(out.peak_mb), out.finished))  # type: ignore[arg-type]
        for fold, out in sorted(cell.outputs.items())
    ]
    write_score(
        store, f"{cell.stem}.json", row, key=cell.key, produced_by=cell.produced_by, jobs=jobs
    )
    _delete_folds(store, cell)
    store.delete(f"{cell.stem}.failed.json")


def stored_cell(
    store: Store, exp: Experiment, label: str, stem: str, key: str
) -> StoredCell | None:
    """The finished cell ``stem`` of these settings, or ``None`` (not there, or other settings).

    Raises:
        ValueError: naming the file, if it is unreadable.
    """
    name = f"{stem}.json"
    record = store.read_json(name, key=key, what="score file")
    if record is None:
        return None
    try:
        row = ResultRow.from_json(record)
        jobs = tuple(
            JobFigures(
                int(j["fold"]), float(j["seconds"]), _read_float(j["peak_mb"]), str(j["finished"])
            )
            for j in record.get("jobs", [])
        )
    except (KeyError, TypeError, ValueError) as err:
        path = str(store.path(name))
        raise ValueError(
            f"score file {path!r} is unreadable ({err}); delete it to recompute it"
        ) from None
    pictured = None
    if _pictured(exp, label):
        pictured = store.read_array(f"{stem}.pictured.npy", what="rollout file")
        if pictured is None:
            return None  # written first: a row without it is of an older layout
    return StoredCell(row, jobs, pictured)


def stored_rows(
    exp: Experiment, preset: Preset, seed: int, store: Store
) -> list[tuple[str, StoredCell]]:
    """``(stem, cell)`` of the finished cells of ``exp`` under these settings on disk.

    In the preset's order of predictors; a convergence block's by training size.
    """
    out = []
    for label in preset.models_of(exp):
        if exp.curve:
            sizes = sorted(  # (other settings' files of a size too: one cell each)
                {
                    int(name.split("__")[2][1:])
                    for name in store.names(f"{exp.name}__{label}__n*__*.json")
                    if not name.endswith(".failed.json")
                }
            )
            for n in sizes:
                key, _ = cell_key(exp, preset, seed, label, n_train=n)
                stem = f"{exp.name}__{label}__n{n}__{key}"
                found = stored_cell(store, exp, label, stem, key)
                out += [] if found is None else [(stem, found)]
            continue
        key, _ = cell_key(exp, preset, seed, label)
        stem = f"{exp.name}__{label}__{key}"
        found = stored_cell(store, exp, label, stem, key)
        out += [] if found is None else [(stem, found)]
    return out


def finished_folds(
    exp: Experiment, preset: Preset, seed: int, store: Store
) -> list[tuple[str, JobFigures]]:
    """``(label, job)`` of the finished folds of ``exp``'s unfinished cells (these settings)."""
    out = []
    for label in preset.models_of(exp) if not exp.curve else ():
        key, _ = cell_key(exp, preset, seed, label)
        for name in store.names(f"folds/{exp.name}__{label}__{key}.fold*.json"):
            meta = store.read_json(name, key=key, what="fold file")
            if meta is not None:
                figures = JobFigures(
                    int(meta["fold"]),
                    float(meta["seconds"]),
                    _read_float(meta.get("peak_mb")),
                    str(meta.get("finished", "")),
                )
                out.append((label, figures))
    return out


def save_failure(store: Store, cell: Cell, job_name: str, error: str, trace: str) -> None:
    """The record of a cell whose job failed (a rerun retries it)."""
    record = {"experiment": cell.exp.name, "model": cell.label, "job": job_name, "error": error}
    store.write_json(f"{cell.stem}.failed.json", {**record, "traceback": trace}, key=cell.key)


def failed_cells(exp: Experiment, preset: Preset, seed: int, store: Store) -> dict[str, str]:
    """``{label: error}`` of the cells of ``exp`` (these settings) recorded as failed."""
    if exp.curve:
        return {}
    out = {}
    for label in preset.models_of(exp):
        key, _ = cell_key(exp, preset, seed, label)
        stem = f"{exp.name}__{label}__{key}"
        record = store.read_json(f"{stem}.failed.json", key=key, what="failure record")
        if record is not None:
            out[label] = str(record["error"])
    return out


# -------------------------------------------------------------------------- selection
def save_selection(store: Store, cell: Cell, selected: Mapping[str, Any]) -> None:
    """What ``cell``'s first job chose, for the jobs that reuse it (and a resumed run)."""
    store.write_json(f"selection/{cell.stem}.json", {"selected": selected}, key=cell.key)


def load_selection(store: Store, cell: Cell) -> dict[str, Any] | None:
    """A stored choice of ``cell``'s first job (``None``: not made yet under its key)."""
    data = store.read_json(f"selection/{cell.stem}.json", key=cell.key, what="selection file")
    if data is None:
        return None
    # JSON has lists where the parameters had tuples (one-point grids)
    return {k: tuple(v) if isinstance(v, list) else v for k, v in data["selected"].items()}


# --------------------------------------------------------------------- pictured pushes
def _pictured_name(exp: Experiment, preset: Preset, seed: int) -> str:
    n_train, n_test = preset.size(exp)
    key, _ = result_key(
        {
            "experiment": {k: v for k, v in asdict(exp).items() if k != "subtitle"},
            "n_train": n_train,
            "n_test": n_test,
            "folds": preset.folds_of(exp),
            "seed": seed,
            "objects": object_digests(exp),
        }
    )
    return f"pictured/{exp.name}__{key}.h5"


def write_pictured_pushes(
    store: Store, exp: Experiment, preset: Preset, seed: int, test: PushDataset
) -> None:
    """Keep the block's pictured test pushes (once; they follow from the settings)."""
    path = store.path(_pictured_name(exp, preset, seed))
    if path.exists() or exp.curve:
        return
    pushes = test.subset([k for k in PICTURED_PUSHES if k < len(test)])
    with atomic_write(path, suffix=".h5") as tmp:
        pushes.save(str(tmp))


def read_pictured_pushes(
    store: Store, exp: Experiment, preset: Preset, seed: int
) -> PushDataset | None:
    """The block's pictured test pushes, or ``None`` if they were not kept.

    Raises:
        ValueError: naming the file, if it is unreadable.
    """
    path = store.path(_pictured_name(exp, preset, seed))
    if not path.exists():
        return None
    try:
        return PushDataset.load(str(path))
    except (OSError, ValueError, KeyError) as err:
        raise ValueError(
            f"pictured pushes {str(path)!r} are unreadable ({err}); delete them and rerun "
            "the block's run to keep them again"
        ) from None


def _json_float(value: float) -> float | None:
    return None if value != value else float(value)


def _read_float(value: Any) -> float:
    return float("nan") if value is None else float(value)


def merged_pictured(cell: Cell) -> NDArray[np.float64]:
    """The pictured rollouts of a cell's jobs, in the order of its test set."""
    parts = [
        cell.outputs[k].pictured for k in sorted(cell.outputs) if len(cell.outputs[k].pictured)
    ]
    return np.concatenate(parts) if parts else np.zeros((0, 0, 7))
