"""The pile-fabric SVBRDF of Velinov & Hullin 2016, eq. 5 (NumPy reference path).

Conventions (SPEC section 1)
----------------------------
* Local frame: ``z`` is the macroscopic normal. ``wi`` (towards the light) and ``wo``
  (towards the viewer) are unit vectors pointing away from the surface.
* The SGGX basis ``R = [t b n]`` has the fiber tangent ``t``, bitangent ``b`` and the
  microflake-ellipsoid normal ``n`` as columns. It is stored as a unit Hamilton
  quaternion ``(x, y, z, w)``.
* ``S = R diag(sx^2, sy^2, 1) R^T``; the scale is fixed by ``sz = 1``.
* Arrays: any leading shape (texels, directions, ...), then the vector / channel axis.

Every function here is a pure function on arrays and broadcasts its arguments. The
compiled (numba) versions of the hot loops live in :mod:`pilefit.kernels` and are
tested against this module.

Degenerate cases, and what is returned there
--------------------------------------------
* ``cos_i <= 0`` or ``cos_o <= 0`` (a direction below the horizon): the BRDF is a
  documented ``0`` (no light is reflected from or into the lower hemisphere).
* NaN or Inf directions: :class:`ValueError` (never a silent NaN).
* ``sx`` or ``sy`` -> 0 (needle / pancake ellipsoids): the NDF is evaluated in the
  division-free form ``sx^3 sy^3 / (pi Q^2)``; ``Q`` is clamped at ``TINY`` so a
  degenerate ellipsoid gives a finite (possibly zero) value, never Inf/NaN.
* Both directions exactly grazing: the denominator of eq. 5 is clamped at ``TINY``.

Derivatives (:func:`specular_gradient`, :func:`eval_brdf_gradient`)
-------------------------------------------------------------------
With respect to a LOCAL rotation ``R' = R expm([omega]_x)`` at ``omega = 0`` (the columns
turn about the basis' own ``t, b, n``), ``sx``, ``sy``, ``ks`` and ``kd``. For a fit
parameterised by a rotation vector ``v`` around an initial basis, ``R(v) = R0 expm([v]_x)``,
chain with :func:`so3_right_jacobian`: ``d/dv = d/domega (at R(v)) @ J_r(v)``.

Sampling (:func:`sample_specular`, :func:`pdf_specular`)
--------------------------------------------------------
SGGX visible normals (Heitz et al. 2015) reflected about ``wi``; the pdf
``D(h) / (4 sigma(wi))`` is per steradian of ``wo`` over the whole sphere; samples below
the horizon are returned (the BRDF is 0 there).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "TINY",
    "normalize",
    "quat_to_matrix",
    "matrix_to_quat",
    "quat_multiply",
    "sggx_matrix",
    "ndf",
    "projected_area",
    "fresnel_dielectric",
    "eval_specular",
    "eval_brdf",
    "check_directions",
    "symmetry_variants",
    "align_quaternion",
    "slerp",
    "interpolate_params",
    "luminance",
    "LUMINANCE_WEIGHTS",
    "so3_hat",
    "so3_exp",
    "so3_right_jacobian",
    "specular_gradient",
    "eval_brdf_gradient",
    "sample_visible_normal",
    "sample_specular",
    "pdf_specular",
]

#: Smallest positive value used to guard denominators (documented at each use).
TINY = 1e-30

#: Rec. 709 / sRGB luminance weights for linear RGB.
LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb):
    """Luminance of linear RGB, shape ``(..., 3) -> (...)``."""
    rgb = np.asarray(rgb)
    return rgb @ LUMINANCE_WEIGHTS.astype(rgb.dtype if rgb.dtype.kind == "f" else np.float64)


def normalize(v, axis=-1):
    """Unit vectors along ``axis``; a zero vector stays zero (guarded, no NaN)."""
    v = np.asarray(v)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 0, n, 1)


# --------------------------------------------------------------------------- rotations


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


def _basis_matrix(basis):
    basis = np.asarray(basis)
    if basis.shape[-1] == 4:
        return quat_to_matrix(basis)
    if basis.shape[-2:] == (3, 3):
        return basis
    raise ValueError(f"basis must be a quaternion (..., 4) or a matrix (..., 3, 3), got {basis.shape}")


# --------------------------------------------------------------------------- SGGX


def sggx_matrix(basis, sigma_xy):
    """SGGX matrix ``S = R diag(sx^2, sy^2, 1) R^T``.

    Parameters
    ----------
    basis : array_like, shape (..., 4) or (..., 3, 3)
        Quaternion ``(x, y, z, w)`` or rotation matrix with columns ``t, b, n``.
    sigma_xy : array_like, shape (..., 2)
        Standard deviations along ``t`` and ``b`` (along ``n`` it is 1).

    Returns
    -------
    S : ndarray, shape (..., 3, 3), symmetric positive semi-definite.
    """
    R = _basis_matrix(basis)
    sigma_xy = np.asarray(sigma_xy)
    lam = np.concatenate([sigma_xy ** 2, np.ones(sigma_xy.shape[:-1] + (1,), sigma_xy.dtype)], -1)
    return np.einsum("...ik,...k,...jk->...ij", R, lam, R)


def _local(w, R):
    """Components of directions ``w`` (..., 3) in the basis ``R`` (..., 3, 3): ``R^T w``."""
    return np.einsum("...ki,...k->...i", R, w)


def ndf(m, basis, sigma_xy):
    """SGGX distribution of normals, ``D(m) = 1 / (pi sqrt(det S) (m^T S^-1 m)^2)``.

    Evaluated in the basis of the ellipsoid in the division-free form
    ``D = sx^3 sy^3 / (pi Q^2)``, ``Q = sy^2 (m.t)^2 + sx^2 (m.b)^2 + sx^2 sy^2 (m.n)^2``,
    which is exact for every ``sx, sy > 0`` and finite for ``sx`` or ``sy`` = 0.

    Normalisation (SPEC 1): ``integral over the sphere of max(0, w.m) D(m) dm = sigma(w)``;
    ``D`` does not integrate to 1 (for ``S = I``, ``D = 1/pi``).

    Parameters
    ----------
    m : array_like, shape (..., 3)   unit micro-normals (any hemisphere: ``D(m) = D(-m)``)
    basis : shape (..., 4) or (..., 3, 3)
    sigma_xy : shape (..., 2)

    Returns
    -------
    D : ndarray, shape (...), units 1/sr.
    """
    R = _basis_matrix(basis)
    sigma_xy = np.asarray(sigma_xy)
    sx, sy = sigma_xy[..., 0], sigma_xy[..., 1]
    ml = _local(np.asarray(m), R)
    sx2, sy2 = sx * sx, sy * sy
    q = sy2 * ml[..., 0] ** 2 + sx2 * ml[..., 1] ** 2 + sx2 * sy2 * ml[..., 2] ** 2
    # Guard: Q = 0 only for a fully degenerate ellipsoid (sx = sy = 0) or m on the
    # singular set of a needle; clamp so the result is 0 / finite rather than NaN.
    return (sx2 * sx) * (sy2 * sy) / (np.pi * np.maximum(q * q, TINY))


def projected_area(w, basis, sigma_xy):
    """SGGX projected area ``sigma(w) = sqrt(w^T S w)``, shape ``(...)``.

    Computed in the ellipsoid's basis: ``sqrt(sx^2 (w.t)^2 + sy^2 (w.b)^2 + (w.n)^2)``.
    """
    R = _basis_matrix(basis)
    sigma_xy = np.asarray(sigma_xy)
    wl = _local(np.asarray(w), R)
    return np.sqrt(sigma_xy[..., 0] ** 2 * wl[..., 0] ** 2
                   + sigma_xy[..., 1] ** 2 * wl[..., 1] ** 2 + wl[..., 2] ** 2)


def fresnel_dielectric(cos_theta, ior):
    """Unpolarised Fresnel reflectance of a dielectric, light arriving from outside.

    ``cos_theta`` is clamped to [0, 1]; total internal reflection cannot occur for
    ``ior >= 1`` (from outside) and gives 1 for ``ior < 1``.
    """
    c = np.clip(np.asarray(cos_theta), 0.0, 1.0)
    g2 = ior * ior - 1.0 + c * c
    tir = g2 < 0
    g = np.sqrt(np.where(tir, 0.0, g2))
    a = (g - c) / np.maximum(g + c, TINY)
    b = (c * (g + c) - 1.0) / np.maximum(c * (g - c) + 1.0, TINY)
    return np.where(tir, 1.0, 0.5 * a * a * (1.0 + b * b))


def check_directions(*ws):
    """Raise :class:`ValueError` if any direction array contains NaN or Inf."""
    for k, w in enumerate(ws):
        w = np.asarray(w)
        if w.shape[-1:] != (3,):
            raise ValueError(f"direction argument {k} must have a last axis of 3, got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"direction argument {k} contains NaN or Inf")


def eval_specular(wi, wo, basis, sigma_xy, ior=None):
    """Specular lobe of eq. 5 for ``ks = 1``: ``F D(h) / (4 (sigma(wo) cos_i + sigma(wi) cos_o))``.

    Returns shape ``(...)``; 0 where either direction is at or below the horizon.
    """
    wi = np.asarray(wi)
    wo = np.asarray(wo)
    ci = wi[..., 2]
    co = wo[..., 2]
    h = normalize(wi + wo)
    D = ndf(h, basis, sigma_xy)
    denom = 4.0 * (projected_area(wo, basis, sigma_xy) * ci + projected_area(wi, basis, sigma_xy) * co)
    spec = D / np.maximum(denom, TINY)  # guard: both directions exactly grazing
    if ior is not None:
        spec = spec * fresnel_dielectric(np.sum(h * wi, axis=-1), ior)
    return np.where((ci > 0) & (co > 0), spec, 0.0)


def eval_brdf(wi, wo, quat_xyzw, sigma_xy, ks, kd, ior=None):
    """The pile-fabric BRDF of eq. 5, RGB.

    ``f = ks F(h.wi) D(h) / (4 (sigma(wo) cos_i + sigma(wi) cos_o)) + kd / pi``

    (the paper's ``4 cos_i cos_o (sigma_o/cos_o + sigma_i/cos_i)`` written without the
    division by the cosines). Reciprocal in ``wi, wo``.

    Parameters
    ----------
    wi, wo : array_like, shape (..., 3)
        Unit directions to the light and to the viewer, local frame (z = normal).
    quat_xyzw : array_like, shape (..., 4)   basis of the SGGX ellipsoid
    sigma_xy : array_like, shape (..., 2)    standard deviations along t and b
    ks, kd : array_like, shape (..., 3)      specular and diffuse albedo, linear RGB
    ior : float, optional
        Index of refraction of a dielectric Fresnel factor on the specular term; ``None``
        (default) means ``F = 1`` as the authors rendered.

    Returns
    -------
    f : ndarray, shape (..., 3), units 1/sr. Exactly 0 where ``cos_i <= 0`` or
        ``cos_o <= 0``. The dtype follows the inputs (float32 in, float32 out).

    Raises
    ------
    ValueError
        If a direction contains NaN or Inf.
    """
    check_directions(wi, wo)
    ks = np.asarray(ks)
    kd = np.asarray(kd)
    dtype = np.result_type(np.asarray(wi).dtype, np.asarray(wo).dtype, np.asarray(quat_xyzw).dtype,
                           np.asarray(sigma_xy).dtype, ks.dtype, kd.dtype, np.float32)
    spec = eval_specular(wi, wo, quat_xyzw, sigma_xy, ior)
    above = (np.asarray(wi)[..., 2] > 0) & (np.asarray(wo)[..., 2] > 0)
    f = ks * spec[..., None] + np.where(above[..., None], kd / np.pi, 0.0)
    return f.astype(dtype, copy=False)


# --------------------------------------------------------------------------- symmetries, interpolation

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


def interpolate_params(a, b, t):
    """Interpolate two SVBRDF parameter sets (SPEC 6).

    ``a`` and ``b`` are dicts with ``basis`` (..., 4), ``sigma`` (..., 2), ``ks`` (..., 3)
    and ``kd`` (..., 3). The basis is interpolated by slerp after choosing the symmetry
    variant of ``b`` nearest to ``a`` (so the interpolation never takes the long way round);
    sigma, ks, kd linearly. ``t`` in [0, 1] broadcasts over the leading shape.
    """
    t = np.asarray(t, dtype=np.float64)
    tb = t[..., None]
    qb = align_quaternion(b["basis"], a["basis"])
    out = {
        "basis": slerp(a["basis"], qb, t),
        "sigma": (1 - tb) * np.asarray(a["sigma"]) + tb * np.asarray(b["sigma"]),
        "ks": (1 - tb) * np.asarray(a["ks"]) + tb * np.asarray(b["ks"]),
        "kd": (1 - tb) * np.asarray(a["kd"]) + tb * np.asarray(b["kd"]),
    }
    return out


# --------------------------------------------------------------------------- derivatives
#
# The rotation is perturbed LOCALLY: R' = R expm([omega]_x), i.e. the columns of R turn
# about the basis' own t, b, n axes. Then R'^T w = R^T w + (R^T w) x omega + O(omega^2),
# so a scalar g of the local components w_l = R^T w has d g / d omega = grad(g) x w_l.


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
    (:func:`specular_gradient`). ``J_r(v) = I - (1-cos t)/t^2 [v]_x + (t - sin t)/t^3 [v]_x^2``.
    """
    _, b, c = _so3_coeffs(v)
    K = so3_hat(np.asarray(v, dtype=np.float64))
    return np.eye(3) - b[..., None, None] * K + c[..., None, None] * (K @ K)


