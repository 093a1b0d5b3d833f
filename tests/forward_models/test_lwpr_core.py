"""Tests of the LWPR core (forward_models.lwpr.LWPR)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forward_models.lwpr import LWPR, _jit
from forward_models.lwpr import core as lwpr_core
from forward_models.lwpr.bench import _first_inputs_screened, _screen_off, screened_in
from forward_models.lwpr.receptive_field import (
    FIELD_NAMES,
    W_UPDATE_MIN,
    far_distance,
    kernel_weights,
)
from forward_models.lwpr.rf_table import NEAR_DIMS, RFTable

BACKENDS = ["numpy", "numba"]


def f_1d(x):
    """The reference library's 1-D test function."""
    return 5.0 + 10.0 * np.sin(7.8 * np.log1p(x)) / (1.0 + 0.1 * x**2)


def cross_2d(X):
    """The "cross" function of the LWPR papers."""
    return np.maximum.reduce(
        [
            np.exp(-10.0 * X[:, 0] ** 2),
            np.exp(-50.0 * X[:, 1] ** 2),
            1.25 * np.exp(-5.0 * (X**2).sum(axis=1)),
        ]
    )


def train_reference_1d(seed: int, backend: str = "auto") -> tuple[LWPR, float, float]:
    """The notes' reference case; returns (model, last-epoch online nMSE, test nMSE)."""
    rng = np.random.default_rng(seed)
    X = 10.0 * rng.random((500, 1))
    Y = f_1d(X) + 0.1 * rng.standard_normal((500, 1)) * X
    model = LWPR(1, 1, init_D=20.0, init_alpha=40.0, penalty=1e-4, backend=backend)
    for _ in range(20):
        sq = 0.0
        for i in rng.permutation(500):
            sq += float((Y[i, 0] - model.update(X[i], Y[i])[0]) ** 2)
    train_nmse = sq / 500 / np.var(Y)
    X_test = np.linspace(0.0, 10.0, 500)[:, None]
    test_nmse = float(np.mean((model.predict(X_test) - f_1d(X_test)) ** 2) / np.var(f_1d(X_test)))
    return model, train_nmse, test_nmse


def small_model(backend: str = "auto", n_in: int = 3, n_out: int = 2, n: int = 300, **kw) -> LWPR:
    rng = np.random.default_rng(1)
    X = rng.uniform(-1.0, 1.0, (n, n_in))
    Y = np.stack([np.sin(2.0 * X[:, 0]) + k * X[:, -1] for k in range(n_out)], axis=1)
    kw.setdefault("init_D", 4.0)
    model = LWPR(n_in, n_out, backend=backend, **kw)
    for x, y in zip(X, Y, strict=True):
        model.update(x, y)
    return model


