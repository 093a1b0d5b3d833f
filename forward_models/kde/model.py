"""KDE and KDEF forward models (Kopicki et al. §5.4, §7, §8.2, §8.3, Fig. 8).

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

import math
from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple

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
    log_product,
    map_to_object,
    support_weights,
)
from forward_models.kde.optimise import (
    batch_differential_evolution,
    numba_differential_evolution,
    scipy_differential_evolution,
)
from forward_models.parameterisation import (
    PARAMETERISATIONS,
    Parameterisation,
    get_parameterisation,
)
from forward_models.registry import make, register
from forward_models.rollout import StepResult
from forward_models.selection import Selection, select_hyperparameter, select_within
from forward_models.smoothing import check_smoothing, resolve_window
from push_envs.data import PushDataset
from push_envs.objects import ObjectSpec
from push_envs.poses import compose, mean_pose

__all__ = [
    "BANDWIDTH_CANDIDATES",
    "CONTACT_WEIGHTINGS",
    "KDE",
    "KDEF",
    "OPTIMISERS",
    "POINT_ESTIMATES",
    "select_bandwidth_scale",
]

_IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
CONTACT_WEIGHTINGS = ("complement", "product")
POINT_ESTIMATES = ("mode", "mean")
BANDWIDTH_CANDIDATES = (0.25, 0.5, 1.0)
"""Bandwidth scales ``bandwidth_scale="select"`` chooses from (the paper tried three)."""
# the compiled batch DE and the two it was measured against
OPTIMISERS = ("numba", "numpy", "scipy")
_SAMPLE_POOL = 4  # proposals per population member when sampling

Objective = Callable[[NDArray[np.int64], NDArray[np.float64]], NDArray[np.float64]]
"""``objective(rows, candidates (m, P, D)) -> (m, P)`` log densities of a step problem."""


class _Factor(NamedTuple):
    """One factor of a step's product: its kernels and, per query, input and frames."""

    kernels: KernelSet
    x: NDArray[np.float64]  # (n, Px, 7) input poses
    frames: NDArray[np.float64]  # (n, P, 7) output frames in the object frame
    on: NDArray[np.bool_]  # (n,) applicability


class _StepProblem(NamedTuple):
    """The arrays of :func:`log_product` for ``n`` queries (the first five are per query)."""

    frames: NDArray[np.float64]  # (n, F, P, 7)
    counts: NDArray[np.int64]  # (n, F)
    yhat: NDArray[np.float64]  # (n, F, r, P*D)
    logw: NDArray[np.float64]  # (n, F, r)
    tau: NDArray[np.float64]  # (n, F) support weights
    hinv: NDArray[np.float64]  # (F, P, D)
    std: NDArray[np.float64]  # (F, D) output std of slot 0 (sampling)

    def rows(self, keep: NDArray[np.bool_]) -> _StepProblem:
        """The problem of the queries ``keep``."""
        return _StepProblem(
            self.frames[keep],
            self.counts[keep],
            self.yhat[keep],
            self.logw[keep],
            self.tau[keep],
            self.hinv,
            self.std,
        )

    @property
    def kernel_args(self) -> tuple[NDArray, ...]:
        """``(frames, counts, yhat, logw, hinv, tau)``, the order of :func:`log_product`."""
        return (self.frames, self.counts, self.yhat, self.logw, self.hinv, self.tau)


