"""The engine's pushes stepped side by side, each step corrected by one batched call.

:func:`corrected_rollouts` simulates ``B`` pushes as the tuned engine rolls them out
(:func:`push_envs.simulation.simulate_rollout`: nothing before the finger comes close,
a lifted and settled start, resting steps out of the finger's reach skipped), ``n_scenes``
at a time in scenes of their own, and after every control step hands the states of all
the pushes just stepped to one ``correct`` call, which returns the poses they continue
from (the scene's object is moved there, keeping its velocity). With a ``correct`` that
returns the engine's poses unchanged the rollouts are bitwise the engine's.

:func:`teacher_forced_steps` is the same simulation of recorded pushes, each step
corrected to the *observed* next pose: the engine's one-step predictions from the
observed states, with the velocities it carries, which is what a correction is learned
from.

Shapes: poses ``(..., 7)`` ``[x, y, z, qx, qy, qz, qw]`` (metres, scalar-last).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from push_envs.objects import ObjectSpec
from push_envs.poses import normalise_quaternions
from push_envs.scene import PhysicalObject, PushScene
from push_envs.simulation import SteppedPush, approach_step, check_buildable

__all__ = ["Correction", "EngineSteps", "corrected_rollouts", "teacher_forced_steps"]


class EngineSteps(NamedTuple):
    """``m`` simulated control steps of the engine (one per row).

    Attributes:
        push: ``(m,)`` index of the push in its batch.
        step: ``(m,)`` the row ``t`` simulated (the step ``t-1 -> t``).
        before: ``(m, 7)`` the object pose the step starts from (the scene's, corrected).
        finger, finger_next: ``(m, 7)`` finger poses at ``t-1`` and ``t``.
        engine: ``(m, 7)`` the engine's pose after the step.
    """

    push: NDArray[np.int64]
    step: NDArray[np.int64]
    before: NDArray[np.float64]
    finger: NDArray[np.float64]
    finger_next: NDArray[np.float64]
    engine: NDArray[np.float64]

    def rows(self, index: slice | NDArray[np.int64]) -> EngineSteps:
        """The steps ``index`` of these."""
        return EngineSteps(
            self.push[index],
            self.step[index],
            self.before[index],
            self.finger[index],
            self.finger_next[index],
            self.engine[index],
        )


Correction = Callable[[EngineSteps], NDArray[np.float64]]
"""``correct(steps) -> (m, 7)`` the poses the stepped pushes continue from."""


def _lockstep(
    scenes: list[PushScene],
    obj: ObjectSpec,
    pose0: NDArray[np.float64],
    finger: NDArray[np.float64],
    physical: PhysicalObject,
    correct: Correction,
    *,
    skip_rest: bool,
    record: list[EngineSteps] | None = None,
) -> NDArray[np.float64]:
    """Every push of the batch, ``len(scenes)`` at a time: poses ``(B, T+1, 7)``."""
    check_buildable(obj, scenes[0])
    out = np.repeat(pose0[:, None], finger.shape[1], axis=1)
    tip = scenes[0].finger_geometry.tip_radius
    starts = [approach_step(obj, p, f, tip_radius=tip) for p, f in zip(pose0, finger, strict=True)]
    moving = [i for i, s in enumerate(starts) if s < finger.shape[1] - 1]
    for lo in range(0, len(moving), len(scenes)):
        chunk = moving[lo : lo + len(scenes)]
        pushes = {
            i: SteppedPush(scene, obj, pose0[i], finger[i], physical, start=starts[i])
            for i, scene in zip(chunk, scenes, strict=False)
        }
        while pushes:
            rows = np.array(list(pushes), dtype=np.int64)
            steps = np.array([pushes[i].t for i in rows], dtype=np.int64)
            before = np.stack([pushes[i].poses[pushes[i].t - 1] for i in rows])
            engine = np.stack([pushes[i].poses[pushes[i].step()] for i in rows])
            stepped = EngineSteps(
                rows, steps, before, finger[rows, steps - 1], finger[rows, steps], engine
            )
            corrected = np.asarray(correct(stepped), dtype=np.float64)
            if corrected.shape != engine.shape or not np.isfinite(corrected).all():
                raise ValueError(
                    f"a correction must return finite poses {engine.shape}, got "
                    f"{corrected.shape}" + ("" if np.isfinite(corrected).all() else " with NaN")
                )
            if record is not None:
                record.append(stepped)
            for i, pose, was in zip(rows, corrected, engine, strict=True):
                push = pushes[i]
                if not np.array_equal(pose, was):  # unchanged: the engine's bits stay
                    push.correct(pose)
                if skip_rest:
                    push.skip_rest()
                if push.done:
                    out[i] = normalise_quaternions(push.poses)
                    out[i, : starts[i] + 1] = pose0[i]
                    del pushes[i]
    return out


def corrected_rollouts(
    scenes: list[PushScene],
    obj: ObjectSpec,
    pose0: NDArray[np.float64],
    finger: NDArray[np.float64],
    physical: PhysicalObject,
    correct: Correction,
) -> NDArray[np.float64]:
    """Rollouts ``(B, T+1, 7)`` of start poses ``(B, 7)`` under fingers ``(B, T+1, 7)``.

    Row 0 is ``pose0``; the pushes are simulated in ``scenes`` side by side and each
    control step is corrected by ``correct`` (see the module docstring).
    """
    return _lockstep(scenes, obj, pose0, finger, physical, correct, skip_rest=True)


def teacher_forced_steps(
    scenes: list[PushScene],
    obj: ObjectSpec,
    observed: NDArray[np.float64],
    finger: NDArray[np.float64],
    physical: PhysicalObject,
) -> EngineSteps:
    """The engine's steps from the observed states of pushes ``(B, T+1, 7)``.

    Each push starts as a rollout of its first observed pose does; after every simulated
    step the object is put at the observed pose of that row (velocity kept), so row ``j``
    of the result is the engine's prediction of ``observed[push_j, step_j]`` from
    ``before_j`` (the observed pose of the row before, or the settled start pose).
    """

    def observed_next(steps: EngineSteps) -> NDArray[np.float64]:
        return observed[steps.push, steps.step]

    record: list[EngineSteps] = []
    _lockstep(
        scenes, obj, observed[:, 0], finger, physical, observed_next, skip_rest=True, record=record
    )
    if not record:
        return EngineSteps(
            np.empty(0, np.int64),
            np.empty(0, np.int64),
            *(np.empty((0, 7)) for _ in range(4)),
        )
    return EngineSteps(*(np.concatenate(field) for field in zip(*record, strict=True)))
