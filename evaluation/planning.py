"""The closed-loop planning benchmark: which model lets a planner push an object to a goal.

``python -m evaluation plan --object box --reality realistic --models PyBullet KDEF-GAq
LWPR-G Stationary oracle --preset quick`` fits each model on the same training pushes (the
P1 pushes of that object, collected as :mod:`evaluation.seeds` does), then lets a planner
(:class:`forward_models.planning.MPPI` by default) plan with it in the push-to-goal env
``push_envs/Push<Object>Goal-v0`` of that world, over the same seeded goals for every
model. ``oracle`` plans with the world's own physics (:class:`evaluation.oracle.TruePhysics`):
the ceiling; ``Stationary`` (the object never moves) is the floor.

An episode ends at success (the true object pose within the env's 2 cm and 15 degrees of
the goal: ``info["is_success"]``), when the env ends it, or after ``max_steps`` control
steps; its result is the success, the number of steps, the final position and yaw errors
of the true pose and the planner's wall time per control step. It writes
``out/plan/<preset>/<object>_<reality>_seed<k>/``:

- ``data.h5``: the training pushes (``_any`` in the folder name: ``--train-side any``);
- ``episodes/<model>__<i>__<key>.json`` and ``.npz`` (the actions and true object poses):
  one episode, written as soon as it ends; ``<key>`` hashes everything that produced it
  (the model's resolved hyperparameters, the planner's settings, the sizes, the world, the
  seeds), so a rerun skips what is done and a changed setting recomputes only its cells;
- ``plan.md`` / ``plan.csv``: per model the success rate with a 95% Wilson interval, the
  mean final errors with standard errors, and the planning time per control step;
- ``plan_pictures.png``: the first episode of each model, a strip of frames over the push
  with the goal drawn as a ghost.
"""

from __future__ import annotations

import csv
import json
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from evaluation.blocks import GROUPS, block
from evaluation.episodes import EpisodeResult, read_episode, run_episode
from evaluation.plan_pictures import plan_pictures
from evaluation.presets import NO_RESULT_SETTINGS, PRESETS, VARIANTS, model_settings, preset_named
from evaluation.store import Store, result_key
from forward_models.base import BaseForwardModel
from forward_models.metrics import DEFAULT_RANGE_MEASURE, standard_error
from push_envs import ENV_OF_OBJECT, GOAL_ENV_OF_OBJECT
from push_envs.cone import default_side, object_side
from push_envs.data import PushDataset, collect
from push_envs.objects import get as get_object

if TYPE_CHECKING:
    from forward_models import ForwardModel
    from forward_models.planning import RecedingHorizonAgent

__all__ = [
    "PLAN_PRESETS",
    "EpisodeResult",
    "PlanPreset",
    "PlanRun",
    "episode_seed",
    "plan_folder",
    "prepare_run",
    "produced_by_of",
    "run_plan",
]

PLANNERS = ("mppi", "cem")
_P1_SIZES = {
    exp.p1_object: PRESETS["paper"].size(exp)
    for exp in (block(name) for name in GROUPS["P1"])
    if exp.p1_object is not None
}
DEFAULT_MODELS = ("Stationary", "KDEF-GAq", "LWPR-G", "PyBullet", "Hybrid-GA", "PE-GA", "oracle")


@dataclass(frozen=True)
class PlanPreset:
    """Sizes and planner settings of a benchmark run.

    Attributes:
        n_train: training pushes (``None``: the paper's P1 size of the object).
        episodes: seeded goals per model.
        max_steps: control steps per episode at most (the env truncates at 150).
        planner: keyword arguments of the planner (horizon, candidates, iterations,
            ``replan_every``); what is not given keeps the planner's default.
        experiments_preset: the :data:`evaluation.presets.PRESETS` entry whose
            ``model_params`` the models get (the physics grid, LWPR's epochs).
    """

    n_train: int | None
    episodes: int
    max_steps: int = 150
    planner: dict[str, Any] = field(default_factory=dict)
    experiments_preset: str = "quick"


PLAN_PRESETS: dict[str, PlanPreset] = {
    "tiny": PlanPreset(
        6,
        1,
        max_steps=4,
        planner={"horizon": 4, "n_candidates": 8, "n_iterations": 1},
        experiments_preset="tiny",
    ),
    # replanning every 3 steps: the physics models cost ~1 s per optimisation on 2 cores
    "quick": PlanPreset(100, 10, planner={"replan_every": 3}),
    "paper": PlanPreset(None, 50, experiments_preset="paper"),
}


