"""Tests of the Gaussian-MLP ensemble regressor (forward_models.ensemble.network)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forward_models.ensemble.network import GaussianEnsemble, fit_gaussian_ensemble

SMALL = {"n_members": 3, "hidden": 32, "layers": 2, "batch_size": 64}


def noisy_function(n: int, seed: int):
    """``y = sin(2 x0) + x1 / 2`` plus noise of standard deviation ``0.05 + 0.1 |x0|``."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2, 2, (n, 2))
    sigma = 0.05 + 0.1 * np.abs(x[:, :1])
    mean = np.sin(2 * x[:, :1]) + 0.5 * x[:, 1:]
    return x, mean + sigma * rng.standard_normal((n, 1)), mean, sigma


@pytest.fixture(scope="module")
def fitted():
    x, y, _, _ = noisy_function(4000, seed=0)
    groups = np.arange(len(x)) // 20  # "pushes" of 20 rows
    return fit_gaussian_ensemble(
        x, y, groups, **SMALL, max_epochs=60, patience=10, learning_rate=3e-3, seed=0
    )


def test_recovers_a_noisy_function_and_its_noise(fitted):
    x, _, mean, sigma = noisy_function(1000, seed=1)  # fresh points
    m, var = fitted.predict(x)
    assert m.shape == var.shape == (3, 1000, 1)
    assert np.abs(fitted.mean_prediction(x) - mean).mean() < 0.04  # noise 0.05-0.25
    # the members' mixture variance: their own noise plus their disagreement
    total = var.mean(axis=0) + m.var(axis=0)
    ratio = np.sqrt(total) / sigma
    assert 0.8 < np.median(ratio) < 1.25
    # heteroscedastic: the predicted noise grows with |x0|
    far = np.abs(x[:, 0]) > 1.5
    near = np.abs(x[:, 0]) < 0.5
    assert np.sqrt(total[far]).mean() > 2 * np.sqrt(total[near]).mean()
    summary = fitted.summary
    assert 1 <= summary.best_epoch <= summary.epochs <= 60
    assert summary.n_train + summary.n_holdout == 4000
    assert summary.n_holdout == 400  # 10% of the 200 groups, whole groups
    assert np.isfinite(summary.holdout_nll) and np.isfinite(summary.holdout_mse)


def _reference_forward(ens: GaussianEnsemble, x: np.ndarray):
    """The obviously correct forward pass: one member at a time, in torch, float64."""
    means, variances = [], []
    z = torch.tensor((x - ens.x_mean) / ens.x_scale)
    lo = torch.tensor(ens.min_logvar, dtype=torch.float64)
    hi = torch.tensor(ens.max_logvar, dtype=torch.float64)
    d = ens.n_outputs
    for e in range(ens.n_members):
        h = z
        for i, (w, b) in enumerate(zip(ens.weights, ens.biases, strict=True)):
            h = h @ torch.tensor(w[e], dtype=torch.float64) + torch.tensor(
                b[e], dtype=torch.float64
            )
            if i < len(ens.weights) - 1:
                h = h * torch.sigmoid(h)
        logvar = hi - torch.nn.functional.softplus(hi - h[:, d:])
        logvar = lo + torch.nn.functional.softplus(logvar - lo)
        means.append(h[:, :d].numpy() * ens.y_scale + ens.y_mean)
        variances.append(np.exp(logvar.numpy()) * ens.y_scale**2)
    return np.stack(means), np.stack(variances)


