"""The results store: keyed JSON records and arrays under one folder.

Every result of the project (a table cell's row and rollouts, a cross-validation fold, a
model selection, a planning episode) is a file of a :class:`Store`, named by what it is
and carrying the :func:`result_key` of everything that produced it:

- a write is atomic (:func:`push_envs.files.atomic_write`): a killed run, a full disk or
  Ctrl-C leaves the previous file whole;
- a read returns ``None`` for a file that is absent or was produced by other settings
  (another key), so a rerun computes exactly what is missing;
- a file that cannot be read (truncated, edited, not JSON) is an error that names it and
  says how to recover (delete it to recompute it); nothing is silently recomputed over it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from push_envs.files import atomic_write

__all__ = ["KEY_LENGTH", "Store", "json_value", "result_key"]

KEY_LENGTH = 12
"""Hex digits of a result key (48 bits: no collision among a study's few thousand files)."""


def json_value(value: Any) -> Any:
    """``json.dumps``'s fallback for the NumPy values a setting may hold.

    Raises:
        TypeError: for any other type, naming it.
    """
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    raise TypeError(
        f"cannot key results by a setting of type {type(value).__name__} ({value!r}); "
        "give numbers, texts, lists or mappings"
    )


def result_key(produced_by: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """Short hash of ``produced_by`` and ``produced_by`` as JSON reads it back.

    The hash is of the canonical JSON text (sorted keys), so the same settings give the
    same key in any process and on any machine.
    """
    text = json.dumps(produced_by, sort_keys=True, default=json_value)
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_LENGTH], json.loads(text)


class Store:
    """Keyed JSON records and ``.npy`` arrays under ``root`` (paths relative to it).

    Args:
        root: the folder (created on the first write).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, name: str) -> Path:
        """The file ``name`` (relative to the root)."""
        return self.root / name

    def write_json(self, name: str, record: Mapping[str, Any], *, key: str | None = None) -> None:
        """Write ``record`` (with ``"key": key`` if given) to ``name``, atomically."""
        data = dict(record) if key is None else {**record, "key": key}
        text = json.dumps(data, indent=1, default=json_value)
        with atomic_write(self.path(name)) as tmp:
            tmp.write_text(text)

    def read_json(
        self, name: str, *, key: str | None = None, what: str = "result file"
    ) -> dict[str, Any] | None:
        """The record ``name``, or ``None`` if absent or (given ``key``) of another key.

        ``what`` names the kind of file in an error (``"score file"``, ...).

        Raises:
            ValueError: if the file is not a JSON object, naming it and the remedy.
        """
        path = self.path(name)
        try:
            text = path.read_text()
        except FileNotFoundError:
            return None
        try:
            data = json.loads(text)
            if not isinstance(data, dict):
                raise ValueError("not a JSON object")
        except ValueError as err:  # json.JSONDecodeError is a ValueError
            raise _unreadable(what, path, err) from err
        if key is None:
            return data
        if not isinstance(data.get("key"), str):  # a record is written with its key
            raise _unreadable(what, path, ValueError("missing field 'key'"))
        return data if data["key"] == key else None

    def write_array(self, name: str, array: NDArray[Any]) -> None:
        """Write ``array`` to ``name`` (``.npy``), atomically."""
        with atomic_write(self.path(name), suffix=".npy") as tmp:
            np.save(tmp, np.asarray(array), allow_pickle=False)

    def read_array(self, name: str, *, what: str = "result file") -> NDArray[Any] | None:
        """The array ``name``, or ``None`` if absent (``what`` as for :meth:`read_json`).

        Raises:
            ValueError: if the file is not a readable ``.npy``, naming it and the remedy.
        """
        path = self.path(name)
        if not path.exists():
            return None
        try:
            return np.asarray(np.load(path, allow_pickle=False))
        except (ValueError, OSError, EOFError) as err:
            raise _unreadable(what, path, err) from err

    def write_arrays(self, name: str, arrays: Mapping[str, NDArray[Any]]) -> None:
        """Write named ``arrays`` to ``name`` (``.npz``), atomically."""
        with atomic_write(self.path(name), suffix=".npz") as tmp:
            named = {k: np.asarray(v) for k, v in arrays.items()}
            np.savez(tmp, **named)  # type: ignore[arg-type]  # (numpy's stubs: allow_pickle)

    def read_arrays(
        self, name: str, *, what: str = "result file"
    ) -> dict[str, NDArray[Any]] | None:
        """The arrays of ``name`` (``.npz``) by name, or ``None`` if absent.

        Raises:
            ValueError: if the file is not a readable ``.npz``, naming it and the remedy.
        """
        path = self.path(name)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                return {k: data[k] for k in data.files}
        except (ValueError, OSError, EOFError) as err:
            raise _unreadable(what, path, err) from err

    def write_text(self, name: str, text: str) -> None:
        """Write ``text`` to ``name``, atomically (a log or traceback beside the results)."""
        with atomic_write(self.path(name)) as tmp:
            tmp.write_text(text)

    def delete(self, name: str) -> None:
        """Remove ``name`` if it is there."""
        self.path(name).unlink(missing_ok=True)

    def names(self, pattern: str) -> list[str]:
        """The names (relative to the root) of the files matching the glob ``pattern``, sorted."""
        return sorted(str(p.relative_to(self.root)) for p in self.root.glob(pattern))


def _unreadable(what: str, path: Path, err: BaseException) -> ValueError:
    return ValueError(f"{what} {str(path)!r} is unreadable ({err}); delete it to recompute it")
