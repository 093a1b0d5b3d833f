"""Receptive fields (RFs) of LWPR, stored as one table of stacked parameters.

Every RF of every output dimension is one row of a float table.  A :class:`RFLayout`
names the columns: for example ``layout.view(table, "U")`` is a view of shape
``table.shape[:-1] + (r_cap, n_in)`` on the PLS projection directions of all rows.
Gathering the rows of the active RFs is then a single fancy-indexing copy, the local
updates run as numpy expressions over all active RFs at once, and one assignment writes
them back.  A Python object per RF would instead cost a loop per update.

Symbols follow the LWPR paper (Vijayakumar, D'Souza & Schaal 2005) and the reference
library (Klanke, Vijayakumar & Schaal 2008).  Per RF, with ``n = n_in``, ``R`` the number
of PLS directions in use and ``r_cap >= R`` the number of stored columns:

=============  ===============  ===========================================================
field          shape            meaning
=============  ===============  ===========================================================
c              (n,)             centre (normalised input space); never moves
mean_x         (n,)             weighted mean of the inputs seen
var_x          (n,)             weighted variance of the inputs seen
M              metric           upper Cholesky factor of the distance metric, D = M^T M
D              metric           distance metric
alpha          metric           learning rates of M
b              metric           log learning rates (meta-learning)
h              metric           meta-learning memory trace
U              (r_cap, n)       PLS projection directions (unit rows)
P              (r_cap, n)       PLS regression of the input residuals on the projections
SXresYres      (r_cap, n)       sufficient statistics of U
SSXres         (r_cap, n)       sufficient statistics of P
SSs2           (r_cap,)         weighted sum of squared projections
sum_w          (r_cap,)         forgetting-weighted sum of activations
n_data         (r_cap,)         forgetting-weighted number of data
lam            (r_cap,)         forgetting factors lambda
beta           (r_cap,)         regression coefficients on the projections
SSYres         (r_cap,)         sufficient statistics of beta
H              (r_cap,)         memory term of the leave-one-out gradient
r              (r_cap,)         memory term of the leave-one-out gradient
sum_e_cv2      (r_cap,)         weighted sum of squared leave-one-out errors
beta0          ()               weighted mean of the outputs (local offset)
sum_e2         ()               weighted sum of squared fitting errors
SSp            ()               weighted sum of leverages
trust          ()               1.0 once the RF has seen more than 2 n data, else 0.0
R              ()               number of projection directions in use (integer value)
=============  ===============  ===========================================================

``metric`` is ``(n,)`` (the diagonal) when ``diag_only`` else ``(n, n)`` (M upper
triangular).  Columns ``j >= R`` of the per-projection fields are zero and are ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FIELD_NAMES",
    "INIT_S2",
    "W_UPDATE_MIN",
    "LocalParams",
    "RFLayout",
    "activation_q",
    "append_projection",
    "far_distance",
    "init_rf_rows",
    "kernel_weights",
    "project",
    "update_rfs",
]

#: Initial value of SSs2 (the reference library's ``init_S2``).
INIT_S2 = 1e-10
#: An RF is updated only when its activation exceeds this (hard-coded in the library).
W_UPDATE_MIN = 0.001

_FIELDS_VECTOR = ("c", "mean_x", "var_x")
_FIELDS_METRIC = ("M", "D", "alpha", "b", "h")
_FIELDS_PROJ_VEC = ("U", "P", "SXresYres", "SSXres")
_FIELDS_PROJ = ("SSs2", "sum_w", "n_data", "lam", "beta", "SSYres", "H", "r", "sum_e_cv2")
_FIELDS_SCALAR = ("beta0", "sum_e2", "SSp", "trust", "R")
#: Row order: what the activation of every RF reads (c, M, D) comes first, contiguous.
FIELD_NAMES = (
    ("c", "M", "D", "mean_x", "var_x", "alpha", "b", "h")
    + _FIELDS_PROJ_VEC
    + _FIELDS_PROJ
    + _FIELDS_SCALAR
)


@dataclass(frozen=True)
class LocalParams:
    """Hyperparameters the local (per-RF) updates need.

    Attributes mirror the :class:`~forward_models.lwpr.LWPR` arguments of the same name.
    """

    n_in: int
    diag_only: bool
    update_D: bool
    meta: bool
    meta_rate: float
    penalty: float
    init_lambda: float
    final_lambda: float
    tau_lambda: float
    add_threshold: float
    kernel: str


class RFLayout:
    """Column layout of the RF table for a given input dimension and projection capacity.

    Args:
        n_in: input dimension ``n``.
        r_cap: number of stored PLS columns, ``1 <= r_cap <= n_in``.
        diag_only: store the metric fields as diagonals ``(n,)`` instead of matrices
            ``(n, n)``.
    """

    def __init__(self, n_in: int, r_cap: int, diag_only: bool) -> None:
        self.n_in = n_in
        self.r_cap = r_cap
        self.diag_only = diag_only
        metric = (n_in,) if diag_only else (n_in, n_in)
        shapes: dict[str, tuple[int, ...]] = {}
        shapes.update(dict.fromkeys(_FIELDS_VECTOR, (n_in,)))
        shapes.update(dict.fromkeys(_FIELDS_METRIC, metric))
        shapes.update(dict.fromkeys(_FIELDS_PROJ_VEC, (r_cap, n_in)))
        shapes.update(dict.fromkeys(_FIELDS_PROJ, (r_cap,)))
        shapes.update(dict.fromkeys(_FIELDS_SCALAR, ()))
        self.shapes = shapes
        self.slices: dict[str, slice] = {}
        self._offsets: dict[tuple[str, ...], NDArray[np.int64]] = {}
        offset = 0
        for name in FIELD_NAMES:
            size = int(np.prod(shapes[name], dtype=np.int64))
            self.slices[name] = slice(offset, offset + size)
            offset += size
        #: Number of float columns of one RF row.
        self.width = offset

    def offsets_for(self, names: tuple[str, ...]) -> NDArray[np.int64]:
        """Start column of each named field (for the compiled kernels); memoised."""
        if names not in self._offsets:
            self._offsets[names] = np.array([self.slices[f].start for f in names], np.int64)
        return self._offsets[names]

    def view(self, table: NDArray[np.float64], name: str) -> NDArray[np.float64]:
        """View of field ``name`` on ``table`` (shape ``(..., width)``), writable."""
        sl = self.slices[name]
        shape = self.shapes[name]
        if not shape:
            return table[..., sl.start]
        return table[..., sl].reshape((*table.shape[:-1], *shape))

    def convert(self, table: NDArray[np.float64], old: RFLayout) -> NDArray[np.float64]:
        """Copy ``table`` laid out as ``old`` into a new table with this layout.

        Projection columns beyond ``old.r_cap`` are zero; those beyond ``self.r_cap`` are
        dropped (the caller guarantees they are unused).
        """
        out = np.zeros((*table.shape[:-1], self.width))
        r = min(self.r_cap, old.r_cap)
        for name in FIELD_NAMES:
            src = old.view(table, name)
            dst = self.view(out, name)
            if name in _FIELDS_PROJ_VEC:
                dst[..., :r, :] = src[..., :r, :]
            elif name in _FIELDS_PROJ:
                dst[..., :r] = src[..., :r]
            else:
                dst[...] = src
        return out


def kernel_weights(
    q: NDArray[np.float64], kernel: str
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Activation ``w`` and its first two derivatives with respect to ``q``.

    Args:
        q: squared Mahalanobis distances ``(x - c)^T D (x - c)``, any shape.
        kernel: ``"gaussian"`` or ``"bisquare"``.

    Returns:
        ``(w, dwdq, d2wdq2)``, each of the shape of ``q``.
    """
    if kernel == "gaussian":
        w = np.exp(-0.5 * q)
        return w, -0.5 * w, 0.25 * w
    e = 1.0 - 0.25 * q
    inside = e > 0.0
    w = np.where(inside, e * e, 0.0)
    return w, np.where(inside, -0.5 * e, 0.0), np.where(inside, 0.125, 0.0)


