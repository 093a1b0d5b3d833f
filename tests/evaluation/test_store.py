"""The results store: keyed records, atomic writes, verified reads."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evaluation.store import KEY_LENGTH, Store, result_key

_SETTINGS = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(), inner, max_size=3),
    max_leaves=12,
)


@settings(max_examples=30, deadline=None)
@given(st.dictionaries(st.text(), _SETTINGS, max_size=5))
def test_a_key_depends_on_the_settings_not_on_their_order(settings):
    key, produced_by = result_key(settings)
    assert len(key) == KEY_LENGTH and produced_by == json.loads(json.dumps(settings))
    reordered = dict(reversed(list(settings.items())))
    assert result_key(reordered)[0] == key
    assert result_key({**settings, "one more": 1})[0] != key or "one more" in settings


def test_numpy_settings_key_as_their_values_and_others_are_refused():
    assert result_key({"grid": np.array([0.25, 0.5])})[0] == result_key({"grid": [0.25, 0.5]})[0]
    assert result_key({"n": np.int64(3)})[0] == result_key({"n": 3})[0]
    with pytest.raises(TypeError, match="cannot key results by a setting of type object"):
        result_key({"planner": object()})


@settings(max_examples=30, deadline=None)
@given(st.dictionaries(st.text(min_size=1), _SETTINGS, max_size=4))
def test_records_round_trip(tmp_path_factory, record):
    store = Store(tmp_path_factory.mktemp("store"))
    store.write_json("a/b.json", record, key="k1")
    assert store.read_json("a/b.json", key="k1") == json.loads(json.dumps({**record, "key": "k1"}))
    assert store.read_json("a/b.json", key="k2") is None  # another setting's file
    assert store.read_json("absent.json") is None


def test_arrays_round_trip_bitwise(tmp_path):
    store = Store(tmp_path)
    rng = np.random.default_rng(0)
    array = rng.normal(size=(3, 151, 7))
    store.write_array("r.npy", array)
    np.testing.assert_array_equal(store.read_array("r.npy"), array)
    arrays = {"actions": rng.normal(size=(5, 3)), "goal": rng.normal(size=7)}
    store.write_arrays("e.npz", arrays)
    back = store.read_arrays("e.npz")
    assert back is not None and set(back) == set(arrays)
    for name, value in arrays.items():
        np.testing.assert_array_equal(back[name], value)
    assert store.read_array("absent.npy") is None and store.read_arrays("absent.npz") is None


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", ""])
def test_an_unreadable_record_is_named_with_its_remedy(tmp_path, text):
    store = Store(tmp_path)
    store.path("bad.json").write_text(text)
    with pytest.raises(ValueError, match=r"score file '.*bad.json' is unreadable.*delete it"):
        store.read_json("bad.json", what="score file")


def test_an_unreadable_array_is_named_with_its_remedy(tmp_path):
    store = Store(tmp_path)
    store.write_array("r.npy", np.zeros(4))
    data = store.path("r.npy").read_bytes()
    store.path("r.npy").write_bytes(data[:20])  # truncated
    with pytest.raises(ValueError, match=r"rollout file '.*r.npy' is unreadable.*delete it"):
        store.read_array("r.npy", what="rollout file")
    store.path("e.npz").write_text("not a zip")
    with pytest.raises(ValueError, match=r"'.*e.npz' is unreadable"):
        store.read_arrays("e.npz")


def test_a_write_that_fails_leaves_the_previous_file_whole(tmp_path, monkeypatch):
    store = Store(tmp_path)
    store.write_json("row.json", {"norm": 0.25}, key="k")
    store.write_array("row.npy", np.ones(3))

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", disk_full)  # the last step of every write
    with pytest.raises(OSError, match="No space left on device"):
        store.write_json("row.json", {"norm": 0.5}, key="k")
    with pytest.raises(OSError, match="No space left on device"):
        store.write_array("row.npy", np.zeros(3))
    monkeypatch.undo()
    assert store.read_json("row.json", key="k") == {"norm": 0.25, "key": "k"}
    np.testing.assert_array_equal(store.read_array("row.npy"), np.ones(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["row.json", "row.npy"]  # no leftovers


def test_names_and_delete(tmp_path):
    store = Store(tmp_path)
    for name in ("P1-box__a__1.json", "P1-box__b__2.json", "P2__a__3.json"):
        store.write_text(name, "{}")
    assert store.names("P1-box__*.json") == ["P1-box__a__1.json", "P1-box__b__2.json"]
    store.delete("P2__a__3.json")
    store.delete("never there.json")
    assert store.names("*.json") == ["P1-box__a__1.json", "P1-box__b__2.json"]
