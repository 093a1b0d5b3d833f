"""Training transitions of a dataset in terms of the information sets, cached per dataset.

Only steps from the first finger-object contact on are used (paper Section 8.3): before
it the object rests and there is nothing to learn.
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from forward_models.contacts import (
    ContactConfig,
    StepInformation,
    env_points,
    factor_outputs,
    object_motion_targets,
    step_information,
)
from forward_models.rollout import first_contact_mask
from push_envs.data import PushDataset, PushEpisode

__all__ = [
    "MIN_SPREAD",
    "Transitions",
    "first_contact_index",
    "training_transitions",
    "transform_scales",
]

MIN_SPREAD = 1e-4
"""Floor of :func:`transform_scales`: spreads below 0.1 mm or 0.1 mrad count as none."""


class Transitions(NamedTuple):
    """``M`` training transitions ``t -> t+1``.

    Attributes:
        episode: ``(M,)`` index of the push in the dataset.
        step: ``(M,)`` time step ``t``.
        object_index: ``(M,)`` index into ``dataset.objects``.
        object_pose, finger_pose, finger_next, object_next: ``(M, 7)`` poses.
        info: the :class:`StepInformation` of every transition (leading dim ``M``; its
            ``env_frames`` are ``(M, N, 7)`` here, each transition's object's points).
        global_y: ``(M, 7)`` ``T^{B_t,B_t+1}``.
        agent_y: ``(M, 7)`` ``T^{B^L_t,B^L_t+1}`` (identity if A is not used).
        env_y: ``(M, N, 7)`` ``T^{B^Sk_t,B^Sk_t+1}``.
    """

    episode: NDArray[np.int64]
    step: NDArray[np.int64]
    object_index: NDArray[np.int64]
    object_pose: NDArray[np.float64]
    finger_pose: NDArray[np.float64]
    finger_next: NDArray[np.float64]
    object_next: NDArray[np.float64]
    info: StepInformation
    global_y: NDArray[np.float64]
    agent_y: NDArray[np.float64]
    env_y: NDArray[np.float64]


def first_contact_index(episode: PushEpisode) -> int | None:
    """First step with finger-object contact: the recorded flag, else the geometry."""
    if episode.contacts.any():
        return int(np.argmax(episode.contacts))
    touching = first_contact_mask(episode.obj, episode.object_poses, episode.finger_poses)
    return int(np.argmax(touching)) if touching.any() else None


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def training_transitions(
    dataset: PushDataset,
    *,
    info: str = "GAE",
    config: ContactConfig | None = None,
    smoothing: int | None = None,
) -> Transitions:
    """All transitions after first contact, with their G/A/E information (cached).

    Args:
        dataset: the pushes (observed object poses are what is learned from).
        info: ``"G"``, ``"GA"`` or ``"GAE"``.
        config: contact parameters.
        smoothing: a Savitzky-Golay window (frames) applied to the observed object poses
            first (:func:`forward_models.smoothing.smooth_poses`), or ``None``.

    Returns:
        The ``M`` transitions of every push from its first contact on, grouped by object
        (shapes in :class:`Transitions`); the same object on a repeated call.

    Raises:
        ValueError: if no push of the dataset ever touches the object.
    """
    config = config or ContactConfig()
    key = (info, config, smoothing)
    per_dataset = _CACHE.setdefault(dataset, {})
    if key in per_dataset:
        return per_dataset[key]
    source = dataset
    if smoothing is not None:
        from forward_models.smoothing import smooth_dataset

        dataset = smooth_dataset(dataset, smoothing)
    objects = dataset.objects
    chunks = []
    for oi, obj in enumerate(objects):
        rows = []
        for ei, ep in enumerate(dataset):
            if ep.obj is not obj:
                continue
            t0 = first_contact_index(ep)
            if t0 is None or t0 >= ep.n_steps:
                continue
            steps = np.arange(t0, ep.n_steps)
            rows.append((np.full(len(steps), ei), steps, ep))
        if not rows:
            continue
        episode = np.concatenate([r[0] for r in rows])
        step = np.concatenate([r[1] for r in rows])
        b = np.concatenate([r[2].object_poses[r[1]] for r in rows])
        b1 = np.concatenate([r[2].object_poses[r[1] + 1] for r in rows])
        a = np.concatenate([r[2].finger_poses[r[1]] for r in rows])
        a1 = np.concatenate([r[2].finger_poses[r[1] + 1] for r in rows])
        terrain = rows[0][2].context.terrain
        points = env_points(obj, config.n_env_points) if "E" in info else None
        si = step_information(
            obj, b, a, a1, info=info, config=config, terrain=terrain, points=points
        )
        y = object_motion_targets(b, b1)
        agent_y = factor_outputs(y, si.agent_frame[:, None])[:, 0]
        env_y = factor_outputs(y, np.broadcast_to(si.env_frames, (len(y), *si.env_frames.shape)))
        chunks.append((episode, step, np.full(len(step), oi), b, a, a1, b1, si, y, agent_y, env_y))
    if not chunks:
        raise ValueError(
            f"no push of the dataset ({len(dataset)} pushes) ever touches the object: nothing to learn"
        )
    cat = lambda i: np.concatenate([c[i] for c in chunks])  # noqa: E731
    env_frames_field = StepInformation._fields.index("env_frames")

    def field(j: int) -> np.ndarray:
        if j == env_frames_field:  # per object (N, 7): give every transition its own
            return np.concatenate(
                [np.broadcast_to(c[7][j], (len(c[1]), *c[7][j].shape)) for c in chunks]
            )
        return np.concatenate([c[7][j] for c in chunks])

    si = StepInformation(*[field(j) for j in range(len(StepInformation._fields))])
    result = Transitions(
        cat(0), cat(1), cat(2), cat(3), cat(4), cat(5), cat(6), si, cat(8), cat(9), cat(10)
    )
    _CACHE.setdefault(source, {})[key] = result
    return result


def transform_scales(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Scales of Euler vectors ``(M, 6k)``: one per transform and kind (LWPR's ``norm_in``).

    The three position numbers of a transform share one scale, the largest of their
    standard deviations over the training set, and so do its three angles; scales are
    floored at :data:`MIN_SPREAD`. Sharing keeps a number that barely varies (the
    finger's height change, the tilt of a resting object, which the tracking noise alone
    moves) from being blown up to the weight of the numbers that carry the push, as a
    per-number standard deviation would: distances stay those of each transform's own
    geometry, in units of its spread (docs/design-notes.md, "LWPR input scaling").

    Args:
        values: ``(M, 6k)`` Euler vectors of ``k`` transforms (metres, radians).

    Returns:
        ``(6k,)`` scales, metres for positions and radians for angles.
    """
    std = values.std(axis=0).reshape(-1, 2, 3)
    shared = np.broadcast_to(std.max(axis=-1, keepdims=True), std.shape).reshape(-1)
    return np.maximum(shared, MIN_SPREAD)
