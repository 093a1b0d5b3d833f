"""Figures of a run's rows: the paper's Figs. 10, 14 and 16 in our numbers.

- :func:`information_plot`: P1, the normalised error against the input information
  (G, GA, GAE), one line per algorithm and rotation, one panel per P1 block (Fig. 10,
  right column), the tuned engine dashed and the oracle floor dotted;
- :func:`transfer_plot`: one transfer block (``P2``, ``P3``, ``P3B`` or an ideal twin):
  grouped bars by algorithm and information, the engine and the oracle beside them, and
  the share of penetrating steps in a second panel (Figs. 14 and 16; drawn by
  :mod:`evaluation.transfer_figure`);
- :func:`convergence_plot`: the convergence block (``P1C-box``): the normalised error
  against the number of training pushes, log scale, one line per predictor (Fig. 10,
  left column; the engine's grid search reruns on each training set);
- :func:`write_figures`: each of them that has rows, into a folder;
- :func:`block_bars`: one block's rows as plain bars of the normalised error.

A row's predictor is read from its label (:func:`parse_label`): ``KDEF-GAq`` is the
factorised KDE (``KDEF``) with global and agent-object information (``GA``) and
Gauss-quaternion rotations (``q``). Rows of other predictors (``Stationary``,
``Modular``, variants such as ``KDEF-GAq-mean``) are left out of the lines and bars,
but for the engine (:data:`evaluation.blocks.ENGINE`) and the oracle. Block names, titles
and order come from :mod:`evaluation.blocks`.

Every figure is drawn on a :class:`matplotlib.figure.Figure` with the Agg canvas, never
registered with pyplot: no display is needed and nothing stays open after saving.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, NullLocator
from numpy.typing import NDArray

from evaluation import blocks
from evaluation.blocks import ENGINE, ORACLE
from evaluation.figure_style import (
    ALGORITHM_COLOURS,
    ALGORITHMS,
    DPI,
    ENGINE_COLOUR,
    INFOS,
    NORM_LABEL,
    ORACLE_COLOUR,
    ROTATION_MARKERS,
    ROTATION_WIDTHS,
    ModelLabel,
    finite,
    first_row,
    line_name,
    line_order,
    new_figure,
    parse_label,
    save,
)
from evaluation.results import ResultRow
from evaluation.transfer_figure import transfer_bars, transfer_plot
from evaluation.verdicts import p1_blocks

_TRANSFER_GROUPS = ("P2", "P3", "P3B")

__all__ = [
    "ALGORITHMS",
    "DPI",
    "INFOS",
    "ModelLabel",
    "block_bars",
    "convergence_plot",
    "convergence_series",
    "information_plot",
    "information_series",
    "parse_label",
    "transfer_bars",
    "transfer_plot",
    "write_figures",
]


def information_series(
    rows: Sequence[ResultRow], block: str
) -> dict[tuple[str, str | None], tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """The lines of one panel of :func:`information_plot`.

    Args:
        rows: a table's rows (those of other blocks are ignored).
        block: a P1 block, e.g. ``"P1-box"``.

    Returns:
        ``{(algorithm, rotation): (norm, se)}`` in :data:`ALGORITHMS` then rotation order,
        ``norm`` and ``se`` of shape ``(3,)`` over :data:`INFOS` (dimensionless; NaN
        where the block has no finite row of that predictor). Only the lines with at
        least one number.
    """
    found: dict[tuple[str, str | None], tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    for row in rows:
        label = parse_label(row.model)
        if row.experiment != block or label is None or not finite(row):
            continue
        key = (label.algorithm, label.rotation)
        norm, se = found.setdefault(key, (np.full(len(INFOS), np.nan), np.full(len(INFOS), np.nan)))
        i = INFOS.index(label.info)
        if np.isnan(norm[i]):  # the first row of a cell counts
            norm[i], se[i] = row.norm, row.norm_se
    return {k: found[k] for k in sorted(found, key=line_order)}


def _reference_lines(ax: Axes, rows: Sequence[ResultRow], block: str) -> None:
    """The engine (dashed) and the oracle floor (dotted) of ``block`` across ``ax``."""
    engine, oracle = first_row(rows, block, ENGINE), first_row(rows, block, ORACLE)
    if engine is not None and finite(engine):
        ax.axhline(engine.norm, color=ENGINE_COLOUR, linestyle="--", label=f"{ENGINE} (tuned)")
    if oracle is not None and finite(oracle):
        ax.axhline(oracle.norm, color=ORACLE_COLOUR, linestyle=":", label=f"{ORACLE} (floor)")


def _shared_legend(fig: Figure, axes: Sequence[Axes]) -> None:
    handles, labels = [], []
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    if handles:
        fig.legend(handles, labels, loc="outside right center", fontsize=8)


def information_plot(rows: Sequence[ResultRow], path: str | Path) -> Path | None:
    """P1's error against the input information, one panel per P1 block (Fig. 10, right).

    Each panel (``P1-polyflap``, ``P1-box``, ``P1-cylinder``, as present) has the
    information G, GA, GAE on its x axis and one line
    per algorithm and rotation with standard-error bars; the tuned engine is a dashed
    line across it and the oracle a dotted floor.

    Args:
        rows: a table's rows.
        path: the PNG to write (its folder is created).

    Returns:
        ``path``, or ``None`` (nothing written) if no P1 block has a row of a learned
        predictor (:func:`parse_label`).
    """
    series = {b: information_series(rows, b) for b in p1_blocks(rows)}
    series = {b: s for b, s in series.items() if s}
    if not series:
        return None
    n = len(series)
    fig = new_figure(min(10.0, 4.4 + 2.0 * n), 3.6)
    axes = fig.subplots(1, n, squeeze=False)[0]
    x = np.arange(len(INFOS), dtype=float)
    for ax, (block, lines) in zip(axes, series.items(), strict=True):
        width = 0.05 * (len(lines) - 1)
        for k, ((algorithm, rotation), (norm, se)) in enumerate(lines.items()):
            shift = -width / 2 + 0.05 * k  # side by side: the error bars stay apart
            ax.errorbar(
                x + shift,
                norm,
                yerr=se,
                color=ALGORITHM_COLOURS[algorithm],
                marker=ROTATION_MARKERS[rotation],
                linewidth=ROTATION_WIDTHS[rotation],
                markersize=4,
                capsize=2,
                label=line_name(algorithm, rotation),
            )
        _reference_lines(ax, rows, block)
        ax.set_xticks(x, list(INFOS))
        ax.set_xlim(-0.4, len(INFOS) - 0.6)
        ax.set_xlabel("information")
        ax.set_title(f"{block} ({blocks.block(block).p1_object})", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel(NORM_LABEL)
    fig.suptitle("P1: error by input information (cf. the paper's Fig. 10)", fontsize=10)
    _shared_legend(fig, list(axes))
    return save(fig, path)


def convergence_series(
    rows: Sequence[ResultRow], block: str
) -> dict[str, tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]]:
    """The lines of one panel of :func:`convergence_plot`.

    Args:
        rows: a table's rows (those of other blocks are ignored).
        block: a convergence block, e.g. ``"P1C-box"``.

    Returns:
        ``{model: (n_train, norm, se)}`` in order of first appearance, each of shape
        ``(N,)`` sorted by ``n_train`` (training pushes; the first finite row of a size
        counts). Rows with no ``n_train`` recorded (``-1``) or no finite error are left
        out, and so is a model with none left.
    """
    found: dict[str, dict[int, ResultRow]] = {}
    for row in rows:
        if row.experiment == block and row.n_train > 0 and finite(row):
            found.setdefault(row.model, {}).setdefault(row.n_train, row)
    out = {}
    for model, by_size in found.items():
        sizes = sorted(by_size)
        out[model] = (
            np.array(sizes, dtype=np.int64),
            np.array([by_size[n].norm for n in sizes], dtype=float),
            np.array([by_size[n].norm_se for n in sizes], dtype=float),
        )
    return out


def convergence_plot(rows: Sequence[ResultRow], path: str | Path) -> Path | None:
    """The error against the number of training pushes (Fig. 10, left column).

    One panel per convergence block (``P1C-box``): x the training pushes ``n_train`` (log
    scale, ticks at the sizes run), y E_av^norm with standard-error bars, one line per
    predictor; an oracle row without ``n_train`` is a dotted floor.

    Args:
        rows: a table's rows.
        path: the PNG to write (its folder is created).

    Returns:
        ``path``, or ``None`` (nothing written) if no convergence block has a row with a
        recorded ``n_train`` and a finite error.
    """
    curves = blocks.ordered(r.experiment for r in rows if blocks.block(r.experiment).curve)
    series = {b: s for b in curves if (s := convergence_series(rows, b))}
    if not series:
        return None
    n = len(series)
    fig = new_figure(min(10.0, 4.4 + 2.0 * n), 3.6)
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, (block, lines) in zip(axes, series.items(), strict=True):
        sizes: set[int] = set()
        for model, (n_train, norm, se) in lines.items():
            label = parse_label(model)
            if model == ENGINE:
                # its grid search reruns on each training set: a flat line means the same
                # parameters win from the smallest set on
                model = f"{ENGINE} (grid-tuned on each training set)"
                style = {"color": ENGINE_COLOUR, "linestyle": "--", "marker": "x"}
            elif label is not None:
                style = {
                    "color": ALGORITHM_COLOURS[label.algorithm],
                    "marker": ROTATION_MARKERS[label.rotation],
                }
            else:
                style = {"marker": "."}
            ax.errorbar(n_train, norm, yerr=se, capsize=2, markersize=4, label=model, **style)
            sizes.update(int(s) for s in n_train)
        floor = [
            r.norm
            for r in rows
            if r.experiment == block and r.model == ORACLE and r.n_train <= 0 and finite(r)
        ]
        if floor and ORACLE not in lines:
            ax.axhline(floor[0], color=ORACLE_COLOUR, linestyle=":", label=f"{ORACLE} (floor)")
        ax.set_xscale("log")
        ticks = sorted(sizes)
        ax.xaxis.set_major_locator(FixedLocator(ticks))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticklabels([str(t) for t in ticks], fontsize=8)
        ax.set_xlabel("training pushes")
        ax.set_title(block, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(NORM_LABEL)
    fig.suptitle("P1: convergence of learning (cf. the paper's Fig. 10)", fontsize=10)
    _shared_legend(fig, list(axes))
    return save(fig, path)


def write_figures(rows: Sequence[ResultRow], out_dir: str | Path) -> dict[str, Path]:
    """Every figure the rows give, into ``out_dir``.

    Writes ``P1_information.png`` (:func:`information_plot`), ``P1C_convergence.png``
    (:func:`convergence_plot`) and ``<block>_transfer.png`` (:func:`transfer_plot`) per
    block of ``P2``, ``P3`` or ``P3B`` (an ideal twin too) with rows, each if it has
    something to draw.

    Args:
        rows: a table's rows.
        out_dir: the folder (created if needed).

    Returns:
        ``{"information": path, "convergence": path, <block>: path}`` of the figures
        written, in that order.
    """
    out = Path(out_dir)
    written: dict[str, Path] = {}
    if (p := information_plot(rows, out / "P1_information.png")) is not None:
        written["information"] = p
    if (p := convergence_plot(rows, out / "P1C_convergence.png")) is not None:
        written["convergence"] = p
    transfers = blocks.ordered(
        r.experiment for r in rows if blocks.block(r.experiment).group in _TRANSFER_GROUPS
    )
    for block in transfers:
        if (p := transfer_plot(rows, block, out / f"{block}_transfer.png")) is not None:
            written[block] = p
    return written


def block_bars(rows: Sequence[ResultRow], block_name: str, path: str | Path) -> Path:
    """One block's rows as bars of E_av^norm with standard-error bars; returns ``path``.

    Args:
        rows: a table's rows (those of other blocks are ignored); one per predictor in
            ``block_name`` (a convergence block's several per predictor would share a bar).
        block_name: the block, e.g. ``"P1-box"`` (its title heads the chart).
        path: the PNG to write (its folder is created).

    Raises:
        ValueError: for an unknown block (naming the valid ones) or one without rows.
    """
    title = blocks.block(block_name).title
    mine = [r for r in rows if r.experiment == block_name]
    if not mine:
        raise ValueError(f"no rows of block {block_name!r} to draw")
    fig = Figure(figsize=(max(6.4, 0.45 * len(mine)), 3.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.bar(
        [r.model for r in mine], [r.norm for r in mine], yerr=[r.norm_se for r in mine], capsize=3
    )
    ax.set_ylabel(NORM_LABEL)
    ax.set_title(title, fontsize=10)
    ax.tick_params(axis="x", labelrotation=45)
    return save(fig, path)
