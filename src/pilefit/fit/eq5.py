"""The eq. 5 least-squares problem of one texel (eq. 13-15), for the generic LM of :mod:`.lm`.

Measured values are BTF values ``y = f cos_i``, so the model of pair ``p``, channel ``c`` is
``ks_c a_p + kd_c b_p`` with ``a_p = spec_p cos_i`` and ``b_p = cos_i / pi``: linear in
``(ks_c, kd_c)``. The non-linear parameters are 5: a LOCAL rotation ``omega``
(``R' = R expm([omega]_x)``, re-centred after every accepted step, so there is no gimbal
lock) and ``u = log(sigma_x, sigma_y)`` (log-parameters keep sigma positive; bounded to
``sigma_bounds``); the scale is fixed, sigma along n = 1. For a fixed geometry
``(ks_c, kd_c)`` is the non-negative least-squares solution of a 2 x 2 problem (closed form,
:func:`nnls2`): variable projection. The reduced Jacobian is Kaufman's
``J_c = ks_c (I - P_A) G`` with ``G_pj = d a_p / d theta_j`` and ``P_A`` the projector on
the free columns of ``A = [a b]``. Everything the LM needs (``J^T J``, ``J^T r``, the cost)
is a function of the Gram sums ``a.a, a.b, b.b, a.y_c, b.y_c, y_c.y_c, G^T G, G^T a,
G^T b, G^T y_c``.

Public interface (numba functions, also called by :mod:`.nlopt_solver`):

* :func:`texel_data` packs one texel's pairs into a :class:`TexelData`;
* :func:`cost` (value only), :func:`linearize` (normal equations, cost) and
  :func:`retract` (the manifold update) are the problem's three LM callbacks;
* :func:`albedo` gives ``ks, kd`` and the cost at a geometry; :func:`gram_sums` the sums.

Layout for speed. :func:`texel_data` keeps only the pairs above both horizons (the others
contribute exactly 0 to every sum but ``y.y``) in structure-of-arrays float64 columns. The
per-pair pass (:func:`_pair_columns`, :func:`_value_column`) is then a branch-free
element-wise loop that LLVM vectorises (compiled with ``error_model="numpy"``: a division by
zero would give inf instead of raising, and no divisor there can be 0 -- ``|wi + wo| > 0``
above the horizons, the other divisors are clamped at ``TINY``); without ``fastmath``, each
lane rounds exactly as the scalar code. The sums (:func:`_gram_from_columns`) are then
accumulated pair by pair in the same order and with the same expressions as a scalar loop
over the pairs, in independent accumulators: the results are the same, bit for bit, as the
straightforward one-pass scalar code, and about three times faster.

Guard: the cost from the sums cancels when the residual is tiny relative to the data; the
LM therefore also stops when the predicted reduction falls below ``fatol = 1e-14 y.y``.

State vector of one texel: ``x = [u_x, u_y, R_00 .. R_22]`` (11 numbers).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from ..kernels import INV_PI, _spec_core, _spec_grad_core, so3_exp_nb

__all__ = ["TexelData", "texel_data", "nnls2", "gram_sums", "linear_sums", "cost", "albedo",
           "linearize", "retract", "rotate_basis", "STATE_SIZE"]

#: Length of a texel's state vector ``[u_x, u_y, R row-major]``.
STATE_SIZE = 11

#: One texel's data: ``W`` (6, P') float64 rows ``wi_x, wi_y, wi_z, wo_x, wo_y, wo_z`` of the
#: P' pairs above both horizons, ``ci`` (P',) their ``cos_i``, ``Y`` (C, P') their values;
#: ``bb = b.b``, ``by`` (C,) ``= b.y_c``, ``yy`` (C,) ``= y_c.y_c`` (``y.y`` over ALL pairs);
#: ``lo, hi`` the bounds of ``log sigma``; ``A`` (P',) and ``G`` (5, P') are work space for the
#: per-pair columns (allocated once per texel, not per pass: repeated large allocations
#: serialise the threads in the allocator and the kernel's page-fault handling).
TexelData = namedtuple("TexelData", ["W", "ci", "Y", "bb", "by", "yy", "lo", "hi", "A", "G"])

@njit(cache=True)
def texel_data(wi, wo, y, lo, hi):
    """Pack the pairs of one texel: ``wi, wo`` (P, 3), ``y`` (P, C) -> :data:`TexelData`."""
    P, C = y.shape
    keep = 0
    for p in range(P):
        # guard: a pair below either horizon has cos_i = 0 in the model: it only adds to y.y
        if float(wi[p, 2]) > 0.0 and float(wo[p, 2]) > 0.0:
            keep += 1
    W = np.empty((6, keep))
    ci = np.empty(keep)
    Y = np.empty((C, keep))
    by = np.zeros(C)
    yy = np.zeros(C)
    bb = 0.0
    q = 0
    for p in range(P):
        for c in range(C):
            yv = float(y[p, c])
            yy[c] += yv * yv
        if not (float(wi[p, 2]) > 0.0 and float(wo[p, 2]) > 0.0):
            continue
        for k in range(3):
            W[k, q] = float(wi[p, k])
            W[3 + k, q] = float(wo[p, k])
        c0 = float(wi[p, 2])
        ci[q] = c0
        b = c0 * INV_PI
        bb += b * b
        for c in range(C):
            yv = float(y[p, c])
            Y[c, q] = yv
            by[c] += b * yv
        q += 1
    return TexelData(W, ci, Y, bb, by, yy, lo, hi, np.empty(keep), np.empty((5, keep)))


@njit(cache=True)
def nnls2(aa, ab, bb, ay, by):
    """Non-negative least squares for two columns from their Gram sums.

    Minimises ``|y - k a - d b|^2`` over ``k, d >= 0`` given ``a.a, a.b, b.b, a.y, b.y``.
    Returns ``(k, d)``. Guards: a zero column gets coefficient 0; a singular 2 x 2
    system (``a`` parallel to ``b``) falls back to the better single column.
    """
    det = aa * bb - ab * ab
    if det > 1e-12 * aa * bb and aa > 0.0 and bb > 0.0:
        k = (bb * ay - ab * by) / det
        d = (aa * by - ab * ay) / det
        if k >= 0.0 and d >= 0.0:
            return k, d
    # boundary candidates: only a, only b
    k1 = max(ay / aa, 0.0) if aa > 0.0 else 0.0
    d2 = max(by / bb, 0.0) if bb > 0.0 else 0.0
    # reduction of |y|^2 achieved by each: k^2 aa vs d^2 bb
    if k1 * k1 * aa >= d2 * d2 * bb:
        return k1, 0.0
    return 0.0, d2


@njit(cache=True, error_model="numpy")
def _value_column(x, W, ci, A):
    """``A[p] = a_p = spec_p cos_i`` at the geometry ``x`` (no derivatives)."""
    sx, sy = math.exp(x[0]), math.exp(x[1])
    sx2, sy2 = sx * sx, sy * sy
    cst = (sx2 * sx) * (sy2 * sy) / math.pi
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10]
    for p in range(ci.shape[0]):
        A[p] = ci[p] * _spec_core(W[0, p], W[1, p], W[2, p], W[3, p], W[4, p], W[5, p],
                                  r00, r01, r02, r10, r11, r12, r20, r21, r22, sx2, sy2, cst)


@njit(cache=True, error_model="numpy")
def _pair_columns(x, W, ci, A, G):
    """``A[p] = a_p`` and ``G[j, p] = d a_p / d theta_j``, theta = (omega, log sx, log sy)."""
    pair_columns_at(x, math.exp(x[0]), math.exp(x[1]), W, ci, A, G)


@njit(cache=True, error_model="numpy")
def pair_columns_at(x, sx, sy, W, ci, A, G):
    """:func:`_pair_columns` with the lobe's ``sigma = (sx, sy)`` given, the basis ``R`` from ``x``.

    ``A[p] = spec_p cos_i``, ``G[j, p]`` its derivatives along ``(omega, log sx, log sy)``
    (also the second lobe of :mod:`.eq5_terms`, whose sigma is not ``exp(x[0:2])``). Its
    own loop over few arrays, so that LLVM vectorises it (more arrays in one loop need more
    run-time alias checks than the vectoriser makes).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10]
    for p in range(ci.shape[0]):
        f, g0, g1, g2, g3, g4 = _spec_grad_core(W[0, p], W[1, p], W[2, p], W[3, p], W[4, p], W[5, p],
                                                r00, r01, r02, r10, r11, r12, r20, r21, r22, sx, sy)
        c0 = ci[p]
        A[p] = f * c0
        G[0, p] = g0 * c0
        G[1, p] = g1 * c0
        G[2, p] = g2 * c0
        G[3, p] = g3 * sx * c0  # d/du_x = sx d/dsx (log-parameter)
        G[4, p] = g4 * sy * c0


