"""Compiled (numba) kernels of the eq. 5 BRDF, tested against :mod:`pilefit.model`.

The NumPy code in :mod:`pilefit.model` is the readable reference; everything here
computes the same numbers (``rtol ~ 1e-12`` in float64) with the same guards.
All kernels are ``@njit(cache=True)`` with ``fastmath=False`` and may be called from
other numba code as well as from Python.

Conventions (as in :mod:`pilefit.model`, SPEC 1): directions are unit 3-vectors in the
local frame (z = macroscopic normal), pointing away from the surface; ``R`` is a
``(3, 3)`` float64 rotation with columns ``t, b, n``; ``S = R diag(sx^2, sy^2, 1) R^T``.

Scalar API (for use inside other numba code)
--------------------------------------------
``specular_value(wix, wiy, wiz, wox, woy, woz, R, sx, sy) -> float``
    The specular lobe of eq. 5 with ``ks = 1`` and ``F = 1``:
    ``D(h) / (4 (sigma(wo) cos_i + sigma(wi) cos_o))``, units 1/sr. Returns exactly
    ``0.0`` when ``wiz <= 0`` or ``woz <= 0``. Guards as in the model: ``Q^2`` and the
    denominator are clamped at ``TINY = 1e-30``. No NaN check (callers validate once).

``specular_grad(wix, wiy, wiz, wox, woy, woz, R, sx, sy, grad) -> float``
    Returns the same value and fills ``grad[0:5]`` (a float64 array of length >= 5) with
    ``d/d(omega_t, omega_b, omega_n, sx, sy)``, where the rotation is the LOCAL one,
    ``R' = R @ expm([omega]_x)`` at ``omega = 0`` (rotations about the basis' own
    ``t, b, n`` axes). Below the horizon the value and ``grad[0:5]`` are 0. For a
    parameterisation ``R(v) = R0 @ expm([v]_x)`` with ``v != 0``, evaluate at ``R(v)``
    and multiply: ``d/dv = grad[0:3] @ so3_right_jacobian(v)``.

``quat_to_matrix_nb(qx, qy, qz, qw) -> (3, 3) float64``, ``quat_to_matrix_into(qx, qy, qz, qw, R)``
    Rotation matrix of a Hamilton quaternion ``(x, y, z, w)`` (normalised first).

``so3_exp_nb(vx, vy, vz) -> (3, 3)``, ``so3_right_jacobian_nb(vx, vy, vz) -> (3, 3)``
    ``expm([v]_x)`` and the right Jacobian ``J_r(v)``, defined by
    ``expm([v + d]_x) = expm([v]_x) expm([J_r(v) d]_x) + O(d^2)``.

``sample_specular_nb(wix, wiy, wiz, R, sx, sy, u1, u2, wo) -> pdf``
    Numba twin of :func:`pilefit.model.sample_specular`: fills ``wo[0:3]`` with the
    direction reflected about an SGGX visible normal drawn with the uniform numbers
    ``u1, u2`` (the same mapping, so the same ``wo`` as the NumPy reference) and returns
    its pdf ``D(h) / (4 sigma(wi))`` per steradian of ``wo`` on the whole sphere. ``wo``
    may be below the horizon (the BRDF is 0 there; the sample is not re-drawn).

``pdf_specular_nb(wix, wiy, wiz, wox, woy, woz, R, sx, sy) -> float``
    That pdf for a given ``wo`` (0 for ``wo = -wi``).

Batch API (parallel over texels with ``prange``)
------------------------------------------------
``eval_brdf_batch(wi, wo, R, sigma, ks, kd) -> out``
    ``wi, wo``: (N, P, 3) per-texel light / view directions; ``R``: (N, 3, 3);
    ``sigma``: (N, 2); ``ks, kd``: (N, C). Returns ``out`` (N, P, C),
    ``f = ks * specular + kd / pi``, exactly 0 below the horizon. The dtype of ``out`` is
    that of ``wi`` (float32 in, float32 out; arithmetic in float64). Raises ``ValueError``
    if a direction is NaN / Inf or a shape is wrong. This is a thin Python function; from
    numba code call the compiled core ``eval_brdf_batch_nb`` (same arguments and result;
    shape and NaN errors are raised as ``ValueError`` there too, a wrong number of
    dimensions is a numba typing error).

``eval_brdf_batch_grad(wi, wo, R, sigma, ks, kd) -> (out, grad)``
    ``out`` as above; ``grad`` (N, P, C, 7) float64 with, for channel ``c``:
    ``[df/domega_t, df/domega_b, df/domega_n, df/dsx, df/dsy, df/dks_c, df/dkd_c]``
    (local rotation as in :func:`specular_grad`). The rotation and sigma entries are
    ``ks_c`` times the specular gradient; ``df/dks_c`` is the specular value and
    ``df/dkd_c = 1/pi`` (both 0 below the horizon). For a luminance-only fit pass
    ``C = 1``. Compiled core for numba code: ``eval_brdf_batch_grad_nb``.

The light-transport terms (masking, multiple scattering, the second lobe) on top of these
kernels are :mod:`pilefit.terms_kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .model import TINY

__all__ = [
    "specular_value",
    "specular_grad",
    "eval_brdf_batch",
    "eval_brdf_batch_grad",
    "eval_brdf_batch_nb",
    "eval_brdf_batch_grad_nb",
    "quat_to_matrix_nb",
    "quat_to_matrix_into",
    "so3_exp_nb",
    "so3_right_jacobian_nb",
    "sample_specular_nb",
    "pdf_specular_nb",
]

#: ``1 / pi``, the Lambertian factor of eq. 5 (one definition for the package).
INV_PI = 1.0 / math.pi



@njit(cache=True, fastmath=False)
def quat_to_matrix_into(qx, qy, qz, qw, R):
    """Fill ``R`` (3, 3) with the rotation of the quaternion ``(x, y, z, w)`` (normalised).

    A zero quaternion gives the identity (guard; callers validate their inputs)."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not n > 0.0:
        x, y, z, w = 0.0, 0.0, 0.0, 1.0
    else:
        x, y, z, w = qx / n, qy / n, qz / n, qw / n
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - z * w)
    R[0, 2] = 2 * (x * z + y * w)
    R[1, 0] = 2 * (x * y + z * w)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - x * w)
    R[2, 0] = 2 * (x * z - y * w)
    R[2, 1] = 2 * (y * z + x * w)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@njit(cache=True, fastmath=False)
