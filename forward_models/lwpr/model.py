"""LWPR forward models of Kopicki et al. (Sections 5.3, 6 and 8.1; Table 1).

The one-step map of eq. 3 (``LWPR-G``), and its enlargement by contact information of
eq. 5 (``LWPR-GA``, ``LWPR-GAE``), learnt by Locally Weighted Projection Regression
(:class:`forward_models.lwpr.LWPR`) with every transform in the Euler parameterisation
``[x, y, z, roll, pitch, yaw]`` (:data:`forward_models.parameterisation.EULER`), as the
paper ran LWPR throughout:

=========  =========  ==================================================================
variant    input dim  input (each transform 6 Euler numbers, in this order)
=========  =========  ==================================================================
LWPR-G     18         ``T^{A_t,A_t+1}``, ``T^{A_t,B_t}``, ``T^{B_t,O}``
LWPR-GA    24         G, then ``T^{A^L_t,B^L_t}`` (eq. 5)
LWPR-GAE   24 + 6N    GA, then ``T^{E^Sk_t,B^Sk_t}`` for ``k = 1 ... N``
=========  =========  ==================================================================

The output (6 numbers) is the object's motion ``T^{B_t,B_t+1}`` in its own frame (eq. 1);
a prediction is decoded to a pose and applied, ``B_t+1 = B_t T^{B_t,B_t+1}``. The G/A/E
transforms are those of :mod:`forward_models.contacts` (its docstring defines the local
frames); eq. 5 enlarges the domain by the agent contact's ``T^{A^L_t,B^L_t}`` only, so the
finger's local motion ``T^{A^L_t,A^L_t+1}`` (which KDEF's agent factor conditions on) is
not an LWPR input, which is how Table 1 counts 24.

Training (one LWPR with ``n_out = 6``): every transition after first contact of the
dataset (:func:`forward_models.features.training_transitions`), presented one at a time
for ``epochs`` passes, each in a fresh seeded random order. Inputs and outputs are scaled
by their spread over the training set (LWPR's ``norm_in`` / ``norm_out``), so one
isotropic ``init_D`` means the same in metres and radians, in every variant.

Model selection: :func:`select_init_D` scores a few ``init_D`` on hold-out pushes (the
paper's grid search on a hold-out set of the test set's size, Section 9.2);
``LWPRModel(init_D="select")`` runs it inside ``fit`` on a split of the training pushes.

Defaults (``init_D=0.5``, ``epochs=5``) were chosen that way on the P1 box with the
realistic profile (``collect("PushBox-v0", 450, seed=2024, reality="realistic")``; pushes
0-349 fitted, 350-399 held out; hold-out ``E_av^norm`` of ``init_D`` 0.25/0.5/1/2/4/8 =
0.51/0.34/0.48/0.35/0.52/0.39). Fitted on pushes 0-399, LWPR-G scores 0.40 +/- 0.03 on
pushes 400-449 against the true poses (Stationary 1.02), see the slow test in
``tests/forward_models/test_lwpr_model.py``. About 30% of those pushes topple the box,
and whether a rollout topples is decided by a small bias of the learned pitch rate fed
back over 100 steps: at 2 epochs the hold-out error of one fit ranged from 0.30 to 0.78
over ``init_D`` and the presentation order (``random_state``); more epochs narrow that
(``init_D=1``: 0.71, 0.44, 0.36 at 2, 4, 8 epochs), hence 5. On the same split with
the same defaults LWPR-GA scores 0.39 +/- 0.03 (and the finger or table penetrates the
prediction by > 3 mm in 37% of steps, against 79% for LWPR-G). LWPR-GAE (N = 8, 72
inputs) is unstable: 1.06 +/- 0.24 (4 of 50 rollouts run away, median 0.65) with
``init_D=0.5``, 0.44 +/- 0.03 with 0.125, while the hold-out ranks the two the other way
round (0.55 and 0.63); the paper also found LWPR-GAE its weakest LWPR.

Confidence limit (``confidence_limit=2``): on the P1 set of ``python -m evaluation run
--preset paper`` (seed 0) LWPR-G without it scored 1.351 +/- 0.171, its median push 0.65:
a box toppling too slowly in the prediction reaches tilted poses the training pushes
pass through in a step or two, where the local models extrapolate it down through the
table and 0.5 m away (the confidence bound there grows from 1-2 mm to metres). Keeping
the object still at a step whose bound exceeds ``k`` training spreads in any output,
``k`` = none/3/2/1.5/1, scores 1.351/0.650/0.409/0.331/0.388 on seed 0, 0.401/0.407/
0.408/0.409/0.481 on seed 2024 and 0.326/0.326/0.326/0.327/0.388 on seed 101 (same
400/50 split each; 0.3% of the training inputs of seed 0 exceed 2, 0.9% exceed 1).
``k = 2``, a round value on the flat part of that curve, not the best of any seed, is the
default. It leaves LWPR-GA (seed 0: 0.375 either way; seed 2024: 0.388 none, 0.394 with
2) and LWPR-GAE (seed 0: 0.386, 0.387) as they were on P1; in P2's transfer (L-flap, 300
base-side pushes, seed 202, to 50 other-side pushes, seed 303) it takes LWPR-G from 1.861
to 1.511 and LWPR-GA from 5.636 to 0.817.
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.contacts import (
    INFO_SETS,
    ContactConfig,
    StepInformation,
    env_points,
    step_information,
)
from forward_models.features import training_transitions
from forward_models.io import register_model_class
from forward_models.lwpr.core import LWPR
from forward_models.parameterisation import EULER
from forward_models.poses import compose
from forward_models.registry import register
from forward_models.smoothing import resolve_window
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec

__all__ = ["INIT_D_CANDIDATES", "LWPRModel", "input_dim", "lwpr_inputs", "select_init_D"]

INIT_D_CANDIDATES: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
"""Default grid of :func:`select_init_D` (normalised units: ``D = init_D * I``)."""

_MIN_SPREAD = 1e-4
"""Floor of the input and output scales: spreads below 0.1 mm or 0.1 mrad count as none."""


def input_dim(info: str, n_env_points: int) -> int:
    """The LWPR input dimension of an information set (Table 1): 18, 24 or 24 + 6N."""
    if info not in INFO_SETS:
        raise ValueError(f"unknown information set {info!r}; valid: {list(INFO_SETS)}")
    return {"G": 18, "GA": 24, "GAE": 24 + 6 * n_env_points}[info]


def lwpr_inputs(si: StepInformation, info: str) -> NDArray[np.float64]:
    """The LWPR input vectors ``(..., input_dim)`` of steps described by ``si``.

    Args:
        si: :func:`forward_models.contacts.step_information` of the steps, computed with
            (at least) information set ``info``.
        info: ``"G"``, ``"GA"`` or ``"GAE"``.

    Returns:
        Concatenated Euler vectors (metres, radians), in the order of the module table.
    """
    batch = si.global_x.shape[:-2]
    parts = [EULER.encode(si.global_x).reshape(*batch, -1)]
    if "A" in info:
        parts.append(EULER.encode(si.agent_x[..., 1, :]))  # T^{A^L_t,B^L_t}
    if "E" in info:
        parts.append(EULER.encode(si.env_x).reshape(*batch, -1))  # T^{E^Sk_t,B^Sk_t}
    return np.concatenate(parts, axis=-1)


@register_model_class
class LWPRModel(BaseForwardModel):
    """LWPR regression of the object's one-step motion (``LWPR-G``, ``-GA``, ``-GAE``).

    Args:
        info: information set, ``"G"``, ``"GA"`` or ``"GAE"``.
        init_D: distance metric of a new receptive field, ``init_D * I`` in normalised
            input units (larger is narrower); or ``"select"``: choose it from
            :data:`INIT_D_CANDIDATES` by :func:`select_init_D` with a seeded random
            ``select_fraction`` of the training pushes held out, then fit on all of them
            (costs one fit and hold-out rollouts per candidate).
        init_alpha: learning rate of the distance metric (LWPR's ``init_alpha``).
        epochs: passes over the training transitions.
        n_env_points: number N of environment contact points (``GAE`` only).
        select_fraction: share of pushes held out when ``init_D="select"``.
        confidence_limit: a step whose confidence bound (:meth:`LWPR.predict_conf`) exceeds
            this many training spreads (``norm_out``) in any output is not trusted: the
            object is kept still there, the step counted in one warning per rollout, as
            KDE does far from its kernels; ``None`` trusts every step. LWPR's local linear
            models extrapolate without bound, and a fed-back rollout that leaves the
            data (a box toppling too slowly, then sinking through the table) otherwise
            runs away; see the module docstring for the measurements behind 2.
        smoothing: Savitzky-Golay window (frames) applied to the tracked training poses,
            ``"auto"`` (smooth only data with tracking noise) or ``None`` (the default:
            a least-squares regressor averages zero-mean label noise out by itself;
            measured on P1 realistic box, LWPR-G 0.401 unsmoothed, 0.426 with "auto");
            see :mod:`forward_models.smoothing`.
        random_state: seed of the presentation order (and of the selection split); the
            default 0 makes ``fit`` reproducible, ``None`` draws fresh entropy.
        lwpr_kwargs: further :class:`~forward_models.lwpr.LWPR` arguments (``penalty``,
            ``w_gen``, ``meta``, ...); not ``n_in``, ``n_out``, ``init_D``, ``init_alpha``,
            ``norm_in`` or ``norm_out``, which this class sets.

    Fitted attributes: ``lwpr_`` (the regressor), ``init_D_`` (the value used),
    ``n_transitions_`` (training transitions per epoch), ``smoothing_window_`` (``None``:
    learned as recorded).
    """

    def __init__(
        self,
        *,
        info: str = "G",
        init_D: float | str = 0.5,
        init_alpha: float = 50.0,
        epochs: int = 5,
        n_env_points: int = 8,
        select_fraction: float = 0.2,
        confidence_limit: float | None = 2.0,
        smoothing: int | str | None = None,
        random_state: int | None = 0,
        lwpr_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.info = info
        self.init_D = init_D
        self.init_alpha = init_alpha
        self.epochs = epochs
        self.n_env_points = n_env_points
        self.select_fraction = select_fraction
        self.confidence_limit = confidence_limit
        self.smoothing = smoothing
        self.random_state = random_state
        self.lwpr_kwargs = lwpr_kwargs

    @property
    def name(self) -> str:
        return f"LWPR-{self.info}"

    @property
    def _still_reason(self) -> str:  # type: ignore[override]
        return (
            f"had a confidence bound over {self.confidence_limit} training spreads "
            "(confidence_limit)"
        )

    # ----------------------------------------------------------------- validation
    _RESERVED = ("n_in", "n_out", "init_D", "init_alpha", "norm_in", "norm_out")

    def _validate(self) -> None:
        if self.info not in INFO_SETS:
            raise ValueError(f"info must be one of {list(INFO_SETS)}, got {self.info!r}")
        if isinstance(self.init_D, str):
            if self.init_D != "select":
                raise ValueError(
                    f"init_D must be a positive number or 'select', got {self.init_D!r}"
                )
        elif isinstance(self.init_D, bool) or not (
            isinstance(self.init_D, (int, float, np.integer, np.floating)) and self.init_D > 0
        ):
            raise ValueError(f"init_D must be a positive number or 'select', got {self.init_D!r}")
        if not (isinstance(self.init_alpha, (int, float)) and self.init_alpha > 0):
            raise ValueError(f"init_alpha must be positive, got {self.init_alpha!r}")
        for name in ("epochs", "n_env_points"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not 0.0 < self.select_fraction < 1.0:
            raise ValueError(f"select_fraction must be in (0, 1), got {self.select_fraction!r}")
        limit = self.confidence_limit
        if limit is not None and (
            isinstance(limit, bool)
            or not isinstance(limit, (int, float, np.integer, np.floating))
            or not limit > 0
        ):
            raise ValueError(f"confidence_limit must be a positive number or None, got {limit!r}")
        extra = self.lwpr_kwargs or {}
        if not isinstance(extra, dict):
            raise ValueError(f"lwpr_kwargs must be a dict, got {type(extra).__name__}")
        clash = sorted(set(extra) & set(self._RESERVED))
        if clash:
            raise ValueError(
                f"lwpr_kwargs may not set {clash}: LWPRModel sets them (use its own "
                "init_D / init_alpha arguments)"
            )
        known = set(inspect.signature(LWPR.__init__).parameters) - {"self"}
        unknown = sorted(set(extra) - known)
        if unknown:
            raise ValueError(
                f"lwpr_kwargs has unknown LWPR arguments {unknown}; valid: "
                f"{sorted(known - set(self._RESERVED))}"
            )

    @property
    def _config(self) -> ContactConfig:
        # LWPR's agent input is the gap T^{A^L,B^L} alone, without the finger's local
        # motion, so a carried penetration would only be clamped away (P1 realistic box,
        # LWPR-GA: 0.388 +/- 0.026 raw, 0.675 +/- 0.133 carried)
        return ContactConfig(n_env_points=self.n_env_points, carry_penetration=False)

    # ----------------------------------------------------------------- fitting
    def _fit(self, dataset: PushDataset) -> None:
        self._validate()
        init_D = self.init_D
        if init_D == "select":
            init_D = self._select(dataset)
        self.smoothing_window_ = resolve_window(self.smoothing, dataset)
        tr = training_transitions(
            dataset, info=self.info, config=self._config, smoothing=self.smoothing_window_
        )
        X = lwpr_inputs(tr.info, self.info)
        Y = EULER.encode(tr.global_y)
        # LWPR must never see NaN (a degenerate contact frame would give one): drop such rows
        finite = np.isfinite(X).all(axis=1) & np.isfinite(Y).all(axis=1)
        if not finite.all():
            warnings.warn(
                f"{self.name}: {int((~finite).sum())} of {len(X)} training transitions have "
                "non-finite inputs and are left out",
                RuntimeWarning,
                stacklevel=3,
            )
        X, Y = X[finite], Y[finite]
        if len(X) == 0:
            raise ValueError(f"{self.name}: no finite training transition")
        model = LWPR(
            X.shape[1],
            Y.shape[1],
            init_D=float(init_D),
            init_alpha=float(self.init_alpha),
            norm_in=_scales(X),
            norm_out=_scales(Y),
            **(self.lwpr_kwargs or {}),
        )
        rng = np.random.default_rng(self.random_state)
        for _ in range(self.epochs):
            for i in rng.permutation(len(X)):
                model.update(X[i], Y[i])
        self.lwpr_ = model
        self.init_D_ = float(init_D)
        self.n_transitions_ = len(X)
        self._points_for: tuple[ObjectSpec, NDArray[np.float64]] | None = None

    def _select(self, dataset: PushDataset) -> float:
        n_hold = round(self.select_fraction * len(dataset))
        if n_hold < 1 or n_hold >= len(dataset):
            raise ValueError(
                f"init_D='select' needs pushes to hold out: {len(dataset)} pushes with "
                f"select_fraction={self.select_fraction} leave {n_hold}"
            )
        order = np.random.default_rng(self.random_state).permutation(len(dataset))
        train, hold = dataset.subset(order[n_hold:]), dataset.subset(order[:n_hold])
        params = {k: v for k, v in self.get_params().items() if k != "init_D"}
        best, _ = select_init_D(train, hold, candidates=INIT_D_CANDIDATES, **params)
        return best

    # ----------------------------------------------------------------- prediction
    def _features(
        self,
        obj: ObjectSpec,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        points = None
        if "E" in self.info:
            if self._points_for is None or self._points_for[0] is not obj:
                self._points_for = (obj, env_points(obj, self.n_env_points))
            points = self._points_for[1]
        si = step_information(
            obj,
            object_pose,
            finger_pose,
            finger_next,
            info=self.info,
            config=self._config,
            terrain=self.terrain_,
            points=points,
        )
        return lwpr_inputs(si, self.info)

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> NDArray[np.float64]:
        X = self._features(obj, object_pose, finger_pose, finger_next)
        # a degenerate contact frame could give NaN features: such a state gets no motion,
        # as does any state no receptive field covers (LWPR predicts 0 there)
        finite = np.isfinite(X).all(axis=1)
        Y = np.zeros((len(X), 6))
        if finite.any():
            if self.confidence_limit is None:
                Y[finite] = self.lwpr_.predict(X[finite])
            else:
                y, bound = self.lwpr_.predict_conf(X[finite])
                untrusted = (bound > self.confidence_limit * self.lwpr_.norm_out).any(axis=1)
                y[untrusted] = 0.0
                Y[finite] = y
                self._count_still(untrusted.sum())
        return compose(object_pose, EULER.decode(Y))

    # ----------------------------------------------------------------- storage
    def _get_state(self) -> dict[str, NDArray]:
        return {
            **self.lwpr_.to_arrays(prefix="lwpr."),
            "init_D": np.array(self.init_D_),
            "n_transitions": np.array(self.n_transitions_, dtype=np.int64),
            "smoothing_window": np.array(self.smoothing_window_ or 0, dtype=np.int64),
        }

    def _set_state(self, arrays: dict[str, NDArray]) -> None:
        self.lwpr_ = LWPR.from_arrays(arrays, prefix="lwpr.")
        self.init_D_ = float(arrays["init_D"])
        self.n_transitions_ = int(arrays["n_transitions"])
        self.smoothing_window_ = int(arrays.get("smoothing_window", 0)) or None
        self._points_for = None


def _scales(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """LWPR's ``norm_in`` / ``norm_out`` for Euler vectors ``(M, 6k)``: one per transform and kind.

    The three position numbers of a transform share one scale, the largest of their
    standard deviations over the training set, and so do its three angles; scales are
    floored at :data:`_MIN_SPREAD`. Sharing keeps a number that barely varies (the
    finger's height change, the tilt of a resting object, which the tracking noise alone
    moves) from being blown up to the weight of the numbers that carry the push, as a
    per-number standard deviation would: distances stay those of each transform's own
    geometry, in units of its spread. (On the P1 box this made the rollout error of
    LWPR-G less sensitive to ``init_D`` than per-number scaling.)
    """
    std = values.std(axis=0).reshape(-1, 2, 3)
    shared = np.broadcast_to(std.max(axis=-1, keepdims=True), std.shape).reshape(-1)
    return np.maximum(shared, _MIN_SPREAD)


def select_init_D(
    dataset: PushDataset,
    holdout: PushDataset,
    *,
    info: str = "G",
    candidates: Sequence[float] = INIT_D_CANDIDATES,
    **kwargs: Any,
) -> tuple[float, dict[float, float]]:
    """Choose ``init_D`` by the normalised error of rollouts on hold-out pushes.

    For each candidate an ``LWPRModel(info=info, init_D=candidate, **kwargs)`` is fitted
    on ``dataset`` and predicts every push of ``holdout`` from its first observed pose and
    the finger trajectory; the score is ``E_av^norm``
    (:func:`evaluation.metrics.normalised_error`) against the pushes' observed poses
    (``object_poses``: all a real experiment has, and what the paper scored against; in
    the realistic profile they carry tracking noise, so Stationary scores about 1.0 +/-
    noise rather than exactly 1).

    Args:
        dataset: training pushes (one object).
        holdout: hold-out pushes of the same object.
        info: information set.
        candidates: ``init_D`` values to try (positive numbers).
        **kwargs: other :class:`LWPRModel` hyperparameters.

    Returns:
        ``(best, scores)``: the candidate with the lowest hold-out error and
        ``{candidate: E_av^norm}``.
    """
    from evaluation.metrics import normalised_error

    if "init_D" in kwargs:
        raise ValueError("select_init_D chooses init_D: pass the values as candidates=")
    candidates = [float(c) for c in candidates]
    if not candidates or not all(c > 0 for c in candidates):
        raise ValueError(f"candidates must be positive numbers, got {candidates}")
    if len(holdout) == 0:
        raise ValueError("holdout is empty")
    pose0 = np.stack([ep.object_poses[0] for ep in holdout])
    finger = holdout.stack("finger_poses")
    true = holdout.stack("object_poses")
    obj = holdout.obj
    scores: dict[float, float] = {}
    for value in candidates:
        model = LWPRModel(info=info, init_D=value, **kwargs).fit(dataset)
        predicted = model.predict_rollout(pose0, finger, obj=obj)
        result = normalised_error(
            true, predicted, obj=obj, finger_poses=finger, terrain=holdout.contexts[0].terrain
        )
        scores[value] = float(result.norm)
    valid = {k: v for k, v in scores.items() if np.isfinite(v)}
    if not valid:
        raise ValueError(f"no candidate init_D gave a finite hold-out error: {scores}")
    return min(valid, key=valid.__getitem__), scores


def _variant(info: str):
    def factory(**kwargs: Any) -> LWPRModel:
        if kwargs.get("info", info) != info:
            raise ValueError(
                f"LWPR-{info} uses info={info!r}; got info={kwargs['info']!r} "
                f"(use LWPR-{kwargs['info']})"
            )
        return LWPRModel(**{**kwargs, "info": info})

    factory.__name__ = f"make_lwpr_{info.lower()}"
    return factory


for _info in INFO_SETS:
    register(f"LWPR-{_info}", _variant(_info))
