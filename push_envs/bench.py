"""``python -m push_envs bench``: the env's step rate against raw PyBullet stepping.

Both are measured in one run on the same pushes (same seeds, so the same contacts):

- *env*: ``env.step(action)`` of ``gym.make(...)`` (wrappers included), rendering off;
- *raw*: only the ``stepSimulation`` calls (16 substeps of 1/240 s each) of the same
  scene, with the finger's motor command set outside the timer;

then the wall time of collecting ``--collect`` box pushes over ``--workers`` processes.
"""

from __future__ import annotations

import os
import tempfile
import time

import gymnasium as gym

import push_envs
from push_envs.data import collect, episode_seeds
from push_envs.env import push_env_of
from push_envs.scene import CONTROL_HZ


def _env_rate(env_id: str, seeds: list[int]) -> tuple[float, float]:
    env = gym.make(env_id)
    base = push_env_of(env)
    policy = push_envs.ConePushPolicy(env)
    stepping = total = 0.0
    n = 0
    for seed in seeds:
        t0 = time.perf_counter()
        obs, _ = env.reset(seed=seed)
        t1 = time.perf_counter()
        for _ in range(base.current_push.n_steps):
            obs, *_ = env.step(policy(obs))
        t2 = time.perf_counter()
        stepping += t2 - t1
        total += t2 - t0
        n += base.current_push.n_steps
    env.close()
    return n / stepping, n / total


def _raw_rate(env_id: str, seeds: list[int]) -> float:
    env = gym.make(env_id)
    base = push_env_of(env)
    elapsed = 0.0
    n = 0
    for seed in seeds:
        env.reset(seed=seed)
        scene = base.scene
        client = scene.client
        for target in base.current_push.finger_positions[1:]:
            scene._drive((target - scene._finger_position()) * CONTROL_HZ)
            t0 = time.perf_counter()
            client.stepSimulation()
            elapsed += time.perf_counter() - t0
            n += 1
    env.close()
    return n / elapsed


def bench_envs(
    env_id: str = "push_envs/PushBox-v0",
    pushes: int = 40,
    collect_pushes: int = 1000,
    workers: int = 2,
) -> dict[str, float]:
    """Print and return the figures (steps per second, seconds)."""
    seeds = episode_seeds(12345, pushes)
    _env_rate(env_id, seeds[:2])  # warm-up (imports, caches)
    raw = _raw_rate(env_id, seeds)
    env_steps, env_total = _env_rate(env_id, seeds)
    overhead = raw / env_steps - 1.0
    print(f"{env_id}, {pushes} pushes x 150 steps, one process (cpu count {os.cpu_count()})")
    print(f"  raw stepSimulation (16 substeps): {raw:8.0f} steps/s")
    print(
        f"  env.step:                         {env_steps:8.0f} steps/s  (overhead {100 * overhead:+.1f}% over raw; target <= 15%)"
    )
    print(
        f"  env.step incl. reset:             {env_total:8.0f} steps/s  (target >= 2000 steps/s on one core)"
    )
    figures = {
        "raw_steps_per_s": raw,
        "env_steps_per_s": env_steps,
        "env_steps_per_s_with_reset": env_total,
        "overhead": overhead,
    }
    if collect_pushes > 0:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            collect(
                env_id,
                collect_pushes,
                seed=0,
                workers=workers,
                progress=False,
                path=os.path.join(tmp, "bench.h5"),
            )
            seconds = time.perf_counter() - t0
        print(
            f"  collect {collect_pushes} pushes, {workers} workers, to HDF5: {seconds:6.1f} s  (target <= 60 s for 1000)"
        )
        figures["collect_seconds"] = seconds
    return figures
