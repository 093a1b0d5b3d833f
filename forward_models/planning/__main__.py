"""Command line: ``python -m forward_models.planning bench``: milliseconds per control step.

Times ``act`` of MPPI and CEM (default settings: horizon 15, 64 candidates) in a closed
loop with a box, for :class:`~forward_models.Stationary` (the model costs nothing: this
is the planner's own overhead) and a toy model whose touched object follows the finger
(the base class's contact gating and multi-step rollout, a cheap ``_step``).

``bench --models KDEF-GAq PyBullet`` also fits those predictors on ``--pushes`` realistic
box pushes and times MPPI with each in the goal env ``push_envs/PushBoxGoal-v0`` (the
first ``--steps`` control steps of seeded episodes, replanning every step and every
third). Set ``NUMBA_NUM_THREADS=1`` to time one core.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.baselines import Stationary
from forward_models.planning.planners import CEM, MPPI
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
                f"of {planner.optimiser.n_candidates} x {planner.horizon} steps each)"
            )
    return figures


def bench_models(
    names: list[str], pushes: int = 40, steps: int = 30, episodes: int = 2
) -> dict[str, float]:
    """Print and return MPPI's milliseconds per control step with fitted predictors."""
    import warnings

    import gymnasium as gym

    from forward_models.registry import make
    from push_envs.data import collect

    train = collect("PushBox-v0", pushes, seed=0, progress=False, reality="realistic")
    env = gym.make("push_envs/PushBoxGoal-v0", reality="realistic")
    figures: dict[str, float] = {}
    warnings.simplefilter("ignore", RuntimeWarning)  # kept-still steps: counted by the cost
    for name in names:
        model = make(name)
        if "workers" in model.get_params():
            model.set_params(workers=1)
        model.fit(train)
        for replan_every in (1, 3):
            planner = MPPI(model, seed=0, replan_every=replan_every)
            seconds, taken = 0.0, 0
            for episode in range(episodes):
                obs, _ = env.reset(seed=episode)
                planner.reset(seed=episode)
                for _ in range(steps):
                    t0 = time.perf_counter()
                    action = planner.act(obs)
                    seconds += time.perf_counter() - t0
                    taken += 1
                    obs, *_ = env.step(action)
            ms = 1e3 * seconds / taken
            key = f"MPPI/{name}/replan{replan_every}"
            figures[key] = ms
            print(
                f"{key:28s} {ms:7.1f} ms per control step ({1e3 / ms:5.1f} steps/s; "
                f"{planner.optimiser.n_iterations} iterations of {planner.optimiser.n_candidates} x "
                f"{planner.horizon} steps per optimisation)"
            )
    env.close()
    return figures


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m forward_models.planning")
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="milliseconds per control step of MPPI and CEM")
    bench.add_argument("--steps", type=int, default=40, help="control steps timed per planner")
    bench.add_argument(
        "--models", nargs="*", default=[], help="predictors to fit and time in the goal env"
    )
    bench.add_argument("--pushes", type=int, default=40, help="training pushes for --models")
    args = parser.parse_args(argv)
    if args.command == "bench":
        bench_planning(args.steps)
        if args.models:
            bench_models(args.models, args.pushes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
