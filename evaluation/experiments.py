"""The paper's experiments as one resumable grid of jobs: data, models, tables, figures.

``python -m evaluation run --preset quick`` (or :func:`run`) collects the pushes of each
experiment block with the push worlds, then runs a grid of independent jobs (block x
predictor x cross-validation fold, :mod:`evaluation.jobs`) on an executor
(:mod:`evaluation.executors`: this process, a local process pool, or Ray). Each job fits
one predictor on its training pushes and rolls it out over its test pushes from their
first observed pose and the known finger trajectory. Into ``out/<preset>/`` (``custom``
for a :class:`Preset`) go:

- ``seed<k>/data/*.h5``: the datasets of seed ``k`` (:func:`push_envs.data.collect`; an
  interrupted collection resumes, a larger preset extends it);
- ``scores/<block>__<model>__<key>.json`` and ``.npy``: one result row
  (:class:`evaluation.results.ResultRow`) and its rollouts per block and predictor;
  ``scores/folds/...``: each cross-validation fold's rollouts as soon as it finishes;
  ``scores/selection/...``: the hyperparameters a P1 block's fold 0 chose, for the jobs
  that reuse them.
  ``<key>`` is a short hash of everything that produced them (the block's definition, its
  sizes and folds, the seed, the predictor's registered name and resolved
  hyperparameters, also stored in the file): a rerun skips what is done, a killed run
  loses no finished job, and a run that differs in any of these computes its own;
- ``table.csv`` and ``table.md``: normalised error E_av^norm (mean and standard error over
  every test push of every fold), E_av in millimetres, penetration and kept-still
  fractions, per block and predictor; the oracle row is the world's own physics
  (:mod:`evaluation.oracle`), the floor no predictor can beat;
- ``<block>.png``: the block's errors as bars; ``P1_information.png`` (Fig. 10: error
  against information per algorithm), ``P1C_convergence.png`` (Fig. 10: error against
  training pushes), ``<block>_transfer.png`` (Figs. 14 and 16), see
  :mod:`evaluation.figures`;
- ``<block>_pictures.png``: the first two test pushes at steps 0, 30, 60, 90 and 150,
  the true object solid and each predictor's pose as a translucent ghost (Figs. 13/15/17,
  :func:`evaluation.pictures.picture_strip`);
- ``REPORT.md``: the tables beside the paper's numbers and the verdicts on H1-H3 computed
  from them (:mod:`evaluation.report`).

The blocks (:data:`EXPERIMENTS`; a name of :data:`GROUPS` stands for its blocks):

- ``P1-polyflap``, ``P1-box``, ``P1-cylinder``: action interpolation, front pushes,
  cross-validated over one pool of pushes;
- ``P1U-upright``, ``P1U-side``: the same for the cylinder on uneven ground (a ramp and
  bumps), started upright and on its side;
- ``P2``: action transfer, the polyflap (the paper's L, whose P2 is this object), trained
  on pushes from its base side (``push_side="back"``), tested on the other side;
- ``P3``: shape transfer, trained on the polyflap, tested on the box (P3.A);
- ``P3B``: shape transfer, trained on the box and the upright cylinder (half of the
  training pushes each), tested on the double cylinder. A predictor that cannot pool
  several objects runs in the paper's modular scheme (one per object, the most similar
  object's for the novel one);
- ``P2-ideal``, ``P3-ideal``: P2 and P3 in the ideal world, a noise-free check of the
  learned models (the engine is left out there: it *is* the world);
- ``P1C-box``: the convergence curve, fold 0 of ``P1-box`` with the first 25, 50, ...
  of its training pushes (``Preset.curve``).

Every block but the ideal ones runs in the realistic world (``reality="realistic"``:
the engine knows only the nominal object, as the paper's knew only a model of the real
one).

Cross-validation (``Preset.folds`` > 1, the blocks with ``same_pool``): the pool holds
``n_train + 2 * n_test`` pushes, cut into ``folds`` consecutive test folds; each fold
trains on the rest, from which model selection inside ``fit`` (bandwidth scales,
``init_D``) holds out ``n_test`` pushes (``select_fraction``): with the paper's sizes and
ten folds, that is its 400 training, 50 hold-out and 50 test pushes of the box.

Model selection, as the paper did it (``Preset.reuse_selection``): fold 0 of each P1
block chooses each predictor's hyperparameters on held-out pushes of its training set
(:func:`evaluation.jobs.selected_params`); its other folds, and every block that names it
(``Experiment.select_from``), fit with that choice fixed, in a second round of jobs. No
test push enters a choice.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from evaluation.executors import LocalExecutor, RayExecutor, make_executor
from evaluation.jobs import (
    DataSlice,
    JobOutput,
    JobSpec,
    build,
    fit_and_predict,
    selectable,
)
from evaluation.metrics import normalised_error
from evaluation.report import write_report
from evaluation.results import (
    ResultRow,
    kept_still_fraction,
    read_score,
    write_score,
    write_table,
)
from forward_models.base import RolloutInfo
from push_envs.data import PushDataset, collect

__all__ = [
    "DEFAULT_EXPERIMENTS",
    "ENGINE",
    "EXPERIMENTS",
    "GROUPS",
    "PRESETS",
    "VARIANTS",
    "Experiment",
    "Preset",
    "ResultRow",
    "expand_experiments",
    "fold_indices",
    "pool_size",
    "run",
]

ENGINE = "PyBullet"
"""The tuned physics engine's label: left out of the ideal blocks, where it is the world."""


@dataclass(frozen=True)
class Experiment:
    """One block: where the training and the test pushes come from, in which world.

    Attributes:
        name: the block's name, e.g. ``"P1-box"``.
        title: a line for tables and figures.
        train_env: push env id(s); several: the training pushes are split between them.
        test_env: push env id of the test pushes.
        train_kwargs: ``gym.make`` keywords of the training pushes (world, side, ...).
        test_kwargs: those of the test pushes.
        same_pool: the test pushes are folds of the training pool (cross-validated).
        data: the block whose pushes this one uses (``None``: its own).
        curve: a convergence curve over the sizes ``Preset.curve`` (fold 0 only).
        select_from: the P1 block whose model selection this block reuses (the paper
            chose in P1 and reused in P2/P3); ``None``: it selects on its own pushes.
    """

    name: str
    title: str
    train_env: str | tuple[str, ...]
    test_env: str
    train_kwargs: dict[str, Any] = field(default_factory=dict)
    test_kwargs: dict[str, Any] = field(default_factory=dict)
    same_pool: bool = False
    data: str | None = None
    curve: bool = False
    select_from: str | None = None

    @property
    def group(self) -> str:
        """The paper's experiment: ``"P1"``, ``"P1U"``, ``"P1C"``, ``"P2"``, ...."""
        return self.name.split("-")[0]

    @property
    def world(self) -> str:
        """``"realistic"`` or ``"ideal"`` (the push envs' ``reality``)."""
        return str(self.test_kwargs.get("reality", "ideal"))

    @property
    def data_name(self) -> str:
        """Name of the block whose pushes (files) this block uses."""
        return self.data or self.name


