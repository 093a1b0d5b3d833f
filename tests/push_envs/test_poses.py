"""Tests of push_envs.poses: hand cases, invariants, a slow twin and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from push_envs import motions as M
from push_envs import poses as P

S = np.sqrt(0.5)
RZ90 = np.array([0.0, 0.0, S, S])  # +90 degrees about z, scalar last
RZM90 = np.array([0.0, 0.0, -S, S])  # -90 degrees about z


def pose(position, quat=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    return np.concatenate([np.asarray(position, float), np.asarray(quat, float)])


def random_poses(rng: np.random.Generator, shape) -> np.ndarray:
    """Random poses with unit quaternions of both signs (not canonical on purpose)."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    q = rng.normal(size=(*shape, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.concatenate([rng.uniform(-1.0, 1.0, size=(*shape, 3)), q], axis=-1)


def assert_same_pose(actual, expected, atol=1e-12) -> None:
    """Positions equal and quaternions equal up to sign."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape
    np.testing.assert_allclose(actual[..., :3], expected[..., :3], atol=atol, rtol=0)
    np.testing.assert_allclose(
        P.canonical_quaternion(actual[..., 3:]),
        P.canonical_quaternion(expected[..., 3:]),
        atol=atol,
        rtol=0,
    )


def slow_matrix(p) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(p[3:]).as_matrix()
    m[:3, 3] = p[:3]
    return m


def slow_pose(m) -> np.ndarray:
    return pose(m[:3, 3], Rotation.from_matrix(m[:3, :3]).as_quat())


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


# ----------------------------------------------------------------------------------------
# Hand-computed cases
# ----------------------------------------------------------------------------------------
def test_identity_pose_shapes():
    np.testing.assert_array_equal(P.identity_pose(), [0, 0, 0, 0, 0, 0, 1])
    assert P.identity_pose(3).shape == (3, 7)
    ident = P.identity_pose((2, 5))
    assert ident.shape == (2, 5, 7)
    assert ident.dtype == np.float64
    np.testing.assert_array_equal(ident[1, 4], [0, 0, 0, 0, 0, 0, 1])


def test_pure_translation():
    a = pose([1.0, 2.0, 3.0])
    b = pose([0.5, -1.0, 0.25])
    np.testing.assert_array_equal(P.compose(a, b), pose([1.5, 1.0, 3.25]))
    np.testing.assert_array_equal(P.inverse(a), pose([-1.0, -2.0, -3.0]))
    np.testing.assert_array_equal(P.relative(a, b), pose([-0.5, -3.0, -2.75]))
    np.testing.assert_array_equal(P.transform_points(a, [0.0, 0.0, 0.0]), [1.0, 2.0, 3.0])


def test_rotation_about_z_applied_to_point():
    rot = pose([0.0, 0.0, 0.0], RZ90)
    np.testing.assert_allclose(P.transform_points(rot, [1.0, 0.0, 0.0]), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(P.transform_points(rot, [0.0, 1.0, 0.0]), [-1, 0, 0], atol=1e-15)
    moved = pose([1.0, 0.0, 0.0], RZ90)
    np.testing.assert_allclose(
        P.transform_points(moved, [[1.0, 0.0, 0.0], [0.0, 0.0, 2.0]]),
        [[1.0, 1.0, 0.0], [1.0, 0.0, 2.0]],
        atol=1e-15,
    )


def test_compose_and_inverse_with_rotation_by_hand():
    rot = pose([0.0, 0.0, 0.0], RZ90)
    step = pose([1.0, 0.0, 0.0])
    # Apply the x step first, then turn: the step ends up along +y.
    assert_same_pose(P.compose(rot, step), pose([0.0, 1.0, 0.0], RZ90))
    # Turn first, then step along world x.
    assert_same_pose(P.compose(step, rot), pose([1.0, 0.0, 0.0], RZ90))
    # inverse of (p=(1,0,0), Rz90) is (-Rz(-90) p, Rz(-90)) = ((0, 1, 0), Rz(-90)).
    assert_same_pose(P.inverse(pose([1.0, 0.0, 0.0], RZ90)), pose([0.0, 1.0, 0.0], RZM90))


def test_body_motion_by_hand():
    # Object at (1, 0, 0) with its x axis along world +y moves one unit along world +y:
    # in its own frame that is a step along +x with no rotation.
    pose_t = pose([1.0, 0.0, 0.0], RZ90)
    pose_t1 = pose([1.0, 1.0, 0.0], RZ90)
    assert_same_pose(M.body_motion(pose_t, pose_t1), pose([1.0, 0.0, 0.0]))
    # The inertial motion is the world displacement +y.
    assert_same_pose(M.inertial_motion(pose_t, pose_t1), pose([0.0, 1.0, 0.0]))


# ----------------------------------------------------------------------------------------
# Algebraic identities on random batches
# ----------------------------------------------------------------------------------------
def test_compose_with_inverse_is_identity(rng):
    a = random_poses(rng, (50,))
    ident = P.identity_pose(50)
    assert_same_pose(P.compose(a, P.inverse(a)), ident)
    assert_same_pose(P.compose(P.inverse(a), a), ident)
    assert_same_pose(P.inverse(P.inverse(a)), a)


def test_relative_composed_back_gives_b(rng):
    a, b = random_poses(rng, (4, 10)), random_poses(rng, (4, 10))
    rel = P.relative(a, b)
    assert_same_pose(P.compose(a, rel), b)
    assert_same_pose(rel, P.compose(P.inverse(a), b))


def test_compose_is_associative(rng):
    a, b, c = (random_poses(rng, 20) for _ in range(3))
    assert_same_pose(P.compose(P.compose(a, b), c), P.compose(a, P.compose(b, c)))


def test_outputs_have_canonical_quaternions(rng):
    a, b = random_poses(rng, 100), random_poses(rng, 100)
    for out in (P.compose(a, b), P.inverse(a), P.relative(a, b)):
        assert np.all(out[..., 6] >= 0.0)
        np.testing.assert_allclose(np.linalg.norm(out[..., 3:], axis=-1), 1.0, atol=1e-15)


def test_compose_matches_slow_homogeneous_matrix_loop(rng):
    a, b = random_poses(rng, 30), random_poses(rng, 30)
    fast = P.compose(a, b)
    slow = np.stack(
        [slow_pose(slow_matrix(ai) @ slow_matrix(bi)) for ai, bi in zip(a, b, strict=True)]
    )
    assert_same_pose(fast, slow)
    inv_slow = np.stack([slow_pose(np.linalg.inv(slow_matrix(ai))) for ai in a])
    assert_same_pose(P.inverse(a), inv_slow)
    rel_slow = np.stack(
        [
            slow_pose(np.linalg.inv(slow_matrix(ai)) @ slow_matrix(bi))
            for ai, bi in zip(a, b, strict=True)
        ]
    )
    assert_same_pose(P.relative(a, b), rel_slow)


def test_transform_points_matches_slow_loop(rng):
    poses = random_poses(rng, 6)
    points = rng.normal(size=(6, 5, 3))
    fast = P.transform_points(poses, points)
    for i in range(6):
        m = slow_matrix(poses[i])
        slow = points[i] @ m[:3, :3].T + m[:3, 3]
        np.testing.assert_allclose(fast[i], slow, atol=1e-14)


def test_matrix_round_trip(rng):
    poses = random_poses(rng, (3, 4))
    m = P.to_matrix(poses)
    assert m.shape == (3, 4, 4, 4)
    np.testing.assert_allclose(m[1, 2], slow_matrix(poses[1, 2]), atol=1e-15)
    assert_same_pose(P.from_matrix(m), poses)


# ----------------------------------------------------------------------------------------
# Broadcasting
# ----------------------------------------------------------------------------------------
def test_single_pose_and_batch(rng):
    a = random_poses(rng, ())
    b = random_poses(rng, 8)
    assert P.compose(a, b).shape == (8, 7)
    assert P.relative(b, a).shape == (8, 7)
    assert P.inverse(a).shape == (7,)
    for i in range(8):
        assert_same_pose(P.compose(a, b)[i], P.compose(a, b[i]))


def test_outer_broadcasting(rng):
    a = random_poses(rng, (5, 1))
    b = random_poses(rng, (1, 4))
    out = P.compose(a, b)
    assert out.shape == (5, 4, 7)
    assert_same_pose(out[3, 2], P.compose(a[3, 0], b[0, 2]))
    rel = P.relative(a, b)
    assert rel.shape == (5, 4, 7)
    assert_same_pose(rel[1, 3], P.relative(a[1, 0], b[0, 3]))


def test_read_only_broadcast_inputs(rng):
    a = np.broadcast_to(random_poses(rng, ()), (3, 7))
    assert P.compose(a, a).shape == (3, 7)
    assert P.inverse(a).shape == (3, 7)


def test_empty_batch():
    empty = np.zeros((0, 7))
    assert P.compose(empty, P.identity_pose()).shape == (0, 7)
    assert P.inverse(empty).shape == (0, 7)
    assert P.transform_points(empty, np.zeros((2, 3))).shape == (0, 2, 3)


@pytest.mark.parametrize(
    ("pose_shape", "points_shape", "expected"),
    [
        ((), (5, 3), (5, 3)),
        ((), (3,), (3,)),
        ((4,), (5, 3), (4, 5, 3)),
        ((4,), (4, 5, 3), (4, 5, 3)),
        ((4,), (3,), (4, 3)),
        ((2, 1), (4, 1, 3, 5, 3), (4, 2, 3, 5, 3)),
        ((2, 3), (3, 5, 3), (2, 3, 5, 3)),
    ],
)
def test_transform_points_shapes(rng, pose_shape, points_shape, expected):
    out = P.transform_points(random_poses(rng, pose_shape), rng.normal(size=points_shape))
    assert out.shape == expected


# ----------------------------------------------------------------------------------------
# Eq. (1)
# ----------------------------------------------------------------------------------------
def test_body_motion_round_trip(rng):
    pose_t, pose_t1 = random_poses(rng, (3, 7)), random_poses(rng, (3, 7))
    motion = M.body_motion(pose_t, pose_t1)
    assert_same_pose(M.apply_body_motion(pose_t, motion), pose_t1)
    assert_same_pose(M.body_motion(pose_t, M.apply_body_motion(pose_t, motion)), motion)


def test_similarity_transform_round_trip(rng):
    frame, t_in = random_poses(rng, 25), random_poses(rng, 25)
    t_body = M.similarity_transform(frame, t_in)
    assert_same_pose(M.inertial_from_body(frame, t_body), t_in)
    assert_same_pose(M.similarity_transform(frame, M.inertial_from_body(frame, t_in)), t_in)


def test_similarity_transform_of_inertial_motion_is_body_motion(rng):
    pose_t, pose_t1 = random_poses(rng, 25), random_poses(rng, 25)
    t_in = M.inertial_motion(pose_t, pose_t1)
    assert_same_pose(P.compose(t_in, pose_t), pose_t1)
    assert_same_pose(M.similarity_transform(pose_t, t_in), M.body_motion(pose_t, pose_t1))


def test_similarity_transform_slow_twin(rng):
    frame, t_in = random_poses(rng, 5), random_poses(rng, 5)
    slow = np.stack(
        [
            slow_pose(np.linalg.inv(slow_matrix(f)) @ slow_matrix(t) @ slow_matrix(f))
            for f, t in zip(frame, t_in, strict=True)
        ]
    )
    assert_same_pose(M.similarity_transform(frame, t_in), slow)


def test_body_motion_invariant_to_world_transform(rng):
    """Moving the whole scene by W leaves the body-frame motion unchanged (eq. 1)."""
    pose_t, pose_t1 = random_poses(rng, 40), random_poses(rng, 40)
    world = random_poses(rng, 40)
    moved_t, moved_t1 = P.compose(world, pose_t), P.compose(world, pose_t1)
    assert_same_pose(M.body_motion(moved_t, moved_t1), M.body_motion(pose_t, pose_t1))
    # The inertial-frame motion, by contrast, is not invariant.
    assert not np.allclose(
        M.inertial_motion(moved_t, moved_t1), M.inertial_motion(pose_t, pose_t1), atol=1e-3
    )


# ----------------------------------------------------------------------------------------
# Quaternion sign and normalisation
# ----------------------------------------------------------------------------------------
def test_canonical_quaternion_rule():
    q = np.array(
        [
            [0.1, 0.2, 0.3, -0.9],  # qw < 0: flip
            [-0.6, 0.8, 0.0, 0.0],  # qw == 0, qx < 0: flip
            [0.0, -1.0, 0.0, 0.0],  # qw == qx == 0, qy < 0: flip
            [0.0, 0.0, -1.0, -0.0],  # only qz nonzero
            [0.6, -0.8, 0.0, 0.0],  # already canonical
            [0.1, 0.2, 0.3, 0.9],
        ]
    )
    expected = np.array(
        [
            [-0.1, -0.2, -0.3, 0.9],
            [0.6, -0.8, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.6, -0.8, 0.0, 0.0],
            [0.1, 0.2, 0.3, 0.9],
        ]
    )
    out = P.canonical_quaternion(q)
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(np.signbit(out), np.signbit(expected))  # no -0.0


def test_canonical_quaternion_identifies_q_and_minus_q(rng):
    poses = random_poses(rng, 200)
    flipped = poses.copy()
    flipped[:, 3:] *= -1
    a, b = P.canonical_quaternion(poses), P.canonical_quaternion(flipped)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[:, :3], poses[:, :3])
    assert np.all(a[:, 6] >= 0)
    assert P.canonical_quaternion(poses[:, 3:]).shape == (200, 4)
    np.testing.assert_array_equal(P.canonical_quaternion(poses[:, 3:]), a[:, 3:])
    # Agrees with scipy's own canonical form.
    np.testing.assert_allclose(
        a[:, 3:], Rotation.from_quat(poses[:, 3:]).as_quat(canonical=True), atol=1e-15
    )


def test_canonical_quaternion_bad_shape():
    with pytest.raises(ValueError, match=r"q has shape \(3,\)"):
        P.canonical_quaternion([0.0, 0.0, 1.0])


def test_normalise_quaternions(rng):
    poses = random_poses(rng, (2, 3))
    scaled = poses.copy()
    scaled[..., 3:] *= rng.uniform(0.1, 10.0, size=(2, 3, 1))
    out = P.normalise_quaternions(scaled)
    np.testing.assert_allclose(out, poses, atol=1e-15)
    assert out is not scaled
    with pytest.raises(ValueError, match="zero or non-finite quaternion norm at index 1"):
        P.normalise_quaternions([pose([0, 0, 0]), np.zeros(7)])


# ----------------------------------------------------------------------------------------
# Validation and bad input
# ----------------------------------------------------------------------------------------
def test_validate_poses_accepts_good_input(rng):
    poses = random_poses(rng, (3, 4))
    out = P.validate_poses(poses)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, poses)
    assert P.validate_poses([0, 0, 0, 0, 0, 0, 1]).dtype == np.float64
    assert P.validate_poses(np.zeros((0, 7))).shape == (0, 7)


def test_validate_poses_wrong_shape():
    with pytest.raises(ValueError, match=r"^object_pose0 has shape \(3,\), expected \(\.\.\., 7\)"):
        P.validate_poses(np.ones(3), "object_pose0")
    with pytest.raises(ValueError, match=r"poses has shape \(\), expected"):
        P.validate_poses(1.0)
    with pytest.raises(ValueError, match=r"finger_poses has shape \(10, 6\)"):
        P.validate_poses(np.ones((10, 6)), "finger_poses")


def test_validate_poses_not_numeric():
    with pytest.raises(ValueError, match="object_pose0 could not be converted"):
        P.validate_poses(["a"] * 7, "object_pose0")


def test_validate_poses_nan_and_inf():
    finger = np.tile(P.identity_pose(), (6, 1))
    finger[4, 2] = np.nan
    with pytest.raises(ValueError, match=r"^finger_poses contains NaN at index \(4, 2\)$"):
        P.validate_poses(finger, "finger_poses")
    finger[1, 0] = np.inf
    with pytest.raises(ValueError, match=r"contains inf at index \(1, 0\) \(2 non-finite"):
        P.validate_poses(finger, "finger_poses")
    single = P.identity_pose()
    single[5] = -np.inf
    with pytest.raises(ValueError, match=r"^object_pose0 contains -inf at index 5$"):
        P.validate_poses(single, "object_pose0")


def test_validate_poses_non_unit_quaternion():
    poses = P.identity_pose(8)
    poses[5, 3:] = [0.0, 0.0, 0.0, 1.3]
    with pytest.raises(
        ValueError, match=r"^poses quaternion not unit norm \(\|q\|=1\.3 at index 5"
    ):
        P.validate_poses(poses)
    with pytest.raises(ValueError, match=r"^object_pose0 quaternion not unit norm \(\|q\|=1\.3,"):
        P.validate_poses(poses[5], "object_pose0")
    with pytest.raises(ValueError, match=r"at index \(1, 1\)"):
        P.validate_poses(poses.reshape(2, 4, 7))
    # Inside the tolerance is fine.
    poses[5, 6] = 1.0 + 1e-9
    P.validate_poses(poses)
    with pytest.raises(ValueError, match="not unit norm"):
        P.validate_poses(poses, atol=1e-12)


@pytest.mark.parametrize(
    ("func", "args", "name"),
    [
        (P.compose, (np.zeros(6), P.identity_pose()), "a"),
        (P.compose, (P.identity_pose(), np.zeros((2, 3))), "b"),
        (P.inverse, (np.zeros(4),), "a"),
        (P.relative, (P.identity_pose(), np.zeros(8)), "b"),
        (P.transform_points, (np.zeros(3), np.zeros(3)), "pose"),
        (P.transform_points, (P.identity_pose(), np.zeros((4, 2))), "points"),
        (M.similarity_transform, (np.zeros(3), P.identity_pose()), "pose_frame"),
        (M.inertial_from_body, (P.identity_pose(), np.zeros(3)), "transform"),
        (P.to_matrix, (np.zeros(3),), "poses"),
        (P.from_matrix, (np.eye(3),), "matrices"),
    ],
)
def test_algebra_rejects_wrong_shapes_naming_argument(func, args, name):
    with pytest.raises(ValueError, match=rf"^{name} has shape"):
        func(*args)


def test_algebra_rejects_zero_quaternion():
    with pytest.raises(ValueError):
        P.compose(np.zeros(7), P.identity_pose())


def test_mean_pose_matches_scipy_rotation_mean_per_row(rng):
    centre = random_poses(rng, (3, 1))
    spread = np.concatenate(
        [
            rng.normal(scale=0.01, size=(3, 5, 3)),
            Rotation.from_rotvec(rng.normal(scale=0.4, size=(15, 3))).as_quat().reshape(3, 5, 4),
        ],
        axis=-1,
    )
    poses = P.compose(centre, spread)
    poses[:, ::2, 3:] *= -1.0  # q and -q are the same rotation: the mean must not care
    weights = rng.uniform(0.1, 1.0, (3, 5))
    fast = P.mean_pose(poses, weights)
    for i in range(3):  # the slow twin: scipy's (Markley) weighted mean, one row at a time
        expected = Rotation.from_quat(poses[i, :, 3:]).mean(weights=weights[i])
        assert (Rotation.from_quat(fast[i, 3:]) * expected.inv()).magnitude() < 1e-9
        np.testing.assert_allclose(fast[i, :3], weights[i] @ poses[i, :, :3] / weights[i].sum())
    np.testing.assert_array_equal(fast, P.canonical_quaternion(fast))
    np.testing.assert_allclose(P.mean_pose(poses[0])[:3], poses[0, :, :3].mean(axis=0))


def test_mean_pose_bad_input(rng):
    mean_pose = P.mean_pose
    poses = random_poses(rng, (2, 4))
    with pytest.raises(ValueError, match="expected"):
        mean_pose(poses[..., :6])
    with pytest.raises(ValueError, match="weights has shape"):
        mean_pose(poses, np.ones((2, 3)))
    with pytest.raises(ValueError, match="non-negative"):
        mean_pose(poses, np.zeros((2, 4)))


def test_planar_yaw_is_the_z_angle_of_the_rotation_from_rest():
    # slow twin: scipy's intrinsic z-y-x Euler angles of R @ R_rest.T
    from scipy.spatial.transform import Rotation

    from push_envs.poses import planar_yaw, wrap_angle

    rng = np.random.default_rng(4)
    quats = Rotation.random(50, random_state=rng).as_quat()
    rest = Rotation.random(random_state=rng).as_quat()
    poses = np.concatenate([rng.normal(size=(50, 3)), quats], axis=1)
    expected = (Rotation.from_quat(quats) * Rotation.from_quat(rest).inv()).as_euler("ZYX")[:, 0]
    np.testing.assert_allclose(planar_yaw(poses, rest), expected, atol=1e-12)
    np.testing.assert_allclose(
        planar_yaw(poses), Rotation.from_quat(quats).as_euler("ZYX")[:, 0], atol=1e-12
    )
    np.testing.assert_allclose(wrap_angle([3 * np.pi / 2, -3 * np.pi / 2]), [-np.pi / 2, np.pi / 2])


# ------------------------------------------------------------ properties (Hypothesis)
_UNIT = st.floats(-1.0, 1.0, allow_nan=False)
_POSITION = st.floats(-2.0, 2.0, allow_nan=False)


@st.composite
def _poses(draw) -> np.ndarray:
    """A pose with a position within 2 m and any rotation (a quaternion of norm >= 0.1)."""
    q = np.array([draw(_UNIT) for _ in range(4)])
    assume(np.linalg.norm(q) > 0.1)
    return np.array([draw(_POSITION) for _ in range(3)] + list(q / np.linalg.norm(q)))


def _same(actual: np.ndarray, expected: np.ndarray, atol: float = 1e-9) -> None:
    """Positions equal, rotations equal (``|<q1, q2>| = 1``).

    Free of the sign a canonical quaternion flips at ``w = 0``.
    """
    np.testing.assert_allclose(actual[:3], expected[:3], atol=atol, rtol=0)
    assert abs(abs(float(np.dot(actual[3:], expected[3:]))) - 1.0) < atol


@settings(max_examples=60, deadline=None)
@given(_poses(), _poses(), _poses())
def test_the_pose_algebra_is_a_group(a, b, c):
    _same(P.compose(a, P.inverse(a)), P.identity_pose())
    _same(P.compose(P.compose(a, b), c), P.compose(a, P.compose(b, c)))
    _same(P.compose(a, P.relative(a, b)), b)
    _same(P.from_matrix(P.to_matrix(a)), a)


@settings(max_examples=60, deadline=None)
@given(_poses(), _poses())
def test_a_body_motion_applied_gives_the_next_pose(a, b):
    _same(M.apply_body_motion(a, M.body_motion(a, b)), b)


# ------------------------------------------------ compiled kernels and their numpy twins
_TWINS = [
    (P.compose, P.compose_reference),
    (P.relative, P.relative_reference),
    (lambda a, _: P.inverse(a), lambda a, _: P.inverse_reference(a)),
]
_LAYOUTS = {
    "C": lambda x: x,
    "F": np.asfortranarray,
    "reversed": lambda x: x[::-1],
    "one row repeated": lambda x: np.broadcast_to(x[:1], x.shape),
    "strided rows": lambda x: np.concatenate([x, x], axis=-1)[..., 7:],
}


def axis_aligned_poses(rng: np.random.Generator, shape) -> np.ndarray:
    """Poses whose components are 0, -0.0, +-1 or +-sqrt(1/2): exact zeros and ties."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    q = rng.choice([0.0, -0.0, 1.0, -1.0, S, -S], size=(*shape, 4))
    q[..., 3] += np.all(q == 0.0, axis=-1)  # no zero quaternion
    return np.concatenate([rng.choice([0.0, -0.0, 1.0], size=(*shape, 3)), q], axis=-1)


