"""Tests of push_envs.objects: the library against hand formulas, a brute-force twin, meshes.

References used here, none taken from the code's output:

- box, prism and regular-polygon formulas for volume and inertia;
- rectangles combined with the parallel-axis theorem for the L-shaped objects;
- a midpoint-rule grid over the solid (``contains`` only) as a slow twin of the fast
  mass-property path, for every library object.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from push_envs import objects
from push_envs.cone import sample_cone_push
from push_envs.geometry import clip_line, contains, signed_distance_lower_bound
from push_envs.objects import ObjectSpec

# the paper's Table 2 grid, typed from the paper (not imported from the code)
RESTITUTION_GRID = {0.125, 0.1875, 0.25, 0.375, 0.5}
FRICTION_GRID = {0.25, 0.3125, 0.5, 0.75, 1.0}
PAPER_OBJECTS = {"polyflap", "box", "cylinder", "lflap", "double_cylinder"}  # typed from the paper
NAMES = objects.names()  # every test below runs over the library itself


def regular_polygon_area(radius: float, n: int = 32) -> float:
    return 0.5 * n * radius**2 * math.sin(2 * math.pi / n)


def polygon_prism_unit_inertia(radius: float, height: float, n: int = 32) -> tuple[float, float]:
    """(I_axis, I_perpendicular) per unit mass of a regular n-gon prism about its centroid.

    The n-gon is n isosceles triangles with apex angle theta at the centre; a triangle
    (0, p1, p2) has polar moment A_t (|p1|^2 + |p2|^2 + p1.p2) / 6 about the apex.
    """
    theta = 2 * math.pi / n
    polar_per_area = radius**2 * (2 + math.cos(theta)) / 6
    return polar_per_area, polar_per_area / 2 + height**2 / 12


def boxes_mass_properties(boxes: list[tuple[tuple, tuple]]) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume, centroid and unit-density inertia of disjoint axis-aligned boxes (lo, hi)."""
    vols, centres, inertias = [], [], []
    for lo, hi in boxes:
        size = np.subtract(hi, lo)
        v = float(np.prod(size))
        a, b, c = size
        vols.append(v)
        centres.append((np.add(lo, hi)) / 2)
        inertias.append(v / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b]))
    vols_a = np.array(vols)
    com = (vols_a[:, None] * np.array(centres)).sum(0) / vols_a.sum()
    inertia = np.zeros((3, 3))
    for v, c, i in zip(vols, centres, inertias, strict=True):
        r = c - com
        inertia += i + v * (r @ r * np.eye(3) - np.outer(r, r))
    return float(vols_a.sum()), com, inertia


