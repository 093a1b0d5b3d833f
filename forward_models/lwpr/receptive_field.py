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
    "far_distance",
    "init_rf_rows",
    "kernel_weights",
    "project",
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
