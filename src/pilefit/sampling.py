"""Importance sampling of the specular lobe of eq. 5: SGGX visible normals (Heitz et al. 2015)
reflected about ``wi`` (NumPy reference of :func:`pilefit.kernels.sample_specular_nb`).

The pdf ``D(h) / (4 sigma(wi))`` is per steradian of ``wo`` over the whole sphere; samples below
the horizon are returned (the BRDF is 0 there). Every name is also importable from
:mod:`pilefit.model` (which re-exports it).
"""

from __future__ import annotations

import numpy as np

from .rotations import basis_matrix, check_directions, normalize, to_local
from .sggx import TINY, ndf, projected_area

__all__ = ["sample_visible_normal", "sample_specular", "pdf_specular"]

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
    R = np.asarray(basis_matrix(basis), dtype=np.float64)
    sig = np.asarray(sigma_xy, dtype=np.float64)
    lam = np.concatenate([sig, np.ones(sig.shape[:-1] + (1,))], -1)
    # S^(1/2) x = R diag(sx, sy, 1) R^T x
    def sqrt_s(x):
        return np.einsum("...ik,...k->...i", R, lam * to_local(x, R))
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