class _KernelModel(BaseForwardModel):
    """Shared machinery of :class:`KDE` and :class:`KDEF`."""

    is_density: ClassVar[bool] = True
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
    @property
    def selects_hyperparameters(self) -> bool:
        """Whether ``fit`` chooses ``bandwidth_scale`` on held-out pushes."""
        return isinstance(self.bandwidth_scale, str) and self.bandwidth_scale == "select"

    @property
    def selected_params_(self) -> dict[str, Any]:
        """``{"bandwidth_scale": the chosen scale}`` if it was ``"select"``, else ``{}``."""
        self._check_fitted()
        return {"bandwidth_scale": self.bandwidth_scale_} if self.selects_hyperparameters else {}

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

    def _factors(self, si: StepInformation, n: int) -> list[_Factor]:
        raise NotImplementedError

    def _problem(self, factors: list[_Factor], n: int) -> _StepProblem:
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
        return _StepProblem(frames, counts, yhat, logw, tau, hinv, std)

    def _project(self, cand: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.param_.name == "euler":
            return cand
        q = cand[..., 3:]
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        q = np.where(q[..., 3:4] < 0, -q, q)
        return np.concatenate([cand[..., :3], q], axis=-1)

    def _objective(self, prob: _StepProblem) -> Objective:
        kind = kind_of(self.param_)

        def objective(idx: NDArray[np.int64], cand: NDArray[np.float64]) -> NDArray[np.float64]:
            return log_product(
                np.ascontiguousarray(cand),
                prob.frames[idx],
                prob.counts[idx],
                prob.yhat[idx],
                prob.logw[idx],
                prob.hinv,
                prob.tau[idx],
                kind,
            )

        return objective

    def _draw(
        self,
        prob: _StepProblem,
        size: int,
        rng: np.random.Generator,
        *,
        proposal: NDArray[np.int64] | None = None,
    ) -> NDArray[np.float64]:
        """``(n, size, D)`` candidate object motions sampled from the factors (Fig. 8).

        Each candidate comes from a factor drawn among the active ones in proportion to
        their support weights (Fig. 8 draws uniformly: all weights 1), or from the factor
        ``proposal[i]`` of query ``i`` if given.
        """
        param = self.param_
        n = prob.counts.shape[0]
        dim = param.dim
        share = np.where(prob.counts > 0, prob.tau, 0.0)
        if proposal is not None:
            share = np.zeros_like(share)
            share[np.arange(n), proposal] = 1.0
        cs = np.cumsum(share, axis=1)
        u = rng.random((n, size)) * cs[:, -1:]
        f = np.minimum(np.sum(cs[:, None, :] <= u[..., None], axis=2), share.shape[1] - 1)
        ii = np.arange(n)[:, None]
        lw = prob.logw[ii, f]  # (n, size, r)
        gumbel = -np.log(-np.log(rng.random(lw.shape)))
        j = np.argmax(np.where(np.isfinite(lw), lw + gumbel, -np.inf), axis=2)
        mean = prob.yhat[ii, f, j, :dim]
        noise = rng.standard_normal((n, size, dim)) * prob.std[f]
        frame = np.ascontiguousarray(prob.frames[ii, f, 0])
        return map_to_object(np.ascontiguousarray(mean + noise), frame, kind_of(param))

    def _importance_pool(
        self, prob: _StepProblem, objective: Objective, rng: np.random.Generator
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Draws ``(m, P, D)`` from the first active factor and their log weights ``(m, P)``.

        The proposal is the first active factor (the global one wherever it is on); its
        kernels share one bandwidth, so its normaliser cancels in the weights
        ``p(y) / p_1(y)``; draws the product rules out get weight 0 (``-inf``).
        """
        param = self.param_
        m = prob.counts.shape[0]
        first = np.argmax(prob.counts > 0, axis=1)
        pool = self._draw(prob, _SAMPLE_POOL * self.population, rng, proposal=first)
        logp = objective(np.arange(m), pool)
        logq = np.empty_like(logp)
        for f in np.unique(first):
            rows = first == f
            logq[rows] = log_product(
                np.ascontiguousarray(pool[rows]),
                np.ascontiguousarray(prob.frames[rows, f : f + 1, :1]),
                np.ascontiguousarray(prob.counts[rows, f : f + 1]),
                np.ascontiguousarray(prob.yhat[rows, f : f + 1, :, : param.dim]),
                np.ascontiguousarray(prob.logw[rows, f : f + 1]),
                np.ascontiguousarray(prob.hinv[f : f + 1, :1]),
                np.ones((int(rows.sum()), 1)),
                kind_of(param),
            )
        logr = logp - logq
        return pool, np.where(np.isfinite(logr), logr, -np.inf)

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
        objective = self._objective(prob)
        m = int(usable.sum())
        if sample or self.point_estimate == "mean":
            pool, logr = self._importance_pool(prob, objective, rng)
            if sample:  # resample one draw
                gumbel = -np.log(-np.log(rng.random(logr.shape)))
                motion = param.decode(pool[np.arange(m), np.argmax(logr + gumbel, axis=1)])
            else:
                motion = self._mean_motion(pool, logr)
        else:
            pop = self._draw(prob, self.population, rng)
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
                    objective, pop, rng, project=self._project, **options
                )
            motion = param.decode(pop[np.arange(m), np.argmax(fit, axis=1)])
        out[usable] = compose(object_pose[usable], motion)
        return StepResult(out, still)

    def _mean_motion(
        self, pool: NDArray[np.float64], logr: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The product's mean motion ``(m, 7)`` from draws ``(m, P, D)`` and log weights.

        A row whose every draw the product rules out (all ``-inf``) falls back on the
        plain mean of its proposal draws.
        """
        top = logr.max(axis=1, keepdims=True)
        finite = np.isfinite(top)
        # a row of all -inf has no finite top to subtract (-inf - -inf is NaN): its
        # weights are the plain mean's
        weights = np.where(finite, np.exp(logr - np.where(finite, top, 0.0)), 1.0)
        return mean_pose(self.param_.decode(pool), weights)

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
        out = self._objective(prob)(np.arange(n), cand)
        return np.where((prob.counts > 0).any(axis=1, keepdims=True), out, -np.inf)


def env_output_mask(param: Parameterisation) -> NDArray[np.float64]:
    """``(1, dim)`` components of ``y_E`` the environment expert's density uses.

    A flat ground contact constrains the height and tilt of its point, not where it
    slides: the expert scores ``z`` and the tilt components (Euler roll and pitch; the
    quaternion's ``qx``, ``qy``) and ignores ``x``, ``y`` and the heading (yaw; ``qz``,
    ``qw``). Learned from pooled data those components are only the training prior of
    corner motions, which a product of N experts would count N times (docs/design-notes.md,
    "KDEF environment expert: output mask"). The vMF kernel has one rotation
    concentration, so for ``v`` the whole rotation stays in.
    """
    mask = np.zeros((1, param.dim))
    mask[0, 2] = 1.0
    if param.name == "euler":
        mask[0, 3:5] = 1.0
    elif param.name == "quat":
        mask[0, 3:5] = 1.0
    else:
        mask[0, 3] = 1.0  # inverse_variances puts the vMF concentration at index 3
    return mask


def _variant_names(algorithm: str) -> dict[str, dict[str, str]]:
    """Table 3 x e/q/v: ``{"KDEF-GAq": {"info": "GA", "rotation": "quat"}, ...}``."""
    return {
        f"{algorithm}-{info}{rot.letter}": {"info": info, "rotation": rot.name}
        for info in INFO_SETS
        for rot in PARAMETERISATIONS.values()
    }


def _identity_frames(n: int) -> NDArray[np.float64]:
    return np.broadcast_to(_IDENTITY, (n, 1, 7))


@register(_variant_names("KDEF"))
class KDEF(_KernelModel):
    """The factorised kernel density predictor (KDEF, eqs. 7-9), see the module docstring.

    Args:
        info: ``"G"``, ``"GA"`` or ``"GAE"`` (which experts exist).
        rotation: ``"euler"``, ``"quat"`` or ``"vmf"`` (the paper's e/q/v).
        bandwidth_scale: ``θ``, multiplies Silverman's bandwidths (standard deviations);
            or ``"select"``: the best of :data:`BANDWIDTH_CANDIDATES` on a seeded random
            ``select_fraction`` of the training pushes held out (the paper's selection
            over three values), then fitted on all of them; ``bandwidth_scale_`` is the
            value used (the default).
        select_fraction: share of the training pushes held out when
            ``bandwidth_scale="select"``.
        n_kernels: ``r``, kernels per factor and query.
        population: ``β``, differential evolution population per query.
        generations: most generations of differential evolution (it stops earlier when
            the population's log-density spread is below 0.05).
        crossover: ``α``, crossover probability.
        n_env_points: ``N`` environment points on the object (GAE).
        agent_distance: the agent expert applies closer than this (metres).
        env_distance: an environment expert applies closer than this to the ground (m).
        global_frame: frame of the global input x_G: ``"heading"`` (the object's heading
            frame, invariant to where it stands and which way it faces), ``"world"``
            (eq. 3 literally) or ``"auto"`` (heading on flat ground, world on uneven);
            see :mod:`forward_models.contacts`.
        separate_finger: after each predicted rollout step, move the object out of the
            finger tip sphere along the contact normal where they overlap
            (:func:`forward_models.consistency.separate_finger`, beyond the paper); also
            at a step kept still for want of kernels, where the finger then pushes the
            object out of its way.
        smoothing: Savitzky-Golay window (frames) applied to the tracked training poses,
            ``"auto"`` (smooth only data with tracking noise) or ``None``; see
            :mod:`forward_models.smoothing`. The fitted ``smoothing_window_`` says which.
        contact_weighting: ``"complement"``: the contact experts' support weights are
            multiplied by ``1 - tau_G``, so they decide where the global expert has no
            data and stay out where it has; ``"product"``: every expert with its own
            support weight (the paper's product, tempered).
        support_radius: a factor's weight in the product falls from 1 to 0 as its nearest
            kernel goes from ``support_radius / 2`` to ``support_radius`` bandwidths (RMS
            per input dimension, bandwidths of ``bandwidth_scale = 1``) from the query
            (:func:`~forward_models.kde.density.support_weights`); ``None``: always 1,
            as in the paper.
        point_estimate: ``"mode"`` (the paper: DE's arg-max of the product) or
            ``"mean"`` (the product's mean from importance-weighted draws; where each
            is better: docs/design-notes.md, "KDEF point estimate: mode or mean").
        random_state: default seed of ``predict_rollout`` when it is given none.
    """

    _algorithm = "KDEF"

    @property
    def accepts_several_objects(self) -> bool:  # type: ignore[override]
        """Models with contact experts pool several objects."""
        return self.info in ("GA", "GAE")

    def _build(self, tr: Transitions) -> None:
        param, theta = self.param_, self.bandwidth_scale_
        self.global_ = KernelSet.fit(param, tr.info.global_x, tr.global_y[:, None], theta)
        self.agent_ = None
        self.env_ = None
        if "A" in self.info and tr.info.agent_on.any():
            on = tr.info.agent_on
            self.agent_ = KernelSet.fit(param, tr.info.agent_x[on], tr.agent_y[on][:, None], theta)
        if "E" in self.info and tr.info.env_on.any():
            on = tr.info.env_on
            self.env_ = KernelSet.fit(
                param, tr.info.env_x[on][:, None], tr.env_y[on][:, None], theta
            )
            self.env_.y_mask = env_output_mask(param)

    def _kernel_sets(self) -> dict[str, KernelSet]:
        sets = {"global": self.global_}
        if self.agent_ is not None:
            sets["agent"] = self.agent_
        if self.env_ is not None:
            sets["env"] = self.env_
        return sets

    def _restore(self, sets: dict[str, KernelSet]) -> None:
        self.global_ = sets["global"]
        self.agent_ = sets.get("agent")
        self.env_ = sets.get("env")
        if self.env_ is not None:
            self.env_.y_mask = env_output_mask(self.param_)

    def _factors(self, si: StepInformation, n: int) -> list[_Factor]:
        factors = [_Factor(self.global_, si.global_x, _identity_frames(n), np.ones(n, bool))]
        if self.agent_ is not None:
            factors.append(_Factor(self.agent_, si.agent_x, si.agent_frame[:, None], si.agent_on))
        if self.env_ is not None:
            n_pts = si.env_frames.shape[0]
            for k in range(n_pts):
                frames = np.broadcast_to(si.env_frames[k], (n, 1, 7))
                factors.append(_Factor(self.env_, si.env_x[:, k : k + 1], frames, si.env_on[:, k]))
        return factors


@register(_variant_names("KDE"))
class KDE(_KernelModel):
    """The unfactorised kernel density predictor (KDE, eqs. 13-15): one joint density.

    Same arguments as :class:`KDEF`; with ``info="GA"``/``"GAE"`` the contact inputs and
    outputs are concatenated to the global ones (a single context: no pooling), and every
    part of a kernel is always used (there are no experts to switch off).
    """

    _algorithm = "KDE"

    def _build(self, tr: Transitions) -> None:
        si = tr.info
        x = np.concatenate([si.global_x, si.agent_x, si.env_x], axis=1)
        y = np.concatenate([tr.global_y[:, None], tr.agent_y[:, None], tr.env_y], axis=1)
        if "A" not in self.info:
            y = y[:, :1]
        self.joint_ = KernelSet.fit(self.param_, x, y, self.bandwidth_scale_)

    def _kernel_sets(self) -> dict[str, KernelSet]:
        return {"joint": self.joint_}

    def _restore(self, sets: dict[str, KernelSet]) -> None:
        self.joint_ = sets["joint"]

    def _factors(self, si: StepInformation, n: int) -> list[_Factor]:
        x = np.concatenate([si.global_x, si.agent_x, si.env_x], axis=1)
        frames = [_identity_frames(n)]
        if "A" in self.info:
            frames.append(si.agent_frame[:, None])
        if "E" in self.info:
            frames.append(np.broadcast_to(si.env_frames, (n, *si.env_frames.shape)))
        return [_Factor(self.joint_, x, np.concatenate(frames, axis=1), np.ones(n, bool))]


# ---------------------------------------------------------------------- model selection
def select_bandwidth_scale(
    dataset: PushDataset,
    holdout: PushDataset,
    candidates: tuple[float, ...] = (0.25, 0.5, 1.0),
    *,
    model: str | BaseForwardModel = "KDEF-GAq",
    random_state: int = 0,
) -> Selection:
    """The paper's model selection (§9.2): bandwidth scales tried on hold-out pushes.

    :func:`forward_models.selection.select_hyperparameter` over ``bandwidth_scale``: each
    candidate ``θ`` is fitted on ``dataset`` and scored by the normalised error of its
    rollouts of the ``holdout`` pushes against their observed poses.

    Args:
        dataset: training pushes.
        holdout: hold-out pushes (never the test pushes).
        candidates: bandwidth scales to try (ties go to the first).
        model: a registered KDE/KDEF name or a predictor whose other hyperparameters
            are kept.
        random_state: seed of the hold-out rollouts.
    """
    proto = make(model) if isinstance(model, str) else model
    values = [float(theta) for theta in candidates]
    return select_hyperparameter(
        proto, "bandwidth_scale", values, dataset, holdout, random_state=random_state
    )
