"""The one way a one-step model is rolled out: contact gating, feedback and kept-still counts.

A fed-back rollout (paper Section 5.2) predicts each step from the previous prediction,
batched over ``n`` rollouts. The object does not move before the finger first touches it
(paper Section 8.3): each rollout waits for its first finger-object contact, and from then
on every step is predicted. Models with ``separate_finger`` move the object out of the
finger tip sphere after each predicted step (:func:`forward_models.consistency.separate_finger`).

:class:`RolloutStepper` holds that semantics, one step at a time, so that
``predict_rollout`` (:func:`roll_out`) and :class:`~forward_models.ModelEnv` step a model
the same way. A model's one-step function returns a :class:`StepResult`: the next poses and
the rows it could not predict (kept still); the stepper counts those per rollout, so
predicting leaves the model unchanged. :class:`KeptStillWarning` is how the caller hears
of such steps; :func:`batch_rollout_inputs` checks and batches ``predict_rollout``'s inputs.

Shapes: poses ``(n, 7)`` ``[x, y, z, qx, qy, qz, qw]`` (metres, scalar-last quaternions),
finger trajectories ``(n, T+1, 7)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.consistency import separate_finger
from push_envs.contact import CONTACT_DISTANCE, touching
from push_envs.objects import ObjectSpec
from push_envs.poses import validate_poses
from push_envs.scene import FINGER_TIP_RADIUS

__all__ = [
    "KeptStillWarning",
    "RolloutResult",
    "RolloutStepper",
    "StepFunction",
    "StepResult",
    "as_rollout_result",
    "as_step_result",
    "batch_rollout_inputs",
    "first_contact_mask",
    "kept_still_message",
    "roll_out",
]


class KeptStillWarning(RuntimeWarning):
    """A prediction kept the object still at steps the model could not predict.

    Raised by ``predict_rollout`` and ``predict_step`` (and :class:`ModelEnv` steps) at the
    caller's line, with the count of that call; the usual ``warnings`` filters apply (by
    default a given text is shown once per calling line). ``predict_rollout(...,
    return_info=True)`` counts the steps per rollout. Silence it with
    ``warnings.simplefilter("ignore", forward_models.KeptStillWarning)``.
    """


def kept_still_message(name: str, reason: str, what: str, n: int) -> str:
    """The text of a :class:`KeptStillWarning`: ``n`` steps of a ``what`` were kept still."""
    return (
        f"{name}: {n} predicted step(s) of this {what} {reason}; the object was kept still "
        "there (predict_rollout(..., return_info=True) counts them per rollout)"
    )


class StepResult(NamedTuple):
    """What one batched model step returns.

    Attributes:
        poses: ``(n, 7)`` next object poses.
        still: ``(n,)`` bool, the rows the model could not predict and kept still.
    """

    poses: NDArray[np.float64]
    still: NDArray[np.bool_]


class RolloutResult(NamedTuple):
    """What a batched rollout returns.

    Attributes:
        poses: ``(n, T+1, 7)`` object poses (``(B, k, T+1, 7)`` with ``k`` samples).
        unsupported_steps: ``(n,)`` int, the steps of each rollout kept still (``(B, k)``).
    """

    poses: NDArray[np.float64]
    unsupported_steps: NDArray[np.int64]


def as_step_result(out: StepResult | NDArray[np.float64], n: int) -> StepResult:
    """A one-step function's output as a :class:`StepResult`.

    A plain ``(n, 7)`` array (a predictor that never keeps the object still) means no row
    was kept still.
    """
    if isinstance(out, StepResult):
        return out
    return StepResult(np.asarray(out, dtype=np.float64), np.zeros(n, dtype=bool))


def as_rollout_result(
    out: RolloutResult | tuple[NDArray[np.float64], NDArray[np.int64]] | NDArray[np.float64],
    n: int,
) -> RolloutResult:
    """A ``_rollout``'s output as a :class:`RolloutResult` (``n``: rollouts, samples included).

    A plain pose array (a rollout that always predicts, the physics engine's) means no
    step was kept still.
    """
    if isinstance(out, tuple):
        poses, unsupported = out
        return RolloutResult(np.asarray(poses), np.asarray(unsupported, dtype=np.int64))
    return RolloutResult(np.asarray(out, dtype=np.float64), np.zeros(n, dtype=np.int64))


class StepFunction(Protocol):
    """A model's one step ``B_t -> B_t+1`` for ``n`` states (``sample``: draw, else arg-max)."""

    def __call__(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> StepResult | NDArray[np.float64]:
        """Next poses ``(n, 7)`` and the rows kept still (a plain array: none were)."""
        ...


def batch_rollout_inputs(
    object_pose0: ArrayLike, finger_poses: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """``predict_rollout``'s inputs checked and batched.

    Args:
        object_pose0: ``(7,)`` or ``(B, 7)`` start poses.
        finger_poses: ``(T+1, 7)`` or ``(B, T+1, 7)`` finger trajectories, ``T >= 1``.

    Returns:
        Start poses ``(B, 7)`` and trajectories ``(B, T+1, 7)`` (a single one of either
        repeated to the other's batch), and whether the input was batched.

    Raises:
        ValueError: naming the argument, for non-finite poses, wrong shapes or batches
            of different sizes.
    """
    pose0 = validate_poses(object_pose0, "object_pose0")
    finger = validate_poses(finger_poses, "finger_poses")
    if finger.ndim not in (2, 3) or finger.shape[-2] < 2:
        raise ValueError(
            f"finger_poses has shape {finger.shape}, expected (T+1, 7) or (B, T+1, 7) with T >= 1"
        )
    if pose0.ndim not in (1, 2):
        raise ValueError(f"object_pose0 has shape {pose0.shape}, expected (7,) or (B, 7)")
    batched = pose0.ndim == 2 or finger.ndim == 3
    b0 = pose0.reshape(-1, 7)
    f0 = finger.reshape(-1, *finger.shape[-2:])
    if len(b0) != len(f0):
        if len(b0) == 1:
            b0 = np.repeat(b0, len(f0), axis=0)
        elif len(f0) == 1:
            f0 = np.repeat(f0, len(b0), axis=0)
        else:
            raise ValueError(
                f"object_pose0 holds {len(b0)} poses but finger_poses {len(f0)} trajectories"
            )
    return b0, f0, batched


def first_contact_mask(
    obj: ObjectSpec,
    object_poses: NDArray[np.float64],
    finger_poses: NDArray[np.float64],
    *,
    tip_radius: float = FINGER_TIP_RADIUS,
    contact_distance: float = CONTACT_DISTANCE,
) -> NDArray[np.bool_]:
    """Whether the finger sphere touches the object, for poses ``(..., 7)`` (``touching``)."""
    return touching(
        obj, object_poses, finger_poses, contact_distance=contact_distance, tip_radius=tip_radius
    )


@dataclass
class RolloutStepper:
    """Advances ``n`` rollouts of one model one step at a time, as ``predict_rollout`` does.

    The stepper is the rollouts' state (which have touched the object, how many steps
    each kept still); the model it steps is only read.

    Attributes:
        step: the model's one-step function.
        obj: the object predicted for.
        rng: the generator of the whole rollout (consumed step after step).
        sample: draw each step from the density instead of the arg-max.
        separate: move the object out of the finger after each predicted step.
        label: the name of the model stepped (its warnings begin with it).
        reason: why that model keeps the object still at a step (its warnings say it).
        touched: ``(n,)`` whether each rollout's finger has touched the object yet.
        unsupported_steps: ``(n,)`` steps of each rollout kept still so far.
    """

    step: StepFunction
    obj: ObjectSpec
    rng: np.random.Generator
    n: int = 1
    sample: bool = False
    separate: bool = False
    label: str = ""
    reason: str = "could not be predicted"
    touched: NDArray[np.bool_] = field(init=False)
    unsupported_steps: NDArray[np.int64] = field(init=False)

    def __post_init__(self) -> None:
        self.touched = np.zeros(self.n, dtype=bool)
        self.unsupported_steps = np.zeros(self.n, dtype=np.int64)

    def advance(
        self,
        current: NDArray[np.float64],
        finger: NDArray[np.float64],
        finger_next: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """The next object poses ``(n, 7)`` after the fingers move ``finger -> finger_next``.

        Args:
            current: ``(n, 7)`` object poses ``B_t`` (the previous step's output).
            finger: ``(n, 7)`` finger poses ``A_t``.
            finger_next: ``(n, 7)`` finger poses ``A_t+1``.
        """
        touched = self.touched
        waiting = ~touched
        if waiting.any():
            touched[waiting] = first_contact_mask(self.obj, current[waiting], finger[waiting])
        nxt = current.copy()
        if touched.any():
            result = as_step_result(
                self.step(
                    current[touched],
                    finger[touched],
                    finger_next[touched],
                    self.obj,
                    self.rng,
                    self.sample,
                ),
                int(touched.sum()),
            )
            nxt[touched] = result.poses
            self.unsupported_steps[touched] += np.asarray(result.still, dtype=bool)
            if self.separate:
                nxt[touched] = separate_finger(self.obj, nxt[touched], finger_next[touched])
        return nxt


def roll_out(
    stepper: RolloutStepper, pose0: NDArray[np.float64], finger: NDArray[np.float64]
) -> RolloutResult:
    """Feed the stepper's one-step predictions back over whole finger trajectories.

    Args:
        stepper: a fresh stepper of ``n`` rollouts.
        pose0: ``(n, 7)`` start poses.
        finger: ``(n, T+1, 7)`` finger trajectories including the start.

    Returns:
        ``(n, T+1, 7)`` poses (first row ``pose0``) and the kept-still steps ``(n,)``.
    """
    steps = finger.shape[1]
    poses = np.empty((len(pose0), steps, 7))
    poses[:, 0] = pose0
    for t in range(steps - 1):
        poses[:, t + 1] = stepper.advance(poses[:, t], finger[:, t], finger[:, t + 1])
    return RolloutResult(poses, stepper.unsupported_steps.copy())
