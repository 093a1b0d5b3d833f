"""The verdicts on the paper's hypotheses H1-H3 from a table's rows, and their evidence.

The hypotheses are tested in the realistic world only (:func:`hypothesis_verdicts`):

- H1 on each P1 block with rows (``P1-polyflap``, ``P1-box``, ``P1-cylinder``;
  :func:`p1_blocks`): each of :data:`evaluation.paper.H1_MODELS` below the engine; no P1
  block with rows: ``missing``;
- H2 on ``P2``; H3 on ``P3`` and ``P3B``.

Verdicts (:func:`verdict`): "a below b" is

- ``held`` when ``b.norm - a.norm > z * sqrt(a.norm_se**2 + b.norm_se**2)``;
- ``not held`` when ``a.norm - b.norm > z * sqrt(...)`` (the reverse, beyond the errors);
- ``inconclusive`` otherwise;
- ``missing`` when either row is absent or has no finite error (a failed or not-run job).

The combined standard error treats the two rows as independent. Both are scored on the
same test pushes, so their errors are positively correlated and the true standard error
of the difference is smaller: the rule is conservative (it says ``inconclusive`` more
often than a paired test would). ``z = 2`` by default.

A hypothesis of several parts (:func:`combine`): any part ``not held`` -> ``not held``;
else any part ``missing`` -> ``missing``; else all parts ``held`` -> ``held``; else
``inconclusive``.

The oracle (the world's own physics from a predictor's information) is the floor below
which no error can be asked: :func:`excess_over_floor` measures each predictor above it.
Rows are indexed by block and model (:func:`row_index`); the convergence block's rows
(several per predictor) enter no verdict.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

from evaluation import blocks
from evaluation.blocks import ENGINE, ORACLE, REALISTIC
from evaluation.paper import (
    H1_MODELS,
    KDEF_G,
    KDEF_GA,
    KDEF_GAE,
    MATCH_FACTOR,
    PHYSX,
    STATEMENTS,
    paper_table4,
)
from evaluation.results import ResultRow

__all__ = [
    "HELD",
    "INCONCLUSIVE",
    "MISSING",
    "NOT_HELD",
    "NOT_RUN",
    "VERDICTS",
    "FailedJobs",
    "Verdict",
    "absent_text",
    "combine",
    "engine_at_floor",
    "excess_over_floor",
    "format_norm",
    "hypothesis_verdicts",
    "p1_blocks",
    "row_index",
    "verdict",
]

HELD, NOT_HELD, INCONCLUSIVE, MISSING = "held", "not held", "inconclusive", "missing"
VERDICTS = (HELD, NOT_HELD, INCONCLUSIVE, MISSING)
"""The four verdicts, as :func:`verdict` and :class:`Verdict` spell them."""

NOT_RUN = "—, not run"
"""How a row that is absent without a recorded failure reads."""

FailedJobs = Mapping[str, str] | Mapping[tuple[str, str], str] | Mapping[str | tuple[str, str], str]
"""Failed jobs: model label (every block) or ``(block, model)`` -> error text."""

_H2_BLOCK = "P2"
_H3_BLOCKS = ("P3", "P3B")


@dataclass(frozen=True)
class Verdict:
    """The verdict on one hypothesis.

    Attributes:
        name: ``"H1"``, ``"H2"`` or ``"H3"``.
        verdict: one of :data:`VERDICTS`, the parts combined by :func:`combine`.
        evidence: one line per part: its verdict and the numbers behind it.
        statement: the hypothesis in the paper's words, where it stands, and what was
            tested.
    """

    name: str
    verdict: str
    evidence: tuple[str, ...]
    statement: str = ""


def _finite(row: ResultRow | None) -> bool:
    return row is not None and math.isfinite(row.norm)


def _below(a_norm: float, a_se: float, b_norm: float, b_se: float, z: float) -> str:
    """Is ``a_norm`` below ``b_norm`` beyond ``z`` combined standard errors?"""
    se = math.sqrt(a_se**2 + b_se**2)  # NaN se: both tests fail -> inconclusive
    if b_norm - a_norm > z * se:
        return HELD
    if a_norm - b_norm > z * se:
        return NOT_HELD
    return INCONCLUSIVE


def verdict(a: ResultRow | None, b: ResultRow | None, *, z: float = 2.0) -> str:
    """Whether ``a``'s normalised error is below ``b``'s, beyond the standard errors.

    Args:
        a: the row claimed lower (``None``: absent).
        b: the row claimed higher (``None``: absent).
        z: how many combined standard errors ``sqrt(a.norm_se**2 + b.norm_se**2)`` the
            difference must exceed.

    Returns:
        ``"held"`` (``b.norm - a.norm > z * se``), ``"not held"`` (``a.norm - b.norm >
        z * se``), ``"inconclusive"`` (neither) or ``"missing"`` (a row is absent or its
        error is not finite).
    """
    if a is None or b is None or not (_finite(a) and _finite(b)):
        return MISSING
    return _below(a.norm, a.norm_se, b.norm, b.norm_se, z)


def combine(verdicts: Iterable[str]) -> str:
    """The verdict of a hypothesis from those of its parts.

    Any part ``not held`` -> ``not held`` (one refuted part refutes the whole, whatever
    is missing); else any ``missing`` -> ``missing``; else all ``held`` -> ``held``; else
    ``inconclusive``.

    Raises:
        ValueError: for no parts, or a text that is not one of :data:`VERDICTS`.
    """
    parts = list(verdicts)
    if not parts:
        raise ValueError("a hypothesis needs at least one part")
    unknown = sorted(set(parts) - set(VERDICTS))
    if unknown:
        raise ValueError(f"unknown verdicts {unknown}; valid: {list(VERDICTS)}")
    if NOT_HELD in parts:
        return NOT_HELD
    if MISSING in parts:
        return MISSING
    return HELD if all(p == HELD for p in parts) else INCONCLUSIVE


def row_index(rows: Iterable[ResultRow]) -> dict[tuple[str, str], ResultRow]:
    """``{(block, model): row}`` of every block but the convergence one.

    A convergence block (:attr:`evaluation.blocks.Experiment.curve`) has several rows per
    predictor, one per training-set size: they are left out. Elsewhere two rows of one
    cell would make a verdict ambiguous.

    Raises:
        ValueError: for a row of a block that is not in :data:`evaluation.blocks.EXPERIMENTS`
            (naming the valid ones), or two rows of one block and model.
    """
    index: dict[tuple[str, str], ResultRow] = {}
    for row in rows:
        if blocks.block(row.experiment).curve:
            continue
        key = (row.experiment, row.model)
        if key in index:
            raise ValueError(
                f"two rows for {row.model} in {row.experiment}; give one row per cell "
                "(mean_over_seeds combines the rows of several seeds)"
            )
        index[key] = row
    return index


def p1_blocks(rows: Iterable[ResultRow]) -> list[str]:
    """The realistic P1 blocks (those with a ``p1_object``) that ``rows`` have, in order.

    Raises:
        ValueError: for a row of an unknown block, naming the valid ones.
    """
    names = []
    for row in rows:
        exp = blocks.block(row.experiment)
        if exp.p1_object is not None and exp.world == REALISTIC:
            names.append(row.experiment)
    return blocks.ordered(names)


def _failure(failed: FailedJobs | None, experiment: str, model: str) -> str | None:
    if not failed:
        return None
    jobs = cast(Mapping[Any, str], failed)  # a mapping's key type is invariant
    text = jobs.get((experiment, model), jobs.get(model))
    if text is None:
        return None
    # one short line: it goes into a table cell
    first = " ".join(str(text).split()) or "no message"
    return first if len(first) <= 100 else first[:99] + "…"


def absent_text(failed: FailedJobs | None, experiment: str, model: str) -> str:
    """How an absent row of ``model`` in block ``experiment`` reads.

    Returns:
        ``"failed: <error>"`` (the error on one line, at most 100 characters) if
        ``failed`` names the job, else :data:`NOT_RUN`.
    """
    reason = _failure(failed, experiment, model)
    return NOT_RUN if reason is None else f"failed: {reason}"


def format_norm(row: ResultRow) -> str:
    """A row's normalised error and its standard error: ``"0.150 ± 0.010"``."""
    return f"{row.norm:.3f} ± {row.norm_se:.3f}"


