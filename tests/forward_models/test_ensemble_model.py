"""Tests of the probabilistic ensemble forward models (PE-G, PE-GA, PE-GAE).

The predictor contract is also run for every registered name in ``test_contract.py``;
here it runs with small, fast settings, and what is particular to the ensemble is tested.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import forward_models
from forward_models import KeptStillWarning, NotFittedError
from forward_models.contacts import ContactConfig
from forward_models.ensemble import model as pe_model
from forward_models.ensemble.model import (
    ProbabilisticEnsemble,
    ensemble_input_dim,
    ensemble_inputs,
)
from forward_models.features import training_transitions
from forward_models.testing import check_forward_model

FAST = {"n_members": 3, "hidden": 16, "layers": 2, "max_epochs": 3}
NAMES = ("PE-G", "PE-GA", "PE-GAE")


@pytest.fixture(scope="module")
def fitted(box_pushes):
    return forward_models.make("PE-GA", **FAST).fit(box_pushes)


def _query(dataset, n=2, after=25):
    """Start poses ``(n, 7)`` and finger trajectories ending ``after`` steps past contact."""
    eps = dataset[:n]
    end = max(e.first_contact for e in eps) + after + 1
    return np.stack([e.object_poses[0] for e in eps]), np.stack([e.finger_poses[:end] for e in eps])


@pytest.mark.parametrize("name", NAMES)
def test_each_variant_keeps_the_contract(name, box_pushes):
    model = check_forward_model(forward_models.make(name, **FAST), box_pushes)
    assert model.name == name and model.is_density
    assert model.epochs_ == 3 and model.n_transitions_ > 0 and model.fit_seconds_ > 0


@pytest.mark.parametrize(("info", "expected"), [("G", 18), ("GA", 31), ("GAE", 31 + 7 * 5)])
def test_input_dimensions(info, expected, box_pushes):
    assert ensemble_input_dim(info, 5) == expected
    config = ContactConfig(n_env_points=5, global_frame="heading")
    tr = training_transitions(box_pushes[:2], info=info, config=config)
    assert ensemble_inputs(tr.info, info).shape == (len(tr.global_y), expected)


def test_registered_names_and_hyperparameters():
    for name in NAMES:
        assert name in forward_models.available()
        model = forward_models.make(name)
        assert isinstance(model, ProbabilisticEnsemble)
        assert model.info == name[3:]
    with pytest.raises(ValueError, match="hidden"):
        forward_models.make("PE-G", hidden=0)
    with pytest.raises(ValueError, match="bootstrap"):
        forward_models.make("PE-G", bootstrap="members")


def test_unfitted_bad_inputs_and_unknown_objects_raise(fitted, box_pushes):
    pose0, finger = _query(box_pushes)
    with pytest.raises(NotFittedError, match="not fitted"):
        forward_models.make("PE-G").predict_rollout(pose0, finger)
    bad = finger.copy()
    bad[0, 3, 1] = np.nan
    with pytest.raises(ValueError, match="finger_poses"):
        fitted.predict_rollout(pose0, bad)
    with pytest.raises(ValueError, match="object_pose0"):
        fitted.predict_rollout(pose0[:, :4], finger)
    with pytest.raises(ValueError, match="finger_poses has shape"):
        fitted.predict_rollout(pose0, finger[:, :1])
    with pytest.raises(ValueError, match="unknown object 'teapot'"):
        fitted.predict_rollout(pose0, finger, obj="teapot")


def test_sampled_rollouts_differ_and_repeat_for_a_seed(fitted, box_pushes):
    pose0, finger = _query(box_pushes)
    a = fitted.predict_rollout(pose0, finger, n_samples=4, random_state=1)
    assert a.shape == (2, 4, finger.shape[1], 7)
    np.testing.assert_array_equal(
        a, fitted.predict_rollout(pose0, finger, n_samples=4, random_state=1)
    )
    assert not np.array_equal(a, fitted.predict_rollout(pose0, finger, n_samples=4, random_state=2))
    final = a[:, :, -1, :3]
    for b in range(2):  # the samples of one push differ from each other
        spread = np.linalg.norm(final[b, :, None] - final[b, None], axis=-1)
        assert spread[~np.eye(4, dtype=bool)].min() > 0
    # before first contact the object rests in every sample (quaternions renormalised)
    t0 = box_pushes[0].first_contact
    rest = np.broadcast_to(pose0[0], a[0, :, : t0 - 1].shape)
    np.testing.assert_allclose(a[0, :, : t0 - 1], rest, rtol=0, atol=1e-9)


def _member(ensemble, e):
    """Member ``e`` alone, noise-free (its log variance bounded far below its data)."""
    low = np.full_like(ensemble.min_logvar, -60.0)
    return dataclasses.replace(
        ensemble,
        weights=tuple(w[e : e + 1] for w in ensemble.weights),
        biases=tuple(b[e : e + 1] for b in ensemble.biases),
        min_logvar=low,
        max_logvar=low + 1e-3,
    )


def test_trajectory_sampling_keeps_one_member_per_rollout(fitted, box_pushes):
    """TS-infinity: with the noise removed, each sample is one member's own point rollout."""
    pose0, finger = _query(box_pushes, n=1)
    quiet = dataclasses.replace(
        fitted.ensemble_,
        min_logvar=np.full_like(fitted.ensemble_.min_logvar, -60.0),
        max_logvar=np.full_like(fitted.ensemble_.max_logvar, -60.0 + 1e-3),
    )
    noiseless = forward_models.clone(fitted)
    noiseless.__dict__.update({k: v for k, v in fitted.__dict__.items() if k.endswith("_")})
    noiseless.ensemble_ = quiet
    samples = noiseless.predict_rollout(pose0[0], finger[0], n_samples=6, random_state=0)
    per_member = []
    for e in range(fitted.n_members):
        single = forward_models.clone(fitted)
        single.__dict__.update(noiseless.__dict__)
        single.ensemble_ = _member(fitted.ensemble_, e)
        per_member.append(single.predict_rollout(pose0[0], finger[0]))
    members = np.random.default_rng(0).integers(fitted.n_members, size=6)  # as _rollout draws
    for k, e in enumerate(members):
        np.testing.assert_allclose(samples[k], per_member[e], atol=1e-9)
    assert len(set(members.tolist())) > 1