def quat_to_matrix_nb(qx, qy, qz, qw):
    """Rotation matrix (3, 3) float64 of the quaternion ``(x, y, z, w)``; columns t, b, n."""
    R = np.empty((3, 3))
    quat_to_matrix_into(qx, qy, qz, qw, R)
    return R


@njit(cache=True, fastmath=False)
def so3_exp_nb(vx, vy, vz):
    """``expm([v]_x)`` (Rodrigues), (3, 3); Taylor series below ``|v| = 1e-4``."""
    th2 = vx * vx + vy * vy + vz * vz
    th = math.sqrt(th2)
    if th < 1e-4:  # guard: sin(th)/th and (1-cos th)/th^2 lose precision
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    K = np.array([[0.0, -vz, vy], [vz, 0.0, -vx], [-vy, vx, 0.0]])
    return np.eye(3) + a * K + b * (K @ K)


@njit(cache=True, fastmath=False)
def so3_right_jacobian_nb(vx, vy, vz):
    """Right Jacobian of SO(3), ``I - (1-cos th)/th^2 [v]_x + (th - sin th)/th^3 [v]_x^2``."""
    th2 = vx * vx + vy * vy + vz * vz
    th = math.sqrt(th2)
    if th < 1e-4:  # guard: Taylor series of both coefficients
        b = 0.5 - th2 / 24.0
        c = 1.0 / 6.0 - th2 / 120.0
    else:
        b = (1.0 - math.cos(th)) / th2
        c = (th - math.sin(th)) / (th2 * th)
    K = np.array([[0.0, -vz, vy], [vz, 0.0, -vx], [-vy, vx, 0.0]])
    return np.eye(3) - b * K + c * (K @ K)


@njit(cache=True, fastmath=False, inline="always")
def _local(R, x, y, z):
    """``R^T w``: components of ``w`` along t, b, n."""
    return (R[0, 0] * x + R[1, 0] * y + R[2, 0] * z,
            R[0, 1] * x + R[1, 1] * y + R[2, 1] * z,
            R[0, 2] * x + R[1, 2] * y + R[2, 2] * z)


