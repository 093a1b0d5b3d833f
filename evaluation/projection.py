"""How long a preset takes: time one fold of each predictor, project the whole grid.

``python -m evaluation project --preset paper`` collects one sample block's pushes (the
P1 box by default), fits and rolls out fold 0 of each of the preset's predictors on it,
and projects the wall time of the full grid on ``--workers`` processes. The predictors
are timed as the runner's jobs run: on ``--workers`` processes at once, one thread each,
so that every time includes what sharing the machine costs (the workers share its
memory bandwidth, and a large LWPR table does not fit in a core's cache):

- each predictor is fitted twice: as configured (choosing its hyperparameters on held-out
  pushes, as fold 0 of a P1 block does) and with that choice fixed (as the other folds
  and the blocks that reuse it do);
- a job's fitting time scales with its training pushes, its prediction time with its
  test pushes (linear, measured from the sample's sizes); a tuned engine's fitting is
  taken as constant (it tunes on at most ``max_tuning_pushes`` pushes);
- a predictor a block has that the sample did not time is projected with the mean of
  its algorithm's timed predictors (KDE, KDEF, LWPR);
- collection is projected from the sample's measured seconds per push (0 if its
  pushes were on disk already: then run with a fresh ``--out``);
- the total is the sum of every job's projection divided by the workers (the jobs are
  independent and many more than the workers).

It prints one line per timed predictor and a table per block, and writes
``projection.md`` beside the run's results, with ``projection.json`` (the same figures,
the day and the workers), which the run's ``timing.md`` puts beside what the jobs took.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from evaluation.blocks import ENGINE, EXPERIMENTS, block
from evaluation.data import collect_block, fold0
from evaluation.grid import cell_key
from evaluation.jobs import JobSpec, build
from evaluation.presets import (
    PRESETS,
    fold_indices,
    job_params,
    model_settings,
    pool_size,
)
from push_envs.files import atomic_write

__all__ = ["project", "time_predictor"]


def _algorithm(label: str) -> str:
    return label.split("-")[0]


def project(
    preset: str = "paper",
    *,
    sample: str = "P1-box",
    out: str | Path = "results",
    workers: int = 2,
    models: Sequence[str] | None = None,
    log: Callable[[str], object] = print,
) -> dict[str, Any]:
    """Time fold 0 of each predictor on ``sample`` and project ``preset``'s wall time.

    Args:
        preset: a :data:`evaluation.presets.PRESETS` name.
        sample: the block timed (a cross-validated P1 block).
        out: the results directory (the sample's pushes go where the run puts them).
        workers: processes of the projected run (and of the sample's collection).
        models: time only these labels (default: every label of the sample block).
        log: where progress lines go.

    Returns:
        ``{"fit": {label: s}, "fit_reusing": {label: s}, "predict": {label: s},
        "collect_per_push": s,
        "blocks": {block: s}, "collection": s, "total": s}`` (seconds; ``total`` on
        ``workers`` processes).
    """
    from evaluation.executors import LocalExecutor, single_thread

    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid: {list(PRESETS)}")
    spec = PRESETS[preset]
    exp = block(sample)
    root = Path(out) / preset
    data_dir = root / "seed0" / "data"
    t0 = time.perf_counter()
    data = collect_block(exp, spec, data_dir, 0, workers)
    n_pool = pool_size(spec, exp)
    per_push = (time.perf_counter() - t0) * workers / n_pool
    sample_train, sample_test = fold0(data, spec, exp)
    sizes = (len(sample_train), len(sample_test))
    fit: dict[str, float] = {}
    fixed: dict[str, float] = {}
    predict: dict[str, float] = {}
    labels = [m for m in spec.models_of(exp) if models is None or m in models]
    if workers == 1:
        single_thread()  # as each job of the runner's pool runs
    # the slowest first, so that no long job starts last
    order = sorted(labels, key=lambda m: _algorithm(m) not in ("LWPR", ENGINE))
    jobs = [(label, preset, sample, str(data_dir)) for label in order]
    for outcome in LocalExecutor(workers).run(time_predictor, jobs):
        label = order[outcome.position]
        if outcome.error is not None:
            raise RuntimeError(f"timing {label} failed:\n{outcome.trace}") from outcome.error
        fit[label], fixed[label], predict[label] = outcome.value
        log(
            f"  {label:12s} fit {fit[label]:7.1f} s (reusing a choice {fixed[label]:6.1f} s)"
            f"  predict {predict[label]:6.1f} s"
        )
    fit, fixed, predict = ({m: d[m] for m in labels} for d in (fit, fixed, predict))
    blocks: dict[str, float] = {}
    collection = 0.0
    for name, other in EXPERIMENTS.items():
        n_train, n_test = spec.size(other)
        folds = spec.folds_of(other)
        if other.data is None:
            collection += per_push * pool_size(spec, other)
        if folds > 1:
            fold_train = len(fold_indices(spec, other, 0)[0])
            fold_test = pool_size(spec, other) // folds
        else:
            fold_train, fold_test = n_train, n_test
        seconds = 0.0
        for label in spec.models_of(other):
            f, p = _timed(label, fit, predict)
            g, _ = _timed(label, fixed, predict)
            if f is None or p is None or g is None:
                continue
            how = cell_key(other, spec, 0, label)[1]["selection"]
            grows = not model_settings(label, spec)[0] == ENGINE
            scale = fold_train / sizes[0] if grows else 1.0
            job_predict = p * fold_test / sizes[1]
            if other.curve:  # reuses the P1 box's choice at every size
                choice = g if isinstance(how, dict) else f
                seconds += sum(
                    choice * (n / sizes[0] if grows else 1.0) + job_predict
                    for n in (*spec.curve, fold_train)
                )
            elif how == "fold 0":
                seconds += f * scale + (folds - 1) * g * scale + folds * job_predict
            elif isinstance(how, dict):
                seconds += folds * (g * scale + job_predict)
            else:
                seconds += folds * (f * scale + job_predict)
        blocks[name] = seconds
    total = (sum(blocks.values()) + collection) / workers
    result = {
        "fit": fit,
        "fit_reusing": fixed,
        "predict": predict,
        "collect_per_push": per_push,
        "blocks": blocks,
        "collection": collection,
        "total": total,
    }
    _write(root / "projection.md", preset, sample, sizes, workers, result)
    from evaluation.timing import PROJECTION_FILE, today

    record = {**result, "workers": workers, "sample": sample, "day": today()}
    with atomic_write(root / PROJECTION_FILE) as tmp:
        tmp.write_text(json.dumps(record, indent=1) + "\n")
    log(f"projected wall time of the {preset} preset on {workers} workers: {total / 3600:.1f} h")
    return result


def time_predictor(
    label: str, preset: str, sample: str, data_dir: str
) -> tuple[float, float, float]:
    """Seconds of one predictor's fold 0 of ``sample``: ``(fit, fit_reusing, predict)``.

    ``fit`` chooses the hyperparameters on held-out pushes as configured, ``fit_reusing``
    fits with that choice fixed, ``predict`` rolls out the fold's test pushes. The
    block's pushes are read from ``data_dir``, where :func:`project` collected them.
    """
    spec, exp = PRESETS[preset], block(sample)
    train, test = fold0(collect_block(exp, spec, Path(data_dir), 0, 1), spec, exp)
    pose0 = np.stack([e.object_poses[0] for e in test])
    finger = test.stack("finger_poses")
    registered, params = job_params(label, spec, exp, workers=1)
    model = build(JobSpec(label, registered, params))[0]
    with warnings.catch_warnings():  # kept-still counts: the run's table shows them
        warnings.simplefilter("ignore", RuntimeWarning)
        t = time.perf_counter()
        model.fit(train)
        fit = time.perf_counter() - t
        t = time.perf_counter()
        model.predict_rollout(pose0, finger, obj=test.obj, random_state=0)
        predict = time.perf_counter() - t
        chosen = dict(model.selected_params_)
        fixed = fit
        if chosen:  # the fit of a job that reuses the choice
            reuse = build(JobSpec(label, registered, {**params, **chosen}))[0]
            t = time.perf_counter()
            reuse.fit(train)
            fixed = time.perf_counter() - t
    return fit, fixed, predict


def _timed(
    label: str, fit: Mapping[str, float], predict: Mapping[str, float]
) -> tuple[float | None, float | None]:
    """A label's sample times, or its algorithm's mean (``None``: nothing like it timed)."""
    if label in fit:
        return fit[label], predict[label]
    alike = [m for m in fit if _algorithm(m) == _algorithm(label)]
    if not alike:
        return None, None
    return float(np.mean([fit[m] for m in alike])), float(np.mean([predict[m] for m in alike]))


def _write(
    path: Path,
    preset: str,
    sample: str,
    sizes: tuple[int, int],
    workers: int,
    result: Mapping[str, Any],
) -> None:
    lines = [
        f"# Projected wall time of the {preset} preset",
        "",
        f"Timed: fold 0 of {sample} ({sizes[0]} training, {sizes[1]} test pushes), on "
        f"{workers} processes at once, one thread per job; projected linearly in each "
        "job's training and test pushes.",
        "",
        "| predictor | fit, choosing (s) | fit, reusing a choice (s) | predict (s) |",
        "| --- | --- | --- | --- |",
        *(
            f"| {m} | {result['fit'][m]:.1f} | {result['fit_reusing'][m]:.1f} | "
            f"{result['predict'][m]:.1f} |"
            for m in result["fit"]
        ),
        "",
        "| block | projected job seconds |",
        "| --- | --- |",
        *(f"| {b} | {s:.0f} |" for b, s in result["blocks"].items()),
        f"| collection | {result['collection']:.0f} |",
        "",
        f"Total on {workers} workers: {result['total'] / 3600:.2f} h.",
    ]
    path.write_text("\n".join(lines) + "\n")
