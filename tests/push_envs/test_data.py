"""Tests of push_envs.data: containers, HDF5 storage, collection, resumption, Minari.

References: a hand-written env loop (``reset(seed)`` then the planned actions) for what
a collected push must hold, fresh uninterrupted collections for what resumed ones must
equal, and the file itself (read with h5py) for what an interruption leaves behind.
"""

from __future__ import annotations

import importlib
import json
import re
from pathlib import Path

import gymnasium as gym
import h5py
import minari
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from push_envs import ConePushPolicy, objects
from push_envs.data import (
    DatasetFileError,
    PushContext,
    PushDataset,
    PushEpisode,
    collect,
    episode_seeds,
    record_push,
)

# the module (push_envs.data.collect the attribute is the function of the same name)
collect_module = importlib.import_module("push_envs.data.collect")
BOX = "push_envs/PushBox-v0"
ARRAY_FIELDS = ("finger_poses", "object_poses", "object_poses_true", "contacts")


def assert_same_episode(a: PushEpisode, b: PushEpisode) -> None:
    for name in ARRAY_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert a.seed == b.seed
    assert a.object_table_friction == b.object_table_friction
    assert (a.push is None) == (b.push is None)
    if a.push is not None:
        assert a.push.to_dict() == b.push.to_dict()
        np.testing.assert_array_equal(a.push.actions, b.push.actions)
    assert a.context.settings() == b.context.settings()
    assert_same_object(a.obj, b.obj)


def assert_same_object(a, b) -> None:
    x, y = a.to_arrays(), b.to_arrays()
    assert set(x) == set(y)
    for key in x:
        assert np.array_equal(x[key], y[key]), key


def assert_same_dataset(a: PushDataset, b: PushDataset) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert_same_episode(x, y)


def manual_push(env_id: str, seed: int, **env_kwargs) -> dict[str, np.ndarray]:
    """The reference: a plain env loop over the planned displacements."""
    env = gym.make(env_id, **env_kwargs)
    obs, info = env.reset(seed=seed)
    rows, true, contacts = [obs], [info["object_pose_true"]], [info["contact"]]
    friction = info["object_table_friction"]
    for action in env.unwrapped.push.actions:
        obs, _, _, _, info = env.step(action)
        rows.append(obs)
        true.append(info["object_pose_true"])
        contacts.append(info["contact"])
    push = env.unwrapped.push
    env.close()
    obs_a = np.array(rows)
    return {
        "finger_poses": obs_a[:, :7],
        "object_poses": obs_a[:, 7:],
        "object_poses_true": np.array(true),
        "contacts": np.array(contacts),
        "friction": friction,
        "push": push,
    }


@pytest.fixture(scope="module")
def realistic_box() -> PushDataset:
    return collect(BOX, 3, seed=0, progress=False, reality="realistic", push_side="any")


@pytest.fixture(scope="module")
def cylinder() -> PushDataset:
    return collect("PushCylinder-v0", 2, seed=1, progress=False)


# ---------------------------------------------------------------------- episodes
def test_collected_episode_holds_what_the_env_produced(realistic_box: PushDataset) -> None:
    seeds = episode_seeds(0, 3)
    for i, ep in enumerate(realistic_box):
        ref = manual_push(BOX, seeds[i], reality="realistic", push_side="any")
        assert ep.n_steps == 150
        assert ep.finger_poses.shape == ep.object_poses.shape == ep.object_poses_true.shape
        assert ep.finger_poses.shape == (151, 7) and ep.contacts.shape == (151,)
        assert ep.contacts.dtype == bool
        for name in ARRAY_FIELDS:
            assert np.array_equal(getattr(ep, name), ref[name]), name
        assert ep.seed == seeds[i]
        assert ep.object_table_friction == ref["friction"]
        assert ep.push.to_dict() == ref["push"].to_dict()
        # realistic: the observation is noisy, the truth is kept beside it
        assert not np.array_equal(ep.object_poses, ep.object_poses_true)
        first = ep.first_contact
        assert first is not None and ep.contacts[first] and not ep.contacts[:first].any()
    assert realistic_box.settings == {
        "env_id": BOX,
        "object": "box",
        "reality": "realistic",
        "push_side": "any",
        "terrain": "flat",
        "orientation": None,
    }
    assert realistic_box.obj is objects.get("box")
    assert len(realistic_box.episodes) == 3 and realistic_box.episodes[0] is realistic_box[0]


