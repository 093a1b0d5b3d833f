"""The paper's experiments P1-P3B as one resumable run: data, models, table, plots, pictures.

``python -m evaluation run --preset quick`` (or :func:`run`) collects the pushes of each
experiment with the push worlds, fits every predictor of the preset on the training
pushes, rolls it out over the test pushes from their first observed pose and the known
finger trajectory, and writes into ``out/<preset>/`` (``custom`` for a :class:`Preset`):

- ``seed<k>/data/*.h5``: the datasets of seed ``k`` (:func:`push_envs.data.collect`; an
  interrupted collection resumes, a larger preset extends it);
- ``scores/<experiment>__<model>__<key>.json`` and ``.npy``: one result row
  (:class:`evaluation.results.ResultRow`) and its rollouts per experiment and predictor,
  written as soon as they are known. ``<key>`` is a short hash of everything that produced
  them (the experiment's definition, the preset's sizes, the seed, the predictor's
  registered name and resolved hyperparameters, also stored in the file): a rerun skips
  what is done, and a run that differs in any of these computes its own;
- ``table.csv`` and ``table.md``: normalised error E_av^norm (mean and standard error over
  the test pushes), E_av in millimetres and the fraction of steps with a penetration over
  3 mm, per experiment and predictor; the oracle row is the world's own physics from a
  predictor's information (:mod:`evaluation.oracle`);
- ``<experiment>.png``: the normalised errors as bars with standard errors (Fig. 10/14);
- ``<experiment>_pictures.png``: the first two test pushes at steps 0, 30, 60, 90 and 150,
  the true object solid and each predictor's pose as a translucent ghost (Figs. 13/15/17,
  :func:`evaluation.pictures.picture_strip`);
- ``REPORT.md``: the tables beside the paper's numbers and the verdicts on H1-H3 computed
  from them (:mod:`evaluation.report`).

The experiments (:data:`EXPERIMENTS`; :data:`DEFAULT_EXPERIMENTS` runs them all), in
simulation, all in the realistic world (``reality="realistic"``: the engine knows only the
nominal object, as the paper's knew only a model of the real one; in the ideal world the
tuned engine *is* the world, so H1-H3 cannot be judged there):

- ``P1``: action interpolation, the box, front pushes;
- ``P2``: action transfer, the polyflap (the paper's L, whose P2 is this object), trained
  on pushes from its base side (``push_side="back"``) and tested on the other side (the
  paper's Fig. 6); the library's wider ``lflap`` stays an object of its own;
- ``P3``: shape transfer, trained on the polyflap and tested on the box (P3.A);
- ``P3B``: shape transfer, trained on the box and the upright cylinder (half of the
  training pushes each) and tested on the double cylinder (the paper's P3.B).
  A predictor that cannot pool several objects runs in the paper's modular scheme
  (:class:`forward_models.ModularPredictor`: one per object, the most similar object's
  for the novel one); the factorised models pool every object into one.

Presets (:data:`PRESETS`) set the number of pushes, the predictors and their
hyperparameters (``Preset.model_params``, per registered predictor: the physics grid,
LWPR's epochs); ``quick`` takes about 90 s on two cores, ``paper`` has 400
training and 50 test pushes per experiment. Predictors are :func:`forward_models.make` names or a :data:`VARIANTS`
label (a registered predictor with other hyperparameters, such as ``KDEF-GAq-mean``,
beyond the paper). The runner itself gives a predictor only ``workers`` (if it takes
that parameter): processes, a resource that is no part of the results' key.
"""

from __future__ import annotations

import hashlib
import json
import time
import traceback
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from evaluation.metrics import normalised_error
from evaluation.report import write_report
from evaluation.results import (
    ResultRow,
    kept_still_fraction,
    read_score,
    write_score,
    write_table,
)
from push_envs.data import PushDataset, collect

if TYPE_CHECKING:
    from forward_models import BaseForwardModel

__all__ = [
    "DEFAULT_EXPERIMENTS",
    "EXPERIMENTS",
    "PRESETS",
    "VARIANTS",
    "Experiment",
    "Preset",
    "ResultRow",
    "run",
]


@dataclass(frozen=True)
class Experiment:
    """One prediction problem: where the training and the test pushes come from."""

    name: str
    title: str
    train_env: str | tuple[str, ...]  # several: the training pushes are split between them
    test_env: str
    train_kwargs: dict[str, Any] = field(default_factory=dict)
    test_kwargs: dict[str, Any] = field(default_factory=dict)
    same_pool: bool = False  # test pushes are the last ones of the training collection