def _why_missing(
    pairs: Iterable[tuple[str, ResultRow | None]], experiment: str, failed: FailedJobs | None
) -> str:
    """What is wrong with the rows of ``pairs`` (model, row) that give no number."""
    return "; ".join(
        f"{m}: {'no finite error' if r is not None else absent_text(failed, experiment, m)}"
        for m, r in pairs
        if not _finite(r)
    )


def _part(
    index: Mapping[tuple[str, str], ResultRow],
    experiment: str,
    a: str,
    b: str,
    z: float,
    failed: FailedJobs | None,
) -> tuple[str, str]:
    """The verdict on ``a`` below ``b`` in ``experiment`` and its evidence line."""
    ra, rb = index.get((experiment, a)), index.get((experiment, b))
    result = verdict(ra, rb, z=z)
    if result == MISSING:
        why = _why_missing(((a, ra), (b, rb)), experiment, failed)
        return result, f"{result}: {experiment} {a} below {b}: {why}"
    assert ra is not None and rb is not None
    se = math.hypot(ra.norm_se, rb.norm_se)
    return result, (
        f"{result}: {experiment} {a} below {b}: {format_norm(ra)} vs {format_norm(rb)} "
        f"(difference {rb.norm - ra.norm:+.3f}, {z:g} x combined se {z * se:.3f})"
    )


