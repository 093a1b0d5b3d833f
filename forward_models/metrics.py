"""The performance measure of Kopicki et al. (Section 9.3, eqs. 21-23), and plausibility.

For one push with true object poses ``B^1_t`` and predicted poses ``B^2_t``
(``t = 0 ... T``), ``N`` points ``p_n`` are rigidly attached to the object (sampled once,
half on its surface and half in its volume, by :meth:`ObjectSpec.sample_points`):

* eq. 21, the error ``E_t = 1/N sum_n |B^2_t p_n - B^1_t p_n|``;
* eq. 22, the range ``R_t = 1/N sum_n |B^1_t p_n - B^1_0 p_n|``;
* eq. 23, ``E_av = 1/K sum_k mean_t E_t`` and ``E_av^norm = 1/K sum_k mean_t E_t / R_t``.

Choices this module makes where the paper is silent (each reported in :class:`ErrorResult`):

1. **Nothing before first contact.** As in the paper ("no learning or prediction was
   performed in a given trial until the initial contact"), for each push the first step
   ``t0`` at which the finger tip sphere touches the object at its *true* pose is found
   (:func:`first_contact_steps`), and only steps ``t0 < t <= T`` count. A push with no
   counted step (no contact at all, or contact only at the last step) contributes
   nothing and is counted in ``n_pushes_without_contact``; if no push has a counted step
   the metric is undefined and a ``ValueError`` is raised. ``R_t`` is still measured from
   the pose at ``t = 0`` as in eq. 22 (before contact the object rests, so this is the
   pose at contact up to the simulator's settling).
2. **Near-zero ranges.** Right after contact ``R_t`` is close to zero and ``E_t / R_t``
   explodes. Steps with ``R_t < min_range`` (1 mm by default) are left out of the
   *normalised* average only, never of ``E_av``; how many were left out, of how many
   counted steps, is reported (``n_steps_left_out`` of ``n_steps_counted``). A push all of
   whose counted steps are left out has no normalised mean (NaN in ``per_push_norm``) and
   is left out of ``E_av^norm`` (``n_pushes_left_out``).
3. **Returning motions: the peak range.** An object that moves and comes back (an L
   that the finger rocks up on its corner and that falls back when the finger slips over
   its top) brings ``R_t`` back towards zero while the errors made on the way stay, so
   ``E_t / R_t`` explodes at the end of such a push, and on the realistic polyflap a few
   of these pushes decide the mean and its standard error. By default (``range_measure="peak"``) the range is therefore the farthest the
   object has been from its start so far, ``max_{s <= t} R_s``: the same as eq. 22 for
   every push that moves the object away without bringing it back (bit for bit), and
   bounded below by the motion a predictor had to follow. ``range_measure="current"``
   computes eq. 22 as printed.
4. **Standard errors** are over pushes: ``std(ddof=1) / sqrt(K')`` of the per-push means,
   where ``K'`` is the number of pushes entering that mean. With ``K' = 1`` there is no
   spread to estimate and the standard error is reported as ``0.0`` (not NaN), so that a
   single-push result prints and compares like any other.
5. **Numerics.** ``B^2 p - B^1 p`` is evaluated as ``(R_2 - R_1) p + (x_2 - x_1)``, which
   avoids the cancellation of two large world positions and makes a pure translation give
   exactly its length and a prediction frozen at the start pose give ``E_t == R_t``
   bit for bit.

Physical plausibility (the paper showed it only in pictures): over the counted steps, a
predicted step is implausible when the object sinks into the ground, or the finger into
the object, by more than ``penetration_threshold`` (3 mm by default, above the ~1 mm
contact margin PyBullet keeps and the finger's sub-millimetre tracking error):

* ground penetration = ``max_v (h(x_v, y_v) - z_v)`` over the object's convex-hull vertices
  at the predicted pose, ``h`` the terrain height (exact on the flat table, where the
  lowest point of a convex part is a vertex; vertex-sampled on uneven terrain);
* finger penetration = ``tip_radius - d``, ``d`` the signed distance (negative inside) of
  the finger centre to the object at the predicted pose;

each clipped at 0. Closest points are only computed where the cheap signed-distance lower
bound of :func:`push_envs.geometry.signed_distance_lower_bound` says they can matter, which
keeps the exact result.

The 3 mm threshold flags gross penetration only. A predicted object that lags the finger
by a millimetre or two is just as impossible (a rigid finger never enters a rigid box), so
the finger is also said to be *inside* the predicted object wherever its penetration
exceeds ``inside_tolerance`` (0.5 mm by default: PyBullet's contact margin keeps the
finger sphere 0.1-0.2 mm outside the true object, so true pushes score 0 even with no
tolerance; 0.5 mm leaves room for a predicted pose's rounding and the finger's
sub-millimetre tracking error), reported as ``finger_inside_fraction`` over the same
counted steps, with the worst finger penetration alone as ``max_finger_penetration``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from push_envs.contact import CONTACT_DISTANCE, finger_gap
from push_envs.objects import ObjectSpec
from push_envs.objects import get as get_object
from push_envs.poses import to_matrix, transform_points, validate_poses
from push_envs.scene import FINGER_TIP_RADIUS
from push_envs.terrain import Terrain, get_terrain
from push_envs.validation import check_scalar

__all__ = [
    "DEFAULT_INSIDE_TOLERANCE",
    "DEFAULT_RANGE_MEASURE",
    "RANGE_MEASURES",
    "ErrorResult",
    "first_contact_steps",
    "normalised_error",
    "standard_error",
]

DEFAULT_INSIDE_TOLERANCE = 0.5e-3
"""Finger-sphere overlap (metres) with the object above which the finger is *inside* it.

