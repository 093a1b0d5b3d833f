"""Statistics of random cone pushes (paper Section 9.2), drawn without simulation.

Each property is checked over ~300 pushes from a seeded generator. The references are
the specified numbers (a 20-degree cone, 25 +/- 5 cm, 15 still steps of 150) and, for
face coverage, the object's silhouette rebuilt here from its convex parts (a convex
part's shadow is the 2-D hull of its projected vertices).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from scipy import stats
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from push_envs import ObjectSpec, objects, sample_cone_push
from push_envs.cone import ConePush
from push_envs.geometry import contains, signed_distance_lower_bound
from push_envs.terrain import Terrain

N = 300
TIP_RADIUS = 0.015  # the finger tip, typed from the specification
MIN_TIP_Z = TIP_RADIUS + 0.005  # tip centre height above the ground: radius plus a margin
NAMES = objects.names()  # the library (test_objects checks it is the paper's five)
SIDES = ("front", "back")
# a triangular prism along x: its silhouette seen along x is a triangle, not a rectangle
WEDGE = ObjectSpec.from_parts(
    "wedge",
    [[(x, y, z) for x in (-0.025, 0.025) for y, z in ((-0.06, 0.0), (0.06, 0.0), (0.0, 0.12))]],
    mass=0.1,
)


def get(name: str) -> ObjectSpec:
    return WEDGE if name == "wedge" else objects.get(name)


@cache
def draw(name: str, side: str, seed: int = 0, yaw: float = 0.0) -> tuple[ConePush, ...]:
    obj = get(name)
    pose = obj.rest_pose(yaw=yaw)
    rng = np.random.default_rng(seed)
    return tuple(sample_cone_push(obj, pose, rng, side=side) for _ in range(N))


def nominal(side: str, yaw: float = 0.0) -> np.ndarray:
    sign = 1.0 if side == "front" else -1.0
    return sign * np.array([math.cos(yaw), math.sin(yaw), 0.0])


def signed_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle from horizontal a to horizontal b about +z (radians)."""
    return math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("name", NAMES)
