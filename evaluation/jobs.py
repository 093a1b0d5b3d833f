"""One job of the runner: fit one predictor on one fold's training pushes, roll it out.

:func:`fit_and_predict` is what every executor (:mod:`evaluation.executors`) runs: a
module-level function of small, picklable arguments. A :class:`JobSpec` says what to fit
(the registered predictor and its resolved hyperparameters, or the oracle); the pushes
come as a :class:`PushDataset`, a Ray object reference to one (resolved by Ray), or a
:class:`DataSlice` (dataset files and indices, read once per process), which the local
process pool sends instead of pickling the same pushes into every job.

The result, :class:`JobOutput`, holds the rollouts and what explains them (kept-still
steps, warnings, the tuned engine's parameters); the runner scores and stores it.
"""

from __future__ import annotations

import functools
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from evaluation import progress
from push_envs.data import PushDataset

__all__ = [
    "SELECTED",
    "DataSlice",
    "JobOutput",
    "JobSpec",
    "fit_and_predict",
    "resolve",
    "selectable",
    "selected_params",
]

SELECTED = {"bandwidth_scale": "bandwidth_scale_", "init_D": "init_D_"}
"""Hyperparameters a predictor chooses on held-out pushes when given ``"select"``, and
the fitted attribute that holds the choice."""
_ENGINE_GRIDS = {
    "restitution_grid": "restitution_",
    "friction_grid": "friction_",
    "finger_friction_grid": "finger_friction_",
}


@dataclass(frozen=True)
class JobSpec:
    """What one job fits.

    Attributes:
        label: the predictor's label in the table, or ``"oracle"``.
        registered: the :func:`forward_models.make` name (``""`` for the oracle).
        params: its hyperparameters (``workers`` included; JSON-ready values).
    """

    label: str
    registered: str = ""
    params: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DataSlice:
    """Pushes ``indices`` of the first ``counts[i]`` pushes of each file ``paths[i]``, joined."""

    paths: tuple[str, ...]
    counts: tuple[int, ...]
    indices: tuple[int, ...]


@dataclass(frozen=True)
class JobOutput:
    """What a job returns.

    Attributes:
        predicted: ``(K, T+1, 7)`` predicted object poses of the ``K`` test pushes.
        unsupported_steps: ``(K,)`` steps each rollout kept still for want of support
            (zeros for the oracle).
        seconds: wall-clock time of fitting and predicting (or simulating), seconds.
        warnings: the distinct warning texts raised meanwhile, relabelled to ``label``.
        tuned_parameters: a tuned engine's grid-searched parameters, else ``None``.
        n_train: training pushes the predictor was fitted on (``-1``: the oracle).
        selected: the hyperparameters it chose on held-out pushes, as the parameters
            that fix them (:func:`selected_params`; empty if it chose none).
    """

    predicted: NDArray[np.float64]
    unsupported_steps: NDArray[np.int64]
    seconds: float
    warnings: tuple[str, ...]
    tuned_parameters: Mapping[str, Any] | None
    n_train: int
    selected: Mapping[str, Any] = field(default_factory=dict)


@functools.lru_cache(maxsize=8)
def _read(path: str) -> PushDataset:
    return PushDataset.load(path)


def resolve(source: PushDataset | DataSlice) -> PushDataset:
    """The pushes of ``source`` (a :class:`DataSlice` is read once per process)."""
    if isinstance(source, PushDataset):
        return source
    pooled = PushDataset.concatenate(
        _read(p)[:n] for p, n in zip(source.paths, source.counts, strict=True)
    )
    return pooled.subset(list(source.indices))


