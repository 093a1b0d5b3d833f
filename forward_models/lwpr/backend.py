"""The two implementations of LWPR's hot loops behind one interface.

A :class:`Backend` learns a run of samples into an :class:`.rf_table.RFTable`
(``update_sequence``: the RF updates of each sample, stopping at the first sample whose
update asks for a structure change, which the caller makes) and predicts from a
:class:`.predict_cache.PredictCache` (``predict``). Two implementations:

- :class:`NumbaBackend` (``"numba"``, the default): the compiled kernels of :mod:`._jit`;
- :class:`NumpyBackend` (``"numpy"``): numpy vectorised over the active RFs
  (:func:`.rf_update.update_rfs`), the reference twin the tests hold the kernels
  to. It is several times slower (docs/design-notes.md, "LWPR compiled kernels").

Both learn the same algorithm in the same order of steps; their models agree to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from . import _jit
from .predict_cache import PredictCache
from .receptive_field import (
    W_UPDATE_MIN,
    LocalParams,
    activation_q,
    far_distance,
    kernel_weights,
)
from .rf_table import RFTable
from .rf_update import update_rfs

__all__ = [
    "BACKENDS",
    "KERNELS",
    "NO_CONFIDENCE",
    "Backend",
    "NumbaBackend",
    "NumpyBackend",
    "UpdateOutcome",
    "UpdateParams",
    "make_backend",
]

#: Names accepted by ``LWPR(backend=...)``; ``"auto"`` is ``"numba"``.
BACKENDS = ("auto", "numba", "numpy")
#: Activation profiles, in the order of the compiled kernels' ``kernel`` code.
KERNELS = ("gaussian", "bisquare")
#: Confidence reported where no RF is active (the reference library's value).
NO_CONFIDENCE = 1e20
#: Elements of the largest temporary array of one numpy predict chunk.
_PREDICT_BUDGET = 1 << 20


@dataclass(frozen=True)
class UpdateParams:
    """What an update needs beyond the RF table.

    Attributes:
        local: the hyperparameters of the per-RF updates.
        w_gen: activation at or below which an output asks for a new RF.
        w_prune: activation above which the second most active RF asks to be pruned.
    """

    local: LocalParams
    w_gen: float
    w_prune: float

    @property
    def q_far(self) -> float:
        """:func:`.receptive_field.far_distance`: an RF this far plays no part."""
        return far_distance(self.local.kernel, self.w_gen, self.w_prune)


class UpdateOutcome(NamedTuple):
    """What the last sample learnt by ``update_sequence`` found, in normalised units.

    Attributes:
        y_pred: ``(n_out,)`` the prediction of the trustworthy RFs active at the sample,
            each taken after its update (0 where none).
        w_top: ``(n_out, 2)`` the two largest activations of each output among the RFs
            nearer than ``q_far``, before the update (0 where fewer).
        i_top: ``(n_out, 2)`` their RF indices (-1 where absent).
    """

    y_pred: NDArray[np.float64]
    w_top: NDArray[np.float64]
    i_top: NDArray[np.intp]

    @classmethod
    def empty(cls, n_out: int) -> UpdateOutcome:
        """Zeros, and -1 for the indices."""
        return cls(np.zeros(n_out), np.zeros((n_out, 2)), np.full((n_out, 2), -1, dtype=np.intp))


class Backend(Protocol):
    """The hot loops of LWPR: learning runs of samples, batched prediction."""

    name: str

    def update_sequence(
        self,
        rfs: RFTable,
        Xn: NDArray[np.float64],
        Yn: NDArray[np.float64],
        start: int,
        out: UpdateOutcome,
    ) -> tuple[int, int]:
        """Learn rows ``start, start + 1, ...`` of ``Xn`` ``(T, n_in)``, ``Yn`` ``(T, n_out)``.

        Each row's RF updates, up to and including the first row that
        :meth:`RFTable.needs_change`, whose change is left to the caller, as are the
        running moments of the inputs. ``Xn`` and ``Yn`` are normalised and C-contiguous.
        That row's (or else the last row's) findings are written to ``out``.

        Returns:
            ``(t, r_max)``: the row that needs the change (``T`` if none) and the largest R
            of its updated RFs (0 if none).
        """
        ...

    def predict(
        self, cache: PredictCache, Xn: NDArray[np.float64], cutoff: float, conf: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """Prediction ``(B, n_out)`` (and confidence, if ``conf``) at ``Xn`` ``(B, n_in)``.

        In normalised units, from the RFs activated more than ``cutoff``; 0 and
        :data:`NO_CONFIDENCE` where none is. Each row is computed on its own, so a row's
        result does not depend on the batch it is in.
        """
        ...


def make_backend(name: str, params: UpdateParams) -> Backend:
    """The backend called ``name`` (one of :data:`BACKENDS`) for a model of ``params``."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', got {name!r}")
    return NumpyBackend(params) if name == "numpy" else NumbaBackend(params)


