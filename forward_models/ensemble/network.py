"""A probabilistic ensemble of Gaussian MLPs (PETS, Chua et al. 2018), fitted with torch, run in numpy.

:func:`fit_gaussian_ensemble` learns ``E`` MLPs ``x -> (mean, log variance)`` of a diagonal
Gaussian over ``y`` and returns a :class:`GaussianEnsemble` of plain numpy arrays:
predicting, saving and loading need no torch. Nothing here knows about pushing. Shapes:
``X`` ``(n, p)``, ``Y`` ``(n, d)``, ``groups`` ``(n,)`` (push ids); predictions ``(E, n, d)``.

Design choices, one line each:

- inputs and targets standardised by the training rows' mean and std (floored, ``min_std``);
- held-out rows are whole groups (pushes): rows of one push are not independent;
- each member trains on its own bootstrap of the training groups (or rows);
- PETS's Gaussian NLL, the log variance softly bounded by learned ``min_logvar`` and
  ``max_logvar`` (softplus), plus ``0.01 (sum max - sum min)`` so that the bounds tighten;
- SiLU, Adam with L2 ``weight_decay`` on the weights; the members are one batched network;
- early stopping on the held-out NLL (or MSE) with ``patience``, keeping the best weights;
- a numpy generator of ``seed`` draws split, bootstraps, initial weights and batches, torch
  runs on ``threads`` threads (restored after): a fit repeats bitwise on one machine;
- a non-finite loss or prediction raises ``ValueError`` naming the hyperparameters;
- prediction runs numpy's OpenBLAS on one thread (its threads on a busy machine cost more
  than they bring to these small matrices).
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BOOTSTRAPS", "STOP_ON", "FitSummary", "GaussianEnsemble", "fit_gaussian_ensemble"]

BOOTSTRAPS = ("groups", "rows")
STOP_ON = ("nll", "mse")
_LOGVAR_INIT = (-10.0, 0.5)  # PETS's initial (min, max) log variance, standardised units
_BOUND_PENALTY = 0.01


class FitSummary(NamedTuple):
    """What a fit did (held-out scores per target number, standardised; ``nan`` if none held out)."""

    epochs: int
    best_epoch: int
    holdout_nll: float
    holdout_mse: float
    n_train: int
    n_holdout: int
    seconds: float


_NO_SUMMARY = (0, 0, np.nan, np.nan, 0, 0, 0.0)
_VECTORS = ("min_logvar", "max_logvar", "x_mean", "x_scale", "y_mean", "y_scale")


def _summary(values: Any) -> FitSummary:
    """A :class:`FitSummary` of 7 numbers (the counts as ``int``)."""
    v = [float(x) for x in values]
    return FitSummary(int(v[0]), int(v[1]), v[2], v[3], int(v[4]), int(v[5]), v[6])


@functools.lru_cache(maxsize=1)
def _blas_controller() -> Any:
    """The process's BLAS thread pools (inspected once: the loaded libraries do not change)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    """Numpy's BLAS on one thread: beside another job its threads slow small GEMMs 20-200x."""
    with _blas_controller().limit(limits=1, user_api="blas"):
        yield


def _silu(x: NDArray[Any]) -> NDArray[Any]:
    return x * (0.5 + 0.5 * np.tanh(0.5 * x))  # x sigmoid(x), without overflow


def _softplus(x: NDArray[Any]) -> NDArray[Any]:
    return np.logaddexp(0.0, x)


@dataclass(frozen=True, eq=False)
class GaussianEnsemble:
    """``E`` Gaussian MLPs ``x -> N(mean, diag(var))`` as numpy arrays (see the module docstring).

    Attributes:
        weights: per layer ``(E, in, out)`` float32 weights; the last layer has ``2 d``
            outputs (standardised mean, then the unbounded log variance).
        biases: per layer ``(E, out)``.
        min_logvar, max_logvar: ``(d,)`` learned soft bounds of the standardised log variance.
        x_mean, x_scale: ``(p,)`` input standardisation.
        y_mean, y_scale: ``(d,)`` target standardisation.
        summary: what the fit did.
    """

    weights: tuple[NDArray[np.float32], ...]
    biases: tuple[NDArray[np.float32], ...]
    min_logvar: NDArray[np.float32]
    max_logvar: NDArray[np.float32]
    x_mean: NDArray[np.float64]
    x_scale: NDArray[np.float64]
    y_mean: NDArray[np.float64]
    y_scale: NDArray[np.float64]
    summary: FitSummary = field(default=FitSummary(*_NO_SUMMARY))

    def __post_init__(self) -> None:
        if problem := self._problem():
            raise ValueError(f"inconsistent GaussianEnsemble: {problem}")

    def _problem(self) -> str | None:
        if not self.weights or len(self.weights) != len(self.biases):
            return f"{len(self.weights)} weight and {len(self.biases)} bias arrays"
        e, width, d = self.weights[0].shape[0], self.n_inputs, self.n_outputs
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 3 or w.shape[:2] != (e, width) or b.shape != (e, w.shape[2]):
                return f"layer {i} has weights {w.shape} and biases {b.shape}, expected ({e}, {width}, k), ({e}, k)"
            width = w.shape[2]
        if width != 2 * d:
            return f"the last layer has {width} outputs for {d} targets (expected {2 * d})"
        for name in _VECTORS:
            shape = self.x_mean.shape if name.startswith("x_") else (d,)
            if getattr(self, name).shape != shape:
                return f"{name} has shape {getattr(self, name).shape}, expected {shape}"
        arrays = {f"weights[{i}]": w for i, w in enumerate(self.weights)}
        arrays.update({f"biases[{i}]": b for i, b in enumerate(self.biases)})
        for name, value in {**arrays, **{n: getattr(self, n) for n in _VECTORS}}.items():
            if not np.all(np.isfinite(value)):
                return f"{name} holds non-finite values"
        return (
            "a scale is not positive"
            if (self.x_scale <= 0).any() or (self.y_scale <= 0).any()
            else None
        )

    # ------------------------------------------------------------------ shapes
    @property
    def n_members(self) -> int:
        """Number ``E`` of members."""
        return int(self.weights[0].shape[0])

    @property
    def n_inputs(self) -> int:
        """Input dimension ``p``."""
        return int(self.x_mean.shape[0])

    @property
    def n_outputs(self) -> int:
        """Target dimension ``d``."""
        return int(self.y_mean.shape[0])

    # ------------------------------------------------------------------ prediction
    def _check_inputs(self, X: ArrayLike) -> NDArray[np.float64]:
        x = np.asarray(X, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.n_inputs:
            raise ValueError(f"X has shape {x.shape}, expected (n, {self.n_inputs})")
        return x

    def _forward(
        self, z: NDArray[np.float32], members: slice | NDArray[np.intp]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Standardised means and log variances ``(e, n, d)`` of members for ``(e, n, p)`` or ``(n, p)``."""
        h = z
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = np.matmul(h, w[members]) + b[members][:, None, :]
            if i < last:
                h = _silu(h)
        d = self.n_outputs
        logvar = self.max_logvar - _softplus(self.max_logvar - h[..., d:])
        logvar = self.min_logvar + _softplus(logvar - self.min_logvar)
        return h[..., :d], logvar

    def _standardise(self, x: NDArray[np.float64]) -> NDArray[np.float32]:
        return ((x - self.x_mean) / self.x_scale).astype(np.float32)

    def predict(self, X: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Every member's Gaussian at inputs ``X`` ``(n, p)``.

        Returns:
            ``(mean, var)``, each ``(E, n, d)``, in the units of ``Y`` (squared for ``var``).
        """
        x = self._check_inputs(X)
        with _one_blas_thread():
            return self._in_target_units(*self._forward(self._standardise(x), slice(None)))

    def _in_target_units(
        self, mean: NDArray[np.float32], logvar: NDArray[np.float32]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return (
            mean.astype(np.float64) * self.y_scale + self.y_mean,
            np.exp(logvar.astype(np.float64)) * self.y_scale**2,
        )

    def mean_prediction(self, X: ArrayLike) -> NDArray[np.float64]:
        """The ensemble mean ``(n, d)`` (the mean of the members' means)."""
        return self.predict(X)[0].mean(axis=0)

    def predict_members(
        self, X: ArrayLike, members: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Row ``i``'s Gaussian under member ``members[i]`` only (trajectory sampling).

        Args:
            X: ``(n, p)`` inputs.
            members: ``(n,)`` member of each row, in ``[0, E)``.

        Returns:
            ``(mean, var)``, each ``(n, d)``, in the units of ``Y``.
        """
        mean, var = self.predict(X)
        m = np.asarray(members, dtype=np.intp)
        if m.shape != mean.shape[1:2] or (len(m) and (m.min() < 0 or m.max() >= len(mean))):
            raise ValueError(
                f"members must be {mean.shape[1]} indices in [0, {len(mean)}), got {m!r}"
            )
        rows = np.arange(len(m))
        return mean[m, rows], var[m, rows]

    # ------------------------------------------------------------------ storage
    def to_arrays(self, prefix: str = "") -> dict[str, NDArray[Any]]:
        """Plain arrays (``prefix`` + name) from which :meth:`from_arrays` rebuilds this."""
        out: dict[str, NDArray[Any]] = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            out[f"{prefix}w{i}"] = w
            out[f"{prefix}b{i}"] = b
        out.update({prefix + name: getattr(self, name) for name in _VECTORS})
        out[f"{prefix}summary"] = np.array(self.summary, dtype=np.float64)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], prefix: str = "") -> GaussianEnsemble:
        """Rebuild what :meth:`to_arrays` wrote.

        Raises:
            ValueError: an array is missing, or the arrays are inconsistent or non-finite
                (a corrupted file).
        """
        n_layers = 0
        while f"{prefix}w{n_layers}" in arrays:
            n_layers += 1
        names = ["w0", *(f"b{i}" for i in range(n_layers)), *_VECTORS]
        missing = [prefix + n for n in names if prefix + n not in arrays]
        if missing:
            raise ValueError(f"the ensemble's arrays {missing} are missing")
        get = lambda name: np.asarray(arrays[prefix + name])  # noqa: E731
        raw = np.asarray(arrays.get(f"{prefix}summary", _NO_SUMMARY), dtype=np.float64)
        summary = _summary(raw if raw.shape == (len(FitSummary._fields),) else _NO_SUMMARY)
        return cls(
            weights=tuple(get(f"w{i}") for i in range(n_layers)),
            biases=tuple(get(f"b{i}") for i in range(n_layers)),
            summary=summary,
            **{name: get(name) for name in _VECTORS},
        )


# ---------------------------------------------------------------------- fitting
def _holdout_split(
    groups: NDArray[np.int64], fraction: float, rng: np.random.Generator
) -> NDArray[np.bool_]:
    """``(n,)`` held-out mask: a seeded ``fraction`` of the groups (none if under two groups)."""
    ids = np.unique(groups)
    if fraction <= 0 or len(ids) < 2:
        return np.zeros(len(groups), dtype=bool)
    n_out = min(max(round(fraction * len(ids)), 1), len(ids) - 1)
    return np.isin(groups, rng.choice(ids, size=n_out, replace=False))


def _bootstraps(
    groups: NDArray[np.int64], n_members: int, kind: str, rng: np.random.Generator
) -> list[NDArray[np.intp]]:
    """Each member's training rows (indices into the training rows, with repeats)."""
    n = len(groups)
    if kind == "rows":
        return [rng.integers(n, size=n) for _ in range(n_members)]
    ids, inverse = np.unique(groups, return_inverse=True)
    rows_of = [np.flatnonzero(inverse == g) for g in range(len(ids))]
    return [
        np.concatenate([rows_of[g] for g in rng.integers(len(ids), size=len(ids))])
        for _ in range(n_members)
    ]


def fit_gaussian_ensemble(
    X: ArrayLike,
    Y: ArrayLike,
    groups: ArrayLike | None = None,
    *,
    n_members: int = 5,
    hidden: int = 200,
    layers: int = 4,
    max_epochs: int = 50,
    patience: int = 5,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    weight_decay: float = 1e-5,
    holdout_fraction: float = 0.1,
    bootstrap: str = "groups",
    stop_on: str = "nll",
    min_std: float = 1e-6,
    threads: int = 1,
    seed: int | None = 0,
) -> GaussianEnsemble:
    """Fit a :class:`GaussianEnsemble` to ``Y`` given ``X`` (see the module docstring).

    Args:
        X: ``(n, p)`` finite inputs.
        Y: ``(n, d)`` finite targets.
        groups: ``(n,)`` group (push) of each row, for the held-out split and the group
            bootstrap; ``None``: every row its own group.
        n_members: ensemble size ``E``.
        hidden: width of each hidden layer.
        layers: number of hidden layers.
        max_epochs: most passes over the training rows.
        patience: stop after this many epochs without a better held-out score.
        batch_size: rows per member per minibatch.
        learning_rate: Adam's step size.
        weight_decay: L2 penalty of the weights.
        holdout_fraction: share of the groups held out for early stopping (0: none, all
            ``max_epochs`` are trained and the last weights kept).
        bootstrap: ``"groups"`` or ``"rows"``.
        stop_on: held-out ``"nll"`` or ``"mse"``.
        min_std: floor of the standard deviations.
        threads: torch threads during the fit.
        seed: seed of the split, bootstraps, initial weights and minibatches.

    Returns:
        The fitted ensemble (its ``summary`` says what the fit did).

    Raises:
        ValueError: bad arguments, or a non-finite loss (naming the hyperparameters).
        ImportError: torch is not installed.
    """
    import torch  # only fitting needs it (not a dependency of the package)

    x, y = np.asarray(X, dtype=np.float64), np.asarray(Y, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or len(x) != len(y) or len(x) == 0:
        raise ValueError(f"X and Y must be (n, p) and (n, d) with n >= 1, got {x.shape}, {y.shape}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("X and Y must be finite (drop the non-finite rows first)")
    g = np.arange(len(x)) if groups is None else np.asarray(groups, dtype=np.int64)
    if g.shape != (len(x),):
        raise ValueError(f"groups has shape {g.shape}, expected ({len(x)},)")
    counts = {"n_members": n_members, "hidden": hidden, "layers": layers, "threads": threads}
    counts.update(max_epochs=max_epochs, patience=patience, batch_size=batch_size)
    for name, value in counts.items():
        low = 0 if name == "layers" else 1
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
    choices = {"bootstrap": (bootstrap, BOOTSTRAPS), "stop_on": (stop_on, STOP_ON)}
    for name, (choice, options) in choices.items():
        if choice not in options:
            raise ValueError(f"{name} must be one of {options}, got {choice!r}")
    if not 0 <= holdout_fraction < 1:
        raise ValueError(f"holdout_fraction must lie in [0, 1), got {holdout_fraction!r}")
    hyper = (
        f"learning_rate={learning_rate:g}, hidden={hidden}, layers={layers}, "
        f"n_members={n_members}, batch_size={batch_size}, weight_decay={weight_decay:g}"
    )

    def diverged(what: str, epoch: int) -> ValueError:
        why = f"became non-finite at epoch {epoch} ({hyper}): lower the learning rate"
        return ValueError(f"the Gaussian ensemble's {what} {why} or check the data")

    t_start = time.perf_counter()
    rng = np.random.default_rng(seed)
    held = _holdout_split(g, holdout_fraction, rng)
    x_train, y_train, g_train = x[~held], y[~held], g[~held]
    x_mean, y_mean = x_train.mean(axis=0), y_train.mean(axis=0)
    x_scale = np.maximum(x_train.std(axis=0), min_std)
    y_scale = np.maximum(y_train.std(axis=0), min_std)
    zx, zy = (
        ((x - x_mean) / x_scale).astype(np.float32),
        ((y - y_mean) / y_scale).astype(np.float32),
    )
    members = _bootstraps(g_train, n_members, bootstrap, rng)
    d = y.shape[1]
    sizes = [x.shape[1], *([hidden] * layers), 2 * d]
    init = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        std = 1.0 / (2.0 * np.sqrt(fan_in))  # PETS's truncated normal, cut at 2 std
        w = np.clip(rng.standard_normal((n_members, fan_in, fan_out)), -2.0, 2.0) * std
        init.append((w.astype(np.float32), np.zeros((n_members, 1, fan_out), np.float32)))

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with torch.no_grad():
            weights = [torch.tensor(w, requires_grad=True) for w, _ in init]
            biases = [torch.tensor(b, requires_grad=True) for _, b in init]
            min_lv = torch.full((d,), _LOGVAR_INIT[0], requires_grad=True)
            max_lv = torch.full((d,), _LOGVAR_INIT[1], requires_grad=True)
        optimiser = torch.optim.Adam(
            [
                {"params": weights, "weight_decay": weight_decay},
                {"params": [*biases, min_lv, max_lv], "weight_decay": 0.0},
            ],
            lr=learning_rate,
        )
        train_x, train_y = torch.from_numpy(zx[~held]), torch.from_numpy(zy[~held])
        hold_x, hold_y = torch.from_numpy(zx[held]), torch.from_numpy(zy[held])

        def forward(h: Any) -> tuple[Any, Any]:
            for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
                h = torch.baddbmm(b, h, w)
                if i < len(weights) - 1:
                    h = torch.nn.functional.silu(h)
            raw = h[..., d:]
            logvar = max_lv - torch.nn.functional.softplus(max_lv - raw)
            return h[..., :d], min_lv + torch.nn.functional.softplus(logvar - min_lv)

        def holdout_scores() -> tuple[float, float]:
            if not held.any():
                return np.nan, np.nan
            with torch.no_grad():
                mean, logvar = forward(hold_x.expand(n_members, -1, -1))
                nll = ((mean - hold_y) ** 2 * torch.exp(-logvar) + logvar).mean()
                mse = ((mean.mean(0) - hold_y) ** 2).mean()
                return 0.5 * float(nll) + 0.5 * np.log(2 * np.pi), float(mse)

        n_train = len(train_x)
        n_batches = max(1, -(-n_train // batch_size))
        best = (np.inf, 0, (np.nan, np.nan))
        params = [*weights, *biases, min_lv, max_lv]
        kept = [p.detach().clone() for p in params]
        epoch = 0
        for epoch in range(1, max_epochs + 1):
            order = np.stack(
                [np.resize(rng.permutation(rows), n_batches * batch_size) for rows in members]
            )
            order_t = torch.from_numpy(order)
            for k in range(n_batches):
                idx = order_t[:, k * batch_size : (k + 1) * batch_size]
                mean, logvar = forward(train_x[idx])
                nll = ((mean - train_y[idx]) ** 2 * torch.exp(-logvar) + logvar).mean((1, 2)).sum()
                loss = nll + _BOUND_PENALTY * (max_lv.sum() - min_lv.sum())
                if not torch.isfinite(loss):
                    raise diverged("training loss", epoch)
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
            scores = holdout_scores()
            if not held.any():
                kept, best = [p.detach().clone() for p in params], (np.inf, epoch, scores)
                continue
            score = scores[0] if stop_on == "nll" else scores[1]
            if not np.isfinite(score):
                raise diverged(f"held-out {stop_on}", epoch)
            if score < best[0]:
                kept, best = [p.detach().clone() for p in params], (score, epoch, scores)
            elif epoch - best[1] >= patience:
                break
    finally:
        torch.set_num_threads(previous_threads)

    n_layers = len(weights)
    arrays = [p.numpy() for p in kept]
    try:
        ensemble = GaussianEnsemble(
            weights=tuple(arrays[:n_layers]),
            biases=tuple(b[:, 0, :] for b in arrays[n_layers : 2 * n_layers]),
            min_logvar=arrays[-2],
            max_logvar=arrays[-1],
            x_mean=x_mean,
            x_scale=x_scale,
            y_mean=y_mean,
            y_scale=y_scale,
            summary=_summary(
                (epoch, best[1], *best[2], n_train, held.sum(), time.perf_counter() - t_start)
            ),
        )
    except ValueError as exc:  # non-finite weights with a finite loss
        raise ValueError(f"the fitted Gaussian ensemble is unusable ({hyper}): {exc}") from None
    if not np.all(np.isfinite(ensemble.predict(x[: min(len(x), 1024)])[0])):
        raise ValueError(f"the fitted Gaussian ensemble predicts non-finite values ({hyper})")
    return ensemble
