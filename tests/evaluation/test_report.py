"""REPORT.md and the verdicts on H1-H3 (evaluation.report), on hand-made rows."""

from __future__ import annotations

import argparse
import dataclasses
import math

import pytest

from evaluation import report
from evaluation.report import (
    HELD,
    INCONCLUSIVE,
    MISSING,
    NOT_HELD,
    combine,
    excess_over_floor,
    hypothesis_verdicts,
    mean_over_seeds,
    paper_table4,
    read_table,
    verdict,
    write_report,
)
from evaluation.results import ResultRow, write_table


def row(experiment: str, model: str, norm: float, se: float = 0.01) -> ResultRow:
    return ResultRow(
        experiment=experiment,
        model=model,
        norm=norm,
        norm_se=se,
        avg_mm=100 * norm,
        avg_se_mm=100 * se,
        penetration_fraction=0.0,
        table_penetration_fraction=0.0,
        finger_penetration_fraction=0.0,
        finger_inside_fraction=0.0,
        kept_still_fraction=0.0,
        n_pushes=50,
        seconds=1.0,
    )


def p1(
    g: float = 0.15, ga: float = 0.15, gae: float = 0.15, engine: float = 0.30
) -> list[ResultRow]:
    return [
        row("P1", "Stationary", 1.0, 0.0),
        row("P1", "KDEF-Gq", g),
        row("P1", "KDEF-GAq", ga),
        row("P1", "KDEF-GAEq", gae),
        row("P1", "PyBullet", engine),
        row("P1", "oracle", 0.10),
    ]


def p2(g: float = 0.6, ga: float = 0.5, gae: float = 0.4) -> list[ResultRow]:
    return [row("P2", "KDEF-Gq", g), row("P2", "KDEF-GAq", ga), row("P2", "KDEF-GAEq", gae)]


def p3(exp: str, g: float = 0.6, ga: float = 0.4, gae: float = 0.3, engine: float = 0.25):
    return [
        row(exp, "KDEF-Gq", g),
        row(exp, "KDEF-GAq", ga),
        row(exp, "KDEF-GAEq", gae),
        row(exp, "PyBullet", engine),
    ]


def all_rows(**kw: list[ResultRow]) -> list[ResultRow]:
    parts = {"P1": p1(), "P2": p2(), "P3": p3("P3"), "P3B": p3("P3B"), **kw}
    return [r for rows in parts.values() for r in rows]


# --- verdict and combine -------------------------------------------------------------


def test_verdict_needs_the_difference_beyond_z_combined_standard_errors():
    a, b = row("P1", "a", 0.10, 0.01), row("P1", "b", 0.13, 0.01)  # se of diff 0.01414
    assert verdict(a, b) == HELD  # 0.03 > 2 x 0.0141
    assert verdict(b, a) == NOT_HELD
    assert verdict(a, b, z=3.0) == INCONCLUSIVE  # 0.03 < 3 x 0.0141
    assert verdict(a, row("P1", "c", 0.12, 0.01)) == INCONCLUSIVE
    # exactly at the threshold: not beyond it
    assert verdict(row("P1", "a", 0.0, 0.0), row("P1", "b", 0.0, 0.0)) == INCONCLUSIVE
    assert verdict(row("P1", "a", 0.5, 0.0), row("P1", "b", 1.0, 0.0)) == HELD


def test_verdict_is_missing_without_a_row_or_a_number_and_inconclusive_without_an_se():
    a = row("P1", "a", 0.1)
    assert verdict(None, a) == MISSING and verdict(a, None) == MISSING
    assert verdict(a, row("P1", "b", math.nan)) == MISSING
    assert verdict(a, row("P1", "b", 0.9, math.nan)) == INCONCLUSIVE


@pytest.mark.parametrize(
    ("parts", "expected"),
    [
        ([HELD, HELD], HELD),
        ([HELD, INCONCLUSIVE], INCONCLUSIVE),
        ([HELD, NOT_HELD], NOT_HELD),
        ([MISSING, NOT_HELD], NOT_HELD),  # a refuted part refutes, whatever is missing
        ([HELD, MISSING], MISSING),
        ([INCONCLUSIVE, MISSING], MISSING),
        ([INCONCLUSIVE], INCONCLUSIVE),
    ],
)
def test_combine(parts, expected):
    assert combine(parts) == expected


def test_combine_rejects_no_parts_and_unknown_verdicts():
    with pytest.raises(ValueError, match="at least one"):
        combine([])
    with pytest.raises(ValueError, match="unknown"):
        combine([HELD, "maybe"])


# --- H1 ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("rows", "expected"),
    [
        (p1(), HELD),
        (p1(ga=0.40), NOT_HELD),  # one learned model above the engine
        (p1(gae=0.29), INCONCLUSIVE),  # within 2 se of the engine
        (p1(engine=0.16), INCONCLUSIVE),
    ],
)
def test_h1(rows, expected):
    assert hypothesis_verdicts(rows)["H1"].verdict == expected


