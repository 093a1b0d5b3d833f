"""Result rows and their files (evaluation.results)."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from types import SimpleNamespace

import numpy as np
import pytest

from evaluation.results import TABLE_COLUMNS, ResultRow, read_score, write_score, write_table

ROW = ResultRow(
    experiment="P1",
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
def test_a_score_file_reads_back_the_row_and_its_key(tmp_path, row):
    path = tmp_path / "P1__x__abc.json"
    write_score(path, row, key="abc", produced_by={"seed": 0})
    assert read_score(path) == (row, "abc")
    data = json.loads(path.read_text())
    assert data["produced_by"] == {"seed": 0}
    assert set(data) == {f.name for f in dataclasses.fields(ResultRow)} | {"key", "produced_by"}


def test_a_score_file_from_before_the_kept_still_column_reads_as_not_recorded(tmp_path):
    path = tmp_path / "old.json"
    old = {k: v for k, v in ROW.to_json().items() if k != "kept_still_fraction"}
    path.write_text(json.dumps(old | {"key": "abc"}))
    row, _ = read_score(path)
    assert np.isnan(row.kept_still_fraction)
    write_table([row], tmp_path)
    assert "| - |" in (tmp_path / "table.md").read_text()


def test_kept_still_fraction_is_the_share_of_predicted_steps():
    from evaluation.results import kept_still_fraction
    from forward_models import RolloutInfo

    predicted = np.zeros((2, 11, 7))  # 2 rollouts of 10 predicted steps
    info = RolloutInfo(unsupported_steps=np.array([3, 2]))
    assert kept_still_fraction(info, predicted) == pytest.approx(5 / 20)


@pytest.mark.parametrize(
    "text",
    [
        "{not json",
        "[1, 2]",
        json.dumps({k: v for k, v in ROW.to_json().items() if k != "norm"} | {"key": "abc"}),
        json.dumps(ROW.to_json()),  # no key
        json.dumps(ROW.to_json() | {"norm": "high", "key": "abc"}),
        json.dumps(ROW.to_json() | {"warnings": "none", "key": "abc"}),
    ],
)
def test_an_unreadable_score_file_is_named_with_the_remedy(tmp_path, text):
    path = tmp_path / "P1__Stationary__abc.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"P1__Stationary__abc\.json.*delete it to recompute it"):
        read_score(path)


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
        "| P1 | KDEF-GAq-mean | 0.290 ± 0.065 | 28.8 ± 8.6 | 32.9% | 40.0% | 2.0% |",
        "| P1 | PyBullet | 0.290 ± 0.065 | 28.8 ± 8.6 | 32.9% | 40.0% | 2.0% |",
    ]
