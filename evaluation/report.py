"""REPORT.md: our results beside the paper's, and verdicts on its hypotheses H1-H3.

The rows come in *blocks* (:data:`BLOCKS`): one of the paper's experiments on one object
in one world, named ``<experiment>[-<object or start>][-ideal]`` (:func:`paper_group`,
:func:`block_world`, :func:`p1_object`):

- ``P1-polyflap``, ``P1-box``, ``P1-cylinder``: P1 action interpolation on each object of
  the paper's Table 4, whose column stands beside our rows (a plain ``P1``, the name of
  older tables, is the box);
- ``P1U-upright``, ``P1U-side``: P1 of the cylinder on uneven terrain, started upright
  or on its side (the paper's Figs. 11 and 12: simulated, no numbers in Table 4);
- ``P2`` (action transfer), ``P3`` (shape transfer P3.A) and ``P3B`` (P3.B);
- ``P2-ideal``, ``P3-ideal``: P2 and P3 in the ideal world, where the tuned engine *is*
  the world: a noise-free check of the learned models, shown as a second table of the
  experiment and never used for a verdict (a PyBullet row there reads
  ``PyBullet (= the world)``);
- ``P1C-box``: the convergence curve (P1 of the box, one fold, growing training sets:
  several rows per predictor that differ in ``n_train``). Its rows are drawn by
  :func:`evaluation.figures.convergence_plot` and left out of the tables and verdicts
  here (:func:`is_convergence`).

:func:`write_report` writes ``out/REPORT.md``: per experiment a table of our rows for
each of its blocks, the paper's claim (:data:`PAPER_CLAIMS`) beside it; then the verdict
on each hypothesis (:func:`hypothesis_verdicts`) with the numbers behind it, and per P1
block the table of each predictor's error above the oracle floor. A row that was
expected but is absent is shown as ``—, not run`` (or ``failed: <error>``), never
dropped.

The paper's numbers are on real objects, ours in simulation, and the paper's engine is
PhysX, ours PyBullet: the report compares orderings and ratios, not absolute values.

The hypotheses are tested in the realistic world only:

- H1 on each P1 block with rows (``P1-polyflap``, ``P1-box``, ``P1-cylinder``): each of
  :data:`H1_MODELS` below the engine; no P1 block with rows: ``missing``;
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

``python -m evaluation report --table results/quick/table.csv`` writes the report of a
finished run and its figures (:mod:`evaluation.figures`) beside it (:func:`add_parser`,
:func:`main`).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any, cast

import numpy as np

from evaluation.results import TABLE_COLUMNS, ResultRow

__all__ = [
    "BLOCKS",
    "ENGINE",
    "H1_MODELS",
    "HELD",
    "IDEAL",
    "INCONCLUSIVE",
    "MATCH_FACTOR",
    "MISSING",
    "NOT_HELD",
    "ORACLE",
    "PAPER_CLAIMS",
    "REALISTIC",
    "VERDICTS",
    "PaperClaim",
    "Verdict",
    "add_parser",
    "block_title",
    "block_world",
    "combine",
    "excess_over_floor",
    "hypothesis_verdicts",
    "is_convergence",
    "main",
    "mean_over_seeds",
    "p1_blocks",
    "p1_object",
    "paper_group",
    "paper_name",
    "paper_table4",
    "read_table",
    "verdict",
    "write_report",
]

HELD, NOT_HELD, INCONCLUSIVE, MISSING = "held", "not held", "inconclusive", "missing"
VERDICTS = (HELD, NOT_HELD, INCONCLUSIVE, MISSING)
"""The four verdicts, as :func:`verdict` and :class:`Verdict` spell them."""

ENGINE = "PyBullet"
"""Label of the tuned physics engine's row (the paper's PhysX)."""
ORACLE = "oracle"
"""Label of the oracle row: the world's own physics from a predictor's information."""

KDEF_G, KDEF_GA, KDEF_GAE = "KDEF-Gq", "KDEF-GAq", "KDEF-GAEq"
# Gauss-quaternion: the paper's best parameterisation in P1 (Section 10.1.1), used in P2/P3
H1_MODELS = (KDEF_G, KDEF_GA, KDEF_GAE)
"""The learned predictors H1 compares with the engine on each P1 block."""

MATCH_FACTOR = 1.5
"""H3's "matched the accuracy of the physics simulator": KDEF-GAEq at most this times the
engine's error (beyond the standard errors)."""

