"""REPORT.md, the verdicts on H1-H3, the paper's data and the report command, on hand-made rows.

(evaluation.report, evaluation.verdicts, evaluation.paper, evaluation.cli)
"""

from __future__ import annotations

import math

import pytest
from rows import result_row

from evaluation import blocks, cli
from evaluation.blocks import EXPERIMENTS
from evaluation.paper import H1_MODELS, PAPER_CLAIMS, paper_table4
from evaluation.report import write_report
from evaluation.results import ResultRow, write_table
from evaluation.verdicts import (
    HELD,
    INCONCLUSIVE,
    MISSING,
    NOT_HELD,
    combine,
    excess_over_floor,
    hypothesis_verdicts,
    p1_blocks,
    verdict,
)

P1_BLOCKS = ("P1-polyflap", "P1-box", "P1-cylinder")


row = result_row  # the report's rows: 50 pushes each, no penetration


def p1(
    block: str = "P1-box",
    g: float = 0.15,
    ga: float = 0.15,
    gae: float = 0.15,
    engine: float = 0.30,
) -> list[ResultRow]:
    return [
        row(block, "Stationary", 1.0, 0.0),
        row(block, "KDEF-Gq", g),
        row(block, "KDEF-GAq", ga),
        row(block, "KDEF-GAEq", gae),
        row(block, "PyBullet", engine),
        row(block, "oracle", 0.10),
    ]


def p1_all(**kw: list[ResultRow]) -> list[ResultRow]:
    parts = {b: p1(b) for b in P1_BLOCKS} | kw
    return [r for rows in parts.values() for r in rows]


def p2(block: str = "P2", g: float = 0.6, ga: float = 0.5, gae: float = 0.4) -> list[ResultRow]:
    return [row(block, "KDEF-Gq", g), row(block, "KDEF-GAq", ga), row(block, "KDEF-GAEq", gae)]


def p3(exp: str, g: float = 0.6, ga: float = 0.4, gae: float = 0.3, engine: float = 0.25):
    return [
        row(exp, "KDEF-Gq", g),
        row(exp, "KDEF-GAq", ga),
        row(exp, "KDEF-GAEq", gae),
        row(exp, "PyBullet", engine),
    ]


def all_rows(**kw: list[ResultRow]) -> list[ResultRow]:
    parts = {"P1-box": p1(), "P2": p2(), "P3": p3("P3"), "P3B": p3("P3B"), **kw}
    return [r for rows in parts.values() for r in rows]


def convergence(kdef_ga: float = 0.9) -> list[ResultRow]:
    """P1C-box rows: several per predictor, differing in n_train."""
    return [
        row("P1C-box", model, norm * (1 + 25 / n), n_train=n)
        for n in (25, 50, 100)
        for model, norm in (("KDEF-GAq", kdef_ga), ("LWPR-G", 0.8), ("PyBullet", 0.7))
    ]


# --- block names: the catalogue gives what the report reads of each block ------------


@pytest.mark.parametrize(
    ("name", "group", "world", "obj"),
    [
        ("P1-polyflap", "P1", "realistic", "polyflap"),
        ("P1-box", "P1", "realistic", "box"),
        ("P1-cylinder", "P1", "realistic", "cylinder"),
        ("P1U-upright", "P1U", "realistic", None),
        ("P1U-side", "P1U", "realistic", None),
        ("P2", "P2", "realistic", None),
        ("P2-ideal", "P2", "ideal", None),
        ("P3", "P3", "realistic", None),
        ("P3-ideal", "P3", "ideal", None),
        ("P3B", "P3B", "realistic", None),
        ("P1C-box", "P1C", "realistic", None),
    ],
)
def test_block_names(name, group, world, obj):
    exp = blocks.block(name)
    assert exp.group == group
    assert exp.world == world
    assert exp.p1_object == obj
    assert exp.curve == (group == "P1C")


