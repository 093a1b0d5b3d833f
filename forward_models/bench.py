"""Speed figures of the forward models (``python -m forward_models bench``)."""

from __future__ import annotations

import os
import time

import numpy as np

from forward_models.features import training_transitions
from forward_models.tuned_pybullet import TunedPyBullet
from push_envs.data import PushDataset, collect
from push_envs.scene import SETTLE_STEPS

__all__ = ["bench_features", "bench_pybullet"]


def bench_features(n_pushes: int = 700, recorded: int = 50) -> dict[str, float]:
    """Seconds to extract the G/A/E transitions of ``n_pushes`` x 150-step pushes.

    ``recorded`` pushes are simulated once per object and repeated to ``n_pushes`` (the
    cost is per transition; the dataset is new, so nothing is cached).
    """
    figures = {}
    print(
        f"feature extraction (GAE, 8 environment points), {n_pushes} pushes x 150 steps, one process"
    )
    for env_id in ("PushPolyflap-v0", "PushBox-v0", "PushCylinder-v0"):
        base = collect(env_id, recorded, seed=0, progress=False, workers=2)
        repeats = -(-n_pushes // recorded)
        big = PushDataset((base.episodes * repeats)[:n_pushes])
        t0 = time.perf_counter()
        tr = training_transitions(big, info="GAE")
        seconds = time.perf_counter() - t0
        print(f"  {env_id:18s} {len(tr.step):7d} transitions after first contact: {seconds:6.2f} s")
        figures[env_id] = seconds
    return figures


def engine_at_nominal_physics(dataset: PushDataset) -> TunedPyBullet:
    """The tuned engine fitted with the dataset object's own surface parameters (no search).

    The speed benchmarks time its rollouts: a grid of one combination skips the tuning.
    """
    obj = dataset.obj
    return TunedPyBullet(
        restitution_grid=[obj.restitution],
        friction_grid=[obj.friction],
        finger_friction_grid=[obj.finger_friction],
        max_tuning_pushes=1,
        workers=1,
    ).fit(dataset)


def bench_pybullet(
    n_pushes: int = 50, repeats: int = 5, workers: int | None = None
) -> dict[str, float]:
    """Speed of the tuned-PyBullet predictor (``python -m forward_models bench pybullet``).

    1. A 150-step rollout of the box on one core (target 40 ms): push 0 (median of
       ``repeats``), then every push once (median and slowest: how many steps need
       simulating depends on the push).
    2. The full 125-combination Table 2 grid over ``n_pushes`` ideal box pushes with
       ``workers`` processes (default ``os.cpu_count()``; target 5 minutes on 2 cores).

    Returns:
        ``{"rollout_s", "rollout_cpu_s", "rollout_median_s", "rollout_max_s", "grid_s",
        "grid_cpu_s"}`` in seconds (wall-clock and CPU time; ``rollout_s`` is push 0's,
        the median and max over every push; the grid's CPU time is summed over its
        workers).
    """
    import resource  # Unix only, like the fork start method the tuning prefers

    pushes = collect("PushBox-v0", n_pushes, seed=0, progress=False, workers=os.cpu_count() or 1)
    truth = pushes.obj
    model = engine_at_nominal_physics(pushes)
    ep = pushes[0]
    model.predict_rollout(ep.object_poses[0], ep.finger_poses)  # warm: scene and shapes
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        model.predict_rollout(ep.object_poses[0], ep.finger_poses)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    rollout, rollout_cpu = float(np.median(wall)), float(np.median(cpu))
    # pushes differ in how many steps need simulating (the rests are skipped): every push once
    each = []
    for other in pushes:
        w0 = time.perf_counter()
        model.predict_rollout(other.object_poses[0], other.finger_poses)
        each.append(time.perf_counter() - w0)
    each_ms = 1e3 * np.asarray(each)
    print(
        f"PyBullet rollout, box, {ep.n_steps} steps (+{SETTLE_STEPS} settling), one core: "
        f"push 0 {1e3 * rollout:.1f} ms wall, {1e3 * rollout_cpu:.1f} ms CPU; over the "
        f"{len(pushes)} pushes median {np.median(each_ms):.1f} ms, slowest "
        f"{each_ms.max():.1f} ms, {np.mean(each_ms > 40):.0%} over 40 ms (target <= 40 ms)"
    )
    n_workers = workers or os.cpu_count() or 1
    children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    grid = TunedPyBullet(max_tuning_pushes=n_pushes, workers=n_workers)
    grid.fit(pushes)
    children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    grid_cpu = (children1.ru_utime + children1.ru_stime) - (children0.ru_utime + children0.ru_stime)
    print(
        f"PyBullet grid search, 125 combinations x {n_pushes} pushes, {n_workers} workers: "
        f"{grid.tuning_seconds_:.1f} s wall, {grid_cpu:.0f} s CPU in the workers "
        f"(target <= 300 s wall); chose restitution {grid.restitution_}, friction "
        f"{grid.friction_}, finger friction {grid.finger_friction_} (truth "
        f"{truth.restitution}, {truth.friction}, {truth.finger_friction})"
    )
    print(f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return {
        "rollout_s": rollout,
        "rollout_cpu_s": rollout_cpu,
        "rollout_median_s": float(np.median(each)),
        "rollout_max_s": float(np.max(each)),
        "grid_s": grid.tuning_seconds_,
        "grid_cpu_s": grid_cpu,
    }
