"""The machinery of the KDE and KDEF forward models (Kopicki et al. §5.4, §7, §8.2, §8.3).

The registered predictors are in :mod:`forward_models.kde.predictors`.

``KDE`` estimates one joint density over the concatenated factors (eqs. 13-15): a kernel
per training transition on ``x = <x_G, x_A, x_E1..N>`` and ``y = <y_G, y_A, y_E1..N>``.
``KDEF`` is the factorised product of experts (eqs. 7-9): a global factor over every
transition, an agent factor over the transitions where the agent expert applies, and one
environment expert pooled over all ``N`` points of every training object (only
point-transitions where the point is near the ground); at prediction it is copied onto
the ``N`` points that :func:`forward_models.contacts.env_points` picks on the object.

Poses are ``(..., 7)`` arrays ``[x, y, z, qx, qy, qz, qw]`` (metres, scalar-last unit
quaternions); kernels hold them encoded by the ``rotation`` parameterisation
(:mod:`forward_models.parameterisation`).

One step (Fig. 8), batched over the ``n`` queries of a rollout step: per factor, the
query's ``r`` most weighted kernels (KD-tree, :mod:`forward_models.kde.density`) and its
support weight ``tau_f``; ``population`` candidate motions drawn from the factors' output
Gaussians (a factor in proportion to its support weight; Fig. 8 draws uniformly) and mapped
to the object motion ``y_G = F y_f F^{-1}``; differential evolution then maximises the
tempered log of eq. 9, ``sum_f tau_f log p_f(F^{-1} y_G F)``, over all queries at once, and
the arg-max candidate is the step's motion. Where no factor has a usable kernel the object
is predicted not to move (counted per rollout, ``predict_rollout(..., return_info=True)``).

Design choices where the paper is silent, one sentence each (the figures and the
alternatives tried are in docs/design-notes.md, in the section named in brackets):

- bandwidths: Silverman's rule on the robust spread ``min(σ, IQR/1.349)`` per component,
  so the tilts of toppling pushes do not inflate every orientation bandwidth; ``θ``
  (``bandwidth_scale``) scales standard deviations ["KDE bandwidths: robust Silverman"];
- the environment expert scores only what a ground contact constrains, the height and tilt
  of its point (:func:`env_output_mask`) ["KDEF environment expert: output mask"];
- support tempering (``support_radius``): each factor's log density is multiplied by
  ``tau_f`` in ``[0, 1]``, which falls to 0 as the query leaves the factor's data
  (distances in the bandwidths of ``theta = 1``) ["KDEF support tempering"];
- contact experts as a complement (``contact_weighting="complement"``): their weights are
  ``tau_A (1 - tau_G)``, ``tau_E (1 - tau_G)``, so they speak where the global expert has
  no data and step back where it has ["KDEF contact experts as a complement"];
- ``smoothing="auto"`` smooths the tracked training poses when their resting frames show
  noise (:mod:`forward_models.smoothing`) ["Smoothing tracked training poses"];
- far queries: a kernel farther than 6 bandwidths per input dimension on average has
  weight zero, and a factor left without kernels is dropped;
- the optimiser is one compiled batch DE per step for all queries, SciPy's ``best1bin``
  (:func:`~forward_models.kde.optimise.numba_differential_evolution`) ["KDEF optimiser:
  compiled batch DE"];
- sampling (``n_samples``) is importance resampling: ``4 * population`` draws from the
  first active factor, weighted by ``p(y) / p_1(y)``, one kept, with no optimisation;
- ``point_estimate="mean"`` (beyond the paper) takes the product's mean from those
  weighted draws instead of DE's mode; it helps on P1 but not on P2, so the default stays
  the paper's mode ["KDEF point estimate: mode or mean"].
"""

from __future__ import annotations

import functools
import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models.base import BaseForwardModel
from forward_models.constraints import Interval, Options, Satisfies, Selectable
from forward_models.contacts import (
    GLOBAL_FRAMES,
    INFO_SETS,
    ContactConfig,
    StepInformation,
    shared_env_points,
    step_information,
)
from forward_models.features import Transitions, training_transitions
from forward_models.kde.density import (
    KernelSet,
    inverse_variances,
    kind_of,
    support_weights,
)
from forward_models.kde.optimise import (
    batch_differential_evolution,
    numba_differential_evolution,
    scipy_differential_evolution,
)
from forward_models.kde.step import (
    Factor,
    StepProblem,
    draw,
    importance_pool,
    mean_motion,
    project,
    step_objective,
)
from forward_models.parameterisation import (
    Parameterisation,
    get_parameterisation,
)
from forward_models.rollout import StepResult
from forward_models.selection import select_within
from forward_models.smoothing import check_smoothing, resolve_window
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec
from push_envs.poses import compose

