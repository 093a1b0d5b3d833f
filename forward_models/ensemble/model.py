"""PETS-style probabilistic ensemble forward models: ``PE-G``, ``PE-GA``, ``PE-GAE``.

A :class:`~forward_models.ensemble.network.GaussianEnsemble` (``E`` Gaussian MLPs, PETS,
Chua et al. 2018) learns the object's one-step motion ``T^{B_t,B_t+1}`` in its own frame
(eq. 1) from the same information as KDEF and LWPR, in the object's heading frame
(:mod:`forward_models.contacts`, ``global_frame="heading"``); each transform is 6 Euler
numbers ``[x, y, z, roll, pitch, yaw]`` (:data:`forward_models.parameterisation.EULER`):

=======  =========  ==============================================================
variant  input dim  input
=======  =========  ==============================================================
PE-G     18         ``T^{A_t,A_t+1}``, ``T^{A_t,B_t}``, ``T^{H_t,B_t}``
PE-GA    31         G, ``T^{A^L_t,A^L_t+1}``, ``T^{A^L_t,B^L_t}``, agent flag (0/1)
PE-GAE   31 + 7N    GA, ``T^{E^Sk_t,B^Sk_t}`` for ``k = 1 ... N``, then the N env flags
=======  =========  ==============================================================

The predicted motion (6 Euler numbers) is decoded and applied, ``B_t+1 = B_t T^{B_t,B_t+1}``.
Training uses every transition after first contact
(:func:`forward_models.features.training_transitions`); rows with non-finite inputs (a
degenerate contact frame) are left out with a ``RuntimeWarning``, and at prediction such
a state is kept still (counted, a KeptStillWarning). The held-out rows for early stopping
are whole pushes.

Prediction: the point estimate (``n_samples=None``) is the ensemble mean of the members'
means. ``n_samples=k`` is PETS's trajectory sampling TS-infinity: each of the ``B k``
rollouts is given one member (drawn from the call's generator) for its whole length, and
each step draws from that member's Gaussian, so the spread of the samples holds both the
noise the members learned and their disagreement. The contact gating is
:class:`~forward_models.rollout.RolloutStepper`'s, and :meth:`ProbabilisticEnsemble.stepper`
gives a :class:`~forward_models.ModelEnv` the same draws. ``_step(..., sample=True)`` on its
own draws a member per row.

Defaults, one line each, chosen on held-out training pushes of the realistic P1 box
(docs/design-notes.md, "Probabilistic ensemble"):

- ``smoothing="auto"``: learning from smoothed tracked poses halves the rollout error
  (the net otherwise learns the tracking noise into its motions);
- 5 members of 3 x 128 SiLU, batches of 512 at learning rate 2e-3, at most 40 epochs:
  the fit of 400 pushes stays within a minute on one core; wider or deeper members (PETS's
  4 x 200) scored within one standard error of it at up to twice the fit time;
- ``separate_finger=False``: moving the object out of the finger changed nothing measurable.
"""

from __future__ import annotations

import time
import warnings
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.constraints import Interval, Options, Satisfies
from forward_models.contacts import (
    INFO_SETS,
    ContactConfig,
    StepInformation,
    step_information,
)
from forward_models.ensemble.network import (
    BOOTSTRAPS,
    STOP_ON,
    GaussianEnsemble,
    fit_gaussian_ensemble,
)
from forward_models.features import training_transitions
from forward_models.parameterisation import EULER
from forward_models.registry import register
from forward_models.rollout import RolloutResult, RolloutStepper, StepResult, roll_out
from forward_models.smoothing import check_smoothing, resolve_window
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec
from push_envs.poses import compose

__all__ = ["ProbabilisticEnsemble", "ensemble_input_dim", "ensemble_inputs"]


def ensemble_input_dim(info: str, n_env_points: int) -> int:
    """The input dimension of an information set: 18, 31 or 31 + 7N (module table)."""
    if info not in INFO_SETS:
        raise ValueError(f"unknown information set {info!r}; valid: {list(INFO_SETS)}")
    return {"G": 18, "GA": 31, "GAE": 31 + 7 * n_env_points}[info]


