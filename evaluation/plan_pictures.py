"""The planning benchmark's picture: each model's first episode as a strip of frames."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from push_envs import GOAL_ENV_OF_OBJECT

__all__ = ["plan_pictures"]


def plan_pictures(
    trajectories: Mapping[str, Mapping[str, NDArray[np.float64]]],
    outcomes: Mapping[str, tuple[bool, int, float, float]],
    obj: str,
    reality: str,
    env_seed: int,
    path: Path,
    n_frames: int = 5,
) -> None:
    """A strip of rendered frames of each model's first episode, the goal as a ghost.

    ``outcomes``: per model, ``(success, steps, position error (m), yaw error (rad))`` of
    the episode, which its strip's label states.
    """
    import gymnasium as gym
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    from evaluation.pictures import FINGER_RGB, TRUTH_RGB
    from push_envs.rendering import GHOST_ALPHA, GHOST_RGBA

    labels = list(trajectories)
    fig = Figure(figsize=(2.4 * n_frames + 1.6, 2.1 * len(labels) + 0.9))
    FigureCanvasAgg(fig)  # drawn off-screen, never registered with pyplot
    axes = fig.subplots(len(labels), n_frames, squeeze=False)
    env = gym.make(GOAL_ENV_OF_OBJECT[obj], reality=reality, render_mode="rgb_array")
    try:
        for row, label in enumerate(labels):
            actions = trajectories[label]["actions"]
            frames = np.unique(np.linspace(0, len(actions), n_frames).round().astype(int))
            env.reset(seed=env_seed)  # the same episode, bitwise: the env is seeded
            images = {0: env.render()}
            for t, action in enumerate(actions, start=1):
                env.step(action)
                if t in frames:
                    images[t] = env.render()
            for col in range(n_frames):
                ax = axes[row, col]
                ax.set_axis_off()
                if col < len(frames):
                    ax.imshow(images[int(frames[col])])
                    ax.set_title(f"step {frames[col]}", fontsize=8)
            success, steps, position_error, yaw_error = outcomes[label]
            verdict = "reached the goal" if success else "did not reach it"
            axes[row, 0].text(
                -0.05,
                0.5,
                f"{label}\n{verdict}\nin {steps} steps,\n"
                f"{100 * position_error:.1f} cm, {np.rad2deg(yaw_error):.0f} deg off",
                transform=axes[row, 0].transAxes,
                ha="right",
                va="center",
                fontsize=8,
                color="darkgreen" if success else "darkred",
            )
    finally:
        env.close()
    fig.suptitle(f"Planning, {obj}, {reality}: the object pushed, the goal as a ghost")
    fig.legend(
        handles=[
            Patch(facecolor=TRUTH_RGB, edgecolor="black", label="object"),
            Patch(facecolor=(*GHOST_RGBA[:3], GHOST_ALPHA), edgecolor="black", label="goal"),
            Patch(facecolor=FINGER_RGB, edgecolor="black", label="finger"),
        ],
        loc="lower center",
        ncol=3,
        frameon=False,
    )
    fig.tight_layout(rect=(0.08, 0.05, 1.0, 1.0))
    fig.savefig(path, dpi=110)
