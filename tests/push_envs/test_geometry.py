"""Closest points and containment on convex parts: exact cases and the numpy twin."""

from __future__ import annotations

import numpy as np
import pytest

from push_envs import objects
from push_envs.geometry import (
    clip_line,
    closest_points,
    closest_points_reference,
    contains,
    signed_distance_lower_bound,
)


def _box_distance(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    outside = np.linalg.norm(q - np.clip(q, -half, half), axis=1)
    inside = np.all(np.abs(q) < half, axis=1)
    outside[inside] = -np.min(half - np.abs(q[inside]), axis=1)
    return outside


def test_box_distances_are_exact():
    box = objects.get("box")
    q = np.random.default_rng(0).uniform(-0.1, 0.1, (3000, 3))
    _, d, n = closest_points(box.parts, q)
    np.testing.assert_allclose(d, _box_distance(q, np.array([0.03, 0.04, 0.06])), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    # a point in front of the -x face: normal -x, closest point on the face
    c, d, n = closest_points(box.parts, np.array([[-0.05, 0.01, 0.02]]))
    np.testing.assert_allclose(c[0], [-0.03, 0.01, 0.02], atol=1e-15)
    np.testing.assert_allclose(n[0], [-1, 0, 0], atol=1e-15)


@pytest.mark.parametrize("name", objects.names())
def test_compiled_closest_points_match_numpy_twin(name):
    obj = objects.get(name)
    q = np.random.default_rng(1).uniform(-0.12, 0.12, (1500, 3))
    fast = closest_points(obj.parts, q)
    slow = closest_points_reference(obj.parts, q)
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-10)
    # outside points: the distance is consistent with containment
    _, d, _ = fast
    assert np.array_equal(
        d < 0, contains(obj.parts, q) & (signed_distance_lower_bound(obj.parts, q) < 0)
    )


def test_batch_shapes_and_lflap_union():
    lflap = objects.get("lflap")
    q = np.zeros((4, 5, 3))
    c, d, n = closest_points(lflap.parts, q)
    assert c.shape == (4, 5, 3) and d.shape == (4, 5) and n.shape == (4, 5, 3)
    # the L's inner corner region is outside: the closest point is on the union boundary
    top_of_base = np.array([[0.02, 0.0, 0.02]]) + lflap.parts[1].vertices.min(axis=0) * [0, 0, 1]
    _, dist, _ = closest_points(lflap.parts, top_of_base)
    assert dist[0] > 0


def test_clip_line_through_box():
    box = objects.get("box")
    t_in, t_out = clip_line(box.parts[0], np.array([[-1.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose([t_in[0], t_out[0]], [0.97, 1.03])
    t_in, t_out = clip_line(box.parts[0], np.array([[-1.0, 0.5, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    assert t_in[0] > t_out[0]  # misses
