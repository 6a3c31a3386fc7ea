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

Where the rest lives (every name below is re-exported here, so ``from pilefit.model import X``
keeps working): unit vectors, quaternions, symmetries of ``S``, slerp and SO(3) in
:mod:`pilefit.rotations`; ``S``, ``D`` and ``sigma`` of the SGGX in :mod:`pilefit.sggx`; the
visible-normal sampler of the specular lobe (:func:`sample_specular`, :func:`pdf_specular`) in
:mod:`pilefit.sampling`.
"""

from __future__ import annotations

import numpy as np

# re-exported: the documented home of these names is their own module (see above)
from .rotations import (  # noqa: F401
    align_quaternion,
    basis_matrix,
    check_directions,
    matrix_to_quat,
    normalize,
    quat_multiply,
    quat_to_matrix,
    slerp,
    so3_exp,
    so3_hat,
    so3_right_jacobian,
    symmetry_variants,
    to_local,
)
from .sampling import pdf_specular, sample_specular, sample_visible_normal  # noqa: F401
from .sggx import TINY, ndf, projected_area, sggx_matrix  # noqa: F401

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

#: Rec. 709 / sRGB luminance weights for linear RGB.
LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb):
    """Luminance of linear RGB, shape ``(..., 3) -> (...)``, in the array's float type.

    ``0.2126 R + 0.7152 G + 0.0722 B`` added in that order, element by element (not a BLAS
    matrix-vector product, whose summation order and use of FMA depend on the array's shape
    and the CPU): a texel's luminance does not depend on what else is in the array.
    """
    rgb = np.asarray(rgb)
    w = LUMINANCE_WEIGHTS.astype(rgb.dtype if rgb.dtype.kind == "f" else np.float64)
    return rgb[..., 0] * w[0] + rgb[..., 1] * w[1] + rgb[..., 2] * w[2]


# --------------------------------------------------------------------------- eq. 5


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


# --------------------------------------------------------------------------- interpolation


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
    R = np.asarray(basis_matrix(basis), dtype=np.float64)
    sig = np.asarray(sigma_xy, dtype=np.float64)
    sx, sy = sig[..., 0], sig[..., 1]
    sx2, sy2 = sx * sx, sy * sy
    ci, co = wi[..., 2], wo[..., 2]
    h = normalize(wi + wo)
    m = to_local(h, R)
    a = to_local(wi, R)
    b = to_local(wo, R)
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
