"""Hold-out model selection: one loop, one criterion, for every predictor."""

from __future__ import annotations

import numpy as np
import pytest

import forward_models
from forward_models.metrics import normalised_error
from forward_models.selection import holdout_error, select_hyperparameter


def test_holdout_error_scores_observed_poses_on_the_holdout_terrain(box_pushes):
    model = forward_models.make("KDEF-Gq").fit(box_pushes[:4])
    hold = box_pushes[4:]
    pose0 = np.stack([ep.object_poses[0] for ep in hold])
    finger = hold.stack("finger_poses")
    predicted = model.predict_rollout(pose0, finger, random_state=0)
    expected = normalised_error(
        hold.stack("object_poses"), predicted, obj=hold.obj, finger_poses=finger, terrain="flat"
    ).norm
    assert holdout_error(model, hold) == pytest.approx(expected, rel=0, abs=0)


def test_select_keeps_the_lowest_score_and_fits_with_it(box_pushes):
    train, hold = box_pushes[:4], box_pushes[4:]
    proto = forward_models.make("KDEF-Gq", n_kernels=5)
    result = select_hyperparameter(proto, "bandwidth_scale", [2.0, 0.5, 1.0], train, hold)
    assert list(result.scores) == [2.0, 0.5, 1.0]
    for value, score in result.scores.items():
        refit = forward_models.clone(proto).set_params(bandwidth_scale=value).fit(train)
        assert holdout_error(refit, hold) == score
    assert result.scores[result.best] == min(result.scores.values())
    assert result.model.bandwidth_scale == result.best and result.model.is_fitted
    assert result.model.n_train_pushes_ == len(train)  # fitted on the training pushes only
    assert proto.bandwidth_scale == 1.0 and not proto.is_fitted  # the prototype is untouched


def test_ties_go_to_the_first_candidate(box_pushes):
    # Stationary has no hyperparameter that changes its output; PyBullet's workers do not
    # change the tuned engine either: every candidate scores the same
    proto = forward_models.make(
        "PyBullet",
        restitution_grid=[0.125],
        friction_grid=[0.5],
        finger_friction_grid=[0.5],
        max_tuning_pushes=1,
    )
    result = select_hyperparameter(proto, "workers", [1, 2], box_pushes[:2], box_pushes[4:5])
    assert result.scores[1] == result.scores[2] and result.best == 1


def test_bad_selections_name_the_problem(box_pushes):
    proto = forward_models.make("KDEF-Gq")
    with pytest.raises(ValueError, match="no hyperparameter 'theta'"):
        select_hyperparameter(proto, "theta", [1.0], box_pushes[:2], box_pushes[2:])
    with pytest.raises(ValueError, match="no candidate values"):
        select_hyperparameter(proto, "bandwidth_scale", [], box_pushes[:2], box_pushes[2:])
    with pytest.raises(ValueError, match="hold-out dataset is empty"):
        select_hyperparameter(proto, "bandwidth_scale", [1.0], box_pushes[:2], box_pushes[:0])
