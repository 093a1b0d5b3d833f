"""G/A/E information: dimensions (Table 1), frames by hand, invariances, extraction."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forward_models.contacts import (
    ContactConfig,
    env_points,
    factor_outputs,
    object_motion_targets,
    step_information,
)
from forward_models.features import training_transitions
from forward_models.parameterisation import EULER, QUAT
from push_envs import objects
from push_envs.motions import body_motion
from push_envs.poses import compose

IDENTITY = np.array([0, 0, 0, 0, 0, 0, 1.0])
S2 = np.sqrt(0.5)


def _pose(xyz, yaw_deg=0.0):
    return np.array([*xyz, *Rotation.from_euler("z", yaw_deg, degrees=True).as_quat()])


def test_dimensions_match_table_1():
    box = objects.get("box")
    b = box.rest_pose()[None].repeat(4, 0)
    a = _pose([-0.05, 0, 0.05])[None].repeat(4, 0)
    a1 = a.copy()
    a1[:, 0] += 0.002
    si = step_information(box, b, a, a1, info="GAE", config=ContactConfig(n_env_points=5))
    assert EULER.encode(si.global_x).reshape(4, -1).shape[1] == 18
    assert QUAT.encode(si.global_x).reshape(4, -1).shape[1] == 21
    assert EULER.encode(si.agent_x).reshape(4, -1).shape[1] == 12
    assert QUAT.encode(si.agent_x).reshape(4, -1).shape[1] == 14
    assert EULER.encode(si.env_x).shape == (4, 5, 6)
    assert QUAT.encode(si.env_x).shape == (4, 5, 7)


def test_agent_frames_by_hand():
    # box (half extents 30 x 40 x 60 mm) at the origin, finger 10 mm in front of its -x face
    box = objects.get("box")
    b = _pose([0.0, 0.0, 0.06])
    gap = 0.010
    a = _pose([-0.03 - 0.015 - gap, 0.01, 0.07])
    a1 = compose(a, _pose([0.002, 0, 0]))
    si = step_information(box, b, a, a1, info="GA")
    frame = si.agent_frame  # B^L in the object frame
    np.testing.assert_allclose(frame[:3], [-0.03, 0.01, 0.01], atol=1e-12)
    axes = Rotation.from_quat(frame[3:]).as_matrix()
    np.testing.assert_allclose(axes[:, 2], [-1, 0, 0], atol=1e-12)  # z: outward normal
    np.testing.assert_allclose(axes[:, 0], [0, 0, 1], atol=1e-12)  # x: "up" on the face
    np.testing.assert_allclose(si.finger_distance, gap, atol=1e-12)
    assert si.agent_on
    # T^{A^L,B^L}: B^L lies `gap` behind A^L along the shared z axis, no rotation
    np.testing.assert_allclose(si.agent_x[1], [0, 0, -gap, 0, 0, 0, 1], atol=1e-12)
    # T^{A^L_t, A^L_t+1}: the finger moves 2 mm along world +x = -z of the frame
    np.testing.assert_allclose(si.agent_x[0], [0, 0, -0.002, 0, 0, 0, 1], atol=1e-12)
    far = step_information(box, b, _pose([-0.2, 0, 0.07]), _pose([-0.198, 0, 0.07]), info="GA")
    assert not far.agent_on


def test_a_finger_inside_the_object_reads_as_contact_plus_motion():
    # the finger 3 mm inside the box's -x face (a predicted pose lagging the finger)
    box = objects.get("box")
    b = _pose([0.0, 0.0, 0.06])
    depth = 0.003
    a = _pose([-0.03 - 0.015 + depth, 0.01, 0.07])
    a1 = compose(a, _pose([0.002, 0, 0]))
    carried = step_information(box, b, a, a1, info="GA")
    raw = step_information(box, b, a, a1, info="GA", config=ContactConfig(carry_penetration=False))
    np.testing.assert_allclose(raw.finger_distance, -depth, atol=1e-12)
    np.testing.assert_allclose(raw.agent_x[1], [0, 0, depth, 0, 0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(raw.agent_x[0], [0, 0, -0.002, 0, 0, 0, 1], atol=1e-12)
    # carried: at the surface, and moving 2 + 3 mm into the face this step
    np.testing.assert_allclose(carried.agent_x[1], [0, 0, 0, 0, 0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(carried.agent_x[0], [0, 0, -0.005, 0, 0, 0, 1], atol=1e-12)
    # outside the object nothing changes
    out = _pose([-0.03 - 0.015 - 0.004, 0.01, 0.07])
    out1 = compose(out, _pose([0.002, 0, 0]))
    np.testing.assert_array_equal(
        step_information(box, b, out, out1, info="GA").agent_x,
        step_information(
            box, b, out, out1, info="GA", config=ContactConfig(carry_penetration=False)
        ).agent_x,
    )


def test_factor_outputs_are_motions_of_attached_frames():
    rng = np.random.default_rng(0)
    b = np.concatenate(
        [rng.normal(size=(5, 3)) * 0.1, Rotation.random(5, random_state=1).as_quat()], axis=1
    )
    b1 = compose(
        b,
        np.concatenate(
            [rng.normal(size=(5, 3)) * 0.01, Rotation.random(5, random_state=2).as_quat()], 1
        ),
    )
    frames = np.concatenate(
        [
            rng.normal(size=(5, 3, 3)) * 0.05,
            Rotation.random(15, random_state=3).as_quat().reshape(5, 3, 4),
        ],
        -1,
    )
    y = object_motion_targets(b, b1)
    direct = body_motion(compose(b[:, None], frames), compose(b1[:, None], frames))
    np.testing.assert_allclose(factor_outputs(y, frames), direct, atol=1e-12)


def test_local_information_ignores_where_and_which_way_the_scene_is():
    # turning and shifting the whole scene on the table changes T^{B,O} but neither the
    # agent nor the environment information
    box = objects.get("box")
    b = _pose([0.0, 0.0, 0.06], 10)
    a = _pose([-0.05, 0.02, 0.05])
    a1 = compose(_pose([0.002, 0.001, 0]), a)
    move = _pose([0.3, -0.2, 0.0], 37)
    world = ContactConfig(global_frame="world")
    si = step_information(box, b, a, a1, info="GAE", config=world)
    moved = step_information(
        box, compose(move, b), compose(move, a), compose(move, a1), info="GAE", config=world
    )
    np.testing.assert_allclose(moved.agent_x, si.agent_x, atol=1e-12)
    np.testing.assert_allclose(moved.env_x, si.env_x, atol=1e-12)
    np.testing.assert_allclose(moved.global_x[..., :2, :], si.global_x[..., :2, :], atol=1e-12)
    assert not np.allclose(moved.global_x[2], si.global_x[2])


@pytest.mark.parametrize("tilt_deg", [0.0, 25.0])
def test_heading_frame_input_is_invariant_to_planar_moves(tilt_deg):
    """The same push relative to the object, anywhere on the table, facing any way."""
    box = objects.get("box")
    tilt = Rotation.from_euler("zy", [10, tilt_deg], degrees=True)
    b = np.r_[0.01, -0.02, 0.06, tilt.as_quat()]
    a = _pose([-0.05, 0.02, 0.05])  # recorded fingers are world-aligned, never turned
    a1 = _pose([-0.048, 0.021, 0.05])
    si = step_information(box, b, a, a1, info="GAE")  # flat table: "auto" is the heading frame
    rng = np.random.default_rng(0)
    for _ in range(5):
        move = _pose([*rng.uniform(-0.5, 0.5, 2), 0.0], rng.uniform(-180, 180))
        a_moved, a1_moved = compose(move, a), compose(move, a1)
        a_moved[3:] = a1_moved[3:] = [0, 0, 0, 1.0]  # the moved finger is world-aligned too
        moved = step_information(box, compose(move, b), a_moved, a1_moved, info="GAE")
        np.testing.assert_allclose(moved.global_x, si.global_x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(moved.agent_x, si.agent_x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(moved.env_x, si.env_x, rtol=0, atol=1e-12)
        # the literal eq. 3 input sees the move
        lit = step_information(box, compose(move, b), a_moved, a1_moved, info="G",
                               config=ContactConfig(global_frame="world"))  # fmt: skip
        assert not np.allclose(lit.global_x, si.global_x, atol=1e-6)


def test_heading_frame_keeps_height_and_tilt_only():
    box = objects.get("box")
    tilt = Rotation.from_euler("zx", [70, 20], degrees=True)  # heading 70, then tilted
    b = np.r_[0.3, 0.4, 0.055, tilt.as_quat()]
    a, a1 = _pose([0.2, 0.4, 0.05]), _pose([0.203, 0.4, 0.05])
    x = step_information(box, b, a, a1, info="G").global_x
    h_to_b = x[2]
    np.testing.assert_allclose(h_to_b[:3], [0.0, 0.0, 0.055], atol=1e-12)
    swing = Rotation.from_quat(h_to_b[3:])
    assert abs(h_to_b[5]) < 1e-12  # q_z = 0: no twist about the vertical is left
    assert np.isclose(swing.magnitude(), np.radians(20))
    # the finger's 3 mm along +x of the world is a motion along -70 degrees in the heading axes
    np.testing.assert_allclose(
        x[0, :3], Rotation.from_euler("z", -70, degrees=True).apply([0.003, 0, 0]), atol=1e-12
    )


def test_auto_frame_is_the_literal_input_on_uneven_ground():
    box = objects.get("box")
    b, a, a1 = _pose([0.1, 0.0, 0.06], 30), _pose([0.0, 0, 0.05]), _pose([0.002, 0, 0.05])
    auto = step_information(box, b, a, a1, info="G", terrain="uneven")
    world = step_information(box, b, a, a1, info="G", terrain="uneven",
                             config=ContactConfig(global_frame="world"))  # fmt: skip
    np.testing.assert_array_equal(auto.global_x, world.global_x)
    with pytest.raises(ValueError, match="global_frame must be one of"):
        ContactConfig(global_frame="object")


def test_env_points_and_applicability():
    box = objects.get("box")
    pts = env_points(box, 8)
    np.testing.assert_allclose(np.sort(np.abs(pts), axis=0), np.tile([0.03, 0.04, 0.06], (8, 1)))
    si = step_information(
        box, box.rest_pose(), _pose([-0.2, 0, 0.05]), _pose([-0.2, 0, 0.05]), info="GAE"
    )
    low = pts[:, 2] < 0
    assert np.array_equal(si.env_on, low)  # the bottom corners touch the table, the top ones do not
    np.testing.assert_allclose(si.env_x[low, 2], 0.0, atol=1e-12)  # height above the table
    np.testing.assert_allclose(si.env_x[~low, 2], 0.12, atol=1e-12)
    # the L: no point is the corner buried where the upright meets the base
    lflap = objects.get("lflap")
    from push_envs.geometry import contains

    lpts = env_points(lflap, 8)
    assert len(np.unique(lpts, axis=0)) == 8
    assert not contains(lflap.parts, lpts + 1e-6 * np.sign(lpts)).any()
    with pytest.raises(ValueError, match="n_env_points"):
        ContactConfig(n_env_points=0)


def test_training_transitions_start_at_contact_and_are_cached(box_pushes):
    tr = training_transitions(box_pushes, info="GAE")
    for i, ep in enumerate(box_pushes):
        steps = tr.step[tr.episode == i]
        assert steps.min() == int(np.argmax(ep.contacts)) and steps.max() == ep.n_steps - 1
    assert training_transitions(box_pushes, info="GAE") is tr
    np.testing.assert_allclose(compose(tr.object_pose, tr.global_y), tr.object_next, atol=1e-9)
    assert tr.info.env_frames.shape == (len(tr.step), 8, 7)


def test_extraction_is_vectorised(box_pushes):
    # a few thousand transitions in well under a second (the paper-scale figure is in the bench)
    from push_envs.data import PushDataset

    big = PushDataset(box_pushes.episodes * 4)
    t0 = time.perf_counter()
    tr = training_transitions(big, info="GAE")
    elapsed = time.perf_counter() - t0
    assert len(tr.step) > 2000
    assert elapsed < 5.0


def test_environment_frames_stay_continuous_while_the_box_topples():
    # tipping the box over about its y axis: the E frames turn smoothly, no axis switch
    box = objects.get("box")
    finger = _pose([-0.2, 0, 0.05])
    previous = None
    for tilt in np.linspace(0, 90, 46):
        b = np.array([0, 0, 0.06, *Rotation.from_euler("y", tilt, degrees=True).as_quat()])
        env_x = step_information(box, b, finger, finger, info="GAE").env_x
        if previous is not None:
            # a 2-degree tilt step moves each T^{E,B} rotation by 2 degrees, never by 90
            step = (
                Rotation.from_quat(env_x[:, 3:]) * Rotation.from_quat(previous[:, 3:]).inv()
            ).magnitude()
            assert np.degrees(step).max() < 2.5
        previous = env_x


# ------------------------------------------------ compiled kernels and their numpy twins
def _random_steps(rng: np.random.Generator, n: int):
    """Object, finger and next finger poses ``(n, 7)`` around the box, some tilted or inside."""
    tilt = Rotation.from_rotvec(rng.normal(0.0, 0.3, (n, 3)) * (rng.random((n, 1)) < 0.5))
    yaw = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi, (n, 1)))
    b = np.concatenate([rng.normal(0, 0.05, (n, 2)), rng.uniform(0.04, 0.08, (n, 1)),
                        (yaw * tilt).as_quat()], axis=1)  # fmt: skip
    a = b.copy()
    a[:, :3] += rng.normal(0.0, 0.04, (n, 3))
    a[:, 3:] = Rotation.random(n, random_state=rng).as_quat()
    a1 = a.copy()
    a1[:, :3] += rng.normal(0.0, 0.003, (n, 3))
    return b, a, a1


def test_step_information_matches_its_numpy_twin(monkeypatch):
    # every compiled piece swapped for its numpy twin gives the same information
    from forward_models import contacts
    from push_envs import motions, poses

    rng = np.random.default_rng(7)
    box = objects.get("box")
    b, a, a1 = _random_steps(rng, 64)
    cases = [
        (b, a, a1),
        (b, a[0], a1[0]),  # one finger pose for every object pose
        (b[:1], a[:1], a1[:1]),
        tuple(x.reshape(4, 16, 7) for x in (b, a, a1)),
    ]
    fast = [step_information(box, *case, info="GAE") for case in cases]
    for module in (contacts, motions):
        for name in ("compose", "relative", "inverse"):
            monkeypatch.setattr(module, name, getattr(poses, f"{name}_reference"))
    monkeypatch.setattr(contacts, "_frames_from_axes", contacts._frames_from_axes_reference)
    monkeypatch.setattr(
        contacts, "heading_global_inputs", contacts._heading_global_inputs_reference
    )
    monkeypatch.setattr(
        contacts,
        "_rotate_z",
        lambda q, inverse=False: contacts._rotate(q, np.array([0.0, 0.0, 1.0]), inverse=inverse),
    )
    slow = [step_information(box, *case, info="GAE") for case in cases]
    for f, s in zip(fast, slow, strict=True):
        for field, x, y in zip(f._fields, f, s, strict=True):
            assert x.shape == y.shape, field
            np.testing.assert_allclose(x, y, atol=1e-12, rtol=0, err_msg=field)


def test_frames_from_axes_matches_its_numpy_twin():
    from forward_models.contacts import _frames_from_axes, _frames_from_axes_reference

    rng = np.random.default_rng(8)
    for n in (1, 2, 64):
        z = rng.normal(size=(n, 3))
        z[: n // 2] = rng.choice([0.0, -0.0, 1.0, -1.0], size=(n // 2, 3))
        z[np.all(z == 0.0, axis=1), 2] = 1.0
        hints = [rng.normal(size=(n, 3)), np.array([0.0, 0.0, 1.0]), -2.0 * z]  # the last along z
        for hint in hints:
            for fallback in (np.array([1.0, 0.0, 0.0]), z, rng.normal(size=(n, 3))):
                origin = rng.normal(size=(n, 3))
                fast = _frames_from_axes(origin, z, hint, fallback)
                slow = _frames_from_axes_reference(origin, z, hint, fallback)
                assert fast.shape == slow.shape == (n, 7)
                np.testing.assert_allclose(fast, slow, atol=1e-12, rtol=0)
    # batches of frames (..., N, 3), as for the environment points
    g, h = rng.normal(size=(4, 8, 3)), rng.normal(size=(4, 8, 3))
    up = np.broadcast_to([0.0, 0.0, 1.0], (4, 8, 3))
    args = (g, up, h, np.cross([0.0, 0.0, 1.0], h))
    np.testing.assert_allclose(_frames_from_axes(*args), _frames_from_axes_reference(*args),
                               atol=1e-12, rtol=0)  # fmt: skip
    # a zero axis is left to the twin, which fails as before
    with pytest.raises(np.linalg.LinAlgError), np.errstate(invalid="ignore"):
        _frames_from_axes(np.zeros(3), np.zeros((2, 3)), np.array([1.0, 0, 0]), np.eye(3)[1])


def test_rotations_of_the_vertical_match_scipy():
    from forward_models.contacts import _rotate, _rotate_z

    rng = np.random.default_rng(9)
    for n in (1, 2, 64):
        q = rng.normal(size=(n, 4))
        q[: n // 2] = rng.choice([0.0, -0.0, 1.0, -1.0], size=(n // 2, 4))
        q[np.all(q == 0.0, axis=1), 3] = 1.0
        for inverse in (False, True):
            fast = _rotate_z(q, inverse=inverse)
            slow = _rotate(q, np.array([0.0, 0.0, 1.0]), inverse=inverse)
            assert fast.tobytes() == slow.tobytes()  # exact: the other columns meet zeros
    with pytest.raises(ValueError, match="Found zero norm quaternions"):
        _rotate_z(np.zeros((3, 4)))


@pytest.mark.parametrize("layout", ["C", "F", "one step repeated"])
def test_heading_inputs_match_their_numpy_twin(layout):
    from forward_models.contacts import _heading_global_inputs_reference, heading_global_inputs

    rng = np.random.default_rng(10)
    b, a, a1 = _random_steps(rng, 64)
    b[:4, 3:] = [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [S2, S2, 0, 0], [0, 0, -1.0, 0]]  # swing 180
    change = {"C": lambda x: x, "F": np.asfortranarray,
              "one step repeated": lambda x: np.broadcast_to(x[:1], x.shape)}[layout]  # fmt: skip
    for steps in (
        (b, a, a1),
        (b[:1], a[:1], a1[:1]),
        tuple(x.reshape(4, 16, 7) for x in (b, a, a1)),
    ):
        args = [change(x) if x.ndim == 2 else x for x in steps]
        fast, slow = heading_global_inputs(*args), _heading_global_inputs_reference(*args)
        assert fast.shape == slow.shape == (*args[0].shape[:-1], 3, 7)
        np.testing.assert_allclose(fast, slow, atol=1e-12, rtol=0)


def test_separate_finger_matches_its_numpy_twin(monkeypatch):
    from forward_models import consistency
    from push_envs import _poses_jit

    rng = np.random.default_rng(11)
    box = objects.get("box")
    b, a, _ = _random_steps(rng, 200)
    a[:, :3] = b[:, :3] + rng.normal(0.0, 0.03, (200, 3))  # many fingers inside the box
    fast = consistency.separate_finger(box, b, a)
    assert (fast != b).any(axis=1).sum() > 20

    def twin(out, normal, overlap):
        consistency._retreat_reference(out, normal, overlap)
        return -1

    monkeypatch.setattr(_poses_jit, "retreat_rows", twin)
    np.testing.assert_allclose(fast, consistency.separate_finger(box, b, a), atol=1e-12, rtol=0)
