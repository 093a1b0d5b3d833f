"""Presets: the sizes, predictors and hyperparameters of a run, and how folds cut a pool.

A :class:`Preset` says how many pushes each block trains and tests on, which predictors
(table labels: :func:`forward_models.make` names, ``"oracle"`` for the world's own physics,
or :data:`VARIANTS`) run where, with which hyperparameters, and how many
cross-validation folds cut the pool of a block with ``same_pool``. :data:`PRESETS` holds
the named ones: ``tiny`` (a smoke run), ``quick`` (every block at small sizes, minutes on
two cores) and ``paper`` (the sizes of the paper's Sections 9-10, every Table 3 variant).

Cross-validation (``Preset.folds`` > 1): the pool holds ``n_train + 2 * n_test`` pushes,
cut into ``folds`` consecutive test folds (:func:`fold_indices`); each fold trains on the
rest, from which model selection inside ``fit`` holds out ``n_test`` pushes
(``select_fraction``, :func:`job_params`): with the paper's sizes and ten folds, its 400
training, 50 hold-out and 50 test pushes of the box.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from evaluation.blocks import ENGINE, EXPERIMENTS, GROUPS, IDEAL, ORACLE, Experiment

__all__ = [
    "BEYOND_THE_PAPER",
    "ENSEMBLES",
    "HYBRIDS",
    "NO_RESULT_SETTINGS",
    "PICTURE_MODELS",
    "PRESETS",
    "VARIANTS",
    "Preset",
    "check_preset",
    "fold_indices",
    "job_params",
    "labels_of",
    "model_settings",
    "only_models",
    "pool_size",
    "preset_named",
]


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
        ideal_engine: run the tuned engine in the ideal world too, where it is the world
            (a check of its tuning); ``False``: leave it out there.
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
    ideal_engine: bool = False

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
        if exp.world == IDEAL and not self.ideal_engine:
            labels = tuple(m for m in labels if not _engine_based(model_settings(m, self)[0]))
        return tuple(labels)


def _engine_based(registered: str) -> bool:
    """Whether a registered predictor is the tuned engine or built on it (``Hybrid-GA``)."""
    import forward_models

    return issubclass(forward_models.registry.spec(registered).cls, forward_models.TunedPyBullet)


VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    # each step the product's mean instead of its mode (forward_models.kde.step.mean_motion)
    "KDEF-GAq-mean": ("KDEF-GAq", {"point_estimate": "mean"}),
}
"""Predictor labels of the tables that are a registered name with other hyperparameters."""

PICTURE_MODELS = (
    "KDEF-Gq",
    "KDEF-GAq",
    "KDEF-GAEq",
    "LWPR-G",
    ENGINE,
    "Hybrid-GA",
    "PE-GA",
    ORACLE,
)
"""The predictors drawn in the pictures (those a block has), to keep them readable."""

NO_RESULT_SETTINGS = ("workers", "n_scenes")
"""Hyperparameters that spread the work (processes, scenes side by side) and change no
result beyond rounding (a hybrid's rollouts agree to 1e-9 m for any ``n_scenes``): left
out of the result keys."""

_LWPR = ("LWPR-G", "LWPR-GA", "LWPR-GAE")
HYBRIDS = ("Hybrid-G", "Hybrid-GA")
"""The tuned engine corrected by data (beyond the paper): the engine's grid, shared."""
ENSEMBLES = ("PE-G", "PE-GA", "PE-GAE")
"""The probabilistic ensembles of neural networks (beyond the paper)."""
BEYOND_THE_PAPER = (*HYBRIDS, *ENSEMBLES)
"""The predictors beyond the paper's, in every table beside the paper's."""


def _table3(rotations: str, beyond: tuple[str, ...] = BEYOND_THE_PAPER) -> tuple[str, ...]:
    """Table 3's predictors (density models with ``rotations``), then ``beyond`` and the oracle.

    ``rotations``: ``"eqv"`` or ``"q"``; the engine follows the paper's learners.
    """
    kde = (f"{a}-{i}{r}" for a in ("KDE", "KDEF") for i in ("G", "GA", "GAE") for r in rotations)
    return ("Stationary", *kde, *_LWPR, ENGINE, *beyond, ORACLE)


_TABLE3 = _table3("eqv")
# P2 and P3: every algorithm x information with P1's best rotation (Gauss-quaternion)
_TRANSFER = _table3("q")
# the quick preset: one of each beyond the paper, to stay within minutes
_QUICK = _table3("q", ("Hybrid-GA", "PE-GA"))
_UNEVEN = ("Stationary", "KDEF-GAq", ENGINE, "Hybrid-GA", "PE-GA", ORACLE)
_CURVE = ("KDEF-GAq", "LWPR-G", ENGINE, "Hybrid-GA", "PE-GA")
_QUICK_PHYSICS_GRID = {  # 2 x 2 x 2 of Table 2's 5 x 5 x 5 (the paper preset's)
    "restitution_grid": (0.125, 0.25),
    "friction_grid": (0.25, 0.5),
    "finger_friction_grid": (0.25, 0.5),
}
PRESETS: dict[str, Preset] = {
    "tiny": Preset(6, 2, ("Stationary", "KDEF-Gq", ORACLE), model_params={"LWPR-G": {"epochs": 1}}),
    "quick": Preset(
        40,
        10,
        _QUICK,
        model_params={
            # the hybrids' engine searches the engine's grid (shares_engine_search)
            **{m: {**_QUICK_PHYSICS_GRID, "max_tuning_pushes": 10} for m in (ENGINE, *HYBRIDS)},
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
            **{m: {"max_tuning_pushes": 50} for m in (ENGINE, *HYBRIDS)},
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


def preset_named(preset: str | Any, table: Mapping[str, Any]) -> tuple[str, Any]:
    """``(name, preset)`` of a name of ``table``, or ``("custom", preset)`` of a preset object.

    Raises:
        ValueError: for a name ``table`` does not hold, listing the valid ones.
    """
    if not isinstance(preset, str):
        return "custom", preset
    if preset not in table:
        raise ValueError(f"unknown preset {preset!r}; valid: {list(table)}")
    return preset, table[preset]


def check_preset(preset: Preset) -> None:
    """Refuse what would silently do something else than asked (a misspelt predictor)."""
    import forward_models

    registered = set(forward_models.available())
    labels = labels_of(preset)
    unknown_labels = sorted(m for m in labels if m not in registered and m not in VARIANTS)
    if unknown_labels:
        raise ValueError(
            f"unknown predictors {unknown_labels}; registered: {sorted(registered)}, "
            f"variants: {sorted(VARIANTS)}"
        )
    known = registered | {model_settings(m, preset)[0] for m in labels}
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


def labels_of(preset: Preset) -> set[str]:
    """Every predictor label ``preset`` runs somewhere."""
    return {*preset.models, *(m for ms in preset.block_models.values() for m in ms)}


def model_settings(label: str, preset: Preset) -> tuple[str, dict[str, Any]]:
    """The registered name and the hyperparameters ``preset`` gives the predictor ``label``."""
    registered, variant = VARIANTS.get(label, (label, {}))
    return registered, {**preset.model_params.get(registered, {}), **variant}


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


def job_params(
    label: str, preset: Preset, exp: Experiment | None, workers: int
) -> tuple[str, dict[str, Any]]:
    """The registered name and the hyperparameters of ``label``'s jobs on ``exp``.

    ``exp=None``: the preset's own settings, as on a block without folds. Under
    cross-validation a predictor that selects on held-out pushes holds out the
    size of the test set (``select_fraction``); the runner's ``workers`` go to a
    predictor that takes them (processes, no part of any result).
    """
    import forward_models

    registered, params = model_settings(label, preset)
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


def only_models(preset: Preset, models: Sequence[str]) -> Preset:
    """``preset`` with only the labels ``models``.

    A label of the preset keeps the blocks it runs in; any other registered predictor or
    :data:`VARIANTS` label (``KDEF-GAq-mean``) runs wherever the preset's default list does,
    with the preset's settings for its registered name.

    Raises:
        ValueError: for a label that is neither, listing the valid ones.
    """
    import forward_models

    own = labels_of(preset)
    known = own | set(forward_models.available()) | set(VARIANTS)
    unknown = [m for m in models if m not in known]
    if unknown:
        raise ValueError(f"unknown predictors {unknown}; valid: {sorted(known)}")
    keep = set(models)
    extra = tuple(m for m in dict.fromkeys(models) if m not in own)
    return replace(
        preset,
        models=tuple(m for m in preset.models if m in keep) + extra,
        block_models={k: tuple(m for m in v if m in keep) for k, v in preset.block_models.items()},
    )