def test_every_block_but_the_convergence_one_has_a_paper_claim():
    assert [b for b in EXPERIMENTS if b not in PAPER_CLAIMS] == ["P1C-box"]
    assert {PAPER_CLAIMS[b].table4_object for b in P1_BLOCKS} == {"polyflap", "box", "cylinder"}
    assert all(PAPER_CLAIMS[b].experiment == b for b in PAPER_CLAIMS)
    p1u = PAPER_CLAIMS["P1U-side"]
    assert "non-planar" in p1u.conditions and p1u.table4_object is None
    assert "Fig. 12" in p1u.source and "on its side" in p1u.conditions
    # an ideal twin states the paper's claim of its realistic block
    assert PAPER_CLAIMS["P2-ideal"].claim == PAPER_CLAIMS["P2"].claim


def test_p1_blocks_are_the_realistic_p1_objects_in_report_order():
    rows = p1("P1-cylinder") + p1("P1U-side") + p1("P1-polyflap") + convergence() + p2()
    assert p1_blocks(rows) == ["P1-polyflap", "P1-cylinder"]


def test_a_row_of_an_unknown_block_is_refused_naming_the_valid_ones(tmp_path):
    rows = p1() + p1("P1")  # "P1": the name of older tables, no block now
    for call in (
        lambda: p1_blocks(rows),
        lambda: hypothesis_verdicts(rows),
        lambda: write_report(rows, tmp_path, title="x"),
    ):
        with pytest.raises(ValueError, match=r"unknown block 'P1'; valid: \['P1-polyflap'"):
            call()
    with pytest.raises(ValueError, match="unknown block 'P4'"):
        write_report(p1(), tmp_path, title="x", experiments=["P1-box", "P4"])
    assert not (tmp_path / "REPORT.md").exists()


# --- verdict and combine -------------------------------------------------------------


def test_verdict_needs_the_difference_beyond_z_combined_standard_errors():
    a, b = row("P1-box", "a", 0.10, 0.01), row("P1-box", "b", 0.13, 0.01)  # se of diff 0.0141
    assert verdict(a, b) == HELD  # 0.03 > 2 x 0.0141
    assert verdict(b, a) == NOT_HELD
    assert verdict(a, b, z=3.0) == INCONCLUSIVE  # 0.03 < 3 x 0.0141
    assert verdict(a, row("P1-box", "c", 0.12, 0.01)) == INCONCLUSIVE
    # exactly at the threshold: not beyond it
    assert verdict(row("P1-box", "a", 0.0, 0.0), row("P1-box", "b", 0.0, 0.0)) == INCONCLUSIVE
    assert verdict(row("P1-box", "a", 0.5, 0.0), row("P1-box", "b", 1.0, 0.0)) == HELD


def test_verdict_is_missing_without_a_row_or_a_number_and_inconclusive_without_an_se():
    a = row("P1-box", "a", 0.1)
    assert verdict(None, a) == MISSING and verdict(a, None) == MISSING
    assert verdict(a, row("P1-box", "b", math.nan)) == MISSING
    assert verdict(a, row("P1-box", "b", 0.9, math.nan)) == INCONCLUSIVE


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
def test_h1_on_one_object(rows, expected):
    assert hypothesis_verdicts(rows)["H1"].verdict == expected


@pytest.mark.parametrize(
    ("kw", "expected"),
    [
        ({}, HELD),  # held on all three objects
        ({"P1-cylinder": p1("P1-cylinder", ga=0.40)}, NOT_HELD),  # one object refutes
        ({"P1-polyflap": p1("P1-polyflap", g=0.29)}, INCONCLUSIVE),
        # a refuted object outweighs an inconclusive one
        ({"P1-box": p1(gae=0.29), "P1-cylinder": p1("P1-cylinder", g=0.5)}, NOT_HELD),
    ],
)
def test_h1_on_all_three_objects(kw, expected):
    h1 = hypothesis_verdicts(p1_all(**kw))["H1"]
    assert h1.verdict == expected
    tested = [e.split(": ")[1] for e in h1.evidence if " below PyBullet" in e]
    assert tested == [f"{b} {m} below PyBullet" for b in P1_BLOCKS for m in H1_MODELS]