_REALISTIC: dict[str, Any] = {"reality": "realistic"}
_IDEAL: dict[str, Any] = {"reality": "ideal"}


def _p1(obj: str, env: str) -> Experiment:
    return Experiment(
        f"P1-{obj}",
        f"P1 action interpolation: {obj}, realistic",
        env,
        env,
        _REALISTIC,
        _REALISTIC,
        same_pool=True,
    )


def _p1u(orientation: str) -> Experiment:
    kwargs = {"terrain": "uneven", "orientation": orientation, **_REALISTIC}
    return Experiment(
        f"P1U-{orientation}",
        f"P1 on uneven ground: cylinder {orientation}, realistic",
        "PushCylinder-v0",
        "PushCylinder-v0",
        kwargs,
        kwargs,
        same_pool=True,
        select_from="P1-cylinder",
    )


def _transfer(
    name: str,
    what: str,
    train_env: str | tuple[str, ...],
    test_env: str,
    world: dict[str, Any],
    select_from: str,
    train: Mapping[str, Any] | None = None,
    test: Mapping[str, Any] | None = None,
) -> Experiment:
    return Experiment(
        name,
        f"{what}, {world['reality']}",
        train_env,
        test_env,
        {**(train or {}), **world},
        {**(test or {}), **world},
        select_from=select_from,
    )


_P2 = "P2 action transfer: polyflap (L), base side -> other side"
_P3 = "P3 shape transfer: polyflap -> box"
EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        _p1("polyflap", "PushPolyflap-v0"),
        _p1("box", "PushBox-v0"),
        _p1("cylinder", "PushCylinder-v0"),
        _p1u("upright"),
        _p1u("side"),
        _transfer(
            "P2",
            _P2,
            "PushPolyflap-v0",
            "PushPolyflap-v0",
            _REALISTIC,
            "P1-polyflap",
            {"push_side": "back"},
            {"push_side": "front"},
        ),
        _transfer(
            "P2-ideal",
            _P2,
            "PushPolyflap-v0",
            "PushPolyflap-v0",
            _IDEAL,
            "P1-polyflap",
            {"push_side": "back"},
            {"push_side": "front"},
        ),
        _transfer("P3", _P3, "PushPolyflap-v0", "PushBox-v0", _REALISTIC, "P1-polyflap"),
        _transfer("P3-ideal", _P3, "PushPolyflap-v0", "PushBox-v0", _IDEAL, "P1-polyflap"),
        _transfer(
            "P3B",
            "P3.B shape transfer: box + cylinder -> double cylinder",
            ("PushBox-v0", "PushCylinder-v0"),
            "PushDoubleCylinder-v0",
            _REALISTIC,
            "P1-box",
        ),
        Experiment(
            "P1C-box",
            "P1 convergence: box, realistic, error against training pushes",
            "PushBox-v0",
            "PushBox-v0",
            _REALISTIC,
            _REALISTIC,
            same_pool=True,
            data="P1-box",
            curve=True,
            select_from="P1-box",
        ),
    )
}
"""Every block, in the order of the tables."""

GROUPS: dict[str, tuple[str, ...]] = {}
for _name, _exp in EXPERIMENTS.items():
    GROUPS.setdefault(_exp.group, ())
    GROUPS[_exp.group] += (_name,)
"""The paper's experiments and their blocks: ``"P1"`` -> the three P1 objects, ...."""

DEFAULT_EXPERIMENTS: tuple[str, ...] = tuple(EXPERIMENTS)
"""What :func:`run` and ``python -m evaluation run`` run unless told: every block."""


def expand_experiments(names: Iterable[str]) -> tuple[str, ...]:
    """Block names of ``names``: a block stays itself, a group gives all its blocks.

    ``"P2"`` is the realistic block (``"P2-ideal"`` its twin); ``"P1"`` gives the three
    P1 objects.

    Raises:
        ValueError: for a name that is neither, listing the valid ones.
    """
    out: list[str] = []
    unknown = []
    for name in names:
        if name in EXPERIMENTS:
            out.append(name)
        elif name in GROUPS:
            out += GROUPS[name]
        else:
            unknown.append(name)
    if unknown:
        valid = list(dict.fromkeys([*EXPERIMENTS, *GROUPS]))
        raise ValueError(f"unknown experiments {unknown}; valid: {valid}")
    return tuple(dict.fromkeys(out))