def linear_task(n: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """``n`` samples of a 5-D linear target: the PLS regression needs a third direction."""
    rng = np.random.default_rng(1)
    X = rng.uniform(-1.0, 1.0, (n, 5))
    Y = (X @ [1.0, 2.0, -1.5, 0.7, 0.0])[:, None] + 0.01 * rng.standard_normal((n, 1))
    return X, Y


def linear_model(backend: str = "auto", n: int = 3000) -> LWPR:
    """LWPR learnt on :func:`linear_task` one ``update`` at a time."""
    X, Y = linear_task(n)
    model = LWPR(5, 1, init_D=1.0, backend=backend)
    for x, y in zip(X, Y, strict=True):
        model.update(x, y)
    return model


def assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


# ---------------------------------------------------------------------------- accuracy
def test_reference_1d_case():
    """Notes: ~21 RFs, training nMSE ~0.03, test nMSE ~0.009 (one run of the library).

    Over seeds 0-19 this implementation gives a median of 20.5 RFs (19-23), online
    training nMSE 0.035 and test nMSE 0.011; the worst seeds (test nMSE up to 0.055) lack
    data near x = 0 where the function is steepest.  Assert on the median of five seeds.
    """
    runs = [train_reference_1d(seed) for seed in range(5)]
    n_rfs = [int(m.num_rfs[0]) for m, _, _ in runs]
    train = np.median([t for _, t, _ in runs])
    test = np.median([t for _, _, t in runs])
    assert all(17 <= k <= 25 for k in n_rfs), n_rfs
    assert 0.02 <= train <= 0.045, train
    assert test <= 0.015, test


def test_cross_2d_full_metric():
    """Cross function, 500 noisy points (sd 0.1), 20 epochs: grid nMSE 0.063 measured."""
    rng = np.random.default_rng(0)
    X = rng.uniform(-1.0, 1.0, (500, 2))
    Y = cross_2d(X) + 0.1 * rng.standard_normal(500)
    g = np.linspace(-1.0, 1.0, 41)
    X_test = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    Y_test = cross_2d(X_test)
    model = LWPR(2, 1, init_D=25.0, init_alpha=250.0, w_gen=0.2, diag_only=False, meta=True)
    for _ in range(20):
        for i in rng.permutation(500):
            model.update(X[i], Y[i : i + 1])
    nmse = np.mean((model.predict(X_test)[:, 0] - Y_test) ** 2) / np.var(Y_test)
    assert nmse < 0.07, nmse  # 0.047 measured (0.063 without meta)
    assert 30 <= model.num_rfs[0] <= 60


def test_confidence_wider_far_from_data():
    rng = np.random.default_rng(0)
    model = LWPR(1, 1, init_D=20.0)
    for x in rng.uniform(0.0, 5.0, 2000):
        model.update([x], [np.sin(x)])
    y, conf = model.predict_conf(np.array([[2.5], [5.6], [7.0]]))
    assert np.all(np.isfinite(y)) and np.all(conf > 0)
    assert conf[0, 0] < conf[1, 0] < conf[2, 0]
    assert abs(y[0, 0] - np.sin(2.5)) < 0.05
    _, far = model.predict_conf([100.0])  # no RF active at all
    assert far[0] == lwpr_core.NO_CONFIDENCE


# ---------------------------------------------------------------------------- prediction
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("diag_only", [True, False])
def test_batched_predict_equals_single(backend, diag_only):
    model = small_model(backend, diag_only=diag_only)
    X = np.random.default_rng(2).uniform(-1.2, 1.2, (50, 3))
    Y = model.predict(X)
    Yc, C = model.predict_conf(X)
    assert Y.shape == Yc.shape == C.shape == (50, 2)
    for i, x in enumerate(X):
        np.testing.assert_array_equal(model.predict(x), Y[i])
        y1, c1 = model.predict_conf(x)
        np.testing.assert_array_equal(y1, Yc[i])
        np.testing.assert_array_equal(c1, C[i])
    np.testing.assert_allclose(Y, Yc, rtol=1e-12, atol=1e-12)


def test_untrained_predicts_zero():
    model = LWPR(2, 3)
    y, conf = model.predict_conf(np.zeros((4, 2)))
    np.testing.assert_array_equal(y, 0.0)
    np.testing.assert_array_equal(conf, lwpr_core.NO_CONFIDENCE)
    assert model.predict([0.0, 0.0]).shape == (3,)


@pytest.mark.parametrize(
    "kw", [{}, {"diag_only": False}, {"meta": True}, {"diag_only": False, "meta": True}]
)
def test_numba_kernels_match_numpy_reference(kw):
    """The compiled kernels follow the vectorised numpy implementation to rounding."""
    assert sorted(_jit.FIELDS) == sorted(FIELD_NAMES)
    a = small_model("numpy", n_in=4, n=400, **kw)
    b = small_model("numba", n_in=4, n=400, **kw)
    np.testing.assert_array_equal(a.num_rfs, b.num_rfs)
    sa, sb = a.to_arrays(), b.to_arrays()
    assert sa["lwpr.params"] == sb["lwpr.params"]
    for key in sa:
        if key != "lwpr.params":
            np.testing.assert_allclose(sa[key], sb[key], rtol=1e-8, atol=1e-10, err_msg=key)
    X = np.random.default_rng(3).uniform(-1.0, 1.0, (100, 4))
    np.testing.assert_allclose(a.predict(X), b.predict(X), rtol=1e-9, atol=1e-10)
    for u, v in zip(a.predict_conf(X), b.predict_conf(X), strict=True):
        np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-10)


