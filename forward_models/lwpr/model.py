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
by their spread over the training set (LWPR's ``norm_in`` / ``norm_out``, one scale per
transform and kind, :func:`forward_models.features.transform_scales`), so one isotropic ``init_D`` means the same in metres
and radians, in every variant.

Model selection: :func:`select_init_D` scores a few ``init_D`` on hold-out pushes (the
paper's grid search on a hold-out set of the test set's size, Section 9.2);
``LWPRModel(init_D="select")`` runs it inside ``fit`` on a split of the training pushes.

Defaults, one line each (the figures are in docs/design-notes.md, in the section named in
brackets):

- ``init_D=0.5`` and ``epochs=5`` were chosen that way on hold-out pushes of the P1 box
  (realistic profile); fewer epochs leave whether a fed-back rollout topples the box to
  the presentation order ["LWPR init_D and epochs"];
- :data:`INIT_D_CANDIDATES`, the grid ``init_D="select"`` searches, is three values around
  that default, as KDE's three bandwidth scales: on hold-out pushes a wider grid's
  differences were noise, and its larger values cost up to 1.7 times the fit
  ["LWPR init_D grid"];
- ``confidence_limit=2``: a step whose confidence bound exceeds two training spreads keeps
  the object still, since there the local linear models extrapolate a rollout that has
  left the data through the table ["LWPR confidence limit"].
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.constraints import Interval, Options, Satisfies, Selectable, positive_numbers
from forward_models.contacts import (
    GLOBAL_FRAMES,
    INFO_SETS,
    ContactConfig,
    StepInformation,
    step_information,
)
from forward_models.features import training_transitions, transform_scales
from forward_models.lwpr.core import LWPR
from forward_models.parameterisation import EULER
from forward_models.registry import register
from forward_models.rollout import StepResult
from forward_models.selection import Selection, select_hyperparameter, select_within
from forward_models.smoothing import check_smoothing, resolve_window
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec
from push_envs.poses import compose

__all__ = ["INIT_D_CANDIDATES", "LWPRModel", "input_dim", "lwpr_inputs", "select_init_D"]

INIT_D_CANDIDATES: tuple[float, ...] = (0.25, 0.5, 1.0)
"""Default grid of :func:`select_init_D` (normalised units: ``D = init_D * I``)."""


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


