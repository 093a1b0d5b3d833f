"""Result rows, their files and their mean over seeds (evaluation.results)."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from evaluation.results import (
    TABLE_COLUMNS,
    ResultRow,
    mean_over_seeds,
    read_score,
    read_table,
    write_score,
    write_table,
)
from evaluation.store import Store

ROW = ResultRow(
    experiment="P1-box",
    model="KDEF-GAq-mean",
    norm=0.28998987004280197,
    norm_se=0.0648410550605759,
    avg_mm=28.784927571675418,
    avg_se_mm=8.573292278204057,
    penetration_fraction=0.3290836653386454,
    table_penetration_fraction=0.0900398406374502,
    finger_penetration_fraction=0.25816733067729086,
    finger_inside_fraction=0.4,
    kept_still_fraction=0.02,
    n_pushes=10,
    seconds=0.511273325000019,
    warnings=("KDEF-GAq-mean: 3 predicted step(s) ...",),
)
ENGINE = dataclasses.replace(
    ROW,
    model="PyBullet",
    warnings=(),
    tuned_parameters={"box": {"restitution": 0.125, "friction": 0.25, "finger_friction": 0.5}},
)


def test_a_row_is_frozen_and_converts_metres_to_millimetres():
    with pytest.raises(dataclasses.FrozenInstanceError):
        ROW.norm = 0.0  # type: ignore[misc]
    result = SimpleNamespace(
        norm=np.float64(0.5),
        norm_se=np.float64(0.01),
        avg=np.float64(0.0125),
        avg_se=0.002,
        penetration_fraction=0.25,
        table_penetration_fraction=0.0,
        finger_penetration_fraction=0.25,
        finger_inside_fraction=0.5,
        n_pushes=np.int64(4),
    )
    row = ResultRow.from_error("P2", "LWPR-G", result, seconds=1.5, warnings=["b", "a", "b"])  # type: ignore[arg-type]
    assert row.avg_mm == 12.5 and row.avg_se_mm == 2.0 and row.n_pushes == 4
    assert type(row.norm) is float and type(row.n_pushes) is int
    assert row.warnings == ("a", "b") and row.tuned_parameters is None


@pytest.mark.parametrize("row", [ROW, ENGINE])
def test_a_score_file_reads_back_the_row_under_its_key(tmp_path, row):
    store = Store(tmp_path)
    write_score(store, "P1-box__x__abc.json", row, key="abc", produced_by={"seed": 0})
    assert read_score(store, "P1-box__x__abc.json", key="abc") == row
    assert read_score(store, "P1-box__x__abc.json", key="other") is None  # other settings
    assert read_score(store, "absent.json", key="abc") is None
    data = json.loads((tmp_path / "P1-box__x__abc.json").read_text())
    assert data["produced_by"] == {"seed": 0}
    assert set(data) == {f.name for f in dataclasses.fields(ResultRow)} | {
        "key",
        "produced_by",
        "jobs",
    }


def test_a_kept_still_fraction_not_recorded_reads_as_a_dash(tmp_path):
    write_table([dataclasses.replace(ROW, kept_still_fraction=math.nan)], tmp_path)
    assert "| - |" in (tmp_path / "table.md").read_text()


@pytest.mark.parametrize(
    "text",
    [
        "{not json",
        "[1, 2]",
        json.dumps({k: v for k, v in ROW.to_json().items() if k != "norm"} | {"key": "abc"}),
        # every field is required, also those added last
        *(
            json.dumps({k: v for k, v in ROW.to_json().items() if k != name} | {"key": "abc"})
            for name in ("kept_still_fraction", "n_train", "tuned_parameters")
        ),
        json.dumps(ROW.to_json() | {"norm": "high", "key": "abc"}),
        json.dumps(ROW.to_json() | {"warnings": "none", "key": "abc"}),
    ],
)
def test_an_unreadable_score_file_is_named_with_the_remedy(tmp_path, text):
    path = tmp_path / "P1-box__Stationary__abc.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"P1-box__Stationary__abc\.json.*delete it to recompute"):
        read_score(Store(tmp_path), path.name, key="abc")


def test_the_tables_keep_their_format(tmp_path):
    write_table([ROW, ENGINE], tmp_path)
    # table.csv as csv.DictWriter writes the rows' dicts: every float at full precision
    expected = io.StringIO(newline="")
    writer = csv.DictWriter(expected, fieldnames=list(TABLE_COLUMNS), extrasaction="ignore")
    writer.writeheader()
    writer.writerows(r.to_json() for r in (ROW, ENGINE))
    with open(tmp_path / "table.csv", newline="") as fh:
        assert fh.read() == expected.getvalue()
    assert (tmp_path / "table.md").read_text().splitlines() == [
        "| experiment | predictor | E_av^norm | E_av (mm) | penetration > 3 mm | finger inside "
        "| kept still |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        "| P1-box | KDEF-GAq-mean | 0.290 ± 0.065 | 28.8 ± 8.6 | 32.9% | 40.0% | 2.0% |",
        "| P1-box | PyBullet | 0.290 ± 0.065 | 28.8 ± 8.6 | 32.9% | 40.0% | 2.0% |",
    ]


def test_the_table_columns_are_the_plain_fields():
    plain = [f.name for f in dataclasses.fields(ResultRow)][:-2]  # but warnings, tuned
    assert sorted(TABLE_COLUMNS) == sorted(plain)


# --- read_table ----------------------------------------------------------------------


def _row(experiment: str, model: str, norm: float, se: float = 0.01, n_train: int = -1):
    return dataclasses.replace(
        ROW, experiment=experiment, model=model, norm=norm, norm_se=se, warnings=(), n_train=n_train
    )


def test_read_table_reads_back_write_table(tmp_path):
    rows = [ROW, ENGINE] + [_row("P1C-box", "KDEF-GAq", 0.3, n_train=n) for n in (25, 100)]
    rows.append(_row("P2", "LWPR-G", math.inf, se=math.nan))
    write_table(rows, tmp_path)
    back = read_table(tmp_path / "table.csv")
    # the file has no warnings nor tuned parameters; every number at full precision
    expected = [dataclasses.replace(r, warnings=(), tuned_parameters=None) for r in rows]
    assert back[:-1] == expected[:-1] and back[-2].n_train == 100
    assert back[-1].norm == math.inf and math.isnan(back[-1].norm_se)
    assert type(back[0].n_pushes) is int and type(back[0].norm) is float


def _edit_table(tmp_path, edit) -> str:
    write_table([ROW, ENGINE], tmp_path)
    lines = (tmp_path / "table.csv").read_text().splitlines()
    (tmp_path / "edited.csv").write_text("\n".join(edit(lines)) + "\n")
    return str(tmp_path / "edited.csv")


def test_read_table_of_a_row_of_an_unknown_block_names_it_and_the_valid_ones(tmp_path):
    path = _edit_table(tmp_path, lambda lines: [*lines[:2], lines[2].replace("P1-box", "P1", 1)])
    with pytest.raises(ValueError, match=r"edited\.csv', line 3: unknown block 'P1'; valid: \["):
        read_table(path)


@pytest.mark.parametrize("column", ["kept_still_fraction", "n_train", "norm"])
def test_read_table_without_a_column_names_the_file_and_the_column(tmp_path, column):
    def drop(lines: list[str]) -> list[str]:
        i = lines[0].split(",").index(column)
        return [",".join(c for k, c in enumerate(line.split(",")) if k != i) for line in lines]

    with pytest.raises(ValueError, match=rf"edited\.csv' lacks the columns \['{column}'\]"):
        read_table(_edit_table(tmp_path, drop))


def test_read_table_of_a_cell_that_is_no_number_names_its_line_and_column(tmp_path):
    path = _edit_table(tmp_path, lambda lines: [*lines[:2], lines[2].replace(",10,", ",ten,")])
    with pytest.raises(ValueError, match=r"edited\.csv', line 3, column 'n_pushes'"):
        read_table(path)


# --- mean_over_seeds -----------------------------------------------------------------


def test_mean_over_seeds():
    a, b = _row("P1-box", "KDEF-GAq", 0.2, 0.05), _row("P1-box", "KDEF-GAq", 0.4, 0.05)
    b = dataclasses.replace(b, warnings=("w",))
    (two,) = mean_over_seeds({"KDEF-GAq": {0: a, 1: b}})
    assert two.norm == pytest.approx(0.3) and two.norm_se == pytest.approx(0.1)
    assert two.n_pushes == 20 and two.warnings == ("w",)
    (one,) = mean_over_seeds({"KDEF-GAq": {0: a}})
    assert one.norm == 0.2 and one.norm_se == 0.05
    sized = {0: dataclasses.replace(a, n_train=400), 1: dataclasses.replace(b, n_train=400)}
    assert mean_over_seeds({"KDEF-GAq": sized})[0].n_train == 400
    sized[1] = dataclasses.replace(b, n_train=200)
    assert mean_over_seeds({"KDEF-GAq": sized})[0].n_train == -1


def test_mean_over_seeds_against_a_field_by_field_reference():
    seeds = [
        dataclasses.replace(
            ROW,
            norm=0.1 * (k + 1),
            norm_se=0.01,
            avg_mm=3.0 * k,
            avg_se_mm=0.5,
            penetration_fraction=0.1 * k,
            table_penetration_fraction=0.05 * k,
            finger_penetration_fraction=0.02 * k,
            finger_inside_fraction=0.3 - 0.1 * k,
            kept_still_fraction=0.01 * k,
            n_pushes=10 + k,
            seconds=1.5 * k,
            n_train=7,
            warnings=(f"w{k % 2}",),
        )
        for k in range(3)
    ]
    (row,) = mean_over_seeds({"label": dict(enumerate(seeds)), "none": {}})
    n = len(seeds)

    def mean(name: str) -> float:
        return sum(getattr(r, name) for r in seeds) / n

    def se(name: str) -> float:
        m = mean(name)
        return math.sqrt(sum((getattr(r, name) - m) ** 2 for r in seeds) / (n - 1) / n)

    assert row.experiment == ROW.experiment and row.model == "label"
    for name in (
        "norm",
        "avg_mm",
        "penetration_fraction",
        "table_penetration_fraction",
        "finger_penetration_fraction",
        "finger_inside_fraction",
        "kept_still_fraction",
    ):
        assert getattr(row, name) == pytest.approx(mean(name)), name
    assert row.norm_se == pytest.approx(se("norm")) and row.avg_se_mm == pytest.approx(se("avg_mm"))
    assert row.n_pushes == 33 and row.seconds == pytest.approx(4.5) and row.n_train == 7
    assert row.warnings == ("w0", "w1") and row.tuned_parameters is None
