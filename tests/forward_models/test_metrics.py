"""Hand-computed cases of the normalised error (Kopicki et al., eqs. 21-23) and plausibility.

Every expected number below is derived in the test from geometry (a shift, a rotation,
a known range), never copied from the metric's output.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import push_envs
from forward_models.metrics import (
    RANGE_MEASURES,
    ErrorResult,
    first_contact_steps,
    normalised_error,
)
from push_envs import objects
from push_envs.poses import transform_points
from push_envs.scene import FingerGeometry
from push_envs.terrain import Terrain

BOX = objects.get("box")
HX = float(BOX.half_extents[0])  # half length of the box along its x axis (m)
TIP = FingerGeometry().tip_radius
GAP = 0.5e-3  # finger sphere to face gap in contact (inside the default 1 mm)
N_POINTS = 200


def rest_trajectory(n_steps: int) -> np.ndarray:
    """``(n_steps + 1, 7)`` copies of the box's rest pose on the flat table."""
    return np.tile(BOX.rest_pose(), (n_steps + 1, 1))


def translating(n_steps: int, t0: int, per_step: float, axis: int = 0) -> np.ndarray:
    """Box at rest until ``t0``, then moving ``per_step`` metres per step along ``axis``."""
    poses = rest_trajectory(n_steps)
    s = np.clip(np.arange(n_steps + 1) - t0, 0, None)
    poses[:, axis] += per_step * s
    return poses


def sliding_and_turning(n_steps: int, t0: int) -> np.ndarray:
    """Box at rest until ``t0``, then sliding along x and yawing (a generic motion)."""
    poses = translating(n_steps, t0, 2e-3)
    s = np.clip(np.arange(n_steps + 1) - t0, 0, None)
    yaw = Rotation.from_euler("z", (0.05 * s)[:, None])
    poses[:, 3:] = (yaw * Rotation.from_quat(poses[:, 3:])).as_quat()
    return poses


def finger_behind(true: np.ndarray, t0: int | None, gap: float = GAP) -> np.ndarray:
    """Finger behind the box's -x face: ``gap`` from it from step ``t0`` on, 10 cm before.

    ``t0=None`` keeps the finger 10 cm away for the whole push (no contact).
    """
    n = len(true)
    local = np.tile([-(HX + TIP + 0.1), 0.0, 0.0], (n, 1))
    if t0 is not None:
        local[t0:, 0] = -(HX + TIP + gap)
    centres = true[:, :3] + Rotation.from_quat(true[:, 3:]).apply(local)
    return np.concatenate([centres, np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))], axis=1)


def score(true, predicted, finger, **kwargs) -> ErrorResult:
    kwargs.setdefault("n_points", N_POINTS)
    return normalised_error(true, predicted, obj=BOX, finger_poses=finger, **kwargs)


def points(seed: int = 0) -> np.ndarray:
    return BOX.sample_points(N_POINTS, seed=seed)


# ------------------------------------------------------------------ eq. 21-23 by hand
def test_identical_trajectories_score_zero():
    true = sliding_and_turning(30, 4)
    result = score(true, true.copy(), finger_behind(true, 4))
    assert result.norm == 0.0
    assert result.avg == 0.0
    assert result.norm_se == 0.0 and result.avg_se == 0.0
    assert result.n_pushes == 1 and result.n_pushes_without_contact == 0
    assert result.n_steps_counted == 30 - 4
    assert result.penetration_fraction == 0.0
    assert result.max_penetration == pytest.approx(0.0, abs=1e-12)  # resting on z = 0


def test_pure_translation_error_is_the_shift():
    n_steps, t0, v = 20, 5, 2e-3
    true = translating(n_steps, t0, v)
    predicted = true.copy()
    predicted[:, 0] += 0.005
    result = score(true, predicted, finger_behind(true, t0))
    assert result.avg == pytest.approx(0.005, abs=1e-12)
    # R_t = v s for a pure translation by v per step, s = t - t0 = 1 ... 15
    s = np.arange(1, n_steps - t0 + 1)
    assert result.norm == pytest.approx(np.mean(0.005 / (v * s)), rel=1e-12)
    assert result.n_steps_counted == len(s) and result.n_steps_left_out == 0