@dataclass(frozen=True)
class Preset:
    """Sizes, predictors and their hyperparameters of a run.

    Attributes:
        n_train: training pushes of a block (split between several training objects,
            each getting ``ceil(n_train / n_objects)``).
        n_test: test pushes of a block.
        models: the predictors' labels in the table: :func:`forward_models.make` names or
            :data:`VARIANTS` labels.
        model_params: hyperparameters per registered predictor name (as spelled in
            ``models`` or in a variant), given to every label that builds it; a variant's
            own parameters win. A predictor not named here keeps its defaults.
        sizes: ``(n_train, n_test)`` per block or group name, instead of the defaults.
        folds: cross-validation folds of the ``same_pool`` blocks (``1``: the first
            ``n_train`` pushes train, the next ``n_test`` test).
        block_models: the labels per block or group name, instead of ``models``.
        curve: training sizes of the convergence block (each at most the fold's
            training pushes; the full fold is always added).
        reuse_selection: choose hyperparameters on held-out pushes once per P1 block
            and predictor (in fold 0) and reuse the choice in its other folds and in the
            blocks that name it (``Experiment.select_from``), as the paper did; ``False``:
            every job chooses on its own training pushes.
    """

    n_train: int
    n_test: int
    models: tuple[str, ...]
    model_params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    sizes: Mapping[str, tuple[int, int]] = field(default_factory=dict)
    folds: int = 1
    block_models: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    curve: tuple[int, ...] = ()
    reuse_selection: bool = True

    def size(self, exp: Experiment) -> tuple[int, int]:
        """``(n_train, n_test)`` of ``exp`` (a convergence block: its data block's)."""
        for name in (exp.name, exp.data_name, exp.group):
            if name in self.sizes:
                n_train, n_test = self.sizes[name]
                return int(n_train), int(n_test)
        return self.n_train, self.n_test

    def folds_of(self, exp: Experiment) -> int:
        """Cross-validation folds of ``exp`` (1 unless it cuts one pool)."""
        return self.folds if exp.same_pool else 1

    def models_of(self, exp: Experiment) -> tuple[str, ...]:
        """The labels of ``exp``, without the engine in the ideal world (it is the world)."""
        labels = self.block_models.get(exp.name, self.block_models.get(exp.group, self.models))
        if exp.world == "ideal":
            labels = tuple(m for m in labels if _settings(m, self)[0] != ENGINE)
        return tuple(labels)


VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    # each step the product's mean instead of its mode (forward_models/kde/model.py)
    "KDEF-GAq-mean": ("KDEF-GAq", {"point_estimate": "mean"}),
}
"""Predictor labels of the tables that are a registered name with other hyperparameters."""

PICTURE_MODELS = ("KDEF-Gq", "KDEF-GAq", "KDEF-GAEq", "LWPR-G", ENGINE, "oracle")
"""The predictors drawn in the pictures (those a block has), to keep them readable."""

_TABLE3 = (
    "Stationary",
    *(f"{a}-{i}{r}" for a in ("KDE", "KDEF") for i in ("G", "GA", "GAE") for r in "eqv"),
    "LWPR-G",
    "LWPR-GA",
    "LWPR-GAE",
    ENGINE,
)
# P2 and P3: every algorithm x information with P1's best rotation (Gauss-quaternion)
_TRANSFER = (
    "Stationary",
    *(f"{a}-{i}q" for a in ("KDE", "KDEF") for i in ("G", "GA", "GAE")),
    "LWPR-G",
    "LWPR-GA",
    "LWPR-GAE",
    ENGINE,
)
_UNEVEN = ("Stationary", "KDEF-GAq", ENGINE)
_CURVE = ("KDEF-GAq", "LWPR-G", ENGINE)
_QUICK_PHYSICS_GRID = {  # 2 x 2 x 2 of Table 2's 5 x 5 x 5 (the paper preset's)
    "restitution_grid": (0.125, 0.25),
    "friction_grid": (0.25, 0.5),
    "finger_friction_grid": (0.25, 0.5),
}
_LWPR = ("LWPR-G", "LWPR-GA", "LWPR-GAE")
PRESETS: dict[str, Preset] = {
    "tiny": Preset(6, 2, ("Stationary", "KDEF-Gq"), model_params={"LWPR-G": {"epochs": 1}}),
    "quick": Preset(
        40,
        10,
        _TRANSFER,
        model_params={
            ENGINE: {**_QUICK_PHYSICS_GRID, "max_tuning_pushes": 10},
            **{m: {"epochs": 2} for m in _LWPR},
        },
        folds=3,
        block_models={"P1U": _UNEVEN, "P1C": _CURVE},
        curve=(10, 20),
    ),
    # the sizes of the paper's Sections 9-10; the physics grid is TunedPyBullet's default
    # (Table 2), init_D chosen on hold-out pushes like the bandwidth scales
    "paper": Preset(
        400,
        50,
        _TABLE3,
        model_params={
            ENGINE: {"max_tuning_pushes": 50},
            **{m: {"epochs": 5, "init_D": "select"} for m in _LWPR},
        },
        sizes={
            "P1-polyflap": (700, 90),
            "P1-box": (400, 50),
            "P1-cylinder": (200, 25),
            "P1U": (900, 100),
            "P2": (900, 100),
            "P2-ideal": (900, 100),
            "P3": (900, 200),
            "P3-ideal": (900, 200),
            "P3B": (200, 100),
        },
        folds=10,
        block_models={
            "P1U": _UNEVEN,
            "P2": _TRANSFER,
            "P3": _TRANSFER,
            "P3B": _TRANSFER,
            "P1C": _CURVE,
        },
        curve=(25, 50, 100, 200),
    ),
}


def _check_preset(preset: Preset) -> None:
    """Refuse what would silently do something else than asked (a misspelt predictor)."""
    import forward_models

    registered = set(forward_models.available())
    labels = {*preset.models, *(m for ms in preset.block_models.values() for m in ms)}
    if "oracle" in labels:
        raise ValueError("'oracle' is the runner's own row; it cannot be a preset model")
    unknown_labels = sorted(m for m in labels if m not in registered and m not in VARIANTS)
    if unknown_labels:
        raise ValueError(
            f"unknown predictors {unknown_labels}; registered: {sorted(registered)}, "
            f"variants: {sorted(VARIANTS)}"
        )
    known = registered | {_settings(m, preset)[0] for m in labels}
    unknown = sorted(set(preset.model_params) - known)
    if unknown:
        raise ValueError(
            f"model_params for unknown predictors {unknown}; registered: "
            f"{forward_models.available()}"
        )
    names = {*EXPERIMENTS, *GROUPS}
    for what, mapping in (("sizes", preset.sizes), ("block_models", preset.block_models)):
        bad = sorted(set(mapping) - names)
        if bad:
            raise ValueError(f"{what} for unknown experiments {bad}; valid: {sorted(names)}")
    if int(preset.folds) < 1:
        raise ValueError(f"folds must be at least 1, got {preset.folds}")


def _settings(label: str, preset: Preset) -> tuple[str, dict[str, Any]]:
    """The registered name and the hyperparameters ``preset`` gives the predictor ``label``."""
    registered, variant = VARIANTS.get(label, (label, {}))
    return registered, {**preset.model_params.get(registered, {}), **variant}