BLOCKS: tuple[str, ...] = (
    "P1-polyflap",
    "P1-box",
    "P1-cylinder",
    "P1U-upright",
    "P1U-side",
    "P2",
    "P2-ideal",
    "P3",
    "P3-ideal",
    "P3B",
    "P1C-box",
)
"""The blocks (experiment x object x world) of a run, in the report's order."""

REALISTIC, IDEAL = "realistic", "ideal"
"""The two worlds of :func:`block_world`."""

_CONVERGENCE = "P1C"  # the prefix of the convergence blocks' names
_P1_ALIASES = {"P1": "box"}  # older tables' name of P1 -> its object

DEFAULT_WORLD = (
    "PyBullet simulation. The main tables and every verdict are of the realistic world "
    "(an offset centre of mass, anisotropic friction, a per-push friction draw, tracking "
    "noise), which the tuned engine knows only nominally; the ideal-world tables "
    "(blocks ending in -ideal), where the tuned engine is the world, are a noise-free "
    "check of the learned models"
)
"""The world of the runner's rows, as the report states it."""

_NOT_RUN = "—, not run"

Table4 = Mapping[str, Mapping[str, tuple[float, float]]]
"""The paper's Table 4 as :func:`paper_table4` gives it: predictor -> object -> (mean, se)."""

# our label -> the paper's Table 4 name: our LWPR is the paper's Euler LWPR, PyBullet
# stands where the paper's PhysX does
_PAPER_NAMES = {
    ENGINE: "PhysX",
    "LWPR-G": "LWPR-Ge",
    "LWPR-GA": "LWPR-GAe",
    "LWPR-GAE": "LWPR-GAEe",
}

_GROUP_TITLES = {
    "P1": "P1 action interpolation",
    "P1U": "P1 on uneven terrain (cylinder)",
    "P2": "P2 action transfer",
    "P3": "P3.A shape transfer",
    "P3B": "P3.B shape transfer",
    "P1C": "P1 convergence",
}

_TITLES = {
    "P1": "box, realistic world",
    "P1-polyflap": "polyflap, realistic world",
    "P1-box": "box, realistic world",
    "P1-cylinder": "cylinder, realistic world",
    "P1U-upright": "started upright, realistic world",
    "P1U-side": "started on its side, realistic world",
    "P2": "polyflap (L), base side -> other side, realistic world",
    "P2-ideal": "polyflap (L), base side -> other side, ideal world",
    "P3": "polyflap -> box, realistic world",
    "P3-ideal": "polyflap -> box, ideal world",
    "P3B": "box + cylinder -> double cylinder, realistic world",
    "P1C-box": "box, one fold, growing training sets, realistic world",
}


def paper_group(block: str) -> str:
    """The paper's experiment of ``block``: its name up to the first ``-``.

    ``"P1-box"`` -> ``"P1"``, ``"P1U-side"`` -> ``"P1U"``, ``"P2-ideal"`` -> ``"P2"``,
    ``"P3B"`` -> ``"P3B"``, ``"P1C-box"`` -> ``"P1C"``.
    """
    return block.split("-", 1)[0]


def block_world(block: str) -> str:
    """``"ideal"`` for a block whose name ends in ``-ideal``, else ``"realistic"``."""
    return IDEAL if block.endswith("-ideal") else REALISTIC


def is_convergence(block: str) -> bool:
    """Whether ``block`` is a convergence block (``P1C...``: figure only, no table)."""
    return block.startswith(_CONVERGENCE)


def p1_object(block: str) -> str | None:
    """The object of a P1 action-interpolation block, else ``None``.

    ``"P1-cylinder"`` -> ``"cylinder"``; the plain ``"P1"`` of older tables -> ``"box"``;
    ``"P1U-side"``, ``"P1C-box"`` and the transfer blocks -> ``None``.
    """
    if paper_group(block) != "P1":
        return None
    base = block.removesuffix("-ideal")
    if base in _P1_ALIASES:
        return _P1_ALIASES[base]
    return base.split("-", 1)[1] if "-" in base else None