def test_pure_rotation_about_the_centre_of_mass():
    n_steps, t0, phi = 25, 3, 0.3
    true = sliding_and_turning(n_steps, t0)
    predicted = true.copy()
    # rotate by phi about the object's own z axis through its origin (body frame)
    predicted[:, 3:] = (Rotation.from_quat(true[:, 3:]) * Rotation.from_euler("z", phi)).as_quat()
    result = score(true, predicted, finger_behind(true, t0), seed=7)
    p = BOX.sample_points(N_POINTS, seed=7)
    r = np.hypot(p[:, 0], p[:, 1])  # distance of each point from the z axis
    expected = np.mean(2 * r * np.sin(phi / 2))
    assert result.avg == pytest.approx(expected, rel=1e-12)
    assert result.per_push_avg[0] == pytest.approx(expected, rel=1e-12)


def test_stationary_prediction_has_unit_normalised_error():
    n_steps, t0 = 30, 2
    true = sliding_and_turning(n_steps, t0)
    predicted = np.repeat(true[:1], n_steps + 1, axis=0)  # the object never moves
    result = score(true, predicted, finger_behind(true, t0))
    # E_t = |B_0 p - B_t p| = R_t at every step, so every ratio is exactly 1
    assert result.n_steps_left_out == 0
    assert result.norm == pytest.approx(1.0, abs=1e-12)
    # and E_av is the mean range, here at least the 2 mm per step slide
    s = np.arange(1, n_steps - t0 + 1)
    assert result.avg >= np.mean(2e-3 * s) - 1e-12


def test_small_ranges_are_left_out_of_the_normalised_error_only():
    n_steps, t0, v = 12, 2, 0.4e-3
    true = translating(n_steps, t0, v)  # R_t = 0.4, 0.8 (left out), 1.2, ... mm
    predicted = true.copy()
    s = np.arange(n_steps + 1) - t0
    predicted[:, 1] += np.where(s <= 2, 0.010, 0.005)  # 10 mm on the two small steps
    result = score(true, predicted, finger_behind(true, t0))
    assert result.n_steps_counted == 10
    assert result.n_steps_left_out == 2
    # E_av includes the left-out steps: (2 x 10 mm + 8 x 5 mm) / 10
    assert result.avg == pytest.approx((2 * 0.010 + 8 * 0.005) / 10, abs=1e-12)
    kept = np.arange(3, 11)
    assert result.norm == pytest.approx(np.mean(0.005 / (v * kept)), rel=1e-9)
    assert "2 of 10 steps" in str(result)


def test_push_with_every_step_left_out_is_left_out_of_norm():
    true_small = translating(6, 1, 0.1e-3)  # ranges up to 0.5 mm: all below 1 mm
    true_big = translating(6, 1, 2e-3)
    true = np.stack([true_small, true_big])
    finger = np.stack([finger_behind(true_small, 1), finger_behind(true_big, 1)])
    predicted = true.copy()
    predicted[..., 0] += 0.004
    result = score(true, predicted, finger)
    assert np.isnan(result.per_push_norm[0]) and np.isfinite(result.per_push_norm[1])
    assert result.n_pushes_left_out == 1
    assert result.norm == result.per_push_norm[1]
    assert result.avg == pytest.approx(0.004, abs=1e-12)  # both pushes count in E_av


# ------------------------------------------------------------------ first contact
def test_nothing_counts_before_first_contact():
    n_steps, t0 = 20, 8
    true = translating(n_steps, t0, 2e-3)
    finger = finger_behind(true, t0)
    clean = true.copy()
    clean[:, 0] += 0.005
    wild = clean.copy()
    wild[: t0 + 1, :3] += [1.0, -2.0, 3.0]  # metres of error up to and at contact
    wild[: t0 + 1, 3:] = Rotation.from_euler("xyz", [1.0, 2.0, 3.0]).as_quat()
    a, b = score(true, clean, finger), score(true, wild, finger)
    assert b.avg == a.avg == pytest.approx(0.005, abs=1e-12)
    assert b.norm == a.norm
    assert b.n_steps_counted == n_steps - t0


