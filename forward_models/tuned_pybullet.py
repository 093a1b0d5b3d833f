"""The physics-engine baseline: PyBullet with surface parameters tuned by grid search.

The paper's baseline is the PhysX engine with its static friction, dynamic friction and
restitution chosen by a full grid search over Table 2 (Section 9.2). Here the engine is
PyBullet, run in a :class:`push_envs.scene.PushScene` of the predictor's own (never the
env's, never PyBullet's global state): the same ground, the same sphere-tipped finger on
its velocity-driven gantry, the same 15 Hz control steps of 16 substeps at 240 Hz as the
environments. The predictor knows the object's shape and nominal mass (uniform density,
isotropic friction: the :class:`~push_envs.objects.ObjectSpec`), as PhysX knew the mesh.

**How a rollout uses its inputs.** Until the finger comes within ``APPROACH_CLEARANCE``
(1 cm) of the object at its initial pose nothing can touch the object, which is taken to
rest there: those rows are the initial pose (the paper's protocol makes no prediction
before first contact either), and the simulation starts at the last step ``s`` before
that (:func:`approach_step`; ~20 of 150 steps for the box pushes, 12% of the cost). The
object is created at the given initial pose, lifted straight up out of the ground if it
penetrates it by more than ``LIFT_TOLERANCE`` (1 um; lowest hull vertex against the
terrain height there), then left to settle for the env's ``SETTLE_STEPS`` (0.4 s) with the
finger held at row ``s``, as the env settles an object before a push. Then the finger is
driven, one control step at a time, to each next position of the given finger trajectory;
rows ``s+1..T`` are the simulated poses. Later, whenever the object rests and the finger
is out of reach again (it slid past, pulled back, or holds still at the end), the steps
until it comes within reach are not simulated either (``skip_rest``; measured on 20 box
pushes: 137 -> 117 control steps per push, the poses within 0.2 mm of the full run, and
on 60 ideal box pushes the same error against the truth, 0.0129). Ending the settling as
soon as the object rests would save 7 more steps but changed the outcome of toppling
pushes (0.0151 against the truth): it is not done.

Why lift and settle: a tracked start pose (``reality="realistic"``) carries ~2 mm and ~1
degree of noise, so it may lie a few millimetres inside the table or tilted off its face.
Bullet itself copes (measured: box and polyflap placed 3-10 mm inside the flat table or
the uneven terrain leave it at under 6 cm/s and rest within 3 steps, nothing explodes),
but the depenetration is a solver artefact that depends on the depth; lifting makes the
start independent of it, and the settling lets a tilted or floating start come to rest
before the finger arrives. In the ideal profile the given pose is already the settled
one: lifting does nothing and the settling moves it by ~0.05 mm.

**Reproducing the recorded truth (ideal profile).** Started as the env starts (nominal
rest pose, settling, the *planned* finger positions as motor targets) the simulation is
bitwise the recorded true trajectory (tested). From a recorded push's inputs it is not
bitwise, and cannot be: the env drives the finger to the planned targets, which the
recorded finger positions trail by ~10-15 um, and re-creating the object at its settled
pose drops the micro-velocities and solver warm starts of the env's settled state. Each
of these alone is enough: the pushes are chaotic. With the true parameters, over 30 ideal
box pushes, the per-push E_av^norm against the truth has median 0.007 and mean 0.023;
sliding and rotating pushes stay within 0.002-0.03 (0.2-7 mm at the end of a 10-20 cm
push), while the pushes that topple the box (pushed above ~100 mm on its 120 mm face) reach
0.2, because where and how it lands bifurcates on micrometres. Lag-compensated finger
targets or skipping the re-settling do not change this (measured); it is the floor of any
predictor without the env's exact internal state on these pushes.

**Friction in PyBullet versus the paper's PhysX.** PhysX materials carry a static and a
dynamic friction coefficient. Bullet has one Coulomb coefficient per body, combined per
contact pair as the product of the two bodies' values, used for sticking and sliding alike
(``mu_static = mu_dynamic``). So the two friction rows of Table 2 cannot be the paper's
static/dynamic pair here; they are spent on the two contact pairs whose friction differs
instead: object-table friction ``mu_t`` and finger-object friction ``mu_f``, each with the
Table 2 values {0.25, 0.3125, 0.5, 0.75, 1.0}. The scene realises them as the object's
coefficient ``mu_t`` against the ground's 1 and the finger's ``mu_f / mu_t`` (see
:mod:`push_envs.scene`). Restitution ``e`` is the object's (the ground and finger carry 1,
so every contact of the object has ``e``); Bullet applies it only to impacts faster than
its restitution velocity threshold, i.e. when the object topples or drops. Rolling and
spinning friction are zero, as in the envs. 5 x 5 x 5 = 125 combinations, as in the paper.

**Tuning.** ``fit`` simulates a seeded subset of at most ``max_tuning_pushes`` training
pushes under every combination (in parallel over ``workers`` processes, one scene each) and
keeps the combination with the least normalised error E_av^norm
(:func:`evaluation.metrics.normalised_error`) against the *observed* object poses, as the
paper tuned PhysX against tracked real poses; ties go to the first combination in grid
order. The grid search is exact and deterministic: the same data and hyperparameters give
the same ``grid_errors_`` for any ``workers``. Restitution only acts in impacts faster
than 0.2 m/s, i.e. topples: on pushes that only slide the errors tie exactly along the
restitution axis, and with topples among the tuning pushes it is identifiable only within
their chaos (on 50 ideal box pushes the full grid recovered both frictions exactly and
chose restitution 0.125 for the true 0.1875, E_av^norm 0.0198 against 0.0208; held-out
E_av^norm 0.010 +/- 0.001 on 20 pushes, median 0.008).

Transfer: ``obj=another`` simulates that object's shape and mass with the tuned surface
parameters, on the terrain the model was fitted on (``terrain_``).

Speed (``bench_pybullet``; a 2-core machine shared with other jobs): a 150-step box
rollout costs 85-110 ms of CPU, 95% of it inside ``stepSimulation`` (16 substeps with 20
solver iterations, the finger's motors solved with the contacts), so the 40 ms target is
not met by the faithful simulator. Measured on 30 ideal box pushes: the approach skip
(adopted) saves 12%; 10 or 5 solver iterations save 8% or 18% (E_av^norm against the
truth 0.019 or 0.043, against 0.024 at 20); Bullet's solver residual threshold at 1e-4
saves 27% but multiplies the median error by 6; several rollouts in one scene (objects 2 m
apart, one ``stepSimulation``) save 15% per rollout but make a rollout depend on the rest
of its batch; halving the physics rate would halve the cost but is not the envs' timing.
``solver_iterations`` is a hyperparameter for whoever prefers speed. The full grid over 50
pushes costs 550-600 s of worker CPU: ~280-300 s on 2 idle cores (measured wall: 449 s at
load 1.3-3.9, 1090 s at load 5.5).

File layout note: the per-process scene cache and the tuning workers live here rather than
in ``push_envs`` because they belong to this predictor (``push_envs`` knows nothing of
models); the metric is imported lazily from ``evaluation`` (a layer above this one) because
the brief asks the tuning to minimise exactly that metric.
"""

