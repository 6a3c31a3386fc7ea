"""Unit vectors, quaternions and rotations (NumPy): the basis ``R = [t b n]`` of the SGGX
ellipsoid, its symmetries and SO(3) helpers.

Conventions
-----------
* A basis is a unit Hamilton quaternion ``(x, y, z, w)`` or a rotation matrix whose columns are
  the fibre tangent ``t``, the bitangent ``b`` and the ellipsoid normal ``n``.
* Arrays: any leading shape, then the vector / quaternion axis; every function broadcasts.
* Local rotations ``R' = R expm([omega]_x)`` turn the columns about the basis' own ``t, b, n``;
  a fit parameterised by a rotation vector ``v`` around ``R0``, ``R(v) = R0 expm([v]_x)``,
  chains local derivatives with :func:`so3_right_jacobian`.

Every name here is also importable from :mod:`pilefit.model` (which re-exports it).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "normalize",
    "check_directions",
    "quat_to_matrix",
    "matrix_to_quat",
    "quat_multiply",
    "basis_matrix",
    "to_local",
    "symmetry_variants",
    "align_quaternion",
    "slerp",
    "so3_hat",
    "so3_exp",
    "so3_right_jacobian",
]


def normalize(v, axis=-1):
    """Unit vectors along ``axis``; a zero vector stays zero (guarded, no NaN)."""
    v = np.asarray(v)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 0, n, 1)


def check_directions(*ws):
    """Raise :class:`ValueError` if any direction array contains NaN or Inf."""
    for k, w in enumerate(ws):
        w = np.asarray(w)
        if w.shape[-1:] != (3,):
            raise ValueError(f"direction argument {k} must have a last axis of 3, got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"direction argument {k} contains NaN or Inf")


# --------------------------------------------------------------------------- quaternions


def quat_to_matrix(q):
    """Rotation matrix of a Hamilton quaternion.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Quaternion ``(x, y, z, w)``; it is normalised first (a zero quaternion is an error).

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
        Columns are the rotated ``x, y, z`` axes, i.e. the SGGX ``t, b, n``.
    """
    q = np.asarray(q)
    if q.shape[-1] != 4:
        raise ValueError(f"quaternion must have 4 components (x, y, z, w), got shape {q.shape}")
    nrm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(~(nrm > 0)):
        raise ValueError("quaternion of zero or non-finite length")
    x, y, z, w = np.moveaxis(q / nrm, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3), dtype=np.result_type(q.dtype, np.float32))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R):
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix, with ``w >= 0``.

    Shepperd's method: the largest of the four squared components is computed from the
    trace / diagonal, so the result is accurate for every rotation (no division by a
    small number). Input shape ``(..., 3, 3)``, output ``(..., 4)``.
    """
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([m00, m11, m22, tr], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # case w largest
    s = np.sqrt(np.maximum(1 + tr, 0)) * 2
    qw = np.stack([(R[..., 2, 1] - R[..., 1, 2]) / np.where(s > 0, s, 1),
                   (R[..., 0, 2] - R[..., 2, 0]) / np.where(s > 0, s, 1),
                   (R[..., 1, 0] - R[..., 0, 1]) / np.where(s > 0, s, 1),
                   s / 4], axis=-1)
    s = np.sqrt(np.maximum(1 + m00 - m11 - m22, 0)) * 2
    ss = np.where(s > 0, s, 1)
    qx = np.stack([s / 4, (R[..., 0, 1] + R[..., 1, 0]) / ss, (R[..., 0, 2] + R[..., 2, 0]) / ss,
                   (R[..., 2, 1] - R[..., 1, 2]) / ss], axis=-1)
    s = np.sqrt(np.maximum(1 - m00 + m11 - m22, 0)) * 2
    ss = np.where(s > 0, s, 1)
    qy = np.stack([(R[..., 0, 1] + R[..., 1, 0]) / ss, s / 4, (R[..., 1, 2] + R[..., 2, 1]) / ss,
                   (R[..., 0, 2] - R[..., 2, 0]) / ss], axis=-1)
    s = np.sqrt(np.maximum(1 - m00 - m11 + m22, 0)) * 2
    ss = np.where(s > 0, s, 1)
    qz = np.stack([(R[..., 0, 2] + R[..., 2, 0]) / ss, (R[..., 1, 2] + R[..., 2, 1]) / ss, s / 4,
                   (R[..., 1, 0] - R[..., 0, 1]) / ss], axis=-1)
    q = np.where((k == 3)[..., None], qw,
                 np.where((k == 0)[..., None], qx, np.where((k == 1)[..., None], qy, qz)))
    q = q * np.where(q[..., 3:4] < 0, -1.0, 1.0)
    return normalize(q)


def quat_multiply(a, b):
    """Hamilton product ``a * b`` of quaternions ``(x, y, z, w)``, shapes broadcast."""
    a = np.asarray(a)
    b = np.asarray(b)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def basis_matrix(basis):
    """Rotation matrix ``(..., 3, 3)`` of a basis given as a quaternion ``(..., 4)`` or a matrix.

    A matrix is returned as is; any other shape is a :class:`ValueError`.
    """
    basis = np.asarray(basis)
    if basis.shape[-1] == 4:
        return quat_to_matrix(basis)
    if basis.shape[-2:] == (3, 3):
        return basis
    raise ValueError(f"basis must be a quaternion (..., 4) or a matrix (..., 3, 3), got {basis.shape}")


def to_local(w, R):
    """Components of directions ``w`` (..., 3) in the basis ``R`` (..., 3, 3): ``R^T w``."""
    return np.einsum("...ki,...k->...i", R, w)


# --------------------------------------------------------------------------- symmetries of S, slerp

#: Right-multiplying a basis quaternion by these keeps S unchanged: identity and the
#: 180-degree turns about t, b and n (flip (b, n), (t, n), (t, b) together).
_FLIPS = np.array([[0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]], dtype=np.float64)


def symmetry_variants(q):
    """The four quaternions of the proper rotations that leave ``S`` unchanged.

    Input ``(..., 4)``, output ``(..., 4, 4)``: identity, and the 180-degree turns about
    the basis' own ``t``, ``b`` and ``n`` axes. (``-q`` is the same rotation again.)
    """
    q = np.asarray(q, dtype=np.float64)
    return quat_multiply(q[..., None, :], _FLIPS)


def align_quaternion(q, ref):
    """The symmetry variant of ``q`` (same ``S``) closest to ``ref``, sign matched.

    Both ``(..., 4)``. Returns a quaternion ``q'`` with ``q'.ref >= 0`` maximal among the
    variants, so slerp from ``ref`` to ``q'`` takes the short way.
    """
    var = symmetry_variants(q)
    d = np.einsum("...kj,...j->...k", var, np.asarray(ref, dtype=np.float64))
    k = np.argmax(np.abs(d), axis=-1)
    best = np.take_along_axis(var, k[..., None, None], axis=-2)[..., 0, :]
    dk = np.take_along_axis(d, k[..., None], axis=-1)
    return best * np.where(dk < 0, -1.0, 1.0)


def slerp(q0, q1, t):
    """Spherical linear interpolation of unit quaternions, minding ``q == -q``.

    ``t`` broadcasts against ``q0[..., 0]``. Falls back to normalised linear interpolation
    when the two rotations are nearly equal (the slerp weights are 0/0 there).
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-6  # guard: nearly equal rotations
    w0 = np.where(small, 1 - t, np.sin((1 - t) * theta) / np.where(small, 1, s))
    w1 = np.where(small, t, np.sin(t * theta) / np.where(small, 1, s))
    return normalize(w0 * q0 + w1 * q1)


# --------------------------------------------------------------------------- SO(3)


def so3_hat(v):
    """Skew matrix ``[v]_x`` with ``[v]_x u = v x u``; ``(..., 3) -> (..., 3, 3)``."""
    v = np.asarray(v)
    z = np.zeros_like(v[..., 0])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1),
                     np.stack([-y, x, z], -1)], -2)


def _so3_coeffs(v):
    th2 = np.sum(np.asarray(v, dtype=np.float64) ** 2, axis=-1)
    th = np.sqrt(th2)
    small = th < 1e-4  # guard: the closed forms lose precision; use their Taylor series
    ts = np.where(small, 1.0, th)
    a = np.where(small, 1 - th2 / 6, np.sin(ts) / ts)
    b = np.where(small, 0.5 - th2 / 24, (1 - np.cos(ts)) / ts ** 2)
    c = np.where(small, 1 / 6 - th2 / 120, (ts - np.sin(ts)) / ts ** 3)
    return a, b, c


def so3_exp(v):
    """Rotation matrix ``expm([v]_x)`` of a rotation vector (Rodrigues), ``(..., 3) -> (..., 3, 3)``."""
    a, b, _ = _so3_coeffs(v)
    K = so3_hat(np.asarray(v, dtype=np.float64))
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_right_jacobian(v):
    """Right Jacobian ``J_r(v)`` of SO(3), ``(..., 3) -> (..., 3, 3)``.

    ``expm([v + d]_x) = expm([v]_x) expm([J_r(v) d]_x) + O(d^2)``, so for a parameterisation
    ``R(v) = R0 expm([v]_x)`` the derivative of any ``g`` is ``dg/dv = dg/domega @ J_r(v)``,
    with ``dg/domega`` the local-rotation gradient evaluated at ``R(v)``
    (:func:`pilefit.model.specular_gradient`). ``J_r(v) = I - (1-cos t)/t^2 [v]_x + (t - sin t)/t^3 [v]_x^2``.
    """
    _, b, c = _so3_coeffs(v)
    K = so3_hat(np.asarray(v, dtype=np.float64))
    return np.eye(3) - b[..., None, None] * K + c[..., None, None] * (K @ K)