def near_screened_model(backend: str) -> LWPR:
    """An LWPR with 20 inputs (more than the 16 the screen sums), narrow RFs and pruning.

    Most RFs are far from a sample, and rows are moved by pruning and by table growth.
    """
    return small_model(backend, n_in=20, n=400, init_D=2.0, w_gen=0.3, w_prune=0.6)


def test_screened_update_matches_numpy_reference():
    """With the partial-distance screen of far RFs the kernels still follow numpy."""
    a, b = near_screened_model("numpy"), near_screened_model("numba")
    assert b._rfs.near.shape[2] == 2 * NEAR_DIMS  # the screen is in use
    # most RFs are far from a sample by 16 inputs alone (what the screen skips)
    x = np.random.default_rng(3).uniform(-1.0, 1.0, 20)[b._rfs.near_inputs]
    m = NEAR_DIMS
    for k in range(b.n_out):
        near = b._rfs.near[k, : b.num_rfs[k]]
        partial = (near[:, m:] * (x - near[:, :m]) ** 2).sum(axis=1)
        q_far = far_distance(b.kernel, b.w_gen, b.w_prune)
        assert np.mean(partial >= q_far) > 0.5
    np.testing.assert_array_equal(a.num_rfs, b.num_rfs)
    sa, sb = a.to_arrays(), b.to_arrays()
    for key in sa:
        if key != "lwpr.params":
            np.testing.assert_allclose(sa[key], sb[key], rtol=1e-8, atol=1e-10, err_msg=key)


def test_screen_learns_bitwise_the_same_model():
    """The screen skips only RFs that play no part: without it the model is the same."""
    with _screen_off():
        plain = near_screened_model("numba")
    assert plain._rfs.near.shape[2] == 0
    screened = near_screened_model("numba")
    assert_same_state(plain.to_arrays(), screened.to_arrays())


@pytest.mark.parametrize("backend", BACKENDS)
def test_update_that_overflows_leaves_the_rf_as_it_was(backend):
    """An RF whose update is not finite keeps its previous state; the others go on."""
    model = near_screened_model(backend)
    lay = model._rfs.layout
    row = model._rfs.table[0, 0]
    lay.view(row, "mean_x")[...] = 1e300  # its input variance overflows
    before = model._rfs.table[0, : model.num_rfs[0]].copy()
    x = lay.view(row, "c") + 0.01  # inside RF 0 of output 0
    model.update(x, [0.5, 0.5])
    np.testing.assert_array_equal(model._rfs.table[0, 0], before[0])
    changed = ~np.all(model._rfs.table[0, 1 : len(before)] == before[1:], axis=1)
    assert changed.any()  # RFs near it were updated


@pytest.mark.parametrize("backend", BACKENDS)
def test_near_table_in_sync(backend):
    """``_near`` holds c and diag(D) of the 16 screened inputs of every RF.

    After training (adds, prunes, growth, new choices of the inputs) and after loading.
    """
    model = near_screened_model(backend)
    loaded = LWPR.from_arrays(model.to_arrays(), backend=backend)
    m = NEAR_DIMS
    for mdl in (model, loaded):
        inputs = mdl._rfs.near_inputs
        assert len(inputs) == m and len(set(inputs.tolist())) == m
        for k in range(mdl.n_out):
            rows = mdl.rf_params(k)
            count = mdl.num_rfs[k]
            np.testing.assert_array_equal(mdl._rfs.near[k, :count, :m], rows["c"][:, inputs])
            np.testing.assert_array_equal(mdl._rfs.near[k, :count, m:], rows["D"][:, inputs])
            assert not mdl._rfs.near[k, count:].any()


