"""The paper's experiments P1-P3 as one resumable run: data, models, table, plots, pictures.

``python -m evaluation run --preset quick`` (or :func:`run`) collects the pushes of each
experiment with the push worlds, fits every predictor of the preset on the training
pushes, rolls it out over the test pushes from their first observed pose and the known
finger trajectory, and writes into ``out/<preset>/``:

- ``data/*.h5``: the datasets (:func:`push_envs.data.collect`; an interrupted collection
  resumes);
- ``scores/<experiment>__<model>.json``: one result per experiment and predictor, written
  as soon as it is known, so a rerun skips what is done;
- ``table.csv`` and ``table.md``: normalised error E_av^norm (mean and standard error over
  the test pushes), E_av in millimetres and the fraction of steps with a penetration over
  3 mm, per experiment and predictor; the oracle row is the world's own physics from a
  predictor's information (:mod:`evaluation.oracle`);
- ``<experiment>.png``: the normalised errors as bars with standard errors (Fig. 10/14);
- ``<experiment>_pictures.png``: the first test push at its last step, the true object
  solid and each predictor's final pose as a ghost (Fig. 13/15).

The experiments (:data:`EXPERIMENTS`), in simulation:

- ``P1``: action interpolation, the box, ``reality="realistic"``, front pushes;
- ``P2``: action transfer, the L-flap, ideal, trained on pushes from its base side
  (``push_side="back"``) and tested on the other side (the paper's Fig. 6);
- ``P3``: shape transfer, trained on the polyflap and tested on the box (P3.A), ideal;
- ``P3B``: shape transfer, trained on the box and the upright cylinder (half of the
  training pushes each) and tested on the double cylinder (the paper's P3.B), ideal.
  A predictor that cannot pool several objects runs in the paper's modular scheme
  (:class:`forward_models.ModularPredictor`: one per object, the most similar object's
  for the novel one); the factorised models pool every object into one.

Presets (:data:`PRESETS`) set the number of pushes, the predictors and the physics grid;
``quick`` takes a few minutes on two cores, ``paper`` the sizes of the issue figures.
Predictors are :func:`forward_models.make` names or a :data:`VARIANTS` label (a registered
predictor with other hyperparameters, such as ``KDEF-GAq-mean``, beyond the paper).
"""

from __future__ import annotations

import csv
import json
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from evaluation.metrics import ErrorResult, normalised_error
from push_envs.data import PushDataset, collect

__all__ = ["EXPERIMENTS", "PRESETS", "VARIANTS", "Experiment", "Preset", "run"]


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


EXPERIMENTS: dict[str, Experiment] = {
    "P1": Experiment(
        "P1",
        "P1 action interpolation: box, realistic",
        "PushBox-v0",
        "PushBox-v0",
        {"reality": "realistic"},
        {"reality": "realistic"},
        same_pool=True,
    ),
    "P2": Experiment(
        "P2",
        "P2 action transfer: L-flap, base side -> other side",
        "PushLFlap-v0",
        "PushLFlap-v0",
        {"push_side": "back"},
        {"push_side": "front"},
    ),
    "P3": Experiment(
        "P3",
        "P3 shape transfer: polyflap -> box",
        "PushPolyflap-v0",
        "PushBox-v0",
    ),
    "P3B": Experiment(
        "P3B",
        "P3.B shape transfer: box + cylinder -> double cylinder",
        ("PushBox-v0", "PushCylinder-v0"),
        "PushDoubleCylinder-v0",
    ),
}


@dataclass(frozen=True)
class Preset:
    """Sizes and predictors of a run (``models`` are :func:`forward_models.make` names)."""

    n_train: int
    n_test: int
    models: tuple[str, ...]
    physics_grid: dict[str, tuple[float, ...]] | None = None  # None: Table 2
    max_tuning_pushes: int = 50
    lwpr_epochs: int = 5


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
PRESETS: dict[str, Preset] = {
    "tiny": Preset(6, 2, ("Stationary", "KDEF-Gq"), lwpr_epochs=1),
    "quick": Preset(
        60,
        10,
        _MODELS,
        physics_grid={
            "restitution_grid": (0.125, 0.25),
            "friction_grid": (0.25, 0.5),
            "finger_friction_grid": (0.25, 0.5),
        },
        max_tuning_pushes=10,
        lwpr_epochs=2,
    ),
    "paper": Preset(400, 50, _MODELS),
}