def episode_seed(seed: int, episode: int) -> int:
    """The env seed of goal ``episode`` of run ``seed`` (the same for every model)."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


def _model_params(label: str, preset: PlanPreset) -> tuple[str, dict[str, Any]]:
    """The registered name and hyperparameters of ``label`` in ``preset``."""
    return model_settings(label, PRESETS[preset.experiments_preset])


def _resolved(label: str, preset: PlanPreset) -> dict[str, Any]:
    """What defines the model ``label``: part of an episode's key (JSON-ready)."""
    import forward_models

    name, params = _model_params(label, preset)
    resolved = forward_models.registry.resolved_params(name, **params)
    for setting in NO_RESULT_SETTINGS:  # how the work is spread, not what it computes
        resolved.pop(setting, None)
    return json.loads(json.dumps({"name": name, **resolved}, default=repr))


def unfitted_model(label: str, preset: PlanPreset, workers: int) -> BaseForwardModel:
    """The unfitted model ``label`` (``"oracle"``: the world's own physics)."""
    import evaluation.oracle  # noqa: F401  (registers the "oracle" predictor)
    import forward_models

    name, params = _model_params(label, preset)
    model = forward_models.make(name, **params)
    if "workers" in model.get_params() and "workers" not in params:
        model.set_params(workers=workers)
    return model


def _fit(label: str, preset: PlanPreset, train: PushDataset, workers: int) -> BaseForwardModel:
    """The model ``label`` fitted on ``train``."""
    return unfitted_model(label, preset, workers).fit(train)


def make_planner(
    kind: str, model: ForwardModel, preset: PlanPreset, seed: int
) -> RecedingHorizonAgent:
    from forward_models.planning import CEM, MPPI

    planners: dict[str, Callable[..., RecedingHorizonAgent]] = {"mppi": MPPI, "cem": CEM}
    return planners[kind](model, seed=seed, **preset.planner)


def run_plan(
    obj: str = "box",
    reality: str = "realistic",
    models: Sequence[str] = DEFAULT_MODELS,
    *,
    preset: str | PlanPreset = "quick",
    planner: str = "mppi",
    episodes: int | None = None,
    seed: int = 0,
    train_side: str | None = None,
    out: str | Path = "results",
    workers: int = 2,
    pictures: bool = True,
    log: Callable[[str], object] = print,
) -> dict[str, list[EpisodeResult]]:
    """Plan with each model towards the same seeded goals; returns ``{model: results}``.

    Args:
        obj: a library object name (its goal env is ``push_envs/Push<Object>Goal-v0``).
        reality: ``"ideal"`` or ``"realistic"``.
        models: registered predictor names, :data:`evaluation.presets.VARIANTS`
            labels, or ``"oracle"`` (the world's own physics).
        preset: a :data:`PLAN_PRESETS` name or a :class:`PlanPreset`.
        planner: ``"mppi"`` or ``"cem"``.
        episodes: goals per model (default: the preset's).
        seed: seed of the training pushes and of the goals.
        train_side: the side the training pushes come from (a ``push_side``): ``None``,
            the P1 pushes' (forward for an L, front otherwise), or ``"any"`` (either side
            of the object, as the goals need).
        out: results folder (the run writes below ``out/plan/``).
        workers: processes for collection and the physics grid search.
        pictures: render the picture strip.
        log: where progress lines go.
    """
    import gymnasium as gym
    from tqdm import tqdm

    run = prepare_run(obj, reality, models, preset, planner, episodes, seed, train_side, out)
    name, settings, n_episodes, n_train, root = (
        run.preset,
        run.settings,
        run.episodes,
        run.n_train,
        run.root,
    )
    store = Store(root / "episodes")
    train = run.collect(workers)
    results: dict[str, list[EpisodeResult]] = {}
    trajectories: dict[str, dict[str, NDArray[np.float64]]] = {}
    env = gym.make(GOAL_ENV_OF_OBJECT[obj], reality=reality)
    try:
        for label in models:
            produced_by = produced_by_of(label, run, planner)
            key, produced_by = result_key(produced_by)
            rows: list[EpisodeResult] = []
            planner_obj = None
            bar = tqdm(range(n_episodes), desc=f"plan {label}", leave=False, disable=None)
            for i in bar:
                stem = f"{label}__{i}__{key}"
                stored = read_episode(store, stem, key)
                if stored is not None:
                    rows.append(stored)
                    continue
                if planner_obj is None:
                    t0 = time.perf_counter()
                    with warnings.catch_warnings():
                        # counted per candidate instead (unsupported_fraction)
                        warnings.simplefilter("ignore", RuntimeWarning)
                        model = _fit(label, settings, train, workers)
                    log(
                        f"  {label}: fitted on {n_train} pushes in {time.perf_counter() - t0:.1f} s"
                    )
                    planner_obj = make_planner(planner, model, settings, seed)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    row, trajectory = run_episode(
                        env, planner_obj, label, i, episode_seed(seed, i), settings.max_steps
                    )
                store.write_arrays(f"{stem}.npz", trajectory)  # the arrays first, the record last
                record = {"produced_by": produced_by, "result": asdict(row)}
                store.write_json(f"{stem}.json", record, key=key)
                rows.append(row)
                log(
                    f"  {label} episode {i}: {'success' if row.success else 'failure'} in "
                    f"{row.steps} steps, final error {1e3 * row.position_error:.0f} mm / "
                    f"{np.rad2deg(row.yaw_error):.0f} deg, {1e3 * row.seconds_per_step:.0f} ms/step"
                )
            results[label] = rows
            first = store.read_arrays(f"{label}__0__{key}.npz", what="episode file")
            assert first is not None  # episode 0 was read or written above
            trajectories[label] = first
    finally:
        env.close()
    _write_tables(results, root, f"Planning: {obj}, {reality}, {planner.upper()}, {name}")
    if pictures:
        firsts = {
            label: (r.success, r.steps, r.position_error, r.yaw_error)
            for label, (r, *_) in results.items()
        }
        plan_pictures(
            trajectories, firsts, obj, reality, episode_seed(seed, 0), root / "plan_pictures.png"
        )
    return results


