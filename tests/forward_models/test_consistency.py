"""Contact consistency: a predicted object is moved out of the finger sphere, and only then."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import forward_models
from forward_models.consistency import separate_finger
from forward_models.metrics import normalised_error
from push_envs import objects
from push_envs.geometry import closest_points
from push_envs.poses import compose, relative
from push_envs.scene import FINGER_TIP_RADIUS

BOX = objects.get("box")  # 60 (x) x 80 (y) x 120 (z) mm, origin at its centre of mass
R = FINGER_TIP_RADIUS


def _box_pose(yaw_deg=0.0, xyz=(0.0, 0.0, 0.06)):
    return np.r_[xyz, Rotation.from_euler("z", yaw_deg, degrees=True).as_quat()]


@pytest.mark.parametrize("yaw", [0.0, 33.0])
@pytest.mark.parametrize("depth", [-0.004, 0.002])  # finger centre 4 mm inside, 2 mm outside
def test_a_face_overlap_is_resolved_along_the_face_normal(yaw, depth):
    box = _box_pose(yaw)
    # the finger on the -x face (x = -0.03 in the box frame): its surface overlaps by R - gap
    local = np.array([-0.03 - depth, 0.01, 0.0])
    finger = np.r_[compose(box, np.r_[local, 0, 0, 0, 1.0])[:3], 0, 0, 0, 1.0]
    out = separate_finger(BOX, box[None], finger[None])[0]
    push = Rotation.from_euler("z", yaw, degrees=True).apply([1.0, 0.0, 0.0])
    np.testing.assert_allclose(out[:3], box[:3] + (R - depth) * push, atol=1e-12)
    np.testing.assert_array_equal(out[3:], box[3:])
    gap = closest_points(BOX.parts, relative(out, finger)[:3])[1]
    assert gap == pytest.approx(R, abs=1e-12)  # the finger now just touches


def test_rows_without_overlap_are_returned_bit_for_bit():
    boxes = np.stack([_box_pose(10.0), _box_pose(0.0, (0.2, 0.1, 0.06))])
    fingers = np.array(
        [[-0.2, 0.0, 0.05, 0, 0, 0, 1.0], [0.2 - 0.03 - R - 1e-4, 0.1, 0.05, 0, 0, 0, 1]]
    )
    np.testing.assert_array_equal(separate_finger(BOX, boxes, fingers), boxes)


def test_an_edge_overlap_leaves_no_overlap():
    box = _box_pose()
    # the finger centre inside the box near the (-x, -y) vertical edge
    finger = np.array([-0.028, -0.038, 0.06, 0, 0, 0, 1.0])
    out = separate_finger(BOX, box[None], finger[None])[0]
    gap = closest_points(BOX.parts, relative(out, finger)[:3])[1]
    assert gap >= R - 1e-12


# kept still on purpose: test pushes leave the kernels of 4 training pushes
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
def test_kdef_rollouts_keep_the_finger_out_only_with_the_projection(box_pushes):
    train, test = box_pushes[:5], box_pushes[5:]
    pose0 = np.stack([e.object_poses[0] for e in test])
    finger = test.stack("finger_poses")
    truth = test.stack("object_poses_true")
    fractions = {}
    for separate in (False, True):
        model = forward_models.make("KDEF-Gq", bandwidth_scale=0.5, separate_finger=separate)
        pred = model.fit(train).predict_rollout(pose0, finger)
        fractions[separate] = normalised_error(
            truth, pred, obj=test.obj, finger_poses=finger
        ).finger_inside_fraction
    assert fractions[True] == 0.0
    assert fractions[False] > 0.0, fractions  # the case exercises the projection