PyBullet keeps the finger sphere 0.1-0.2 mm outside the true object (its contact margin),
so true pushes scored against themselves never exceed it."""

RANGE_MEASURES = ("peak", "current")
"""What ``E_t`` is divided by: the peak range so far (default) or eq. 22's current range."""
DEFAULT_RANGE_MEASURE = "peak"

_CHUNK_ELEMENTS = 1 << 16  # (steps x points) per chunk of the error kernel: 512 kB temporaries


@dataclass(frozen=True, eq=False)
class ErrorResult:
    """E_av and E_av^norm (eq. 23) of a batch of predicted pushes, with plausibility.

    Attributes:
        norm: ``E_av^norm``, unitless; NaN if every push was left out of it.
        norm_se: its standard error over pushes (0.0 with one push, NaN with none).
        avg: ``E_av`` in metres.
        avg_se: its standard error over pushes, metres (0.0 with one push).
        per_push_norm: ``(K,)`` per-push mean of ``E_t / R_t``; NaN for pushes without
            contact or with every step left out.
        per_push_avg: ``(K,)`` per-push mean of ``E_t`` (metres); NaN without contact.
        n_pushes: number of pushes given (``K``).
        n_pushes_without_contact: pushes with no counted step (never touched, or touched
            only at the last step); they enter no average.
        n_pushes_left_out: pushes with contact whose counted steps all have
            ``R_t < min_range``; they enter ``avg`` but not ``norm``.
        n_steps_counted: steps after first contact, over all pushes.
        n_steps_left_out: of those, steps with ``R_t < min_range`` (not in ``norm``).
        penetration_fraction: fraction of counted steps in which the ground or the
            finger penetrates the predicted object by more than the threshold.
        max_penetration: worst penetration of either kind over counted steps (metres).
        table_penetration_fraction: the same fraction for the ground alone.
        finger_penetration_fraction: the same fraction for the finger alone.
        min_range: the ``R_t`` threshold used (metres).
        range_measure: ``"peak"`` or ``"current"``, the range the errors were divided by.
        penetration_threshold: the penetration threshold used (metres).
        finger_inside_fraction: fraction of counted steps in which the finger tip sphere
            overlaps the predicted object by more than ``inside_tolerance`` (the finger is
            inside a predicted object that no real push lets it enter).
        max_finger_penetration: worst finger penetration alone over counted steps
            (metres; ``max_penetration`` is the worst of ground and finger).
        inside_tolerance: the overlap (metres) above which the finger counts as inside.
    """

    norm: float
    norm_se: float
    avg: float
    avg_se: float
    per_push_norm: NDArray[np.float64]
    per_push_avg: NDArray[np.float64]
    n_pushes: int
    n_pushes_without_contact: int
    n_pushes_left_out: int
    n_steps_counted: int
    n_steps_left_out: int
    penetration_fraction: float
    max_penetration: float
    table_penetration_fraction: float
    finger_penetration_fraction: float
    min_range: float = 1e-3
    range_measure: str = DEFAULT_RANGE_MEASURE
    penetration_threshold: float = 0.003
    finger_inside_fraction: float = float("nan")
    max_finger_penetration: float = float("nan")
    inside_tolerance: float = DEFAULT_INSIDE_TOLERANCE

    def __str__(self) -> str:
        scored = self.n_pushes - self.n_pushes_without_contact
        pushes = f"{scored} push" + ("" if scored == 1 else "es")
        if self.n_pushes_without_contact:
            pushes += f", {self.n_pushes_without_contact} without contact not scored"
        return (
            f"E_norm = {self.norm:.3f} +/- {self.norm_se:.3f}, "
            f"E_av = {1e3 * self.avg:.1f} +/- {1e3 * self.avg_se:.1f} mm "
            f"({pushes}; {self.n_steps_left_out} of {self.n_steps_counted} steps with "
            f"R_t < {1e3 * self.min_range:g} mm left out); "
            f"penetration > {1e3 * self.penetration_threshold:g} mm in "
            f"{100 * self.penetration_fraction:.1f}% of steps "
            f"(max {1e3 * self.max_penetration:.1f} mm); "
            f"finger inside (> {1e3 * self.inside_tolerance:g} mm) in "
            f"{100 * self.finger_inside_fraction:.1f}% of steps"
        )


