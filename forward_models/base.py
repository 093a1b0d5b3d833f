"""The machinery every predictor shares: :class:`BaseForwardModel`.

Consumers depend on the :class:`~forward_models.contract.ForwardModel` protocol only.
:class:`BaseForwardModel` is an optional base class that gives a predictor, scikit-learn
style,

- ``get_params`` / ``set_params`` / :func:`clone` from the keyword-only arguments of its
  ``__init__`` (which only stores them), checked against a declarative constraints table
  (:mod:`forward_models.constraints`) when built, in ``set_params`` and in ``fit``;
- input checking and batching of ``predict_rollout`` (``(7,)`` or ``(B, 7)`` start poses,
  ``(T+1, 7)`` or ``(B, T+1, 7)`` finger trajectories), seeded randomness, a clear error
  before fitting;
- the multi-step rollout by feeding each one-step prediction back (paper Section 5.2),
  batched over rollouts, with no prediction before the first finger-object contact (the
  object stays put until then, paper Section 8.3), for models that implement ``_step``
  (:mod:`forward_models.rollout`); predicting never changes the model, and steps it
  could not predict are counted (``return_info``) and warned (:class:`KeptStillWarning`);
- what ``fit`` chose and tuned (``selected_params_``, ``tuned_params_``);
- ``save`` / :func:`forward_models.load` without pickle (:mod:`forward_models.io`).
"""

from __future__ import annotations

import warnings
from typing import (
    Any,
    ClassVar,
    Literal,
    NamedTuple,
    TypeVar,
    overload,
)

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.contract import NotFittedError, RolloutInfo, resolve_object
from forward_models.params import Hyperparameters
from forward_models.rollout import (
    KeptStillWarning,
    RolloutResult,
    RolloutStepper,
    StepResult,
    as_rollout_result,
    as_step_result,
    batch_rollout_inputs,
    kept_still_message,
    roll_out,
)
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec
from push_envs.poses import normalise_quaternions, validate_poses
from push_envs.terrain import Terrain
from push_envs.validation import check_scalar

__all__ = ["BaseForwardModel", "clone"]


_Model = TypeVar("_Model", bound="BaseForwardModel")


def _is_select(value: Any) -> bool:
    return isinstance(value, str) and value == "select"


def clone(model: _Model) -> _Model:
    """A new, unfitted model with the same hyperparameters."""
    return type(model)(**model.get_params())


class _Prediction(NamedTuple):
    """A checked rollout: poses, kept-still counts and the model that stepped them."""

    poses: NDArray[np.float64]
    unsupported_steps: NDArray[np.int64]
    predictor: BaseForwardModel


