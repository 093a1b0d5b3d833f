"""The predictor contract, for every name ``forward_models.make`` knows (STYLE.md 7)."""

from __future__ import annotations

import numpy as np
import pytest

import forward_models
from forward_models.io import register_model_class
from forward_models.testing import check_forward_model
from push_envs import objects

# the library's own predictors (an upper layer's registered ones, such as the evaluation's
# oracle, are checked in their own tests)
NAMES = [
    n
    for n in forward_models.available()
    if forward_models.registry.spec(n).cls.__module__.startswith("forward_models.")
]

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
# the engine corrected by data tunes the same corner of the grid
QUICK_FIT.update({f"Hybrid-{info}": QUICK_FIT["PyBullet"] for info in ("G", "GA")})
# and the ensembles are small and short: the contract is not about accuracy
QUICK_FIT.update(
    {
        f"PE-{info}": {"n_members": 2, "hidden": 16, "layers": 2, "max_epochs": 3}
        for info in ("G", "GA", "GAE")
    }
)


# What a model chose, computed from the outside by its hyperparameters and fitted
# attributes (as the evaluation did before models reported it): the twins of
# selects_hyperparameters, selected_params_ and tuned_params_.
_SELECT = {
    "bandwidth_scale": "bandwidth_scale_",
    "init_D": "init_D_",
    "bandwidth": "bandwidth_",
    "prior": "prior_",
}
_GRIDS = {
    "restitution_grid": "restitution_",
    "friction_grid": "friction_",
    "finger_friction_grid": "finger_friction_",
}


def _reference_selects(name, params):
    resolved = forward_models.registry.resolved_params(name, **params)
    if any(resolved.get(p) == "select" for p in _SELECT):
        return True
    if not all(p in resolved for p in _GRIDS):
        return False
    return any(resolved[p] is None or len(resolved[p]) > 1 for p in _GRIDS)


def _reference_selected(model):
    params = model.get_params()
    chosen = {p: float(getattr(model, a)) for p, a in _SELECT.items() if params.get(p) == "select"}
    if isinstance(model, forward_models.TunedPyBullet):
        chosen.update({p: (float(getattr(model, a)),) for p, a in _GRIDS.items()})
    return chosen


def _reference_tuned(model):
    if isinstance(model, forward_models.ModularPredictor):
        parts = {key[0]: _reference_tuned(m) for key, m in model.predictors_.items()}
        return parts if all(p is not None for p in parts.values()) else None
    if isinstance(model, forward_models.TunedPyBullet):
        return {a[:-1]: getattr(model, a) for a in _GRIDS.values()}
    return None


@pytest.mark.parametrize("name", NAMES)
def test_every_registered_predictor_keeps_the_contract(name, box_pushes):
    """check_forward_model: shapes, seeds, errors, save/load, no state change, ModelEnv."""
    params = QUICK_FIT.get(name, {})
    fitted = check_forward_model(forward_models.make(name, **params), box_pushes)
    # what the evaluation reads of a fitted model, against the twins below
    assert fitted.selects_hyperparameters == _reference_selects(name, params)
    assert fitted.selected_params_ == _reference_selected(fitted)
    assert fitted.tuned_params_ == _reference_tuned(fitted)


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


# ------------------------------------------------------------------ the checker itself
@register_model_class  # loadable (check_forward_model saves and loads), not make-able
class _Remembers(forward_models.Stationary):
    """Breaks the contract: predicting parks what it saw on the model."""

    def _step(self, object_pose, finger_pose, finger_next, obj, rng, sample):
        self.last_query_ = object_pose.copy()
        return super()._step(object_pose, finger_pose, finger_next, obj, rng, sample)

    def _rollout(self, pose0, finger, obj, n_samples, rng):
        self.calls_ = getattr(self, "calls_", 0) + 1
        return super()._rollout(pose0, finger, obj, n_samples, rng)


@register_model_class
class _ForgetsTheStart(forward_models.Stationary):
    """Breaks the contract: every row (the start included) moved by 1 mm."""

    _rollout_is_fed_back = False  # its rollouts are not those of its steps

    def _rollout(self, pose0, finger, obj, n_samples, rng):
        poses, unsupported = super()._rollout(pose0, finger, obj, n_samples, rng)
        poses = poses.copy()
        poses[..., 0] += 1e-3
        return poses, unsupported


def test_check_forward_model_catches_a_model_that_changes_when_it_predicts(box_pushes):
    with pytest.raises(AssertionError, match=r"predict_rollout changed the model: model\.calls_"):
        check_forward_model(_Remembers(), box_pushes)