def _ordered(blocks: Iterable[str]) -> list[str]:
    """``blocks`` without repeats, those of :data:`BLOCKS` first in its order."""
    unique = list(dict.fromkeys(blocks))
    rank = {b: i for i, b in enumerate(BLOCKS)}
    return sorted(unique, key=lambda b: (rank.get(b, len(BLOCKS)), unique.index(b)))


def p1_blocks(rows: Iterable[ResultRow]) -> list[str]:
    """The realistic P1 blocks (:func:`p1_object`) that ``rows`` have, in report order."""
    return _ordered(
        r.experiment
        for r in rows
        if p1_object(r.experiment) is not None and block_world(r.experiment) == REALISTIC
    )


def _short_title(block: str) -> str:
    return _TITLES.get(block, f"{block_world(block)} world")


def block_title(block: str) -> str:
    """A heading of ``block``: ``"P1-box: P1 action interpolation, box, realistic world"``."""
    group = _GROUP_TITLES.get(paper_group(block), paper_group(block))
    return f"{block}: {group}, {_short_title(block)}"


@dataclass(frozen=True)
class PaperClaim:
    """What the paper reports for one of our blocks.

    Attributes:
        experiment: our block's name (:data:`BLOCKS`).
        source: where in the paper (figure, table, section).
        conditions: the paper's objects, sizes and world for it.
        claim: what the paper states, in short.
        table4_object: the Table 4 column beside our rows, if the paper gives numbers.
    """

    experiment: str
    source: str
    conditions: str
    claim: str
    table4_object: str | None = None


_P1_SOURCE = "Table 4, Fig. 10, Section 10.1.1"
_P1_CONDITIONS = (
    "real {obj}, {n_train} training / {n_test} test pushes, 10-fold cross-validation; "
    "PhysX tuned per object by a 5 x 5 x 5 grid search (Table 2)"
)
_P1_CLAIM = (
    "the learned models almost always beat the physics engine, with about one third of "
    "its error; A or E give no advantage in interpolation"
)
_P1U_CLAIM = PaperClaim(
    "P1U-upright",
    "Fig. 11, Fig. 12, Sections 10.1 and 10.1.1",
    "simulated cylinder on a non-planar surface, 900 training / 100 test pushes from two "
    "starting positions (upright and on its side); only KDEF-GA with the Gauss-quaternion "
    "parameterisation, no numbers in Table 4",
    "the approach also learns predictive models of a cylinder in a variety of starting "
    "positions on an uneven surface: KDEF-GA correctly predicts both starting "
    "orientations over 150 steps, including flipping the object up and its rolling away "
    "once the finger loses contact",
)
_P2_CLAIM = PaperClaim(
    "P2",
    "Fig. 14, Fig. 15, Section 10.2.1",
    "L-shaped flap, 900 training pushes from one side, 100 test pushes from the other; "
    "simulation and real (the figure gives no numbers in the text)",
    "in simulation A or AE do not help KDE or LWPR, while KDEF's error falls "
    "significantly with them; KDEF-G lets the finger pass through the flap, KDEF-GA "
    "moves it but into the table, KDEF-GAE slides it along the table; on real objects "
    "the learned predictors slightly beat the engine",
)
_P3_CLAIM = PaperClaim(
    "P3",
    "Fig. 16, Fig. 17, Section 10.3.1 (P3.A)",
    "polyflap 900 training pushes, box 200 test pushes; simulation and real",
    "shape transfer occurs only with contact information and factoring (KDEF-GA, "
    "KDEF-GAE); global-only learners let the finger pass through the box; only "
    "KDEF-GAE is physically plausible, and KDEF-GAE matched the physics engine's "
    "accuracy",
)

