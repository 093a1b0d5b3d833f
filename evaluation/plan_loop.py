"""The planning benchmark with learning rounds: every model learns from its own pushes.

``python -m evaluation plan --object box --rounds 3 --episodes-per-round 10 ...`` runs
:func:`evaluation.closed_loop.learn_by_planning` for each model on the benchmark's
training pushes and goals (:mod:`evaluation.planning`): round 0 is the plain benchmark,
each further round adds the episodes the model's planner made towards seeded training
goals and refits (the engine re-tunes, the oracle refits trivially). Every round is scored
on the benchmark's held-out goals. It writes, beside ``plan.md``, in the run's folder:

- ``loop/<model>/round<r>/``: the episodes (resumable, as the plain benchmark's), and
  ``loop/<model>/data_round<r>.h5``: the training set of round ``r``;
- ``loop.md`` / ``loop.csv``: per model and round the training pushes, the success rate
  on the held-out goals with a 95% Wilson interval, the final errors, the planning
  time per control step and the share of candidate steps the model could not support;
- ``learning_curve.png``: success against training pushes, one line per model, with the
  95% intervals;
- ``loop_pictures.png``: each model's first held-out episode of the last round.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from evaluation.closed_loop import LoopResult, check_count, learn_by_planning
from evaluation.plan_pictures import plan_pictures
from evaluation.planning import (
    DEFAULT_MODELS,
    SUMMARY_COLUMNS,
    PlanPreset,
    episode_seed,
    make_planner,
    prepare_run,
    produced_by_of,
    summarise,
    unfitted_model,
    wilson_interval,
)
from evaluation.store import Store
from push_envs import GOAL_ENV_OF_OBJECT

__all__ = ["learning_curve_plot", "run_plan_loop"]


def run_plan_loop(
    obj: str = "box",
    reality: str = "realistic",
    models: Sequence[str] = DEFAULT_MODELS,
    *,
    rounds: int,
    episodes_per_round: int,
    preset: str | PlanPreset = "quick",
    planner: str = "mppi",
    episodes: int | None = None,
    seed: int = 0,
    train_side: str | None = None,
    out: str | Path = "results",
    workers: int = 2,
    pictures: bool = True,
    log: Callable[[str], object] = print,
) -> dict[str, LoopResult]:
    """Learning rounds for each model; returns ``{model: LoopResult}``.

    Args:
        obj: a library object name.
        reality: ``"ideal"`` or ``"realistic"``.
        models: predictor names, variant labels or ``"oracle"``.
        rounds: learning rounds after round 0 (at least 1).
        episodes_per_round: training episodes each round adds (at least 1).
        preset: a :data:`~evaluation.planning.PLAN_PRESETS` name or a preset.
        planner: ``"mppi"`` or ``"cem"``.
        episodes: held-out goals every round is scored on (default: the preset's).
        seed: seed of the training pushes, the held-out and the training goals.
        train_side: the side of round 0's pushes (as :func:`~evaluation.planning.run_plan`).
        out: results folder (the run writes below ``out/plan/``).
        workers: processes for collection and the physics grid search.
        pictures: render the picture strip of the last round.
        log: where progress lines go.

    Raises:
        ValueError: before anything runs, for a count below 1 or what
            :func:`~evaluation.planning.prepare_run` refuses.
    """
    import gymnasium as gym

    rounds = check_count(rounds, "rounds")
    episodes_per_round = check_count(episodes_per_round, "episodes_per_round")
    run = prepare_run(obj, reality, models, preset, planner, episodes, seed, train_side, out)
    train = run.collect(workers)
    heldout = [episode_seed(seed, i) for i in range(run.episodes)]
    store = Store(run.root / "loop")
    results: dict[str, LoopResult] = {}
    env = gym.make(GOAL_ENV_OF_OBJECT[obj], reality=reality)
    try:
        for label in models:
            results[label] = learn_by_planning(
                unfitted_model(label, run.settings, workers),
                train,
                env,
                rounds=rounds,
                episodes_per_round=episodes_per_round,
                heldout_seeds=heldout,
                planner=lambda m: make_planner(planner, m, run.settings, seed),
                max_steps=run.settings.max_steps,
                seed=seed,
                store=store,
                settings=produced_by_of(label, run, planner),
                label=label,
                log=log,
            )
    finally:
        env.close()
    title = (
        f"Learning by planning: {obj}, {reality}, {planner.upper()}, {run.preset}, "
        f"{episodes_per_round} episodes per round, {run.episodes} held-out goals"
    )
    write_loop_tables(results, run.root, title)
    learning_curve_plot(results, run.root / "learning_curve.png", title)
    if pictures:
        last = {label: r.rounds[-1].heldout[0] for label, r in results.items()}
        plan_pictures(
            {label: r.last_trajectory for label, r in results.items()},
            {k: (r.success, r.steps, r.position_error, r.yaw_error) for k, r in last.items()},
            obj,
            reality,
            heldout[0],
            run.root / "loop_pictures.png",
        )
    return results


def write_loop_tables(results: Mapping[str, LoopResult], root: Path, title: str) -> None:
    """``loop.md`` and ``loop.csv``: one row per model and round."""
    lines = [
        f"{title}: success rate on the held-out goals (95% Wilson interval), final errors of "
        "the true pose (mean ± standard error over episodes), planning wall time per "
        "control step",
        "",
        "| model | round | training pushes | success | final position error | "
        "final yaw error | planning per step | unsupported |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    table = []
    for label, result in results.items():
        for rnd in result.rounds:
            values, cells = summarise(rnd.heldout)
            table.append([label, rnd.round, rnd.n_pushes, *values, rnd.fit_seconds])
            lines.append(f"| {label} | {rnd.round} | {rnd.n_pushes} | {cells} |")
    (root / "loop.md").write_text("\n".join(lines) + "\n")
    with open(root / "loop.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["model", "round", "training_pushes", *SUMMARY_COLUMNS, "fit_seconds"])
        writer.writerows(table)


def learning_curve_plot(results: Mapping[str, LoopResult], path: Path, title: str) -> Path:
    """Success on the held-out goals against training pushes, one line per model."""
    from evaluation.figure_style import new_figure, save

    fig = new_figure(6.4, 4.2)
    ax = fig.add_subplot()
    sizes = [rnd.n_pushes for result in results.values() for rnd in result.rounds]
    step = 0.012 * (max(sizes) - min(sizes) or 1)  # lines side by side, not on top
    for j, (label, result) in enumerate(results.items()):
        x = np.array([rnd.n_pushes for rnd in result.rounds]) + step * (j - (len(results) - 1) / 2)
        k = [sum(r.success for r in rnd.heldout) for rnd in result.rounds]
        n = [len(rnd.heldout) for rnd in result.rounds]
        rate = np.array(k) / np.array(n)
        low, high = np.array([wilson_interval(a, b) for a, b in zip(k, n, strict=True)]).T
        ax.errorbar(
            x,
            100 * rate,
            yerr=100 * np.array([rate - low, high - rate]),
            marker="o",
            capsize=3,
            label=label,
        )
    ax.set_xlabel("training pushes (the P1 pushes, then the planner's own episodes)")
    ax.set_ylabel("held-out goals reached (%)")
    ax.set_ylim(-3, 103)
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=8)
    return save(fig, path)
