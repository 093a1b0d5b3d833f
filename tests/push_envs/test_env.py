"""Tests of the registered push environments: API contracts, physics invariants, noise.

Every contract test is parametrised over ``push_envs.ENV_IDS``. Physical claims are
checked against references that do not come from the code under test: the planned
finger trajectory, exact point-to-polytope distances (trimesh's closest point on each
part's triangles), PyBullet's own dynamics and contact queries, and the specified numbers.
"""

from __future__ import annotations

import math
import warnings
from functools import cache
from typing import NamedTuple

import gymnasium as gym
import numpy as np
import pybullet
import pytest
import trimesh
from gymnasium.utils.env_checker import check_env
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

import push_envs
from push_envs import ConePush, ConePushPolicy, ObjectSpec, objects
from push_envs.env import PushEnv
from push_envs.geometry import contains, signed_distance_lower_bound
from push_envs.terrain import Terrain

ENV_IDS = push_envs.ENV_IDS
TIP_RADIUS = 0.015
OBJECT_OF = {
    "push_envs/PushPolyflap-v0": "polyflap",
    "push_envs/PushBox-v0": "box",
    "push_envs/PushCylinder-v0": "cylinder",
    "push_envs/PushLFlap-v0": "lflap",
    "push_envs/PushDoubleCylinder-v0": "double_cylinder",
}


class Rollout(NamedTuple):
    observations: np.ndarray  # (151, 14)
    true_poses: np.ndarray  # (151, 7)
    contacts: np.ndarray  # (151,)
    frictions: np.ndarray  # (151,)
    planned: np.ndarray  # (151, 3) planned finger positions


def run_episode(env: gym.Env, seed: int | None, options: dict | None = None) -> Rollout:
    policy = ConePushPolicy(env)
    obs, info = env.reset(seed=seed, options=options)
    observations, true, contacts, frictions = (
        [obs],
        [info["object_pose_true"]],
        [info["contact"]],
        [info["object_table_friction"]],
    )
    n_steps = env.unwrapped.push.n_steps
    for t in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        assert isinstance(reward, float) and isinstance(terminated, bool)
        assert not terminated
        observations.append(obs)
        true.append(info["object_pose_true"])
        contacts.append(info["contact"])
        frictions.append(info["object_table_friction"])
        if env.spec is not None:  # made by gym.make: the time limit ends the push
            assert truncated == (t == n_steps - 1)
    return Rollout(
        np.array(observations),
        np.array(true),
        np.array(contacts),
        np.array(frictions),
        env.unwrapped.push.finger_positions.copy(),
    )


@cache
def cached_rollout(
    env_id: str, seed: int, push_side: str = "front", reality: str = "ideal"
) -> Rollout:
    env = gym.make(env_id, push_side=push_side, reality=reality)
    try:
        return run_episode(env, seed)
    finally:
        env.close()


def exact_distance(obj: ObjectSpec, points: np.ndarray) -> np.ndarray:
    """Signed distance ``(N,)`` of object-frame points to the union of parts (exact).

    Outside: the smallest distance to any part's triangles (trimesh's closest point on a
    triangle). Inside: minus the depth below the nearest face of the deepest part.
    """
    points = np.atleast_2d(points)
    best = np.full(len(points), np.inf)
    for part in obj.parts:
        tri = part.vertices[part.faces]
        for i, p in enumerate(points):
            closest = trimesh.triangles.closest_point(tri, np.tile(p, (len(tri), 1)))
            best[i] = min(best[i], np.linalg.norm(closest - p, axis=1).min())
    inside = contains(obj.parts, points)
    depth = signed_distance_lower_bound(obj.parts, points)
    return np.where(inside, depth, best)