from __future__ import annotations

import atexit
import multiprocessing as mp
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import pybullet
from numpy.typing import ArrayLike, NDArray

from forward_models.base import BaseForwardModel
from forward_models.io import register_model_class
from forward_models.poses import inverse, normalise_quaternions, transform_points
from forward_models.registry import register
from push_envs.data import PushDataset
from push_envs.geometry import closest_points
from push_envs.objects import FRICTION_GRID, RESTITUTION_GRID, ObjectSpec
from push_envs.scene import SETTLE_STEPS, FingerGeometry, PhysicalObject, PushScene
from push_envs.terrain import Terrain

__all__ = [
    "APPROACH_CLEARANCE",
    "LIFT_TOLERANCE",
    "MAX_FRICTION",
    "TunedPyBullet",
    "approach_step",
    "bench_pybullet",
    "check_buildable",
    "rollout_push",
    "simulate_push",
    "start_pose",
]

LIFT_TOLERANCE = 1e-6  # metres of ground penetration left to the solver
APPROACH_CLEARANCE = 0.01  # metres: simulation starts before the finger comes this close
MAX_FRICTION = 10.0  # Bullet clamps a pair's combined friction to this


# --------------------------------------------------------------------- the simulation
def start_pose(obj: ObjectSpec, pose: ArrayLike, terrain: Terrain) -> NDArray[np.float64]:
    """``pose`` ``(7,)`` lifted straight up out of the ground if it penetrates it.

    The penetration is ``max_v (h(x_v, y_v) - z_v)`` over the object's hull vertices at
    ``pose`` (exact on the flat table; vertex-sampled on the smooth uneven terrain). Below
    ``LIFT_TOLERANCE`` the pose is returned unchanged (bitwise).
    """
    out = np.array(pose, dtype=np.float64)
    vertices = transform_points(out, obj.vertices)
    depth = float(np.max(terrain.height(vertices[:, :2]) - vertices[:, 2]))
    if depth > LIFT_TOLERANCE:
        out[2] += depth
    return out


