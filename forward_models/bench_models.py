"""Fit time, rollout-step time and peak memory of predictors side by side.

``python -m forward_models bench models`` fits each named predictor on the same realistic
box pushes and times, on one core, a planner's query: rollouts of ``horizon`` steps from
the first finger-object contact of held-out pushes, one at a time and ``batch`` at once.
Every figure of a run is measured in that run, so the ratios between predictors hold on
the machine they were measured on. The engine-based predictors are fitted with the box's
own surface parameters as one-point grids: their fit time leaves out the grid search,
which is the engine's and the same for all of them (``python -m forward_models bench
pybullet`` times it).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from forward_models.features import first_contact_index
from push_envs.data import PushDataset, collect
from push_envs.memory import PeakMemory

__all__ = ["DEFAULT_BENCH_MODELS", "bench_models", "planning_windows"]

DEFAULT_BENCH_MODELS = ("KDEF-GAq", "PyBullet", "Hybrid-G", "Hybrid-GA", "PE-G", "PE-GA")


@contextlib.contextmanager
def one_core() -> Iterator[None]:
    """Run the block on this process's first allowed core (where the OS lets it)."""
    if not hasattr(os, "sched_getaffinity"):
        yield
        return
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(before)})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def planning_windows(pushes: PushDataset, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Start poses ``(B, 7)`` and finger windows ``(B, horizon+1, 7)`` from each first contact."""
    starts, fingers = [], []
    for ep in pushes:
        t0 = first_contact_index(ep)
        if t0 is None or t0 + horizon >= len(ep.finger_poses):
            continue
        starts.append(ep.object_poses[t0])
        fingers.append(ep.finger_poses[t0 : t0 + horizon + 1])
    return np.stack(starts), np.stack(fingers)


def _settings(name: str, pushes: PushDataset) -> dict[str, Any]:
    import forward_models

    cls = forward_models.registry.spec(name).cls
    if not issubclass(cls, forward_models.TunedPyBullet):
        return {}
    obj = pushes.obj
    return {
        "restitution_grid": [obj.restitution],
        "friction_grid": [obj.friction],
        "finger_friction_grid": [obj.finger_friction],
        "max_tuning_pushes": 1,
        "workers": 1,
    }


def bench_models(
    names: Sequence[str] = DEFAULT_BENCH_MODELS,
    *,
    n_pushes: int = 400,
    batch: int = 64,
    horizon: int = 15,
    repeats: int = 3,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """Fit and time ``names`` on ``n_pushes`` realistic box pushes (one core).

    Returns:
        ``{name: {"fit_s", "fit_peak_mb", "step_ms_1", "step_ms_batch"}}``: fit seconds,
        peak resident memory while fitting (MB), and milliseconds per rollout per step
        at batch 1 and at ``batch`` (the median of ``repeats``).
    """
    import forward_models

    unknown = [n for n in names if n not in forward_models.available()]
    if unknown:
        raise ValueError(f"unknown predictors {unknown}; valid: {forward_models.available()}")
    data = collect(
        "PushBox-v0", n_pushes + batch, seed=seed, reality="realistic", progress=False, workers=2
    )
    train = data.subset(range(n_pushes))
    pose0, finger = planning_windows(data.subset(range(n_pushes, n_pushes + batch)), horizon)
    print(
        f"{n_pushes} realistic box pushes; rollouts of {horizon} steps from first contact, "
        f"batch 1 and {len(pose0)}; one core, median of {repeats}"
    )
    print(
        f"{'predictor':10s} {'fit':>9s} {'fit peak':>9s} {'ms/step b=1':>12s} {'ms/step/rollout b=' + str(len(pose0)):>22s}"
    )
    figures = {}
    with one_core():
        for name in names:
            model = forward_models.make(name, **_settings(name, train))
            with PeakMemory() as memory:
                t0 = time.perf_counter()
                model.fit(train)
                fit_s = time.perf_counter() - t0
            model.predict_rollout(pose0[:1], finger[:1])  # warm: scenes, compiled kernels
            one = _median_seconds(model, pose0[:1], finger[:1], repeats)
            many = _median_seconds(model, pose0, finger, repeats)
            row = {
                "fit_s": fit_s,
                "fit_peak_mb": memory.peak_mb,
                "step_ms_1": 1e3 * one / horizon,
                "step_ms_batch": 1e3 * many / (horizon * len(pose0)),
            }
            figures[name] = row
            print(
                f"{name:10s} {row['fit_s']:8.1f}s {row['fit_peak_mb']:7.0f}MB "
                f"{row['step_ms_1']:12.3f} {row['step_ms_batch']:22.4f}"
            )
    return figures


def _median_seconds(model: Any, pose0: np.ndarray, finger: np.ndarray, repeats: int) -> float:
    """Median wall time of ``model.predict_rollout(pose0, finger)`` over ``repeats`` calls."""
    import warnings

    times = []
    for _ in range(repeats):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # kept-still warnings: not what is timed
            t0 = time.perf_counter()
            model.predict_rollout(pose0, finger)
            times.append(time.perf_counter() - t0)
    return float(np.median(times))
