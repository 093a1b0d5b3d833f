"""Tests of the LWPR forward models (LWPR-G, LWPR-GA, LWPR-GAE).

The predictor contract (fit returns self, shapes, seeding, save/load) is tested for every
registered name in ``test_contract.py``; this file tests what is particular to LWPR.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

import forward_models
from forward_models import KeptStillWarning
from forward_models.contacts import ContactConfig, heading_global_inputs, step_information
from forward_models.features import training_transitions
from forward_models.lwpr import model as lwpr_model
from forward_models.lwpr.model import LWPRModel, input_dim, lwpr_inputs, select_init_D
from forward_models.metrics import normalised_error
from push_envs import objects
from push_envs.data import PushContext, PushDataset, PushEpisode, collect

STEP = 0.002  # the object of the sliding pushes moves 2 mm along +x per step in contact
TIP = 0.015


def sliding_pushes(n: int, seed: int, obj=None) -> PushDataset:
    """Pushes of a box that slides straight along +x with the finger, 2 mm per step.

    The finger (tip-sphere centre) starts a few steps short of the box's -x face at a
    random lateral offset and height, moves along +x at 2 mm per step for 40 steps and
    then rests; from first contact on the box moves with it, without rotating.
    """
    obj = obj or objects.get("box")
    hx, _, hz = obj.half_extents
    rng = np.random.default_rng(seed)
    context = PushContext(obj=obj)
    episodes = []
    for _ in range(n):
        gap_steps = int(rng.integers(2, 8))
        contact_x = -(hx + TIP)
        moving = np.r_[np.zeros(5), np.ones(40), np.zeros(15)]
        finger_x = contact_x - gap_steps * STEP + STEP * np.r_[0.0, np.cumsum(moving)]
        finger = np.zeros((len(finger_x), 7))
        finger[:, 0] = finger_x
        finger[:, 1] = rng.uniform(-0.02, 0.02)
        finger[:, 2] = rng.uniform(0.02, 0.05)
        finger[:, 6] = 1.0
        box = np.zeros_like(finger)
        box[:, 0] = np.maximum(finger_x - contact_x, 0.0)
        box[:, 2] = hz
        box[:, 6] = 1.0
        touching = finger_x >= contact_x - 1e-12
        episodes.append(PushEpisode(finger, box, box, touching, context))
    return PushDataset(tuple(episodes))


def rollout_errors(model, test: PushDataset):
    """Normalised errors (against the true poses) of ``model`` and of Stationary."""
    pose0 = np.stack([ep.object_poses[0] for ep in test])
    finger = test.stack("finger_poses")
    true = test.stack("object_poses_true")
    stationary = forward_models.make("Stationary").fit(test)
    kw = {"obj": test.obj, "finger_poses": finger}
    return tuple(
        normalised_error(true, m.predict_rollout(pose0, finger), **kw) for m in (model, stationary)
    )


# --------------------------------------------------------------------------- inputs
@pytest.mark.parametrize(("info", "expected"), [("G", 18), ("GA", 24), ("GAE", 24 + 6 * 5)])
def test_input_dimensions_follow_table_1(info, expected, box_pushes):
    assert input_dim(info, 5) == expected
    tr = training_transitions(box_pushes[:2], info=info)
    n_points = tr.info.env_x.shape[1]
    assert lwpr_inputs(tr.info, info).shape == (len(tr.global_y), input_dim(info, n_points))
    model = LWPRModel(info=info, n_env_points=5, epochs=1).fit(box_pushes[:2])
    assert model.lwpr_.n_in == expected
    assert model.lwpr_.n_out == 6
    assert model.name == f"LWPR-{info}"


def test_inputs_are_the_euler_vectors_of_eq_5(box_pushes):
    ep = box_pushes[0]
    t = ep.first_contact + 3
    args = (ep.obj, ep.object_poses[t], ep.finger_poses[t], ep.finger_poses[t + 1])
    world = ContactConfig(global_frame="world")
    si = step_information(*args, info="GAE", config=world)
    x = lwpr_inputs(si, "GAE")
    from forward_models.parameterisation import EULER
    from push_envs.motions import body_motion
    from push_envs.poses import relative

    a, a1, b = ep.finger_poses[t], ep.finger_poses[t + 1], ep.object_poses[t]
    heading = lwpr_inputs(step_information(*args, info="GAE"), "GAE")  # the default frame
    np.testing.assert_allclose(
        heading[:18], EULER.encode(heading_global_inputs(b, a, a1)).reshape(-1), atol=1e-12
    )
    np.testing.assert_allclose(heading[18:], x[18:], atol=1e-12)
    np.testing.assert_allclose(x[:6], EULER.encode(body_motion(a, a1)), atol=1e-12)
    np.testing.assert_allclose(x[6:12], EULER.encode(relative(a, b)), atol=1e-12)
    np.testing.assert_allclose(x[12:18], EULER.encode(relative(b, [0, 0, 0, 0, 0, 0, 1.0])))
    np.testing.assert_allclose(x[18:24], EULER.encode(si.agent_x[1]), atol=1e-12)
    np.testing.assert_allclose(x[24:], EULER.encode(si.env_x).reshape(-1), atol=1e-12)


# --------------------------------------------------------------------------- learning
def test_learns_a_straight_slide_better_than_stationary():
    train, test = sliding_pushes(12, seed=0), sliding_pushes(4, seed=1)
    model = forward_models.make("LWPR-G", epochs=5).fit(train)
    learned, still = rollout_errors(model, test)
    assert learned.norm < 0.1 * still.norm, (learned, still)
    # the slide: about 2 mm along +x per step in contact, no sideways drift or turning
    pred = model.predict_rollout(test[0].object_poses[0], test[0].finger_poses)
    travel = pred[-1, :3] - pred[0, :3]
    true_travel = test[0].object_poses[-1, :3] - test[0].object_poses[0, :3]
    assert abs(travel[0] - true_travel[0]) < 0.2 * true_travel[0]
    assert np.all(np.abs(travel[1:]) < 0.01)


@pytest.mark.parametrize(
    "name",
    [n for n in forward_models.available() if forward_models.registry.spec(n).cls is LWPRModel],
)
# kept still on purpose: transfer leaves the confidence bounds of the box data
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
def test_transfer_to_another_object_runs(name, box_pushes):
    model = forward_models.make(name, epochs=1, n_env_points=4).fit(box_pushes)
    ep = box_pushes[1]
    cylinder = objects.get("cylinder")
    out = model.predict_rollout(ep.object_poses[0], ep.finger_poses, obj=cylinder)
    assert out.shape == ep.finger_poses.shape
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[0], ep.object_poses[0])


# kept still on purpose: transfer leaves the confidence bounds of the box data
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
def test_save_load_identical_with_transfer(box_pushes, tmp_path):
    model = LWPRModel(info="GAE", n_env_points=4, epochs=1, init_D=3.0).fit(box_pushes)
    model.save(tmp_path / "lwpr.npz")
    loaded = forward_models.load(tmp_path / "lwpr.npz")
    assert isinstance(loaded, LWPRModel)
    assert loaded.init_D_ == 3.0 and loaded.n_transitions_ == model.n_transitions_
    np.testing.assert_array_equal(loaded.lwpr_.num_rfs, model.lwpr_.num_rfs)
    eps = box_pushes[1:3]
    t = max(ep.first_contact for ep in eps) + 20  # the first 20 steps in contact suffice
    pose0 = np.stack([ep.object_poses[0] for ep in eps])
    finger = np.stack([ep.finger_poses[:t] for ep in eps])
    for obj in (None, objects.get("cylinder")):
        np.testing.assert_array_equal(
            loaded.predict_rollout(pose0, finger, obj=obj),
            model.predict_rollout(pose0, finger, obj=obj),
        )
    with np.load(tmp_path / "lwpr.npz", allow_pickle=False) as data:
        assert "state/lwpr.params" in data.files


def test_same_random_state_same_model_other_state_other_order(box_pushes):
    a = LWPRModel(epochs=1, random_state=4).fit(box_pushes[:3])
    b = LWPRModel(epochs=1, random_state=4).fit(box_pushes[:3])
    c = LWPRModel(epochs=1, random_state=5).fit(box_pushes[:3])
    x = a.lwpr_.to_arrays()
    for key, value in b.lwpr_.to_arrays().items():
        np.testing.assert_array_equal(value, x[key])
    assert any(
        v.shape != x[k].shape or not np.array_equal(v, x[k]) for k, v in c.lwpr_.to_arrays().items()
    )


def _three_states(box_pushes):
    """A model fitted on two pushes, and three copies of one in-contact state ``(3, 7)``."""
    model = LWPRModel(epochs=1).fit(box_pushes[:2])
    ep = box_pushes[0]
    t = ep.first_contact + 2
    b = np.repeat(ep.object_poses[t][None], 3, axis=0)
    a = np.repeat(ep.finger_poses[t][None], 3, axis=0)
    a1 = np.repeat(ep.finger_poses[t + 1][None], 3, axis=0)
    return model, ep, b, a, a1


@pytest.mark.parametrize("confidence_limit", [2.0, None])  # predict_conf, predict
def test_non_finite_features_never_reach_lwpr(box_pushes, monkeypatch, confidence_limit):
    model, ep, b, a, a1 = _three_states(box_pushes)
    model.set_params(confidence_limit=confidence_limit)
    good = model._features(ep.obj, b, a, a1)
    bad = good.copy()
    bad[1, 4] = np.nan  # as a degenerate contact frame or Euler decode would give
    monkeypatch.setattr(model, "_features", lambda *args: bad)
    seen = []
    for method in ("predict", "predict_conf"):
        original = getattr(model.lwpr_, method)
        monkeypatch.setattr(model.lwpr_, method, lambda X, f=original: seen.append(X) or f(X))
    out, still = model._step(b, a, a1, ep.obj, np.random.default_rng(0), False)
    assert len(seen) == 1 and len(seen[0]) == 2  # the two finite rows, in one call
    assert np.isfinite(seen[0]).all()
    np.testing.assert_allclose(out[1], b[1], atol=1e-12)  # no information: no motion
    assert np.all(np.isfinite(out))
    assert still[1]  # and counted as kept still


def test_steps_beyond_the_confidence_limit_keep_the_object_still(box_pushes, monkeypatch):
    model, ep, b, a, a1 = _three_states(box_pushes)
    motion = np.tile([0.01, 0.0, 0.0, 0.0, 0.0, 0.1], (3, 1))
    spread = model.lwpr_.norm_out
    bound = np.tile(0.5 * spread, (3, 1))
    bound[1, 4] = 2.5 * spread[4]  # one output of one row less certain than 2 spreads
    monkeypatch.setattr(model.lwpr_, "predict_conf", lambda X: (motion[: len(X)].copy(), bound))
    monkeypatch.setattr(model.lwpr_, "predict", lambda X: motion[: len(X)].copy())
    with pytest.warns(KeptStillWarning, match="1 predicted step.*confidence bound over 2.0"):
        out = model.predict_step(b, a, a1, obj=ep.obj)
    np.testing.assert_allclose(out[1], b[1], atol=1e-12)  # untrusted: no motion
    for i in (0, 2):
        assert np.linalg.norm(out[i, :3] - b[i, :3]) == pytest.approx(0.01)
    model.set_params(confidence_limit=3.0)  # now every row is within the limit
    moved = model.predict_step(b, a, a1, obj=ep.obj)
    assert np.linalg.norm(moved[1, :3] - b[1, :3]) == pytest.approx(0.01)
    model.set_params(confidence_limit=None)  # predict() alone, every step trusted
    np.testing.assert_allclose(model.predict_step(b, a, a1, obj=ep.obj), moved, atol=1e-12)


# --------------------------------------------------------------------------- parameters
def test_bad_hyperparameters_raise_when_built_set_or_fitted(box_pushes):
    cases = [
        ({"info": "GX"}, "info"),
        ({"init_D": 0.0}, "init_D"),
        ({"init_D": "best"}, "init_D"),
        ({"init_D_candidates": ()}, "init_D_candidates"),
        ({"init_D_candidates": (0.5, -1.0)}, "init_D_candidates"),
        ({"init_D_candidates": (0.5, float("nan"))}, "init_D_candidates"),
        ({"init_D_candidates": "0.5"}, "init_D_candidates"),
        ({"epochs": 0}, "epochs"),
        ({"n_env_points": 0}, "n_env_points"),
        ({"confidence_limit": 0.0}, "confidence_limit"),
        ({"confidence_limit": "high"}, "confidence_limit"),
        ({"lwpr_kwargs": {"norm_in": 1.0}}, "lwpr_kwargs may not set"),
        ({"lwpr_kwargs": {"not_an_lwpr_argument": 1.0}}, "not_an_lwpr_argument"),
    ]
    for params, match in cases:
        with pytest.raises(ValueError, match=match):
            LWPRModel(**params)
        model = LWPRModel()
        with pytest.raises(ValueError, match=match):
            model.set_params(**params)
        assert model.get_params() == LWPRModel().get_params()  # a refused value is not set
        for name, value in params.items():
            setattr(model, name, value)  # assigned directly: fit still checks
        with pytest.raises(ValueError, match=match):
            model.fit(box_pushes[:1])
    assert LWPRModel(init_D="select").get_params()["init_D"] == "select"  # stored unchanged


def test_variant_names_refuse_another_information_set():
    assert forward_models.make("LWPR-GA").info == "GA"
    assert forward_models.make("LWPR-GAE", info="GAE").info == "GAE"
    with pytest.raises(ValueError, match="LWPR-G uses info='G'"):
        forward_models.make("LWPR-G", info="GA")


def test_lwpr_kwargs_reach_the_regressor(box_pushes):
    model = LWPRModel(epochs=1, lwpr_kwargs={"penalty": 1e-3, "w_gen": 0.2}).fit(box_pushes[:1])
    assert model.lwpr_.penalty == 1e-3 and model.lwpr_.w_gen == 0.2


def test_select_init_D_scores_every_candidate(box_pushes, monkeypatch):
    best, scores, _ = select_init_D(
        box_pushes[:4], box_pushes[4:], info="G", candidates=(1.0, 6.0), epochs=1
    )
    assert set(scores) == {1.0, 6.0}
    assert best == min(scores, key=scores.get)
    assert all(np.isfinite(v) for v in scores.values())
    monkeypatch.setattr(lwpr_model, "INIT_D_CANDIDATES", (1.0, 6.0))
    model = LWPRModel(init_D="select", epochs=1, select_fraction=0.34).fit(box_pushes)
    assert model.init_D_ in (1.0, 6.0)
    assert model.get_params()["init_D"] == "select"
    with pytest.raises(ValueError, match="hold out"):
        LWPRModel(init_D="select", epochs=1, select_fraction=0.1).fit(box_pushes[:2])


def test_init_D_candidates_are_the_grid_selected_from(box_pushes, monkeypatch):
    tried = []
    real_fit = LWPRModel.fit

    def spy(self, dataset):
        tried.append(self.init_D)
        return real_fit(self, dataset)

    monkeypatch.setattr(LWPRModel, "fit", spy)
    model = LWPRModel(init_D="select", init_D_candidates=[2.0, 0.3], epochs=1, select_fraction=0.34)
    model.fit(box_pushes)
    # the outer fit (which then goes on with the choice), and one per candidate in order
    assert tried == ["select", 2.0, 0.3]
    assert model.init_D_ in (2.0, 0.3)
    assert model.get_params()["init_D_candidates"] == [2.0, 0.3]


# --------------------------------------------------------------------------- quality
P1_CACHE = Path(tempfile.gettempdir()) / "push_forward_models"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2024, 0])  # 0: the paper preset of `python -m evaluation run`
def test_p1_box_realistic_lwpr_g_halves_stationary_error(seed):
    """P1 on the box with realistic data: 400 training pushes, 50 test pushes."""
    P1_CACHE.mkdir(parents=True, exist_ok=True)
    data = collect(
        "PushBox-v0", 450, seed=seed, path=P1_CACHE / f"box_realistic_{seed}.h5", workers=2,
        progress=False, reality="realistic",
    )  # fmt: skip
    train, test = data.split(400)
    model = forward_models.make("LWPR-G").fit(train)
    learned, still = rollout_errors(model, test)
    print(f"LWPR-G: {learned}\nStationary: {still}")
    assert learned.norm < 0.5 * still.norm, (learned, still)
