"""Speed benchmark of the LWPR core: updates/s and predictions/s.

Run ``python -m forward_models bench lwpr``.

:func:`bench_push_fits` times what the experiments run, LWPR-G/GA/GAE fitted on pushes
of the box, four ways in the same run: without the compiled update's screen of far RFs
(``RFTable.near``) and one ``update`` call per sample (the baseline); with a screen by the
first 16 inputs, one ``update`` call per sample; the same with whole epochs in one
``update_many`` call; and with the screen by the inputs the model chooses. It checks that
all four learn bitwise the same model.

The synthetic task: inputs lie near a 4-dimensional manifold embedded in ``n_in``
dimensions (``x = tanh(A z) + 0.01 noise``, ``z ~ U[-1, 1]^4``), as the poses and
velocities of a pushed object do, and the outputs are smooth functions of ``z``
(``y_k = sin(2 v_k . z) + 0.5 cos(3 z_1)`` plus 0.01 noise).  The cost of an update grows
with the number of active RFs and of a prediction with the total number of RFs, so the
final number of RFs is printed beside the rates.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import rf_table
from .core import LWPR
from .receptive_field import far_distance
from .rf_table import RFTable

__all__ = ["BenchResult", "bench_lwpr", "bench_push_fits", "make_task"]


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
        model.backend_name,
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


@contextlib.contextmanager
def _screen_off() -> Iterator[None]:
    """LWPR models built and trained inside have no screen of far RFs (the baseline)."""
    saved = rf_table.NEAR_DIMS
    rf_table.NEAR_DIMS = 1 << 30  # more inputs than any model has: no partial-distance table
    try:
        yield
    finally:
        rf_table.NEAR_DIMS = saved


@contextlib.contextmanager
def _swapped(cls: type, name: str, method: Any) -> Iterator[None]:
    """Inside, ``cls.<name>`` is ``method``."""
    saved = getattr(cls, name)
    setattr(cls, name, method)
    try:
        yield
    finally:
        setattr(cls, name, saved)


def _first_inputs_screened() -> contextlib.AbstractContextManager[None]:
    """LWPR models inside screen far RFs by their first 16 inputs, not by chosen ones."""

    def keep(table: RFTable) -> None:
        pass

    return _swapped(RFTable, "choose_near_inputs", keep)


def _per_sample_updates() -> contextlib.AbstractContextManager[None]:
    """Inside, ``LWPR.update_many`` calls ``update`` row by row (the baseline of the loop)."""

    def loop(model: LWPR, X: ArrayLike, Y: ArrayLike) -> None:
        for x, y in zip(np.asarray(X), np.asarray(Y), strict=True):
            model.update(x, y)

    return _swapped(LWPR, "update_many", loop)


def screened_in(model: LWPR, Xn: NDArray[np.float64], inputs: NDArray[np.int64]) -> float:
    """Mean RFs (all outputs) per sample of ``Xn`` that a screen by ``inputs`` lets through.

    Those are the RFs whose partial distance over ``inputs`` is below ``far_distance``:
    the ones the update measures in full. ``Xn`` ``(T, n_in)`` are normalised inputs.
    """
    q_far = far_distance(model.kernel, model.w_gen, model.w_prune)
    lay = model._rfs.layout
    total = 0
    for k in range(model.n_out):
        rows = model._rfs.table[k, : model.num_rfs[k]]
        c = lay.view(rows, "c")[:, inputs]
        D = lay.view(rows, "D")[:, inputs]
        for x in Xn[:, inputs]:
            total += int(np.count_nonzero((D * (x - c) ** 2).sum(axis=1) < q_far))
    return total / len(Xn)


def bench_push_fits(n_pushes: int = 100, epochs: int = 1) -> dict[str, tuple[float, ...]]:
    """Seconds to fit LWPR-G/GA/GAE on ``n_pushes`` box pushes, four ways.

    The pushes are ``PushBox-v0`` in the realistic world (seed 0), as the P1 box has them.
    Each variant is fitted, with the default hyperparameters and ``epochs`` passes, in
    this process (the kernels are serial):

    1. without the compiled update's screen of far RFs, one ``update`` call per sample
       (the baseline);
    2. with the screen by the first 16 inputs, one ``update`` call per sample;
    3. the same, every epoch in one ``update_many`` call;
    4. with the screen by the inputs the model chooses, every epoch in one ``update_many``
       call (what ``LWPRModel`` does).

    The four must learn bitwise the same model.

    Returns:
        ``{variant: (seconds of 1, of 2, of 3, of 4)}``.
    """
    from forward_models.lwpr.model import LWPRModel
    from push_envs.data import collect

    data = collect("PushBox-v0", n_pushes, seed=0, progress=False, reality="realistic")
    print(f"LWPR fits on {n_pushes} realistic box pushes, {epochs} epoch(s), one process")
    print(
        f"{'variant':>9} {'RFs':>6} {'1: no screen, update':>20} {'2: first 16':>11} "
        f"{'3: + update_many':>16} {'4: chosen 16':>12} {'1/4':>6} {'2/3':>6} {'3/4':>6}"
    )
    null = contextlib.nullcontext
    ways = (  # (screen, first inputs only, one update call per sample)
        (False, False, True),
        (True, True, True),
        (True, True, False),
        (True, False, False),
    )
    figures = {}
    screens = {}
    for info in ("G", "GA", "GAE"):
        for warm_up in (_per_sample_updates(), null()):
            with warm_up:  # compile or load the kernels outside the timing
                LWPRModel(info=info, epochs=1).fit(data.subset(range(2)))
        models, seconds = [], []
        for screen, first, loop in ways:
            with (
                null() if screen else _screen_off(),
                _first_inputs_screened() if first else null(),
                _per_sample_updates() if loop else null(),
            ):
                t0 = time.perf_counter()
                models.append(LWPRModel(info=info, epochs=epochs).fit(data))
                seconds.append(time.perf_counter() - t0)
        reference = models[0].lwpr_.to_arrays()
        for other in models[1:]:
            arrays = other.lwpr_.to_arrays()
            if not all(np.array_equal(reference[key], arrays[key]) for key in reference):
                raise AssertionError(f"LWPR-{info}: the fits learnt different models")
        figures[f"LWPR-{info}"] = tuple(seconds)
        s1, s2, s3, s4 = seconds
        print(
            f"{'LWPR-' + info:>9} {int(models[-1].lwpr_.num_rfs.sum()):>6} {s1:>20.1f} "
            f"{s2:>11.1f} {s3:>16.1f} {s4:>12.1f} {s1 / s4:>5.2f}x {s2 / s3:>5.2f}x "
            f"{s3 / s4:>5.2f}x",
            flush=True,
        )
        screens[f"LWPR-{info}"] = _screen_counts(models[-1], data)
    print("RFs measured in full per update (200 of the training samples, after fit 4):")
    for name, (by_first, by_chosen, near) in screens.items():
        print(f"{name:>9}: screen by the first 16 inputs {by_first:.0f}, by the chosen 16 "
              f"{by_chosen:.0f}; nearer than far_distance {near:.0f}")  # fmt: skip
    return figures


def _screen_counts(fitted: Any, data: Any) -> tuple[float, float, float]:
    """RFs let through by the first-16 and the chosen screen, and RFs not far, per sample."""
    from forward_models.features import training_transitions
    from forward_models.lwpr.model import lwpr_inputs

    model = fitted.lwpr_
    tr = training_transitions(
        data, info=fitted.info, config=fitted._config, smoothing=fitted.smoothing_window_
    )
    X = lwpr_inputs(tr.info, fitted.info)
    X = X[np.isfinite(X).all(axis=1)]
    Xn = X[np.random.default_rng(0).choice(len(X), min(200, len(X)), replace=False)]
    Xn = Xn / model.norm_in
    m = len(model._rfs.near_inputs)
    first = np.arange(m, dtype=np.int64)
    every = np.arange(model.n_in, dtype=np.int64)
    return (
        screened_in(model, Xn, first),
        screened_in(model, Xn, model._rfs.near_inputs),
        screened_in(model, Xn, every),
    )
