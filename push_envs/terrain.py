"""The surface the object rests on: the flat table or a fixed uneven terrain.

Frame O is the table surface (``z = 0``). The uneven terrain of the paper's simulated
cylinder experiment adds, on that table, a ramp rising along +x to a plateau and a few
low bumps (spherical caps) in the region where pushed objects travel. Each piece is
convex, so the simulator collides objects with a handful of convex shapes (much faster
than a triangle mesh of the same surface; docs/design-notes.md, "Uneven terrain as convex
pieces"), and the height ``z = h(x, y)`` is the exact upper envelope of the pieces, the
same function for the simulator and for learned models (nearest points).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from push_envs.geometry import ConvexPart

__all__ = ["TERRAIN_NAMES", "Terrain", "get_terrain"]

TERRAIN_NAMES = ("flat", "uneven")

# bumps: (x, y, height a, base radius b) of spherical caps, metres
_BUMPS = np.array(
    [
        [0.075, 0.055, 0.006, 0.035],
        [0.060, -0.065, 0.008, 0.035],
        [-0.050, 0.090, 0.007, 0.030],
    ]
)
# ramp: rises along +x from x0 at 8 degrees over `length`, then a plateau to the far edge
_RAMP_X0, _RAMP_LENGTH, _RAMP_SLOPE = 0.13, 0.12, float(np.tan(np.radians(8.0)))
_HALF_SIZE = 0.6


def _cap_radius(a: float, b: float) -> float:
    """Sphere radius of a cap of height ``a`` over a base of radius ``b``."""
    return (b * b + a * a) / (2 * a)


@dataclass(frozen=True)
class Terrain:
    """The ground in frame O.

    Attributes:
        name: ``"flat"`` (the table ``z = 0``) or ``"uneven"`` (table, ramp and bumps).
    """

    name: str = "flat"

    def __post_init__(self) -> None:
        if self.name not in TERRAIN_NAMES:
            raise ValueError(f"unknown terrain {self.name!r}; valid: {list(TERRAIN_NAMES)}")

    @property
    def is_flat(self) -> bool:
        """Whether this is the flat table ``z = 0``."""
        return self.name == "flat"

    def height(self, xy: npt.ArrayLike) -> np.ndarray:
        """Surface height ``(...,)`` at points ``xy`` ``(..., 2)`` (metres)."""
        p = np.asarray(xy, dtype=np.float64)
        if self.is_flat:
            return np.zeros(p.shape[:-1])
        x, y = p[..., 0], p[..., 1]
        inside = (np.abs(x) <= _HALF_SIZE) & (np.abs(y) <= _HALF_SIZE)
        z = np.where(inside, _RAMP_SLOPE * np.clip(x - _RAMP_X0, 0.0, _RAMP_LENGTH), 0.0)
        for bx, by, a, b in _BUMPS:
            radius = _cap_radius(a, b)
            r2 = (x - bx) ** 2 + (y - by) ** 2
            cap = np.sqrt(np.maximum(radius * radius - r2, 0.0)) - (radius - a)
            z = np.maximum(z, np.where(r2 < b * b, cap, 0.0))
        return z

    def normal(self, xy: npt.ArrayLike, eps: float = 1e-6) -> np.ndarray:
        """Unit upward surface normals ``(..., 3)`` at ``xy`` (central differences)."""
        p = np.asarray(xy, dtype=np.float64)
        if self.is_flat:
            return np.broadcast_to([0.0, 0.0, 1.0], (*p.shape[:-1], 3)).copy()
        dx = (self.height(p + [eps, 0]) - self.height(p - [eps, 0])) / (2 * eps)
        dy = (self.height(p + [0, eps]) - self.height(p - [0, eps])) / (2 * eps)
        n = np.stack([-dx, -dy, np.ones_like(dx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def nearest_points(self, points: npt.ArrayLike, iterations: int = 3) -> np.ndarray:
        """Nearest surface points ``(..., 3)`` to ``points`` ``(..., 3)``.

        Exact for the flat table; on the uneven ground a few fixed-point steps along the
        local normal (sub-millimetre for these gentle slopes, away from the pieces' rims).
        """
        q = np.asarray(points, dtype=np.float64)
        if self.is_flat:
            out = q.copy()
            out[..., 2] = 0.0
            return out
        xy = q[..., :2].copy()
        for _ in range(iterations):
            surface = np.concatenate([xy, self.height(xy)[..., None]], axis=-1)
            n = self.normal(xy)
            # project the query onto the tangent plane at the current foot point
            foot = q - np.sum((q - surface) * n, axis=-1, keepdims=True) * n
            xy = foot[..., :2]
        return np.concatenate([xy, self.height(xy)[..., None]], axis=-1)

    @cached_property
    def parts(self) -> tuple[ConvexPart, ...]:
        """The convex pieces above the table plane (empty for the flat table)."""
        if self.is_flat:
            return ()
        h = _RAMP_SLOPE * _RAMP_LENGTH
        x0, x1, s = _RAMP_X0, _RAMP_X0 + _RAMP_LENGTH, _HALF_SIZE
        # the ramp's hypograph is convex: slope then plateau, cut at the table's edge
        ramp = [(x, y, z) for y in (-s, s) for x, z in ((x0, 0.0), (x1, h), (s, h), (s, 0.0))]
        pieces = [ConvexPart.from_points(ramp)]
        for bx, by, a, b in _BUMPS:
            radius = _cap_radius(a, b)
            angles = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
            rings = []
            for rho in np.linspace(b, 0.0, 4, endpoint=False):
                z = np.sqrt(radius * radius - rho * rho) - (radius - a)
                rings.append(
                    np.c_[bx + rho * np.cos(angles), by + rho * np.sin(angles), np.full(16, z)]
                )
            top = np.array([[bx, by, a]])
            # a thin skirt below the table keeps the cap a solid with a flat base
            base = np.c_[bx + b * np.cos(angles), by + b * np.sin(angles), np.full(16, -0.002)]
            pieces.append(ConvexPart.from_points(np.concatenate([*rings, top, base])))
        return tuple(pieces)


def get_terrain(terrain: str | Terrain) -> Terrain:
    """Resolve ``"flat"`` / ``"uneven"`` (or pass a :class:`Terrain` through)."""
    return terrain if isinstance(terrain, Terrain) else Terrain(terrain)
