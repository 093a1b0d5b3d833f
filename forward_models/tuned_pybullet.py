"""The physics-engine baseline: PyBullet with surface parameters tuned by grid search.

The paper's baseline is the PhysX engine with its static friction, dynamic friction and
restitution chosen by a full grid search over Table 2 (Section 9.2). Here the engine is
PyBullet: a rollout is :func:`push_envs.simulation.simulate_rollout` in a scene of the
predictor's own (:func:`push_envs.simulation.shared_scene`, never the env's), the same
ground, finger and timing as the environments, for the object's shape and nominal mass
(an :class:`~push_envs.objects.ObjectSpec`) under the tuned surface parameters.

Design choices, one sentence each (the figures are in docs/design-notes.md, in the
section named in brackets):

- **Friction** ["Simulation: friction of a contact pair"]. Bullet has one Coulomb
  coefficient per contact pair (static = dynamic), so Table 2's static/dynamic pair
  becomes the object-table friction ``mu_t`` and the finger-object friction ``mu_f``
  (each over Table 2's friction values), with the restitution ``e``: 5 x 5 x 5 = 125
  combinations, as in the paper.
- **Grid search** ["Simulation: grid search"]. :meth:`TunedPyBullet.fit` simulates a
  seeded subset of at most ``max_tuning_pushes`` training pushes under every combination
  (over ``workers`` processes) and keeps the least E_av^norm against the observed poses
  (:func:`forward_models.metrics.normalised_error`, the reported metric); ties go to the
  first combination in grid order.
- **Approach skip** ["Simulation: approach skip and rest skip"]. Nothing is simulated
  before the finger comes within 1 cm of the object, nor while the object rests with the
  finger out of reach: those rows repeat its pose.
- **Lift and settle** ["Simulation: lift and settle"]. A start pose inside the ground is
  lifted out of it, then the object settles for 0.4 s before the finger arrives, so a
  noisy tracked start comes to rest first.
- **Determinism** ["Simulation: determinism and the floor from recorded inputs"]. No
  randomness at prediction (``random_state`` only picks the tuning subset) and every
  simulation rebuilds the world: the same data and hyperparameters give the same
  ``grid_errors_`` for any ``workers``, and a rollout is the same in any batch.

Shapes: ``predict_rollout`` takes start poses ``(B, 7)`` and finger poses ``(B, T+1, 7)``
and returns object poses ``(B, T+1, 7)`` (metres, scalar-last unit quaternions). Transfer:
``obj=another`` simulates that object with the tuned parameters on the terrain the model
was fitted on (``terrain_``).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from forward_models.base import BaseForwardModel
from forward_models.constraints import Interval, NumberGrid
from forward_models.metrics import normalised_error
from forward_models.registry import register
from forward_models.rollout import RolloutResult, StepResult
from push_envs.data import PushDataset
from push_envs.objects import FRICTION_GRID, RESTITUTION_GRID, ObjectSpec
from push_envs.processes import pool_context
from push_envs.scene import PhysicalObject, PushScene
from push_envs.simulation import (
    MAX_FRICTION,
    check_buildable,
    shared_scene,
    simulate_batch,
    simulate_rollout,
    simulate_steps,
)
from push_envs.terrain import Terrain

__all__ = ["TunedPyBullet"]


# --------------------------------------------------------------------- tuning
_GRIDS = {
    "restitution_grid": NumberGrid(
        0.0, 1.0, why="a coefficient of restitution lies between 0 and 1"
    ),
    "friction_grid": NumberGrid(
        0.0,
        MAX_FRICTION,
        low_open=True,
        why="object-table friction must be positive, since the scene gives the finger "
        "mu_f / mu_t, and Bullet clamps a pair's friction at 10",
    ),
    "finger_friction_grid": NumberGrid(
        0.0, MAX_FRICTION, why="friction is non-negative and Bullet clamps a pair's friction at 10"
    ),
}
"""The searched grids' constraints; ``None`` stands for Table 2's grid."""
_TABLE_2 = {
    "restitution_grid": RESTITUTION_GRID,
    "friction_grid": FRICTION_GRID,
    "finger_friction_grid": FRICTION_GRID,
}
_TUNED = {
    "restitution_grid": "restitution_",
    "friction_grid": "friction_",
    "finger_friction_grid": "finger_friction_",
}
"""Each grid and the fitted attribute that holds its tuned value."""


class _TuningPushes:
    """Tuning pushes grouped by length, as plain arrays (cheap to ship to workers)."""

    def __init__(self, dataset: PushDataset) -> None:
        groups: dict[int, list[int]] = {}
        for i, ep in enumerate(dataset):
            groups.setdefault(len(ep.finger_poses), []).append(i)
        self.groups = [
            (
                np.stack([dataset[i].object_poses[0] for i in idx]),
                np.stack([dataset[i].finger_poses for i in idx]),
                np.stack([dataset[i].object_poses for i in idx]),
            )
            for idx in groups.values()
        ]


def _tuning_error(
    scene: PushScene,
    obj: ObjectSpec,
    pushes: _TuningPushes,
    physical: PhysicalObject,
) -> float:
    """E_av^norm of the simulated tuning pushes against their observed poses (NaN: none)."""
    norms = []
    for pose0, finger, observed in pushes.groups:
        predicted = np.stack(
            [
                simulate_rollout(scene, obj, p, f, physical)
                for p, f in zip(pose0, finger, strict=True)
            ]
        )
        try:
            result = normalised_error(
                observed, predicted, obj=obj, finger_poses=finger, terrain=scene.terrain
            )
        except ValueError:  # no push of this group touches the object: nothing to score
            continue
        norms.append(result.per_push_norm)
    values = np.concatenate(norms) if norms else np.empty(0)
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else float("nan")


_WORKER: dict[str, Any] = {}


def _worker_init(
    obj_arrays: dict[str, np.ndarray],
    terrain_name: str,
    solver_iterations: int,
    pushes: _TuningPushes,
) -> None:
    obj = ObjectSpec.from_arrays(obj_arrays)  # exact round trip (same hulls, same physics)
    _WORKER.update(obj=obj, scene=shared_scene(terrain_name, solver_iterations), pushes=pushes)


def _worker_job(job: tuple[int, float, float, float]) -> tuple[int, float]:
    index, e, mu_t, mu_f = job
    physical = PhysicalObject(friction=mu_t, finger_friction=mu_f, restitution=e)
    return index, _tuning_error(_WORKER["scene"], _WORKER["obj"], _WORKER["pushes"], physical)


# --------------------------------------------------------------------- the predictor
@register("PyBullet")
class TunedPyBullet(BaseForwardModel):
    """PyBullet with restitution and frictions tuned by grid search (the paper's PhysX).

    See the module docstring for how a rollout is simulated, how PyBullet's single friction
    coefficient per contact pair maps the paper's static/dynamic friction, and the tuning.
    Deterministic: no randomness at prediction; ``random_state`` only picks the tuning
    subset.

    Args:
        restitution_grid: restitution values tried, each in [0, 1]; ``None``: Table 2's
            (0.125, 0.1875, 0.25, 0.375, 0.5).
        friction_grid: object-table friction values tried, each in (0, 10]; ``None``:
            Table 2's (0.25, 0.3125, 0.5, 0.75, 1.0).
        finger_friction_grid: finger-object friction values tried, each in [0, 10];
            ``None``: Table 2's.
        max_tuning_pushes: at most this many training pushes (a seeded subset) are
            simulated per combination.
        workers: tuning processes; ``None``: ``os.cpu_count()``. Inside a daemonic
            process (a pool worker, which may not fork) tuning runs in-process.
        solver_iterations: constraint-solver iterations per substep of the predictor's
            scene (the envs use 20; fewer is faster and less faithful).
        random_state: seed of the tuning subset.

    Attributes:
        restitution_, friction_, finger_friction_: the chosen values.
        grid_errors_: ``(R, F, G)`` E_av^norm of every combination (NaN: nothing scored),
            axes ``restitution_grid_ x friction_grid_ x finger_friction_grid_``.
        restitution_grid_, friction_grid_, finger_friction_grid_: the grids searched.
        tuning_indices_: indices of the training pushes used for tuning.
        tuning_seconds_: wall-clock time of the grid search.
    """

    _parameter_constraints = {  # noqa: RUF012 (read-only table)
        **_GRIDS,
        "max_tuning_pushes": Interval(int, 1),
        "workers": Interval(int, 1, allow_none=True),
        "solver_iterations": Interval(int, 1),
        "random_state": Interval(int, allow_none=True),
    }

    def __init__(
        self,
        *,
        restitution_grid: Sequence[float] | None = None,
        friction_grid: Sequence[float] | None = None,
        finger_friction_grid: Sequence[float] | None = None,
        max_tuning_pushes: int = 50,
        workers: int | None = None,
        solver_iterations: int = 20,
        random_state: int | None = 0,
    ) -> None:
        self.restitution_grid = restitution_grid
        self.friction_grid = friction_grid
        self.finger_friction_grid = finger_friction_grid
        self.max_tuning_pushes = max_tuning_pushes
        self.workers = workers
        self.solver_iterations = solver_iterations
        self.random_state = random_state

    @property
    def name(self) -> str:
        """``"PyBullet"``, as the results tables spell it."""
        return "PyBullet"

    # ----------------------------------------------------------------- fitting
    def _validated_grids(self) -> tuple[NDArray[np.float64], ...]:
        """The three grids searched, as float arrays (``None``: Table 2's)."""
        return tuple(
            constraint.values(
                _TABLE_2[name] if getattr(self, name) is None else getattr(self, name), name
            )
            for name, constraint in _GRIDS.items()
        )

    # ----------------------------------------------------------------- choices
    @property
    def selects_hyperparameters(self) -> bool:
        """Whether ``fit`` searches a grid of more than one point (``None``: Table 2's)."""
        grids = [getattr(self, name) for name in _GRIDS]
        return any(grid is None or len(grid) > 1 for grid in grids)

    @property
    def selected_params_(self) -> dict[str, Any]:
        """The three grids as one-point tuples of the tuned values (a refit searches nothing)."""
        return self.grids_fixing(self.tuned_params_)

    @staticmethod
    def grids_fixing(tuned: dict[str, Any]) -> dict[str, tuple[float]]:
        """The one-point grids that make a search find ``tuned`` (a :attr:`tuned_params_`)."""
        return {name: (float(tuned[attr[:-1]]),) for name, attr in _TUNED.items()}

    @property
    def tuned_params_(self) -> dict[str, Any]:
        """``{"restitution", "friction", "finger_friction"}``: the grid search's choice."""
        self._check_fitted()
        return {
            "restitution": self.restitution_,
            "friction": self.friction_,
            "finger_friction": self.finger_friction_,
        }

    def _fit(self, dataset: PushDataset) -> None:
        # every hyperparameter is checked (fit) before the first simulation step
        grids = self._validated_grids()
        n_max = int(self.max_tuning_pushes)
        workers = (os.cpu_count() or 1) if self.workers is None else int(self.workers)
        iterations = int(self.solver_iterations)
        terrain = Terrain(dataset.contexts[0].terrain)
        obj = dataset.obj
        check_buildable(obj, shared_scene(terrain, iterations))
        rng = np.random.default_rng(self.random_state)
        n = min(n_max, len(dataset))
        indices = np.sort(rng.choice(len(dataset), size=n, replace=False))
        tuning = dataset.subset(indices)
        if all(ep.first_contact is None for ep in tuning):
            raise ValueError(
                f"{self.name}: none of the {n} tuning pushes touches the object: nothing to tune on"
            )
        pushes = _TuningPushes(tuning)

        shape = tuple(len(g) for g in grids)
        jobs = [
            (int(flat), float(grids[0][i]), float(grids[1][j]), float(grids[2][k]))
            for flat, (i, j, k) in enumerate(np.ndindex(*shape))
        ]
        errors = np.full(len(jobs), np.nan)
        n_proc = min(workers, len(jobs))
        if mp.current_process().daemon:
            n_proc = 1
        t0 = time.perf_counter()
        if n_proc == 1:
            scene = shared_scene(terrain, iterations)
            for index, e, mu_t, mu_f in jobs:
                physical = PhysicalObject(friction=mu_t, finger_friction=mu_f, restitution=e)
                errors[index] = _tuning_error(scene, obj, pushes, physical)
        else:
            # the workers write their mesh files into this process's folder (created with
            # the scene above), so a worker ending abruptly leaves nothing of its own
            initargs = (obj.to_arrays(), terrain.name, iterations, pushes)
            pool = pool_context().Pool(n_proc, _worker_init, initargs)
            try:
                for index, error in pool.imap_unordered(_worker_job, jobs):
                    errors[index] = error
                pool.close()
            except BaseException:
                pool.terminate()
                raise
            finally:
                pool.join()
        self.tuning_seconds_ = time.perf_counter() - t0

        grid_errors = errors.reshape(shape)
        if not np.isfinite(grid_errors).any():
            raise ValueError(
                f"{self.name}: no combination has a finite normalised error: the tuning pushes "
                "never move the object by the metric's min_range (1 mm)"
            )
        # least error; ties go to the first combination in grid order
        best = np.unravel_index(
            int(np.argmin(np.where(np.isnan(grid_errors), np.inf, grid_errors))), shape
        )
        self.restitution_grid_, self.friction_grid_, self.finger_friction_grid_ = grids
        self.grid_errors_ = grid_errors
        self.restitution_ = float(grids[0][best[0]])
        self.friction_ = float(grids[1][best[1]])
        self.finger_friction_ = float(grids[2][best[2]])
        self.tuning_indices_ = indices

    @property
    def physical_(self) -> PhysicalObject:
        """The tuned surface parameters, as the scene takes them."""
        self._check_fitted()
        return self._tuned_physical()

    def _tuned_physical(self) -> PhysicalObject:
        """The tuned surface parameters (set by the grid search, before ``fit`` ends)."""
        return PhysicalObject(
            friction=self.friction_,
            finger_friction=self.finger_friction_,
            restitution=self.restitution_,
        )

    # ----------------------------------------------------------------- prediction
    def _rollout(
        self,
        pose0: NDArray[np.float64],
        finger: NDArray[np.float64],
        obj: ObjectSpec,
        n_samples: int | None,
        rng: np.random.Generator,
    ) -> RolloutResult:
        scene = shared_scene(self.terrain_, int(self.solver_iterations))
        poses = simulate_batch(scene, obj, pose0, finger, self.physical_)
        return RolloutResult(poses, np.zeros(len(pose0), dtype=np.int64))  # always predicts

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> StepResult:
        """One control step from rest (``predict_step``, for planners; :func:`simulate_steps`)."""
        scene = shared_scene(self.terrain_, int(self.solver_iterations))
        poses = simulate_steps(scene, obj, object_pose, finger_pose, finger_next, self.physical_)
        return StepResult(poses, np.zeros(len(poses), dtype=bool))

    # ----------------------------------------------------------------- storage
    def _get_state(self) -> dict[str, NDArray]:
        return {
            "restitution": np.asarray(self.restitution_),
            "friction": np.asarray(self.friction_),
            "finger_friction": np.asarray(self.finger_friction_),
            "grid_errors": self.grid_errors_,
            "restitution_grid": self.restitution_grid_,
            "friction_grid": self.friction_grid_,
            "finger_friction_grid": self.finger_friction_grid_,
            "tuning_indices": self.tuning_indices_,
            "tuning_seconds": np.asarray(self.tuning_seconds_),
        }

    def _set_state(self, arrays: dict[str, NDArray]) -> None:
        self.restitution_ = float(arrays["restitution"])
        self.friction_ = float(arrays["friction"])
        self.finger_friction_ = float(arrays["finger_friction"])
        self.grid_errors_ = np.asarray(arrays["grid_errors"], dtype=np.float64)
        self.restitution_grid_ = np.asarray(arrays["restitution_grid"], dtype=np.float64)
        self.friction_grid_ = np.asarray(arrays["friction_grid"], dtype=np.float64)
        self.finger_friction_grid_ = np.asarray(arrays["finger_friction_grid"], dtype=np.float64)
        self.tuning_indices_ = np.asarray(arrays["tuning_indices"], dtype=np.int64)
        self.tuning_seconds_ = float(arrays["tuning_seconds"])