def far_distance(kernel: str, w_gen: float, w_prune: float) -> float:
    """The squared distance ``q`` from which on an RF plays no part in an update.

    An RF activated at most ``w_floor = min(W_UPDATE_MIN, 0.1 w_gen, w_prune)`` is not
    updated (that needs ``w > W_UPDATE_MIN``), does not stop a new RF being added
    (``w > w_gen``), is not a new RF's template (``w > 0.1 w_gen``) and is not pruned
    (``w > w_prune``). The activation falls with ``q``, so an RF with
    ``q >= far_distance(...)`` has ``w <= w_floor``: an update may treat it as inactive
    without summing its whole distance, and learns the same model.

    Returns:
        ``q`` where the kernel's activation is ``w_floor``, enlarged by a relative 1e-9
        so that rounding never makes an RF above ``w_floor`` count as far (``inf`` if
        ``w_floor <= 0``).
    """
    w_floor = min(W_UPDATE_MIN, 0.1 * w_gen, w_prune)
    if not w_floor > 0.0:
        return math.inf
    if kernel == "gaussian":
        q = -2.0 * math.log(w_floor)
    else:  # bisquare: w = (1 - q / 4)^2 inside q < 4
        q = 4.0 * (1.0 - math.sqrt(w_floor))
    return q * (1.0 + 1e-9)