def approach_step(
    obj: ObjectSpec,
    object_pose: ArrayLike,
    finger_positions: ArrayLike,
    *,
    tip_radius: float = FingerGeometry.tip_radius,
    clearance: float = APPROACH_CLEARANCE,
) -> int:
    """The last step ``s`` before the finger tip first comes within ``clearance`` of the object.

    Until then the finger cannot touch the object resting at ``object_pose`` (``(7,)``),
    so a rollout may start simulating at ``s``. Returns ``T`` if the finger never comes
    that close, ``0`` if it starts that close.
    """
    finger = np.asarray(finger_positions, dtype=np.float64)[:, :3]
    local = transform_points(inverse(np.asarray(object_pose, dtype=np.float64)), finger)
    _, distance, _ = closest_points(obj.parts, local)
    near = distance - tip_radius <= clearance
    if not near.any():
        return len(finger) - 1
    return max(int(np.argmax(near)) - 1, 0)


def simulate_push(
    scene: PushScene,
    obj: ObjectSpec,
    object_pose: ArrayLike,
    finger_positions: ArrayLike,
    physical: PhysicalObject | None = None,
    *,
    settle_steps: int = SETTLE_STEPS,
    lift: bool = True,
    start: int = 0,
    skip_rest: bool = False,
) -> NDArray[np.float64]:
    """Simulate one push in ``scene``: object poses ``(T+1, 7)``.

    Args:
        scene: the scene to simulate in (its terrain is the ground).
        obj: the object.
        object_pose: ``(7,)`` where the object is created (lifted out of the ground first
            if ``lift``).
        finger_positions: ``(T+1, 3)`` finger tip centres (or poses ``(T+1, 7)``); row 0
            is the start, row ``t`` the motor target of control step ``t``.
        physical: surface parameters (and true mass distribution) of the object.
        settle_steps: control steps the object rests, finger held still, before it moves.
        lift: lift the object out of the ground before creating it.
        start: create the scene with the finger at row ``start`` and simulate the steps
            after it only (rows ``0..start`` are the settled pose); see
            :func:`approach_step`.
        skip_rest: while the object rests (speeds under :data:`REST_SPEED`) and the
            finger is more than ``APPROACH_CLEARANCE`` from it, nothing can move it:
            skip those steps (the rest pose is repeated) and put the finger, at rest, where
            it is one step before it comes close again (:func:`approach_step` from there).

    Returns:
        The simulated poses: rows ``0..start`` the pose after settling, row ``t`` the pose
        after step ``t``.
    """
    finger = np.asarray(finger_positions, dtype=np.float64)[:, :3]
    if not 0 <= start < len(finger):
        raise ValueError(f"start={start} is not a step of a {len(finger)}-pose finger trajectory")
    pose = start_pose(obj, object_pose, scene.terrain) if lift else np.asarray(object_pose)
    scene.load(obj, pose, finger[start], physical)
    for _ in range(settle_steps):
        scene.step(finger[start])
    out = np.empty((len(finger), 7))
    out[: start + 1] = scene.object_pose()
    t = start + 1
    while t < len(finger):
        scene.step(finger[t])
        out[t] = scene.object_pose()
        t += 1
        if skip_rest and t < len(finger) and _resting(scene):
            ahead = approach_step(
                obj, out[t - 1], finger[t - 1 :], tip_radius=scene.finger_geometry.tip_radius
            )
            if ahead > 0:  # the finger is away: jump to one step before it is close again
                resume = t - 1 + ahead
                out[t : resume + 1] = out[t - 1]
                if resume + 1 < len(finger):
                    scene.place_finger(finger[resume])
                t = resume + 1
    return out


REST_SPEED = (1e-4, 1e-3)
"""Linear (m/s) and angular (rad/s) speeds below which :func:`simulate_push` sees the object at rest."""


def _resting(scene: PushScene) -> bool:
    lin, ang = scene.object_velocity()
    return bool(np.linalg.norm(lin) < REST_SPEED[0] and np.linalg.norm(ang) < REST_SPEED[1])