def test_first_contact_steps_threshold():
    true = translating(10, 4, 1e-3)
    near, far = finger_behind(true, 4, gap=0.5e-3), finger_behind(true, 4, gap=1.5e-3)
    assert int(first_contact_steps(BOX, true, near)) == 4
    assert int(first_contact_steps(BOX, true, far)) == -1
    assert int(first_contact_steps(BOX, true, far, contact_distance=2e-3)) == 4
    batch = first_contact_steps(BOX, np.stack([true, true]), np.stack([near, far]))
    assert batch.shape == (2,) and batch.tolist() == [4, -1]
    # a finger centre inside the object is contact too
    inside = true.copy()
    inside[:, 3:] = [0.0, 0.0, 0.0, 1.0]
    assert int(first_contact_steps(BOX, true, inside)) == 0


def test_push_without_contact_is_reported_and_all_without_raises():
    t0 = 3
    true = translating(15, t0, 2e-3)
    predicted = true.copy()
    predicted[:, 0] += 0.005
    touched, untouched = finger_behind(true, t0), finger_behind(true, None)
    other = predicted.copy()
    other[:, 0] += 0.5  # a huge error on the push that never counts
    result = score(
        np.stack([true, true]), np.stack([predicted, other]), np.stack([touched, untouched])
    )
    assert result.n_pushes == 2 and result.n_pushes_without_contact == 1
    assert np.isnan(result.per_push_avg[1]) and np.isnan(result.per_push_norm[1])
    assert result.avg == pytest.approx(0.005, abs=1e-12)
    assert "without contact" in str(result)
    # contact only at the very last step leaves nothing to count
    late = finger_behind(true, len(true) - 1)
    with pytest.raises(ValueError, match="contact"):
        score(np.stack([true, true]), np.stack([predicted, predicted]), np.stack([untouched, late]))


# ------------------------------------------------------------------ standard errors
def test_standard_error_of_two_pushes():
    t0, v = 2, 2e-3
    true = translating(10, t0, v)
    finger = finger_behind(true, t0)
    p1, p2 = true.copy(), true.copy()
    p1[:, 1] += 0.003
    p2[:, 1] += 0.007
    result = score(np.stack([true, true]), np.stack([p1, p2]), np.stack([finger, finger]))
    assert result.avg == pytest.approx(0.005, abs=1e-12)
    # std(ddof=1) of two values / sqrt(2) = |m1 - m2| / 2
    assert result.avg_se == pytest.approx(0.002, abs=1e-12)
    s = np.arange(1, 9)
    n1, n2 = np.mean(0.003 / (v * s)), np.mean(0.007 / (v * s))
    assert result.per_push_norm == pytest.approx([n1, n2], rel=1e-12)
    assert result.norm_se == pytest.approx(abs(n1 - n2) / 2, rel=1e-12)
    single = score(true, p1, finger)  # one push: no spread, reported as 0.0
    assert single.avg_se == 0.0 and single.norm_se == 0.0
    assert single.per_push_avg.shape == (1,)


# ------------------------------------------------------------------ fast path vs slow twin
@pytest.mark.parametrize("range_measure", ["peak", "current"])
def test_matches_a_brute_force_reference(range_measure):
    rng = np.random.default_rng(3)
    k, n_steps = 3, 9
    true = np.empty((k, n_steps + 1, 7))
    predicted = np.empty_like(true)
    for arr in (true, predicted):
        arr[..., :3] = rng.normal(scale=0.1, size=(k, n_steps + 1, 3))
        arr[..., 3:] = Rotation.random(k * (n_steps + 1), rng=1).as_quat().reshape(k, -1, 4)
    predicted[..., 3:] = Rotation.random(k * (n_steps + 1), rng=2).as_quat().reshape(k, -1, 4)
    finger = true.copy()  # the finger centre at the object's centre: contact at t = 0
    result = score(true, predicted, finger, min_range=0.0, seed=5, range_measure=range_measure)
    p = BOX.sample_points(N_POINTS, seed=5)
    per_avg, per_norm = [], []
    for i in range(k):
        e = [
            np.linalg.norm(
                transform_points(predicted[i, t], p) - transform_points(true[i, t], p), axis=1
            ).mean()
            for t in range(1, n_steps + 1)
        ]
        r = [
            np.linalg.norm(
                transform_points(true[i, t], p) - transform_points(true[i, 0], p), axis=1
            ).mean()
            for t in range(1, n_steps + 1)
        ]
        if range_measure == "peak":  # the farthest from the start so far
            r = [max(r[: t + 1]) for t in range(len(r))]
        per_avg.append(np.mean(e))
        per_norm.append(np.mean(np.divide(e, r)))
    assert result.per_push_avg == pytest.approx(per_avg, rel=1e-10)
    assert result.per_push_norm == pytest.approx(per_norm, rel=1e-10)
    assert result.avg == pytest.approx(np.mean(per_avg), rel=1e-10)
    assert result.norm_se == pytest.approx(np.std(per_norm, ddof=1) / np.sqrt(k), rel=1e-10)