# ----------------------------------------------------------------------- pools and folds
def pool_size(preset: Preset, exp: Experiment) -> int:
    """Pushes of ``exp``'s pool: training and test, plus a hold-out under folds."""
    n_train, n_test = preset.size(exp)
    return n_train + n_test if preset.folds_of(exp) == 1 else n_train + 2 * n_test


def fold_indices(preset: Preset, exp: Experiment, fold: int) -> tuple[list[int], list[int]]:
    """Training and test push indices into ``exp``'s pool of fold ``fold``."""
    n_pool, folds = pool_size(preset, exp), preset.folds_of(exp)
    if folds == 1:
        n_test = preset.size(exp)[1]
        return list(range(n_pool - n_test)), list(range(n_pool - n_test, n_pool))
    parts = np.array_split(np.arange(n_pool), folds)
    train = np.concatenate([p for k, p in enumerate(parts) if k != fold])
    return train.tolist(), parts[fold].tolist()


def _job_params(
    label: str, preset: Preset, exp: Experiment | None, workers: int
) -> tuple[str, dict[str, Any]]:
    """The registered name and the hyperparameters of ``label``'s jobs on ``exp``.

    ``exp=None``: the preset's own settings, as on a block without folds. Under
    cross-validation a predictor that selects on held-out pushes holds out the
    size of the test set (``select_fraction``); the runner's ``workers`` go to a
    predictor that takes them (processes, no part of any result).
    """
    import forward_models

    registered, params = _settings(label, preset)
    defaults = forward_models.registry.resolved_params(registered, **params)
    if (
        exp is not None
        and preset.folds_of(exp) > 1
        and not exp.curve
        and "select_fraction" in defaults
        and "select_fraction" not in params
    ):
        n_fold_train = len(fold_indices(preset, exp, 0)[0])
        params["select_fraction"] = preset.size(exp)[1] / n_fold_train
    if "workers" in defaults and "workers" not in params:
        params["workers"] = workers
    return registered, params


def _model(
    label: str,
    preset: Preset,
    workers: int,
    n_objects: int = 1,
    exp: Experiment | None = None,
) -> Any:
    """The predictor ``label`` of ``preset`` on ``exp``, for ``n_objects`` objects.

    ``exp=None``: the preset's own settings, as on a block without folds.
    """
    registered, params = _job_params(label, preset, exp, workers)
    return build(JobSpec(label, registered, params), n_objects)[0]


# --------------------------------------------------------------------------- result keys
def _json_value(value: Any) -> Any:
    """``json.dumps``'s fallback for the NumPy values a hyperparameter may hold."""
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    raise TypeError(
        f"cannot key results by a setting of type {type(value).__name__} ({value!r}); "
        "give predictors numbers, texts, lists or mappings"
    )


def _key(
    exp: Experiment, preset: Preset, seed: int, label: str, n_train: int | None = None
) -> tuple[str, dict[str, Any]]:
    """Short hash of what produces ``label``'s result on ``exp``, and that (JSON-ready).

    The predictor enters with every hyperparameter it resolves to (its defaults too), so
    a changed default recomputes; ``workers`` is left out: it changes no result.
    ``n_train`` is a convergence point's training size.
    """
    import forward_models

    if label == "oracle":
        predictor: dict[str, Any] = {"name": "oracle"}
    else:
        registered, params = _job_params(label, preset, exp, workers=1)
        resolved = forward_models.registry.resolved_params(registered, **params)
        resolved.pop("workers", None)
        predictor = {"name": registered, "params": resolved}
    n, m = preset.size(exp)
    produced_by = {
        "experiment": {k: v for k, v in asdict(exp).items() if k != "title"},
        "n_train": n,
        "n_test": m,
        "folds": preset.folds_of(exp),
        "seed": seed,
        "predictor": predictor,
    }
    if n_train is not None:
        produced_by["curve_n_train"] = n_train
    produced_by["selection"] = _selection(exp, preset, seed, label)
    text = json.dumps(produced_by, sort_keys=True, default=_json_value)
    return hashlib.sha256(text.encode()).hexdigest()[:12], json.loads(text)


def _selection(exp: Experiment, preset: Preset, seed: int, label: str) -> Any:
    """How ``label`` chooses its hyperparameters on ``exp`` (part of its key).

    ``None``: it chooses nothing; ``"own"``: every job on its own training pushes;
    ``"fold 0"``: fold 0 chooses and the other folds reuse the choice; ``{"from": block,
    "key": ...}``: the choice of that P1 block's cell (its fold 0) is reused.
    """
    if label == "oracle":
        return None
    registered, params = _settings(label, preset)
    if not selectable(registered, params):
        return None
    if not preset.reuse_selection:
        return "own"
    if exp.select_from is not None:
        source = EXPERIMENTS[exp.select_from]
        if label in preset.models_of(source):
            return {"from": source.name, "key": _key(source, preset, seed, label)[0]}
        return "own"
    return "fold 0" if preset.folds_of(exp) > 1 else "own"


# ------------------------------------------------------------------------------ datasets
@dataclass(frozen=True)
class _Data:
    """A block's pushes: its training and test datasets and the files they come from.

    ``train`` and ``test`` are the whole training pool and test set; under folds
    ``test`` is the pool too (each push is tested once, in its fold).
    """

    train: PushDataset
    test: PushDataset
    train_files: tuple[tuple[str, int], ...]  # (file, pushes taken from its start)
    test_files: tuple[tuple[str, int], ...]


def _datasets(
    exp: Experiment, preset: Preset, root: Path, seed: int, workers: int
) -> tuple[PushDataset, PushDataset]:
    """Training and test pushes of ``exp`` (without folds; collected once, resumable)."""
    data = _collect(exp, preset, root, seed, workers)
    if preset.folds_of(exp) > 1:
        train, test = fold_indices(preset, exp, 0)
        return data.train.subset(train), data.train.subset(test)
    return data.train, data.test


