"""Argument checks of the LWPR core: hyperparameter forms and sample shapes.

Every check returns a new float64 array (a copy: the caller may change its argument
later) or raises ``ValueError`` naming the argument.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["as_alpha", "as_metric_matrix", "as_scale", "check_inputs", "check_rows", "check_vector"]


def check_vector(v: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    """``v`` as a finite ``(n,)`` float array (``name`` is ``"x"`` or ``"y"``)."""
    arr = np.array(v, dtype=np.float64)  # a copy: the caller may change v later
    if arr.shape != (n,):
        dim = "input" if name == "x" else "output"
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape} (wrong {dim} dimension)")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def check_rows(v: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    """``v`` as a C-contiguous ``(T, n)`` float array, checked like :func:`check_vector`."""
    arr = np.array(v, dtype=np.float64, order="C")  # a copy: the caller may change v later
    if arr.ndim != 2 or arr.shape[1] != n:
        dim = "input" if name == "X" else "output"
        raise ValueError(
            f"{name} must have shape (T, {n}), got {arr.shape} (wrong {dim} dimension)"
        )
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise ValueError(f"{name} contains NaN or inf (first in row {bad})")
    return arr


def check_inputs(X: ArrayLike, n: int) -> tuple[NDArray[np.float64], bool]:
    """Prediction inputs ``(n,)`` or ``(B, n)`` as ``((B, n) array, whether one row)``."""
    arr = np.asarray(X, dtype=np.float64)
    single = arr.ndim == 1
    if single:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != n:
        raise ValueError(
            f"X must have shape ({n},) or (B, {n}), got {np.shape(X)} (wrong input dimension)"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("X contains NaN or inf")
    return arr, single


def as_scale(value: ArrayLike | None, n: int, name: str) -> NDArray[np.float64]:
    """A positive scale per dimension, shape ``(n,)``, from ``None`` (ones) or a scalar."""
    arr = np.ones(n) if value is None else np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"{name} must be positive and finite")
    return arr


def as_metric_matrix(value: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    """A symmetric positive-definite ``(n, n)`` metric from a scalar, diagonal or matrix."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    elif arr.shape == (n,):
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise ValueError(f"{name} must be a scalar, shape ({n},) or ({n}, {n}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=0.0):
        raise ValueError(f"{name} must be symmetric")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite") from None
    return arr


def as_alpha(value: ArrayLike, n: int) -> NDArray[np.float64]:
    """Positive learning rates ``(n, n)`` from a scalar or a matrix."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full((n, n), float(arr))
    if arr.shape != (n, n):
        raise ValueError(f"init_alpha must be a scalar or have shape ({n}, {n}), got {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError("init_alpha must be positive and finite")
    return arr
