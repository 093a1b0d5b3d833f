"""Saving and loading models: one ``.npz`` file, plain arrays plus JSON, no pickle.

Every model file of the package is an *archive*: an ``.npz`` file whose ``__meta__``
entry is a JSON object with at least ``"format"`` and ``"version"``, beside plain numeric
or text arrays. :func:`write_archive` and :func:`read_archive` are its one writer and
reader; predictors (:func:`save_model`, format ``"forward_models.model"``) and the LWPR
regressor (:meth:`forward_models.lwpr.LWPR.save`, ``"forward_models.lwpr"``) use them.

Layout of a predictor's file:

- ``__meta__``: a JSON string ``{"format": "forward_models.model", "version": 2,
  "class": <class name>, "params": <hyperparameters>, "fitted": bool, "n_objects": n,
  "terrain": <name>, "n_train_pushes": int}``;
- ``object<i>/<key>``: the fitted objects (:meth:`ObjectSpec.to_arrays`);
- ``state/<key>``: the model's own fitted arrays.

Loading reads with ``allow_pickle=False``: a file can only ever yield numbers and text.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from push_envs.files import atomic_write
from push_envs.objects import ObjectSpec
from push_envs.terrain import Terrain

if TYPE_CHECKING:
    from forward_models.base import BaseForwardModel

__all__ = [
    "MODEL_CLASSES",
    "load_model",
    "read_archive",
    "register_model_class",
    "save_model",
    "write_archive",
]

FORMAT = "forward_models.model"
VERSION = 2  # 2: KDE/KDEF state carries the bandwidth scale used (bandwidth_scale="select")
MODEL_CLASSES: dict[str, type] = {}


def register_model_class(cls: type) -> type:
    """Class decorator: make ``cls`` loadable by :func:`load_model`."""
    MODEL_CLASSES[cls.__name__] = cls
    return cls


def _jsonable(value: Any, where: str) -> Any:
    try:
        return json.loads(json.dumps(value))
    except TypeError as exc:
        raise ValueError(f"hyperparameter {where} = {value!r} cannot be saved as JSON") from exc


def model_arrays(model: BaseForwardModel) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and arrays that describe ``model`` (used for nesting models too)."""
    params = {k: _jsonable(v, f"{type(model).__name__}.{k}") for k, v in model.get_params().items()}
    meta: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "class": type(model).__name__,
        "params": params,
        "fitted": model.is_fitted,
    }
    arrays: dict[str, np.ndarray] = {}
    if model.is_fitted:
        meta["n_objects"] = len(model.objects_)
        meta["terrain"] = model.terrain_.name
        meta["n_train_pushes"] = int(model.n_train_pushes_)
        for i, obj in enumerate(model.objects_):
            for key, value in obj.to_arrays().items():
                arrays[f"object{i}/{key}"] = value
        for key, value in model._get_state().items():
            arrays[f"state/{key}"] = np.asarray(value)
    return meta, arrays