# the headline world of every experiment: there the engine knows only the nominal object
_REALISTIC: dict[str, Any] = {"reality": "realistic"}

EXPERIMENTS: dict[str, Experiment] = {
    "P1": Experiment(
        "P1",
        "P1 action interpolation: box, realistic",
        "PushBox-v0",
        "PushBox-v0",
        _REALISTIC,
        _REALISTIC,
        same_pool=True,
    ),
    "P2": Experiment(
        "P2",
        "P2 action transfer: polyflap (L), base side -> other side, realistic",
        "PushPolyflap-v0",
        "PushPolyflap-v0",
        {"push_side": "back", **_REALISTIC},
        {"push_side": "front", **_REALISTIC},
    ),
    "P3": Experiment(
        "P3",
        "P3 shape transfer: polyflap -> box, realistic",
        "PushPolyflap-v0",
        "PushBox-v0",
        _REALISTIC,
        _REALISTIC,
    ),
    "P3B": Experiment(
        "P3B",
        "P3.B shape transfer: box + cylinder -> double cylinder, realistic",
        ("PushBox-v0", "PushCylinder-v0"),
        "PushDoubleCylinder-v0",
        _REALISTIC,
        _REALISTIC,
    ),
}

DEFAULT_EXPERIMENTS: tuple[str, ...] = tuple(EXPERIMENTS)
"""What :func:`run` and ``python -m evaluation run`` run unless told: every experiment."""


@dataclass(frozen=True)
class Preset:
    """Sizes, predictors and their hyperparameters of a run.

    Attributes:
        n_train: training pushes per experiment (split between several training objects,
            each getting ``ceil(n_train / n_objects)``).
        n_test: test pushes per experiment.
        models: the predictors' labels in the table: :func:`forward_models.make` names or
            :data:`VARIANTS` labels.
        model_params: hyperparameters per registered predictor name (as spelled in
            ``models`` or in a variant), given to every label that builds it; a variant's
            own parameters win. A predictor not named here keeps its defaults.
    """

    n_train: int
    n_test: int
    models: tuple[str, ...]
    model_params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)


VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    # each step the product's mean instead of its mode (forward_models/kde/model.py)
    "KDEF-GAq-mean": ("KDEF-GAq", {"point_estimate": "mean"}),
}
"""Predictor labels of the tables that are a registered name with other hyperparameters."""

_MODELS = (
    "Stationary",
    "LWPR-G",
    "KDEF-Gq",
    "KDEF-GAq",
    "KDEF-GAEq",
    "KDEF-GAq-mean",
    "PyBullet",
)
_QUICK_PHYSICS_GRID = {  # 2 x 2 x 2 of Table 2's 5 x 5 x 5 (the paper preset's)
    "restitution_grid": (0.125, 0.25),
    "friction_grid": (0.25, 0.5),
    "finger_friction_grid": (0.25, 0.5),
}
PRESETS: dict[str, Preset] = {
    "tiny": Preset(6, 2, ("Stationary", "KDEF-Gq"), model_params={"LWPR-G": {"epochs": 1}}),
    "quick": Preset(
        60,
        10,
        _MODELS,
        model_params={
            "PyBullet": {**_QUICK_PHYSICS_GRID, "max_tuning_pushes": 10},
            "LWPR-G": {"epochs": 2},
        },
    ),
    # the physics grid is TunedPyBullet's default, Table 2
    "paper": Preset(
        400,
        50,
        _MODELS,
        model_params={"PyBullet": {"max_tuning_pushes": 50}, "LWPR-G": {"epochs": 5}},
    ),
}


def _check_preset(preset: Preset) -> None:
    """Refuse what would silently do something else than asked (a misspelt predictor)."""
    import forward_models

    if "oracle" in preset.models:
        raise ValueError("'oracle' is the runner's own row; it cannot be a preset model")
    known = set(forward_models.available()) | {_settings(m, preset)[0] for m in preset.models}
    unknown = sorted(set(preset.model_params) - known)
    if unknown:
        raise ValueError(
            f"model_params for unknown predictors {unknown}; registered: "
            f"{forward_models.available()}"
        )


def _settings(label: str, preset: Preset) -> tuple[str, dict[str, Any]]:
    """The registered name and the hyperparameters ``preset`` gives the predictor ``label``."""
    registered, variant = VARIANTS.get(label, (label, {}))
    return registered, {**preset.model_params.get(registered, {}), **variant}


