"""REPORT.md: our results beside the paper's, and the verdicts on its hypotheses H1-H3.

:func:`write_report` writes ``out/REPORT.md`` from a table's rows: per experiment
(:data:`evaluation.blocks.GROUPS`) a table of our rows for each of its blocks, the
paper's claim (:data:`evaluation.paper.PAPER_CLAIMS`) beside it and, for a P1 block, its
Table 4 column; then the verdict on each hypothesis
(:func:`evaluation.verdicts.hypothesis_verdicts`) with the numbers behind it, and per P1
block the table of each predictor's error above the oracle floor
(:func:`evaluation.verdicts.excess_over_floor`). A row that was expected but is absent
is shown as ``—, not run`` (or ``failed: <error>``), never dropped.

- An ideal block (``P2-ideal``, ``P3-ideal``), where the tuned engine *is* the world, is
  a second table of its experiment, a noise-free check of the learned models, never used
  for a verdict (a PyBullet row there reads ``PyBullet (= the world)``);
- the convergence block (``P1C-box``: several rows per predictor that differ in
  ``n_train``) is drawn by :func:`evaluation.figures.convergence_plot` and left out of
  the tables and verdicts.

The paper's numbers are on real objects, ours in simulation, and the paper's engine is
PhysX, ours PyBullet: the report compares orderings and ratios, not absolute values.
Blocks, their titles and order come from :mod:`evaluation.blocks`, the paper's numbers
from :mod:`evaluation.paper`, the statistics from :mod:`evaluation.verdicts`; this
module only renders.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from evaluation import blocks
from evaluation.beyond import beyond_the_paper_lines
from evaluation.blocks import ENGINE, EXPERIMENTS, GROUP_TITLES, IDEAL, ORACLE
from evaluation.paper import (
    MATCH_FACTOR,
    PAPER_CLAIMS,
    Table4,
    paper_name,
    paper_table4,
    table4_ratio,
)
from evaluation.results import ResultRow
from evaluation.verdicts import (
    FailedJobs,
    absent_text,
    engine_at_floor,
    excess_over_floor,
    format_norm,
    hypothesis_verdicts,
    p1_blocks,
    row_index,
)

__all__ = ["DEFAULT_WORLD", "ExpectedModels", "write_report"]

DEFAULT_WORLD = (
    "PyBullet simulation. The main tables and every verdict are of the realistic world "
    "(an offset centre of mass, anisotropic friction, a per-push friction draw, tracking "
    "noise), which the tuned engine knows only nominally; the ideal-world tables "
    "(blocks ending in -ideal), where the tuned engine is the world, are a noise-free "
    "check of the learned models"
)
"""The world of the runner's rows, as the report states it."""


ExpectedModels = Sequence[str] | Mapping[str, Sequence[str]]
"""Expected predictors: one list for every block, or one per block."""


def _percent(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.1f}%"


_IDEAL_NOTE = (
    "Ideal world: the tuned {engine} engine *is* the world here, so this table is a "
    "noise-free check of the learned models (how well they transfer when the data are "
    "exact), not a test of the paper's claims; no verdict uses it."
)


