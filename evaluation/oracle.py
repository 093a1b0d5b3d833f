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
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from push_envs.data import PushDataset
from push_envs.reality import get_reality
from push_envs.scene import PhysicalObject
from push_envs.simulation import shared_scene, simulate_rollout

__all__ = ["oracle_rollouts"]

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
        physical = PhysicalObject(
            com_offset=tuple(reality.com_offset(ctx.obj.half_extents)),
            anisotropic_friction=reality.anisotropic_friction,
            friction=float(mu),
        )
        pose0 = ep.object_poses[0] if start == "observed" else ep.object_poses_true[0]
        scene = shared_scene(ctx.terrain)  # the envs' 20 solver iterations
        out.append(simulate_rollout(scene, ctx.obj, pose0, ep.finger_poses, physical))
    return np.stack(out)
