"""A fitted model as the batched ``dynamics(state, action) -> next_state`` of other planners.

Planners written elsewhere (mbrl-lib's optimisers, a user's random shooting, an MPC
library) take a stateless batched transition function. :class:`GatedDynamics` gives one
whose predictions are exactly those of ``predict_rollout`` and of this package's own
planners: the state carries, beside the object and finger poses, whether the finger has
touched the object yet, so the contact gating of the rollouts (the object stays put until
the first contact, :class:`forward_models.rollout.RolloutStepper`) holds across calls::

    dynamics = GatedDynamics(model, random_state=0)
    state = dynamics.initial_state(object_pose, finger_pose)     # (B, 15)
    for action in plan:                                          # (B, 3) m per step
        state = dynamics(state, action)
    object_poses = state[:, :7]

``model.predict_step`` is the learned one-step model itself, without that gating: it
predicts a motion wherever it is asked, the finger away from the object included.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.rollout import RolloutStepper
from push_envs.poses import validate_poses

if TYPE_CHECKING:
    from forward_models.contract import FittedForwardModel
    from push_envs.objects import ObjectSpec

__all__ = ["STATE_DIM", "GatedDynamics"]

STATE_DIM = 15
"""``[object pose (7), finger pose (7), touched (1: 0.0 or 1.0)]``, poses as the design's."""


class GatedDynamics:
    """Batched, stateless transitions of a fitted fed-back model, gated as its rollouts are.

    Args:
        model: a fitted model whose rollouts feed back single steps (``model.stepper``
            returns one: the learned models and the baselines; not the physics engine,
            whose simulation carries velocities between steps).
        obj: the object predicted for (``None``: the model's one fitted object).
        sample: draw each step from the density (density models) instead of its arg-max;
            the ensemble draws a member per call (PETS's TS-1), since its trajectory
            sampling keeps one member per rollout, which a stateless call cannot.
        random_state: seeds the one generator every call consumes in turn, as one
            ``predict_rollout(..., random_state=...)`` consumes it step after step.

    Raises:
        ValueError: a model without a fed-back stepper, or an unfitted one.
    """

    def __init__(
        self,
        model: FittedForwardModel,
        obj: ObjectSpec | str | None = None,
        *,
        sample: bool = False,
        random_state: int | np.random.Generator | None = None,
    ) -> None:
        make: Callable[..., RolloutStepper | None] | None = getattr(model, "stepper", None)
        stepper = make(obj, n=1, sample=sample) if callable(make) else None
        if not isinstance(stepper, RolloutStepper):
            name = getattr(model, "name", type(model).__name__)
            raise ValueError(
                f"{name} has no fed-back one-step model (its rollouts carry state between "
                "steps, as the physics engine's velocities): call its predict_rollout instead"
            )
        self.model, self.obj, self.sample = model, stepper.obj, bool(sample)
        self.rng = np.random.default_rng(random_state)
        self._stepper: Callable[..., RolloutStepper] = make  # type: ignore[assignment]  # (checked)

    def initial_state(self, object_pose: ArrayLike, finger_pose: ArrayLike) -> NDArray[np.float64]:
        """States ``(B, 15)`` (or ``(15,)``) of object and finger poses ``(B, 7)``, not touched."""
        b = validate_poses(object_pose, "object_pose")
        a = validate_poses(finger_pose, "finger_pose")
        shape = np.broadcast_shapes(b.shape, a.shape)
        touched = np.zeros((*shape[:-1], 1))
        return np.concatenate([np.broadcast_to(b, shape), np.broadcast_to(a, shape), touched], -1)

    def __call__(self, state: ArrayLike, action: ArrayLike) -> NDArray[np.float64]:
        """The next states ``(B, 15)`` after the fingers move by ``action`` ``(B, 3)`` (m).

        A single state ``(15,)`` with an action ``(3,)`` gives one ``(15,)``.
        """
        s = np.asarray(state, dtype=np.float64)
        u = np.asarray(action, dtype=np.float64)
        if s.shape[-1:] != (STATE_DIM,) or s.ndim > 2:
            raise ValueError(f"state has shape {s.shape}, expected ({STATE_DIM},) or (B, 15)")
        if u.shape[-1:] != (3,) or u.ndim > 2:
            raise ValueError(f"action has shape {u.shape}, expected (3,) or (B, 3)")
        if not (np.isfinite(s).all() and np.isfinite(u).all()):
            raise ValueError("state and action must be finite (a NaN or infinite value)")
        single = s.ndim == 1 and u.ndim == 1
        s2, u2 = np.atleast_2d(s), np.atleast_2d(u)
        n = np.broadcast_shapes(s2.shape[:1], u2.shape[:1])[0]
        s2, u2 = np.broadcast_to(s2, (n, STATE_DIM)), np.broadcast_to(u2, (n, 3))
        pose = validate_poses(s2[:, :7], "state[:, :7] (object pose)")
        finger = validate_poses(s2[:, 7:14], "state[:, 7:14] (finger pose)")
        finger_next = finger.copy()
        finger_next[:, :3] += u2
        stepper = self._stepper(self.obj, n=n, sample=self.sample, random_state=self.rng)
        stepper.touched[:] = s2[:, 14] > 0.5
        nxt = stepper.advance(pose, finger, finger_next)
        out = np.concatenate([nxt, finger_next, stepper.touched[:, None].astype(np.float64)], -1)
        return out[0] if single else out