PAPER_CLAIMS: dict[str, PaperClaim] = {
    **{
        f"P1-{obj}": PaperClaim(
            f"P1-{obj}",
            _P1_SOURCE,
            _P1_CONDITIONS.format(obj=obj, n_train=n_train, n_test=n_test),
            _P1_CLAIM,
            table4_object=obj,
        )
        for obj, n_train, n_test in (("polyflap", 700, 90), ("box", 400, 50), ("cylinder", 200, 25))
    },
    "P1U-upright": _P1U_CLAIM,
    "P1U-side": replace(_P1U_CLAIM, experiment="P1U-side"),
    "P2": _P2_CLAIM,
    "P2-ideal": replace(_P2_CLAIM, experiment="P2-ideal"),
    "P3": _P3_CLAIM,
    "P3-ideal": replace(_P3_CLAIM, experiment="P3-ideal"),
    "P3B": PaperClaim(
        "P3B",
        "Fig. 16, Fig. 17, Section 10.3.1 (P3.B)",
        "box 100 + cylinder 100 training pushes, double cylinder 100 test pushes; real",
        "KDEF-GAE slides the double cylinder along the table where KDEF-G and KDEF-GA sink "
        "it into the table; no other learner transfers; KDEF-GAE matched the physics "
        "engine's accuracy",
    ),
}
"""The paper's findings per block, beside which the report puts ours (an ideal block
shares its realistic twin's; the plain ``P1`` of older tables reads as ``P1-box``)."""


def _claim(block: str) -> PaperClaim | None:
    claim = PAPER_CLAIMS.get(block)
    if claim is None and block in _P1_ALIASES:
        claim = PAPER_CLAIMS.get(f"P1-{_P1_ALIASES[block]}")
    return claim


_STATEMENTS = {
    "H1": (
        "a modular learning approach can outperform physics engines for prediction of "
        "rigid body motion (Section 9.1.1; found with about one third of the engine's "
        "error, Section 10.1.1, Table 4, Fig. 10). Tested: each of "
        f"{', '.join(H1_MODELS)} below {ENGINE} on each P1 object with rows (P1-polyflap, "
        "P1-box, P1-cylinder; realistic world)"
    ),
    "H2": (
        "learned predictions can be transferred to novel actions (Section 9.1.2; "
        "factoring exploits the contact information, Section 10.2.1, Fig. 14). Tested: "
        f"{KDEF_GAE} < {KDEF_GA} < {KDEF_G} in P2 (realistic world)"
    ),
    "H3": (
        "learned predictions can be transferred to novel shapes (Section 9.1.3; only "
        "factoring plus contact information transfers, and KDEF-GAE matched the physics "
        "engine, Section 10.3.1, Fig. 16). Tested in P3 (P3.A) and P3B (realistic world): "
        f"{KDEF_GAE} and {KDEF_GA} below {KDEF_G}, and {KDEF_GAE} at most "
        f"{MATCH_FACTOR:g} x {ENGINE}'s error"
    ),
}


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


def _index(rows: Iterable[ResultRow]) -> dict[tuple[str, str], ResultRow]:
    """``{(experiment, model): row}`` of every block but the convergence ones.

    A convergence block (:func:`is_convergence`) has several rows per predictor, one per
    training-set size: they are left out. Elsewhere two rows of one cell would make a
    verdict ambiguous.
    """
    index: dict[tuple[str, str], ResultRow] = {}
    for row in rows:
        if is_convergence(row.experiment):
            continue
        key = (row.experiment, row.model)
        if key in index:
            raise ValueError(
                f"two rows for {row.model} in {row.experiment}; give one row per cell "
                "(mean_over_seeds combines the rows of several seeds)"
            )
        index[key] = row
    return index


FailedJobs = Mapping[str, str] | Mapping[tuple[str, str], str] | Mapping[str | tuple[str, str], str]
"""Failed jobs: model label (every experiment) or ``(experiment, model)`` -> error text."""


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


def _absent(failed: FailedJobs | None, experiment: str, model: str) -> str:
    """How an absent row reads: ``failed: <error>`` or ``—, not run``."""
    reason = _failure(failed, experiment, model)
    return _NOT_RUN if reason is None else f"failed: {reason}"


def _cell(row: ResultRow) -> str:
    return f"{row.norm:.3f} ± {row.norm_se:.3f}"