def _model(name: str, preset: Preset, workers: int, n_objects: int = 1):
    """The predictor ``name`` of a table, for training data of ``n_objects`` objects."""
    import forward_models

    registered, params = VARIANTS.get(name, (name, {}))
    if registered == "PyBullet":
        params = {
            "max_tuning_pushes": preset.max_tuning_pushes,
            "workers": workers,
            **(preset.physics_grid or {}),
            **params,
        }
    elif registered.startswith("LWPR"):
        params = {"epochs": preset.lwpr_epochs, **params}
    model = forward_models.make(registered, **params)
    if n_objects > 1 and not model.accepts_several_objects:
        return forward_models.ModularPredictor(base=registered, base_params=params)
    return model


def _datasets(exp: Experiment, preset: Preset, root: Path, seed: int, workers: int):
    """Training and test pushes of ``exp`` (collected once, resumable)."""
    root.mkdir(parents=True, exist_ok=True)

    def get(env_id: str, n: int, s: int, kwargs: dict[str, Any], tag: str) -> PushDataset:
        path = root / f"{exp.name}_{tag}.h5"
        return collect(env_id, n, seed=s, path=path, workers=workers, progress=False, **kwargs)

    if exp.same_pool:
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


def _score_record(model: str, result: ErrorResult, seconds: float, extra: dict) -> dict:
    return {
        "model": model,
        "norm": result.norm,
        "norm_se": result.norm_se,
        "avg_mm": 1e3 * result.avg,
        "avg_se_mm": 1e3 * result.avg_se,
        "penetration_fraction": result.penetration_fraction,
        "table_penetration_fraction": result.table_penetration_fraction,
        "finger_penetration_fraction": result.finger_penetration_fraction,
        "n_pushes": result.n_pushes,
        "seconds": seconds,
        **extra,
    }


def _tuned_parameters(model) -> dict[str, Any]:
    """The grid-searched parameters of a tuned engine (per object if modular)."""
    from forward_models import ModularPredictor

    if isinstance(model, ModularPredictor):
        return {key[0]: _tuned_parameters(m) for key, m in model.predictors_.items()}
    return {
        "restitution": model.restitution_,
        "friction": model.friction_,
        "finger_friction": model.finger_friction_,
    }


def _evaluate(
    exp: Experiment, preset: Preset, train, test, workers: int, scores: Path, log
) -> tuple[list[dict], dict[str, np.ndarray]]:
    """Every predictor of ``preset`` on ``exp`` (cached records), and their rollouts."""
    from evaluation.oracle import oracle_rollouts

    scores.mkdir(parents=True, exist_ok=True)
    pose0 = np.stack([e.object_poses[0] for e in test])
    finger = test.stack("finger_poses")
    truth = test.stack("object_poses_true")
    records, rollouts = [], {}
    for name in (*preset.models, "oracle"):
        path = scores / f"{exp.name}__{name}.json"
        rollout_path = scores / f"{exp.name}__{name}.npy"
        if path.exists() and rollout_path.exists():
            records.append(json.loads(path.read_text()))
            rollouts[name] = np.load(rollout_path, allow_pickle=False)
            continue
        t0 = time.perf_counter()
        extra: dict[str, Any] = {}
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            if name == "oracle":
                pred = oracle_rollouts(test)
            else:
                model = _model(name, preset, workers, len(train.objects)).fit(train)
                pred = model.predict_rollout(pose0, finger, obj=test.obj, random_state=0)
                if name == "PyBullet":
                    extra = _tuned_parameters(model)
        extra["warnings"] = sorted({str(w.message) for w in caught})
        result = normalised_error(truth, pred, obj=test.obj, finger_poses=finger)
        record = _score_record(name, result, time.perf_counter() - t0, extra)
        np.save(rollout_path, pred, allow_pickle=False)
        path.write_text(json.dumps(record, indent=1))
        log(f"  {exp.name} {name:13s} E_norm {result.norm:.3f} +/- {result.norm_se:.3f}")
        records.append(record)
        rollouts[name] = pred
    return records, rollouts


