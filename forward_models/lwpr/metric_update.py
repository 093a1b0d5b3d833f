"""The numpy distance-metric step of an RF update (the library's ``update_distance_metric``).

A gradient step on the Cholesky factor ``M`` of each active RF's metric ``D = M^T M``,
vectorised over the RF rows, as the steps :func:`metric_cost_derivatives`,
:func:`metric_step`, :func:`metric_from_factor` and :func:`update_traces`; each has a
compiled twin in :mod:`._jit` (``_metric_cost_derivatives``, ``_metric_step_diag`` and
``_metric_step_full``, ``_metric_from_factor``, ``_update_traces``).

Shapes: ``a`` RF rows, ``rm`` projection columns, metric fields ``(a, n)`` (diagonal) or
``(a, n, n)`` (full, ``M`` upper triangular).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .receptive_field import LocalParams

__all__ = [
    "CostDerivatives",
    "MetricStep",
    "metric_cost_derivatives",
    "metric_from_factor",
    "metric_step",
    "update_metric",
    "update_traces",
]


class CostDerivatives(NamedTuple):
    """What the metric step needs of the leave-one-out cost, each ``(a,)`` unless said.

    Attributes:
        Ps: ``(a, rm)`` ``s_j / SSs2_j`` of the directions with data, else 0.
        Pse: ``(a, rm)`` ``e * Ps``.
        lev: the leverage ``w * sum_j Ps_j s_j``.
        T: the weight ``min(1, sum_e2 / sum_e_cv2)^4`` of the step.
        dJ1dw: the derivative of the cost by the activation.
        d2J1dw2: its second derivative (``None`` without meta learning).
        W: ``sum_w`` of the first direction.
    """

    Ps: NDArray[np.float64]
    Pse: NDArray[np.float64]
    lev: NDArray[np.float64]
    T: NDArray[np.float64]
    dJ1dw: NDArray[np.float64]
    d2J1dw2: NDArray[np.float64] | None
    W: NDArray[np.float64]


class MetricStep(NamedTuple):
    """A proposed metric step, of the metric's shape.

    Attributes:
        dM: the step (``M - dM`` unless it is too large).
        M: the new factor.
        alpha: the new learning rates.
        b: the new log learning rates (``None`` without meta learning).
        h: the new meta-learning traces (``None`` without meta learning).
    """

    dM: NDArray[np.float64]
    M: NDArray[np.float64]
    alpha: NDArray[np.float64]
    b: NDArray[np.float64] | None
    h: NDArray[np.float64] | None


def _triu_mask(n: int) -> NDArray[np.bool_]:
    return np.triu(np.ones((n, n), dtype=bool))


def update_metric(
    v: dict[str, NDArray[np.float64]],
    xn: NDArray[np.float64],
    w: NDArray[np.float64],
    dwdq: NDArray[np.float64],
    d2wdq2: NDArray[np.float64],
    s: NDArray[np.float64],
    ss2: NDArray[np.float64],
    e: NDArray[np.float64],
    e_cv: NDArray[np.float64],
    i_cv: NDArray[np.intp],
    lam: NDArray[np.float64],
    n_data: NDArray[np.float64],
    valid: NDArray[np.bool_],
    prm: LocalParams,
) -> None:
    """Gradient step on the Cholesky factor M of D, in place.

    Rows whose first projection has too little forgetting-weighted data are left alone.
    A step on an element larger than a tenth of the largest ``|M|`` halves that element's
    learning rate instead of being taken; a row whose step is not finite is skipped.

    Args:
        v: field views of ``a`` RF rows.
        xn: ``(n,)`` normalised input.
        w: ``(a,)`` activations.
        dwdq: ``(a,)`` their first derivatives by ``q``.
        d2wdq2: ``(a,)`` their second derivatives by ``q``.
        s: ``(a, rm)`` projections with the new ``U``, ``P``, zero beyond R.
        ss2: ``(a, rm)`` the new ``SSs2``.
        e: ``(a,)`` fitting errors.
        e_cv: ``(a,)`` the leave-one-out errors of the prediction.
        i_cv: ``(a,)`` their direction.
        lam: ``(a, rm)`` the old forgetting factors.
        n_data: ``(a, rm)`` the old data counts.
        valid: ``(a, rm)`` ``j < R``.
        prm: the local hyperparameters.
    """
    ok = valid & (n_data * (1.0 - lam[:, :1]) > 0.1)  # (a, rm)
    rows = ok[:, 0]
    if not rows.any():
        return
    d = metric_cost_derivatives(v, w, s, ss2, e, e_cv, i_cv, ok, prm.meta)
    step = metric_step(v, xn, w, dwdq, d2wdq2, d, prm)
    D_new = metric_from_factor(step.M, prm.diag_only)
    axes = tuple(range(1, step.M.ndim))
    good = rows & np.all(np.isfinite(step.dM), axis=axes) & np.all(np.isfinite(D_new), axis=axes)
    g = good[(slice(None),) + (None,) * len(axes)]
    np.copyto(v["M"], step.M, where=g)
    np.copyto(v["D"], D_new, where=g)
    np.copyto(v["alpha"], step.alpha, where=g)
    if step.b is not None and step.h is not None:
        np.copyto(v["b"], step.b, where=g)
        np.copyto(v["h"], step.h, where=g)
    update_traces(v, w, s, e_cv, d.lev, d.T, lam, ok & good[:, None])


def metric_cost_derivatives(
    v: dict[str, NDArray[np.float64]],
    w: NDArray[np.float64],
    s: NDArray[np.float64],
    ss2: NDArray[np.float64],
    e: NDArray[np.float64],
    e_cv: NDArray[np.float64],
    i_cv: NDArray[np.intp],
    ok: NDArray[np.bool_],
    meta: bool,
) -> CostDerivatives:
    """The leverage, the step weight and the derivatives of the leave-one-out cost.

    Arguments as in :func:`update_metric`; ``ok`` ``(a, rm)`` the directions with enough
    data; ``meta``: also the second derivative.
    """
    ar = np.arange(len(w))
    rm = s.shape[1]
    Ps = np.where(ok, s / ss2, 0.0)
    Pse = e[:, None] * Ps
    lev = w * np.sum(Ps * s, axis=1)
    W = v["sum_w"][:, 0]
    E = v["sum_e_cv2"][ar, i_cv]
    T = np.minimum(1.0, v["sum_e2"] / (E + 1e-10)) ** 4  # = min(1, ratio^4), no overflow
    H = v["H"][:, :rm]
    r = v["r"][:, :rm]
    dJ1dw = (-E / W + e_cv * e_cv - np.sum(2.0 * Pse * H + 2.0 * Ps * Ps * r, axis=1)) / W
    d2J1dw2 = None
    if meta:
        sPse = np.sum(s * Pse, axis=1)
        d2J1dw2 = (
            2.0 * (e * e * lev / w - e_cv * e_cv / W)
            + E / (W * W)
            + 4.0 * np.sum((Pse / W[:, None] + Ps * sPse[:, None]) * H, axis=1)
        ) / W
    return CostDerivatives(Ps, Pse, lev, T, dJ1dw, d2J1dw2, W)


def metric_step(
    v: dict[str, NDArray[np.float64]],
    xn: NDArray[np.float64],
    w: NDArray[np.float64],
    dwdq: NDArray[np.float64],
    d2wdq2: NDArray[np.float64],
    d: CostDerivatives,
    prm: LocalParams,
) -> MetricStep:
    """The proposed step on M, and the learning rates (meta-learnt with ``prm.meta``).

    A step larger than a tenth of the largest ``|M|`` of its row halves the learning rate
    instead of being taken. With a full metric only the upper triangle moves.
    """
    n = prm.n_in
    pen = prm.penalty / n
    dx = xn - v["c"]
    M = v["M"]
    D = v["D"]
    if prm.diag_only:
        dx2 = dx * dx
        dqdM = 2.0 * M * dx2
        dJ2dM = 4.0 * pen * D * M
        col: tuple[slice | None, ...] = (slice(None), None)
    else:
        upper = _triu_mask(n)
        mdx = np.einsum("aij,aj->ai", M, dx)
        dx2 = (dx * dx)[:, None, :]
        dqdM = 2.0 * mdx[:, :, None] * dx[:, None, :] * upper
        dJ2dM = 4.0 * pen * np.einsum("aij,ajk->aik", M, D) * upper
        col = (slice(None), None, None)
    wW = (w / d.W)[col]
    dwdM = dwdq[col] * dqdM
    dJdM = wW * dJ2dM + dwdM * d.dJ1dw[col]
    Tc = d.T[col]

    alpha = v["alpha"]
    b = h_m = None
    if prm.meta:
        assert d.d2J1dw2 is not None
        d2wdM2 = d2wdq2[col] * dqdM * dqdM + 2.0 * dwdq[col] * dx2
        if prm.diag_only:
            d2J2dM2 = 2.0 * pen * (2.0 * D + 4.0 * M * M)
        else:
            diagD = np.diagonal(D, axis1=1, axis2=2)[:, None, :]
            rowsq = np.sum(M * M, axis=2)[:, :, None]
            d2J2dM2 = 4.0 * pen * (diagD + rowsq + M * M)
            d2wdM2 = d2wdM2 * upper
            d2J2dM2 = d2J2dM2 * upper
        d2JdM2 = wW * d2J2dM2 + d2wdM2 * d.dJ1dw[col] + dwdM * dwdM * d.d2J1dw2[col]
        b = np.clip(v["b"] - np.clip(prm.meta_rate * Tc * dJdM * v["h"], -0.1, 0.1), -10.0, 10.0)
        alpha_m = np.exp(b)
        h_m = v["h"] * np.maximum(0.0, 1.0 - alpha_m * d2JdM2 * Tc) - alpha_m * Tc * dJdM
    else:
        alpha_m = alpha

    dM = alpha_m * Tc * dJdM
    axes = tuple(range(1, M.ndim))
    max_m = np.max(np.abs(M), axis=axes)
    big = dM > 0.1 * max_m[col]
    M_new = np.where(big, M, M - dM)
    alpha_new = np.where(big, 0.5 * alpha_m, alpha_m)
    if not prm.diag_only:  # only the upper triangle of M is a parameter
        alpha_new = np.where(upper, alpha_new, alpha)
        if b is not None and h_m is not None:
            b = np.where(upper, b, v["b"])
            h_m = np.where(upper, h_m, v["h"])
    return MetricStep(dM, M_new, alpha_new, b, h_m)


def metric_from_factor(M: NDArray[np.float64], diag_only: bool) -> NDArray[np.float64]:
    """``D = M^T M`` for stacked factors (``M * M`` of the diagonals if ``diag_only``)."""
    if diag_only:
        return M * M
    return np.einsum("aki,akj->aij", M, M)


def update_traces(
    v: dict[str, NDArray[np.float64]],
    w: NDArray[np.float64],
    s: NDArray[np.float64],
    e_cv: NDArray[np.float64],
    lev: NDArray[np.float64],
    T: NDArray[np.float64],
    lam: NDArray[np.float64],
    okg: NDArray[np.bool_],
) -> None:
    """The memory terms ``H`` and ``r`` of the cost's gradient, in place, where ``okg``.

    ``okg`` ``(a, rm)``: directions with enough data of rows whose step was taken.
    """
    rm = s.shape[1]
    H = v["H"][:, :rm]
    r = v["r"][:, :rm]
    denom = 1.0 - lev
    denom = np.where(np.abs(denom) > 1e-12, denom, 1e-12)
    gain = (w / denom * T)[:, None]
    np.copyto(H, lam * H + gain * s * e_cv[:, None], where=okg)
    np.copyto(r, lam * r + gain * w[:, None] * (e_cv * e_cv)[:, None] * s * s, where=okg)
