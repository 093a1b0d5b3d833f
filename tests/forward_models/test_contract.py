"""The predictor contract, for every name ``forward_models.make`` knows (STYLE.md 7)."""

from __future__ import annotations

import numpy as np
import pytest

import forward_models
from forward_models import NotFittedError, clone
from push_envs import objects

NAMES = forward_models.available()

# The contract is about the API, not accuracy: the physics baseline's full 125-combination
# grid search costs minutes, so here it tunes over a 2 x 2 x 2 corner of the same grid
# (lists: hyperparameters round-trip through JSON).
QUICK_FIT = {
    "PyBullet": {
        "restitution_grid": [0.125, 0.25],
        "friction_grid": [0.3125, 0.5],
        "finger_friction_grid": [0.25, 0.5],
        "max_tuning_pushes": 2,
    },
    "Modular": {"base": "KDEF-Gq"},  # a modular scheme needs a base predictor
}


@pytest.fixture(scope="module", params=NAMES)
def fitted(request, box_pushes):
    model = forward_models.make(request.param, **QUICK_FIT.get(request.param, {}))
    returned = model.fit(box_pushes)
    assert returned is model, "fit must return self"
    return model


def _query(dataset, n=2):
    eps = dataset[:n]
    return np.stack([e.object_poses[0] for e in eps]), np.stack([e.finger_poses for e in eps])


def test_output_shape_first_row_and_unit_quaternions(fitted, box_pushes):
    pose0, finger = _query(box_pushes)
    out = fitted.predict_rollout(pose0, finger, random_state=0)
    assert out.shape == finger.shape
    np.testing.assert_array_equal(out[:, 0], pose0)
    np.testing.assert_allclose(np.linalg.norm(out[..., 3:], axis=-1), 1.0, atol=1e-9)
    assert np.all(np.isfinite(out))


def test_return_info_counts_unsupported_steps_per_rollout(fitted, box_pushes):
    pose0, finger = _query(box_pushes)
    plain = fitted.predict_rollout(pose0, finger, random_state=0)
    out, info = fitted.predict_rollout(pose0, finger, random_state=0, return_info=True)
    np.testing.assert_array_equal(out, plain)
    assert info.unsupported_steps.shape == (2,)
    assert info.unsupported_steps.dtype.kind == "i"
    assert np.all((info.unsupported_steps >= 0) & (info.unsupported_steps < finger.shape[1]))
    _, single = fitted.predict_rollout(pose0[0], finger[0], random_state=0, return_info=True)
    assert single.unsupported_steps.shape == ()
    if fitted.is_density:
        _, drawn = fitted.predict_rollout(
            pose0, finger, n_samples=3, random_state=0, return_info=True
        )
        assert drawn.unsupported_steps.shape == (2, 3)


def test_same_random_state_same_output(fitted, box_pushes):
    pose0, finger = _query(box_pushes)
    a = fitted.predict_rollout(pose0, finger, random_state=3)
    b = fitted.predict_rollout(pose0, finger, random_state=3)
    np.testing.assert_array_equal(a, b)


def test_batch_of_one_equals_unbatched(fitted, box_pushes):
    pose0, finger = _query(box_pushes, 1)
    batched = fitted.predict_rollout(pose0, finger, random_state=1)
    single = fitted.predict_rollout(pose0[0], finger[0], random_state=1)
    assert single.shape == finger[0].shape
    np.testing.assert_array_equal(batched[0], single)


def test_save_load_identical_predictions(fitted, box_pushes, tmp_path):
    pose0, finger = _query(box_pushes)
    path = tmp_path / "model.npz"
    fitted.save(path)
    loaded = forward_models.load(path)
    assert type(loaded) is type(fitted)
    assert loaded.get_params() == fitted.get_params()
    np.testing.assert_array_equal(
        loaded.predict_rollout(pose0, finger, random_state=5),
        fitted.predict_rollout(pose0, finger, random_state=5),
    )