def _build(
    label: str, preset: Preset, workers: int, n_objects: int = 1
) -> tuple[BaseForwardModel, str]:
    """The predictor ``label`` for training data of ``n_objects`` objects, and its paper name.

    The paper name is the registered predictor's own (it begins its warnings); a modular
    predictor's is that of the predictors it holds.
    """
    import forward_models

    registered, params = _settings(label, preset)
    model = forward_models.make(registered, **params)
    if "workers" in model.get_params() and "workers" not in params:
        params["workers"] = workers
        model = forward_models.make(registered, **params)
    name = str(model.name)
    if n_objects > 1 and not model.accepts_several_objects:
        return forward_models.ModularPredictor(base=registered, base_params=params), name
    return model, name


def _model(label: str, preset: Preset, workers: int, n_objects: int = 1) -> BaseForwardModel:
    """The predictor ``label`` of a table, for training data of ``n_objects`` objects."""
    return _build(label, preset, workers, n_objects)[0]


def _json_value(value: Any) -> Any:
    """``json.dumps``'s fallback for the NumPy values a hyperparameter may hold."""
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    raise TypeError(
        f"cannot key results by a setting of type {type(value).__name__} ({value!r}); "
        "give predictors numbers, texts, lists or mappings"
    )


def _key(exp: Experiment, preset: Preset, seed: int, label: str) -> tuple[str, dict[str, Any]]:
    """Short hash of what produces ``label``'s result on ``exp``, and that (JSON-ready).

    The predictor enters with every hyperparameter it resolves to (its defaults too), so
    a changed default recomputes; ``workers`` is left out: it changes no result.
    """
    import forward_models

    if label == "oracle":
        predictor: dict[str, Any] = {"name": "oracle"}
    else:
        registered, params = _settings(label, preset)
        resolved = forward_models.registry.resolved_params(registered, **params)
        resolved.pop("workers", None)
        predictor = {"name": registered, "params": resolved}
    definition = {k: v for k, v in asdict(exp).items() if k != "title"}  # title: cosmetic
    produced_by = {
        "experiment": definition,
        "n_train": preset.n_train,
        "n_test": preset.n_test,
        "seed": seed,
        "predictor": predictor,
    }
    text = json.dumps(produced_by, sort_keys=True, default=_json_value)
    return hashlib.sha256(text.encode()).hexdigest()[:12], json.loads(text)


