"""HDF5 storage of push datasets, written push by push.

Schema (version 1)::

    /                          attrs: format = "push_envs.PushDataset", version = 1,
                                      collection = JSON of the collect() call (optional)
    /contexts/<k>/             attrs: settings = JSON of PushContext.settings()
    /contexts/<k>/object/      the ObjectSpec: dataset "meta" (JSON string) and
                               "part<i>" (V_i, 3) float64 convex-part vertices (m)
    /episodes/<index:06d>/     datasets:
                                 finger_poses       (T+1, 7) float64
                                 object_poses       (T+1, 7) float64  observed
                                 object_poses_true  (T+1, 7) float64
                                 contacts           (T+1,)   bool
                               attrs: context (int k), seed (int, -1 if none),
                                      object_table_friction (float, NaN if none),
                                      push (JSON of ConePush.to_dict(), "" if none)

Poses are ``[x, y, z, qx, qy, qz, qw]`` in frame O, metres. Episode datasets carry
Fletcher-32 checksums, so corrupted bytes fail the read. A push is written under a
temporary name and moved to its final name only once complete, and the file is closed
after each push: an interrupted collection keeps every completed push, and a reader never
sees a half-written one. Nothing in the file is ever executed (no pickle).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from push_envs.cone import ConePush
from push_envs.data.episode import PushContext, PushDataset, PushEpisode
from push_envs.files import atomic_write
from push_envs.objects import ObjectSpec

__all__ = ["FORMAT", "VERSION", "append_episode", "read_dataset", "write_dataset"]

FORMAT = "push_envs.PushDataset"
VERSION = 1
_PARTIAL = "_partial"
_EPISODE_NAME = re.compile(r"^\d{6}$")


class DatasetFileError(ValueError):
    """A dataset file is missing, truncated, corrupted or of another format."""


def _open(path: str | Path, mode: str) -> h5py.File:
    try:
        return h5py.File(path, mode)
    except FileNotFoundError as exc:
        raise DatasetFileError(f"dataset file {str(path)!r} does not exist") from exc
    except OSError as exc:
        raise DatasetFileError(
            f"dataset file {str(path)!r} is not a readable HDF5 file (truncated or corrupted?): {exc}"
        ) from exc


def _init_file(f: h5py.File) -> None:
    f.attrs["format"] = FORMAT
    f.attrs["version"] = VERSION
    f.require_group("contexts")
    f.require_group("episodes")


def _check_format(f: h5py.File, path: str | Path) -> None:
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT:
        raise DatasetFileError(f"{str(path)!r} is not a push dataset (format attribute {fmt!r})")
    version = int(f.attrs.get("version", -1))
    if version != VERSION:
        raise DatasetFileError(
            f"{str(path)!r} has dataset version {version}; this library reads {VERSION}"
        )
    for group in ("contexts", "episodes"):
        if group not in f:
            raise DatasetFileError(f"{str(path)!r} lacks the /{group} group")


def _write_context(f: h5py.File, context: PushContext) -> int:
    """Index of ``context`` in the file, adding it if new."""
    contexts = f["contexts"]
    settings = json.dumps(context.settings(), sort_keys=True)
    arrays = context.obj.to_arrays()
    for key in sorted(contexts, key=int):
        group = contexts[key]
        if group.attrs["settings"] == settings and _same_object(group["object"], arrays):
            return int(key)
    k = len(contexts)
    group = contexts.create_group(str(k))
    group.attrs["settings"] = settings
    obj_group = group.create_group("object")
    for name, value in arrays.items():
        data = str(value[()]) if value.dtype.kind == "U" else value
        obj_group.create_dataset(name, data=data)
    return k


def _same_object(group: h5py.Group, arrays: dict[str, np.ndarray]) -> bool:
    if set(group) != set(arrays):
        return False
    for name, value in arrays.items():
        stored = group[name][()]
        if name == "meta":
            stored = stored.decode() if isinstance(stored, bytes) else str(stored)
            if stored != str(value[()]):
                return False
        elif stored.shape != value.shape or not np.array_equal(stored, value):
            return False
    return True


def _write_episode(f: h5py.File, index: int, episode: PushEpisode) -> None:
    episodes = f["episodes"]
    name = f"{index:06d}"
    if name in episodes:
        raise ValueError(f"episode {index} already exists in the file")
    if _PARTIAL in episodes:
        del episodes[_PARTIAL]
    k = _write_context(f, episode.context)
    group = episodes.create_group(_PARTIAL)
    for field in ("finger_poses", "object_poses", "object_poses_true", "contacts"):
        # Fletcher-32 checksums: a flipped byte fails the read instead of loading silently
        group.create_dataset(field, data=np.asarray(getattr(episode, field)), fletcher32=True)
    group.attrs["context"] = k
    group.attrs["seed"] = -1 if episode.seed is None else int(episode.seed)
    friction = episode.object_table_friction
    group.attrs["object_table_friction"] = np.nan if friction is None else float(friction)
    group.attrs["push"] = "" if episode.push is None else json.dumps(episode.push.to_dict())
    episodes.move(_PARTIAL, name)  # the push becomes visible only now, complete


def write_dataset(dataset: PushDataset, path: str | Path) -> None:
    """Write ``dataset`` to a new file at ``path`` (an existing file is replaced)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp, _open(tmp, "w") as f:
        _init_file(f)
        for i, episode in enumerate(dataset):
            _write_episode(f, i, episode)


