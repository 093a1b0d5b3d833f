"""Speed figures of KDEF (``bench_kdef``; the CLI is ``python -m forward_models bench kdef``).

KDEF-GAEq is fitted on ``n_pushes`` x 150-step polyflap pushes (``recorded`` simulated
pushes repeated, as :func:`forward_models.bench.bench_features` does), about 100k kernels
per factor at 700 pushes. Reported: fit time, kernels per factor, the time of one
prediction step at batch 1, the amortised time per rollout-step at batch 64 (also with
every expert in the product, ``contact_weighting="product"``: the cost in a novel action),
a 150-step rollout and the tuned-PyBullet rollout of the same push, the three
differential-evolution implementations on the same step problems (compiled batch DE,
numpy batch DE, one SciPy ``differential_evolution`` per query), and the peak memory
(``resource.getrusage`` maximum resident set size).
"""

from __future__ import annotations

import functools
import resource
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.kde.model import _KernelModel
from push_envs.data import PushDataset, collect

TARGETS = {"batch1_ms": 10.0, "batch64_ms_per_rollout_step": 2.0, "peak_gb": 2.0}


def _time(fn: Callable[[], object], repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_kdef(
    n_pushes: int = 700, recorded: int = 50, name: str = "KDEF-GAEq", seed: int = 0
) -> dict[str, float]:
    """Print and return the speed figures of ``name`` (see the module docstring)."""
    import forward_models

    base = collect("PushPolyflap-v0", recorded, seed=seed, progress=False, workers=2)
    repeats = -(-n_pushes // recorded)
    big = PushDataset((base.episodes * repeats)[:n_pushes])
    figures: dict[str, float] = {}
    print(f"{name}: {n_pushes} pushes x 150 steps ({recorded} recorded polyflap pushes repeated)")

    t0 = time.perf_counter()
    model = forward_models.make(name)
    if not isinstance(model, _KernelModel):
        raise ValueError(f"{name} is not a KDE or KDEF variant")
    model.fit(big)
    figures["fit_s"] = time.perf_counter() - t0
    sizes = {k: len(v) for k, v in model._kernel_sets().items()}
    print(f"  fit {figures['fit_s']:.1f} s (incl. G/A/E features); kernels per factor {sizes}")

    touched = [(e, e.first_contact) for e in base if e.first_contact is not None][:64]
    while len(touched) < 64:
        touched = touched + touched
    eps = [e for e, _ in touched[:64]]
    t_mid = np.array([min(t0 + 40, e.n_steps - 1) for e, t0 in touched[:64]])
    b = np.stack([e.object_poses[t] for e, t in zip(eps, t_mid, strict=True)])
    a = np.stack([e.finger_poses[t] for e, t in zip(eps, t_mid, strict=True)])
    a1 = np.stack([e.finger_poses[t + 1] for e, t in zip(eps, t_mid, strict=True)])
    obj = base.obj
    warnings.simplefilter("ignore", RuntimeWarning)

    def step_times(m: BaseForwardModel) -> tuple[float, float]:
        """Seconds of one ``predict_step`` at batch 1 and at batch 64 (after a warm-up)."""
        m.predict_step(b[:2], a[:2], a1[:2], random_state=0)  # compile / warm up
        one = _time(lambda: m.predict_step(b[:1], a[:1], a1[:1], random_state=0), 10)
        return one, _time(lambda: m.predict_step(b, a, a1, random_state=0), 3)

    one, many = step_times(model)
    figures["batch1_ms"] = 1e3 * one
    figures["batch64_ms_per_rollout_step"] = 1e3 * many / 64
    print(
        f"  one step: batch 1 {1e3 * one:.2f} ms (target <= {TARGETS['batch1_ms']:g}); "
        f"batch 64 {1e3 * many:.1f} ms = {1e3 * many / 64:.2f} ms per rollout-step "
        f"(target <= {TARGETS['batch64_ms_per_rollout_step']:g})"
    )

    # inside the data the contact experts complement the global one and mostly stay out;
    # with every expert in the product (a novel action, or contact_weighting="product")
    one_all, many_all = step_times(forward_models.make(name, contact_weighting="product").fit(big))
    figures["product_batch1_ms"] = 1e3 * one_all
    figures["product_batch64_ms_per_rollout_step"] = 1e3 * many_all / 64
    print(
        f"    every expert in the product: batch 1 {1e3 * one_all:.2f} ms; batch 64 "
        f"{1e3 * many_all / 64:.2f} ms per rollout-step"
    )

    from forward_models.contacts import step_information

    si_one = _time(
        lambda: step_information(
            obj,
            b[:1],
            a[:1],
            a1[:1],
            info=model.info,
            config=model._config(),
            points=model._points(obj),
        ),
        10,
    )
    figures["step_information_batch1_ms"] = 1e3 * si_one
    print(f"    of which contacts.step_information (shared code) at batch 1: {1e3 * si_one:.2f} ms")

    ep = eps[0]
    t0 = time.perf_counter()
    model.predict_rollout(ep.object_poses[0], ep.finger_poses, random_state=0)
    figures["rollout_150_s"] = time.perf_counter() - t0
    print(f"  one 150-step rollout (batch 1): {figures['rollout_150_s']:.2f} s")
    from forward_models.bench import engine_at_nominal_physics

    physics = engine_at_nominal_physics(base)
    physics.predict_rollout(ep.object_poses[0], ep.finger_poses)  # scene and shapes
    seconds = _time(lambda: physics.predict_rollout(ep.object_poses[0], ep.finger_poses), 3)
    figures["pybullet_rollout_150_s"] = seconds
    print(f"  the same push, tuned PyBullet rollout: {seconds:.3f} s")

    # the optimisers alone, on the identical step problem of the 64 queries
    from forward_models.kde.density import kind_of
    from forward_models.kde.optimise import (
        batch_differential_evolution,
        numba_differential_evolution,
        scipy_differential_evolution,
    )
    from forward_models.kde.step import draw, project, step_objective

    si = step_information(
        obj, b, a, a1, info=model.info, config=model._config(), points=model._points(obj)
    )
    prob = model._problem(model._factors(si, 64), 64)
    objective = step_objective(model.param_, prob)
    pop = draw(model.param_, prob, model.population, np.random.default_rng(0))
    options: dict[str, Any] = {"generations": model.generations, "crossover": model.crossover}
    kind = kind_of(model.param_)

    def run(variant: str, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
        rng = np.random.default_rng(0)
        idx = np.arange(n)
        if variant == "numba":
            sub = prob.rows(np.arange(len(prob.counts)) < n).kernel_args
            fit = log_product(pop[:n], *sub, kind)  # type: ignore[call-arg]  # numba dispatcher
            return numba_differential_evolution(pop[:n], fit, sub, kind, rng, **options)
        de = batch_differential_evolution if variant == "numpy" else scipy_differential_evolution
        return de(
            lambda i, c: objective(idx[i], c),
            pop[:n],
            rng,
            project=functools.partial(project, model.param_),
            **options,
        )

    from forward_models.kde.density import log_product

    for variant in ("numba", "numpy", "scipy"):
        seconds = _time(functools.partial(run, variant, 64), 3)
        seconds_one = _time(functools.partial(run, variant, 1), 5)
        best = run(variant, 64)[1].max(axis=1).mean()
        figures[f"de_{variant}_ms_per_query_batch64"] = 1e3 * seconds / 64
        figures[f"de_{variant}_ms_batch1"] = 1e3 * seconds_one
        print(
            f"  DE {variant:5s} alone: {1e3 * seconds / 64:6.2f} ms per query at batch 64, "
            f"{1e3 * seconds_one:6.2f} ms at batch 1; mean best log-density {best:.3f}"
        )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2  # kB -> GB
    figures["peak_gb"] = peak
    print(f"  peak resident memory {peak:.2f} GB (target <= {TARGETS['peak_gb']:g})")
    return figures


if __name__ == "__main__":
    bench_kdef()
