"""Compiled closest-point queries on triangle soups (numba).

The numpy version in :func:`push_envs.geometry.closest_points_reference` is the slow
twin the tests hold this kernel to. Per query the kernel keeps the best squared distance
seen and skips a triangle whose plane is already farther than it, which numpy's
all-pairs broadcast cannot do (docs/design-notes.md, "Closest points: compiled kernel").
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _closest_on_triangle(p, a, b, c):
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return a[0], a[1], a[2]
    bpx, bpy, bpz = p[0] - b[0], p[1] - b[1], p[2] - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return b[0], b[1], b[2]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return a[0] + v * abx, a[1] + v * aby, a[2] + v * abz
    cpx, cpy, cpz = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return c[0], c[1], c[2]
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return a[0] + w * acx, a[1] + w * acy, a[2] + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w


@njit(cache=True, parallel=False)
def closest_on_soup(points, triangles, normals, offsets):
    """Closest points ``(N, 3)``, squared distances ``(N,)`` and triangle index ``(N,)``.

    ``normals``/``offsets`` are each triangle's plane (unit normal, ``n.x + d``): the
    distance to a triangle is at least the distance to its plane, which prunes.
    """
    n = points.shape[0]
    out = np.empty((n, 3))
    best_d2 = np.empty(n)
    best_tri = np.empty(n, dtype=np.int64)
    for i in prange(n):
        p = points[i]
        bd = np.inf
        bx = by = bz = 0.0
        bt = -1
        for t in range(triangles.shape[0]):
            plane = normals[t, 0] * p[0] + normals[t, 1] * p[1] + normals[t, 2] * p[2] + offsets[t]
            if plane * plane >= bd:
                continue
            x, y, z = _closest_on_triangle(p, triangles[t, 0], triangles[t, 1], triangles[t, 2])
            d2 = (x - p[0]) ** 2 + (y - p[1]) ** 2 + (z - p[2]) ** 2
            if d2 < bd:
                bd, bx, by, bz, bt = d2, x, y, z, t
        out[i, 0], out[i, 1], out[i, 2] = bx, by, bz
        best_d2[i] = bd
        best_tri[i] = bt
    return out, best_d2, best_tri
