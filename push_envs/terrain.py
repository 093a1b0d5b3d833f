"""The surface the object rests on: the flat table or a fixed uneven terrain.

Frame O is the table surface (``z = 0``). The uneven terrain of the paper's simulated
cylinder experiment is a fixed height field ``z = h(x, y)``: a ramp rising along +x and a
few smooth bumps in the region where pushed objects travel, flat far away. It is the same
function for the simulator (a triangle mesh) and for learned models (nearest points).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

__all__ = ["TERRAIN_NAMES", "Terrain", "get_terrain"]

TERRAIN_NAMES = ("flat", "uneven")

# (x, y, amplitude, sigma) of the Gaussian bumps, metres
_BUMPS = np.array(
    [
        [0.09, 0.05, 0.006, 0.025],
        [0.07, -0.06, 0.008, 0.020],
        [0.20, 0.00, 0.005, 0.030],
        [0.16, -0.12, 0.007, 0.025],
    ]
)
_RAMP_START, _RAMP_LENGTH, _RAMP_SLOPE = 0.12, 0.15, np.tan(np.radians(8.0))


@dataclass(frozen=True)
class Terrain:
    """A height field ``z = height(x, y)`` in frame O.

    Attributes:
        name: ``"flat"`` or ``"uneven"``.
        half_size: the uneven mesh covers ``[-half_size, half_size]^2`` (metres).
        resolution: mesh grid spacing (metres).
    """

    name: str = "flat"
    half_size: float = 0.6
    resolution: float = 0.005

    def __post_init__(self) -> None:
        if self.name not in TERRAIN_NAMES:
            raise ValueError(f"unknown terrain {self.name!r}; valid: {list(TERRAIN_NAMES)}")

    @property
    def is_flat(self) -> bool:
        return self.name == "flat"

    def height(self, xy: npt.ArrayLike) -> np.ndarray:
        """Surface height ``(...,)`` at points ``xy`` ``(..., 2)`` (metres)."""
        p = np.asarray(xy, dtype=np.float64)
        if self.is_flat:
            return np.zeros(p.shape[:-1])
        x, y = p[..., 0], p[..., 1]
        z = _RAMP_SLOPE * np.clip(x - _RAMP_START, 0.0, _RAMP_LENGTH)
        for bx, by, amp, sigma in _BUMPS:
            z = z + amp * np.exp(-((x - bx) ** 2 + (y - by) ** 2) / (2 * sigma**2))
        return z

    def normal(self, xy: npt.ArrayLike, eps: float = 1e-5) -> np.ndarray:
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

        Exact for the flat table; for the smooth height field a few fixed-point steps
        along the local normal (accurate to well under a millimetre for these slopes).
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
    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Triangle mesh ``(vertices (V, 3), faces (F, 3))`` of the height field."""
        n = round(2 * self.half_size / self.resolution) + 1
        axis = np.linspace(-self.half_size, self.half_size, n)
        gx, gy = np.meshgrid(axis, axis, indexing="ij")
        xy = np.stack([gx, gy], axis=-1)
        vertices = np.concatenate([xy, self.height(xy)[..., None]], axis=-1).reshape(-1, 3)
        idx = np.arange(n * n).reshape(n, n)
        a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
        faces = np.concatenate(
            [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
        )
        return vertices, faces


def get_terrain(terrain: str | Terrain) -> Terrain:
    """Resolve ``"flat"`` / ``"uneven"`` (or pass a :class:`Terrain` through)."""
    return terrain if isinstance(terrain, Terrain) else Terrain(terrain)