def _block_section(
    block: str,
    rows: Mapping[str, ResultRow],
    models: Sequence[str],
    failed: FailedJobs | None,
    table4: Table4,
    z: float,
) -> list[str]:
    """The table of one block's rows (``rows``: model -> row), its notes below it."""
    exp = blocks.block(block)
    ideal = exp.world == IDEAL
    lines = [f"### {block}: {exp.subtitle}", ""]
    if ideal:
        lines += [_IDEAL_NOTE.format(engine=ENGINE), ""]
    objects = {o for by_object in table4.values() for o in by_object}
    obj = exp.p1_object if not ideal else None
    paper_col = obj if obj in objects else None
    head = "| predictor | E_av^norm | E_av (mm) | penetration > 3 mm | finger inside | kept still |"
    if paper_col is not None:
        head += f" paper, Table 4 (real {paper_col}) |"
    lines += [head, "|" + " --- |" * (head.count("|") - 1)]
    for model in models:
        row = rows.get(model)
        if row is None:
            cells = [absent_text(failed, block, model), "", "", "", ""]
        else:
            cells = [
                format_norm(row),
                f"{row.avg_mm:.1f} ± {row.avg_se_mm:.1f}",
                _percent(row.penetration_fraction),
                _percent(row.finger_inside_fraction),
                _percent(row.kept_still_fraction),
            ]
        if paper_col is not None:
            paper = table4.get(paper_name(model), {}).get(paper_col)
            cells.append(
                "—" if paper is None else f"{paper[0]:.3f} ± {paper[1]:.3f} ({paper_name(model)})"
            )
        label = f"{model} (= the world)" if ideal and model == ENGINE else model
        lines.append(f"| {label} | " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    if not ideal and engine_at_floor({(block, m): r for m, r in rows.items()}, block, z):
        lines += [
            "",
            f"Here {ENGINE}'s error is within {z:g} standard errors of the {ORACLE}'s: "
            "the tuned engine is as good as the world's own physics, so no predictor "
            "can beat it; the rows compare the learned models with each other.",
        ]
    return lines + [""]


def _models_of(
    block: str,
    index: Mapping[tuple[str, str], ResultRow],
    expected: ExpectedModels | None,
) -> list[str]:
    """The rows of ``block``'s table: the expected models, then any other with a row.

    Without ``expected`` (or a mapping that does not name ``block``): the models with a
    row in any block of ``block``'s experiment, or in any block if it has none.
    """
    have = [m for (e, m) in index if e == block]
    if expected is None or (isinstance(expected, Mapping) and block not in expected):
        group = [m for (e, m) in index if blocks.block(e).group == blocks.block(block).group]
        base = group or [m for (_, m) in index]
    elif isinstance(expected, Mapping):
        base = list(expected[block])
    else:
        base = list(expected)
    return list(dict.fromkeys([*base, *have]))


def _floor_table(rows: Sequence[ResultRow], block: str, table4: Table4) -> list[str]:
    """H1's table of the excess over the oracle floor in the P1 block ``block``."""
    excess = excess_over_floor(rows, block)
    obj = blocks.block(block).p1_object
    lines = [f"### H1: excess over the oracle floor ({block})", ""]
    if not excess:
        return lines + [f"No {ORACLE} row in {block} (not run or failed): no floor.", ""]
    by_model = {r.model: r for r in rows if r.experiment == block}
    paper_head = f"paper (Table 4, {obj}): E / PhysX's" if obj else "paper: E / PhysX's"
    lines += [
        f"The {ORACLE} (the world's own physics from a predictor's information) scores "
        f"{format_norm(by_model[ORACLE])}: no predictor can be expected below it. Excess = "
        f"E_av^norm − {ORACLE}'s, ± sqrt(se² + {ORACLE} se²); the paper's real-world floor "
        "is unknown (taken as 0 in its column).",
        "",
        f"| predictor | E_av^norm | excess over the floor | excess / engine's excess | "
        f"{paper_head} |",
        "| --- | --- | --- | --- | --- |",
    ]
    for model, e, se, ratio in excess:
        paper = None if obj is None else table4_ratio(table4, model, obj)
        lines.append(
            f"| {model} | {format_norm(by_model[model])} | {e:+.3f} ± {se:.3f} | "
            f"{'—' if ratio is None else f'{ratio:.2f}'} | "
            f"{'—' if paper is None else f'{paper:.2f}'} |"
        )
    return lines + [""]


def _figure_lines(figures: Sequence[str | Path], out: Path) -> list[str]:
    """Markdown image links of ``figures`` (relative to ``out`` when inside it)."""
    lines = ["## Figures", ""]
    for fig in figures:
        path = Path(fig)
        try:
            link = os.path.relpath(path, out)
        except ValueError:  # another drive
            link = str(path)
        lines += [f"![{path.stem}]({Path(link).as_posix()})", ""]
    return lines


def write_report(
    rows: Sequence[ResultRow],
    out_dir: str | Path,
    *,
    title: str,
    world: str = DEFAULT_WORLD,
    expected_models: ExpectedModels | None = None,
    experiments: Sequence[str] | None = None,
    failed: FailedJobs | None = None,
    z: float = 2.0,
    match_factor: float = MATCH_FACTOR,
    figures: Sequence[str | Path] = (),
) -> Path:
    """Write ``out_dir/REPORT.md``: our rows beside the paper's, and H1-H3's verdicts.

    Args:
        rows: one row per block and predictor (the convergence block's rows, several per
            predictor, are left out of the tables: they are for
            :func:`evaluation.figures.convergence_plot`).
        out_dir: where ``REPORT.md`` goes (created if needed).
        title: the report's heading.
        world: what world our rows come from, as the report states it.
        expected_models: the predictors each block should have a row of, in the tables'
            order (the runner's: the preset's models and ``"oracle"``): one list for every
            block, or a mapping block -> list. An absent one is marked ``—, not run`` or
            ``failed: ...``. Default (and for a block a mapping does not name): every
            model with a row in a block of the same experiment (its ``group``), else in
            any block. A model with a row but not listed follows them.
        experiments: the blocks to report, in order (grouped by experiment in the order
            of their first block). Default: every block of
            :data:`evaluation.blocks.EXPERIMENTS` (a block not run shows its cells as not
            run). The convergence block is never tabled.
        failed: failed jobs: model label (every block it has no row in) or
            ``(block, model)`` -> error text.
        z: standard errors a difference must exceed (:func:`evaluation.verdicts.verdict`).
        match_factor: H3's allowance over the engine's error.
        figures: image files (e.g. :func:`evaluation.figures.write_figures`'s) linked at
            the end of the report, relative to ``out_dir``.

    Returns:
        The path of ``REPORT.md``.

    Raises:
        ValueError: for a row or an ``experiments`` name of an unknown block (naming the
            valid ones), or if two rows share a block (other than the convergence one)
            and a model.
    """
    index = row_index(rows)
    out = Path(out_dir)
    if experiments is None:
        experiments = list(EXPERIMENTS)
    names = [b for b in dict.fromkeys(experiments) if not blocks.block(b).curve]
    verdicts = hypothesis_verdicts(rows, z=z, match_factor=match_factor, failed=failed)
    table4 = paper_table4()
    convergence = blocks.ordered(r.experiment for r in rows if blocks.block(r.experiment).curve)
    lines = [
        f"# {title}",
        "",
        f"Ours: {world}. The engine is PyBullet, tuned on the training pushes. The paper's: "
        "real objects (Table 4, Figs. 14 and 16), its engine PhysX. Compare orderings and "
        "ratios, not absolute values. E_av^norm is the mean ± standard error over the "
        "test pushes.",
        "",
    ]
    if convergence:
        lines += [
            f"The convergence rows ({', '.join(convergence)}: one per predictor and "
            "training-set size) are in the convergence figure, not in the tables.",
            "",
        ]
    lines += [
        "## Verdicts",
        "",
        f'A part "a below b" is *held* when b − a > {z:g} x sqrt(se_a² + se_b²), *not '
        "held* when a − b exceeds it, *inconclusive* otherwise, *missing* when a row is "
        "absent (a failed or not-run job). The standard errors are over the test pushes "
        "and treated as independent (the rows share the pushes: conservative). A "
        "hypothesis is *not held* if any part is, else *missing* if any part is, else "
        "*held* if all parts are, else *inconclusive*. Only realistic-world blocks enter "
        "a verdict.",
        "",
    ]
    lines += [f"- **{v.name}: {v.verdict}**" for v in verdicts.values()]
    lines.append("")
    for group in dict.fromkeys(blocks.block(b).group for b in names):
        lines += [f"## {GROUP_TITLES.get(group, group)}", ""]
        said: set[tuple[str, str, str]] = set()
        for block in (b for b in names if blocks.block(b).group == group):
            by_model = {m: r for (e, m), r in index.items() if e == block}
            models = _models_of(block, index, expected_models)
            lines += _block_section(block, by_model, models, failed, table4, z)
            claim = PAPER_CLAIMS.get(block)
            if claim is not None and (claim.source, claim.conditions, claim.claim) not in said:
                said.add((claim.source, claim.conditions, claim.claim))
                lines += [f"Paper ({claim.source}; {claim.conditions}): {claim.claim}.", ""]
    lines += ["## Hypotheses", ""]
    for v in verdicts.values():
        lines += [f"### {v.name}: {v.verdict}", "", f"{v.name}: {v.statement}.", ""]
        lines += [f"- {line}" for line in v.evidence] + [""]
    lines += beyond_the_paper_lines(rows, z=z)
    for block in p1_blocks(rows):
        lines += _floor_table(rows, block, table4)
    if figures:
        lines += _figure_lines(figures, out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "REPORT.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path