@njit(cache=True)
def _value_sums(A, ci, Y):
    """``a.a``, ``a.b`` and ``a.y_c`` (C,) from the value column, pair by pair."""
    C = Y.shape[0]
    aa = 0.0
    ab = 0.0
    for p in range(A.shape[0]):
        a = A[p]
        aa += a * a
        ab += a * ci[p] * INV_PI
    ay = np.empty(C)
    for c in range(C):
        t = 0.0
        yc = Y[c]
        for p in range(A.shape[0]):
            t += A[p] * yc[p]
        ay[c] = t
    return aa, ab, ay


@njit(cache=True)
def _gram_from_columns(A, G, ci, Y):
    """The Gram sums of :func:`gram_sums` from the columns ``A`` (P',), ``G`` (5, P').

    One accumulator per sum, pairs in order (see the module docstring: exact, and several
    independent additions per pair keep the core busy).
    """
    C = Y.shape[0]
    aa = ab = 0.0
    ga0 = ga1 = ga2 = ga3 = ga4 = 0.0
    gb0 = gb1 = gb2 = gb3 = gb4 = 0.0
    s00 = s10 = s11 = s20 = s21 = s22 = s30 = s31 = s32 = s33 = s40 = s41 = s42 = s43 = s44 = 0.0
    for p in range(A.shape[0]):
        a = A[p]
        b = ci[p] * INV_PI
        g0, g1, g2, g3, g4 = G[0, p], G[1, p], G[2, p], G[3, p], G[4, p]
        aa += a * a
        ab += a * b
        ga0 += g0 * a
        ga1 += g1 * a
        ga2 += g2 * a
        ga3 += g3 * a
        ga4 += g4 * a
        gb0 += g0 * b
        gb1 += g1 * b
        gb2 += g2 * b
        gb3 += g3 * b
        gb4 += g4 * b
        s00 += g0 * g0
        s10 += g1 * g0
        s11 += g1 * g1
        s20 += g2 * g0
        s21 += g2 * g1
        s22 += g2 * g2
        s30 += g3 * g0
        s31 += g3 * g1
        s32 += g3 * g2
        s33 += g3 * g3
        s40 += g4 * g0
        s41 += g4 * g1
        s42 += g4 * g2
        s43 += g4 * g3
        s44 += g4 * g4
    ay = np.empty(C)
    Gy = np.empty((5, C))
    for c in range(C):
        t = u0 = u1 = u2 = u3 = u4 = 0.0
        yc = Y[c]
        for p in range(A.shape[0]):
            yv = yc[p]
            t += A[p] * yv
            u0 += G[0, p] * yv
            u1 += G[1, p] * yv
            u2 += G[2, p] * yv
            u3 += G[3, p] * yv
            u4 += G[4, p] * yv
        ay[c] = t
        Gy[0, c], Gy[1, c], Gy[2, c], Gy[3, c], Gy[4, c] = u0, u1, u2, u3, u4
    Ga = np.array([ga0, ga1, ga2, ga3, ga4])
    Gb = np.array([gb0, gb1, gb2, gb3, gb4])
    GG = np.array([[s00, s10, s20, s30, s40],
                   [s10, s11, s21, s31, s41],
                   [s20, s21, s22, s32, s42],
                   [s30, s31, s32, s33, s43],
                   [s40, s41, s42, s43, s44]])
    return aa, ab, ay, GG, Ga, Gb, Gy


