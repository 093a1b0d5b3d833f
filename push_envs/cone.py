"""Random cone pushes, as the paper's Section 9.2 and Fig. 9.

A push is a straight finger line toward the object:

1. a nominal direction ``d0``: the object's +x axis (projected on the table) for
   ``side="front"`` (the finger comes from the object's -x side), -x for ``"back"``;
   ``"forward"`` and ``"backward"`` name the paper's sides of an L (the polyflap, the
   L-flap; :attr:`~push_envs.objects.ObjectSpec.forward_side`): forward pushes may tip
   it, backward ones press its base into the table;
2. a target point uniform over the object's silhouette in the vertical plane through
   the object's centre perpendicular to ``d0`` (the part of the object's vertical face cut
   by the plane), restricted to heights the finger tip can reach above the ground, so every
   region of the face is equally likely to be pushed and both sliding (low) and tipping
   (high) occur;
3. the line through the target is turned about the vertical by a uniform angle within
   +/- ``perturbation`` (10 degrees): the pushes fill a cone of 20 degrees;
4. the finger starts ``clearance`` behind the first point of the object on that line (out
   of contact), travels ``length`` ~ U(20, 30) cm at constant speed, and is still for
   ``n_still`` steps (1 s at 15 Hz) at both ends; 150 steps in all.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from push_envs.geometry import clip_line, signed_distance_lower_bound
from push_envs.objects import LIBRARY_NAMES, ObjectSpec, get
from push_envs.scene import FINGER_TIP_RADIUS
from push_envs.terrain import Terrain

__all__ = ["PUSH_SIDES", "ConePush", "default_side", "object_side", "sample_cone_push"]

PUSH_SIDES = ("front", "back", "any", "forward", "backward")
"""The ``push_side`` values: object-frame sides, either at random, or the paper's sides."""
_OPPOSITE = {"front": "back", "back": "front"}


def default_side(obj: ObjectSpec) -> str:
    """The ``push_side`` of the envs' pushes of ``obj`` by default: the paper's pushes.

    ``"forward"`` for an object with a forward side (an L), ``"front"`` for the others.
    """
    return "front" if obj.forward_side is None else "forward"


def object_side(obj: ObjectSpec, side: str) -> str:
    """The object-frame side (``"front"``, ``"back"`` or ``"any"``) that ``side`` names.

    Raises:
        ValueError: ``side`` is not one of :data:`PUSH_SIDES`, or it is ``"forward"`` or
            ``"backward"`` for an object without a forward side.
    """
    if side not in PUSH_SIDES:
        raise ValueError(f"unknown push_side {side!r}; valid: {list(PUSH_SIDES)}")
    if side not in ("forward", "backward"):
        return side
    if obj.forward_side is None:
        having = [n for n in LIBRARY_NAMES if get(n).forward_side is not None]
        raise ValueError(
            f"push_side {side!r}: object {obj.name!r} has no forward side; objects that "
            f"have one: {having} ('front' and 'back' name the object-frame sides)"
        )
    return obj.forward_side if side == "forward" else _OPPOSITE[obj.forward_side]


@dataclass(frozen=True, eq=False)
class ConePush:
    """One planned straight-line push in frame O (metres).

    Attributes:
        side: ``"front"`` or ``"back"``, the object-frame side.
        start: ``(3,)`` finger tip centre at the start.
        direction: ``(3,)`` unit horizontal push direction.
        length: travelled distance (metres).
        target: ``(3,)`` the sampled target point on the silhouette plane.
        perturbation: angle between the push and the nominal direction (radians).
        n_steps: number of control steps (the trajectory has ``n_steps + 1`` poses).
        n_still: still steps at each end.
    """

    side: str
    start: np.ndarray
    direction: np.ndarray
    length: float
    target: np.ndarray
    perturbation: float
    n_steps: int = 150
    n_still: int = 15

    @property
    def n_moving(self) -> int:
        """Control steps in which the finger moves (all but the still ones at both ends)."""
        return self.n_steps - 2 * self.n_still

    @cached_property
    def finger_positions(self) -> np.ndarray:
        """``(n_steps + 1, 3)`` planned finger tip positions at 15 Hz."""
        t = np.arange(self.n_steps + 1)
        s = np.clip((t - self.n_still) / self.n_moving, 0.0, 1.0)
        return self.start + (self.length * s)[:, None] * self.direction

    @cached_property
    def actions(self) -> np.ndarray:
        """``(n_steps, 3)`` finger displacements per step (the env's actions)."""
        return np.diff(self.finger_positions, axis=0)

    def to_dict(self) -> dict[str, object]:
        """Plain values (JSON- and HDF5-attribute-friendly)."""
        return {
            "side": self.side,
            "start": self.start.tolist(),
            "direction": self.direction.tolist(),
            "length": float(self.length),
            "target": self.target.tolist(),
            "perturbation": float(self.perturbation),
            "n_steps": int(self.n_steps),
            "n_still": int(self.n_still),
        }

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> ConePush:
        """The push that :meth:`to_dict` described."""
        return cls(
            side=str(d["side"]),
            start=np.asarray(d["start"], dtype=np.float64),
            direction=np.asarray(d["direction"], dtype=np.float64),
            length=float(d["length"]),  # type: ignore[arg-type]
            target=np.asarray(d["target"], dtype=np.float64),
            perturbation=float(d["perturbation"]),  # type: ignore[arg-type]
            n_steps=int(d["n_steps"]),  # type: ignore[call-overload]
            n_still=int(d["n_still"]),  # type: ignore[call-overload]
        )


