"""Collect a few random cone pushes of the box with ``gym.make`` and say what happened.

Run: ``python examples/collect_box.py [--pushes 8] [--reality realistic]``
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from scipy.spatial.transform import Rotation

import push_envs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pushes", type=int, default=8)
    parser.add_argument("--reality", default="realistic", choices=["ideal", "realistic"])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env = gym.make("push_envs/PushBox-v0", reality=args.reality)
    policy = push_envs.ConePushPolicy(env)
    print(f"{args.pushes} cone pushes of the box ({args.reality} profile), 150 steps at 15 Hz each")
    for i in range(args.pushes):
        obs, info = env.reset(seed=args.seed + i)
        start = info["object_pose_true"]
        push = env.unwrapped.push
        touched = None
        terminated = truncated = False
        while not (terminated or truncated):
            obs, _, terminated, truncated, info = env.step(policy(obs))
            if touched is None and info["contact"]:
                touched = info["step"]
        end = info["object_pose_true"]
        moved = np.linalg.norm(end[:2] - start[:2])
        tilt = np.degrees(
            (Rotation.from_quat(end[3:]) * Rotation.from_quat(start[3:]).inv()).magnitude()
        )
        z_axis = Rotation.from_quat(end[3:]).apply([0.0, 0.0, 1.0])
        outcome = "toppled" if z_axis[2] < 0.5 else ("rotated" if tilt > 10 else "slid")
        print(
            f"push {i}: height {100 * push.target[2]:4.1f} cm, {np.degrees(push.perturbation):+5.1f} deg, "
            f"length {100 * push.length:4.1f} cm -> first contact at step {touched}, "
            f"moved {100 * moved:4.1f} cm, turned {tilt:5.1f} deg: {outcome}"
        )
    env.close()


if __name__ == "__main__":
    main()
