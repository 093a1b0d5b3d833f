"""Plan with a fitted model from a planner written elsewhere: ``dynamics(state, action)``.

Run: ``python examples/outside_planner.py [--model KDEF-GAq] [--pushes 60] [--steps 150]
[--seed 0]``

Planning libraries take a batched transition function. ``GatedDynamics(model)`` is one
(:mod:`forward_models.planning.dynamics`): its state is ``[object pose, finger pose,
touched]`` (15 numbers), its action the finger's displacement (3, m), and stepping it
gives exactly the poses of ``model.predict_rollout`` (the object stays put until the
finger first touches it, as in every rollout). The example checks that on a recorded
push, then drives the box towards a goal of ``push_envs/PushBoxGoal-v0`` with a
random-shooting planner of its own (the simplest model-predictive control: sample action
sequences, keep the first action of the cheapest) that knows nothing of the model but
``dynamics``, scoring the predicted poses with the package's ``PushGoalCost``.

Measured on this machine with the defaults (KDEF-GAq fitted on 60 pushes from any side,
37 s): the dynamics reproduce the rollout to 0.0 m; random shooting takes the finger
round the box and brings it from 17.7 cm to 5.8 cm of its goal, 24 degrees off its
heading, in 150 steps. The package's MPPI, which keeps and refines its samples between
steps, does better with the same model (``examples/plan_to_goal.py``).
"""

from __future__ import annotations

import argparse
import warnings

import gymnasium as gym
import numpy as np

import forward_models
import push_envs  # noqa: F401  (registers the envs)
from forward_models.planning import GatedDynamics, PushGoalCost
from push_envs.data import collect


def random_shooting(dynamics, state, goal, rng, n=256, horizon=15):
    """The first action ``(3,)`` of the cheapest of ``n`` random planar action sequences.

    The cost is the package's :class:`~forward_models.planning.PushGoalCost` (the goal
    error, and terms that bring the finger behind the object), on the poses ``dynamics``
    predicts; any planner could take the same two pieces.
    """
    plans = rng.uniform(-0.01, 0.01, size=(n, horizon, 3))
    plans[..., 2] = 0.0  # the finger keeps its height
    states = [np.repeat(state[None], n, axis=0)]
    for t in range(horizon):
        states.append(dynamics(states[-1], plans[:, t]))
    path = np.stack(states, axis=1)  # (n, horizon + 1, 15)
    cost = PushGoalCost()(path[..., :7], path[..., 7:14], goal, None, obj=dynamics.obj)
    return plans[np.argmin(cost), 0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="KDEF-GAq", choices=forward_models.available())
    parser.add_argument("--pushes", type=int, default=60, help="training pushes")
    parser.add_argument("--steps", type=int, default=150, help="control steps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    warnings.simplefilter("ignore", forward_models.KeptStillWarning)

    train = collect(
        "push_envs/PushBox-v0", args.pushes, seed=args.seed, progress=False, push_side="any"
    )
    model = forward_models.make(args.model).fit(train)
    dynamics = GatedDynamics(model, random_state=args.seed)

    ep = train[0]  # the same predictions as predict_rollout, on a recorded push
    state = dynamics.initial_state(ep.object_poses[0], ep.finger_poses[0])
    for t in range(ep.n_steps):
        state = dynamics(state, ep.finger_poses[t + 1, :3] - ep.finger_poses[t, :3])
    rollout = model.predict_rollout(ep.object_poses[0], ep.finger_poses, random_state=args.seed)
    gap = np.abs(state[:3] - rollout[-1, :3]).max()
    print(f"dynamics against predict_rollout over a {ep.n_steps}-step push: {gap:.1e} m")

    env = gym.make("push_envs/PushBoxGoal-v0")
    rng = np.random.default_rng(args.seed)
    obs, info = env.reset(seed=args.seed)
    goal = np.r_[
        obs["desired_goal"][:2], np.arctan2(obs["desired_goal"][3], obs["desired_goal"][2])
    ]
    print(f"start: {100 * info['position_error']:.1f} cm from the goal")
    state = dynamics.initial_state(obs["observation"][7:], obs["observation"][:7])
    steps = 0
    while steps < args.steps:
        steps += 1
        action = random_shooting(dynamics, state, goal, rng)
        obs, _, _, truncated, info = env.step(action)
        # a fresh plan from the observed poses: contact is checked anew, as a rollout does
        state = dynamics.initial_state(obs["observation"][7:], obs["observation"][:7])
        if info["is_success"] or truncated:
            break
    env.close()
    print(
        f"after {steps} steps: {100 * info['position_error']:.1f} cm and "
        f"{np.rad2deg(info['yaw_error']):.0f} deg from the goal"
        + (" (success)" if info["is_success"] else "")
    )


if __name__ == "__main__":
    main()
