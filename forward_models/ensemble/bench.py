"""Speed figures of the probabilistic ensemble (``python -m forward_models.ensemble.bench``).

``PE-GA`` (or another variant) is fitted on ``n_pushes`` realistic box pushes on one core
(torch on one thread). Reported: the fit time (features included) and its epochs, one
prediction step at batch 1 and the time per rollout-step at batch 64, split into the G/A/E
features (:func:`forward_models.contacts.step_information` and the Euler encoding) and the
network, for the point estimate (every member) and a sampled step (one member per row),
and whole 64-push rollouts.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from forward_models.ensemble.model import ProbabilisticEnsemble
from push_envs.data import collect

__all__ = ["TARGETS", "bench_ensemble"]

TARGETS = {"fit_s": 60.0, "batch64_ms_per_rollout_step": 0.05}


def _time(fn: Callable[[], object], repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_ensemble(
    n_pushes: int = 400, name: str = "PE-GA", seed: int = 0, **params: object
) -> dict[str, float]:
    """Print and return the speed figures of ``name`` (see the module docstring).

    Args:
        n_pushes: realistic box pushes to fit on (collected with ``seed``).
        name: ``"PE-G"``, ``"PE-GA"`` or ``"PE-GAE"``.
        seed: collection seed.
        **params: other hyperparameters of the model.
    """
    import forward_models

    pushes = collect("PushBox-v0", n_pushes, seed=seed, progress=False, reality="realistic")
    model = forward_models.make(name, threads=1, **params)
    if not isinstance(model, ProbabilisticEnsemble):
        raise ValueError(f"{name} is not a probabilistic ensemble")
    t0 = time.perf_counter()
    model.fit(pushes)
    figures = {"fit_s": time.perf_counter() - t0, "epochs": float(model.epochs_)}
    print(
        f"{name} ({model.n_members} x {model.layers} x {model.hidden}): fit on {n_pushes} "
        f"realistic box pushes ({model.n_transitions_} transitions) {figures['fit_s']:.1f} s, "
        f"{model.epochs_} epochs (target <= {TARGETS['fit_s']:g} s)"
    )

    touched = [e for e in pushes if e.first_contact is not None][:64]
    touched = (touched * (-(-64 // len(touched))))[:64]
    t_mid = [min(int(e.first_contact or 0) + 40, e.n_steps - 1) for e in touched]
    b = np.stack([e.object_poses[t] for e, t in zip(touched, t_mid, strict=True)])
    a = np.stack([e.finger_poses[t] for e, t in zip(touched, t_mid, strict=True)])
    a1 = np.stack([e.finger_poses[t + 1] for e, t in zip(touched, t_mid, strict=True)])
    obj, rng = pushes.obj, np.random.default_rng(0)
    members = rng.integers(model.n_members, size=64)
    X = model._features(obj, b, a, a1)
    for n in (1, 64):
        step = _time(lambda: model.predict_step(b[:n], a[:n], a1[:n]), 20)  # noqa: B023
        features = _time(lambda: model._features(obj, b[:n], a[:n], a1[:n]), 20)  # noqa: B023
        network = _time(lambda: model.ensemble_.mean_prediction(X[:n]), 20)  # noqa: B023
        sampled = _time(
            lambda: model._motion_step(b[:n], a[:n], a1[:n], obj, rng, members[:n]),  # noqa: B023
            20,
        )
        one = model.ensemble_.predict_members
        sampled_net = _time(lambda: one(X[:n], members[:n]), 20)  # noqa: B023
        key = "batch1_ms" if n == 1 else "batch64_ms_per_rollout_step"
        figures[key] = 1e3 * step / n
        figures[f"{key}_features"] = 1e3 * features / n
        figures[f"{key}_network"] = 1e3 * network / n
        figures[f"{key}_sampled"] = 1e3 * sampled / n
        figures[f"{key}_sampled_network"] = 1e3 * sampled_net / n
        unit = "ms" if n == 1 else "ms per rollout-step"
        print(
            f"  step at batch {n}: {1e3 * step / n:.3f} {unit} (features "
            f"{1e3 * features / n:.3f}, network {1e3 * network / n:.3f}); sampled "
            f"{1e3 * sampled / n:.3f} (network {1e3 * sampled_net / n:.3f})"
        )
    print(
        f"  (target at batch 64: <= {TARGETS['batch64_ms_per_rollout_step']:g} ms per rollout-step)"
    )

    pose0 = np.stack([e.object_poses[0] for e in touched])
    finger = np.stack([e.finger_poses for e in touched])
    steps = 64 * (finger.shape[1] - 1)
    point = _time(lambda: model.predict_rollout(pose0, finger), 2)
    drawn = _time(lambda: model.predict_rollout(pose0, finger, n_samples=4, random_state=0), 1)
    figures["rollout64_ms_per_rollout_step"] = 1e3 * point / steps
    figures["rollout64x4_ms_per_rollout_step"] = 1e3 * drawn / (4 * steps)
    print(
        f"  64 rollouts of {finger.shape[1] - 1} steps (contact gating included): "
        f"{1e3 * point / steps:.3f} ms per rollout-step; 4 samples each "
        f"{1e3 * drawn / (4 * steps):.3f}"
    )
    return figures


def main(argv: list[str] | None = None) -> int:
    """``python -m forward_models.ensemble.bench [--pushes N] [--name PE-GA]``."""
    parser = argparse.ArgumentParser(prog="python -m forward_models.ensemble.bench")
    parser.add_argument("--pushes", type=int, default=400)
    parser.add_argument("--name", default="PE-GA", choices=["PE-G", "PE-GA", "PE-GAE"])
    args = parser.parse_args(argv)
    bench_ensemble(args.pushes, args.name)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
