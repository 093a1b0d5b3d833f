"""How every figure of a run looks and is written: labels, colours, figure and file.

A row's predictor is read from its label (:func:`parse_label`): ``KDEF-GAq`` is the
factorised KDE (``KDEF``) with global and agent-object information (``GA``) and
Gauss-quaternion rotations (``q``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from evaluation.results import ResultRow

__all__ = [
    "ALGORITHMS",
    "ALGORITHM_COLOURS",
    "DPI",
    "ENGINE_COLOUR",
    "INFOS",
    "INFO_COLOURS",
    "NORM_LABEL",
    "ORACLE_COLOUR",
    "PAPER_ALGORITHMS",
    "ROTATION_MARKERS",
    "ROTATION_WIDTHS",
    "ModelLabel",
    "finite",
    "first_row",
    "line_name",
    "line_order",
    "new_figure",
    "parse_label",
    "save",
]

ALGORITHMS = ("KDE", "KDEF", "LWPR", "PE", "Hybrid")
"""The learning algorithms of the paper's Table 3, then those beyond the paper (the
probabilistic ensemble, the engine corrected by data), in the figures' order."""
PAPER_ALGORITHMS = ALGORITHMS[:3]
"""The paper's own learners (H1 is judged on them)."""
INFOS = ("G", "GA", "GAE")
"""The input information: global, + agent-object, + object-environment."""
_ROTATIONS = ("e", "q", "v", None)  # Euler, Gauss quaternion, Gauss + von Mises-Fisher, none
DPI = 120
"""Resolution of the saved figures, dots per inch."""

_LABEL = re.compile(r"(KDEF|KDE|LWPR|PE|Hybrid)-(GAE|GA|G)([eqv]?)")
_UNROTATED = ("LWPR", "PE", "Hybrid")  # labels that need no rotation
_NO_ROTATION = ("PE", "Hybrid")  # and may have none (LWPR-GAe is the paper's LWPR-GA)
ALGORITHM_COLOURS = {
    "KDE": "tab:blue",
    "KDEF": "tab:orange",
    "LWPR": "tab:green",
    "PE": "tab:purple",
    "Hybrid": "tab:brown",
}
ROTATION_MARKERS = {"e": "s", "q": "o", "v": "^", None: "D"}
ROTATION_WIDTHS = {"e": 1.0, "q": 1.8, "v": 1.0, None: 1.8}  # the paper's choice (q) stands out
INFO_COLOURS = {"G": "tab:blue", "GA": "tab:orange", "GAE": "tab:green"}
ENGINE_COLOUR, ORACLE_COLOUR = "0.45", "black"
NORM_LABEL = "normalised error $E_{av}^{norm}$"


class ModelLabel(NamedTuple):
    """A learned predictor's label, parsed (:func:`parse_label`).

    Attributes:
        algorithm: ``"KDE"``, ``"KDEF"`` (factorised), ``"LWPR"``; beyond the paper
            ``"PE"`` (probabilistic ensemble) or ``"Hybrid"`` (the engine corrected).
        info: ``"G"``, ``"GA"`` or ``"GAE"``.
        rotation: ``"e"`` (Euler), ``"q"`` (Gauss quaternion), ``"v"`` (Gauss + von
            Mises-Fisher), or ``None`` (LWPR's, PE's and Hybrid's labels name none).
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
    if (not rotation and algorithm not in _UNROTATED) or (rotation and algorithm in _NO_ROTATION):
        return None
    return ModelLabel(algorithm, info, rotation or None)


def line_name(algorithm: str, rotation: str | None) -> str:
    """The name of a line or bar group: ``"KDEF-q"``, ``"LWPR"``."""
    return algorithm if rotation is None else f"{algorithm}-{rotation}"


def line_order(key: tuple[str, str | None]) -> tuple[int, int]:
    """Sort key of an ``(algorithm, rotation)`` line: :data:`ALGORITHMS`, then rotation."""
    return ALGORITHMS.index(key[0]), _ROTATIONS.index(key[1])


def new_figure(width: float, height: float) -> Figure:
    """A constrained-layout figure of ``width`` x ``height`` inches on the Agg canvas."""
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (its folder is created) and clear it."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    fig.clear()  # not pyplot's: nothing to close but its contents
    return out


def finite(row: ResultRow) -> bool:
    """Whether ``row`` has a finite error."""
    return math.isfinite(row.norm)


def first_row(rows: Iterable[ResultRow], block: str, model: str) -> ResultRow | None:
    """The first row of ``model`` on ``block``, if any."""
    return next((r for r in rows if r.experiment == block and r.model == model), None)
