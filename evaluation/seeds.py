"""P1 (action interpolation) over several collection seeds: the figures of a quality claim.

``python -m evaluation seeds --object box --reality realistic --seeds 0 1 2`` collects, for
each seed, ``n_train + n_test`` pushes of one object (the first ``n_train`` train, the rest
test), fits each predictor on the training pushes, rolls it out over the test pushes and
scores it against the true poses (:func:`evaluation.metrics.normalised_error`); the oracle
row re-simulates the test pushes with the world's own physics (:mod:`evaluation.oracle`).
It writes ``out/<object>_<reality>_<n_train>x<n_test>/``:

- ``seed<k>/data.h5`` and ``seed<k>/<label>__<key>.json``: the pushes and one score per
  predictor, written as soon as known (a rerun skips what is done; ``key`` is a hash of
  the predictor's resolved hyperparameters, the sizes, the world and the seed, so a
  changed default recomputes);
- ``table.md``: per predictor the E_av^norm of every seed, their mean and standard error
  over seeds, and the mean finger-inside and table-penetration fractions.

Every choice a predictor makes (the bandwidth scale, ``init_D``, the physics grid) is made
inside its ``fit`` on the training pushes; the test pushes are only scored.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from evaluation.metrics import normalised_error
from evaluation.results import ResultRow, read_score, write_score
from push_envs import ENV_OF_OBJECT, objects
from push_envs.data import PushDataset, collect

__all__ = ["P1_SIZES", "run_seeds"]


P1_SIZES = {"polyflap": (700, 90), "box": (400, 50), "cylinder": (200, 25)}
"""The paper's P1 training / test sizes per object."""

DEFAULT_MODELS = ("Stationary", "KDEF-GAq", "KDEF-GAEq", "LWPR-G", "PyBullet", "oracle")


def _params(label: str) -> dict[str, object]:
    """The hyperparameters ``label`` resolves to (all but ``workers``): part of a score's key."""
    if label == "oracle":
        return {}
    import forward_models

    params = forward_models.registry.resolved_params(label)
    params.pop("workers", None)  # processes: no part of the result
    return json.loads(json.dumps(params, default=repr))


def _score(label: str, train: PushDataset, test: PushDataset, workers: int) -> ResultRow:
    import forward_models
    from evaluation.oracle import oracle_rollouts

    pose0 = np.stack([ep.object_poses[0] for ep in test])
    finger = test.stack("finger_poses")
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        if label == "oracle":
            predicted = oracle_rollouts(test)
        else:
            model = forward_models.make(label)
            if "workers" in model.get_params():
                model.set_params(workers=workers)
            predicted = model.fit(train).predict_rollout(pose0, finger, random_state=0)
    result = normalised_error(
        test.stack("object_poses_true"), predicted, obj=test.obj, finger_poses=finger
    )
    return ResultRow.from_error(
        "P1",
        label,
        result,
        seconds=time.perf_counter() - t0,
        warnings=[str(w.message) for w in caught],
    )