def test_numpy_prediction_equals_a_per_member_torch_forward_pass(fitted):
    x, _, _, _ = noisy_function(300, seed=2)
    mean, var = fitted.predict(x)
    ref_mean, ref_var = _reference_forward(fitted, x)
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(var, ref_var, rtol=1e-4, atol=1e-9)
    members = np.random.default_rng(0).integers(3, size=len(x))
    one_mean, one_var = fitted.predict_members(x, members)
    rows = np.arange(len(x))
    np.testing.assert_allclose(one_mean, mean[members, rows], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(one_var, var[members, rows], rtol=1e-5, atol=1e-9)
    with pytest.raises(ValueError, match="members must be"):
        fitted.predict_members(x, np.full(len(x), 3))
    with pytest.raises(ValueError, match=r"expected \(n, 2\)"):
        fitted.predict(x[:, :1])


def test_a_fit_repeats_bitwise_for_a_seed_and_differs_for_another():
    x, y, _, _ = noisy_function(600, seed=3)
    groups = np.arange(len(x)) // 10
    kw = {**SMALL, "max_epochs": 3}
    a = fit_gaussian_ensemble(x, y, groups, **kw, seed=4)
    b = fit_gaussian_ensemble(x, y, groups, **kw, seed=4)
    c = fit_gaussian_ensemble(x, y, groups, **kw, seed=5)
    for wa, wb, wc in zip(a.weights, b.weights, c.weights, strict=True):
        np.testing.assert_array_equal(wa, wb)
        assert not np.array_equal(wa, wc)
    np.testing.assert_array_equal(a.predict(x)[0], b.predict(x)[0])


def test_fit_restores_torch_threads():
    before = torch.get_num_threads()
    x, y, _, _ = noisy_function(200, seed=4)
    fit_gaussian_ensemble(x, y, **SMALL, max_epochs=1, threads=1)
    assert torch.get_num_threads() == before


def test_a_diverging_fit_raises_naming_the_hyperparameters():
    x, y, _, _ = noisy_function(600, seed=5)
    with pytest.raises(ValueError, match=r"non-finite.*learning_rate=1e\+06, hidden=32"):
        fit_gaussian_ensemble(x, y, **SMALL, max_epochs=5, learning_rate=1e6)


def test_bad_arguments_are_refused():
    x, y, _, _ = noisy_function(50, seed=6)
    with pytest.raises(ValueError, match="finite"):
        fit_gaussian_ensemble(np.where(x > 1.9, np.nan, x), y, max_epochs=1)
    with pytest.raises(ValueError, match="groups has shape"):
        fit_gaussian_ensemble(x, y, np.zeros(3), max_epochs=1)
    with pytest.raises(ValueError, match="bootstrap must be one of"):
        fit_gaussian_ensemble(x, y, max_epochs=1, bootstrap="members")
    with pytest.raises(ValueError, match="hidden must be an int"):
        fit_gaussian_ensemble(x, y, max_epochs=1, hidden=0)


def test_without_held_out_rows_every_epoch_is_trained():
    x, y, _, _ = noisy_function(300, seed=7)
    ens = fit_gaussian_ensemble(x, y, **SMALL, max_epochs=4, holdout_fraction=0.0)
    assert ens.summary.epochs == ens.summary.best_epoch == 4
    assert ens.summary.n_holdout == 0 and np.isnan(ens.summary.holdout_nll)


def test_a_row_bootstrap_fits():
    x, y, _, _ = noisy_function(300, seed=8)
    ens = fit_gaussian_ensemble(x, y, **SMALL, max_epochs=2, bootstrap="rows", stop_on="mse")
    assert np.all(np.isfinite(ens.predict(x)[0]))


def test_arrays_round_trip_bitwise_and_corruption_is_refused(fitted):
    arrays = fitted.to_arrays(prefix="net.")
    assert all(isinstance(v, np.ndarray) and not v.dtype.hasobject for v in arrays.values())
    back = GaussianEnsemble.from_arrays(arrays, prefix="net.")
    x, _, _, _ = noisy_function(100, seed=9)
    for got, want in zip(back.predict(x), fitted.predict(x), strict=True):
        np.testing.assert_array_equal(got, want)
    assert back.summary == fitted.summary
    missing = {k: v for k, v in arrays.items() if k != "net.b1"}
    with pytest.raises(ValueError, match=r"\['net.b1'\] are missing"):
        GaussianEnsemble.from_arrays(missing, prefix="net.")
    nan = {**arrays, "net.w1": np.where(arrays["net.w1"] > 0, np.nan, arrays["net.w1"])}
    with pytest.raises(ValueError, match=r"weights\[1\] holds non-finite"):
        GaussianEnsemble.from_arrays(nan, prefix="net.")
    cut = {**arrays, "net.w2": arrays["net.w2"][:, :5]}
    with pytest.raises(ValueError, match="layer 2 has weights"):
        GaussianEnsemble.from_arrays(cut, prefix="net.")
