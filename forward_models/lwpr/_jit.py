"""Compiled (numba) kernels of the LWPR update and prediction.

These loop over the RF table laid out by :class:`.receptive_field.RFLayout` and compute
the same quantities, in the same order of steps, as the numpy implementation
(:mod:`.rf_update` and :mod:`.metric_update` for an RF's update, one helper here per
function there; :meth:`.backend.NumpyBackend.predict`), which stays the reference ("slow
twin") the tests compare these kernels with, step by step, selectable with
``LWPR(backend="numpy")``.  numpy alone is too slow for the speed targets: its per-update
cost is a fixed number of small array operations whatever the number of RFs
(docs/design-notes.md, "LWPR compiled kernels"; ``python -m forward_models bench lwpr``).
numba is a required dependency of the package, and these kernels are the default backend.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# The kernels read the RF row through ``off``, the start column of each field listed
# here (see ``RFLayout.offsets_for``).  The list is spelled out in this file because
# numba's on-disk cache is invalidated only when this file changes.
FIELDS = (
    "c", "mean_x", "var_x", "M", "D", "alpha", "b", "h", "U", "P", "SXresYres", "SSXres",
    "SSs2", "sum_w", "n_data", "lam", "beta", "SSYres", "H", "r", "sum_e_cv2", "beta0",
    "sum_e2", "SSp", "trust", "R",
)  # fmt: skip
_I = {name: i for i, name in enumerate(FIELDS)}
F_C = _I["c"]
F_MEAN_X = _I["mean_x"]
F_VAR_X = _I["var_x"]
F_M = _I["M"]
F_D = _I["D"]
F_ALPHA = _I["alpha"]
F_B = _I["b"]
F_H = _I["h"]
F_U = _I["U"]
F_P = _I["P"]
F_SXY = _I["SXresYres"]
F_SSX = _I["SSXres"]
F_SSS2 = _I["SSs2"]
F_SUM_W = _I["sum_w"]
F_N_DATA = _I["n_data"]
F_LAM = _I["lam"]
F_BETA = _I["beta"]
F_SSY = _I["SSYres"]
F_HH = _I["H"]
F_R = _I["r"]
F_SEC = _I["sum_e_cv2"]
F_BETA0 = _I["beta0"]
F_SUM_E2 = _I["sum_e2"]
F_SSP = _I["SSp"]
F_TRUST = _I["trust"]
F_NPROJ = _I["R"]

W_UPDATE_MIN = 0.001
INIT_S2 = 1e-10
#: LLVM fast-math flags: reassociation (vectorised sums) but no assumption of finiteness,
#: so that NaN/inf checks keep working. numba compiles a function called from a fast-math
#: function with the caller's flags, whatever the callee's own decorator says (numba's
#: flag propagation): a helper "compiled without fast-math" is not so inside the update,
#: which is why the input moments are counted in numpy (``LWPR._learn``) and why
#: :func:`_all_finite` tests each entry rather than a sum. With reassociation LLVM also
#: orders the operands of a product by where they are defined: moving a definition (a
#: helper's argument computed elsewhere) changes the rounding, so the helpers below keep
#: the order of the statements they were split from.
_FAST = {"reassoc", "contract", "nsz", "arcp"}


@njit(cache=True, inline="always", fastmath=_FAST)
def _activation(srow, xn, n, diag):
    """Q = (x - c)^T D (x - c) from a scan row ``[c, diag(D)]`` or ``[c, M.ravel()]``."""
    q = 0.0
    if diag:
        for i in range(n):
            d = xn[i] - srow[i]
            q += srow[n + i] * d * d
    else:
        for a in range(n):
            t = 0.0
            for b in range(a, n):
                t += srow[n + a * n + b] * (xn[b] - srow[b])
            q += t * t
    return q


@njit(cache=True, inline="always", fastmath=_FAST)
def _partial_activation(nrow, xn, m):
    """Q of a diagonal metric summed over ``m`` of the inputs only: a lower bound of Q.

    From a ``near`` row ``[c[S], diag(D)[S]]`` and the sample's ``x[S]`` for the screened
    inputs ``S``; every term of Q is non-negative.
    """
    q = 0.0
    for i in range(m):
        d = xn[i] - nrow[i]
        q += nrow[m + i] * d * d
    return q


@njit(cache=True, inline="always", fastmath=_FAST)
def _kernel(q, kernel):
    """(w, dw/dq, d2w/dq2); kernel 0 = Gaussian, 1 = bisquare."""
    if kernel == 0:
        w = math.exp(-0.5 * q)
        return w, -0.5 * w, 0.25 * w
    e = 1.0 - 0.25 * q
    if e > 0.0:
        return e * e, -0.5 * e, 0.125
    return 0.0, 0.0, 0.0


@njit(cache=True)
def work_size(n, rcap):
    """Length of the scratch buffer :func:`_update_rf` carves its temporaries from."""
    return 8 * rcap + rcap * n + 5 * n + 5 * n * n


# ---------------------------------------------------------------------------------------
# The steps of one RF's update, each the twin of the numpy function of
# :mod:`.rf_update` or :mod:`.metric_update` named in its docstring (that one works on a stack of RF rows,
# these on one row ``row`` whose fields start at the columns ``off``). They are inlined
# into :func:`_update_rf` (numba IR inlining), and callable alone for the tests.
#
# No loop here both stores to memory and sums: LLVM vectorises such a loop behind a
# run-time check that its stores cannot overlap its loads, and runs it scalar (another
# order of summation, another rounding) when two arrays merely lie close together in the
# heap; the model learnt then depended on where the tables were allocated. A loop that
# only loads and sums is vectorised the same way at every address.
# ---------------------------------------------------------------------------------------
@njit(cache=True, inline="always", fastmath=_FAST)
def _update_means(row, off, xn, y, w, lam0, n, dxm):
    """Twin of ``update_means``: the running means; returns ``beta0``, writes ``dxm``.

    ``dxm`` ``(n,)`` receives ``xn`` minus the new ``mean_x``; ``lam0`` is the
    forgetting factor of the first projection (it weights the means).
    """
    swl = row[off[F_SUM_W]] * lam0
    inv = 1.0 / (swl + w)
    om = off[F_MEAN_X]
    ov = off[F_VAR_X]
    for i in range(n):
        mx = (swl * row[om + i] + w * xn[i]) * inv
        d = xn[i] - mx
        dxm[i] = d
        row[ov + i] = (swl * row[ov + i] + w * d * d) * inv
        row[om + i] = mx
    ob0 = off[F_BETA0]
    beta0 = (swl * row[ob0] + w * y) * inv
    row[ob0] = beta0
    return beta0


@njit(cache=True, inline="always", fastmath=_FAST)
def _project(row, off, dxm, R, n, s, z, xres, residuals):
    """Twin of ``project``: ``s[j] = U_j . x_j``, ``x_1 = dxm``, ``x_{j+1} = x_j - P_j s_j``.

    Writes ``s`` ``(>= R,)``; ``z`` ``(n,)`` is scratch; with ``residuals`` the inputs
    ``x_j`` are written to the rows of ``xres`` ``(>= R, n)``.
    """
    oU = off[F_U]
    oP = off[F_P]
    z[:] = dxm
    for j in range(R):
        if residuals:
            xres[j] = z
        acc = 0.0
        for i in range(n):
            acc += row[oU + j * n + i] * z[i]
        s[j] = acc
        if j + 1 < R:
            for i in range(n):
                z[i] -= row[oP + j * n + i] * acc


@njit(cache=True, inline="always", fastmath=_FAST)
def _cv_errors(row, off, s, yc, R, e_cv):
    """Twin of ``cv_errors``: ``e_cv[j] = yc - sum_{i <= j} beta_i s_i`` (old beta).

    A running sum that is stored: a recurrence, which no vectoriser reorders.
    """
    oBETA = off[F_BETA]
    acc = 0.0
    for j in range(R):
        acc += row[oBETA + j] * s[j]
        e_cv[j] = yc - acc


@njit(cache=True, inline="always", fastmath=_FAST)
def _update_regression(row, off, xres, s, e_cv, yc, w, lam, R, n):
    """Twin of ``update_regression``: the PLS statistics, U, P, beta and SSp."""
    oU = off[F_U]
    oP = off[F_P]
    oSXY = off[F_SXY]
    oSSX = off[F_SSX]
    oSS2 = off[F_SSS2]
    oSW = off[F_SUM_W]
    oBETA = off[F_BETA]
    oSSY = off[F_SSY]
    ssp_add = 0.0
    for j in range(R):
        yt = yc if j == 0 else e_cv[j - 1]
        lj = lam[j]
        row[oSW + j] = lj * row[oSW + j] + w
        ls = 0.9 + 0.1 * lj
        for i in range(n):
            row[oSXY + j * n + i] = ls * row[oSXY + j * n + i] + w * yt * xres[j, i]
        nrm2 = 0.0
        for i in range(n):
            nrm2 += row[oSXY + j * n + i] * row[oSXY + j * n + i]
        if nrm2 > 1e-24:
            inv_nrm = 1.0 / math.sqrt(nrm2)
            for i in range(n):
                row[oU + j * n + i] = row[oSXY + j * n + i] * inv_nrm
        ss2 = lj * row[oSS2 + j] + w * s[j] * s[j]
        row[oSS2 + j] = ss2
        ssy = lj * row[oSSY + j] + w * yt * s[j]
        row[oSSY + j] = ssy
        row[oBETA + j] = ssy / ss2
        inv_ss2 = 1.0 / ss2
        for i in range(n):
            v = lj * row[oSSX + j * n + i] + w * s[j] * xres[j, i]
            row[oSSX + j * n + i] = v
            row[oP + j * n + i] = v * inv_ss2
        ssp_add += w * s[j] * (w * s[j]) / ss2
    osp = off[F_SSP]
    row[osp] = lam[R - 1] * row[osp] + ssp_add


@njit(cache=True, inline="always", fastmath=_FAST)
def _local_prediction(row, off, s, nd, yc, R, n):
    """Twin of ``local_prediction``: ``(y_local - beta0, e, i_cv)`` with the new beta.

    The last direction counts once it has more than ``2 n`` data (R' directions);
    ``i_cv = max(R', 1) - 1`` indexes the leave-one-out error of the prediction.
    """
    oBETA = off[F_BETA]
    n_used = R if nd[R - 1] > 2 * n else R - 1
    y_local = 0.0
    for j in range(n_used):
        y_local += row[oBETA + j] * s[j]
    i_cv = max(n_used, 1) - 1
    return y_local, yc - y_local, i_cv


@njit(cache=True, inline="always", fastmath=_FAST)
def _update_errors(row, off, w, e, e_cv, lam, nd, R, n):
    """Twin of ``update_errors``: the error sums (once there are data); returns trust."""
    ose = off[F_SUM_E2]
    oSEC = off[F_SEC]
    if nd[0] * (1.0 - lam[0]) > 0.1:
        row[ose] = lam[R - 1] * row[ose] + w * e * e
        for j in range(R):
            row[oSEC + j] = lam[j] * row[oSEC + j] + w * e_cv[j] * e_cv[j]
    otr = off[F_TRUST]
    trust = row[otr] > 0.5 or nd[0] > 2 * n
    row[otr] = 1.0 if trust else 0.0
    return trust


@njit(cache=True, inline="always", fastmath=_FAST)
def _metric_cost_derivatives(row, off, w, s, e, ecv, i_cv, lam, nd, R, meta, Ps, Pse):
    """Twin of ``metric_cost_derivatives``: ``(lev, T, dJ1dw, d2J1dw2, W)``.

    The leverage ``lev``, the error-ratio weight ``T``, and the derivatives of the
    leave-one-out cost by the activation (``d2J1dw2`` only with ``meta``, else 0);
    ``W = sum_w[0]``. Writes ``Ps`` and ``Pse`` ``(>= R,)``.
    """
    oSS2 = off[F_SSS2]
    oH = off[F_HH]
    oR = off[F_R]
    lev = 0.0
    for j in range(R):
        Ps[j] = 0.0
        Pse[j] = 0.0
        if nd[j] * (1.0 - lam[0]) > 0.1:
            Ps[j] = s[j] / row[oSS2 + j]
            Pse[j] = e * Ps[j]
            lev += Ps[j] * s[j]
    lev *= w
    W = row[off[F_SUM_W]]
    E = row[off[F_SEC] + i_cv]
    T = min(1.0, row[off[F_SUM_E2]] / (E + 1e-10)) ** 4
    acc = 0.0
    for j in range(R):
        acc += 2.0 * Pse[j] * row[oH + j] + 2.0 * Ps[j] * Ps[j] * row[oR + j]
    dJ1dw = (-E / W + ecv * ecv - acc) / W
    d2J1dw2 = 0.0
    if meta:
        sPse = 0.0
        for j in range(R):
            sPse += s[j] * Pse[j]
        acc = 0.0
        for j in range(R):
            acc += (Pse[j] / W + Ps[j] * sPse) * row[oH + j]
        d2J1dw2 = (2.0 * (e * e * lev / w - ecv * ecv / W) + E / (W * W) + 4.0 * acc) / W
    return lev, T, dJ1dw, d2J1dw2, W


@njit(cache=True, inline="always", fastmath=_FAST)
def _metric_step_diag(
    row, off, dx, wW, dwdq, d2wdq2, dJ1dw, d2J1dw2, T, pen, meta, meta_rate, n,
    M_new, a_new, b_new, h_new,
):  # fmt: skip
    """Twin of ``metric_step`` for a diagonal metric: the proposed M, alpha, b, h.

    ``dx`` ``(n,)`` is the input minus the centre, ``wW = w / W``, ``pen = penalty / n``.
    A step larger than a tenth of the largest ``|M|`` halves the learning rate instead.
    Writes ``M_new``, ``a_new``, ``b_new``, ``h_new`` ``(n,)``; returns whether every step
    is finite.
    """
    oM = off[F_M]
    oD = off[F_D]
    oA = off[F_ALPHA]
    ob = off[F_B]
    oh = off[F_H]
    max_m = 0.0
    for t in range(n):
        max_m = max(max_m, abs(row[oM + t]))
    good = True
    for i in range(n):
        m = row[oM + i]
        dd = row[oD + i]
        dqdM = 2.0 * m * dx[i] * dx[i]
        dwdM = dwdq * dqdM
        dJdM = wW * (4.0 * pen * dd * m) + dwdM * dJ1dw
        alpha = row[oA + i]
        b_new[i] = row[ob + i]
        h_new[i] = row[oh + i]
        if meta:
            d2wdM2 = d2wdq2 * dqdM * dqdM + 2.0 * dwdq * dx[i] * dx[i]
            d2J2dM2 = 2.0 * pen * (2.0 * dd + 4.0 * m * m)
            d2JdM2 = wW * d2J2dM2 + d2wdM2 * dJ1dw + dwdM * dwdM * d2J1dw2
            step = min(0.1, max(-0.1, meta_rate * T * dJdM * row[oh + i]))
            bb = min(10.0, max(-10.0, row[ob + i] - step))
            alpha = math.exp(bb)
            b_new[i] = bb
            h_new[i] = row[oh + i] * max(0.0, 1.0 - alpha * d2JdM2 * T) - alpha * T * dJdM
        dM = alpha * T * dJdM
        if not math.isfinite(dM):
            good = False
        if dM > 0.1 * max_m:
            a_new[i] = 0.5 * alpha
            M_new[i] = m
        else:
            a_new[i] = alpha
            M_new[i] = m - dM
    return good


@njit(cache=True, inline="always", fastmath=_FAST)
def _metric_step_full(
    row, off, dx, wW, dwdq, d2wdq2, dJ1dw, d2J1dw2, T, pen, meta, meta_rate, n,
    M_new, a_new, b_new, h_new, mdx, rowsq,
):  # fmt: skip
    """Twin of ``metric_step`` for a full metric (M upper triangular, row-major ``n * n``).

    As :func:`_metric_step_diag`; the lower triangle keeps its values. ``mdx``,
    ``rowsq`` ``(n,)`` are scratch (``M dx`` and the squared norms of M's rows).
    """
    oM = off[F_M]
    oD = off[F_D]
    oA = off[F_ALPHA]
    ob = off[F_B]
    oh = off[F_H]
    max_m = 0.0
    for t in range(n * n):
        max_m = max(max_m, abs(row[oM + t]))
    good = True
    for a in range(n):
        acc = 0.0
        acc2 = 0.0
        for b in range(a, n):
            acc += row[oM + a * n + b] * dx[b]
            acc2 += row[oM + a * n + b] ** 2
        mdx[a] = acc
        rowsq[a] = acc2
    for a in range(n):
        for b in range(n):
            t = a * n + b
            m = row[oM + t]
            alpha = row[oA + t]
            b_new[t] = row[ob + t]
            h_new[t] = row[oh + t]
            if b < a:
                a_new[t] = alpha
                M_new[t] = m
                continue
            md = 0.0  # (M D)_ab
            for i in range(a, n):
                md += row[oM + a * n + i] * row[oD + i * n + b]
            dqdM = 2.0 * mdx[a] * dx[b]
            dwdM = dwdq * dqdM
            dJdM = wW * (4.0 * pen * md) + dwdM * dJ1dw
            if meta:
                d2wdM2 = d2wdq2 * dqdM * dqdM + 2.0 * dwdq * dx[b] * dx[b]
                d2J2dM2 = 4.0 * pen * (row[oD + b * n + b] + rowsq[a] + m * m)
                d2JdM2 = wW * d2J2dM2 + d2wdM2 * dJ1dw + dwdM * dwdM * d2J1dw2
                step = min(0.1, max(-0.1, meta_rate * T * dJdM * row[oh + t]))
                bb = min(10.0, max(-10.0, row[ob + t] - step))
                alpha = math.exp(bb)
                b_new[t] = bb
                h_new[t] = row[oh + t] * max(0.0, 1.0 - alpha * d2JdM2 * T) - (alpha * T * dJdM)
            dM = alpha * T * dJdM
            if not math.isfinite(dM):
                good = False
            if dM > 0.1 * max_m:
                a_new[t] = 0.5 * alpha
                M_new[t] = m
            else:
                a_new[t] = alpha
                M_new[t] = m - dM
    return good


@njit(cache=True, inline="always", fastmath=_FAST)
def _metric_from_factor(M_new, n, diag, D_new):
    """Twin of ``metric_from_factor``: ``D = M^T M`` into ``D_new``; whether it is finite."""
    if diag:
        for i in range(n):
            D_new[i] = M_new[i] * M_new[i]
    else:
        for i in range(n):
            for k in range(n):
                acc = 0.0
                for t in range(min(i, k) + 1):
                    acc += M_new[t * n + i] * M_new[t * n + k]
                D_new[i * n + k] = acc
    good = True
    for t in range(n if diag else n * n):
        if not math.isfinite(D_new[t]):
            good = False
    return good


@njit(cache=True, inline="always", fastmath=_FAST)
def _update_traces(row, off, w, s, ecv, lev, T, lam, nd, R):
    """Twin of ``update_traces``: the memory terms H and r of the cost's gradient."""
    oH = off[F_HH]
    oR = off[F_R]
    denom = 1.0 - lev
    if abs(denom) <= 1e-12:
        denom = 1e-12
    gain = w / denom * T
    for j in range(R):
        if nd[j] * (1.0 - lam[0]) > 0.1:
            row[oH + j] = lam[j] * row[oH + j] + gain * s[j] * ecv
            row[oR + j] = lam[j] * row[oR + j] + gain * w * (ecv * ecv) * s[j] * s[j]


@njit(cache=True, inline="always", fastmath=_FAST)
def _update_metric(
    row, off, xn, w, dwdq, d2wdq2, s, e, ecv, i_cv, lam, nd, R, n, diag, meta, meta_rate,
    penalty, Ps, Pse, dx, mdx, rowsq, M_new, a_new, b_new, h_new, D_new,
):  # fmt: skip
    """Twin of ``update_metric``: a gradient step on M (``update_distance_metric``).

    Taken only if it and the new D are finite everywhere.
    """
    # first, as in the monolith this was split from: with reassociation, LLVM orders the
    # operands of a product by where they are defined, so moving it changes the rounding
    pen = penalty / n
    lev, T, dJ1dw, d2J1dw2, W = _metric_cost_derivatives(
        row, off, w, s, e, ecv, i_cv, lam, nd, R, meta, Ps, Pse
    )
    wW = w / W
    oc = off[F_C]
    for i in range(n):
        dx[i] = xn[i] - row[oc + i]
    if diag:
        good = _metric_step_diag(
            row, off, dx, wW, dwdq, d2wdq2, dJ1dw, d2J1dw2, T, pen, meta, meta_rate, n,
            M_new, a_new, b_new, h_new,
        )  # fmt: skip
    else:
        good = _metric_step_full(
            row, off, dx, wW, dwdq, d2wdq2, dJ1dw, d2J1dw2, T, pen, meta, meta_rate, n,
            M_new, a_new, b_new, h_new, mdx, rowsq,
        )  # fmt: skip
    if not _metric_from_factor(M_new, n, diag, D_new):
        good = False
    if good:
        oM = off[F_M]
        oD = off[F_D]
        oA = off[F_ALPHA]
        ob = off[F_B]
        oh = off[F_H]
        for t in range(n if diag else n * n):
            row[oM + t] = M_new[t]
            row[oD + t] = D_new[t]
            row[oA + t] = a_new[t]
            if meta:
                row[ob + t] = b_new[t]
                row[oh + t] = h_new[t]
        _update_traces(row, off, w, s, ecv, lev, T, lam, nd, R)


@njit(cache=True, inline="always", fastmath=_FAST)
def _wants_projection(row, off, lam, nd, R, n, rcap, add_threshold):
    """Twin of ``wants_projection``: whether to add a PLS direction (old n_data, lambda).

    The last direction must have cut the leave-one-out error to below ``add_threshold``
    of the previous one's, with enough data; and the table must have a free column.
    """
    if not (R < n and R >= 2 and R < rcap):
        return False
    oSEC = off[F_SEC]
    oSW = off[F_SUM_W]
    lam_last = lam[R - 1]
    mse_last = row[oSEC + R - 1] / row[oSW + R - 1] + 1e-10
    mse_prev = row[oSEC + R - 2] / row[oSW + R - 2] + 1e-10
    return (
        mse_last < add_threshold * mse_prev
        and nd[R - 1] > 0.99 * nd[0]
        and nd[R - 1] * (1.0 - lam_last) > 0.5
    )


@njit(cache=True, inline="always", fastmath=_FAST)
def _forget(row, off, lam, nd, R, tau_lambda, final_lambda):
    """Twin of ``forget``: count the sample into n_data, move lambda along its schedule."""
    oND = off[F_N_DATA]
    oLAM = off[F_LAM]
    for j in range(R):
        row[oND + j] = lam[j] * nd[j] + 1.0
        row[oLAM + j] = tau_lambda * lam[j] + final_lambda * (1.0 - tau_lambda)


@njit(cache=True, inline="always", fastmath=_FAST)
def _append_projection(row, off, R, n, init_lambda):
    """Twin of ``append_projection``: a new PLS direction ``e_{R+1}`` in column ``R``."""
    j = R
    oU = off[F_U]
    oP = off[F_P]
    oSXY = off[F_SXY]
    oSSX = off[F_SSX]
    for i in range(n):
        row[oU + j * n + i] = 0.0
        row[oP + j * n + i] = 0.0
        row[oSXY + j * n + i] = 0.0
        row[oSSX + j * n + i] = 0.0
    row[oU + j * n + j] = 1.0
    row[oP + j * n + j] = 1.0
    row[off[F_BETA] + j] = 0.0
    row[off[F_SSY] + j] = 0.0
    row[off[F_HH] + j] = 0.0
    row[off[F_R] + j] = 0.0
    row[off[F_SEC] + j] = 0.0
    row[off[F_N_DATA] + j] = 0.0
    row[off[F_SSS2] + j] = INIT_S2
    row[off[F_SUM_W] + j] = 1e-10
    row[off[F_LAM] + j] = init_lambda
    row[off[F_SSP]] = 0.0
    row[off[F_NPROJ]] = R + 1


@njit(cache=True, fastmath=_FAST)
def _update_rf(
    row, xn, y, w, dwdq, d2wdq2, off, n, rcap, diag, update_D, meta,
    meta_rate, penalty, init_lambda, final_lambda, tau_lambda, add_threshold, work,
):  # fmt: skip
    """Update one RF row in place (twin of ``update_rfs``); returns (y_local, trustworthy).

    The steps are those of :func:`.rf_update.update_rfs`, in its order, each an
    inlined helper above. ``work`` is a scratch buffer of :func:`work_size` floats (no
    allocation per RF).
    """
    R = int(row[off[F_NPROJ]])
    lam = work[0:rcap]
    nd = work[rcap : 2 * rcap]
    s = work[2 * rcap : 3 * rcap]
    e_cv = work[3 * rcap : 4 * rcap]
    Ps = work[4 * rcap : 5 * rcap]
    Pse = work[5 * rcap : 6 * rcap]
    p = 8 * rcap
    xres = work[p : p + rcap * n].reshape((rcap, n))
    p += rcap * n
    dxm = work[p : p + n]
    z = work[p + n : p + 2 * n]
    dx = work[p + 2 * n : p + 3 * n]
    mdx = work[p + 3 * n : p + 4 * n]
    rowsq = work[p + 4 * n : p + 5 * n]
    p += 5 * n
    nn = n * n
    M_new = work[p : p + nn]
    a_new = work[p + nn : p + 2 * nn]
    b_new = work[p + 2 * nn : p + 3 * nn]
    h_new = work[p + 3 * nn : p + 4 * nn]
    D_new = work[p + 4 * nn : p + 5 * nn]
    oLAM = off[F_LAM]
    oND = off[F_N_DATA]
    for j in range(R):
        lam[j] = row[oLAM + j]
        nd[j] = row[oND + j]

    beta0 = _update_means(row, off, xn, y, w, lam[0], n, dxm)
    yc = y - beta0
    # PLS regression update, with the projections by the old U, P
    _project(row, off, dxm, R, n, s, z, xres, True)
    _cv_errors(row, off, s, yc, R, e_cv)
    _update_regression(row, off, xres, s, e_cv, yc, w, lam, R, n)
    # prediction with the new U, P
    _project(row, off, dxm, R, n, s, z, xres, False)
    y_local, e, i_cv = _local_prediction(row, off, s, nd, yc, R, n)
    ecv = e_cv[i_cv]
    trust = _update_errors(row, off, w, e, e_cv, lam, nd, R, n)
    y_local += beta0
    if update_D and nd[0] * (1.0 - lam[0]) > 0.1:
        _update_metric(
            row, off, xn, w, dwdq, d2wdq2, s, e, ecv, i_cv, lam, nd, R, n, diag, meta,
            meta_rate, penalty, Ps, Pse, dx, mdx, rowsq, M_new, a_new, b_new, h_new, D_new,
        )  # fmt: skip
    add = _wants_projection(row, off, lam, nd, R, n, rcap, add_threshold)
    _forget(row, off, lam, nd, R, tau_lambda, final_lambda)
    if add:
        _append_projection(row, off, R, n, init_lambda)
    return y_local, trust


@njit(cache=True)
def _all_finite(row, value):
    """Whether ``value`` and every entry of ``row`` are finite.

    A test of each entry, not of a sum: with reassociation (the update's fast-math flags,
    which numba gives the functions a fast-math function calls), a sum of the row tested
    with ``math.isfinite`` let an RF keep an infinite input variance. ``x * 0 == 0`` holds
    exactly for finite ``x`` and cannot be folded without the flags that assume finite
    values (``nnan``, ``ninf``: :data:`_FAST` has neither), and the AND has no rounding.
    """
    ok = value * 0.0 == 0.0
    for t in range(row.shape[0]):
        ok &= row[t] * 0.0 == 0.0
    return ok


@njit(cache=True, fastmath=_FAST)
def _update_outputs(
    table, scan, near, near_inputs, count, xn, yn, off, n, rcap, diag, update_D, meta,
    meta_rate, penalty, init_lambda, final_lambda, tau_lambda, add_threshold, kernel, q_far,
    y_pred, w_top, i_top, backup, work, q_all, x_near,
):  # fmt: skip
    """One LWPR update of every output's RFs, in place.

    The hyperparameter arguments are those of :class:`.core.LWPR` of the same names.

    Args:
        table: ``(n_out, k_cap, width)`` RF table.
        scan: ``(n_out, k_cap, n + msize)`` contiguous copy of each RF's ``c`` and
            ``diag(D)`` (``diag``) or ``M`` (full), which every update reads for every RF;
            kept in sync.
        near: ``(n_out, k_cap, 2 m)`` copy of ``c`` and ``diag(D)`` of the ``m`` inputs
            ``near_inputs`` (``m = 0``: none), kept in sync; an RF whose partial distance
            over them reaches ``q_far`` is far without its whole scan row being read.
        near_inputs: ``(m,)`` int indices of those inputs.
        count: ``(n_out,)`` RFs per output.
        xn: ``(n,)`` normalised input.
        yn: ``(n_out,)`` normalised target.
        off: ``(len(FIELDS),)`` int start column in a table row of each field of
            :data:`FIELDS`.
        n: input dimension ``n_in``.
        rcap: number of stored PLS columns (``r_cap``).
        diag: ``diag_only``: the metric is diagonal, ``scan`` holds ``diag(D)``.
        update_D: learn the distance metric.
        meta: meta-learn the metric's learning rates.
        meta_rate: meta learning rate.
        penalty: weight ``gamma`` of the smoothness penalty on ``D``.
        init_lambda: initial forgetting factor of a new PLS direction.
        final_lambda: final forgetting factor of the schedule.
        tau_lambda: rate of the forgetting-factor schedule.
        add_threshold: leave-one-out error ratio below which a PLS direction is added.
        kernel: activation profile, 0 Gaussian, 1 bisquare.
        q_far: ``receptive_field.far_distance``: an RF at least this far plays no part.
        y_pred: ``(n_out,)`` output, the prediction (normalised units).
        w_top: ``(n_out, 2)`` output, the two largest activations per output among the
            RFs nearer than ``q_far`` (0 where fewer), taken before the update.
        i_top: ``(n_out, 2)`` output, their RF indices (-1 if absent).
        backup: ``(width,)`` scratch row.
        work: ``(work_size(n, rcap),)`` scratch buffer of :func:`_update_rf`.
        q_all: ``(k_cap,)`` scratch distances.
        x_near: ``(m,)`` scratch, the sample's inputs ``near_inputs``.

    Returns:
        The largest R of the updated RFs.
    """
    n_out = table.shape[0]
    # activation > W_UPDATE_MIN  <=>  q < q_active (slightly larger bound, rechecked)
    q_active = -2.0 * math.log(W_UPDATE_MIN) * 1.0001 if kernel == 0 else 4.0
    q_update = min(q_active, q_far)  # nearer than both: possibly active, and not far
    r_max = 0
    m = near.shape[2] // 2
    for t in range(m):
        x_near[t] = xn[near_inputs[t]]
    for k in range(n_out):
        # pass 1: distances of all RFs (a tight loop over the contiguous scan table); the
        # activation decreases with q, so the two most active RFs have the smallest q
        q1 = np.inf
        q2 = np.inf
        i1 = -1
        i2 = -1
        for i in range(count[k]):
            if m > 0:
                q = _partial_activation(near[k, i], x_near, m)
                if q >= q_far:
                    q_all[i] = q
                    continue
            q = _activation(scan[k, i], xn, n, diag)
            q_all[i] = q
            if q >= q_far:
                continue
            if q < q1:
                q2, i2 = q1, i1
                q1, i1 = q, i
            elif q < q2:
                q2, i2 = q, i
        w1 = _kernel(q1, kernel)[0] if i1 >= 0 else 0.0
        w2 = _kernel(q2, kernel)[0] if i2 >= 0 else 0.0
        if w1 <= 0.0:
            i1 = -1
        if w2 <= 0.0:
            i2 = -1
        # pass 2: update the active RFs
        sw = 0.0
        swy = 0.0
        for i in range(count[k]):
            if not q_all[i] < q_update:
                continue
            w, dwdq, d2wdq2 = _kernel(q_all[i], kernel)
            if not w > W_UPDATE_MIN:
                continue
            row = table[k, i]
            backup[:] = row
            y_local, trust = _update_rf(
                row, xn, yn[k], w, dwdq, d2wdq2, off, n, rcap, diag, update_D, meta,
                meta_rate, penalty, init_lambda, final_lambda, tau_lambda, add_threshold, work,
            )  # fmt: skip
            if not _all_finite(row, y_local):  # the RF keeps its previous state
                row[:] = backup
                continue
            srow = scan[k, i]
            om = off[F_D] if diag else off[F_M]
            for t in range(srow.shape[0] - n):
                srow[n + t] = row[om + t]
            for t in range(m):
                near[k, i, m + t] = row[off[F_D] + near_inputs[t]]
            r_max = max(r_max, int(row[off[F_NPROJ]]))
            if trust:
                sw += w
                swy += w * y_local
        y_pred[k] = swy / sw if sw > 0.0 else 0.0
        w_top[k, 0] = w1
        w_top[k, 1] = w2
        i_top[k, 0] = i1
        i_top[k, 1] = i2
    return r_max


@njit(cache=True, fastmath=_FAST)
def update_sequence(
    table, scan, near, near_inputs, count, Xn, Yn, start, off, n, rcap, diag, update_D, meta,
    meta_rate, penalty, init_lambda, final_lambda, tau_lambda, add_threshold, kernel, q_far,
    w_gen, w_prune, y_pred, w_top, i_top,
):  # fmt: skip
    """:func:`_update_outputs` on rows ``start, start + 1, ...`` in turn, until a structure change.

    A sample whose update leaves the model's structure as it is (no RF to add or prune, no
    PLS column to widen the table by) is finished here; the loop stops at the first sample
    that needs such a change, after its RF updates, and leaves the change to the caller
    (:meth:`.core.LWPR.update_many`), as it leaves the running moments of the inputs.

    ``Xn`` ``(T, n)`` and ``Yn`` ``(T, n_out)`` are the normalised samples, ``start`` the
    first row to learn; ``w_gen`` and ``w_prune`` the activations below which an RF is
    added and above which the second of two overlapping RFs is pruned. The other arguments
    are those of :func:`_update_outputs`; ``y_pred``, ``w_top`` and ``i_top`` hold the
    outputs of the last sample learnt. The only entry point of the update: a single
    update is a sequence of one row, so that both run the same machine code (nothing
    guarantees that LLVM optimises two inlined copies of fast-math code alike).

    Returns:
        ``(t, r_max)``: the row the loop stopped at (``T`` if none needs a structure
        change) and the largest R of its updated RFs.
    """
    n_out = table.shape[0]
    backup = np.empty(table.shape[2])
    work = np.empty(work_size(n, rcap))
    q_all = np.empty(table.shape[1])
    x_near = np.empty(near.shape[2] // 2)
    for t in range(start, Xn.shape[0]):
        r_max = _update_outputs(
            table, scan, near, near_inputs, count, Xn[t], Yn[t], off, n, rcap, diag, update_D,
            meta, meta_rate, penalty, init_lambda, final_lambda, tau_lambda, add_threshold,
            kernel, q_far, y_pred, w_top, i_top, backup, work, q_all, x_near,
        )  # fmt: skip
        change = r_max >= rcap and rcap < n
        for k in range(n_out):
            if w_top[k, 0] <= w_gen or w_top[k, 1] > w_prune:
                change = True
        if change:
            return t, r_max
    return Xn.shape[0], 0


@njit(cache=True, fastmath=_FAST)
def predict_rows(
    Xn, c, metric, mean_x, Wp, beta, beta0, SSs2, sigma2, n_used, g, g0, start, diag, kernel,
    cutoff, want_conf, Y, C,
):  # fmt: skip
    """Batched prediction from the compacted trustworthy RFs (see :class:`.predict_cache.PredictCache`).

    ``Wp`` (T, rm, n) are the effective projection directions (``s_j = Wp_j . (x - mean_x)``),
    ``start`` (n_out + 1,) the first RF of each output, ``metric`` (T, 1, n) the diagonals
    of D (``diag``) or (T, n, n) the factors M.  Without ``want_conf`` each local model is
    evaluated as ``g0 + g . x`` (its PLS regression collapsed into one linear map).
    Writes ``Y`` and ``C`` (B, n_out).
    """
    B, n = Xn.shape
    n_out = len(start) - 1
    z = np.empty(n)
    for b in range(B):
        x = Xn[b]
        for k in range(n_out):
            sw = 0.0
            swy = 0.0
            swy2 = 0.0
            sws = 0.0
            for t in range(start[k], start[k + 1]):
                q = 0.0
                if diag:
                    for i in range(n):
                        d = x[i] - c[t, i]
                        q += d * d * metric[t, 0, i]
                else:
                    for a in range(n):
                        acc = 0.0
                        for i in range(a, n):
                            acc += metric[t, a, i] * (x[i] - c[t, i])
                        q += acc * acc
                w, _, _ = _kernel(q, kernel)
                if not w > cutoff:
                    continue
                if not want_conf:
                    yk = g0[t]
                    for i in range(n):
                        yk += g[t, i] * x[i]
                    sw += w
                    swy += w * yk
                    continue
                for i in range(n):
                    z[i] = x[i] - mean_x[t, i]
                yk = beta0[t]
                lev = 0.0
                for j in range(n_used[t]):
                    s = 0.0
                    for i in range(n):
                        s += Wp[t, j, i] * z[i]
                    yk += beta[t, j] * s
                    lev += s * s / SSs2[t, j]
                sw += w
                swy += w * yk
                if want_conf:
                    swy2 += w * yk * yk
                    sws += w * sigma2[t] * (1.0 + w * lev)
            if sw > 0.0:
                Y[b, k] = swy / sw
                if want_conf:
                    C[b, k] = math.sqrt(abs(sws + swy2 - swy * swy / sw)) / sw
            else:
                Y[b, k] = 0.0
                if want_conf:
                    C[b, k] = 1e20
