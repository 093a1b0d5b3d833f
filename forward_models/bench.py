"""Speed figures of the forward models (``python -m forward_models bench``)."""

from __future__ import annotations

import time

from forward_models.features import training_transitions
from push_envs.data import PushDataset, collect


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
