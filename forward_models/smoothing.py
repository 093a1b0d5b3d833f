"""Denoising tracked training trajectories before a model learns one-step motions from them.

At 15 Hz a pushed object moves about a millimetre per step, while a tracker's pose noise
is of the same order (the realistic profile: 2 mm and 1 degree per frame, independent
between frames), so the difference of two tracked poses, the label every learner here
fits, is mostly noise. The paper's particle-filter tracker smoothed over time; with
per-frame noise the models smooth the *training* poses themselves (never a test input):

- :func:`tracking_noise` estimates the noise from the data: before first contact the
  object rests, so the frame-to-frame jitter there is noise alone;
- :func:`smooth_poses` applies a Savitzky-Golay filter (:func:`scipy.signal.savgol_filter`,
  quadratic over ``window`` frames) to positions and to sign-continuous quaternions;
- :func:`resolve_window` turns a model's ``smoothing`` hyperparameter (``"auto"``, a
  window or ``None``) into a window: ``"auto"`` smooths with :data:`AUTO_WINDOW` frames
  only where the estimated noise exceeds :data:`NOISE_THRESHOLD`, so noise-free
  (simulated, ``reality="ideal"``) data are learned as recorded.

KDE/KDEF smooth by default (``"auto"``), LWPR does not (docs/design-notes.md, "Smoothing
tracked training poses" and "LWPR without smoothing").
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import savgol_filter

from push_envs.data import PushDataset

__all__ = [
    "AUTO_WINDOW",
    "NOISE_THRESHOLD",
    "check_smoothing",
    "resolve_window",
    "smooth_dataset",
    "smooth_poses",
    "tracking_noise",
]

AUTO_WINDOW = 9
"""Frames (0.6 s at 15 Hz) of the filter ``smoothing="auto"`` uses on noisy data."""

NOISE_THRESHOLD = (5e-4, np.radians(0.25))
"""Position (metres) and rotation (radians) noise above which ``"auto"`` smooths."""

_ORDER = 2


def tracking_noise(dataset: PushDataset) -> tuple[float, float]:
    """Per-axis standard deviation of the tracking noise: ``(metres, radians)``.

    Estimated from the frames before each push's first contact, where the object rests:
    the robust spread (1.4826 MAD) of frame-to-frame position and rotation-vector
    differences, divided by ``sqrt(2)`` (a difference holds two independent noises).
    ``(0.0, 0.0)`` when no push has two resting frames.
    """
    from scipy.spatial.transform import Rotation

    dpos, drot = [], []
    for ep in dataset:
        t0 = ep.first_contact
        rest = ep.object_poses[: (ep.n_steps if t0 is None else t0) + 1]
        if len(rest) < 2:
            continue
        dpos.append(np.diff(rest[:, :3], axis=0).ravel())
        rel = Rotation.from_quat(rest[:-1, 3:]).inv() * Rotation.from_quat(rest[1:, 3:])
        drot.append(rel.as_rotvec().ravel())
    if not dpos:
        return 0.0, 0.0

    def spread(values: list[NDArray]) -> float:
        v = np.concatenate(values)
        return float(1.4826 * np.median(np.abs(v - np.median(v))) / np.sqrt(2.0))

    return spread(dpos), spread(drot)


def smooth_poses(poses: ArrayLike, window: int) -> NDArray[np.float64]:
    """Savitzky-Golay smoothed poses ``(T+1, 7)``: positions, and unit quaternions.

    Quaternion signs are made continuous along the trajectory first (``q`` and ``-q`` are
    one rotation), the components filtered and renormalised; a trajectory shorter than
    the window is returned unchanged.
    """
    p = np.array(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 7:
        raise ValueError(f"poses must have shape (T+1, 7), got {p.shape}")
    window = _checked_window(window)
    if len(p) < window:
        return p
    q = p[:, 3:].copy()
    flips = np.cumsum(np.r_[0, np.sum(q[1:] * q[:-1], axis=1) < 0]) % 2 == 1
    q[flips] *= -1.0
    out = np.empty_like(p)
    out[:, :3] = savgol_filter(p[:, :3], window, _ORDER, axis=0, mode="interp")
    qs = savgol_filter(q, window, _ORDER, axis=0, mode="interp")
    out[:, 3:] = qs / np.linalg.norm(qs, axis=1, keepdims=True)
    return out


def smooth_dataset(dataset: PushDataset, window: int) -> PushDataset:
    """``dataset`` with every push's observed object poses smoothed (true poses kept)."""
    return PushDataset(
        tuple(
            dataclasses.replace(ep, object_poses=smooth_poses(ep.object_poses, window))
            for ep in dataset
        )
    )


def check_smoothing(smoothing: object, name: str = "smoothing") -> None:
    """Check a model's ``smoothing`` setting: ``"auto"``, an odd window (frames) or ``None``.

    Raises:
        ValueError: naming the setting, for any other value.
    """
    if smoothing is None or (isinstance(smoothing, str) and smoothing == "auto"):
        return
    if isinstance(smoothing, bool) or not isinstance(smoothing, (int, np.integer)):
        raise ValueError(f"{name} must be 'auto', an odd window or None, got {smoothing!r}")
    _checked_window(int(smoothing))


def resolve_window(smoothing: int | str | None, dataset: PushDataset) -> int | None:
    """The window a model's ``smoothing`` setting means for ``dataset`` (``None``: none)."""
    check_smoothing(smoothing)
    if smoothing is None:
        return None
    if isinstance(smoothing, str):
        position, rotation = tracking_noise(dataset)
        noisy = position > NOISE_THRESHOLD[0] or rotation > NOISE_THRESHOLD[1]
        return AUTO_WINDOW if noisy else None
    return _checked_window(smoothing)


def _checked_window(window: int) -> int:
    if int(window) != window or window < _ORDER + 2 or window % 2 == 0:
        raise ValueError(f"smoothing window must be an odd integer >= {_ORDER + 2}, got {window}")
    return int(window)