def _why_missing(
    pairs: Iterable[tuple[str, ResultRow | None]], experiment: str, failed: FailedJobs | None
) -> str:
    """What is wrong with the rows of ``pairs`` (model, row) that give no number."""
    return "; ".join(
        f"{m}: {'no finite error' if r is not None else _absent(failed, experiment, m)}"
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
        f"{result}: {experiment} {a} below {b}: {_cell(ra)} vs {_cell(rb)} "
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
        f"{result}: {what}: {_cell(ra)} vs {factor:g} x {_cell(re)} = {bound:.3f} "
        f"(difference {bound - ra.norm:+.3f}, {z:g} x combined se {z * se:.3f})"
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
    index = _index(r for r in rows if r.experiment == experiment)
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


_H2_BLOCK = "P2"
_H3_BLOCKS = ("P3", "P3B")


def hypothesis_verdicts(
    rows: Sequence[ResultRow],
    *,
    z: float = 2.0,
    match_factor: float = MATCH_FACTOR,
    failed: FailedJobs | None = None,
) -> dict[str, Verdict]:
    """The verdicts on H1, H2 and H3 from the rows of the blocks (realistic world only).

    - H1 (each realistic P1 block with rows, :func:`p1_blocks`): each of
      :data:`H1_MODELS` below the engine; ``missing`` if no P1 block has rows.
    - H2 (``P2``): ``KDEF-GAq`` below ``KDEF-Gq`` and ``KDEF-GAEq`` below ``KDEF-GAq``.
    - H3 (``P3`` and ``P3B`` each): ``KDEF-GAEq`` and ``KDEF-GAq`` below ``KDEF-Gq``, and
      ``KDEF-GAEq`` at most ``match_factor`` x the engine's error.

    Ideal blocks (``*-ideal``), P1U and the convergence rows (``P1C...``) enter no
    verdict. Each part is a :func:`verdict` at ``z``; the parts combine by
    :func:`combine`.

    Args:
        rows: a table's rows: one per block and predictor, but for the convergence rows.
        z: standard errors a difference must exceed.
        match_factor: H3's allowance over the engine's error.
        failed: failed jobs (model, or ``(experiment, model)`` -> error text), named in
            the evidence of a missing part.

    Returns:
        ``{"H1": ..., "H2": ..., "H3": ...}``.

    Raises:
        ValueError: if two rows of a block other than a convergence one share a model.
    """
    index = _index(rows)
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
        "H3": [line for exp in _H3_BLOCKS if (line := _engine_at_floor(index, exp, z))],
    }
    out = {}
    for name, found in parts.items():
        statement = _STATEMENTS[name]
        if name == "H3" and match_factor != MATCH_FACTOR:
            statement = statement.replace(f"{MATCH_FACTOR:g} x", f"{match_factor:g} x")
        out[name] = Verdict(
            name=name,
            verdict=combine(v for v, _ in found),
            evidence=tuple(line for _, line in found) + tuple(extra[name]),
            statement=statement,
        )
    return out


def _engine_at_floor(
    index: Mapping[tuple[str, str], ResultRow], experiment: str, z: float
) -> str | None:
    """A note if the engine's error is within ``z`` standard errors of the oracle's."""
    engine, oracle = index.get((experiment, ENGINE)), index.get((experiment, ORACLE))
    if engine is None or oracle is None or not (_finite(engine) and _finite(oracle)):
        return None
    if abs(engine.norm - oracle.norm) > z * math.hypot(engine.norm_se, oracle.norm_se):
        return None
    return (
        f"{experiment}: {ENGINE} {_cell(engine)} is within {z:g} standard errors of the "
        f"{ORACLE}'s {_cell(oracle)}: the engine is the world's own physics here, a "
        "stricter yardstick than the paper's PhysX on real objects"
    )


def _table4_ratio(table4: Table4, model: str, obj: str) -> float | None:
    """The paper's Table 4 error of ``model`` on ``obj`` over PhysX's, or ``None``."""
    paper = table4.get(paper_name(model), {}).get(obj)
    physx = table4.get("PhysX", {}).get(obj)
    return None if paper is None or physx is None else paper[0] / physx[0]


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
    obj = p1_object(block)
    table4 = paper_table4()
    if obj is not None and KDEF_GA in table4 and obj in table4[KDEF_GA] and "PhysX" in table4:
        learned, physx = table4[KDEF_GA][obj][0], table4["PhysX"][obj][0]
        lines.append(
            f"paper (Table 4, real {obj}, floor unknown): {KDEF_GA} {learned:.3f} / PhysX "
            f"{physx:.3f} = {learned / physx:.2f}"
        )
    return lines