def specular_gradient(wi, wo, basis, sigma_xy, ior=None):
    """Specular lobe of eq. 5 (``ks = 1``) and its derivatives.

    Parameters
    ----------
    wi, wo : array_like, shape (..., 3)   unit directions, local frame
    basis : shape (..., 4) or (..., 3, 3)
    sigma_xy : shape (..., 2)
    ior : float, optional   dielectric Fresnel factor (it depends on neither R nor sigma)

    Returns
    -------
    f : ndarray, shape (...)   as :func:`eval_specular`
    grad : ndarray, shape (..., 5)
        ``d f / d(omega_t, omega_b, omega_n, sx, sy)`` with the local rotation
        ``R' = R expm([omega]_x)`` at ``omega = 0``. 0 where ``f`` is the documented zero
        (below the horizon). Where a guard clamps (``Q^2`` or the denominator at ``TINY``)
        the clamp's derivative, 0, is used.
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    R = np.asarray(_basis_matrix(basis), dtype=np.float64)
    sig = np.asarray(sigma_xy, dtype=np.float64)
    sx, sy = sig[..., 0], sig[..., 1]
    sx2, sy2 = sx * sx, sy * sy
    ci, co = wi[..., 2], wo[..., 2]
    h = normalize(wi + wo)
    m = _local(h, R)
    a = _local(wi, R)
    b = _local(wo, R)
    # D and its derivatives (Q^2 clamp as in ndf)
    q = sy2 * m[..., 0] ** 2 + sx2 * m[..., 1] ** 2 + sx2 * sy2 * m[..., 2] ** 2
    q2 = np.maximum(q * q, TINY)
    D = (sx2 * sx) * (sy2 * sy) / (np.pi * q2)
    dD_dq = np.where(q * q > TINY, -2.0 * D / np.where(q != 0, q, 1.0), 0.0)
    grad_q = 2.0 * np.stack([sy2 * m[..., 0], sx2 * m[..., 1], sx2 * sy2 * m[..., 2]], -1)
    dD_dw = dD_dq[..., None] * np.cross(grad_q, m)
    dD_dsx = 3 * sx2 * sy2 * sy / (np.pi * q2) + dD_dq * 2 * sx * (m[..., 1] ** 2 + sy2 * m[..., 2] ** 2)
    dD_dsy = 3 * sx2 * sx * sy2 / (np.pi * q2) + dD_dq * 2 * sy * (m[..., 0] ** 2 + sx2 * m[..., 2] ** 2)

    # sigma(w) and its derivatives (guard: sigma = 0 only for a needle seen end-on)
    def _sig(w):
        s = np.sqrt(sx2 * w[..., 0] ** 2 + sy2 * w[..., 1] ** 2 + w[..., 2] ** 2)
        sg = np.maximum(s, TINY)[..., None]
        g = np.stack([sx2 * w[..., 0], sy2 * w[..., 1], w[..., 2]], -1) / sg
        return s, np.cross(g, w), sx * w[..., 0] ** 2 / sg[..., 0], sy * w[..., 1] ** 2 / sg[..., 0]

    si, dsi_dw, dsi_dsx, dsi_dsy = _sig(a)
    so, dso_dw, dso_dsx, dso_dsy = _sig(b)
    den = 4.0 * (so * ci + si * co)
    live = den >= TINY  # guard: both directions grazing -> value D / TINY, derivative 0
    den_g = np.maximum(den, TINY)
    f = D / den_g
    ddw = 4.0 * (dso_dw * ci[..., None] + dsi_dw * co[..., None])
    ddsx = 4.0 * (dso_dsx * ci + dsi_dsx * co)
    ddsy = 4.0 * (dso_dsy * ci + dsi_dsy * co)
    gw = (dD_dw - f[..., None] * ddw) / den_g[..., None]
    gsx = (dD_dsx - f * ddsx) / den_g
    gsy = (dD_dsy - f * ddsy) / den_g
    grad = np.concatenate([gw, gsx[..., None], gsy[..., None]], -1)
    grad = np.where(live[..., None], grad, 0.0)
    if ior is not None:
        F = fresnel_dielectric(np.sum(h * wi, axis=-1), ior)
        f = f * F
        grad = grad * F[..., None]
    above = (ci > 0) & (co > 0)
    return np.where(above, f, 0.0), np.where(above[..., None], grad, 0.0)


def eval_brdf_gradient(wi, wo, quat_xyzw, sigma_xy, ks, kd, ior=None):
    """The BRDF of eq. 5 and its derivatives with respect to the fit parameters.

    Arguments as :func:`eval_brdf` (``ks``, ``kd`` of shape ``(..., C)``, any ``C``).

    Returns
    -------
    f : ndarray, shape (..., C)   as :func:`eval_brdf` (float64)
    grad : ndarray, shape (..., C, 7)
        For channel ``c``: ``[df/domega_t, df/domega_b, df/domega_n, df/dsx, df/dsy,
        df/dks_c, df/dkd_c]`` with the local rotation ``R' = R expm([omega]_x)``
        (see :func:`specular_gradient`): the first five are ``ks_c`` times the specular
        gradient, ``df/dks_c`` is the specular value, ``df/dkd_c = 1/pi``; all 0 below
        the horizon. Same layout as :func:`pilefit.kernels.eval_brdf_batch_grad`.
    """
    check_directions(wi, wo)
    ks = np.asarray(ks, dtype=np.float64)
    kd = np.asarray(kd, dtype=np.float64)
    spec, g = specular_gradient(wi, wo, quat_xyzw, sigma_xy, ior)
    above = (np.asarray(wi)[..., 2] > 0) & (np.asarray(wo)[..., 2] > 0)
    f = ks * spec[..., None] + np.where(above[..., None], kd / np.pi, 0.0)
    shape = np.broadcast_shapes(f.shape, kd.shape)
    f = np.broadcast_to(f, shape)
    geo = ks[..., None] * g[..., None, :]
    dks = np.broadcast_to(spec[..., None], shape)
    dkd = np.broadcast_to(np.where(above[..., None], 1.0 / np.pi, 0.0), shape)
    geo = np.broadcast_to(geo, shape + (5,))
    grad = np.concatenate([geo, dks[..., None], dkd[..., None]], -1)
    return np.array(f), grad


# --------------------------------------------------------------------------- sampling
#
# Visible normals of the SGGX (Heitz et al. 2015, sec. 5 and supplemental). The SGGX
# ellipsoid is E = {x : x^T S x <= 1} = S^(-1/2) B (B the unit ball); its normal at
# x = S^(-1/2) u (|u| = 1) is proportional to S^(1/2) u, and the lines parallel to wi
# through E map to lines parallel to v = S^(1/2) wi through B. A point uniform on the
# disk of B seen along v, lifted to the hemisphere of B facing v, is therefore a point
# uniform on E's projected area seen along wi, and m = normalize(S^(1/2) u) is
# distributed as the visible normals D_wi(m) = max(0, wi.m) D(m) / sigma(wi).
# (This uses the symmetric square root R diag(sx, sy, 1) R^T in place of the
# supplemental's Cholesky-like factor of S projected onto a frame around wi; both map the
# disk sample to the same distribution, which the tests check by a chi-square test.)


def _frame_around(v):
    """Two unit vectors completing the unit ``v`` (..., 3) to a right-handed frame.

    Branch-free construction (Duff et al. 2017), valid for every unit ``v``."""
    sgn = np.where(v[..., 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sgn + v[..., 2])
    b = v[..., 0] * v[..., 1] * a
    e1 = np.stack([1 + sgn * v[..., 0] ** 2 * a, sgn * b, -sgn * v[..., 0]], -1)
    e2 = np.stack([b, sgn + v[..., 1] ** 2 * a, -v[..., 1]], -1)
    return e1, e2


def sample_visible_normal(wi, basis, sigma_xy, u1, u2):
    """Sample a micro-normal ``m`` from the visible-normal distribution of the SGGX.

    Parameters
    ----------
    wi : array_like, shape (..., 3)   unit direction (any hemisphere)
    basis : shape (..., 4) or (..., 3, 3);  sigma_xy : shape (..., 2), both ``> 0``
    u1, u2 : array_like, shape (...)   uniform numbers in [0, 1)

    Returns
    -------
    m : ndarray, shape (..., 3), unit, with ``m.wi >= 0``, distributed with density
        ``max(0, wi.m) D(m) / sigma(wi)`` over the solid angle of ``m``.
    """
    wi = np.asarray(wi, dtype=np.float64)
    R = np.asarray(_basis_matrix(basis), dtype=np.float64)
    sig = np.asarray(sigma_xy, dtype=np.float64)
    lam = np.concatenate([sig, np.ones(sig.shape[:-1] + (1,))], -1)
    # S^(1/2) x = R diag(sx, sy, 1) R^T x
    def sqrt_s(x):
        return np.einsum("...ik,...k->...i", R, lam * _local(x, R))
    v = normalize(sqrt_s(wi))  # guard: zero only for a needle (sx = 0) seen end-on
    e1, e2 = _frame_around(v)
    # uniform disk sample (polar map), lifted to the hemisphere facing v
    r = np.sqrt(np.asarray(u1, dtype=np.float64))
    phi = 2.0 * np.pi * np.asarray(u2, dtype=np.float64)
    d1, d2 = r * np.cos(phi), r * np.sin(phi)
    d3 = np.sqrt(np.maximum(1.0 - d1 * d1 - d2 * d2, 0.0))
    u = d1[..., None] * e1 + d2[..., None] * e2 + d3[..., None] * v
    return normalize(sqrt_s(u))


def pdf_specular(wi, wo, basis, sigma_xy):
    """Density of :func:`sample_specular`: ``D(h) / (4 sigma(wi))`` per steradian of ``wo``.

    Defined over the whole sphere of ``wo`` (it integrates to 1 there), ``h = normalize(wi + wo)``;
    ``0`` for ``wo = -wi`` (guard: no half vector). Shapes ``(..., 3) -> (...)``.
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    hs = wi + wo
    ok = np.linalg.norm(hs, axis=-1) > 0
    h = normalize(hs)
    s = np.maximum(projected_area(wi, basis, sigma_xy), TINY)  # guard: needle seen end-on
    return np.where(ok, ndf(h, basis, sigma_xy) / (4.0 * s), 0.0)


