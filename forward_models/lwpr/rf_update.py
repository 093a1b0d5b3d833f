"""The numpy update of receptive fields (RFs): LWPR's ``update`` for a block of RF rows.

:func:`update_rfs` updates every active RF of a sample at once, vectorised over the rows
of the RF table (:mod:`.receptive_field`), as a sequence of steps, one function each.
Every step has a compiled twin in :mod:`._jit` that works on one row (``update_means``
and ``_jit._update_means``, ...); this numpy code is their reference, which the tests
hold them to step by step. The distance-metric step is in :mod:`.metric_update`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .metric_update import update_metric
from .receptive_field import INIT_S2, LocalParams, RFLayout, project

__all__ = [
    "append_projection",
    "cv_errors",
    "forget",
    "local_prediction",
    "update_errors",
    "update_means",
    "update_regression",
    "update_rfs",
    "wants_projection",
]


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

    Implements the body of LWPR's ``update(x, y)`` for every row of ``G`` at once, as the
    steps below (each the twin of a compiled helper of :mod:`._jit`): the running means
    (:func:`update_means`), the PLS regression update (:func:`project`,
    :func:`cv_errors`, :func:`update_regression`), the prediction and error statistics
    (:func:`local_prediction`, :func:`update_errors`), the distance-metric gradient step
    (:func:`.metric_update.update_metric`, if ``prm.update_D``), the test for a new
    projection direction (:func:`wants_projection`), the forgetting-factor schedule
    (:func:`forget`) and the new direction (:func:`append_projection`, in the free
    column the table keeps).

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
    v = {name: layout.view(G, name) for name in layout.slices}
    R = v["R"].astype(np.intp)
    rm = int(R.max())
    valid = np.arange(rm) < R[:, None]  # (a, rm)
    lam = v["lam"][:, :rm].copy()
    n_data = v["n_data"][:, :rm].copy()

    dxm, beta0 = update_means(v, xn, yn, w, lam[:, 0])
    yc = yn - beta0
    # PLS regression update; projections with the old U, P
    s, xres = project(dxm, v["U"], v["P"], rm, residuals=True)
    assert xres is not None
    s *= valid
    e_cv = cv_errors(v["beta"][:, :rm], s, yc)
    ss2 = update_regression(v, xres, s, e_cv, yc, w, lam, R, valid)
    # prediction with the new U, P
    s, _ = project(dxm, v["U"], v["P"], rm)
    s *= valid
    y_local, e, i_cv = local_prediction(v["beta"][:, :rm], s, n_data, yc, R, n)
    e_cv_used = e_cv[np.arange(len(w)), i_cv]
    trust = update_errors(v, w, e, e_cv, lam, n_data, R, valid, n)
    y_local += beta0
    if prm.update_D:
        update_metric(v, xn, w, dwdq, d2wdq2, s, ss2, e, e_cv_used, i_cv, lam, n_data, valid, prm)
    add_proj = wants_projection(v, lam, n_data, R, n, layout.r_cap, prm.add_threshold)
    forget(v, lam, n_data, valid, prm.tau_lambda, prm.final_lambda)
    if add_proj.any():
        append_projection(layout, G, np.nonzero(add_proj)[0], prm.init_lambda)
    return y_local, trust


def update_means(
    v: dict[str, NDArray[np.float64]],
    xn: NDArray[np.float64],
    yn: NDArray[np.float64],
    w: NDArray[np.float64],
    lam0: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The running means of the inputs and outputs, in place (``mean_x``, ``var_x``, ``beta0``).

    Args:
        v: field views of ``a`` RF rows (:meth:`RFLayout.view` of each field).
        xn: ``(n,)`` normalised input.
        yn: ``(a,)`` normalised targets.
        w: ``(a,)`` activations.
        lam0: ``(a,)`` forgetting factors of the first projection (they weight the means).

    Returns:
        ``(dxm, beta0)``: ``(a, n)`` the input minus the new means, ``(a,)`` the new offsets.
    """
    swl = v["sum_w"][:, 0] * lam0
    inv = 1.0 / (swl + w)
    mean_x = (swl[:, None] * v["mean_x"] + w[:, None] * xn) * inv[:, None]
    dxm = xn - mean_x
    v["var_x"][...] = (swl[:, None] * v["var_x"] + w[:, None] * dxm * dxm) * inv[:, None]
    v["mean_x"][...] = mean_x
    beta0 = (swl * v["beta0"] + w * yn) * inv
    v["beta0"][...] = beta0
    return dxm, beta0


