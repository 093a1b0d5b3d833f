"""The table of all receptive fields (RFs) of an LWPR model and its screening caches.

:class:`RFTable` owns the RF rows of every output (laid out by
:class:`.receptive_field.RFLayout`), their growth (twice the rows when an output's are
full, one more PLS column when an RF takes the last free one), adding and pruning RFs,
and the two copies of what an update reads for every RF:

- ``scan`` ``(n_out, k_cap, n_in + msize)``: each RF's ``c`` and ``diag(D)`` (diagonal
  metric) or ``M`` (full), contiguous, for a fast distance scan;
- ``near`` ``(n_out, k_cap, 2 m)``: ``c`` and ``diag(D)`` of ``m`` chosen inputs only
  (``near_inputs``), a partial distance that tells most far RFs without reading their
  whole scan row (``m = NEAR_DIMS`` with a diagonal metric and more inputs, else 0).

Both are kept in sync with ``table`` here and by the compiled update; the numpy update
reads neither, and learns the same model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .receptive_field import RFLayout, init_rf_rows

__all__ = ["NEAR_DIMS", "NewRFParams", "RFTable"]

NEAR_DIMS = 16
"""Inputs whose partial distance screens out far RFs in an update (``RFTable.near``)."""
_INITIAL_ROWS = 8


@dataclass(frozen=True)
class NewRFParams:
    """How RFs are added and pruned (the :class:`~forward_models.lwpr.LWPR` arguments).

    Attributes:
        w_gen: an RF is added where no RF of an output is activated more than this; the
            most active RF is its template if activated more than ``0.1 w_gen``.
        w_prune: of two RFs both activated more than this, the narrower is pruned.
        init_M: the Cholesky factor of a new RF's metric, ``(n,)`` or ``(n, n)``.
        init_D: its metric, of the same shape.
        init_alpha: its learning rates, of the same shape.
        init_lambda: its initial forgetting factor.
    """

    w_gen: float
    w_prune: float
    init_M: NDArray[np.float64]
    init_D: NDArray[np.float64]
    init_alpha: NDArray[np.float64]
    init_lambda: float


class RFTable:
    """The RFs of ``n_out`` outputs over ``n_in`` inputs, with room to grow.

    Args:
        n_in: input dimension.
        n_out: output dimension (each output has its own RFs).
        diag_only: the metric fields are diagonals.
        new_rf: how RFs are added and pruned.

    Attributes:
        layout: the :class:`RFLayout` of a row (``r_cap`` grows).
        table: ``(n_out, k_cap, layout.width)`` the rows; output ``k`` uses the first
            ``count[k]``, the rest are zero.
        count: ``(n_out,)`` RFs of each output.
        scan, near, near_inputs: the screening caches (module docstring).
    """

    def __init__(self, n_in: int, n_out: int, diag_only: bool, new_rf: NewRFParams) -> None:
        self.n_in = n_in
        self.n_out = n_out
        self.diag_only = diag_only
        self.new_rf = new_rf
        # one PLS column more than the initial R = 2, so a direction can always be added
        self.layout = RFLayout(n_in, min(n_in, 3), diag_only)
        self._allocate(_INITIAL_ROWS)

    def _allocate(self, k_cap: int) -> None:
        """Zero tables with room for ``k_cap`` RFs per output, the first inputs screened."""
        shape = (self.n_out, k_cap)
        self.table = np.zeros((*shape, self.layout.width))
        self.scan = np.zeros((*shape, self.n_in + self.new_rf.init_D.size))
        self.near = np.zeros((*shape, 2 * self.near_dims))
        self.near_inputs = np.arange(self.near_dims, dtype=np.int64)
        self.count = np.zeros(self.n_out, dtype=np.intp)

    @property
    def near_dims(self) -> int:
        """Inputs of ``near``: :data:`NEAR_DIMS` with a diagonal metric and more inputs, else 0."""
        return NEAR_DIMS if self.diag_only and self.n_in > NEAR_DIMS else 0

    # ------------------------------------------------------------------ reading
    def metric(self, rows: NDArray[np.float64]) -> NDArray[np.float64]:
        """What :func:`.receptive_field.activation_q` needs: diag(D) if ``diag_only`` else M."""
        return self.layout.view(rows, "D" if self.diag_only else "M")

    def rows(self) -> NDArray[np.float64]:
        """``(sum(count), width)`` copy of the RF rows in use, those of output 0 first."""
        return np.concatenate([self.table[k, : self.count[k]] for k in range(self.n_out)])

    def load_rows(
        self, layout: RFLayout, count: NDArray[np.integer], rows: NDArray[np.float64]
    ) -> None:
        """Replace every RF by ``rows`` (as :meth:`rows` gives them) laid out as ``layout``.

        ``count`` ``(n_out,)`` says how many rows belong to each output.
        """
        self.layout = layout
        self._allocate(max(_INITIAL_ROWS, int(count.max(initial=0))))
        start = 0
        for k, c in enumerate(count.tolist()):
            self.table[k, :c] = rows[start : start + c]
            start += c
        self.count = count.astype(np.intp)
        self.sync_scan(slice(None), slice(None))
        self.choose_near_inputs()

    # ------------------------------------------------------------------ caches
    def sync_scan(self, o: Any, k: Any) -> None:
        """Copy ``c`` and the metric of RFs ``table[o, k]`` into ``scan`` and ``near``."""
        rows = self.table[o, k]
        n = self.n_in
        self.scan[o, k, :n] = self.layout.view(rows, "c")
        self.scan[o, k, n:] = self.metric(rows).reshape((*rows.shape[:-1], -1))
        self.fill_near(o, k)

    def fill_near(self, o: Any, k: Any) -> None:
        """Copy ``c`` and ``diag(D)`` of the inputs ``near_inputs`` of RFs ``table[o, k]``."""
        m = self.near_dims
        if m:
            rows = self.table[o, k]
            self.near[o, k, :m] = self.layout.view(rows, "c")[..., self.near_inputs]
            self.near[o, k, m:] = self.layout.view(rows, "D")[..., self.near_inputs]

    def choose_near_inputs(self) -> None:
        """Screen by the inputs that tell RFs apart most; refill ``near`` with them.

        Any ``m`` inputs give a lower bound of an RF's distance, so the choice changes no
        model, only how many RFs the update must measure in full. An input's share of the
        distance between a sample and an RF is about ``D_jj (x_j - c_j)^2``; its score is
        the RFs' mean ``D_jj`` times the variance of their centres ``c_j`` (the centres are
        samples). Inputs that never vary score 0 and come last; ties keep input order.
        """
        m = self.near_dims
        if not m:
            return
        lay = self.layout
        rows = self.rows()
        if len(rows) < 2:
            return
        score = lay.view(rows, "D").mean(axis=0) * lay.view(rows, "c").var(axis=0)
        self.near_inputs = np.sort(np.argsort(-score, kind="stable")[:m]).astype(np.int64)
        for k in range(self.n_out):  # rows past an output's count stay zero
            self.fill_near(k, slice(0, int(self.count[k])))

    # ------------------------------------------------------------------ structure
    def needs_change(self, r_max: int, w_top: NDArray[np.float64]) -> bool:
        """Whether a sample's update asks for :meth:`change_structure` (see there).

        The compiled update tests the same inside its loop (``_jit.update_sequence``).
        """
        p = self.new_rf
        widen = r_max >= self.layout.r_cap and self.layout.r_cap < self.n_in
        return bool(widen or np.any(w_top[:, 0] <= p.w_gen) or np.any(w_top[:, 1] > p.w_prune))

    def change_structure(
        self,
        xn: NDArray[np.float64],
        yn: NDArray[np.float64],
        w_top: NDArray[np.float64],
        i_top: NDArray[np.intp],
        r_max: int,
    ) -> None:
        """What follows the RF updates of a sample: a free PLS column, adds and prunes.

        Args:
            xn: ``(n_in,)`` normalised input.
            yn: ``(n_out,)`` normalised target.
            w_top: ``(n_out, 2)`` the two largest activations of each output, before the
                update (0 where fewer RFs).
            i_top: ``(n_out, 2)`` their RF indices (-1 where absent).
            r_max: the largest R of the updated RFs.
        """
        self.keep_free_column(r_max)
        # add an RF where none is active enough, or prune one of two overlapping
        for k in range(self.n_out):
            if w_top[k, 0] <= self.new_rf.w_gen:
                self.add_rf(k, xn, yn[k], int(i_top[k, 0]), float(w_top[k, 0]))
            elif w_top[k, 1] > self.new_rf.w_prune:
                self.prune_one(k, int(i_top[k, 0]), int(i_top[k, 1]))

    def keep_free_column(self, r_max: int) -> None:
        """Keep one free PLS column (``r_cap > max R`` unless ``max R = n_in``)."""
        lay = self.layout
        if r_max >= lay.r_cap and lay.r_cap < self.n_in:
            new = RFLayout(self.n_in, min(self.n_in, r_max + 1), self.diag_only)
            self.table = new.convert(self.table, lay)
            self.layout = new

    def add_rf(self, k: int, xn: NDArray, yk: float, i_max: int, w_max: float) -> None:
        """Add an RF centred on ``xn`` to output ``k`` (template: the most active RF)."""
        lay = self.layout
        p = self.new_rf
        count = int(self.count[k])
        if count == self.table.shape[1]:
            self.table, self.scan, self.near = (
                _doubled(a) for a in (self.table, self.scan, self.near)
            )
            self.choose_near_inputs()  # the RFs are twice as many as at the last choice
        tab = self.table
        if i_max >= 0 and lay.view(tab[k, i_max], "trust") > 0.5 and w_max > 0.1 * p.w_gen:
            tmpl = tab[k, i_max]
            M, D, alpha = (lay.view(tmpl, f).copy() for f in ("M", "D", "alpha"))
            beta0 = float(lay.view(tmpl, "beta0"))
            n_proj = int(lay.view(tmpl, "R"))
        else:
            M, D, alpha = p.init_M, p.init_D, p.init_alpha
            beta0 = float(yk)
            n_proj = 2 if self.n_in > 1 else 1
        init_rf_rows(lay, tab[k, count], xn, n_proj, M, D, alpha, beta0, p.init_lambda)
        self.sync_scan(k, count)
        self.count[k] = count + 1

    def prune_one(self, k: int, i: int, j: int) -> None:
        """Remove the narrower (larger ``trace(D)``) of RFs ``i`` and ``j`` of output ``k``.

        The reference library's C code removes the one with the smaller trace, its Matlab
        code and documentation the one with the larger; this follows the latter.
        """
        D = self.layout.view(self.table[k], "D")
        tr = D.sum(axis=-1) if self.diag_only else np.trace(D, axis1=-2, axis2=-1)
        victim = i if tr[i] > tr[j] else j
        last = int(self.count[k]) - 1
        for arr in (self.table, self.scan, self.near):
            arr[k, victim] = arr[k, last]
            arr[k, last] = 0.0
        self.count[k] = last


def _doubled(table: NDArray[np.float64]) -> NDArray[np.float64]:
    """``table`` ``(n_out, k_cap, ...)`` with room for ``2 k_cap`` RFs (the new ones zero)."""
    grown = np.zeros((table.shape[0], 2 * table.shape[1], *table.shape[2:]))
    grown[:, : table.shape[1]] = table
    return grown
