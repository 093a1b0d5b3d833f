"""Figures of a run's rows: the paper's Figs. 10, 14 and 16 in our numbers.

- :func:`information_plot`: P1, the normalised error against the input information
  (G, GA, GAE), one line per algorithm and rotation, one panel per P1 block (Fig. 10,
  right column), the tuned engine dashed and the oracle floor dotted;
- :func:`transfer_plot`: one transfer block (``P2``, ``P3``, ``P3B`` or an ideal twin):
  grouped bars by algorithm and information, the engine and the oracle beside them, and
  the share of penetrating steps in a second panel (Figs. 14 and 16);
- :func:`convergence_plot`: the convergence block (``P1C-box``): the normalised error
  against the number of training pushes, log scale, one line per predictor (Fig. 10,
  left column);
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

import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import FixedLocator, NullLocator
from numpy.typing import NDArray

from evaluation import blocks
from evaluation.blocks import ENGINE, IDEAL, ORACLE
from evaluation.results import ResultRow
from evaluation.verdicts import p1_blocks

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

ALGORITHMS = ("KDE", "KDEF", "LWPR")
"""The learning algorithms of the paper's Table 3, in the figures' order."""
INFOS = ("G", "GA", "GAE")
"""The input information: global, + agent-object, + object-environment."""
_ROTATIONS = ("e", "q", "v", None)  # Euler, Gauss quaternion, Gauss + von Mises-Fisher, none
DPI = 120
"""Resolution of the saved figures, dots per inch."""

_LABEL = re.compile(r"(KDEF|KDE|LWPR)-(GAE|GA|G)([eqv]?)")
_ALGORITHM_COLOURS = {"KDE": "tab:blue", "KDEF": "tab:orange", "LWPR": "tab:green"}
_ROTATION_MARKERS = {"e": "s", "q": "o", "v": "^", None: "D"}
_ROTATION_WIDTHS = {"e": 1.0, "q": 1.8, "v": 1.0, None: 1.8}  # the paper's choice (q) stands out
_INFO_COLOURS = {"G": "tab:blue", "GA": "tab:orange", "GAE": "tab:green"}
_ENGINE_COLOUR, _ORACLE_COLOUR = "0.45", "black"
_NORM_LABEL = "normalised error $E_{av}^{norm}$"
_TRANSFER_GROUPS = ("P2", "P3", "P3B")


class ModelLabel(NamedTuple):
    """A learned predictor's label, parsed (:func:`parse_label`).

    Attributes:
        algorithm: ``"KDE"``, ``"KDEF"`` (factorised) or ``"LWPR"``.
        info: ``"G"``, ``"GA"`` or ``"GAE"``.
        rotation: ``"e"`` (Euler), ``"q"`` (Gauss quaternion), ``"v"`` (Gauss + von
            Mises-Fisher), or ``None`` (LWPR's labels name none).
    """

    algorithm: str
    info: str
    rotation: str | None


def parse_label(label: str) -> ModelLabel | None:
    """The algorithm, information and rotation of a learned predictor's label.

    Args:
        label: a row's model label, e.g. ``"KDEF-GAq"``, ``"KDE-GAEe"``, ``"LWPR-G"``.

    Returns:
        ``ModelLabel("KDEF", "GA", "q")`` for ``"KDEF-GAq"``; ``None`` for a label that is
        not one learned predictor's (``PyBullet``, ``Stationary``, ``Modular``,
        ``oracle``, a variant such as ``KDEF-GAq-mean``, a KDE without its rotation).
    """
    match = _LABEL.fullmatch(label)
    if match is None:
        return None
    algorithm, info, rotation = match.groups()
    if not rotation and algorithm != "LWPR":
        return None
    return ModelLabel(algorithm, info, rotation or None)


def _line_name(algorithm: str, rotation: str | None) -> str:
    return algorithm if rotation is None else f"{algorithm}-{rotation}"


def _line_order(key: tuple[str, str | None]) -> tuple[int, int]:
    return ALGORITHMS.index(key[0]), _ROTATIONS.index(key[1])


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    fig.clear()  # not pyplot's: nothing to close but its contents
    return out


def _finite(row: ResultRow) -> bool:
    return math.isfinite(row.norm)


def _first(rows: Iterable[ResultRow], block: str, model: str) -> ResultRow | None:
    return next((r for r in rows if r.experiment == block and r.model == model), None)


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
        if row.experiment != block or label is None or not _finite(row):
            continue
        key = (label.algorithm, label.rotation)
        norm, se = found.setdefault(key, (np.full(len(INFOS), np.nan), np.full(len(INFOS), np.nan)))
        i = INFOS.index(label.info)
        if np.isnan(norm[i]):  # the first row of a cell counts
            norm[i], se[i] = row.norm, row.norm_se
    return {k: found[k] for k in sorted(found, key=_line_order)}


def _reference_lines(ax: Axes, rows: Sequence[ResultRow], block: str) -> None:
    """The engine (dashed) and the oracle floor (dotted) of ``block`` across ``ax``."""
    engine, oracle = _first(rows, block, ENGINE), _first(rows, block, ORACLE)
    if engine is not None and _finite(engine):
        ax.axhline(engine.norm, color=_ENGINE_COLOUR, linestyle="--", label=f"{ENGINE} (tuned)")
    if oracle is not None and _finite(oracle):
        ax.axhline(oracle.norm, color=_ORACLE_COLOUR, linestyle=":", label=f"{ORACLE} (floor)")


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
    fig = _new_figure(min(10.0, 4.4 + 2.0 * n), 3.6)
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
                color=_ALGORITHM_COLOURS[algorithm],
                marker=_ROTATION_MARKERS[rotation],
                linewidth=_ROTATION_WIDTHS[rotation],
                markersize=4,
                capsize=2,
                label=_line_name(algorithm, rotation),
            )
        _reference_lines(ax, rows, block)
        ax.set_xticks(x, list(INFOS))
        ax.set_xlim(-0.4, len(INFOS) - 0.6)
        ax.set_xlabel("information")
        ax.set_title(f"{block} ({blocks.block(block).p1_object})", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel(_NORM_LABEL)
    fig.suptitle("P1: error by input information (cf. the paper's Fig. 10)", fontsize=10)
    _shared_legend(fig, list(axes))
    return _save(fig, path)


class _Bar(NamedTuple):
    group: str
    model: str
    info: str | None
    norm: float
    se: float
    penetration: float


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
        if row.experiment == block and label is not None and _finite(row):
            learned.setdefault((label.algorithm, label.rotation, label.info), row)
    keys = sorted(learned, key=lambda k: (*_line_order((k[0], k[1])), INFOS.index(k[2])))
    bars = []
    for algorithm, rotation, info in keys:
        row = learned[algorithm, rotation, info]
        group = _line_name(algorithm, rotation)
        bars.append(_Bar(group, row.model, info, row.norm, row.norm_se, row.penetration_fraction))
    for model in (ENGINE, ORACLE):
        ref = _first(rows, block, model)
        if ref is not None and _finite(ref):
            bars.append(_Bar(model, model, None, ref.norm, ref.norm_se, ref.penetration_fraction))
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
    the ground penetrates the predicted object by over 3 mm, the same bars. Meant for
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
        _INFO_COLOURS[b.info] if b.info else _ENGINE_COLOUR if b.model == ENGINE else _ORACLE_COLOUR
        for b in bars
    ]
    fig = _new_figure(10.0, 3.8)
    ax_norm, ax_pen = fig.subplots(1, 2, width_ratios=(3, 2))
    ax_norm.bar(x, [b.norm for b in bars], yerr=[b.se for b in bars], color=colours, capsize=2)
    pen = np.array([b.penetration for b in bars], dtype=float)
    ax_pen.bar(x, 100 * np.nan_to_num(pen), color=colours)
    for xi, p in zip(x, pen, strict=True):
        if not math.isfinite(p):
            ax_pen.annotate("n/a", (xi, 0), ha="center", va="bottom", fontsize=7)
    names = [b.model for b in bars]
    for ax in (ax_norm, ax_pen):
        ax.xaxis.set_major_locator(FixedLocator(list(x)))
        ax.set_xticklabels(names, rotation=60, ha="right", fontsize=7)
        ax.grid(axis="y", alpha=0.3)
    ax_norm.set_ylabel(_NORM_LABEL)
    ax_pen.set_ylabel("steps penetrating > 3 mm (%)")
    ax_norm.set_title("error (± standard error)", fontsize=9)
    ax_pen.set_title("physical plausibility", fontsize=9)
    exp = blocks.block(block)
    world = " — the tuned engine is the world here" if exp.world == IDEAL else ""
    fig.suptitle(f"{exp.heading}{world}", fontsize=10)
    infos = [i for i in INFOS if any(b.info == i for b in bars)]
    handles = [Patch(color=_INFO_COLOURS[i], label=i) for i in infos]
    if handles:
        ax_norm.legend(handles=handles, title="information", fontsize=7, title_fontsize=7)
    return _save(fig, path)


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
        if row.experiment == block and row.n_train > 0 and _finite(row):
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
    fig = _new_figure(min(10.0, 4.4 + 2.0 * n), 3.6)
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, (block, lines) in zip(axes, series.items(), strict=True):
        sizes: set[int] = set()
        for model, (n_train, norm, se) in lines.items():
            label = parse_label(model)
            if model == ENGINE:
                style = {"color": _ENGINE_COLOUR, "linestyle": "--", "marker": "x"}
            elif label is not None:
                style = {
                    "color": _ALGORITHM_COLOURS[label.algorithm],
                    "marker": _ROTATION_MARKERS[label.rotation],
                }
            else:
                style = {"marker": "."}
            ax.errorbar(n_train, norm, yerr=se, capsize=2, markersize=4, label=model, **style)
            sizes.update(int(s) for s in n_train)
        floor = [
            r.norm
            for r in rows
            if r.experiment == block and r.model == ORACLE and r.n_train <= 0 and _finite(r)
        ]
        if floor and ORACLE not in lines:
            ax.axhline(floor[0], color=_ORACLE_COLOUR, linestyle=":", label=f"{ORACLE} (floor)")
        ax.set_xscale("log")
        ticks = sorted(sizes)
        ax.xaxis.set_major_locator(FixedLocator(ticks))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticklabels([str(t) for t in ticks], fontsize=8)
        ax.set_xlabel("training pushes")
        ax.set_title(block, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(_NORM_LABEL)
    fig.suptitle("P1: convergence of learning (cf. the paper's Fig. 10)", fontsize=10)
    _shared_legend(fig, list(axes))
    return _save(fig, path)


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
    ax.set_ylabel(_NORM_LABEL)
    ax.set_title(title, fontsize=10)
    ax.tick_params(axis="x", labelrotation=45)
    return _save(fig, path)
