"""A push simulated in a :class:`~push_envs.scene.PushScene` under given physical parameters.

:func:`simulate_push` creates the object at a pose, lets it settle with the finger held
still, then drives the finger through a trajectory, as the environments do.
:func:`simulate_rollout` is that simulation under a predictor's protocol: nothing is
simulated before the finger comes within :data:`APPROACH_CLEARANCE` of the object (it
rests until then), a start pose inside the ground is lifted out of it first, and steps
during which the object rests out of the finger's reach are skipped. Every simulation
rebuilds the scene's world, so the same inputs give bitwise the same poses in any scene
and process. :func:`shared_scene` is a per-process pool of scenes to simulate in.

Measurements behind these choices: docs/design-notes.md, the "Simulation: ..." sections.
"""

from __future__ import annotations

import atexit
import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

from push_envs._quiet import pybullet
from push_envs.contact import finger_gap
from push_envs.meshes import shape_digest
from push_envs.objects import ObjectSpec
from push_envs.poses import normalise_quaternions, transform_points
from push_envs.scene import FINGER_TIP_RADIUS, SETTLE_STEPS, PhysicalObject, PushScene
from push_envs.terrain import Terrain, get_terrain

__all__ = [
    "APPROACH_CLEARANCE",
    "LIFT_TOLERANCE",
    "MAX_FRICTION",
    "REST_SPEED",
    "SteppedPush",
    "approach_step",
    "check_buildable",
    "close_shared_scenes",
    "shared_scene",
    "shared_scenes",
    "simulate_batch",
    "simulate_push",
    "simulate_rollout",
    "simulate_steps",
    "start_pose",
]

LIFT_TOLERANCE = 1e-6
"""Metres of ground penetration of a start pose left to the solver (deeper is lifted)."""
APPROACH_CLEARANCE = 0.01
"""Metres: a rollout starts simulating before the finger tip comes this close."""
MAX_FRICTION = 10.0
"""Bullet clamps a contact pair's combined friction coefficient to this."""
REST_SPEED = (1e-4, 1e-3)
"""Linear (m/s) and angular (rad/s) speeds below which the object is taken to rest."""