def _datasets(
    exp: Experiment, preset: Preset, root: Path, seed: int, workers: int
) -> tuple[PushDataset, PushDataset]:
    """Training and test pushes of ``exp`` (collected once into ``root``, resumable)."""
    root.mkdir(parents=True, exist_ok=True)

    def get(env_id: str, n: int, s: int, kwargs: dict[str, Any], tag: str) -> PushDataset:
        path = root / f"{exp.name}_{tag}.h5"
        # a progress bar on a terminal, none in logs
        return collect(env_id, n, seed=s, path=path, workers=workers, progress=None, **kwargs)

    if exp.same_pool:
        if not isinstance(exp.train_env, str):
            raise ValueError(f"{exp.name}: the test pushes can share the pool of one env only")
        pool = get(exp.train_env, preset.n_train + preset.n_test, seed, exp.train_kwargs, "pool")
        return pool.split(preset.n_train)
    if isinstance(exp.train_env, str):
        train = get(exp.train_env, preset.n_train, seed, exp.train_kwargs, "train")
    else:
        share = -(-preset.n_train // len(exp.train_env))
        train = PushDataset.concatenate(
            get(env, share, seed + 2 + k, exp.train_kwargs, f"train{k}")
            for k, env in enumerate(exp.train_env)
        )
    test = get(exp.test_env, preset.n_test, seed + 1, exp.test_kwargs, "test")
    return train, test


def _tuned_parameters(model: BaseForwardModel) -> dict[str, Any] | None:
    """The grid-searched parameters of a tuned engine (per object if modular), else None."""
    from forward_models import ModularPredictor, TunedPyBullet

    if isinstance(model, ModularPredictor):
        parts = {key[0]: _tuned_parameters(m) for key, m in model.predictors_.items()}
        return parts if all(p is not None for p in parts.values()) else None
    if isinstance(model, TunedPyBullet):
        return {
            "restitution": model.restitution_,
            "friction": model.friction_,
            "finger_friction": model.finger_friction_,
        }
    return None


def _relabel(message: str, label: str, names: Sequence[str]) -> str:
    """``message`` with a leading ``"<name>:"`` of one of ``names`` made ``"<label>:"``.

    A predictor's warnings begin with its paper name; the row of a variant (e.g.
    ``KDEF-GAq-mean``) must not read as the plain predictor's.
    """
    for name in names:
        if message.startswith(f"{name}:"):
            return label + message[len(name) :]
    return message


def _terrain(dataset: PushDataset) -> str:
    """The one terrain of ``dataset``'s pushes (their ``context.terrain``)."""
    terrains = sorted({c.terrain for c in dataset.contexts})
    if len(terrains) != 1:
        raise ValueError(f"a test set must have one terrain, got {terrains}")
    return terrains[0]


def _evaluate(
    exp: Experiment,
    preset: Preset,
    seed: int,
    train: PushDataset,
    test: PushDataset,
    workers: int,
    scores: Path,
    log: Callable[[str], object],
) -> tuple[list[ResultRow], dict[str, NDArray[np.float64]], dict[str, str]]:
    """Every predictor of ``preset`` on ``exp`` (cached rows), and their rollouts.

    A predictor that raises is recorded as failed (its traceback in
    ``scores/<stem>.failed.txt``) and the others go on; a rerun tries it again.

    Returns:
        The rows in the order of ``preset.models`` then the oracle, each label's
        predicted object poses ``(K, T+1, 7)`` of the ``K`` test pushes, and the failed
        labels with their error.
    """
    scores.mkdir(parents=True, exist_ok=True)
    pose0 = np.stack([e.object_poses[0] for e in test])
    finger = test.stack("finger_poses")
    truth = test.stack("object_poses_true")
    _terrain(test)  # one terrain, checked before any fit
    rows, rollouts = [], {}
    failures: dict[str, str] = {}
    for label in (*preset.models, "oracle"):
        key, produced_by = _key(exp, preset, seed, label)
        stem = f"{exp.name}__{label}__{key}"
        path, rollout_path = scores / f"{stem}.json", scores / f"{stem}.npy"
        if path.exists() and rollout_path.exists():
            row, stored_key = read_score(path)
            if stored_key == key:  # else: a file renamed by hand; recompute
                rows.append(row)
                rollouts[label] = np.load(rollout_path, allow_pickle=False)
                continue
        try:
            row, pred = _score(exp, preset, label, train, test, workers, (pose0, finger, truth))
        except Exception as err:  # a failed job is recorded; the others go on
            trace = scores / f"{stem}.failed.txt"
            trace.write_text(traceback.format_exc())
            failures[label] = f"{type(err).__name__}: {err}"
            log(f"  {exp.name} {label:13s} FAILED ({failures[label]}); traceback in {trace}")
            continue
        np.save(rollout_path, pred, allow_pickle=False)
        write_score(path, row, key=key, produced_by=produced_by)
        (scores / f"{stem}.failed.txt").unlink(missing_ok=True)  # an earlier failure, retried
        log(f"  {exp.name} {label:13s} E_norm {row.norm:.3f} +/- {row.norm_se:.3f}")
        rows.append(row)
        rollouts[label] = pred
    return rows, rollouts, failures


def _score(
    exp: Experiment,
    preset: Preset,
    label: str,
    train: PushDataset,
    test: PushDataset,
    workers: int,
    arrays: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
) -> tuple[ResultRow, NDArray[np.float64]]:
    """Fit ``label`` on ``train``, roll it out over ``test``; its row and its rollouts."""
    from evaluation.oracle import oracle_rollouts

    pose0, finger, truth = arrays
    t0 = time.perf_counter()
    names: tuple[str, ...] = ()
    tuned = None
    still = 0.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        if label == "oracle":
            pred = oracle_rollouts(test)
        else:
            model, name = _build(label, preset, workers, len(train.objects))
            model.fit(train)
            pred, info = model.predict_rollout(
                pose0, finger, obj=test.obj, random_state=0, return_info=True
            )
            still = kept_still_fraction(info, pred)
            tuned = _tuned_parameters(model)
            names = (_settings(label, preset)[0], name)
    texts = [_relabel(str(w.message), label, names) for w in caught]
    result = normalised_error(
        truth, pred, obj=test.obj, finger_poses=finger, terrain=_terrain(test)
    )
    row = ResultRow.from_error(
        exp.name,
        label,
        result,
        seconds=time.perf_counter() - t0,
        kept_still_fraction=still,
        warnings=texts,
        tuned_parameters=tuned,
    )
    return row, pred


def _plot(exp: Experiment, rows: Sequence[ResultRow], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.2), layout="constrained")
    names = [r.model for r in rows]
    ax.bar(names, [r.norm for r in rows], yerr=[r.norm_se for r in rows], capsize=3)
    ax.set_ylabel("normalised error $E_{av}^{norm}$")
    ax.set_title(exp.title, fontsize=10)
    ax.tick_params(axis="x", labelrotation=30)
    fig.savefig(out / f"{exp.name}.png", dpi=120)
    plt.close(fig)


