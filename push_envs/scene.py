"""The PyBullet scene of a push: ground, finger and object, in a client of its own.

The scene owns a :class:`pybullet_utils.bullet_client.BulletClient` and never touches
PyBullet's global state, so several scenes (an environment and a physics-based predictor)
live side by side in one process.

Timing: one :meth:`PushScene.step` is one control step of 1/15 s, simulated as 16
internal substeps of 1/240 s inside a single ``stepSimulation`` call.

The finger is a rod of radius 5 mm and length 0.1 m ending in a sphere of radius 15 mm
(the tip, whose centre is the finger's frame A), carried by three prismatic joints (x, y,
z) like a gantry. Each control step its joint motors are given the constant velocity that
reaches the planned position at the end of the step (correcting any lag of the previous
step), with a force limit far above what pushing needs: the finger tracks its plan to
well under a millimetre while the solver resolves its contacts with the object in the same
solve. It is never teleported, and it does not collide with the ground. (A fixed
constraint dragged to each new target was tried first: it pulls the finger forward in
bursts at the start of every step and kicks the object.)

Surface parameters: PyBullet combines the friction of a contact pair as the product of
the two bodies' coefficients, and restitution likewise. The ground has friction 1 and
restitution 1, the object carries the object-table friction ``mu_t`` and the restitution
``e``, and the finger carries ``mu_f / mu_t``: the object-table pair then has friction
``mu_t`` and the finger-object pair ``mu_f``, both with restitution ``e``.

Mesh files: PyBullet builds a compound of convex hulls only from files, written once
per convex part (:mod:`push_envs.meshes`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from push_envs._quiet import bullet_client, connect, pybullet
from push_envs.geometry import ConvexPart
from push_envs.meshes import mesh_file, mesh_folder, shape_digest
from push_envs.objects import ObjectSpec
from push_envs.terrain import Terrain

__all__ = [
    "CONTROL_HZ",
    "FINGER_RGBA",
    "FINGER_TIP_RADIUS",
    "GROUND_RGBA",
    "OBJECT_RGBA",
    "PHYSICS_HZ",
    "SETTLE_STEPS",
    "FingerGeometry",
    "PhysicalObject",
    "PushScene",
]

CONTROL_HZ = 15
PHYSICS_HZ = 240
SUBSTEPS = PHYSICS_HZ // CONTROL_HZ
SETTLE_STEPS = 6  # control steps an object rests before a push starts (0.4 s)
COLLISION_MARGIN = 2e-4  # metres
OBJECT_RGBA = (0.85, 0.45, 0.2, 1.0)
"""The pushed object's colour (red, green, blue, alpha in [0, 1])."""
FINGER_RGBA = (0.2, 0.35, 0.9, 1.0)
"""The finger's colour."""
GROUND_RGBA = (0.82, 0.82, 0.8, 1.0)
"""The table's colour (a terrain's bumps and ramps are a shade darker)."""
_TERRAIN_RGBA = (0.7, 0.72, 0.68, 1.0)
_JOINTS = [0, 1, 2]
_TIP_LINK = 2
_UPRIGHT = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class FingerGeometry:
    """The sphere-tipped rod (metres, kilograms, newtons)."""

    tip_radius: float = 0.015
    rod_radius: float = 0.005
    rod_length: float = 0.1
    mass: float = 0.2
    max_force: float = 100.0


FINGER_TIP_RADIUS: float = FingerGeometry.tip_radius
"""Radius (m) of the finger's tip sphere: the one value every module uses."""


@dataclass(frozen=True)
class PhysicalObject:
    """How the scene realises an object: true centre of mass and surface parameters.

    ``com_offset`` ``(3,)`` (metres, object frame) moves the true centre of mass from the
    object's nominal one (:attr:`~push_envs.objects.ObjectSpec.centre_of_mass`); the
    surface parameters, when given, replace the object's nominal ones.
    """

    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    anisotropic_friction: tuple[float, float, float] = (1.0, 1.0, 1.0)
    friction: float | None = None
    finger_friction: float | None = None
    restitution: float | None = None


