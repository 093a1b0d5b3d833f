"""The polyflap's two sides, as the paper pushes it: a picture of each and how often it tips.

A *forward* push (``push_side="forward"``) comes over the L's base plate onto the inner face
of its upright: pushed high, the L turns on its corner, the base lifting off the table;
pushed low, it slides. A *backward* push (``"backward"``) meets the upright's outer face
and presses the base into the table, which stops it tipping. The script finds the first
forward push of the seed that tips the L and the first backward push, draws each at
steps 0, 40, 80 and 150 (each frame centred on the L), and prints the share of ``--pushes`` pushes per side that tip it
beyond 30 degrees.

Run: ``python examples/polyflap_sides.py [--pushes 40] [--reality realistic] [--out docs/images]``
(the figure is ``polyflap_sides.png`` in ``--out``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import push_envs
from push_envs.data import collect
from push_envs.data.outcomes import push_outcomes
from push_envs.rendering import Camera

FRAMES = (0, 40, 80, 150)


def frames_of(side: str, seed: int, reality: str) -> list:
    """RGB frames of the push ``reset(seed=seed)`` on ``side`` at :data:`FRAMES`."""
    camera = Camera(distance=0.26, yaw=0.0, pitch=-12.0, width=320, height=200)
    env = gym.make(
        "push_envs/PushPolyflap-v0",
        reality=reality,
        push_side=side,
        render_mode="rgb_array",
        camera=camera,
    )
    policy = push_envs.ConePushPolicy(env)
    base = env.unwrapped
    obs, info = env.reset(seed=seed)

    def frame(info: dict) -> object:
        # each frame centred on the L where it is, at the height of its middle
        target = info["object_pose_true"][:3] * [1.0, 1.0, 0.0] + [0.0, 0.0, 0.03]
        return camera.render(base.scene.client, target)

    images = [frame(info)]
    for step in range(1, FRAMES[-1] + 1):
        obs, _, _, _, info = env.step(policy(obs))
        if step in FRAMES:
            images.append(frame(info))
    env.close()
    return images


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pushes", type=int, default=40, help="pushes per side")
    parser.add_argument("--reality", default="realistic", choices=["ideal", "realistic"])
    parser.add_argument("--seed", type=int, default=0, help="collection seed")
    parser.add_argument("--out", default=".", help="folder of polyflap_sides.png")
    args = parser.parse_args()

    shown = {}
    for side in ("forward", "backward"):
        pushes = collect(
            "PushPolyflap-v0", args.pushes, args.seed, progress=False,
            reality=args.reality, push_side=side,
        )  # fmt: skip
        tipped = push_outcomes(pushes).tipped()
        print(
            f"{side} pushes ({args.reality} world): {tipped.sum()} of {len(tipped)} tip the L "
            "beyond 30 degrees"
        )
        # the first forward push that tips it, the first backward push
        pick = int(tipped.argmax()) if side == "forward" and tipped.any() else 0
        shown[side] = (pick, pushes[pick].seed, bool(tipped[pick]))

    fig, axes = plt.subplots(2, len(FRAMES), figsize=(2.6 * len(FRAMES), 4.4))
    for row, (side, (index, seed, tips)) in enumerate(shown.items()):
        for col, image in enumerate(frames_of(side, seed, args.reality)):
            axes[row, col].imshow(image)
            axes[row, col].set_axis_off()
            axes[row, col].set_title(f"step {FRAMES[col]}", fontsize=9)
        outcome = "tips past 30 deg" if tips else "does not tip"
        axes[row, 0].text(
            -0.05, 0.5, f"{side}\npush {index}\n({outcome})", transform=axes[row, 0].transAxes,
            ha="right", va="center", fontsize=9,
        )  # fmt: skip
    fig.suptitle(f"The polyflap's forward and backward pushes ({args.reality} world)")
    fig.tight_layout()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "polyflap_sides.png", dpi=110)
    print(f"wrote {out / 'polyflap_sides.png'}")


if __name__ == "__main__":
    main()
