"""The engine corrected by data: zero residual = the engine, a known distortion recovered.

The "truth" of the distortion test is the engine itself with the box's centre of mass
shifted 2 cm along its x axis (a flaw the nominal object does not know); the hybrid's
engine is the nominal box with the truth's surface parameters, so all it has to learn is
what the shift does.
"""

from __future__ import annotations

import numpy as np
import pytest

import forward_models
from forward_models.hybrid.lockstep import EngineSteps, corrected_rollouts, teacher_forced_steps
from forward_models.hybrid.residual import KernelResidual, select_kernel_residual
from forward_models.metrics import normalised_error
from forward_models.rollout import first_contact_mask
from push_envs import objects
from push_envs.data import PushDataset, PushEpisode, collect
from push_envs.poses import normalise_quaternions
from push_envs.scene import PhysicalObject
from push_envs.simulation import shared_scene, shared_scenes, simulate_rollout

BOX = objects.get("box")
TRUE_SURFACE = {
    "restitution_grid": [BOX.restitution],
    "friction_grid": [BOX.friction],
    "finger_friction_grid": [BOX.finger_friction],
    "max_tuning_pushes": 2,
    "workers": 1,
}
NOMINAL = PhysicalObject(
    friction=BOX.friction, finger_friction=BOX.finger_friction, restitution=BOX.restitution
)
SHIFTED = PhysicalObject(
    friction=BOX.friction,
    finger_friction=BOX.finger_friction,
    restitution=BOX.restitution,
    com_offset=(0.02, 0.0, 0.0),
)


def _inputs(dataset):
    return np.stack([e.object_poses[0] for e in dataset]), dataset.stack("finger_poses")


@pytest.fixture(scope="module")
def distorted() -> PushDataset:
    """30 box pushes whose poses are the engine's with the centre of mass shifted."""
    source = collect("PushBox-v0", 30, seed=11, progress=False)
    scene = shared_scene("flat", 20)
    episodes = []
    for ep in source:
        poses = simulate_rollout(scene, BOX, ep.object_poses[0], ep.finger_poses, SHIFTED)
        poses = normalise_quaternions(poses)
        episodes.append(
            PushEpisode(
                finger_poses=ep.finger_poses,
                object_poses=poses,
                object_poses_true=poses,
                contacts=first_contact_mask(BOX, poses, ep.finger_poses),
                context=ep.context,
            )
        )
    return PushDataset(tuple(episodes))


def test_a_zero_residual_is_the_engine_bit_for_bit(box_pushes):
    model = forward_models.make("Hybrid-G", **TRUE_SURFACE, bandwidth=1.0, prior=0.1)
    model.fit(box_pushes)
    zero = model.residual_
    model.residual_ = KernelResidual(
        zero.inputs, np.zeros_like(zero.residuals), bandwidth=1.0, prior=0.1
    )
    pose0, finger = _inputs(box_pushes)
    engine = forward_models.TunedPyBullet(**TRUE_SURFACE).fit(box_pushes)
    np.testing.assert_array_equal(
        model.predict_rollout(pose0, finger), engine.predict_rollout(pose0, finger)
    )


