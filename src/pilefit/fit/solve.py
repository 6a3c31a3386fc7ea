"""The fit of eq. 13-15 by the one LM driver of :mod:`.lm`: one texel, or a tile in parallel.

Two problems share the driver (:func:`pilefit.fit.lm.lm_solve`, given each problem's
``linearize``, ``retract`` and ``freeze_bounds``): eq. 5 (:mod:`.eq5`; :func:`fit_texel`,
:func:`fit_batch`) and eq. 5 with the light-transport terms (:mod:`.eq5_terms`;
:func:`fit_texel_terms`, :func:`fit_batch_terms`, with the tie matrix of :func:`tie_matrix`
saying which terms are free, started from the eq. 5 solution with ``s = m = w = 0``). The
batches run all texels of a tile in parallel (numba ``prange``). :func:`albedo_batch` is the
linear step alone (ks, kd for fixed geometries); :func:`normal_matrix_full` and
:func:`normal_matrix_batch` are the Gauss-Newton matrices of all parameters at the solution
(standard errors).

Status codes: 1 ftol, 2 xtol, 3 gtol, 4 fatol (converged), 0 max iterations, -1 failed
(:data:`pilefit.fit.lm.STATUS_NAMES`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import eq5, eq5_terms
from .lm import lm_solve

__all__ = ["fit_texel", "fit_batch", "albedo_batch", "normal_matrix_full", "ANISOTROPIC", "ISOTROPIC",
           "tie_matrix", "fit_texel_terms", "fit_batch_terms", "normal_matrix_batch"]

#: Tie matrices ``T`` of :func:`fit_texel`: all 5 parameters, or the isotropic model
#: (``omega_t, omega_b`` tilt the normal, one common ``u = log sigma``).
ANISOTROPIC = np.eye(5)
ISOTROPIC = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0], [0, 0, 1.0], [0, 0, 1.0]])


@njit(cache=True)
def fit_texel(wi, wo, y, x0, T, max_iter, ftol, xtol, gtol, lo, hi, x_out, ks_out, kd_out):
    """Fit eq. 5 to one texel by LM with variable projection.

    ``wi, wo`` (P, 3), ``y`` (P, C), ``x0`` (11,) initial state; ``T`` (5, k) maps the k
    free parameters to ``(omega_t, omega_b, omega_n, u_x, u_y)`` (identity: anisotropic;
    ``ISOTROPIC``: ``u_x = u_y`` and no turn about n). Fills ``x_out`` (11,),
    ``ks_out, kd_out`` (C,). Returns ``(cost, iterations, status)``, cost = 0.5 RSS.
    """
    d = eq5.texel_data(wi, wo, y, lo, hi)
    x_out[:] = x0
    it, st = lm_solve(eq5.linearize, eq5.retract, eq5.freeze_bounds, d, x_out, T, max_iter, ftol, xtol, gtol,
                      np.empty((5, 5)))
    return eq5.albedo(x_out, d, ks_out, kd_out), it, st


@njit(cache=True, parallel=True)
def fit_batch(wi, wo, y, x0, active, T, max_iter, ftol, xtol, gtol, lo, hi,
              x_out, ks_out, kd_out, cost_out, iter_out, status_out):
    """Fit eq. 5 to every active texel, in parallel over texels (numba ``prange``).

    Parameters
    ----------
    wi, wo : (N, P, 3) float32/64  light / view directions per pair
    y : (N, P, C) measured BTF values (``f cos_i``)
    x0 : (N, 11) initial states ``[log sx, log sy, R row-major]``
    active : (N,) bool; inactive texels are skipped (outputs untouched)
    T : (5, k) parameter tie matrix (:data:`ANISOTROPIC`, :data:`ISOTROPIC`)
    max_iter, ftol, xtol, gtol : see :func:`pilefit.fit.lm.lm_propose`
    lo, hi : bounds of ``log sigma``
    x_out (N, 11), ks_out, kd_out (N, C), cost_out, iter_out, status_out (N,) : outputs
    """
    for n in prange(wi.shape[0]):
        if active[n]:
            cost_out[n], iter_out[n], status_out[n] = fit_texel(wi[n], wo[n], y[n], x0[n], T, max_iter, ftol, xtol,
                                                                gtol, lo, hi, x_out[n], ks_out[n], kd_out[n])


def tie_matrix(masking, multiscatter, lobe2=False, isotropic=False):
    """``T`` (8, k): the free parameters among ``(omega (3), u (2), s, m, w)`` of :mod:`.eq5_terms`.

    The geometry is always free (anisotropic: 5; ``isotropic``: tilt of n and one common
    ``u``); ``s``, ``m`` and ``w`` only when their term is on.
    """
    e = np.eye(eq5_terms.N_GEOM)
    cols = []
    if isotropic:
        cols += [e[0], e[1], e[3] + e[4]]
    else:
        cols += [e[i] for i in range(5)]
    for on, i in ((masking, 5), (multiscatter, 6), (lobe2, 7)):
        if on:
            cols.append(e[i])
    return np.ascontiguousarray(np.array(cols, dtype=np.float64).T)


@njit(cache=True)
def fit_texel_terms(wi, wo, y, x0, T, max_iter, ftol, xtol, gtol, lo, hi, x_out, ks_out, kd_out, jtj_out):
    """Fit eq. 5 with light-transport terms to one texel (:mod:`.eq5_terms`), started from the
    eq. 5 solution: ``x0`` (14,) initial state; fills ``x_out`` (14,), ``ks_out, kd_out`` (C,)
    and ``jtj_out`` (8, 8), the variable-projection normal matrix at the solution (the linear
    parameters profiled out: its inverse is the marginal covariance of the 8 non-linear ones,
    up to ``s^2``; the row of a term frozen at its bound or tied off is 0).

    Returns ``(cost, iterations, status)`` (cost = 0.5 RSS; status codes of :mod:`.lm`).
    """
    lobe = x0[13] > 0.0  # the second lobe is evaluated where it is free or already non-zero
    for a in range(T.shape[1]):
        lobe = lobe or T[7, a] != 0.0
    d = eq5_terms.texel_data(wi, wo, y, lo, hi, lobe)
    x_out[:] = x0
    it, st = lm_solve(eq5_terms.linearize, eq5_terms.retract, eq5_terms.freeze_bounds, d, x_out, T, max_iter, ftol,
                      xtol, gtol, jtj_out)
    return eq5_terms.albedo(x_out, d, ks_out, kd_out), it, st


@njit(cache=True, parallel=True)
def fit_batch_terms(wi, wo, y, x0, active, T, max_iter, ftol, xtol, gtol, lo, hi,
                    x_out, ks_out, kd_out, cost_out, iter_out, status_out, jtj_out):
    """:func:`fit_texel_terms` for every active texel, in parallel (``x0, x_out`` (N, 14),
    ``jtj_out`` (N, 8, 8)); the other arguments as :func:`fit_batch`."""
    for n in prange(wi.shape[0]):
        if active[n]:
            cost_out[n], iter_out[n], status_out[n] = fit_texel_terms(
                wi[n], wo[n], y[n], x0[n], T, max_iter, ftol, xtol, gtol, lo, hi, x_out[n], ks_out[n], kd_out[n],
                jtj_out[n])


@njit(cache=True, parallel=True)
def albedo_batch(wi, wo, y, x, active, ks_out, kd_out):
    """ks, kd >= 0 per channel by linear least squares for fixed geometries ``x`` (N, 11).

    The variable-projection step alone (:func:`pilefit.fit.eq5.albedo`), in parallel.
    """
    N = wi.shape[0]
    for n in prange(N):
        if not active[n]:
            continue
        d = eq5.texel_data(wi[n], wo[n], y[n], 0.0, 0.0)
        eq5.albedo(x[n], d, ks_out[n], kd_out[n])


@njit(cache=True, parallel=True)
def normal_matrix_full(wi, wo, y, x, ks, kd, active, out):
    """Full Gauss-Newton matrix ``J^T J`` of all parameters at the solution.

    Parameter order: ``omega_t, omega_b, omega_n, u_x, u_y`` (u = log sigma), then
    ``ks_0, kd_0, ks_1, kd_1, ...``. ``out`` : (N, 5 + 2C, 5 + 2C).
    """
    N = wi.shape[0]
    C = y.shape[2]
    for n in prange(N):
        if not active[n]:
            continue
        d = eq5.texel_data(wi[n], wo[n], y[n], 0.0, 0.0)
        aa, ab, ay, GG, Ga, Gb, Gy = eq5.gram_sums(x[n], d)
        M = out[n]
        M[:, :] = 0.0
        for c in range(C):
            k = ks[n, c]
            ik = 5 + 2 * c
            for i in range(5):
                for j in range(5):
                    M[i, j] += k * k * GG[i, j]
                M[i, ik] = k * Ga[i]
                M[ik, i] = k * Ga[i]
                M[i, ik + 1] = k * Gb[i]
                M[ik + 1, i] = k * Gb[i]
            M[ik, ik] = aa
            M[ik, ik + 1] = ab
            M[ik + 1, ik] = ab
            M[ik + 1, ik + 1] = d.bb


@njit(cache=True, parallel=True)
def normal_matrix_batch(wi, wo, y, x, ks, kd, active, out):
    """:func:`pilefit.fit.eq5_terms.normal_matrix` per active texel; ``out`` (N, 8 + 2C, 8 + 2C)
    (the ``w`` row is that of the second lobe wherever ``w > 0``, else 0)."""
    for i in prange(wi.shape[0]):
        if not active[i]:
            continue
        d = eq5_terms.texel_data(wi[i], wo[i], y[i], 0.0, 0.0, x[i, 13] > 0.0)
        eq5_terms.normal_matrix(x[i], d, ks[i], kd[i], out[i])
