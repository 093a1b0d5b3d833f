"""FittedForwardModel and resolve_object: the typed view of a fitted model planners use."""

from __future__ import annotations

import pytest

from forward_models import FittedForwardModel, ForwardModel, Stationary, resolve_object
from push_envs.objects import get as get_object

BOX, CYLINDER = get_object("box"), get_object("cylinder")


@pytest.fixture(scope="module")
def fitted(box_pushes) -> Stationary:
    return Stationary().fit(box_pushes)


def test_a_fitted_model_is_a_fitted_forward_model_and_an_unfitted_one_is_not(fitted):
    assert isinstance(fitted, FittedForwardModel)
    assert isinstance(Stationary(), ForwardModel)
    assert not isinstance(Stationary(), FittedForwardModel)  # no objects_ before fit

    class PredictOnly:
        def predict_rollout(self, object_pose0, finger_poses, **kwargs):
            raise AssertionError("not called")

    assert not isinstance(PredictOnly(), FittedForwardModel)


def _two_object_model(fitted: Stationary) -> Stationary:
    model = Stationary()
    model.__dict__.update(fitted.__dict__)
    model.objects_ = (BOX, CYLINDER)
    return model


def _outcome(fn, *args):
    try:
        return ("ok", fn(*args))
    except Exception as exc:  # compared by type and message
        return (type(exc), str(exc))


@pytest.mark.parametrize(
    "obj", [None, "box", "cylinder", "polyflap", CYLINDER, 3, "no such object"]
)
@pytest.mark.parametrize("objects", ["one", "two", "none"])
def test_resolve_object_is_the_base_class_resolution(fitted, obj, objects):
    # the base class's own method is the reference: same object, same error and message
    model = {"one": fitted, "two": _two_object_model(fitted), "none": _two_object_model(fitted)}[
        objects
    ]
    if objects == "none":
        model.objects_ = ()
    expected = _outcome(model._resolve_object, obj)
    got = _outcome(resolve_object, obj, model.objects_, model.name)
    assert got[0] == expected[0]
    assert got[1] is expected[1] if got[0] == "ok" else got[1] == expected[1]


def test_resolve_object_cases(fitted):
    assert resolve_object(None, (BOX,), "M") is BOX
    assert resolve_object("box", (BOX,), "M") is BOX
    assert resolve_object("cylinder", (BOX,), "M").name == "cylinder"  # the library's
    assert resolve_object(CYLINDER, (BOX,), "M") is CYLINDER
    with pytest.raises(ValueError, match=r"M was fitted on \['box', 'cylinder'\]: pass obj="):
        resolve_object(None, (BOX, CYLINDER), "M")
    with pytest.raises(ValueError, match="obj must be an ObjectSpec or an object name, got int"):
        resolve_object(3, (BOX,), "M")