def test_rollouts_do_not_depend_on_how_many_run_side_by_side(box_pushes):
    pose0, finger = _inputs(box_pushes)
    outs = []
    for n_scenes in (1, 4, 64):
        model = forward_models.make(
            "Hybrid-GA", **TRUE_SURFACE, bandwidth=1.0, prior=0.1, n_scenes=n_scenes
        )
        outs.append(model.fit(box_pushes).predict_rollout(pose0, finger))
    # numpy's vectorised arithmetic rounds by array length (the contact geometry differs
    # by 1e-16 between a batch and its rows): equal to far below any physical scale
    np.testing.assert_allclose(outs[0], outs[1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(outs[0], outs[2], rtol=0, atol=1e-9)
    # and one push alone is what it is in the batch
    alone = model.predict_rollout(pose0[2], finger[2])
    np.testing.assert_allclose(alone, outs[2][2], rtol=0, atol=1e-9)


def test_teacher_forcing_steps_from_the_observed_poses(box_pushes):
    observed = box_pushes.stack("object_poses")
    finger = box_pushes.stack("finger_poses")
    scenes = shared_scenes("flat", 20, 3)
    steps = teacher_forced_steps(scenes, BOX, observed, finger, NOMINAL)
    # after the first simulated step of a push, each step starts at the observed pose
    later = np.flatnonzero(np.r_[False, steps.push[1:] == steps.push[:-1]])
    simulated_next = steps.step[later - 1] + 1 == steps.step[later]
    rows = later[simulated_next]
    np.testing.assert_allclose(
        steps.before[rows], observed[steps.push[rows], steps.step[rows] - 1], atol=1e-7
    )
    # the recorded engine poses are one simulated step from there: close, not equal
    gap = np.abs(steps.engine[:, :3] - observed[steps.push, steps.step][:, :3]).max()
    assert 0 < gap < 0.01


def test_a_correction_that_changes_nothing_is_the_engine(box_pushes):
    pose0, finger = _inputs(box_pushes)
    scenes = shared_scenes("flat", 20, 2)
    calls = []

    def unchanged(steps: EngineSteps):
        calls.append(len(steps.push))
        return steps.engine

    out = corrected_rollouts(scenes, BOX, pose0, finger, NOMINAL, unchanged)
    scene = shared_scene("flat", 20)
    for i in range(len(pose0)):
        twin = simulate_rollout(scene, BOX, pose0[i], finger[i], NOMINAL)
        np.testing.assert_array_equal(out[i], twin)
    assert max(calls) == 2  # two pushes side by side


def test_a_correction_must_be_finite_poses(box_pushes):
    pose0, finger = _inputs(box_pushes)
    with pytest.raises(ValueError, match="finite poses"):
        corrected_rollouts(
            shared_scenes("flat", 20, 2), BOX, pose0, finger, NOMINAL, lambda s: s.engine * np.nan
        )


def test_the_residual_of_a_shifted_centre_of_mass_is_learned(distorted):
    train, test = distorted.subset(range(24)), distorted.subset(range(24, 30))
    pose0, finger = _inputs(test)
    engine = forward_models.TunedPyBullet(**TRUE_SURFACE).fit(train)
    hybrid = forward_models.make("Hybrid-GA", **TRUE_SURFACE).fit(train)

    def error(model):
        predicted = model.predict_rollout(pose0, finger)
        return normalised_error(
            test.stack("object_poses_true"), predicted, obj=BOX, finger_poses=finger
        ).norm

    e_engine, e_hybrid = error(engine), error(hybrid)
    assert e_engine > 0.05  # the shift matters to the engine
    assert e_hybrid < 0.7 * e_engine, (e_engine, e_hybrid)
    # held out, the chosen residual explains part of the engine's error
    assert hybrid.residual_scores_.min() < 0.8


def test_draws_differ_and_repeat_for_a_seed(box_pushes):
    model = forward_models.make("Hybrid-G", **TRUE_SURFACE, bandwidth=1.0, prior=0.1)
    model.fit(box_pushes)
    ep = box_pushes[0]
    a = model.predict_rollout(ep.object_poses[0], ep.finger_poses, n_samples=3, random_state=1)
    b = model.predict_rollout(ep.object_poses[0], ep.finger_poses, n_samples=3, random_state=1)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (3, *ep.finger_poses.shape)
    assert not np.array_equal(a[0], a[1])


def test_kernel_residual_recovers_a_function_and_fades_away_from_data():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, size=(2000, 2))
    y = np.stack([np.sin(3 * x[:, 0]), x[:, 1] ** 2], axis=1)
    held = rng.random(len(x)) < 0.2
    chosen = select_kernel_residual(
        x, y, held, bandwidths=[0.05, 0.2, 1.0], priors=[0.01, 1.0], k=32
    )
    assert chosen.scores.min() < 0.01  # 1% of the variance left on held-out rows
    model = KernelResidual(x, y, bandwidth=chosen.bandwidth, prior=chosen.prior)
    q = np.array([[0.3, -0.5]])
    np.testing.assert_allclose(model.predict(q)[0], [np.sin(0.9), 0.25], atol=0.05)
    far = model.predict(np.array([[40.0, 40.0]]))  # no kernel: the zero residual wins
    np.testing.assert_allclose(far, 0.0, atol=1e-12)


def test_kernel_residual_matches_a_plain_loop():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(300, 3)), rng.normal(size=(300, 2))
    model = KernelResidual(x, y, bandwidth=0.7, prior=0.3, k=10)
    q = rng.normal(size=(5, 3))
    z, zq = (x - model.mean) / model.scale, (q - model.mean) / model.scale
    for row, point in zip(model.predict(q), zq, strict=True):
        d2 = ((z - point) ** 2).sum(axis=1)
        near = np.argsort(d2)[:10]
        w = np.exp(-0.5 * d2[near] / 0.7**2)
        np.testing.assert_allclose(row, (w[:, None] * y[near]).sum(0) / (w.sum() + 0.3))