def rollout_push(
    scene: PushScene,
    obj: ObjectSpec,
    object_pose: ArrayLike,
    finger_poses: ArrayLike,
    physical: PhysicalObject | None = None,
) -> NDArray[np.float64]:
    """The predictor's rollout of one push ``(T+1, 7)``: row 0 is ``object_pose``.

    The object is simulated from the last step before the finger comes within
    ``APPROACH_CLEARANCE`` of it (it rests until then, as in the paper's protocol of no
    prediction before first contact), after lifting and settling (module docstring).
    Quaternions are renormalised.
    """
    pose0 = np.asarray(object_pose, dtype=np.float64)
    start = approach_step(obj, pose0, finger_poses, tip_radius=scene.finger_geometry.tip_radius)
    out = np.empty((len(finger_poses), 7))
    if start == len(out) - 1:  # the finger never comes close: the object stays put
        out[:] = pose0
        return out
    out = normalise_quaternions(
        simulate_push(scene, obj, pose0, finger_poses, physical, start=start, skip_rest=True)
    )
    out[: start + 1] = pose0
    return out


# --------------------------------------------------------------------- scenes per process
_SCENES: dict[tuple[int, Terrain, int], PushScene] = {}
# PushScene names its mesh files by id(obj) and reuses an existing file: an object freed
# and replaced by another at the same address would get the old geometry. Keeping every
# object loaded into our scenes alive makes ids unique for the scenes' lifetime.
_LOADED: dict[int, ObjectSpec] = {}
_BUILDABLE: set[tuple[int, int]] = set()


def _close_scenes() -> None:
    """Close this process's scenes.

    Scenes inherited from a forked parent are left alone and kept referenced: dropping
    one would run its TemporaryDirectory finaliser and delete the parent's mesh files.
    """
    for key in [k for k in _SCENES if k[0] == os.getpid()]:
        _SCENES.pop(key).close()


atexit.register(_close_scenes)


def _process_scene(terrain: Terrain, solver_iterations: int) -> PushScene:
    """This process's scene for ``terrain`` (created once, reused for every rollout)."""
    key = (os.getpid(), terrain, solver_iterations)
    scene = _SCENES.get(key)
    if scene is None:
        scene = PushScene(terrain, solver_iterations=solver_iterations)
        _SCENES[key] = scene
    return scene


def check_buildable(obj: object, scene: PushScene | None = None) -> ObjectSpec:
    """Raise ``ValueError`` unless PyBullet can build ``obj``; returns it.

    Cheap checks first (PyBullet hangs on non-finite vertices and divides by zero on flat
    parts), then, once per object and process, a trial :meth:`PushScene.load` (no step).
    """
    if not isinstance(obj, ObjectSpec):
        raise ValueError(f"obj must be an ObjectSpec, got {type(obj).__name__}")
    where = f"PyBullet cannot build object {obj.name!r}"
    for i, part in enumerate(obj.parts):
        v = np.asarray(part.vertices)
        if v.ndim != 2 or v.shape[-1] != 3 or len(v) < 4:
            raise ValueError(f"{where}: part {i} has vertices of shape {v.shape}, need (>=4, 3)")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{where}: part {i} has NaN or infinite vertices")
    try:
        with np.errstate(all="ignore"):
            volume = float(obj.volume)
            principal = np.linalg.eigvalsh(obj.inertia)
    except (ZeroDivisionError, FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        raise ValueError(f"{where}: its mass properties are undefined ({exc})") from exc
    if not (np.isfinite(volume) and volume > 0):
        raise ValueError(f"{where}: its volume is {volume} m^3")
    if not (np.all(np.isfinite(principal)) and np.all(principal > 0)):
        raise ValueError(f"{where}: its principal moments of inertia {principal} are not positive")
    if scene is not None and (id(scene), id(obj)) not in _BUILDABLE:
        _LOADED[id(obj)] = obj
        try:
            scene.load(obj, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0])
        except (pybullet.error, ValueError, ZeroDivisionError) as exc:
            raise ValueError(f"{where}: {exc}") from exc
        _BUILDABLE.add((id(scene), id(obj)))
    return obj