def _collect(exp: Experiment, preset: Preset, root: Path, seed: int, workers: int) -> _Data:
    """Collect (or read) the pushes of ``exp`` into ``root``."""
    root.mkdir(parents=True, exist_ok=True)
    name = exp.data_name

    def get(env_id: str, n: int, s: int, kwargs: dict[str, Any], tag: str) -> tuple[Any, ...]:
        path = root / f"{name}_{tag}.h5"
        # a progress bar on a terminal, none in logs
        pushes = collect(env_id, n, seed=s, path=path, workers=workers, progress=None, **kwargs)
        return pushes, (str(path), n)

    n_train, n_test = preset.size(exp)
    if exp.same_pool:
        if not isinstance(exp.train_env, str):
            raise ValueError(f"{exp.name}: the test pushes can share the pool of one env only")
        pool, file = get(exp.train_env, pool_size(preset, exp), seed, exp.train_kwargs, "pool")
        if preset.folds_of(exp) > 1:
            return _Data(pool, pool, (file,), (file,))
        train, test = pool.split(n_train)
        return _Data(train, test, (file,), (file,))
    envs = (exp.train_env,) if isinstance(exp.train_env, str) else exp.train_env
    share = -(-n_train // len(envs))
    parts = [
        get(env, share, seed + 2 + k, exp.train_kwargs, f"train{k}")
        if len(envs) > 1
        else get(env, n_train, seed, exp.train_kwargs, "train")
        for k, env in enumerate(envs)
    ]
    test, test_file = get(exp.test_env, n_test, seed + 1, exp.test_kwargs, "test")
    train = PushDataset.concatenate(p[0] for p in parts)
    return _Data(train, test, tuple(p[1] for p in parts), (test_file,))


# ------------------------------------------------------------------------------ the grid
@dataclass(frozen=True)
class _Job:
    """One job of the grid and where its output goes."""

    exp: Experiment
    label: str
    fold: int  # -1: the whole test set at once (no folds, or the oracle)
    n_train: int | None  # a convergence point's training size
    stem: str  # file stem of the row
    spec: JobSpec
    train: tuple[int, ...]  # indices into the block's training pool
    test: tuple[int, ...]  # indices into the block's test set

    @property
    def name(self) -> str:
        where = f" fold {self.fold}" if self.fold >= 0 else ""
        size = f" n={self.n_train}" if self.n_train is not None else ""
        return f"{self.exp.name} {self.label}{where}{size}"


@dataclass
class _Cell:
    """One table cell (block x predictor): its jobs and their outputs so far."""

    exp: Experiment
    label: str
    key: str
    produced_by: dict[str, Any]
    stem: str
    n_train: int | None = None
    jobs: list[_Job] = field(default_factory=list)
    outputs: dict[int, JobOutput] = field(default_factory=dict)
    row: ResultRow | None = None
    error: str | None = None


def _cells(exp: Experiment, preset: Preset, seed: int, workers: int, data: _Data) -> list[_Cell]:
    """The cells of ``exp`` with the jobs each needs."""
    labels = [*preset.models_of(exp), *(() if exp.curve else ("oracle",))]
    folds = preset.folds_of(exp)
    cells = []
    for label in labels:
        registered, params = (
            ("", {}) if label == "oracle" else _job_params(label, preset, exp, workers)
        )
        spec = JobSpec(label, registered, params)
        if exp.curve:
            train, test = fold_indices(preset, exp, 0) if folds > 1 else _no_folds(data)
            for n in sorted({*(s for s in preset.curve if s < len(train)), len(train)}):
                key, produced_by = _key(exp, preset, seed, label, n_train=n)
                cell = _Cell(exp, label, key, produced_by, f"{exp.name}__{label}__n{n}__{key}", n)
                cell.jobs.append(
                    _Job(exp, label, 0, n, cell.stem, spec, tuple(train[:n]), tuple(test))
                )
                cells.append(cell)
            continue
        key, produced_by = _key(exp, preset, seed, label)
        cell = _Cell(exp, label, key, produced_by, f"{exp.name}__{label}__{key}")
        if folds == 1 or label == "oracle":  # the oracle does not learn: one job
            train, test = _no_folds(data) if folds == 1 else ([], list(range(len(data.test))))
            cell.jobs.append(_Job(exp, label, -1, None, cell.stem, spec, tuple(train), tuple(test)))
        else:
            for k in range(folds):
                train, test = fold_indices(preset, exp, k)
                cell.jobs.append(
                    _Job(exp, label, k, None, cell.stem, spec, tuple(train), tuple(test))
                )
        cells.append(cell)
    return cells


def _no_folds(data: _Data) -> tuple[list[int], list[int]]:
    return list(range(len(data.train))), list(range(len(data.test)))


def _fold_paths(scores: Path, job: _Job) -> tuple[Path, Path]:
    stem = f"{job.stem}.fold{job.fold}"
    return scores / "folds" / f"{stem}.json", scores / "folds" / f"{stem}.npy"


def _save_fold(scores: Path, job: _Job, key: str, out: JobOutput) -> None:
    """One fold's output, the array first and the JSON last (its presence means done)."""
    meta_path, array_path = _fold_paths(scores, job)
    meta_path.parent.mkdir(parents=True, exist_ok=True)
    np.save(array_path, out.predicted, allow_pickle=False)
    meta = {
        "key": key,
        "fold": job.fold,
        "unsupported_steps": out.unsupported_steps.tolist(),
        "seconds": out.seconds,
        "warnings": list(out.warnings),
        "tuned_parameters": out.tuned_parameters,
        "n_train": out.n_train,
    }
    tmp = meta_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(meta, default=_json_value))
    tmp.replace(meta_path)


def _load_fold(scores: Path, job: _Job, key: str) -> JobOutput | None:
    """A finished fold's output (``None``: not there, or of other settings)."""
    meta_path, array_path = _fold_paths(scores, job)
    if not (meta_path.exists() and array_path.exists()):
        return None
    try:
        meta = json.loads(meta_path.read_text())
        predicted = np.load(array_path, allow_pickle=False)
    except ValueError as err:
        raise ValueError(
            f"fold file {str(meta_path)!r} or its .npy is unreadable ({err}); delete both to "
            "recompute that fold"
        ) from err
    if meta.get("key") != key or meta.get("fold") != job.fold:
        return None
    return JobOutput(
        predicted=predicted,
        unsupported_steps=np.asarray(meta["unsupported_steps"], dtype=np.int64),
        seconds=float(meta["seconds"]),
        warnings=tuple(meta["warnings"]),
        tuned_parameters=meta["tuned_parameters"],
        n_train=int(meta["n_train"]),
    )