def to_object_frame(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(poses[:, 3:]).inv().apply(points - poses[:, :3])


def finger_link(scene) -> int:
    """The finger body's one link with a collision shape (-1: the base)."""
    c = scene.client
    links = range(-1, c.getNumJoints(scene.finger_id))
    colliding = [i for i in links if c.getCollisionShapeData(scene.finger_id, i)]
    assert len(colliding) == 1
    return colliding[0]


def far_push() -> ConePush:
    """A finger motion 40 cm away from the object: it never touches it."""
    return ConePush(
        side="front",
        start=np.array([0.4, -0.1, 0.05]),
        direction=np.array([0.0, 1.0, 0.0]),
        length=0.2,
        target=np.array([0.4, 0.0, 0.05]),
        perturbation=0.0,
    )


# ---------------------------------------------------------------------- registry and API
def test_every_library_object_has_one_registered_id() -> None:
    assert set(ENV_IDS) == set(OBJECT_OF)
    for env_id in ENV_IDS:
        assert env_id in gym.registry
        assert gym.spec(env_id).max_episode_steps == 150
        env = gym.make(env_id)
        assert env.unwrapped.obj is objects.get(OBJECT_OF[env_id])
        env.close()


@pytest.mark.parametrize("reality", ["ideal", "realistic"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id: str, reality: str) -> None:
    env = gym.make(env_id, reality=reality)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    ours = [w for w in caught if "gymnasium" in str(w.filename) or "push_envs" in str(w.filename)]
    assert not ours, [str(w.message) for w in ours]
    env.close()


@pytest.mark.filterwarnings("ignore:We recommend:UserWarning")
@pytest.mark.filterwarnings("ignore:Your action space has dtype float64:UserWarning")
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_stable_baselines3_check_env(env_id: str) -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id)
    sb3_check_env(env.unwrapped, warn=True)
    env.close()


def test_render_mode_passes_check_env() -> None:
    env = gym.make("push_envs/PushBox-v0", render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()


def test_spaces_and_step_types() -> None:
    env = gym.make("push_envs/PushLFlap-v0")
    assert env.action_space.shape == (3,)
    np.testing.assert_array_equal(env.action_space.high, 0.01)
    np.testing.assert_array_equal(env.action_space.low, -0.01)
    assert env.observation_space.shape == (14,)
    obs, info = env.reset(seed=0)
    keys = set(info)
    assert {"object_pose_true", "contact"} <= keys
    assert obs.shape == (14,) and obs.dtype == np.float64
    np.testing.assert_array_equal(obs[7:], info["object_pose_true"])  # ideal: exact
    obs, reward, terminated, truncated, info = env.step(np.zeros(3))
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert set(info) == keys  # the same keys at reset and at every step
    env.close()


# ---------------------------------------------------------------------- determinism
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_gives_bitwise_identical_episodes(env_id: str) -> None:
    env = gym.make(env_id, reality="realistic", push_side="any")
    first = run_episode(env, 11)
    run_episode(env, 3)  # other episodes in between: other seeds and an unseeded reset
    run_episode(env, None)
    again = run_episode(env, 11)
    env.close()
    fresh_env = gym.make(env_id, reality="realistic", push_side="any")
    fresh = run_episode(fresh_env, 11)
    other = run_episode(fresh_env, 12)
    fresh_env.close()
    for rollout in (again, fresh):
        for a, b in zip(first, rollout, strict=True):
            assert np.array_equal(a, b)
    assert first.observations.shape == (151, 14)
    assert not np.array_equal(first.observations, other.observations)


def test_rejected_action_changes_nothing() -> None:
    env = gym.make("push_envs/PushBox-v0", reality="realistic")
    clean = run_episode(env, 5)
    obs, _ = env.reset(seed=5)
    with pytest.raises(ValueError):
        env.step(np.array([0.02, 0.0, 0.0]))
    push = env.unwrapped.push
    observations = [obs]
    for a in push.actions:
        obs, *_ = env.step(a)
        observations.append(obs)
    env.close()
    assert np.array_equal(np.array(observations), clean.observations)


# ---------------------------------------------------------------------- reality profiles
def test_realistic_tracking_noise_statistics() -> None:
    """2 mm per axis and 1 degree per rotation axis, independent per frame (~3000 frames)."""
    env = gym.make("push_envs/PushBox-v0", reality="realistic")
    pos_err, rot_err, still = [], [], []
    for seed in range(20):
        obs, info = env.reset(seed=seed, options={"push": far_push()})
        frames = [(obs, info)]
        for a in env.unwrapped.push.actions:
            obs, _, _, _, info = env.step(a)
            frames.append((obs, info))
        true = np.array([f[1]["object_pose_true"] for f in frames])
        observed = np.array([f[0][7:] for f in frames])
        assert not any(f[1]["contact"] for f in frames)
        still.append(np.abs(true[:, :3] - true[0, :3]).max())
        pos_err.append(observed[:, :3] - true[:, :3])
        rel = Rotation.from_quat(observed[:, 3:]) * Rotation.from_quat(true[:, 3:]).inv()
        rot_err.append(rel.as_rotvec())
    env.close()
    assert max(still) < 1e-3  # the object is not pushed
    pos, rot = np.concatenate(pos_err), np.degrees(np.concatenate(rot_err))
    n = len(pos)
    assert n >= 3000
    np.testing.assert_allclose(pos.std(axis=0), 0.002, rtol=0.1)
    np.testing.assert_allclose(rot.std(axis=0), 1.0, rtol=0.1)
    assert np.all(np.abs(pos.mean(axis=0)) < 4 * 0.002 / math.sqrt(n))
    assert np.all(np.abs(rot.mean(axis=0)) < 4 * 1.0 / math.sqrt(n))
    # independent per frame: no correlation between consecutive frames of an episode
    for errors in (pos_err, rot_err):
        e = np.array(errors)  # (episodes, frames, 3)
        lag1 = (e[:, 1:] * e[:, :-1]).sum(axis=(0, 1)) / (e * e).sum(axis=(0, 1))
        assert np.all(np.abs(lag1) < 4 / math.sqrt(n))
    # independent across axes
    corr = np.corrcoef(pos.T)[np.triu_indices(3, 1)]
    assert np.all(np.abs(corr) < 4 / math.sqrt(n))


def test_ideal_observations_are_exact() -> None:
    rollout = cached_rollout("push_envs/PushCylinder-v0", 0)
    np.testing.assert_array_equal(rollout.observations[:, 7:], rollout.true_poses)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_realistic_centre_of_mass_offset(env_id: str) -> None:
    obj = objects.get(OBJECT_OF[env_id])
    for reality, fractions in (("realistic", (0.2, 0.1, 0.0)), ("ideal", (0.0, 0.0, 0.0))):
        env = gym.make(env_id, reality=reality)
        env.reset(seed=0)
        scene = env.unwrapped.scene
        info = scene.client.getDynamicsInfo(scene.object_id, -1)
        local_inertial_position = np.array(info[3])
        offset = np.array(fractions) * obj.half_extents
        # from the nominal centre of mass (the polyflap's lies off the centre of its volume)
        np.testing.assert_allclose(local_inertial_position, obj.centre_of_mass + offset, atol=1e-9)
        # the inertia about the true centre of mass: parallel-axis theorem
        shifted = obj.inertia + obj.mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))
        np.testing.assert_allclose(
            np.sort(info[2]), np.sort(np.linalg.eigvalsh(shifted)), rtol=1e-6
        )
        assert info[0] == pytest.approx(obj.mass)
        env.close()