def test_directions_fill_a_20_degree_cone(name: str, side: str) -> None:
    pushes = draw(name, side)
    d0 = nominal(side)
    angles = []
    for p in pushes:
        assert p.side == side
        assert np.linalg.norm(p.direction) == pytest.approx(1.0, abs=1e-12)
        assert p.direction[2] == 0.0  # horizontal
        angle = signed_angle(d0, p.direction)
        assert angle == pytest.approx(p.perturbation, abs=1e-9)
        angles.append(math.degrees(angle))
    angles_a = np.array(angles)
    assert np.all(np.abs(angles_a) <= 10.0 + 1e-9)
    # the cone is filled, not a line: uniform on [-10, 10] degrees
    assert angles_a.min() < -9.0 and angles_a.max() > 9.0
    assert stats.kstest(angles_a, stats.uniform(-10.0, 20.0).cdf).pvalue > 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_lengths_are_25_plus_minus_5_cm(name: str) -> None:
    pushes = draw(name, "front")
    lengths = np.array([p.length for p in pushes])
    assert np.all((lengths >= 0.20) & (lengths <= 0.30))
    assert lengths.min() < 0.21 and lengths.max() > 0.29
    assert stats.kstest(lengths, stats.uniform(0.20, 0.10).cdf).pvalue > 1e-3
    for p in pushes[:50]:
        travelled = np.linalg.norm(p.finger_positions[-1] - p.finger_positions[0])
        assert travelled == pytest.approx(p.length, abs=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_still_ends_and_constant_speed(name: str) -> None:
    for p in draw(name, "front")[:50]:
        assert (p.n_steps, p.n_still) == (150, 15)
        assert p.finger_positions.shape == (151, 3)
        assert p.actions.shape == (150, 3)
        np.testing.assert_array_equal(p.finger_positions[0], p.start)
        # 15 still steps (1 s at 15 Hz) at both ends
        np.testing.assert_array_equal(p.actions[:15], 0.0)
        np.testing.assert_array_equal(p.actions[-15:], 0.0)
        moving = p.actions[15:-15]
        assert len(moving) == 120
        step = p.length / 120
        np.testing.assert_allclose(moving, np.tile(step * p.direction, (120, 1)), atol=1e-14)
        # every step within the env's action bound of 1 cm
        assert np.abs(p.actions).max() <= 0.01


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("name", NAMES)
def test_finger_starts_out_of_contact_behind_the_object(name: str, side: str) -> None:
    obj = objects.get(name)
    centre = obj.rest_pose()[:3]  # identity rotation: object frame = frame O shifted
    pushes = draw(name, side)
    starts = np.array([p.start for p in pushes])
    distance = signed_distance_lower_bound(obj.parts, starts - centre)
    assert np.all(distance > TIP_RADIUS)  # a lower bound: the true gap is larger still
    # along its line the object lies ahead of the finger, never behind it
    s = np.linspace(0.0, 0.3, 601)[:, None]
    for p in pushes[:100]:
        ahead = contains(obj.parts, p.start + s * p.direction - centre)
        behind = contains(obj.parts, p.start - s * p.direction - centre)
        assert not behind.any()
        if ahead.any():
            assert s[np.argmax(ahead), 0] > TIP_RADIUS


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("name", NAMES)
def test_targets_are_on_the_silhouette_at_reachable_heights(name: str, side: str) -> None:
    obj = objects.get(name)
    centre = obj.rest_pose()[:3]
    d0 = nominal(side)
    top = (obj.vertices + centre)[:, 2].max()
    s = np.linspace(-0.2, 0.2, 801)  # 0.5 mm steps along the nominal line
    for p in draw(name, side)[:100]:
        # in the vertical plane through the centre, perpendicular to d0
        assert (p.target - centre) @ d0 == pytest.approx(0.0, abs=1e-12)
        assert MIN_TIP_Z - 1e-12 <= p.target[2] <= top + 1e-12
        # the nominal line through the target meets the object
        line = p.target + s[:, None] * d0 - centre
        assert contains(obj.parts, line, tol=1e-9).any()


def silhouette_mask(name: str, d0: np.ndarray, u: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Whether the line along d0 at lateral offset u, height z hits the resting object."""
    obj = get(name)
    pose = obj.rest_pose()
    lateral = np.cross([0.0, 0.0, 1.0], d0)
    world = obj.parts
    mask = np.zeros(u.shape, dtype=bool)
    pts = np.stack([u.ravel(), z.ravel()], axis=1)
    for part in world:
        v = part.vertices + pose[:3]
        proj = np.column_stack([(v - pose[:3]) @ lateral, v[:, 2]])
        hull = ConvexHull(proj)
        inside = np.all(pts @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-12, axis=1)
        mask |= inside.reshape(u.shape)
    return mask


@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("name", [*NAMES, "wedge"])
def test_targets_are_uniform_over_the_silhouette(name: str, side: str) -> None:
    """Chi-square of (lateral, height) bins against the silhouette's area per bin."""
    obj = get(name)
    centre = obj.rest_pose()[:3]
    d0 = nominal(side)
    lateral = np.cross([0.0, 0.0, 1.0], d0)
    targets = np.array([p.target for p in draw(name, side)])
    u, z = (targets - centre) @ lateral, targets[:, 2]
    # reference: the reachable silhouette on a fine grid
    world = obj.vertices + centre
    u_edges = np.linspace(
        (world - centre).dot(lateral).min(), (world - centre).dot(lateral).max(), 5
    )
    z_edges = np.linspace(MIN_TIP_Z, world[:, 2].max(), 5)
    gu, gz = np.meshgrid(
        np.linspace(u_edges[0], u_edges[-1], 401), np.linspace(z_edges[0], z_edges[-1], 401)
    )
    mask = silhouette_mask(name, d0, gu, gz)
    expected_p, _, _ = np.histogram2d(gu[mask], gz[mask], bins=[u_edges, z_edges])
    expected = expected_p.ravel() / expected_p.sum() * len(targets)
    observed = np.histogram2d(u, z, bins=[u_edges, z_edges])[0].ravel()
    assert observed.sum() == len(targets)  # every target inside the reachable silhouette box
    assert np.all(observed[expected == 0] == 0)  # nothing where the object casts no shadow
    keep = expected >= 5
    assert np.all(observed[keep] > 0)  # no empty region of the face
    chi2 = float((((observed - expected) ** 2)[keep] / expected[keep]).sum())
    assert chi2 < stats.chi2.ppf(0.999, keep.sum() - 1)


def test_box_face_coverage_is_uniform() -> None:
    """The box's pushed face is 80 mm wide (y) and 120 mm tall: a 4 x 5 histogram."""
    targets = np.array([p.target for p in draw("box", "front")])
    u, z = targets[:, 1], targets[:, 2]
    counts, _, _ = np.histogram2d(
        u, z, bins=[np.linspace(-0.04, 0.04, 5), np.linspace(MIN_TIP_Z, 0.12, 6)]
    )
    assert counts.sum() == N
    assert counts.min() > 0
    expected = N / counts.size
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < stats.chi2.ppf(0.999, counts.size - 1)
    # both sliding (low) and tipping (high) pushes occur in good numbers
    assert (z < 0.05).mean() > 0.2 and (z > 0.09).mean() > 0.2


def test_back_pushes_point_the_other_way() -> None:
    obj = objects.get("box")
    for p in draw("box", "back"):
        assert p.direction[0] < -math.cos(math.radians(10.0)) + 1e-12
        assert p.start[0] > obj.half_extents[0] + TIP_RADIUS  # starts on the +x side
    for p in draw("box", "front"):
        assert p.direction[0] > math.cos(math.radians(10.0)) - 1e-12
        assert p.start[0] < -obj.half_extents[0] - TIP_RADIUS


def test_any_side_gives_both() -> None:
    pushes = draw("box", "any")
    sides = np.array([p.side for p in pushes])
    assert set(sides) == {"front", "back"}
    fraction = (sides == "front").mean()
    assert abs(fraction - 0.5) < 4 * math.sqrt(0.25 / N)
    for p in pushes:
        assert signed_angle(nominal(p.side), p.direction) == pytest.approx(p.perturbation)
        assert abs(p.perturbation) <= math.radians(10.0) + 1e-12


def test_nominal_direction_follows_the_objects_yaw() -> None:
    yaw = math.radians(40.0)
    for p in draw("box", "front", yaw=yaw):
        assert abs(signed_angle(nominal("front", yaw), p.direction)) <= math.radians(10.0) + 1e-9


def test_targets_stay_above_an_uneven_ground() -> None:
    terrain = Terrain("uneven")
    obj = objects.get("box")
    xy = np.array([0.07, -0.06])  # on a bump
    ground = float(terrain.height(xy))
    assert ground > 0.005
    pose = obj.rest_pose(xy=xy)
    pose[2] += ground
    rng = np.random.default_rng(0)
    pushes = [sample_cone_push(obj, pose, rng, terrain=terrain) for _ in range(100)]
    assert min(p.target[2] for p in pushes) >= ground + MIN_TIP_Z - 1e-12


def test_same_seed_same_pushes() -> None:
    obj = objects.get("lflap")
    pose = obj.rest_pose()
    a = [sample_cone_push(obj, pose, np.random.default_rng(4), side="any") for _ in range(3)]
    b = [sample_cone_push(obj, pose, np.random.default_rng(4), side="any") for _ in range(3)]
    c = sample_cone_push(obj, pose, np.random.default_rng(5), side="any")
    for p, q in zip(a, b, strict=True):
        assert p.to_dict() == q.to_dict()
    assert c.to_dict() != a[0].to_dict()


def test_to_dict_round_trip() -> None:
    p = draw("polyflap", "back")[0]
    q = ConePush.from_dict(p.to_dict())
    assert q.to_dict() == p.to_dict()
    np.testing.assert_array_equal(q.finger_positions, p.finger_positions)
    np.testing.assert_array_equal(q.actions, p.actions)


def test_unknown_side_names_the_valid_choices() -> None:
    obj = objects.get("box")
    with pytest.raises(ValueError, match="left") as info:
        sample_cone_push(obj, obj.rest_pose(), np.random.default_rng(0), side="left")
    for side in ("front", "back", "any"):
        assert side in str(info.value)


def test_yawed_object_starts_out_of_contact() -> None:
    obj = objects.get("lflap")
    yaw = math.radians(-70.0)
    pose = obj.rest_pose(yaw=yaw)
    rot = Rotation.from_quat(pose[3:])
    rng = np.random.default_rng(1)
    for _ in range(100):
        p = sample_cone_push(obj, pose, rng, side="any")
        local = rot.inv().apply(p.start - pose[:3])
        assert signed_distance_lower_bound(obj.parts, local[None])[0] > TIP_RADIUS
