"""The SGGX microflake distribution (Heitz et al. 2015) in the basis of its ellipsoid (NumPy):
the matrix ``S``, the distribution of normals ``D(m)`` and the projected area ``sigma(w)``.

``S = R diag(sx^2, sy^2, 1) R^T`` with ``R = [t b n]`` (:mod:`pilefit.rotations`); the scale is
fixed by ``sz = 1``. Degenerate ellipsoids (``sx`` or ``sy`` -> 0) give finite values: ``D`` is
evaluated in the division-free form ``sx^3 sy^3 / (pi Q^2)`` with ``Q^2`` clamped at :data:`TINY`.
Used by eq. 5 (:mod:`pilefit.model`, which re-exports every name) and the sampler
(:mod:`pilefit.sampling`).
"""

from __future__ import annotations

import numpy as np

from .rotations import basis_matrix, to_local

__all__ = ["TINY", "sggx_matrix", "ndf", "projected_area"]

#: Smallest positive value used to guard denominators (documented at each use).
TINY = 1e-30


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
    R = basis_matrix(basis)
    sigma_xy = np.asarray(sigma_xy)
    lam = np.concatenate([sigma_xy ** 2, np.ones(sigma_xy.shape[:-1] + (1,), sigma_xy.dtype)], -1)
    return np.einsum("...ik,...k,...jk->...ij", R, lam, R)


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
    R = basis_matrix(basis)
    sigma_xy = np.asarray(sigma_xy)
    sx, sy = sigma_xy[..., 0], sigma_xy[..., 1]
    ml = to_local(np.asarray(m), R)
    sx2, sy2 = sx * sx, sy * sy
    q = sy2 * ml[..., 0] ** 2 + sx2 * ml[..., 1] ** 2 + sx2 * sy2 * ml[..., 2] ** 2
    # Guard: Q = 0 only for a fully degenerate ellipsoid (sx = sy = 0) or m on the
    # singular set of a needle; clamp so the result is 0 / finite rather than NaN.
    return (sx2 * sx) * (sy2 * sy) / (np.pi * np.maximum(q * q, TINY))


def projected_area(w, basis, sigma_xy):
    """SGGX projected area ``sigma(w) = sqrt(w^T S w)``, shape ``(...)``.

    Computed in the ellipsoid's basis: ``sqrt(sx^2 (w.t)^2 + sy^2 (w.b)^2 + (w.n)^2)``.
    """
    R = basis_matrix(basis)
    sigma_xy = np.asarray(sigma_xy)
    wl = to_local(np.asarray(w), R)
    return np.sqrt(sigma_xy[..., 0] ** 2 * wl[..., 0] ** 2
                   + sigma_xy[..., 1] ** 2 * wl[..., 1] ** 2 + wl[..., 2] ** 2)