def test_episode_seeds_do_not_depend_on_the_count() -> None:
    assert episode_seeds(7, 3) == episode_seeds(7, 10)[:3]
    assert len(set(episode_seeds(7, 50))) == 50
    assert episode_seeds(7, 3) != episode_seeds(8, 3)


def _episode(**overrides) -> PushEpisode:
    t = 5
    pose = np.tile([0.0, 0.0, 0.06, 0.0, 0.0, 0.0, 1.0], (t + 1, 1))
    fields = {
        "finger_poses": pose.copy(),
        "object_poses": pose.copy(),
        "object_poses_true": pose.copy(),
        "contacts": np.zeros(t + 1, bool),
        "context": PushContext(obj=objects.get("box")),
    }
    fields.update(overrides)
    return PushEpisode(**fields)


def _bad(value: float, row: int = 2, col: int = 0) -> np.ndarray:
    pose = np.tile([0.0, 0.0, 0.06, 0.0, 0.0, 0.0, 1.0], (6, 1))
    pose[row, col] = value
    return pose


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"finger_poses": _bad(np.nan)}, "finger_poses.*NaN"),
        ({"object_poses": _bad(np.inf, col=1)}, "object_poses.*NaN or infinite"),
        ({"object_poses_true": _bad(np.nan, col=5)}, "object_poses_true"),
        ({"object_poses": np.zeros((6, 6))}, r"shape \(6, 6\)"),
        ({"finger_poses": np.zeros(7)}, "finger_poses has shape"),
        ({"object_poses": np.tile([0, 0, 0, 0, 0, 0, 1.0], (4, 1))}, "length"),
        ({"contacts": np.zeros(5, bool)}, "length"),
        ({"object_poses": _bad(2.0, col=6)}, "unit"),
    ],
    ids=["nan", "inf", "nan-true", "6-columns", "1-d", "short-poses", "short-contacts", "quat"],
)
def test_episode_validation(overrides: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _episode(**overrides)


def test_episode_needs_two_steps_and_is_read_only() -> None:
    one = np.array([[0.0, 0.0, 0.06, 0.0, 0.0, 0.0, 1.0]])
    with pytest.raises(ValueError):
        _episode(finger_poses=one, object_poses=one, object_poses_true=one, contacts=[False])
    ep = _episode()
    with pytest.raises(ValueError):
        ep.object_poses[0, 0] = 1.0
    with pytest.raises(ValueError, match="PushEpisode"):
        PushDataset((ep, "not an episode"))


# ---------------------------------------------------------------------- datasets
def test_subset_slices_and_masks(realistic_box: PushDataset) -> None:
    sub = realistic_box.subset([2, 0])
    assert isinstance(sub, PushDataset) and len(sub) == 2
    assert sub[0] is realistic_box[2] and sub[1] is realistic_box[0]
    masked = realistic_box.subset(np.array([True, False, True]))
    assert [ep.seed for ep in masked] == [realistic_box[0].seed, realistic_box[2].seed]
    with pytest.raises(ValueError, match="length"):
        realistic_box.subset(np.array([True, False]))
    head = realistic_box[:2]
    assert isinstance(head, PushDataset) and len(head) == 2
    first, rest = realistic_box.split(1)
    assert len(first) == 1 and len(rest) == 2
    assert realistic_box.stack("object_poses_true").shape == (3, 151, 7)


def test_concatenate_two_objects(realistic_box: PushDataset, cylinder: PushDataset) -> None:
    both = PushDataset.concatenate([realistic_box, cylinder])
    assert len(both) == 5
    assert [o.name for o in both.objects] == ["box", "cylinder"]
    assert len(both.contexts) == 2
    with pytest.raises(ValueError, match="2 objects"):
        _ = both.obj
    with pytest.raises(ValueError):
        _ = both.settings
    assert both[:3].obj is objects.get("box") and both[3:].obj is objects.get("cylinder")
    with pytest.raises(ValueError):
        PushDataset.concatenate([realistic_box, [cylinder[0]]])
    with pytest.raises(ValueError):
        _ = PushDataset().obj


# ---------------------------------------------------------------------- HDF5 round trip
def test_save_load_round_trip(realistic_box: PushDataset, tmp_path: Path) -> None:
    path = tmp_path / "box.h5"
    realistic_box.save(str(path))
    loaded = PushDataset.load(str(path))
    assert_same_dataset(loaded, realistic_box)
    assert loaded.settings == realistic_box.settings
    assert loaded.obj.name == "box"
    assert_same_object(loaded.obj, objects.get("box"))
    # every push parameter survives, not only the ones to_dict compares
    for a, b in zip(loaded, realistic_box, strict=True):
        for name in ("side", "length", "perturbation", "n_steps", "n_still"):
            assert getattr(a.push, name) == getattr(b.push, name)
        for name in ("start", "direction", "target"):
            assert np.array_equal(getattr(a.push, name), getattr(b.push, name))


def test_round_trip_of_mixed_contexts_and_missing_fields(
    realistic_box: PushDataset, cylinder: PushDataset, tmp_path: Path
) -> None:
    custom_ctx = PushContext(
        obj=objects.get("cylinder"), reality="ideal", push_side="back", orientation="side"
    )
    bare = _episode(context=custom_ctx, contacts=np.array([0, 0, 1, 1, 0, 0], bool))
    both = PushDataset.concatenate([realistic_box, cylinder, PushDataset((bare,))])
    path = tmp_path / "mixed.h5"
    both.save(path)
    loaded = PushDataset.load(path)
    assert_same_dataset(loaded, both)
    assert len(loaded.contexts) == 3
    last = loaded[-1]
    assert last.push is None and last.seed is None and last.object_table_friction is None
    assert last.context.orientation == "side" and last.context.push_side == "back"


def test_contexts_of_one_object_load_with_one_object_spec(tmp_path: Path) -> None:
    # cone pushes and a planner's goal-env episodes of the same box: two contexts, one object
    box = objects.get("box")
    cone = _episode(context=PushContext(obj=box, env_id="push_envs/PushBox-v0"))
    planned = _episode(
        context=PushContext(obj=box, env_id="push_envs/PushBoxGoal-v0", push_side="any")
    )
    path = tmp_path / "grown.h5"
    PushDataset((cone, planned)).save(path)
    loaded = PushDataset.load(path)
    assert len(loaded.contexts) == 2
    assert len(loaded.objects) == 1 and loaded.obj.digest() == box.digest()
    assert loaded[0].context.obj is loaded[1].context.obj


def test_save_replaces_an_existing_file(realistic_box: PushDataset, cylinder, tmp_path) -> None:
    path = tmp_path / "d.h5"
    realistic_box.save(path)
    cylinder.save(path)
    assert_same_dataset(PushDataset.load(path), cylinder)


# ---------------------------------------------------------------------- collection
def test_collect_serial_equals_two_workers(tmp_path: Path) -> None:
    serial = collect(BOX, 4, seed=5, progress=False, reality="realistic")
    parallel = collect(BOX, 4, seed=5, workers=2, progress=False, reality="realistic")
    assert_same_dataset(serial, parallel)
    written = collect(
        BOX, 4, seed=5, workers=2, path=tmp_path / "p.h5", progress=False, reality="realistic"
    )
    assert_same_dataset(serial, written)
    assert_same_dataset(serial, PushDataset.load(tmp_path / "p.h5"))


def test_collect_resumes_and_extends(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "c.h5"
    first3 = collect(BOX, 3, seed=2, path=path, progress=False, push_side="back")
    calls = []
    original = collect_module.record_push

    def counting(env, seed, context=None):
        calls.append(seed)
        return original(env, seed, context)

    monkeypatch.setattr(collect_module, "record_push", counting)
    five = collect(BOX, 5, seed=2, path=path, progress=False, push_side="back")
    assert calls == episode_seeds(2, 5)[3:]  # only the two missing pushes ran
    monkeypatch.undo()
    assert_same_dataset(five[:3], first3)
    fresh = collect(BOX, 5, seed=2, progress=False, push_side="back")
    assert_same_dataset(five, fresh)
    assert_same_dataset(PushDataset.load(path), fresh)
    # asking for fewer than stored returns the first ones
    assert_same_dataset(
        collect(BOX, 2, seed=2, path=path, progress=False, push_side="back"), fresh[:2]
    )


def test_collection_is_written_push_by_push(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "c.h5"
    original = collect_module.record_push
    stored_before = []

    def watching(env, seed, context=None):
        stored_before.append(len(PushDataset.load(path)) if path.exists() else 0)
        return original(env, seed, context)

    monkeypatch.setattr(collect_module, "record_push", watching)
    collect(BOX, 3, seed=9, path=path, progress=False)
    assert stored_before == [0, 1, 2]  # each push is on disk before the next one starts


@pytest.mark.parametrize(
    "change",
    [
        {"seed": 3},
        {"env_id": "push_envs/PushCylinder-v0"},
        {"push_side": "front"},
        {"reality": "realistic"},
    ],
    ids=["seed", "env", "side", "reality"],
)
def test_collect_with_other_arguments_on_the_same_path_fails(tmp_path: Path, change: dict) -> None:
    path = tmp_path / "c.h5"
    args = {"env_id": BOX, "n_pushes": 1, "seed": 2, "push_side": "back"}
    collect(path=path, progress=False, **args)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="different collection"):
        collect(path=path, progress=False, **{**args, **change})
    assert path.read_bytes() == before  # left untouched


def test_collect_refuses_a_file_that_is_not_its_collection(cylinder, tmp_path: Path) -> None:
    """A dataset written by save() (no collection record) is not resumed as a box run."""
    path = tmp_path / "saved.h5"
    cylinder.save(path)
    with pytest.raises(ValueError):
        collect(BOX, 3, seed=0, path=path, progress=False)


def test_partial_group_is_ignored_and_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "c.h5"
    collect(BOX, 2, seed=4, path=path, progress=False)
    with h5py.File(path, "a") as f:
        partial = f["episodes"].create_group("_partial")
        partial.create_dataset("finger_poses", data=np.full((151, 7), np.nan))
        partial.attrs["context"] = 0
    loaded = PushDataset.load(path)
    assert len(loaded) == 2
    fresh = collect(BOX, 3, seed=4, progress=False)
    assert_same_dataset(loaded, fresh[:2])
    resumed = collect(BOX, 3, seed=4, path=path, progress=False)
    assert_same_dataset(resumed, fresh)
    with h5py.File(path, "r") as f:
        assert sorted(f["episodes"]) == ["000000", "000001", "000002"]


def test_keyboard_interrupt_keeps_completed_pushes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "c.h5"
    original = collect_module.record_push
    done = []

    def interrupted(env, seed, context=None):
        if len(done) == 2:
            raise KeyboardInterrupt
        done.append(seed)
        return original(env, seed, context)

    monkeypatch.setattr(collect_module, "record_push", interrupted)
    with pytest.raises(KeyboardInterrupt):
        collect(BOX, 5, seed=6, path=path, progress=False)
    monkeypatch.undo()
    kept = PushDataset.load(path)
    fresh = collect(BOX, 5, seed=6, progress=False)
    assert_same_dataset(kept, fresh[:2])
    assert_same_dataset(collect(BOX, 5, seed=6, path=path, progress=False), fresh)


def test_interrupt_while_writing_a_push_leaves_no_half_push(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "c.h5"
    original = h5py.Group.create_dataset
    seen = []

    def flaky(self, name, *args, **kwargs):
        if name == "object_poses_true":
            seen.append(name)
            if len(seen) == 3:  # the third push, half written
                raise KeyboardInterrupt
        return original(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", flaky)
    with pytest.raises(KeyboardInterrupt):
        collect(BOX, 4, seed=8, path=path, progress=False)
    monkeypatch.undo()
    with h5py.File(path, "r") as f:
        names = sorted(f["episodes"])
    assert "000002" not in names and len([n for n in names if n.isdigit()]) == 2
    fresh = collect(BOX, 4, seed=8, progress=False)
    assert_same_dataset(PushDataset.load(path), fresh[:2])
    assert_same_dataset(collect(BOX, 4, seed=8, path=path, progress=False), fresh)
    with h5py.File(path, "r") as f:
        assert "_partial" not in f["episodes"]


def test_collect_bad_arguments() -> None:
    with pytest.raises(ValueError, match="PushBox-v0"):
        collect("PushSphere-v0", 1, seed=0, progress=False)
    with pytest.raises(ValueError):
        collect(BOX, 0, seed=0, progress=False)
    with pytest.raises(ValueError):
        collect(BOX, 1, seed=0, workers=0, progress=False)
    with pytest.raises(ValueError, match="valid"):
        collect(BOX, 1, seed=0, progress=False, reality="perfect")


# ---------------------------------------------------------------------- damaged files
@pytest.fixture(scope="module")
def stored_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("stored") / "good.h5"
    collect(BOX, 3, seed=0, path=path, progress=False)
    return path


def _damaged(stored: Path, tmp_path: Path, how: str) -> Path:
    path = tmp_path / f"{how}.h5"
    data = bytearray(stored.read_bytes())
    middle = len(data) // 2
    if how == "truncated":
        data = data[:middle]
    elif how == "overwritten-ff":
        data[middle : middle + 1024] = b"\xff" * 1024
    elif how == "overwritten-zeros":
        data[middle : middle + 1024] = bytes(1024)
    elif how == "not-hdf5":
        data = bytearray(b"finger,object\n1,2\n" * 100)
    elif how == "empty":
        data = bytearray()
    path.write_bytes(bytes(data))
    if how == "no-format":
        path.write_bytes(stored.read_bytes())
        with h5py.File(path, "a") as f:
            del f.attrs["format"]
    if how == "plain-hdf5":
        with h5py.File(path, "w") as f:
            f.create_dataset("x", data=np.arange(3))
    return path


@pytest.mark.parametrize(
    "how",
    [
        "truncated",
        "overwritten-ff",
        "overwritten-zeros",
        "not-hdf5",
        "empty",
        "no-format",
        "plain-hdf5",
    ],
)
def test_damaged_file_raises_dataset_file_error(
    stored_file: Path, tmp_path: Path, how: str
) -> None:
    path = _damaged(stored_file, tmp_path, how)
    with pytest.raises(DatasetFileError, match=re.escape(path.name)) as info:
        PushDataset.load(path)
    assert isinstance(info.value, ValueError)
    # collection refuses to resume into it, naming it as well
    with pytest.raises(ValueError, match=re.escape(path.name)):
        collect(BOX, 3, seed=0, path=path, progress=False)


def test_missing_file_raises_dataset_file_error(tmp_path: Path) -> None:
    with pytest.raises(DatasetFileError, match=r"nothing\.h5"):
        PushDataset.load(tmp_path / "nothing.h5")


def test_silently_altered_pose_values_are_detected(stored_file: Path, tmp_path: Path) -> None:
    """Overwriting 8 bytes in the middle of a finger position (a valid-looking double)."""
    path = tmp_path / "altered.h5"
    path.write_bytes(stored_file.read_bytes())
    with h5py.File(path, "r") as f:
        dset = f["episodes/000001/finger_poses"]
        row = 75
        assert dset.dtype == np.float64 and dset.chunks is not None  # checksummed chunks
        chunk = dset.id.get_chunk_info(0)
        assert chunk.size == dset.size * 8 + 4  # one chunk: the array and its 4-byte checksum
        offset = chunk.byte_offset
        original = float(dset[row, 0])
    with open(path, "r+b") as fh:
        fh.seek(offset + (row * 7 + 0) * 8)  # the x of row 75
        assert np.frombuffer(fh.read(8), dtype=np.float64)[0] == original
        fh.seek(offset + (row * 7 + 0) * 8)
        fh.write(np.float64(0.123456).tobytes())
    with pytest.raises(DatasetFileError, match=re.escape(path.name)):
        PushDataset.load(path)


def test_corrupted_context_or_attributes(stored_file: Path, tmp_path: Path) -> None:
    path = tmp_path / "attrs.h5"
    path.write_bytes(stored_file.read_bytes())
    with h5py.File(path, "a") as f:
        f["episodes/000001"].attrs["push"] = "{not json"
    with pytest.raises(DatasetFileError, match=re.escape(path.name)):
        PushDataset.load(path)
    path.write_bytes(stored_file.read_bytes())
    with h5py.File(path, "a") as f:
        del f["contexts/0/object/part0"]
    with pytest.raises(DatasetFileError, match=re.escape(path.name)):
        PushDataset.load(path)
    path.write_bytes(stored_file.read_bytes())
    with h5py.File(path, "a") as f:
        f["contexts/0"].attrs["settings"] = json.dumps({"reality": "ideal"})
    with pytest.raises(DatasetFileError, match=re.escape(path.name)):
        PushDataset.load(path)


# ---------------------------------------------------------------------- Minari
def test_from_minari_round_trip(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    dataset_id = "pushenvs/box-test-v0"
    env = minari.DataCollector(gym.make(BOX, reality="realistic"), record_infos=True)
    seeds = [21, 22]
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy = ConePushPolicy(env)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            done = terminated or truncated
    try:
        recorded = env.create_dataset(
            dataset_id=dataset_id,
            algorithm_name="cone-push",
            author="push_envs tests",
            author_email="tests@example.invalid",
            code_permalink="https://example.invalid/push_envs",
            description="two cone pushes of the box",
            eval_env=BOX,
        )
        pushes = PushDataset.from_minari(recorded)
        assert len(pushes) == 2
        assert pushes.settings["reality"] == "realistic" and pushes.obj.name == "box"
        box_env = gym.make(BOX, reality="realistic")
        for seed, ep in zip(seeds, pushes, strict=True):
            ref = record_push(box_env, seed)
            for name in ARRAY_FIELDS:
                assert np.array_equal(getattr(ep, name), getattr(ref, name)), name
            assert ep.object_table_friction == ref.object_table_friction
        box_env.close()
    finally:
        env.close()
        if dataset_id in minari.list_local_datasets():
            minari.delete_dataset(dataset_id)
    assert dataset_id not in minari.list_local_datasets()


@st.composite
def _random_episode(draw) -> PushEpisode:
    """An episode of random poses (unit quaternions), contacts, seed and friction."""
    t = draw(st.integers(1, 8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))

    def poses() -> np.ndarray:
        q = rng.normal(size=(t + 1, 4))
        return np.concatenate(
            [rng.uniform(-0.5, 0.5, (t + 1, 3)), q / np.linalg.norm(q, axis=1, keepdims=True)],
            axis=1,
        )

    return PushEpisode(
        finger_poses=poses(),
        object_poses=poses(),
        object_poses_true=poses(),
        contacts=rng.random(t + 1) < 0.5,
        context=PushContext(
            obj=objects.get(draw(st.sampled_from(["box", "cylinder", "polyflap"]))),
            reality=draw(st.sampled_from(["ideal", "realistic"])),
        ),
        seed=draw(st.none() | st.integers(0, 2**31 - 1)),
        object_table_friction=draw(st.none() | st.floats(0.05, 1.0)),
    )


@settings(max_examples=15, deadline=None)
@given(st.lists(_random_episode(), min_size=1, max_size=3))
def test_any_dataset_round_trips_bitwise(tmp_path_factory, episodes) -> None:
    dataset = PushDataset(episodes)
    path = tmp_path_factory.mktemp("round_trip") / "pushes.h5"
    dataset.save(path)
    assert_same_dataset(PushDataset.load(path), dataset)