def paper_table4() -> dict[str, dict[str, tuple[float, float]]]:
    """The paper's Table 4 (P1, real objects): predictor -> object -> (E_av^norm, se).

    Read from ``evaluation/paper_table4.csv`` (package data). Objects: ``polyflap``,
    ``box``, ``cylinder``; predictors as the paper names them (``PhysX`` its engine).
    """
    text = resources.files("evaluation").joinpath("paper_table4.csv").read_text()
    reader = csv.DictReader(line for line in text.splitlines() if line and line[0] != "#")
    names = reader.fieldnames or []
    objects = [c[: -len("_mean")] for c in names if c.endswith("_mean")]
    return {
        row["predictor"]: {o: (float(row[f"{o}_mean"]), float(row[f"{o}_se"])) for o in objects}
        for row in reader
    }


def paper_name(model: str) -> str:
    """The paper's name of our predictor ``model`` (``PyBullet`` -> ``PhysX``, ...)."""
    return _PAPER_NAMES.get(model, model)


_OPTIONAL_COLUMNS = frozenset({"kept_still_fraction", "n_train"})
"""Columns a table written before they existed lacks: NaN and ``-1`` (not recorded)."""


def read_table(path: str | Path) -> list[ResultRow]:
    """The rows of a ``table.csv`` (:func:`evaluation.results.write_table`).

    Warnings and tuned parameters are not in the file: they read as none. A column a
    table written before it existed lacks reads as not recorded: ``kept_still_fraction``
    as NaN, ``n_train`` as ``-1``.

    Raises:
        ValueError: if a required column is missing, naming the file.
    """
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        columns = set(reader.fieldnames or [])
    missing = [c for c in TABLE_COLUMNS if c not in columns and c not in _OPTIONAL_COLUMNS]
    if missing:
        raise ValueError(f"table {str(path)!r} lacks the columns {missing}")
    out = []
    for r in rows:

        def num(column: str, r: dict[str, str] = r) -> float:
            return float(r.get(column) or "nan")  # absent or empty: not recorded

        out.append(
            ResultRow(
                experiment=r["experiment"],
                model=r["model"],
                norm=num("norm"),
                norm_se=num("norm_se"),
                avg_mm=num("avg_mm"),
                avg_se_mm=num("avg_se_mm"),
                penetration_fraction=num("penetration_fraction"),
                table_penetration_fraction=num("table_penetration_fraction"),
                finger_penetration_fraction=num("finger_penetration_fraction"),
                finger_inside_fraction=num("finger_inside_fraction"),
                kept_still_fraction=num("kept_still_fraction"),
                n_pushes=int(r["n_pushes"]),
                n_train=int(r.get("n_train") or -1),
                seconds=num("seconds"),
            )
        )
    return out


_MEANS = (
    "norm",
    "avg_mm",
    "penetration_fraction",
    "table_penetration_fraction",
    "finger_penetration_fraction",
    "finger_inside_fraction",
    "kept_still_fraction",
)


def mean_over_seeds(by_model: Mapping[str, Mapping[int, ResultRow]]) -> list[ResultRow]:
    """One row per predictor from its rows over collection seeds (:mod:`evaluation.seeds`).

    The error is the mean over seeds and its standard error the seeds' spread
    (``std(ddof=1) / sqrt(n)``; one seed: that row's own); the fractions are means, the
    pushes and seconds sums, the warnings the union; ``n_train`` the seeds' common one
    (``-1`` if they differ).
    """
    out = []
    for model, by_seed in by_model.items():
        seeds = list(by_seed.values())
        if not seeds:
            continue
        mean = {name: float(np.mean([getattr(r, name) for r in seeds])) for name in _MEANS}
        n_train = {r.n_train for r in seeds}
        out.append(
            ResultRow(
                experiment=seeds[0].experiment,
                model=model,
                norm=mean["norm"],
                norm_se=_seed_se(seeds, "norm", "norm_se"),
                avg_mm=mean["avg_mm"],
                avg_se_mm=_seed_se(seeds, "avg_mm", "avg_se_mm"),
                penetration_fraction=mean["penetration_fraction"],
                table_penetration_fraction=mean["table_penetration_fraction"],
                finger_penetration_fraction=mean["finger_penetration_fraction"],
                finger_inside_fraction=mean["finger_inside_fraction"],
                kept_still_fraction=mean["kept_still_fraction"],
                n_pushes=sum(r.n_pushes for r in seeds),
                seconds=sum(r.seconds for r in seeds),
                n_train=n_train.pop() if len(n_train) == 1 else -1,
                warnings=tuple(sorted({w for r in seeds for w in r.warnings})),
            )
        )
    return out