def test_screen_sums_the_inputs_that_tell_rfs_apart():
    """The screen takes the inputs that vary, not the first ones, and skips more RFs so.

    Twenty inputs of which the first eight never change: the first 16 would screen by 8
    varying inputs, the chosen 16 by 12. The model learnt is the same either way.
    """
    rng = np.random.default_rng(5)
    Z = rng.uniform(-1.0, 1.0, (600, 12))
    X = np.concatenate([np.full((600, 8), 0.3), Z], axis=1)
    Y = np.stack([np.sin(2.0 * Z[:, 0]) + Z[:, 1], Z[:, 2] * Z[:, 3]], axis=1)

    def fit() -> LWPR:
        model = LWPR(20, 2, init_D=4.0, diag_only=True, w_gen=0.2)
        model.update_many(X, Y)
        return model

    chosen = fit()
    np.testing.assert_array_equal(chosen._rfs.near_inputs, [0, 1, 2, 3, *range(8, 20)])
    with _first_inputs_screened():
        first = fit()
    np.testing.assert_array_equal(first._rfs.near_inputs, range(16))
    assert_same_state(first.to_arrays(), chosen.to_arrays())
    # the RFs each screen leaves to be measured in full, on the same model
    x = X[::50] / chosen.norm_in
    by_chosen = screened_in(chosen, x, chosen._rfs.near_inputs)
    assert by_chosen < 0.5 * screened_in(chosen, x, np.arange(16))
    assert by_chosen >= screened_in(chosen, x, np.arange(20))  # a screen lets every near RF by