def grid_mass_properties(obj: ObjectSpec, spacing: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Slow twin: one seeded uniform point per cell of a regular grid (stratified sampling).

    Returns the volume, the centre of mass and the inertia about it per unit mass, each
    point weighted by the density of the part containing it (membership by ``contains``
    only). The jitter avoids the aliasing of a plain midpoint grid against thin slanted
    faces (the polyflap's 45-degree mitre).
    """
    rng = np.random.default_rng(0)
    densities = obj.part_densities or (1.0,) * len(obj.parts)
    lo, hi = obj.vertices.min(0), obj.vertices.max(0)
    axes = [np.arange(lo[i], hi[i], spacing) for i in range(3)]
    gy, gz = np.meshgrid(axes[1], axes[2], indexing="ij")
    yz = np.stack([gy.ravel(), gz.ravel()], axis=1)
    count, weight, first, second = 0, 0.0, np.zeros(3), np.zeros((3, 3))
    for x in axes[0]:
        pts = np.column_stack([np.full(len(yz), x), yz]) + rng.uniform(0, spacing, (len(yz), 3))
        w = np.zeros(len(pts))
        for part, density in zip(obj.parts, densities, strict=True):
            w[contains((part,), pts) & (w == 0)] = density  # disjoint interiors
        count += int((w > 0).sum())
        weight += w.sum()
        first += w @ pts
        second += (pts * w[:, None]).T @ pts
    volume = count * spacing**3
    com = first / weight
    # second moment about the centre of mass per unit mass, then inertia = tr(S) I - S
    s = second / weight - np.outer(com, com)
    return volume, com, np.trace(s) * np.eye(3) - s


# ---------------------------------------------------------------------- the library
def test_library_names_and_get_returns_shared_object() -> None:
    assert set(objects.names()) == PAPER_OBJECTS
    for name in NAMES:
        assert objects.get(name) is objects.get(name)
        assert objects.get(name).name == name


def test_unknown_object_names_the_valid_choices() -> None:
    with pytest.raises(ValueError, match="sphere") as info:
        objects.get("sphere")
    for name in NAMES:
        assert name in str(info.value)


@pytest.mark.parametrize("name", NAMES)
def test_surface_parameters_are_on_the_table2_grid(name: str) -> None:
    obj = objects.get(name)
    assert obj.restitution in RESTITUTION_GRID
    assert obj.friction in FRICTION_GRID
    assert obj.finger_friction in FRICTION_GRID
    assert obj.mass > 0


@pytest.mark.parametrize("name", NAMES)
def test_mass_properties_match_a_brute_force_grid(name: str) -> None:
    obj = objects.get(name)
    thin = name in ("polyflap", "lflap")  # 4 mm plates need a finer grid
    volume, com, inertia_per_kg = grid_mass_properties(obj, spacing=0.0005 if thin else 0.0015)
    np.testing.assert_allclose(obj.volume, volume, rtol=0.01)
    np.testing.assert_allclose(obj.centre_of_mass, com, atol=2e-4)
    expected = inertia_per_kg * obj.mass
    np.testing.assert_allclose(obj.inertia, expected, atol=0.02 * np.abs(expected).max())
    np.testing.assert_allclose(obj.inertia, obj.inertia.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(obj.inertia) > 0)


def test_box_matches_hand_formulas() -> None:
    obj = objects.get("box")
    a, b, c = 0.060, 0.080, 0.120
    assert len(obj.parts) == 1
    assert obj.volume == pytest.approx(a * b * c, rel=1e-9)
    m = obj.mass
    expected = np.diag([m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b)]) / 12
    np.testing.assert_allclose(obj.inertia, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(obj.half_extents, [a / 2, b / 2, c / 2], atol=1e-12)
    np.testing.assert_allclose(obj.vertices.mean(0), 0.0, atol=1e-12)


def test_cylinder_matches_hand_formulas() -> None:
    obj = objects.get("cylinder")
    r, h = 0.040, 0.100
    assert len(obj.parts) == 1
    assert obj.volume == pytest.approx(math.pi * r * r * h, rel=0.01)
    assert obj.volume == pytest.approx(regular_polygon_area(r) * h, rel=1e-9)
    i_axis, i_perp = polygon_prism_unit_inertia(r, h)
    m = obj.mass
    np.testing.assert_allclose(obj.inertia, m * np.diag([i_perp, i_perp, i_axis]), atol=1e-12)
    # and close to the round cylinder's m r^2 / 2 and m (3 r^2 + h^2) / 12
    assert obj.inertia[2, 2] == pytest.approx(m * r * r / 2, rel=0.02)
    assert obj.inertia[0, 0] == pytest.approx(m * (3 * r * r + h * h) / 12, rel=0.02)
    np.testing.assert_allclose(obj.half_extents, [r, r, h / 2], atol=1e-12)


def test_cylinder_rests_upright_or_on_its_side() -> None:
    obj = objects.get("cylinder")
    assert set(obj.rest_orientations) == {"upright", "side"}
    upright, side = obj.rest_pose("upright"), obj.rest_pose("side")
    assert upright[2] == pytest.approx(0.05, abs=1e-9)  # half the height
    assert side[2] == pytest.approx(0.04, abs=1e-9)  # the radius
    axis = Rotation.from_quat(side[3:]).apply([0.0, 0.0, 1.0])
    assert abs(axis[2]) < 1e-9  # lying: the axis is horizontal
    with pytest.raises(ValueError, match="upright") as info:
        obj.rest_pose("sideways")
    assert "side" in str(info.value)


def test_double_cylinder_matches_hand_formulas() -> None:
    obj = objects.get("double_cylinder")
    r, h, gap = 0.030, 0.100, 0.060
    assert len(obj.parts) == 2
    centres = sorted(p.vertices.mean(0)[1] for p in obj.parts)
    assert centres[1] - centres[0] == pytest.approx(gap, abs=1e-9)
    assert obj.volume == pytest.approx(2 * regular_polygon_area(r) * h, rel=1e-9)
    assert obj.volume == pytest.approx(2 * math.pi * r * r * h, rel=0.01)
    i_axis, i_perp = polygon_prism_unit_inertia(r, h)
    d2 = (gap / 2) ** 2
    expected = obj.mass * np.diag([i_perp + d2, i_perp, i_axis + d2])
    np.testing.assert_allclose(obj.inertia, expected, atol=1e-12)


def test_lflap_is_two_rectangles() -> None:
    """100 x 70 base and 70 x 70 upright, 4 mm thick, outer dimensions as stated."""
    obj = objects.get("lflap")
    t, base, up, depth = 0.004, 0.100, 0.070, 0.070
    assert len(obj.parts) == 2
    boxes = [((0, 0, 0), (t, depth, up)), ((t, 0, 0), (base, depth, t))]
    volume, com, unit_inertia = boxes_mass_properties(boxes)
    assert volume == pytest.approx(t * up * depth + (base - t) * t * depth, rel=1e-12)
    assert obj.volume == pytest.approx(volume, rel=1e-9)
    np.testing.assert_allclose(obj.inertia, unit_inertia * obj.mass / volume, atol=1e-12)
    np.testing.assert_allclose(2 * obj.half_extents, [base, depth, up], atol=1e-12)
    # the origin is the centroid of the L: the hand-computed centroid maps to zero
    lo = obj.vertices.min(0)
    np.testing.assert_allclose(lo + com, 0.0, atol=1e-12)


def _faces(part) -> list[tuple[float, np.ndarray]]:
    """(area, unit outward normal) of each planar face of a convex part."""
    out = []
    for plane in part.planes:
        n, d = plane[:3], plane[3]
        on = part.vertices[np.abs(part.vertices @ n + d) < 1e-9]
        u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        flat = np.column_stack([on @ u, on @ np.cross(n, u)])
        out.append((ConvexHull(flat).volume, n))
    return out


def test_polyflap_is_an_l_of_two_mitred_plates() -> None:
    """Two 70 x 70 mm plates, 4 mm thick, at 90 degrees; 70 x 70 x 70 mm outside.

    Hand reference: the plates meet in a 45-degree mitre, so each plate's section is its
    70 x 4 mm rectangle less the mitre's triangle t^2 / 2 (centroid t / 3 along the plate
    from the corner, 2 t / 3 across it); the L is symmetric about the mitre plane, so its
    centroid is as far from the table as from the upright plate's outer face.
    """
    obj = objects.get("polyflap")
    side, t = 0.070, 0.004
    assert len(obj.parts) == 2
    outer = []
    for part in obj.parts:
        area, normal = max(_faces(part), key=lambda f: f[0])
        assert area == pytest.approx(side * side, rel=1e-9)  # a 70 x 70 outer face
        assert np.ptp(part.vertices @ normal) == pytest.approx(t, abs=1e-9)  # 4 mm thick
        outer.append(normal)
    assert outer[0] @ outer[1] == pytest.approx(0.0, abs=1e-9)  # at 90 degrees
    section = side * t - t * t / 2
    assert obj.volume == pytest.approx(2 * section * side, rel=1e-9)
    np.testing.assert_allclose(2 * obj.half_extents, [side, side, side], atol=1e-12)
    along = (side * t * side / 2 - t * t / 2 * t / 3) / section
    across = (side * t * t / 2 - t * t / 2 * 2 * t / 3) / section
    com = (along + across) / 2  # one plate along x, the other along z
    np.testing.assert_allclose(obj.vertices.min(0), [-com, -side / 2, -com], atol=1e-12)


def _world_faces(obj: ObjectSpec, pose: np.ndarray) -> list[tuple[float, np.ndarray, float]]:
    """(area, world outward normal, world offset n.x) of every face of every part."""
    rot = Rotation.from_quat(pose[3:])
    out = []
    for part in obj.parts:
        for area, normal in _faces(part):
            on_face = part.vertices[np.argmax(part.vertices @ normal)]
            n = rot.apply(normal)
            out.append((area, n, float(n @ (rot.apply(on_face) + pose[:3]))))
    return out


def _first_hit(obj: ObjectSpec, pose: np.ndarray, push) -> tuple[int, np.ndarray] | None:
    """(part index, world point) where a push's line through its target first meets ``obj``."""
    rot = Rotation.from_quat(pose[3:])
    origin, direction = rot.inv().apply(push.target - pose[:3]), rot.inv().apply(push.direction)
    spans = [clip_line(p, origin[None], direction[None]) for p in obj.parts]
    hits = {i: float(t_in[0]) for i, (t_in, t_out) in enumerate(spans) if t_in[0] <= t_out[0]}
    if not hits:
        return None  # a perturbed line past the object's side
    i = min(hits, key=hits.__getitem__)
    return i, rot.apply(origin + hits[i] * direction) + pose[:3]


def _upright_plate(obj: ObjectSpec) -> int:
    """Index of the polyflap's upright plate: its 70 x 70 outer face faces -x."""
    (index,) = (
        i
        for i, part in enumerate(obj.parts)
        for area, n in _faces(part)
        if area == pytest.approx(0.070**2) and n @ [-1.0, 0.0, 0.0] > 1 - 1e-12
    )
    return index


def test_polyflap_rests_as_an_l_pushed_on_its_upright_plate() -> None:
    """By default the base plate lies on the table and front pushes meet the upright's outer face."""
    obj = objects.get("polyflap")
    side = 0.070
    assert obj.default_orientation == "L"
    pose = obj.rest_pose()
    faces = _world_faces(obj, pose)
    big = [(n, d) for area, n, d in faces if area == pytest.approx(side * side, rel=1e-9)]
    assert len(big) == 2  # the two outer faces (the inner ones are 66 mm long)
    down = [d for n, d in big if n @ [0.0, 0.0, -1.0] > 1 - 1e-12]
    back = [d for n, d in big if n @ [-1.0, 0.0, 0.0] > 1 - 1e-12]
    assert down == [pytest.approx(0.0, abs=1e-12)]  # the base plate's bottom on the table
    assert len(back) == 1  # the upright's outer face: vertical, facing -x
    world = Rotation.from_quat(pose[3:]).apply(obj.vertices) + pose[:3]
    assert world[:, 2].max() == pytest.approx(side, abs=1e-12)  # 70 mm tall
    # front pushes meet the object first on that face, not on the base plate; only a line
    # grazing the L's side (|y| = 35 mm) may meet it first on a 4 mm end face
    rng = np.random.default_rng(0)
    on_face = 0
    for _ in range(200):
        hit = _first_hit(obj, pose, sample_cone_push(obj, pose, rng, side="front"))
        if hit is None:
            continue
        part, entry = hit
        if abs(entry[0] + back[0]) < 1e-9:
            on_face += 1
            assert part == _upright_plate(obj) and 0.0 < entry[2] <= side
        else:
            assert abs(abs(entry[1]) - side / 2) < 1e-9
    assert on_face > 0.9 * 200


def test_polyflap_tent_orientation_stands_on_both_free_ends() -> None:
    """``"tent"``: the L turned 135 degrees about its ridge, both outer faces at 45 degrees.

    The plates' square free ends stand on their inner edges: the ridge is at
    (70 + 4) / sqrt(2) mm, the feet (70 - 4) / sqrt(2) mm either side of it.
    """
    obj = objects.get("polyflap")
    side, t = 0.070, 0.004
    assert set(obj.rest_orientations) == {"L", "tent"}
    pose = obj.rest_pose("tent")
    big = [n for area, n, _ in _world_faces(obj, pose) if area == pytest.approx(side * side)]
    assert len(big) == 2
    for n in big:
        assert math.degrees(math.acos(n[2])) == pytest.approx(45.0, abs=1e-9)  # up, at 45
        assert abs(n[1]) < 1e-12  # the ridge runs along y
    assert big[0][0] * big[1][0] < 0  # one on each side
    world = Rotation.from_quat(pose[3:]).apply(obj.vertices) + pose[:3]
    top = world[:, 2].max()
    assert top == pytest.approx((side + t) / math.sqrt(2), abs=1e-12)
    assert np.all(np.abs(world[world[:, 2] > top - 1e-9][:, 0]) < 1e-12)  # ridge at x = 0
    feet = world[world[:, 2] < 1e-12]
    np.testing.assert_allclose(np.abs(feet[:, 0]), (side - t) / math.sqrt(2), atol=1e-12)
    assert {np.sign(x) for x in feet[:, 0]} == {-1.0, 1.0}
    np.testing.assert_allclose(np.ptp(feet[:, 1]), side, atol=1e-12)  # each foot 70 mm long
    # front pushes (the object's +x, here toward -x) meet the former upright plate
    rng = np.random.default_rng(0)
    for _ in range(50):
        push = sample_cone_push(obj, pose, rng, side="front")
        assert push.direction[0] < 0 and push.start[0] > 0
        hit = _first_hit(obj, pose, push)
        assert hit is None or hit[0] == _upright_plate(obj)


@pytest.mark.parametrize("name", ["polyflap", "lflap", "double_cylinder"])
def test_concave_objects_are_not_their_convex_hull(name: str) -> None:
    obj = objects.get(name)
    assert len(obj.parts) > 1
    hull = ConvexHull(obj.vertices)
    assert obj.volume < 0.97 * hull.volume
    # a point inside the hull and well away from the object is outside it
    rng = np.random.default_rng(0)
    pts = rng.uniform(obj.vertices.min(0), obj.vertices.max(0), size=(20000, 3))
    in_hull = np.all(pts @ hull.equations[:, :3].T + hull.equations[:, 3] <= 0, axis=1)
    notch = in_hull & (signed_distance_lower_bound(obj.parts, pts) > 0.003)
    assert notch.sum() > 100
    assert not contains(obj.parts, pts[notch]).any()


# ---------------------------------------------------------------------- rest pose
@pytest.mark.parametrize("name", NAMES)
def test_rest_pose_touches_the_table(name: str) -> None:
    obj = objects.get(name)
    for orientation in obj.rest_orientations:
        for xy, yaw in (((0.0, 0.0), 0.0), ((0.3, -0.2), 1.1)):
            pose = obj.rest_pose(orientation, xy=xy, yaw=yaw)
            assert pose.shape == (7,)
            assert np.linalg.norm(pose[3:]) == pytest.approx(1.0, abs=1e-12)
            np.testing.assert_allclose(pose[:2], xy, atol=0)
            world = Rotation.from_quat(pose[3:]).apply(obj.vertices) + pose[:3]
            assert world[:, 2].min() == pytest.approx(0.0, abs=1e-12)
            assert pose[2] > 0.0  # the centre of mass is above the table
            expected_yaw = Rotation.from_quat(obj.orientation(orientation))
            turned = Rotation.from_euler("z", yaw) * expected_yaw
            assert (Rotation.from_quat(pose[3:]) * turned.inv()).magnitude() < 1e-9


# ---------------------------------------------------------------------- sampling
def _outside_along_some_axis(parts, pts: np.ndarray, eps: float = 1e-5) -> np.ndarray:
    steps = np.concatenate([np.eye(3), -np.eye(3)]) * eps
    return np.any([~contains(parts, pts + s) for s in steps], axis=0)


@pytest.mark.parametrize("name", NAMES)
def test_sample_points_are_on_or_in_the_object(name: str) -> None:
    obj = objects.get(name)
    pts = obj.sample_points(2000, seed=3)
    assert pts.shape == (2000, 3)
    surface, volume = pts[:1000], pts[1000:]
    d_surface = signed_distance_lower_bound(obj.parts, surface)
    np.testing.assert_allclose(d_surface, 0.0, atol=1e-9)
    # on the outer boundary, not on a face shared by two parts
    assert _outside_along_some_axis(obj.parts, surface).all()
    assert contains(obj.parts, volume).all()
    assert np.all(signed_distance_lower_bound(obj.parts, volume) <= 0)


def test_sample_points_are_seeded() -> None:
    obj = objects.get("lflap")
    a = obj.sample_points(500, seed=7)
    b = obj.sample_points(500, seed=7)
    c = obj.sample_points(500, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    g1, g2 = np.random.default_rng(5), np.random.default_rng(5)
    np.testing.assert_array_equal(obj.sample_points(100, seed=g1), obj.sample_points(100, seed=g2))


def test_sample_points_are_uniform_on_the_box() -> None:
    """Surface area-uniform and volume-uniform: face fractions equal area fractions."""
    obj = objects.get("box")
    a, b, c = 0.060, 0.080, 0.120
    n = 8000
    pts = obj.sample_points(2 * n, seed=0)
    surface, volume = pts[:n], pts[n:]
    area = 2 * (a * b + a * c + b * c)
    on_top = np.isclose(surface[:, 2], c / 2, atol=1e-9).mean()
    on_x = np.isclose(np.abs(surface[:, 0]), a / 2, atol=1e-9).mean()
    for observed, p in ((on_top, a * b / area), (on_x, 2 * b * c / area)):
        assert abs(observed - p) < 4 * math.sqrt(p * (1 - p) / n)
    assert abs((volume[:, 2] > c / 4).mean() - 0.25) < 4 * math.sqrt(0.25 * 0.75 / n)


def test_sample_points_fill_both_parts_of_the_l() -> None:
    obj = objects.get("lflap")
    n = 6000
    volume = obj.sample_points(2 * n, seed=1)[n:]
    # the upright is the 4 mm slab at the L's low-x end, 70 mm tall
    upright = (volume[:, 0] - obj.vertices[:, 0].min()) < 0.004
    p = 0.004 * 0.070 / (0.004 * 0.070 + 0.096 * 0.004)  # its share of the L's area
    assert abs(upright.mean() - p) < 4 * math.sqrt(p * (1 - p) / n)


@pytest.mark.parametrize("fraction", [0.0, 1.0])
def test_sample_points_only_surface_or_only_volume(fraction: float) -> None:
    obj = objects.get("box")
    pts = obj.sample_points(200, seed=0, surface_fraction=fraction)
    assert pts.shape == (200, 3)
    on_surface = np.abs(signed_distance_lower_bound(obj.parts, pts)) < 1e-9
    assert on_surface.all() if fraction == 1.0 else not on_surface.any()


# ---------------------------------------------------------------------- storage
@pytest.mark.parametrize("name", NAMES)
def test_to_arrays_from_arrays_round_trip(name: str, tmp_path: Path) -> None:
    obj = objects.get(name)
    np.savez(tmp_path / "obj.npz", **obj.to_arrays())
    with np.load(tmp_path / "obj.npz") as data:
        back = ObjectSpec.from_arrays(dict(data))
    assert back.name == obj.name
    assert (back.mass, back.friction, back.finger_friction, back.restitution) == (
        obj.mass,
        obj.friction,
        obj.finger_friction,
        obj.restitution,
    )
    assert dict(back.rest_orientations) == dict(obj.rest_orientations)
    assert len(back.parts) == len(obj.parts)
    for p, q in zip(back.parts, obj.parts, strict=True):
        np.testing.assert_array_equal(p.vertices, q.vertices)
    np.testing.assert_array_equal(back.inertia, obj.inertia)
    assert back.volume == obj.volume
    assert back.part_densities == obj.part_densities
    np.testing.assert_array_equal(back.centre_of_mass, obj.centre_of_mass)


@pytest.mark.parametrize("name", ["cylinder", "lflap"])
def test_object_can_be_copied_and_pickled(name: str) -> None:
    """gym.make deep-copies its kwargs (obj=...) and worker processes pickle them."""
    obj = objects.get(name)
    for clone in (copy.deepcopy(obj), pickle.loads(pickle.dumps(obj))):
        assert clone.name == obj.name and clone.mass == obj.mass
        assert dict(clone.rest_orientations) == dict(obj.rest_orientations)
        np.testing.assert_array_equal(clone.vertices, obj.vertices)


def test_the_digest_follows_the_stored_description() -> None:
    obj = objects.get("polyflap")
    assert obj.digest() == ObjectSpec.from_arrays(obj.to_arrays()).digest()
    assert len({objects.get(n).digest() for n in NAMES}) == len(NAMES)
    for change in ({"friction": 0.75}, {"part_densities": (1.0, 1.0)}, {"name": "flap"}):
        assert dataclasses.replace(obj, **change).digest() != obj.digest()


def test_from_arrays_rejects_incomplete_input() -> None:
    arrays = objects.get("lflap").to_arrays()
    del arrays["part1"]
    with pytest.raises(ValueError, match="corrupted"):
        ObjectSpec.from_arrays(arrays)
    with pytest.raises(ValueError):
        ObjectSpec.from_arrays({"meta": np.array("{not json")})


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mass": 0.0},
        {"mass": -1.0},
        {"mass": float("nan")},
        {"friction": -0.1},
        {"finger_friction": float("inf")},
        {"restitution": 1.5},
        {"rest_orientations": {"tilted": (0.0, 0.0, 0.0, 2.0)}},
        {"rest_orientations": {}},
    ],
)
def test_unphysical_object_is_rejected(kwargs: dict) -> None:
    parts = objects.get("box").parts
    base = {"name": "bad", "parts": parts, "mass": 0.1}
    with pytest.raises(ValueError):
        ObjectSpec(**{**base, **kwargs})


