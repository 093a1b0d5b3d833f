"""Typed containers for recorded pushes."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from push_envs.cone import ConePush
from push_envs.objects import ObjectSpec

__all__ = ["PushContext", "PushDataset", "PushEpisode"]


@dataclass(frozen=True, eq=False)
class PushContext:
    """Where pushes were recorded: the object and the env settings (a paper *context*).

    Attributes:
        obj: the pushed object (its nominal model).
        env_id: the Gymnasium id, if recorded through one.
        reality: ``"ideal"`` or ``"realistic"``.
        push_side: the env's ``push_side``: ``"front"``, ``"back"``, ``"any"``,
            ``"forward"`` or ``"backward"``.
        terrain: ``"flat"`` or ``"uneven"``.
        orientation: the rest-orientation name, a quaternion list, or ``None`` (default).
    """

    obj: ObjectSpec
    env_id: str | None = None
    reality: str = "ideal"
    push_side: str = "front"
    terrain: str = "flat"
    orientation: str | list[float] | None = None

    def settings(self) -> dict[str, Any]:
        """The env settings as plain values (JSON-friendly)."""
        return {
            "env_id": self.env_id,
            "object": self.obj.name,
            "reality": self.reality,
            "push_side": self.push_side,
            "terrain": self.terrain,
            "orientation": self.orientation,
        }

    def same_as(self, other: PushContext) -> bool:
        """Whether ``other`` has the same object and the same env settings."""
        return self.obj is other.obj and self.settings() == other.settings()


def _poses(value: npt.ArrayLike, label: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise ValueError(f"{label} has shape {arr.shape}, expected (T+1, 7)")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{label} contains NaN or infinite values (first at index {tuple(bad)})")
    norms = np.linalg.norm(arr[:, 3:], axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-6):
        i = int(np.argmax(np.abs(norms - 1.0)))
        raise ValueError(f"{label} quaternion is not unit norm at step {i} (|q| = {norms[i]:.6f})")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class PushEpisode:
    """One recorded push.

    Attributes:
        finger_poses: ``(T+1, 7)`` finger poses in frame O (the known trajectory).
        object_poses: ``(T+1, 7)`` observed object poses (tracked, possibly noisy).
        object_poses_true: ``(T+1, 7)`` true object poses.
        contacts: ``(T+1,)`` whether the finger touched the object at each step.
        context: where it was recorded.
        push: the planned cone push, if any.
        seed: the reset seed that reproduces this push.
        object_table_friction: the friction of this push (the realistic profile draws it).
    """

    finger_poses: np.ndarray
    object_poses: np.ndarray
    object_poses_true: np.ndarray
    contacts: np.ndarray
    context: PushContext
    push: ConePush | None = None
    seed: int | None = None
    object_table_friction: float | None = None

    def __post_init__(self) -> None:
        finger = _poses(self.finger_poses, "finger_poses")
        observed = _poses(self.object_poses, "object_poses")
        true = _poses(self.object_poses_true, "object_poses_true")
        contacts = np.asarray(self.contacts, dtype=bool)
        if not (len(finger) == len(observed) == len(true) == len(contacts)):
            raise ValueError(
                "episode arrays disagree in length: finger_poses "
                f"{len(finger)}, object_poses {len(observed)}, object_poses_true {len(true)}, "
                f"contacts {len(contacts)}"
            )
        if len(finger) < 2:
            raise ValueError("an episode needs at least two time steps")
        contacts.setflags(write=False)
        object.__setattr__(self, "finger_poses", finger)
        object.__setattr__(self, "object_poses", observed)
        object.__setattr__(self, "object_poses_true", true)
        object.__setattr__(self, "contacts", contacts)

    @property
    def obj(self) -> ObjectSpec:
        """The pushed object (of the episode's context)."""
        return self.context.obj

    @property
    def n_steps(self) -> int:
        """T, the number of steps (poses are ``T+1``)."""
        return len(self.finger_poses) - 1

    @property
    def first_contact(self) -> int | None:
        """Index of the first step with finger-object contact, or ``None``."""
        idx = np.flatnonzero(self.contacts)
        return int(idx[0]) if len(idx) else None


@dataclass(frozen=True, eq=False)
class PushDataset(Sequence[PushEpisode]):
    """A sequence of recorded pushes, of one context or several.

    Attributes:
        episodes: the pushes, in order.
    """

    episodes: tuple[PushEpisode, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "episodes", tuple(self.episodes))
        for ep in self.episodes:
            if not isinstance(ep, PushEpisode):
                raise ValueError(f"a PushDataset holds PushEpisode items, got {type(ep).__name__}")

    # Sequence protocol
    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return PushDataset(self.episodes[index])
        return self.episodes[index]

    def __iter__(self) -> Iterator[PushEpisode]:
        return iter(self.episodes)

    def __repr__(self) -> str:
        names = [c.obj.name for c in self.contexts]
        return f"PushDataset({len(self)} pushes of {names})"

    # contexts
    @property
    def contexts(self) -> tuple[PushContext, ...]:
        """The distinct contexts, in order of first appearance."""
        seen: list[PushContext] = []
        for ep in self.episodes:
            if not any(ep.context is c for c in seen):
                seen.append(ep.context)
        return tuple(seen)

    @property
    def objects(self) -> tuple[ObjectSpec, ...]:
        """The distinct objects, in order of first appearance."""
        out: list[ObjectSpec] = []
        for c in self.contexts:
            if not any(c.obj is o for o in out):
                out.append(c.obj)
        return tuple(out)

    @property
    def obj(self) -> ObjectSpec:
        """The one object of the dataset (``ValueError`` if empty or mixed)."""
        objs = self.objects
        if len(objs) != 1:
            names = [o.name for o in objs]
            raise ValueError(
                f"dataset holds {len(objs)} objects {names}; use .objects or .contexts"
            )
        return objs[0]

    @property
    def settings(self) -> dict[str, Any]:
        """The env settings of a single-context dataset."""
        ctxs = self.contexts
        if len(ctxs) != 1:
            raise ValueError(f"dataset holds {len(ctxs)} contexts; use .contexts")
        return ctxs[0].settings()

    # building
    def subset(self, indices: Iterable[int] | npt.ArrayLike) -> PushDataset:
        """The pushes at ``indices`` (ints or a boolean mask), in that order."""
        idx = np.asarray(indices if isinstance(indices, np.ndarray) else list(indices))  # type: ignore[arg-type]
        if idx.dtype == bool:
            if len(idx) != len(self):
                raise ValueError(f"mask has length {len(idx)}, dataset has {len(self)} pushes")
            idx = np.flatnonzero(idx)
        return PushDataset(tuple(self.episodes[int(i)] for i in idx))

    @classmethod
    def concatenate(cls, datasets: Iterable[PushDataset]) -> PushDataset:
        """One dataset of all pushes of ``datasets`` (for training on several objects)."""
        episodes: list[PushEpisode] = []
        for d in datasets:
            if not isinstance(d, PushDataset):
                raise ValueError(f"concatenate takes PushDataset items, got {type(d).__name__}")
            episodes.extend(d.episodes)
        return cls(tuple(episodes))

    def split(self, n_first: int) -> tuple[PushDataset, PushDataset]:
        """The first ``n_first`` pushes and the rest."""
        return self[:n_first], self[n_first:]

    # storage (implemented in push_envs.data.hdf5)
    def save(self, path: str) -> None:
        """Write the dataset to an HDF5 file (schema in :mod:`push_envs.data.hdf5`)."""
        from push_envs.data.hdf5 import write_dataset

        write_dataset(self, path)

    @classmethod
    def load(cls, path: str) -> PushDataset:
        """Read a dataset written by :meth:`save` or :func:`push_envs.data.collect`."""
        from push_envs.data.hdf5 import read_dataset

        return read_dataset(path)

    @classmethod
    def from_minari(cls, dataset: Any, **kwargs: Any) -> PushDataset:
        """Convert a Minari dataset recorded around a push env (see :mod:`push_envs.data.minari`)."""
        from push_envs.data.minari import from_minari

        return from_minari(dataset, **kwargs)

    # arrays
    def stack(self, field_name: str = "object_poses") -> np.ndarray:
        """``(K, T+1, ...)`` array of one field over pushes of equal length."""
        arrays = [getattr(ep, field_name) for ep in self.episodes]
        lengths = {len(a) for a in arrays}
        if len(lengths) > 1:
            raise ValueError(f"pushes have different lengths {sorted(lengths)}; cannot stack")
        return np.stack(arrays)