def test_params_clone_and_unfitted_error(fitted, box_pushes):
    params = fitted.get_params()
    fresh = clone(fitted)
    assert fresh.get_params() == params and not fresh.is_fitted
    pose0, finger = _query(box_pushes, 1)
    with pytest.raises(NotFittedError, match="not fitted"):
        fresh.predict_rollout(pose0[0], finger[0])
    with pytest.raises(ValueError, match="no parameter"):
        fresh.set_params(not_a_parameter=1)


def test_n_samples_for_density_models_only(fitted, box_pushes):
    pose0, finger = _query(box_pushes)
    if fitted.is_density:
        out = fitted.predict_rollout(pose0, finger, n_samples=3, random_state=0)
        assert out.shape == (2, 3, *finger.shape[1:])
    else:
        with pytest.raises(ValueError, match="not a density model"):
            fitted.predict_rollout(pose0, finger, n_samples=3)


def test_bad_input_names_the_problem(fitted, box_pushes):
    pose0, finger = _query(box_pushes)
    with pytest.raises(ValueError, match="object_pose0"):
        fitted.predict_rollout(pose0[:, :3], finger)
    bad = finger.copy()
    bad[0, 4, 2] = np.nan
    with pytest.raises(ValueError, match="finger_poses"):
        fitted.predict_rollout(pose0, bad)
    with pytest.raises(ValueError, match="3 poses but finger_poses 2"):
        fitted.predict_rollout(np.concatenate([pose0, pose0[:1]]), finger)
    with pytest.raises(ValueError, match="ObjectSpec or an object name"):
        fitted.predict_rollout(pose0, finger, obj=3)
    with pytest.raises(ValueError, match="unknown object 'teapot'"):
        fitted.predict_rollout(pose0, finger, obj="teapot")


def test_obj_by_name_is_the_same_object(fitted, box_pushes):
    pose0, finger = _query(box_pushes)
    by_spec = fitted.predict_rollout(pose0, finger, obj=objects.get("box"), random_state=2)
    np.testing.assert_array_equal(
        fitted.predict_rollout(pose0, finger, obj="box", random_state=2), by_spec
    )


def test_fit_rejects_bad_datasets(box_pushes, cylinder_pushes):
    from push_envs.data import PushDataset

    for name in NAMES:
        model = forward_models.make(name, **QUICK_FIT.get(name, {}))
        with pytest.raises(ValueError, match="empty"):
            model.fit(PushDataset(()))
        with pytest.raises(ValueError, match="PushDataset"):
            model.fit([box_pushes[0]])
        if not model.accepts_several_objects:
            with pytest.raises(ValueError, match="single-context"):
                model.fit(PushDataset.concatenate([box_pushes, cylinder_pushes]))


def test_make_lists_valid_names_and_knows_table_4_aliases():
    with pytest.raises(ValueError, match="Stationary"):
        forward_models.make("KDEF-XYZq")
    for alias, name in forward_models.aliases().items():
        assert forward_models.make(alias).get_params() == forward_models.make(name).get_params()
    alias = forward_models.make("LWPR-GAe")
    assert alias.get_params() == forward_models.make("LWPR-GA").get_params()


def test_stationary_never_moves(box_pushes):
    model = forward_models.make("Stationary").fit(box_pushes)
    ep = box_pushes[0]
    out = model.predict_rollout(ep.object_poses[0], ep.finger_poses)
    # every row is the start pose (predictions carry renormalised quaternions)
    np.testing.assert_allclose(
        out, np.broadcast_to(ep.object_poses[0], out.shape), rtol=0, atol=1e-9
    )
    other = model.predict_rollout(ep.object_poses[0], ep.finger_poses, obj=objects.get("cylinder"))
    np.testing.assert_array_equal(other, out)


