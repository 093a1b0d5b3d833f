"""Model selection on hold-out pushes: one hyperparameter, a few candidates, rollout error.

The paper chose its bandwidths and LWPR parameters by a grid search on a hold-out set the
size of the test set (Section 9.2). :func:`select_hyperparameter` is that loop for any
predictor; :func:`holdout_error` is its criterion: the normalised error E_av^norm
(:func:`forward_models.metrics.normalised_error`) of the model's rollouts of the hold-out
pushes, from each push's first observed pose and its finger trajectory, against the
*observed* object poses (all a real experiment has; the physics engine is tuned against
the same) on the hold-out pushes' own terrain. Steps a candidate keeps still on hold-out
pushes count in its error; they raise no :class:`~forward_models.KeptStillWarning`, as
these rollouts are not the user's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel, clone
from forward_models.metrics import first_contact_steps, normalised_error
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec

__all__ = [
    "Selection",
    "holdout_error",
    "select_hyperparameter",
    "select_within",
    "split_holdout",
]


class Selection(NamedTuple):
    """Result of :func:`select_hyperparameter`.

    Attributes:
        best: the candidate with the lowest hold-out error (ties: the first given).
        scores: ``{candidate: E_av^norm}`` on the hold-out pushes (NaN: nothing scored).
        model: the model fitted on the training pushes with ``best``.
    """

    best: Any
    scores: dict[Any, float]
    model: BaseForwardModel


def holdout_error(
    model: BaseForwardModel, holdout: PushDataset, *, random_state: int | None = 0
) -> float:
    """E_av^norm of a fitted ``model``'s rollouts of ``holdout`` against its observed poses.

    Args:
        model: a fitted predictor.
        holdout: pushes on one terrain, not used to fit ``model``; of several objects,
            each object's pushes are rolled out for that object (pushes of different
            lengths in groups of one length) and the score is the mean over all pushes
            (as the metric averages over pushes).
        random_state: seed of the rollouts (density models).

    Returns:
        The normalised error (NaN if no hold-out push moves the object measurably).

    Raises:
        ValueError: ``holdout`` is empty, mixes terrains, or no push of it touches the
            object (the metric is undefined).
    """
    if len(holdout) == 0:
        raise ValueError("the hold-out dataset is empty")
    terrains = {c.terrain for c in holdout.contexts}
    if len(terrains) > 1:
        raise ValueError(f"the hold-out pushes mix terrains {sorted(terrains)}")
    terrain = terrains.pop()
    per_push = []
    groups: dict[tuple[int, int], list[int]] = {}  # rolled out together: one object, one length
    for i, ep in enumerate(holdout):
        groups.setdefault((id(ep.obj), ep.n_steps), []).append(i)
    for index in groups.values():
        group = holdout.subset(index)
        obj = group[0].obj
        pose0 = np.stack([ep.object_poses[0] for ep in group])
        finger = group.stack("finger_poses")
        # scored, not warned: steps kept still at a hold-out push are the model's error
        # there, and this is no call of the user's (fit's selection, say)
        observed = group.stack("object_poses")
        if not _touched(obj, observed, finger).any():
            continue  # e.g. a planner's episode that never reached the object: no score
        predicted = model._predict(pose0, finger, obj=obj, random_state=random_state).poses
        result = normalised_error(
            observed, predicted, obj=obj, finger_poses=finger, terrain=terrain
        )
        per_push.append(result.per_push_norm)
    if not per_push:
        raise ValueError(
            f"no hold-out push has a step after first finger-object contact (of {len(holdout)} "
            "pushes): the hold-out error is undefined"
        )
    values = np.concatenate(per_push)
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else float("nan")


def _touched(
    obj: ObjectSpec, observed: NDArray[np.float64], finger: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """``(K,)`` whether each push has a step after first contact (what the metric scores)."""
    t0 = np.atleast_1d(first_contact_steps(obj, observed, finger))
    return (t0 >= 0) & (t0 < observed.shape[1] - 1)


def select_hyperparameter(
    model: BaseForwardModel,
    param: str,
    candidates: Sequence[Any],
    dataset: PushDataset,
    holdout: PushDataset,
    *,
    random_state: int | None = 0,
) -> Selection:
    """Fit ``model`` with each candidate value of ``param`` and keep the best on ``holdout``.

    Args:
        model: the predictor whose other hyperparameters are kept (it is cloned, not
            changed).
        param: the hyperparameter to choose (one of ``model.get_params()``).
        candidates: values to try, in order (ties go to the first).
        dataset: training pushes.
        holdout: hold-out pushes (never the test pushes), scored by :func:`holdout_error`.
        random_state: seed of the hold-out rollouts.

    Returns:
        A :class:`Selection`.

    Raises:
        ValueError: ``param`` is not a hyperparameter of ``model``, ``candidates`` is
            empty, or no candidate gives a finite hold-out error.
    """
    if param not in model.get_params():
        raise ValueError(
            f"{model.name} has no hyperparameter {param!r}; valid: {sorted(model.get_params())}"
        )
    values = list(candidates)
    if not values:
        raise ValueError(f"no candidate values of {param} to select from")
    if len(holdout) == 0:
        raise ValueError("the hold-out dataset is empty")
    scores: dict[Any, float] = {}
    fitted: dict[Any, BaseForwardModel] = {}
    for value in values:
        candidate = clone(model).set_params(**{param: value}).fit(dataset)
        scores[value] = holdout_error(candidate, holdout, random_state=random_state)
        fitted[value] = candidate
    finite = [v for v in values if np.isfinite(scores[v])]
    if not finite:
        raise ValueError(f"no candidate {param} gave a finite hold-out error: {scores}")
    best = min(finite, key=lambda v: scores[v])  # min keeps the first of equal scores
    return Selection(best, scores, fitted[best])


def split_holdout(
    dataset: PushDataset, fraction: float, random_state: int | None = 0
) -> tuple[PushDataset, PushDataset]:
    """A seeded random split of ``dataset`` into training and hold-out pushes.

    Args:
        dataset: the pushes.
        fraction: share held out, in (0, 1).
        random_state: seed of the split.

    Returns:
        ``(train, holdout)``, with ``round(fraction * len(dataset))`` pushes held out.

    Raises:
        ValueError: the split would leave either side empty.
    """
    n_hold = round(fraction * len(dataset))
    if n_hold < 1 or n_hold >= len(dataset):
        raise ValueError(
            f"selection needs pushes to hold out: {len(dataset)} pushes with "
            f"select_fraction={fraction} leave {n_hold}"
        )
    order = np.random.default_rng(random_state).permutation(len(dataset))
    return dataset.subset(order[n_hold:]), dataset.subset(order[:n_hold])


def select_within(
    model: BaseForwardModel,
    param: str,
    candidates: Sequence[Any],
    dataset: PushDataset,
    *,
    fraction: float,
    random_state: int | None = 0,
) -> Any:
    """The best candidate of ``param`` on a hold-out split of ``dataset`` itself.

    What ``fit`` does for a hyperparameter set to ``"select"``: a seeded ``fraction`` of
    the training pushes is held out (:func:`split_holdout`), each candidate is fitted on
    the rest and scored on it (:func:`select_hyperparameter`); the caller then fits on
    all the pushes with the value returned.
    """
    train, hold = split_holdout(dataset, fraction, random_state)
    return select_hyperparameter(model, param, candidates, train, hold).best
