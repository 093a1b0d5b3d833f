"""The trustworthy RFs of all outputs, compacted for prediction.

A :class:`PredictCache` is built from an :class:`.rf_table.RFTable` after updates (the
model drops it whenever it learns) and read by both backends' ``predict``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .receptive_field import project
from .rf_table import RFTable

__all__ = ["PredictCache"]


class PredictCache:
    """Trustworthy RFs of all outputs, compacted for prediction.

    With ``T`` trustworthy RFs (those of output 0 first) and ``rm`` the largest R:

    - ``c``, ``mean_x``: (T, n_in); ``metric``: diag(D) (T, n_in) or M (T, n_in, n_in);
    - ``W``: (T, rm, n_in), effective projection directions, ``s_j = W_j . (x - mean_x)``
      equals the PLS recursion ``s_j = U_j . x_j, x_{j+1} = x_j - P_j s_j``; rows
      ``j >= R'`` (directions not yet trusted) are zero;
    - ``beta``: (T, rm), zero beyond R'; ``SSs2``: (T, rm), one beyond R'; ``n_used``: (T,)
      R'; ``beta0``: (T,); ``sigma2``: (T,) the leave-one-out error variance;
    - ``g``: (T, n_in), ``g0``: (T,), each local model as one linear map ``g0 + g . x``;
    - ``start``: (n_out + 1,) first RF of each output; ``pos``: (T,) column of each RF in
      an (n_out, width) zero-padded layout used by :meth:`per_output`.
    """

    def __init__(self, rfs: RFTable) -> None:
        lay = rfs.layout
        n = rfs.n_in
        self.diag_only = rfs.diag_only
        trust = lay.view(rfs.table, "trust") > 0.5
        trust &= np.arange(rfs.table.shape[1]) < rfs.count[:, None]
        o_idx, k_idx = np.nonzero(trust)
        rows = rfs.table[o_idx, k_idx]
        self.n = len(rows)
        self.n_in = n
        self.n_out = rfs.n_out
        R = lay.view(rows, "R").astype(np.intp)
        ar = np.arange(self.n)
        n_data = lay.view(rows, "n_data")
        n_used = np.maximum(np.where(n_data[ar, R - 1] > 2 * n, R, R - 1), 1)
        self.n_used = n_used.astype(np.int64)
        self.rm = rm = int(n_used.max(initial=1))
        used = np.arange(rm) < n_used[:, None]
        self.c = lay.view(rows, "c").copy()
        self.mean_x = lay.view(rows, "mean_x").copy()
        self.metric = np.ascontiguousarray(rfs.metric(rows))
        # the projections are linear in x - mean_x: project the unit vectors once
        s, _ = project(np.eye(n)[:, None, :], lay.view(rows, "U"), lay.view(rows, "P"), rm)
        self.W = np.ascontiguousarray(np.moveaxis(s, 0, -1) * used[:, :, None])
        self.beta = np.where(used, lay.view(rows, "beta")[:, :rm], 0.0)
        self.SSs2 = np.where(used, lay.view(rows, "SSs2")[:, :rm], 1.0)
        self.beta0 = lay.view(rows, "beta0").copy()
        # the whole local model as one linear map: y = g0 + g . x
        self.g = np.ascontiguousarray(np.sum(self.beta[:, :, None] * self.W, axis=1))
        self.g0 = self.beta0 - np.sum(self.g * self.mean_x, axis=1)
        i = n_used - 1
        denom = lay.view(rows, "sum_w")[ar, i] - lay.view(rows, "SSp")
        denom = np.where(np.abs(denom) > 1e-10, denom, 1e-10)
        self.sigma2 = lay.view(rows, "sum_e_cv2")[ar, i] / denom
        per = np.bincount(o_idx, minlength=self.n_out)
        self.start = np.concatenate([[0], np.cumsum(per)]).astype(np.int64)
        # column of each RF when its output's RFs are padded to the same width
        self.width = int(per.max(initial=0))
        self.pos = o_idx * self.width + (ar - self.start[o_idx])

    def per_output(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sum ``values`` (b, T) over the RFs of each output -> (b, n_out)."""
        padded = np.zeros((len(values), self.n_out * self.width))
        padded[:, self.pos] = values
        return padded.reshape(len(values), self.n_out, self.width).sum(axis=-1)
