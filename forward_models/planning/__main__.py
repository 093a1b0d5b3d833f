"""Command line: ``python -m forward_models.planning bench``: milliseconds per control step.

Times ``act`` of MPPI and CEM (default settings: horizon 15, 64 candidates) in a closed
loop with a box, for :class:`~forward_models.Stationary` (the model costs nothing: this
is the planner's own overhead) and a toy model whose touched object follows the finger
(the base class's contact gating and multi-step rollout, a cheap ``_step``).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.baselines import Stationary
from forward_models.planning.cem import CEM
from forward_models.planning.mppi import MPPI
from push_envs.data import PushContext, PushDataset, PushEpisode
from push_envs.objects import ObjectSpec
from push_envs.objects import get as get_object


class FollowFinger(BaseForwardModel):
    """Toy model: once touched, the object translates by the finger's displacement."""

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
    ) -> NDArray[np.float64]:
        out = object_pose.copy()
        out[:, :3] += finger_next[:, :3] - finger_pose[:, :3]
        return out


def _dataset(obj: ObjectSpec) -> PushDataset:
    """One two-step push: all a model that learns nothing needs to be fitted."""
    pose = obj.rest_pose()
    finger = np.tile([-0.07, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0], (3, 1))
    objects = np.tile(pose, (3, 1))
    episode = PushEpisode(finger, objects, objects, np.zeros(3, bool), PushContext(obj=obj))
    return PushDataset((episode,))


def bench_planning(steps: int = 40) -> dict[str, float]:
    """Print and return the milliseconds per control step of each planner and model."""
    obj = get_object("box")
    data = _dataset(obj)
    world = FollowFinger().fit(data)
    goal = np.array([0.12, 0.05, 0.0])
    figures: dict[str, float] = {}
    for model_name, model in (("Stationary", Stationary().fit(data)), ("toy", world)):
        for planner_cls in (MPPI, CEM):
            planner = planner_cls(model, seed=0)
            finger = np.array([-0.07, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0])
            pose = obj.rest_pose()
            planner.act(np.concatenate([finger, pose]), goal)  # warm up (compiled geometry)
            t0 = time.perf_counter()
            for _ in range(steps):
                action = planner.act(np.concatenate([finger, pose]), goal)
                nxt = finger.copy()
                nxt[:3] += action
                pose = world.predict_rollout(pose, np.stack([finger, nxt]))[-1]
                finger = nxt
            ms = 1e3 * (time.perf_counter() - t0) / steps
            calls = planner.stats.model_calls / planner.stats.optimisations
            key = f"{planner_cls.__name__}/{model_name}"
            figures[key] = ms
            print(
                f"{key:16s} {ms:7.2f} ms per control step ({calls:.0f} predict_rollout calls "
                f"of {planner.n_candidates} x {planner.horizon} steps each)"
            )
    return figures


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m forward_models.planning")
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="milliseconds per control step of MPPI and CEM")
    bench.add_argument("--steps", type=int, default=40, help="control steps timed per planner")
    args = parser.parse_args(argv)
    if args.command == "bench":
        bench_planning(args.steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