def assert_twins(fast: np.ndarray, slow: np.ndarray) -> None:
    """The compiled result agrees with its numpy twin: shape, and values to 1e-12."""
    assert fast.shape == slow.shape
    assert fast.dtype == np.float64
    np.testing.assert_allclose(fast, slow, atol=1e-12, rtol=0)


@pytest.mark.parametrize("layout", list(_LAYOUTS))
@pytest.mark.parametrize("make", [random_poses, axis_aligned_poses])
def test_kernels_match_their_numpy_twins(rng, layout, make):
    for n in (2, 3, 64, 257):
        a, b = (_LAYOUTS[layout](make(rng, n)) for _ in range(2))
        for fast, slow in _TWINS:
            assert_twins(fast(a, b), slow(a, b))
            assert_twins(fast(a, b[0]), slow(a, b[0]))  # one pose against a batch
            assert_twins(fast(a[0], b), slow(a[0], b))


@pytest.mark.parametrize(
    ("shape_a", "shape_b"),
    [
        ((5, 1), (1, 4)),
        ((3, 1, 2), (2,)),
        ((2, 3), ()),
        ((), (2, 3)),
        ((1, 1), (2, 3)),
        ((2, 1), (1,)),
        ((4, 6), (4, 6)),
        ((1,), (1,)),
        ((), ()),
        ((1, 1), (1, 1)),
    ],
)
def test_kernels_broadcast_as_their_twins(rng, shape_a, shape_b):
    a, b = random_poses(rng, shape_a), random_poses(rng, shape_b)
    for fast, slow in _TWINS:
        assert_twins(fast(a, b), slow(a, b))