def append_episode(
    path: str | Path, index: int, episode: PushEpisode, collection: dict | None = None
) -> None:
    """Add one complete push to the file at ``path`` (created if missing), then close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _open(path, "a") as f:
        if "format" not in f.attrs:
            _init_file(f)
            if collection is not None:
                f.attrs["collection"] = json.dumps(collection, sort_keys=True)
        else:
            _check_format(f, path)
        _write_episode(f, index, episode)


def read_collection(path: str | Path) -> tuple[dict[str, Any] | None, list[int]]:
    """The stored ``collect()`` arguments and the indices of the complete pushes."""
    with _open(path, "r") as f:
        _check_format(f, path)
        raw = f.attrs.get("collection")
        collection = None if raw is None else json.loads(raw)
        indices = sorted(int(n) for n in f["episodes"] if _EPISODE_NAME.match(n))
    return collection, indices


def check_context(path: str | Path, context: PushContext) -> None:
    """Refuse a file at ``path`` that holds pushes recorded in another context.

    A library object whose description changed (its friction, its forward side) or other
    env settings make the file's pushes another collection, even under the same
    ``collect()`` arguments.

    Raises:
        ValueError: naming the file, what it holds and what this collection records.
    """
    settings = json.dumps(context.settings(), sort_keys=True)
    arrays = context.obj.to_arrays()
    with _open(path, "r") as f:
        _check_format(f, path)
        for key in sorted(f["contexts"], key=int):
            group = f["contexts"][key]
            if group.attrs["settings"] == settings and _same_object(group["object"], arrays):
                continue
            stored = _read_context(group, path, {})
            raise ValueError(
                f"{str(path)!r} holds pushes of {stored.obj!r} with {stored.settings()}; this "
                f"collection records {context.obj!r} with {context.settings()}. The object "
                "or the env changed since the file was written: delete it to collect again, "
                "or use another path."
            )


def _read_context(
    group: h5py.Group, path: str | Path, objects: dict[str, ObjectSpec]
) -> PushContext:
    """The context stored in ``group``.

    Its object is the one of ``objects`` with the same digest, if any: contexts of one
    object share one :class:`ObjectSpec`, as the pushes of a dataset of one object do.
    """
    try:
        settings = json.loads(group.attrs["settings"])
        obj = ObjectSpec.from_arrays({k: group["object"][k][()] for k in group["object"]})
        obj = objects.setdefault(obj.digest(), obj)
        return PushContext(
            obj=obj,
            env_id=settings.get("env_id"),
            reality=settings["reality"],
            push_side=settings["push_side"],
            terrain=settings["terrain"],
            orientation=settings.get("orientation"),
        )
    except (KeyError, ValueError, json.JSONDecodeError) as exc:
        raise DatasetFileError(f"{str(path)!r}: context {group.name} is corrupted: {exc}") from exc


def read_dataset(path: str | Path) -> PushDataset:
    """Read every complete push of the file at ``path``, in index order.

    Raises:
        DatasetFileError: (a ``ValueError``) naming the file and what is wrong with it.
    """
    with _open(path, "r") as f:
        _check_format(f, path)
        objects: dict[str, ObjectSpec] = {}
        contexts = {
            int(k): _read_context(f["contexts"][k], path, objects)
            for k in sorted(f["contexts"], key=int)
        }
        names = sorted(n for n in f["episodes"] if _EPISODE_NAME.match(n))
        episodes = []
        for name in names:
            group = f["episodes"][name]
            try:
                k = int(group.attrs["context"])
                seed = int(group.attrs["seed"])
                friction = float(group.attrs["object_table_friction"])
                push_json = group.attrs["push"]
                episode = PushEpisode(
                    finger_poses=group["finger_poses"][()],
                    object_poses=group["object_poses"][()],
                    object_poses_true=group["object_poses_true"][()],
                    contacts=group["contacts"][()],
                    context=contexts[k],
                    push=ConePush.from_dict(json.loads(push_json)) if push_json else None,
                    seed=None if seed < 0 else seed,
                    object_table_friction=None if np.isnan(friction) else friction,
                )
            except (KeyError, ValueError, OSError, json.JSONDecodeError) as exc:
                raise DatasetFileError(f"{str(path)!r}: push {name} is corrupted: {exc}") from exc
            episodes.append(episode)
    return PushDataset(tuple(episodes))