__all__ = ["BANDWIDTH_CANDIDATES", "CONTACT_WEIGHTINGS", "OPTIMISERS", "POINT_ESTIMATES"]

CONTACT_WEIGHTINGS = ("complement", "product")
POINT_ESTIMATES = ("mode", "mean")
BANDWIDTH_CANDIDATES = (0.25, 0.5, 1.0)
"""Bandwidth scales ``bandwidth_scale="select"`` chooses from (the paper tried three)."""
# the compiled batch DE and the two it was measured against
OPTIMISERS = ("numba", "numpy", "scipy")


class _KernelModel(BaseForwardModel):
    """Shared machinery of :class:`KDE` and :class:`KDEF`."""

    is_density: ClassVar[bool] = True
    _chosen_when_select = ("bandwidth_scale",)
    _algorithm: ClassVar[str] = ""
    _still_reason = "had no training kernel near the query in any factor"
    _positive = Interval(float, 0.0, closed="neither")
    _parameter_constraints = {  # noqa: RUF012 (read-only table)
        "info": Options(INFO_SETS),
        "rotation": Satisfies(lambda value, name: get_parameterisation(value)),
        "bandwidth_scale": Selectable(),
        "select_fraction": Interval(float, 0.0, 1.0, closed="neither"),
        "n_kernels": Interval(int, 1),
        "population": Interval(int, 4),
        "generations": Interval(int, 0),
        "support_radius": Interval(float, 0.0, closed="neither", allow_none=True),
        "contact_weighting": Options(CONTACT_WEIGHTINGS),
        "point_estimate": Options(POINT_ESTIMATES),
        "crossover": Interval(float, 0.0, 1.0),
        "kernel_weight_floor": Interval(float, 0.0, 1.0),
        "de_tol": Interval(float, 0.0),
        "optimiser": Options(OPTIMISERS),
        "separate_finger": Options((True, False)),
        "random_state": Interval(int, allow_none=True),
        "n_env_points": Interval(int, 1),
        "agent_distance": _positive,
        "env_distance": _positive,
        "global_frame": Options(GLOBAL_FRAMES),
        "smoothing": Satisfies(check_smoothing),
    }

    def __init__(
        self,
        *,
        info: str = "GA",
        rotation: str = "quat",
        bandwidth_scale: float | str = "select",
        n_kernels: int = 24,
        population: int = 12,
        generations: int = 15,
        crossover: float = 0.9,
        n_env_points: int = 8,
        agent_distance: float = 0.02,
        env_distance: float = 0.01,
        support_radius: float | None = 2.0,
        contact_weighting: str = "complement",
        point_estimate: str = "mode",
        smoothing: int | str | None = "auto",
        global_frame: str = "auto",
        separate_finger: bool = True,
        select_fraction: float = 0.2,
        kernel_weight_floor: float = 1e-8,
        de_tol: float = 0.05,
        optimiser: str = "numba",
        random_state: int | None = 0,
    ) -> None:
        self.info = info
        self.rotation = rotation
        self.bandwidth_scale = bandwidth_scale
        self.n_kernels = n_kernels
        self.population = population
        self.generations = generations
        self.crossover = crossover
        self.n_env_points = n_env_points
        self.agent_distance = agent_distance
        self.env_distance = env_distance
        self.support_radius = support_radius
        self.contact_weighting = contact_weighting
        self.point_estimate = point_estimate
        self.smoothing = smoothing
        self.global_frame = global_frame
        self.separate_finger = separate_finger
        self.select_fraction = select_fraction
        self.kernel_weight_floor = kernel_weight_floor
        self.de_tol = de_tol
        self.optimiser = optimiser
        self.random_state = random_state

    # ------------------------------------------------------------------ parameters
    @property
    def name(self) -> str:
        try:
            letter = get_parameterisation(self.rotation).letter
        except ValueError:
            letter = "?"
        return f"{self._algorithm}-{self.info}{letter}"

    def _config(self) -> ContactConfig:
        return ContactConfig(
            n_env_points=self.n_env_points,
            agent_distance=self.agent_distance,
            env_distance=self.env_distance,
            global_frame=self.global_frame,
        )

    @property
    def param_(self) -> Parameterisation:
        return get_parameterisation(self.rotation)

    # ------------------------------------------------------------------ fitting
    def _fit(self, dataset: PushDataset) -> None:
        self.bandwidth_scale_ = (
            float(
                select_within(
                    self,
                    "bandwidth_scale",
                    BANDWIDTH_CANDIDATES,
                    dataset,
                    fraction=self.select_fraction,
                    random_state=self.random_state,
                )
            )
            if self.bandwidth_scale == "select"
            else float(self.bandwidth_scale)
        )
        self.smoothing_window_ = resolve_window(self.smoothing, dataset)
        tr = training_transitions(
            dataset, info=self.info, config=self._config(), smoothing=self.smoothing_window_
        )
        self._build(tr)

    def _build(self, tr: Transitions) -> None:
        raise NotImplementedError

    def _kernel_sets(self) -> dict[str, KernelSet]:
        raise NotImplementedError

    def _get_state(self) -> dict[str, NDArray]:
        out: dict[str, NDArray] = {
            "smoothing_window": np.array(self.smoothing_window_ or 0),
            "bandwidth_scale": np.array(self.bandwidth_scale_),
        }
        for key, ks in self._kernel_sets().items():
            out.update(ks.arrays(f"{key}_"))
        return out

    def _set_state(self, arrays: dict[str, NDArray]) -> None:
        arrays = dict(arrays)
        self.smoothing_window_ = int(arrays.pop("smoothing_window", 0)) or None
        self.bandwidth_scale_ = float(arrays.pop("bandwidth_scale"))
        keys = {k.split("_")[0] for k in arrays}
        self._restore({k: KernelSet.from_arrays(self.param_, arrays, f"{k}_") for k in keys})

    def _restore(self, sets: dict[str, KernelSet]) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ prediction
    def _points(self, obj: ObjectSpec) -> NDArray[np.float64] | None:
        if "E" not in self.info:
            return None
        return shared_env_points(obj, self.n_env_points)

    def _factors(self, si: StepInformation, n: int) -> list[Factor]:
        raise NotImplementedError

    def _problem(self, factors: list[Factor], n: int) -> StepProblem:
        param = self.param_
        dim = param.dim
        floor = self.kernel_weight_floor
        kw = {"log_weight_floor": math.log(floor) if floor > 0 else -math.inf}
        groups: dict[int, list[int]] = {}  # factors sharing kernels: one tree query
        for f, fac in enumerate(factors):
            groups.setdefault(id(fac.kernels), []).append(f)
        tops: list[Any] = [None] * len(factors)
        for members in groups.values():
            xq = np.concatenate([factors[f].x for f in members]).reshape(len(members) * n, -1)
            encoded = param.encode(xq.reshape(len(xq), -1, 7)).reshape(len(xq), -1)
            top = factors[members[0]].kernels.top(encoded, self.n_kernels, **kw)
            for g, f in enumerate(members):
                rows = slice(g * n, (g + 1) * n)
                tops[f] = (
                    top.index[rows],
                    top.log_weight[rows],
                    top.count[rows],
                    support_weights(
                        top.best_distance[rows] * self.bandwidth_scale_**2,
                        encoded.shape[1],
                        self.support_radius,
                    ),
                )
        r = max(t[0].shape[1] for t in tops)
        npose = factors[0].frames.shape[1]
        nf = len(factors)
        frames = np.empty((n, nf, npose, 7))
        counts = np.zeros((n, nf), dtype=np.int64)
        yhat = np.zeros((n, nf, r, npose * dim))
        logw = np.full((n, nf, r), -np.inf)
        tau = np.zeros((n, nf))
        hinv = np.zeros((nf, npose, dim))
        std = np.zeros((nf, dim))
        for f, (fac, top) in enumerate(zip(factors, tops, strict=True)):
            index, log_weight, count, support = top
            rr = index.shape[1]
            frames[:, f] = fac.frames
            counts[:, f] = np.where(fac.on & (support > 0), count, 0)
            tau[:, f] = support
            yhat[:, f, :rr] = fac.kernels.y[np.maximum(index, 0)]
            logw[:, f, :rr] = log_weight
            hinv[f] = inverse_variances(param, fac.kernels.hy) * fac.kernels.y_mask
            h0 = fac.kernels.hy[0]
            if param.name == "vmf":
                std[f] = np.concatenate([np.sqrt(h0[:3]), np.full(4, 1.0 / np.sqrt(h0[3]))])
            else:
                std[f] = np.sqrt(h0)
        if self.contact_weighting == "complement" and nf > 1:
            # contact experts speak where the global expert cannot (see the module docstring)
            tau[:, 1:] *= 1.0 - tau[:, :1]
            counts = np.where(tau > 0, counts, 0)
        return StepProblem(frames, counts, yhat, logw, tau, hinv, std)

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> StepResult:
        n = len(object_pose)
        param = self.param_
        si = step_information(
            obj,
            object_pose,
            finger_pose,
            finger_next,
            info=self.info,
            config=self._config(),
            terrain=self.terrain_,
            points=self._points(obj),
        )
        prob = self._problem(self._factors(si, n), n)
        usable = np.asarray((prob.counts > 0).any(axis=1))
        out = object_pose.copy()
        still = ~usable
        if not usable.any():
            return StepResult(out, still)
        if not usable.all():
            prob = prob.rows(usable)
        objective = step_objective(param, prob)
        m = int(usable.sum())
        if sample or self.point_estimate == "mean":
            pool, logr = importance_pool(param, self.population, prob, objective, rng)
            if sample:  # resample one draw
                gumbel = -np.log(-np.log(rng.random(logr.shape)))
                motion = param.decode(pool[np.arange(m), np.argmax(logr + gumbel, axis=1)])
            else:
                motion = mean_motion(param, pool, logr)
        else:
            pop = draw(param, prob, self.population, rng)
            options: dict[str, Any] = {
                "generations": self.generations,
                "crossover": self.crossover,
                "atol": self.de_tol,
            }
            if self.optimiser == "numba":
                fit = objective(np.arange(m), pop)
                pop, fit, _ = numba_differential_evolution(
                    pop, fit, prob.kernel_args, kind_of(param), rng, **options
                )
            else:
                de = {"numpy": batch_differential_evolution, "scipy": scipy_differential_evolution}
                pop, fit, _ = de[self.optimiser](
                    objective, pop, rng, project=functools.partial(project, param), **options
                )
            motion = param.decode(pop[np.arange(m), np.argmax(fit, axis=1)])
        out[usable] = compose(object_pose[usable], motion)
        return StepResult(out, still)

    # ------------------------------------------------------------------ densities
    def log_density(
        self,
        object_pose: ArrayLike,
        finger_pose: ArrayLike,
        finger_next: ArrayLike,
        motion: ArrayLike,
        *,
        obj: ObjectSpec | str | None = None,
    ) -> NDArray[np.float64]:
        """Log of the (unnormalised) product density of object motions, eq. 9 / eq. 15.

        Args:
            object_pose: ``(n, 7)`` object poses ``B_t`` (frame O).
            finger_pose: ``(n, 7)`` finger poses ``A_t``.
            finger_next: ``(n, 7)`` next finger poses ``A_t+1``.
            motion: ``(n, S, 7)`` candidate motions ``T^{B_t,B_t+1}`` per state.
            obj: the object (default: the fitted one).

        Returns:
            ``(n, S)`` log densities over the applicable factors' top-``r`` kernels;
            ``-inf`` where no factor has a usable kernel.
        """
        self._check_fitted()
        obj = self._resolve_object(obj)
        b = np.atleast_2d(np.asarray(object_pose, dtype=np.float64))
        a = np.atleast_2d(np.asarray(finger_pose, dtype=np.float64))
        a1 = np.atleast_2d(np.asarray(finger_next, dtype=np.float64))
        n = len(b)
        si = step_information(
            obj,
            b,
            a,
            a1,
            info=self.info,
            config=self._config(),
            terrain=self.terrain_,
            points=self._points(obj),
        )
        prob = self._problem(self._factors(si, n), n)
        cand = self.param_.encode(np.asarray(motion, dtype=np.float64).reshape(n, -1, 7))
        out = step_objective(self.param_, prob)(np.arange(n), cand)
        return np.where((prob.counts > 0).any(axis=1, keepdims=True), out, -np.inf)