def test_h1_missing_names_the_failed_job():
    rows = [r for r in p1() if r.model != "KDEF-Gq"]
    h1 = hypothesis_verdicts(rows, failed={"KDEF-Gq": "MemoryError:\n out of memory"})["H1"]
    assert h1.verdict == MISSING
    assert any("KDEF-Gq: failed: MemoryError: out of memory" in e for e in h1.evidence)
    rows = [r for r in p1() if r.model != "PyBullet"]
    h1 = hypothesis_verdicts(rows)["H1"]
    assert h1.verdict == MISSING and "PyBullet: —, not run" in h1.evidence[0]


def test_h1_evidence_gives_the_numbers_and_the_excess_over_the_floor():
    h1 = hypothesis_verdicts(p1())["H1"]
    assert h1.evidence[1] == (
        "held: P1 KDEF-GAq below PyBullet: 0.150 ± 0.010 vs 0.300 ± 0.010 "
        "(difference +0.150, 2 x combined se 0.028)"
    )
    assert "KDEF-GAq's excess over the floor: +0.050 ± 0.014, 0.25 x the engine's" in h1.evidence
    assert any("0.057 / PhysX 0.171 = 0.33" in e for e in h1.evidence)
    assert "Section 9.1.1" in h1.statement and "Table 4" in h1.statement


def test_excess_over_floor_is_norm_minus_oracle():
    excess = {m: (e, se, r) for m, e, se, r in excess_over_floor(p1(ga=0.2))}
    assert "oracle" not in excess
    e, se, ratio = excess["KDEF-GAq"]
    assert e == pytest.approx(0.1) and se == pytest.approx(math.sqrt(2) * 0.01)
    assert ratio == pytest.approx(0.1 / 0.2)
    assert excess["PyBullet"][2] == pytest.approx(1.0)
    # the engine at the floor: no ratio; no oracle: no table
    assert excess_over_floor(p1(engine=0.10))[1][3] is None
    assert excess_over_floor([r for r in p1() if r.model != "oracle"]) == []


# --- H2 ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("rows", "expected"),
    [
        (p2(), HELD),
        (p2(gae=0.6), NOT_HELD),  # GAE above GA
        (p2(ga=0.58, gae=0.56), INCONCLUSIVE),
        ([r for r in p2() if r.model != "KDEF-GAEq"], MISSING),
        ([], MISSING),
    ],
)
def test_h2(rows, expected):
    assert hypothesis_verdicts(p1() + rows)["H2"].verdict == expected


# --- H3 ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "expected"),
    [
        ({}, HELD),
        ({"P3B": p3("P3B", gae=0.7)}, NOT_HELD),  # GAE above G
        ({"P3": p3("P3", engine=0.1)}, NOT_HELD),  # GAE 0.3 > 1.5 x 0.1
        ({"P3": p3("P3", engine=0.2)}, INCONCLUSIVE),  # 0.3 vs 1.5 x 0.2: within the se
        ({"P3B": p3("P3B", ga=0.59)}, INCONCLUSIVE),
        ({"P3B": []}, MISSING),
        ({"P3B": p3("P3B")[:3]}, MISSING),  # no engine row
    ],
)
def test_h3(kw, expected):
    assert hypothesis_verdicts(all_rows(**kw))["H3"].verdict == expected


def test_h3_match_factor_and_the_engine_at_the_floor_note():
    rows = all_rows(P3=p3("P3", engine=0.1) + [row("P3", "oracle", 0.1)])
    assert hypothesis_verdicts(rows)["H3"].verdict == NOT_HELD
    h3 = hypothesis_verdicts(rows, match_factor=4.0)["H3"]
    assert h3.verdict == HELD and "4 x PyBullet" in h3.statement
    assert any(e.startswith("P3: PyBullet 0.100 ± 0.010 is within 2") for e in h3.evidence)


def test_one_refuted_part_outweighs_a_missing_one():
    rows = all_rows(P3=p3("P3", g=0.1), P3B=[])  # P3 GAE, GA above G; P3B not run
    assert hypothesis_verdicts(rows)["H3"].verdict == NOT_HELD


def test_two_rows_of_one_cell_are_refused():
    with pytest.raises(ValueError, match="two rows for KDEF-Gq in P2"):
        hypothesis_verdicts(p2() + p2())


# --- REPORT.md -----------------------------------------------------------------------


def test_paper_table4_is_package_data():
    table = paper_table4()
    assert table["KDEF-GAq"]["box"] == (0.057, 0.002)
    assert table["PhysX"]["cylinder"] == (0.271, 0.001)
    assert len(table) == 19 and set(table["KDE-GAEv"]) == {"polyflap", "box", "cylinder"}


