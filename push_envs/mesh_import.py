"""Reading a user's mesh for :meth:`push_envs.objects.ObjectSpec.from_mesh`.

:func:`load_mesh` reads and scales a triangle mesh, :func:`is_convex` says whether it can
be one convex part, and :func:`convex_parts` splits a concave one with the V-HACD that
ships inside PyBullet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

__all__ = ["convex_parts", "is_convex", "load_mesh"]


def load_mesh(path: Path, scale: float) -> trimesh.Trimesh:
    """The triangle mesh of ``path`` with its vertices multiplied by ``scale``."""
    if not path.is_file():
        raise ValueError(f"mesh file {str(path)!r} does not exist")
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ValueError(f"cannot read mesh {str(path)!r}: {exc}") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"mesh {str(path)!r} contains no triangles")
    loaded.apply_scale(scale)
    return loaded


def is_convex(mesh: trimesh.Trimesh, tolerance: float) -> bool:
    """Whether ``mesh`` is closed and within ``tolerance`` (relative volume) of its hull."""
    hull_volume = mesh.convex_hull.volume
    return bool(
        mesh.is_watertight and abs(hull_volume - abs(mesh.volume)) <= tolerance * hull_volume
    )


def convex_parts(mesh: trimesh.Trimesh) -> list[np.ndarray]:
    """Convex decomposition with the V-HACD that ships inside PyBullet."""
    import tempfile

    from push_envs._quiet import connect

    with tempfile.TemporaryDirectory() as tmp:
        src, dst, log = (str(Path(tmp) / n) for n in ("in.obj", "out.obj", "log.txt"))
        mesh.export(src)
        client = connect()
        try:
            client.vhacd(src, dst, log)
        finally:
            client.disconnect()
        # V-HACD writes one OBJ object per hull; they are disconnected pieces of one mesh
        loaded = trimesh.load(dst, force="mesh")
        assert isinstance(loaded, trimesh.Trimesh)  # force="mesh" merges the file's objects
        hulls = loaded.split(only_watertight=False)
        parts = [np.asarray(h.vertices) for h in hulls if len(h.vertices) >= 4]
    if not parts:
        raise ValueError("convex decomposition produced no parts; give parts= explicitly")
    return parts
