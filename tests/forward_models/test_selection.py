"""Hold-out model selection: one loop, one criterion, for every predictor."""

from __future__ import annotations

import numpy as np
import pytest

import forward_models
from forward_models.metrics import normalised_error
from forward_models.selection import holdout_error, select_hyperparameter


# kept still on purpose: the twin rolls out hold-out pushes by hand
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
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
    proto = forward_models.make("KDEF-Gq", n_kernels=5, bandwidth_scale=1.0)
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


# kept still on purpose: rollouts of the refit model, far from some kernels
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
def test_select_inside_fit_holds_out_training_pushes_only(box_pushes, monkeypatch):
    """``bandwidth_scale="select"`` sees the training pushes only.

    Candidates are fitted on part of the training pushes and scored on the rest.
    """
    from forward_models import selection

    seen: list[tuple[int, set[int]]] = []
    original = selection.holdout_error

    def spy(model, holdout, **kwargs):
        seen.append((model.n_train_pushes_, {ep.seed for ep in holdout}))
        return original(model, holdout, **kwargs)

    monkeypatch.setattr(selection, "holdout_error", spy)
    train = box_pushes[:5]
    model = forward_models.make("KDEF-Gq", bandwidth_scale="select", select_fraction=0.4).fit(train)
    train_seeds = {ep.seed for ep in train}
    assert len(seen) == 3  # one score per candidate
    for n_fitted, held in seen:
        assert held <= train_seeds and len(held) == 2 and n_fitted == 3
    assert model.bandwidth_scale_ in (0.25, 0.5, 1.0)
    assert model.get_params()["bandwidth_scale"] == "select"
    assert model.n_train_pushes_ == 5  # refitted on every training push
    again = forward_models.make("KDEF-Gq", bandwidth_scale=model.bandwidth_scale_).fit(train)
    ep = box_pushes[5]
    np.testing.assert_array_equal(
        model.predict_rollout(ep.object_poses[0], ep.finger_poses),
        again.predict_rollout(ep.object_poses[0], ep.finger_poses),
    )


# kept still on purpose: the twin rolls out hold-out pushes by hand
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
def test_holdout_of_several_objects_scores_each_on_its_own(box_pushes, cylinder_pushes):
    from push_envs.data import PushDataset

    both = PushDataset.concatenate([box_pushes[:3], cylinder_pushes[:2]])
    model = forward_models.make("KDEF-GAq").fit(both)
    hold = PushDataset.concatenate([box_pushes[3:5], cylinder_pushes[2:]])
    per_object = []
    for part in (box_pushes[3:5], cylinder_pushes[2:]):
        pose0 = np.stack([ep.object_poses[0] for ep in part])
        finger = part.stack("finger_poses")
        pred = model.predict_rollout(pose0, finger, obj=part.obj, random_state=0)
        per_object.append(
            normalised_error(
                part.stack("object_poses"), pred, obj=part.obj, finger_poses=finger
            ).per_push_norm
        )
    values = np.concatenate(per_object)
    assert holdout_error(model, hold) == pytest.approx(
        values[np.isfinite(values)].mean(), abs=1e-15
    )


# kept still on purpose: the twin rolls out hold-out pushes by hand
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
def test_holdout_of_several_lengths_scores_every_push(box_pushes):
    from push_envs.data import PushDataset, PushEpisode

    def cut(ep, n):  # the first n steps of a push, as a planner's shorter episode
        return PushEpisode(
            finger_poses=ep.finger_poses[: n + 1],
            object_poses=ep.object_poses[: n + 1],
            object_poses_true=ep.object_poses_true[: n + 1],
            contacts=ep.contacts[: n + 1],
            context=ep.context,
        )

    model = forward_models.make("KDEF-Gq").fit(box_pushes[:3])
    still = box_pushes[3].object_poses[:1].repeat(31, axis=0)
    away = PushEpisode(  # the finger never reaches the object: nothing to score
        finger_poses=box_pushes[3].finger_poses[:1].repeat(31, axis=0) + [0, 0.3, 0, 0, 0, 0, 0],
        object_poses=still,
        object_poses_true=still,
        contacts=np.zeros(31, bool),
        context=box_pushes[3].context,
    )
    hold = PushDataset((box_pushes[3], cut(box_pushes[4], 60), away, box_pushes[5]))
    expected = []  # rolled out as holdout_error batches them: by length, in order
    for part in (PushDataset((box_pushes[3], box_pushes[5])), PushDataset((hold[1],))):
        pose0 = np.stack([ep.object_poses[0] for ep in part])
        finger = part.stack("finger_poses")
        pred = model.predict_rollout(pose0, finger, random_state=0)
        expected.extend(
            normalised_error(
                part.stack("object_poses"), pred, obj=part.obj, finger_poses=finger
            ).per_push_norm
        )
    assert holdout_error(model, hold) == pytest.approx(np.mean(expected), rel=1e-12)
    with pytest.raises(ValueError, match="no hold-out push has a step after first"):
        holdout_error(model, PushDataset((away,)))


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (
            {"bandwidth_scale": "best"},
            r"bandwidth_scale must be a number, got 'best' \(or 'select'\)",
        ),
        ({"bandwidth_scale": 0.0}, r"bandwidth_scale must be a number in \(0, inf\)"),
        ({"select_fraction": 1.0}, r"select_fraction must be a number in \(0, 1\)"),
    ],
)
def test_selectable_hyperparameters_refuse_bad_values(params, message, box_pushes):
    with pytest.raises(ValueError, match=message):
        forward_models.make("KDEF-Gq", **params).fit(box_pushes[:2])