def _match_part(
    index: Mapping[tuple[str, str], ResultRow],
    experiment: str,
    a: str,
    factor: float,
    z: float,
    failed: FailedJobs | None,
) -> tuple[str, str]:
    """The verdict on ``a``'s error at most ``factor`` x the engine's, and its line."""
    ra, re = index.get((experiment, a)), index.get((experiment, ENGINE))
    what = f"{experiment} {a} at most {factor:g} x {ENGINE}"
    if ra is None or re is None or not (_finite(ra) and _finite(re)):
        why = _why_missing(((a, ra), (ENGINE, re)), experiment, failed)
        return MISSING, f"{MISSING}: {what}: {why}"
    bound, bound_se = factor * re.norm, factor * re.norm_se
    result = _below(ra.norm, ra.norm_se, bound, bound_se, z)
    se = math.hypot(ra.norm_se, bound_se)
    return result, (
        f"{result}: {what}: {format_norm(ra)} vs {factor:g} x {format_norm(re)} = "
        f"{bound:.3f} (difference {bound - ra.norm:+.3f}, {z:g} x combined se {z * se:.3f})"
    )


def excess_over_floor(
    rows: Sequence[ResultRow], experiment: str = "P1-box"
) -> list[tuple[str, float, float, float | None]]:
    """Each predictor's normalised error above the oracle floor in block ``experiment``.

    The oracle is the world's own physics from a predictor's information: what no
    predictor can be expected to beat. The engine's excess is the yardstick of H1's
    "about one third of the engine's error": the paper's floor (real objects) is unknown.

    Args:
        rows: a table's rows (those of other blocks are ignored).
        experiment: the block, e.g. ``"P1-box"``.

    Returns:
        ``(model, excess, excess_se, ratio)`` per non-oracle row of ``experiment`` in the
        order given: ``excess = norm - oracle.norm``, ``excess_se = sqrt(se**2 +
        oracle_se**2)``, ``ratio = excess / engine's excess`` (``None`` without an engine
        row or if the engine's excess is not positive). Empty without an oracle row.
    """
    index = row_index(r for r in rows if r.experiment == experiment)
    oracle = index.get((experiment, ORACLE))
    if not _finite(oracle):
        return []
    assert oracle is not None
    engine = index.get((experiment, ENGINE))
    engine_excess = engine.norm - oracle.norm if _finite(engine) and engine else None
    out = []
    for (_, model), row in index.items():
        if model == ORACLE:
            continue
        excess = row.norm - oracle.norm
        ratio = excess / engine_excess if engine_excess and engine_excess > 0 else None
        out.append((model, excess, math.hypot(row.norm_se, oracle.norm_se), ratio))
    return out


def engine_at_floor(
    index: Mapping[tuple[str, str], ResultRow], experiment: str, z: float
) -> str | None:
    """A note if the engine's error in ``experiment`` is within ``z`` se of the oracle's.

    Args:
        index: :func:`row_index`'s rows.
        experiment: the block.
        z: standard errors (combined, as in :func:`verdict`) the two may differ by.

    Returns:
        The note, or ``None`` if they differ by more, or either row is absent or has no
        finite error.
    """
    engine, oracle = index.get((experiment, ENGINE)), index.get((experiment, ORACLE))
    if engine is None or oracle is None or not (_finite(engine) and _finite(oracle)):
        return None
    if abs(engine.norm - oracle.norm) > z * math.hypot(engine.norm_se, oracle.norm_se):
        return None
    return (
        f"{experiment}: {ENGINE} {format_norm(engine)} is within {z:g} standard errors of "
        f"the {ORACLE}'s {format_norm(oracle)}: the engine is the world's own physics "
        "here, a stricter yardstick than the paper's PhysX on real objects"
    )