def test_h1_lists_only_the_objects_with_rows_and_is_missing_without_any():
    h1 = hypothesis_verdicts(p1("P1-cylinder") + p2())["H1"]
    assert h1.verdict == HELD
    assert not any("P1-box" in e or "P1-polyflap" in e for e in h1.evidence)
    # P1U, the convergence rows and the transfer blocks are no P1 object
    rows = p1("P1U-upright") + convergence() + p2()
    h1 = hypothesis_verdicts(rows)["H1"]
    assert h1.verdict == MISSING and "no P1 block" in h1.evidence[0]


def test_h1_missing_names_the_failed_job():
    rows = [r for r in p1() if r.model != "KDEF-Gq"]
    h1 = hypothesis_verdicts(rows, failed={"KDEF-Gq": "MemoryError:\n out of memory"})["H1"]
    assert h1.verdict == MISSING
    assert any("KDEF-Gq: failed: MemoryError: out of memory" in e for e in h1.evidence)
    rows = [r for r in p1() if r.model != "PyBullet"]
    h1 = hypothesis_verdicts(rows)["H1"]
    assert h1.verdict == MISSING and "PyBullet: —, not run" in h1.evidence[0]


def test_h1_evidence_gives_the_numbers_and_the_excess_over_the_floor():
    h1 = hypothesis_verdicts(p1_all())["H1"]
    assert h1.evidence[4] == (
        "held: P1-box KDEF-GAq below PyBullet: 0.150 ± 0.010 vs 0.300 ± 0.010 "
        "(difference +0.150, 2 x combined se 0.028)"
    )
    assert (
        "P1-box KDEF-GAq's excess over the floor: +0.050 ± 0.014, 0.25 x the engine's"
        in h1.evidence
    )
    # the paper's ratio of each object's Table 4 column
    assert any(
        "real box, floor unknown): KDEF-GAq 0.057 / PhysX 0.171 = 0.33" in e for e in h1.evidence
    )
    assert any(
        "real polyflap, floor unknown): KDEF-GAq 0.044 / PhysX 0.144 = 0.31" in e
        for e in h1.evidence
    )
    assert any(
        "real cylinder, floor unknown): KDEF-GAq 0.047 / PhysX 0.271 = 0.17" in e
        for e in h1.evidence
    )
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
    # per block
    rows = p1_all(**{"P1-cylinder": p1("P1-cylinder", ga=0.3)})
    assert dict((m, e) for m, e, _, _ in excess_over_floor(rows, "P1-cylinder"))[
        "KDEF-GAq"
    ] == pytest.approx(0.2)
    assert excess_over_floor(rows, "P2") == []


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


# --- what no verdict uses: the ideal blocks and the convergence rows -----------------


def test_ideal_blocks_enter_no_verdict():
    refuting = p2("P2-ideal", gae=0.9) + p3("P3-ideal", g=0.1)
    verdicts = hypothesis_verdicts(all_rows() + refuting)
    assert verdicts["H2"].verdict == HELD and verdicts["H3"].verdict == HELD
    assert not any("ideal" in e for v in verdicts.values() for e in v.evidence)
    # only the ideal twins: the realistic parts are missing
    only_ideal = p1() + p2("P2-ideal") + p3("P3-ideal")
    verdicts = hypothesis_verdicts(only_ideal)
    assert verdicts["H2"].verdict == MISSING and verdicts["H3"].verdict == MISSING


def test_convergence_rows_enter_no_verdict_and_no_table(tmp_path):
    rows = all_rows() + convergence(kdef_ga=0.9)  # KDEF-GAq far above the engine there
    verdicts = hypothesis_verdicts(rows)  # several rows per predictor: no "two rows" error
    assert [v.verdict for v in verdicts.values()] == [HELD, HELD, HELD]
    text = write_report(rows, tmp_path, title="with P1C").read_text()
    assert "1.800 ±" not in text and "LWPR-G" not in text  # LWPR-G has P1C rows only
    assert "### P1C" not in text and "## P1 convergence" not in text
    assert "The convergence rows (P1C-box: one per predictor" in text
    # asked for by name, still not tabled
    text = write_report(rows, tmp_path, title="x", experiments=["P1-box", "P1C-box"]).read_text()
    assert "### P1C" not in text and "### P1-box" in text


