"""Mass properties of objects made of convex parts, each of uniform density."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from push_envs.geometry import ConvexPart

__all__ = ["mass_properties"]


def mass_properties(
    parts: tuple[ConvexPart, ...], densities: Sequence[float] | None = None
) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass ``(3,)`` and inertia ``(3, 3)`` about it, at ``densities``.

    ``densities`` (one per part; ``None``: 1 for all) in kg/m^3 give kg and kg m^2; at unit
    density the mass is the volume (m^3).
    """
    props = [p.to_trimesh().mass_properties for p in parts]
    rho = np.ones(len(parts)) if densities is None else np.asarray(densities, dtype=np.float64)
    masses = rho * np.array([mp.volume for mp in props])
    centres = np.array([mp.center_mass for mp in props])
    mass = float(masses.sum())
    com = (masses[:, None] * centres).sum(axis=0) / mass
    inertia = np.zeros((3, 3))
    for mp, density, m, c in zip(props, rho, masses, centres, strict=True):
        r = c - com
        # trimesh's inertia is about the part's own centroid at unit density
        inertia += density * np.asarray(mp.inertia) + m * (r @ r * np.eye(3) - np.outer(r, r))
    return mass, com, inertia
