"""REPORT.md's "beyond the paper" section: the newer predictors against the engine and the floor.

H1-H3 are judged on the paper's learners only (:mod:`evaluation.verdicts`). The
predictors beyond the paper (the engine corrected by data, ``Hybrid-*``; the probabilistic
ensemble, ``PE-*``; :data:`evaluation.figure_style.ALGORITHMS`) get a table of their own:
per realistic block, each one's E_av^norm, whether it is below the tuned engine (the
rule of :func:`evaluation.verdicts.verdict`), and its excess over the oracle floor as a
multiple of the engine's excess (:func:`evaluation.verdicts.excess_over_floor`).
"""

from __future__ import annotations

from collections.abc import Sequence

from evaluation import blocks
from evaluation.blocks import ENGINE, ORACLE, REALISTIC
from evaluation.figure_style import PAPER_ALGORITHMS, parse_label
from evaluation.results import ResultRow
from evaluation.verdicts import excess_over_floor, format_norm, row_index, verdict

__all__ = ["beyond_the_paper_lines", "is_beyond_the_paper"]


def is_beyond_the_paper(model: str) -> bool:
    """Whether a row's label is a learner beyond the paper's (``Hybrid-GA``, ``PE-G``)."""
    label = parse_label(model)
    return label is not None and label.algorithm not in PAPER_ALGORITHMS


def beyond_the_paper_lines(rows: Sequence[ResultRow], *, z: float = 2.0) -> list[str]:
    """The section's markdown lines (empty if no realistic block has such a row).

    Args:
        rows: a table's rows (ideal blocks and the convergence rows are left out).
        z: standard errors a difference must exceed.
    """
    index = row_index(r for r in rows if not blocks.block(r.experiment).curve)
    names = blocks.ordered(
        e for e, m in index if is_beyond_the_paper(m) and blocks.block(e).world == REALISTIC
    )
    table = []
    for block in names:
        engine = index.get((block, ENGINE))
        excess = {m: ratio for m, _, _, ratio in excess_over_floor(rows, block)}
        for (e, model), row in index.items():
            if e != block or not is_beyond_the_paper(model):
                continue
            below = verdict(row, engine, z=z) if engine is not None else "no engine row"
            ratio = excess.get(model)
            share = "—" if ratio is None else f"{ratio:.2f}"
            table.append(f"| {block} | {model} | {format_norm(row)} | {below} | {share} |")
    if not table:
        return []
    return [
        "## Beyond the paper",
        "",
        "Predictors the paper did not have: the tuned engine corrected by a learned residual "
        "(Hybrid-*) and a probabilistic ensemble of neural networks (PE-*). They enter no "
        f"verdict above. *Below the engine* is the rule of the verdicts (b − a > {z:g} "
        "combined standard errors); the last column is the excess over the "
        f"{ORACLE} floor as a multiple of the engine's ({ENGINE}'s excess = 1; — without "
        "a floor).",
        "",
        "| block | predictor | E_av^norm | below the engine | excess over the floor / engine's |",
        "| --- | --- | --- | --- | --- |",
        *table,
        "",
    ]