def test_modular_selects_context_and_transfers(box_pushes, cylinder_pushes, tmp_path):
    from push_envs.data import PushDataset

    both = PushDataset.concatenate([box_pushes, cylinder_pushes])
    model = forward_models.ModularPredictor(base="Stationary").fit(both)
    assert sorted(model.contexts_) == [("box", "flat"), ("cylinder", "flat")]
    assert model.predictor_for(objects.get("box")).objects_[0].name == "box"
    assert model.predictor_for(objects.get("cylinder")).objects_[0].name == "cylinder"
    # an unseen object goes to the pooled model (Stationary pools) and still predicts
    novel = objects.get("double_cylinder")
    assert model.predictor_for(novel) is model.transfer_model_
    ep = box_pushes[0]
    out = model.predict_rollout(ep.object_poses[0], ep.finger_poses, obj=novel)
    assert out.shape == ep.finger_poses.shape
    with pytest.raises(ValueError, match="pass obj="):
        model.predict_rollout(ep.object_poses[0], ep.finger_poses)
    model.save(tmp_path / "modular.npz")
    loaded = forward_models.load(tmp_path / "modular.npz")
    assert loaded.contexts_ == model.contexts_


def test_loading_bad_files_fails_clearly(box_pushes, tmp_path):
    model = forward_models.make("Stationary").fit(box_pushes)
    path = tmp_path / "m.npz"
    model.save(path)
    with pytest.raises(ValueError, match="holds a Stationary, not a ModularPredictor"):
        forward_models.ModularPredictor.load(path)
    broken = tmp_path / "broken.npz"
    broken.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(ValueError, match=r"broken\.npz"):
        forward_models.load(broken)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, weights=np.zeros(3))
    with pytest.raises(ValueError, match=r"no __meta__"):
        forward_models.load(foreign)
    with pytest.raises(ValueError, match="does not exist"):
        forward_models.load(tmp_path / "missing.npz")


@pytest.mark.parametrize("name", NAMES)
def test_make_rejects_unknown_keywords_listing_the_valid_ones(name):
    with pytest.raises(ValueError, match=r"no hyperparameter\(s\) \['not_a_parameter'\]; valid: "):
        forward_models.make(name, not_a_parameter=1, **QUICK_FIT.get(name, {}))


@pytest.mark.parametrize("name", NAMES)
def test_make_rejects_keywords_that_contradict_the_name(name):
    fixed = forward_models.registry.spec(name).fixed
    for key, value in fixed.items():
        forward_models.make(name, **{key: value}, **QUICK_FIT.get(name, {}))  # agrees: fine
        with pytest.raises(ValueError, match=f"{name} uses {key}={value!r}"):
            forward_models.make(name, **{key: "something else"}, **QUICK_FIT.get(name, {}))


def test_make_suggests_the_name_that_fits():
    with pytest.raises(ValueError, match=r"KDEF-GAq uses info='GA'; got info='G' \(use KDEF-Gq\)"):
        forward_models.make("KDEF-GAq", info="G")
    with pytest.raises(ValueError, match=r"\(use KDE-GAe\)"):
        forward_models.make("KDE-GAq", rotation="euler")


def test_modular_needs_a_base_predictor():
    with pytest.raises(ValueError, match="Modular needs base="):
        forward_models.make("Modular")


def test_every_registered_class_is_loadable():
    from forward_models.io import MODEL_CLASSES

    classes = {forward_models.registry.spec(name).cls for name in NAMES}
    assert classes <= set(MODEL_CLASSES.values())


def test_no_random_state_is_still_deterministic(fitted, box_pushes):
    """Without random_state the same call gives the same prediction (default seed 0)."""
    pose0, finger = _query(box_pushes)
    a = fitted.predict_rollout(pose0, finger)
    np.testing.assert_array_equal(fitted.predict_rollout(pose0, finger), a)
    if fitted.is_density:
        np.testing.assert_array_equal(fitted.predict_rollout(pose0, finger, random_state=0), a)


def test_a_file_of_another_format_version_is_refused(box_pushes, tmp_path):
    import json

    from forward_models.io import VERSION

    path = tmp_path / "m.npz"
    forward_models.make("Stationary").fit(box_pushes).save(path)
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays.pop("__meta__")[()]))
    meta["version"] = VERSION - 1
    np.savez(path, __meta__=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match=f"version {VERSION - 1} is not {VERSION}"):
        forward_models.load(path)


@pytest.mark.parametrize("name", NAMES)
def test_resolved_params_are_what_make_builds(name):
    kwargs = QUICK_FIT.get(name, {})
    params = forward_models.make(name, **kwargs).get_params()
    assert forward_models.registry.resolved_params(name, **kwargs) == params