def test_the_peak_range_equals_eq_22_while_the_object_moves_away():
    n_steps, t0 = 12, 2
    true = translating(n_steps, t0, 2e-3)
    finger = finger_behind(true, t0)
    predicted = true.copy()
    predicted[t0 + 1 :, 0] += 1e-3
    peak, current = (score(true, predicted, finger, range_measure=m) for m in RANGE_MEASURES)
    assert peak.per_push_norm.tolist() == current.per_push_norm.tolist()  # bit for bit
    assert peak.range_measure == "peak" and current.range_measure == "current"


def test_the_peak_range_keeps_a_returning_push_finite():
    """Out 30 mm and back to 2 mm of the start: a still prediction scores below 1."""
    n_steps, t0 = 12, 2
    true = translating(n_steps, t0, 5e-3)
    true[8:, 0] = true[7, 0] - 4e-3 * np.arange(1, n_steps - 6)  # back towards the start
    finger = finger_behind(true, t0)
    still = np.broadcast_to(true[:1], true.shape).copy()
    peak = score(true, still, finger)
    current = score(true, still, finger, range_measure="current")
    assert current.norm == pytest.approx(1.0)  # eq. 22: a still prediction scores 1
    assert peak.norm < 0.9
    with pytest.raises(ValueError, match="unknown range_measure 'mean'"):
        score(true, still, finger, range_measure="mean")


# ------------------------------------------------------------------ plausibility
def test_object_below_the_table_is_implausible():
    n_steps, t0 = 10, 2
    true = translating(n_steps, t0, 2e-3)
    finger = finger_behind(true, t0)
    predicted = true.copy()
    predicted[6, 2] -= 0.005  # the lowest vertices 5 mm below z = 0
    result = score(true, predicted, finger)
    assert result.table_penetration_fraction == pytest.approx(1 / 8)
    assert result.penetration_fraction == pytest.approx(1 / 8)
    assert result.finger_penetration_fraction == 0.0
    assert result.max_penetration == pytest.approx(0.005, abs=1e-9)
    shallow = true.copy()
    shallow[6, 2] -= 0.002  # under the 3 mm threshold: measured but not counted
    result = score(true, shallow, finger)
    assert result.penetration_fraction == 0.0
    assert result.max_penetration == pytest.approx(0.002, abs=1e-9)


def test_finger_inside_the_predicted_object_is_implausible():
    n_steps, t0 = 10, 2
    true = translating(n_steps, t0, 2e-3)
    finger = finger_behind(true, t0)
    predicted = true.copy()
    predicted[5, 0] -= 0.020  # box moved 20 mm onto the finger
    result = score(true, predicted, finger)
    # the centre sits 20 - (15 + 0.5) = 4.5 mm inside the -x face (the nearest face)
    assert result.finger_penetration_fraction == pytest.approx(1 / 8)
    assert result.table_penetration_fraction == 0.0
    assert result.max_penetration == pytest.approx(TIP + 0.020 - (TIP + GAP), abs=1e-9)


