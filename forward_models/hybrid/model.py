"""The tuned engine corrected by data: ``Hybrid-G`` and ``Hybrid-GA`` (beyond the paper).

A physics-residual model in the manner of Ajay et al. (2018, 2019) and Kloss et al.
(2022): the tuned PyBullet engine (the same grid search as ``PyBullet``,
:class:`~forward_models.TunedPyBullet`) steps the object one control step at a time from
the current predicted state, carrying its velocities, and a learned residual corrects
every step:

    B_t+1 = E_t+1 · exp(r(x_t)),   E_t+1 = the engine's step from B_t,

``r`` the object's residual motion ``T^{E_t+1,B_t+1}`` in the engine's predicted frame
(6 Euler numbers), regressed on the step's information (G, or G and the agent contact
A, in the object's heading frame, :mod:`forward_models.contacts`) together with the
engine's own motion ``T^{B_t,E_t+1}``. It is learned from the engine's steps from the
observed states of the training pushes (:func:`~forward_models.hybrid.lockstep.teacher_forced_steps`)
by kernel regression with a zero-residual prior (:class:`~forward_models.hybrid.residual.KernelResidual`):
where the data have no kernel the correction fades and the engine carries the step.

Shapes: as every predictor, start poses ``(B, 7)``, fingers ``(B, T+1, 7)`` -> poses
``(B, T+1, 7)``; ``n_samples=k`` draws each step's residual from the kernel mixture,
``(B, k, T+1, 7)``. A rollout runs ``n_scenes`` pushes side by side, one PyBullet scene
each (:func:`push_envs.simulation.shared_scenes`), so the residual is one batched call per
control step.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from forward_models.constraints import Interval, Options, Satisfies, Selectable, positive_numbers
from forward_models.contacts import ContactConfig, step_information
from forward_models.features import transform_scales
from forward_models.hybrid.lockstep import (
    Correction,
    EngineSteps,
    corrected_rollouts,
    teacher_forced_steps,
)
from forward_models.hybrid.residual import KernelResidual, select_kernel_residual
from forward_models.parameterisation import EULER
from forward_models.registry import register
from forward_models.rollout import RolloutResult, StepResult
from forward_models.smoothing import check_smoothing, resolve_window, smooth_dataset
from forward_models.tuned_pybullet import TunedPyBullet
from push_envs.data import PushDataset
from push_envs.motions import body_motion
from push_envs.objects import ObjectSpec
from push_envs.poses import compose
from push_envs.simulation import shared_scene, shared_scenes, simulate_steps

__all__ = ["BANDWIDTH_CANDIDATES", "PRIOR_CANDIDATES", "HybridPyBullet", "residual_inputs"]

BANDWIDTH_CANDIDATES = (1.0, 2.0, 4.0)
"""Kernel widths (input spreads) ``bandwidth="select"`` chooses from."""
PRIOR_CANDIDATES = (0.01, 0.1)
"""Zero-residual weights ``prior="select"`` chooses from."""
HYBRID_INFO_SETS = ("G", "GA")
_CHUNK = 4096
"""Engine steps whose inputs are computed at once when fitting (memory)."""


def residual_inputs(
    obj: ObjectSpec,
    steps: EngineSteps,
    info: str,
    terrain: Any,
) -> NDArray[np.float64]:
    """The residual's inputs ``(m, d)`` for ``m`` engine steps.

    Euler vectors (6 numbers each) of, G: ``T^{A_t,A_t+1}``, ``T^{A_t,B_t}``,
    ``T^{H_t,B_t}`` (heading frame); GA adds the agent contact's ``T^{A^L_t,A^L_t+1}`` and
    ``T^{A^L_t,B^L_t}``; last, the engine's motion ``T^{B_t,E_t+1}``.
    """
    config = ContactConfig(global_frame="heading")
    si = step_information(
        obj,
        steps.before,
        steps.finger,
        steps.finger_next,
        info=info,
        config=config,
        terrain=terrain,
    )
    m = len(steps.before)
    parts = [EULER.encode(si.global_x).reshape(m, -1)]
    if "A" in info:
        parts.append(EULER.encode(si.agent_x).reshape(m, -1))
    parts.append(EULER.encode(body_motion(steps.before, steps.engine)))
    return np.concatenate(parts, axis=1)


@register({f"Hybrid-{info}": {"info": info} for info in HYBRID_INFO_SETS})
class HybridPyBullet(TunedPyBullet):
    """The tuned engine stepped with a learned correction of every step (see the module).

    Args:
        info: information set of the residual's inputs, ``"G"`` or ``"GA"``.
        bandwidth: kernel width in input spreads, or ``"select"``: chosen with ``prior``
            from ``bandwidth_candidates`` by the residual error of a seeded random
            ``select_fraction`` of the training pushes held out.
        prior: weight of the zero residual (positive), or ``"select"``.
        bandwidth_candidates, prior_candidates: the grids of ``"select"``; ``None``:
            :data:`BANDWIDTH_CANDIDATES`, :data:`PRIOR_CANDIDATES`.
        k: neighbours of a residual query.
        support_quantile: the share of held-out training steps whose distance to the
            nearest fitted step the support admits; beyond the support a step gets no
            correction (the engine's step), so pushes unlike the training ones (another
            side, another object) fall back on the engine.
        select_fraction: share of pushes held out when selecting and for the support.
        smoothing: Savitzky-Golay window of the observed poses the residual is learned
            from, ``"auto"`` (smooth data with tracking noise only) or ``None``.
        n_scenes: pushes simulated side by side (one PyBullet scene each, about 30 MB).
        restitution_grid, friction_grid, finger_friction_grid, max_tuning_pushes,
            workers, solver_iterations, random_state: the engine's grid search, as
            :class:`~forward_models.TunedPyBullet` (``random_state`` also seeds the
            selection split).

    Attributes:
        residual_: the fitted :class:`~forward_models.hybrid.residual.KernelResidual`.
        bandwidth_, prior_: the settings used (the chosen ones with ``"select"``).
        support_: the support (input spreads; ``inf`` when nothing could be held out).
        residual_scores_: ``(len(bandwidths), len(priors))`` held-out residual error
            relative to no correction (empty without selection).
        n_residual_steps_: engine steps the residual is learned from.
        smoothing_window_: the smoothing window used (``None``: as recorded).
        and the engine's: ``restitution_``, ``friction_``, ``finger_friction_``, ...
    """

    is_density: ClassVar[bool] = True
    _chosen_when_select = ("bandwidth", "prior")
    _parameter_constraints = {  # noqa: RUF012 (read-only table)
        **TunedPyBullet._parameter_constraints,
        "info": Options(HYBRID_INFO_SETS),
        "bandwidth": Selectable(),
        "prior": Selectable(),
        "bandwidth_candidates": Satisfies(positive_numbers),
        "prior_candidates": Satisfies(positive_numbers),
        "k": Interval(int, 1),
        "support_quantile": Interval(float, 0.0, 1.0, closed="right"),
        "select_fraction": Interval(float, 0.0, 1.0, closed="neither"),
        "smoothing": Satisfies(check_smoothing),
        "n_scenes": Interval(int, 1),
    }

    def __init__(
        self,
        *,
        info: str = "GA",
        bandwidth: float | str = "select",
        prior: float | str = "select",
        bandwidth_candidates: Sequence[float] | None = None,
        prior_candidates: Sequence[float] | None = None,
        k: int = 32,
        support_quantile: float = 0.99,
        select_fraction: float = 0.2,
        smoothing: int | str | None = "auto",
        n_scenes: int = 16,
        restitution_grid: Sequence[float] | None = None,
        friction_grid: Sequence[float] | None = None,
        finger_friction_grid: Sequence[float] | None = None,
        max_tuning_pushes: int = 50,
        workers: int | None = None,
        solver_iterations: int = 20,
        random_state: int | None = 0,
    ) -> None:
        super().__init__(
            restitution_grid=restitution_grid,
            friction_grid=friction_grid,
            finger_friction_grid=finger_friction_grid,
            max_tuning_pushes=max_tuning_pushes,
            workers=workers,
            solver_iterations=solver_iterations,
            random_state=random_state,
        )
        self.info = info
        self.bandwidth = bandwidth
        self.prior = prior
        self.bandwidth_candidates = bandwidth_candidates
        self.prior_candidates = prior_candidates
        self.k = k
        self.support_quantile = support_quantile
        self.select_fraction = select_fraction
        self.smoothing = smoothing
        self.n_scenes = n_scenes

    @property
    def name(self) -> str:
        """``"Hybrid-<info>"`` (e.g. ``"Hybrid-GA"``)."""
        return f"Hybrid-{self.info}"

    # ----------------------------------------------------------------- choices
    @property
    def selects_hyperparameters(self) -> bool:
        """Whether ``fit`` searches the engine's grid or selects the residual's settings."""
        return super().selects_hyperparameters or bool(self._selecting())

    @property
    def selected_params_(self) -> dict[str, Any]:
        """The engine's tuned values (one-point grids) and the residual's chosen settings."""
        return {
            **super().selected_params_,
            **{p: getattr(self, p + "_") for p in self._selecting()},
        }

    # ----------------------------------------------------------------- fitting
    def _fit(self, dataset: PushDataset) -> None:
        super()._fit(dataset)  # the engine's grid search
        self.smoothing_window_ = resolve_window(self.smoothing, dataset)
        observed = (
            dataset
            if self.smoothing_window_ is None
            else smooth_dataset(dataset, self.smoothing_window_)
        )
        inputs, residuals, push = self._residual_rows(observed)
        if len(inputs) == 0:
            raise ValueError(f"{self.name}: no engine step of the training pushes to learn from")
        # held-out pushes choose the settings and measure how far in-distribution
        # queries lie from the fitted ones (the support); one push alone: no split
        n_hold = round(self.select_fraction * len(dataset))
        if self._selecting() and not 1 <= n_hold < len(dataset):
            raise ValueError(
                f"{self.name}: selection needs pushes to hold out: {len(dataset)} pushes "
                f"with select_fraction={self.select_fraction} leave {n_hold}"
            )
        order = np.random.default_rng(self.random_state).permutation(len(dataset))
        held_out = np.isin(push, order[:n_hold])
        bandwidth, prior, support = self.bandwidth, self.prior, np.inf
        self.residual_scores_ = np.empty((0, 0))
        if held_out.any() and not held_out.all():
            chosen = select_kernel_residual(
                inputs,
                residuals,
                held_out,
                bandwidths=self._grid("bandwidth", bandwidth),
                priors=self._grid("prior", prior),
                k=self.k,
                scale=transform_scales(inputs[~held_out]),
                support_quantile=self.support_quantile,
            )
            bandwidth, prior, scores, support = chosen
            if self._selecting():
                self.residual_scores_ = scores
        self.residual_ = KernelResidual(
            inputs,
            residuals,
            bandwidth=float(bandwidth),
            prior=float(prior),
            k=self.k,
            support=support,
            scale=transform_scales(inputs),
        )
        self.bandwidth_, self.prior_ = float(bandwidth), float(prior)
        self.support_ = float(support)
        self.n_residual_steps_ = len(inputs)

    def _grid(self, name: str, value: float | str) -> list[float]:
        """The values ``name`` is chosen from: its candidates if ``"select"``, else ``value``."""
        if value != "select":
            return [float(value)]
        given = getattr(self, f"{name}_candidates")
        default = BANDWIDTH_CANDIDATES if name == "bandwidth" else PRIOR_CANDIDATES
        return [float(v) for v in (default if given is None else given)]

    def _residual_rows(
        self, observed: PushDataset
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
        """Inputs, residual targets and push index of every engine step of the pushes."""
        obj = observed.obj
        scenes = shared_scenes(
            observed.contexts[0].terrain, int(self.solver_iterations), self.n_scenes
        )
        by_length: dict[int, list[int]] = {}
        for i, ep in enumerate(observed):
            by_length.setdefault(len(ep.finger_poses), []).append(i)
        xs, ys, pushes = [], [], []
        for index in by_length.values():
            poses = np.stack([observed[i].object_poses for i in index])
            finger = np.stack([observed[i].finger_poses for i in index])
            steps = teacher_forced_steps(scenes, obj, poses, finger, self._tuned_physical())
            if len(steps.push) == 0:
                continue
            terrain = observed.contexts[0].terrain
            # in chunks: the contact geometry of 10^5 steps at once takes gigabytes
            x = np.concatenate(
                [
                    residual_inputs(obj, steps.rows(slice(lo, lo + _CHUNK)), self.info, terrain)
                    for lo in range(0, len(steps.push), _CHUNK)
                ]
            )
            y = EULER.encode(body_motion(steps.engine, poses[steps.push, steps.step]))
            xs.append(x)
            ys.append(y)
            pushes.append(np.asarray(index)[steps.push])
        if not xs:
            return np.empty((0, 0)), np.empty((0, 6)), np.empty(0, np.int64)
        x, y, push = np.concatenate(xs), np.concatenate(ys), np.concatenate(pushes)
        finite = np.isfinite(x).all(axis=1) & np.isfinite(y).all(axis=1)
        if not finite.all():
            warnings.warn(
                f"{self.name}: {int((~finite).sum())} of {len(x)} engine steps have non-finite "
                "inputs (a degenerate contact frame) and are left out",
                RuntimeWarning,
                stacklevel=4,
            )
        return x[finite], y[finite], push[finite]

    # ----------------------------------------------------------------- prediction
    def _corrector(self, obj: ObjectSpec, rng: np.random.Generator | None) -> Correction:
        """``correct(steps)``: the engine's poses times the residual (drawn if ``rng``)."""

        def correct(steps: EngineSteps) -> NDArray[np.float64]:
            x = residual_inputs(obj, steps, self.info, self.terrain_)
            finite = np.isfinite(x).all(axis=1)  # a degenerate contact frame: engine alone
            r = np.zeros((len(x), 6))
            if finite.any():
                rows = x[finite]
                r[finite] = (
                    self.residual_.predict(rows)
                    if rng is None
                    else self.residual_.sample(rows, rng)
                )
            out = compose(steps.engine, EULER.decode(r))
            none = ~r.any(axis=1)  # no correction: the engine's pose, bit for bit
            out[none] = steps.engine[none]
            return out

        return correct

    def _rollout(
        self,
        pose0: NDArray[np.float64],
        finger: NDArray[np.float64],
        obj: ObjectSpec,
        n_samples: int | None,
        rng: np.random.Generator,
    ) -> RolloutResult:
        k = n_samples or 1
        scenes = shared_scenes(self.terrain_, int(self.solver_iterations), int(self.n_scenes))
        poses = corrected_rollouts(
            scenes,
            obj,
            np.repeat(pose0, k, axis=0),
            np.repeat(finger, k, axis=0),
            self.physical_,
            self._corrector(obj, None if n_samples is None else rng),
        )
        if n_samples is not None:
            poses = poses.reshape(len(pose0), k, *poses.shape[1:])
        return RolloutResult(poses, np.zeros(len(pose0) * k, dtype=np.int64))

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> StepResult:
        """One control step from rest, corrected (``predict_step``, for planners)."""
        scene = shared_scene(self.terrain_, int(self.solver_iterations))
        engine = simulate_steps(scene, obj, object_pose, finger_pose, finger_next, self.physical_)
        n = len(engine)
        steps = EngineSteps(
            np.arange(n), np.ones(n, np.int64), object_pose, finger_pose, finger_next, engine
        )
        poses = self._corrector(obj, rng if sample else None)(steps)
        return StepResult(poses, np.zeros(n, dtype=bool))

    # ----------------------------------------------------------------- storage
    def _get_state(self) -> dict[str, NDArray]:
        return {
            **super()._get_state(),
            **self.residual_.to_arrays("residual."),
            "bandwidth": np.asarray(self.bandwidth_),
            "prior": np.asarray(self.prior_),
            "support": np.asarray(self.support_),
            "residual_scores": self.residual_scores_,
            "n_residual_steps": np.asarray(self.n_residual_steps_, dtype=np.int64),
            "smoothing_window": np.asarray(self.smoothing_window_ or 0, dtype=np.int64),
        }

    def _set_state(self, arrays: dict[str, NDArray]) -> None:
        super()._set_state(arrays)
        self.residual_ = KernelResidual.from_arrays(arrays, "residual.")
        self.bandwidth_ = float(arrays["bandwidth"])
        self.prior_ = float(arrays["prior"])
        self.support_ = float(arrays["support"])
        self.residual_scores_ = np.asarray(arrays["residual_scores"], dtype=np.float64)
        self.n_residual_steps_ = int(arrays["n_residual_steps"])
        self.smoothing_window_ = int(arrays["smoothing_window"]) or None