def _write_table(rows: list[dict], out: Path) -> None:
    keys = ["experiment", "model", "norm", "norm_se", "avg_mm", "avg_se_mm"]
    keys += ["penetration_fraction", "table_penetration_fraction", "finger_penetration_fraction"]
    keys += ["n_pushes", "seconds"]
    with open(out / "table.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "| experiment | predictor | E_av^norm | E_av (mm) | penetration > 3 mm |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['experiment']} | {r['model']} | {r['norm']:.3f} ± {r['norm_se']:.3f} | "
            f"{r['avg_mm']:.1f} ± {r['avg_se_mm']:.1f} | {100 * r['penetration_fraction']:.1f}% |"
        )
    (out / "table.md").write_text("\n".join(lines) + "\n")


def _plot(exp: Experiment, records: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.2), layout="constrained")
    names = [r["model"] for r in records]
    ax.bar(names, [r["norm"] for r in records], yerr=[r["norm_se"] for r in records], capsize=3)
    ax.set_ylabel("normalised error $E_{av}^{norm}$")
    ax.set_title(exp.title, fontsize=10)
    ax.tick_params(axis="x", labelrotation=30)
    fig.savefig(out / f"{exp.name}.png", dpi=120)
    plt.close(fig)


def _pictures(exp: Experiment, test: PushDataset, rollouts: dict[str, np.ndarray], out: Path):
    """The first test push at its last step: true object solid, a predictor's as a ghost."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from push_envs.rendering import Camera
    from push_envs.scene import PushScene
    from push_envs.terrain import get_terrain

    ep = test[0]
    names = [n for n in rollouts if n != "Stationary"]
    scene = PushScene(get_terrain(ep.context.terrain))
    camera = Camera(width=320, height=240)
    try:
        scene.load(ep.obj, ep.object_poses_true[-1], ep.finger_poses[-1, :3])
        images = []
        for name in names:
            scene.set_ghosts(rollouts[name][0, -1:])
            images.append(camera.render(scene.client, ep.object_poses_true[-1, :3]))
        scene.set_ghosts(None)
    finally:
        scene.close()
    cols = min(3, len(images))
    rows = -(-len(images) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, name, image in zip(axes.ravel(), names, images, strict=False):
        ax.imshow(image)
        ax.set_title(f"{name} (ghost) vs truth", fontsize=9)
    fig.suptitle(f"{exp.title}: test push 0, step {ep.n_steps}", fontsize=10)
    fig.savefig(out / f"{exp.name}_pictures.png", dpi=100)
    plt.close(fig)


def run(
    preset: str | Preset = "quick",
    *,
    experiments: tuple[str, ...] = ("P1", "P2", "P3"),
    out: str | Path = "results",
    seed: int = 0,
    workers: int = 2,
    pictures: bool = True,
    log=print,
) -> list[dict]:
    """Run the experiments of a preset; returns the table rows (also written to ``out``).

    Args:
        preset: a :data:`PRESETS` name or a :class:`Preset`.
        experiments: names from :data:`EXPERIMENTS`.
        out: results directory (``out/<preset name>/``).
        seed: seed of the pushes (training ``seed``, separate test sets ``seed + 1``,
            the ``k``-th of several training objects ``seed + 2 + k``).
        workers: processes for collecting pushes and tuning the physics engine.
        pictures: render the predicted-vs-actual pictures.
        log: where progress lines go.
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
    root = Path(out) / label
    root.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in experiments:
        exp = EXPERIMENTS[name]
        log(f"{exp.title}: {spec.n_train} training, {spec.n_test} test pushes")
        train, test = _datasets(exp, spec, root / "data", seed, workers)
        records, rollouts = _evaluate(exp, spec, train, test, workers, root / "scores", log)
        rows += [{"experiment": name, **r} for r in records]
        _plot(exp, records, root)
        if pictures:
            _pictures(exp, test, rollouts, root)
    _write_table(rows, root)
    log(f"results in {root}/ (table.md, table.csv, P*.png)")
    return rows
