"""The oracle re-simulation of recorded pushes (evaluation.oracle)."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import pytest

import forward_models
from evaluation.oracle import TruePhysics, oracle_rollouts
from forward_models.metrics import normalised_error
from push_envs.data import PushDataset, collect


@pytest.fixture(scope="module")
def ideal_pushes() -> PushDataset:
    return collect("PushBox-v0", 3, seed=11, progress=False)


@pytest.fixture(scope="module")
def realistic_pushes() -> PushDataset:
    return collect("PushBox-v0", 2, seed=12, progress=False, reality="realistic")


def test_ideal_oracle_is_the_tuned_physics_at_the_true_parameters(ideal_pushes):
    """Without flaws the oracle is the physics predictor told the true parameters."""
    obj = ideal_pushes.obj
    physics = forward_models.make(
        "PyBullet",
        restitution_grid=[obj.restitution],
        friction_grid=[obj.friction],
        finger_friction_grid=[obj.finger_friction],
        max_tuning_pushes=1,
        workers=1,
    ).fit(ideal_pushes)
    pose0 = np.stack([e.object_poses[0] for e in ideal_pushes])
    expected = physics.predict_rollout(pose0, ideal_pushes.stack("finger_poses"))
    for start in ("observed", "true"):  # the same pose in the ideal profile
        got = oracle_rollouts(ideal_pushes, start=start, friction="true")
        np.testing.assert_allclose(got, expected, atol=1e-8)  # the predictor renormalises


def test_realistic_oracle_knows_the_flaws(realistic_pushes):
    truth = realistic_pushes.stack("object_poses_true")
    finger = realistic_pushes.stack("finger_poses")
    obj = realistic_pushes.obj
    oracle = oracle_rollouts(realistic_pushes, start="true", friction="true")
    assert oracle.shape == truth.shape and np.all(np.isfinite(oracle))
    # the same pushes simulated as if the object had no flaws
    flawless = PushDataset(
        tuple(
            dataclasses.replace(e, context=dataclasses.replace(e.context, reality="ideal"))
            for e in realistic_pushes
        )
    )
    naive = oracle_rollouts(flawless, start="true", friction="true")
    err = normalised_error(truth, oracle, obj=obj, finger_poses=finger).norm
    err_naive = normalised_error(truth, naive, obj=obj, finger_poses=finger).norm
    assert err < err_naive, (err, err_naive)
    # from the observed start the simulation starts elsewhere
    assert not np.array_equal(oracle_rollouts(realistic_pushes, friction="true"), oracle)


def test_bad_input_names_the_problem(ideal_pushes):
    with pytest.raises(ValueError, match="start"):
        oracle_rollouts(ideal_pushes, start="tracked")
    with pytest.raises(ValueError, match="friction"):
        oracle_rollouts(ideal_pushes, friction="tuned")
    with pytest.raises(ValueError, match="at least one push"):
        oracle_rollouts(ideal_pushes.subset([]))
    unknown = PushDataset(
        tuple(dataclasses.replace(e, object_table_friction=None) for e in ideal_pushes)
    )
    with pytest.raises(ValueError, match="object_table_friction"):
        oracle_rollouts(unknown, friction="true")


@pytest.mark.slow
def test_p1_box_realistic_predictability_floor():
    """P1 box, realistic, 400/50: the world's own physics from a predictor's information."""
    # not the LWPR quality test's file of the same pushes: the two may run at once
    cache = Path(tempfile.gettempdir()) / "push_forward_models" / "oracle" / "box_realistic_2024.h5"
    cache.parent.mkdir(parents=True, exist_ok=True)
    data = collect(
        "PushBox-v0", 450, seed=2024, path=cache, workers=2, progress=False, reality="realistic"
    )
    _, test = data.split(400)
    truth, finger = test.stack("object_poses_true"), test.stack("finger_poses")
    scores = {
        (start, friction): normalised_error(
            truth, oracle_rollouts(test, start=start, friction=friction), obj=test.obj,
            finger_poses=finger,
        ).norm
        for start, friction in (("true", "true"), ("true", "nominal"), ("observed", "nominal"))
    }  # fmt: skip
    print(scores)
    # knowing everything it is close; denied the friction draw and the true start it is not
    assert scores["true", "true"] < 0.05
    assert scores["true", "true"] < scores["true", "nominal"] < scores["observed", "nominal"]


def test_true_physics_model_is_the_oracle_as_a_predictor(realistic_pushes):
    model = TruePhysics(reality="realistic").fit(realistic_pushes)
    pose0 = np.stack([ep.object_poses[0] for ep in realistic_pushes])
    predicted = model.predict_rollout(pose0, realistic_pushes.stack("finger_poses"))
    # the same simulation; predict_rollout renormalises the quaternions once more
    np.testing.assert_allclose(predicted, oracle_rollouts(realistic_pushes), atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match="unknown reality"):
        TruePhysics(reality="dreamy").fit(realistic_pushes)


def test_the_oracle_is_a_registered_predictor_that_keeps_the_contract(realistic_pushes):
    from forward_models.testing import check_forward_model

    model = forward_models.make("oracle")
    assert isinstance(model, TruePhysics) and model.reality is None
    fitted = check_forward_model(model, realistic_pushes)
    assert fitted.reality_.name == "realistic"  # the world of the pushes it was fitted on
    assert not fitted.selects_hyperparameters and fitted.tuned_params_ is None


def test_the_oracle_learns_its_world_from_the_pushes(ideal_pushes, realistic_pushes):
    assert TruePhysics().fit(ideal_pushes).reality_.name == "ideal"
    mixed = PushDataset.concatenate([ideal_pushes, realistic_pushes])
    with pytest.raises(ValueError, match=r"mix the worlds \['ideal', 'realistic'\]; pass reality="):
        TruePhysics().fit(mixed)
    assert TruePhysics(reality="ideal").fit(mixed).reality_.name == "ideal"