def test_a_sampling_stepper_draws_as_predict_rollout_with_one_sample(fitted, box_pushes):
    pose0, finger = _query(box_pushes, n=1)
    drawn = fitted.predict_rollout(pose0[0], finger[0], n_samples=1, random_state=3)[0]
    stepper = fitted.stepper(n=1, sample=True, random_state=3)
    poses = [pose0]
    for t in range(finger.shape[1] - 1):
        poses.append(stepper.advance(poses[-1], finger[:, t], finger[:, t + 1]))
    stepped = np.concatenate(poses)
    stepped[:, 3:] /= np.linalg.norm(stepped[:, 3:], axis=-1, keepdims=True)
    np.testing.assert_allclose(stepped, drawn, atol=1e-12)
    env = forward_models.ModelEnv(fitted, box_pushes, sample=True, max_episode_steps=10)
    env.reset(seed=0, options={"episode": 0})
    env.step(np.zeros(3))  # a sampling env steps through the same stepper


def test_a_single_sampled_step_draws_a_member_per_row(fitted, box_pushes):
    ep = box_pushes[0]
    t = ep.first_contact + 5
    b, a, a1 = (
        np.repeat(p[None], 50, axis=0)
        for p in (ep.object_poses[t], ep.finger_poses[t], ep.finger_poses[t + 1])
    )
    out = fitted._step(b, a, a1, ep.obj, np.random.default_rng(0), True)
    assert not out.still.any()
    assert len(np.unique(out.poses[:, 0])) == 50  # every row its own draw
    mean = fitted._step(b, a, a1, ep.obj, np.random.default_rng(0), False).poses
    np.testing.assert_allclose(mean, np.repeat(mean[:1], 50, axis=0), rtol=0, atol=1e-7)