@pytest.mark.parametrize(("shape_a", "shape_b"), [((0,), ()), ((), (0,)), ((3, 0), (1,))])
def test_kernels_on_empty_batches(rng, shape_a, shape_b):
    a, b = random_poses(rng, shape_a), random_poses(rng, shape_b)
    for fast, slow in _TWINS:
        assert fast(a, b).shape == slow(a, b).shape


def test_kernels_repeat_scipy_to_the_last_bits(rng):
    # The kernels repeat the arithmetic of scipy 1.17's Rotation (normalisation, matrix,
    # einsum order) and of numpy's norm, so on the machine they were written on they agree
    # to the last bit (docs/design-notes.md, "Pose algebra:
    # compiled kernels"). Another CPU's vector units or a scipy release that sums in
    # another order may move the last bit or two: a couple of units in the last place.
    for make in (random_poses, axis_aligned_poses):
        for layout in ("C", "one row repeated"):
            a, b = (_LAYOUTS[layout](make(rng, 64)) for _ in range(2))
            for fast, slow in _TWINS:
                for other in (b, b[0]):
                    np.testing.assert_allclose(fast(a, other), slow(a, other), rtol=0, atol=1e-15)


def test_kernels_return_canonical_quaternions(rng):
    a, b = axis_aligned_poses(rng, 200), random_poses(rng, 200)
    for fast, _ in _TWINS:
        for out in (fast(a, b), fast(b, a), fast(a, a)):
            np.testing.assert_array_equal(out, P.canonical_quaternion(out))
            assert not np.signbit(out[..., 3:][out[..., 3:] == 0.0]).any()  # no -0.0
            assert np.all(out[..., 6] >= 0.0)
    # q and -q give the same bits
    flipped = b.copy()
    flipped[:, 3:] *= -1.0
    for fast, _ in _TWINS:
        assert fast(flipped, a).tobytes() == fast(b, a).tobytes()


