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

__all__ = [
    "ConvexPart",
    "box_points",
    "clip_line",
    "closest_points",
    "closest_points_on_triangles",
    "closest_points_reference",
    "contains",
    "cylinder_points",
    "prism_points",
    "signed_distance_lower_bound",
    "surface_points",
    "volume_points",
]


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
        """This part as a triangle mesh (a copy of its vertices and outward faces)."""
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


def closest_points_on_triangles(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Closest point on each triangle to each point (Ericson, *Real-Time Collision Detection* 5.1.5).

    Args:
        points: ``(N, 3)``.
        triangles: ``(F, 3, 3)`` vertices ``a, b, c`` of each triangle.

    Returns:
        ``(N, F, 3)`` closest points.
    """
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]  # (F, 3)
    p = points[:, None, :]  # (N, 1, 3)
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c

    def dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("...k,...k->...", u, v)

    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        # interior of the face by default, then the edge and vertex regions override it
        denom = va + vb + vc
        v = vb / denom
        w = vc / denom
        out = a + v[..., None] * ab + w[..., None] * ac
        # edge bc
        w_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        out = np.where(m[..., None], b + w_bc[..., None] * (c - b), out)
        # edge ac
        w_ac = d2 / (d2 - d6)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out = np.where(m[..., None], a + w_ac[..., None] * ac, out)
        # edge ab
        v_ab = d1 / (d1 - d3)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out = np.where(m[..., None], a + v_ab[..., None] * ab, out)
    # vertex regions
    out = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, out)
    return out


def _soup(parts: tuple[ConvexPart, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # the cache holds the parts themselves, so their ids cannot be reused while cached
    key = tuple(id(p) for p in parts)
    cached = _SOUPS.get(key)
    if cached is None:
        triangles = np.ascontiguousarray(np.concatenate([p.vertices[p.faces] for p in parts]))
        normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        offsets = -np.einsum("ij,ij->i", normals, triangles[:, 0])
        cached = (tuple(parts), (triangles, np.ascontiguousarray(normals), offsets))
        if len(_SOUPS) > 64:
            _SOUPS.clear()
        _SOUPS[key] = cached
    return cached[1]


_SOUPS: dict[
    tuple[int, ...], tuple[tuple[ConvexPart, ...], tuple[np.ndarray, np.ndarray, np.ndarray]]
] = {}


def closest_points(
    parts: tuple[ConvexPart, ...], points: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest surface points of the union of convex ``parts`` to ``points``.

    Exact outside the object (the nearest point over every triangle of every part lies
    on the union's boundary); inside, the nearest face of the deepest containing part.
    Compiled (:mod:`push_envs._closest_jit`); :func:`closest_points_reference` is its
    numpy twin.

    Args:
        parts: convex parts in a common frame.
        points: ``(..., 3)`` queries (metres).

    Returns:
        ``(closest (..., 3), signed_distance (...,), normal (..., 3))``: the distance is
        negative inside; the normal is the unit outward surface normal at the closest
        point (pointing from the surface toward outside queries).
    """
    from push_envs._closest_jit import closest_on_soup

    pts = np.asarray(points, dtype=np.float64)
    flat = np.ascontiguousarray(pts.reshape(-1, 3))
    triangles, normals, offsets = _soup(parts)
    closest, d2, tri = closest_on_soup(flat, triangles, normals, offsets)
    dist = np.sqrt(d2)
    diff = flat - closest
    with np.errstate(divide="ignore", invalid="ignore"):
        normal = np.where(dist[:, None] > 1e-12, diff / dist[:, None], normals[tri])
    _inside_correction(parts, flat, closest, dist, normal)
    shape = pts.shape[:-1]
    return closest.reshape(*shape, 3), dist.reshape(shape), normal.reshape(*shape, 3)


def _inside_correction(
    parts: tuple[ConvexPart, ...],
    q: np.ndarray,
    closest: np.ndarray,
    dist: np.ndarray,
    normal: np.ndarray,
) -> None:
    """Inside the object: depth and normal from the nearest face of the deepest part (in place)."""
    depth = signed_distance_lower_bound(parts, q)
    inside = depth < 0
    if not inside.any():
        return
    qi = q[inside]
    best_val = np.full(len(qi), -np.inf)
    best_plane = np.zeros((len(qi), 4))
    for part in parts:
        values = qi @ part.planes[:, :3].T + part.planes[:, 3]
        in_part = np.all(values <= 0, axis=1)
        idx = np.argmax(values, axis=1)
        val = values[np.arange(len(qi)), idx]
        # the deepest part is the one whose nearest face is farthest (most negative)
        take = in_part & ((best_val == -np.inf) | (val < best_val))
        best_val = np.where(take, val, best_val)
        best_plane[take] = part.planes[idx[take]]
    normal[inside] = best_plane[:, :3]
    closest[inside] = qi - best_val[:, None] * best_plane[:, :3]
    dist[inside] = best_val


def closest_points_reference(
    parts: tuple[ConvexPart, ...], points: npt.ArrayLike, *, chunk: int = 2048
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Numpy twin of :func:`closest_points` (all query-triangle pairs broadcast).

    Exact outside the object (the nearest point over every triangle of every part lies
    on the union's boundary); inside, the nearest face of the deepest containing part.

    Args:
        parts: convex parts in a common frame.
        points: ``(..., 3)`` queries (metres).
        chunk: queries processed at once (bounds memory to ``chunk x triangles``).

    Returns:
        ``(closest (..., 3), signed_distance (...,), normal (..., 3))``: the distance is
        negative inside; the normal is the unit outward surface normal at the closest
        point (pointing from the surface toward outside queries).
    """
    pts = np.asarray(points, dtype=np.float64)
    flat = pts.reshape(-1, 3)
    triangles = np.concatenate([p.vertices[p.faces] for p in parts])
    tri_normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    tri_normals /= np.linalg.norm(tri_normals, axis=1, keepdims=True)
    closest = np.empty_like(flat)
    normal = np.empty_like(flat)
    distance = np.empty(len(flat))
    for start in range(0, len(flat), chunk):
        q = flat[start : start + chunk]
        cand = closest_points_on_triangles(q, triangles)  # (n, F, 3)
        d2 = np.einsum("nfk,nfk->nf", cand - q[:, None], cand - q[:, None])
        best = np.argmin(d2, axis=1)
        rows = np.arange(len(q))
        c = cand[rows, best]
        diff = q - c
        dist = np.sqrt(d2[rows, best])
        with np.errstate(divide="ignore", invalid="ignore"):
            n_out = np.where(dist[:, None] > 1e-12, diff / dist[:, None], tri_normals[best])
        # the interior is treated exactly as in the compiled version
        _inside_correction(parts, q, c, dist, n_out)
        closest[start : start + chunk] = c
        normal[start : start + chunk] = n_out
        distance[start : start + chunk] = dist
    shape = pts.shape[:-1]
    return closest.reshape(*shape, 3), distance.reshape(shape), normal.reshape(*shape, 3)


def surface_points(
    parts: tuple[ConvexPart, ...], mesh: trimesh.Trimesh, n: int, rng: np.random.Generator
) -> np.ndarray:
    """``(n, 3)`` points area-uniform on the outer boundary of ``parts`` (``mesh``: all of them).

    Faces where two parts touch are inside the union, so their points are left out.
    """
    out: list[np.ndarray] = [np.empty((0, 3))]
    while sum(len(o) for o in out) < n:
        pts, face_idx = trimesh.sample.sample_surface(mesh, max(2 * n, 64), seed=rng)
        normals = mesh.face_normals[face_idx]
        # a point on a face shared by two parts lies inside the union just beyond it
        outer = ~contains(parts, pts + 1e-6 * normals)
        out.append(np.asarray(pts)[outer])
    return np.concatenate(out)[:n]


def volume_points(parts: tuple[ConvexPart, ...], n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 3)`` points uniform in the union of ``parts`` (rejection from its bounding box)."""
    vertices = np.concatenate([p.vertices for p in parts])
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    out: list[np.ndarray] = [np.empty((0, 3))]
    while sum(len(o) for o in out) < n:
        pts = rng.uniform(lo, hi, size=(max(4 * n, 64), 3))
        out.append(pts[contains(parts, pts)])
    return np.concatenate(out)[:n]


# --------------------------------------------------------------------- shapes as points
def prism_points(polygon_xz: npt.ArrayLike, depth: float) -> np.ndarray:
    """``(2 V, 3)`` points of a prism: a convex polygon ``(V, 2)`` in the x-z plane extruded along y (centred)."""
    poly = np.asarray(polygon_xz, dtype=np.float64)
    ys = np.array([-depth / 2, depth / 2])
    return np.array([[x, y, z] for y in ys for x, z in poly])


def cylinder_points(
    radius: float, height: float, centre: tuple[float, float] = (0.0, 0.0), n: int = 32
) -> np.ndarray:
    """``(2 n, 3)`` points of an upright ``n``-gon prism from ``z = 0`` to ``height`` (metres)."""
    angles = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack(
        [centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles)], axis=1
    )
    return np.concatenate([np.c_[ring, np.zeros(n)], np.c_[ring, np.full(n, height)]])


def box_points(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    """``(8, 3)`` corners of the axis-aligned box from ``lo`` to ``hi`` (metres)."""
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