def cv_errors(
    beta: NDArray[np.float64], s: NDArray[np.float64], yc: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Leave-one-out errors ``(a, rm)``: ``yc - sum_{i <= j} beta_i s_i`` (old ``beta``).

    ``beta``, ``s``: ``(a, rm)``; ``yc``: ``(a,)`` the centred targets.
    """
    return yc[:, None] - np.cumsum(beta * s, axis=1)


def update_regression(
    v: dict[str, NDArray[np.float64]],
    xres: NDArray[np.float64],
    s: NDArray[np.float64],
    e_cv: NDArray[np.float64],
    yc: NDArray[np.float64],
    w: NDArray[np.float64],
    lam: NDArray[np.float64],
    R: NDArray[np.intp],
    valid: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """The PLS statistics, ``U``, ``P``, ``beta`` and ``SSp``, in place.

    Args:
        v: field views of ``a`` RF rows.
        xres: ``(a, rm, n)`` input residuals entering each projection (:func:`project`).
        s: ``(a, rm)`` projections with the old ``U``, ``P``, zero beyond R.
        e_cv: ``(a, rm)`` leave-one-out errors (:func:`cv_errors`).
        yc: ``(a,)`` centred targets.
        w: ``(a,)`` activations.
        lam: ``(a, rm)`` forgetting factors.
        R: ``(a,)`` projections in use.
        valid: ``(a, rm)`` ``j < R``.

    Returns:
        ``ss2`` ``(a, rm)``: the new ``SSs2`` (1 beyond R).
    """
    rm = s.shape[1]
    last = R - 1
    ytarget = np.empty_like(e_cv)
    ytarget[:, 0] = yc
    ytarget[:, 1:] = e_cv[:, :-1]
    wyt = w[:, None] * ytarget
    ws = w[:, None] * s
    U = v["U"]
    P = v["P"]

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
    v["beta"][:, :rm] = np.where(valid, ssy / ss2, 0.0)
    np.copyto(P[:, :rm], ssx / ss2[:, :, None], where=valid[:, :, None])
    lam_last = lam[np.arange(len(w)), last]
    v["SSp"][...] = lam_last * v["SSp"] + np.sum(ws * ws / ss2, axis=1)
    return ss2


def local_prediction(
    beta: NDArray[np.float64],
    s: NDArray[np.float64],
    n_data: NDArray[np.float64],
    yc: NDArray[np.float64],
    R: NDArray[np.intp],
    n: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """Each RF's prediction at the sample with the new ``beta`` and projections ``s``.

    The last direction counts once it has more than ``2 n`` data (R' directions).

    Args:
        beta: ``(a, rm)`` the new regression coefficients, zero beyond R.
        s: ``(a, rm)`` projections with the new ``U``, ``P``, zero beyond R.
        n_data: ``(a, rm)`` the old data counts.
        yc: ``(a,)`` centred targets.
        R: ``(a,)`` projections in use.
        n: input dimension.

    Returns:
        ``(y_local - beta0, e, i_cv)``, each ``(a,)``: the centred prediction, its error
        ``yc - (y_local - beta0)``, and ``max(R', 1) - 1``, the leave-one-out error that
        goes with it (with R' = 0, one input and little data, that of the first direction).
    """
    ar = np.arange(len(yc))
    n_used = np.where(n_data[ar, R - 1] > 2 * n, R, R - 1)  # R'
    used = np.arange(s.shape[1]) < n_used[:, None]
    y_local = np.sum(beta * s * used, axis=1)
    i_cv = np.maximum(n_used, 1) - 1
    return y_local, yc - y_local, i_cv


def update_errors(
    v: dict[str, NDArray[np.float64]],
    w: NDArray[np.float64],
    e: NDArray[np.float64],
    e_cv: NDArray[np.float64],
    lam: NDArray[np.float64],
    n_data: NDArray[np.float64],
    R: NDArray[np.intp],
    valid: NDArray[np.bool_],
    n: int,
) -> NDArray[np.bool_]:
    """The error sums ``sum_e2``, ``sum_e_cv2`` (once there are data) and ``trust``, in place.

    Arguments as in :func:`update_regression` and :func:`local_prediction`; ``e`` ``(a,)``
    the fitting errors. Returns ``(a,)`` whether each RF is trustworthy.
    """
    lam_last = lam[np.arange(len(w)), R - 1]
    upd_err = n_data[:, 0] * (1.0 - lam[:, 0]) > 0.1
    v["sum_e2"][...] = np.where(upd_err, lam_last * v["sum_e2"] + w * e * e, v["sum_e2"])
    sec = v["sum_e_cv2"][:, : lam.shape[1]]
    np.copyto(sec, lam * sec + w[:, None] * e_cv * e_cv, where=valid & upd_err[:, None])
    trust = (v["trust"] > 0.5) | (n_data[:, 0] > 2 * n)
    v["trust"][...] = trust
    return trust


def wants_projection(
    v: dict[str, NDArray[np.float64]],
    lam: NDArray[np.float64],
    n_data: NDArray[np.float64],
    R: NDArray[np.intp],
    n: int,
    r_cap: int,
    add_threshold: float,
) -> NDArray[np.bool_]:
    """Whether each RF adds a PLS direction (residual-error test, old n_data and lambda).

    The last direction must have cut the leave-one-out error to below ``add_threshold``
    of the previous one's, with enough data; and the table must have a free column
    (``R < r_cap``: the caller keeps one unless ``R = n``). Returns ``(a,)`` bool.
    """
    ar = np.arange(len(R))
    last = R - 1
    prev = np.maximum(last - 1, 0)
    lam_last = lam[ar, last]
    sec = v["sum_e_cv2"]
    sum_w = v["sum_w"]
    mse_last = sec[ar, last] / sum_w[ar, last] + 1e-10
    mse_prev = sec[ar, prev] / sum_w[ar, prev] + 1e-10
    return (
        (R < n)
        & (R >= 2)
        & (mse_last < add_threshold * mse_prev)
        & (n_data[ar, last] > 0.99 * n_data[:, 0])
        & (n_data[ar, last] * (1.0 - lam_last) > 0.5)
        & (R < r_cap)
    )


def forget(
    v: dict[str, NDArray[np.float64]],
    lam: NDArray[np.float64],
    n_data: NDArray[np.float64],
    valid: NDArray[np.bool_],
    tau_lambda: float,
    final_lambda: float,
) -> None:
    """Count the sample into ``n_data`` and move ``lam`` along its schedule, in place.

    ``lambda <- tau * lambda + final * (1 - tau)``; ``lam``, ``n_data`` ``(a, rm)`` the
    old values, ``valid`` ``(a, rm)`` ``j < R``.
    """
    rm = lam.shape[1]
    v["n_data"][:, :rm] = np.where(valid, lam * n_data + 1.0, n_data)
    lam_new = tau_lambda * lam + final_lambda * (1.0 - tau_lambda)
    v["lam"][:, :rm] = np.where(valid, lam_new, lam)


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
