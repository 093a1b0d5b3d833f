"""One job's scores, small enough to keep, merged exactly into its table cell's metric.

A job scores its own test pushes (:func:`score_pushes`) and returns a :class:`PushScores`:
the metric's per-push errors and its counts of counted, penetrating and finger-inside
steps, with the steps each rollout kept still. These are what the table needs: the
rollouts themselves (``K x 151 x 7`` numbers per push) are not kept. :func:`merge_scores`
puts the scores of a cell's folds together into the :class:`ErrorResult` that
:func:`forward_models.metrics.normalised_error` gives over all their pushes at once (the
per-push errors do not depend on which pushes are scored beside them; the fractions are
ratios of summed counts).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from forward_models.metrics import (
    ErrorResult,
    first_contact_steps,
    normalised_error,
    standard_error,
)
from push_envs.data import PushDataset

__all__ = ["PushScores", "kept_still_of", "merge_scores", "score_pushes"]

_COUNTS = (
    "n_steps_counted",
    "n_steps_left_out",
    "n_penetrating",
    "n_table_penetrating",
    "n_finger_penetrating",
    "n_finger_inside",
    "n_pushes_without_contact",
    "n_pushes_left_out",
    "n_predicted_steps",
)
_MAXIMA = ("max_penetration", "max_finger_penetration")


@dataclass(frozen=True, eq=False)
class PushScores:
    """The metric's figures of ``K`` test pushes, in a form that adds up over jobs.

    Attributes:
        per_push_norm: ``(K,)`` each push's mean ``E_t / R_t`` (NaN: not in the mean).
        per_push_avg: ``(K,)`` each push's mean ``E_t`` in metres (NaN: no contact).
        unsupported_steps: ``(K,)`` steps each rollout kept still for want of support.
        n_steps_counted: steps after first contact, over the pushes.
        n_steps_left_out: of those, steps whose range is below the metric's threshold.
        n_penetrating: counted steps in which ground or finger penetrates over 3 mm.
        n_table_penetrating: the same for the ground alone.
        n_finger_penetrating: the same for the finger alone.
        n_finger_inside: counted steps with the finger inside the predicted object.
        n_pushes_without_contact: pushes with no counted step.
        n_pushes_left_out: pushes with contact left out of the normalised mean.
        n_predicted_steps: predicted steps over the pushes (``K x T``).
        max_penetration: worst penetration of either kind (metres; NaN: no counted step).
        max_finger_penetration: worst finger penetration (metres; NaN: none counted).
    """

    per_push_norm: NDArray[np.float64]
    per_push_avg: NDArray[np.float64]
    unsupported_steps: NDArray[np.int64]
    n_steps_counted: int
    n_steps_left_out: int
    n_penetrating: int
    n_table_penetrating: int
    n_finger_penetrating: int
    n_finger_inside: int
    n_pushes_without_contact: int
    n_pushes_left_out: int
    n_predicted_steps: int
    max_penetration: float
    max_finger_penetration: float

    @property
    def n_pushes(self) -> int:
        """Number of scored pushes (``K``)."""
        return len(self.per_push_avg)

    @classmethod
    def of(
        cls, result: ErrorResult, unsupported_steps: NDArray[np.int64], n_predicted_steps: int
    ) -> PushScores:
        """The scores of a metric result (its fractions back to the counts they were)."""
        m = result.n_steps_counted

        def count(fraction: float) -> int:
            return round(fraction * m)  # exact: fraction is count / m in float64

        return cls(
            per_push_norm=np.asarray(result.per_push_norm, dtype=np.float64),
            per_push_avg=np.asarray(result.per_push_avg, dtype=np.float64),
            unsupported_steps=np.asarray(unsupported_steps, dtype=np.int64),
            n_steps_counted=int(m),
            n_steps_left_out=int(result.n_steps_left_out),
            n_penetrating=count(result.penetration_fraction),
            n_table_penetrating=count(result.table_penetration_fraction),
            n_finger_penetrating=count(result.finger_penetration_fraction),
            n_finger_inside=count(result.finger_inside_fraction),
            n_pushes_without_contact=int(result.n_pushes_without_contact),
            n_pushes_left_out=int(result.n_pushes_left_out),
            n_predicted_steps=int(n_predicted_steps),
            max_penetration=float(result.max_penetration),
            max_finger_penetration=float(result.max_finger_penetration),
        )

    @classmethod
    def without_contact(
        cls, unsupported_steps: NDArray[np.int64], n_predicted_steps: int
    ) -> PushScores:
        """The scores of pushes none of which touched the object (no counted step)."""
        k = len(unsupported_steps)
        counts = dict.fromkeys(_COUNTS, 0) | {"n_pushes_without_contact": k}
        return cls(
            per_push_norm=np.full(k, np.nan),
            per_push_avg=np.full(k, np.nan),
            unsupported_steps=np.asarray(unsupported_steps, dtype=np.int64),
            **{**counts, "n_predicted_steps": int(n_predicted_steps)},
            max_penetration=float("nan"),
            max_finger_penetration=float("nan"),
        )

    def to_json(self) -> dict[str, Any]:
        """The scores as JSON-ready values (NaN as ``null``)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                kind = float if value.dtype.kind == "f" else int
                out[f.name] = [None if v != v else kind(v) for v in value.tolist()]
            elif isinstance(value, float):
                out[f.name] = None if np.isnan(value) else value
            else:
                out[f.name] = value
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> PushScores:
        """The scores of :meth:`to_json`'s values.

        Raises:
            ValueError: if a field is missing or of the wrong kind, naming it.
        """
        missing = [f.name for f in fields(cls) if f.name not in data]
        if missing:
            raise ValueError(f"scores lack the fields {missing}")
        try:
            norm, avg = _floats(data["per_push_norm"]), _floats(data["per_push_avg"])
            unsupported = np.asarray(data["unsupported_steps"], dtype=np.int64)
            counts = {name: int(data[name]) for name in _COUNTS}
            maxima = {name: _float(data[name]) for name in _MAXIMA}
        except (TypeError, ValueError) as err:
            raise ValueError(f"scores have a field of the wrong kind: {err}") from None
        if not (norm.ndim == avg.ndim == unsupported.ndim == 1) or not (
            len(norm) == len(avg) == len(unsupported)
        ):
            raise ValueError("scores' per-push lists differ in length")
        return cls(norm, avg, unsupported, **counts, **maxima)  # type: ignore[arg-type]


