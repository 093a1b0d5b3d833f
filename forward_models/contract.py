"""The predictor contract: what planners and the evaluation may rely on of a model.

- :class:`ForwardModel`: ``fit`` and ``predict_rollout`` (the protocol consumers type
  against); :class:`FittedForwardModel` adds what a fitted model tells about itself (its
  objects, terrain, whether it is a density);
- :func:`resolve_object`: the object a call predicts for (``obj=None``, a name, an
  :class:`~push_envs.objects.ObjectSpec`), as every predictor resolves it;
- :class:`RolloutInfo`: what ``predict_rollout(..., return_info=True)`` reports beside the
  poses; :class:`NotFittedError`: the error of a model used before ``fit``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol, overload, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec
from push_envs.objects import get as get_object
from push_envs.terrain import Terrain

__all__ = [
    "FittedForwardModel",
    "ForwardModel",
    "NotFittedError",
    "RolloutInfo",
    "resolve_object",
]


@runtime_checkable
class ForwardModel(Protocol):
    """What model-based planners and the evaluation call.

    ``fit(dataset)`` learns from a :class:`~push_envs.data.PushDataset` and returns the
    model; ``predict_rollout(object_pose0, finger_poses)`` maps ``(7,)`` or ``(B, 7)``
    start poses and ``(T+1, 7)`` or ``(B, T+1, 7)`` finger trajectories to ``(..., T+1, 7)``
    object poses (see :meth:`BaseForwardModel.predict_rollout`).
    """

    def fit(self, dataset: PushDataset) -> ForwardModel:
        """Learn from the pushes of ``dataset``; returns the fitted model."""
        ...

    @overload
    def predict_rollout(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = ...,
        n_samples: int | None = ...,
        random_state: int | np.random.Generator | None = ...,
        return_info: Literal[False] = ...,
    ) -> NDArray[np.float64]: ...

    @overload
    def predict_rollout(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = ...,
        n_samples: int | None = ...,
        random_state: int | np.random.Generator | None = ...,
        return_info: Literal[True],
    ) -> tuple[NDArray[np.float64], RolloutInfo]: ...

    def predict_rollout(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = None,
        n_samples: int | None = None,
        random_state: int | np.random.Generator | None = None,
        return_info: bool = False,
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], RolloutInfo]:
        """Object poses ``(..., T+1, 7)`` following ``object_pose0`` under ``finger_poses``.

        With ``return_info``: the pair ``(poses, RolloutInfo)``.
        """
        ...


@runtime_checkable
class FittedForwardModel(ForwardModel, Protocol):
    """A :class:`ForwardModel` after ``fit``: what a consumer of its predictions reads.

    Attributes:
        objects_: the objects it was fitted on (``predict_rollout``'s ``obj=None``).
        terrain_: the ground it was fitted on.
        is_density: whether ``predict_rollout(n_samples=k)`` draws stochastic rollouts.
        is_fitted: whether ``fit`` has completed (an unfitted model has no ``objects_``).
    """

    @property
    def objects_(self) -> tuple[ObjectSpec, ...]:
        """The objects it was fitted on."""
        ...

    @property
    def terrain_(self) -> Terrain:
        """The ground it was fitted on."""
        ...

    @property
    def is_density(self) -> bool:
        """Whether it draws ``n_samples`` stochastic rollouts."""
        ...

    @property
    def is_fitted(self) -> bool:
        """Whether ``fit`` has completed."""
        ...


def resolve_object(
    obj: ObjectSpec | str | None, fitted_objects: Sequence[ObjectSpec], name: str
) -> ObjectSpec:
    """``obj`` as an :class:`ObjectSpec`, for a model fitted on ``fitted_objects``.

    Args:
        obj: ``None`` for the one fitted object; a name for a fitted object of that name,
            or else the library object (:func:`push_envs.objects.get`); an
            :class:`ObjectSpec` is returned as it is.
        fitted_objects: the objects the model was fitted on (its ``objects_``).
        name: the model's name, for the error messages.

    Raises:
        ValueError: ``obj=None`` with no or several fitted objects, or ``obj`` of another
            type.
    """
    if obj is None:
        if len(fitted_objects) != 1:
            raise ValueError(
                f"{name} was fitted on {[o.name for o in fitted_objects]}: pass obj= to choose"
            )
        return fitted_objects[0]
    if isinstance(obj, str):
        fitted = [o for o in fitted_objects if o.name == obj]
        return fitted[0] if fitted else get_object(obj)
    if not isinstance(obj, ObjectSpec):
        raise ValueError(f"obj must be an ObjectSpec or an object name, got {type(obj).__name__}")
    return obj


class NotFittedError(ValueError, AttributeError):
    """The predictor was used before ``fit``."""


@dataclass(frozen=True)
class RolloutInfo:
    """What ``predict_rollout(..., return_info=True)`` reports beside the poses.

    Attributes:
        unsupported_steps: int array with the rollouts' leading shape (``()``, ``(B,)`` or
            ``(B, k)`` with ``n_samples=k``): the predicted steps of each rollout at which
            the model had no support (no training data near the query, an untrusted
            confidence bound) and kept the object still. A planner can penalise those
            candidates; 0 for models that always predict (the physics engine).
    """

    unsupported_steps: NDArray[np.int64]
