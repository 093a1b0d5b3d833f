"""Tests of the model-file container (forward_models.io) shared by predictors and LWPR."""

from __future__ import annotations

import json
import pickle
import zipfile

import numpy as np
import pytest

import forward_models
from forward_models import io
from forward_models.lwpr import LWPR
from forward_models.lwpr import core as lwpr_core


def small_lwpr() -> LWPR:
    rng = np.random.default_rng(0)
    model = LWPR(3, 2, init_D=4.0)
    X = rng.uniform(-1.0, 1.0, (200, 3))
    model.update_many(X, np.stack([np.sin(2.0 * X[:, 0]), X[:, 1] * X[:, 2]], axis=1))
    return model


def same_arrays(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


# ---------------------------------------------------------------- files that are no model
def not_npz_files(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("fitted on Monday\n")
    npy = tmp_path / "weights.npy"
    np.save(npy, np.zeros(3))
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    return [text, npy, empty]


@pytest.mark.parametrize("load", [forward_models.load, LWPR.load], ids=["forward_models", "LWPR"])
def test_a_file_that_is_no_npz_archive_is_named_not_a_model_file(tmp_path, load):
    for path in not_npz_files(tmp_path):
        with pytest.raises(ValueError, match="is not a model file") as err:
            load(path)
        assert repr(str(path)) in str(err.value)
        assert "allow_pickle" not in str(err.value)  # numpy's advice to load it unsafely


def test_pickled_entries_are_refused_without_numpy_advice(tmp_path):
    path = tmp_path / "pickled.npz"
    np.savez(path, __meta__=np.array("{}"), state=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match="pickled Python objects") as err:
        forward_models.load(path)
    assert "pickled.npz" in str(err.value) and "allow_pickle" not in str(err.value)


def test_a_zip_of_other_files_is_not_a_model_file(tmp_path):
    path = tmp_path / "bundle.npz"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("readme.txt", "not an array")
        zf.writestr("model.pkl", pickle.dumps({"w": 1}))
    with pytest.raises(ValueError, match=r"bundle\.npz.* is not a model file"):
        forward_models.load(path)


# ---------------------------------------------------------------- the shared container
def test_archive_round_trip_and_refusals(tmp_path):
    path = tmp_path / "sub" / "m.npz"
    meta = {"format": "test", "version": 3, "nested": {"a": [1, 2]}}
    arrays = {"x": np.arange(4.0), "name": np.array("box")}
    io.write_archive(path, meta, arrays)
    got_meta, got = io.read_archive(path)
    assert got_meta == meta
    assert same_arrays(got, arrays)
    assert not list(path.parent.glob("*.tmp.npz"))  # written atomically, nothing left over
    with pytest.raises(ValueError, match="Python objects"):
        io.write_archive(path, meta, {"bad": np.array([None], dtype=object)})
    with pytest.raises(ValueError, match="__meta__"):
        io.write_archive(path, meta, {"__meta__": np.zeros(1)})
    np.savez(path, plain=np.zeros(2))  # an .npz of other code: no metadata
    assert io.read_archive(path)[0] is None
    np.savez(path, __meta__=np.array("[1, 2"))
    with pytest.raises(ValueError, match="corrupted metadata"):
        io.read_archive(path)


def test_lwpr_file_is_the_shared_container(tmp_path):
    model = small_lwpr()
    path = tmp_path / "lwpr.npz"
    model.save(path)
    meta, arrays = io.read_archive(path)
    assert meta == {"format": lwpr_core.FILE_FORMAT, "version": lwpr_core.FILE_VERSION,
                    "class": "LWPR"}  # fmt: skip
    assert same_arrays(arrays, model.to_arrays())
    with np.load(path, allow_pickle=False) as data:  # plain arrays only
        assert all(data[k].dtype != object for k in data.files)
    assert same_arrays(LWPR.load(path).to_arrays(), model.to_arrays())


def test_lwpr_file_of_the_format_before_the_container_loads(tmp_path):
    """``LWPR.save`` used to write the bare arrays of ``to_arrays`` (no ``__meta__``)."""
    model = small_lwpr()
    path = tmp_path / "old.npz"
    with open(path, "wb") as f:  # as the earlier LWPR.save wrote it
        np.savez(f, **model.to_arrays())
    loaded = LWPR.load(path)
    assert same_arrays(loaded.to_arrays(), model.to_arrays())
    X = np.random.default_rng(1).uniform(-1.0, 1.0, (20, 3))
    np.testing.assert_array_equal(loaded.predict(X), model.predict(X))


def test_each_loader_names_the_other_for_the_other_kind(tmp_path, box_pushes):
    lwpr_path = tmp_path / "lwpr.npz"
    small_lwpr().save(lwpr_path)
    with pytest.raises(ValueError, match=r"LWPR regressor.*forward_models\.lwpr\.LWPR\.load"):
        forward_models.load(lwpr_path)
    model_path = tmp_path / "model.npz"
    forward_models.make("Stationary").fit(box_pushes).save(model_path)
    with pytest.raises(ValueError, match=r"forward model \(Stationary\).*forward_models\.load"):
        LWPR.load(model_path)


def test_lwpr_file_of_another_kind_or_version_is_refused(tmp_path):
    path = tmp_path / "m.npz"
    arrays = small_lwpr().to_arrays()
    io.write_archive(path, {"format": "someone.else", "version": 1}, arrays)
    with pytest.raises(ValueError, match=r"not an LWPR model file \(format 'someone\.else'\)"):
        LWPR.load(path)
    meta = {"format": lwpr_core.FILE_FORMAT, "version": lwpr_core.FILE_VERSION + 1}
    io.write_archive(path, meta, arrays)
    with pytest.raises(ValueError, match=f"version {lwpr_core.FILE_VERSION + 1} is not"):
        LWPR.load(path)
    params = json.loads(str(arrays["lwpr.params"]))
    assert params["format"] == lwpr_core.FORMAT  # the arrays keep their own schema tag
