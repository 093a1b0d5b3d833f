"""Compiled pose algebra on flat rows of poses ``(N, 7)`` (numba).

:func:`push_envs.poses.compose_reference`, :func:`~push_envs.poses.relative_reference` and
:func:`~push_envs.poses.inverse_reference` (numpy and scipy's ``Rotation``) are the slow
twins the tests hold these kernels to; the contact frames and inputs of
:mod:`forward_models.contacts` (``_frames_from_axes_reference``, ``_rotate``,
``_heading_global_inputs_reference``) and :mod:`forward_models.consistency`
(``_retreat_reference``) are those of the others. A kernel does, row by row, the
arithmetic of its twin in the same order, so the results agree bit for bit: the quaternion
is normalised as ``np.linalg.norm`` does it and once more as ``Rotation.from_quat`` does,
the vector is rotated with the matrix of ``Rotation.as_matrix`` summed as
``Rotation.apply``'s ``einsum`` sums it for more than one rotation (the terms 0 and 2
first, onto a zeroed output; in order for vectors laid out by column), the matrix of
axes becomes a quaternion as in ``Rotation.from_matrix``, and the quaternion sign is made
canonical as ``poses._canonical_flat`` does. For one rotation scipy rotates with
``matmul``, whose rounding these loops do not repeat: the callers send a single pose to
the twin (docs/design-notes.md, "Pose algebra: compiled kernels").

A kernel returns the index of the first row whose quaternion scipy would reject as of
zero norm (NaN included), or -1, and the caller raises scipy's error. An input with one
row is read for every row of the output (a single pose broadcast).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit
from numpy.typing import NDArray

_Poses = NDArray[np.float64]


@njit(cache=True, error_model="numpy", inline="always")
def _norm4(x, y, z, w):
    # the order of np.linalg.norm over the last axis and of scipy's _normalize4
    return np.sqrt(((x * x + y * y) + z * z) + w * w)


@njit(cache=True, error_model="numpy", inline="always")
def _rejected(n):
    """Whether ``Rotation.from_quat`` rejects a quaternion of norm ``n`` (zero or NaN)."""
    return n == 0.0 or np.isnan(n)


@njit(cache=True, error_model="numpy", inline="always")
def _apply_unit(x, y, z, w, vx, vy, vz, by_column):
    """``v`` rotated by the stored quaternion of a stack of rotations, as scipy does it.

    The matrix of ``Rotation.as_matrix``, and ``Rotation.apply``'s ``einsum`` over it onto
    a zeroed output, which sums the terms 0 and 2 first, or in order when the vectors are
    laid out by column (``by_column``: one vector repeated, say).
    """
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m00 = x2 - y2 - z2 + w2
    m10 = 2 * (xy + zw)
    m20 = 2 * (xz - yw)
    m01 = 2 * (xy - zw)
    m11 = -x2 + y2 - z2 + w2
    m21 = 2 * (yz + xw)
    m02 = 2 * (xz + yw)
    m12 = 2 * (yz - xw)
    m22 = -x2 - y2 + z2 + w2
    if by_column:
        rx = 0.0 + ((m00 * vx + m01 * vy) + m02 * vz)
        ry = 0.0 + ((m10 * vx + m11 * vy) + m12 * vz)
        rz = 0.0 + ((m20 * vx + m21 * vy) + m22 * vz)
    else:
        rx = 0.0 + ((m00 * vx + m02 * vz) + m01 * vy)
        ry = 0.0 + ((m10 * vx + m12 * vz) + m11 * vy)
        rz = 0.0 + ((m20 * vx + m22 * vz) + m21 * vy)
    return rx, ry, rz


@njit(cache=True, error_model="numpy", inline="always")
def _from_quat_apply(x, y, z, w, vx, vy, vz, by_column):
    """``Rotation.from_quat(q).apply(v)`` (it normalises ``q`` first); also the norm."""
    n = _norm4(x, y, z, w)
    rx, ry, rz = _apply_unit(x / n, y / n, z / n, w / n, vx, vy, vz, by_column)
    return rx, ry, rz, n


@njit(cache=True, error_model="numpy", inline="always")
def _store_canonical(dst, qx, qy, qz, qw):
    """``dst[3:] = _canonical_flat(q)``: the first nonzero of (w, x, y, z) made positive."""
    lead = qw
    if lead == 0.0:
        lead = qx
        if lead == 0.0:
            lead = qy
            if lead == 0.0:
                lead = qz
    if lead < 0.0:
        qx, qy, qz, qw = -qx, -qy, -qz, -qw
    dst[3] = qx + 0.0
    dst[4] = qy + 0.0
    dst[5] = qz + 0.0
    dst[6] = qw + 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _product(x1, y1, z1, w1, x2, y2, z2, w2):
    """Hamilton product, in the order of ``poses._quat_multiply``."""
    return (
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    )


@njit(cache=True, error_model="numpy", inline="always")
def _compose_into(dst, ra, rb, by_column):
    """``dst = compose(ra, rb)`` for two pose rows; returns whether scipy rejects ``ra``."""
    na = _norm4(ra[3], ra[4], ra[5], ra[6])
    ax, ay, az, aw = ra[3] / na, ra[4] / na, ra[5] / na, ra[6] / na
    nb = _norm4(rb[3], rb[4], rb[5], rb[6])
    bx, by, bz, bw = rb[3] / nb, rb[4] / nb, rb[5] / nb, rb[6] / nb
    px, py, pz, n = _from_quat_apply(ax, ay, az, aw, rb[0], rb[1], rb[2], by_column)
    dst[0] = ra[0] + px
    dst[1] = ra[1] + py
    dst[2] = ra[2] + pz
    qx, qy, qz, qw = _product(ax, ay, az, aw, bx, by, bz, bw)
    _store_canonical(dst, qx, qy, qz, qw)
    return _rejected(n)


@njit(cache=True, error_model="numpy", inline="always")
def _relative_into(dst, ra, rb, by_column):
    """``dst = relative(ra, rb)`` for two pose rows; returns whether scipy rejects ``ra``."""
    na = _norm4(ra[3], ra[4], ra[5], ra[6])
    ax, ay, az, aw = -(ra[3] / na), -(ra[4] / na), -(ra[5] / na), ra[6] / na
    nb = _norm4(rb[3], rb[4], rb[5], rb[6])
    bx, by, bz, bw = rb[3] / nb, rb[4] / nb, rb[5] / nb, rb[6] / nb
    dx, dy, dz = rb[0] - ra[0], rb[1] - ra[1], rb[2] - ra[2]
    px, py, pz, n = _from_quat_apply(ax, ay, az, aw, dx, dy, dz, by_column)
    dst[0] = px
    dst[1] = py
    dst[2] = pz
    qx, qy, qz, qw = _product(ax, ay, az, aw, bx, by, bz, bw)
    _store_canonical(dst, qx, qy, qz, qw)
    return _rejected(n)


@njit(cache=True, error_model="numpy")
def compose_rows(a, b, by_column, out):
    """``out = compose(a, b)`` row by row: ``p = p_a + R_a p_b``, ``q = q_a q_b``."""
    sa = 1 if a.shape[0] > 1 else 0
    sb = 1 if b.shape[0] > 1 else 0
    bad = -1
    for i in range(out.shape[0]):
        if _compose_into(out[i], a[i * sa], b[i * sb], by_column) and bad < 0:
            bad = i
    return bad


@njit(cache=True, error_model="numpy")
def relative_rows(a, b, by_column, out):
    """``out = relative(a, b)`` row by row: ``p = R_a^T (p_b - p_a)``, ``q = q_a^* q_b``."""
    sa = 1 if a.shape[0] > 1 else 0
    sb = 1 if b.shape[0] > 1 else 0
    bad = -1
    for i in range(out.shape[0]):
        if _relative_into(out[i], a[i * sa], b[i * sb], by_column) and bad < 0:
            bad = i
    return bad


@njit(cache=True, error_model="numpy")
def inverse_rows(a, unused, by_column, out):
    """``out = inverse(a)`` row by row: ``p = -R_a^T p_a``, ``q = q_a^*`` (``unused``: any).

    As ``Rotation.from_quat(q).inv()``: normalised once, the vector part negated, and
    the position rotated by that stored quaternion.
    """
    bad = -1
    for i in range(out.shape[0]):
        ra = a[i]
        n = _norm4(ra[3], ra[4], ra[5], ra[6])
        if bad < 0 and _rejected(n):
            bad = i
        qx, qy, qz, qw = -(ra[3] / n), -(ra[4] / n), -(ra[5] / n), ra[6] / n
        px, py, pz = _apply_unit(qx, qy, qz, qw, ra[0], ra[1], ra[2], by_column)
        out[i, 0] = -px
        out[i, 1] = -py
        out[i, 2] = -pz
        _store_canonical(out[i], qx, qy, qz, qw)
    return bad


@njit(cache=True, error_model="numpy", inline="always")
def _quat_from_matrix(m, q, out, i):
    """``out[i, 3:]``: scipy's ``from_matrix`` quaternion of an orthonormal matrix ``m``.

    ``q`` is scratch of length 4.
    """
    trace = (m[0, 0] + m[1, 1]) + m[2, 2]
    choice = 0
    best = m[0, 0]
    for c in range(1, 4):
        v = trace if c == 3 else m[c, c]
        if v > best:
            choice, best = c, v
    if choice != 3:
        a = choice
        b = (a + 1) % 3
        c = (b + 1) % 3
        q[a] = 1 - trace + 2 * m[a, a]
        q[b] = m[b, a] + m[a, b]
        q[c] = m[c, a] + m[a, c]
        q[3] = m[c, b] - m[b, c]
    else:
        q[0] = m[2, 1] - m[1, 2]
        q[1] = m[0, 2] - m[2, 0]
        q[2] = m[1, 0] - m[0, 1]
        q[3] = 1 + trace
    n = _norm4(q[0], q[1], q[2], q[3])
    for k in range(4):
        out[i, 3 + k] = q[k] / n


@njit(cache=True, error_model="numpy")
def frames_from_axes_rows(origin, z_axis, x_hint, x_fallback, out):
    """``out``: the frames of ``forward_models.contacts._frames_from_axes``, row by row.

    z along ``z_axis``; x along the first of ``x_hint``, ``x_fallback`` and the coordinate
    axis most orthogonal to z whose projection on z's plane is longer than 0.3; the
    quaternion that ``Rotation.from_matrix`` makes of the axes ``[x, z × x, z]``. Returns
    the first row that ``from_matrix`` would orthogonalise or reject (a degenerate axis),
    whose rounding this loop does not repeat, or -1.
    """
    so = 1 if origin.shape[0] > 1 else 0
    sh = 1 if x_hint.shape[0] > 1 else 0
    sf = 1 if x_fallback.shape[0] > 1 else 0
    m = np.empty((3, 3))
    q = np.empty(4)
    for i in range(out.shape[0]):
        zx, zy, zz = z_axis[i, 0], z_axis[i, 1], z_axis[i, 2]
        n = np.sqrt((zx * zx + zy * zy) + zz * zz)
        zx, zy, zz = zx / n, zy / n, zz / n
        if not (np.isfinite(zx) and np.isfinite(zy) and np.isfinite(zz)):
            return i
        ax, ay, az = abs(zx), abs(zy), abs(zz)
        last = 0 if ax <= ay and ax <= az else (1 if ay <= az else 2)  # np.argmin: first
        done = False
        px = py = pz = 0.0
        for k in range(3):
            if k == 0:
                cx, cy, cz = x_hint[i * sh, 0], x_hint[i * sh, 1], x_hint[i * sh, 2]
            elif k == 1:
                cx, cy, cz = x_fallback[i * sf, 0], x_fallback[i * sf, 1], x_fallback[i * sf, 2]
            else:
                cx, cy, cz = 0.0, 0.0, 0.0
                if last == 0:
                    cx = 1.0
                elif last == 1:
                    cy = 1.0
                else:
                    cz = 1.0
            d = (cx * zx + cy * zy) + cz * zz
            px, py, pz = cx - d * zx, cy - d * zy, cz - d * zz
            if np.sqrt((px * px + py * py) + pz * pz) > 0.3:
                done = True
                break
        if not done:
            return i
        n = np.sqrt((px * px + py * py) + pz * pz)
        xx, xy, xz = px / n, py / n, pz / n
        yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
        m[0, 0], m[0, 1], m[0, 2] = xx, yx, zx  # columns are the frame axes
        m[1, 0], m[1, 1], m[1, 2] = xy, yy, zy
        m[2, 0], m[2, 1], m[2, 2] = xz, yz, zz
        for r in range(3):  # far inside from_matrix's Gramian tolerance (1e-12)
            for c in range(3):
                g = m[r, 0] * m[c, 0] + m[r, 1] * m[c, 1] + m[r, 2] * m[c, 2]
                if abs(g - (1.0 if r == c else 0.0)) > 1e-13:
                    return i
        _quat_from_matrix(m, q, out, i)
        out[i, 0] = origin[i * so, 0]
        out[i, 1] = origin[i * so, 1]
        out[i, 2] = origin[i * so, 2]
    return -1


@njit(cache=True, error_model="numpy")
def rotate_z_rows(quats, inverse, out):
    """``Rotation.from_quat(quats).apply([0, 0, 1], inverse=inverse)`` for many rotations.

    Column 2 of the rotation matrix (row 2 for ``inverse``): the other columns meet the
    zeros of the vector, and scipy sums onto a zeroed output. Returns the first row whose
    quaternion scipy rejects (zero or NaN norm), or -1.
    """
    bad = -1
    for i in range(out.shape[0]):
        n = _norm4(quats[i, 0], quats[i, 1], quats[i, 2], quats[i, 3])
        if bad < 0 and _rejected(n):
            bad = i
        x, y, z, w = quats[i, 0] / n, quats[i, 1] / n, quats[i, 2] / n, quats[i, 3] / n
        if inverse:
            out[i, 0] = 0.0 + 2 * (x * z - y * w)
            out[i, 1] = 0.0 + 2 * (y * z + x * w)
        else:
            out[i, 0] = 0.0 + 2 * (x * z + y * w)
            out[i, 1] = 0.0 + 2 * (y * z - x * w)
        out[i, 2] = 0.0 + (-x * x - y * y + z * z + w * w)
    return bad


@njit(cache=True, error_model="numpy")
def heading_inputs_rows(b, a, a1, out):
    """``forward_models.contacts.heading_global_inputs`` row by row into ``out (M, 3, 7)``.

    The twist of ``q_b`` about the vertical, ``normalise(0, 0, q_z, q_w)`` (the identity
    where ``hypot(q_z, q_w) <= 1e-9``), gives the axes of the finger frames ``A'`` and
    of ``H``; then ``T^{A'_t,A'_t+1}``, ``T^{A'_t,B_t}`` and ``T^{H_t,B_t}``.
    """
    sb = 1 if b.shape[0] > 1 else 0
    sa = 1 if a.shape[0] > 1 else 0
    s1 = 1 if a1.shape[0] > 1 else 0
    frames = np.zeros((4, 7))  # A'_t, A'_t+1, H_t and B_t
    for i in range(out.shape[0]):
        rb, ra, ra1 = b[i * sb], a[i * sa], a1[i * s1]
        norm = np.hypot(rb[5], rb[6])
        tz, tw = (rb[5] / norm, rb[6] / norm) if norm > 1e-9 else (0.0, 1.0)
        for k in range(7):
            frames[3, k] = rb[k]
        for f in range(3):
            frames[f, 5] = tz
            frames[f, 6] = tw
        for k in range(3):
            frames[0, k] = ra[k]
            frames[1, k] = ra1[k]
        frames[2, 0], frames[2, 1] = rb[0], rb[1]
        for f in range(3):  # one call site: the helper is inlined once
            _relative_into(out[i, f], frames[2 if f == 2 else 0], frames[1 if f == 0 else 3], False)
    return -1


@njit(cache=True, error_model="numpy")
def retreat_rows(poses, vectors, lengths):
    """``poses[i, :3] -= lengths[i] * R_i vectors[i]`` in place, where ``lengths[i] > 0``.

    ``R_i`` is the rotation of ``poses[i]``, as ``to_matrix(poses[rows])[:, :3, :3]`` and
    ``einsum("nij,nj->ni", ...)`` apply it (terms 0 and 2 first, onto a zeroed output).
    Returns the first such row whose quaternion scipy rejects (zero or NaN norm), or -1.
    """
    bad = -1
    for i in range(poses.shape[0]):
        if not lengths[i] > 0.0:
            continue
        r = poses[i]
        v = vectors[i]
        px, py, pz, n = _from_quat_apply(r[3], r[4], r[5], r[6], v[0], v[1], v[2], False)
        if bad < 0 and _rejected(n):
            bad = i
        r[0] -= lengths[i] * px
        r[1] -= lengths[i] * py
        r[2] -= lengths[i] * pz
    return bad


_KERNELS = {"compose": compose_rows, "relative": relative_rows, "inverse": inverse_rows}


def on_rows(
    kind: str, a: _Poses, b: _Poses, reference: Callable[[_Poses, _Poses], _Poses]
) -> _Poses:
    """``compose``, ``relative`` or ``inverse`` (``kind``) of poses ``(..., 7)``, broadcast.

    A single pose is passed as one row, which the kernel reads for every row. The kernel
    sums as scipy does for the layouts in which ``np.array`` copies the vectors scipy
    rotates (rows in row order, or one row repeated: by column, for the vectors of
    ``compose`` and ``inverse``); other layouts, and fewer than two poses, go to
    ``reference``. ``inverse`` passes its poses as both ``a`` and ``b``.
    """
    if a.shape != b.shape and min(a.ndim, b.ndim) > 1:
        shape = np.broadcast_shapes(a.shape, b.shape)
        a, b = np.broadcast_to(a, shape), np.broadcast_to(b, shape)
    batch = b.shape[:-1] if a.ndim == 1 else a.shape[:-1]
    fa, fb = a.reshape(-1, 7), b.reshape(-1, 7)
    rows_a, rows_b = layout(fa), layout(fb)
    if kind == "relative":  # the vectors are p_b - p_a, laid out by rows unless both repeat
        by_column = False
        ok = "other" not in (rows_a, rows_b) and (rows_a, rows_b) != ("repeated", "repeated")
    else:  # the vectors are p_b (p_a for inverse)
        by_column, ok = rows_b == "repeated", rows_b != "other"
    n = math.prod(batch)
    if n < 2 or not ok:
        return reference(a, b)
    out = np.empty((n, 7))
    if _KERNELS[kind](fa, fb, by_column, out) >= 0:
        raise ValueError("Found zero norm quaternions in `quat`.")  # scipy's words
    return out.reshape(*batch, 7)


def layout(flat: _Poses) -> str:
    """``"repeated"`` (one row, or rows 0 bytes apart), ``"rows"`` (row-major) or ``"other"``."""
    step, across = flat.strides
    if flat.shape[0] == 1 or step == 0:
        return "repeated"
    return "rows" if abs(step) > abs(across) else "other"
