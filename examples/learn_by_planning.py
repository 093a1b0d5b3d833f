"""Let a model learn from the pushes its own planner makes (model-based RL's loop).

Run: ``python examples/learn_by_planning.py [--model PE-GA] [--pushes 40] [--rounds 2]
[--episodes-per-round 5] [--heldout 5] [--steps 150] [--out learn_by_planning]``

Collects ``--pushes`` front cone pushes of the box (``push_envs/PushBox-v0``), then runs
:func:`evaluation.closed_loop.learn_by_planning`: MPPI plans with the model towards goals
of ``push_envs/PushBoxGoal-v0``; each round adds ``--episodes-per-round`` planned
episodes (towards training goals) to the model's training pushes and refits it; every
round is scored on the same ``--heldout`` goals, which no round trains on. Episodes and
each round's dataset are kept in ``--out``, so a rerun resumes where it stopped.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import forward_models
import push_envs  # noqa: F401  (registers the envs)
from evaluation.closed_loop import learn_by_planning
from forward_models.planning import MPPI
from push_envs.data import collect


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="PE-GA", choices=forward_models.available())
    parser.add_argument("--pushes", type=int, default=40, help="round 0's training pushes")
    parser.add_argument("--rounds", type=int, default=2, help="learning rounds")
    parser.add_argument("--episodes-per-round", type=int, default=5)
    parser.add_argument("--heldout", type=int, default=5, help="held-out goals")
    parser.add_argument("--steps", type=int, default=150, help="control steps per episode")
    parser.add_argument("--horizon", type=int, default=15, help="planned steps")
    parser.add_argument("--candidates", type=int, default=64, help="plans per iteration")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="learn_by_planning", help="episodes and datasets")
    args = parser.parse_args()

    train = collect("push_envs/PushBox-v0", args.pushes, seed=args.seed, progress=False)
    env = gym.make("push_envs/PushBoxGoal-v0")
    heldout = [10_000 + i for i in range(args.heldout)]  # any seeds the training goals avoid

    def planner(model):
        return MPPI(model, seed=args.seed, horizon=args.horizon, n_candidates=args.candidates)

    t0 = time.perf_counter()
    try:
        result = learn_by_planning(
            forward_models.make(args.model),
            train,
            env,
            rounds=args.rounds,
            episodes_per_round=args.episodes_per_round,
            heldout_seeds=heldout,
            planner=planner,
            max_steps=args.steps,
            seed=args.seed,
            store=args.out,
            label=args.model,
            log=lambda line: None,
        )
    finally:
        env.close()
    for rnd in result.rounds:
        errors = [1e2 * r.position_error for r in rnd.heldout]
        print(
            f"round {rnd.round}: {rnd.n_pushes} training pushes, "
            f"{sum(r.success for r in rnd.heldout)} of {len(rnd.heldout)} held-out goals "
            f"reached, mean final distance {np.mean(errors):.1f} cm"
        )
    print(
        f"{len(result.dataset)} pushes in the last training set "
        f"({time.perf_counter() - t0:.0f} s); its file: {args.out}/{args.model}/"
        f"data_round{args.rounds}.h5"
    )


if __name__ == "__main__":
    main()
