"""Each compiled step of an RF update (forward_models.lwpr._jit) against its numpy twin.

The numpy steps (forward_models.lwpr.rf_update, metric_update) work on a stack of RF
rows, the compiled ones on one row; both are given the same random RF rows and inputs.
The kernels run with fast-math reassociation and contraction (``_jit._FAST``), so sums
may be taken in another order and products fused; bitwise equality is not to be had.
Tolerance: relative 1e-12 plus absolute 1e-13 (for values that cancel to near zero), ten
times what these cases need: they all pass at 1e-13 / 1e-14, and some fail at 1e-14 /
1e-15 (a few rounding errors on values of order 1 to 100). Assignments-only steps are
compared exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from forward_models.lwpr import _jit
from forward_models.lwpr.metric_update import (
    CostDerivatives,
    metric_cost_derivatives,
    metric_from_factor,
    metric_step,
    update_traces,
)
from forward_models.lwpr.receptive_field import FIELD_NAMES, LocalParams, RFLayout, project
from forward_models.lwpr.rf_update import (
    append_projection,
    cv_errors,
    forget,
    local_prediction,
    update_errors,
    update_means,
    update_regression,
    update_rfs,
    wants_projection,
)

RTOL = 1e-12
ATOL = 1e-13
A = 12  # RF rows per case

# (n_in, r_cap, diag_only): one input, a diagonal metric, a full metric, a free column
SHAPES = [(1, 1, True), (4, 3, True), (4, 4, False), (7, 3, True), (3, 3, False)]


def close(actual, desired, what=""):
    np.testing.assert_allclose(actual, desired, rtol=RTOL, atol=ATOL, err_msg=what)


class Case:
    """Random RF rows ``G`` ``(A, width)`` and the inputs of one update step."""

    def __init__(self, n: int, r_cap: int, diag: bool, meta: bool, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.n, self.r_cap, self.diag, self.meta = n, r_cap, diag, meta
        self.lay = lay = RFLayout(n, r_cap, diag)
        self.off = lay.offsets_for(_jit.FIELDS)
        self.G = np.zeros((A, lay.width))
        v = self.views(self.G)
        R = rng.integers(1, r_cap + 1, A)
        R[:2] = r_cap, max(r_cap - 1, 1)
        self.R = R
        self.rm = rm = int(R.max())
        self.valid = valid = np.arange(r_cap) < R[:, None]
        v["c"][...] = rng.uniform(-1.0, 1.0, (A, n))
        v["mean_x"][...] = rng.uniform(-1.0, 1.0, (A, n))
        v["var_x"][...] = rng.uniform(0.0, 1.0, (A, n))
        if diag:
            M = rng.uniform(0.5, 3.0, (A, n))
        else:
            M = np.triu(rng.uniform(-0.5, 0.5, (A, n, n)), 1)
            M += np.eye(n) * rng.uniform(0.5, 3.0, (A, 1, n))
        v["M"][...] = M
        v["D"][...] = metric_from_factor(M, diag)
        alpha = rng.uniform(1.0, 100.0, M.shape)
        v["alpha"][...] = alpha
        v["b"][...] = np.log(alpha)
        v["h"][...] = 0.01 * rng.standard_normal(M.shape)
        for name in ("U", "P", "SXresYres", "SSXres"):
            v[name][...] = rng.standard_normal((A, r_cap, n)) * valid[:, :, None]
        n_data = rng.uniform(0.0, 200.0, (A, 1)) * rng.uniform(0.97, 1.0, (A, r_cap))
        n_data[2:4] = 0.5  # too few data for the error sums and the metric step
        per_proj = {
            "SSs2": rng.uniform(0.1, 2.0, (A, r_cap)),
            "sum_w": rng.uniform(1.0, 50.0, (A, r_cap)),
            "n_data": n_data,
            "lam": rng.uniform(0.9, 0.9999, (A, r_cap)),
            "beta": rng.standard_normal((A, r_cap)),
            "SSYres": rng.standard_normal((A, r_cap)),
            "H": 0.1 * rng.standard_normal((A, r_cap)),
            "r": 0.1 * rng.standard_normal((A, r_cap)),
            "sum_e_cv2": rng.uniform(0.01, 1.0, (A, r_cap)),
        }
        for name, value in per_proj.items():
            v[name][...] = value * valid
        v["beta0"][...] = rng.standard_normal(A)
        v["sum_e2"][...] = rng.uniform(0.01, 1.0, A)
        v["SSp"][...] = rng.uniform(0.0, 1.0, A)
        v["trust"][...] = rng.integers(0, 2, A)
        v["R"][...] = R
        # inputs of the steps
        self.xn = rng.uniform(-1.0, 1.0, n)
        self.yn = rng.standard_normal(A)
        self.w = rng.uniform(0.01, 1.0, A)
        self.dwdq = -0.5 * self.w
        self.d2wdq2 = 0.25 * self.w
        self.dxm = rng.uniform(-1.0, 1.0, (A, n))
        self.s = rng.standard_normal((A, rm)) * valid[:, :rm]
        self.xres = rng.standard_normal((A, rm, n)) * valid[:, :rm, None]
        self.e_cv = rng.standard_normal((A, rm))
        self.yc = rng.standard_normal(A)
        self.e = rng.standard_normal(A)
        self.prm = LocalParams(
            n_in=n, diag_only=diag, update_D=True, meta=meta, meta_rate=250.0, penalty=1e-3,
            init_lambda=0.999, final_lambda=0.99999, tau_lambda=0.9999, add_threshold=0.5,
            kernel="gaussian",
        )  # fmt: skip

    def views(self, G):
        return {name: self.lay.view(G, name) for name in FIELD_NAMES}

    def lam(self, i):
        return np.ascontiguousarray(self.views(self.G)["lam"][i])

    def nd(self, i):
        return np.ascontiguousarray(self.views(self.G)["n_data"][i])

    def ok(self):
        v = self.views(self.G)
        lam, n_data = v["lam"][:, : self.rm], v["n_data"][:, : self.rm]
        return self.valid[:, : self.rm] & (n_data * (1.0 - lam[:, :1]) > 0.1)


CASES = [
    pytest.param((n, r_cap, diag, meta), id=f"n{n}-r{r_cap}-{'diag' if diag else 'full'}"
                 + ("-meta" if meta else ""))
    for n, r_cap, diag in SHAPES
    for meta in (False, True)
]  # fmt: skip


@pytest.fixture(params=CASES)
def case(request):
    n, r_cap, diag, meta = request.param
    return Case(n, r_cap, diag, meta, seed=100 * n + 10 * r_cap + 2 * diag + meta)


def test_update_means(case):
    G = case.G.copy()
    lam0 = case.views(G)["lam"][:, 0].copy()
    dxm, beta0 = update_means(case.views(G), case.xn, case.yn, case.w, lam0)
    for i in range(A):
        row = case.G[i].copy()
        out = np.empty(case.n)
        b0 = _jit._update_means(row, case.off, case.xn, case.yn[i], case.w[i], lam0[i], case.n, out)
        close(row, G[i], "row")
        close(out, dxm[i], "dxm")
        close(b0, beta0[i], "beta0")


@pytest.mark.parametrize("residuals", [True, False])
def test_project(case, residuals):
    v = case.views(case.G)
    s, xres = project(case.dxm, v["U"], v["P"], case.rm, residuals=residuals)
    for i in range(A):
        R = int(case.R[i])
        s_i = np.zeros(case.r_cap)
        x_i = np.zeros((case.r_cap, case.n))
        z = np.empty(case.n)
        _jit._project(case.G[i], case.off, case.dxm[i], R, case.n, s_i, z, x_i, residuals)
        close(s_i[:R], s[i, :R], "s")
        if xres is not None:
            close(x_i[:R], xres[i, :R], "xres")


def test_cv_errors(case):
    beta = case.views(case.G)["beta"][:, : case.rm]
    e_cv = cv_errors(beta, case.s, case.yc)
    for i in range(A):
        R = int(case.R[i])
        out = np.zeros(case.rm)
        _jit._cv_errors(case.G[i], case.off, case.s[i], case.yc[i], R, out)
        close(out[:R], e_cv[i, :R])


def test_update_regression(case):
    G = case.G.copy()
    lam = case.views(G)["lam"][:, : case.rm].copy()
    valid = case.valid[:, : case.rm]
    update_regression(case.views(G), case.xres, case.s, case.e_cv, case.yc, case.w, lam, case.R,
                      valid)  # fmt: skip
    for i in range(A):
        row = case.G[i].copy()
        _jit._update_regression(row, case.off, case.xres[i], case.s[i], case.e_cv[i], case.yc[i],
                                case.w[i], case.lam(i), int(case.R[i]), case.n)  # fmt: skip
        close(row, G[i])


def test_local_prediction(case):
    v = case.views(case.G)
    n_data = v["n_data"][:, : case.rm]
    y, e, i_cv = local_prediction(v["beta"][:, : case.rm], case.s, n_data, case.yc, case.R, case.n)
    for i in range(A):
        got = _jit._local_prediction(case.G[i], case.off, case.s[i], case.nd(i), case.yc[i],
                                     int(case.R[i]), case.n)  # fmt: skip
        close(got[:2], (y[i], e[i]))
        assert got[2] == i_cv[i]


def test_update_errors(case):
    G = case.G.copy()
    v = case.views(G)
    lam, n_data = v["lam"][:, : case.rm].copy(), v["n_data"][:, : case.rm].copy()
    valid = case.valid[:, : case.rm]
    trust = update_errors(v, case.w, case.e, case.e_cv, lam, n_data, case.R, valid, case.n)
    for i in range(A):
        row = case.G[i].copy()
        got = _jit._update_errors(row, case.off, case.w[i], case.e[i], case.e_cv[i], case.lam(i),
                                  case.nd(i), int(case.R[i]), case.n)  # fmt: skip
        close(row, G[i])
        assert got == trust[i]


def test_metric_cost_derivatives(case):
    v = case.views(case.G)
    ss2 = np.where(case.valid, v["SSs2"], 1.0)[:, : case.rm]
    i_cv = np.maximum(case.R - 2, 0)
    e_cv = case.e_cv[np.arange(A), i_cv]
    d = metric_cost_derivatives(v, case.w, case.s, ss2, case.e, e_cv, i_cv, case.ok(), case.meta)
    assert case.ok().any() and not case.ok().all()  # both branches of the data test
    for i in range(A):
        R = int(case.R[i])
        Ps, Pse = np.zeros(case.rm), np.zeros(case.rm)
        got = _jit._metric_cost_derivatives(case.G[i], case.off, case.w[i], case.s[i], case.e[i],
                                            e_cv[i], int(i_cv[i]), case.lam(i), case.nd(i), R,
                                            case.meta, Ps, Pse)  # fmt: skip
        lev, T, dJ1dw, d2J1dw2, W = got
        close([lev, T, dJ1dw, W], [d.lev[i], d.T[i], d.dJ1dw[i], d.W[i]])
        close(Ps[:R], d.Ps[i, :R], "Ps")
        close(Pse[:R], d.Pse[i, :R], "Pse")
        if case.meta:
            assert d.d2J1dw2 is not None
            close(d2J1dw2, d.d2J1dw2[i], "d2J1dw2")


def test_metric_step(case):
    rng = np.random.default_rng(7)
    v = case.views(case.G)
    none = np.zeros((A, case.rm))
    d = CostDerivatives(
        Ps=none, Pse=none, lev=np.zeros(A), T=rng.uniform(0.0, 1.0, A),
        dJ1dw=rng.standard_normal(A), d2J1dw2=rng.standard_normal(A) if case.meta else None,
        W=v["sum_w"][:, 0].copy(),
    )  # fmt: skip
    step = metric_step(v, case.xn, case.w, case.dwdq, case.d2wdq2, d, case.prm)
    axes = tuple(range(1, step.M.ndim))
    big = step.dM > 0.1 * np.max(np.abs(v["M"]), axis=axes, keepdims=True)
    assert big.any() and not big.all()  # both outcomes of the step-size test
    size = case.n if case.diag else case.n * case.n
    for i in range(A):
        out = [np.zeros(size) for _ in range(4)]
        args = (case.G[i], case.off, case.xn - v["c"][i], case.w[i] / d.W[i], case.dwdq[i],
                case.d2wdq2[i], d.dJ1dw[i], d.d2J1dw2[i] if d.d2J1dw2 is not None else 0.0,
                d.T[i], case.prm.penalty / case.n, case.meta, case.prm.meta_rate, case.n, *out)  # fmt: skip
        if case.diag:
            good = _jit._metric_step_diag(*args)
        else:
            good = _jit._metric_step_full(*args, np.zeros(case.n), np.zeros(case.n))
        assert good == bool(np.all(np.isfinite(step.dM[i])))
        close(out[0], step.M[i].ravel(), "M")
        close(out[1], step.alpha[i].ravel(), "alpha")
        if step.b is not None and step.h is not None:
            close(out[2], step.b[i].ravel(), "b")
            close(out[3], step.h[i].ravel(), "h")


def test_metric_from_factor(case):
    M = case.views(case.G)["M"]
    D = metric_from_factor(M, case.diag)
    for i in range(A):
        out = np.zeros(M[i].size)
        assert _jit._metric_from_factor(np.ascontiguousarray(M[i]).ravel(), case.n, case.diag, out)
        close(out, D[i].ravel())
    bad = np.full(M[0].size, np.inf)
    assert not _jit._metric_from_factor(bad, case.n, case.diag, np.zeros(M[0].size))


def test_update_traces(case):
    G = case.G.copy()
    v = case.views(G)
    lam = v["lam"][:, : case.rm].copy()
    lev = np.random.default_rng(3).uniform(-0.5, 0.9, A)
    lev[0] = 1.0  # the guarded denominator
    T = np.random.default_rng(4).uniform(0.0, 1.0, A)
    ecv = case.e_cv[:, 0]
    update_traces(v, case.w, case.s, ecv, lev, T, lam, case.ok())
    for i in range(A):
        row = case.G[i].copy()
        _jit._update_traces(row, case.off, case.w[i], case.s[i], ecv[i], lev[i], T[i],
                            case.lam(i), case.nd(i), int(case.R[i]))  # fmt: skip
        close(row, G[i])


def test_wants_projection(case):
    G = case.G.copy()
    v = case.views(G)
    v["sum_e_cv2"][::2, :] *= np.where(np.arange(case.r_cap) == 0, 1.0, 0.01)  # some improve
    v["n_data"][::2] = 1000.0 * case.valid[::2]
    lam, n_data = v["lam"][:, : case.rm].copy(), v["n_data"][:, : case.rm].copy()
    add = wants_projection(v, lam, n_data, case.R, case.n, case.r_cap, 0.5)
    for i in range(A):
        got = _jit._wants_projection(G[i], case.off, np.ascontiguousarray(lam[i]),
                                     np.ascontiguousarray(n_data[i]), int(case.R[i]), case.n,
                                     case.r_cap, 0.5)  # fmt: skip
        assert got == add[i], i
    if case.n > case.r_cap:
        assert add.any() and not add.all()


def test_forget(case):
    G = case.G.copy()
    v = case.views(G)
    lam, n_data = v["lam"][:, : case.rm].copy(), v["n_data"][:, : case.rm].copy()
    forget(v, lam, n_data, case.valid[:, : case.rm], 0.9999, 0.99999)
    for i in range(A):
        row = case.G[i].copy()
        _jit._forget(row, case.off, case.lam(i), case.nd(i), int(case.R[i]), 0.9999, 0.99999)
        close(row, G[i])


def test_append_projection(case):
    idx = np.nonzero(case.R < case.r_cap)[0]
    if not len(idx):
        pytest.skip("no free PLS column in this layout")
    G = case.G.copy()
    append_projection(case.lay, G, idx, 0.999)
    for i in idx:
        row = case.G[i].copy()
        _jit._append_projection(row, case.off, int(case.R[i]), case.n, 0.999)
        np.testing.assert_array_equal(row, G[i])  # assignments only: exact


def test_update_rf(case):
    """The whole update of one RF, the inlined steps together, against ``update_rfs``."""
    G = case.G.copy()
    y_np, trust_np = update_rfs(case.lay, G, case.xn, case.yn, case.w, case.dwdq, case.d2wdq2,
                                case.prm)  # fmt: skip
    p = case.prm
    work = np.empty(_jit.work_size(case.n, case.r_cap))
    for i in range(A):
        row = case.G[i].copy()
        y, trust = _jit._update_rf(
            row, case.xn, case.yn[i], case.w[i], case.dwdq[i], case.d2wdq2[i], case.off,
            case.n, case.r_cap, case.diag, True, case.meta, p.meta_rate, p.penalty,
            p.init_lambda, p.final_lambda, p.tau_lambda, p.add_threshold, work,
        )  # fmt: skip
        close(row, G[i], f"row {i}")
        close(y, y_np[i], "y_local")
        assert trust == trust_np[i]
