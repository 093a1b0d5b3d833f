"""P1, P2 and P3.A over several collection seeds: the figures of a quality claim.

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

``python -m evaluation seeds --experiment P2|P3 --reality realistic`` does the same for a
transfer experiment (:data:`TRANSFERS`): the training pushes of seed ``k`` come from one
collection, the test pushes from another (seed ``TEST_SEED_OFFSET + k``), into
``out/<experiment>_<reality>_<n_train>x<n_test>/``.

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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from evaluation.metrics import normalised_error
from evaluation.results import ResultRow, kept_still_fraction, read_score, write_score
from push_envs import ENV_OF_OBJECT, objects
from push_envs.data import PushDataset, collect

__all__ = ["P1_SIZES", "TRANSFERS", "Transfer", "run_seeds", "run_transfer_seeds"]


P1_SIZES = {"polyflap": (700, 90), "box": (400, 50), "cylinder": (200, 25)}
"""The paper's P1 training / test sizes per object."""


@dataclass(frozen=True)
class Transfer:
    """A transfer experiment: training pushes of one kind, test pushes of another."""

    title: str
    train_object: str
    test_object: str
    train_kwargs: dict[str, Any] = field(default_factory=dict)
    test_kwargs: dict[str, Any] = field(default_factory=dict)


TRANSFERS: dict[str, Transfer] = {
    "P2": Transfer(
        "P2 action transfer: polyflap (L), base side -> other side",
        "polyflap",
        "polyflap",
        {"push_side": "back"},
        {"push_side": "front"},
    ),
    "P3": Transfer("P3.A shape transfer: polyflap (L) -> box", "polyflap", "box"),
}
"""The transfer experiments ``run_transfer_seeds`` knows (the paper's P2 and P3.A)."""

TEST_SEED_OFFSET = 10_000
"""The test pushes of seed ``k`` are collected with seed ``TEST_SEED_OFFSET + k``."""

DEFAULT_MODELS = ("Stationary", "KDEF-GAq", "KDEF-GAEq", "LWPR-G", "PyBullet", "oracle")


def _params(label: str) -> dict[str, object]:
    """The hyperparameters ``label`` resolves to (all but ``workers``): part of a score's key."""
    if label == "oracle":
        return {}
    import forward_models

    params = forward_models.registry.resolved_params(label)
    params.pop("workers", None)  # processes: no part of the result
    return json.loads(json.dumps(params, default=repr))


