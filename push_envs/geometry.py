"""Exact, vectorised queries on objects made of convex parts.

Every object in the library is a union of convex polytopes with disjoint interiors. Each
part is stored as its outward half-spaces ``n . x + d <= 0`` (from
:class:`scipy.spatial.ConvexHull`), which makes point containment, signed distance and
line clipping a few numpy broadcasts, with no spatial-index dependency.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import trimesh
from scipy.spatial import ConvexHull

__all__ = ["ConvexPart", "clip_line", "contains", "signed_distance_lower_bound"]


@dataclass(frozen=True, eq=False)
class ConvexPart:
    """One convex piece of an object, in the object's frame (metres).

    Attributes:
        vertices: ``(V, 3)`` hull vertices.
        faces: ``(F, 3)`` triangle indices into ``vertices``, outward-oriented.
        planes: ``(P, 4)`` rows ``[nx, ny, nz, d]`` with unit outward normals; the part
            is ``{x : n . x + d <= 0 for every row}``. Coplanar hull facets are merged.
    """

    vertices: npt.NDArray[np.float64]
    faces: npt.NDArray[np.int64]
    planes: npt.NDArray[np.float64]

    @classmethod
    def from_points(cls, points: npt.ArrayLike) -> ConvexPart:
        """Build the convex hull of ``points`` ``(N, 3)``."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
            raise ValueError(
                f"a convex part needs at least 4 points of shape (N, 3), got {pts.shape}"
            )
        hull = ConvexHull(pts)
        if hull.volume <= 1e-12:
            raise ValueError("a convex part must have a non-zero volume (points are coplanar)")
        # orient every triangle along its facet's outward normal, then drop unused points
        faces = hull.simplices.copy()
        tri = pts[faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        flip = np.einsum("ij,ij->i", normals, hull.equations[:, :3]) < 0
        faces[flip] = faces[flip][:, ::-1]
        used, inverse = np.unique(faces, return_inverse=True)
        return cls(
            vertices=np.ascontiguousarray(pts[used]),
            faces=inverse.reshape(faces.shape).astype(np.int64),
            planes=_unique_planes(hull.equations),
        )

    def to_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)

    def transformed(self, matrix: npt.ArrayLike) -> ConvexPart:
        """This part moved by a rigid 4x4 ``matrix``."""
        m = np.asarray(matrix, dtype=np.float64)
        return ConvexPart.from_points(self.vertices @ m[:3, :3].T + m[:3, 3])


def _unique_planes(equations: np.ndarray) -> np.ndarray:
    # ConvexHull reports one equation per triangle; merge coplanar facets so that the
    # per-query cost scales with the number of faces, not triangles.
    rounded = np.round(equations, 9)
    _, idx = np.unique(rounded, axis=0, return_index=True)
    return np.ascontiguousarray(equations[np.sort(idx)])


def _plane_values(parts: tuple[ConvexPart, ...], points: np.ndarray) -> list[np.ndarray]:
    return [points @ part.planes[:, :3].T + part.planes[:, 3] for part in parts]


def contains(
    parts: tuple[ConvexPart, ...], points: npt.ArrayLike, *, tol: float = 0.0
) -> np.ndarray:
    """Whether each point lies inside the union of ``parts``.

    Args:
        parts: convex parts in a common frame.
        points: ``(..., 3)`` query points in that frame (metres).
        tol: points within ``tol`` outside a face still count as inside.

    Returns:
        ``(...,)`` boolean array.
    """
    pts = np.asarray(points, dtype=np.float64)
    flat = pts.reshape(-1, 3)
    inside = np.zeros(len(flat), dtype=bool)
    for values in _plane_values(parts, flat):
        inside |= np.all(values <= tol, axis=1)
    return inside.reshape(pts.shape[:-1])


def signed_distance_lower_bound(parts: tuple[ConvexPart, ...], points: npt.ArrayLike) -> np.ndarray:
    """Signed distance to the union of convex parts, negative inside (metres).

    For a convex part, the largest plane value ``max_i(n_i . x + d_i)`` equals the signed
    distance inside the part and is a lower bound on the distance outside it (exact in
    front of a face). The union takes the minimum over parts, so inside the object the
    result is the depth below the nearest face of the deepest part: the penetration depth
    that the plausibility score needs.

    Args:
        parts: convex parts in a common frame.
        points: ``(..., 3)`` query points.

    Returns:
        ``(...,)`` distances in metres.
    """
    pts = np.asarray(points, dtype=np.float64)
    flat = pts.reshape(-1, 3)
    best = np.full(len(flat), np.inf)
    for values in _plane_values(parts, flat):
        best = np.minimum(best, values.max(axis=1))
    return best.reshape(pts.shape[:-1])


def clip_line(
    part: ConvexPart, origins: npt.ArrayLike, directions: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Parameter interval ``[t_in, t_out]`` where ``origin + t * direction`` is in ``part``.

    Args:
        part: a convex part.
        origins: ``(N, 3)`` line origins.
        directions: ``(N, 3)`` line directions (any non-zero length).

    Returns:
        ``(t_in, t_out)``, each ``(N,)``; the line misses the part where ``t_in > t_out``.
    """
    o = np.atleast_2d(np.asarray(origins, dtype=np.float64))
    u = np.atleast_2d(np.asarray(directions, dtype=np.float64))
    normals, offsets = part.planes[:, :3], part.planes[:, 3]
    num = -(o @ normals.T + offsets)  # n.(o + t u) + d <= 0  <=>  t (n.u) <= num
    den = u @ normals.T
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = num / den
    upper = np.where(den > 1e-15, ratio, np.inf)
    lower = np.where(den < -1e-15, ratio, -np.inf)
    parallel_outside = (np.abs(den) <= 1e-15) & (num < 0)
    t_in = lower.max(axis=1)
    t_out = upper.min(axis=1)
    t_out = np.where(parallel_outside.any(axis=1), -np.inf, t_out)
    return t_in, t_out