def test_kernel_residual_rejects_bad_input_and_bad_files():
    with pytest.raises(ValueError, match="finite"):
        KernelResidual(np.full((3, 2), np.nan), np.zeros((3, 1)), bandwidth=1.0, prior=0.1)
    with pytest.raises(ValueError, match="one row each"):
        KernelResidual(np.zeros((3, 2)), np.zeros((4, 1)), bandwidth=1.0, prior=0.1)
    model = KernelResidual(np.zeros((3, 2)), np.zeros((3, 1)), bandwidth=1.0, prior=0.1)
    arrays = model.to_arrays("r.")
    del arrays["r.mean"]
    with pytest.raises(ValueError, match="missing or malformed"):
        KernelResidual.from_arrays(arrays, "r.")


def test_hybrid_names_and_bad_settings():
    assert forward_models.make("Hybrid-G").name == "Hybrid-G"
    with pytest.raises(ValueError, match="info"):
        forward_models.make("Hybrid-G", info="GAE")
    with pytest.raises(ValueError, match="bandwidth"):
        forward_models.make("Hybrid-GA", bandwidth=-1.0)


def test_beyond_the_support_there_is_no_correction():
    x = np.array([[0.0], [1.0], [2.0]])
    y = np.ones((3, 1))
    model = KernelResidual(x, y, bandwidth=10.0, prior=0.0, k=3, support=1.5, scale=np.ones(1))
    inside, outside = model.predict(np.array([[3.4], [3.6]]))  # 1.4 and 1.6 from x = 2
    np.testing.assert_allclose(inside, 1.0)
    np.testing.assert_array_equal(outside, 0.0)
    rng = np.random.default_rng(0)
    assert (model.sample(np.full((50, 1), 3.6), rng) == 0).all()


def test_the_support_is_the_held_out_quantile_of_nearest_distances():
    x = np.arange(10.0)[:, None]
    held = np.zeros(10, dtype=bool)
    held[[3, 7]] = True
    chosen = select_kernel_residual(
        x, x.copy(), held, bandwidths=[1.0], priors=[0.1], scale=np.ones(1)
    )
    assert chosen.support == 1.0  # every held-out row is one step from a fitted one


def test_a_saved_hybrid_loads_bit_for_bit_and_a_corrupted_one_says_refit(box_pushes, tmp_path):
    model = forward_models.make("Hybrid-GA", **TRUE_SURFACE, bandwidth=1.0, prior=0.1)
    model.fit(box_pushes)
    path = tmp_path / "hybrid.npz"
    model.save(path)
    loaded = forward_models.load(path)
    pose0, finger = _inputs(box_pushes)
    np.testing.assert_array_equal(
        loaded.predict_rollout(pose0, finger), model.predict_rollout(pose0, finger)
    )
    arrays = dict(np.load(path, allow_pickle=False))
    arrays["state/residual.mean"] = arrays["state/residual.mean"][:-1]
    broken = tmp_path / "broken.npz"
    np.savez(broken, **arrays)
    with pytest.raises(ValueError, match=r"broken\.npz.*HybridPyBullet.*refit"):
        forward_models.load(broken)
