"""A job's scores (evaluation.scores): merged over jobs they equal the metric over all pushes."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest

from evaluation.scores import PushScores, kept_still_of, merge_scores, score_pushes
from forward_models.metrics import normalised_error
from push_envs.data import PushDataset, collect
from push_envs.poses import compose


@pytest.fixture(scope="module")
def pushes() -> PushDataset:
    data = collect("PushBox-v0", 7, seed=3, progress=False, reality="realistic")
    # push 5 never touches the object: its finger is a metre away all along
    far = data[5].finger_poses.copy()
    far[:, 0] += 1.0
    away = dataclasses.replace(data[5], finger_poses=far)
    return PushDataset((*data.episodes[:5], away, data.episodes[6]))


def _predicted(pushes: PushDataset, seed: int) -> np.ndarray:
    """The true poses, pushed off by a few centimetres and turned a little, sunk a little."""
    rng = np.random.default_rng(seed)
    true = pushes.stack("object_poses_true")
    k, t1 = true.shape[:2]
    yaw = np.cumsum(rng.normal(0, 0.01, (k, t1)), axis=1)
    turn = np.zeros((k, t1, 7))
    turn[..., 0:2] = np.cumsum(rng.normal(0, 0.0015, (k, t1, 2)), axis=1)
    turn[..., 2] = -0.004 * rng.random((k, t1))  # some steps sink beyond 3 mm
    turn[..., 5], turn[..., 6] = np.sin(yaw / 2), np.cos(yaw / 2)
    return compose(true, turn)


def _unsupported(k: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 20, k)


def _full(pushes: PushDataset, predicted: np.ndarray):
    return normalised_error(
        pushes.stack("object_poses_true"),
        predicted,
        obj=pushes.obj,
        finger_poses=pushes.stack("finger_poses"),
        terrain="flat",
    )


@pytest.mark.parametrize("splits", [[7], [3, 4], [1, 2, 2, 2], [5, 1, 1]])
def test_merged_scores_are_the_metric_over_all_pushes(pushes, splits):
    predicted = _predicted(pushes, seed=len(splits))
    unsupported = _unsupported(len(pushes), seed=1)
    edges = np.cumsum([0, *splits])
    parts = [
        score_pushes(pushes.subset(range(a, b)), predicted[a:b], unsupported[a:b], terrain="flat")
        for a, b in itertools.pairwise(edges)
    ]
    merged, full = merge_scores(parts), _full(pushes, predicted)  # the slow, obvious twin
    for name in ("norm", "norm_se", "avg", "avg_se", "max_penetration", "max_finger_penetration"):
        assert getattr(merged, name) == pytest.approx(getattr(full, name), rel=1e-12, abs=1e-15)
    for name in (
        "penetration_fraction",
        "table_penetration_fraction",
        "finger_penetration_fraction",
        "finger_inside_fraction",
        "n_pushes",
        "n_pushes_without_contact",
        "n_pushes_left_out",
        "n_steps_counted",
        "n_steps_left_out",
    ):
        assert getattr(merged, name) == getattr(full, name), name
    np.testing.assert_allclose(merged.per_push_norm, full.per_push_norm, rtol=1e-12)
    assert merged.n_pushes_without_contact == 1  # push 5
    assert 0 < merged.table_penetration_fraction < 1  # the fixture sinks some steps
    steps = predicted.shape[0] * (predicted.shape[1] - 1)
    assert kept_still_of(parts) == unsupported.sum() / steps


def test_pushes_without_any_contact_score_as_such_and_merge_with_others(pushes):
    predicted = _predicted(pushes, seed=0)
    alone = score_pushes(pushes.subset([5]), predicted[5:6], np.array([4]), terrain="flat")
    assert alone.n_pushes == 1 and alone.n_pushes_without_contact == 1
    assert alone.n_steps_counted == 0 and np.isnan(alone.per_push_avg).all()
    with pytest.raises(ValueError, match="no push has a step after first finger-object contact"):
        merge_scores([alone])
    rest = score_pushes(pushes.subset([0, 1]), predicted[:2], np.array([0, 0]), terrain="flat")
    merged = merge_scores([rest, alone])
    assert merged.n_pushes == 3 and merged.norm == pytest.approx(merge_scores([rest]).norm)


def test_scores_round_trip_through_json_nan_included(pushes):
    predicted = _predicted(pushes, seed=2)
    scores = score_pushes(pushes, predicted, _unsupported(len(pushes), 0), terrain="flat")
    text = json.dumps(scores.to_json(), allow_nan=False)  # NaN is written as null
    back = PushScores.from_json(json.loads(text))
    np.testing.assert_array_equal(back.per_push_norm, scores.per_push_norm)  # NaN at push 5
    np.testing.assert_array_equal(back.unsupported_steps, scores.unsupported_steps)
    assert back.to_json() == scores.to_json()


def test_bad_scores_are_refused_naming_the_problem(pushes):
    good = score_pushes(
        pushes.subset([0]), _predicted(pushes, 0)[:1], np.array([0]), terrain="flat"
    )
    data = good.to_json()
    with pytest.raises(ValueError, match=r"lack the fields \['n_steps_counted'\]"):
        PushScores.from_json({k: v for k, v in data.items() if k != "n_steps_counted"})
    with pytest.raises(ValueError, match="wrong kind"):
        PushScores.from_json({**data, "n_penetrating": "many"})
    with pytest.raises(ValueError, match="differ in length"):
        PushScores.from_json({**data, "per_push_avg": [0.1, 0.2]})
    with pytest.raises(ValueError, match="no scores to merge"):
        merge_scores([])


def test_the_kept_still_fraction_is_the_share_of_all_predicted_steps():
    two = PushScores.without_contact(np.array([3, 2]), n_predicted_steps=20)  # 2 x 10 steps
    one = PushScores.without_contact(np.array([5]), n_predicted_steps=10)
    assert kept_still_of([two]) == 5 / 20 and kept_still_of([two, one]) == 10 / 30
    assert kept_still_of([]) == 0.0
