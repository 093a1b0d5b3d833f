"""One job of the runner: fit one predictor on one fold's training pushes, roll it out.

:func:`fit_and_predict` is what every executor (:mod:`evaluation.executors`) runs: a
module-level function of small, picklable arguments. A :class:`JobSpec` says what to fit
(the registered predictor and its resolved hyperparameters); the pushes
come as a :class:`PushDataset`, a Ray object reference to one (resolved by Ray), or a
:class:`DataSlice` (dataset files and indices, read once per process), which the local
process pool sends instead of pickling the same pushes into every job.

The result, :class:`JobOutput`, holds the job's scores (:class:`evaluation.scores.PushScores`:
the metric's per-push errors and counts, and the steps kept still), the rollouts of the
pushes the runner pictures, and what explains them (warnings, the tuned engine's
parameters); the runner stores it and merges a cell's jobs into its row.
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

import evaluation.oracle  # noqa: F401  (registers the "oracle" predictor)
from evaluation import progress
from evaluation.data import terrain_of
from evaluation.scores import PushScores, score_pushes
from forward_models.base import BaseForwardModel
from push_envs.data import PushDataset
from push_envs.memory import PeakMemory

__all__ = [
    "DataSlice",
    "JobOutput",
    "JobSpec",
    "build",
    "fit_and_predict",
    "relabel",
    "resolve",
    "selects_hyperparameters",
]


@dataclass(frozen=True)
class JobSpec:
    """What one job fits.

    Attributes:
        label: the predictor's label in the table.
        registered: the :func:`forward_models.make` name.
        params: its hyperparameters (``workers`` included; JSON-ready values).
    """

    label: str
    registered: str
    params: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DataSlice:
    """Pushes ``indices`` of the pushes ``spans[i] = (start, stop)`` of each file ``paths[i]``, joined."""

    paths: tuple[str, ...]
    spans: tuple[tuple[int, int], ...]
    indices: tuple[int, ...]


@dataclass(frozen=True)
class JobOutput:
    """What a job returns.

    Attributes:
        scores: the metric's figures of the ``K`` test pushes and their kept-still steps.
        pictured: ``(P, T+1, 7)`` predicted object poses of the test pushes at the
            positions ``keep`` of :func:`fit_and_predict` (``P = len(keep)``).
        seconds: wall-clock time of fitting and predicting, seconds.
        warnings: the distinct warning texts raised meanwhile, relabelled to ``label``.
        tuned_parameters: a tuned engine's grid-searched parameters (the fitted model's
            ``tuned_params_``), else ``None``.
        n_train: training pushes the predictor was fitted on.
        selected: the hyperparameters it chose on held-out pushes, as the parameters
            that fix them (the fitted model's ``selected_params_``; empty if none).
        peak_mb: the job's peak resident memory in its process (MB;
            :class:`push_envs.memory.PeakMemory`; NaN: not measured).
        finished: the UTC day it finished (``YYYY-MM-DD``; set by the runner).
    """

    scores: PushScores
    pictured: NDArray[np.float64]
    seconds: float
    warnings: tuple[str, ...]
    tuned_parameters: Mapping[str, Any] | None
    n_train: int
    selected: Mapping[str, Any] = field(default_factory=dict)
    peak_mb: float = float("nan")
    finished: str = ""


@functools.lru_cache(maxsize=8)
def _read(path: str) -> PushDataset:
    return PushDataset.load(path)


def resolve(source: PushDataset | DataSlice) -> PushDataset:
    """The pushes of ``source`` (a :class:`DataSlice` is read once per process)."""
    if isinstance(source, PushDataset):
        return source
    pooled = PushDataset.concatenate(
        _read(p)[start:stop] for p, (start, stop) in zip(source.paths, source.spans, strict=True)
    )
    return pooled.subset(list(source.indices))


def fit_and_predict(
    spec: JobSpec,
    train: PushDataset | DataSlice,
    test: PushDataset | DataSlice,
    keep: tuple[int, ...] = (),
) -> JobOutput:
    """Fit ``spec``'s predictor on ``train``, roll it out over ``test`` and score it.

    Each test push is predicted from its first observed pose and its known finger
    trajectory, with no observation after (the paper's protocol), and scored against its
    true poses (:func:`evaluation.scores.score_pushes`). The rollouts of the pushes at
    positions ``keep`` of ``test`` are returned, the others only as scores.
    """
    test_set = resolve(test)
    train_set = resolve(train)
    pose0 = np.stack([e.object_poses[0] for e in test_set])
    finger = test_set.stack("finger_poses")
    t0 = time.perf_counter()
    with PeakMemory() as memory, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        model, name = build(spec, len(train_set.objects))
        progress.phase("fitting")
        model.fit(train_set)
        progress.phase("predicting")
        predicted, info = model.predict_rollout(
            pose0, finger, obj=test_set.obj, random_state=0, return_info=True
        )
    seconds = time.perf_counter() - t0  # fit and rollouts; the metric is not the model's
    predicted = np.asarray(predicted, dtype=np.float64)
    scores = score_pushes(
        test_set,
        predicted,
        np.asarray(info.unsupported_steps, dtype=np.int64),
        terrain=terrain_of(test_set),
    )
    names = (spec.registered, name)
    texts = tuple(sorted({relabel(str(w.message), spec.label, names) for w in caught}))
    return JobOutput(
        scores=scores,
        pictured=predicted[list(keep)],
        seconds=seconds,
        warnings=texts,
        tuned_parameters=model.tuned_params_,
        n_train=len(train_set),
        selected=dict(model.selected_params_),
        peak_mb=memory.peak_mb,
    )


def build(spec: JobSpec, n_objects: int = 1) -> tuple[BaseForwardModel, str]:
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


def selects_hyperparameters(registered: str, params: Mapping[str, Any]) -> bool:
    """Whether ``registered`` with ``params`` chooses anything on held-out pushes."""
    import forward_models

    return bool(forward_models.make(registered, **params).selects_hyperparameters)


def relabel(message: str, label: str, names: Sequence[str]) -> str:
    """``message`` with a leading ``"<name>:"`` of one of ``names`` made ``"<label>:"``.

    A predictor's warnings begin with its paper name; the row of a variant (e.g.
    ``KDEF-GAq-mean``) must not read as the plain predictor's.
    """
    for name in names:
        if name and message.startswith(f"{name}:"):
            return label + message[len(name) :]
    return message