def test_from_parts_needs_exactly_one_of_mass_or_density() -> None:
    pts = [np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.1]
    with pytest.raises(ValueError, match="mass"):
        ObjectSpec.from_parts("cube", pts)
    with pytest.raises(ValueError, match="mass"):
        ObjectSpec.from_parts("cube", pts, mass=1.0, density=1.0)
    cube = ObjectSpec.from_parts("cube", pts, density=500.0)
    assert cube.mass == pytest.approx(500.0 * 0.001, rel=1e-12)
    np.testing.assert_allclose(cube.vertices.mean(0), 0.0, atol=1e-15)  # moved to its centroid


def test_part_densities_set_the_mass_distribution() -> None:
    """Two 100 mm cubes side by side along x, the second three times as dense.

    Hand reference: masses 1 and 3 kg (densities 1000 and 3000 kg/m^3); the centre of
    mass 25 mm toward the dense cube from the centre of the volume; the inertia of each
    cube about its own centre m a^2 / 6, plus m r^2 off the x axis.
    """
    a = 0.1
    cube = [[x, y, z] for x in (0, a) for y in (0, a) for z in (0, a)]
    parts = [np.array(cube), np.array(cube) + [a, 0.0, 0.0]]
    obj = ObjectSpec.from_parts("pair", parts, density=[1000.0, 3000.0])
    assert obj.mass == pytest.approx(4.0, rel=1e-12)
    assert obj.part_densities == (1000.0, 3000.0)
    np.testing.assert_allclose(obj.vertices.min(0), [-a, -a / 2, -a / 2], atol=1e-15)
    np.testing.assert_allclose(obj.centre_of_mass, [a / 4, 0.0, 0.0], atol=1e-15)
    # cube centres at x = -a/2 and +a/2: 3a/4 and a/4 from the centre of mass
    off_axis = 1.0 * (3 * a / 4) ** 2 + 3.0 * (a / 4) ** 2
    expected = np.diag([4.0 * a * a / 6] * 3) + np.diag([0.0, off_axis, off_axis])
    np.testing.assert_allclose(obj.inertia, expected, atol=1e-15)
    # the same densities scaled: the same distribution, a different total mass
    light = ObjectSpec.from_parts("pair", parts, density=[1.0, 3.0])
    np.testing.assert_allclose(light.centre_of_mass, obj.centre_of_mass, atol=1e-15)
    np.testing.assert_allclose(light.inertia * obj.mass / light.mass, obj.inertia, atol=1e-15)