@njit(cache=True, fastmath=False, inline="always")
def _local9(r00, r01, r02, r10, r11, r12, r20, r21, r22, x, y, z):
    """:func:`_local` from the nine entries of ``R`` (scalars, for the vectorised loops)."""
    return (r00 * x + r10 * y + r20 * z,
            r01 * x + r11 * y + r21 * z,
            r02 * x + r12 * y + r22 * z)


@njit(cache=True, fastmath=False, inline="always")
def _spec_core(wix, wiy, wiz, wox, woy, woz,
               r00, r01, r02, r10, r11, r12, r20, r21, r22, sx2, sy2, c):
    """Eq. 5 specular lobe from per-texel constants (``c = sx^3 sy^3 / pi``), both cosines > 0.

    The half vector's local components are ``m = (R^T wi + R^T wo) / |wi + wo|`` (one
    transform per direction); ``Q(m) = Q(R^T (wi + wo)) / |wi + wo|^2``.
    """
    a0, a1, a2 = _local9(r00, r01, r02, r10, r11, r12, r20, r21, r22, wix, wiy, wiz)
    b0, b1, b2 = _local9(r00, r01, r02, r10, r11, r12, r20, r21, r22, wox, woy, woz)
    m0, m1, m2 = a0 + b0, a1 + b1, a2 + b2
    hh = m0 * m0 + m1 * m1 + m2 * m2  # |wi + wo|^2 > 0 since both cosines are > 0
    qn = (sy2 * m0 * m0 + sx2 * m1 * m1 + sx2 * sy2 * m2 * m2) / hh
    sig_i = math.sqrt(sx2 * a0 * a0 + sy2 * a1 * a1 + a2 * a2)
    sig_o = math.sqrt(sx2 * b0 * b0 + sy2 * b1 * b1 + b2 * b2)
    den = 4.0 * (sig_o * wiz + sig_i * woz)
    # guards: Q^2 (degenerate ellipsoid) and the denominator (both grazing) clamped at TINY
    return c / (max(qn * qn, TINY) * max(den, TINY))


@njit(cache=True, fastmath=False)
def specular_value(wix, wiy, wiz, wox, woy, woz, R, sx, sy):
    """Eq. 5 specular lobe, ``ks = F = 1``; 0.0 when ``wiz <= 0`` or ``woz <= 0``."""
    if not (wiz > 0.0 and woz > 0.0):
        return 0.0
    sx2, sy2 = sx * sx, sy * sy
    return _spec_core(wix, wiy, wiz, wox, woy, woz,
                      R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2],
                      sx2, sy2, (sx2 * sx) * (sy2 * sy) / math.pi)


