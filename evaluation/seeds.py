"""P1, P2 and P3.A over several collection seeds: the figures of a quality claim.

A seeds study is a preset over collection seeds: for each seed ``k`` the runner's grid
(:func:`evaluation.runner.run_grid`) fits every predictor on one block's training pushes
and scores it on its test pushes, at the paper's sizes and without folds (the first
``n_train`` pushes of a P1 pool train, the next ``n_test`` test; a transfer block's test
pushes are their own collection), each predictor choosing its hyperparameters on held-out
pushes of its own training set. ``python -m evaluation seeds --experiment P1-box --reality
realistic --seeds 0 1 2`` writes ``out/<block>_<reality>_<n_train>x<n_test>/``:

- ``seed<k>/data/*.h5`` and ``seed<k>/scores/``: the pushes and the results store of seed
  ``k`` (:class:`evaluation.store.Store`; a rerun reuses what is done, a changed setting
  recomputes);
- ``table.md``: per predictor the E_av^norm of every seed, their mean and standard error
  over seeds (:func:`evaluation.results.mean_over_seeds`), and the mean finger-inside,
  table-penetration and kept-still fractions.

The block is one of the catalogue's (``P1-polyflap``, ``P1-box``, ``P1-cylinder``, ``P2``,
``P3``), in the world asked for: in the ideal world the tuned engine is the world, and its
row checks its tuning.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from evaluation.blocks import IDEAL, REALISTIC, Experiment, block
from evaluation.data import collect_block, terrain_of
from evaluation.executors import make_executor
from evaluation.folder_lock import holding
from evaluation.grid import Cell, cells_of
from evaluation.presets import PRESETS, Preset, check_preset
from evaluation.results import ResultRow, mean_over_seeds
from evaluation.runner import JOB_WORKERS, run_grid
from evaluation.store import Store

__all__ = ["DEFAULT_MODELS", "EXPERIMENTS", "default_sizes", "run_seeds", "seeds_block"]

EXPERIMENTS = ("P1-polyflap", "P1-box", "P1-cylinder", "P2", "P3")
"""The blocks a seeds study runs: P1 per object, P2 and P3.A."""

DEFAULT_MODELS = (
    "Stationary",
    "KDEF-GAq",
    "KDEF-GAEq",
    "LWPR-G",
    "PyBullet",
    "Hybrid-G",
    "Hybrid-GA",
    "PE-GA",
    "oracle",
)
_TRANSFER_SIZES = (400, 50)


def default_sizes(experiment: str) -> tuple[int, int]:
    """``(n_train, n_test)`` of a seeds study of ``experiment``.

    The paper preset's P1 sizes for a P1 block,
    400 / 50 for the transfers.
    """
    if block(experiment).group == "P1":
        return PRESETS["paper"].size(block(experiment))
    return _TRANSFER_SIZES


def seeds_block(experiment: str, reality: str) -> Experiment:
    """The catalogue block ``experiment`` with its pushes recorded in ``reality``.

    Raises:
        ValueError: for a block a seeds study does not run, or an unknown world.
    """
    if experiment not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {experiment!r}; valid: {list(EXPERIMENTS)}")
    if reality not in (REALISTIC, IDEAL):
        raise ValueError(f"unknown reality {reality!r}; valid: {[REALISTIC, IDEAL]}")
    base = block(experiment)
    if base.world == reality:
        return base
    return replace(
        base,
        subtitle=base.subtitle.replace(f"{base.world} world", f"{reality} world"),
        train_kwargs={**base.train_kwargs, "reality": reality},
        test_kwargs={**base.test_kwargs, "reality": reality},
    )


def run_seeds(
    experiment: str,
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
    """Score ``models`` on ``experiment`` in ``reality`` for each collection seed.

    Args:
        experiment: a block of :data:`EXPERIMENTS`.
        reality: ``"ideal"`` or ``"realistic"``.
        seeds: collection seeds (training pushes seed ``k``, a transfer's test pushes
            ``k + 1``, as the runner collects them).
        n_train: training pushes (default: :func:`default_sizes`).
        n_test: test pushes (default: :func:`default_sizes`).
        models: predictor labels (registered names, ``"oracle"``).
        out: results folder.
        workers: processes for collection and the jobs.
        log: where progress lines go.

    Returns:
        ``{label: {seed: row}}``; ``table.md`` is written beside the seeds' folders.

    Raises:
        ValueError: for an unknown experiment, world or predictor, or no seed, before
            any push is collected.
    """
    exp = seeds_block(experiment, reality)
    default = default_sizes(experiment)
    n_train = default[0] if n_train is None else int(n_train)
    n_test = default[1] if n_test is None else int(n_test)
    if not seeds:
        raise ValueError("give at least one seed")
    # each fits on its own training pushes; in the ideal world the engine's row checks it
    preset = Preset(n_train, n_test, tuple(models), reuse_selection=False, ideal_engine=True)
    check_preset(preset)
    root = Path(out) / f"{experiment}_{reality}_{n_train}x{n_test}"
    executor = make_executor("local", workers=workers)
    rows: dict[str, dict[int, ResultRow]] = {label: {} for label in preset.models_of(exp)}
    for seed in seeds:
        folder = root / f"seed{seed}"
        with holding(folder, log, what=f"the seeds study of {exp.name}, seed {seed}"):
            data = collect_block(exp, preset, folder / "data", seed, workers)
            terrain_of(data.test)
            cells = cells_of(exp, preset, seed, JOB_WORKERS, data)
            store = Store(folder / "scores")
            run_grid(cells, {exp.name: data}, store, executor, _no_source, log)
        for cell in cells:
            if cell.row is None:
                raise RuntimeError(f"{exp.name} seed {seed} {cell.label} failed: {cell.error}")
            rows[cell.label][seed] = cell.row
            row = cell.row
            log(
                f"  {exp.name} seed {seed} {cell.label:10s} E_norm {row.norm:.3f} +/- {row.norm_se:.3f}"
            )
    title = f"{exp.heading}, {n_train} / {n_test} pushes"
    _write_table(rows, seeds, root, title)
    return rows


def _no_source(name: str) -> list[Cell]:
    raise AssertionError(f"a seeds study reuses no other block's selection ({name})")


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
    means = {r.model: r for r in mean_over_seeds(rows)}
    for label, by_seed in rows.items():
        mean = means[label]
        cells = " | ".join(f"{by_seed[s].norm:.3f}" for s in seeds)
        still = mean.kept_still_fraction
        lines.append(
            f"| {label} | {cells} | {mean.norm:.3f} ± {mean.norm_se:.3f} | "
            f"{100 * mean.finger_inside_fraction:.1f}% | "
            f"{100 * mean.table_penetration_fraction:.1f}% | "
            f"{'-' if np.isnan(still) else f'{100 * still:.1f}%'} |"
        )
    (root / "table.md").write_text("\n".join(lines) + "\n")