@dataclass(frozen=True)
class PlanRun:
    """The checked settings of a planning run (:func:`prepare_run`).

    Attributes:
        obj, reality, seed, train_side: as :func:`run_plan` takes them (the side resolved).
        preset: the preset's name; settings: the preset.
        episodes: goals per model; n_train: training pushes; root: the run's folder.
    """

    obj: str
    reality: str
    seed: int
    train_side: str
    preset: str
    settings: PlanPreset
    episodes: int
    n_train: int
    root: Path

    def collect(self, workers: int) -> PushDataset:
        """The training pushes (collected into ``root/data.h5``, or read from it)."""
        return collect(
            ENV_OF_OBJECT[self.obj],
            self.n_train,
            seed=self.seed,
            path=self.root / "data.h5",
            workers=workers,
            progress=False,
            reality=self.reality,
            push_side=self.train_side,
        )


def prepare_run(
    obj: str,
    reality: str,
    models: Sequence[str],
    preset: str | PlanPreset,
    planner: str,
    episodes: int | None,
    seed: int,
    train_side: str | None,
    out: str | Path,
) -> PlanRun:
    """Check the settings of a planning run and resolve its sizes and folder.

    Raises:
        ValueError: an unknown object, reality, planner, preset or model, or fewer than
            one episode.
    """
    import evaluation.oracle  # noqa: F401  (registers the "oracle" predictor)
    import forward_models
    from push_envs import objects

    if obj not in ENV_OF_OBJECT:
        raise ValueError(f"unknown object {obj!r}; valid: {list(ENV_OF_OBJECT)}")
    objects.get(obj)
    if reality not in ("ideal", "realistic"):
        raise ValueError(f"unknown reality {reality!r}; valid: ['ideal', 'realistic']")
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; valid: {list(PLANNERS)}")
    name, settings = preset_named(preset, PLAN_PRESETS)
    known = {*forward_models.available(), *VARIANTS}
    unknown = [m for m in models if m not in known]
    if unknown:
        raise ValueError(f"unknown models {unknown}; valid: {sorted(known)}")
    n_episodes = settings.episodes if episodes is None else int(episodes)
    if n_episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {n_episodes}")
    side = _train_side(obj, train_side)
    return PlanRun(
        obj=obj,
        reality=reality,
        seed=seed,
        train_side=side,
        preset=name,
        settings=settings,
        episodes=n_episodes,
        n_train=settings.n_train or _P1_SIZES.get(obj, (400, 50))[0],
        root=plan_folder(out, name, obj, reality, seed, side),
    )