@njit(cache=True, fastmath=False, inline="always")
def _spec_grad_core(wix, wiy, wiz, wox, woy, woz,
                    r00, r01, r02, r10, r11, r12, r20, r21, r22, sx, sy):
    """Value and the five derivatives of the lobe, both cosines > 0, branch-free (selects).

    The gradient with respect to the local rotation of a scalar ``g(R^T w)`` is
    ``grad_local(g) x (R^T w)`` (cross product), since ``R'^T w = R^T w + R^T w x omega``.
    Where a guard clamps (``Q^2`` or the denominator at ``TINY``) the clamp's derivative,
    0, is used, as in :func:`pilefit.model.specular_gradient`.
    """
    sx2, sy2 = sx * sx, sy * sy
    a0, a1, a2 = _local9(r00, r01, r02, r10, r11, r12, r20, r21, r22, wix, wiy, wiz)
    b0, b1, b2 = _local9(r00, r01, r02, r10, r11, r12, r20, r21, r22, wox, woy, woz)
    m0, m1, m2 = a0 + b0, a1 + b1, a2 + b2
    inv_hn = 1.0 / math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)  # |wi + wo| > 0 above the horizon
    m0, m1, m2 = m0 * inv_hn, m1 * inv_hn, m2 * inv_hn
    q = sy2 * m0 * m0 + sx2 * m1 * m1 + sx2 * sy2 * m2 * m2
    q_live = q * q > TINY
    q2 = q * q if q_live else TINY  # guard: degenerate ellipsoid
    inv_piq2 = 1.0 / (math.pi * q2)
    D = (sx2 * sx) * (sy2 * sy) * inv_piq2
    dDdq = -2.0 * D / q if q_live else 0.0
    sig_i = math.sqrt(sx2 * a0 * a0 + sy2 * a1 * a1 + a2 * a2)
    sig_o = math.sqrt(sx2 * b0 * b0 + sy2 * b1 * b1 + b2 * b2)
    den = 4.0 * (sig_o * wiz + sig_i * woz)
    d_live = den >= TINY  # guard: both grazing -> value D / TINY, derivatives 0
    inv_den = 1.0 / (den if d_live else TINY)
    f = D * inv_den
    # dQ/domega = grad Q x m, grad Q = 2 (sy^2 m0, sx^2 m1, sx^2 sy^2 m2)
    gq0, gq1, gq2 = 2.0 * sy2 * m0, 2.0 * sx2 * m1, 2.0 * sx2 * sy2 * m2
    dq_w0 = gq1 * m2 - gq2 * m1
    dq_w1 = gq2 * m0 - gq0 * m2
    dq_w2 = gq0 * m1 - gq1 * m0
    # d sigma / d omega = grad sigma x w (guard: sigma = 0 only for a needle seen end-on)
    isi = 1.0 / max(sig_i, TINY)
    iso = 1.0 / max(sig_o, TINY)
    gi0, gi1, gi2 = sx2 * a0 * isi, sy2 * a1 * isi, a2 * isi
    go0, go1, go2 = sx2 * b0 * iso, sy2 * b1 * iso, b2 * iso
    dsi_w0 = gi1 * a2 - gi2 * a1
    dsi_w1 = gi2 * a0 - gi0 * a2
    dsi_w2 = gi0 * a1 - gi1 * a0
    dso_w0 = go1 * b2 - go2 * b1
    dso_w1 = go2 * b0 - go0 * b2
    dso_w2 = go0 * b1 - go1 * b0
    fd = 4.0 * f * inv_den  # f / den * d(den)/d(.), den = 4 (sigma_o cos_i + sigma_i cos_o)
    g0 = dDdq * dq_w0 * inv_den - fd * (dso_w0 * wiz + dsi_w0 * woz)
    g1 = dDdq * dq_w1 * inv_den - fd * (dso_w1 * wiz + dsi_w1 * woz)
    g2 = dDdq * dq_w2 * inv_den - fd * (dso_w2 * wiz + dsi_w2 * woz)
    # sigma derivatives: D = sx^3 sy^3 / (pi Q^2)
    dD_sx = 3.0 * sx2 * (sy2 * sy) * inv_piq2 + dDdq * 2.0 * sx * (m1 * m1 + sy2 * m2 * m2)
    dD_sy = 3.0 * (sx2 * sx) * sy2 * inv_piq2 + dDdq * 2.0 * sy * (m0 * m0 + sx2 * m2 * m2)
    g3 = dD_sx * inv_den - fd * (sx * b0 * b0 * iso * wiz + sx * a0 * a0 * isi * woz)
    g4 = dD_sy * inv_den - fd * (sy * b1 * b1 * iso * wiz + sy * a1 * a1 * isi * woz)
    if not d_live:
        g0 = g1 = g2 = g3 = g4 = 0.0
    return f, g0, g1, g2, g3, g4


@njit(cache=True, fastmath=False)
def specular_grad(wix, wiy, wiz, wox, woy, woz, R, sx, sy, grad):
    """Value of :func:`specular_value` and ``grad[0:5] = d/d(omega_t, omega_b, omega_n, sx, sy)``.

    Local rotation ``R' = R expm([omega]_x)`` at ``omega = 0``; value and ``grad[0:5]`` are 0
    when ``wiz <= 0`` or ``woz <= 0``.
    """
    if not (wiz > 0.0 and woz > 0.0):
        for k in range(5):
            grad[k] = 0.0
        return 0.0
    f, g0, g1, g2, g3, g4 = _spec_grad_core(
        wix, wiy, wiz, wox, woy, woz,
        R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2], sx, sy)
    grad[0], grad[1], grad[2], grad[3], grad[4] = g0, g1, g2, g3, g4
    return f


#: Largest finite float64; ``not abs(x) <= _FMAX`` is True exactly for NaN and +-Inf.
_FMAX = 1.7976931348623157e308