def _pictures(
    exp: Experiment, test: PushDataset, rollouts: Mapping[str, NDArray[np.float64]], out: Path
) -> None:
    """Frames of the first two test pushes: the true object and each predictor's ghost."""
    from evaluation.pictures import picture_strip

    if any(label != "Stationary" for label in rollouts):
        picture_strip(test, rollouts, out / f"{exp.name}_pictures.png", title=exp.title)


def run(
    preset: str | Preset = "quick",
    *,
    experiments: Sequence[str] = DEFAULT_EXPERIMENTS,
    out: str | Path = "results",
    seed: int = 0,
    workers: int = 2,
    pictures: bool = True,
    log: Callable[[str], object] = print,
) -> list[ResultRow]:
    """Run the experiments of a preset; returns the table rows (also written to ``out``).

    Args:
        preset: a :data:`PRESETS` name or a :class:`Preset`.
        experiments: names from :data:`EXPERIMENTS`.
        out: results directory (``out/<preset name>/``, ``out/custom/`` for a
            :class:`Preset`).
        seed: seed of the pushes (training ``seed``, separate test sets ``seed + 1``,
            the ``k``-th of several training objects ``seed + 2 + k``).
        workers: processes for collecting pushes and tuning the physics engine.
        pictures: render the predicted-vs-actual pictures.
        log: where progress lines go.

    Returns:
        One row per experiment and predictor (in the order of ``experiments``, then of
        the preset's models, then the oracle).

    Raises:
        ValueError: for an unknown preset, experiment or ``model_params`` predictor, or an
            unreadable score file (naming it).
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; valid: {list(PRESETS)}")
        label, spec = preset, PRESETS[preset]
    else:
        label, spec = "custom", preset
    unknown = [e for e in experiments if e not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown experiments {unknown}; valid: {list(EXPERIMENTS)}")
    _check_preset(spec)
    root = Path(out) / label
    root.mkdir(parents=True, exist_ok=True)
    rows: list[ResultRow] = []
    failed: dict[tuple[str, str], str] = {}
    for name in experiments:
        exp = EXPERIMENTS[name]
        log(f"{exp.title}: {spec.n_train} training, {spec.n_test} test pushes")
        train, test = _datasets(exp, spec, root / f"seed{seed}" / "data", seed, workers)
        exp_rows, rollouts, exp_failed = _evaluate(
            exp, spec, seed, train, test, workers, root / "scores", log
        )
        rows += exp_rows
        failed.update({(name, label): error for label, error in exp_failed.items()})
        _plot(exp, exp_rows, root)
        if pictures:
            _pictures(exp, test, rollouts, root)
    # the table shows every result of these settings on disk, also of experiments not run now
    by_experiment = {name: [r for r in rows if r.experiment == name] for name in experiments}
    for name in EXPERIMENTS:
        if name not in by_experiment:
            by_experiment[name] = _stored_rows(EXPERIMENTS[name], spec, seed, root / "scores")
    every = [r for name in EXPERIMENTS for r in by_experiment[name]]
    write_table(every, root, failed=failed)
    write_report(
        every,
        root,
        title=f"Kopicki et al. reproduced: the {label} preset, seed {seed}",
        expected_models=(*spec.models, "oracle"),
        failed=failed,
    )
    log(f"results in {root}/ (table.md, table.csv, REPORT.md, P*.png)")
    return rows


def _stored_rows(exp: Experiment, preset: Preset, seed: int, scores: Path) -> list[ResultRow]:
    """The finished rows of ``exp`` under these settings that are on disk (none: ``[]``)."""
    rows = []
    for label in (*preset.models, "oracle"):
        key, _ = _key(exp, preset, seed, label)
        path = scores / f"{exp.name}__{label}__{key}.json"
        if path.exists():
            row, stored_key = read_score(path)
            if stored_key == key:
                rows.append(row)
    return rows