def test_finger_inside_a_lagging_prediction_is_counted():
    n_steps, t0 = 12, 2
    true = translating(n_steps, t0, 2e-3)
    finger = finger_behind(true, t0)  # 0.5 mm behind the -x face from t0 on
    predicted = true.copy()
    # the predicted box lags the true one (and the finger moving into it) by 5 mm at
    # three steps and by 2 mm at two more, of the 10 counted steps
    predicted[[4, 5, 6], 0] -= 0.005
    predicted[[9, 10], 0] -= 0.002
    result = score(true, predicted, finger)
    assert result.n_steps_counted == 10
    # overlaps 5 - 0.5 = 4.5 mm (inside and > 3 mm) and 2 - 0.5 = 1.5 mm (inside only)
    assert result.finger_inside_fraction == pytest.approx(5 / 10)
    assert result.finger_penetration_fraction == pytest.approx(3 / 10)
    assert result.max_finger_penetration == pytest.approx(0.005 - GAP, abs=1e-9)
    assert result.inside_tolerance == 0.5e-3
    assert "finger inside (> 0.5 mm) in 50.0% of steps" in str(result)
    # steps before first contact do not count, however deep the finger is there
    early = predicted.copy()
    early[: t0 + 1, 0] -= 0.005
    assert score(true, early, finger).finger_inside_fraction == result.finger_inside_fraction


def test_finger_inside_is_zero_on_identical_trajectories():
    true = sliding_and_turning(30, 4)
    result = score(true, true.copy(), finger_behind(true, 4))
    assert result.finger_inside_fraction == 0.0
    assert result.max_finger_penetration == 0.0  # the finger stays 0.5 mm outside


def test_finger_inside_tolerance_boundary():
    n_steps, t0 = 10, 2
    true = translating(n_steps, t0, 2e-3)
    # the finger sunk 0.4 mm into the box from step 5 on, 0.6 mm from step 8 on
    finger = finger_behind(true, t0)
    finger[5:, 0] += GAP + 0.4e-3
    finger[8:, 0] += 0.2e-3
    result = score(true, true, finger)
    assert result.max_finger_penetration == pytest.approx(0.6e-3, abs=1e-9)
    assert result.finger_inside_fraction == pytest.approx(3 / 8)  # 0.6 mm > 0.5 mm only
    assert result.finger_penetration_fraction == 0.0  # both far below 3 mm
    loose = score(true, true, finger, inside_tolerance=0.7e-3)
    assert loose.finger_inside_fraction == 0.0 and loose.inside_tolerance == 0.7e-3
    strict = score(true, true, finger, inside_tolerance=0.3e-3)
    assert strict.finger_inside_fraction == pytest.approx(6 / 8)
    touching = score(true, true, finger, inside_tolerance=0.0)  # any overlap at all
    assert touching.finger_inside_fraction == pytest.approx(6 / 8)
    with pytest.raises(ValueError, match="inside_tolerance"):
        score(true, true, finger, inside_tolerance=-1e-3)


def test_ground_penetration_follows_the_terrain():
    n_steps, t0 = 8, 1
    true = translating(n_steps, t0, 2e-3, axis=1)
    true[:, 0] = 0.3  # on the plateau after the uneven terrain's ramp
    finger = finger_behind(true, t0)
    flat = score(true, true, finger)
    assert flat.max_penetration == 0.0
    uneven = score(true, true, finger, terrain="uneven")
    vertices = transform_points(true[t0 + 1 :], BOX.vertices)
    expected = (Terrain("uneven").height(vertices[..., :2]) - vertices[..., 2]).max()
    assert expected > 0.01  # the ramp lifts the ground well above z = 0 there
    assert uneven.max_penetration == pytest.approx(expected, abs=1e-12)
    assert uneven.table_penetration_fraction == 1.0