@njit(cache=True)
def linear_sums(x, d):
    """One pass without derivatives: ``(a.a, a.b, a.y (C,))`` at the geometry ``x``."""
    _value_column(x, d.W, d.ci, d.A)
    return _value_sums(d.A, d.ci, d.Y)


@njit(cache=True)
def gram_sums(x, d):
    """One pass with derivatives: ``aa, ab, ay (C,), GG (5, 5), Ga (5,), Gb (5,), Gy (5, C)``.

    ``G`` are the derivatives of ``a`` with respect to ``(omega_t, omega_b, omega_n, log sx,
    log sy)``; ``b = cos_i / pi``.
    """
    _pair_columns(x, d.W, d.ci, d.A, d.G)
    return _gram_from_columns(d.A, d.G, d.ci, d.Y)


@njit(cache=True)
def _cost_from_sums(aa, ab, d, ay, ks, kd):
    """``0.5 sum_c |y_c - ks_c a - kd_c b|^2`` from the Gram sums; fills ks, kd (NNLS)."""
    total = 0.0
    for c in range(ay.shape[0]):
        k, e = nnls2(aa, ab, d.bb, ay[c], d.by[c])
        ks[c] = k
        kd[c] = e
        r2 = d.yy[c] - 2 * k * ay[c] - 2 * e * d.by[c] + k * k * aa + 2 * k * e * ab + e * e * d.bb
        total += 0.5 * max(r2, 0.0)  # guard: cancellation can make r2 slightly negative
    return total