def sample_cone_push(
    obj: ObjectSpec,
    object_pose: npt.ArrayLike,
    rng: np.random.Generator,
    *,
    side: str = "front",
    terrain: Terrain | None = None,
    tip_radius: float = FINGER_TIP_RADIUS,
    perturbation_deg: float = 10.0,
    length_range: tuple[float, float] = (0.20, 0.30),
    clearance: float = 0.02,
    min_height_margin: float = 0.005,
    n_steps: int = 150,
    n_still: int = 15,
) -> ConePush:
    """Draw one cone push of ``obj`` resting at ``object_pose`` ``(7,)``.

    Args:
        obj: the pushed object.
        object_pose: its pose in frame O.
        rng: the only source of randomness (``env.np_random`` in the environments).
        side: ``"front"``, ``"back"``, ``"any"`` (each with probability 1/2),
            ``"forward"`` or ``"backward"`` (:func:`object_side`).
        terrain: the ground under the object (for the lowest reachable height).
        tip_radius: finger tip radius (metres); the tip centre stays this much plus
            ``min_height_margin`` above the ground.
        perturbation_deg: half-angle of the cone of push directions.
        length_range: uniform range of the travelled distance (metres).
        clearance: gap between the finger tip and the object at the start (metres).
        min_height_margin: extra height (metres) of the tip surface above the ground.
        n_steps: control steps of the trajectory (150: 10 s at 15 Hz).
        n_still: still steps at each end of it.
    """
    side = object_side(obj, side)
    if side == "any":
        side = "front" if rng.random() < 0.5 else "back"
    terrain = terrain or Terrain("flat")
    pose = np.asarray(object_pose, dtype=np.float64)
    rotation = Rotation.from_quat(pose[3:])
    centre = pose[:3]

    # the heading frame: nominal push direction d0 and the lateral axis, both horizontal
    heading = rotation.apply([1.0, 0.0, 0.0])
    heading[2] = 0.0
    if np.linalg.norm(heading) < 1e-6:  # object x axis vertical: fall back to its y axis
        heading = rotation.apply([0.0, 1.0, 0.0])
        heading[2] = 0.0
    d0 = heading / np.linalg.norm(heading) * (1.0 if side == "front" else -1.0)
    lateral = np.cross([0.0, 0.0, 1.0], d0)

    world_vertices = rotation.apply(obj.vertices) + centre
    u = (world_vertices - centre) @ lateral
    ground = float(terrain.height(centre[:2]))
    z_lo = ground + tip_radius + min_height_margin
    z_hi = world_vertices[:, 2].max()
    if z_hi <= z_lo:
        raise ValueError(
            f"object {obj.name!r} is too low to be pushed by a {tip_radius} m finger tip"
        )

    def hits(origins: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whether lines hit the object and the first hit parameter, in frame O."""
        local_o = rotation.inv().apply(origins - centre)
        local_d = rotation.inv().apply(np.tile(direction, (len(origins), 1)))
        first = np.full(len(origins), np.inf)
        for part in obj.parts:
            t_in, t_out = clip_line(part, local_o, local_d)
            first = np.where(t_in <= t_out, np.minimum(first, t_in), first)
        return np.isfinite(first), first

    # rejection sampling over the silhouette: uniform in area
    target = None
    for _ in range(1000):
        cand_u = rng.uniform(u.min(), u.max(), size=64)
        cand_z = rng.uniform(z_lo, z_hi, size=64)
        origins = centre + cand_u[:, None] * lateral
        origins[:, 2] = cand_z
        hit, _ = hits(origins, d0)
        if hit.any():
            target = origins[np.argmax(hit)]
            break
    if target is None:
        raise ValueError(f"could not find a pushable face on object {obj.name!r}")

    angle = rng.uniform(-np.radians(perturbation_deg), np.radians(perturbation_deg))
    direction = Rotation.from_euler("z", angle).apply(d0)
    length = rng.uniform(*length_range)

    hit, first = hits(target[None], direction)
    entry = first[0] if hit[0] else 0.0
    start = target + direction * (entry - tip_radius - clearance)
    # a grazing line can meet the object's side before its face: back off until free
    local_parts = obj.parts
    for _ in range(20):
        local_start = rotation.inv().apply(start - centre)
        if (
            signed_distance_lower_bound(local_parts, local_start[None])[0]
            > tip_radius + 0.5 * clearance
        ):
            break
        start = start - direction * clearance
    return ConePush(
        side=side,
        start=start,
        direction=direction,
        length=float(length),
        target=target,
        perturbation=float(angle),
        n_steps=n_steps,
        n_still=n_still,
    )