def structured_stream(n: int = 1500, n_in: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Inputs near a 3-D manifold in ``n_in`` dimensions of unequal scales, two targets."""
    rng = np.random.default_rng(3)
    Z = rng.uniform(-1.0, 1.0, (n, 3))
    A = rng.standard_normal((n_in, 3))
    X = Z @ A.T * np.linspace(0.5, 3.0, n_in) + 0.01 * rng.standard_normal((n, n_in))
    Y = np.stack([X[:, :3] @ [1.0, 2.0, -1.5] + np.sin(2.0 * Z[:, 0]), np.cos(3.0 * Z[:, 1])], 1)
    return X, Y


# numpy: update_many loops over update, once is enough; numba: its own compiled loop
@pytest.mark.parametrize(
    ("backend", "kw"),
    [
        ("numpy", {}),
        *(
            ("numba", kw)
            for kw in ({}, {"w_gen": 0.5, "w_prune": 0.7}, {"diag_only": False}, {"meta": True})
        ),
    ],
    ids=["numpy", "numba", "numba-prunes", "numba-full-metric", "numba-meta"],
)
def test_update_many_learns_bitwise_what_update_learns(backend, kw, monkeypatch):
    """update_many is update on each row in turn, across adds, prunes and table growth."""
    X, Y = structured_stream()
    one = LWPR(20, 2, init_D=1.0, norm_in=X.std(axis=0), backend=backend, **kw)
    for x, y in zip(X, Y, strict=True):
        one.update(x, y)
    prunes = []
    prune = RFTable.prune_one
    monkeypatch.setattr(RFTable, "prune_one", lambda t, *a: prunes.append(a) or prune(t, *a))
    many = LWPR(20, 2, init_D=1.0, norm_in=X.std(axis=0), backend=backend, **kw)
    many.update_many(X[:400], Y[:400])
    many.update_many(X[400:], Y[400:])
    assert_same_state(one.to_arrays(), many.to_arrays())
    assert many.n_data == len(X)
    assert many._rfs.table.shape[1] > 8  # the RF table grew
    assert bool(prunes) == ("w_prune" in kw)


def test_update_many_widens_the_table_as_update_does():
    """A PLS direction added inside update_many widens the RF rows, as in update."""
    X, Y = linear_task()
    many = LWPR(5, 1, init_D=1.0, backend="numba")
    many.update_many(X, Y)
    assert many._rfs.layout.r_cap > 3
    assert_same_state(linear_model("numba").to_arrays(), many.to_arrays())


def test_model_does_not_depend_on_where_the_heap_puts_the_tables():
    """The same data learnt with the tables elsewhere in memory: bitwise the same model.

    The compiled update once summed in an order that depended on whether two of its arrays
    lay close together in the heap (a vectorised loop's overlap check), and so learnt
    another model in about one fit of five; the allocations between fits move the tables.
    """
    X, Y = linear_task()
    rng = np.random.default_rng(1)
    first = None
    spacers = []
    for size in rng.integers(10, 100_000, 10):
        spacers.append(np.empty(size))
        model = LWPR(5, 1, init_D=1.0, backend="numba")
        model.update_many(X, Y)
        if first is None:
            first = model.to_arrays()
        else:
            assert_same_state(first, model.to_arrays())


@pytest.mark.parametrize(
    ("X", "Y", "match"),
    [
        (np.zeros((4, 3)), np.zeros((3, 2)), "X has 4 rows but Y has 3"),
        (np.zeros((4, 2)), np.zeros((4, 2)), r"X must have shape \(T, 3\)"),
        (np.zeros(3), np.zeros(2), r"X must have shape \(T, 3\)"),
        (np.zeros((4, 3)), np.zeros((4, 3)), r"Y must have shape \(T, 2\)"),
        ([[0.0, 0.0, 0.0], [0.0, np.nan, 0.0]], np.zeros((2, 2)), "NaN or inf .*row 1"),
        (np.zeros((2, 3)), [[0.0, 0.0], [np.inf, 0.0]], "Y contains NaN or inf"),
    ],
)
def test_bad_update_many_leaves_model_unchanged(X, Y, match):
    model = small_model()
    before = model.to_arrays()
    with pytest.raises(ValueError, match=match):
        model.update_many(X, Y)
    assert_same_state(before, model.to_arrays())


def test_far_distance_bounds_every_threshold():
    """An RF at far_distance is activated no more than any threshold an update tests."""
    for kernel in ("gaussian", "bisquare"):
        for w_gen, w_prune in ((0.1, 1.0), (0.005, 1.0), (0.1, 0.0005)):
            q = far_distance(kernel, w_gen, w_prune)
            w = float(kernel_weights(np.array(q), kernel)[0])
            assert w <= min(W_UPDATE_MIN, 0.1 * w_gen, w_prune)
            assert w > 0.999 * min(W_UPDATE_MIN, 0.1 * w_gen, w_prune)


def test_numpy_prediction_matches_pls_recursion():
    """The effective directions W of the cache reproduce the PLS recursion."""
    model = linear_model()
    rows = model.rf_params(0)
    cache = model._predict_cache()
    assert cache.n_used.max() >= 3  # projections were added and are in use
    trusted = np.nonzero(rows["trust"] > 0.5)[0]
    x = np.full(5, 0.3)
    for k, idx in enumerate(trusted):
        z = x - rows["mean_x"][idx]
        R = int(cache.n_used[k])
        s = []
        for j in range(R):
            s.append(rows["U"][idx, j] @ z)
            z = z - rows["P"][idx, j] * s[-1]
        np.testing.assert_allclose(cache.W[k, :R] @ (x - cache.mean_x[k]), s, atol=1e-12)
        y_k = rows["beta0"][idx] + rows["beta"][idx, :R] @ s
        np.testing.assert_allclose(cache.g0[k] + cache.g[k] @ x, y_k, atol=1e-12)


# ---------------------------------------------------------------------------- robustness
@pytest.mark.parametrize(
    ("x", "y", "match"),
    [
        ([np.nan, 0.0, 0.0], [0.0, 0.0], "x contains NaN"),
        ([0.0, np.inf, 0.0], [0.0, 0.0], "x contains NaN"),
        ([0.0, 0.0, 0.0], [0.0, -np.inf], "y contains NaN"),
        ([0.0, 0.0], [0.0, 0.0], "wrong input dimension"),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], "wrong output dimension"),
        ([[0.0, 0.0, 0.0]], [0.0, 0.0], "wrong input dimension"),
    ],
)
def test_bad_update_leaves_model_unchanged(x, y, match):
    model = small_model()
    before = model.to_arrays()
    with pytest.raises(ValueError, match=match):
        model.update(x, y)
    assert_same_state(before, model.to_arrays())


def test_bad_predict_input():
    model = small_model()
    with pytest.raises(ValueError, match="NaN or inf"):
        model.predict([[0.0, np.nan, 0.0]])
    with pytest.raises(ValueError, match="input dimension"):
        model.predict(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="input dimension"):
        model.predict_conf(np.zeros((2, 3, 3)))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"init_D": [[1.0, 2.0], [2.0, 1.0]], "diag_only": False}, "init_D must be positive"),
        ({"init_D": [[1.0, 0.5], [0.0, 1.0]], "diag_only": False}, "init_D must be symmetric"),
        ({"init_D": [[2.0, 0.5], [0.5, 2.0]]}, "init_D must be diagonal"),
        ({"init_D": -1.0}, "init_D must be positive"),
        ({"init_D": [1.0, 2.0, 3.0]}, "init_D must be"),
        ({"init_alpha": np.ones(3)}, "init_alpha"),
        ({"norm_in": [1.0, 0.0]}, "norm_in"),
        ({"norm_out": [1.0, 1.0]}, "norm_out"),
        ({"kernel": "tricube"}, "kernel"),
        ({"backend": "cuda"}, "backend"),
    ],
)
def test_constructor_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        LWPR(2, 1, **kw)


def test_backend_argument_selects_the_implementation():
    """``"auto"`` and ``"numba"`` are the compiled kernels, ``"numpy"`` the twin; not saved."""
    assert LWPR(2, 1).backend_name == "numba"
    assert LWPR(2, 1, backend="numba").backend_name == "numba"
    model = LWPR(2, 1, backend="numpy")
    assert model.backend_name == "numpy"
    assert LWPR.from_arrays(model.to_arrays()).backend_name == "numba"
    assert LWPR.from_arrays(model.to_arrays(), backend="numpy").backend_name == "numpy"


def test_constructor_accepts_metric_forms():
    for init_D in (9.0, [9.0, 4.0], [[9.0, 0.0], [0.0, 4.0]]):
        model = LWPR(2, 1, init_D=init_D)
        assert model.init_D.shape == (2, 2)
    full = LWPR(2, 1, init_D=[[9.0, 1.0], [1.0, 4.0]], diag_only=False)
    np.testing.assert_allclose(full._rfs.new_rf.init_M.T @ full._rfs.new_rf.init_M, full.init_D)


@pytest.mark.parametrize("backend", BACKENDS)
def test_one_dimensional_input(backend):
    model = LWPR(1, 1, backend=backend)
    for i, x in enumerate(np.linspace(0.0, 1.0, 200)):
        y_pred = model.update([x], [2.0 * x])
        assert np.all(np.isfinite(y_pred))
        if i < 3:  # no RF trustworthy yet: 0, not NaN
            assert np.all(model.predict([[x], [x + 0.01]]) == 0.0)
    y, conf = model.predict_conf(np.linspace(0.1, 0.9, 9)[:, None])
    np.testing.assert_allclose(y[:, 0], 2.0 * np.linspace(0.1, 0.9, 9), atol=0.05)
    assert np.all(np.isfinite(conf))
    assert model.n_data == 200
    assert model.rf_params(0)["R"].max() == 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_deterministic_given_data_order(backend):
    assert_same_state(small_model(backend).to_arrays(), small_model(backend).to_arrays())


@pytest.mark.parametrize("backend", BACKENDS)
def test_projections_added_and_capacity_grows(backend):
    model = linear_model(backend)
    R = model.rf_params(0)["R"]
    assert R.max() >= 3
    assert model._rfs.layout.r_cap == min(5, int(R.max()) + 1)
    X = np.random.default_rng(0).uniform(-0.8, 0.8, (200, 5))
    err = model.predict(X)[:, 0] - X @ [1.0, 2.0, -1.5, 0.7, 0.0]
    assert np.sqrt(np.mean(err**2)) < 0.1


def test_bisquare_kernel_learns():
    rng = np.random.default_rng(0)
    model = LWPR(1, 1, init_D=20.0, kernel="bisquare")
    X = rng.uniform(0.0, 3.0, 3000)
    for x in X:
        model.update([x], [np.cos(2.0 * x)])
    g = np.linspace(0.2, 2.8, 30)[:, None]
    assert np.max(np.abs(model.predict(g)[:, 0] - np.cos(2.0 * g[:, 0]))) < 0.15  # 0.104


def test_pruning_removes_overlapping_rfs():
    kw = {"init_D": 1.0, "w_gen": 0.5}
    keep = small_model(n=600, **kw)
    pruned = small_model(n=600, w_prune=0.7, **kw)
    assert np.all(pruned.num_rfs <= keep.num_rfs)
    assert pruned.num_rfs.sum() < keep.num_rfs.sum()


def test_norm_in_out_scale_invariance():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1.0, 1.0, (300, 2))
    Y = np.sin(X[:, :1] * 2.0)
    a = LWPR(2, 1, init_D=4.0)
    b = LWPR(2, 1, init_D=4.0, norm_in=[10.0, 0.1], norm_out=5.0)
    for x, y in zip(X, Y, strict=True):
        a.update(x, y)
        b.update(x * [10.0, 0.1], 5.0 * y)
    np.testing.assert_allclose(5.0 * a.predict(X[:20]), b.predict(X[:20] * [10.0, 0.1]))


# ---------------------------------------------------------------------------- persistence
@pytest.mark.parametrize("backend", BACKENDS)
def test_save_load_round_trip(tmp_path, backend):
    model = small_model(backend, diag_only=False, meta=True)
    path = tmp_path / "model.npz"
    model.save(path)
    loaded = LWPR.load(path, backend=backend)
    assert_same_state(model.to_arrays(), loaded.to_arrays())
    X = np.random.default_rng(4).uniform(-1.0, 1.0, (30, 3))
    np.testing.assert_array_equal(model.predict(X), loaded.predict(X))
    for u, v in zip(model.predict_conf(X), loaded.predict_conf(X), strict=True):
        np.testing.assert_array_equal(u, v)
    # training goes on identically
    for x in X:
        model.update(x, [1.0, 2.0])
        loaded.update(x, [1.0, 2.0])
    assert_same_state(model.to_arrays(), loaded.to_arrays())
    with np.load(path, allow_pickle=False) as data:  # plain arrays only
        assert all(data[k].dtype != object for k in data.files)


def test_from_arrays_with_prefix_embeds_in_larger_file():
    model = small_model()
    arrays = {"other": np.arange(3), **model.to_arrays(prefix="dyn/lwpr.")}
    assert json.loads(str(arrays["dyn/lwpr.params"]))["format"] == lwpr_core.FORMAT
    again = LWPR.from_arrays(arrays, prefix="dyn/lwpr.")
    np.testing.assert_array_equal(again.predict(np.zeros(3)), model.predict(np.zeros(3)))
    with pytest.raises(ValueError, match="missing array"):
        LWPR.from_arrays(arrays)


def test_load_rejects_bad_files(tmp_path):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match=r"garbage\.npz"):
        LWPR.load(garbage)
    with pytest.raises(ValueError, match=r"missing\.npz"):
        LWPR.load(tmp_path / "missing.npz")
    arrays = small_model().to_arrays()
    broken = dict(arrays)
    broken["lwpr.rf.U"] = broken["lwpr.rf.U"][:, :1]
    path = tmp_path / "broken.npz"
    np.savez(path, **broken)
    with pytest.raises(ValueError, match=r"broken.npz.*lwpr\.rf\.U"):
        LWPR.load(path)
    nan = dict(arrays)
    nan["lwpr.rf.beta"] = np.full_like(arrays["lwpr.rf.beta"], np.nan)
    np.savez(path, **nan)
    with pytest.raises(ValueError, match="NaN"):
        LWPR.load(path)
    bad_json = dict(arrays)
    bad_json["lwpr.params"] = np.array("{not json")
    np.savez(path, **bad_json)
    with pytest.raises(ValueError, match="JSON"):
        LWPR.load(path)
    np.savez(path, **{"lwpr.params": np.array([1, 2])})
    with pytest.raises(ValueError, match="unicode"):
        LWPR.load(path)


@pytest.mark.slow
def test_reference_1d_case_numpy_backend():
    """The reference case with the numpy implementation (about 10 s per seed)."""
    model, train, test = train_reference_1d(1, backend="numpy")
    assert 17 <= model.num_rfs[0] <= 25
    assert train <= 0.045 and test <= 0.015
