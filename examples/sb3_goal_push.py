"""Train stable-baselines3's SAC with hindsight experience replay to push the box to a goal.

Run: ``python examples/sb3_goal_push.py [--timesteps 12000] [--seed 0] [--out results/examples]``

SAC + ``HerReplayBuffer`` (sparse reward, ``future`` goal relabelling) on
``push_envs/PushBoxGoal-v0``, made small enough to learn on two CPU cores in a few
minutes. The env's own task (a goal in any direction, within 2 cm and 15 degrees) needs
far more than that budget: even with the yaw ignored, goals 3-8 cm away and 50-step
episodes, but the finger on either side and goals in any direction, 15000 timesteps
reached 10% success. Three easier settings, env arguments and a small wrapper, make it
learnable:

- the finger always starts behind the box (``push_side="front"``) and :class:`GoalAhead`
  draws the goal 3-8 cm ahead of it, within ``--goal-cone`` (45 degrees) of its push
  direction (``--goal-cone 180``: any direction, as the env's own goals);
- only the position counts (``yaw_threshold=pi``, goal yaw unchanged): success is the box
  within 2 cm of the goal at the episode's end;
- episodes last ``--episode-steps`` (40, 2.7 s) instead of 150 steps.

The learning curve (training episodes' return and success rate against timesteps, from
an SB3 callback over a ``Monitor``) is saved as ``sb3_goal_push.png`` in ``--out``; the
policy is evaluated deterministically on ``--eval-episodes`` (30) seeded episodes of the
simulated env before and after training.

Measured on this machine (2 CPU cores shared with another job, torch on 1 thread):
``python examples/sb3_goal_push.py`` (12000 timesteps, seed 0) trains in 90-185 s,
depending on the other job, and reaches 57% evaluation success, the box ending 1.9 cm
from the goal on average (5.2 cm at the start); before training: 0%, the box never
moves (its slow test checks 40-70% and at most 2.5 cm). The training episodes' success
over the last 20 was 65% at 10000 timesteps and 50% at 12000: a figure of 20 or 30
episodes is noisy by fifteen points or so.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

try:
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
except ImportError as missing:  # the README's main command installs neither
    raise SystemExit(
        f"examples/sb3_goal_push.py needs stable-baselines3 and torch ({missing}): "
        'pip install torch==2.13.0 && pip install -e ".[rl]"'
    ) from None

import push_envs  # noqa: F401  (registers the envs)

ENV_ID = "push_envs/PushBoxGoal-v0"


class GoalAhead(gym.Wrapper[dict[str, Any], np.ndarray, dict[str, Any], np.ndarray]):
    """Draws each episode's goal ahead of the box, in the finger's push direction (+x).

    With ``push_side="front"`` the finger starts on the -x side of the box at the origin,
    so goals at ``goal_distance`` within ``+/-cone`` of +x can be reached by pushing
    forward and steering. The goal's yaw is the start's (0).
    """

    def __init__(self, env: gym.Env[dict[str, Any], np.ndarray], cone: float) -> None:
        super().__init__(env)
        self.cone = cone
        self._rng = np.random.default_rng()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Reset the env with a goal drawn from this wrapper's generator (seeded by ``seed``)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        low, high = self.env.unwrapped.goal_distance  # type: ignore[attr-defined]
        distance = self._rng.uniform(low, high)
        angle = self._rng.uniform(-self.cone, self.cone)
        goal = (distance * np.cos(angle), distance * np.sin(angle), 0.0)
        return self.env.reset(seed=seed, options={**(options or {}), "goal": goal})


def make_env(episode_steps: int, goal_cone_deg: float) -> gym.Env[dict[str, Any], np.ndarray]:
    """The push-to-goal task this example trains on (see the module docstring)."""
    env = gym.make(
        ENV_ID,
        max_episode_steps=episode_steps,
        push_side="front",
        reward_type="sparse",
        goal_distance=(0.03, 0.08),
        yaw_threshold=float(np.pi),
        max_yaw_change=0.0,
    )
    return GoalAhead(env, float(np.deg2rad(goal_cone_deg)))


class LearningCurve(BaseCallback):
    """Records every finished training episode: timestep, return and success."""

    def __init__(self, report_every: int = 2000) -> None:
        super().__init__()
        self.report_every = report_every
        self.timesteps: list[int] = []
        self.returns: list[float] = []
        self.successes: list[float] = []
        self._next_report = report_every

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            episode = info.get("episode")
            if episode is not None:  # added by Monitor at the end of an episode
                self.timesteps.append(self.num_timesteps)
                self.returns.append(float(episode["r"]))
                self.successes.append(float(episode["is_success"]))
        if self.num_timesteps >= self._next_report and self.successes:
            recent = self.successes[-20:]
            print(
                f"  {self.num_timesteps:6d} timesteps: {len(self.successes)} episodes, "
                f"success of the last {len(recent)}: {np.mean(recent):.0%}",
                flush=True,
            )
            self._next_report += self.report_every
        return True


def plot_curve(curve: LearningCurve, path: Path, window: int = 20) -> None:
    """Save the training episodes' return and success rate (moving averages) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array(curve.timesteps)
    fig, (ax_r, ax_s) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    for ax, values, label in (
        (ax_r, curve.returns, "episode return"),
        (ax_s, curve.successes, "success rate"),
    ):
        v = np.array(values)
        ax.plot(t, v, ".", alpha=0.3, color="tab:gray")
        if len(v):
            k = min(window, len(v))
            ax.plot(t[k - 1 :], np.convolve(v, np.ones(k) / k, mode="valid"), color="tab:blue")
        ax.set_ylabel(label)
    ax_s.set_xlabel("timesteps")
    ax_r.set_title(f"SAC + HER on {ENV_ID}\n(training episodes; line: mean of the last {window})")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def evaluate(
    model: SAC, env: gym.Env[dict[str, Any], np.ndarray], n: int, seed: int, label: str
) -> None:
    """Run ``n`` seeded deterministic episodes and print the success rate and distances."""
    successes, starts, ends = [], [], []
    for i in range(n):
        obs, info = env.reset(seed=seed + i)
        starts.append(info["position_error"])
        terminated = truncated = False
        while not (terminated or truncated):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
        successes.append(info["is_success"])
        ends.append(info["position_error"])
    print(
        f"{label}: success rate {np.mean(successes):.0%} over {n} episodes, "
        f"mean distance to the goal {100 * np.mean(starts):.1f} cm at the start, "
        f"{100 * np.mean(ends):.1f} cm at the end"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--timesteps", type=int, default=12000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/examples"))
    parser.add_argument("--eval-episodes", type=int, default=30)
    parser.add_argument("--episode-steps", type=int, default=40)
    parser.add_argument("--goal-cone", type=float, default=45.0, help="degrees (180: any)")
    args = parser.parse_args()

    torch.set_num_threads(1)  # small networks: one thread is as fast, and shares the CPU
    env = Monitor(make_env(args.episode_steps, args.goal_cone), info_keywords=("is_success",))
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        # HER samples only from finished episodes: start learning after two at least
        learning_starts=min(1000, max(2 * args.episode_steps, args.timesteps // 2)),
        batch_size=128,
        learning_rate=1e-3,
        gamma=0.95,
        tau=0.05,
        policy_kwargs={"net_arch": [64, 64]},
        seed=args.seed,
        device="cpu",
    )
    eval_env = make_env(args.episode_steps, args.goal_cone)
    eval_seed = 10_000 + args.seed
    evaluate(model, eval_env, args.eval_episodes, eval_seed, "evaluation before training")
    curve = LearningCurve()
    print(f"training SAC + HER on {ENV_ID} for {args.timesteps} timesteps (seed {args.seed})")
    t0 = time.perf_counter()
    model.learn(args.timesteps, callback=curve)
    print(f"trained in {time.perf_counter() - t0:.0f} s, {len(curve.returns)} episodes")

    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "sb3_goal_push.png"
    plot_curve(curve, path)
    print(f"learning curve saved to {path}")

    evaluate(model, eval_env, args.eval_episodes, eval_seed, "evaluation")
    eval_env.close()
    env.close()


if __name__ == "__main__":
    main()