@pytest.mark.parametrize("reality", ["ideal", "realistic"])
def test_reported_pose_is_the_object_frame_not_the_inertial_frame(reality: str) -> None:
    """A settled box rests centred at its 60 mm half-height whatever its true COM."""
    env = gym.make("push_envs/PushBox-v0", reality=reality)
    _, info = env.reset(seed=0, options={"push": far_push()})
    np.testing.assert_allclose(info["object_pose_true"][:3], [0.0, 0.0, 0.06], atol=1e-3)
    assert Rotation.from_quat(info["object_pose_true"][3:]).magnitude() < math.radians(0.5)
    env.close()


def test_friction_draws_per_push() -> None:
    obj = objects.get("box")
    env = gym.make("push_envs/PushBox-v0", reality="realistic")
    draws = []
    for seed in range(40):
        _, info = env.reset(seed=seed, options={"push": far_push()})
        mu = info["object_table_friction"]
        draws.append(mu)
        scene = env.unwrapped.scene
        object_mu = scene.client.getDynamicsInfo(scene.object_id, -1)[1]
        finger_mu = scene.client.getDynamicsInfo(scene.finger_id, finger_link(scene))[1]
        assert object_mu == pytest.approx(mu, rel=1e-12)
        # PyBullet multiplies the two bodies' coefficients: finger-object pair = nominal
        assert finger_mu * object_mu == pytest.approx(obj.finger_friction, rel=1e-9)
        for _ in range(3):
            *_, step_info = env.step(np.zeros(3))
            assert step_info["object_table_friction"] == mu  # constant within a push
    env.close()
    d = np.array(draws) / obj.friction
    assert np.all((d >= 0.9) & (d <= 1.1))
    assert d.std() > 0.03  # a uniform +/-10% draw has std 0.058; a constant has 0
    assert d.min() < 0.93 and d.max() > 1.07
    ideal = gym.make("push_envs/PushBox-v0")
    assert {ideal.reset(seed=s)[1]["object_table_friction"] for s in range(5)} == {obj.friction}
    ideal.close()