@register(
    {f"LWPR-{info}": {"info": info} for info in INFO_SETS},
    # Table 4 spells the variants with their (only) parameterisation: LWPR-Ge, ...
    aliases={f"LWPR-{info}e": f"LWPR-{info}" for info in INFO_SETS},
)
class LWPRModel(BaseForwardModel):
    """LWPR regression of the object's one-step motion (``LWPR-G``, ``-GA``, ``-GAE``).

    Args:
        info: information set, ``"G"``, ``"GA"`` or ``"GAE"``.
        init_D: distance metric of a new receptive field, ``init_D * I`` in normalised
            input units (larger is narrower); or ``"select"``: choose it from
            ``init_D_candidates`` by :func:`select_init_D` with a seeded random
            ``select_fraction`` of the training pushes held out, then fit on all of them
            (costs one fit and hold-out rollouts per candidate).
        init_D_candidates: the values ``init_D="select"`` chooses from (positive, tried
            in order, ties to the first); ``None``: :data:`INIT_D_CANDIDATES`.
        init_alpha: learning rate of the distance metric (LWPR's ``init_alpha``).
        epochs: passes over the training transitions.
        n_env_points: number N of environment contact points (``GAE`` only).
        select_fraction: share of pushes held out when ``init_D="select"``.
        confidence_limit: a step whose confidence bound (:meth:`LWPR.predict_conf`) exceeds
            this many training spreads (``norm_out``) in any output is not trusted: the
            object is kept still there, the step counted (a KeptStillWarning), as
            KDE does far from its kernels; ``None`` trusts every step. LWPR's local linear
            models extrapolate without bound, and a fed-back rollout that leaves the
            data (a box toppling too slowly, then sinking through the table) otherwise
            runs away (why 2: docs/design-notes.md, "LWPR confidence limit").
        global_frame: frame of the global input x_G: ``"heading"`` (the object's heading
            frame, invariant to where it stands and which way it faces), ``"world"``
            (eq. 3 literally) or ``"auto"`` (heading on flat ground, world on uneven);
            see :mod:`forward_models.contacts`.
        separate_finger: after each predicted rollout step, move the object out of the
            finger tip sphere along the contact normal where they overlap
            (:func:`forward_models.consistency.separate_finger`, beyond the paper).
        smoothing: Savitzky-Golay window (frames) applied to the tracked training poses,
            ``"auto"`` (smooth only data with tracking noise) or ``None`` (the default:
            a least-squares regressor averages zero-mean label noise out by itself,
            docs/design-notes.md, "LWPR without smoothing"); see
            :mod:`forward_models.smoothing`.
        random_state: seed of the presentation order (and of the selection split); the
            default 0 makes ``fit`` reproducible, ``None`` draws fresh entropy.
        lwpr_kwargs: further :class:`~forward_models.lwpr.LWPR` arguments (``penalty``,
            ``w_gen``, ``meta``, ...); not ``n_in``, ``n_out``, ``init_D``, ``init_alpha``,
            ``norm_in`` or ``norm_out``, which this class sets.

    Attributes:
        lwpr_: the fitted :class:`~forward_models.lwpr.LWPR` regressor.
        init_D_: the ``init_D`` used (the selected value with ``init_D="select"``).
        n_transitions_: training transitions per epoch.
        smoothing_window_: the smoothing window used (frames); ``None``: learned as
            recorded.
    """

    def __init__(
        self,
        *,
        info: str = "G",
        init_D: float | str = 0.5,
        init_D_candidates: Sequence[float] | None = None,
        init_alpha: float = 50.0,
        epochs: int = 5,
        n_env_points: int = 8,
        select_fraction: float = 0.2,
        confidence_limit: float | None = 2.0,
        smoothing: int | str | None = None,
        global_frame: str = "world",
        separate_finger: bool = False,
        random_state: int | None = 0,
        lwpr_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.info = info
        self.init_D = init_D
        self.init_D_candidates = init_D_candidates
        self.init_alpha = init_alpha
        self.epochs = epochs
        self.n_env_points = n_env_points
        self.select_fraction = select_fraction
        self.confidence_limit = confidence_limit
        self.smoothing = smoothing
        self.global_frame = global_frame
        self.separate_finger = separate_finger
        self.random_state = random_state
        self.lwpr_kwargs = lwpr_kwargs

    @property
    def name(self) -> str:
        """The paper's name of this variant, ``"LWPR-<info>"`` (e.g. ``"LWPR-G"``)."""
        return f"LWPR-{self.info}"

    @property
    def _still_reason(self) -> str:  # type: ignore[override]
        if self.confidence_limit is None:
            return "had non-finite inputs (a degenerate contact frame)"
        return (
            f"had non-finite inputs or a confidence bound over {self.confidence_limit} "
            "training spreads (confidence_limit)"
        )

    # ----------------------------------------------------------------- validation
    _RESERVED = ("n_in", "n_out", "init_D", "init_alpha", "norm_in", "norm_out")

    _chosen_when_select = ("init_D",)
    _parameter_constraints = {  # noqa: RUF012 (read-only table)
        "info": Options(INFO_SETS),
        "init_D": Selectable(),
        "init_D_candidates": Satisfies(positive_numbers),
        "init_alpha": Interval(float, 0.0, closed="neither"),
        "epochs": Interval(int, 1),
        "n_env_points": Interval(int, 1),
        "select_fraction": Interval(float, 0.0, 1.0, closed="neither"),
        "confidence_limit": Interval(float, 0.0, closed="neither", allow_none=True),
        "smoothing": Satisfies(check_smoothing),
        "global_frame": Options(GLOBAL_FRAMES),
        "separate_finger": Options((True, False)),
        "random_state": Interval(int, allow_none=True),
        "lwpr_kwargs": Satisfies(lambda value, name: _check_lwpr_kwargs(value)),
    }

    @property
    def _config(self) -> ContactConfig:
        # LWPR's agent input is the gap T^{A^L,B^L} alone, without the finger's local
        # motion, so a carried penetration would only be clamped away (docs/design-notes.md,
        # "LWPR agent input: penetration not carried")
        return ContactConfig(
            n_env_points=self.n_env_points,
            carry_penetration=False,
            global_frame=self.global_frame,
        )

    # ----------------------------------------------------------------- fitting
    def _fit(self, dataset: PushDataset) -> None:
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
            norm_in=transform_scales(X),
            norm_out=transform_scales(Y),
            **(self.lwpr_kwargs or {}),
        )
        rng = np.random.default_rng(self.random_state)
        for _ in range(self.epochs):
            order = rng.permutation(len(X))
            model.update_many(X[order], Y[order])
        self.lwpr_ = model
        self.init_D_ = float(init_D)
        self.n_transitions_ = len(X)

    def _select(self, dataset: PushDataset) -> float:
        return float(
            select_within(
                self,
                "init_D",
                _candidates(self.init_D_candidates),
                dataset,
                fraction=self.select_fraction,
                random_state=self.random_state,
            )
        )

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
        return lwpr_inputs(si, self.info)

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> StepResult:
        X = self._features(obj, object_pose, finger_pose, finger_next)
        # a degenerate contact frame could give NaN features: such a state gets no motion,
        # as does any state no receptive field covers (LWPR predicts 0 there)
        finite = np.isfinite(X).all(axis=1)
        Y = np.zeros((len(X), 6))
        still = np.logical_not(finite)
        if finite.any():
            if self.confidence_limit is None:
                Y[finite] = self.lwpr_.predict(X[finite])
            else:
                y, bound = self.lwpr_.predict_conf(X[finite])
                untrusted = (bound > self.confidence_limit * self.lwpr_.norm_out).any(axis=1)
                y[untrusted] = 0.0
                Y[finite] = y
                still[np.flatnonzero(finite)[untrusted]] = True
        return StepResult(compose(object_pose, EULER.decode(Y)), still)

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