# --------------------------------------------------------------------- tuning
def _grid(
    values: Sequence[float] | None,
    default: Sequence[float],
    name: str,
    *,
    low: float,
    high: float,
    low_open: bool,
    why: str,
) -> NDArray[np.float64]:
    """``values`` (``None``: ``default``) as a validated 1-D float array."""
    raw = default if values is None else values
    if isinstance(raw, (str, bytes)):
        raise ValueError(f"{name} must be a sequence of numbers, got {raw!r}")
    try:
        grid = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a sequence of numbers, got {raw!r}") from exc
    if grid.ndim != 1 or len(grid) == 0:
        raise ValueError(f"{name} must be a non-empty 1-D sequence of numbers, got {raw!r}")
    bad = ~np.isfinite(grid) | (grid > high) | ((grid <= low) if low_open else (grid < low))
    if bad.any():
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ValueError(
            f"{name} holds non-physical values {grid[bad].tolist()}: each must lie in "
            f"{interval} ({why})"
        )
    return grid


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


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
    from evaluation.metrics import normalised_error

    norms = []
    for pose0, finger, observed in pushes.groups:
        predicted = np.stack(
            [rollout_push(scene, obj, p, f, physical) for p, f in zip(pose0, finger, strict=True)]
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
    _LOADED[id(obj)] = obj
    _WORKER.update(
        obj=obj, scene=_process_scene(Terrain(terrain_name), solver_iterations), pushes=pushes
    )
    # closes the worker's scene (and removes its mesh files) when the pool is closed
    mp.util.Finalize(None, _close_scenes, exitpriority=10)


def _worker_job(job: tuple[int, float, float, float]) -> tuple[int, float]:
    index, e, mu_t, mu_f = job
    physical = PhysicalObject(friction=mu_t, finger_friction=mu_f, restitution=e)
    return index, _tuning_error(_WORKER["scene"], _WORKER["obj"], _WORKER["pushes"], physical)


# --------------------------------------------------------------------- the predictor
@register_model_class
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
        return "PyBullet"

    # ----------------------------------------------------------------- fitting
    def _validated_grids(self) -> tuple[NDArray[np.float64], ...]:
        restitution = _grid(
            self.restitution_grid,
            RESTITUTION_GRID,
            "restitution_grid",
            low=0.0,
            high=1.0,
            low_open=False,
            why="a coefficient of restitution lies between 0 and 1",
        )
        friction = _grid(
            self.friction_grid,
            FRICTION_GRID,
            "friction_grid",
            low=0.0,
            high=MAX_FRICTION,
            low_open=True,
            why="object-table friction must be positive, since the scene gives the finger "
            "mu_f / mu_t, and Bullet clamps a pair's friction at 10",
        )
        finger = _grid(
            self.finger_friction_grid,
            FRICTION_GRID,
            "finger_friction_grid",
            low=0.0,
            high=MAX_FRICTION,
            low_open=False,
            why="friction is non-negative and Bullet clamps a pair's friction at 10",
        )
        return restitution, friction, finger

    def _fit(self, dataset: PushDataset) -> None:
        # everything is checked before the first simulation step
        grids = self._validated_grids()
        n_max = _positive_int(self.max_tuning_pushes, "max_tuning_pushes")
        if self.workers is None:
            workers = os.cpu_count() or 1
        else:
            workers = _positive_int(self.workers, "workers")
        iterations = _positive_int(self.solver_iterations, "solver_iterations")
        terrain = Terrain(dataset.contexts[0].terrain)
        obj = dataset.obj
        check_buildable(obj, _process_scene(terrain, iterations))
        try:
            rng = np.random.default_rng(self.random_state)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"random_state must be an int or None, got {self.random_state!r}"
            ) from exc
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
            scene = _process_scene(terrain, iterations)
            for index, e, mu_t, mu_f in jobs:
                physical = PhysicalObject(friction=mu_t, finger_friction=mu_f, restitution=e)
                errors[index] = _tuning_error(scene, obj, pushes, physical)
        else:
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            initargs = (obj.to_arrays(), terrain.name, iterations, pushes)
            pool = mp.get_context(method).Pool(n_proc, _worker_init, initargs)
            try:
                for index, error in pool.imap_unordered(_worker_job, jobs):
                    errors[index] = error
                pool.close()  # workers exit normally and close their scenes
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
    ) -> NDArray[np.float64]:
        iterations = _positive_int(self.solver_iterations, "solver_iterations")
        scene = _process_scene(self.terrain_, iterations)
        check_buildable(obj, scene)
        physical = self.physical_
        return np.stack(
            [rollout_push(scene, obj, p, f, physical) for p, f in zip(pose0, finger, strict=True)]
        )

    def _step(
        self,
        object_pose: NDArray[np.float64],
        finger_pose: NDArray[np.float64],
        finger_next: NDArray[np.float64],
        obj: ObjectSpec,
        rng: np.random.Generator,
        sample: bool,
    ) -> NDArray[np.float64]:
        """One control step from rest (``predict_step``, for planners).

        A pose carries no velocity, so each state starts at rest (lifted out of the ground,
        no settling); a rollout keeps the simulator's velocities and is more faithful.
        """
        iterations = _positive_int(self.solver_iterations, "solver_iterations")
        scene = _process_scene(self.terrain_, iterations)
        check_buildable(obj, scene)
        physical = self.physical_
        return np.stack(
            [
                simulate_push(scene, obj, b, np.stack([a, a1]), physical, settle_steps=0)[1]
                for b, a, a1 in zip(object_pose, finger_pose, finger_next, strict=True)
            ]
        )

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


