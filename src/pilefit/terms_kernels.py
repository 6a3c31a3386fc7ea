"""Compiled (numba) kernels of the light-transport terms, twins of :mod:`pilefit.terms`.

The NumPy code in :mod:`pilefit.terms` is the reference; these kernels compute the grazing
masking-shadowing factor ``g(mu) = 1 - s exp(-max(mu, 0) / MASKING_MU0)``, applied once for the light and once
for the view, and the multiple-scattering fill ``m ks (1 + wi . wo) / (2 pi)``. Same formulas,
same order of operations, same guards (``s`` clipped to [0, 1], ``m`` to [0, MULTISCATTER_MAX],
cosines clipped at 0, the fill 0 below either horizon). With ``s = m = 0`` they return eq. 5's
value unchanged bit for bit (``1 f + 0 ks = f``).

The eq. 5 kernels they build on are :mod:`pilefit.kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .kernels import brdf_from_lobe, eval_brdf_batch, specular_value
from .terms import MASKING_MU0, MULTISCATTER_MAX, lobe2_sigma, mix_lobes

__all__ = ["terms_factors", "apply_terms_batch", "apply_terms_batch_nb", "brdf_with_terms", "specular_mixed",
           "eval_brdf_terms_batch"]

_INV_2PI = 1.0 / (2.0 * math.pi)


@njit(cache=True, fastmath=False, inline="always")
def terms_factors(wix, wiy, wiz, wox, woy, woz, s, m):
    """``(g, fill)`` of one pair: the BRDF with terms is ``g f + fill ks`` per colour channel.

    ``g = g(cos_i) g(cos_o)`` with ``g(mu) = 1 - s exp(-max(mu, 0) / MASKING_MU0)`` (1 at the
    normal, ``1 - s`` at the horizon) and ``fill = m (1 + wi . wo) / (2 pi)`` (0 below either
    horizon), ``s`` clipped to [0, 1] and ``m`` to [0, MULTISCATTER_MAX] as in
    :func:`pilefit.terms.apply_terms`. Dimensionless ``g``; ``fill`` in 1/sr. Finite for every
    finite input (``cos = 0`` exactly gives ``g(0) = 1 - s``).
    """
    sc = min(max(s, 0.0), 1.0)
    mc = min(max(m, 0.0), MULTISCATTER_MAX)
    gi = 1.0 - sc * math.exp(-max(wiz, 0.0) / MASKING_MU0)
    go = 1.0 - sc * math.exp(-max(woz, 0.0) / MASKING_MU0)
    if (wiz > 0.0) and (woz > 0.0):
        lobe = (1.0 + (wix * wox + wiy * woy + wiz * woz)) / (2 * math.pi)
    else:
        lobe = 0.0
    return gi * go, mc * lobe


@njit(cache=True, fastmath=False, parallel=True)
def apply_terms_batch_nb(f, wi, wo, ks, s, m):
    """Compiled core of :func:`apply_terms_batch` (callable from numba code); ``f`` in place."""
    N, P, C = f.shape[0], f.shape[1], f.shape[2]
    if (wi.shape[0] != N or wi.shape[1] != P or wi.shape[2] != 3 or wo.shape[0] != N or wo.shape[1] != P
            or wo.shape[2] != 3):
        raise ValueError("apply_terms_batch: wi and wo must have shape (N, P, 3) like f (N, P, C)")
    if ks.shape[0] != N or ks.shape[1] != C or s.shape[0] != N or m.shape[0] != N:
        raise ValueError("apply_terms_batch: ks must have shape (N, C), s and m (N,)")
    for n in prange(N):
        sn = float(s[n])
        mn = float(m[n])
        for p in range(P):
            g, fill = terms_factors(float(wi[n, p, 0]), float(wi[n, p, 1]), float(wi[n, p, 2]),
                                    float(wo[n, p, 0]), float(wo[n, p, 1]), float(wo[n, p, 2]), sn, mn)
            for c in range(C):
                f[n, p, c] = g * f[n, p, c] + fill * ks[n, c]
    return f


def apply_terms_batch(f, wi, wo, ks, s, m):
    """The BRDF with light-transport terms from eq. 5's values, in place: twin of
    :func:`pilefit.terms.apply_terms`.

    Parameters
    ----------
    f : ndarray (N, P, C), float32 or float64, C-contiguous
        Eq. 5's values (0 below the horizon); overwritten with
        ``g(cos_i) g(cos_o) f + m ks (1 + wi . wo) / (2 pi)`` (arithmetic in float64).
    wi, wo : ndarray (N, P, 3)   unit directions per texel and pair.
    ks : ndarray (N, C)          specular albedo.
    s, m : ndarray (N,)          masking and multiple-scattering weights (clipped to their ranges).

    Returns
    -------
    ``f`` (the same array). Raises ValueError for wrong shapes or a non-writable ``f``.
    """
    if not (isinstance(f, np.ndarray) and f.ndim == 3 and f.dtype.kind == "f" and f.flags.writeable):
        raise ValueError(f"apply_terms_batch: f must be a writable float array (N, P, C), got "
                         f"{getattr(f, 'shape', type(f))} {getattr(f, 'dtype', '')}")
    for name, a, nd in (("wi", wi, 3), ("wo", wo, 3), ("ks", ks, 2), ("s", s, 1), ("m", m, 1)):
        if not isinstance(a, np.ndarray) or a.ndim != nd or a.dtype.kind not in "fiu":
            raise ValueError(f"apply_terms_batch: {name} must be a real array with {nd} dimensions, got "
                             f"{getattr(a, 'shape', type(a))} {getattr(a, 'dtype', '')}")
    return apply_terms_batch_nb(f, wi, wo, ks, s, m)


@njit(cache=True, fastmath=False, inline="always")
def specular_mixed(wix, wiy, wiz, wox, woy, woz, R, sx, sy, sx2, sy2, w):
    """The specular lobe with the second lobe of :mod:`pilefit.terms`, ``ks = 1``:
    ``(1 - w) spec(sigma) + w spec(sigma2)`` (:func:`specular_value` at ``(sx, sy)`` and at the
    second lobe's ``(sx2, sy2) = sigma ** LOBE2_EXPONENT``), ``w`` clipped to [0, 1]; ``w = 0``
    is :func:`specular_value` exactly (the second lobe is not evaluated). 0 below the horizon.
    """
    s = specular_value(wix, wiy, wiz, wox, woy, woz, R, sx, sy)
    wc = min(max(w, 0.0), 1.0)
    if wc > 0.0:
        s = (1.0 - wc) * s + wc * specular_value(wix, wiy, wiz, wox, woy, woz, R, sx2, sy2)
    return s


@njit(cache=True, fastmath=False, inline="always")
def brdf_with_terms(ks_c, kd_c, spec, g, fill):
    """One colour channel of the BRDF with terms from the lobe: ``g (ks spec + kd / pi) + fill ks``.

    ``spec`` is :func:`specular_value`, ``(g, fill)`` :func:`terms_factors`; above the horizon
    only, as :func:`brdf_from_lobe` (the renderer's shading loops with terms).
    """
    return g * brdf_from_lobe(ks_c, kd_c, spec) + fill * ks_c


def eval_brdf_terms_batch(wi, wo, R, sigma, ks, kd, s=None, m=None, w=None):
    """The BRDF with the light-transport terms of :mod:`pilefit.terms` for per-texel pairs.

    Parameters
    ----------
    wi, wo : ndarray (N, P, 3)   unit directions per texel and pair (float64)
    R : ndarray (N, 3, 3)        bases; ``sigma`` (N, 2); ``ks``, ``kd`` (N, C)
    s, m, w : ndarray (N,) or None   masking, multiple-scattering and second-lobe weights
        (None: that term off)

    Returns
    -------
    ndarray (N, P, C) float64: ``g(cos_i) g(cos_o) ((1 - w) f_eq5(sigma) + w f_eq5(sigma2)) +
    m ks (1 + wi . wo) / (2 pi)`` (0 below the horizon). With every term None it is
    :func:`eval_brdf_batch` unchanged; a term of 0 everywhere changes nothing bit for bit.
    """
    f = eval_brdf_batch(wi, wo, R, sigma, ks, kd)
    if w is not None and np.any(np.asarray(w) > 0):  # the second lobe: eq. 5 once more at sigma2
        f2 = eval_brdf_batch(wi, wo, R, np.ascontiguousarray(lobe2_sigma(sigma)), ks, kd)
        f = np.ascontiguousarray(mix_lobes(f, f2, np.reshape(w, (-1, 1))), dtype=f.dtype)  # w per texel
    if s is not None or m is not None:
        N = f.shape[0]
        zero = np.zeros(N)
        apply_terms_batch(f, wi, wo, np.ascontiguousarray(ks, dtype=np.float64),
                          zero if s is None else np.ascontiguousarray(np.reshape(s, -1), dtype=np.float64),
                          zero if m is None else np.ascontiguousarray(np.reshape(m, -1), dtype=np.float64))
    return f
