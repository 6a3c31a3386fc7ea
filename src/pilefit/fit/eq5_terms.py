"""The least-squares problem of eq. 5 with the light-transport terms of :mod:`pilefit.terms`.

Model of pair ``p``, channel ``c`` (BTF values ``y = f cos_i``)::

    y_pc ~ ks_c a_p + kd_c b_p,   a_p = cos_i (G_p spec_p + m L_p),   b_p = cos_i G_p / pi

with ``G_p = g(cos_i) g(cos_o)``, ``g(mu) = 1 - s exp(-mu / MASKING_MU0)`` (masking),
``L_p = (1 + wi . wo) / (2 pi)`` (multiple scattering) and ``spec_p = (1 - w) D_p(sigma) +
w D_p(sigma ** LOBE2_EXPONENT)`` (the second lobe; ``D_p`` eq. 5's specular lobe). Still
linear in ``(ks_c, kd_c)``, so they are eliminated by variable projection as in :mod:`.eq5`;
the non-linear parameters are 8: the local rotation ``omega`` (3), ``u = log sigma`` (2),
``s`` in [0, 1], ``m`` in [0, MULTISCATTER_MAX] and ``w`` in [0, 1]. The second lobe is
evaluated only where it is free or non-zero (``TermsData.lobe``). Unlike eq. 5 alone, ``b`` depends on a parameter (``s``), so Kaufman's
reduced Jacobian of channel ``c`` is ``(I - P_F) H_c`` with ``H_c = ks_c dA + kd_c dB`` and
``P_F`` the projector on the free columns ``F`` of ``[a b]`` (those whose coefficient is not
at its bound 0). Everything comes from Gram sums, as in :mod:`.eq5`.

A tie matrix ``T`` (8, k) of :func:`pilefit.fit.solve.fit_texel_terms` leaves terms
out (their parameter stays at 0): with no term free the problem is eq. 5 (but this module's
arithmetic, not :mod:`.eq5`'s bit-exact one).

State vector of one texel: ``x = [u_x, u_y, R_00 .. R_22, s, m, w]`` (14 numbers).

The per-pair passes are compiled with ``error_model="numpy"`` (no zero-division checks, which
would keep LLVM from vectorising them; no divisor there can be 0, as in :mod:`.eq5`).

Guards: ``s``, ``m`` and ``w`` are clipped to their ranges by :func:`retract`; a parameter at a
bound whose gradient points out of the range is frozen for that step (:func:`freeze_bounds`);
the cost from the sums is floored at 0 (cancellation).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from ..kernels import INV_PI, _spec_core
from ..terms import LOBE2_EXPONENT, MASKING_MU0, MULTISCATTER_MAX
from .eq5 import nnls2, pair_columns_at, rotate_basis
from .eq5 import texel_data as eq5_texel_data

__all__ = ["TermsData", "texel_data", "cost", "albedo", "linearize", "retract", "freeze_bounds",
           "normal_matrix", "STATE_SIZE", "N_GEOM"]

#: Length of a texel's state vector ``[u_x, u_y, R row-major, s, m, w]``.
STATE_SIZE = 14

#: Non-linear parameters ``(omega_t, omega_b, omega_n, u_x, u_y, s, m, w)``.
N_GEOM = 8

_S, _M, _W = 11, 12, 13  # positions of s, m and w in the state
_MU0 = MASKING_MU0
_MMAX = MULTISCATTER_MAX
_GAMMA = LOBE2_EXPONENT

#: One texel's data: ``W`` (6, P') directions of the pairs above both horizons, ``ci`` (P',),
#: ``Y`` (C, P') values, ``yy`` (C,) ``y_c . y_c`` over ALL pairs, ``L`` (P',) the
#: multiple-scattering lobe, ``ei, eo`` (P',) ``exp(-cos / MASKING_MU0)`` of light and view,
#: ``lo, hi`` the bounds of ``log sigma``; ``A, B`` (P',), ``DA`` (8, P'), ``DB`` (P',) work
#: space for the columns and their derivatives (``DB`` = d b / d s, the only non-zero one;
#: ``DA[6] = cos_i L`` is constant and filled once); ``lobe`` whether the second lobe is
#: evaluated (False: ``w`` is taken as 0); ``S`` (P',), ``SG`` (5, P') and, with ``lobe``,
#: ``S2``, ``SG2`` work space of the lobe passes (:func:`_derivative_columns`).
TermsData = namedtuple("TermsData", ["W", "ci", "Y", "yy", "L", "ei", "eo", "lo", "hi", "A", "B", "DA", "DB",
                                     "lobe", "S", "SG", "S2", "SG2"])


@njit(cache=True, error_model="numpy")
def _pair_constants(W, L, ei, eo, DA):
    """The per-pair constants of :data:`TermsData` from the packed directions ``W`` (6, P').

    ``L = (1 + wi . wo) / (2 pi)``, ``ei, eo = exp(-cos / MASKING_MU0)``, ``DA[6] = cos_i L``
    (``d a / d m``); a loop of its own over packed columns, which LLVM vectorises.
    """
    for q in range(L.shape[0]):
        dot = W[0, q] * W[3, q] + W[1, q] * W[4, q] + W[2, q] * W[5, q]
        L[q] = (1.0 + dot) * 0.5 * INV_PI
        ei[q] = math.exp(-W[2, q] / _MU0)
        eo[q] = math.exp(-W[5, q] / _MU0)
        DA[6, q] = W[2, q] * L[q]


@njit(cache=True)
def texel_data(wi, wo, y, lo, hi, lobe):
    """Pack the pairs of one texel: ``wi, wo`` (P, 3), ``y`` (P, C) -> :data:`TermsData`
    (``lobe``: evaluate the second lobe).

    The pairs above both horizons are packed as for eq. 5 (:func:`pilefit.fit.eq5.texel_data`,
    whose work columns serve as ``S``, ``SG``); a pair below either horizon is 0 in the model
    and only adds to ``y.y``.
    """
    e = eq5_texel_data(wi, wo, y, lo, hi)
    keep = e.ci.shape[0]
    L = np.empty(keep)
    ei = np.empty(keep)
    eo = np.empty(keep)
    DA = np.zeros((N_GEOM, keep))
    _pair_constants(e.W, L, ei, eo, DA)
    k2 = keep if lobe else 0
    return TermsData(e.W, e.ci, e.Y, e.yy, L, ei, eo, lo, hi, np.empty(keep), np.empty(keep), DA, np.empty(keep),
                     lobe, e.A, e.G, np.empty(k2), np.empty((5, k2)))


@njit(cache=True, error_model="numpy")
def _value_columns(x, d):
    """``A[p] = a_p``, ``B[p] = b_p`` at the state ``x`` (no derivatives)."""
    sx, sy = math.exp(x[0]), math.exp(x[1])
    sx2, sy2 = sx * sx, sy * sy
    cst = (sx2 * sx) * (sy2 * sy) / math.pi
    tx, ty = math.exp(_GAMMA * x[0]), math.exp(_GAMMA * x[1])  # the second lobe's sigma
    tx2, ty2 = tx * tx, ty * ty
    cst2 = (tx2 * tx) * (ty2 * ty) / math.pi
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10]
    s, m = x[_S], x[_M]
    w = x[_W] if d.lobe else 0.0
    W = d.W
    for p in range(d.ci.shape[0]):
        sp = _spec_core(W[0, p], W[1, p], W[2, p], W[3, p], W[4, p], W[5, p],
                        r00, r01, r02, r10, r11, r12, r20, r21, r22, sx2, sy2, cst)
        if d.lobe:
            sp2 = _spec_core(W[0, p], W[1, p], W[2, p], W[3, p], W[4, p], W[5, p],
                             r00, r01, r02, r10, r11, r12, r20, r21, r22, tx2, ty2, cst2)
            sp = (1.0 - w) * sp + w * sp2
        G = (1.0 - s * d.ei[p]) * (1.0 - s * d.eo[p])
        c0 = d.ci[p]
        d.A[p] = c0 * (G * sp + m * d.L[p])
        d.B[p] = c0 * G * INV_PI


@njit(cache=True, error_model="numpy")
def _mix_lobes(w, S, SG, S2, SG2):
    """The mixture ``(1 - w) D(sigma) + w D(sigma^gamma)`` and its derivatives, in place.

    In: ``S, SG`` the first lobe's column and derivatives (:func:`pair_columns_at`),
    ``S2, SG2`` the second's (its sigma derivatives along ``log sigma^gamma``). Out: ``S,
    SG`` the mixture's (``d/du`` of the second lobe is ``gamma`` times its ``d/d log t``),
    ``S2`` its derivative along ``w``, ``S2 - S``.
    """
    v = 1.0 - w
    for p in range(S.shape[0]):
        f, f2 = S[p], S2[p]
        S2[p] = f2 - f
        S[p] = v * f + w * f2
        SG[0, p] = v * SG[0, p] + w * SG2[0, p]
        SG[1, p] = v * SG[1, p] + w * SG2[1, p]
        SG[2, p] = v * SG[2, p] + w * SG2[2, p]
        SG[3, p] = v * SG[3, p] + w * _GAMMA * SG2[3, p]
        SG[4, p] = v * SG[4, p] + w * _GAMMA * SG2[4, p]


@njit(cache=True, error_model="numpy")
def _term_columns(s, m, ci, ei, eo, L, S, SG, A, B, DA, DB):
    """``a, b`` and their derivatives from the lobe's ``S = cos_i spec``, ``SG`` (5, P').

    ``a = G S + m cos_i L``, ``b = cos_i G / pi``; ``DA[0:5] = G SG``, ``DA[5] = S dG/ds``,
    ``DB = cos_i (dG/ds) / pi`` (``DA[6]`` is constant, ``DA[7]``: :func:`_lobe_column`).
    """
    for p in range(S.shape[0]):
        gi = 1.0 - s * ei[p]
        go = 1.0 - s * eo[p]
        G = gi * go
        dG = -(ei[p] * go + gi * eo[p])  # d G / d s
        c0 = ci[p]
        f = S[p]
        A[p] = G * f + m * c0 * L[p]
        B[p] = c0 * G * INV_PI
        DA[0, p] = G * SG[0, p]
        DA[1, p] = G * SG[1, p]
        DA[2, p] = G * SG[2, p]
        DA[3, p] = G * SG[3, p]
        DA[4, p] = G * SG[4, p]
        DA[5, p] = f * dG
        DB[p] = c0 * dG * INV_PI


@njit(cache=True, error_model="numpy")
def _lobe_column(s, ei, eo, S2, DA):
    """``DA[7] = d a / d w = G cos_i (D(sigma^gamma) - D(sigma))`` from ``S2`` of :func:`_mix_lobes`."""
    for p in range(S2.shape[0]):
        DA[7, p] = (1.0 - s * ei[p]) * (1.0 - s * eo[p]) * S2[p]


@njit(cache=True)
def _derivative_columns(x, d):
    """The columns and ``DA[j, p] = d a_p / d theta_j``, ``DB[p] = d b_p / d s``.

    Passes over the pairs, each over few arrays so that LLVM vectorises it (one loop over
    all of them was 3-5 times slower): the lobe (eq. 5's pass), with ``d.lobe`` the second
    lobe, their mixture and ``d a / d w``, then the terms.
    """
    pair_columns_at(x, math.exp(x[0]), math.exp(x[1]), d.W, d.ci, d.S, d.SG)
    if d.lobe:  # d/du of the second lobe: gamma d/d(log sigma^gamma)
        pair_columns_at(x, math.exp(_GAMMA * x[0]), math.exp(_GAMMA * x[1]), d.W, d.ci, d.S2, d.SG2)
        _mix_lobes(x[_W], d.S, d.SG, d.S2, d.SG2)
        _lobe_column(x[_S], d.ei, d.eo, d.S2, d.DA)
    _term_columns(x[_S], x[_M], d.ci, d.ei, d.eo, d.L, d.S, d.SG, d.A, d.B, d.DA, d.DB)


@njit(cache=True)
def _linear_sums(d):
    """``a.a, a.b, b.b`` and ``a.y_c, b.y_c`` (C,) from the value columns."""
    C = d.Y.shape[0]
    aa = ab = bb = 0.0
    ay = np.zeros(C)
    by = np.zeros(C)
    for p in range(d.A.shape[0]):
        a = d.A[p]
        b = d.B[p]
        aa += a * a
        ab += a * b
        bb += b * b
    for c in range(C):
        t = u = 0.0
        yc = d.Y[c]
        for p in range(d.A.shape[0]):
            t += d.A[p] * yc[p]
            u += d.B[p] * yc[p]
        ay[c] = t
        by[c] = u
    return aa, ab, bb, ay, by


@njit(cache=True)
def _cost_from_sums(aa, ab, bb, ay, by, yy, ks, kd):
    """``0.5 sum_c |y_c - ks_c a - kd_c b|^2`` from the sums; fills ks, kd (NNLS)."""
    total = 0.0
    for c in range(ay.shape[0]):
        k, e = nnls2(aa, ab, bb, ay[c], by[c])
        ks[c] = k
        kd[c] = e
        r2 = yy[c] - 2 * k * ay[c] - 2 * e * by[c] + k * k * aa + 2 * k * e * ab + e * e * bb
        total += 0.5 * max(r2, 0.0)  # guard: cancellation can make r2 slightly negative
    return total


@njit(cache=True)
def albedo(x, d, ks, kd):
    """``ks, kd`` (C,) >= 0 by variable projection at the state ``x``; returns the cost."""
    _value_columns(x, d)
    aa, ab, bb, ay, by = _linear_sums(d)
    return _cost_from_sums(aa, ab, bb, ay, by, d.yy, ks, kd)


@njit(cache=True)
def cost(x, d):
    """Cost ``0.5 RSS`` at the state ``x`` with the optimal ``ks, kd``."""
    C = d.Y.shape[0]
    return albedo(x, d, np.empty(C), np.empty(C))


@njit(cache=True)
def _gram(d):
    """Sums over pairs of the columns and derivatives (after :func:`_derivative_columns`).

    Returns ``aa, ab, bb, ay (C,), by (C,), GG (7, 7) = DA DA^T, Ga = DA a, Gb = DA b,
    Gy (7, C) = DA y, Ba = DB.a, Bb = DB.b, BG (7,) = DA DB, BB = DB.DB, By (C,) = DB.y``
    Each sum runs over the pairs in their order (explicit loops, not BLAS: a BLAS product's
    summation order depends on its shape, the CPU and its thread count).
    """
    aa, ab, bb, ay, by = _linear_sums(d)
    DA, A, B, DB, Y = d.DA, d.A, d.B, d.DB, d.Y
    n, P = DA.shape
    C = Y.shape[0]
    GG = np.zeros((n, n))
    Ga = np.zeros(n)
    Gb = np.zeros(n)
    BG = np.zeros(n)
    Gy = np.zeros((n, C))
    By = np.zeros(C)
    Ba = 0.0
    Bb = 0.0
    BB = 0.0
    for p in range(P):
        for i in range(n):
            di = DA[i, p]
            for j in range(i + 1):
                GG[i, j] += di * DA[j, p]
            Ga[i] += di * A[p]
            Gb[i] += di * B[p]
            BG[i] += di * DB[p]
            for c in range(C):
                Gy[i, c] += di * Y[c, p]
        for c in range(C):
            By[c] += Y[c, p] * DB[p]
        Ba += DB[p] * A[p]
        Bb += DB[p] * B[p]
        BB += DB[p] * DB[p]
    for i in range(n):
        for j in range(i):
            GG[j, i] = GG[i, j]
    return aa, ab, bb, ay, by, GG, Ga, Gb, Gy, Ba, Bb, BG, BB, By


@njit(cache=True, inline="always")
def _hh(k, e, GG, BG, BB, i, j):
    """``(H^T H)_ij`` of one channel, ``H = k DA + e DB`` (``DB`` only along ``s``, index 5)."""
    hh = k * k * GG[i, j]
    if i == 5:
        hh += k * e * BG[j]
    if j == 5:
        hh += k * e * BG[i]
    if i == 5 and j == 5:
        hh += e * e * BB
    return hh


@njit(cache=True)
def linearize(x, d, JtJ, g):
    """Kaufman variable-projection normal equations of the 8 non-linear parameters.

    Fills ``JtJ`` (8, 8) and ``g = J^T r`` (8,) at ``x``; returns the cost.
    """
    _derivative_columns(x, d)
    aa, ab, bb, ay, by, GG, Ga, Gb, Gy, Ba, Bb, BG, BB, By = _gram(d)
    C = ay.shape[0]
    n = N_GEOM
    ks = np.empty(C)
    kd = np.empty(C)
    total = _cost_from_sums(aa, ab, bb, ay, by, d.yy, ks, kd)
    JtJ[:, :] = 0.0
    g[:] = 0.0
    det = aa * bb - ab * ab
    Ha = np.empty(n)
    Hb = np.empty(n)
    for c in range(C):
        k = ks[c]
        e = kd[c]
        if k <= 0.0 and e <= 0.0:  # both at their bound: the channel does not see the parameters
            continue
        for i in range(n):  # H = k DA + e DB (DB only along s)
            Ha[i] = k * Ga[i]
            Hb[i] = k * Gb[i]
        Ha[5] += e * Ba
        Hb[5] += e * Bb
        for i in range(n):
            Hy = k * Gy[i, c] + (e * By[c] if i == 5 else 0.0)
            g[i] += k * Ha[i] + e * Hb[i] - Hy  # H^T r, r = k a + e b - y
            for j in range(i + 1):
                hh = _hh(k, e, GG, BG, BB, i, j)
                if k > 0.0 and e > 0.0 and det > 0.0:  # both free: project on span(a, b)
                    proj = (Ha[i] * (bb * Ha[j] - ab * Hb[j]) + Hb[i] * (aa * Hb[j] - ab * Ha[j])) / det
                elif k > 0.0 and aa > 0.0:  # kd at 0: project on a only
                    proj = Ha[i] * Ha[j] / aa
                elif e > 0.0 and bb > 0.0:  # ks at 0: project on b only
                    proj = Hb[i] * Hb[j] / bb
                else:
                    proj = 0.0
                JtJ[i, j] += hh - proj
    for i in range(n):
        for j in range(i):
            JtJ[j, i] = JtJ[i, j]
    return total


@njit(cache=True)
def freeze_bounds(x, JtJ, g):
    """Freeze ``s``, ``m`` or ``w`` for this step where it sits at a bound and descent points outward.

    Zeroes its row, column and gradient entry (the damped LM then leaves it in place).
    """
    for i, v, hi in ((5, x[_S], 1.0), (6, x[_M], _MMAX), (7, x[_W], 1.0)):
        if (v <= 0.0 and g[i] > 0.0) or (v >= hi and g[i] < 0.0):
            for j in range(JtJ.shape[0]):
                JtJ[i, j] = 0.0
                JtJ[j, i] = 0.0
            g[i] = 0.0


@njit(cache=True)
def retract(x, dx, d, x_new):
    """``R <- R expm([dx_0:3]_x)`` (re-orthonormalised), ``u``, ``s``, ``m``, ``w`` clipped to their ranges."""
    x_new[0] = min(max(x[0] + dx[3], d.lo), d.hi)
    x_new[1] = min(max(x[1] + dx[4], d.lo), d.hi)
    x_new[_S] = min(max(x[_S] + dx[5], 0.0), 1.0)
    x_new[_M] = min(max(x[_M] + dx[6], 0.0), _MMAX)
    x_new[_W] = min(max(x[_W] + dx[7], 0.0), 1.0)
    rotate_basis(x, dx, x_new)


@njit(cache=True)
def normal_matrix(x, d, ks, kd, M):
    """Full Gauss-Newton matrix ``J^T J`` of all parameters at ``x`` (standard errors).

    Order: ``omega_t, omega_b, omega_n, u_x, u_y, s, m, w``, then ``ks_0, kd_0, ks_1, ...``;
    ``M`` (8 + 2C, 8 + 2C) is filled.
    """
    _derivative_columns(x, d)
    aa, ab, bb, ay, by, GG, Ga, Gb, Gy, Ba, Bb, BG, BB, By = _gram(d)
    n = N_GEOM
    C = ks.shape[0]
    M[:, :] = 0.0
    for c in range(C):
        k = ks[c]
        e = kd[c]
        ik = n + 2 * c
        for i in range(n):
            for j in range(n):
                M[i, j] += _hh(k, e, GG, BG, BB, i, j)
            ha = k * Ga[i] + (e * Ba if i == 5 else 0.0)
            hb = k * Gb[i] + (e * Bb if i == 5 else 0.0)
            M[i, ik] = ha
            M[ik, i] = ha
            M[i, ik + 1] = hb
            M[ik + 1, i] = hb
        M[ik, ik] = aa
        M[ik, ik + 1] = ab
        M[ik + 1, ik] = ab
        M[ik + 1, ik + 1] = bb