@njit(cache=True)
def albedo(x, d, ks, kd):
    """``ks, kd`` (C,) >= 0 by variable projection at the geometry ``x``; returns the cost."""
    aa, ab, ay = linear_sums(x, d)
    return _cost_from_sums(aa, ab, d, ay, ks, kd)


@njit(cache=True)
def cost(x, d):
    """Cost ``0.5 RSS`` at the geometry ``x`` with the optimal ``ks, kd``."""
    C = d.Y.shape[0]
    return albedo(x, d, np.empty(C), np.empty(C))


@njit(cache=True)
def linearize(x, d, JtJ, g):
    """Kaufman variable-projection normal equations of the 5 geometric parameters.

    Fills ``JtJ`` (5, 5) and ``g = J^T r`` (5,) at ``x``; returns the cost.
    """
    aa, ab, ay, GG, Ga, Gb, Gy = gram_sums(x, d)
    C = ay.shape[0]
    ks = np.empty(C)
    kd = np.empty(C)
    total = _cost_from_sums(aa, ab, d, ay, ks, kd)
    JtJ[:, :] = 0.0
    g[:] = 0.0
    bb = d.bb
    det = aa * bb - ab * ab
    for c in range(C):
        k = ks[c]
        if k <= 0.0:  # ks_c at its bound: this channel does not see the geometry
            continue
        e = kd[c]
        k2 = k * k
        for i in range(5):
            # g = ks G^T r with r = ks a + kd b - y (A^T r = 0 on the free columns)
            g[i] += k * (k * Ga[i] + e * Gb[i] - Gy[i, c])
            for j in range(5):
                if e > 0.0 and det > 0.0:  # both free: project on span(a, b)
                    proj = (Ga[i] * (bb * Ga[j] - ab * Gb[j]) + Gb[i] * (aa * Gb[j] - ab * Ga[j])) / det
                elif aa > 0.0:  # kd at 0: project on a only
                    proj = Ga[i] * Ga[j] / aa
                else:
                    proj = 0.0
                JtJ[i, j] += k2 * (GG[i, j] - proj)
    return total


@njit(cache=True)
def freeze_bounds(x, JtJ, g):
    """Nothing to freeze: the geometry of eq. 5 has no parameter held at a bound (``u`` is
    clipped by :func:`retract`); the hook of :func:`pilefit.fit.lm.lm_solve`."""
    return None


@njit(cache=True)
def retract(x, dx, d, x_new):
    """``R <- R expm([dx_0:3]_x)`` (re-orthonormalised), ``u <- clip(u + dx_3:5, lo, hi)``."""
    x_new[0] = min(max(x[0] + dx[3], d.lo), d.hi)
    x_new[1] = min(max(x[1] + dx[4], d.lo), d.hi)
    rotate_basis(x, dx, x_new)


@njit(cache=True)
def rotate_basis(x, dx, x_new):
    """``x_new[2:11] = R expm([dx_0:3]_x)`` of ``R = x[2:11]`` (row-major), re-orthonormalised.

    The manifold update of the rotation shared by every problem whose state starts with
    ``[u_x, u_y, R]`` (this module, :mod:`.eq5_terms`).
    """
    E = so3_exp_nb(dx[0], dx[1], dx[2])
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += x[2 + 3 * i + k] * E[k, j]
            R[i, j] = s
    # Gram-Schmidt on the columns keeps R a rotation despite round-off
    for j in range(3):
        for k in range(j):
            dd = R[0, j] * R[0, k] + R[1, j] * R[1, k] + R[2, j] * R[2, k]
            for i in range(3):
                R[i, j] -= dd * R[i, k]
        nrm = math.sqrt(R[0, j] ** 2 + R[1, j] ** 2 + R[2, j] ** 2)
        for i in range(3):
            R[i, j] /= nrm
    for i in range(3):
        for j in range(3):
            x_new[2 + 3 * i + j] = R[i, j]
