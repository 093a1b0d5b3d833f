"""Result rows of the experiments and their files: one score JSON per row, the tables.

- :class:`ResultRow`: one experiment's score of one predictor (a row of the table);
- :func:`write_score` / :func:`read_score`: a row as a record of the results store
  (:mod:`evaluation.store`), with the key of what produced it (:mod:`evaluation.grid`);
- :func:`write_table`: ``table.csv`` (every number at full precision) and ``table.md``;
  :func:`read_table` reads ``table.csv`` back;
- :func:`mean_over_seeds`: one row per predictor from its rows over collection seeds.

Every conversion loops over the row's fields (:func:`dataclasses.fields`) or the
:data:`TABLE_COLUMNS`, so a new field is written and read everywhere at once. A row's
block must be one of :data:`evaluation.blocks.EXPERIMENTS` when a table is read.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from evaluation import blocks
from evaluation.store import Store
from forward_models.metrics import ErrorResult, standard_error

__all__ = [
    "TABLE_COLUMNS",
    "ResultRow",
    "mean_over_seeds",
    "read_score",
    "read_table",
    "write_rows",
    "write_score",
    "write_table",
]

TABLE_COLUMNS = (
    "experiment",
    "model",
    "norm",
    "norm_se",
    "avg_mm",
    "avg_se_mm",
    "penetration_fraction",
    "table_penetration_fraction",
    "finger_penetration_fraction",
    "finger_inside_fraction",
    "kept_still_fraction",
    "n_pushes",
    "n_train",
    "seconds",
)
"""The columns of ``table.csv``, in order (every :class:`ResultRow` field but the last two)."""


@dataclass(frozen=True)
class ResultRow:
    """One predictor's score on one experiment.

    Attributes:
        experiment: :data:`evaluation.blocks.EXPERIMENTS` block, e.g. ``"P1-box"``.
        model: the predictor's label in the table (a registered name, a variant label or
            ``"oracle"``).
        norm: normalised error E_av^norm, mean over the test pushes (dimensionless).
        norm_se: its standard error over the pushes.
        avg_mm: average error E_av, millimetres.
        avg_se_mm: its standard error, millimetres.
        penetration_fraction: fraction of the steps after first contact in which the
            ground or the finger penetrates the predicted object by over 3 mm.
        table_penetration_fraction: the same for the ground alone.
        finger_penetration_fraction: the same for the finger alone.
        finger_inside_fraction: fraction of those steps in which the finger is inside the
            predicted object at all (over the metric's 0.5 mm tolerance).
        kept_still_fraction: fraction of all predicted steps at which the predictor had no
            support and kept the object still
            (:attr:`forward_models.RolloutInfo.unsupported_steps`; NaN: not recorded).
        n_pushes: number of test pushes scored.
        n_train: number of training pushes the predictor was fitted on (per fold under
            cross-validation; ``-1``: not recorded, e.g. the oracle or an old file).
        seconds: wall-clock time of fitting and predicting (or simulating), seconds.
        warnings: the distinct warning texts raised meanwhile, sorted.
        tuned_parameters: a tuned engine's grid-searched surface parameters
            (``restitution``, ``friction``, ``finger_friction``), or one such mapping per
            training object if it ran modular; ``None`` for other predictors.
    """

    experiment: str
    model: str
    norm: float
    norm_se: float
    avg_mm: float
    avg_se_mm: float
    penetration_fraction: float
    table_penetration_fraction: float
    finger_penetration_fraction: float
    finger_inside_fraction: float
    kept_still_fraction: float
    n_pushes: int
    seconds: float
    n_train: int = -1
    warnings: tuple[str, ...] = ()
    tuned_parameters: Mapping[str, Any] | None = None

    @classmethod
    def from_error(
        cls,
        experiment: str,
        model: str,
        result: ErrorResult,
        *,
        seconds: float,
        kept_still_fraction: float = float("nan"),
        n_train: int = -1,
        warnings: Sequence[str] = (),
        tuned_parameters: Mapping[str, Any] | None = None,
    ) -> ResultRow:
        """The row of a metric result (its errors in metres, the row's in millimetres)."""
        return cls(
            experiment=experiment,
            model=model,
            norm=float(result.norm),
            norm_se=float(result.norm_se),
            avg_mm=float(1e3 * result.avg),
            avg_se_mm=float(1e3 * result.avg_se),
            penetration_fraction=float(result.penetration_fraction),
            table_penetration_fraction=float(result.table_penetration_fraction),
            finger_penetration_fraction=float(result.finger_penetration_fraction),
            finger_inside_fraction=float(result.finger_inside_fraction),
            kept_still_fraction=float(kept_still_fraction),
            n_pushes=int(result.n_pushes),
            seconds=float(seconds),
            n_train=int(n_train),
            warnings=tuple(sorted(set(warnings))),
            tuned_parameters=tuned_parameters,
        )

    def to_json(self) -> dict[str, Any]:
        """The row as a JSON-ready dict (field name -> value)."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data["warnings"] = list(self.warnings)
        if self.tuned_parameters is not None:
            data["tuned_parameters"] = json.loads(json.dumps(self.tuned_parameters))
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> ResultRow:
        """The row of :meth:`to_json`'s dict.

        Raises:
            ValueError: if a field is missing or has a value of the wrong kind.
        """
        missing = [f.name for f in fields(cls) if f.name not in data]
        if missing:
            raise ValueError(f"missing fields {missing}")
        try:
            tuned = data["tuned_parameters"]
            if tuned is not None and not isinstance(tuned, Mapping):
                raise TypeError("tuned_parameters is not a mapping")
            warnings = data["warnings"]
            if not isinstance(warnings, list) or not all(isinstance(w, str) for w in warnings):
                raise TypeError("warnings is not a list of texts")
            scalars = {name: kind(data[name]) for name, kind in _SCALARS.items()}
            return cls(**scalars, warnings=tuple(warnings), tuned_parameters=tuned)
        except (TypeError, ValueError) as err:
            raise ValueError(f"invalid field value: {err}") from err


_KINDS: dict[str, type] = {"str": str, "float": float, "int": int}
_SCALARS: dict[str, type] = {
    f.name: _KINDS[str(f.type)]
    for f in fields(ResultRow)
    if f.name not in ("warnings", "tuned_parameters")
}
"""Each plain field of :class:`ResultRow` and its type (every field of a table column);
a new field of another type fails here, at import, until it is given a reader."""


def write_score(
    store: Store,
    name: str,
    row: ResultRow,
    *,
    key: str,
    produced_by: Mapping[str, Any],
    jobs: Sequence[Mapping[str, Any]] = (),
) -> None:
    """Write ``row`` as the record ``name`` of ``store``, with the ``key`` of ``produced_by``.

    Args:
        store: the results store.
        name: the record's name (``"<block>__<label>__<key>.json"``).
        row: the result.
        key: short hash of ``produced_by`` (:func:`evaluation.store.result_key`), checked
            by whoever reads the file back.
        produced_by: what produced the row (JSON-ready), kept for the reader.
        jobs: each of its jobs' costs (fold, seconds, peak memory), kept for the reader.
    """
    record = {**row.to_json(), "produced_by": produced_by, "jobs": list(jobs)}
    store.write_json(name, record, key=key)


def read_score(store: Store, name: str, *, key: str) -> ResultRow | None:
    """The row of a :func:`write_score` record (``None``: absent, or of another key).

    Raises:
        ValueError: if the file is not valid JSON or a field is missing or of the wrong
            kind, naming the file and the remedy.
    """
    data = store.read_json(name, key=key, what="score file")
    if data is None:
        return None
    try:
        return ResultRow.from_json(data)
    except ValueError as err:
        raise ValueError(
            f"score file {str(store.path(name))!r} is unreadable ({err}); delete it to recompute it"
        ) from err


def write_table(
    rows: Sequence[ResultRow],
    out: str | Path,
    *,
    failed: Mapping[tuple[str, str], str] | None = None,
) -> None:
    """Write ``out/table.csv`` (the :data:`TABLE_COLUMNS`) and ``out/table.md``.

    ``failed`` maps ``(experiment, model)`` of the jobs that raised to their error; the
    markdown table lists them below the rows (their cells are missing, not zero).
    """
    out = Path(out)
    write_rows(rows, out / "table.csv")
    lines = [
        "| experiment | predictor | E_av^norm | E_av (mm) | penetration > 3 mm | finger inside "
        "| kept still |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        still = (
            "-"
            if r.kept_still_fraction != r.kept_still_fraction
            else f"{100 * r.kept_still_fraction:.1f}%"
        )
        lines.append(
            f"| {r.experiment} | {r.model} | {r.norm:.3f} ± {r.norm_se:.3f} | "
            f"{r.avg_mm:.1f} ± {r.avg_se_mm:.1f} | {100 * r.penetration_fraction:.1f}% | "
            f"{100 * r.finger_inside_fraction:.1f}% | {still} |"
        )
    if failed:
        lines += ["", "Failed (no row; rerun to retry):", ""]
        lines += [f"- {exp} {model}: {error}" for (exp, model), error in failed.items()]
    (out / "table.md").write_text("\n".join(lines) + "\n")


def write_rows(rows: Sequence[ResultRow], path: str | Path) -> None:
    """Write ``rows`` to the CSV file ``path`` (the :data:`TABLE_COLUMNS`, full precision)."""
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(TABLE_COLUMNS)
        writer.writerows([getattr(r, c) for c in TABLE_COLUMNS] for r in rows)


def _cell(kind: type, text: str) -> str | float | int:
    """A ``table.csv`` cell as a field of ``kind``; an empty number cell is NaN."""
    if kind is float:
        return float(text or "nan")  # empty: not recorded
    return kind(text)


def read_table(path: str | Path) -> list[ResultRow]:
    """The rows of a ``table.csv`` (:func:`write_table`).

    Warnings and tuned parameters are not in the file: they read as none.

    Raises:
        ValueError: naming the file, if a column of :data:`TABLE_COLUMNS` is missing, a
            cell is not a number where one is due, or a row's block is not one of
            :data:`evaluation.blocks.EXPERIMENTS` (naming the valid ones).
    """
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        lines = list(reader)
        columns = set(reader.fieldnames or [])
    missing = [c for c in TABLE_COLUMNS if c not in columns]
    if missing:
        raise ValueError(f"table {str(path)!r} lacks the columns {missing}")
    out = []
    for number, line in enumerate(lines, start=2):  # line 1 is the header
        where = f"table {str(path)!r}, line {number}"
        try:
            blocks.block(line["experiment"])
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None
        values = {}
        for column in TABLE_COLUMNS:
            try:
                values[column] = _cell(_SCALARS[column], line[column])
            except ValueError as err:
                raise ValueError(f"{where}, column {column!r}: {err}") from None
        out.append(ResultRow(**values))  # type: ignore[arg-type]
    return out


_SE_OF = {"norm_se": "norm", "avg_se_mm": "avg_mm"}
"""A standard error's field -> the field it is the standard error of."""
_SUMS = ("n_pushes", "seconds")
"""Fields summed over the seeds; every other number but ``n_train`` is averaged."""


def mean_over_seeds(by_model: Mapping[str, Mapping[int, ResultRow]]) -> list[ResultRow]:
    """One row per predictor from its rows over collection seeds (:mod:`evaluation.seeds`).

    The error is the mean over seeds and its standard error the seeds' spread
    (``std(ddof=1) / sqrt(n)``; one seed: that row's own); the fractions are means, the
    pushes and seconds sums, the warnings the union; ``n_train`` the seeds' common one
    (``-1`` if they differ); the block is the first seed's; no tuned parameters.

    Args:
        by_model: model label -> seed -> that seed's row (a model without rows is
            left out).

    Returns:
        The rows, in the order of ``by_model``.
    """
    means = [
        name for name, kind in _SCALARS.items() if kind is float and name not in (*_SE_OF, *_SUMS)
    ]
    out = []
    for model, by_seed in by_model.items():
        seeds = list(by_seed.values())
        if not seeds:
            continue
        n_train = {r.n_train for r in seeds}
        changes: dict[str, Any] = {
            "model": model,
            **{name: float(np.mean([getattr(r, name) for r in seeds])) for name in means},
            **{se: _seed_se(seeds, name, se) for se, name in _SE_OF.items()},
            **{name: sum(getattr(r, name) for r in seeds) for name in _SUMS},
            "n_train": n_train.pop() if len(n_train) == 1 else -1,
            "warnings": tuple(sorted({w for r in seeds for w in r.warnings})),
            "tuned_parameters": None,
        }
        out.append(replace(seeds[0], **changes))
    return out


def _seed_se(seeds: Sequence[ResultRow], name: str, own: str) -> float:
    """Standard error of field ``name`` over ``seeds``; one seed: its field ``own``."""
    if len(seeds) == 1:
        return float(getattr(seeds[0], own))
    return standard_error([getattr(r, name) for r in seeds])
