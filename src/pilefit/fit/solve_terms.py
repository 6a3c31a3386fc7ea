"""The fit of eq. 5 with light-transport terms (:mod:`.eq5_terms`) by the generic LM of :mod:`.lm`.

The same loop as :mod:`.solve`, with the 8 non-linear parameters of :mod:`.eq5_terms` and
a tie matrix that says which terms are free (:func:`tie_matrix`). Started from the eq. 5
solution with ``s = m = w = 0``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import eq5_terms as P
from .lm import LM_STATE, lm_accepted, lm_iterations, lm_judge, lm_propose, lm_start, lm_status, reduce_tied

__all__ = ["tie_matrix", "fit_texel_terms", "fit_batch_terms", "normal_matrix_batch"]


def tie_matrix(masking, multiscatter, lobe2=False, isotropic=False):
    """``T`` (8, k): the free parameters among ``(omega (3), u (2), s, m, w)``.

    The geometry is always free (anisotropic: 5; ``isotropic``: tilt of n and one common
    ``u``); ``s``, ``m`` and ``w`` only when their term is on.
    """
    e = np.eye(P.N_GEOM)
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
    """Fit one texel: ``x0`` (14,) initial state; fills ``x_out`` (14,), ``ks_out, kd_out`` (C,)
    and ``jtj_out`` (8, 8), the variable-projection normal matrix at the solution (the linear
    parameters profiled out: its inverse is the marginal covariance of the 8 non-linear ones,
    up to ``s^2``; the row of a term frozen at its bound or tied off is 0).

    Returns ``(cost, iterations, status)`` (cost = 0.5 RSS; status codes of :mod:`.lm`).
    """
    lobe = x0[13] > 0.0  # the second lobe is evaluated where it is free or already non-zero
    for a in range(T.shape[1]):
        lobe = lobe or T[7, a] != 0.0
    d = P.texel_data(wi, wo, y, lo, hi, lobe)
    fatol = 1e-14 * 0.5 * d.yy.sum()  # guard: cancellation floor of the cost from Gram sums
    n = P.N_GEOM
    k = T.shape[1]
    x = x0.copy()
    xt = np.empty(P.STATE_SIZE)
    J7 = np.zeros((n, n))
    g7 = np.zeros(n)
    J7t = np.zeros((n, n))
    g7t = np.zeros(n)
    JtJ = np.zeros((k, k))
    g = np.zeros(k)
    scale = np.zeros(k)
    dx = np.empty(k)
    dx7 = np.empty(n)
    fs = np.empty(LM_STATE)
    cost = P.linearize(x, d, J7, g7)
    P.freeze_bounds(x, J7, g7)
    reduce_tied(T, J7, g7, JtJ, g)
    lm_start(fs, cost)
    while lm_propose(fs, x, JtJ, g, scale, xtol, gtol, fatol, max_iter, dx):
        for i in range(n):
            s = 0.0
            for a in range(k):
                s += T[i, a] * dx[a]
            dx7[i] = s
        P.retract(x, dx7, d, xt)
        ct = P.linearize(xt, d, J7t, g7t)
        if lm_judge(fs, ct):
            x[:] = xt
            J7[:, :] = J7t
            g7[:] = g7t
            P.freeze_bounds(x, J7, g7)
            reduce_tied(T, J7, g7, JtJ, g)
            lm_accepted(fs, ct, ftol)
    x_out[:] = x
    jtj_out[:, :] = J7
    cost = P.albedo(x, d, ks_out, kd_out)
    return cost, lm_iterations(fs), lm_status(fs)


@njit(cache=True, parallel=True)
def fit_batch_terms(wi, wo, y, x0, active, T, max_iter, ftol, xtol, gtol, lo, hi,
                    x_out, ks_out, kd_out, cost_out, iter_out, status_out, jtj_out):
    """:func:`fit_texel_terms` for every active texel, in parallel (``x0, x_out`` (N, 13),
    ``jtj_out`` (N, 8, 8))."""
    N = wi.shape[0]
    C = y.shape[2]
    for i in prange(N):
        if not active[i]:
            continue
        xo = np.empty(P.STATE_SIZE)
        ks = np.empty(C)
        kd = np.empty(C)
        cost, it, st = fit_texel_terms(wi[i], wo[i], y[i], x0[i], T, max_iter, ftol, xtol, gtol, lo, hi,
                                       xo, ks, kd, jtj_out[i])
        x_out[i] = xo
        ks_out[i] = ks
        kd_out[i] = kd
        cost_out[i] = cost
        iter_out[i] = it
        status_out[i] = st


@njit(cache=True, parallel=True)
def normal_matrix_batch(wi, wo, y, x, ks, kd, active, out):
    """:func:`pilefit.fit.eq5_terms.normal_matrix` per active texel; ``out`` (N, 8 + 2C, 8 + 2C)
    (the ``w`` row is that of the second lobe wherever ``w > 0``, else 0)."""
    for i in prange(wi.shape[0]):
        if not active[i]:
            continue
        d = P.texel_data(wi[i], wo[i], y[i], 0.0, 0.0, x[i, 13] > 0.0)
        P.normal_matrix(x[i], d, ks[i], kd[i], out[i])
