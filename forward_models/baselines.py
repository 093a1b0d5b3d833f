"""Baselines: the object never moves."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.registry import register
from forward_models.rollout import RolloutResult, StepResult
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec

__all__ = ["Stationary"]


@register("Stationary")
class Stationary(BaseForwardModel):
    """Predicts that the object stays where it is: the reference of the normalised error.

    Scored against the poses it starts from, its normalised error is exactly 1 on any push
    that moves the object (``E_t = R_t``); against true poses when it starts from a noisy
    observation (the realistic profile) it is slightly above 1 (docs/design-notes.md,
    "Stationary against true poses").
    """

    accepts_several_objects = True
    learns_from_pushes = False
    _rollout_is_fed_back = True  # _rollout is the loop of _step, without the steps

    def __init__(self) -> None:
        pass

    def _fit(self, dataset: PushDataset) -> None:
        pass

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> StepResult:
        return StepResult(object_pose.copy(), np.zeros(len(object_pose), dtype=bool))

    def _rollout(
        self,
        pose0: NDArray[np.float64],
        finger: NDArray[np.float64],
        obj: ObjectSpec,
        n_samples: int | None,
        rng: np.random.Generator,
    ) -> RolloutResult:
        # the fed-back rollout of _step, without the steps
        poses = np.repeat(pose0[:, None], finger.shape[1], axis=1)
        return RolloutResult(poses, np.zeros(len(pose0), dtype=np.int64))