# --------------------------------------------------------------------- the simulation
def start_pose(obj: ObjectSpec, pose: ArrayLike, terrain: Terrain) -> NDArray[np.float64]:
    """``pose`` ``(7,)`` lifted straight up out of the ground if it penetrates it.

    The penetration is ``max_v (h(x_v, y_v) - z_v)`` (metres) over the object's hull
    vertices at ``pose`` (exact on the flat table; vertex-sampled on the uneven terrain).
    Below :data:`LIFT_TOLERANCE` the pose is returned unchanged (bitwise).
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
    tip_radius: float = FINGER_TIP_RADIUS,
    clearance: float = APPROACH_CLEARANCE,
) -> int:
    """The last step ``s`` before the finger tip first comes within ``clearance`` of the object.

    Args:
        obj: the object, resting at ``object_pose`` ``(7,)``.
        object_pose: its pose in frame O.
        finger_positions: ``(T+1, 3)`` tip centres (or poses ``(T+1, 7)``), metres.
        tip_radius: finger tip radius (metres).
        clearance: distance (metres) between tip surface and object counted as close.

    Returns:
        ``s``: until then the finger cannot touch the object; ``T`` if it never comes that
        close, ``0`` if it starts that close.
    """
    finger = np.asarray(finger_positions, dtype=np.float64)[:, :3]
    gap = finger_gap(obj, object_pose, finger, tip_radius=tip_radius, exact_within=clearance)
    near = gap <= clearance
    if not near.any():
        return len(finger) - 1
    return max(int(np.argmax(near)) - 1, 0)


def _resting(scene: PushScene) -> bool:
    lin, ang = scene.object_velocity()
    return bool(np.linalg.norm(lin) < REST_SPEED[0] and np.linalg.norm(ang) < REST_SPEED[1])


class SteppedPush:
    """A push simulated one control step at a time: what :func:`simulate_push` loops over.

    Built, the scene holds the object created at ``object_pose`` (lifted out of the ground
    if ``lift``) and settled for ``settle_steps`` control steps with the finger at row
    ``start``. Each :meth:`step` simulates the next row; :meth:`correct` may then replace
    the pose just simulated (the scene's object moves there and keeps its velocity), and
    :meth:`skip_rest` jumps over the steps that cannot move a resting object. Several
    pushes, each in a scene of its own, can so be stepped in lockstep by a caller that
    corrects them together (a learned correction of the engine's steps).

    Args: as :func:`simulate_push`, without ``skip_rest`` (call :meth:`skip_rest`).

    Attributes:
        poses: ``(T+1, 7)`` object poses: rows ``0..start`` the settled pose, the rows up
            to :attr:`t` (exclusive) simulated (and corrected) so far.
        t: the next row to simulate; the push is :attr:`done` at ``T+1``.
    """

    def __init__(
        self,
        scene: PushScene,
        obj: ObjectSpec,
        object_pose: ArrayLike,
        finger_positions: ArrayLike,
        physical: PhysicalObject | None = None,
        *,
        settle_steps: int = SETTLE_STEPS,
        lift: bool = True,
        start: int = 0,
    ) -> None:
        finger = np.asarray(finger_positions, dtype=np.float64)[:, :3]
        if not 0 <= start < len(finger):
            raise ValueError(
                f"start={start} is not a step of a {len(finger)}-pose finger trajectory"
            )
        pose = start_pose(obj, object_pose, scene.terrain) if lift else np.asarray(object_pose)
        scene.load(obj, pose, finger[start], physical)
        for _ in range(settle_steps):
            scene.step(finger[start])
        self.scene, self.obj, self.finger = scene, obj, finger
        self.poses = np.empty((len(finger), 7))
        self.poses[: start + 1] = scene.object_pose()
        self.t = start + 1

    @property
    def done(self) -> bool:
        """Whether every row has been simulated."""
        return self.t >= len(self.finger)

    def step(self) -> int:
        """Simulate row :attr:`t` (the finger driven to its target there); returns that row."""
        t = self.t
        self.scene.step(self.finger[t])
        self.poses[t] = self.scene.object_pose()
        self.t = t + 1
        return t

    def correct(self, pose: ArrayLike) -> None:
        """Replace the pose of the row just simulated, in the scene too (velocity kept)."""
        pose = np.asarray(pose, dtype=np.float64)
        self.scene.set_object_pose(pose)
        self.poses[self.t - 1] = pose

    def skip_rest(self) -> None:
        """While the object rests out of the finger's reach, repeat its pose (no simulation).

        Resting is speeds under :data:`REST_SPEED`; out of reach, the finger more than
        :data:`APPROACH_CLEARANCE` from the object. The finger is put, at rest, where it
        is one step before it comes close again.
        """
        t, finger = self.t, self.finger
        if t >= len(finger) or not _resting(self.scene):
            return
        ahead = approach_step(
            self.obj,
            self.poses[t - 1],
            finger[t - 1 :],
            tip_radius=self.scene.finger_geometry.tip_radius,
        )
        if ahead > 0:  # the finger is away: jump to one step before it is close again
            resume = t - 1 + ahead
            self.poses[t : resume + 1] = self.poses[t - 1]
            if resume + 1 < len(finger):
                self.scene.place_finger(finger[resume])
            self.t = resume + 1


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
        lift: lift the object out of the ground before creating it (:func:`start_pose`).
        start: create the scene with the finger at row ``start`` and simulate the steps
            after it only (rows ``0..start`` are the settled pose); see
            :func:`approach_step`.
        skip_rest: while the object rests (speeds under :data:`REST_SPEED`) and the
            finger is more than :data:`APPROACH_CLEARANCE` from it, nothing can move it:
            skip those steps (the rest pose is repeated) and put the finger, at rest, where
            it is one step before it comes close again (:meth:`SteppedPush.skip_rest`).

    Returns:
        The simulated poses: rows ``0..start`` the pose after settling, row ``t`` the pose
        after step ``t``.
    """
    push = SteppedPush(
        scene,
        obj,
        object_pose,
        finger_positions,
        physical,
        settle_steps=settle_steps,
        lift=lift,
        start=start,
    )
    while not push.done:
        push.step()
        if skip_rest:
            push.skip_rest()
    return push.poses


def simulate_rollout(
    scene: PushScene,
    obj: ObjectSpec,
    object_pose: ArrayLike,
    finger_poses: ArrayLike,
    physical: PhysicalObject | None = None,
) -> NDArray[np.float64]:
    """A push simulated as a predictor rolls it out: poses ``(T+1, 7)``, row 0 ``object_pose``.

    The object rests at ``object_pose`` ``(7,)`` until the step before the finger
    (``finger_poses`` ``(T+1, 7)`` or ``(T+1, 3)``) comes within
    :data:`APPROACH_CLEARANCE` of it; from there it is lifted, settled and simulated
    (:func:`simulate_push` with ``skip_rest``). Quaternions are renormalised.
    """
    pose0 = np.asarray(object_pose, dtype=np.float64)
    start = approach_step(obj, pose0, finger_poses, tip_radius=scene.finger_geometry.tip_radius)
    out = np.empty((len(np.asarray(finger_poses)), 7))
    if start == len(out) - 1:  # the finger never comes close: the object stays put
        out[:] = pose0
        return out
    out = normalise_quaternions(
        simulate_push(scene, obj, pose0, finger_poses, physical, start=start, skip_rest=True)
    )
    out[: start + 1] = pose0
    return out


# --------------------------------------------------------------------- the scene pool
_POOL: dict[tuple[Terrain, int, int], PushScene] = {}


def simulate_batch(
    scene: PushScene,
    obj: ObjectSpec,
    pose0: NDArray[np.float64],
    finger: NDArray[np.float64],
    physical: PhysicalObject,
) -> NDArray[np.float64]:
    """:func:`simulate_rollout` of ``B`` pushes: ``(B, 7)``, ``(B, T+1, 7)`` -> ``(B, T+1, 7)``.

    ``obj`` is checked buildable once, for the batch.
    """
    check_buildable(obj, scene)
    return np.stack(
        [simulate_rollout(scene, obj, p, f, physical) for p, f in zip(pose0, finger, strict=True)]
    )


def simulate_steps(
    scene: PushScene,
    obj: ObjectSpec,
    object_pose: NDArray[np.float64],
    finger_pose: NDArray[np.float64],
    finger_next: NDArray[np.float64],
    physical: PhysicalObject,
) -> NDArray[np.float64]:
    """One control step of each of ``n`` states ``(n, 7)``, from rest -> next poses ``(n, 7)``.

    A pose carries no velocity, so each state starts at rest (lifted out of the ground, no
    settling); a rollout keeps the simulator's velocities and is more faithful.
    """
    check_buildable(obj, scene)
    return np.stack(
        [
            simulate_push(scene, obj, b, np.stack([a, a1]), physical, settle_steps=0)[1]
            for b, a, a1 in zip(object_pose, finger_pose, finger_next, strict=True)
        ]
    )


def shared_scene(
    terrain: Terrain | str = "flat", solver_iterations: int = 20, *, index: int = 0
) -> PushScene:
    """This process's scene on ``terrain`` with ``solver_iterations``, created on first use.

    Sharing is safe: every simulation rebuilds the scene's world, so whoever used the
    scene before leaves no trace. A forked child starts with an empty pool: the parent's
    scenes are dropped unclosed (their clients are the parent's to close).
    :func:`close_shared_scenes` runs at exit.

    Args:
        terrain: the ground (a :class:`~push_envs.terrain.Terrain` or its name).
        solver_iterations: constraint-solver iterations per substep (the envs use 20).
        index: which of several such scenes (pushes stepped side by side each need one,
            :func:`shared_scenes`).
    """
    key = (get_terrain(terrain), solver_iterations, index)  # Terrain hashes by its name
    scene = _POOL.get(key)
    if scene is None or scene.closed:  # a caller may have closed it
        scene = _POOL[key] = PushScene(key[0], solver_iterations=solver_iterations)
    return scene


def shared_scenes(
    terrain: Terrain | str = "flat", solver_iterations: int = 20, n: int = 1
) -> list[PushScene]:
    """``n`` distinct :func:`shared_scene` scenes (indices ``0..n-1``), for lockstep pushes."""
    return [shared_scene(terrain, solver_iterations, index=i) for i in range(n)]


def close_shared_scenes() -> None:
    """Close and forget this process's :func:`shared_scene` scenes."""
    while _POOL:
        _POOL.popitem()[1].close()


def _forget_inherited_scenes() -> None:
    # BulletClient only disconnects in the process that connected it
    _POOL.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_inherited_scenes)
atexit.register(close_shared_scenes)


# --------------------------------------------------------------------- buildable objects
_BUILDABLE: set[tuple[str, float, float, tuple[float, ...] | None]] = set()


def check_buildable(obj: object, scene: PushScene | None = None) -> ObjectSpec:
    """Raise ``ValueError`` unless PyBullet can build ``obj``; returns it.

    Cheap checks first (PyBullet hangs on non-finite vertices and divides by zero on flat
    parts), then, with a ``scene``, a trial :meth:`PushScene.load` (no step), once per
    object content (shapes, mass, friction) and process.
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
    # what the trial load reads: the shapes, the mass (inertia follows from both) and the
    # object-table friction (it must be positive)
    key = (shape_digest(obj.parts), float(obj.mass), float(obj.friction), obj.part_densities)
    if scene is not None and key not in _BUILDABLE:
        try:
            scene.load(obj, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0])
        except (pybullet.error, ValueError, ZeroDivisionError) as exc:
            raise ValueError(f"{where}: {exc}") from exc
        _BUILDABLE.add(key)
    return obj
