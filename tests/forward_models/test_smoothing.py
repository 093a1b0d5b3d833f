"""Denoising of tracked training poses (forward_models.smoothing)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import forward_models
from forward_models.features import training_transitions
from forward_models.smoothing import (
    AUTO_WINDOW,
    resolve_window,
    smooth_dataset,
    smooth_poses,
    tracking_noise,
)
from push_envs.data import collect


@pytest.fixture(scope="module")
def realistic_pushes():
    return collect("PushBox-v0", 6, seed=21, progress=False, reality="realistic")


def _trajectory(n=60):
    t = np.linspace(0.0, 1.0, n)
    pos = np.stack([0.1 * t + 0.05 * t**2, -0.02 * t**2, np.full(n, 0.06)], axis=1)
    quat = Rotation.from_euler("z", 0.8 * t[:, None] ** 2).as_quat()
    return np.concatenate([pos, quat], axis=1)


def test_quadratic_motion_passes_unchanged_and_noise_shrinks():
    clean = _trajectory()
    # a quadratic in time is what the filter fits: positions come through exactly
    np.testing.assert_allclose(smooth_poses(clean, 9)[:, :3], clean[:, :3], atol=1e-12)
    np.testing.assert_allclose(smooth_poses(clean, 9)[:, 3:], clean[:, 3:], atol=1e-4)
    rng = np.random.default_rng(0)
    noisy = clean.copy()
    noisy[:, :3] += rng.normal(scale=0.002, size=(len(clean), 3))
    smoothed = smooth_poses(noisy, 9)
    # the labels the models learn are frame-to-frame differences
    raw_err = np.std(np.diff(noisy[:, :3], axis=0) - np.diff(clean[:, :3], axis=0))
    new_err = np.std(np.diff(smoothed[:, :3], axis=0) - np.diff(clean[:, :3], axis=0))
    assert new_err < raw_err / 4


def test_quaternion_sign_flips_are_one_rotation():
    poses = _trajectory()
    flipped = poses.copy()
    flipped[1::2, 3:] *= -1.0  # the same rotations, every other one written as -q
    out = smooth_poses(flipped, 9)
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:], axis=1), 1.0, atol=1e-12)
    dots = np.abs(np.sum(out[:, 3:] * poses[:, 3:], axis=1))
    assert dots.min() > 1 - 1e-6


def test_short_trajectories_and_bad_windows():
    short = _trajectory(5)
    np.testing.assert_array_equal(smooth_poses(short, 9), short)
    for bad in (8, 3, 0):
        with pytest.raises(ValueError, match="odd integer"):
            smooth_poses(short, bad)
    with pytest.raises(ValueError, match="shape"):
        smooth_poses(np.zeros((4, 6)), 9)


def test_noise_is_estimated_from_the_resting_frames(realistic_pushes, box_pushes):
    position, rotation = tracking_noise(realistic_pushes)
    assert position == pytest.approx(0.002, rel=0.15)  # the realistic profile's 2 mm
    assert rotation == pytest.approx(np.radians(1.0), rel=0.15)  # and 1 degree
    position, rotation = tracking_noise(box_pushes)  # ideal: exact observations
    assert position < 1e-5 and rotation < 1e-6


def test_auto_smooths_only_noisy_data(realistic_pushes, box_pushes):
    assert resolve_window("auto", realistic_pushes) == AUTO_WINDOW
    assert resolve_window("auto", box_pushes) is None
    assert resolve_window(None, realistic_pushes) is None
    assert resolve_window(11, box_pushes) == 11
    for bad in ("yes", 10, True, 2.5):
        with pytest.raises(ValueError, match="smoothing"):
            resolve_window(bad, box_pushes)


def test_models_learn_from_smoothed_poses_and_keep_the_window(realistic_pushes, tmp_path):
    smoothed = smooth_dataset(realistic_pushes, AUTO_WINDOW)
    for a, b in zip(smoothed, realistic_pushes, strict=True):
        np.testing.assert_array_equal(a.object_poses_true, b.object_poses_true)
        assert not np.array_equal(a.object_poses, b.object_poses)
    raw = training_transitions(realistic_pushes, info="G")
    sm = training_transitions(realistic_pushes, info="G", smoothing=AUTO_WINDOW)
    assert sm is training_transitions(realistic_pushes, info="G", smoothing=AUTO_WINDOW)
    assert np.std(sm.global_y[:, :3]) < np.std(raw.global_y[:, :3])
    for name in ("KDEF-Gq", "LWPR-G"):
        kw = {"epochs": 1, "smoothing": "auto"} if name.startswith("LWPR") else {}
        model = forward_models.make(name, **kw).fit(realistic_pushes)
        assert model.smoothing_window_ == AUTO_WINDOW
        model.save(tmp_path / "m.npz")
        assert forward_models.load(tmp_path / "m.npz").smoothing_window_ == AUTO_WINDOW
        plain = forward_models.make(name, **{**kw, "smoothing": None}).fit(realistic_pushes)
        assert plain.smoothing_window_ is None
    with pytest.raises(ValueError, match="smoothing"):
        forward_models.make("KDEF-Gq", smoothing="median").fit(realistic_pushes)