def test_uniform_objects_have_their_centre_of_mass_at_the_origin() -> None:
    for name in NAMES:
        obj = objects.get(name)
        if obj.part_densities is None:
            np.testing.assert_array_equal(obj.centre_of_mass, 0.0)


@pytest.mark.parametrize(
    "densities", [(1.0,), (1.0, 2.0, 3.0), (1.0, 0.0), (1.0, -2.0), (1.0, float("nan"))]
)
def test_bad_part_densities_are_rejected(densities: tuple[float, ...]) -> None:
    parts = objects.get("lflap").parts
    with pytest.raises(ValueError, match="part_densities"):
        ObjectSpec(name="bad", parts=parts, mass=0.1, part_densities=densities)
    with pytest.raises(ValueError, match="part_densities"):
        ObjectSpec.from_parts("bad", [p.vertices for p in parts], density=list(densities))


# ---------------------------------------------------------------------- user meshes
def l_prism_mesh(scale: float = 0.001) -> trimesh.Trimesh:
    """A watertight L prism: the L polygon (mm) in x-z, 50 mm deep along y."""
    poly = np.array([(0, 0), (100, 0), (100, 20), (20, 20), (20, 70), (0, 70)], float) * scale
    n, depth = len(poly), 50 * scale
    vertices = np.array(
        [[x, -depth / 2, z] for x, z in poly] + [[x, depth / 2, z] for x, z in poly]
    )
    faces = []
    for i in range(1, n - 1):  # the L is star-shaped from its corner (0, 0): fan caps
        faces += [[0, i, i + 1], [n, n + i + 1, n + i]]
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, n + i, j], [j, n + i, n + j]]
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


