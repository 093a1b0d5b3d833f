"""How predictable a dataset is: its pushes re-simulated with the world's own true physics.

A forward model is given the nominal object, the start pose as observed and the finger
trajectory. The *oracle* is given more than any model can be: each recorded push is
simulated again in the environments' simulator
(:func:`push_envs.simulation.simulate_rollout`, the rollout a physics-based predictor
makes) with the reality profile's true flaws, the offset centre of mass and the
anisotropic friction. What it may be denied is what no model can know:

- ``friction="nominal"``: the object-table friction each push drew (the realistic profile
  draws it within +/-10% per push, unobserved) is replaced by its nominal value;
- ``start="observed"``: the simulation starts from the observed (tracked, noisy) start
  pose, as a predictor must, instead of the true one.

With both denied its normalised error is that of the world's own physics from a
predictor's information: no strict lower bound for every predictor (one could hedge
between the branches of a push whose outcome flips with the friction), but the scale
below which a target cannot honestly be asked (figures: docs/design-notes.md, "Oracle: the
predictability floor").

:class:`TruePhysics` is the same simulation as a forward model, registered as ``"oracle"``
(``forward_models.make("oracle")``, once this module is imported): in the experiments it is
the table's floor, fitted and scored like any predictor; in the planning benchmark a
planner that plans with the world's own physics is the ceiling.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.registry import register
from forward_models.rollout import RolloutResult, StepResult
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec
from push_envs.reality import RealityProfile, get_reality
from push_envs.scene import PhysicalObject
from push_envs.simulation import shared_scene, simulate_batch, simulate_rollout, simulate_steps

__all__ = ["TruePhysics", "oracle_rollouts", "true_physical_object"]

_STARTS = ("observed", "true")
_FRICTIONS = ("nominal", "true")


def oracle_rollouts(
    dataset: PushDataset, *, start: str = "observed", friction: str = "nominal"
) -> NDArray[np.float64]:
    """Object poses ``(K, T+1, 7)`` of the ``K`` pushes re-simulated with the true physics.

    Args:
        dataset: recorded pushes (one context per push: object, reality, terrain).
        start: ``"observed"`` (the tracked start pose) or ``"true"``.
        friction: ``"nominal"`` (the object's nominal object-table friction) or ``"true"``
            (each push's recorded draw).
    """
    if start not in _STARTS:
        raise ValueError(f"unknown start {start!r}; valid: {list(_STARTS)}")
    if friction not in _FRICTIONS:
        raise ValueError(f"unknown friction {friction!r}; valid: {list(_FRICTIONS)}")
    if len(dataset) == 0:
        raise ValueError("oracle_rollouts needs at least one push")
    out = []
    for ep in dataset:
        ctx = ep.context
        reality = get_reality(ctx.reality)
        mu = ctx.obj.friction
        if friction == "true":
            if ep.object_table_friction is None:
                raise ValueError(
                    "friction='true' needs each push's recorded object_table_friction; "
                    "this dataset does not carry it"
                )
            mu = ep.object_table_friction
        physical = true_physical_object(ctx.obj, reality, friction=float(mu))
        pose0 = ep.object_poses[0] if start == "observed" else ep.object_poses_true[0]
        scene = shared_scene(ctx.terrain)  # the envs' 20 solver iterations
        out.append(simulate_rollout(scene, ctx.obj, pose0, ep.finger_poses, physical))
    return np.stack(out)


def true_physical_object(
    obj: ObjectSpec, reality: RealityProfile, *, friction: float | None = None
) -> PhysicalObject:
    """The physics of ``obj`` in ``reality``: its true flaws, the given object-table friction.

    ``friction=None``: the object's nominal value.
    """
    return PhysicalObject(
        com_offset=tuple(reality.com_offset(obj.half_extents)),
        anisotropic_friction=reality.anisotropic_friction,
        friction=obj.friction if friction is None else float(friction),
    )


@register("oracle")
class TruePhysics(BaseForwardModel):
    """The world's own physics as a forward model: the experiments' floor, planning's ceiling.

    Rolls a push out in the environments' simulator with the reality profile's true flaws
    (the offset centre of mass, the anisotropic friction) and the nominal object-table
    friction (a push's draw is unobservable), from the pose it is given; as
    :func:`oracle_rollouts` with ``friction="nominal"``. ``fit`` learns nothing: it
    records the objects, the terrain and (unless given) the world of its pushes.

    Args:
        reality: the world whose physics it is, ``"ideal"`` or ``"realistic"`` (or a
            :class:`~push_envs.reality.RealityProfile`); ``None``: the world the pushes it
            is fitted on were recorded in.
    """

    accepts_several_objects = True
    learns_from_pushes = False  # the world's physics: the pushes give only their world

    def __init__(self, *, reality: str | RealityProfile | None = None) -> None:
        self.reality = reality

    @property
    def name(self) -> str:
        """``"oracle"``, as the tables spell it."""
        return "oracle"

    def _fit(self, dataset: PushDataset) -> None:
        if self.reality is not None:
            self.reality_ = get_reality(self.reality)  # validates
            return
        worlds = sorted({c.reality for c in dataset.contexts})
        if len(worlds) != 1:
            raise ValueError(f"oracle: the pushes mix the worlds {worlds}; pass reality=")
        self.reality_ = get_reality(worlds[0])

    def _get_state(self) -> dict[str, NDArray]:
        return {"reality": np.array(self.reality_.name)}

    def _set_state(self, arrays: dict[str, NDArray]) -> None:
        self.reality_ = get_reality(str(arrays["reality"]))

    def _rollout(
        self,
        pose0: NDArray[np.float64],
        finger: NDArray[np.float64],
        obj: ObjectSpec,
        n_samples: int | None,
        rng: np.random.Generator,
    ) -> RolloutResult:
        physical = true_physical_object(obj, self.reality_)
        poses = simulate_batch(shared_scene(self.terrain_), obj, pose0, finger, physical)
        return RolloutResult(poses, np.zeros(len(pose0), dtype=np.int64))  # always predicts

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> StepResult:
        """One control step from rest (``predict_step``), as the tuned engine's."""
        physical = true_physical_object(obj, self.reality_)
        scene = shared_scene(self.terrain_)
        poses = simulate_steps(scene, obj, object_pose, finger_pose, finger_next, physical)
        return StepResult(poses, np.zeros(len(poses), dtype=bool))
