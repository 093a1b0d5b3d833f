"""Speed benchmark of the LWPR core: updates/s and predictions/s.

Run ``python -m forward_models bench lwpr``.

The synthetic task: inputs lie near a 4-dimensional manifold embedded in ``n_in``
dimensions (``x = tanh(A z) + 0.01 noise``, ``z ~ U[-1, 1]^4``), as the poses and
velocities of a pushed object do, and the outputs are smooth functions of ``z``
(``y_k = sin(2 v_k . z) + 0.5 cos(3 z_1)`` plus 0.01 noise).  The cost of an update grows
with the number of active RFs and of a prediction with the total number of RFs, so the
final number of RFs is printed beside the rates.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .core import LWPR

__all__ = ["BenchResult", "bench_lwpr", "make_task"]


class BenchResult(NamedTuple):
    """One benchmark row."""

    n_in: int
    n_out: int
    backend: str
    updates_per_s: float
    predictions_per_s: float
    conf_predictions_per_s: float  # predict_conf, which LWPRModel's rollouts call
    num_rfs: int
    test_nmse: float


def make_task(
    n_in: int, n_out: int, n: int, seed: int = 0
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Training and test data of the synthetic task.

    Returns:
    -------
    X : (n, n_in); Y : (n, n_out); X_test : (2000, n_in); Y_test : (2000, n_out)
        ``Y_test`` is noiseless.
    """
    rng = np.random.default_rng(seed)
    latent = 4
    A = rng.standard_normal((n_in, latent)) / np.sqrt(latent)
    V = rng.standard_normal((n_out, latent))

    def sample(m: int, noise: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        z = rng.uniform(-1.0, 1.0, (m, latent))
        x = np.tanh(z @ A.T) + 0.01 * rng.standard_normal((m, n_in))
        y = np.sin(2.0 * z @ V.T) + 0.5 * np.cos(3.0 * z[:, :1])
        return x, y + noise * rng.standard_normal(y.shape)

    X, Y = sample(n, 0.01)
    X_test, Y_test = sample(2000, 0.0)
    return X, Y, X_test, Y_test


def bench_one(
    n_in: int,
    n_out: int,
    *,
    n_updates: int = 10_000,
    init_D: float = 4.0,
    backend: str = "auto",
    seed: int = 0,
) -> BenchResult:
    """Train on ``n_updates`` samples, then time batched prediction of 2000 rows."""
    X, Y, X_test, Y_test = make_task(n_in, n_out, n_updates, seed)
    model = LWPR(n_in, n_out, init_D=init_D, backend=backend)
    model.update(X[0], Y[0])  # compile / load the kernels outside the timing
    model = LWPR(n_in, n_out, init_D=init_D, backend=backend)
    t0 = time.perf_counter()
    for x, y in zip(X, Y, strict=True):
        model.update(x, y)
    t_update = time.perf_counter() - t0
    model.predict(X_test[:2])  # build the prediction cache outside the timing
    t0 = time.perf_counter()
    pred = model.predict(X_test)
    t_predict = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.predict_conf(X_test)
    t_conf = time.perf_counter() - t0
    nmse = float(np.mean(np.mean((pred - Y_test) ** 2, axis=0) / np.var(Y_test, axis=0)))
    return BenchResult(
        n_in,
        n_out,
        "numba" if model._jit is not None else "numpy",
        n_updates / t_update,
        len(X_test) / t_predict,
        len(X_test) / t_conf,
        int(model.num_rfs.sum()),
        nmse,
    )


def bench_lwpr(n_updates: int = 10_000, backend: str = "auto") -> list[BenchResult]:
    """Print updates/s and predictions/s for (n_in, n_out) = (18, 6) and (48, 6).

    Parameters
    ----------
    n_updates : int
        Training samples per case (each timed as one ``update`` call).
    backend : {"auto", "numba", "numpy"}
        Passed to :class:`~forward_models.lwpr.LWPR`.

    Returns:
    -------
    list of BenchResult
    """
    rows = []
    print(
        f"{'n_in':>4} {'n_out':>5} {'backend':>7} {'updates/s':>10} {'predictions/s':>13} "
        f"{'with conf/s':>11} {'RFs':>6} {'test nMSE':>9}"
    )
    for n_in, n_out in ((18, 6), (48, 6)):
        r = bench_one(n_in, n_out, n_updates=n_updates, backend=backend)
        rows.append(r)
        print(
            f"{r.n_in:>4} {r.n_out:>5} {r.backend:>7} {r.updates_per_s:>10.0f} "
            f"{r.predictions_per_s:>13.0f} {r.conf_predictions_per_s:>11.0f} {r.num_rfs:>6} "
            f"{r.test_nmse:>9.3f}",
            flush=True,
        )
    return rows