@njit(cache=True, fastmath=False)
def _check_shapes(wi, wo, R, sigma, ks, kd):
    N, P = wi.shape[0], wi.shape[1]
    if wi.shape[2] != 3 or wo.shape[0] != N or wo.shape[1] != P or wo.shape[2] != 3:
        raise ValueError("eval_brdf_batch: wi and wo must both have shape (N, P, 3)")
    if R.shape[0] != N or R.shape[1] != 3 or R.shape[2] != 3:
        raise ValueError("eval_brdf_batch: R must have shape (N, 3, 3)")
    if sigma.shape[0] != N or sigma.shape[1] != 2:
        raise ValueError("eval_brdf_batch: sigma must have shape (N, 2)")
    if ks.shape[0] != N or kd.shape[0] != N or ks.shape[1] != kd.shape[1]:
        raise ValueError("eval_brdf_batch: ks and kd must both have shape (N, C)")


def _check_ndim(wi, wo, R, sigma, ks, kd):
    for name, a, nd in (("wi", wi, 3), ("wo", wo, 3), ("R", R, 3), ("sigma", sigma, 2), ("ks", ks, 2),
                        ("kd", kd, 2)):
        if not isinstance(a, np.ndarray) or a.ndim != nd or a.dtype.kind not in "fiu":
            raise ValueError(f"eval_brdf_batch: {name} must be a real array with {nd} dimensions, got "
                             f"{getattr(a, 'shape', type(a))} {getattr(a, 'dtype', '')}")


def eval_brdf_batch(wi, wo, R, sigma, ks, kd):
    """Eq. 5 BRDF for per-texel pairs: (N, P, 3) x2, (N, 3, 3), (N, 2), (N, C) x2 -> (N, P, C).

    Python entry point (checks the number of dimensions, then calls the compiled
    :func:`eval_brdf_batch_nb`, which numba code may call directly). See the module docstring.
    """
    _check_ndim(wi, wo, R, sigma, ks, kd)
    return eval_brdf_batch_nb(wi, wo, R, sigma, ks, kd)


def eval_brdf_batch_grad(wi, wo, R, sigma, ks, kd):
    """:func:`eval_brdf_batch` and its derivatives ``(N, P, C, 7)``; compiled core
    :func:`eval_brdf_batch_grad_nb`. Layout in the module docstring."""
    _check_ndim(wi, wo, R, sigma, ks, kd)
    return eval_brdf_batch_grad_nb(wi, wo, R, sigma, ks, kd)


@njit(cache=True, fastmath=False, inline="always")
def _entries(R, n):
    """The nine entries of ``R[n]`` (row-major) as float64 scalars."""
    return (float(R[n, 0, 0]), float(R[n, 0, 1]), float(R[n, 0, 2]),
            float(R[n, 1, 0]), float(R[n, 1, 1]), float(R[n, 1, 2]),
            float(R[n, 2, 0]), float(R[n, 2, 1]), float(R[n, 2, 2]))


@njit(cache=True, fastmath=False, inline="always")
def _pair(wi, wo, n, p):
    """``wi[n, p], wo[n, p]`` as six float64 scalars."""
    return (float(wi[n, p, 0]), float(wi[n, p, 1]), float(wi[n, p, 2]),
            float(wo[n, p, 0]), float(wo[n, p, 1]), float(wo[n, p, 2]))


@njit(cache=True, fastmath=False, inline="always")
def _nonfinite6(a, b, c, d, e, f):
    """True if any of six direction components is NaN or Inf (their sum is finite iff all
    are, for |w| ~ 1; a component beyond 1e307 also counts as bad)."""
    return not (abs(a + b + c + d + e + f) <= _FMAX)


