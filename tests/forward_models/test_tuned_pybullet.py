"""The tuned-PyBullet baseline: same simulator as the envs, grid search, transfer, storage.

The fast tests use the session's 6 ideal box pushes (``box_pushes``, seed 7: sliding and
rotating pushes, no topple). Sliding pushes never hit anything faster than Bullet's
restitution velocity threshold (0.2 m/s), so restitution has no effect on them: the grid
errors tie exactly along the restitution axis and only the two frictions are identifiable
there. Restitution needs toppling pushes: the slow full-grid oracle test.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import forward_models
from forward_models.metrics import normalised_error
from forward_models.tuned_pybullet import TunedPyBullet
from push_envs import objects
from push_envs import simulation as sim
from push_envs.data import PushContext, PushDataset, PushEpisode, collect
from push_envs.geometry import ConvexPart
from push_envs.meshes import MESH_FOLDER_ENV
from push_envs.objects import ObjectSpec
from push_envs.poses import normalise_quaternions
from push_envs.scene import FINGER_TIP_RADIUS, PhysicalObject, PushScene
from push_envs.simulation import (
    approach_step,
    check_buildable,
    shared_scene,
    simulate_push,
    simulate_rollout,
    start_pose,
)
from push_envs.terrain import Terrain

BOX = objects.get("box")  # truth: restitution 0.1875, friction 0.3125, finger friction 0.5
TRUE_PHYSICS = PhysicalObject(
    friction=BOX.friction, finger_friction=BOX.finger_friction, restitution=BOX.restitution
)
SMALL_GRID = {  # 2 x 2 x 2 around the truth; the truth is not first on the friction axes
    "restitution_grid": [0.1875, 0.375],
    "friction_grid": [0.25, 0.3125],
    "finger_friction_grid": [0.3125, 0.5],
}


def _truth_only(**kwargs) -> TunedPyBullet:
    return TunedPyBullet(
        restitution_grid=[BOX.restitution],
        friction_grid=[BOX.friction],
        finger_friction_grid=[BOX.finger_friction],
        **{"max_tuning_pushes": 1, "workers": 1, **kwargs},
    )


def _as_predicted(rollout, pose0):
    """What ``predict_rollout`` makes of a rollout: unit quaternions, row 0 the input."""
    out = normalise_quaternions(rollout)
    out[..., 0, :] = pose0
    return out


def _inputs(dataset):
    return np.stack([e.object_poses[0] for e in dataset]), dataset.stack("finger_poses")


@pytest.fixture(scope="module")
def tuned(box_pushes) -> TunedPyBullet:
    """The small-grid oracle: tuned on 4 of the 6 ideal box pushes with 2 workers."""
    return TunedPyBullet(**SMALL_GRID, max_tuning_pushes=4, workers=2, random_state=0).fit(
        box_pushes
    )


# --------------------------------------------------------------------- registry
def test_registered_as_pybullet_with_table_2_defaults():
    model = forward_models.make("PyBullet")
    assert isinstance(model, TunedPyBullet) and model.name == "PyBullet"
    assert forward_models.TunedPyBullet is TunedPyBullet
    e, mu_t, mu_f = model._validated_grids()
    np.testing.assert_array_equal(e, [0.125, 0.1875, 0.25, 0.375, 0.5])
    np.testing.assert_array_equal(mu_t, [0.25, 0.3125, 0.5, 0.75, 1.0])
    np.testing.assert_array_equal(mu_f, mu_t)
    assert model.max_tuning_pushes == 50 and model.workers is None


# --------------------------------------------------------------------- the same simulator
def test_started_as_the_env_starts_it_is_bitwise_the_recorded_truth(box_pushes):
    # nominal rest pose, settling, the planned finger targets: exactly what the env does
    scene = shared_scene("flat", 20)
    for ep in box_pushes[:2]:
        out = simulate_push(scene, BOX, BOX.rest_pose(), ep.push.finger_positions, TRUE_PHYSICS)
        np.testing.assert_array_equal(out, ep.object_poses_true)


def test_rollout_from_recorded_inputs_is_close_to_the_truth(box_pushes):
    # Not bitwise: the recorded finger positions trail the env's motor targets by ~15 um
    # and re-creating the object at its settled pose drops its micro-velocities; sliding
    # and rotating contacts amplify that to at most a few millimetres (docs/design-notes.md,
    # "Simulation: determinism and the floor from recorded inputs").
    model = _truth_only().fit(box_pushes)
    pose0, finger = _inputs(box_pushes)
    true = box_pushes.stack("object_poses_true")
    pred = model.predict_rollout(pose0, finger)
    start_gap = np.abs(pred[:, 1] - true[:, 1])[:, :3].max()
    assert start_gap < 1e-4  # after settling again, before contact: within 0.1 mm
    assert np.abs(pred - true)[..., :3].max() < 5e-3
    result = normalised_error(true, pred, obj=BOX, finger_poses=finger)
    assert np.median(result.per_push_norm) < 0.01
    assert result.norm < 0.02
    assert result.penetration_fraction == 0.0


def test_resting_object_is_not_simulated_while_the_finger_is_away(monkeypatch):
    """A finger that pushes, pulls back out of reach, waits, and pushes again."""
    scene = shared_scene("flat", 20)
    pose0 = BOX.rest_pose()
    x_face = -BOX.half_extents[0] - FINGER_TIP_RADIUS
    x = np.r_[
        np.linspace(x_face - 0.01, x_face + 0.02, 16),  # approach and push 2 cm
        np.linspace(x_face + 0.02, x_face - 0.05, 10),  # back off 7 cm
        np.full(30, x_face - 0.05),  # wait
        np.linspace(x_face - 0.05, x_face + 0.03, 24),  # come back and push again
    ]
    finger = np.tile([0.0, 0.0, 0.03, 0, 0, 0, 1.0], (len(x), 1))
    finger[:, 0] = x
    calls = {"n": 0}
    step = scene.step

    def counted(target):
        calls["n"] += 1
        step(target)

    monkeypatch.setattr(scene, "step", counted)
    full = simulate_push(scene, BOX, pose0, finger, TRUE_PHYSICS)
    n_full, calls["n"] = calls["n"], 0
    skipped = simulate_push(scene, BOX, pose0, finger, TRUE_PHYSICS, skip_rest=True)
    assert calls["n"] < n_full - 20  # most of the wait (and the retreat) is not simulated
    assert np.abs(skipped - full)[:, :3].max() < 1e-3
    assert np.linalg.norm(full[-1, :2] - full[30, :2]) > 0.01  # the second push moved it


def test_simulation_starts_just_before_the_finger_arrives(box_pushes):
    scene = shared_scene("flat", 20)
    for ep in box_pushes[:3]:
        pose0 = ep.object_poses[0]
        s = approach_step(BOX, pose0, ep.finger_poses)
        assert 10 < s < ep.first_contact  # the still second and most of the approach
        out = simulate_rollout(scene, BOX, pose0, ep.finger_poses, TRUE_PHYSICS)
        np.testing.assert_array_equal(out[: s + 1], np.broadcast_to(pose0, (s + 1, 7)))
        # the object rests until then: starting at s or at 0 agrees when the push begins
        full = simulate_push(scene, BOX, pose0, ep.finger_poses, TRUE_PHYSICS)
        assert np.abs(out[s + 1, :3] - full[s + 1, :3]).max() < 1e-4
    # a finger that never comes close: nothing is simulated, the object stays put
    far = np.tile([-0.3, 0.0, 0.03, 0, 0, 0, 1.0], (30, 1))
    far[:, 1] = np.linspace(0.0, 0.1, 30)
    assert approach_step(BOX, BOX.rest_pose(), far) == 29
    np.testing.assert_array_equal(
        simulate_rollout(scene, BOX, BOX.rest_pose(), far),
        np.broadcast_to(BOX.rest_pose(), (30, 7)),
    )


def test_deterministic_and_batch_independent(tuned, box_pushes):
    pose0, finger = _inputs(box_pushes[:2])
    a = tuned.predict_rollout(pose0, finger)
    # the process's scene simulates something else in between
    tuned.predict_rollout(pose0[0], finger[0], obj=objects.get("cylinder"))
    b = tuned.predict_rollout(pose0, finger)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(tuned.predict_rollout(pose0[1], finger[1]), a[1])
    again = TunedPyBullet(**tuned.get_params()).fit(box_pushes)
    np.testing.assert_array_equal(again.grid_errors_, tuned.grid_errors_)


def test_predict_step_starts_from_rest(tuned, box_pushes):
    ep = box_pushes[0]
    t = ep.first_contact + 10
    b, a, a1 = ep.object_poses_true[t], ep.finger_poses[t], ep.finger_poses[t + 1]
    one = tuned.predict_step(b, a, a1)
    assert one.shape == (7,)
    moved = one[:3] - b[:3]
    assert 0 < moved @ (a1[:3] - a[:3]) and np.linalg.norm(moved) < 0.01  # pushed along
    both = tuned.predict_step(np.stack([b, b]), np.stack([a, a]), np.stack([a1, a1]))
    np.testing.assert_array_equal(both, np.stack([one, one]))


# --------------------------------------------------------------------- the initial pose
@pytest.mark.parametrize("name", ["box", "polyflap"])
def test_noisy_start_inside_the_table_does_not_explode(name):
    # a tracked start (realistic profile): 3 mm into the table and tilted by 1 degree
    obj = objects.get(name)
    rest = obj.rest_pose()
    noisy = rest.copy()
    noisy[:2] += [0.002, -0.001]
    noisy[2] -= 0.003
    noisy[3:] = (
        Rotation.from_euler("xy", [1.0, -0.5], degrees=True) * Rotation.from_quat(rest[3:])
    ).as_quat()
    lifted = start_pose(obj, noisy, Terrain("flat"))
    assert lifted[2] > noisy[2]
    lowest = (Rotation.from_quat(lifted[3:]).apply(obj.vertices) + lifted[:3])[:, 2].min()
    assert abs(lowest) < 1e-9  # just touching
    np.testing.assert_array_equal(start_pose(obj, rest, Terrain("flat")), rest)  # no-op

    finger = np.tile([-0.2, 0.0, 0.03, 0, 0, 0, 1.0], (20, 1))  # far away: nothing touches
    scene = shared_scene("flat", 20)
    out = simulate_push(scene, obj, noisy, finger, PhysicalObject())
    # it came to rest on its face where it was observed: no jump, no flight
    assert np.all(np.abs(out[:, :2] - noisy[:2]) < 2e-3)
    assert np.all(np.abs(out[:, 2] - rest[2]) < 1e-3)
    upright = np.abs(Rotation.from_quat(out[:, 3:]).apply([0, 0, 1])[:, 2])
    rest_up = abs(Rotation.from_quat(rest[3:]).apply([0, 0, 1])[2])
    np.testing.assert_allclose(upright, rest_up, atol=1e-3)


# --------------------------------------------------------------------- the grid search
def test_small_grid_oracle_recovers_the_frictions(tuned, box_pushes):
    assert tuned.grid_errors_.shape == (2, 2, 2)
    assert (tuned.friction_, tuned.finger_friction_) == (BOX.friction, BOX.finger_friction)
    # no impact in these pushes: restitution is unidentifiable (exact ties, first wins)
    np.testing.assert_array_equal(tuned.grid_errors_[0], tuned.grid_errors_[1])
    assert tuned.restitution_ == 0.1875
    assert len(tuned.tuning_indices_) == 4
    held_out = box_pushes.subset(sorted(set(range(6)) - set(tuned.tuning_indices_.tolist())))
    pose0, finger = _inputs(held_out)
    pred = tuned.predict_rollout(pose0, finger)
    # what the tuned model simulates is the truth's physics
    scene = shared_scene("flat", 20)
    reference = [
        simulate_rollout(scene, BOX, p, f, TRUE_PHYSICS) for p, f in zip(pose0, finger, strict=True)
    ]
    np.testing.assert_array_equal(pred, _as_predicted(np.stack(reference), pose0))
    result = normalised_error(held_out.stack("object_poses"), pred, obj=BOX, finger_poses=finger)
    assert result.norm <= 0.02  # the simulator's own floor from recorded inputs (see above)


def test_workers_do_not_change_the_grid(box_pushes):
    grid = {**SMALL_GRID, "restitution_grid": [0.25], "max_tuning_pushes": 2}
    serial = TunedPyBullet(**grid, workers=1).fit(box_pushes)
    parallel = TunedPyBullet(**grid, workers=2).fit(box_pushes)
    np.testing.assert_array_equal(serial.grid_errors_, parallel.grid_errors_)
    assert serial.grid_errors_.shape == (1, 2, 2)
    assert np.all(np.isfinite(serial.grid_errors_))


_GRID_SCRIPT = """
import glob, json, multiprocessing as mp, os, sys, tempfile
from forward_models.tuned_pybullet import TunedPyBullet
from push_envs.data import collect
pushes = collect("PushBox-v0", 2, seed=7, progress=False)  # box_pushes[:2]
if sys.argv[1] == "spawn":  # the branch the tuning takes where there is no fork
    mp.get_all_start_methods = lambda: ["spawn"]