def _candidates(
    values: Sequence[float] | None, name: str = "init_D_candidates"
) -> tuple[float, ...]:
    """The ``init_D`` grid: ``values`` as floats (``None``: :data:`INIT_D_CANDIDATES`).

    Raises:
        ValueError: ``values`` is empty, not a sequence, or holds a non-positive or
            non-finite number.
    """
    grid = positive_numbers(values, name)
    return INIT_D_CANDIDATES if grid is None else grid


def _check_lwpr_kwargs(extra: Any) -> None:
    """Refuse ``lwpr_kwargs`` that are not a dict of further :class:`LWPR` arguments."""
    if not extra:  # None or empty
        return
    if not isinstance(extra, dict):
        raise ValueError(f"lwpr_kwargs must be a dict, got {type(extra).__name__}")
    reserved = LWPRModel._RESERVED
    clash = sorted(set(extra) & set(reserved))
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
            f"{sorted(known - set(reserved))}"
        )


def select_init_D(
    dataset: PushDataset,
    holdout: PushDataset,
    *,
    info: str = "G",
    candidates: Sequence[float] = INIT_D_CANDIDATES,
    **kwargs: Any,
) -> Selection:
    """Choose ``init_D`` by the normalised error of rollouts on hold-out pushes.

    :func:`forward_models.selection.select_hyperparameter` over ``init_D``: each candidate
    ``LWPRModel(info=info, init_D=candidate, **kwargs)`` is fitted on ``dataset`` and
    scored by the normalised error of its rollouts of the ``holdout`` pushes against
    their observed poses (all a real experiment has).

    Args:
        dataset: training pushes (one object).
        holdout: hold-out pushes of the same object.
        info: information set.
        candidates: ``init_D`` values to try (positive numbers; ties go to the first).
        **kwargs: other :class:`LWPRModel` hyperparameters.

    Returns:
        The :class:`~forward_models.selection.Selection` (``best``, ``scores``, and the
        model fitted with ``best``).
    """
    if "init_D" in kwargs:
        raise ValueError("select_init_D chooses init_D: pass the values as candidates=")
    values = list(_candidates(candidates, "candidates"))
    proto = LWPRModel(info=info, **kwargs)
    return select_hyperparameter(proto, "init_D", values, dataset, holdout)
