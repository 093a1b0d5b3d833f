"""The transfer blocks' figure: grouped bars of the error and of the penetrating steps."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.patches import Patch
from matplotlib.ticker import FixedLocator
from numpy.typing import NDArray

from evaluation import blocks
from evaluation.blocks import ENGINE, IDEAL, ORACLE
from evaluation.figure_style import (
    ENGINE_COLOUR,
    INFO_COLOURS,
    INFOS,
    NORM_LABEL,
    ORACLE_COLOUR,
    finite,
    first_row,
    line_name,
    line_order,
    new_figure,
    parse_label,
    save,
)
from evaluation.results import ResultRow

__all__ = ["KEPT_STILL_NOTE", "transfer_bars", "transfer_plot"]

KEPT_STILL_NOTE = 0.5
"""A bar whose predictor kept the object still at this share of its steps or more says so."""


class _Bar(NamedTuple):
    group: str
    model: str
    info: str | None
    norm: float
    se: float
    penetration: float
    kept_still: float


def transfer_bars(
    rows: Sequence[ResultRow], block: str
) -> list[tuple[str, str, float, float, float]]:
    """The bars of :func:`transfer_plot`, in drawing order.

    Args:
        rows: a table's rows (those of other blocks are ignored).
        block: the block, e.g. ``"P2"`` or ``"P3-ideal"``.

    Returns:
        ``(group, model, norm, se, penetration_fraction)`` per finite row of ``block``:
        the learned predictors grouped by algorithm and rotation (``"KDEF-q"``,
        ``"LWPR"``; :data:`ALGORITHMS` order) with their bars in :data:`INFOS` order,
        then the engine and the oracle (each its own group). ``norm`` and ``se`` are
        dimensionless, ``penetration_fraction`` in [0, 1] (NaN: not recorded).
    """
    return [(b.group, b.model, b.norm, b.se, b.penetration) for b in _bars(rows, block)]


def _bars(rows: Sequence[ResultRow], block: str) -> list[_Bar]:
    learned: dict[tuple[str, str | None, str], ResultRow] = {}
    for row in rows:
        label = parse_label(row.model)
        if row.experiment == block and label is not None and finite(row):
            learned.setdefault((label.algorithm, label.rotation, label.info), row)
    keys = sorted(learned, key=lambda k: (*line_order((k[0], k[1])), INFOS.index(k[2])))
    bars = []
    for algorithm, rotation, info in keys:
        row = learned[algorithm, rotation, info]
        group = line_name(algorithm, rotation)
        bars.append(
            _Bar(
                group,
                row.model,
                info,
                row.norm,
                row.norm_se,
                row.penetration_fraction,
                row.kept_still_fraction,
            )
        )
    for model in (ENGINE, ORACLE):
        ref = first_row(rows, block, model)
        if ref is not None and finite(ref):
            bars.append(
                _Bar(model, model, None, ref.norm, ref.norm_se, ref.penetration_fraction, 0.0)
            )
    return bars


def _bar_positions(bars: Sequence[_Bar], gap: float = 0.6) -> NDArray[np.float64]:
    """The x of each bar: one apart within a group, ``1 + gap`` between groups."""
    x, out = 0.0, []
    for k, bar in enumerate(bars):
        if k and bar.group != bars[k - 1].group:
            x += gap
        out.append(x)
        x += 1.0
    return np.asarray(out)


def transfer_plot(rows: Sequence[ResultRow], block: str, path: str | Path) -> Path | None:
    """The errors and penetrations of one transfer block as grouped bars (Figs. 14, 16).

    Left panel: E_av^norm with standard-error bars, grouped by algorithm (and rotation),
    one bar per information (G, GA, GAE, coloured), then the tuned engine and the
    oracle. Right panel: the share of steps after first contact in which the finger or
    the ground penetrates the predicted object by over 3 mm, the same bars (a zero is
    drawn as a line at zero). Stationary's error is a dotted line, and a bar whose
    predictor kept the object still at half its steps or more says how often. Meant for
    ``P2``, ``P3``, ``P3B`` and their ideal twins; any block's rows are drawn.

    Args:
        rows: a table's rows.
        block: the block to draw.
        path: the PNG to write (its folder is created).

    Returns:
        ``path``, or ``None`` (nothing written) if ``block`` has no finite row of a
        learned predictor, the engine or the oracle.
    """
    bars = _bars(rows, block)
    if not bars:
        return None
    x = _bar_positions(bars)
    colours = [
        INFO_COLOURS[b.info] if b.info else ENGINE_COLOUR if b.model == ENGINE else ORACLE_COLOUR
        for b in bars
    ]
    fig = new_figure(10.0, 3.8)
    ax_norm, ax_pen = fig.subplots(1, 2, width_ratios=(3, 2))
    ax_norm.bar(x, [b.norm for b in bars], yerr=[b.se for b in bars], color=colours, capsize=2)
    stationary = first_row(rows, block, "Stationary")
    if stationary is not None and finite(stationary):
        ax_norm.axhline(stationary.norm, color="0.6", linestyle=":", label="Stationary")
    for xi, bar in zip(x, bars, strict=True):
        if bar.kept_still >= KEPT_STILL_NOTE:
            # such a bar is mostly the Stationary prediction, not the model's
            ax_norm.annotate(
                f"kept still {100 * bar.kept_still:.0f}%",
                (xi, bar.norm + bar.se),
                xytext=(0, 2),
                textcoords="offset points",
                rotation=90,
                ha="center",
                va="bottom",
                fontsize=6,
            )
    pen = np.array([b.penetration for b in bars], dtype=float)
    ax_pen.bar(x, 100 * np.nan_to_num(pen), color=colours)
    for xi, p in zip(x, pen, strict=True):
        if not math.isfinite(p):
            ax_pen.annotate("n/a", (xi, 0), ha="center", va="bottom", fontsize=7)
        elif p == 0:  # a bar of height zero would read as a gap
            ax_pen.plot([xi - 0.4, xi + 0.4], [0, 0], color="black", linewidth=1.5)
            ax_pen.annotate("0", (xi, 0), ha="center", va="bottom", fontsize=7)
    names = [b.model for b in bars]
    for ax in (ax_norm, ax_pen):
        ax.xaxis.set_major_locator(FixedLocator(list(x)))
        ax.set_xticklabels(names, rotation=60, ha="right", fontsize=7)
        ax.grid(axis="y", alpha=0.3)
    ax_norm.set_ylabel(NORM_LABEL)
    ax_pen.set_ylabel("steps penetrating > 3 mm (%)")
    ax_norm.set_title("error (± standard error)", fontsize=9)
    ax_pen.set_title("physical plausibility", fontsize=9)
    exp = blocks.block(block)
    world = " — the tuned engine is the world here" if exp.world == IDEAL else ""
    fig.suptitle(f"{exp.heading}{world}", fontsize=10)
    infos = [i for i in INFOS if any(b.info == i for b in bars)]
    handles = [Patch(color=INFO_COLOURS[i], label=i) for i in infos]
    handles += [h for h, label in zip(*ax_norm.get_legend_handles_labels(), strict=True)]
    if handles:
        ax_norm.legend(handles=handles, title="information", fontsize=7, title_fontsize=7)
    return save(fig, path)
