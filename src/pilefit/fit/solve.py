"""The eq. 5 fit of eq. 13-15 by the generic LM of :mod:`.lm`: one texel, or a tile in parallel.

:func:`fit_texel` drives the reverse-communication LM (:mod:`.lm`) with the callbacks of
the eq. 5 problem (:mod:`.eq5`: ``linearize``, ``retract``); :func:`fit_batch` runs all
texels of a tile in parallel (numba ``prange``). :func:`albedo_batch` is the linear step
alone (ks, kd for fixed geometries) and :func:`normal_matrix_full` the Gauss-Newton matrix
of all parameters at the solution (standard errors).

Status codes: 1 ftol, 2 xtol, 3 gtol, 4 fatol (converged), 0 max iterations, -1 failed
(:data:`pilefit.fit.lm.STATUS_NAMES`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import eq5
from .lm import LM_STATE, lm_accepted, lm_iterations, lm_judge, lm_propose, lm_start, lm_status, reduce_tied

__all__ = ["fit_texel", "fit_batch", "albedo_batch", "normal_matrix_full", "ANISOTROPIC", "ISOTROPIC"]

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
    fatol = 1e-14 * 0.5 * d.yy.sum()  # guard: cancellation floor of the cost from Gram sums
    k = T.shape[1]
    x = x0.copy()
    xt = np.empty(eq5.STATE_SIZE)
    JtJ5 = np.zeros((5, 5))
    g5 = np.zeros(5)
    JtJ5t = np.zeros((5, 5))
    g5t = np.zeros(5)
    JtJ = np.zeros((k, k))
    g = np.zeros(k)
    scale = np.zeros(k)
    dx = np.empty(k)
    dx5 = np.empty(5)
    fs = np.empty(LM_STATE)
    cost = eq5.linearize(x, d, JtJ5, g5)
    reduce_tied(T, JtJ5, g5, JtJ, g)
    lm_start(fs, cost)
    while lm_propose(fs, x, JtJ, g, scale, xtol, gtol, fatol, max_iter, dx):
        for i in range(5):
            s = 0.0
            for a in range(k):
                s += T[i, a] * dx[a]
            dx5[i] = s
        eq5.retract(x, dx5, d, xt)
        # the trial point is linearised at once: most steps are accepted, and one pass
        # with derivatives is cheaper than a value pass followed by a derivative pass
        ct = eq5.linearize(xt, d, JtJ5t, g5t)
        if lm_judge(fs, ct):
            x[:] = xt
            JtJ5[:, :] = JtJ5t
            g5[:] = g5t
            reduce_tied(T, JtJ5, g5, JtJ, g)
            lm_accepted(fs, ct, ftol)
    x_out[:] = x
    cost = eq5.albedo(x, d, ks_out, kd_out)
    return cost, lm_iterations(fs), lm_status(fs)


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
    N = wi.shape[0]
    C = y.shape[2]
    for n in prange(N):
        if not active[n]:
            continue
        xo = np.empty(eq5.STATE_SIZE)
        ks = np.empty(C)
        kd = np.empty(C)
        cost, it, st = fit_texel(wi[n], wo[n], y[n], x0[n], T, max_iter, ftol, xtol, gtol, lo, hi,
                                 xo, ks, kd)
        x_out[n] = xo
        ks_out[n] = ks
        kd_out[n] = kd
        cost_out[n] = cost
        iter_out[n] = it
        status_out[n] = st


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