def activation_q(
    dx: NDArray[np.float64], metric: NDArray[np.float64], diag_only: bool
) -> NDArray[np.float64]:
    """Squared distance ``dx^T D dx`` for stacked RFs.

    Args:
        dx: ``(..., n)`` input minus centre.
        metric: ``(..., n)`` diagonal of D (``diag_only``) or ``(..., n, n)`` Cholesky
            factor M (D = M^T M).
        diag_only: which of the two ``metric`` is.

    Returns:
        ``q`` ``(...)``.
    """
    if diag_only:
        return np.sum(dx * dx * metric, axis=-1)
    mdx = np.sum(metric * dx[..., None, :], axis=-1)
    return np.sum(mdx * mdx, axis=-1)


def init_rf_rows(
    layout: RFLayout,
    rows: NDArray[np.float64],
    centre: NDArray[np.float64],
    n_proj: int,
    M: NDArray[np.float64],
    D: NDArray[np.float64],
    alpha: NDArray[np.float64],
    beta0: float,
    init_lambda: float,
) -> None:
    """Initialise RF rows in place (the reference library's RF initialisation).

    Args:
        layout: the table's :class:`RFLayout`.
        rows: ``(width,)`` or ``(k, width)`` rows to overwrite.
        centre: ``(n,)`` centre ``c`` (normalised input).
        n_proj: number of PLS directions ``R`` to start with.
        M: the Cholesky factor of the distance metric (metric shape).
        D: the distance metric (metric shape).
        alpha: the learning rates (metric shape).
        beta0: initial offset.
        init_lambda: initial forgetting factor.
    """
    rows[...] = 0.0
    eye = np.eye(layout.r_cap, layout.n_in)
    eye[n_proj:] = 0.0
    layout.view(rows, "U")[...] = eye
    layout.view(rows, "P")[...] = eye
    for name, value in (("SSs2", INIT_S2), ("sum_w", 1e-10), ("n_data", 1e-10)):
        layout.view(rows, name)[..., :n_proj] = value
    layout.view(rows, "lam")[..., :n_proj] = init_lambda
    layout.view(rows, "c")[...] = centre
    layout.view(rows, "M")[...] = M
    layout.view(rows, "D")[...] = D
    layout.view(rows, "alpha")[...] = alpha
    layout.view(rows, "b")[...] = np.log(alpha + 1e-10)
    layout.view(rows, "beta0")[...] = beta0
    layout.view(rows, "R")[...] = n_proj