def _float(value: Any) -> float:
    return float("nan") if value is None else float(value)


def _floats(values: Any) -> NDArray[np.float64]:
    return np.asarray([_float(v) for v in values], dtype=np.float64)


def score_pushes(
    test: PushDataset,
    predicted: NDArray[np.float64],
    unsupported_steps: NDArray[np.int64],
    *,
    terrain: str,
) -> PushScores:
    """The metric (:func:`~forward_models.metrics.normalised_error`) of ``predicted`` on ``test``.

    Args:
        test: the ``K`` test pushes (their true poses and finger poses).
        predicted: ``(K, T+1, 7)`` predicted object poses.
        unsupported_steps: ``(K,)`` steps each rollout kept still.
        terrain: the pushes' terrain (ground penetration).
    """
    true = test.stack("object_poses_true")
    finger = test.stack("finger_poses")
    steps = predicted.shape[0] * (predicted.shape[1] - 1)
    t0 = first_contact_steps(test.obj, true, finger)
    if not np.any((t0 >= 0) & (t0 < true.shape[1] - 1)):
        return PushScores.without_contact(unsupported_steps, steps)
    result = normalised_error(true, predicted, obj=test.obj, finger_poses=finger, terrain=terrain)
    return PushScores.of(result, unsupported_steps, steps)


def merge_scores(scores: Sequence[PushScores]) -> ErrorResult:
    """The metric over all the pushes of ``scores``, in their order.

    Equals :func:`~forward_models.metrics.normalised_error` of the pushes put together (the
    default thresholds).

    Raises:
        ValueError: if no push of any has a step after first contact.
    """
    if not scores:
        raise ValueError("no scores to merge")
    norm = np.concatenate([s.per_push_norm for s in scores])
    avg = np.concatenate([s.per_push_avg for s in scores])
    total = {name: sum(getattr(s, name) for s in scores) for name in _COUNTS}
    m = total["n_steps_counted"]
    if m == 0:
        raise ValueError(
            f"no push has a step after first finger-object contact (of {len(avg)} pushes)"
        )
    norm_values, avg_values = norm[~np.isnan(norm)], avg[~np.isnan(avg)]
    maxima = {name: float(np.nanmax([getattr(s, name) for s in scores])) for name in _MAXIMA}
    norm.setflags(write=False)
    avg.setflags(write=False)
    return ErrorResult(
        norm=float(norm_values.mean()) if len(norm_values) else float("nan"),
        norm_se=standard_error(norm_values) if len(norm_values) else float("nan"),
        avg=float(avg_values.mean()),
        avg_se=standard_error(avg_values),
        per_push_norm=norm,
        per_push_avg=avg,
        n_pushes=len(avg),
        n_pushes_without_contact=total["n_pushes_without_contact"],
        n_pushes_left_out=total["n_pushes_left_out"],
        n_steps_counted=m,
        n_steps_left_out=total["n_steps_left_out"],
        penetration_fraction=total["n_penetrating"] / m,
        max_penetration=maxima["max_penetration"],
        table_penetration_fraction=total["n_table_penetrating"] / m,
        finger_penetration_fraction=total["n_finger_penetrating"] / m,
        finger_inside_fraction=total["n_finger_inside"] / m,
        max_finger_penetration=maxima["max_finger_penetration"],
    )


def kept_still_of(scores: Sequence[PushScores]) -> float:
    """Share of all predicted steps of ``scores`` kept still."""
    steps = sum(s.n_predicted_steps for s in scores)
    return float(sum(int(s.unsupported_steps.sum()) for s in scores) / steps) if steps else 0.0