model = TunedPyBullet(**json.loads(sys.argv[2])).fit(pushes)
folders = glob.glob(os.path.join(tempfile.gettempdir(), "push_envs_*"))
print(json.dumps({"folders": len(folders), "errors": model.grid_errors_.ravel().tolist()}))
"""


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_grid_search_workers_leave_no_mesh_folder(method, box_pushes, tmp_path):
    """2 worker processes, a 1 x 2 x 1 grid, 2 pushes, in a process tree of its own."""
    grid = {**SMALL_GRID, "restitution_grid": [0.25], "finger_friction_grid": [0.5]}
    grid.update(max_tuning_pushes=2, workers=2)
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    env.pop(MESH_FOLDER_ENV, None)
    done = subprocess.run(
        [sys.executable, "-c", _GRID_SCRIPT, method, json.dumps(grid)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["folders"] == 1  # the parent's, shared by its workers
    assert sorted(p.name for p in tmp_path.glob("push_envs_*")) == []  # gone with the parent
    serial = TunedPyBullet(**{**grid, "workers": 1}).fit(box_pushes.subset([0, 1]))
    np.testing.assert_array_equal(report["errors"], serial.grid_errors_.ravel())


@pytest.mark.slow
def test_full_table_2_grid_oracle():
    """125 combinations x 50 ideal box pushes (~5 minutes on 2 idle cores)."""
    ds = collect("PushBox-v0", 70, seed=101, progress=False, workers=2)
    train, test = ds.split(50)
    model = TunedPyBullet(max_tuning_pushes=50).fit(train)
    assert model.grid_errors_.shape == (5, 5, 5)
    assert np.all(np.isfinite(model.grid_errors_))
    assert (model.friction_, model.finger_friction_) == (BOX.friction, BOX.finger_friction)
    # restitution acts in topples only, whose landings are chaotic: the truth ties with
    # the choice to within that noise (measured: 0.125 chosen, 0.0198 against 0.0208)
    i, j, k = (
        list(grid).index(value)
        for grid, value in zip(
            (model.restitution_grid_, model.friction_grid_, model.finger_friction_grid_),
            (BOX.restitution, BOX.friction, BOX.finger_friction),
            strict=True,
        )
    )
    assert model.grid_errors_[i, j, k] - model.grid_errors_.min() < 0.003
    assert model.grid_errors_[i, j, k] < 0.03
    pose0, finger = _inputs(test)
    pred = model.predict_rollout(pose0, finger)
    result = normalised_error(test.stack("object_poses"), pred, obj=BOX, finger_poses=finger)
    assert np.median(result.per_push_norm) <= 0.01
    assert result.norm <= 0.03  # topples are chaotic even for the exact simulator


# --------------------------------------------------------------------- transfer, terrain
def test_transfer_to_another_object_uses_the_tuned_parameters(tuned, box_pushes, cylinder_pushes):
    cylinder = cylinder_pushes.obj
    ep = cylinder_pushes[0]
    out = tuned.predict_rollout(ep.object_poses[0], ep.finger_poses, obj=cylinder)
    assert out.shape == ep.finger_poses.shape and np.all(np.isfinite(out))
    assert np.linalg.norm(out[-1, :2] - out[0, :2]) > 0.02  # it was pushed
    scene = shared_scene("flat", 20)
    twin = simulate_rollout(scene, cylinder, ep.object_poses[0], ep.finger_poses, tuned.physical_)
    np.testing.assert_array_equal(out, _as_predicted(twin, ep.object_poses[0]))
    # other tuned values give another prediction: the tuned ones are what is simulated
    slippery = TunedPyBullet(
        restitution_grid=[0.25],
        friction_grid=[0.75],
        finger_friction_grid=[1.0],
        max_tuning_pushes=1,
        workers=1,
    ).fit(box_pushes)
    other = slippery.predict_rollout(ep.object_poses[0], ep.finger_poses, obj=cylinder)
    assert np.abs(other - out).max() > 1e-3


def test_uses_the_terrain_it_was_fitted_on(box_pushes):
    # a short stretch of a flat push around first contact, relabelled as recorded on the
    # uneven terrain: enough to fit on (no collection needed) and to tell the grounds apart
    ep = box_pushes[0]
    window = slice(ep.first_contact - 3, ep.first_contact + 8)
    context = PushContext(obj=BOX, reality="ideal", terrain="uneven")
    short = PushEpisode(
        finger_poses=ep.finger_poses[window],
        object_poses=ep.object_poses[window],
        object_poses_true=ep.object_poses_true[window],
        contacts=ep.contacts[window],
        context=context,
    )
    model = _truth_only().fit(PushDataset((short,)))
    assert model.terrain_.name == "uneven"
    pred = model.predict_rollout(short.object_poses[0], short.finger_poses)
    scene = shared_scene("uneven", 20)
    twin = simulate_rollout(scene, BOX, short.object_poses[0], short.finger_poses, TRUE_PHYSICS)
    np.testing.assert_array_equal(pred, _as_predicted(twin, short.object_poses[0]))
    flat = shared_scene("flat", 20)
    on_flat = simulate_rollout(flat, BOX, short.object_poses[0], short.finger_poses, TRUE_PHYSICS)
    assert np.abs(on_flat - twin).max() > 1e-6


# --------------------------------------------------------------------- bad input
def _bad_objects():
    p = BOX.parts[0]
    nan = p.vertices.copy()
    nan[0, 0] = np.nan
    return {
        "nan vertex": ObjectSpec("bad", (ConvexPart(nan, p.faces, p.planes),), mass=0.2),
        "three vertices": ObjectSpec(
            "bad", (ConvexPart(p.vertices[:3], np.array([[0, 1, 2]]), p.planes),), mass=0.2
        ),
        "flat part": ObjectSpec(
            "bad",
            (ConvexPart(p.vertices * [1, 1, 0], p.faces, p.planes),),
            mass=0.2,
        ),
    }


@pytest.fixture
def no_simulation(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("a simulation started before the input was validated")

    # the batch helpers check the object, then simulate through these
    for name in ("simulate_push", "simulate_rollout"):
        monkeypatch.setattr(sim, name, forbidden)
    monkeypatch.setattr(PushScene, "step", forbidden)


@pytest.mark.parametrize("case", ["nan vertex", "three vertices", "flat part"])
def test_object_the_engine_cannot_build(case, tuned, box_pushes, no_simulation):
    bad = _bad_objects()[case]
    ep = box_pushes[0]
    with pytest.raises(ValueError, match="PyBullet cannot build object 'bad'"):
        tuned.predict_rollout(ep.object_poses[0], ep.finger_poses, obj=bad)
    with pytest.raises(ValueError, match="cannot build"):
        check_buildable(bad)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"friction_grid": [0.25, -0.5]}, r"friction_grid holds non-physical values \[-0.5\]"),
        ({"friction_grid": [0.0]}, r"friction_grid .* must be positive"),
        ({"finger_friction_grid": [-0.1]}, r"finger_friction_grid holds non-physical"),
        ({"finger_friction_grid": [20.0]}, r"clamps"),
        ({"restitution_grid": [0.25, 1.5]}, r"restitution_grid holds non-physical values \[1.5\]"),
        ({"restitution_grid": [-0.1]}, r"between 0 and 1"),
        ({"restitution_grid": [float("nan")]}, r"non-physical"),
        ({"restitution_grid": []}, r"restitution_grid must be a non-empty"),
        ({"friction_grid": [[0.25, 0.5]]}, r"1-D"),
        ({"finger_friction_grid": "0.5"}, r"sequence of numbers"),
        ({"finger_friction_grid": ["a"]}, r"sequence of numbers"),
        ({"max_tuning_pushes": 0}, r"max_tuning_pushes must be an integer in \[1, inf\)"),
        ({"workers": 0}, r"workers must be an integer in \[1, inf\)"),
        ({"workers": True}, r"workers must be an integer"),
        ({"solver_iterations": 2.5}, r"solver_iterations must be an integer"),
    ],
)
def test_bad_hyperparameters_fail_before_simulating(params, match, box_pushes, no_simulation):
    with pytest.raises(ValueError, match=match):
        TunedPyBullet(**params)
    model = TunedPyBullet()
    for name, value in params.items():
        setattr(model, name, value)  # assigned directly: fit still checks, first
    with pytest.raises(ValueError, match=match):
        model.fit(box_pushes)
    assert not model.is_fitted


def test_pushes_that_never_touch_cannot_tune(box_pushes, no_simulation):
    ep = box_pushes[0]
    before = slice(0, ep.first_contact - 2)  # the finger still approaching
    untouched = PushEpisode(
        finger_poses=ep.finger_poses[before],
        object_poses=ep.object_poses[before],
        object_poses_true=ep.object_poses_true[before],
        contacts=ep.contacts[before],
        context=ep.context,
    )
    with pytest.raises(ValueError, match="none of the 1 tuning pushes touches the object"):
        _truth_only().fit(PushDataset((untouched,)))


# --------------------------------------------------------------------- storage
def test_save_load_identical(tuned, box_pushes, tmp_path):
    path = tmp_path / "pybullet.npz"
    tuned.save(path)
    with np.load(path, allow_pickle=False) as data:  # plain arrays only
        assert "state/grid_errors" in data.files
    loaded = forward_models.load(path)
    assert isinstance(loaded, TunedPyBullet) and loaded.get_params() == tuned.get_params()
    for attr in (
        "grid_errors_",
        "restitution_grid_",
        "friction_grid_",
        "finger_friction_grid_",
        "tuning_indices_",
    ):
        np.testing.assert_array_equal(getattr(loaded, attr), getattr(tuned, attr))
    assert (loaded.restitution_, loaded.friction_, loaded.finger_friction_) == (
        tuned.restitution_,
        tuned.friction_,
        tuned.finger_friction_,
    )
    pose0, finger = _inputs(box_pushes[:2])
    np.testing.assert_array_equal(
        loaded.predict_rollout(pose0, finger), tuned.predict_rollout(pose0, finger)
    )