def _stored_row(scores: Path, stem: str, key: str) -> tuple[ResultRow, NDArray[np.float64]] | None:
    """A finished row of these settings and its rollouts, or ``None``."""
    path, rollout_path = scores / f"{stem}.json", scores / f"{stem}.npy"
    if not (path.exists() and rollout_path.exists()):
        return None
    row, stored_key = read_score(path)
    if stored_key != key:  # a file renamed by hand: recompute
        return None
    try:
        return row, np.load(rollout_path, allow_pickle=False)
    except ValueError as err:
        raise ValueError(
            f"rollout file {str(rollout_path)!r} is unreadable ({err}); delete it to recompute it"
        ) from err


def _merge(cell: _Cell, test: PushDataset) -> tuple[ResultRow, NDArray[np.float64]]:
    """The row of a cell whose jobs all finished: the metric over all its test pushes."""
    order = sorted(cell.outputs)
    indices = [i for k in order for i in next(j.test for j in cell.jobs if j.fold == k)]
    tested = test.subset(indices)
    predicted = np.concatenate([cell.outputs[k].predicted for k in order])
    unsupported = np.concatenate([cell.outputs[k].unsupported_steps for k in order])
    finger = tested.stack("finger_poses")
    result = normalised_error(
        tested.stack("object_poses_true"),
        predicted,
        obj=tested.obj,
        finger_poses=finger,
        terrain=_terrain(tested),
    )
    outputs = [cell.outputs[k] for k in order]
    tuned: Mapping[str, Any] | None = outputs[0].tuned_parameters
    if len(outputs) > 1 and tuned is not None:
        tuned = {f"fold {k}": cell.outputs[k].tuned_parameters for k in order}
    row = ResultRow.from_error(
        cell.exp.name,
        cell.label,
        result,
        seconds=sum(o.seconds for o in outputs),
        kept_still_fraction=kept_still_fraction(RolloutInfo(unsupported), predicted),
        n_train=outputs[0].n_train,
        warnings=[w for o in outputs for w in o.warnings],
        tuned_parameters=tuned,
    )
    # folds are consecutive, so the rollouts are in the order of the block's test set
    return row, predicted


def _terrain(dataset: PushDataset) -> str:
    """The one terrain of ``dataset``'s pushes (their ``context.terrain``)."""
    terrains = sorted({c.terrain for c in dataset.contexts})
    if len(terrains) != 1:
        raise ValueError(f"a test set must have one terrain, got {terrains}")
    return terrains[0]


def _sources(
    job: _Job, data: _Data, executor: LocalExecutor | RayExecutor, refs: dict[Any, Any]
) -> tuple[Any, Any]:
    """The job's training and test pushes as its executor takes them."""
    if isinstance(executor, LocalExecutor) and executor.workers > 1:
        return (
            DataSlice(
                tuple(f for f, _ in data.train_files), _file_counts(data.train_files), job.train
            ),
            DataSlice(
                tuple(f for f, _ in data.test_files), _file_counts(data.test_files), job.test
            ),
        )
    train = data.train.subset(list(job.train))
    test = data.test.subset(list(job.test))
    if isinstance(executor, RayExecutor):  # shared by every job of the same pushes
        key = (job.exp.data_name, job.train, job.test)
        if key not in refs:
            refs[key] = (executor.put(train), executor.put(test))
        return refs[key]
    return train, test


def _file_counts(files: Sequence[tuple[str, int]]) -> tuple[int, ...]:
    return tuple(n for _, n in files)


