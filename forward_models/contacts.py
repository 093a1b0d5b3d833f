"""The information sets G, A and E of Kopicki et al. (Section 6, Fig. 5, Table 1).

Every quantity is a rigid transform (a pose ``(..., 7)``) expressed in the frame of the
body it is about (eq. 1), so what is learned does not depend on where the push happens.

G (global), the quasi-static f_qs of eq. 3
    inputs  ``T^{A_t,A_t+1}``, ``T^{A_t,B_t}``, ``T^{B_t,O}``;  output ``T^{B_t,B_t+1}``.
    In the object's heading frame (``global_frame="heading"``, the default on flat
    ground) the finger frame takes the heading axes of ``B_t`` and ``T^{B_t,O}`` becomes
    ``T^{H_t,B_t}``: ``H_t`` is ``B_t`` dropped onto the table and turned to its heading,
    so what is left of the object's own pose is its height and tilt.

A (agent-object contact)
    local frames at the closest points of finger and object at time ``t``, computed from
    the object's geometry at its current (possibly predicted) pose;
    inputs ``T^{A^L_t,A^L_t+1}``, ``T^{A^L_t,B^L_t}``;  output ``T^{B^L_t,B^L_t+1}``.

E (object-environment contacts), for each of N points ``B^Sk`` on the object
    input ``T^{E^Sk_t,B^Sk_t}``;  output ``T^{B^Sk_t,B^Sk_t+1}``.

Local frames move rigidly with their body during a step (``B^L_t+1`` is ``B^L_t`` carried
by the object's motion, ``A^L_t+1`` by the finger's), so every factor's output is the
object's motion seen from that factor's frame: ``y_f = F^{-1} y_G F`` for the frame ``F``
of the factor in the object frame, the similarity transform of eq. 1.

Design choices, one line each (the reasoning and figures are in docs/design-notes.md, in
the section named in brackets):

- ``B^L`` and ``A^L``: z along the object's outward surface normal at the contact, x along
  the face's "up" (the world vertical projected on the tangent plane; the object's x axis
  on a horizontal face), ``A^L`` with ``B^L``'s orientation on the finger sphere, so a face
  is described by its normal and tilt, which transfers between objects ["Contact frames:
  surface normal and face up"];
- ``E^Sk``: at the nearest ground point, z along the ground normal, x along the object's
  heading (the twist about the vertical, continuous while the object tips), ``B^Sk`` with
  the object's orientation, so ``T^{E,B}`` holds the point's height and tilt but not its
  heading ["Contact frames: swing-twist heading"];
- x_G in the heading frame (beyond the paper, ``global_frame``): on flat ground a push
  does not depend on where the object stands or which way it faces, so the same push
  relative to the object gives the same input wherever it happens; the literal eq. 3
  input (``"world"``) keeps the absolute position and heading, and is the default on
  uneven ground, where they say what the ground under the object is ["Global input in
  the heading frame"];
- the environment points ``B^Sk`` are chosen from the geometry (the paper fixed them by
  hand), by :func:`env_points`, so the same rule places them on a novel object;
- applicability (the dynamic product of Fig. 7): the agent expert is on while the finger
  surface is within ``agent_distance`` of the object, an environment expert while its
  point is within ``env_distance`` of the ground;
- penetration (``ContactConfig.carry_penetration``, beyond the paper): a finger inside a
  lagging predicted object is read as a finger at the surface moving that much further
  in, so the agent expert predicts the object catching up instead of falling outside its
  data; LWPR, whose agent input is the gap alone, does not use it ["Contact penetration
  read kinematically"].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from push_envs.geometry import closest_points, contains
from push_envs.motions import body_motion
from push_envs.objects import ObjectSpec
from push_envs.poses import compose, inverse, relative
from push_envs.scene import FINGER_TIP_RADIUS
from push_envs.terrain import Terrain, get_terrain
from push_envs.validation import check_choice, check_scalar

__all__ = [
    "GLOBAL_FRAMES",
    "INFO_SETS",
    "ContactConfig",
    "StepInformation",
    "agent_local_frames",
    "env_points",
    "heading_global_inputs",
    "shared_env_points",
    "step_information",
]

INFO_SETS = ("G", "GA", "GAE")
GLOBAL_FRAMES = ("auto", "heading", "world")


@dataclass(frozen=True)
class ContactConfig:
    """Parameters of the contact information.

    Attributes:
        n_env_points: number N of environment points on the object.
        agent_distance: the agent expert applies while the finger surface is closer than
            this to the object (metres).
        env_distance: an environment expert applies while its point is closer than this to
            the ground (metres).
        tip_radius: finger tip radius (metres).
        carry_penetration: read a finger that is inside the object (a predicted pose that
            lags the finger) as a finger at the surface whose motion this step goes that
            much further into it (see the module docstring); ``False`` keeps the raw
            transforms.
        global_frame: the frame of the global input x_G: ``"heading"`` (the object's
            heading frame: invariant to where the object stands and which way it faces),
            ``"world"`` (eq. 3 literally, frame O), or ``"auto"`` (heading on flat
            ground, world on uneven ground).
    """

    n_env_points: int = 8
    agent_distance: float = 0.02
    env_distance: float = 0.01
    tip_radius: float = FINGER_TIP_RADIUS
    carry_penetration: bool = True
    global_frame: str = "auto"

    def __post_init__(self) -> None:
        check_choice(self.global_frame, "global_frame", GLOBAL_FRAMES)
        check_scalar(self.n_env_points, "n_env_points", int, min_val=1)
        for name in ("agent_distance", "env_distance", "tip_radius"):
            check_scalar(
                getattr(self, name), name, float, min_val=0.0, include_boundaries="neither"
            )


class StepInformation(NamedTuple):
    """The transforms of one or many steps ``(...)``; every field is a pose array.

    ``global_x`` ``(..., 3, 7)``: ``T^{A_t,A_t+1}``, ``T^{A_t,B_t}``, ``T^{B_t,O}``.
    ``agent_x`` ``(..., 2, 7)``: ``T^{A^L_t,A^L_t+1}``, ``T^{A^L_t,B^L_t}``.
    ``env_x`` ``(..., N, 7)``: ``T^{E^Sk_t,B^Sk_t}``.
    ``agent_frame`` ``(..., 7)`` and ``env_frames`` ``(N, 7)``: the local frames ``B^L``
    and ``B^Sk`` in the object frame, which turn the object motion into each factor's
    output (``y_f = F^{-1} y_G F``).
    ``agent_on`` ``(...)`` and ``env_on`` ``(..., N)``: applicability flags.
    ``finger_distance`` ``(...)``: finger surface to object distance (negative inside).
    """

    global_x: NDArray[np.float64]
    agent_x: NDArray[np.float64]
    env_x: NDArray[np.float64]
    agent_frame: NDArray[np.float64]
    env_frames: NDArray[np.float64]
    agent_on: NDArray[np.bool_]
    env_on: NDArray[np.bool_]
    finger_distance: NDArray[np.float64]


# --------------------------------------------------------------------- geometry helpers
def _frames_from_axes(
    origin: np.ndarray, z_axis: np.ndarray, x_hint: np.ndarray, x_fallback: np.ndarray
) -> np.ndarray:
    """Poses ``(..., 7)`` with z along ``z_axis`` and x along ``x_hint`` projected on its plane.

    Where the hint is (nearly) along z, ``x_fallback`` is projected instead, and where both
    are, the coordinate axis most orthogonal to z. Compiled
    (:func:`push_envs._poses_jit.frames_from_axes_rows`, bit for bit the same);
    :func:`_frames_from_axes_reference` is its numpy twin, and takes the batches the
    kernel leaves (a degenerate axis, which scipy's ``from_matrix`` would orthogonalise).
    """
    from push_envs._poses_jit import frames_from_axes_rows

    z = np.asarray(z_axis, dtype=np.float64)
    o, zs, hint, fallback = (_rows3(v, z.shape) for v in (origin, z, x_hint, x_fallback))
    out = np.empty((zs.shape[0], 7))
    if out.shape[0] == 0 or frames_from_axes_rows(o, zs, hint, fallback, out) >= 0:
        return _frames_from_axes_reference(origin, z_axis, x_hint, x_fallback)
    return out.reshape(*z.shape[:-1], 7)


def _rows3(vectors: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """``vectors`` as rows ``(M, 3)`` of the batch ``shape``, or one row for a single vector."""
    v = np.asarray(vectors, dtype=np.float64)
    if v.shape == shape or v.shape == (3,):
        return v.reshape(-1, 3)
    return np.broadcast_to(v, shape).reshape(-1, 3)


def _frames_from_axes_reference(
    origin: np.ndarray, z_axis: np.ndarray, x_hint: np.ndarray, x_fallback: np.ndarray
) -> np.ndarray:
    """:func:`_frames_from_axes` with numpy and scipy, the slow twin of the kernel."""
    z = z_axis / np.linalg.norm(z_axis, axis=-1, keepdims=True)
    last_resort = np.eye(3)[np.argmin(np.abs(z), axis=-1)]
    x = np.zeros_like(z)
    done = np.zeros(z.shape[:-1], dtype=bool)
    for candidate in (x_hint, x_fallback, last_resort):
        c = np.broadcast_to(candidate, z.shape)
        proj = c - np.sum(c * z, axis=-1, keepdims=True) * z
        ok = ~done & (np.linalg.norm(proj, axis=-1) > 0.3)
        x[ok] = proj[ok]
        done |= ok
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    matrices = np.stack([x, y, z], axis=-1)  # columns are the frame axes
    quats = Rotation.from_matrix(matrices.reshape(-1, 3, 3)).as_quat().reshape(*z.shape[:-1], 4)
    return np.concatenate([np.broadcast_to(origin, z.shape), quats], axis=-1)


def env_points(obj: ObjectSpec, n: int) -> NDArray[np.float64]:
    """``(n, 3)`` environment-contact points on ``obj`` (object frame), chosen automatically.

    Candidates are the convex parts' corners that lie on the object's outer boundary;
    farthest-point sampling from the lowest candidate spreads ``n`` of them (with fewer
    candidates than ``n``, edge midpoints are added).
    """
    corners = np.unique(np.round(obj.vertices, 9), axis=0)
    nudged = corners + 1e-6 * np.sign(corners)  # a shared corner lies inside a neighbour
    outer = corners[~contains(obj.parts, nudged)] if len(obj.parts) > 1 else corners
    candidates = outer if len(outer) >= n else corners
    if len(candidates) < n:
        edges = [
            (p.vertices[f[i]] + p.vertices[f[(i + 1) % 3]]) / 2
            for p in obj.parts
            for f in p.faces
            for i in range(3)
        ]
        candidates = np.unique(np.round(np.concatenate([candidates, edges]), 9), axis=0)
    if len(candidates) < n:
        raise ValueError(
            f"object {obj.name!r} has only {len(candidates)} candidate points, asked for {n}"
        )
    chosen = [int(np.argmin(candidates[:, 2] + 1e-9 * np.arange(len(candidates))))]
    dist = np.linalg.norm(candidates - candidates[chosen[0]], axis=1)
    while len(chosen) < n:
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(candidates - candidates[nxt], axis=1))
    return candidates[chosen].copy()


_ENV_POINTS: dict[tuple[int, int], tuple[ObjectSpec, NDArray[np.float64]]] = {}
_ENV_POINTS_KEPT = 32  # objects remembered (a process predicts for a handful)


def shared_env_points(obj: ObjectSpec, n: int) -> NDArray[np.float64]:
    """:func:`env_points` of ``obj``, computed once per object and ``n`` (read-only ``(n, 3)``).

    Predictors ask for the points of the object at every rollout step; the memo lives
    here, outside any model, so that predicting leaves the model unchanged. An entry is
    keyed by the object's identity and holds the object, so it is never another's.
    """
    key = (id(obj), n)
    hit = _ENV_POINTS.get(key)
    if hit is None or hit[0] is not obj:
        points = env_points(obj, n)
        points.setflags(write=False)
        if len(_ENV_POINTS) >= _ENV_POINTS_KEPT:
            _ENV_POINTS.clear()
        hit = (obj, points)
        _ENV_POINTS[key] = hit
    return hit[1]


def agent_local_frames(
    obj: ObjectSpec, object_pose: ArrayLike, finger_pose: ArrayLike, tip_radius: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The contact frame ``B^L`` in the object frame and the finger-surface distance.

    Args:
        obj: the object.
        object_pose: ``(..., 7)`` object poses ``B_t``.
        finger_pose: ``(..., 7)`` finger poses ``A_t`` (the tip-sphere centre).
        tip_radius: finger tip radius (metres).

    Returns:
        ``(frames (..., 7), distance (...))``: ``B^L`` as a pose in the object frame, and
        the distance from the finger sphere to the object surface (negative inside).
    """
    b = np.asarray(object_pose, dtype=np.float64)
    a = np.asarray(finger_pose, dtype=np.float64)
    shape = np.broadcast_shapes(b.shape[:-1], a.shape[:-1])
    b, a = (v if v.shape[:-1] == shape else np.broadcast_to(v, (*shape, 7)) for v in (b, a))
    point, distance, normal = closest_points(obj.parts, relative(b, a)[..., :3])
    world_up = _rotate_z(b[..., 3:], inverse=True)
    frames = _frames_from_axes(point, normal, world_up, np.array([1.0, 0.0, 0.0]))
    return frames, distance - tip_radius


def step_information(
    obj: ObjectSpec,
    object_pose: ArrayLike,
    finger_pose: ArrayLike,
    finger_next: ArrayLike,
    *,
    info: str = "GAE",
    config: ContactConfig | None = None,
    terrain: Terrain | str = "flat",
    points: NDArray[np.float64] | None = None,
) -> StepInformation:
    """The input transforms and frames of steps ``t -> t+1`` (batched over ``...``).

    Args:
        obj: the object (its geometry places the contact frames).
        object_pose: ``(..., 7)`` ``B_t`` (observed or predicted).
        finger_pose: ``(..., 7)`` ``A_t``.
        finger_next: ``(..., 7)`` ``A_t+1`` (the planned finger motion).
        info: ``"G"``, ``"GA"`` or ``"GAE"``; unused sets are returned empty.
        config: contact parameters.
        terrain: the ground.
        points: precomputed :func:`env_points` ``(N, 3)`` (else ``config``'s, memoised per
            object by :func:`shared_env_points`).
    """
    if info not in INFO_SETS:
        raise ValueError(f"unknown information set {info!r}; valid: {list(INFO_SETS)}")
    config = config or ContactConfig()
    terrain = get_terrain(terrain)
    b = np.asarray(object_pose, dtype=np.float64)
    a = np.asarray(finger_pose, dtype=np.float64)
    a1 = np.asarray(finger_next, dtype=np.float64)
    shape = np.broadcast_shapes(b.shape[:-1], a.shape[:-1], a1.shape[:-1])
    b, a, a1 = (v if v.shape[:-1] == shape else np.broadcast_to(v, (*shape, 7)) for v in (b, a, a1))
    origin = np.array([0, 0, 0, 0, 0, 0, 1.0])

    frame = config.global_frame
    if frame == "auto":
        frame = "heading" if terrain.is_flat else "world"
    if frame == "heading":
        global_x = heading_global_inputs(b, a, a1)
    else:
        global_x = np.stack([body_motion(a, a1), relative(a, b), relative(b, origin)], axis=-2)

    empty_agent = np.zeros((*shape, 0, 7))
    agent_frame = np.broadcast_to(origin, (*shape, 7)).copy()
    agent_on = np.zeros(shape, dtype=bool)
    finger_distance = np.full(shape, np.nan)
    agent_x = empty_agent
    if "A" in info:
        agent_frame, finger_distance = agent_local_frames(obj, b, a, config.tip_radius)
        bl = compose(b, agent_frame)  # B^L_t in frame O
        # A^L_t: on the finger sphere, facing the object along the inward normal, same axes
        normal_world = _rotate_z(bl[..., 3:])
        al = bl.copy()
        al[..., :3] = a[..., :3] - config.tip_radius * normal_world
        al1 = compose(a1, relative(a, al))  # carried rigidly by the finger's motion
        agent_x = np.stack([body_motion(al, al1), relative(al, bl)], axis=-2)
        if config.carry_penetration:
            agent_x = _carry_penetration(agent_x)
        agent_on = finger_distance < config.agent_distance

    env_x = np.zeros((*shape, 0, 7))
    env_frames = np.zeros((0, 7))
    env_on = np.zeros((*shape, 0), dtype=bool)
    if "E" in info:
        pts = shared_env_points(obj, config.n_env_points) if points is None else np.asarray(points)
        env_frames = np.concatenate([pts, np.tile([0.0, 0, 0, 1], (len(pts), 1))], axis=1)
        bs = compose(b[..., None, :], env_frames)  # (..., N, 7) B^Sk_t in frame O
        ground = terrain.nearest_points(bs[..., :3])
        ground_normal = terrain.normal(ground[..., :2])
        heading = _heading(b[..., 3:])[..., None, :]
        es = _frames_from_axes(
            ground,
            ground_normal,
            np.broadcast_to(heading, ground.shape),
            np.broadcast_to(np.cross([0.0, 0.0, 1.0], heading), ground.shape),
        )
        env_x = relative(es, bs)
        height = np.sum((bs[..., :3] - ground) * ground_normal, axis=-1)
        env_on = height < config.env_distance
    return StepInformation(
        global_x, agent_x, env_x, agent_frame, env_frames, agent_on, env_on, finger_distance
    )


def heading_global_inputs(
    object_pose: NDArray[np.float64],
    finger_pose: NDArray[np.float64],
    finger_next: NDArray[np.float64],
) -> NDArray[np.float64]:
    """x_G ``(..., 3, 7)`` in the object's heading frame, for poses ``(..., 7)``.

    ``H_t`` is the object frame ``B_t`` moved onto the table plane (z = 0) and turned to
    its heading (the twist of its rotation about the vertical), and ``A'`` is the finger
    frame with ``H_t``'s axes (the finger is a sphere: its own axes carry nothing). The
    three transforms are ``T^{A'_t,A'_t+1}`` (the finger's motion in the heading axes),
    ``T^{A'_t,B_t}`` (where the object is from the finger, in the heading axes, and its
    tilt) and ``T^{H_t,B_t}`` (height ``(0, 0, z)`` and tilt): a planar translation or a
    turn about the vertical of the whole scene leaves all three unchanged. Compiled
    (:func:`push_envs._poses_jit.heading_inputs_rows`, bit for bit the same) for two or
    more steps; :func:`_heading_global_inputs_reference` is its numpy twin.
    """
    from push_envs._poses_jit import heading_inputs_rows, layout

    b, a, a1 = object_pose, finger_pose, finger_next
    flat = b.reshape(-1, 7)  # for other layouts the twin's relative sums in another order
    if not (b.shape == a.shape == a1.shape and flat.shape[0] > 1 and layout(flat) != "other"):
        return _heading_global_inputs_reference(b, a, a1)
    out = np.empty((flat.shape[0], 3, 7))
    heading_inputs_rows(flat, a.reshape(-1, 7), a1.reshape(-1, 7), out)
    return out.reshape(*b.shape[:-1], 3, 7)


def _heading_global_inputs_reference(
    object_pose: NDArray[np.float64],
    finger_pose: NDArray[np.float64],
    finger_next: NDArray[np.float64],
) -> NDArray[np.float64]:
    """:func:`heading_global_inputs` with numpy and scipy, the slow twin of the kernel."""
    twist = _twist(object_pose[..., 3:])
    finger = np.concatenate([finger_pose[..., :3], twist], axis=-1)
    finger_moved = np.concatenate([finger_next[..., :3], twist], axis=-1)
    on_table = np.concatenate(
        [object_pose[..., :2], np.zeros((*object_pose.shape[:-1], 1)), twist], axis=-1
    )
    return np.stack(
        [
            body_motion(finger, finger_moved),
            relative(finger, object_pose),
            relative(on_table, object_pose),
        ],
        axis=-2,
    )


def _twist(quats: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` of the twist about the vertical of rotations ``(..., 4)``.

    The swing-twist decomposition ``q = swing * twist``: ``normalise(0, 0, q_z, q_w)``;
    at a swing of exactly 180 degrees, where it is undefined, the identity.
    """
    q = np.asarray(quats, dtype=np.float64)
    out = np.zeros(q.shape)
    norm = np.hypot(q[..., 2], q[..., 3])
    ok = norm > 1e-9
    out[..., 2] = np.where(ok, q[..., 2] / np.where(ok, norm, 1.0), 0.0)
    out[..., 3] = np.where(ok, q[..., 3] / np.where(ok, norm, 1.0), 1.0)
    return out


def _carry_penetration(agent_x: np.ndarray) -> np.ndarray:
    """Agent inputs ``(..., 2, 7)`` with a finger penetration moved into the finger motion.

    In ``A^L`` (z along the object's outward normal) the z offset of ``B^L`` is the
    penetration depth ``p`` (negative: a gap). A ``p > 0`` becomes 0, and the finger's
    motion along z this step ``p`` more negative (further into the face).
    """
    p = np.maximum(agent_x[..., 1, 2], 0.0)
    if not p.any():
        return agent_x
    out = agent_x.copy()
    out[..., 1, 2] -= p
    out[..., 0, 2] -= p
    return out


def _heading(quats: np.ndarray) -> np.ndarray:
    """Unit horizontal heading ``(..., 3)`` of rotations ``(..., 4)``: their twist about z.

    The swing-twist decomposition ``q = swing * twist`` about the vertical gives the twist
    ``normalise(0, 0, q_z, q_w)``, whose angle is continuous while the object tips (unlike
    the projection of one of its axes, which must switch axes past some tilt). Only a
    swing of exactly 180 degrees leaves it undefined; the x axis is used there.
    """
    q = np.asarray(quats, dtype=np.float64)
    z, w = q[..., 2], q[..., 3]
    norm = np.hypot(z, w)
    angle = np.where(norm > 1e-9, 2.0 * np.arctan2(z, w), 0.0)
    return np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=-1)


def _rotate(quats: np.ndarray, vector: np.ndarray, *, inverse: bool = False) -> np.ndarray:
    """``vector`` ``(3,)`` rotated by each quaternion ``(..., 4)`` (or by its inverse)."""
    flat = np.asarray(quats).reshape(-1, 4)
    return Rotation.from_quat(flat).apply(vector, inverse=inverse).reshape(*np.shape(quats)[:-1], 3)


def _rotate_z(quats: np.ndarray, *, inverse: bool = False) -> np.ndarray:
    """``_rotate(quats, [0, 0, 1], inverse=inverse)``, compiled for two or more rotations.

    (:func:`push_envs._poses_jit.rotate_z_rows`; for one, scipy rotates with ``matmul``.)
    """
    from push_envs._poses_jit import rotate_z_rows

    q = np.asarray(quats, dtype=np.float64)
    flat = q.reshape(-1, 4)
    if flat.shape[0] < 2:
        return _rotate(q, np.array([0.0, 0.0, 1.0]), inverse=inverse)
    out = np.empty((flat.shape[0], 3))
    if rotate_z_rows(flat, inverse, out) >= 0:
        raise ValueError("Found zero norm quaternions in `quat`.")  # scipy's words
    return out.reshape(*q.shape[:-1], 3)


def factor_outputs(object_motion: ArrayLike, frames: ArrayLike) -> NDArray[np.float64]:
    """The object motion ``T^{B_t,B_t+1}`` ``(..., 7)`` seen from local ``frames`` ``(..., F, 7)``.

    ``y_f = F^{-1} y_G F`` (eq. 1): the motion of a frame rigidly attached to the object
    at ``F`` (object-frame pose), expressed in that frame.
    """
    y = np.asarray(object_motion, dtype=np.float64)[..., None, :]
    f = np.asarray(frames, dtype=np.float64)
    return compose(inverse(f), compose(y, f))


def object_motion_targets(object_pose: ArrayLike, object_next: ArrayLike) -> NDArray[np.float64]:
    """``T^{B_t,B_t+1}`` ``(..., 7)``, the object's motion in its own frame (the G output)."""
    return body_motion(object_pose, object_next)