L_VOLUME = (100 * 20 + 20 * 50) * 50 * 1e-9  # m^3


def test_from_mesh_convex_box_is_one_part(tmp_path: Path) -> None:
    path = tmp_path / "crate.stl"
    box = trimesh.creation.box(extents=(0.05, 0.07, 0.09))
    box.apply_translation([1.0, 2.0, 3.0])  # anywhere: the object frame is its centroid
    box.export(path)
    obj = ObjectSpec.from_mesh(path, mass=0.3, friction=0.75, restitution=0.125)
    assert obj.name == "crate"
    assert len(obj.parts) == 1
    assert obj.volume == pytest.approx(0.05 * 0.07 * 0.09, rel=1e-5)  # STL is float32
    assert obj.mass == 0.3 and obj.friction == 0.75 and obj.restitution == 0.125
    np.testing.assert_allclose(obj.vertices.mean(0), 0.0, atol=1e-9)
    np.testing.assert_allclose(2 * obj.half_extents, [0.05, 0.07, 0.09], atol=1e-6)
    m = 0.3
    expected = m / 12 * np.diag([0.07**2 + 0.09**2, 0.05**2 + 0.09**2, 0.05**2 + 0.07**2])
    np.testing.assert_allclose(obj.inertia, expected, rtol=1e-5)