def project(
    xc: NDArray[np.float64],
    U: NDArray[np.float64],
    P: NDArray[np.float64],
    n_proj: int,
    residuals: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """PLS projections of centred inputs.

    Args:
        xc: ``(..., n)`` inputs minus the RF mean.
        U: ``(..., r_cap, n)`` projection directions (broadcast against ``xc``).
        P: ``(..., r_cap, n)`` input-residual regressions (broadcast against ``xc``).
        n_proj: number of leading columns to compute.
        residuals: also return the input residuals.

    Returns:
        ``(s, xres)``: ``s`` ``(..., n_proj)``, the projections ``s_j = U_j . x_j`` with
        ``x_1 = xc`` and ``x_{j+1} = x_j - P_j s_j``; ``xres`` ``(..., n_proj, n)``, the
        input residuals ``x_j`` entering each projection if ``residuals``, else ``None``.
    """
    shape = np.broadcast_shapes(xc.shape[:-1], U.shape[:-2])
    s = np.empty((*shape, n_proj))
    xres = np.empty((*shape, n_proj, xc.shape[-1])) if residuals else None
    z = xc
    for j in range(n_proj):
        if xres is not None:
            xres[..., j, :] = z
        s[..., j] = np.sum(U[..., j, :] * z, axis=-1)
        if j + 1 < n_proj:
            z = z - P[..., j, :] * s[..., j, None]
    return s, xres


def _triu_mask(n: int) -> NDArray[np.bool_]:
    return np.triu(np.ones((n, n), dtype=bool))


def update_rfs(
    layout: RFLayout,
    G: NDArray[np.float64],
    xn: NDArray[np.float64],
    yn: NDArray[np.float64],
    w: NDArray[np.float64],
    dwdq: NDArray[np.float64],
    d2wdq2: NDArray[np.float64],
    prm: LocalParams,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """One incremental update of a block of active RFs, in place.

    Implements the body of LWPR's ``update(x, y)`` for every row of ``G`` at once: the
    running means, the PLS regression update, the error statistics, the distance-metric
    gradient step (``prm.update_D``), the forgetting-factor schedule, and the test for a
    new projection direction (appended in the free column the table keeps).

    Args:
        layout: the table's :class:`RFLayout`.
        G: ``(a, width)`` rows of the active RFs; updated in place.
        xn: ``(n,)`` normalised input.
        yn: ``(a,)`` normalised target of each RF's output dimension.
        w: ``(a,)`` activations.
        dwdq: ``(a,)`` their first derivatives with respect to ``q``.
        d2wdq2: ``(a,)`` their second derivatives with respect to ``q``.
        prm: the local hyperparameters.

    Returns:
        ``(y_local, trust)``: ``(a,)`` prediction of each RF at ``xn`` after its
        regression update (normalised units), and ``(a,)`` bool, the RFs trustworthy
        enough to enter the model's prediction.
    """
    n = prm.n_in
    a = G.shape[0]
    v = {name: layout.view(G, name) for name in layout.slices}
    R = v["R"].astype(np.intp)
    rm = int(R.max())
    ar = np.arange(a)
    last = R - 1
    valid = np.arange(rm) < R[:, None]  # (a, rm)

    lam = v["lam"][:, :rm].copy()
    lam_last = lam[ar, last]
    n_data = v["n_data"][:, :rm].copy()

    # --- running means (weighted with the forgetting factor of the first projection)
    swl = v["sum_w"][:, 0] * lam[:, 0]
    inv = 1.0 / (swl + w)
    mean_x = (swl[:, None] * v["mean_x"] + w[:, None] * xn) * inv[:, None]
    dxm = xn - mean_x
    v["var_x"][...] = (swl[:, None] * v["var_x"] + w[:, None] * dxm * dxm) * inv[:, None]
    v["mean_x"][...] = mean_x
    beta0 = (swl * v["beta0"] + w * yn) * inv
    v["beta0"][...] = beta0
    yc = yn - beta0

    # --- PLS regression update; projections with the old U, P
    U = v["U"]
    P = v["P"]
    s, xres = project(dxm, U, P, rm, residuals=True)
    assert xres is not None
    s *= valid
    e_cv = yc[:, None] - np.cumsum(v["beta"][:, :rm] * s, axis=1)  # (a, rm)
    ytarget = np.empty_like(e_cv)
    ytarget[:, 0] = yc
    ytarget[:, 1:] = e_cv[:, :-1]
    wyt = w[:, None] * ytarget
    ws = w[:, None] * s

    sum_w = np.where(valid, lam * v["sum_w"][:, :rm] + w[:, None], v["sum_w"][:, :rm])
    v["sum_w"][:, :rm] = sum_w
    ls = (0.9 + 0.1 * lam)[:, :, None]
    sxy = ls * v["SXresYres"][:, :rm] + wyt[:, :, None] * xres
    nrm2 = np.sum(sxy * sxy, axis=2)
    ok_u = valid & (nrm2 > 1e-24)
    u_new = np.where(ok_u[:, :, None], sxy / np.sqrt(np.where(ok_u, nrm2, 1.0))[:, :, None], 0.0)
    np.copyto(U[:, :rm], u_new, where=ok_u[:, :, None])
    np.copyto(v["SXresYres"][:, :rm], sxy, where=valid[:, :, None])
    lam3 = lam[:, :, None]
    ss2 = np.where(valid, lam * v["SSs2"][:, :rm] + ws * s, 1.0)
    ssy = lam * v["SSYres"][:, :rm] + wyt * s
    ssx = lam3 * v["SSXres"][:, :rm] + ws[:, :, None] * xres
    np.copyto(v["SSs2"][:, :rm], ss2, where=valid)
    np.copyto(v["SSYres"][:, :rm], ssy, where=valid)
    np.copyto(v["SSXres"][:, :rm], ssx, where=valid[:, :, None])
    beta = np.where(valid, ssy / ss2, 0.0)
    v["beta"][:, :rm] = beta
    np.copyto(P[:, :rm], ssx / ss2[:, :, None], where=valid[:, :, None])
    v["SSp"][...] = lam_last * v["SSp"] + np.sum(ws * ws / ss2, axis=1)

    # --- prediction with the new U, P; the last direction counts once it has data
    s, _ = project(dxm, U, P, rm)
    s *= valid
    n_used = np.where(n_data[ar, last] > 2 * n, R, R - 1)  # R'
    used = np.arange(rm) < n_used[:, None]
    y_local = np.sum(beta * s * used, axis=1)
    # with R' = 0 (one input dimension, little data) use e_cv_R, as there is no e_cv_0
    i_cv = np.maximum(n_used, 1) - 1
    e_cv_used = e_cv[ar, i_cv]
    e = yc - y_local

    upd_err = n_data[:, 0] * (1.0 - lam[:, 0]) > 0.1
    v["sum_e2"][...] = np.where(upd_err, lam_last * v["sum_e2"] + w * e * e, v["sum_e2"])
    sec = v["sum_e_cv2"][:, :rm]
    np.copyto(sec, lam * sec + w[:, None] * e_cv * e_cv, where=valid & upd_err[:, None])
    trust = (v["trust"] > 0.5) | (n_data[:, 0] > 2 * n)
    v["trust"][...] = trust
    y_local += beta0

    if prm.update_D:
        _update_metric(v, xn, w, dwdq, d2wdq2, s, ss2, e, e_cv_used, i_cv, lam, n_data, valid, prm)

    # --- residual-error test for one more projection direction (old n_data, lambda)
    prev = np.maximum(last - 1, 0)
    mse_last = sec[ar, last] / sum_w[ar, last] + 1e-10
    mse_prev = sec[ar, prev] / sum_w[ar, prev] + 1e-10
    add_proj = (
        (R < n)
        & (R >= 2)
        & (mse_last < prm.add_threshold * mse_prev)
        & (n_data[ar, last] > 0.99 * n_data[:, 0])
        & (n_data[ar, last] * (1.0 - lam_last) > 0.5)
    )

    # --- forgetting-factor schedule
    v["n_data"][:, :rm] = np.where(valid, lam * n_data + 1.0, n_data)
    lam_new = prm.tau_lambda * lam + prm.final_lambda * (1.0 - prm.tau_lambda)
    v["lam"][:, :rm] = np.where(valid, lam_new, lam)

    add_proj &= R < layout.r_cap  # the caller keeps a free column (r_cap > R unless R = n)
    if add_proj.any():
        append_projection(layout, G, np.nonzero(add_proj)[0], prm.init_lambda)
    return y_local, trust


def append_projection(
    layout: RFLayout, G: NDArray[np.float64], idx: NDArray[np.intp], init_lambda: float
) -> None:
    """Append one PLS direction (``e_{R+1}``) to rows ``idx`` of ``G``, in place.

    Requires ``R < layout.r_cap`` on those rows.
    """
    j = layout.view(G, "R")[idx].astype(np.intp)
    unit = np.eye(layout.n_in)[j]
    for name in ("U", "P"):
        layout.view(G, name)[idx, j] = unit
    for name in ("SXresYres", "SSXres"):
        layout.view(G, name)[idx, j] = 0.0
    for name in ("beta", "SSYres", "H", "r", "sum_e_cv2", "n_data"):
        layout.view(G, name)[idx, j] = 0.0
    layout.view(G, "SSs2")[idx, j] = INIT_S2
    layout.view(G, "sum_w")[idx, j] = 1e-10
    layout.view(G, "lam")[idx, j] = init_lambda
    layout.view(G, "SSp")[idx] = 0.0
    layout.view(G, "R")[idx] = j + 1


def _update_metric(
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
    """Gradient step on the Cholesky factor M of D (the library's ``update_distance_metric``).

    Rows whose first projection has too little forgetting-weighted data are left alone.
    A step on an element larger than a tenth of the largest ``|M|`` halves that element's
    learning rate instead of being taken; a row whose step is not finite is skipped.
    """
    n = prm.n_in
    pen = prm.penalty / n
    ok = valid & (n_data * (1.0 - lam[:, :1]) > 0.1)  # (a, rm)
    rows = ok[:, 0]
    if not rows.any():
        return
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
    wW = (w / W)[col]
    dwdM = dwdq[col] * dqdM
    dJdM = wW * dJ2dM + dwdM * dJ1dw[col]
    Tc = T[col]

    alpha = v["alpha"]
    if prm.meta:
        sPse = np.sum(s * Pse, axis=1)
        d2J1dw2 = (
            2.0 * (e * e * lev / w - e_cv * e_cv / W)
            + E / (W * W)
            + 4.0 * np.sum((Pse / W[:, None] + Ps * sPse[:, None]) * H, axis=1)
        ) / W
        d2wdM2 = d2wdq2[col] * dqdM * dqdM + 2.0 * dwdq[col] * dx2
        if prm.diag_only:
            d2J2dM2 = 2.0 * pen * (2.0 * D + 4.0 * M * M)
        else:
            diagD = np.diagonal(D, axis1=1, axis2=2)[:, None, :]
            rowsq = np.sum(M * M, axis=2)[:, :, None]
            d2J2dM2 = 4.0 * pen * (diagD + rowsq + M * M)
            d2wdM2 = d2wdM2 * upper
            d2J2dM2 = d2J2dM2 * upper
        d2JdM2 = wW * d2J2dM2 + d2wdM2 * dJ1dw[col] + dwdM * dwdM * d2J1dw2[col]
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
        if prm.meta:
            b = np.where(upper, b, v["b"])
            h_m = np.where(upper, h_m, v["h"])
    if prm.diag_only:
        D_new = M_new * M_new
    else:
        D_new = np.einsum("aki,akj->aij", M_new, M_new)
    good = rows & np.all(np.isfinite(dM), axis=axes) & np.all(np.isfinite(D_new), axis=axes)
    g = good[col]
    np.copyto(M, M_new, where=g)
    np.copyto(D, D_new, where=g)
    np.copyto(alpha, alpha_new, where=g)
    if prm.meta:
        np.copyto(v["b"], b, where=g)
        np.copyto(v["h"], h_m, where=g)

    okg = ok & good[:, None]
    denom = 1.0 - lev
    denom = np.where(np.abs(denom) > 1e-12, denom, 1e-12)
    gain = (w / denom * T)[:, None]
    np.copyto(H, lam * H + gain * s * e_cv[:, None], where=okg)
    np.copyto(r, lam * r + gain * w[:, None] * (e_cv * e_cv)[:, None] * s * s, where=okg)