def _seed_se(seeds: Sequence[ResultRow], name: str, own: str) -> float:
    """Standard error of field ``name`` over ``seeds``; one seed: its field ``own``."""
    if len(seeds) == 1:
        return float(getattr(seeds[0], own))
    values = [getattr(r, name) for r in seeds]
    return float(np.std(values, ddof=1) / math.sqrt(len(values)))


def _percent(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.1f}%"


ExpectedModels = Sequence[str] | Mapping[str, Sequence[str]]
"""Expected predictors: one list for every block, or one per block."""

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
    ideal = block_world(block) == IDEAL
    lines = [f"### {block}: {_short_title(block)}", ""]
    if ideal:
        lines += [_IDEAL_NOTE.format(engine=ENGINE), ""]
    objects = {o for by_object in table4.values() for o in by_object}
    obj = p1_object(block) if not ideal else None
    paper_col = obj if obj in objects else None
    head = "| predictor | E_av^norm | E_av (mm) | penetration > 3 mm | finger inside | kept still |"
    if paper_col is not None:
        head += f" paper, Table 4 (real {paper_col}) |"
    lines += [head, "|" + " --- |" * (head.count("|") - 1)]
    for model in models:
        row = rows.get(model)
        if row is None:
            cells = [_absent(failed, block, model), "", "", "", ""]
        else:
            cells = [
                _cell(row),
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
    if not ideal and _engine_at_floor({(block, m): r for m, r in rows.items()}, block, z):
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
        group = [m for (e, m) in index if paper_group(e) == paper_group(block)]
        base = group or [m for (_, m) in index]
    elif isinstance(expected, Mapping):
        base = list(expected[block])
    else:
        base = list(expected)
    return list(dict.fromkeys([*base, *have]))


def _floor_table(rows: Sequence[ResultRow], block: str, table4: Table4) -> list[str]:
    """H1's table of the excess over the oracle floor in the P1 block ``block``."""
    excess = excess_over_floor(rows, block)
    obj = p1_object(block)
    lines = [f"### H1: excess over the oracle floor ({block})", ""]
    if not excess:
        return lines + [f"No {ORACLE} row in {block} (not run or failed): no floor.", ""]
    by_model = {r.model: r for r in rows if r.experiment == block}
    paper_head = f"paper (Table 4, {obj}): E / PhysX's" if obj else "paper: E / PhysX's"
    lines += [
        f"The {ORACLE} (the world's own physics from a predictor's information) scores "
        f"{_cell(by_model[ORACLE])}: no predictor can be expected below it. Excess = "
        f"E_av^norm − {ORACLE}'s, ± sqrt(se² + {ORACLE} se²); the paper's real-world floor "
        "is unknown (taken as 0 in its column).",
        "",
        f"| predictor | E_av^norm | excess over the floor | excess / engine's excess | "
        f"{paper_head} |",
        "| --- | --- | --- | --- | --- |",
    ]
    for model, e, se, ratio in excess:
        paper = None if obj is None else _table4_ratio(table4, model, obj)
        lines.append(
            f"| {model} | {_cell(by_model[model])} | {e:+.3f} ± {se:.3f} | "
            f"{'—' if ratio is None else f'{ratio:.2f}'} | "
            f"{'—' if paper is None else f'{paper:.2f}'} |"
        )
    return lines + [""]


def _default_blocks(have: Sequence[str]) -> list[str]:
    """:data:`BLOCKS` (an old name with rows in place of its new one), then ``have``'s others."""
    blocks = list(BLOCKS)
    for old, obj in _P1_ALIASES.items():
        new = f"P1-{obj}"
        if old in have and new not in have:
            blocks[blocks.index(new)] = old
    return [*blocks, *(b for b in dict.fromkeys(have) if b not in blocks)]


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
        rows: one row per block and predictor (the convergence blocks' rows, several per
            predictor, are left out of the tables: they are for
            :func:`evaluation.figures.convergence_plot`).
        out_dir: where ``REPORT.md`` goes (created if needed).
        title: the report's heading.
        world: what world our rows come from, as the report states it.
        expected_models: the predictors each block should have a row of, in the tables'
            order (the runner's: the preset's models and ``"oracle"``): one list for every
            block, or a mapping block -> list. An absent one is marked ``—, not run`` or
            ``failed: ...``. Default (and for a block a mapping does not name): every
            model with a row in a block of the same experiment (:func:`paper_group`),
            else in any block. A model with a row but not listed follows them.
        experiments: the blocks to report, in order (grouped by experiment in the order
            of their first block). Default: :data:`BLOCKS` (a block not run shows its
            cells as not run), then any other with rows. Convergence blocks are never
            tabled.
        failed: failed jobs: model label (every block it has no row in) or
            ``(block, model)`` -> error text.
        z: standard errors a difference must exceed (:func:`verdict`).
        match_factor: H3's allowance over the engine's error.
        figures: image files (e.g. :func:`evaluation.figures.write_figures`'s) linked at
            the end of the report, relative to ``out_dir``.

    Returns:
        The path of ``REPORT.md``.

    Raises:
        ValueError: if two rows share a block (other than a convergence one) and a model.
    """
    index = _index(rows)
    out = Path(out_dir)
    if experiments is None:
        experiments = _default_blocks([r.experiment for r in rows])
    blocks = [b for b in dict.fromkeys(experiments) if not is_convergence(b)]
    verdicts = hypothesis_verdicts(rows, z=z, match_factor=match_factor, failed=failed)
    table4 = paper_table4()
    convergence = _ordered(r.experiment for r in rows if is_convergence(r.experiment))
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
    for group in dict.fromkeys(paper_group(b) for b in blocks):
        lines += [f"## {_GROUP_TITLES.get(group, group)}", ""]
        said: set[tuple[str, str, str]] = set()
        for block in (b for b in blocks if paper_group(b) == group):
            by_model = {m: r for (e, m), r in index.items() if e == block}
            models = _models_of(block, index, expected_models)
            lines += _block_section(block, by_model, models, failed, table4, z)
            claim = _claim(block)
            if claim is not None and (claim.source, claim.conditions, claim.claim) not in said:
                said.add((claim.source, claim.conditions, claim.claim))
                lines += [f"Paper ({claim.source}; {claim.conditions}): {claim.claim}.", ""]
    lines += ["## Hypotheses", ""]
    for v in verdicts.values():
        lines += [f"### {v.name}: {v.verdict}", "", f"{v.name}: {v.statement}.", ""]
        lines += [f"- {line}" for line in v.evidence] + [""]
    for block in p1_blocks(rows):
        lines += _floor_table(rows, block, table4)
    if figures:
        lines += _figure_lines(figures, out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "REPORT.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``report`` subcommand of ``python -m evaluation``."""
    cmd = sub.add_parser(
        "report", help="REPORT.md of a table.csv: ours beside the paper's, verdicts on H1-H3"
    )
    cmd.add_argument("--table", required=True, help="a run's table.csv")
    cmd.add_argument("--out", help="where REPORT.md goes (default: the table's folder)")
    cmd.add_argument("--title", help="the report's heading (default: names the table)")
    cmd.add_argument("--world", default=DEFAULT_WORLD, help="what world the rows come from")
    cmd.add_argument("--models", nargs="+", help="the predictors expected in every block, in order")
    cmd.add_argument("--z", type=float, default=2.0, help="standard errors a difference needs")
    cmd.add_argument(
        "--no-figures", action="store_true", help="skip the figures (evaluation.figures)"
    )


def main(args: argparse.Namespace) -> None:
    """Run the ``report`` subcommand: write the figures and REPORT.md, print the verdicts."""
    table = Path(args.table)
    rows = read_table(table)
    out = Path(args.out or table.parent)
    figures: list[Path] = []
    if not getattr(args, "no_figures", False):
        from evaluation.figures import write_figures  # matplotlib: only when drawing

        figures = list(write_figures(rows, out).values())
    path = write_report(
        rows,
        out,
        title=args.title or f"Results of {table}",
        world=args.world,
        expected_models=args.models,
        z=args.z,
        figures=figures,
    )
    for v in hypothesis_verdicts(rows, z=args.z).values():
        print(f"{v.name}: {v.verdict}")
    print(f"report in {path}")