def fit_and_predict(
    spec: JobSpec, train: PushDataset | DataSlice, test: PushDataset | DataSlice
) -> JobOutput:
    """Fit ``spec``'s predictor on ``train`` and roll it out over ``test``.

    Each test push is predicted from its first observed pose and its known finger
    trajectory, with no observation after (the paper's protocol); the oracle simulates
    it in the world's own physics (:func:`evaluation.oracle.oracle_rollouts`).
    """
    from evaluation.oracle import oracle_rollouts

    test_set = resolve(test)
    pose0 = np.stack([e.object_poses[0] for e in test_set])
    finger = test_set.stack("finger_poses")
    t0 = time.perf_counter()
    tuned = None
    n_train = -1
    selected: dict[str, Any] = {}
    names: tuple[str, ...] = ()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        if spec.label == "oracle":
            progress.phase("simulating")
            predicted = oracle_rollouts(test_set)
            unsupported = np.zeros(len(test_set), dtype=np.int64)
        else:
            train_set = resolve(train)
            model, name = build(spec, len(train_set.objects))
            progress.phase("fitting")
            model.fit(train_set)
            progress.phase("predicting")
            predicted, info = model.predict_rollout(
                pose0, finger, obj=test_set.obj, random_state=0, return_info=True
            )
            unsupported = np.asarray(info.unsupported_steps, dtype=np.int64)
            tuned = tuned_parameters(model)
            selected = selected_params(model)
            n_train = len(train_set)
            names = (spec.registered, name)
    texts = tuple(sorted({relabel(str(w.message), spec.label, names) for w in caught}))
    return JobOutput(
        predicted=np.asarray(predicted, dtype=np.float64),
        unsupported_steps=unsupported,
        seconds=time.perf_counter() - t0,
        warnings=texts,
        tuned_parameters=tuned,
        n_train=n_train,
        selected=selected,
    )


def build(spec: JobSpec, n_objects: int = 1) -> tuple[Any, str]:
    """The predictor of ``spec`` for training data of ``n_objects`` objects, and its name.

    The name is the registered predictor's own (it begins its warnings). A predictor
    that cannot pool several objects runs in the paper's modular scheme
    (:class:`forward_models.ModularPredictor`).
    """
    import forward_models

    model = forward_models.make(spec.registered, **spec.params)
    name = str(model.name)
    if n_objects > 1 and not model.accepts_several_objects:
        modular = forward_models.ModularPredictor(
            base=spec.registered, base_params=dict(spec.params)
        )
        return modular, name
    return model, name


def selectable(registered: str, params: Mapping[str, Any]) -> bool:
    """Whether ``registered`` with ``params`` chooses anything on held-out pushes.

    That is a ``"select"`` hyperparameter, or a physics grid of more than one point.
    """
    import forward_models

    resolved = forward_models.registry.resolved_params(registered, **params)
    if any(resolved.get(name) == "select" for name in SELECTED):
        return True
    if not all(name in resolved for name in _ENGINE_GRIDS):
        return False
    grids = [resolved[name] for name in _ENGINE_GRIDS]
    return any(grid is None or len(grid) > 1 for grid in grids)  # None: Table 2's grid


def selected_params(model: Any) -> dict[str, Any]:
    """The parameters that fix what fitted ``model`` chose on held-out pushes.

    ``bandwidth_scale``/``init_D`` given as ``"select"`` become the chosen value; a tuned
    engine's grids become one-point grids of its tuned values. A modular predictor
    chooses per object: nothing to carry over (``{}``).
    """
    from forward_models import TunedPyBullet

    params = model.get_params()
    chosen: dict[str, Any] = {
        name: float(getattr(model, attr))
        for name, attr in SELECTED.items()
        if params.get(name) == "select"
    }
    if isinstance(model, TunedPyBullet):
        chosen.update(
            {name: (float(getattr(model, attr)),) for name, attr in _ENGINE_GRIDS.items()}
        )
    return chosen


def tuned_parameters(model: Any) -> dict[str, Any] | None:
    """The grid-searched parameters of a tuned engine (per object if modular), else None."""
    from forward_models import ModularPredictor, TunedPyBullet

    if isinstance(model, ModularPredictor):
        parts = {key[0]: tuned_parameters(m) for key, m in model.predictors_.items()}
        return parts if all(p is not None for p in parts.values()) else None
    if isinstance(model, TunedPyBullet):
        return {
            "restitution": model.restitution_,
            "friction": model.friction_,
            "finger_friction": model.finger_friction_,
        }
    return None


def relabel(message: str, label: str, names: Sequence[str]) -> str:
    """``message`` with a leading ``"<name>:"`` of one of ``names`` made ``"<label>:"``.

    A predictor's warnings begin with its paper name; the row of a variant (e.g.
    ``KDEF-GAq-mean``) must not read as the plain predictor's.
    """
    for name in names:
        if name and message.startswith(f"{name}:"):
            return label + message[len(name) :]
    return message