def test_realistic_friction_is_anisotropic_and_coulomb() -> None:
    """A box launched at 0.4 m/s slides v^2 / (2 mu g); along y the friction is 0.7 mu."""
    v, g = 0.4, 9.81
    for reality, y_scale in (("ideal", 1.0), ("realistic", 0.7)):
        env = gym.make("push_envs/PushBox-v0", reality=reality)
        slide = []
        for axis in (0, 1):
            _, info = env.reset(seed=3, options={"push": far_push()})
            scene = env.unwrapped.scene
            velocity = [0.0, 0.0, 0.0]
            velocity[axis] = v
            scene.client.resetBaseVelocity(scene.object_id, velocity, [0.0, 0.0, 0.0])
            start = info["object_pose_true"][:2]
            for _ in range(30):  # 2 s: long enough to stop
                *_, last = env.step(np.zeros(3))
            slide.append(np.linalg.norm(last["object_pose_true"][:2] - start))
        env.close()
        mu = info["object_table_friction"]
        assert slide[0] == pytest.approx(v * v / (2 * mu * g), rel=0.1)
        assert slide[1] / slide[0] == pytest.approx(1 / y_scale, rel=0.1)


# ---------------------------------------------------------------------- finger and contacts
@pytest.mark.parametrize("side", ["front", "back"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_finger_tracks_the_planned_trajectory(env_id: str, side: str) -> None:
    for seed in (0, 1):
        r = cached_rollout(env_id, seed, side)
        error = np.linalg.norm(r.observations[:, :3] - r.planned, axis=1)
        assert error.max() <= 1e-3, f"seed {seed}: finger {error.max() * 1e3:.2f} mm off plan"
        assert not r.contacts[:16].any()  # out of contact at the start and while still


@pytest.mark.parametrize("side", ["front", "back"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_finger_never_passes_into_the_object(env_id: str, side: str) -> None:
    obj = objects.get(OBJECT_OF[env_id])
    touched = False
    for seed in (0, 1):
        r = cached_rollout(env_id, seed, side)
        touched |= bool(r.contacts.any())
        tip = to_object_frame(r.true_poses, r.observations[:, :3])
        penetration = TIP_RADIUS - exact_distance(obj, tip)
        worst = int(np.argmax(penetration))
        assert penetration[worst] <= 3e-3, (
            f"seed {seed}: tip {penetration[worst] * 1e3:.1f} mm inside {obj.name} at step {worst}"
        )
    assert touched  # the pushes did reach the object


@pytest.mark.parametrize("orientation", ["L", "tent"])
def test_polyflap_rests_where_it_is_put(orientation: str) -> None:
    """After reset it lies as placed (lowest vertices on the table) and stays for 10 s.

    The tent stands on two 70 mm edges; Bullet lets it creep ~0.05 mm/s (as it did the
    earlier tent polyflap on its level-cut feet), which the bound allows.
    """
    obj = objects.get("polyflap")
    env = gym.make("push_envs/PushPolyflap-v0", orientation=orientation)
    _, info = env.reset(seed=0, options={"push": far_push()})
    nominal = obj.rest_pose(orientation)
    start = info["object_pose_true"]
    world = Rotation.from_quat(start[3:]).apply(obj.vertices) + start[:3]
    assert abs(world[:, 2].min()) < 5e-4  # on the table (Bullet's collision margin apart)
    turned = Rotation.from_quat(start[3:]) * Rotation.from_quat(nominal[3:]).inv()
    assert turned.magnitude() < math.radians(0.1)
    for _ in range(150):
        *_, info = env.step(np.zeros(3))
    env.close()
    end = info["object_pose_true"]
    assert np.linalg.norm(end[:3] - start[:3]) < 1e-3
    moved = Rotation.from_quat(end[3:]) * Rotation.from_quat(start[3:]).inv()
    assert moved.magnitude() < math.radians(0.5)


def test_exact_distance_reference_on_the_box() -> None:
    """The distance twin itself, on hand cases: a face, an edge and a corner of the box."""
    obj = objects.get("box")
    pts = np.array([[0.05, 0.0, 0.0], [0.05, 0.06, 0.0], [0.05, 0.06, 0.08], [0.0, 0.0, 0.05]])
    expected = [0.02, math.hypot(0.02, 0.02), math.sqrt(3 * 0.02**2), -0.01]
    np.testing.assert_allclose(exact_distance(obj, pts), expected, atol=1e-12)


@pytest.mark.parametrize("name", ["polyflap", "lflap", "double_cylinder"])
def test_simulated_collision_shape_keeps_the_concavity(name: str) -> None:
    """A probe sphere in the object's notch touches nothing; one inside it does."""
    env_id = next(k for k, v in OBJECT_OF.items() if v == name)
    obj = objects.get(name)
    env = gym.make(env_id)
    _, info = env.reset(seed=0, options={"push": far_push()})
    scene = env.unwrapped.scene
    c = scene.client
    assert len(c.getCollisionShapeData(scene.object_id, -1)) == len(obj.parts)
    # a notch point: inside the convex hull, at least 8 mm from the object
    rng = np.random.default_rng(0)
    hull = ConvexHull(obj.vertices)
    pts = rng.uniform(obj.vertices.min(0), obj.vertices.max(0), size=(20000, 3))
    in_hull = np.all(pts @ hull.equations[:, :3].T + hull.equations[:, 3] <= 0, axis=1)
    gap = signed_distance_lower_bound(obj.parts, pts)
    notch = pts[in_hull & (gap > 0.008)][0]
    solid = obj.parts[0].vertices.mean(0)
    pose = info["object_pose_true"]
    probe_shape = c.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.002)
    for point, expect_contact in ((notch, False), (solid, True)):
        world = Rotation.from_quat(pose[3:]).apply(point) + pose[:3]
        probe = c.createMultiBody(0, probe_shape, -1, basePosition=world.tolist())
        hits = c.getClosestPoints(probe, scene.object_id, 0.0)
        c.removeBody(probe)
        assert bool(hits) == expect_contact, f"{name}: probe at {point} (object frame)"
    env.close()


# ---------------------------------------------------------------------- settings
def test_uneven_terrain_supports_the_object() -> None:
    """One push (the uneven ground is slow to simulate) that travels onto a bump or the ramp."""
    terrain = Terrain("uneven")
    obj = objects.get("cylinder")
    env = gym.make("push_envs/PushCylinder-v0", terrain="uneven")
    r = run_episode(env, 0)
    env.close()
    surface = obj.sample_points(8000, seed=0)[:4000]  # the surface half
    for pose in (r.true_poses[0], r.true_poses[-1]):
        pts = Rotation.from_quat(pose[3:]).apply(surface) + pose[:3]
        clearance = pts[:, 2] - terrain.height(pts[:, :2])
        # resting: the lowest point of the object is on the ground, not in it or above it
        assert -1.5e-3 < clearance.min() < 1.5e-3, f"{clearance.min() * 1e3:.2f} mm"
    end = r.true_poses[-1]
    assert float(terrain.height(end[:2])) > 0.003  # the push did reach raised ground
    flat = gym.make("push_envs/PushCylinder-v0")
    flat_end = run_episode(flat, 0).true_poses[-1]
    flat.close()
    assert not np.allclose(end[:3], flat_end[:3], atol=1e-3)  # the terrain changed the push


def test_orientation_option_lays_the_cylinder_on_its_side() -> None:
    env = gym.make("push_envs/PushCylinder-v0", orientation="side")
    _, info = env.reset(seed=0)
    pose = info["object_pose_true"]
    assert pose[2] == pytest.approx(0.04, abs=1e-3)  # resting on its 40 mm radius
    axis = Rotation.from_quat(pose[3:]).apply([0.0, 0.0, 1.0])
    assert abs(axis[2]) < 0.02
    env.close()


def test_custom_object_in_the_env_class() -> None:
    slab = ObjectSpec.from_parts(
        "slab", [[(x, y, z) for x in (0, 0.1) for y in (0, 0.08) for z in (0, 0.03)]], mass=0.1
    )
    env = PushEnv(obj=slab)
    assert env.obj is slab
    r = run_episode(env, 0)
    env.close()
    assert r.true_poses[0, 2] == pytest.approx(0.015, abs=1e-3)
    assert r.contacts.any()


def test_custom_object_is_pushed() -> None:
    """Through gym.make, which deep-copies its kwargs (the ``obj=`` option)."""
    slab = ObjectSpec.from_parts(
        "slab",
        [[(x, y, z) for x in (0, 0.1) for y in (0, 0.08) for z in (0, 0.03)]],
        mass=0.1,
        friction=0.5,
    )
    env = gym.make("push_envs/PushBox-v0", obj=slab)
    assert env.unwrapped.obj.name == "slab"
    np.testing.assert_array_equal(env.unwrapped.obj.vertices, slab.vertices)
    check_env(env.unwrapped)
    r = run_episode(env, 0)
    env.close()
    assert r.true_poses[0, 2] == pytest.approx(0.015, abs=1e-3)
    assert r.contacts.any()
    assert np.linalg.norm(r.true_poses[-1, :2] - r.true_poses[0, :2]) > 0.01


def test_make_vec_async() -> None:
    envs = gym.make_vec("push_envs/PushDoubleCylinder-v0", num_envs=2, vectorization_mode="async")
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert obs.shape == (2, 14) and info["object_pose_true"].shape == (2, 7)
        for _ in range(3):
            obs, reward, *_ = envs.step(np.zeros((2, 3)))
        assert obs.shape == (2, 14) and reward.shape == (2,)
    finally:
        envs.close()
    # each worker reproduces the single-process env exactly
    single = gym.make("push_envs/PushDoubleCylinder-v0")
    for i, seed in enumerate((0, 1)):
        ref, _ = single.reset(seed=seed)
        for _ in range(3):
            ref, *_ = single.step(np.zeros(3))
        assert np.array_equal(obs[i], ref)
    single.close()


# ---------------------------------------------------------------------- rendering
def test_render_and_ghosts() -> None:
    env = gym.make("push_envs/PushBox-v0", render_mode="rgb_array")
    _, info = env.reset(seed=0, options={"push": far_push()})
    base = env.unwrapped
    client = base.scene.client
    # record the camera matrices the env really uses (PyBullet's, column-major)
    used: dict = {}

    def spy(*args, **kwargs):
        used.update(kwargs)
        return pybullet.getCameraImage(*args, physicsClientId=client._client, **kwargs)

    client.getCameraImage = spy
    image = env.render()
    assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    assert image.std() > 5  # a picture, not a blank frame
    height, width = image.shape[:2]
    view = np.array(used["viewMatrix"]).reshape(4, 4, order="F")
    proj = np.array(used["projectionMatrix"]).reshape(4, 4, order="F")

    def pixels(points: np.ndarray) -> np.ndarray:
        clip = np.c_[points, np.ones(len(points))] @ (proj @ view).T
        ndc = clip[:, :2] / clip[:, 3:]
        return np.c_[(1 - ndc[:, 1]) / 2 * height, (ndc[:, 0] + 1) / 2 * width].astype(int)

    # the projection is right: the object's centre lands on the (orange, not grey) object
    row, col = pixels(info["object_pose_true"][None, :3])[0]
    red, _, blue = image[row, col].astype(int)
    assert red - blue > 40
    obj = base.obj
    ghost = info["object_pose_true"].copy()
    ghost[1] += 0.12
    base.set_ghosts(ghost[None])
    changed = np.any(env.render() != image, axis=-1)
    assert changed.sum() > 200
    row, col = pixels(ghost[None, :3])[0]
    assert changed[row - 2 : row + 3, col - 2 : col + 3].all()  # the ghost's centre
    corners = pixels(Rotation.from_quat(ghost[3:]).apply(obj.vertices) + ghost[:3])
    rows, cols = np.nonzero(changed)
    margin = 3
    assert rows.min() >= corners[:, 0].min() - margin and rows.max() <= corners[:, 0].max() + margin
    assert cols.min() >= corners[:, 1].min() - margin and cols.max() <= corners[:, 1].max() + margin
    base.set_ghosts(None)
    np.testing.assert_array_equal(env.render(), image)
    env.close()


def test_ghosts_do_not_touch_the_physics() -> None:
    env = gym.make("push_envs/PushBox-v0", render_mode="rgb_array")
    clean = run_episode(env, 2)
    obs, info = env.reset(seed=2)
    env.unwrapped.set_ghosts(np.array([info["object_pose_true"]] * 2))  # right on the object
    observations = [obs]
    for a in env.unwrapped.push.actions:
        obs, *_ = env.step(a)
        observations.append(obs)
    env.close()
    assert np.array_equal(np.array(observations), clean.observations)


def test_render_without_render_mode_returns_none() -> None:
    env = gym.make("push_envs/PushBox-v0")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert env.unwrapped.render() is None
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_close_twice(env_id: str) -> None:
    env = gym.make(env_id)
    env.close()
    env.close()  # never reset
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    env.close()
    env.close()
    env.unwrapped.close()


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "valid"),
    [
        ({"object_name": "sphere"}, list(objects.names())),
        ({"push_side": "left"}, ["front", "back", "any"]),
        ({"reality": "perfect"}, ["ideal", "realistic"]),
        ({"terrain": "bumpy"}, ["flat", "uneven"]),
        ({"orientation": "sideways"}, ["upright", "side"]),
        ({"render_mode": "human"}, ["rgb_array"]),
    ],
)
def test_bad_env_settings_name_the_valid_choices(kwargs: dict, valid: list[str]) -> None:
    # the env class itself: gym.make intercepts render_mode="human" before the env sees it
    with pytest.raises(ValueError) as info:
        PushEnv("cylinder", **kwargs) if "object_name" not in kwargs else PushEnv(**kwargs)
    message = str(info.value)
    assert str(next(iter(kwargs.values()))) in message
    for choice in valid:
        assert choice in message


def test_bad_orientation_quaternion_and_obj() -> None:
    with pytest.raises(ValueError):
        gym.make("push_envs/PushBox-v0", orientation=[0.0, 0.0, 0.0, 2.0])
    with pytest.raises(ValueError, match="ObjectSpec"):
        gym.make("push_envs/PushBox-v0", obj="box")


def test_bad_reset_options_name_the_valid_choices() -> None:
    env = gym.make("push_envs/PushBox-v0")
    with pytest.raises(ValueError, match="push") as info:
        env.reset(seed=0, options={"speed": 2.0})
    assert "speed" in str(info.value)
    with pytest.raises(ValueError, match="ConePush"):
        env.reset(seed=0, options={"push": [0.0, 0.0, 0.1]})
    env.close()


@pytest.mark.parametrize(
    "action",
    [
        [np.nan, 0.0, 0.0],
        [0.0, np.inf, 0.0],
        [0.0, 0.0, -np.inf],
        [0.02, 0.0, 0.0],
        [0.0, -0.0101, 0.0],
        [0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
        [[0.0, 0.0, 0.0]],
        0.0,
    ],
    ids=["nan", "inf", "-inf", "above", "below", "short", "long", "2d", "scalar"],
)
def test_bad_actions_raise(action) -> None:
    env = gym.make("push_envs/PushBox-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.asarray(action, dtype=np.float64))
    env.step(np.full(3, 0.01))  # the bound itself is allowed
    env.close()


def test_gym_make_rejects_bad_settings_too() -> None:
    for kwargs in ({"push_side": "left"}, {"reality": "perfect"}, {"terrain": "bumpy"}):
        with pytest.raises(ValueError, match="valid"):
            gym.make("push_envs/PushBox-v0", **kwargs)
    with pytest.raises(ValueError, match="polyflap"):
        gym.make("push_envs/PushBox-v0", object_name="sphere")
