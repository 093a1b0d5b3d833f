"""GatedDynamics: an outside planner's dynamics(state, action) gives predict_rollout's poses."""

from __future__ import annotations

import numpy as np
import pytest

import forward_models
from forward_models.planning.dynamics import STATE_DIM, GatedDynamics


@pytest.fixture(scope="module")
def models(box_pushes):
    return {
        "KDEF-Gq": forward_models.make("KDEF-Gq", bandwidth_scale=1.0).fit(box_pushes[:4]),
        "PE-G": forward_models.make("PE-G", n_members=2, max_epochs=5).fit(box_pushes[:4]),
        "Stationary": forward_models.make("Stationary").fit(box_pushes[:4]),
    }


@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
# sampling: KDEF draws each step afresh, as a stateless call can; the ensemble keeps a
# member per rollout (its own test below) and Stationary has nothing to draw
@pytest.mark.parametrize(
    ("name", "sample"),
    [("KDEF-Gq", False), ("PE-G", False), ("Stationary", False), ("KDEF-Gq", True)],
)
def test_stepping_the_dynamics_gives_the_rollout(models, box_pushes, name, sample):
    model = models[name]
    pushes = box_pushes[4:6]
    pose0 = np.stack([ep.object_poses[0] for ep in pushes])
    finger = pushes.stack("finger_poses")[:, :60]
    kwargs = {"n_samples": 1} if sample else {}
    expected = model.predict_rollout(pose0, finger, random_state=3, **kwargs)
    if sample:
        expected = expected[:, 0]
    dynamics = GatedDynamics(model, sample=sample, random_state=3)
    state = dynamics.initial_state(pose0, finger[:, 0])
    poses = [state[:, :7]]
    for t in range(finger.shape[1] - 1):
        state = dynamics(state, finger[:, t + 1, :3] - finger[:, t, :3])
        poses.append(state[:, :7])
    got = np.stack(poses, axis=1)
    got[..., 3:] /= np.linalg.norm(got[..., 3:], axis=-1, keepdims=True)
    np.testing.assert_allclose(got[:, 1:], expected[:, 1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[:, 0], expected[:, 0], rtol=0, atol=1e-9)  # the given start
    assert state[:, 14].tolist() == [1.0, 1.0]  # both fingers reached their objects


def test_the_sampled_ensemble_draws_a_member_per_call_repeatably(models, box_pushes):
    ep = box_pushes[4]
    t = int(ep.first_contact) + 1
    step = ep.finger_poses[t + 1, :3] - ep.finger_poses[t, :3]
    states = np.tile(np.r_[ep.object_poses[t], ep.finger_poses[t], 1.0], (32, 1))
    mean = GatedDynamics(models["PE-G"])(states, step)
    drawn = GatedDynamics(models["PE-G"], sample=True, random_state=5)(states, step)
    again = GatedDynamics(models["PE-G"], sample=True, random_state=5)(states, step)
    assert np.array_equal(drawn, again)
    np.testing.assert_allclose(mean[1:, :7], np.broadcast_to(mean[0, :7], (31, 7)), atol=1e-12)
    assert len(np.unique(drawn[:, 0])) == 32  # each draw its own


def test_the_object_stays_put_until_the_finger_touches_it(models, box_pushes):
    model = models["PE-G"]  # predicts some motion for any finger step it is given
    ep = box_pushes[0]
    far = ep.finger_poses[0].copy()
    far[:3] += [-0.3, 0.0, 0.0]  # 30 cm behind the object
    dynamics = GatedDynamics(model)
    state = dynamics.initial_state(ep.object_poses[0], far)
    nxt = dynamics(state, [0.01, 0.0, 0.0])
    assert nxt.shape == (STATE_DIM,)
    assert np.array_equal(nxt[:7], ep.object_poses[0]) and nxt[14] == 0.0
    assert np.allclose(nxt[7:10], far[:3] + [0.01, 0, 0])
    # the learned one-step model itself is not gated
    moved = model.predict_step(ep.object_poses[0], far, nxt[7:14])
    assert not np.array_equal(moved, ep.object_poses[0])


def test_bad_input_names_the_problem(models):
    dynamics = GatedDynamics(models["Stationary"])
    state = dynamics.initial_state(
        np.r_[0, 0, 0.05, 0, 0, 0, 1.0], np.r_[-0.1, 0, 0.03, 0, 0, 0, 1]
    )
    with pytest.raises(ValueError, match=r"state has shape \(14,\), expected \(15,\)"):
        dynamics(state[:14], [0.0, 0, 0])
    with pytest.raises(ValueError, match=r"action has shape \(2,\), expected \(3,\)"):
        dynamics(state, [0.0, 0])
    with pytest.raises(ValueError, match="must be finite"):
        dynamics(state, [np.nan, 0, 0])
    with pytest.raises(forward_models.NotFittedError):
        GatedDynamics(forward_models.make("KDEF-Gq"))

    class Simulator:  # a fitted model whose rollouts are no fed-back single steps
        name = "Engine"

        def stepper(self, *args, **kwargs):
            return None

    with pytest.raises(ValueError, match="Engine has no fed-back one-step model"):
        GatedDynamics(Simulator())