def sample_specular(wi, basis, sigma_xy, u1, u2):
    """Importance-sample ``wo`` for the specular lobe of eq. 5 (SGGX visible normals).

    A visible normal ``m`` is drawn (:func:`sample_visible_normal`) and ``wi`` is reflected
    about it, ``wo = 2 (wi.m) m - wi``. This is the SGGX specular phase function; the
    eq. 5 lobe ``D / (4 (sigma_o cos_i + sigma_i cos_o))`` differs from it by the factor
    ``sigma_i cos_o / (sigma_o cos_i + sigma_i cos_o)`` in ``(0, 1)`` at ``cos_o > 0``, so
    the weight ``f cos_o / pdf`` of a sample is bounded by ``ks`` (zero-variance for a lobe
    that is ``D/(4 sigma_i)`` itself).

    Parameters
    ----------
    wi : array_like, shape (..., 3)   unit direction towards the light, ``wi.z > 0``
    basis : shape (..., 4) or (..., 3, 3);  sigma_xy : shape (..., 2)
    u1, u2 : array_like, shape (...)   uniform numbers in [0, 1)

    Returns
    -------
    wo : ndarray, shape (..., 3), unit. It may lie below the horizon (``wo.z <= 0``):
        such a sample is returned as is, and the BRDF is the documented 0 there, so it
        contributes nothing (it is not re-drawn; the probability of that is the lost
        fraction ``1 - integral over the upper hemisphere of pdf``).
    pdf : ndarray, shape (...)
        ``D(h) / (4 sigma(wi))`` with respect to the solid angle of ``wo`` on the whole
        sphere (:func:`pdf_specular`).

    Raises
    ------
    ValueError
        If ``wi`` contains NaN / Inf.
    """
    check_directions(wi)
    wi = np.asarray(wi, dtype=np.float64)
    m = sample_visible_normal(wi, basis, sigma_xy, u1, u2)
    wo = normalize(2.0 * np.sum(wi * m, axis=-1, keepdims=True) * m - wi)
    return wo, pdf_specular(wi, wo, basis, sigma_xy)