@njit(cache=True, fastmath=False, parallel=True)
def eval_brdf_batch_nb(wi, wo, R, sigma, ks, kd):
    """Compiled core of :func:`eval_brdf_batch` (callable from numba code)."""
    _check_shapes(wi, wo, R, sigma, ks, kd)
    N, P, C = wi.shape[0], wi.shape[1], ks.shape[1]
    out = np.empty((N, P, C), dtype=wi.dtype)
    bad = np.zeros(N, dtype=np.bool_)
    for n in prange(N):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _entries(R, n)
        sx = float(sigma[n, 0])
        sy = float(sigma[n, 1])
        sx2, sy2 = sx * sx, sy * sy
        c = (sx2 * sx) * (sy2 * sy) / math.pi
        # Branch-free inner loop (LLVM vectorises it): the lobe is computed for every pair
        # and replaced by the documented 0 below the horizon by a select.
        # NaN / Inf check folded into the same pass (:func:`_nonfinite6`).
        nonfinite = False
        if C == 1:  # luminance: one fused pass
            k0 = float(ks[n, 0])
            d0 = float(kd[n, 0]) * INV_PI
            for p in range(P):
                wix, wiy, wiz, wox, woy, woz = _pair(wi, wo, n, p)
                nonfinite |= _nonfinite6(wix, wiy, wiz, wox, woy, woz)
                s = _spec_core(wix, wiy, wiz, wox, woy, woz,
                               r00, r01, r02, r10, r11, r12, r20, r21, r22, sx2, sy2, c)
                out[n, p, 0] = k0 * s + d0 if (wiz > 0.0) & (woz > 0.0) else 0.0
        else:  # the lobe once per pair, then the channels
            spec = np.empty(P)
            for p in range(P):
                wix, wiy, wiz, wox, woy, woz = _pair(wi, wo, n, p)
                nonfinite |= _nonfinite6(wix, wiy, wiz, wox, woy, woz)
                s = _spec_core(wix, wiy, wiz, wox, woy, woz,
                               r00, r01, r02, r10, r11, r12, r20, r21, r22, sx2, sy2, c)
                spec[p] = s if (wiz > 0.0) & (woz > 0.0) else 0.0
            for p in range(P):
                above = (wi[n, p, 2] > 0.0) & (wo[n, p, 2] > 0.0)
                for ch in range(C):
                    out[n, p, ch] = ks[n, ch] * spec[p] + (kd[n, ch] * INV_PI if above else 0.0)
        bad[n] = nonfinite
    if bad.any():
        raise ValueError("eval_brdf_batch: a direction contains NaN or Inf")
    return out


@njit(cache=True, fastmath=False, parallel=True)
def eval_brdf_batch_grad_nb(wi, wo, R, sigma, ks, kd):
    """Compiled core of :func:`eval_brdf_batch_grad` (callable from numba code)."""
    _check_shapes(wi, wo, R, sigma, ks, kd)
    N, P, C = wi.shape[0], wi.shape[1], ks.shape[1]
    out = np.empty((N, P, C), dtype=wi.dtype)
    grad = np.empty((N, P, C, 7))
    bad = np.zeros(N, dtype=np.bool_)
    for n in prange(N):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _entries(R, n)
        sx = float(sigma[n, 0])
        sy = float(sigma[n, 1])
        # branch-free inner loop (vectorised); below the horizon a select gives the zeros
        g = np.empty((6, P))
        nonfinite = False
        for p in range(P):
            wix, wiy, wiz, wox, woy, woz = _pair(wi, wo, n, p)
            nonfinite |= _nonfinite6(wix, wiy, wiz, wox, woy, woz)
            f, g0, g1, g2, g3, g4 = _spec_grad_core(
                wix, wiy, wiz, wox, woy, woz, r00, r01, r02, r10, r11, r12, r20, r21, r22, sx, sy)
            above = (wiz > 0.0) & (woz > 0.0)
            g[0, p] = f if above else 0.0
            g[1, p] = g0 if above else 0.0
            g[2, p] = g1 if above else 0.0
            g[3, p] = g2 if above else 0.0
            g[4, p] = g3 if above else 0.0
            g[5, p] = g4 if above else 0.0
        bad[n] = nonfinite
        for p in range(P):
            above = (wi[n, p, 2] > 0.0) & (wo[n, p, 2] > 0.0)
            s = g[0, p]
            for c in range(C):
                k = float(ks[n, c])
                out[n, p, c] = k * s + (kd[n, c] * INV_PI if above else 0.0)
                for j in range(5):
                    grad[n, p, c, j] = k * g[j + 1, p]
                grad[n, p, c, 5] = s
                grad[n, p, c, 6] = INV_PI if above else 0.0
    if bad.any():
        raise ValueError("eval_brdf_batch_grad: a direction contains NaN or Inf")
    return out, grad