# ----------------------------------------------------------------------------- the run
def run(
    preset: str | Preset = "quick",
    *,
    experiments: Sequence[str] = DEFAULT_EXPERIMENTS,
    models: Sequence[str] | None = None,
    out: str | Path = "results",
    seed: int = 0,
    workers: int = 2,
    executor: str = "local",
    address: str | None = None,
    pictures: bool = True,
    log: Callable[[str], object] = print,
) -> list[ResultRow]:
    """Run the blocks of a preset; returns their table rows (also written to ``out``).

    Args:
        preset: a :data:`PRESETS` name or a :class:`Preset`.
        experiments: block or group names (:data:`EXPERIMENTS`, :data:`GROUPS`).
        models: only these of the preset's labels (``None``: all; the oracle always).
        out: results directory (``out/<preset name>/``, ``out/custom/`` for a
            :class:`Preset`).
        seed: seed of the pushes (training ``seed``, separate test sets ``seed + 1``,
            the ``k``-th of several training objects ``seed + 2 + k``).
        workers: processes for collecting pushes and running jobs (the CPUs of a
            local Ray); no result depends on it.
        executor: ``"local"`` or ``"ray"`` (:mod:`evaluation.executors`).
        address: a Ray cluster's address (``None``: a local Ray).
        pictures: render the predicted-vs-actual pictures.
        log: where progress lines go (one per finished job).

    Returns:
        One row per block and predictor (in the order of ``experiments``, then of the
        preset's models, then the oracle; a convergence block's rows by size).

    Raises:
        ValueError: for an unknown preset, experiment, predictor or ``model_params``
            predictor, or an unreadable score file (naming it).
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; valid: {list(PRESETS)}")
        label, spec = preset, PRESETS[preset]
    else:
        label, spec = "custom", preset
    blocks = expand_experiments(experiments)
    _check_preset(spec)
    if models is not None:
        spec = _only(spec, models)
    pool = make_executor(executor, workers=workers, address=address)
    root = Path(out) / label
    scores = root / "scores"
    scores.mkdir(parents=True, exist_ok=True)
    inner_workers = workers if isinstance(pool, LocalExecutor) and pool.workers == 1 else 1

    datas: dict[str, _Data] = {}
    data_root = root / f"seed{seed}" / "data"

    def block_cells(name: str) -> list[_Cell]:
        exp = EXPERIMENTS[name]
        n_train, n_test = spec.size(exp)
        folds = spec.folds_of(exp)
        log(
            f"{exp.title}: {n_train} training, {n_test} test pushes"
            + (f", {folds}-fold cross-validation" if folds > 1 else "")
        )
        datas[name] = _collect(exp, spec, data_root, seed, workers)
        _terrain(datas[name].test)  # one terrain, checked before any fit
        return _cells(exp, spec, seed, inner_workers, datas[name])

    cells = [cell for name in blocks for cell in block_cells(name)]
    rollouts: dict[tuple[str, str], NDArray[np.float64]] = {}
    pending = _pending(cells, scores, rollouts)

    # the cells whose choice of hyperparameters others reuse (a block not run: its fold 0)
    by_name = {(c.exp.name, c.label): c for c in cells if not c.exp.curve}
    sources: dict[int, _Cell] = {}
    for cell in {id(c): c for c, _ in pending}.values():
        how = cell.produced_by["selection"]
        if how == "fold 0":
            sources[id(cell)] = cell
        elif isinstance(how, dict):
            if (how["from"], cell.label) not in by_name:
                by_name.update({(c.exp.name, c.label): c for c in block_cells(how["from"])})
            sources[id(cell)] = by_name[(how["from"], cell.label)]
    selections: dict[str, Mapping[str, Any]] = {}
    first: list[tuple[_Cell, _Job]] = []
    for source in {id(c): c for c in sources.values()}.values():
        chosen = _load_selection(scores, source)
        if chosen is not None:
            selections[source.stem] = chosen
        else:
            first.append((source, source.jobs[0]))

    runner = _Runner(pool, datas, scores, rollouts, log)
    # first the jobs that choose, then the others with the choice fixed
    for cell, output in runner.run(first):
        selections[cell.stem] = output.selected
        _save_selection(scores, cell, output.selected)
    rest: list[tuple[_Cell, _Job]] = []
    for cell, job in pending:
        if any(job is j for _, j in first) or cell.error is not None:
            continue
        chooser = sources.get(id(cell))
        if chooser is not None and not (chooser is cell and job is cell.jobs[0]):
            if chooser.stem not in selections:
                cell.error = f"its model selection ({chooser.exp.name} {chooser.label}) failed"
                continue
            fixed = {**job.spec.params, **selections[chooser.stem]}
            job = replace(job, spec=replace(job.spec, params=fixed))
        rest.append((cell, job))
    for _ in runner.run(rest):
        pass
    for cell in cells:  # a cell whose jobs were all on disk already
        if cell.row is None and cell.error is None and len(cell.outputs) == len(cell.jobs):
            runner.finish(cell)

    rows = [c.row for c in cells if c.row is not None]
    failed = {(c.exp.name, c.label): c.error for c in cells if c.error is not None}
    # the table shows every result of these settings on disk, also of blocks not run now
    every: list[ResultRow] = []
    for name in EXPERIMENTS:
        if name in blocks:
            every += [r for r in rows if r.experiment == name]
        else:
            every += _stored_rows(EXPERIMENTS[name], spec, seed, scores)
    table_rows = [r for r in every if not EXPERIMENTS[r.experiment].curve]
    write_table(table_rows, root, failed=failed)
    figures = _figures(every, blocks, datas, rollouts, root, pictures)
    write_report(
        every,
        root,
        title=f"Kopicki et al. reproduced: the {label} preset, seed {seed}",
        expected_models={
            name: (*spec.models_of(exp), "oracle")
            for name, exp in EXPERIMENTS.items()
            if not exp.curve
        },
        failed=failed,
        figures=figures,
    )
    log(f"results in {root}/ (table.md, table.csv, REPORT.md, figures)")
    return rows


def _pending(
    cells: Sequence[_Cell],
    scores: Path,
    rollouts: dict[tuple[str, str], NDArray[np.float64]],
) -> list[tuple[_Cell, _Job]]:
    """The jobs of ``cells`` not on disk; finished rows and folds are loaded."""
    pending = []
    for cell in cells:
        stored = _stored_row(scores, cell.stem, cell.key)
        if stored is not None:
            cell.row, rollouts[(cell.exp.name, cell.label)] = stored
            continue
        for job in cell.jobs:
            done = _load_fold(scores, job, cell.key) if job.fold >= 0 else None
            if done is None:
                pending.append((cell, job))
            else:
                cell.outputs[job.fold] = done
    return pending


def _selection_path(scores: Path, cell: _Cell) -> Path:
    return scores / "selection" / f"{cell.stem}.json"


def _save_selection(scores: Path, cell: _Cell, selected: Mapping[str, Any]) -> None:
    """What ``cell``'s first job chose, for the jobs that reuse it (and a resumed run)."""
    path = _selection_path(scores, cell)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"key": cell.key, "selected": selected}, default=_json_value))
    tmp.replace(path)


def _load_selection(scores: Path, cell: _Cell) -> dict[str, Any] | None:
    """A stored choice of ``cell``'s first job (``None``: not made yet under its key)."""
    path = _selection_path(scores, cell)
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except ValueError as err:
        raise ValueError(
            f"selection file {str(path)!r} is unreadable ({err}); delete it to recompute it"
        ) from err
    if data.get("key") != cell.key:
        return None
    # JSON has lists where the parameters had tuples (one-point grids)
    return {k: tuple(v) if isinstance(v, list) else v for k, v in data["selected"].items()}


class _Runner:
    """Runs jobs on an executor, storing each output as it ends and each finished row."""

    def __init__(
        self,
        pool: LocalExecutor | RayExecutor,
        datas: Mapping[str, _Data],
        scores: Path,
        rollouts: dict[tuple[str, str], NDArray[np.float64]],
        log: Callable[[str], object],
    ) -> None:
        self.pool, self.datas, self.scores, self.rollouts = pool, datas, scores, rollouts
        self.log = log
        self.refs: dict[Any, Any] = {}

    def run(self, pending: Sequence[tuple[_Cell, _Job]]) -> Iterable[tuple[_Cell, JobOutput]]:
        """Run ``pending``; yields each finished job's cell and output (failures: none)."""
        if not pending:
            return
        args = [
            (job.spec, *_sources(job, self.datas[job.exp.name], self.pool, self.refs))
            for _, job in pending
        ]
        board = _JobBoard([job.name for _, job in pending], self.log)
        say = board.say
        try:
            for outcome in self.pool.run(fit_and_predict, args, on_phase=board.begin):
                cell, job = pending[outcome.position]
                phases = board.end(outcome.position)
                if outcome.error is not None:
                    trace = self.scores / f"{cell.stem}.failed.txt"
                    trace.write_text(f"{job.name}\n{outcome.trace}")
                    cell.error = str(outcome.error)
                    where = f" while {phases[-1][0]}" if phases else ""
                    say(f"  {job.name}: FAILED{where} ({cell.error}); traceback in {trace}")
                    continue
                cell.outputs[job.fold] = outcome.value
                if job.fold >= 0 and not job.exp.curve:
                    _save_fold(self.scores, job, cell.key, outcome.value)
                line = f"  {job.name}: done in {outcome.value.seconds:.0f} s"
                if phases:
                    line += f" ({', '.join(f'{name} {t:.0f} s' for name, t in phases)})"
                if len(cell.outputs) == len(cell.jobs) and cell.error is None:
                    row = self.finish(cell)
                    line += f"; E_norm {row.norm:.3f} +/- {row.norm_se:.3f}"
                    if len(cell.jobs) > 1:
                        line += f" over its {len(cell.jobs)} jobs ({row.seconds:.0f} s)"
                say(line)
                yield cell, outcome.value
        finally:
            board.close()

    def finish(self, cell: _Cell) -> ResultRow:
        """Merge, store and keep the row of a cell whose jobs all finished."""
        row, pred = _merge(cell, self.datas[cell.exp.name].test)
        np.save(self.scores / f"{cell.stem}.npy", pred, allow_pickle=False)
        write_score(
            self.scores / f"{cell.stem}.json", row, key=cell.key, produced_by=cell.produced_by
        )
        (self.scores / f"{cell.stem}.failed.txt").unlink(missing_ok=True)
        cell.row, self.rollouts[(cell.exp.name, cell.label)] = row, pred
        return row


