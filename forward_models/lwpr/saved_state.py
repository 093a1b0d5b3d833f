"""Reading back the arrays of :meth:`forward_models.lwpr.LWPR.to_arrays`, checked.

The arrays (with a key prefix ``p``): ``p + "params"`` a 0-d unicode JSON string (the
constructor arguments, ``"format"`` :data:`FORMAT` and ``"r_cap"``), ``p + "n_data"``,
``p + "mean_x"``, ``p + "m2_x"``, ``p + "rf_count"`` and ``p + "rf." + field`` for every
RF field. Every check raises ``ValueError`` naming the key.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .receptive_field import FIELD_NAMES, RFLayout

__all__ = ["FORMAT", "SavedState", "read_params", "read_state"]

#: Format tag written into :meth:`~forward_models.lwpr.LWPR.to_arrays` output.
FORMAT = "lwpr-arrays-v1"


class SavedState(NamedTuple):
    """The learnt state of a model, read back.

    Attributes:
        layout: the RF rows' layout (its ``r_cap`` as saved).
        rf_count: ``(n_out,)`` int64, the RFs of each output.
        rows: ``(sum(rf_count), layout.width)`` the RF rows, those of output 0 first.
        n_data: training points seen.
        mean_x: ``(n_in,)`` the training inputs' mean.
        m2_x: ``(n_in,)`` their sum of squared deviations.
    """

    layout: RFLayout
    rf_count: NDArray[np.int64]
    rows: NDArray[np.float64]
    n_data: int
    mean_x: NDArray[np.float64]
    m2_x: NDArray[np.float64]


def _getter(arrays: Mapping[str, NDArray], prefix: str) -> Any:
    def get(key: str) -> NDArray:
        if prefix + key not in arrays:
            raise ValueError(f"missing array {prefix + key!r}")
        return np.asarray(arrays[prefix + key])

    return get


def read_params(arrays: Mapping[str, NDArray], prefix: str) -> tuple[dict[str, Any], Any]:
    """The constructor arguments and the saved ``r_cap`` (not yet checked)."""
    raw = _getter(arrays, prefix)("params")
    if raw.dtype.kind != "U" or raw.ndim != 0:
        raise ValueError(f"{prefix}params must be a 0-d unicode array")
    try:
        params = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{prefix}params is not valid JSON: {exc}") from None
    if not isinstance(params, dict) or params.pop("format", None) != FORMAT:
        raise ValueError(f"{prefix}params is not in format {FORMAT!r}")
    return params, params.pop("r_cap", None)


def read_state(
    arrays: Mapping[str, NDArray],
    prefix: str,
    n: int,
    n_out: int,
    diag_only: bool,
    r_cap: Any,
) -> SavedState:
    """The learnt state of a model of ``n`` inputs and ``n_out`` outputs, checked."""
    get = _getter(arrays, prefix)
    if not isinstance(r_cap, int) or not 1 <= r_cap <= n:
        raise ValueError(f"{prefix}params: r_cap must be an integer in [1, {n}]")
    lay = RFLayout(n, r_cap, diag_only)
    count = get("rf_count")
    if count.shape != (n_out,) or count.dtype.kind not in "iu" or np.any(count < 0):
        raise ValueError(f"{prefix}rf_count must be {n_out} non-negative integers")
    total = int(count.sum())
    rows = np.zeros((total, lay.width))
    for name in FIELD_NAMES:
        arr = get("rf." + name)
        if arr.shape != (total, *lay.shapes[name]) or arr.dtype.kind != "f":
            raise ValueError(
                f"{prefix}rf.{name} must be float of shape {(total, *lay.shapes[name])}, "
                f"got {arr.dtype} {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{prefix}rf.{name} contains NaN or inf")
        lay.view(rows, name)[...] = arr
    R = lay.view(rows, "R")
    if np.any((R != np.round(R)) | (R < 1) | (R > r_cap)):
        raise ValueError(f"{prefix}rf.R must hold integers in [1, {r_cap}]")
    n_data = get("n_data")
    mean_x, m2_x = get("mean_x"), get("m2_x")
    if n_data.shape != () or n_data.dtype.kind not in "iu" or n_data < 0:
        raise ValueError(f"{prefix}n_data must be a non-negative 0-d integer")
    for key, arr in (("mean_x", mean_x), ("m2_x", m2_x)):
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{prefix}{key} must be {n} finite numbers")
    return SavedState(
        lay,
        count.astype(np.int64),
        rows,
        int(n_data),
        mean_x.astype(np.float64),
        m2_x.astype(np.float64),
    )