# --- REPORT.md -----------------------------------------------------------------------


def test_paper_table4_is_package_data():
    table = paper_table4()
    assert table["KDEF-GAq"]["box"] == (0.057, 0.002)
    assert table["PhysX"]["cylinder"] == (0.271, 0.001)
    assert len(table) == 19 and set(table["KDE-GAEv"]) == {"polyflap", "box", "cylinder"}


def _line(text: str, start: str) -> str:
    return next(line for line in text.splitlines() if line.startswith(start))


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
    box = text.split("### P1-box")[1].split("###")[0]
    assert "paper, Table 4 (real box) |" in box
    assert _line(box, "| KDEF-GAq | 0.150 ± 0.010").endswith("| 0.057 ± 0.002 (KDEF-GAq) |")
    assert _line(box, "| PyBullet | 0.300").endswith("| 0.171 ± 0.003 (PhysX) |")
    # not run anywhere, failed in one block (its text escaped for the table)
    assert "| LWPR-G | —, not run |" in text
    assert "| KDEF-GAq | failed: RuntimeError: boom \\| bang |" in text
    # an oracle row that was not expected still shows
    assert "| oracle | 0.100 ± 0.010 |" in text
    # the hypotheses: verdicts, statements, evidence
    assert "- **H1: held**" in text and "- **H2: missing**" in text and "- **H3: held**" in text
    assert "P2 KDEF-GAq below KDEF-Gq: KDEF-GAq: failed: RuntimeError: boom | bang" in text
    assert "Fig. 14" in text and "Fig. 16" in text and "Section 10.3.1" in text
    # the excess table: norm - oracle, and its ratio to the engine's excess
    assert "### H1: excess over the oracle floor (P1-box)" in text
    assert "| KDEF-GAq | 0.150 ± 0.010 | +0.050 ± 0.014 | 0.25 | 0.33 |" in text
    assert "| PyBullet | 0.300 ± 0.010 | +0.200 ± 0.014 | 1.00 | 1.00 |" in text
    # every experiment has a section, every block a table, even one not run
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    groups = ["P1 action", "P1 on uneven", "P2 action", "P3.A shape", "P3.B shape"]
    assert [h for h in headings if any(h.startswith(f"## {g}") for g in groups)] == [
        next(h for h in headings if h.startswith(f"## {g}")) for g in groups
    ]
    for name, exp in EXPERIMENTS.items():
        assert (f"\n### {name}: " in text) == (not exp.curve)


def test_each_p1_object_gets_its_table4_column(tmp_path):
    rows = p1_all(**{"P1-cylinder": p1("P1-cylinder", engine=0.5)})
    text = write_report(rows, tmp_path, title="P1").read_text()
    for block, obj, ga, physx in (
        ("P1-polyflap", "polyflap", "0.044 ± 0.002", "0.144 ± 0.003"),
        ("P1-box", "box", "0.057 ± 0.002", "0.171 ± 0.003"),
        ("P1-cylinder", "cylinder", "0.047 ± 0.002", "0.271 ± 0.001"),
    ):
        part = text.split(f"### {block}:")[1].split("###")[0]
        assert f"paper, Table 4 (real {obj}) |" in part
        assert _line(part, "| KDEF-GAq |").endswith(f"| {ga} (KDEF-GAq) |")
        assert _line(part, "| PyBullet |").endswith(f"| {physx} (PhysX) |")
        assert f"real {obj}, " in part  # the paper's conditions of that object
        assert f"### H1: excess over the oracle floor ({block})" in text
    assert "| PyBullet | 0.500 ± 0.010 | +0.400" in text.split("floor (P1-cylinder)")[1]
    # the transfer and P1U tables have no Table 4 column
    text = write_report(all_rows() + p1("P1U-side"), tmp_path, title="t").read_text()
    for block in ("P1U-side", "P2", "P3", "P3B"):
        assert "Table 4 (real" not in text.split(f"### {block}:")[1].split("###")[0]


