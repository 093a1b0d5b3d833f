"""Fit a forward model on a few recorded pushes, then plan with it to push the box to a goal.

Run: ``python examples/plan_to_goal.py [--model KDEF-GAq] [--planner mppi] [--pushes 60]
[--seed 0] [--steps 150]``

Collects ``--pushes`` random cone pushes of the box in ``push_envs/PushBox-v0`` (finger
on any side), fits ``forward_models.make(--model)`` on them, then lets
:class:`forward_models.planning.MPPI` (or ``--planner cem``) choose every finger step in
``push_envs/PushBoxGoal-v0``, planning with the fitted model toward the goal that
``reset(seed=--seed)`` draws. It prints the true distance and yaw error to the goal every
``--print-every`` steps and stops at success (within 2 cm and 15 degrees) or after
``--steps`` steps.

Measured on this machine, defaults (KDEF-GAq fitted on 60 pushes, MPPI replanning every
step: 0.36 s per step beside another two-process job, which also slowed the fit to 100 s):
none of seeds 0-2 ends within both tolerances. Seed 0 brings the box from 17.7 cm to 2.4
cm of its goal, 3 degrees off its yaw, in about 60 steps and stops there (its slow test
checks within 3 cm and 15 degrees); ``--seed 1`` ends 1.0 cm from its goal but turned 58
degrees from its yaw, ``--seed 2`` 0.6 cm and 73 degrees: a model fitted on 60 pushes
places the box but does not turn it. ``--planner cem`` optimises with the cross-entropy
method instead, ``--replan-every 3`` a third as often.
"""

from __future__ import annotations

import argparse
import time
import warnings

import gymnasium as gym
import numpy as np

import forward_models
import push_envs  # noqa: F401  (registers the envs)
from forward_models.planning import CEM, MPPI
from push_envs.data import collect


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="KDEF-GAq", choices=forward_models.available())
    parser.add_argument("--planner", default="mppi", choices=["mppi", "cem"])
    parser.add_argument("--pushes", type=int, default=60, help="training pushes")
    parser.add_argument("--seed", type=int, default=0, help="seeds the pushes, goal, planner")
    parser.add_argument("--steps", type=int, default=150, help="control steps at most")
    parser.add_argument("--reality", default="ideal", choices=["ideal", "realistic"])
    parser.add_argument("--horizon", type=int, default=15, help="planned steps")
    parser.add_argument("--candidates", type=int, default=64, help="plans per iteration")
    parser.add_argument("--replan-every", type=int, default=1, help="steps per optimisation")
    parser.add_argument("--print-every", type=int, default=10)
    args = parser.parse_args()

    t0 = time.perf_counter()
    train = collect(
        "push_envs/PushBox-v0",
        args.pushes,
        seed=args.seed,
        progress=False,
        reality=args.reality,
        push_side="any",
    )
    with warnings.catch_warnings():
        # a model fitted on few pushes cannot predict every candidate: it keeps the object
        # still there and warns; the planner's cost counts those steps instead
        warnings.simplefilter("ignore", RuntimeWarning)
        model = forward_models.make(args.model).fit(train)
    print(f"{args.model} fitted on {args.pushes} pushes in {time.perf_counter() - t0:.1f} s")

    planner_cls = {"mppi": MPPI, "cem": CEM}[args.planner]
    planner = planner_cls(
        model,
        horizon=args.horizon,
        n_candidates=args.candidates,
        replan_every=args.replan_every,
        seed=args.seed,
    )
    env = gym.make("push_envs/PushBoxGoal-v0", reality=args.reality)
    obs, info = env.reset(seed=args.seed)
    x, y, yaw = env.unwrapped.goal_pose  # type: ignore[attr-defined]
    print(
        f"goal: ({100 * x:.1f}, {100 * y:.1f}) cm, yaw {np.degrees(yaw):+.0f} deg; "
        f"start distance {100 * info['position_error']:.1f} cm, "
        f"yaw error {np.degrees(info['yaw_error']):.0f} deg"
    )
    t0 = time.perf_counter()
    step = 0
    success = bool(info["is_success"])
    while not success and step < args.steps:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            action = planner.act(obs)
        obs, _, terminated, truncated, info = env.step(action)
        step += 1
        success = bool(info["is_success"])
        if step % args.print_every == 0 or success:
            print(
                f"step {step:3d}: distance to the goal {100 * info['position_error']:5.1f} cm, "
                f"yaw error {np.degrees(info['yaw_error']):4.0f} deg"
                + (", finger touching" if info["contact"] else "")
            )
        if terminated or truncated:
            break
    seconds = (time.perf_counter() - t0) / max(step, 1)
    outcome = "success" if success else "no success"
    print(
        f"result: {outcome} after {step} steps with {args.planner.upper()} on {args.model} "
        f"(final distance {100 * info['position_error']:.1f} cm, yaw error "
        f"{np.degrees(info['yaw_error']):.0f} deg, {1e3 * seconds:.0f} ms per step)"
    )
    env.close()


if __name__ == "__main__":
    main()