# --------------------------------------------------------------------- the scene
class PushScene:
    """Ground, finger and one object in a private PyBullet client.

    Args:
        terrain: the ground.
        finger: finger geometry.
        solver_iterations: constraint solver iterations per substep.
    """

    def __init__(
        self,
        terrain: Terrain | None = None,
        finger: FingerGeometry | None = None,
        *,
        solver_iterations: int = 20,
    ) -> None:
        self.terrain = terrain or Terrain("flat")
        self.finger_geometry = finger or FingerGeometry()
        self.solver_iterations = solver_iterations
        mesh_folder()  # the first scene of a process tree creates it
        self._client: bullet_client.BulletClient | None = connect()
        self._cid = self._client._client
        # shape ids of the current world, keyed by content (shape_digest)
        self._shape_cache: dict[str, tuple[int, int]] = {}
        self.obj: ObjectSpec | None = None
        self.object_id = -1
        self.finger_id = -1
        self._inertial_to_link = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        self._build_world()

    # ----------------------------------------------------------------- lifecycle
    @property
    def client(self) -> bullet_client.BulletClient:
        """The scene's own PyBullet client (``RuntimeError`` once the scene is closed)."""
        if self._client is None:
            raise RuntimeError("the scene is closed")
        return self._client

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has been called."""
        return self._client is None

    def close(self) -> None:
        """Disconnect the client; safe to call more than once (mesh files stay shared)."""
        if self._client is not None:
            try:
                self._client.disconnect()
            except pybullet.error:
                pass
            self._client = None

    def _build_world(self) -> None:
        c = self.client
        c.resetSimulation()
        self._shape_cache.clear()
        self._ghosts: list[int] = []
        c.setGravity(0, 0, -9.81)
        c.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / CONTROL_HZ,
            numSubSteps=SUBSTEPS,
            numSolverIterations=self.solver_iterations,
            deterministicOverlappingPairs=1,
        )
        col = c.createCollisionShape(pybullet.GEOM_PLANE)
        vis = c.createVisualShape(
            pybullet.GEOM_BOX,
            halfExtents=[1.0, 1.0, 0.001],
            visualFramePosition=[0, 0, -0.001],
            rgbaColor=list(GROUND_RGBA),
        )
        self.ground_ids = [c.createMultiBody(0, col, vis)]
        if self.terrain.parts:
            col, vis = self._convex_shapes("terrain", self.terrain.parts, list(_TERRAIN_RGBA))
            self.ground_ids.append(c.createMultiBody(0, col, vis))
        for ground in self.ground_ids:
            c.changeDynamics(ground, -1, lateralFriction=1.0, restitution=1.0)
        f = self.finger_geometry
        self._finger_shapes = (
            c.createCollisionShapeArray(
                [pybullet.GEOM_SPHERE, pybullet.GEOM_CYLINDER],
                radii=[f.tip_radius, f.rod_radius],
                lengths=[0.0, f.rod_length],
                collisionFramePositions=[[0, 0, 0], [0, 0, f.rod_length / 2]],
            ),
            c.createVisualShapeArray(
                [pybullet.GEOM_SPHERE, pybullet.GEOM_CYLINDER],
                radii=[f.tip_radius, f.rod_radius],
                lengths=[0.0, f.rod_length],
                visualFramePositions=[[0, 0, 0], [0, 0, f.rod_length / 2]],
                rgbaColors=[list(FINGER_RGBA)] * 2,
            ),
        )

    # ----------------------------------------------------------------- bodies
    def _convex_shapes(
        self, label: str, parts: Sequence[ConvexPart], rgba: list[float]
    ) -> tuple[int, int]:
        """Collision (a compound of convex hulls) and visual shape ids of convex ``parts``."""
        c = self.client
        files = [mesh_file(part) for part in parts]
        n = len(files)
        col = c.createCollisionShapeArray(
            [pybullet.GEOM_MESH] * n, fileNames=files, meshScales=[[1, 1, 1]] * n
        )
        vertices = np.concatenate([p.vertices for p in parts])
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        faces = np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)])
        vis = c.createVisualShape(
            pybullet.GEOM_MESH,
            vertices=vertices.tolist(),
            indices=faces.ravel().tolist(),
            rgbaColor=rgba,
        )
        if col < 0:
            raise ValueError(f"PyBullet could not build the collision shape of {label!r}")
        return col, vis

    def _object_shapes(self, obj: ObjectSpec) -> tuple[int, int]:
        """Collision and visual shape ids of ``obj`` (each convex part a hull)."""
        key = shape_digest(obj.parts)
        if key not in self._shape_cache:
            self._shape_cache[key] = self._convex_shapes(
                f"object {obj.name}", obj.parts, list(OBJECT_RGBA)
            )
        return self._shape_cache[key]

    def load(
        self,
        obj: ObjectSpec,
        object_pose: npt.ArrayLike,
        finger_position: npt.ArrayLike,
        physical: PhysicalObject | None = None,
    ) -> None:
        """(Re)create the object at ``object_pose`` ``(7,)`` and the finger at ``finger_position``.

        The world is rebuilt, so nothing survives from an earlier push: the same inputs
        give bitwise-identical pushes.
        """
        c = self.client
        physical = physical or PhysicalObject()
        # A fresh world each push: body ids, collision filters, contact caches and solver
        # warm starts all start from the same state (cheap next to a 150-step push).
        self._build_world()
        self.obj = obj
        col, vis = self._object_shapes(obj)

        # true mass distribution: inertia about the (possibly offset) centre of mass,
        # in its principal axes, which PyBullet needs as the inertial frame
        shift = np.asarray(physical.com_offset, dtype=np.float64)
        offset = obj.centre_of_mass + shift
        inertia = obj.inertia + obj.mass * (shift @ shift * np.eye(3) - np.outer(shift, shift))
        principal, axes = np.linalg.eigh(inertia)
        if np.linalg.det(axes) < 0:
            axes[:, 0] *= -1
        axes_rot = Rotation.from_matrix(axes)
        # PyBullet reports the inertial frame; keep the transform from it to the object frame
        self._inertial_to_link = self.client.invertTransform(
            offset.tolist(), axes_rot.as_quat().tolist()
        )
        pose = np.asarray(object_pose, dtype=np.float64)
        self.object_id = c.createMultiBody(
            baseMass=obj.mass,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            # createMultiBody places the link frame; getBasePositionAndOrientation reports
            # the inertial frame (see _inertial_to_object)
            basePosition=pose[:3].tolist(),
            baseOrientation=pose[3:].tolist(),
            baseInertialFramePosition=offset.tolist(),
            baseInertialFrameOrientation=axes_rot.as_quat().tolist(),
        )
        mu_t = obj.friction if physical.friction is None else physical.friction
        if not mu_t > 0:
            # the finger's coefficient is mu_f / mu_t (PyBullet multiplies the two bodies')
            raise ValueError(f"object-table friction must be positive, got {mu_t}")
        mu_f = obj.finger_friction if physical.finger_friction is None else physical.finger_friction
        e = obj.restitution if physical.restitution is None else physical.restitution
        c.changeDynamics(
            self.object_id,
            -1,
            lateralFriction=mu_t,
            restitution=e,
            localInertiaDiagonal=principal.tolist(),
            anisotropicFriction=list(physical.anisotropic_friction),
            activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
            # Bullet's default hull margin (~1 mm) would keep the object and finger a
            # millimetre apart from what they touch; a small one keeps contacts tight
            collisionMargin=COLLISION_MARGIN,
        )
        # the finger created afresh: a gantry of three prismatic joints from the origin
        f = self.finger_geometry
        finger_col, finger_vis = self._finger_shapes
        start = np.asarray(finger_position, dtype=np.float64)
        self.finger_id = c.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=-1,
            linkMasses=[0.01, 0.01, f.mass],
            linkCollisionShapeIndices=[-1, -1, finger_col],
            linkVisualShapeIndices=[-1, -1, finger_vis],
            linkPositions=[[0, 0, 0]] * 3,
            linkOrientations=[[0, 0, 0, 1]] * 3,
            linkInertialFramePositions=[[0, 0, 0]] * 3,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 3,
            linkParentIndices=[0, 1, 2],
            linkJointTypes=[pybullet.JOINT_PRISMATIC] * 3,
            linkJointAxis=[[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        )
        for joint in range(3):
            c.resetJointState(self.finger_id, joint, float(start[joint]))
            c.changeDynamics(
                self.finger_id, joint, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0
            )
        c.changeDynamics(
            self.finger_id,
            _TIP_LINK,
            lateralFriction=mu_f / mu_t,
            restitution=1.0,
        )
        for ground in self.ground_ids:
            c.setCollisionFilterPair(self.finger_id, ground, _TIP_LINK, -1, 0)
        self.finger_target = start.copy()
        self._drive(np.zeros(3))

    # ----------------------------------------------------------------- stepping
    def _drive(self, velocity: np.ndarray) -> None:
        pybullet.setJointMotorControlArray(
            self.finger_id,
            _JOINTS,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=velocity.tolist(),
            forces=[self.finger_geometry.max_force] * 3,
            physicsClientId=self._cid,
        )

    def step(self, finger_target: npt.ArrayLike) -> None:
        """Advance one control step with the finger driven to ``finger_target`` ``(3,)``."""
        target = np.asarray(finger_target, dtype=np.float64)
        self.finger_target = target
        # module functions with the client id: the hot loop skips BulletClient's wrapper
        position = self._finger_position()
        self._drive((target - position) * CONTROL_HZ)
        pybullet.stepSimulation(physicsClientId=self._cid)

    def _finger_position(self) -> np.ndarray:
        states = pybullet.getJointStates(self.finger_id, _JOINTS, physicsClientId=self._cid)
        return np.array([states[0][0], states[1][0], states[2][0]])

    def object_pose(self) -> np.ndarray:
        """True pose ``(7,)`` of the object frame in frame O."""
        pos, orn = pybullet.getBasePositionAndOrientation(self.object_id, physicsClientId=self._cid)
        pos, orn = pybullet.multiplyTransforms(
            pos, orn, *self._inertial_to_link, physicsClientId=self._cid
        )
        return np.array([*pos, *orn])

    def set_object_pose(self, pose: npt.ArrayLike) -> None:
        """Move the object frame to ``pose`` ``(7,)``, keeping its velocity (a state correction).

        The inverse of :meth:`object_pose`: the inertial frame PyBullet holds is put where
        the object frame at ``pose`` carries it.
        """
        pose = np.asarray(pose, dtype=np.float64)
        link_to_inertial = self.client.invertTransform(*self._inertial_to_link)
        pos, orn = pybullet.multiplyTransforms(
            pose[:3].tolist(), pose[3:].tolist(), *link_to_inertial, physicsClientId=self._cid
        )
        # a reset zeroes the velocity: put it back
        lin, ang = pybullet.getBaseVelocity(self.object_id, physicsClientId=self._cid)
        pybullet.resetBasePositionAndOrientation(
            self.object_id, pos, orn, physicsClientId=self._cid
        )
        pybullet.resetBaseVelocity(self.object_id, lin, ang, physicsClientId=self._cid)

    def object_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear (m/s) and angular (rad/s) velocity ``(3,)`` each of the object, frame O."""
        lin, ang = pybullet.getBaseVelocity(self.object_id, physicsClientId=self._cid)
        return np.asarray(lin), np.asarray(ang)

    def place_finger(self, position: npt.ArrayLike) -> None:
        """Put the finger at rest at ``position`` ``(3,)`` (a reset: use it only out of contact)."""
        target = np.asarray(position, dtype=np.float64)
        for joint in range(3):
            self.client.resetJointState(self.finger_id, joint, float(target[joint]), 0.0)
        self.finger_target = target.copy()
        self._drive(np.zeros(3))

    def finger_pose(self) -> np.ndarray:
        """Pose ``(7,)`` of the finger frame A (tip centre) in frame O (axes fixed)."""
        return np.concatenate([self._finger_position(), _UPRIGHT])

    def in_contact(self) -> bool:
        """Whether the finger touches the object now."""
        return bool(
            pybullet.getContactPoints(self.finger_id, self.object_id, physicsClientId=self._cid)
        )

    # ----------------------------------------------------------------- ghosts
    @property
    def ghost_ids(self) -> tuple[int, ...]:
        """PyBullet body ids of the ghosts drawn by :meth:`set_ghosts`."""
        return tuple(self._ghosts)

    def set_ghosts(
        self, poses: npt.ArrayLike | None, rgba: tuple[float, ...] | None = None
    ) -> None:
        """Draw visual-only copies of the object at ``poses`` ``(K, 7)`` (``None`` clears).

        Ghost bodies have no collision shape: they are invisible to the physics.

        Args:
            poses: the ghosts' object poses, or ``None`` to remove them.
            rgba: their colour (default :data:`push_envs.rendering.GHOST_RGBA`).
                TinyRenderer draws any alpha above 0 opaque.
        """
        from push_envs.rendering import GHOST_RGBA

        c = self.client
        for ghost in self._ghosts:
            c.removeBody(ghost)
        self._ghosts = []
        if poses is None or self.obj is None:
            return
        arr = np.asarray(poses, dtype=np.float64).reshape(-1, 7)
        if not np.all(np.isfinite(arr)):
            raise ValueError("ghost poses contain NaN or infinite values")
        mesh = self.obj.mesh
        vis = c.createVisualShape(
            pybullet.GEOM_MESH,
            vertices=np.asarray(mesh.vertices).tolist(),
            indices=np.asarray(mesh.faces).ravel().tolist(),
            rgbaColor=list(rgba or GHOST_RGBA),
        )
        for pose in arr:
            q = pose[3:] / np.linalg.norm(pose[3:])
            self._ghosts.append(
                c.createMultiBody(
                    0, -1, vis, basePosition=pose[:3].tolist(), baseOrientation=q.tolist()
                )
            )