@pytest.mark.parametrize("bad", [0.0, np.nan, np.inf])
def test_kernels_reject_what_scipy_rejects(rng, bad):
    poses = random_poses(rng, 5)
    poses[3, 3:] = [bad, 0.0, 0.0, 0.0] if bad else 0.0
    other = random_poses(rng, 5)
    for rows in (poses, poses[3]):  # the compiled batch and the one-pose twin
        for func in (P.compose, P.relative):
            with pytest.raises(ValueError, match="Found zero norm quaternions"):
                func(rows, other)
        if bad != np.inf:  # scipy keeps an infinite quaternion it only has to invert
            with pytest.raises(ValueError, match="Found zero norm quaternions"):
                P.inverse(rows)
        else:
            assert_twins(P.inverse(rows), P.inverse_reference(rows))
    # compose and relative read b's quaternion without scipy: NaN out, as the twins
    for fast, slow in _TWINS[:2]:
        np.testing.assert_array_equal(fast(other, poses), slow(other, poses))


def test_batches_run_compiled_and_the_rest_in_the_twin(rng, monkeypatch):
    calls = []
    for name in ("compose_reference", "relative_reference", "inverse_reference"):
        monkeypatch.setattr(P, name, lambda *args, _name=name: calls.append(_name))
    a, b = random_poses(rng, 64), random_poses(rng, 64)
    for func in (P.compose, P.relative):
        func(a, b), func(a, b[0]), func(a[0], b), func(a[::2], b[::2])
    P.inverse(a), P.inverse(np.broadcast_to(a[0], (3, 7)))
    assert calls == []  # batches of rows run compiled
    P.compose(a[0], b[0]), P.relative(a[:1], b[:1]), P.inverse(a[0])
    P.compose(a, np.asfortranarray(b)), P.relative(np.asfortranarray(a), b)
    # one pose (where scipy rotates with matmul) and column-major batches go to the twin
    twins = ["compose_reference", "relative_reference", "inverse_reference"]
    assert calls == [*twins, *twins[:2]]