def test_save_load_round_trip_is_bitwise(fitted, box_pushes, tmp_path):
    pose0, finger = _query(box_pushes)
    fitted.save(tmp_path / "pe.npz")
    loaded = forward_models.load(tmp_path / "pe.npz")
    for kw in ({}, {"n_samples": 3, "random_state": 4}):
        np.testing.assert_array_equal(
            loaded.predict_rollout(pose0, finger, **kw), fitted.predict_rollout(pose0, finger, **kw)
        )
    for w, w2 in zip(fitted.ensemble_.weights, loaded.ensemble_.weights, strict=True):
        np.testing.assert_array_equal(w, w2)
    assert loaded.epochs_ == fitted.epochs_ and loaded.n_transitions_ == fitted.n_transitions_


def _rewrite(path, change):
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    change(arrays)
    np.savez(path, **arrays)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda a: a.pop("state/ensemble.w1"), r"PE-GA: the saved network weights are unusable"),
        (
            lambda a: a.__setitem__(
                "state/ensemble.w0", np.full_like(a["state/ensemble.w0"], np.nan)
            ),
            r"weights\[0\] holds non-finite",
        ),
        (
            lambda a: a.__setitem__("state/ensemble.w0", a["state/ensemble.w0"][:2]),
            "PE-GA: the saved network weights are unusable",
        ),
    ],
)
def test_corrupted_weights_fail_clearly_on_load(change, match, fitted, tmp_path):
    path = tmp_path / "pe.npz"
    fitted.save(path)
    _rewrite(path, change)
    with pytest.raises(ValueError, match=match) as caught:
        forward_models.load(path)
    assert "refit" in str(caught.value)


def test_weights_of_another_variant_are_refused(box_pushes, tmp_path):
    model = forward_models.make("PE-G", **FAST).fit(box_pushes)
    path = tmp_path / "pe.npz"
    model.save(path)

    def relabel(arrays):
        import json

        meta = json.loads(str(arrays["__meta__"][()]))
        meta["params"]["info"] = "GA"
        arrays["__meta__"] = np.array(json.dumps(meta))

    _rewrite(path, relabel)
    with pytest.raises(ValueError, match=r"18 inputs where its hyperparameters say 31.*refit"):
        forward_models.load(path)


def test_non_finite_features_are_dropped_at_fit_and_kept_still_at_prediction(
    box_pushes, monkeypatch
):
    real = pe_model.ensemble_inputs

    def degenerate(si, info):
        x = real(si, info)
        x[::7, 0] = np.nan  # every seventh row a degenerate contact frame
        return x

    monkeypatch.setattr(pe_model, "ensemble_inputs", degenerate)
    with pytest.warns(RuntimeWarning, match="training transitions have non-finite inputs"):
        model = forward_models.make("PE-G", **FAST).fit(box_pushes)
    ep = box_pushes[0]
    t = ep.first_contact + 3
    rows = slice(t, t + 14)
    out = model._step(
        ep.object_poses[rows],
        ep.finger_poses[rows],
        ep.finger_poses[t + 1 : t + 15],
        ep.obj,
        np.random.default_rng(0),
        False,
    )
    assert out.still.tolist() == [i % 7 == 0 for i in range(14)]
    np.testing.assert_array_equal(out.poses[out.still], ep.object_poses[rows][out.still])
    with pytest.warns(KeptStillWarning, match="PE-G: .* non-finite inputs"):
        model.predict_step(
            ep.object_poses[rows], ep.finger_poses[rows], ep.finger_poses[t + 1 : t + 15]
        )


def test_point_predictions_follow_the_pushes(box_pushes):
    """A sanity check of accuracy: trained on all six pushes, it beats Stationary on them."""
    from forward_models.metrics import normalised_error

    model = forward_models.make("PE-GA", n_members=3, hidden=64, layers=2, max_epochs=30).fit(
        box_pushes
    )
    pose0 = np.stack([e.object_poses[0] for e in box_pushes])
    finger = box_pushes.stack("finger_poses")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeptStillWarning)
        predicted = model.predict_rollout(pose0, finger)
    true = box_pushes.stack("object_poses_true")
    error = normalised_error(true, predicted, obj=box_pushes.obj, finger_poses=finger)
    still = normalised_error(
        true, np.broadcast_to(pose0[:, None], true.shape), obj=box_pushes.obj, finger_poses=finger
    )
    assert error.norm < 0.6 * still.norm