def test_ideal_blocks_are_a_second_table_with_the_engine_as_the_world(tmp_path):
    rows = all_rows() + p3("P2-ideal", g=0.2, ga=0.1, gae=0.05, engine=0.01)
    text = write_report(rows, tmp_path, title="ideal").read_text()
    section = text.split("## P2 action transfer")[1].split("\n## ")[0]
    realistic, ideal = section.split("### P2-ideal")
    assert "### P2: " in realistic and "ideal world" in ideal.splitlines()[0]
    assert "*is* the world" in ideal and "no verdict uses it" in ideal
    assert "| PyBullet (= the world) | 0.010 ± 0.010 |" in ideal
    assert "(= the world)" not in realistic and "| PyBullet |" in realistic
    # the paper's claim once per experiment, not repeated for the twin
    assert section.count("Paper (Fig. 14") == 1


def test_expected_models_per_block(tmp_path):
    rows = p1() + [row("P1U-side", "KDEF-GAq", 0.3)]
    text = write_report(
        rows,
        tmp_path,
        title="per block",
        expected_models={"P1U-side": ["KDEF-GAq", "Stationary", "PyBullet", "oracle"]},
        experiments=["P1-box", "P1U-side", "P1U-upright"],
    ).read_text()
    side = text.split("### P1U-side")[1].split("###")[0]
    assert side.count("—, not run") == 3 and "KDEF-Gq" not in side
    # not named: the models of its experiment's blocks
    upright = text.split("### P1U-upright")[1].split("##")[0]
    assert "| KDEF-GAq | —, not run |" in upright and upright.count("|\n") == 3


def test_report_of_an_experiment_not_run_marks_every_cell(tmp_path):
    text = write_report(p1(), tmp_path, title="P1 only", experiments=["P1-box", "P2"]).read_text()
    p2_part = text.split("### P2: ")[1].split("## ")[0]
    assert p2_part.count("—, not run") == 6  # the six models seen in P1
    assert "- **H2: missing**" in text and "P3.B" not in text
    # expected models: those, then the block's own rows (none here)
    text = write_report(
        p1(), tmp_path, title="P1 only", experiments=["P1-box", "P2"], expected_models=["KDEF-Gq"]
    ).read_text()
    assert text.split("### P2: ")[1].split("## ")[0].count("—, not run") == 1
    box = text.split("### P1-box: ")[1].split("## ")[0]
    assert box.index("| KDEF-Gq |") < box.index("| Stationary |")  # listed first


def test_report_links_the_figures(tmp_path):
    (tmp_path / "P2_transfer.png").write_bytes(b"png")
    text = write_report(
        all_rows(), tmp_path, title="f", figures=[tmp_path / "P2_transfer.png"]
    ).read_text()
    assert "## Figures" in text and "![P2_transfer](P2_transfer.png)" in text
    assert "## Figures" not in write_report(all_rows(), tmp_path, title="f").read_text()


# --- the report command --------------------------------------------------------------


def test_cli_writes_the_report_and_the_figures_beside_the_table(tmp_path, capsys):
    write_table(all_rows() + convergence(), tmp_path)
    assert cli.main(["report", "--table", str(tmp_path / "table.csv")]) == 0
    out = capsys.readouterr().out
    assert "H1: held" in out and "H2: held" in out and "H3: held" in out
    text = (tmp_path / "REPORT.md").read_text()
    for name in ("P1_information.png", "P1C_convergence.png", "P3B_transfer.png"):
        assert (tmp_path / name).stat().st_size > 1000 and f"]({name})" in text
    other = tmp_path / "other"
    cli.main(
        ["report", "--table", str(tmp_path / "table.csv"), "--out", str(other), "--no-figures"]
    )
    assert (other / "REPORT.md").exists() and not list(other.glob("*.png"))


