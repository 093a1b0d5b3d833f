"""The predictor contract (:class:`ForwardModel`) and the machinery every predictor shares.

Consumers depend on the :class:`ForwardModel` protocol only. :class:`BaseForwardModel`
is an optional base class that gives a predictor, scikit-learn style,

- ``get_params`` / ``set_params`` / :func:`clone` from the keyword-only arguments of its
  ``__init__`` (which only stores them); validation happens in ``fit``;
- input checking and batching of ``predict_rollout`` (``(7,)`` or ``(B, 7)`` start poses,
  ``(T+1, 7)`` or ``(B, T+1, 7)`` finger trajectories), seeded randomness, a clear error
  before fitting;
- the multi-step rollout by feeding each one-step prediction back (paper Section 5.2),
  batched over rollouts, with no prediction before the first finger-object contact (the
  object stays put until then, paper Section 8.3), for models that implement ``_step``;
- ``save`` / :func:`forward_models.load` without pickle (:mod:`forward_models.io`).
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, Protocol, TypeVar, overload, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.consistency import separate_finger
from forward_models.metrics import DEFAULT_CONTACT_DISTANCE
from push_envs.data import PushDataset
from push_envs.geometry import closest_points
from push_envs.objects import ObjectSpec
from push_envs.objects import get as get_object
from push_envs.poses import normalise_quaternions, relative, validate_poses
from push_envs.scene import FINGER_TIP_RADIUS
from push_envs.terrain import Terrain
from push_envs.validation import check_scalar

__all__ = ["BaseForwardModel", "ForwardModel", "NotFittedError", "RolloutInfo", "clone"]


_Model = TypeVar("_Model", bound="BaseForwardModel")


@runtime_checkable
class ForwardModel(Protocol):
    """What model-based planners and the evaluation call.

    ``fit(dataset)`` learns from a :class:`~push_envs.data.PushDataset` and returns the
    model; ``predict_rollout(object_pose0, finger_poses)`` maps ``(7,)`` or ``(B, 7)``
    start poses and ``(T+1, 7)`` or ``(B, T+1, 7)`` finger trajectories to ``(..., T+1, 7)``
    object poses (see :meth:`BaseForwardModel.predict_rollout`).
    """

    def fit(self, dataset: PushDataset) -> ForwardModel:
        """Learn from the pushes of ``dataset``; returns the fitted model."""
        ...

    @overload
    def predict_rollout(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = ...,
        n_samples: int | None = ...,
        random_state: int | np.random.Generator | None = ...,
        return_info: Literal[False] = ...,
    ) -> NDArray[np.float64]: ...

    @overload
    def predict_rollout(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = ...,
        n_samples: int | None = ...,
        random_state: int | np.random.Generator | None = ...,
        return_info: Literal[True],
    ) -> tuple[NDArray[np.float64], RolloutInfo]: ...

    def predict_rollout(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = None,
        n_samples: int | None = None,
        random_state: int | np.random.Generator | None = None,
        return_info: bool = False,
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], RolloutInfo]:
        """Object poses ``(..., T+1, 7)`` following ``object_pose0`` under ``finger_poses``.

        With ``return_info``: the pair ``(poses, RolloutInfo)``.
        """
        ...


@runtime_checkable
class FittedForwardModel(ForwardModel, Protocol):
    """A :class:`ForwardModel` after ``fit``: what a consumer of its predictions reads.

    Attributes:
        objects_: the objects it was fitted on (``predict_rollout``'s ``obj=None``).
        terrain_: the ground it was fitted on.
        is_density: whether ``predict_rollout(n_samples=k)`` draws stochastic rollouts.
        is_fitted: whether ``fit`` has completed (an unfitted model has no ``objects_``).
    """

    @property
    def objects_(self) -> tuple[ObjectSpec, ...]:
        """The objects it was fitted on."""
        ...

    @property
    def terrain_(self) -> Terrain:
        """The ground it was fitted on."""
        ...

    @property
    def is_density(self) -> bool:
        """Whether it draws ``n_samples`` stochastic rollouts."""
        ...

    @property
    def is_fitted(self) -> bool:
        """Whether ``fit`` has completed."""
        ...


def resolve_object(
    obj: ObjectSpec | str | None, fitted_objects: Sequence[ObjectSpec], name: str
) -> ObjectSpec:
    """``obj`` as an :class:`ObjectSpec`, for a model fitted on ``fitted_objects``.

    Args:
        obj: ``None`` for the one fitted object; a name for a fitted object of that name,
            or else the library object (:func:`push_envs.objects.get`); an
            :class:`ObjectSpec` is returned as it is.
        fitted_objects: the objects the model was fitted on (its ``objects_``).
        name: the model's name, for the error messages.

    Raises:
        ValueError: ``obj=None`` with no or several fitted objects, or ``obj`` of another
            type.
    """
    if obj is None:
        if len(fitted_objects) != 1:
            raise ValueError(
                f"{name} was fitted on {[o.name for o in fitted_objects]}: pass obj= to choose"
            )
        return fitted_objects[0]
    if isinstance(obj, str):
        fitted = [o for o in fitted_objects if o.name == obj]
        return fitted[0] if fitted else get_object(obj)
    if not isinstance(obj, ObjectSpec):
        raise ValueError(f"obj must be an ObjectSpec or an object name, got {type(obj).__name__}")
    return obj


__all__ += ["FittedForwardModel", "resolve_object"]


class NotFittedError(ValueError, AttributeError):
    """The predictor was used before ``fit``."""


@dataclass(frozen=True)
class RolloutInfo:
    """What ``predict_rollout(..., return_info=True)`` reports beside the poses.

    Attributes:
        unsupported_steps: int array with the rollouts' leading shape (``()``, ``(B,)`` or
            ``(B, k)`` with ``n_samples=k``): the predicted steps of each rollout at which
            the model had no support (no training data near the query, an untrusted
            confidence bound) and kept the object still. A planner can penalise those
            candidates; 0 for models that always predict (the physics engine).
    """

    unsupported_steps: NDArray[np.int64]


def clone(model: _Model) -> _Model:
    """A new, unfitted model with the same hyperparameters."""
    return type(model)(**model.get_params())


def first_contact_mask(
    obj: ObjectSpec,
    object_poses: NDArray[np.float64],
    finger_poses: NDArray[np.float64],
    *,
    tip_radius: float = FINGER_TIP_RADIUS,
    contact_distance: float = DEFAULT_CONTACT_DISTANCE,
) -> NDArray[np.bool_]:
    """Whether the finger sphere touches the object, for poses ``(..., 7)``."""
    local = relative(object_poses, finger_poses)[..., :3]
    _, distance, _ = closest_points(obj.parts, local)
    return distance <= tip_radius + contact_distance


class BaseForwardModel:
    """Shared machinery; subclasses implement ``_fit`` and ``_step`` (or ``_rollout``).

    Class attributes:
        is_density: draws ``n_samples`` stochastic rollouts.
        accepts_several_objects: ``fit`` takes a dataset of several objects (pooled).
    """

    is_density: ClassVar[bool] = False
    # move the object out of the finger after each rollout step (a hyperparameter of the
    # predictors that offer it, forward_models.consistency)
    separate_finger: bool = False
    accepts_several_objects: ClassVar[bool] = False
    accepts_several_terrains: ClassVar[bool] = False

    # ----------------------------------------------------------------- parameters
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p.name for p in sig.parameters.values() if p.kind is p.KEYWORD_ONLY]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The hyperparameters, as passed to ``__init__``."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self: _Model, **params: Any) -> _Model:
        """Change hyperparameters (unknown names raise ``ValueError``); returns ``self``."""
        valid = self._param_names()
        for name, value in params.items():
            if name not in valid:
                raise ValueError(f"{type(self).__name__} has no parameter {name!r}; valid: {valid}")
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    @property
    def name(self) -> str:
        """The paper's name of this variant (e.g. ``"KDEF-GAEq"``)."""
        return type(self).__name__

    # ----------------------------------------------------------------- fitting
    def fit(self: _Model, dataset: PushDataset) -> _Model:
        """Learn from the pushes of ``dataset``; returns ``self``."""
        if not isinstance(dataset, PushDataset):
            raise ValueError(
                f"fit expects a push_envs.data.PushDataset, got {type(dataset).__name__}"
            )
        if len(dataset) == 0:
            raise ValueError(f"{self.name}: cannot fit on an empty dataset")
        objects = dataset.objects
        if len(objects) > 1 and not self.accepts_several_objects:
            raise ValueError(
                f"{self.name} is a single-context model but the dataset holds pushes of "
                f"{[o.name for o in objects]}; fit one model per object (ModularPredictor) "
                "or use a factorised model (KDEF-GA, KDEF-GAE) that pools objects"
            )
        terrains = {c.terrain for c in dataset.contexts}
        if len(terrains) > 1 and not self.accepts_several_terrains:
            raise ValueError(
                f"{self.name}: the dataset mixes terrains {sorted(terrains)}; fit one model per terrain"
            )
        self._fit(dataset)
        self._still_warned: set[str] = set()  # a new fit warns anew (_warn_still)
        self.objects_ = objects
        self.terrain_ = Terrain(sorted(terrains)[0])
        self.n_train_pushes_ = len(dataset)
        return self

    def _fit(self, dataset: PushDataset) -> None:
        raise NotImplementedError

    @property
    def is_fitted(self) -> bool:
        """Whether ``fit`` has completed."""
        return hasattr(self, "objects_")

    def _check_fitted(self) -> None:
        if not self.is_fitted:
            raise NotFittedError(f"this {self.name} is not fitted yet: call fit(dataset) first")

    def _resolve_object(self, obj: ObjectSpec | str | None) -> ObjectSpec:
        """``obj`` as an :class:`ObjectSpec`.

        ``None`` is the fitted object, a string a fitted object of that name or else a
        library object (:func:`push_envs.objects.get`).
        """
        if obj is None:
            if len(self.objects_) != 1:
                raise ValueError(
                    f"{self.name} was fitted on {[o.name for o in self.objects_]}: pass obj= to choose"
                )
            return self.objects_[0]
        if isinstance(obj, str):
            fitted = [o for o in self.objects_ if o.name == obj]
            return fitted[0] if fitted else get_object(obj)
        if not isinstance(obj, ObjectSpec):
            raise ValueError(
                f"obj must be an ObjectSpec or an object name, got {type(obj).__name__}"
            )
        return obj

    # ----------------------------------------------------------------- prediction
    @overload
    def predict_rollout(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = ...,
        n_samples: int | None = ...,
        random_state: int | np.random.Generator | None = ...,
        return_info: Literal[False] = ...,
    ) -> NDArray[np.float64]: ...

    @overload
    def predict_rollout(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = ...,
        n_samples: int | None = ...,
        random_state: int | np.random.Generator | None = ...,
        return_info: Literal[True],
    ) -> tuple[NDArray[np.float64], RolloutInfo]: ...

    def predict_rollout(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = None,
        n_samples: int | None = None,
        random_state: int | np.random.Generator | None = None,
        return_info: bool = False,
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], RolloutInfo]:
        """Predict the object's trajectory under a known finger trajectory.

        Args:
            object_pose0: ``(7,)`` or ``(B, 7)`` initial object poses (frame O).
            finger_poses: ``(T+1, 7)`` or ``(B, T+1, 7)`` finger poses including the start.
            obj: the object to predict for, an :class:`ObjectSpec` or a name (a fitted
                object's or a library one's); ``None``: the fitted one. Another object is
                shape transfer (P3).
            n_samples: density models: draw this many stochastic rollouts per input.
            random_state: seed or generator; the same value gives identical output.
                ``None``: the model's ``random_state`` hyperparameter, if any.
            return_info: also return a :class:`RolloutInfo` (the unsupported steps of each
                rollout).

        Returns:
            ``(..., T+1, 7)`` object poses whose first row is ``object_pose0`` (with
            ``n_samples=k``: ``(..., k, T+1, 7)``); with ``return_info``, the pair
            ``(poses, info)``.

        Warns:
            RuntimeWarning: the first time this fitted model kept the object still at an
            unsupported step, with the count of that call (once per fitted model, so a
            planner's replanning does not repeat it; ``return_info`` gives every count).
        """
        self._check_fitted()
        pose0 = validate_poses(object_pose0, "object_pose0")
        finger = validate_poses(finger_poses, "finger_poses")
        if finger.ndim not in (2, 3) or finger.shape[-2] < 2:
            raise ValueError(
                f"finger_poses has shape {finger.shape}, expected (T+1, 7) or (B, T+1, 7) with T >= 1"
            )
        if pose0.ndim not in (1, 2):
            raise ValueError(f"object_pose0 has shape {pose0.shape}, expected (7,) or (B, 7)")
        batched = pose0.ndim == 2 or finger.ndim == 3
        b0 = pose0.reshape(-1, 7)
        f0 = finger.reshape(-1, *finger.shape[-2:])
        if len(b0) != len(f0):
            if len(b0) == 1:
                b0 = np.repeat(b0, len(f0), axis=0)
            elif len(f0) == 1:
                f0 = np.repeat(f0, len(b0), axis=0)
            else:
                raise ValueError(
                    f"object_pose0 holds {len(b0)} poses but finger_poses {len(f0)} trajectories"
                )
        if n_samples is not None:
            if not self.is_density:
                raise ValueError(
                    f"{self.name} is not a density model: n_samples is for KDE and KDEF models"
                )
            check_scalar(n_samples, "n_samples", int, min_val=1)
        obj = self._resolve_object(obj)
        k = n_samples or 1
        self._unsupported = np.zeros(len(b0) * k, dtype=np.int64)
        out = self._rollout(b0, f0, obj, n_samples, self._rng(random_state))
        unsupported = self._unsupported
        self._warn_still("rollout", int(unsupported.sum()))
        out = normalise_quaternions(out)
        if n_samples is None:
            out[:, 0] = b0
        else:
            out[:, :, 0] = b0[:, None]
        counts = unsupported.reshape(len(b0), k) if n_samples is not None else unsupported
        if not batched:
            out, counts = out[0], counts[0]
        if return_info:
            return out, RolloutInfo(unsupported_steps=np.asarray(counts))
        return out

    def predict_step(
        self,
        object_pose: ArrayLike,
        finger_pose: ArrayLike,
        finger_next: ArrayLike,
        *,
        obj: ObjectSpec | str | None = None,
        random_state: int | np.random.Generator | None = None,
    ) -> NDArray[np.float64]:
        """One step ``B_t -> B_t+1`` for planners, batched: poses ``(7,)`` or ``(B, 7)``.

        No contact gating: this is the learned one-step model itself.
        """
        self._check_fitted()
        b = validate_poses(object_pose, "object_pose")
        a = validate_poses(finger_pose, "finger_pose")
        a1 = validate_poses(finger_next, "finger_next")
        shape = np.broadcast_shapes(b.shape, a.shape, a1.shape)
        if len(shape) > 2:
            raise ValueError(
                f"predict_step takes poses (7,) or (B, 7), got broadcast shape {shape}"
            )
        b, a, a1 = (np.broadcast_to(v, shape).reshape(-1, 7) for v in (b, a, a1))
        spec = self._resolve_object(obj)
        self._still_rows: NDArray[np.bool_] | None = None
        out = normalise_quaternions(self._step(b, a, a1, spec, self._rng(random_state), False))
        still = self._take_still(len(b))
        self._warn_still("predict_step", int(still.sum()))
        return out.reshape(shape)

    # why a model keeps the object still at a step it cannot predict (see _warn_still)
    _still_reason: str = "could not be predicted"

    def _count_still(self, still: NDArray[np.bool_]) -> None:
        """Mark the rows of the current ``_step`` call at which the object was kept still."""
        self._still_rows = np.asarray(still, dtype=bool)

    def _take_still(self, n: int) -> NDArray[np.bool_]:
        """The rows ``(n,)`` the last ``_step`` kept still (none if it marked none)."""
        still: NDArray[np.bool_] | None = getattr(self, "_still_rows", None)
        self._still_rows = None
        if still is None:
            return np.zeros(n, dtype=bool)
        if still.shape != (n,):
            raise RuntimeError(
                f"{self.name}._step marked {still.shape} still rows for a batch of {n}"
            )
        return still

    def _warn_still(self, what: str, n: int) -> None:
        """Warn at the user's line when ``n > 0`` steps of a ``what`` were kept still.

        Once per fitted model and ``what`` (``"rollout"`` or ``"predict_step"``).
        """
        warned = self.__dict__.setdefault("_still_warned", set())
        if n and what not in warned:
            warned.add(what)
            warnings.warn(
                f"{self.name}: {n} predicted step(s) of this {what} {self._still_reason}; "
                "the object was kept still there (warned once per fitted model; "
                "predict_rollout(..., return_info=True) counts them per rollout)",
                RuntimeWarning,
                stacklevel=3,  # _warn_still < predict_rollout / predict_step < caller
            )

    def _rng(self, random_state: int | np.random.Generator | None) -> np.random.Generator:
        """The generator of one call; ``None`` falls back on the model's own seed, if any."""
        if random_state is None:
            random_state = getattr(self, "random_state", None)
        return np.random.default_rng(random_state)

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> NDArray[np.float64]:
        """Next object poses ``(n, 7)`` for ``n`` states (``sample``: draw, else arg-max)."""
        raise NotImplementedError

    def _rollout(
        self,
        pose0: NDArray[np.float64],
        finger: NDArray[np.float64],
        obj: ObjectSpec,
        n_samples: int | None,
        rng: np.random.Generator,
    ) -> NDArray[np.float64]:
        """Feed one-step predictions back, batched; the object waits for first contact."""
        k = n_samples or 1
        batch, steps = finger.shape[0], finger.shape[1]
        b0 = np.repeat(pose0, k, axis=0)
        fing = np.repeat(finger, k, axis=0)
        poses = np.empty((batch * k, steps, 7))
        poses[:, 0] = b0
        touched = np.zeros(batch * k, dtype=bool)
        for t in range(steps - 1):
            current = poses[:, t]
            waiting = ~touched
            if waiting.any():
                touched[waiting] = first_contact_mask(obj, current[waiting], fing[waiting, t])
            nxt = current.copy()
            if touched.any():
                self._still_rows = None
                nxt[touched] = self._step(
                    current[touched],
                    fing[touched, t],
                    fing[touched, t + 1],
                    obj,
                    rng,
                    n_samples is not None,
                )
                self._unsupported[touched] += self._take_still(int(touched.sum()))
                if self.separate_finger:
                    nxt[touched] = separate_finger(obj, nxt[touched], fing[touched, t + 1])
            poses[:, t + 1] = nxt
        if n_samples is None:
            return poses
        return poses.reshape(batch, k, steps, 7)

    # ----------------------------------------------------------------- storage
    def _get_state(self) -> dict[str, NDArray]:
        """Fitted state as plain arrays (keys without ``/``-prefix clashes)."""
        return {}

    def _set_state(self, arrays: dict[str, NDArray]) -> None:
        """Restore what :meth:`_get_state` returned."""

    def save(self, path: str) -> None:
        """Write the model (hyperparameters and fitted state) to one ``.npz`` file."""
        from forward_models.io import save_model

        save_model(self, path)

    @classmethod
    def load(cls, path: str) -> BaseForwardModel:
        """Read a model written by :meth:`save`; the file must hold a ``cls``."""
        from forward_models.io import load_model

        model = load_model(path)
        if not isinstance(model, cls):
            raise ValueError(f"{path!r} holds a {type(model).__name__}, not a {cls.__name__}")
        return model