# --------------------------------------------------------------------------- validation
def _check_obj(obj: object) -> ObjectSpec:
    if isinstance(obj, str):
        return get_object(obj)  # a library name; unknown ones raise, listing the valid
    if not isinstance(obj, ObjectSpec):
        raise ValueError(
            "obj must be a push_envs.objects.ObjectSpec or a library object name, "
            f"got {type(obj).__name__}"
        )
    return obj


def _check_nonnegative(value: float, name: str) -> float:
    return float(check_scalar(value, name, float, min_val=0.0))


def _check_trajectories(**arrays: ArrayLike) -> tuple[bool, list[NDArray[np.float64]]]:
    """Validate same-shaped ``(K, T+1, 7)`` / ``(T+1, 7)`` pose arrays with ``T >= 1``.

    Returns whether the input was a single push, and the arrays as ``(K, T+1, 7)``.
    """
    out = []
    ref_name, ref_shape = None, None
    for name, value in arrays.items():
        arr = validate_poses(value, name)
        if arr.ndim not in (2, 3):
            raise ValueError(
                f"{name} has shape {arr.shape}, expected (K, T+1, 7) for a batch of pushes "
                "or (T+1, 7) for one push"
            )
        if ref_shape is None:
            ref_name, ref_shape = name, arr.shape
            if arr.shape[-2] < 2:
                raise ValueError(
                    f"{name} has shape {arr.shape}: a push needs T >= 1 steps after the "
                    "start (T+1 >= 2 poses)"
                )
        elif arr.shape != ref_shape:
            raise ValueError(
                f"{name} has shape {arr.shape} but {ref_name} has shape {ref_shape}; "
                "they must match"
            )
        out.append(arr)
    single = out[0].ndim == 2
    return single, [a[None] if single else a for a in out]