def run_seeds(
    obj: str,
    reality: str,
    seeds: Sequence[int],
    *,
    n_train: int | None = None,
    n_test: int | None = None,
    models: Sequence[str] = DEFAULT_MODELS,
    out: str | Path = "results/seeds",
    workers: int = 2,
    log: Callable[[str], object] = print,
) -> dict[str, dict[int, ResultRow]]:
    """Score ``models`` on P1 of ``obj`` in ``reality`` for each collection seed.

    Args:
        obj: a library object name (its push environment collects the pushes).
        reality: ``"ideal"`` or ``"realistic"``.
        seeds: collection seeds.
        n_train: training pushes (default: the paper's P1 size, :data:`P1_SIZES`).
        n_test: test pushes (default: the paper's).
        models: registered predictor names, or ``"oracle"``.
        out: results folder.
        workers: processes for collection and the physics grid search.
        log: where progress lines go.

    Returns:
        ``{label: {seed: row}}``; ``table.md`` is written beside the scores.
    """
    if obj not in ENV_OF_OBJECT:
        raise ValueError(f"unknown object {obj!r}; valid: {list(ENV_OF_OBJECT)}")
    objects.get(obj)
    default = P1_SIZES.get(obj, (400, 50))
    n_train = default[0] if n_train is None else n_train
    n_test = default[1] if n_test is None else n_test
    root = Path(out) / f"{obj}_{reality}_{n_train}x{n_test}"
    rows: dict[str, dict[int, ResultRow]] = {label: {} for label in models}
    for seed in seeds:
        folder = root / f"seed{seed}"
        folder.mkdir(parents=True, exist_ok=True)
        data = collect(
            ENV_OF_OBJECT[obj],
            n_train + n_test,
            seed=seed,
            path=folder / "data.h5",
            workers=workers,
            progress=False,
            reality=reality,
        )
        train, test = data.split(n_train)
        for label in models:
            produced_by = {
                "label": label,
                "seed": seed,
                "sizes": [n_train, n_test],
                "reality": reality,
                "params": _params(label),
            }
            key = hashlib.sha256(json.dumps(produced_by, sort_keys=True).encode()).hexdigest()
            path = folder / f"{label}__{key[:12]}.json"
            if path.exists():
                rows[label][seed] = read_score(path)[0]
                continue
            row = _score(label, train, test, workers)
            write_score(path, row, key=key[:12], produced_by=produced_by)
            rows[label][seed] = row
            log(
                f"  {obj} {reality} seed {seed} {label:10s} E_norm {row.norm:.3f} +/- {row.norm_se:.3f}"
            )
    _write_table(rows, seeds, root, f"P1 {obj}, {reality}, {n_train} / {n_test} pushes")
    return rows


def _write_table(
    rows: dict[str, dict[int, ResultRow]], seeds: Sequence[int], root: Path, title: str
) -> None:
    head = " | ".join(f"seed {s}" for s in seeds)
    lines = [
        f"{title}: E_av^norm per collection seed, mean ± standard error over seeds",
        "",
        f"| predictor | {head} | mean | finger inside | table > 3 mm |",
        "| --- |" + " --- |" * (len(seeds) + 3),
    ]
    for label, by_seed in rows.items():
        norms = np.array([by_seed[s].norm for s in seeds])
        se = norms.std(ddof=1) / np.sqrt(len(norms)) if len(norms) > 1 else 0.0
        inside = np.mean([by_seed[s].finger_inside_fraction for s in seeds])
        table = np.mean([by_seed[s].table_penetration_fraction for s in seeds])
        cells = " | ".join(f"{v:.3f}" for v in norms)
        lines.append(
            f"| {label} | {cells} | {norms.mean():.3f} ± {se:.3f} | {100 * inside:.1f}% | "
            f"{100 * table:.1f}% |"
        )
    (root / "table.md").write_text("\n".join(lines) + "\n")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``seeds`` subcommand of ``python -m evaluation``."""
    cmd = sub.add_parser("seeds", help="P1 of one object over several collection seeds")
    cmd.add_argument("--object", default="box", choices=list(ENV_OF_OBJECT))
    cmd.add_argument("--reality", default="realistic", choices=["ideal", "realistic"])
    cmd.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    cmd.add_argument("--train", type=int, help="training pushes (default: the paper's P1 size)")
    cmd.add_argument("--test", type=int, help="test pushes (default: the paper's P1 size)")
    cmd.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS))
    cmd.add_argument("--out", default="results/seeds", help="results folder")
    cmd.add_argument("--workers", type=int, default=2, help="processes (collection, tuning)")


def main(args: argparse.Namespace) -> None:
    """Run the ``seeds`` subcommand and print its table."""
    run_seeds(
        args.object,
        args.reality,
        args.seeds,
        n_train=args.train,
        n_test=args.test,
        models=args.models,
        out=args.out,
        workers=args.workers,
    )
    sizes = P1_SIZES.get(args.object, (400, 50))
    n_train = args.train or sizes[0]
    n_test = args.test or sizes[1]
    print(
        (
            Path(args.out) / f"{args.object}_{args.reality}_{n_train}x{n_test}" / "table.md"
        ).read_text()
    )