def test_python_m_evaluation_report_runs_the_command(tmp_path, capsys):
    main = cli.main

    write_table(all_rows(), tmp_path)
    assert main(["report", "--table", str(tmp_path / "table.csv"), "--no-figures"]) == 0
    assert "H1: held" in capsys.readouterr().out and (tmp_path / "REPORT.md").exists()


def test_saved_settings_and_curves_give_the_same_report_again(tmp_path):
    """A run's ideal tables without an engine row, the convergence note and failed jobs."""
    from evaluation.report_settings import CURVES_FILE, ReportSettings, write_run_report

    rows = all_rows() + convergence()
    write_table([r for r in rows if not EXPERIMENTS[r.experiment].curve], tmp_path)
    (tmp_path / "P2.png").write_bytes(b"png")
    settings = ReportSettings.of(
        title="A run",
        world="a world",
        expected_models={n: ["KDEF-GAq", "oracle"] for n in ("P2-ideal", "P3-ideal")},
        failed={("P2-ideal", "oracle"): "boom", "KDE-Gq": "every block"},
        z=2.5,
        figures=[tmp_path / "P2.png"],
        folder=tmp_path,
    )
    first = write_run_report(rows, tmp_path, settings).read_text()
    assert ReportSettings.load(tmp_path) == settings
    assert (tmp_path / CURVES_FILE).is_file()
    assert "convergence rows" in first and "failed: boom" in first
    (tmp_path / "REPORT.md").unlink()
    assert cli.main(["report", "--table", str(tmp_path / "table.csv"), "--no-figures"]) == 0
    again = (tmp_path / "REPORT.md").read_text()
    assert again == first.replace("## Figures\n\n![P2](P2.png)\n", "").rstrip() + "\n"


def test_a_corrupted_settings_file_is_named(tmp_path):
    from evaluation.report_settings import ReportSettings

    (tmp_path / "report.json").write_text('{"title": 1}')
    with pytest.raises(ValueError, match=r"report\.json"):
        ReportSettings.load(tmp_path)


# --- beyond the paper --------------------------------------------------------------------


def test_the_predictors_beyond_the_paper_get_their_own_table_and_no_verdict(tmp_path):
    from evaluation.beyond import beyond_the_paper_lines, is_beyond_the_paper

    assert is_beyond_the_paper("Hybrid-GA") and is_beyond_the_paper("PE-G")
    assert not is_beyond_the_paper("KDEF-GAq") and not is_beyond_the_paper("PyBullet")
    rows = [
        result_row("P1-box", "PyBullet", 0.20),
        result_row("P1-box", "oracle", 0.10),
        result_row("P1-box", "KDEF-GAq", 0.22),
        result_row("P1-box", "Hybrid-GA", 0.14),  # 0.06 below: beyond 2 x 0.014
        result_row("P1-box", "PE-GA", 0.21),
        result_row("P2-ideal", "PE-GA", 0.05),  # ideal: not tabled
    ]
    lines = beyond_the_paper_lines(rows)
    assert "| P1-box | Hybrid-GA | 0.140 ± 0.010 | held | 0.40 |" in lines
    assert "| P1-box | PE-GA | 0.210 ± 0.010 | inconclusive | 1.10 |" in lines
    assert not any("ideal" in line for line in lines if line.startswith("| P1"))
    # the verdicts judge the paper's learners only: the hybrid's row changes no verdict
    without = hypothesis_verdicts([r for r in rows if not is_beyond_the_paper(r.model)])
    assert hypothesis_verdicts(rows)["H1"].verdict == without["H1"].verdict
    text = write_report(rows, tmp_path, title="t").read_text()
    assert "## Beyond the paper" in text
    assert beyond_the_paper_lines([r for r in rows if not is_beyond_the_paper(r.model)]) == []