def ensemble_inputs(si: StepInformation, info: str) -> NDArray[np.float64]:
    """The network inputs ``(..., ensemble_input_dim)`` of steps described by ``si``.

    Args:
        si: :func:`forward_models.contacts.step_information` of the steps, computed with
            (at least) information set ``info``.
        info: ``"G"``, ``"GA"`` or ``"GAE"``.

    Returns:
        Euler vectors (metres, radians) and 0/1 flags, in the order of the module table.
    """
    batch = si.global_x.shape[:-2]
    parts = [EULER.encode(si.global_x).reshape(*batch, -1)]
    if "A" in info:
        parts.append(EULER.encode(si.agent_x).reshape(*batch, -1))
        parts.append(si.agent_on[..., None].astype(np.float64))
    if "E" in info:
        parts.append(EULER.encode(si.env_x).reshape(*batch, -1))
        parts.append(si.env_on.astype(np.float64))
    return np.concatenate(parts, axis=-1)


@register({f"PE-{info}": {"info": info} for info in INFO_SETS})
class ProbabilisticEnsemble(BaseForwardModel):
    """A probabilistic ensemble of Gaussian MLPs of the one-step motion (``PE-G``, ``-GA``, ``-GAE``).

    Args:
        info: information set, ``"G"``, ``"GA"`` or ``"GAE"``.
        n_members: ensemble size ``E``.
        hidden: width of each hidden layer (SiLU).
        layers: number of hidden layers.
        max_epochs: most passes over the training transitions.
        patience: early stopping: epochs without a better held-out score.
        batch_size: transitions per member per minibatch.
        learning_rate: Adam's step size.
        weight_decay: L2 penalty of the weights.
        holdout_fraction: share of the training pushes held out for early stopping
            (0: train ``max_epochs`` and keep the last weights).
        bootstrap: what each member is trained on: a bootstrap of the training
            ``"groups"`` (pushes) or of the ``"rows"`` (transitions).
        stop_on: early stopping on the held-out ``"nll"`` or ``"mse"``.
        n_env_points: number N of environment contact points (``GAE`` only).
        smoothing: Savitzky-Golay window (frames) applied to the tracked training poses,
            ``"auto"`` or ``None`` (learned as recorded); see :mod:`forward_models.smoothing`.
        separate_finger: after each predicted rollout step, move the object out of the
            finger tip sphere (:func:`forward_models.consistency.separate_finger`).
        threads: torch threads during ``fit`` (prediction is numpy).
        random_state: seed of the fit (split, bootstraps, weights, minibatches) and the
            default seed of sampled rollouts; ``None`` draws fresh entropy.

    Attributes:
        ensemble_: the fitted :class:`~forward_models.ensemble.network.GaussianEnsemble`.
        n_transitions_: training transitions used (held-out ones included).
        epochs_: epochs trained.
        holdout_nll_, holdout_mse_: held-out scores of the kept weights (standardised
            units; ``nan`` without a held-out set).
        fit_seconds_: wall-clock seconds of ``fit`` (features included).
        smoothing_window_: the smoothing window used (``None``: none).
    """

    is_density: ClassVar[bool] = True
    _rollout_is_fed_back: ClassVar[bool] = True  # _rollout is the stepper's loop
    _still_reason = "had non-finite inputs (a degenerate contact frame)"
    _parameter_constraints = {  # noqa: RUF012 (read-only table)
        "info": Options(INFO_SETS),
        "n_members": Interval(int, 1),
        "hidden": Interval(int, 1),
        "layers": Interval(int, 0),
        "max_epochs": Interval(int, 1),
        "patience": Interval(int, 1),
        "batch_size": Interval(int, 1),
        "learning_rate": Interval(float, 0.0, closed="neither"),
        "weight_decay": Interval(float, 0.0),
        "holdout_fraction": Interval(float, 0.0, 1.0, closed="left"),
        "bootstrap": Options(BOOTSTRAPS),
        "stop_on": Options(STOP_ON),
        "n_env_points": Interval(int, 1),
        "smoothing": Satisfies(check_smoothing),
        "separate_finger": Options((True, False)),
        "threads": Interval(int, 1),
        "random_state": Interval(int, allow_none=True),
    }

    def __init__(
        self,
        *,
        info: str = "GA",
        n_members: int = 5,
        hidden: int = 128,
        layers: int = 3,
        max_epochs: int = 40,
        patience: int = 5,
        batch_size: int = 512,
        learning_rate: float = 2e-3,
        weight_decay: float = 1e-5,
        holdout_fraction: float = 0.1,
        bootstrap: str = "groups",
        stop_on: str = "nll",
        n_env_points: int = 8,
        smoothing: int | str | None = "auto",
        separate_finger: bool = False,
        threads: int = 1,
        random_state: int | None = 0,
    ) -> None:
        self.info = info
        self.n_members = n_members
        self.hidden = hidden
        self.layers = layers
        self.max_epochs = max_epochs
        self.patience = patience
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.holdout_fraction = holdout_fraction
        self.bootstrap = bootstrap
        self.stop_on = stop_on
        self.n_env_points = n_env_points
        self.smoothing = smoothing
        self.separate_finger = separate_finger
        self.threads = threads
        self.random_state = random_state

    @property
    def name(self) -> str:
        """The registered name of this variant, ``"PE-<info>"`` (e.g. ``"PE-GA"``)."""
        return f"PE-{self.info}"

    @property
    def _config(self) -> ContactConfig:
        return ContactConfig(n_env_points=self.n_env_points, global_frame="heading")

    # ----------------------------------------------------------------- fitting
    def _fit(self, dataset: PushDataset) -> None:
        t0 = time.perf_counter()
        self.smoothing_window_ = resolve_window(self.smoothing, dataset)
        tr = training_transitions(
            dataset, info=self.info, config=self._config, smoothing=self.smoothing_window_
        )
        X = ensemble_inputs(tr.info, self.info)
        Y = EULER.encode(tr.global_y)
        finite = np.isfinite(X).all(axis=1) & np.isfinite(Y).all(axis=1)
        if not finite.all():
            warnings.warn(
                f"{self.name}: {int((~finite).sum())} of {len(X)} training transitions have "
                "non-finite inputs and are left out",
                RuntimeWarning,
                stacklevel=3,
            )
        if not finite.any():
            raise ValueError(f"{self.name}: no finite training transition")
        ensemble = fit_gaussian_ensemble(
            X[finite],
            Y[finite],
            tr.episode[finite],
            n_members=self.n_members,
            hidden=self.hidden,
            layers=self.layers,
            max_epochs=self.max_epochs,
            patience=self.patience,
            batch_size=self.batch_size,
            learning_rate=self.learning_rate,
            weight_decay=self.weight_decay,
            holdout_fraction=self.holdout_fraction,
            bootstrap=self.bootstrap,
            stop_on=self.stop_on,
            threads=self.threads,
            seed=self.random_state,
        )
        self._keep(ensemble, int(finite.sum()), time.perf_counter() - t0)

    def _keep(self, ensemble: GaussianEnsemble, n_transitions: int, seconds: float) -> None:
        self.ensemble_ = ensemble
        self.n_transitions_ = n_transitions
        self.epochs_ = ensemble.summary.epochs
        self.holdout_nll_ = float(ensemble.summary.holdout_nll)
        self.holdout_mse_ = float(ensemble.summary.holdout_mse)
        self.fit_seconds_ = float(seconds)

    # ----------------------------------------------------------------- prediction
    def _features(
        self,
        obj: ObjectSpec,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        si = step_information(
            obj,
            object_pose,
            finger_pose,
            finger_next,
            info=self.info,
            config=self._config,
            terrain=self.terrain_,
        )
        return ensemble_inputs(si, self.info)

    def _motion_step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        members: NDArray[np.intp] | None,
    ) -> StepResult:
        """One step; ``members``: draw row ``i`` from member ``members[i]``, else the mean."""
        X = self._features(obj, object_pose, finger_pose, finger_next)
        finite = np.isfinite(X).all(axis=1)
        Y = np.zeros((len(X), 6))
        if finite.any():
            if members is None:
                Y[finite] = self.ensemble_.mean_prediction(X[finite])
            else:
                mean, var = self.ensemble_.predict_members(X[finite], members[finite])
                Y[finite] = mean + np.sqrt(var) * rng.standard_normal(mean.shape)
        poses = compose(object_pose, EULER.decode(Y))
        still = np.logical_not(finite)
        poses[still] = object_pose[still]  # kept still exactly
        return StepResult(poses, still)

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> StepResult:
        members = rng.integers(self.ensemble_.n_members, size=len(object_pose)) if sample else None
        return self._motion_step(object_pose, finger_pose, finger_next, obj, rng, members)

    def _new_stepper(
        self, obj: ObjectSpec, rng: np.random.Generator, n: int, sample: bool, **labels: Any
    ) -> RolloutStepper:
        """A stepper of ``n`` rollouts; ``sample``: each keeps one member (TS-infinity)."""
        if not sample:
            return RolloutStepper(
                self._step, obj, rng, n=n, separate=bool(self.separate_finger), **labels
            )
        members = rng.integers(self.ensemble_.n_members, size=n)  # one per rollout
        stepper: RolloutStepper

        def step(
            object_pose: NDArray[np.float64],
            finger_pose: NDArray[np.float64],
            finger_next: NDArray[np.float64],
            obj: ObjectSpec,
            rng: np.random.Generator,
            sample: bool,
        ) -> StepResult:
            # the stepper passes the rollouts that have touched the object, in order
            rows = members[np.flatnonzero(stepper.touched)]
            return self._motion_step(object_pose, finger_pose, finger_next, obj, rng, rows)

        stepper = RolloutStepper(
            step, obj, rng, n=n, sample=True, separate=bool(self.separate_finger), **labels
        )
        return stepper

    def stepper(
        self,
        obj: ObjectSpec | str | None = None,
        *,
        n: int = 1,
        sample: bool = False,
        random_state: int | np.random.Generator | None = None,
    ) -> RolloutStepper:
        """A stepper of ``n`` rollouts as ``predict_rollout`` steps them (see the base class).

        ``sample``: each rollout draws from one member for its whole length, as
        ``predict_rollout(..., n_samples=1)`` does.
        """
        self._check_fitted()
        return self._new_stepper(
            self._resolve_object(obj),
            self._rng(random_state),
            n,
            sample,
            label=self.name,
            reason=self._still_reason,
        )

    def _rollout(
        self,
        pose0: NDArray[np.float64],
        finger: NDArray[np.float64],
        obj: ObjectSpec,
        n_samples: int | None,
        rng: np.random.Generator,
    ) -> RolloutResult:
        k = n_samples or 1
        batch, steps = finger.shape[0], finger.shape[1]
        stepper = self._new_stepper(obj, rng, batch * k, n_samples is not None)
        poses, unsupported = roll_out(
            stepper, np.repeat(pose0, k, axis=0), np.repeat(finger, k, axis=0)
        )
        if n_samples is not None:
            poses = poses.reshape(batch, k, steps, 7)
        return RolloutResult(poses, unsupported)

    # ----------------------------------------------------------------- storage
    def _get_state(self) -> dict[str, NDArray]:
        return {
            **self.ensemble_.to_arrays(prefix="ensemble."),
            "n_transitions": np.array(self.n_transitions_, dtype=np.int64),
            "fit_seconds": np.array(self.fit_seconds_),
            "smoothing_window": np.array(self.smoothing_window_ or 0, dtype=np.int64),
        }

    def _set_state(self, arrays: dict[str, NDArray]) -> None:
        try:
            ensemble = GaussianEnsemble.from_arrays(arrays, prefix="ensemble.")
        except (ValueError, IndexError, TypeError) as exc:
            raise ValueError(
                f"{self.name}: the saved network weights are unusable ({exc}); the file is "
                "corrupted or incomplete: refit the model and save it again"
            ) from None
        expected = {
            "inputs": (ensemble.n_inputs, ensemble_input_dim(self.info, self.n_env_points)),
            "targets": (ensemble.n_outputs, 6),
            "members": (ensemble.n_members, self.n_members),
            "hidden layers": (len(ensemble.weights) - 1, self.layers),
        }
        for what, (found, wanted) in expected.items():
            if found != wanted:
                raise ValueError(
                    f"{self.name}: the saved network has {found} {what} where its "
                    f"hyperparameters say {wanted}; the file is corrupted: refit the model "
                    "and save it again"
                )
        self._keep(ensemble, int(arrays["n_transitions"]), float(arrays["fit_seconds"]))
        self.smoothing_window_ = int(arrays.get("smoothing_window", 0)) or None
