"""Tests of forward_models.parameterisation: round trips, conventions and eqs. 17-19."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forward_models import parameterisation as Q
from push_envs.poses import canonical_quaternion, identity_pose

ALL = [Q.EULER, Q.QUAT, Q.VMF]
IDS = [p.name for p in ALL]


def random_poses(rng: np.random.Generator, shape) -> np.ndarray:
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    q = rng.normal(size=(*shape, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.concatenate([rng.uniform(-1.0, 1.0, size=(*shape, 3)), q], axis=-1)


def euler_poses(angles, positions=None) -> np.ndarray:
    angles = np.asarray(angles, float)
    quats = Rotation.from_euler("xyz", angles.reshape(-1, 3)).as_quat()
    positions = np.zeros((len(quats), 3)) if positions is None else positions
    return np.concatenate([positions, quats], axis=-1).reshape(*angles.shape[:-1], 7)


def assert_same_pose(actual, expected, atol=1e-12) -> None:
    """Positions equal and rotations equal (quaternions compared up to sign)."""
    assert actual.shape == expected.shape
    np.testing.assert_allclose(actual[..., :3], expected[..., :3], atol=atol, rtol=0)
    np.testing.assert_allclose(
        canonical_quaternion(actual[..., 3:]),
        canonical_quaternion(expected[..., 3:]),
        atol=atol,
        rtol=0,
    )


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


# ----------------------------------------------------------------------------------------
# Registry
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("euler", Q.EULER),
        ("e", Q.EULER),
        ("quat", Q.QUAT),
        ("q", Q.QUAT),
        ("vmf", Q.VMF),
        ("v", Q.VMF),
        ("VMF", Q.VMF),
    ],
)
def test_get_parameterisation(name, expected):
    assert Q.get_parameterisation(name) is expected


def test_get_parameterisation_passes_instances_through():
    assert Q.get_parameterisation(Q.QUAT) is Q.QUAT


@pytest.mark.parametrize("bad", ["rpy", "", "quaternion", None, 3])
def test_get_parameterisation_rejects_unknown(bad):
    with pytest.raises(ValueError, match="valid names are 'euler'/'e', 'quat'/'q', 'vmf'/'v'"):
        Q.get_parameterisation(bad)


def test_dimensions_and_names():
    assert [(p.name, p.letter, p.dim, p.bandwidth_dim) for p in ALL] == [
        ("euler", "e", 6, 6),
        ("quat", "q", 7, 7),
        ("vmf", "v", 7, 4),
    ]
    assert Q.QUAT != Q.VMF
    assert set(Q.PARAMETERISATIONS) == {"euler", "quat", "vmf"}


# ----------------------------------------------------------------------------------------
# Round trips and shapes
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("param", ALL, ids=IDS)
@pytest.mark.parametrize("shape", [(), (1,), (50,), (3, 4, 5)])
def test_round_trip(rng, param, shape):
    poses = random_poses(rng, shape)
    encoded = param.encode(poses)
    assert encoded.shape == (*shape, param.dim)
    decoded = param.decode(encoded)
    assert decoded.shape == (*shape, 7)
    assert_same_pose(decoded, poses, atol=1e-12)
    # decode returns canonical unit quaternions
    np.testing.assert_allclose(np.linalg.norm(decoded[..., 3:], axis=-1), 1.0, atol=1e-15)
    assert np.all(decoded[..., 6] >= 0.0)
    # and encode(decode(x)) is x again
    np.testing.assert_allclose(param.encode(decoded), encoded, atol=1e-12, rtol=0)


@pytest.mark.parametrize("param", ALL, ids=IDS)
def test_positions_pass_through_unchanged(rng, param):
    poses = random_poses(rng, 20)
    np.testing.assert_array_equal(param.encode(poses)[:, :3], poses[:, :3])


@pytest.mark.parametrize("param", ALL, ids=IDS)
def test_empty_batch(param):
    assert param.encode(np.zeros((0, 7))).shape == (0, param.dim)
    assert param.decode(np.zeros((0, param.dim))).shape == (0, 7)


@pytest.mark.parametrize("param", ALL, ids=IDS)
def test_bad_shapes(param):
    with pytest.raises(ValueError, match=r"poses has shape \(6,\)"):
        param.encode(np.zeros(6))
    with pytest.raises(
        ValueError, match=rf"params has shape \(5,\), expected \(\.\.\., {param.dim}\)"
    ):
        param.decode(np.zeros(5))


# ----------------------------------------------------------------------------------------
# Euler convention
# ----------------------------------------------------------------------------------------
def test_euler_hand_cases():
    s = np.sqrt(0.5)
    yaw90 = np.array([1.0, 2.0, 3.0, 0.0, 0.0, s, s])
    np.testing.assert_allclose(Q.EULER.encode(yaw90), [1, 2, 3, 0, 0, np.pi / 2], atol=1e-15)
    roll90 = np.array([0.0, 0.0, 0.0, s, 0.0, 0.0, s])
    np.testing.assert_allclose(Q.EULER.encode(roll90), [0, 0, 0, np.pi / 2, 0, 0], atol=1e-15)
    # extrinsic: roll about world x first, then pitch about world y, then yaw about world z
    angles = np.array([0.3, -0.4, 1.2])
    expected = Rotation.from_euler("z", 1.2) * Rotation.from_euler("y", -0.4)
    expected = expected * Rotation.from_euler("x", 0.3)
    decoded = Q.EULER.decode(np.concatenate([np.zeros(3), angles]))
    np.testing.assert_allclose(
        Rotation.from_quat(decoded[3:]).as_matrix(), expected.as_matrix(), atol=1e-15
    )
    np.testing.assert_allclose(Q.EULER.encode(decoded)[3:], angles, atol=1e-15)


def test_euler_half_turns_map_to_plus_pi():
    half_turn_x = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    half_turn_z = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(Q.EULER.encode(half_turn_x)[3:], [np.pi, 0, 0], atol=1e-15)
    np.testing.assert_allclose(Q.EULER.encode(half_turn_z)[3:], [0, 0, np.pi], atol=1e-15)
    assert Q.EULER.encode(-half_turn_x)[3] == np.pi


def test_euler_angle_ranges(rng):
    angles = Q.EULER.encode(random_poses(rng, 2000))[:, 3:]
    assert np.all(angles[:, [0, 2]] > -np.pi) and np.all(angles[:, [0, 2]] <= np.pi)
    assert np.all(np.abs(angles[:, 1]) <= np.pi / 2)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("offset", [1e-15, 1e-12, 1e-9, 5e-8, 1e-7, 2e-7, 1e-6, 1e-4])
def test_euler_round_trip_near_gimbal_lock(rng, sign, offset):
    angles = rng.uniform(-np.pi, np.pi, size=(200, 3))
    angles[:, 1] = sign * (np.pi / 2 - offset)
    poses = euler_poses(angles, rng.normal(size=(200, 3)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no gimbal-lock warning leaks out
        encoded = Q.EULER.encode(poses)
    assert_same_pose(Q.EULER.decode(encoded), poses, atol=1e-12)
    np.testing.assert_allclose(encoded[:, 4], angles[:, 1], atol=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_euler_exact_gimbal_lock(rng, sign):
    angles = rng.uniform(-np.pi, np.pi, size=(50, 3))
    angles[:, 1] = sign * np.pi / 2
    poses = euler_poses(angles)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        encoded = Q.EULER.encode(poses)
    np.testing.assert_allclose(encoded[:, 4], sign * np.pi / 2, atol=1e-12)
    np.testing.assert_array_equal(encoded[:, 5], 0.0)  # yaw set to zero, roll carries it
    assert_same_pose(Q.EULER.decode(encoded), poses, atol=1e-12)
    # roll carries roll - yaw (pitch +90) or roll + yaw (pitch -90)
    expected_roll = angles[:, 0] - sign * angles[:, 2]
    diff = np.angle(np.exp(1j * (encoded[:, 3] - expected_roll)))
    np.testing.assert_allclose(diff, 0.0, atol=1e-12)


# ----------------------------------------------------------------------------------------
# Quaternion sign
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("param", [Q.QUAT, Q.VMF], ids=["quat", "vmf"])
def test_quat_encoding_is_sign_invariant(rng, param):
    poses = random_poses(rng, 100)
    flipped = poses.copy()
    flipped[:, 3:] *= -1.0
    np.testing.assert_array_equal(param.encode(poses), param.encode(flipped))
    assert np.all(param.encode(poses)[:, 6] >= 0.0)


def test_quat_encoding_tie_on_zero_qw():
    poses = np.array([[0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, -0.6, 0.8, 0.0]])
    np.testing.assert_array_equal(
        Q.QUAT.encode(poses), [[0, 0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0.6, -0.8, 0]]
    )


def test_vmf_encoding_equals_quat_encoding(rng):
    poses = random_poses(rng, (4, 6))
    np.testing.assert_array_equal(Q.VMF.encode(poses), Q.QUAT.encode(poses))
    np.testing.assert_array_equal(Q.VMF.decode(poses), Q.QUAT.decode(poses))


def test_quat_decode_renormalises():
    params = np.array([1.0, 2.0, 3.0, 0.0, 0.0, -2.0, -2.0])
    s = np.sqrt(0.5)
    np.testing.assert_allclose(Q.QUAT.decode(params), [1, 2, 3, 0, 0, s, s], atol=1e-15)
    with pytest.raises(ValueError, match="zero or non-finite quaternion norm"):
        Q.QUAT.decode(np.zeros(7))


# ----------------------------------------------------------------------------------------
# Distances, eqs. 17-19
# ----------------------------------------------------------------------------------------
def test_gaussian_distance_by_hand():
    x = np.array([1.0, 2.0, -1.0])
    xhat = np.array([0.0, 0.0, 1.0])
    h = np.array([1.0, 4.0, 0.5])
    # (1)^2/1 + (2)^2/4 + (-2)^2/0.5 = 1 + 1 + 8
    assert Q.gaussian_distance(x, xhat, h) == pytest.approx(10.0, abs=1e-15)
    assert Q.gaussian_distance(x, x, h) == 0.0


def test_vmf_distance_by_hand():
    theta = np.pi / 2  # 90 degrees about z
    q = np.array([0.0, 0.0, 0.0, 1.0])
    qhat = np.array([0.0, 0.0, np.sin(theta / 2), np.cos(theta / 2)])
    expected = 2.0 * 3.0 * (1.0 - np.cos(np.pi / 4))
    assert Q.vmf_distance(q, qhat, 3.0) == pytest.approx(expected, abs=1e-15)
    assert Q.vmf_distance(q, -qhat, 3.0) == pytest.approx(expected, abs=1e-15)  # double cover
    assert Q.vmf_distance(qhat, -qhat, 3.0) == 0.0
    # 180 degrees apart: q . qhat = 0, distance 2 h
    assert Q.vmf_distance(q, [1.0, 0.0, 0.0, 0.0], 0.5) == pytest.approx(1.0, abs=1e-15)


def test_gauss_vmf_distance_by_hand():
    x = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    xhat = np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.6, 0.8])
    h = np.array([0.01, 0.04, 1.0, 5.0])
    expected = 0.1**2 / 0.01 + 0.2**2 / 0.04 + 2.0 * 5.0 * (1.0 - 0.8)
    assert Q.gauss_vmf_distance(x, xhat, h) == pytest.approx(expected, abs=1e-14)
    assert Q.VMF.distance(x, xhat, h) == pytest.approx(expected, abs=1e-14)


def test_distance_broadcasting_queries_against_kernels(rng):
    queries = Q.QUAT.encode(random_poses(rng, 5))
    kernels = Q.QUAT.encode(random_poses(rng, 8))
    h7 = rng.uniform(0.1, 2.0, size=7)
    h4 = rng.uniform(0.1, 2.0, size=4)
    d_n = Q.gaussian_distance(queries[:, None, :], kernels[None, :, :], h7)
    d_nv = Q.gauss_vmf_distance(queries[:, None, :], kernels[None, :, :], h4)
    assert d_n.shape == d_nv.shape == (5, 8)
    for i in range(5):
        for j in range(8):
            diff = queries[i] - kernels[j]
            assert d_n[i, j] == pytest.approx(np.sum(diff**2 / h7), rel=1e-13)
            dot = abs(float(np.dot(queries[i, 3:], kernels[j, 3:])))
            slow = np.sum(diff[:3] ** 2 / h4[:3]) + 2 * h4[3] * (1 - dot)
            assert d_nv[i, j] == pytest.approx(slow, rel=1e-13)
    # per-kernel bandwidths broadcast too
    h_per_kernel = rng.uniform(0.1, 2.0, size=(8, 4))
    assert Q.gauss_vmf_distance(queries[:, None], kernels[None], h_per_kernel).shape == (5, 8)
    assert Q.vmf_distance(queries[:, None, 3:], kernels[None, :, 3:], h4[3]).shape == (5, 8)


@pytest.mark.parametrize("param", ALL, ids=IDS)
def test_distance_method_dispatch(rng, param):
    x = param.encode(random_poses(rng, 6))
    xhat = param.encode(random_poses(rng, 6))
    h = rng.uniform(0.1, 2.0, size=param.bandwidth_dim)
    expected = (
        Q.gauss_vmf_distance(x, xhat, h) if param is Q.VMF else Q.gaussian_distance(x, xhat, h)
    )
    np.testing.assert_array_equal(param.distance(x, xhat, h), expected)
    np.testing.assert_array_equal(param.distance(x, x, h), 0.0)
    with pytest.raises(ValueError, match=r"h has shape \(3,\)"):
        param.distance(x, xhat, np.ones(3))


def test_quat_gaussian_distance_sees_canonical_sign(rng):
    """After encoding, q and -q are at Gaussian distance zero."""
    p = random_poses(rng, ())
    flipped = p.copy()
    flipped[3:] *= -1.0
    assert Q.QUAT.distance(Q.QUAT.encode(p), Q.QUAT.encode(flipped), np.ones(7)) == 0.0


def test_distances_reject_bad_bandwidths():
    with pytest.raises(ValueError, match="h must be positive"):
        Q.gaussian_distance(np.zeros(2), np.ones(2), [1.0, 0.0])
    with pytest.raises(ValueError, match="h must be positive"):
        Q.gaussian_distance(np.zeros(2), np.ones(2), [1.0, np.nan])
    with pytest.raises(ValueError, match="h_q must be positive"):
        Q.vmf_distance(identity_pose()[3:], identity_pose()[3:], -1.0)
    with pytest.raises(ValueError, match=r"q has shape \(3,\)"):
        Q.vmf_distance(np.zeros(3), identity_pose()[3:], 1.0)
    with pytest.raises(ValueError, match=r"h has shape \(7,\)"):
        Q.gauss_vmf_distance(identity_pose(), identity_pose(), np.ones(7))