class _JobBoard:
    """The jobs' progress bar: jobs finished, and what each running job does since when.

    On a terminal the bar's text lists the running jobs and their phases ("fitting",
    "predicting"); in a log (no terminal) it shows nothing and the runner writes one line
    per finished job, with the seconds of each of its phases as seen here (the last ends
    when the executor hands the outcome over, within its half-second poll).
    """

    def __init__(self, names: Sequence[str], log: Callable[[str], object]) -> None:
        self.names = names
        self.bar = tqdm(total=len(names), desc="jobs", unit="job", disable=None, file=sys.stderr)
        #: Where the runner's lines go (above the bar on a terminal).
        self.say = tqdm.write if not self.bar.disable and log is print else log
        self._phases: dict[int, list[tuple[str, float, str]]] = {}  # name, monotonic, clock

    def begin(self, position: int, phase: str) -> None:
        """Job ``position`` begins ``phase``."""
        self._phases.setdefault(position, []).append(
            (phase, time.monotonic(), time.strftime("%H:%M:%S"))
        )
        self._show()

    def end(self, position: int) -> list[tuple[str, float]]:
        """Count job ``position`` as finished; its phases, each with its seconds, in order."""
        steps = self._phases.pop(position, [])
        self._show(refresh=False)
        self.bar.update(1)  # draws the bar with the new text
        if not steps:
            return []
        ends = [t for _, t, _ in steps[1:]] + [time.monotonic()]  # each ends as the next begins
        return [(name, end - t) for (name, t, _), end in zip(steps, ends, strict=True)]

    def close(self) -> None:
        """Close the bar."""
        self.bar.close()

    def _show(self, refresh: bool = True) -> None:
        if self.bar.disable:
            return
        text = "; ".join(
            f"{self.names[k]} {steps[-1][0]} since {steps[-1][2]}"
            for k, steps in sorted(self._phases.items())
        )
        self.bar.set_postfix_str(text, refresh=refresh)


def _only(preset: Preset, models: Sequence[str]) -> Preset:
    """``preset`` with only the labels ``models`` (each must be one of its labels)."""
    labels = {*preset.models, *(m for ms in preset.block_models.values() for m in ms)}
    unknown = [m for m in models if m not in labels]
    if unknown:
        raise ValueError(f"unknown predictors {unknown} for this preset; valid: {sorted(labels)}")
    keep = set(models)
    return replace(
        preset,
        models=tuple(m for m in preset.models if m in keep),
        block_models={k: tuple(m for m in v if m in keep) for k, v in preset.block_models.items()},
    )


def _figures(
    rows: Sequence[ResultRow],
    blocks: Sequence[str],
    datas: Mapping[str, _Data],
    rollouts: Mapping[tuple[str, str], NDArray[np.float64]],
    root: Path,
    pictures: bool,
) -> list[Path]:
    """Bars per block, the paper's figures and the picture strips; the paper's figures."""
    from evaluation.figures import write_figures

    for name in blocks:
        exp = EXPERIMENTS[name]
        block_rows = [r for r in rows if r.experiment == name]
        if not block_rows or exp.curve:
            continue
        _plot(exp, block_rows, root)
        if pictures:
            chosen = {
                label: rollouts[(name, label)]
                for label in PICTURE_MODELS
                if (name, label) in rollouts
            }
            if any(label != "Stationary" for label in chosen):
                from evaluation.pictures import picture_strip

                picture_strip(
                    datas[name].test, chosen, root / f"{name}_pictures.png", title=exp.title
                )
    return list(write_figures(rows, root).values())


def _plot(exp: Experiment, rows: Sequence[ResultRow], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.4, 0.45 * len(rows)), 3.2), layout="constrained")
    names = [r.model for r in rows]
    ax.bar(names, [r.norm for r in rows], yerr=[r.norm_se for r in rows], capsize=3)
    ax.set_ylabel("normalised error $E_{av}^{norm}$")
    ax.set_title(exp.title, fontsize=10)
    ax.tick_params(axis="x", labelrotation=45)
    fig.savefig(out / f"{exp.name}.png", dpi=120)
    plt.close(fig)


def _stored_rows(exp: Experiment, preset: Preset, seed: int, scores: Path) -> list[ResultRow]:
    """The finished rows of ``exp`` under these settings that are on disk (none: ``[]``)."""
    rows = []
    labels = [*preset.models_of(exp), *(() if exp.curve else ("oracle",))]
    for label in labels:
        if exp.curve:
            for path in sorted(scores.glob(f"{exp.name}__{label}__n*__*.json")):
                n = int(path.name.split("__")[2][1:])
                key, _ = _key(exp, preset, seed, label, n_train=n)
                if path.name.endswith(f"__{key}.json"):
                    rows.append(read_score(path)[0])
            continue
        key, _ = _key(exp, preset, seed, label)
        path = scores / f"{exp.name}__{label}__{key}.json"
        if path.exists():
            row, stored_key = read_score(path)
            if stored_key == key:
                rows.append(row)
    return rows
