"""The one-screen summary of a run: per block the best learned model, the engine, the floor.

:func:`summary_markdown` gives, for the P1 objects, P2, P3.A and P3.B, the best of the
paper's learners, the tuned engine, the best of each family beyond the paper (the hybrid,
the ensemble) and the oracle floor, then the verdicts on H1-H3. :func:`write_summary` puts it
in ``summary.md`` beside the run's table; the README quotes the published pages' summaries
between ``<!-- summary:<preset> -->`` markers, and a test checks that the two agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from evaluation.blocks import ENGINE, ORACLE
from evaluation.presets import BEYOND_THE_PAPER, ENSEMBLES, HYBRIDS
from evaluation.results import ResultRow
from evaluation.verdicts import VERDICTS, format_norm, hypothesis_verdicts

__all__ = ["SUMMARY_BLOCKS", "SUMMARY_FILE", "summary_markdown", "write_summary"]

SUMMARY_FILE = "summary.md"
SUMMARY_BLOCKS = ("P1-polyflap", "P1-box", "P1-cylinder", "P2", "P3", "P3B")
"""The blocks of the summary, in order (the realistic world's P1, P2, P3.A, P3.B)."""

_NOT_LEARNED = ("Stationary", ENGINE, ORACLE)


def _best(rows: Sequence[ResultRow]) -> str:
    finite = [r for r in rows if r.norm == r.norm]
    if not finite:
        return "—"
    best = min(finite, key=lambda r: r.norm)
    return f"{best.model} {format_norm(best)}"


def _one(row: ResultRow | None) -> str:
    return "—" if row is None else format_norm(row)


def summary_markdown(rows: Sequence[ResultRow]) -> str:
    """The summary of a table's rows (E_av^norm, mean ± standard error over test pushes)."""
    lines = [
        "| block | best of the paper's learners | tuned engine | best hybrid (engine + "
        "residual) | best ensemble (PE) | oracle floor |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name in SUMMARY_BLOCKS:
        mine = [r for r in rows if r.experiment == name]
        if not mine:
            continue
        by_model = {r.model: r for r in mine}
        paper = [r for r in mine if r.model not in (*_NOT_LEARNED, *BEYOND_THE_PAPER)]
        hybrids = [r for r in mine if r.model in HYBRIDS]
        ensembles = [r for r in mine if r.model in ENSEMBLES]

        engine, oracle = (_one(by_model.get(label)) for label in (ENGINE, ORACLE))
        lines.append(
            f"| {name} | {_best(paper)} | {engine} | {_best(hybrids)} | {_best(ensembles)} "
            f"| {oracle} |"
        )
    lines.append("")
    for v in hypothesis_verdicts(list(rows)).values():
        lines.append(f"- **{v.name}: {v.verdict}.**")
        # the parts' verdicts (the report has the notes on the floor beside them)
        lines += [f"  - {line}" for line in v.evidence if line.startswith(VERDICTS)]
    return "\n".join(lines) + "\n"


def write_summary(rows: Sequence[ResultRow], folder: str | Path) -> Path:
    """Write ``folder/summary.md``; returns its path."""
    path = Path(folder) / SUMMARY_FILE
    path.write_text(summary_markdown(rows))
    return path