def test_a_simulated_push_scored_against_itself_is_plausible():
    env = gym.make("push_envs/PushBox-v0")
    policy = push_envs.ConePushPolicy(env)
    obs, info = env.reset(seed=0)
    poses, fingers, contact = [info["object_pose_true"]], [info["finger_pose"]], [info["contact"]]
    for _ in range(150):
        obs, _, terminated, _, info = env.step(policy(obs))
        poses.append(info["object_pose_true"])
        fingers.append(info["finger_pose"])
        contact.append(info["contact"])
        assert not terminated
    env.close()
    true, finger = np.array(poses), np.array(fingers)
    result = normalised_error(true, true, obj=env.unwrapped.obj, finger_poses=finger)
    assert result.n_pushes_without_contact == 0
    assert result.avg == 0.0 and result.norm == 0.0
    # PyBullet resolves contacts within its ~1 mm collision margin and the finger's frame
    # is the tracked body itself, so true poses sink into neither ground nor finger by
    # more than about a millimetre: far below the 3 mm threshold
    assert result.penetration_fraction < 0.05
    assert result.max_penetration < 0.003
    # PyBullet keeps the finger sphere just outside the true box (its contact margin), so
    # the truth never has the finger inside it, even with no tolerance at all
    assert result.finger_inside_fraction == 0.0
    assert result.max_finger_penetration < result.inside_tolerance
    exact = normalised_error(
        true, true, obj=env.unwrapped.obj, finger_poses=finger, inside_tolerance=0.0
    )
    assert exact.finger_inside_fraction == 0.0
    # the geometric first contact agrees with PyBullet's contact flag within a step
    t0 = int(first_contact_steps(env.unwrapped.obj, true, finger))
    assert abs(t0 - int(np.argmax(contact))) <= 1


# ------------------------------------------------------------------ the result
def test_result_is_frozen_and_prints_a_summary():
    true = translating(10, 2, 2e-3)
    predicted = true.copy()
    predicted[:, 0] += 0.005
    result = score(true, predicted, finger_behind(true, 2))
    text = str(result)
    assert text.startswith("E_norm = ")
    assert "E_av = 5.0 +/- 0.0 mm (1 push;" in text
    assert "penetration > 3 mm in 0.0% of steps" in text
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.avg = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        result.per_push_avg[0] = 1.0


# ------------------------------------------------------------------ bad input
@pytest.fixture
def push():
    true = translating(6, 1, 2e-3)
    return true, true.copy(), finger_behind(true, 1)


def test_mismatched_shapes_name_the_argument(push):
    true, predicted, finger = push
    with pytest.raises(ValueError, match="predicted_poses"):
        score(true, predicted[:-1], finger)
    with pytest.raises(ValueError, match="finger_poses"):
        score(true, predicted, np.stack([finger, finger]))
    with pytest.raises(ValueError, match="true_poses"):
        score(true[:1], predicted[:1], finger[:1])  # T = 0
    with pytest.raises(ValueError, match="predicted_poses"):
        score(true, predicted[..., :6], finger)
    with pytest.raises(ValueError, match="true_poses"):
        score(true[None, None], predicted[None, None], finger[None, None])


def test_non_finite_and_non_unit_inputs_name_the_argument(push):
    true, predicted, finger = push
    bad = predicted.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="predicted_poses contains NaN"):
        score(true, bad, finger)
    bad = finger.copy()
    bad[2, 0] = np.inf
    with pytest.raises(ValueError, match="finger_poses contains inf"):
        score(true, predicted, bad)
    bad = true.copy()
    bad[4, 3:] = [0.0, 0.0, 0.0, 2.0]
    with pytest.raises(ValueError, match="true_poses quaternion not unit"):
        score(bad, predicted, finger)


def test_object_by_library_name(push):
    true, predicted, finger = push
    predicted = predicted.copy()
    predicted[:, 0] += 1e-3
    by_name = normalised_error(true, predicted, obj="box", finger_poses=finger, n_points=N_POINTS)
    assert by_name.norm == score(true, predicted, finger).norm


def test_wrong_object_and_parameters(push):
    true, predicted, finger = push
    with pytest.raises(ValueError, match="obj must be"):
        normalised_error(true, predicted, obj=3, finger_poses=finger)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown object 'teapot'"):
        normalised_error(true, predicted, obj="teapot", finger_poses=finger)
    with pytest.raises(ValueError, match="obj"):
        first_contact_steps(None, true, finger)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_points"):
        score(true, predicted, finger, n_points=0)
    with pytest.raises(ValueError, match="min_range"):
        score(true, predicted, finger, min_range=-1.0)
    with pytest.raises(ValueError, match="unknown terrain"):
        score(true, predicted, finger, terrain="moon")
