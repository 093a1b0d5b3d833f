"""Content-named mesh files of convex parts, for PyBullet, shared by a process tree.

PyBullet builds a compound of convex hulls only from files, so each convex part is
written once as an OBJ file named by its content (:func:`mesh_file`). A process tree
shares one folder (:func:`mesh_folder`), created by its first scene (or just before its
first fork), found by spawned children through :data:`MESH_FOLDER_ENV`, and deleted at
exit by the process that created it only: a worker that ends abruptly leaves nothing
behind.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from push_envs.files import atomic_write
from push_envs.geometry import ConvexPart

__all__ = ["MESH_FOLDER_ENV", "mesh_file", "mesh_folder", "shape_digest"]

MESH_FOLDER_ENV = "PUSH_ENVS_MESH_FOLDER"
"""Environment variable through which spawned children find their tree's mesh folder."""

_mesh_folder: Path | None = None


def mesh_folder() -> Path:
    """This process tree's folder of content-named mesh files, created on first use.

    A forked child inherits the folder with the module's state, a spawned child (or any
    subprocess) through :data:`MESH_FOLDER_ENV`. Only the process that created the
    folder deletes it, at exit; if it is gone (its creator ended first), this process
    creates one of its own.
    """
    global _mesh_folder
    if _mesh_folder is not None and _mesh_folder.is_dir():
        return _mesh_folder
    inherited = os.environ.get(MESH_FOLDER_ENV)
    if inherited and Path(inherited).is_dir():
        _mesh_folder = Path(inherited)
    else:
        _mesh_folder = Path(tempfile.mkdtemp(prefix=f"push_envs_{os.getpid()}_"))
        os.environ[MESH_FOLDER_ENV] = str(_mesh_folder)
        atexit.register(_remove_mesh_folder, _mesh_folder, os.getpid())
    return _mesh_folder


def _remove_mesh_folder(path: Path, creator: int) -> None:
    if os.getpid() != creator:  # an inherited handler (os.fork then a normal exit)
        return
    shutil.rmtree(path, ignore_errors=True)
    if os.environ.get(MESH_FOLDER_ENV) == str(path):
        del os.environ[MESH_FOLDER_ENV]


def _folder_before_fork() -> None:
    # A forked multiprocessing worker ends with os._exit (no atexit): it must never be the
    # creator, so the parent creates the folder before it forks.
    try:
        mesh_folder()
    except OSError:  # no writable temp folder: the child will fail loudly when it needs one
        pass


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_folder_before_fork)


def _part_digest(part: ConvexPart) -> str:
    """Content key of one convex part: its vertices and faces (values, shapes)."""
    h = hashlib.sha1()
    for array in (np.asarray(part.vertices, np.float64), np.asarray(part.faces, np.int64)):
        h.update(repr(array.shape).encode())
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()[:20]


def shape_digest(parts: Sequence[ConvexPart]) -> str:
    """Content key of the collision and visual shape a scene builds from ``parts``."""
    return hashlib.sha1("/".join(_part_digest(p) for p in parts).encode()).hexdigest()[:20]


def mesh_file(part: ConvexPart) -> str:
    """Path of ``part``'s OBJ file in :func:`mesh_folder`, written first if missing."""
    digest = _part_digest(part)
    try:
        return _write_mesh_file(mesh_folder(), digest, part)
    except FileNotFoundError:  # the folder's creator ended and removed it: make ours
        return _write_mesh_file(mesh_folder(), digest, part)


def _write_mesh_file(folder: Path, digest: str, part: ConvexPart) -> str:
    path = folder / f"{digest}.obj"
    if not path.exists():
        lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in part.vertices]
        lines += [f"f {a + 1} {b + 1} {d + 1}" for a, b, d in part.faces]
        # written under a private name, then renamed: no reader sees half a file, and
        # processes writing the same part at once write the same bytes
        with atomic_write(path) as tmp:
            tmp.write_text("\n".join(lines) + "\n")
    return str(path)