def _score(
    label: str, train: PushDataset, test: PushDataset, workers: int, experiment: str = "P1"
) -> ResultRow:
    import forward_models
    from evaluation.oracle import oracle_rollouts

    pose0 = np.stack([ep.object_poses[0] for ep in test])
    finger = test.stack("finger_poses")
    t0 = time.perf_counter()
    still = 0.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        if label == "oracle":
            predicted = oracle_rollouts(test)
        else:
            model = forward_models.make(label)
            if "workers" in model.get_params():
                model.set_params(workers=workers)
            model.fit(train)
            predicted, info = model.predict_rollout(
                pose0, finger, obj=test.obj, random_state=0, return_info=True
            )
            still = kept_still_fraction(info, predicted)
    result = normalised_error(
        test.stack("object_poses_true"), predicted, obj=test.obj, finger_poses=finger
    )
    return ResultRow.from_error(
        experiment,
        label,
        result,
        seconds=time.perf_counter() - t0,
        kept_still_fraction=still,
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

    def data(seed: int, folder: Path) -> tuple[PushDataset, PushDataset]:
        pushes = collect(
            ENV_OF_OBJECT[obj],
            n_train + n_test,
            seed=seed,
            path=folder / "data.h5",
            workers=workers,
            progress=False,
            reality=reality,
        )
        return pushes.split(n_train)

    title = f"P1 {obj}, {reality}, {n_train} / {n_test} pushes"
    settings = {"reality": reality, "sizes": [n_train, n_test]}
    return _run("P1", title, root, seeds, models, data, settings, workers, log)


def run_transfer_seeds(
    experiment: str,
    reality: str,
    seeds: Sequence[int],
    *,
    n_train: int = 400,
    n_test: int = 50,
    models: Sequence[str] = DEFAULT_MODELS,
    out: str | Path = "results/seeds",
    workers: int = 2,
    log: Callable[[str], object] = print,
) -> dict[str, dict[int, ResultRow]]:
    """Score ``models`` on a transfer experiment (:data:`TRANSFERS`) for each seed.

    As :func:`run_seeds`, with the training pushes of seed ``k`` collected with seed ``k``
    and the test pushes (another side, another object) with seed ``TEST_SEED_OFFSET + k``.
    """
    if experiment not in TRANSFERS:
        raise ValueError(f"unknown experiment {experiment!r}; valid: {list(TRANSFERS)}")
    spec = TRANSFERS[experiment]
    root = Path(out) / f"{experiment}_{reality}_{n_train}x{n_test}"

    def data(seed: int, folder: Path) -> tuple[PushDataset, PushDataset]:
        sets = []
        for name, obj, n, kwargs, seed_k in (
            ("train", spec.train_object, n_train, spec.train_kwargs, seed),
            ("test", spec.test_object, n_test, spec.test_kwargs, TEST_SEED_OFFSET + seed),
        ):
            sets.append(
                collect(
                    ENV_OF_OBJECT[obj],
                    n,
                    seed=seed_k,
                    path=folder / f"{name}.h5",
                    workers=workers,
                    progress=False,
                    reality=reality,
                    **kwargs,
                )
            )
        return sets[0], sets[1]

    title = f"{spec.title}, {reality}, {n_train} / {n_test} pushes"
    settings = {"reality": reality, "sizes": [n_train, n_test], "transfer": asdict(spec)}
    return _run(experiment, title, root, seeds, models, data, settings, workers, log)


def _run(
    experiment: str,
    title: str,
    root: Path,
    seeds: Sequence[int],
    models: Sequence[str],
    data: Callable[[int, Path], tuple[PushDataset, PushDataset]],
    settings: dict[str, Any],
    workers: int,
    log: Callable[[str], object],
) -> dict[str, dict[int, ResultRow]]:
    rows: dict[str, dict[int, ResultRow]] = {label: {} for label in models}
    for seed in seeds:
        folder = root / f"seed{seed}"
        folder.mkdir(parents=True, exist_ok=True)
        train, test = data(seed, folder)
        for label in models:
            produced_by = {"label": label, "seed": seed, **settings, "params": _params(label)}
            key = hashlib.sha256(json.dumps(produced_by, sort_keys=True).encode()).hexdigest()
            path = folder / f"{label}__{key[:12]}.json"
            if path.exists():
                rows[label][seed] = read_score(path)[0]
                continue
            row = _score(label, train, test, workers, experiment)
            write_score(path, row, key=key[:12], produced_by=produced_by)
            rows[label][seed] = row
            log(f"  {title} seed {seed} {label:10s} E_norm {row.norm:.3f} +/- {row.norm_se:.3f}")
    _write_table(rows, seeds, root, title)
    return rows


def _write_table(
    rows: dict[str, dict[int, ResultRow]], seeds: Sequence[int], root: Path, title: str
) -> None:
    head = " | ".join(f"seed {s}" for s in seeds)
    lines = [
        f"{title}: E_av^norm per collection seed, mean ± standard error over seeds",
        "",
        f"| predictor | {head} | mean | finger inside | table > 3 mm | kept still |",
        "| --- |" + " --- |" * (len(seeds) + 4),
    ]
    for label, by_seed in rows.items():
        norms = np.array([by_seed[s].norm for s in seeds])
        se = norms.std(ddof=1) / np.sqrt(len(norms)) if len(norms) > 1 else 0.0
        inside = np.mean([by_seed[s].finger_inside_fraction for s in seeds])
        table = np.mean([by_seed[s].table_penetration_fraction for s in seeds])
        still = np.mean([by_seed[s].kept_still_fraction for s in seeds])  # NaN: not recorded
        cells = " | ".join(f"{v:.3f}" for v in norms)
        lines.append(
            f"| {label} | {cells} | {norms.mean():.3f} ± {se:.3f} | {100 * inside:.1f}% | "
            f"{100 * table:.1f}% | {'-' if np.isnan(still) else f'{100 * still:.1f}%'} |"
        )
    (root / "table.md").write_text("\n".join(lines) + "\n")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``seeds`` subcommand of ``python -m evaluation``."""
    cmd = sub.add_parser(
        "seeds", help="P1 of one object, or a transfer experiment, over several collection seeds"
    )
    cmd.add_argument(
        "--experiment",
        default="P1",
        choices=["P1", *TRANSFERS],
        help="P1 of --object (default), P2 (polyflap, base side -> other side) or P3 "
        "(polyflap -> box)",
    )
    cmd.add_argument("--object", default="box", choices=list(ENV_OF_OBJECT), help="P1's object")
    cmd.add_argument("--reality", default="realistic", choices=["ideal", "realistic"])
    cmd.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    cmd.add_argument(
        "--train", type=int, help="training pushes (default: the paper's P1 size; P2/P3: 400)"
    )
    cmd.add_argument(
        "--test", type=int, help="test pushes (default: the paper's P1 size; P2/P3: 50)"
    )
    cmd.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS))
    cmd.add_argument("--out", default="results/seeds", help="results folder")
    cmd.add_argument("--workers", type=int, default=2, help="processes (collection, tuning)")


def main(args: argparse.Namespace) -> None:
    """Run the ``seeds`` subcommand and print its table."""
    common = {"models": args.models, "out": args.out, "workers": args.workers}
    if args.experiment == "P1":
        n_train, n_test = P1_SIZES.get(args.object, (400, 50))
        n_train, n_test = args.train or n_train, args.test or n_test
        run_seeds(args.object, args.reality, args.seeds, n_train=n_train, n_test=n_test, **common)
        name = args.object
    else:
        n_train, n_test = args.train or 400, args.test or 50
        run_transfer_seeds(
            args.experiment, args.reality, args.seeds, n_train=n_train, n_test=n_test, **common
        )
        name = args.experiment
    print((Path(args.out) / f"{name}_{args.reality}_{n_train}x{n_test}" / "table.md").read_text())