register("PyBullet", TunedPyBullet)


# --------------------------------------------------------------------- benchmark
def bench_pybullet(
    n_pushes: int = 50, repeats: int = 5, workers: int | None = None
) -> dict[str, float]:
    """Speed of the tuned-PyBullet predictor (``python -m forward_models bench pybullet``).

    1. A 150-step rollout of the box on one core (target 40 ms): push 0 (median of
       ``repeats``), then every push once (median and slowest: how many steps need
       simulating depends on the push).
    2. The full 125-combination Table 2 grid over ``n_pushes`` ideal box pushes with
       ``workers`` processes (default ``os.cpu_count()``; target 5 minutes on 2 cores).

    Returns:
        ``{"rollout_s", "rollout_cpu_s", "rollout_median_s", "rollout_max_s", "grid_s",
        "grid_cpu_s"}`` in seconds (wall-clock and CPU time; ``rollout_s`` is push 0's,
        the median and max over every push; the grid's CPU time is summed over its
        workers).
    """
    from push_envs.data import collect

    pushes = collect("PushBox-v0", n_pushes, seed=0, progress=False, workers=os.cpu_count() or 1)
    truth = pushes.obj
    model = TunedPyBullet(
        restitution_grid=[truth.restitution],
        friction_grid=[truth.friction],
        finger_friction_grid=[truth.finger_friction],
        max_tuning_pushes=1,
        workers=1,
    ).fit(pushes)
    ep = pushes[0]
    model.predict_rollout(ep.object_poses[0], ep.finger_poses)  # warm: scene and shapes
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        model.predict_rollout(ep.object_poses[0], ep.finger_poses)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    rollout, rollout_cpu = float(np.median(wall)), float(np.median(cpu))
    # pushes differ in how many steps need simulating (the rests are skipped): every push once
    each = []
    for other in pushes:
        w0 = time.perf_counter()
        model.predict_rollout(other.object_poses[0], other.finger_poses)
        each.append(time.perf_counter() - w0)
    each_ms = 1e3 * np.asarray(each)
    print(
        f"PyBullet rollout, box, {ep.n_steps} steps (+{SETTLE_STEPS} settling), one core: "
        f"push 0 {1e3 * rollout:.1f} ms wall, {1e3 * rollout_cpu:.1f} ms CPU; over the "
        f"{len(pushes)} pushes median {np.median(each_ms):.1f} ms, slowest "
        f"{each_ms.max():.1f} ms, {np.mean(each_ms > 40):.0%} over 40 ms (target <= 40 ms)"
    )
    import resource  # Unix only, like the fork start method the tuning prefers

    n_workers = workers or os.cpu_count() or 1
    children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    grid = TunedPyBullet(max_tuning_pushes=n_pushes, workers=n_workers).fit(pushes)
    children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    grid_cpu = (children1.ru_utime + children1.ru_stime) - (children0.ru_utime + children0.ru_stime)
    print(
        f"PyBullet grid search, 125 combinations x {n_pushes} pushes, {n_workers} workers: "
        f"{grid.tuning_seconds_:.1f} s wall, {grid_cpu:.0f} s CPU in the workers "
        f"(target <= 300 s wall); chose restitution {grid.restitution_}, friction "
        f"{grid.friction_}, finger friction {grid.finger_friction_} (truth "
        f"{truth.restitution}, {truth.friction}, {truth.finger_friction})"
    )
    print(f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return {
        "rollout_s": rollout,
        "rollout_cpu_s": rollout_cpu,
        "rollout_median_s": float(np.median(each)),
        "rollout_max_s": float(np.max(each)),
        "grid_s": grid.tuning_seconds_,
        "grid_cpu_s": grid_cpu,
    }