def _no_prediction(
    B: int, n_out: int, conf: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Outputs ``(B, n_out)`` where no RF is active: 0, and :data:`NO_CONFIDENCE`."""
    return np.zeros((B, n_out)), np.full((B, n_out), NO_CONFIDENCE) if conf else None


class NumbaBackend:
    """The compiled kernels of :mod:`._jit`."""

    name = "numba"

    def __init__(self, params: UpdateParams) -> None:
        self.params = params
        self._kernel = KERNELS.index(params.local.kernel)
        self._q_far = params.q_far

    def update_sequence(
        self,
        rfs: RFTable,
        Xn: NDArray[np.float64],
        Yn: NDArray[np.float64],
        start: int,
        out: UpdateOutcome,
    ) -> tuple[int, int]:
        """See :meth:`Backend.update_sequence`."""
        p = self.params.local
        lay = rfs.layout
        t, r_max = _jit.update_sequence(
            rfs.table, rfs.scan, rfs.near, rfs.near_inputs, rfs.count, Xn, Yn, start,
            lay.offsets_for(_jit.FIELDS), p.n_in, lay.r_cap, p.diag_only, p.update_D, p.meta,
            p.meta_rate, p.penalty, p.init_lambda, p.final_lambda, p.tau_lambda,
            p.add_threshold, self._kernel, self._q_far, self.params.w_gen, self.params.w_prune,
            out.y_pred, out.w_top, out.i_top,
        )  # fmt: skip
        return int(t), int(r_max)

    def predict(
        self, cache: PredictCache, Xn: NDArray[np.float64], cutoff: float, conf: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """See :meth:`Backend.predict`."""
        Y, C = _no_prediction(len(Xn), cache.n_out, conf)
        if cache.n == 0:
            return Y, C
        _jit.predict_rows(
            Xn, cache.c, cache.metric.reshape(cache.n, -1, cache.n_in), cache.mean_x, cache.W,
            cache.beta, cache.beta0, cache.SSs2, cache.sigma2, cache.n_used, cache.g, cache.g0,
            cache.start, cache.diag_only, self._kernel, float(cutoff), conf, Y,
            C if C is not None else Y[:0],
        )  # fmt: skip
        return Y, C


class NumpyBackend:
    """numpy vectorised over the active RFs: the reference twin of :class:`NumbaBackend`.

    It reads neither screening cache (``RFTable.scan``, ``near``) but keeps both in sync,
    so that the table is the same whichever backend learnt it.
    """

    name = "numpy"

    def __init__(self, params: UpdateParams) -> None:
        self.params = params
        self._q_far = params.q_far

    def update_sequence(
        self,
        rfs: RFTable,
        Xn: NDArray[np.float64],
        Yn: NDArray[np.float64],
        start: int,
        out: UpdateOutcome,
    ) -> tuple[int, int]:
        """See :meth:`Backend.update_sequence`."""
        for t in range(start, len(Xn)):
            r_max = self.update_sample(rfs, Xn[t], Yn[t], out)
            if rfs.needs_change(r_max, out.w_top):
                return t, r_max
        return len(Xn), 0

    def update_sample(
        self, rfs: RFTable, xn: NDArray[np.float64], yn: NDArray[np.float64], out: UpdateOutcome
    ) -> int:
        """Update all active RFs at ``xn`` ``(n_in,)`` towards ``yn`` ``(n_out,)``.

        Writes the sample's findings to ``out``; returns the largest number of projections
        among the updated RFs.
        """
        lay = rfs.layout
        p = self.params.local
        n_out = rfs.n_out
        kmax = int(rfs.count.max())
        out.y_pred[:] = 0.0
        out.w_top[:] = 0.0
        out.i_top[:] = -1
        if kmax == 0:
            return 0
        sub = rfs.table[:, :kmax]
        q = activation_q(xn - lay.view(sub, "c"), rfs.metric(sub), p.diag_only)
        w_all, dwdq, d2wdq2 = kernel_weights(q, p.kernel)
        # a far RF plays no part (far_distance); the kernel does not sum its whole distance
        far = q >= self._q_far
        w_all[(np.arange(kmax) >= rfs.count[:, None]) | far] = 0.0
        order = np.argsort(-w_all, axis=1, kind="stable")[:, :2]
        n_top = min(2, kmax)
        out.i_top[:, :n_top] = order
        out.w_top[:, :n_top] = np.take_along_axis(w_all, order, axis=1)
        out.i_top[out.w_top <= 0.0] = -1
        o_idx, k_idx = np.nonzero(w_all > W_UPDATE_MIN)
        if len(o_idx) == 0:
            return 0
        G = rfs.table[o_idx, k_idx]
        w = w_all[o_idx, k_idx]
        with np.errstate(all="ignore"):
            y_local, trust = update_rfs(
                lay, G, xn, yn[o_idx], w, dwdq[o_idx, k_idx], d2wdq2[o_idx, k_idx], p
            )
        # an RF whose update is not finite keeps its previous state
        finite = np.isfinite(G).all(axis=1) & np.isfinite(y_local)
        keep = finite.nonzero()[0]
        rfs.table[o_idx[keep], k_idx[keep]] = G[keep]
        rfs.sync_scan(o_idx[keep], k_idx[keep])
        r_max = int(lay.view(G[keep], "R").max(initial=0))
        wt = w * (trust & finite)
        sw = np.bincount(o_idx, weights=wt, minlength=n_out)
        swy = np.bincount(o_idx, weights=wt * np.where(finite, y_local, 0.0), minlength=n_out)
        np.divide(swy, sw, out=out.y_pred, where=sw > 0)
        return r_max

    def predict(
        self, cache: PredictCache, Xn: NDArray[np.float64], cutoff: float, conf: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """See :meth:`Backend.predict`."""
        B = len(Xn)
        Y, C = _no_prediction(B, cache.n_out, conf)
        if cache.n == 0:
            return Y, C
        p = self.params.local
        per_row = cache.n * cache.n_in * max(cache.rm, 1 if p.diag_only else cache.n_in)
        chunk = max(1, _PREDICT_BUDGET // per_row)
        for start in range(0, B, chunk):
            X = Xn[start : start + chunk]
            w, _, _ = kernel_weights(
                activation_q(X[:, None, :] - cache.c, cache.metric, p.diag_only), p.kernel
            )
            w = np.where(w > cutoff, w, 0.0)
            z = X[:, None, None, :] - cache.mean_x[:, None, :]  # (b, T, 1, n)
            s = np.sum(cache.W * z, axis=-1)  # (b, T, rm), zero beyond R'
            yk = cache.beta0 + np.sum(cache.beta * s, axis=-1)
            sw = cache.per_output(w)
            swy = cache.per_output(w * yk)
            has = sw > 0
            safe = np.where(has, sw, 1.0)
            Y[start : start + chunk] = np.where(has, swy / safe, 0.0)
            if C is not None:
                lev = np.sum(s * s / cache.SSs2, axis=-1)
                sig2 = cache.sigma2 * (1.0 + w * lev)
                swy2 = cache.per_output(w * yk * yk)
                sws = cache.per_output(w * sig2)
                var = np.abs(sws + swy2 - swy * swy / safe)
                C[start : start + chunk] = np.where(has, np.sqrt(var) / safe, NO_CONFIDENCE)
        return Y, C