def _h1_floor_lines(rows: Sequence[ResultRow], block: str, z: float) -> list[str]:
    """H1's context in ``block``: the excess over the floor of the engine and the models."""
    excess = {m: (e, se, r) for m, e, se, r in excess_over_floor(rows, block)}
    if not excess:
        return [f"no {ORACLE} row in {block}: no floor to measure the excess over"]
    lines = []
    if ENGINE in excess:
        e, se, _ = excess[ENGINE]
        lines.append(
            f"{ENGINE}'s excess over the {ORACLE} floor in {block}: {e:+.3f} ± {se:.3f}"
            + (" (the engine is as good as the world's own physics)" if e <= z * se else "")
        )
    for model in H1_MODELS:
        if model in excess:
            e, se, ratio = excess[model]
            share = "" if ratio is None else f", {ratio:.2f} x the engine's"
            lines.append(f"{block} {model}'s excess over the floor: {e:+.3f} ± {se:.3f}{share}")
    obj = blocks.block(block).p1_object
    table4 = paper_table4()
    if obj is not None and KDEF_GA in table4 and obj in table4[KDEF_GA] and PHYSX in table4:
        learned, physx = table4[KDEF_GA][obj][0], table4[PHYSX][obj][0]
        lines.append(
            f"paper (Table 4, real {obj}, floor unknown): {KDEF_GA} {learned:.3f} / PhysX "
            f"{physx:.3f} = {learned / physx:.2f}"
        )
    return lines


def hypothesis_verdicts(
    rows: Sequence[ResultRow],
    *,
    z: float = 2.0,
    match_factor: float = MATCH_FACTOR,
    failed: FailedJobs | None = None,
) -> dict[str, Verdict]:
    """The verdicts on H1, H2 and H3 from the rows of the blocks (realistic world only).

    - H1 (each realistic P1 block with rows, :func:`p1_blocks`): each of
      :data:`evaluation.paper.H1_MODELS` below the engine; ``missing`` if no P1 block has
      rows.
    - H2 (``P2``): ``KDEF-GAq`` below ``KDEF-Gq`` and ``KDEF-GAEq`` below ``KDEF-GAq``.
    - H3 (``P3`` and ``P3B`` each): ``KDEF-GAEq`` and ``KDEF-GAq`` below ``KDEF-Gq``, and
      ``KDEF-GAEq`` at most ``match_factor`` x the engine's error.

    Ideal blocks (``*-ideal``), P1U and the convergence rows (``P1C-box``) enter no
    verdict. Each part is a :func:`verdict` at ``z``; the parts combine by
    :func:`combine`.

    Args:
        rows: a table's rows: one per block and predictor, but for the convergence rows.
        z: standard errors a difference must exceed.
        match_factor: H3's allowance over the engine's error.
        failed: failed jobs (model, or ``(block, model)`` -> error text), named in the
            evidence of a missing part.

    Returns:
        ``{"H1": ..., "H2": ..., "H3": ...}``.

    Raises:
        ValueError: for a row of an unknown block, or two rows of a block other than the
            convergence one that share a model.
    """
    index = row_index(rows)
    h1_blocks = p1_blocks(rows)
    h1 = [_part(index, b, m, ENGINE, z, failed) for b in h1_blocks for m in H1_MODELS]
    if not h1:
        h1 = [(MISSING, f"{MISSING}: no P1 block (P1-polyflap, P1-box, P1-cylinder) has rows")]
    parts: dict[str, list[tuple[str, str]]] = {
        "H1": h1,
        "H2": [
            _part(index, _H2_BLOCK, KDEF_GA, KDEF_G, z, failed),
            _part(index, _H2_BLOCK, KDEF_GAE, KDEF_GA, z, failed),
        ],
        "H3": [
            part
            for exp in _H3_BLOCKS
            for part in (
                _part(index, exp, KDEF_GAE, KDEF_G, z, failed),
                _part(index, exp, KDEF_GA, KDEF_G, z, failed),
                _match_part(index, exp, KDEF_GAE, match_factor, z, failed),
            )
        ],
    }
    extra = {
        "H1": [line for b in h1_blocks for line in _h1_floor_lines(rows, b, z)],
        "H2": [],
        "H3": [line for exp in _H3_BLOCKS if (line := engine_at_floor(index, exp, z))],
    }
    out = {}
    for name, found in parts.items():
        statement = STATEMENTS[name]
        if name == "H3" and match_factor != MATCH_FACTOR:
            statement = statement.replace(f"{MATCH_FACTOR:g} x", f"{match_factor:g} x")
        out[name] = Verdict(
            name=name,
            verdict=combine(v for v, _ in found),
            evidence=tuple(line for _, line in found) + tuple(extra[name]),
            statement=statement,
        )
    return out