def test_report_puts_the_paper_beside_ours_and_marks_what_is_absent(tmp_path):
    rows = [r for r in all_rows() if not (r.experiment == "P2" and r.model == "KDEF-GAq")]
    path = write_report(
        rows,
        tmp_path / "out",
        title="Hand-made",
        world="a test world",
        expected_models=["Stationary", "KDEF-Gq", "KDEF-GAq", "KDEF-GAEq", "LWPR-G", "PyBullet"],
        failed={("P2", "KDEF-GAq"): "RuntimeError: boom | bang"},
    )
    text = path.read_text()
    assert path.name == "REPORT.md" and text.startswith("# Hand-made\n")
    assert "a test world" in text
    lines = text.splitlines()
    p1_line = next(line for line in lines if line.startswith("| KDEF-GAq | 0.150 ± 0.010"))
    assert p1_line.endswith("| 0.057 ± 0.002 (KDEF-GAq) |")
    engine = next(line for line in lines if line.startswith("| PyBullet | 0.300"))
    assert engine.endswith("| 0.171 ± 0.003 (PhysX) |")
    # not run anywhere, failed in one experiment (its text escaped for the table)
    assert "| LWPR-G | —, not run |" in text
    assert "| KDEF-GAq | failed: RuntimeError: boom \\| bang |" in text
    # an oracle row that was not expected still shows
    assert "| oracle | 0.100 ± 0.010 |" in text
    # the hypotheses: verdicts, statements, evidence
    assert "- **H1: held**" in text and "- **H2: missing**" in text and "- **H3: held**" in text
    assert "P2 KDEF-GAq below KDEF-Gq: KDEF-GAq: failed: RuntimeError: boom | bang" in text
    assert "Fig. 14" in text and "Fig. 16" in text and "Section 10.3.1" in text
    # the excess table: norm - oracle, and its ratio to the engine's excess
    assert "| KDEF-GAq | 0.150 ± 0.010 | +0.050 ± 0.014 | 0.25 | 0.33 |" in text
    assert "| PyBullet | 0.300 ± 0.010 | +0.200 ± 0.014 | 1.00 | 1.00 |" in text
    # every experiment has a section, even one not run
    for title in ("P1 action", "P2 action", "P3 shape", "P3.B shape"):
        assert any(line.startswith(f"## {title}") for line in lines)


def test_report_of_an_experiment_not_run_marks_every_cell(tmp_path):
    text = write_report(
        p1(), tmp_path, title="P1 only", experiments=["P1", "P2"], expected_models=["KDEF-Gq"]
    ).read_text()
    p2_part = text.split("## P2")[1].split("## ")[0]
    assert p2_part.count("—, not run") == 6  # the six models seen in P1
    assert "- **H2: missing**" in text and "P3.B" not in text


# --- tables and seeds ----------------------------------------------------------------


def test_read_table_reads_back_write_table(tmp_path):
    rows = p1()
    write_table(rows, tmp_path)
    assert read_table(tmp_path / "table.csv") == rows


def test_read_table_of_a_table_without_the_kept_still_column(tmp_path):
    write_table(p1(), tmp_path)
    lines = (tmp_path / "table.csv").read_text().splitlines()
    col = lines[0].split(",").index("kept_still_fraction")
    old = "\n".join(",".join(c for i, c in enumerate(x.split(",")) if i != col) for x in lines)
    (tmp_path / "old.csv").write_text(old + "\n")
    back = read_table(tmp_path / "old.csv")
    assert math.isnan(back[0].kept_still_fraction) and back[1].norm == 0.15
    (tmp_path / "bad.csv").write_text("experiment,model\nP1,x\n")
    with pytest.raises(ValueError, match="lacks the columns"):
        read_table(tmp_path / "bad.csv")


def test_mean_over_seeds():
    a, b = row("P1", "KDEF-GAq", 0.2, 0.05), row("P1", "KDEF-GAq", 0.4, 0.05)
    b = dataclasses.replace(b, warnings=("w",))
    (two,) = mean_over_seeds({"KDEF-GAq": {0: a, 1: b}})
    assert two.norm == pytest.approx(0.3) and two.norm_se == pytest.approx(0.1)
    assert two.n_pushes == 100 and two.warnings == ("w",)
    (one,) = mean_over_seeds({"KDEF-GAq": {0: a}})
    assert one.norm == 0.2 and one.norm_se == 0.05


def test_cli_writes_the_report_beside_the_table(tmp_path, capsys):
    write_table(all_rows(), tmp_path)
    parser = argparse.ArgumentParser()
    report.add_parser(parser.add_subparsers(dest="command"))
    report.main(parser.parse_args(["report", "--table", str(tmp_path / "table.csv")]))
    out = capsys.readouterr().out
    assert "H1: held" in out and "H2: held" in out and "H3: held" in out
    assert (tmp_path / "REPORT.md").exists()
