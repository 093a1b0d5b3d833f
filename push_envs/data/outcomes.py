"""What recorded pushes did to the object: tipped it, slid it, and how cleanly.

:func:`push_outcomes` measures every push of a dataset on its *true* poses;
:func:`summarise` turns them into the figures ``python -m push_envs outcomes`` prints: the
share of pushes that tip the object beyond a tilt, the median slide, the deepest the finger
went into the object and the share of pushes that touched it.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from push_envs.cone import object_side
from push_envs.contact import CONTACT_DISTANCE, finger_gap
from push_envs.data.collect import collect, resolve_env_id
from push_envs.data.episode import PushDataset
from push_envs.env import push_env_of
from push_envs.validation import check_scalar

__all__ = ["TIP_ANGLE", "PushOutcomes", "print_outcomes", "push_outcomes", "summarise"]

TIP_ANGLE = 30.0
"""Tilt (degrees) beyond which a push counts as tipping the object."""


@dataclass(frozen=True)
class PushOutcomes:
    """Per-push outcomes of a dataset of ``N`` pushes.

    Attributes:
        tilt: ``(N,)`` largest angle (degrees) between the object's z axis during the push
            and at its start.
        slide: ``(N,)`` horizontal distance (m) between the object's first and last
            positions.
        depth: ``(N,)`` deepest the finger tip went into the object (m; negative: it
            stayed that far outside).
        touched: ``(N,)`` whether the finger came within contact distance of the object.
    """

    tilt: NDArray[np.float64]
    slide: NDArray[np.float64]
    depth: NDArray[np.float64]
    touched: NDArray[np.bool_]

    def tipped(self, angle: float = TIP_ANGLE) -> NDArray[np.bool_]:
        """``(N,)`` whether each push tilted the object beyond ``angle`` degrees."""
        return self.tilt > angle


def push_outcomes(dataset: PushDataset) -> PushOutcomes:
    """The outcomes of every push of ``dataset``, from its true object poses."""
    tilt, slide, depth, touched = [], [], [], []
    for episode in dataset:
        poses = episode.object_poses_true
        axes = Rotation.from_quat(poses[:, 3:]).apply([0.0, 0.0, 1.0])
        cosine = np.clip(axes @ axes[0], -1.0, 1.0)
        tilt.append(float(np.degrees(np.arccos(cosine.min()))))
        slide.append(float(np.linalg.norm(poses[-1, :2] - poses[0, :2])))
        gap = finger_gap(episode.obj, poses, episode.finger_poses)
        depth.append(float(-gap.min()))
        touched.append(bool(gap.min() <= CONTACT_DISTANCE))
    return PushOutcomes(
        np.asarray(tilt), np.asarray(slide), np.asarray(depth), np.asarray(touched, dtype=bool)
    )


def summarise(outcomes: PushOutcomes, angle: float = TIP_ANGLE) -> dict[str, float]:
    """Figures of a set of pushes.

    Returns:
        ``tipped`` (share of pushes tilting the object beyond ``angle`` degrees) with its
        standard error ``tipped_se``, ``median_slide_mm``, ``worst_depth_mm`` (the deepest
        the finger went into the object over all pushes) and ``touched`` (share of pushes
        that reached the object).
    """
    n = len(outcomes.tilt)
    tipped = float(outcomes.tipped(angle).mean())
    return {
        "pushes": float(n),
        "tipped": tipped,
        "tipped_se": float(np.sqrt(tipped * (1.0 - tipped) / n)),
        "median_slide_mm": float(np.median(outcomes.slide) * 1e3),
        "worst_depth_mm": float(outcomes.depth.max() * 1e3),
        "touched": float(outcomes.touched.mean()),
    }


def print_outcomes(
    env_id: str,
    n_pushes: int,
    seed: int,
    workers: int,
    sides: list[str] | None = None,
    realities: list[str] | tuple[str, ...] = ("ideal", "realistic"),
) -> list[dict[str, object]]:
    """Collect ``n_pushes`` per side and world, print one line of :func:`summarise` each.

    ``sides=None``: forward and backward for an object with a forward side, front and
    back otherwise. Returns the printed rows.
    """
    env_id = resolve_env_id(env_id)
    check_scalar(n_pushes, "n_pushes", int, min_val=1)
    check_scalar(workers, "workers", int, min_val=1)
    probe = gym.make(env_id)
    obj = push_env_of(probe).obj
    probe.close()
    if sides is None:
        sides = ["front", "back"] if obj.forward_side is None else ["forward", "backward"]
    for side in sides:  # every side checked before the first push
        object_side(obj, side)
    rows: list[dict[str, object]] = []
    print(f"{obj.name}: {n_pushes} pushes per side and world, collection seed {seed}")
    print("world      side      tipped >30 deg   median slide  worst finger depth  touched")
    for reality in realities:
        for side in sides:
            dataset = collect(
                env_id,
                n_pushes,
                seed,
                workers=workers,
                progress=False,
                reality=reality,
                push_side=side,
            )
            figures = summarise(push_outcomes(dataset))
            rows.append({"reality": reality, "side": side, **figures})
            print(
                f"{reality:10s} {side:9s} {figures['tipped']:6.1%} +/- {figures['tipped_se']:4.1%}"
                f"   {figures['median_slide_mm']:6.0f} mm  {figures['worst_depth_mm']:9.2f} mm"
                f"        {figures['touched']:5.1%}",
                flush=True,
            )
    return rows
