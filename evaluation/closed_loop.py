"""Learning by planning: a model refitted on the pushes its own planner makes.

:func:`learn_by_planning` closes the model-based-RL loop (plan, act, add the transitions,
refit, repeat; as PETS and mbrl-lib do) around any forward model, planner and goal env:

- round 0 fits the model on the given pushes and scores its planner on held-out goals;
- each round ``r = 1..K`` plans ``episodes_per_round`` episodes towards *training* goals
  with the model of round ``r - 1``, appends the executed episodes to the training set
  (the finger poses, the observed and true object poses and the contacts, as the env
  records them), refits on the grown set and scores the new model on the same held-out
  goals, which no round trains on.

With a ``store`` every episode is written as soon as it ends, keyed by everything that
produced it (:func:`evaluation.store.result_key`): a rerun reads what is done and resumes
at the first missing episode, and a model is refitted only once all of its round's
episodes are stored, so it never sees a half-collected round. Each round's training set is
also written as ``data_round<r>.h5`` (:mod:`push_envs.data.hdf5`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from evaluation.episodes import (
    EpisodeResult,
    episode_push,
    goal_context,
    read_episode,
    run_episode,
)
from evaluation.store import Store, result_key
from push_envs.data import PushDataset, PushEpisode

if TYPE_CHECKING:
    import gymnasium as gym

    from forward_models import ForwardModel
    from forward_models.planning import RecedingHorizonAgent

__all__ = [
    "EpisodeResult",
    "LoopResult",
    "RoundResult",
    "dataset_digest",
    "learn_by_planning",
    "training_goal_seeds",
]

Planner = Callable[["ForwardModel"], "RecedingHorizonAgent"]
Refit = Callable[[PushDataset], "ForwardModel"]


def training_goal_seeds(seed: int, rounds: int, episodes_per_round: int) -> list[list[int]]:
    """The env seeds ``[round][episode]`` of the training goals of rounds ``1..rounds``.

    They come from ``SeedSequence([seed, round, episode, 1])``: a round's goals do not
    depend on the number of rounds, so a loop can be extended, and they are a stream apart
    from the benchmark's held-out goals (``SeedSequence([seed, episode])``).
    """
    return [
        [
            int(np.random.SeedSequence([seed, r, e, 1]).generate_state(1)[0])
            for e in range(episodes_per_round)
        ]
        for r in range(1, rounds + 1)
    ]


def dataset_digest(dataset: PushDataset) -> str:
    """A short hash of the pushes of ``dataset`` (their poses, contacts and contexts)."""
    h = hashlib.sha256()
    for ep in dataset:
        h.update(json.dumps(ep.context.settings(), sort_keys=True).encode())
        h.update(ep.context.obj.digest().encode())
        for field in ("finger_poses", "object_poses", "contacts"):
            h.update(np.ascontiguousarray(getattr(ep, field)).tobytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class RoundResult:
    """One round of the loop.

    Attributes:
        round: 0 for the model fitted on the given pushes.
        n_pushes: training pushes the round's model was fitted on.
        heldout: its episodes towards the held-out goals.
        training: the episodes this round added (planned with the previous round's model;
            empty in round 0).
        fit_seconds: wall time of the round's fit (``nan`` when every episode was stored).
    """

    round: int
    n_pushes: int
    heldout: tuple[EpisodeResult, ...]
    training: tuple[EpisodeResult, ...]
    fit_seconds: float = float("nan")

    @property
    def success_rate(self) -> float:
        """The share of held-out goals reached."""
        return float(np.mean([r.success for r in self.heldout]))


@dataclass(frozen=True)
class LoopResult:
    """What :func:`learn_by_planning` returns.

    Attributes:
        rounds: round 0 to ``K``.
        dataset: the final training set (the given pushes, then every added episode).
        last_trajectory: the arrays of the last round's first held-out episode
            (:func:`run_episode`'s), for a picture.
    """

    rounds: tuple[RoundResult, ...]
    dataset: PushDataset
    last_trajectory: dict[str, NDArray[Any]]


def check_count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer of at least 1, got {value!r}")
    return int(value)


def _refitter(model: ForwardModel | Refit) -> Refit:
    """``fit(dataset) -> fitted model``: a clone of ``model`` fitted, or ``model`` itself."""
    from forward_models.base import clone

    if hasattr(model, "get_params") and hasattr(model, "fit"):
        template = model
        return lambda dataset: clone(template).fit(dataset)  # type: ignore[type-var]
    if callable(model) and not hasattr(model, "predict_rollout"):
        return model
    raise ValueError(
        f"cannot refit {type(model).__name__}: give a model with get_params() and fit() "
        "(it is cloned and refitted each round) or a function fit(dataset) -> fitted model"
    )


def _settings(model: ForwardModel | Refit, given: Mapping[str, Any] | None) -> dict[str, Any]:
    """What defines the model (part of the keys), JSON-ready."""
    if given is None:
        if not hasattr(model, "get_params"):
            raise ValueError("a store needs settings= that define the fit function's model")
        given = {"class": type(model).__qualname__, **model.get_params()}
    return json.loads(json.dumps(dict(given), sort_keys=True, default=repr))


def learn_by_planning(
    model: ForwardModel | Refit,
    train: PushDataset,
    env: gym.Env[Any, Any],
    *,
    rounds: int,
    episodes_per_round: int,
    heldout_seeds: Sequence[int],
    training_seeds: Sequence[Sequence[int]] | None = None,
    planner: Planner | None = None,
    max_steps: int = 150,
    seed: int = 0,
    store: Store | str | Path | None = None,
    settings: Mapping[str, Any] | None = None,
    label: str = "model",
    log: Callable[[str], object] = print,
) -> LoopResult:
    """Plan, add the executed episodes to the training set, refit; ``rounds`` times.

    Args:
        model: a forward model whose hyperparameters are cloned and refitted each round
            (fitted or not), or a function ``fit(dataset) -> fitted model``.
        train: the pushes of round 0 (at least one).
        env: a push-to-goal env of the training pushes' object
            (``gym.make("push_envs/PushBoxGoal-v0", ...)``); it is reset, not closed.
        rounds: learning rounds ``K`` (at least 1); the result has rounds ``0..K``.
        episodes_per_round: training episodes planned in each round (at least 1).
        heldout_seeds: env seeds of the held-out goals every round is scored on.
        training_seeds: ``(K, episodes_per_round)`` env seeds of the training goals
            (default :func:`training_goal_seeds` of ``seed``).
        planner: ``planner(fitted model) -> agent`` (default: MPPI seeded with ``seed``).
        max_steps: control steps per episode at most.
        seed: the seed of the default training goals and planner.
        store: a folder (or :class:`~evaluation.store.Store`) to keep the episodes and
            datasets in and resume from; ``None`` keeps nothing.
        settings: JSON-able settings that define the model and planner, for the keys
            (default: the model's class and ``get_params()``; needed for a function).
        label: the model's name in the results and file names.
        log: where progress lines go.

    A model whose ``learns_from_pushes`` is false (``Stationary``, the oracle: more pushes
    cannot change it) is fitted once; it plans every round's training episodes, and its
    later rounds' held-out results are round 0's, which they would repeat.

    Raises:
        ValueError: before any episode runs, for a count below 1, training seeds of
            another shape or overlapping the held-out ones, no held-out goals, an empty
            training set or one of another object than the env's, or a model that cannot
            be refitted.
    """
    rounds = check_count(rounds, "rounds")
    episodes_per_round = check_count(episodes_per_round, "episodes_per_round")
    max_steps = check_count(max_steps, "max_steps")
    heldout = [int(s) for s in heldout_seeds]
    if not heldout:
        raise ValueError("heldout_seeds is empty: the rounds need goals to be scored on")
    seeds = (
        training_goal_seeds(seed, rounds, episodes_per_round)
        if training_seeds is None
        else [[int(s) for s in row] for row in training_seeds]
    )
    if len(seeds) != rounds or any(len(row) != episodes_per_round for row in seeds):
        shape = [len(row) for row in seeds]
        raise ValueError(
            f"training_seeds must hold {rounds} rounds of {episodes_per_round} seeds, "
            f"got rounds of {shape}"
        )
    overlap = sorted({s for row in seeds for s in row} & set(heldout))
    if overlap:
        raise ValueError(
            f"training goals overlap the held-out ones (env seeds {overlap[:5]}): "
            "held-out goals must never be trained on"
        )
    if not isinstance(train, PushDataset) or len(train) == 0:
        raise ValueError("train must be a non-empty PushDataset (the pushes of round 0)")
    context = goal_context(env)
    if train.obj.name != context.obj.name or train.obj.digest() != context.obj.digest():
        raise ValueError(
            f"the training pushes are of {train.obj.name!r} ({train.obj.digest()}), the env "
            f"pushes {context.obj.name!r} ({context.obj.digest()}): not the same object"
        )
    # the training set's own object: a dataset of one object holds one ObjectSpec
    context = dataclasses.replace(context, obj=train.obj)
    refit = _refitter(model)
    # a model that more pushes cannot change is fitted once: every round plans with it and
    # its held-out episodes are round 0's (the same model, goals and planner seed)
    learns = bool(getattr(model, "learns_from_pushes", True))
    first: ForwardModel | None = None
    make_planner = planner or _default_planner(seed)
    keep = None if store is None else store if isinstance(store, Store) else Store(store)
    base_key = {
        "model": _settings(model, settings) if keep is not None else None,
        "train": dataset_digest(train),
        "env": _env_settings(env),
        "max_steps": max_steps,
    }

    results: list[RoundResult] = []
    added: list[PushEpisode] = []
    pending: tuple[EpisodeResult, ...] = ()  # the episodes that grew this round's set
    trajectory: dict[str, NDArray[Any]] = {}
    for r in range(rounds + 1):
        dataset = PushDataset((*train.episodes, *added))
        model_key, _ = result_key({**base_key, "training_seeds": seeds[:r]})
        runs = _Episodes(keep, label, r, model_key, env, max_steps, log)
        fit_seconds = float("nan")
        if r > 0 and not learns:
            if r < rounds and runs.missing(seeds[r], "train"):
                first = refit(train) if first is None else first  # round 0 was on disk
                runs.agent = make_planner(first)
        elif runs.missing(heldout, "heldout") or (r < rounds and runs.missing(seeds[r], "train")):
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                # counted per candidate instead (unsupported_fraction)
                warnings.simplefilter("ignore", RuntimeWarning)
                fitted = refit(dataset)
            fit_seconds = time.perf_counter() - t0
            log(f"  {label} round {r}: fitted on {len(dataset)} pushes in {fit_seconds:.1f} s")
            runs.agent, first = make_planner(fitted), fitted
        if keep is not None:
            _write_dataset(keep, f"{label}/data_round{r}.h5", dataset)
        if r > 0 and not learns:
            scored = results[0].heldout
        else:
            scored = tuple(runs.episode(i, s, "heldout") for i, s in enumerate(heldout))
            trajectory = runs.trajectory(0, heldout[0], "heldout")
        results.append(RoundResult(r, len(dataset), scored, pending, fit_seconds))
        if r == rounds:
            break
        # the next round's pushes, planned with this round's model
        pending = tuple(runs.episode(i, s, "train") for i, s in enumerate(seeds[r]))
        for i, s in enumerate(seeds[r]):
            arrays = runs.trajectory(i, s, "train")
            if len(arrays["actions"]):  # an episode without a step adds no push
                added.append(episode_push(arrays, context, s))
    return LoopResult(tuple(results), PushDataset((*train.episodes, *added)), trajectory)


def _default_planner(seed: int) -> Planner:
    def make(model: ForwardModel) -> RecedingHorizonAgent:
        from forward_models.planning import MPPI

        return MPPI(model, seed=seed)

    return make


def _env_settings(env: gym.Env[Any, Any]) -> dict[str, Any]:
    spec = env.spec
    kwargs = {} if spec is None else dict(spec.kwargs)
    return json.loads(json.dumps({"id": None if spec is None else spec.id, **kwargs}, default=repr))


def _write_dataset(store: Store, name: str, dataset: PushDataset) -> None:
    if not store.path(name).exists():  # written atomically: present means complete
        dataset.save(str(store.path(name)))


class _Episodes:
    """The episodes of one round of one model: read from the store, or planned and kept."""

    def __init__(
        self,
        store: Store | None,
        label: str,
        round_: int,
        model_key: str,
        env: gym.Env[Any, Any],
        max_steps: int,
        log: Callable[[str], object],
    ) -> None:
        self.store, self.label, self.round = store, label, round_
        self.model_key, self.env, self.max_steps, self.log = model_key, env, max_steps, log
        self.agent: RecedingHorizonAgent | None = None
        self._memory: dict[str, tuple[EpisodeResult, dict[str, NDArray[Any]]]] = {}
        self._read_rows: dict[str, EpisodeResult] = {}  # stored records read once

    def _stem(self, kind: str, index: int, env_seed: int) -> tuple[str, str]:
        key, _ = result_key({"model": self.model_key, "kind": kind, "env_seed": env_seed})
        return f"{self.label}/round{self.round}/{kind}__{index}__{key}", key

    def _read(self, kind: str, index: int, env_seed: int) -> EpisodeResult | None:
        stem, key = self._stem(kind, index, env_seed)
        if stem in self._memory:
            return self._memory[stem][0]
        if self.store is None:
            return None
        if stem not in self._read_rows:
            row = read_episode(self.store, stem, key)
            if row is None:
                return None
            self._read_rows[stem] = row
        return self._read_rows[stem]

    def missing(self, env_seeds: Sequence[int], kind: str) -> bool:
        """Whether any of these episodes is still to be planned."""
        return any(self._read(kind, i, s) is None for i, s in enumerate(env_seeds))

    def episode(self, index: int, env_seed: int, kind: str) -> EpisodeResult:
        """The episode towards the goal of ``env_seed``: stored, or planned now."""
        stored = self._read(kind, index, env_seed)
        if stored is not None:
            return stored
        if self.agent is None:
            raise RuntimeError("no planner for a missing episode")  # missing() was checked
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            row, arrays = run_episode(
                self.env, self.agent, self.label, index, env_seed, self.max_steps
            )
        stem, key = self._stem(kind, index, env_seed)
        if self.store is None:
            self._memory[stem] = (row, arrays)
        else:
            self.store.write_arrays(f"{stem}.npz", arrays)  # the arrays first, the record last
            self.store.write_json(f"{stem}.json", {"result": asdict(row)}, key=key)
        self.log(
            f"  {self.label} round {self.round} {kind} {index}: "
            f"{'success' if row.success else 'failure'} in {row.steps} steps, final error "
            f"{1e3 * row.position_error:.0f} mm / {np.rad2deg(row.yaw_error):.0f} deg, "
            f"{1e3 * row.seconds_per_step:.0f} ms/step"
        )
        return row

    def trajectory(self, index: int, env_seed: int, kind: str) -> dict[str, NDArray[Any]]:
        """The arrays of an episode :meth:`episode` returned."""
        stem, _ = self._stem(kind, index, env_seed)
        if stem in self._memory:
            return self._memory[stem][1]
        assert self.store is not None
        arrays = self.store.read_arrays(f"{stem}.npz", what="episode file")
        assert arrays is not None  # read or written by episode()
        for name in ("finger_poses", "object_poses", "object_poses_true", "contacts"):
            if name not in arrays:
                raise ValueError(
                    f"episode file {str(self.store.path(stem + '.npz'))!r} lacks {name!r}; "
                    "delete it to recompute it"
                )
        return arrays