# --------------------------------------------------------------------------- geometry
def first_contact_steps(
    obj: ObjectSpec | str,
    true_poses: ArrayLike,
    finger_poses: ArrayLike,
    *,
    tip_radius: float = FINGER_TIP_RADIUS,
    contact_distance: float = CONTACT_DISTANCE,
) -> NDArray[np.int64]:
    """First step of each push at which the finger tip touches the object at its true pose.

    Contact means that the distance from the finger centre (frame A, the tip-sphere
    centre) to the object's surface is at most ``tip_radius + contact_distance``, measured
    in the object frame with exact closest points on ``obj.parts``; a finger centre inside
    the object counts as contact.

    Args:
        obj: the pushed object, or its library name.
        true_poses: ``(K, T+1, 7)`` or ``(T+1, 7)`` true object poses in frame O.
        finger_poses: finger poses of the same shape.
        tip_radius: radius of the finger tip sphere (metres).
        contact_distance: largest gap between sphere and surface that counts (metres).

    Returns:
        ``(K,)`` int64 array (a numpy integer for a single push): the step index ``t0``
        in ``0 ... T``, or ``-1`` for a push without contact.

    Raises:
        ValueError: for a non-``ObjectSpec`` ``obj``, mismatched shapes, non-finite values,
            non-unit quaternions or negative distances, naming the argument.
    """
    obj = _check_obj(obj)
    single, (true, finger) = _check_trajectories(true_poses=true_poses, finger_poses=finger_poses)
    reach = _check_nonnegative(tip_radius, "tip_radius") + _check_nonnegative(
        contact_distance, "contact_distance"
    )
    steps = _first_contact(obj, true, finger, reach)
    return steps[0] if single else steps


def _first_contact(
    obj: ObjectSpec,
    true: NDArray[np.float64],
    finger: NDArray[np.float64],
    reach: float,
    window: int = 8,
) -> NDArray[np.int64]:
    """First contact step per push; ``-1`` for none.

    The signed-distance lower bound rules out most steps; the remaining candidates are
    checked exactly in time order, ``window`` per push at a time, so the (costly) exact
    distance is rarely computed for the steps after contact, where every step is a
    candidate.
    """
    k, t1 = true.shape[:2]
    # a lower bound of every gap (exact for none of them): the candidates of contact
    candidate = finger_gap(obj, true, finger, tip_radius=0.0, exact_within=-np.inf) <= reach
    rank = np.cumsum(candidate, axis=1) - 1  # order of each candidate within its push
    n_candidates = candidate.sum(axis=1)
    first = np.full(k, -1, dtype=np.int64)
    checked = np.zeros(k, dtype=np.int64)
    open_ = n_candidates > 0
    while open_.any():
        batch = (
            candidate
            & open_[:, None]
            & (rank >= checked[:, None])
            & (rank < (checked + window)[:, None])
        )
        push, step = np.nonzero(batch)
        exact = finger_gap(obj, true[push, step], finger[push, step], tip_radius=0.0)
        touching = np.zeros((k, t1), dtype=bool)
        touching[push[exact <= reach], step[exact <= reach]] = True
        found = touching.any(axis=1)
        first[found] = np.argmax(touching[found], axis=1)
        checked += window
        open_ &= ~found & (checked < n_candidates)
    return first