def test_predict_rollout_keeps_the_start_row_whatever_the_model_returns(box_pushes):
    # the base class writes the start pose into row 0, so the check holds even here
    fitted = check_forward_model(_ForgetsTheStart(), box_pushes)
    ep = box_pushes[0]
    out = fitted.predict_rollout(ep.object_poses[0], ep.finger_poses)
    np.testing.assert_array_equal(out[0], ep.object_poses[0])
    assert np.all(out[1:, 0] != ep.object_poses[0, 0])


def test_model_state_compares_arrays_bitwise_and_finds_new_attributes():
    from forward_models.testing import model_state, state_difference

    class Holder:
        pass

    a = Holder()
    a.values = np.array([0.0, np.nan])
    before = model_state(a)
    assert state_difference(before, model_state(a)) is None  # NaN is itself, bitwise
    a.values[0] = -0.0  # == 0.0, other bits
    assert state_difference(before, model_state(a)).startswith("model.values: ('array'")
    b = Holder()
    b.cache = {}
    empty = model_state(b)
    b.cache["key"] = 1
    assert state_difference(empty, model_state(b)) == "model.cache.'key' was added"


def test_modular_reports_the_tuned_parameters_of_every_context(box_pushes, cylinder_pushes):
    from push_envs.data import PushDataset

    both = PushDataset.concatenate([box_pushes, cylinder_pushes])
    quick = {**QUICK_FIT["PyBullet"], "workers": 1}
    modular = forward_models.ModularPredictor(base="PyBullet", base_params=quick).fit(both)
    tuned = modular.tuned_params_
    assert sorted(tuned) == ["box", "cylinder"]
    assert tuned == _reference_tuned(modular)
    assert tuned["box"] == modular.predictor_for(objects.get("box")).tuned_params_
    assert modular.selected_params_ == _reference_selected(modular) == {}
    assert modular.selects_hyperparameters is _reference_selects("Modular", {"base": "PyBullet"})
    stationary = forward_models.ModularPredictor(base="Stationary").fit(both)
    assert stationary.tuned_params_ is None is _reference_tuned(stationary)


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("KDEF-GAq", {}),
        ("KDEF-GAq", {"bandwidth_scale": 0.5}),
        ("LWPR-G", {"init_D": "select"}),
        ("LWPR-G", {}),
        ("PyBullet", {}),
        ("PyBullet", {"restitution_grid": [0.25], "friction_grid": [0.5]}),
        (
            "PyBullet",
            {"restitution_grid": [0.25], "friction_grid": [0.5], "finger_friction_grid": [0.5]},
        ),
        ("Stationary", {}),
        ("Modular", {"base": "KDEF-Gq"}),
    ],
)
def test_selects_hyperparameters_is_what_the_evaluation_computes(name, params):
    model = forward_models.make(name, **params)
    assert model.selects_hyperparameters is _reference_selects(name, params)


def test_a_refit_with_the_selected_params_chooses_nothing(box_pushes):
    model = forward_models.make("KDEF-Gq").fit(box_pushes)
    assert set(model.selected_params_) == {"bandwidth_scale"}
    again = forward_models.make("KDEF-Gq", **model.selected_params_)
    assert not again.selects_hyperparameters
    assert again.fit(box_pushes).bandwidth_scale_ == model.bandwidth_scale_
    assert again.selected_params_ == {}


# ------------------------------------------------------------------ hyperparameter checks
@pytest.mark.parametrize("name", NAMES)
def test_every_hyperparameter_has_a_constraint_checked_when_built(name):
    entry = forward_models.registry.spec(name)
    constraints = entry.cls._parameter_constraints
    assert set(constraints) == set(entry.cls._param_names())
    for param in sorted(set(constraints) - set(entry.fixed)):
        with pytest.raises(ValueError, match=param):
            forward_models.make(name, **{**QUICK_FIT.get(name, {}), param: object()})


def test_a_bad_bandwidth_scale_fails_when_built_and_set_params_changes_nothing():
    with pytest.raises(ValueError, match=r"bandwidth_scale must be a number in \(0, inf\), got -1"):
        forward_models.make("KDEF-GAq", bandwidth_scale=-1)
    model = forward_models.make("KDEF-GAq", bandwidth_scale=0.5)
    with pytest.raises(ValueError, match="n_kernels must be an integer in"):
        model.set_params(bandwidth_scale=1.0, n_kernels=0)
    assert model.bandwidth_scale == 0.5 and model.n_kernels == 24  # neither was set
