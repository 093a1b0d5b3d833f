"""The predictor contract as one call: :func:`check_forward_model` (like ``check_estimator``).

Every registered predictor passes it (the project's contract test runs it for each name
``forward_models.make`` knows); a predictor of one's own, ``@register``-ed or not, is
checked the same way::

    from forward_models.testing import check_forward_model
    check_forward_model(MyPredictor(alpha=0.1))       # fits a clone on a few box pushes

Each check raises ``AssertionError`` naming what broke. :func:`model_state` and
:func:`state_difference` compare a model's state before and after a call, recursively and
arrays bitwise (scikit-learn's ``check_dont_overwrite_parameters`` / "predict does not
change the estimator" in one).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import tempfile
import types
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel, clone
from forward_models.contract import NotFittedError
from forward_models.io import load_model
from forward_models.model_env import ModelEnv
from forward_models.rollout import KeptStillWarning
from push_envs.data import PushContext, PushDataset, PushEpisode
from push_envs.objects import get as get_object

__all__ = ["check_forward_model", "model_state", "state_difference"]


# ---------------------------------------------------------------------- model state
def model_state(obj: Any) -> Any:
    """A comparable fingerprint of ``obj`` and everything it holds.

    Recursive over ``__dict__``, slots and containers; arrays by dtype, shape and a hash
    of their bytes (bitwise, NaN included); objects met twice are referred to by their
    first visit. Code (modules, classes, functions, compiled kernels) is referred to by
    name. Values of ``functools.cached_property`` attributes are left out: they are
    caches of what the other attributes already hold (an object's derived geometry).
    """
    return _fingerprint(obj, {})


def state_difference(before: Any, after: Any, path: str = "model") -> str | None:
    """Where two :func:`model_state` fingerprints first differ (``None``: equal)."""
    if type(before) is not type(after):
        return f"{path}: {_short(before)} became {_short(after)}"
    if isinstance(before, dict):
        for key in before.keys() | after.keys():
            if key not in after:
                return f"{path}.{key} was removed"
            if key not in before:
                return f"{path}.{key} was added"
            found = state_difference(before[key], after[key], f"{path}.{key}")
            if found:
                return found
        return None
    if isinstance(before, tuple) and before and before[0] == "seq":
        if len(before[1]) != len(after[1]):
            return f"{path}: length {len(before[1])} became {len(after[1])}"
        for i, (a, b) in enumerate(zip(before[1], after[1], strict=True)):
            found = state_difference(a, b, f"{path}[{i}]")
            if found:
                return found
        return None
    return None if before == after else f"{path}: {_short(before)} became {_short(after)}"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) < 120 else text[:117] + "..."


def _fingerprint(obj: Any, seen: dict[int, int]) -> Any:
    if obj is None or isinstance(obj, (bool, int, float, complex, str, bytes, np.generic)):
        return ("value", type(obj).__name__, repr(obj))
    if isinstance(obj, np.ndarray):
        data = np.ascontiguousarray(obj)
        digest = hashlib.sha1(data.tobytes())
        return ("array", obj.dtype.str, obj.shape, digest.hexdigest())
    if isinstance(obj, (type, types.ModuleType)) or callable(obj):
        # code, not state: a module, a class, a function or a compiled kernel it calls
        name = getattr(obj, "__qualname__", None) or getattr(obj, "__name__", None)
        return ("code", name or type(obj).__qualname__)
    if id(obj) in seen:
        return ("seen", seen[id(obj)])
    seen[id(obj)] = len(seen)
    if isinstance(obj, dict):
        return {repr(k): _fingerprint(v, seen) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return ("seq", [_fingerprint(v, seen) for v in obj])
    if isinstance(obj, (set, frozenset)):
        return ("seq", sorted((_fingerprint(v, seen) for v in obj), key=repr))
    fields: dict[str, Any] = {}
    cls = type(obj)
    for name, value in getattr(obj, "__dict__", {}).items():
        if not isinstance(getattr(cls, name, None), functools.cached_property):
            fields[name] = value
    for klass in cls.__mro__:
        for name in getattr(klass, "__slots__", ()):
            if hasattr(obj, name) and name not in ("__dict__", "__weakref__"):
                fields[name] = getattr(obj, name)
    if not fields:
        state = obj.__reduce_ex__(4)  # an extension type (a KD-tree): its pickled state
        return ("object", cls.__qualname__, _fingerprint(state[2:3], seen))
    return {"__class__": cls.__qualname__, **{k: _fingerprint(v, seen) for k, v in fields.items()}}


# ---------------------------------------------------------------------- the checks
def check_forward_model(
    model: BaseForwardModel, dataset: PushDataset | None = None
) -> BaseForwardModel:
    """Run the predictor contract on an unfitted ``model``; returns the fitted clone.

    Checks: hyperparameters (``get_params`` round-trips, ``clone``, unknown names
    refused), a clear error before ``fit``, ``fit`` returns ``self`` and refuses bad
    datasets, output shapes for single and batched inputs with the first row the start
    pose and unit quaternions, ``return_info`` counts, the same ``random_state`` giving
    identical output, ``n_samples`` for density models only, clear errors for NaN poses,
    wrong shapes and an unknown object, ``obj`` by name, ``save`` / ``load`` giving
    identical predictions, predicting (``predict_rollout``, ``predict_step``,
    :class:`~forward_models.ModelEnv` steps) leaving the model unchanged, and a
    :class:`ModelEnv` episode equal to ``predict_rollout`` of its finger trajectory.

    Args:
        model: an unfitted predictor (it is cloned, not changed).
        dataset: pushes of one object to fit on (``None``: six simulated box pushes);
            the first two are the queries.

    Returns:
        The fitted clone.

    Raises:
        AssertionError: naming the check that failed.
    """
    if dataset is None:
        from push_envs.data import collect

        dataset = collect("PushBox-v0", 6, seed=7, progress=False)
    checks: list[Callable[[BaseForwardModel, PushDataset], None]] = [
        check_params,
        check_unfitted_error,
        check_fit_rejects_bad_datasets,
    ]
    for check in checks:
        check(model, dataset)
    fitted = check_fit_returns_self(model, dataset)
    for check in (
        check_output_shapes,
        check_return_info,
        check_same_random_state_same_output,
        check_n_samples,
        check_bad_inputs,
        check_obj_by_name,
        check_save_load,
        check_predicting_leaves_model_unchanged,
        check_model_env_steps_as_predict_rollout,
    ):
        check(fitted, dataset)
    return fitted


_AFTER_CONTACT = 20
"""Steps the queries run on after the finger first touches the object (checks stay fast)."""


def _query(dataset: PushDataset, n: int = 2) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Start poses ``(n, 7)`` and finger trajectories ``(n, T+1, 7)`` of the first pushes.

    The trajectories end :data:`_AFTER_CONTACT` steps after the later first contact.
    """
    eps = dataset[:n]
    contacts = [e.first_contact for e in eps if e.first_contact is not None]
    end = max(contacts, default=0) + _AFTER_CONTACT + 1
    finger = np.stack([e.finger_poses[:end] for e in eps])
    return np.stack([e.object_poses[0] for e in eps]), finger


def _raises(error: type[Exception], match: str, call: Callable[[], Any], check: str) -> None:
    """Assert that ``call()`` raises ``error`` with ``match`` in its message."""
    try:
        call()
    except error as exc:
        assert match in str(exc), f"{check}: the error {exc!r} does not say {match!r}"
        return
    raise AssertionError(f"{check}: no {error.__name__} raised")


def _predict(model: BaseForwardModel, *args: Any, **kwargs: Any) -> Any:
    """``predict_rollout`` with kept-still warnings silenced (the checks count, not warn)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeptStillWarning)
        return model.predict_rollout(*args, **kwargs)


def check_params(model: BaseForwardModel, dataset: PushDataset) -> None:
    """``get_params`` round-trips through the constructor; unknown names are refused."""
    params = model.get_params()
    rebuilt = type(model)(**params)
    assert rebuilt.get_params() == params, "params: __init__ changed its arguments"
    fresh = clone(model)
    assert fresh.get_params() == params and not fresh.is_fitted, "params: clone differs"
    _raises(ValueError, "no parameter", lambda: fresh.set_params(not_a_parameter=1), "params")


def check_unfitted_error(model: BaseForwardModel, dataset: PushDataset) -> None:
    """Predicting before ``fit`` raises :class:`NotFittedError` saying so."""
    pose0, finger = _query(dataset, 1)
    fresh = clone(model)
    _raises(
        NotFittedError, "not fitted", lambda: fresh.predict_rollout(pose0[0], finger[0]), "unfitted"
    )


def check_fit_rejects_bad_datasets(model: BaseForwardModel, dataset: PushDataset) -> None:
    """``fit`` refuses an empty dataset, a list, and (single-context models) two objects."""
    fresh = clone(model)
    _raises(ValueError, "empty", lambda: fresh.fit(PushDataset(())), "fit")
    _raises(ValueError, "PushDataset", lambda: fresh.fit([dataset[0]]), "fit")  # type: ignore[arg-type]
    if not fresh.accepts_several_objects:
        other = get_object("cylinder" if dataset.obj.name != "cylinder" else "box")
        moved = [_with_object(ep, other) for ep in dataset[:1]]
        both = PushDataset.concatenate([dataset[:1], PushDataset(tuple(moved))])
        _raises(ValueError, "single-context", lambda: fresh.fit(both), "fit")


def _with_object(episode: PushEpisode, obj: Any) -> PushEpisode:
    context: PushContext = dataclasses.replace(episode.context, obj=obj)
    return dataclasses.replace(episode, context=context)


def check_fit_returns_self(model: BaseForwardModel, dataset: PushDataset) -> BaseForwardModel:
    """``fit`` returns the model itself, now fitted; returns it."""
    fitted = clone(model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeptStillWarning)
        returned = fitted.fit(dataset)
    assert returned is fitted, "fit must return self"
    assert fitted.is_fitted, "fit: is_fitted is false after fit"
    return fitted


def check_output_shapes(fitted: BaseForwardModel, dataset: PushDataset) -> None:
    """Batched and single outputs: shapes, the first row the start pose, unit quaternions."""
    pose0, finger = _query(dataset)
    out = _predict(fitted, pose0, finger, random_state=0)
    assert out.shape == finger.shape, f"shapes: {out.shape} for fingers {finger.shape}"
    np.testing.assert_array_equal(out[:, 0], pose0, err_msg="shapes: first row")
    np.testing.assert_allclose(np.linalg.norm(out[..., 3:], axis=-1), 1.0, atol=1e-9)
    assert np.all(np.isfinite(out)), "shapes: non-finite prediction"
    single = _predict(fitted, pose0[0], finger[0], random_state=1)
    assert single.shape == finger[0].shape, f"shapes: {single.shape} unbatched"
    batched = _predict(fitted, pose0[:1], finger[:1], random_state=1)
    np.testing.assert_array_equal(batched[0], single, err_msg="shapes: batch of one")


def check_return_info(fitted: BaseForwardModel, dataset: PushDataset) -> None:
    """``return_info`` gives the same poses and int counts per rollout in ``[0, T]``."""
    pose0, finger = _query(dataset)
    plain = _predict(fitted, pose0, finger, random_state=0)
    out, info = _predict(fitted, pose0, finger, random_state=0, return_info=True)
    np.testing.assert_array_equal(out, plain, err_msg="return_info: poses differ")
    counts = info.unsupported_steps
    assert counts.shape == (2,) and counts.dtype.kind == "i", f"return_info: {counts!r}"
    assert np.all((counts >= 0) & (counts < finger.shape[1])), f"return_info: {counts}"
    _, single = _predict(fitted, pose0[0], finger[0], random_state=0, return_info=True)
    assert single.unsupported_steps.shape == (), "return_info: unbatched counts"
    if fitted.is_density:
        _, drawn = _predict(fitted, pose0, finger, n_samples=3, random_state=0, return_info=True)
        assert drawn.unsupported_steps.shape == (2, 3), "return_info: counts of samples"


def check_same_random_state_same_output(fitted: BaseForwardModel, dataset: PushDataset) -> None:
    """The same ``random_state`` (or none twice) gives identical output."""
    pose0, finger = _query(dataset)
    a = _predict(fitted, pose0, finger, random_state=3)
    np.testing.assert_array_equal(a, _predict(fitted, pose0, finger, random_state=3))
    default = _predict(fitted, pose0, finger)
    np.testing.assert_array_equal(default, _predict(fitted, pose0, finger))
    own = getattr(fitted, "random_state", None)
    if fitted.is_density and own is not None:
        np.testing.assert_array_equal(default, _predict(fitted, pose0, finger, random_state=own))


def check_n_samples(fitted: BaseForwardModel, dataset: PushDataset) -> None:
    """Density models draw ``(B, k, T+1, 7)``; others refuse ``n_samples``."""
    pose0, finger = _query(dataset)
    if fitted.is_density:
        out = _predict(fitted, pose0, finger, n_samples=3, random_state=0)
        assert out.shape == (2, 3, *finger.shape[1:]), f"n_samples: shape {out.shape}"
        np.testing.assert_array_equal(out[:, :, 0], np.repeat(pose0[:, None], 3, axis=1))
    else:
        _raises(
            ValueError,
            "not a density model",
            lambda: fitted.predict_rollout(pose0, finger, n_samples=3),
            "n_samples",
        )


def check_bad_inputs(fitted: BaseForwardModel, dataset: PushDataset) -> None:
    """Wrong shapes, NaN poses and unknown objects raise ``ValueError`` naming the problem."""
    pose0, finger = _query(dataset)
    bad = finger.copy()
    bad[0, 4, 2] = np.nan
    cases: list[tuple[str, Callable[[], Any]]] = [
        ("object_pose0", lambda: fitted.predict_rollout(pose0[:, :3], finger)),
        ("finger_poses", lambda: fitted.predict_rollout(pose0, bad)),
        (
            "3 poses but finger_poses 2",
            lambda: fitted.predict_rollout(np.concatenate([pose0, pose0[:1]]), finger),
        ),
        (
            "ObjectSpec or an object name",
            lambda: fitted.predict_rollout(pose0, finger, obj=3),  # type: ignore[call-overload]
        ),
        ("unknown object 'teapot'", lambda: fitted.predict_rollout(pose0, finger, obj="teapot")),
    ]
    for match, call in cases:
        _raises(ValueError, match, call, "bad inputs")


def check_obj_by_name(fitted: BaseForwardModel, dataset: PushDataset) -> None:
    """``obj`` given by name predicts as the object itself."""
    pose0, finger = _query(dataset)
    obj = dataset.obj
    by_spec = _predict(fitted, pose0, finger, obj=obj, random_state=2)
    by_name = _predict(fitted, pose0, finger, obj=obj.name, random_state=2)
    np.testing.assert_array_equal(by_name, by_spec, err_msg="obj by name")


def check_save_load(fitted: BaseForwardModel, dataset: PushDataset) -> None:
    """``save`` / ``load`` give the same class, hyperparameters and predictions."""
    pose0, finger = _query(dataset)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "model.npz"
        fitted.save(str(path))
        loaded = load_model(path)
    assert type(loaded) is type(fitted), f"save/load: a {type(loaded).__name__}"
    assert loaded.get_params() == fitted.get_params(), "save/load: hyperparameters differ"
    np.testing.assert_array_equal(
        _predict(loaded, pose0, finger, random_state=5),
        _predict(fitted, pose0, finger, random_state=5),
        err_msg="save/load: predictions differ",
    )


def _episode_actions(dataset: PushDataset, n: int) -> NDArray[np.float64]:
    """``(n, 3)`` finger steps of the first push, within the env's bound."""
    finger = dataset[0].finger_poses[: n + 1, :3]
    return np.clip(np.diff(finger, axis=0), -ModelEnv.MAX_STEP, ModelEnv.MAX_STEP)


def check_predicting_leaves_model_unchanged(fitted: BaseForwardModel, dataset: PushDataset) -> None:
    """``predict_rollout``, ``predict_step`` and :class:`ModelEnv` steps change no state."""
    pose0, finger = _query(dataset)
    before = model_state(fitted)
    calls: list[tuple[str, Callable[[], Any]]] = [
        ("predict_rollout", lambda: _predict(fitted, pose0, finger)),
        (
            "predict_rollout(return_info)",
            lambda: _predict(fitted, pose0, finger, return_info=True),
        ),
        ("predict_step", lambda: fitted.predict_step(pose0, finger[:, -2], finger[:, -1])),
    ]
    if fitted.is_density:
        calls.append(
            (
                "predict_rollout(n_samples, return_info)",
                lambda: _predict(fitted, pose0, finger, n_samples=2, return_info=True),
            )
        )
    calls.append(("ModelEnv.step", lambda: _run_env(fitted, dataset, finger.shape[1] - 1)))
    for label, call in calls:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", KeptStillWarning)
            call()
        found = state_difference(before, model_state(fitted))
        assert found is None, f"{label} changed the model: {found}"


def _run_env(fitted: BaseForwardModel, dataset: PushDataset, n: int) -> NDArray[np.float64]:
    """The observations ``(m + 1, 14)`` of one :class:`ModelEnv` episode of ``m <= n`` steps."""
    env = ModelEnv(fitted, dataset, max_episode_steps=n, obj=dataset.obj)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    out = [obs]
    for action in _episode_actions(dataset, n):
        obs, _, terminated, truncated, _ = env.step(action)
        out.append(obs)
        if terminated or truncated:
            break
    return np.array(out)


def check_model_env_steps_as_predict_rollout(
    fitted: BaseForwardModel, dataset: PushDataset
) -> None:
    """A :class:`ModelEnv` episode is ``predict_rollout`` of its finger trajectory.

    For models with a rollout stepper (``fitted.stepper()``), bitwise; the others (the
    physics engine) are stepped by two-row rollouts and are not compared.
    """
    if fitted.stepper(dataset.obj) is None:
        return
    n = _query(dataset, 1)[1].shape[1] - 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeptStillWarning)
        observed = _run_env(fitted, dataset, n)
    predicted = _predict(fitted, observed[0, 7:], observed[:, :7], obj=dataset.obj)
    np.testing.assert_array_equal(
        observed[:, 7:], predicted, err_msg="ModelEnv episode differs from predict_rollout"
    )