def _mean_point_displacement(
    d_rot: NDArray[np.float64], d_pos: NDArray[np.float64], points: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``1/N sum_n |D_m p_n + d_m|`` for every ``m``: ``(M,)`` from ``(M, 3, 3)``, ``(M, 3)``.

    ``D = R_a - R_b`` and ``d = x_a - x_b`` turn this into the mean displacement of the
    points between poses ``a`` and ``b``. Evaluated in chunks of steps so the temporary
    ``(steps, N)`` arrays stay small.
    """
    m, n = len(d_rot), len(points)
    out = np.empty(m)
    px, py, pz = points[:, 0], points[:, 1], points[:, 2]
    step = max(1, _CHUNK_ELEMENTS // n)
    for start in range(0, m, step):
        rot = d_rot[start : start + step]
        pos = d_pos[start : start + step]
        squared = np.zeros((len(rot), n))
        for i in range(3):
            c = rot[:, i, 0, None] * px + rot[:, i, 1, None] * py + rot[:, i, 2, None] * pz
            c += pos[:, i, None]
            squared += c * c
        out[start : start + step] = np.sqrt(squared).mean(axis=1)
    return out


def standard_error(values: ArrayLike) -> float:
    """Standard error of the mean of ``values`` (``std(ddof=1) / sqrt(n)``, scipy's ``sem``).

    ``0.0`` for fewer than two values: no spread to estimate (see the module docstring).
    """
    values = np.asarray(values, dtype=np.float64).ravel()
    if len(values) < 2:
        return 0.0
    return float(stats.sem(values))


# --------------------------------------------------------------------------- the metric
def normalised_error(
    true_poses: ArrayLike,
    predicted_poses: ArrayLike,
    *,
    obj: ObjectSpec | str,
    finger_poses: ArrayLike,
    terrain: str | Terrain | None = None,
    n_points: int = 500,
    seed: int = 0,
    min_range: float = 1e-3,
    range_measure: str = DEFAULT_RANGE_MEASURE,
    contact_distance: float | None = None,
    tip_radius: float = FINGER_TIP_RADIUS,
    penetration_threshold: float = 0.003,
    inside_tolerance: float = DEFAULT_INSIDE_TOLERANCE,
) -> ErrorResult:
    """E_av and E_av^norm (Kopicki et al., eqs. 21-23) of predicted pushes, and plausibility.

    See the module docstring for the choices made where the paper is silent (first
    contact, near-zero ranges, standard errors, penetration).

    Args:
        true_poses: ``(K, T+1, 7)`` true object poses in frame O (or ``(T+1, 7)``).
        predicted_poses: predicted object poses, same shape.
        obj: the pushed object (its points, hull and parts are used), or its library name.
        finger_poses: finger poses (frame A, the tip-sphere centre), same shape.
        terrain: ``"flat"`` (default), ``"uneven"`` or a :class:`Terrain`, for ground
            penetration.
        n_points: number ``N`` of points attached to the object.
        seed: seed of the point sample (the same points for every push and step).
        min_range: steps with ``R_t`` below it are left out of ``E_av^norm`` (metres).
        range_measure: ``"peak"``, the farthest the object has been from its start so
            far (default), or ``"current"``, eq. 22's ``R_t`` (module docstring, 3).
        contact_distance: gap still counted as contact, metres (default 1 mm).
        tip_radius: finger tip sphere radius (metres).
        penetration_threshold: penetration (metres) above which a step is implausible.
        inside_tolerance: finger overlap (metres) above which the finger counts as inside
            the predicted object (``finger_inside_fraction``).

    Returns:
        An :class:`ErrorResult`.

    Raises:
        ValueError: for invalid inputs (naming the argument), or if no push has a step
            after first contact.
    """
    obj = _check_obj(obj)
    # one push is a batch of one: its result has (1,) per-push arrays
    _, (true, predicted, finger) = _check_trajectories(
        true_poses=true_poses, predicted_poses=predicted_poses, finger_poses=finger_poses
    )
    check_scalar(n_points, "n_points", int, min_val=1)
    min_range = _check_nonnegative(min_range, "min_range")
    if range_measure not in RANGE_MEASURES:
        raise ValueError(f"unknown range_measure {range_measure!r}; valid: {list(RANGE_MEASURES)}")
    tip_radius = _check_nonnegative(tip_radius, "tip_radius")
    contact_distance = _check_nonnegative(
        CONTACT_DISTANCE if contact_distance is None else contact_distance,
        "contact_distance",
    )
    penetration_threshold = _check_nonnegative(penetration_threshold, "penetration_threshold")
    inside_tolerance = _check_nonnegative(inside_tolerance, "inside_tolerance")
    ground = get_terrain("flat" if terrain is None else terrain)

    k, t1 = true.shape[:2]
    t0 = _first_contact(obj, true, finger, tip_radius + contact_distance)
    counted = (np.arange(t1)[None, :] > t0[:, None]) & (t0[:, None] >= 0)  # (K, T+1)
    n_counted = counted.sum(axis=1)
    scored = n_counted > 0
    if not scored.any():
        raise ValueError(
            f"no push has a step after first finger-object contact (of {k} pushes; contact "
            f"= finger centre within tip_radius + contact_distance = "
            f"{1e3 * (tip_radius + contact_distance):g} mm of the object at its true pose): "
            "check finger_poses, obj and the pose frames"
        )

    # eqs. 21-22 on the counted steps only
    points = obj.sample_points(int(n_points), seed=seed)
    push_idx, step_idx = np.nonzero(counted)
    rot_true = to_matrix(true)[..., :3, :3]
    rot_pred = to_matrix(predicted[push_idx, step_idx])[..., :3, :3]
    rt, xt = rot_true[push_idx, step_idx], true[push_idx, step_idx, :3]
    error = _mean_point_displacement(rot_pred - rt, predicted[push_idx, step_idx, :3] - xt, points)
    ranges = _mean_point_displacement(
        rt - rot_true[push_idx, 0], xt - true[push_idx, 0, :3], points
    )
    if range_measure == "peak":  # the counted steps are push-major, in time order
        segments = np.split(ranges, np.cumsum(n_counted)[:-1])
        ranges = np.concatenate([np.maximum.accumulate(r) for r in segments])

    # eq. 23, per push then over pushes
    valid = ranges >= min_range
    per_push_avg = np.full(k, np.nan)
    per_push_avg[scored] = np.bincount(push_idx, error, minlength=k)[scored] / n_counted[scored]
    n_valid = np.bincount(push_idx[valid], minlength=k)
    ratio_sum = np.bincount(push_idx[valid], error[valid] / ranges[valid], minlength=k)
    per_push_norm = np.full(k, np.nan)
    normed = n_valid > 0
    per_push_norm[normed] = ratio_sum[normed] / n_valid[normed]
    norm_values = per_push_norm[normed]
    avg_values = per_push_avg[scored]

    # plausibility of the predicted counted steps
    pred_c = predicted[push_idx, step_idx]
    vertices = transform_points(pred_c, obj.vertices)  # (M, V, 3)
    sink = ground.height(vertices[..., :2]) - vertices[..., 2]
    table_pen = np.maximum(sink.max(axis=1), 0.0)
    # exact where the finger is within tip_radius of the surface: where it penetrates
    gap = finger_gap(
        obj, pred_c, finger[push_idx, step_idx, :3], tip_radius=0.0, exact_within=tip_radius
    )
    finger_pen = np.maximum(tip_radius - gap, 0.0)
    table_bad = table_pen > penetration_threshold
    finger_bad = finger_pen > penetration_threshold
    # finger_pen is exact wherever it is positive (the distance is exact up to tip_radius)
    finger_inside = finger_pen > inside_tolerance
    m = len(error)

    per_push_avg.setflags(write=False)
    per_push_norm.setflags(write=False)
    return ErrorResult(
        norm=float(norm_values.mean()) if len(norm_values) else float("nan"),
        norm_se=standard_error(norm_values) if len(norm_values) else float("nan"),
        avg=float(avg_values.mean()),
        avg_se=standard_error(avg_values),
        per_push_norm=per_push_norm,
        per_push_avg=per_push_avg,
        n_pushes=int(k),
        n_pushes_without_contact=int((~scored).sum()),
        n_pushes_left_out=int((scored & ~normed).sum()),
        n_steps_counted=int(m),
        n_steps_left_out=int((~valid).sum()),
        penetration_fraction=float((table_bad | finger_bad).mean()),
        max_penetration=float(max(table_pen.max(), finger_pen.max())),
        table_penetration_fraction=float(table_bad.mean()),
        finger_penetration_fraction=float(finger_bad.mean()),
        min_range=min_range,
        range_measure=range_measure,
        penetration_threshold=penetration_threshold,
        finger_inside_fraction=float(finger_inside.mean()),
        max_finger_penetration=float(finger_pen.max()),
        inside_tolerance=inside_tolerance,
    )