def model_from_arrays(
    meta: dict[str, Any], arrays: dict[str, np.ndarray], source: str
) -> BaseForwardModel:
    """Rebuild a model from :func:`model_arrays` output."""
    if meta.get("format") != FORMAT:
        raise ValueError(f"{source}: not a forward-model file (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise ValueError(f"{source}: model file version {meta.get('version')} is not {VERSION}")
    name = meta.get("class")
    if name not in MODEL_CLASSES:
        raise ValueError(f"{source}: unknown model class {name!r}; known: {sorted(MODEL_CLASSES)}")
    model = MODEL_CLASSES[name](**meta["params"])
    if meta["fitted"]:
        objects = []
        for i in range(meta["n_objects"]):
            prefix = f"object{i}/"
            objects.append(
                ObjectSpec.from_arrays(
                    {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
                )
            )
        state = {k[len("state/") :]: v for k, v in arrays.items() if k.startswith("state/")}
        try:
            model._set_state(state)
        except (KeyError, ValueError, IndexError, TypeError) as exc:
            raise ValueError(
                f"{source}: the fitted state of this {name} is missing or corrupted ({exc}); "
                "refit the model on its training pushes and save it again"
            ) from exc
        model.objects_ = tuple(objects)
        model.terrain_ = Terrain(meta["terrain"])
        model.n_train_pushes_ = meta["n_train_pushes"]
    return model


def write_archive(
    path: str | os.PathLike[str], meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
) -> None:
    """Write a model file: ``meta`` as the JSON entry ``__meta__`` beside ``arrays``.

    Atomic (:func:`push_envs.files.atomic_write`); the parent folder is created.

    Args:
        path: the ``.npz`` file to write.
        meta: JSON-serialisable metadata, with ``"format"`` and ``"version"``.
        arrays: entry name to array; no object arrays (nothing is pickled).

    Raises:
        ValueError: if an array holds Python objects.
    """
    if "__meta__" in arrays:
        raise ValueError("__meta__ is the metadata entry; no array may be called so")
    for key, value in arrays.items():
        if np.asarray(value).dtype.hasobject:
            raise ValueError(f"array {key!r} holds Python objects; a model file holds none")
    entries: dict[str, Any] = {"__meta__": np.array(json.dumps(dict(meta))), **arrays}
    with atomic_write(path, suffix=".npz") as tmp:
        np.savez(tmp, **entries)


def read_archive(
    path: str | os.PathLike[str],
) -> tuple[dict[str, Any] | None, dict[str, np.ndarray]]:
    """Read a model file written by :func:`write_archive`, with ``allow_pickle=False``.

    Returns:
        ``(meta, arrays)``: the parsed ``__meta__`` (``None`` if the file has none, as an
        ``.npz`` written by other code) and every other entry.

    Raises:
        ValueError: naming the file, if it does not exist, is not an ``.npz`` archive (a
            text file, a ``.npy`` array, a truncated file), holds pickled objects, or has
            corrupted metadata.
    """
    source = repr(os.fspath(path))
    if not Path(path).is_file():
        raise ValueError(f"model file {source} does not exist")
    if not zipfile.is_zipfile(path):
        raise ValueError(
            f"{source} is not a model file: not an .npz archive (model files are written "
            "by a model's save())"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except ValueError as exc:
        if "pickle" in str(exc):  # numpy's advice to load it unsafely does not apply
            raise ValueError(
                f"{source} is not a model file: it holds pickled Python objects, which a "
                "model file never does (nothing was loaded from it)"
            ) from None
        raise ValueError(f"model file {source} is not a readable .npz file: {exc}") from exc
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise ValueError(
            f"model file {source} is not a readable .npz file (corrupted?): {exc}"
        ) from exc
    for key, value in arrays.items():
        if not isinstance(value, np.ndarray):  # a zip member that is no .npy array
            raise ValueError(f"{source} is not a model file: entry {key!r} is not an array")
    if "__meta__" not in arrays:
        return None, arrays
    try:
        meta = json.loads(str(arrays.pop("__meta__")[()]))
    except (json.JSONDecodeError, IndexError) as exc:
        raise ValueError(f"model file {source} has corrupted metadata: {exc}") from exc
    if not isinstance(meta, dict):
        raise ValueError(f"model file {source} has corrupted metadata: not a JSON object")
    return meta, arrays


def save_model(model: BaseForwardModel, path: str | Path) -> None:
    """Write ``model`` to ``path`` (``.npz``), atomically."""
    meta, arrays = model_arrays(model)
    write_archive(path, meta, arrays)


def load_model(path: str | Path) -> BaseForwardModel:
    """Read a model written by :func:`save_model` (any registered class)."""
    source = repr(str(path))
    meta, arrays = read_archive(path)
    if meta is None:
        raise ValueError(
            f"model file {source} has no __meta__ entry: not written by forward_models"
        )
    if meta.get("format") == "forward_models.lwpr":
        raise ValueError(
            f"{source} holds an LWPR regressor, not a forward model: load it with "
            "forward_models.lwpr.LWPR.load"
        )
    try:
        return model_from_arrays(meta, arrays, source)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"model file {source} is incomplete or corrupted: {exc!r}") from exc