@njit(cache=True, fastmath=False)
def pdf_specular_nb(wix, wiy, wiz, wox, woy, woz, R, sx, sy):
    """``D(h) / (4 sigma(wi))`` per steradian of ``wo``, as :func:`pilefit.model.pdf_specular`."""
    hx, hy, hz = wix + wox, wiy + woy, wiz + woz
    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
    if not hn > 0.0:  # guard: wo = -wi has no half vector
        return 0.0
    m0, m1, m2 = _local(R, hx / hn, hy / hn, hz / hn)
    a0, a1, a2 = _local(R, wix, wiy, wiz)
    sx2, sy2 = sx * sx, sy * sy
    q = sy2 * m0 * m0 + sx2 * m1 * m1 + sx2 * sy2 * m2 * m2
    D = (sx2 * sx) * (sy2 * sy) / (math.pi * max(q * q, TINY))
    sig_i = math.sqrt(sx2 * a0 * a0 + sy2 * a1 * a1 + a2 * a2)
    return D / (4.0 * max(sig_i, TINY))  # guard: needle seen end-on


@njit(cache=True, fastmath=False, inline="always")
def _stretch(R, sx, sy, x, y, z):
    """``normalize(S^(1/2) w)`` with ``S^(1/2) = R diag(sx, sy, 1) R^T`` (world components).

    Guard: the zero vector (a needle, ``sx = 0``, seen end-on) is returned unnormalised.
    """
    a0, a1, a2 = _local(R, x, y, z)
    a0 *= sx
    a1 *= sy
    vx = R[0, 0] * a0 + R[0, 1] * a1 + R[0, 2] * a2
    vy = R[1, 0] * a0 + R[1, 1] * a1 + R[1, 2] * a2
    vz = R[2, 0] * a0 + R[2, 1] * a1 + R[2, 2] * a2
    vn = math.sqrt(vx * vx + vy * vy + vz * vz)
    if vn > 0.0:
        return vx / vn, vy / vn, vz / vn
    return vx, vy, vz


@njit(cache=True, fastmath=False)
def sample_specular_nb(wix, wiy, wiz, R, sx, sy, u1, u2, wo):
    """SGGX visible-normal sample reflected about ``wi`` (see the module docstring)."""
    vx, vy, vz = _stretch(R, sx, sy, wix, wiy, wiz)  # v = normalize(S^(1/2) wi)
    # orthonormal frame around v (Duff et al. 2017), the one of pilefit.sampling's NumPy sampler
    sgn = 1.0 if vz >= 0.0 else -1.0
    aa = -1.0 / (sgn + vz)
    bb = vx * vy * aa
    e1x, e1y, e1z = 1.0 + sgn * vx * vx * aa, sgn * bb, -sgn * vx
    e2x, e2y, e2z = bb, sgn + vy * vy * aa, -vy
    # uniform disk sample (polar map), lifted to the hemisphere facing v
    r = math.sqrt(u1)
    phi = 2.0 * math.pi * u2
    d1, d2 = r * math.cos(phi), r * math.sin(phi)
    d3 = math.sqrt(max(1.0 - d1 * d1 - d2 * d2, 0.0))
    ux = d1 * e1x + d2 * e2x + d3 * vx
    uy = d1 * e1y + d2 * e2y + d3 * vy
    uz = d1 * e1z + d2 * e2z + d3 * vz
    mx, my, mz = _stretch(R, sx, sy, ux, uy, uz)  # m = normalize(S^(1/2) u)
    # reflect wi about m
    d = 2.0 * (wix * mx + wiy * my + wiz * mz)
    ox, oy, oz = d * mx - wix, d * my - wiy, d * mz - wiz
    on = math.sqrt(ox * ox + oy * oy + oz * oz)
    wo[0], wo[1], wo[2] = ox / on, oy / on, oz / on
    return pdf_specular_nb(wix, wiy, wiz, wo[0], wo[1], wo[2], R, sx, sy)


@njit(cache=True, fastmath=False, inline="always")
def brdf_from_lobe(ks_c, kd_c, spec):
    """Eq. 5 of one colour channel from its specular lobe: ``ks spec + kd / pi`` (F = 1), 1/sr.

    ``spec`` is :func:`specular_value` (ks = 1). Above the horizon only: :func:`specular_value`
    is 0 below it but ``kd / pi`` is not, so callers keep their documented 0 there. The one
    place the renderer (:mod:`pilefit.render`) and the synthesiser
    (:mod:`pilefit.btf.synth_render`) combine the lobe with the albedos.
    """
    return ks_c * spec + kd_c * INV_PI