class BaseForwardModel(Hyperparameters):
    """Shared machinery; subclasses implement ``_fit`` and ``_step`` (or ``_rollout``).

    Class attributes:
        is_density: draws ``n_samples`` stochastic rollouts.
        accepts_several_objects: ``fit`` takes a dataset of several objects (pooled).
        learns_from_pushes: what ``fit`` learns depends on the pushes beyond their object
            and world (``False`` for ``Stationary`` and the oracle: more pushes cannot
            change them, so a learning loop need not refit them).
        _parameter_constraints: ``{hyperparameter: constraint}``
            (:mod:`forward_models.constraints`), checked when the model is built, in
            ``set_params`` and in ``fit``.
    """

    is_density: ClassVar[bool] = False
    # move the object out of the finger after each rollout step (a hyperparameter of the
    # predictors that offer it, forward_models.consistency)
    separate_finger: bool = False
    accepts_several_objects: ClassVar[bool] = False
    accepts_several_terrains: ClassVar[bool] = False
    learns_from_pushes: ClassVar[bool] = True

    @property
    def name(self) -> str:
        """The paper's name of this variant (e.g. ``"KDEF-GAEq"``)."""
        return type(self).__name__

    # ----------------------------------------------------------------- fitting
    def fit(self: _Model, dataset: PushDataset) -> _Model:
        """Learn from the pushes of ``dataset``; returns ``self``."""
        self._validate_params()  # attributes may have been assigned directly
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
        """``obj`` as an :class:`ObjectSpec` (:func:`~forward_models.contract.resolve_object`)."""
        return resolve_object(obj, self.objects_, self.name)

    # ----------------------------------------------------------------- choices
    #: Hyperparameters ``fit`` chooses on held-out pushes when given ``"select"``; the
    #: choice is the fitted attribute of the same name with a trailing ``_``.
    _chosen_when_select: ClassVar[tuple[str, ...]] = ()

    def _selecting(self) -> list[str]:
        return [p for p in self._chosen_when_select if _is_select(getattr(self, p))]

    @property
    def selects_hyperparameters(self) -> bool:
        """Whether ``fit`` chooses anything on held-out pushes (a ``"select"`` value).

        Readable before fitting; a refit with :attr:`selected_params_` chooses nothing.
        """
        return bool(self._selecting())

    @property
    def selected_params_(self) -> dict[str, Any]:
        """The hyperparameters that fix what ``fit`` chose on held-out pushes.

        Values to pass back to ``make`` (or ``set_params``) so that a refit chooses
        nothing: a ``"select"`` value becomes the chosen number. ``{}`` when nothing was
        chosen.
        """
        self._check_fitted()
        return {p: getattr(self, p + "_") for p in self._selecting()}

    @property
    def tuned_params_(self) -> dict[str, Any] | None:
        """The surface parameters a tuned physics engine found by grid search, else ``None``."""
        self._check_fitted()
        return None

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

        Predicting leaves the model unchanged (what a call finds out is returned).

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
            KeptStillWarning: the call kept the object still at unsupported steps (the
            count of the call; ``return_info`` gives the count of every rollout).
        """
        prediction = self._predict(
            object_pose0, finger_poses, obj=obj, n_samples=n_samples, random_state=random_state
        )
        return self._report(prediction, return_info)

    def _report(
        self, prediction: _Prediction, return_info: bool
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], RolloutInfo]:
        """The public result of :meth:`_predict`, warning at the caller of ``predict_rollout``."""
        n = int(prediction.unsupported_steps.sum())
        if n:
            source = prediction.predictor
            warnings.warn(
                kept_still_message(source.name, source._still_reason, "rollout", n),
                KeptStillWarning,
                stacklevel=3,  # _report < predict_rollout < caller
            )
        if return_info:
            return prediction.poses, RolloutInfo(unsupported_steps=prediction.unsupported_steps)
        return prediction.poses

    def _predict(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = None,
        n_samples: int | None = None,
        random_state: int | np.random.Generator | None = None,
    ) -> _Prediction:
        """``predict_rollout`` without the warning (hold-out scoring counts, not warns)."""
        self._check_fitted()
        b0, f0, batched = batch_rollout_inputs(object_pose0, finger_poses)
        if n_samples is not None:
            if not self.is_density:
                raise ValueError(
                    f"{self.name} is not a density model: n_samples is for KDE and KDEF models"
                )
            check_scalar(n_samples, "n_samples", int, min_val=1)
        spec = self._resolve_object(obj)
        k = n_samples or 1
        out, unsupported = as_rollout_result(
            self._rollout(b0, f0, spec, n_samples, self._rng(random_state)), len(b0) * k
        )
        out = normalise_quaternions(out)
        if n_samples is None:
            out[:, 0] = b0
        else:
            out[:, :, 0] = b0[:, None]
        counts = np.asarray(unsupported, dtype=np.int64)
        if n_samples is not None:
            counts = counts.reshape(len(b0), n_samples)
        if not batched:
            out, counts = out[0], counts[0]
        return _Prediction(out, np.asarray(counts), self)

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

        Warns:
            KeptStillWarning: the model could not predict some of the states.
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
        result = as_step_result(self._step(b, a, a1, spec, self._rng(random_state), False), len(b))
        n = int(np.count_nonzero(result.still))
        if n:
            warnings.warn(
                kept_still_message(self.name, self._still_reason, "predict_step", n),
                KeptStillWarning,
                stacklevel=2,  # predict_step < caller
            )
        return normalise_quaternions(result.poses).reshape(shape)

    def stepper(
        self,
        obj: ObjectSpec | str | None = None,
        *,
        n: int = 1,
        sample: bool = False,
        random_state: int | np.random.Generator | None = None,
    ) -> RolloutStepper | None:
        """A stepper that advances ``n`` rollouts one step at a time as ``predict_rollout`` does.

        Stepping it from ``object_pose0`` along a finger trajectory gives exactly (before
        quaternion renormalisation) what ``predict_rollout`` returns for it with the same
        ``random_state`` (``sample``: with ``n_samples=1``). ``None`` for a model whose
        rollouts are not fed-back single steps: one with a ``_rollout`` of its own (the
        physics engine's simulation carries velocities), unless that is only a shortcut
        of the loop (``_rollout_is_fed_back``).
        """
        self._check_fitted()
        if type(self)._rollout is not BaseForwardModel._rollout and not self._rollout_is_fed_back:
            return None
        return RolloutStepper(
            self._step,
            self._resolve_object(obj),
            self._rng(random_state),
            n=n,
            sample=sample,
            separate=bool(self.separate_finger),
            label=self.name,
            reason=self._still_reason,
        )

    # why a model keeps the object still at a step it cannot predict (the warning's text)
    _still_reason: str = "could not be predicted"
    # a _rollout of a subclass's own is a shortcut of the fed-back loop of its _step
    _rollout_is_fed_back: ClassVar[bool] = False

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
    ) -> StepResult | NDArray[np.float64]:
        """Next object poses ``(n, 7)`` for ``n`` states and the rows kept still ``(n,)``.

        ``sample``: draw from the density, else its arg-max. Must not change ``self``. A
        plain ``(n, 7)`` array means that no row was kept still.
        """
        raise NotImplementedError

    def _rollout(
        self,
        pose0: NDArray[np.float64],
        finger: NDArray[np.float64],
        obj: ObjectSpec,
        n_samples: int | None,
        rng: np.random.Generator,
    ) -> RolloutResult | NDArray[np.float64]:
        """Rollouts ``(B, T+1, 7)`` (``(B, k, T+1, 7)``) and kept-still counts ``(B * k,)``.

        One-step predictions fed back by :func:`forward_models.rollout.roll_out`. An
        override may return the poses alone (no step kept still).
        """
        k = n_samples or 1
        batch, steps = finger.shape[0], finger.shape[1]
        stepper = RolloutStepper(
            self._step,
            obj,
            rng,
            n=batch * k,
            sample=n_samples is not None,
            separate=bool(self.separate_finger),
        )
        poses, unsupported = roll_out(
            stepper, np.repeat(pose0, k, axis=0), np.repeat(finger, k, axis=0)
        )
        if n_samples is not None:
            poses = poses.reshape(batch, k, steps, 7)
        return RolloutResult(poses, unsupported)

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