def test_from_mesh_scale_and_density(tmp_path: Path) -> None:
    path = tmp_path / "mm_box.obj"
    trimesh.creation.box(extents=(50.0, 70.0, 90.0)).export(path)  # millimetres
    obj = ObjectSpec.from_mesh(path, density=800.0, scale=0.001, name="brick")
    assert obj.name == "brick"
    assert obj.volume == pytest.approx(0.05 * 0.07 * 0.09, rel=1e-6)
    assert obj.mass == pytest.approx(800.0 * 0.05 * 0.07 * 0.09, rel=1e-6)


def test_from_mesh_concave_l_is_decomposed(tmp_path: Path) -> None:
    path = tmp_path / "ell.obj"
    l_prism_mesh().export(path)
    obj = ObjectSpec.from_mesh(path, mass=0.2)
    assert len(obj.parts) > 1, "a concave mesh must not become one convex hull"
    # union volume by a grid (parts may overlap), within 15% of the true L
    spacing = 0.001
    lo, hi = obj.vertices.min(0), obj.vertices.max(0)
    axes = [np.arange(lo[i] + spacing / 2, hi[i], spacing) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    union = contains(obj.parts, grid).sum() * spacing**3
    assert union == pytest.approx(L_VOLUME, rel=0.15)
    # the notch of the L (centre at x = 60, z = 45 mm before centring) stays empty
    corner = obj.vertices.min(0)
    notch = corner + np.array([0.060, 0.025, 0.045])
    assert not contains(obj.parts, notch[None])[0]


def test_from_mesh_with_given_parts(tmp_path: Path) -> None:
    whole = tmp_path / "ell.stl"
    l_prism_mesh().export(whole)
    base = trimesh.creation.box(bounds=[(0.0, -0.025, 0.0), (0.1, 0.025, 0.02)])
    upright = trimesh.creation.box(bounds=[(0.0, -0.025, 0.02), (0.02, 0.025, 0.07)])
    paths = [tmp_path / "base.stl", tmp_path / "upright.stl"]
    base.export(paths[0])
    upright.export(paths[1])
    obj = ObjectSpec.from_mesh(whole, parts=paths, density=1000.0)
    assert len(obj.parts) == 2
    assert obj.volume == pytest.approx(L_VOLUME, rel=1e-5)  # STL is float32
    expected_volume, _, unit = boxes_mass_properties(
        [((0, -0.025, 0), (0.1, 0.025, 0.02)), ((0, -0.025, 0.02), (0.02, 0.025, 0.07))]
    )
    np.testing.assert_allclose(
        obj.inertia, unit * obj.mass / expected_volume, rtol=1e-5, atol=1e-12
    )


def test_from_mesh_bad_input(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.stl"
    with pytest.raises(ValueError, match=r"nowhere\.stl"):
        ObjectSpec.from_mesh(missing, mass=1.0)
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"\x00\x01 this is not a mesh \xff" * 3)
    with pytest.raises(ValueError, match=r"garbage\.stl"):
        ObjectSpec.from_mesh(garbage, mass=1.0)
    good = tmp_path / "box.stl"
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(good)
    with pytest.raises(ValueError, match="mass"):
        ObjectSpec.from_mesh(good)
    with pytest.raises(ValueError, match="mass"):
        ObjectSpec.from_mesh(good, mass=1.0, density=1.0)
