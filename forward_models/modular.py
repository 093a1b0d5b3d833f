"""The modular prediction scheme of the paper (Fig. 2): one predictor per context."""

from __future__ import annotations

import json
from typing import Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.base import BaseForwardModel, _Prediction
from forward_models.constraints import Options, Satisfies
from forward_models.contract import RolloutInfo
from forward_models.io import model_arrays, model_from_arrays
from forward_models.registry import make, register, spec
from forward_models.rollout import RolloutStepper, StepResult
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec

__all__ = ["ModularPredictor"]


def _registered_name(value: Any, name: str) -> None:
    try:
        spec(value)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None


def _dict_or_none(value: Any, name: str) -> None:
    if value is not None and not isinstance(value, dict):
        raise ValueError(f"{name} must be a dict of hyperparameters or None, got {value!r}")


@register("Modular")
class ModularPredictor(BaseForwardModel):
    """A mapping from context (object name, terrain) to predictors fitted on it.

    ``fit`` fits one ``base`` predictor per context of the dataset. A query selects the
    predictor of its object (and terrain); for an object it has never seen it transfers:
    with a factorised base (KDEF-GA, KDEF-GAE) a model pooled over every training object
    carries its contact experts onto the new one; with a base that cannot pool, the
    predictor of the most similar known object (by bounding-box size) runs on the new
    object with whatever information it has.

    Args:
        base: registered name of the per-context predictor (``forward_models.available()``).
        base_params: hyperparameters passed to every ``base`` predictor.
        transfer: fit the pooled transfer model too (when the base can pool).
    """

    accepts_several_objects = True
    accepts_several_terrains = True
    _parameter_constraints = {  # noqa: RUF012 (read-only table)
        "base": Satisfies(_registered_name),
        "base_params": Satisfies(_dict_or_none),
        "transfer": Options((True, False)),
    }

    def __init__(
        self,
        *,
        base: str,
        base_params: dict[str, Any] | None = None,
        transfer: bool = True,
    ) -> None:
        self.base = base
        self.base_params = base_params
        self.transfer = transfer

    @property
    def name(self) -> str:
        """``"Modular[<base>]"``, after the per-context predictor."""
        return f"Modular[{self.base}]"

    def _new_base(self) -> BaseForwardModel:
        return make(self.base, **(self.base_params or {}))

    def _fit(self, dataset: PushDataset) -> None:
        groups: dict[tuple[str, str], list[int]] = {}
        for i, ep in enumerate(dataset):
            groups.setdefault((ep.obj.name, ep.context.terrain), []).append(i)
        self.predictors_ = {
            key: self._new_base().fit(dataset.subset(idx)) for key, idx in groups.items()
        }
        prototype = self._new_base()
        self.transfer_model_ = None
        if self.transfer and prototype.accepts_several_objects and len(dataset.objects) > 1:
            self.transfer_model_ = prototype.fit(dataset)

    @property
    def contexts_(self) -> list[tuple[str, str]]:
        """The fitted contexts, ``(object name, terrain)`` pairs."""
        return list(self.predictors_)

    def predictor_for(self, obj: ObjectSpec, terrain: str | None = None) -> BaseForwardModel:
        """The predictor used for ``obj`` on ``terrain`` (``None``: any terrain it was fitted on)."""
        self._check_fitted()
        matches = [
            k for k in self.predictors_ if k[0] == obj.name and (terrain is None or k[1] == terrain)
        ]
        if matches:
            return self.predictors_[matches[0]]
        if self.transfer_model_ is not None and (
            terrain is None or terrain == self.transfer_model_.terrain_.name
        ):
            return self.transfer_model_
        candidates = [k for k in self.predictors_ if terrain is None or k[1] == terrain]
        if not candidates:
            raise ValueError(f"no predictor for terrain {terrain!r}; contexts: {self.contexts_}")
        size = np.asarray(obj.half_extents)

        def gap(key: tuple[str, str]) -> float:
            return float(np.linalg.norm(self.predictors_[key].objects_[0].half_extents - size))

        return self.predictors_[min(candidates, key=gap)]

    def _resolve_object(self, obj: ObjectSpec | str | None) -> ObjectSpec:
        if obj is None and len(self.objects_) > 1:
            raise ValueError(f"{self.name} holds contexts {self.contexts_}: pass obj= to choose")
        return super()._resolve_object(obj)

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
        terrain: str | None = ...,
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
        terrain: str | None = ...,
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
        terrain: str | None = None,
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], RolloutInfo]:
        """As :meth:`BaseForwardModel.predict_rollout`, choosing the context by ``obj`` and ``terrain``.

        The context's predictor rolls out (with its own seed and contact gating); its
        kept-still warning names it.
        """
        prediction = self._predict(
            object_pose0,
            finger_poses,
            obj=obj,
            n_samples=n_samples,
            random_state=random_state,
            terrain=terrain,
        )
        return self._report(prediction, return_info)

    def _predict(
        self,
        object_pose0: ArrayLike,
        finger_poses: ArrayLike,
        *,
        obj: ObjectSpec | str | None = None,
        n_samples: int | None = None,
        random_state: int | np.random.Generator | None = None,
        terrain: str | None = None,
    ) -> _Prediction:
        self._check_fitted()
        obj_spec = self._resolve_object(obj)
        model = self.predictor_for(obj_spec, terrain)
        return model._predict(
            object_pose0,
            finger_poses,
            obj=obj_spec,
            n_samples=n_samples,
            random_state=random_state,
        )

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> StepResult | NDArray[np.float64]:
        return self.predictor_for(obj)._step(
            object_pose, finger_pose, finger_next, obj, rng, sample
        )

    def stepper(
        self,
        obj: ObjectSpec | str | None = None,
        *,
        n: int = 1,
        sample: bool = False,
        random_state: int | np.random.Generator | None = None,
    ) -> RolloutStepper | None:
        """The stepper of the context's predictor (see :meth:`BaseForwardModel.stepper`)."""
        self._check_fitted()
        obj_spec = self._resolve_object(obj)
        return self.predictor_for(obj_spec).stepper(
            obj_spec, n=n, sample=sample, random_state=random_state
        )

    @property
    def tuned_params_(self) -> dict[str, Any] | None:
        """``{object name: tuned parameters}`` if every context's predictor has them, else ``None``."""
        self._check_fitted()
        parts = {key[0]: m.tuned_params_ for key, m in self.predictors_.items()}
        return parts if all(p is not None for p in parts.values()) else None

    @property
    def is_density(self) -> bool:  # type: ignore[override]
        """Whether the base predictor is a density model."""
        return self._new_base().is_density

    # ----------------------------------------------------------------- storage
    def _get_state(self) -> dict[str, np.ndarray]:
        arrays: dict[str, np.ndarray] = {}
        models = list(self.predictors_.values())
        keys = [list(k) for k in self.predictors_]
        if self.transfer_model_ is not None:
            models.append(self.transfer_model_)
        arrays["contexts"] = np.array(
            json.dumps({"keys": keys, "has_transfer": self.transfer_model_ is not None})
        )
        for i, model in enumerate(models):
            meta, sub = model_arrays(model)
            arrays[f"m{i}/__meta__"] = np.array(json.dumps(meta))
            arrays.update({f"m{i}/{k}": v for k, v in sub.items()})
        return arrays

    def _set_state(self, arrays: dict[str, np.ndarray]) -> None:
        info = json.loads(str(arrays["contexts"][()]))
        n = len(info["keys"]) + int(info["has_transfer"])
        models = []
        for i in range(n):
            prefix = f"m{i}/"
            sub = {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
            meta = json.loads(str(sub.pop("__meta__")[()]))
            models.append(model_from_arrays(meta, sub, f"context model {i}"))
        self.predictors_ = {tuple(k): m for k, m in zip(info["keys"], models, strict=False)}
        self.transfer_model_ = models[-1] if info["has_transfer"] else None