def produced_by_of(label: str, run: PlanRun, planner: str) -> dict[str, Any]:
    """What defines the episodes of model ``label`` in ``run`` (hashed into their keys)."""
    return {
        "model": _resolved(label, run.settings),
        "planner": planner,
        # a planner setting may be an object: its repr
        "planner_settings": json.loads(json.dumps(run.settings.planner, default=repr)),
        "max_steps": run.settings.max_steps,
        "object": run.obj,
        "object_digest": get_object(run.obj).digest(),
        "reality": run.reality,
        "n_train": run.n_train,
        "seed": run.seed,
        # the default (P1's front pushes) is left out: keys from before the option
        **({} if run.train_side == "front" else {"train_side": run.train_side}),
        # the range of the errors a model's fit selects its settings by
        "metric": {"range_measure": DEFAULT_RANGE_MEASURE},
    }


def _train_side(obj: str, train_side: str | None) -> str:
    """The ``push_side`` of ``obj``'s training pushes (``None``: its P1 pushes'), checked."""
    spec = get_object(obj)
    side = default_side(spec) if train_side is None else train_side
    object_side(spec, side)  # an unknown side, or forward for an object without one
    return side


def plan_folder(
    out: str | Path,
    preset: str,
    obj: str,
    reality: str,
    seed: int,
    train_side: str | None = None,
) -> Path:
    """The folder :func:`run_plan` writes into: ``out/plan/<preset>/<object>_<reality>_seed<k>``.

    A training side other than the front carries its name: ``..._<reality>_any_seed<k>``.
    """
    side = _train_side(obj, train_side)
    side = "" if side == "front" else f"_{side}"
    return Path(out) / "plan" / preset / f"{obj}_{reality}{side}_seed{seed}"


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """The 95% Wilson score interval of a success rate ``successes / n``."""
    from scipy.stats import binomtest

    ci = binomtest(successes, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    return float(np.mean(values)), standard_error(values)


SUMMARY_COLUMNS = (
    "episodes",
    "success",
    "success_low",
    "success_high",
    "position_error_mm",
    "position_error_se_mm",
    "yaw_error_deg",
    "yaw_error_se_deg",
    "ms_per_step",
    "unsupported_percent",
)
"""The columns of :func:`summarise`, as ``plan.csv`` and ``loop.csv`` name them."""


def summarise(rows: Sequence[EpisodeResult]) -> tuple[list[float], str]:
    """One set of episodes as :data:`SUMMARY_COLUMNS` values and as markdown table cells.

    The cells: success with its 95% Wilson interval, the final position and yaw errors
    (mean ± standard error), the planning time per control step (over all steps) and the
    share of unsupported candidate steps.
    """
    n = len(rows)
    k = sum(r.success for r in rows)
    low, high = wilson_interval(k, n)
    pos, pos_se = mean_se([1e3 * r.position_error for r in rows])
    yaw, yaw_se = mean_se([float(np.rad2deg(r.yaw_error)) for r in rows])
    total_steps = max(sum(r.steps for r in rows), 1)
    ms = 1e3 * sum(r.seconds_per_step * r.steps for r in rows) / total_steps
    unsupported = 100 * float(np.mean([r.unsupported_fraction for r in rows]))
    cells = (
        f"{100 * k / n:.0f}% [{100 * low:.0f}, {100 * high:.0f}] | {pos:.0f} ± {pos_se:.0f} mm "
        f"| {yaw:.1f} ± {yaw_se:.1f}° | {ms:.0f} ms | {unsupported:.1f}%"
    )
    return [n, k / n, low, high, pos, pos_se, yaw, yaw_se, ms, unsupported], cells


def _write_tables(results: dict[str, list[EpisodeResult]], root: Path, title: str) -> None:
    lines = [
        f"{title}: success rate (95% Wilson interval), final errors of the true pose "
        "(mean ± standard error over episodes), planning wall time per control step",
        "",
        "| model | episodes | success | final position error | final yaw error | "
        "planning per step | unsupported |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    table = []
    for label, rows in results.items():
        values, cells = summarise(rows)
        table.append([label, *values])
        lines.append(f"| {label} | {len(rows)} | {cells} |")
    (root / "plan.md").write_text("\n".join(lines) + "\n")
    with open(root / "plan.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["model", *SUMMARY_COLUMNS])
        writer.writerows(table)
