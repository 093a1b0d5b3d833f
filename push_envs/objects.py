"""The object library: shapes, mass properties and surface parameters of pushed objects.

An :class:`ObjectSpec` is the one description of an object that every layer shares: the
PyBullet scene builds its collision from :attr:`ObjectSpec.parts`, forward models query
its geometry for contact frames, and the metric samples points on it.

Object frame: the origin is the centre of the object's volume (its centre of mass at
uniform density) and the axes are the shape's own (documented per object below). The
*nominal* physical model is this object with its parts' densities
(:attr:`ObjectSpec.part_densities`, uniform unless given; its centre of mass is
:attr:`ObjectSpec.centre_of_mass`, as a URDF's inertial origin is apart from its link
frame) and isotropic friction; the ``"realistic"`` reality profile of the environments
perturbs it (see :mod:`push_envs.reality`).

Surface parameters are taken from the grid of the paper's Table 2 so that a physics model
tuned on that grid can recover them exactly in the ideal profile:
restitution in {0.125, 0.1875, 0.25, 0.375, 0.5}, frictions in {0.25, 0.3125, 0.5, 0.75, 1.0}.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import numpy.typing as npt
import trimesh
from scipy.spatial.transform import Rotation

from push_envs.geometry import (
    ConvexPart,
    box_points,
    cylinder_points,
    prism_points,
    surface_points,
    volume_points,
)
from push_envs.mass_properties import mass_properties
from push_envs.mesh_import import convex_parts, is_convex, load_mesh

__all__ = ["LIBRARY_NAMES", "ObjectSpec", "get", "names"]

RESTITUTION_GRID = (0.125, 0.1875, 0.25, 0.375, 0.5)
FRICTION_GRID = (0.25, 0.3125, 0.5, 0.75, 1.0)
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True, eq=False)
class ObjectSpec:
    """A rigid object: convex parts, mass and surface parameters.

    Build one with :func:`get` (the library), :meth:`from_parts` or :meth:`from_mesh`;
    the constructor expects parts already centred on the centre of their joint volume.

    Attributes:
        name: identifier, used to pick a context in modular predictors.
        parts: convex pieces with disjoint interiors, in the object frame (metres).
        mass: kilograms.
        friction: nominal object-table Coulomb friction coefficient.
        finger_friction: nominal finger-object friction coefficient.
        restitution: coefficient of restitution of the object's contacts.
        rest_orientations: named object-to-world rotations (quaternions ``[x, y, z, w]``)
            in which the object rests stably on a flat table; the first is the default.
        forward_side: for an object the paper pushes *forward* and *backward* (an L),
            the object-frame side (``"front"``: the finger comes from -x; ``"back"``:
            from +x) of its forward pushes, which may tip it; ``None`` for objects
            without such sides.
        part_densities: the mass distribution: one density per part (kg/m^3, or any
            common unit: only their ratios count, ``mass`` is the total); ``None`` for a
            uniform density.
    """

    name: str
    parts: tuple[ConvexPart, ...]
    mass: float
    friction: float = 0.5
    finger_friction: float = 0.5
    restitution: float = 0.25
    rest_orientations: Mapping[str, tuple[float, ...]] = field(
        default_factory=lambda: {"default": _IDENTITY}
    )
    forward_side: str | None = None
    part_densities: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not self.parts:
            raise ValueError(f"object {self.name!r} has no convex parts")
        if self.part_densities is not None:
            checked = _checked_densities(self.name, self.part_densities, len(self.parts))
            object.__setattr__(self, "part_densities", checked)
        for label, value, upper in (
            ("mass", self.mass, np.inf),
            ("friction", self.friction, np.inf),
            ("finger_friction", self.finger_friction, np.inf),
            ("restitution", self.restitution, 1.0),
        ):
            if (
                not np.isfinite(value)
                or value < 0
                or value > upper
                or (label == "mass" and value == 0)
            ):
                raise ValueError(f"object {self.name!r}: {label}={value} is not physical")
        if self.forward_side not in (None, "front", "back"):
            raise ValueError(
                f"object {self.name!r}: forward_side={self.forward_side!r}; "
                "valid: 'front', 'back' or None"
            )
        if not self.rest_orientations:
            raise ValueError(f"object {self.name!r} needs at least one rest orientation")
        for key, quat in self.rest_orientations.items():
            q = np.asarray(quat, dtype=float)
            if q.shape != (4,) or abs(np.linalg.norm(q) - 1.0) > 1e-6:
                raise ValueError(
                    f"object {self.name!r}: rest orientation {key!r} is not a unit quaternion"
                )

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_parts(
        cls,
        name: str,
        parts: Sequence[npt.ArrayLike | ConvexPart],
        *,
        mass: float | None = None,
        density: float | Sequence[float] | None = None,
        **surface: object,
    ) -> ObjectSpec:
        """An object from convex parts given as point clouds (or :class:`ConvexPart`).

        The parts are moved so that the origin is the centre of their joint volume. Give
        exactly one of ``mass`` (kg, at uniform density) or ``density``: kg/m^3, one
        value, or one per part for a non-uniform object (its mass is their sum over the
        parts' volumes).
        """
        if (mass is None) == (density is None):
            raise ValueError("give exactly one of mass= or density=")
        convex = tuple(p if isinstance(p, ConvexPart) else ConvexPart.from_points(p) for p in parts)
        volume, centre, _ = mass_properties(convex)
        shift = np.eye(4)
        shift[:3, 3] = -centre
        centred = tuple(p.transformed(shift) for p in convex)
        part_densities = None
        if mass is None:
            assert density is not None  # exactly one of the two, checked above
            if np.ndim(density) == 0:
                mass = float(density) * volume  # type: ignore[arg-type]
            else:
                part_densities = _checked_densities(name, density, len(convex))  # type: ignore[arg-type]
                mass = mass_properties(convex, part_densities)[0]
        return cls(
            name=name,
            parts=centred,
            mass=float(mass),
            part_densities=part_densities,
            **surface,  # type: ignore[arg-type]
        )

    @classmethod
    def from_mesh(
        cls,
        path: str | Path,
        *,
        name: str | None = None,
        mass: float | None = None,
        density: float | None = None,
        scale: float = 1.0,
        parts: list[str | Path] | None = None,
        convexity_tolerance: float = 0.01,
        **surface: object,
    ) -> ObjectSpec:
        """Turn a user's mesh (OBJ, STL, PLY, ... in metres after ``scale``) into an object.

        Collision geometry: the given convex ``parts`` meshes if any; otherwise the mesh
        itself if it is convex (its volume within ``convexity_tolerance`` of its hull's);
        otherwise PyBullet's V-HACD convex decomposition. A concave object is never
        replaced by one convex hull.

        Args:
            path: the mesh file.
            name: object name; defaults to the file stem.
            mass: the mass in kg (exactly one of ``mass`` and ``density``).
            density: the uniform density in kg/m^3.
            scale: multiplies the vertex coordinates (e.g. 0.001 for millimetres).
            parts: optional mesh files of the convex parts, in the same frame.
            convexity_tolerance: relative volume gap under which the mesh counts as convex.
            **surface: ``friction``, ``finger_friction``, ``restitution``,
                ``rest_orientations``, ``forward_side``.
        """
        path = Path(path)
        mesh = load_mesh(path, scale)
        point_sets: Sequence[npt.ArrayLike]
        if parts:
            point_sets = [load_mesh(Path(p), scale).vertices for p in parts]
        elif is_convex(mesh, convexity_tolerance):
            point_sets = [mesh.vertices]
        else:
            point_sets = convex_parts(mesh)
        return cls.from_parts(name or path.stem, point_sets, mass=mass, density=density, **surface)

    # ----------------------------------------------------------------- derived geometry
    @cached_property
    def volume(self) -> float:
        """Volume in m^3."""
        return mass_properties(self.parts)[0]

    @cached_property
    def centre_of_mass(self) -> np.ndarray:
        """``(3,)`` the nominal centre of mass in the object frame (metres); zero at uniform density."""
        if self.part_densities is None:
            return np.zeros(3)
        return mass_properties(self.parts, self.part_densities)[1]

    @cached_property
    def inertia(self) -> np.ndarray:
        """``(3, 3)`` inertia tensor about :attr:`centre_of_mass`, object frame (kg m^2)."""
        weight, _, inertia = mass_properties(self.parts, self.part_densities)
        return inertia * (self.mass / weight)

    @cached_property
    def vertices(self) -> np.ndarray:
        """``(V, 3)`` all part vertices (metres, object frame)."""
        return np.concatenate([p.vertices for p in self.parts])

    @cached_property
    def half_extents(self) -> np.ndarray:
        """``(3,)`` half sizes of the axis-aligned bounding box in the object frame."""
        return 0.5 * (self.vertices.max(axis=0) - self.vertices.min(axis=0))

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """All parts as one triangle mesh (for display; internal faces are kept)."""
        mesh = trimesh.util.concatenate([p.to_trimesh() for p in self.parts])
        assert isinstance(mesh, trimesh.Trimesh)  # a list of meshes concatenates to one
        return mesh

    @property
    def default_orientation(self) -> str:
        """The name of the first rest orientation."""
        return next(iter(self.rest_orientations))

    def orientation(self, orientation: str | npt.ArrayLike | None = None) -> np.ndarray:
        """Resolve a rest-orientation name (or a quaternion) to a quaternion ``(4,)``."""
        if orientation is None:
            orientation = self.default_orientation
        if isinstance(orientation, str):
            if orientation not in self.rest_orientations:
                raise ValueError(
                    f"unknown orientation {orientation!r} for object {self.name!r}; "
                    f"valid: {sorted(self.rest_orientations)} or a quaternion [x, y, z, w]"
                )
            return np.asarray(self.rest_orientations[orientation], dtype=np.float64)
        q = np.asarray(orientation, dtype=np.float64)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1) > 1e-6:
            raise ValueError(
                f"orientation must be a rest-orientation name or a unit quaternion, got {q}"
            )
        return q

    def rest_pose(
        self,
        orientation: str | npt.ArrayLike | None = None,
        *,
        xy: npt.ArrayLike = (0.0, 0.0),
        yaw: float = 0.0,
    ) -> np.ndarray:
        """The pose ``(7,)`` resting on the flat table ``z = 0`` at ``xy`` with extra ``yaw``."""
        rot = Rotation.from_euler("z", yaw) * Rotation.from_quat(self.orientation(orientation))
        lowest = (self.vertices @ rot.as_matrix().T)[:, 2].min()
        x, y = np.asarray(xy, dtype=np.float64)
        return np.array([x, y, -lowest, *rot.as_quat()])

    def sample_points(
        self, n: int, *, seed: int | np.random.Generator = 0, surface_fraction: float = 0.5
    ) -> np.ndarray:
        """``(n, 3)`` points rigidly attached to the object, on its surface and in its volume.

        Surface points are area-uniform on the outer boundary (internal faces where parts
        touch are excluded); volume points are uniform in the solid. Seeded.
        """
        rng = np.random.default_rng(seed)
        n_surface = round(n * surface_fraction)
        return np.concatenate(
            [
                surface_points(self.parts, self.mesh, n_surface, rng),
                volume_points(self.parts, n - n_surface, rng),
            ]
        )

    # ----------------------------------------------------------------- storage
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays (for HDF5 or ``.npz``) that :meth:`from_arrays` turns back into this object."""
        meta = {
            "name": self.name,
            "mass": self.mass,
            "friction": self.friction,
            "finger_friction": self.finger_friction,
            "restitution": self.restitution,
            "rest_orientations": {
                k: list(map(float, v)) for k, v in self.rest_orientations.items()
            },
            "n_parts": len(self.parts),
        }
        # absent unless set: the files of the other objects stay as they were
        if self.forward_side is not None:
            meta["forward_side"] = self.forward_side
        if self.part_densities is not None:
            meta["part_densities"] = list(self.part_densities)
        arrays = {"meta": np.array(json.dumps(meta))}
        for i, part in enumerate(self.parts):
            arrays[f"part{i}"] = part.vertices.copy()
        return arrays

    def digest(self) -> str:
        """A short hash of what :meth:`to_arrays` stores: the same for the same object."""
        h = hashlib.sha256()
        for key, value in sorted(self.to_arrays().items()):
            h.update(key.encode())
            h.update(np.ascontiguousarray(value).tobytes())
        return h.hexdigest()[:16]

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> ObjectSpec:
        """The object saved by :meth:`to_arrays`."""
        try:
            raw = np.asarray(arrays["meta"])[()]
            meta = json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
            parts = tuple(
                ConvexPart.from_points(np.asarray(arrays[f"part{i}"]))
                for i in range(meta["n_parts"])
            )
            return cls(
                name=meta["name"],
                parts=parts,
                mass=meta["mass"],
                friction=meta["friction"],
                finger_friction=meta["finger_friction"],
                restitution=meta["restitution"],
                rest_orientations=dict({k: tuple(v) for k, v in meta["rest_orientations"].items()}),
                forward_side=meta.get("forward_side"),
                part_densities=(
                    None if meta.get("part_densities") is None else tuple(meta["part_densities"])
                ),
            )
        except (KeyError, TypeError, json.JSONDecodeError) as exc:
            raise ValueError(
                f"stored object description is incomplete or corrupted: {exc!r}"
            ) from exc

    def __repr__(self) -> str:
        return (
            f"ObjectSpec(name={self.name!r}, parts={len(self.parts)}, mass={self.mass:.3f} kg, "
            f"friction={self.friction}, finger_friction={self.finger_friction}, "
            f"restitution={self.restitution}"
            + (f", forward_side={self.forward_side!r})" if self.forward_side else ")")
        )


# --------------------------------------------------------------------- the library
def _checked_densities(name: str, densities: Sequence[float], n_parts: int) -> tuple[float, ...]:
    values = np.asarray(densities, dtype=np.float64)
    if values.shape != (n_parts,) or not (np.all(np.isfinite(values)) and np.all(values > 0)):
        raise ValueError(
            f"object {name!r}: part_densities={tuple(densities)} must be {n_parts} "
            "positive finite numbers, one per part"
        )
    return tuple(float(d) for d in values)


def _polyflap() -> ObjectSpec:
    # The paper's polyflap: two 70 x 70 mm plates, 4 mm thick, at 90 degrees; an L in the
    # x-z plane, 70 mm deep along y. Each plate's outer face is a full 70 x 70 mm square
    # and the two meet in a 45-degree mitre, so the plates are congruent convex prisms and
    # the L's outer dimensions are 70 x 70 x 70 mm (square-ended plates would make one of
    # them 74 mm). As the L-flap: the upright plate at the low-x end, the base plate on the
    # table along +x. A "back" push (-x) comes over the base onto the upright's inner face:
    # the paper's forward push, which may turn the L on its corner (the base plate lifting)
    # or slide it. A "front" push meets the upright's outer face and presses the base into
    # the table: the backward push, which cannot tip it.
    # Its surface parameters and mass distribution make forward pushes tip it or slide it,
    # as the paper's did: the table friction of 0.5 is the paper's simulation's, the finger
    # friction 0.75, and the base plate is a denser board (900 kg/m^3) than the upright
    # (400 kg/m^3), which puts the centre of mass 6.5 mm nearer the base's free end and
    # 6.5 mm lower than the centre of the volume. About half of the forward pushes tip it
    # in the ideal world and 30% in the realistic one (design notes, "The polyflap's two
    # sides").
    # "tent" turns it 135 degrees about y, ridge up: both plates at 45 degrees, standing
    # on the inner edges of their square free ends (the former upright on the +x side).
    # In the tent a finger friction of 0.5 wedges the 45-degree plate against the table
    # and the finger sinks in; push the tent with finger_friction=0.25
    # (dataclasses.replace).
    side, thick = 0.070, 0.004
    upright = prism_points([(0.0, 0.0), (thick, thick), (thick, side), (0.0, side)], side)
    base = prism_points([(0.0, 0.0), (side, 0.0), (side, thick), (thick, thick)], side)
    tent = tuple(Rotation.from_euler("y", 135, degrees=True).as_quat())
    return ObjectSpec.from_parts(
        "polyflap",
        [upright, base],
        density=(400.0, 900.0),
        friction=0.5,
        finger_friction=0.75,
        restitution=0.25,
        rest_orientations={"L": _IDENTITY, "tent": tent},
        forward_side="back",
    )


def _box() -> ObjectSpec:
    # 60 (x, the push direction) x 80 (y) x 120 (z) mm: tall enough to topple.
    return ObjectSpec.from_parts(
        "box",
        [box_points((-0.03, -0.04, 0.0), (0.03, 0.04, 0.12))],
        mass=0.2,
        friction=0.3125,
        finger_friction=0.5,
        restitution=0.1875,
    )


def _cylinder_object() -> ObjectSpec:
    # Radius 40 mm, height 100 mm, axis z; "side" lies it down with the axis along y.
    side = tuple(Rotation.from_euler("x", 90, degrees=True).as_quat())
    return ObjectSpec.from_parts(
        "cylinder",
        [cylinder_points(0.04, 0.10)],
        mass=0.15,
        friction=0.3125,
        finger_friction=0.5,
        restitution=0.25,
        rest_orientations={"upright": _IDENTITY, "side": side},
    )


def _lflap() -> ObjectSpec:
    # An L in the x-z plane, 70 mm deep along y: a 100 mm base flap on the table
    # (x from 0 to 0.1) and a 70 mm upright flap on its x = 0 edge; 4 mm thick. As the
    # polyflap's, its forward pushes come from +x, over the base, onto the upright.
    thick, depth = 0.004, 0.070
    upright = prism_points([(0.0, 0.0), (thick, 0.0), (thick, 0.070), (0.0, 0.070)], depth)
    base = prism_points([(thick, 0.0), (0.100, 0.0), (0.100, thick), (thick, thick)], depth)
    return ObjectSpec.from_parts(
        "lflap",
        [upright, base],
        density=1000.0,
        friction=0.5,
        finger_friction=0.5,
        restitution=0.25,
        forward_side="back",
    )


def _double_cylinder() -> ObjectSpec:
    # Two upright cylinders, radius 30 mm, height 100 mm, axes 60 mm apart along y.
    return ObjectSpec.from_parts(
        "double_cylinder",
        [cylinder_points(0.03, 0.10, (0.0, -0.03)), cylinder_points(0.03, 0.10, (0.0, 0.03))],
        mass=0.18,
        friction=0.3125,
        finger_friction=0.5,
        restitution=0.25,
    )


_BUILDERS: dict[str, Callable[[], ObjectSpec]] = {
    "polyflap": _polyflap,
    "box": _box,
    "cylinder": _cylinder_object,
    "lflap": _lflap,
    "double_cylinder": _double_cylinder,
}
LIBRARY_NAMES: tuple[str, ...] = tuple(_BUILDERS)
_CACHE: dict[str, ObjectSpec] = {}


def names() -> tuple[str, ...]:
    """Names of the library objects."""
    return LIBRARY_NAMES


def get(name: str) -> ObjectSpec:
    """A library object by name (built once, then shared: it is immutable)."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown object {name!r}; valid: {list(LIBRARY_NAMES)}")
    if name not in _CACHE:
        _CACHE[name] = _BUILDERS[name]()
    return _CACHE[name]
