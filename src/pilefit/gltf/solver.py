"""The batched Levenberg-Marquardt solver of the glTF fit (:func:`pilefit.gltf.fit.fit_gltf`), in numba.

One texel per ``prange`` item. The residuals and the analytic Jacobian columns share
:func:`pilefit.gltf.brdf.combine` with the generic per-pair path; the nonlinear parameters are
differenced forward.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .brdf import (F0_DIELECTRIC, N_PARAMS, SPECULAR, SPECULAR_COLOR, _sheen_lambda, _table_lookup, combine,
                   dielectric_fresnel)

__all__ = ["lm_batch", "eval_pairs_batch", "pair_constants"]

#: Parameters differenced numerically and the component groups they touch.
_FD = np.array([4, 5, 6, 10, 11, 12], dtype=np.int64)
_FD_STEP = 1e-6

# --------------------------------------------------------------------------- the solver
#
# Speed: the pairs are index pairs into a small direction set (Dome 1: 151), so everything that
# depends on one direction only (n.w, the GGX Smith lengths, the sheen Lambda and E) is computed
# once per direction and parameter vector, and per pair only the half-vector terms remain. The
# generic per-pair path (:func:`pilefit.gltf.brdf.components`) computes the same numbers and is
# the reference the tests compare this one with.

_DT = 6  # per-direction terms: n.w, T.w, B.w, GGX length, sheen Lambda, sheen E


@njit(cache=True, fastmath=False)
def _dir_terms(theta, dirs, table, dt, ggx, sheen):
    """Per-direction terms at ``theta`` into ``dt`` (M, 6); ``ggx``/``sheen``: which parts to update."""
    s = 1.0 / math.sqrt(theta[11] * theta[11] + theta[12] * theta[12] + 1.0)
    nx, ny, nz = theta[11] * s, theta[12] * s, s
    r = theta[4]
    ab = r * r
    at = ab + (1.0 - ab) * theta[5] * theta[5]
    ca, sa = math.cos(theta[6]), math.sin(theta[6])
    a = theta[10]
    for k in range(dirs.shape[0]):
        wx, wy, wz = dirs[k, 0], dirs[k, 1], dirs[k, 2]
        nw = nx * wx + ny * wy + nz * wz
        dt[k, 0] = nw
        if ggx:
            tw = ca * wx + sa * wy
            bw = -sa * wx + ca * wy
            dt[k, 1] = tw
            dt[k, 2] = bw
            dt[k, 3] = math.sqrt((at * tw) ** 2 + (ab * bw) ** 2 + nw * nw)
        if sheen:
            if nw > 0.0:
                dt[k, 4] = _sheen_lambda(nw, a)
                dt[k, 5] = _table_lookup(table, nw, a)
            else:
                dt[k, 4] = 0.0
                dt[k, 5] = 0.0


@njit(cache=True, fastmath=False)
def _pair_comps(theta, li, vi, pc, dt, comps, ggx, sheen):
    """Per-pair components (P, 6) as :func:`pilefit.gltf.brdf.components` from the direction terms.

    ``pc`` (P, 4): per-pair constants ``1/|l+v|``, dielectric F, ``w5``, unused.
    """
    r = theta[4]
    ab = r * r
    at = ab + (1.0 - ab) * theta[5] * theta[5]
    a2 = at * ab
    a = theta[10]
    cD = (2.0 + 1.0 / a) / (2.0 * math.pi)
    ex = 0.5 / a
    for p in range(li.shape[0]):
        i = li[p]
        o = vi[p]
        nl = dt[i, 0]
        nv = dt[o, 0]
        if nl <= 0.0 or nv <= 0.0:
            for k in range(6):
                comps[p, k] = 0.0
            continue
        inv = pc[p, 0]
        nh = (nl + nv) * inv
        comps[p, 0] = nl
        comps[p, 1] = pc[p, 1]
        comps[p, 2] = pc[p, 2]
        if ggx:
            th = (dt[i, 1] + dt[o, 1]) * inv
            bh = (dt[i, 2] + dt[o, 2]) * inv
            f0 = ab * th
            f1 = at * bh
            f2 = a2 * nh
            w2 = a2 / max(f0 * f0 + f1 * f1 + f2 * f2, 1e-300)
            D = a2 * w2 * w2 / math.pi
            V = min(0.5 / max(nl * dt[o, 3] + nv * dt[i, 3], 1e-300), 1.0)
            comps[p, 3] = D * V
        if sheen:
            sin2 = max(1.0 - nh * nh, 0.0)
            Ds = cD * math.pow(sin2, ex)
            Vs = 1.0 / ((1.0 + dt[o, 4] + dt[i, 4]) * (4.0 * nv * nl))
            comps[p, 4] = Ds * Vs
            comps[p, 5] = max(dt[o, 5], dt[i, 5])


@njit(cache=True, fastmath=False)
def _residuals(theta, dirs, li, vi, pc, y, table, dt, comps, r):
    _dir_terms(theta, dirs, table, dt, True, True)
    _pair_comps(theta, li, vi, pc, dt, comps, True, True)
    cost = 0.0
    for p in range(li.shape[0]):
        for c in range(3):
            d = combine(theta, comps[p], c) - y[p, c]
            r[3 * p + c] = d
            cost += d * d
    return cost


@njit(cache=True, fastmath=False)
def _jacobian(theta, dirs, li, vi, pc, table, dt, comps, J, tmp_theta, dt2, comps2, hi):
    P = li.shape[0]
    smax = max(theta[7], max(theta[8], theta[9]))
    kmax = 7
    if theta[8] > theta[kmax]:
        kmax = 8
    if theta[9] > theta[kmax]:
        kmax = 9
    m = theta[3]
    s = theta[SPECULAR]
    for p in range(P):
        nl, w5, DV, S, Emax = comps[p, 0], comps[p, 2], comps[p, 3], comps[p, 4], comps[p, 5]
        scale = 1.0 - smax * Emax
        for c in range(3):
            row = 3 * p + c
            for k in range(N_PARAMS):
                J[row, k] = 0.0
            base = theta[c]
            f0 = theta[SPECULAR_COLOR + c]
            F = dielectric_fresnel(f0, s, w5)  # linear in f0 and in s
            diel = (1.0 - F) * base / math.pi + F * DV
            metal = (base + (1.0 - base) * w5) * DV
            dF = (DV - base / math.pi) * (1.0 - m) * scale * nl  # d f / d F
            J[row, c] = scale * ((1.0 - m) * (1.0 - F) / math.pi + m * (1.0 - w5) * DV) * nl
            J[row, 3] = scale * (metal - diel) * nl
            J[row, 7 + c] = S * nl
            J[row, kmax] -= Emax * ((1.0 - m) * diel + m * metal) * nl
            J[row, SPECULAR_COLOR + c] = dF * s * (1.0 - w5)
            J[row, SPECULAR] = dF * (f0 + (1.0 - f0) * w5)
    # forward differences for the nonlinear parameters (stepping inward at an upper bound);
    # roughness / anisotropy touch only the GGX terms, sheen roughness only the sheen terms
    for j in range(_FD.size):
        k = _FD[j]
        for i in range(N_PARAMS):
            tmp_theta[i] = theta[i]
        h = _FD_STEP * max(1.0, abs(theta[k]))
        if theta[k] + h > hi[k]:
            h = -h
        tmp_theta[k] = theta[k] + h
        ggx = k != 10
        sheen = k == 10 or k == 11 or k == 12
        dt2[:, :] = dt
        comps2[:, :] = comps
        _dir_terms(tmp_theta, dirs, table, dt2, ggx, sheen)
        _pair_comps(tmp_theta, li, vi, pc, dt2, comps2, ggx, sheen)
        for p in range(P):
            for c in range(3):
                J[3 * p + c, k] = (combine(tmp_theta, comps2[p], c) - combine(theta, comps[p], c)) / h


@njit(cache=True, fastmath=False, parallel=True)
def lm_batch(theta0, dirs, li, vi, pc, y, table, lo, hi, max_iter, tol):
    N = theta0.shape[0]
    P = li.shape[0]
    M = dirs.shape[0]
    K = N_PARAMS
    theta = theta0.copy()
    cost_out = np.zeros(N)
    iters = np.zeros(N, dtype=np.int64)
    conv = np.zeros(N, dtype=np.bool_)
    for n in prange(N):
        th = theta[n].copy()
        dt = np.zeros((M, _DT))
        dt2 = np.zeros((M, _DT))
        comps = np.zeros((P, 6))
        comps2 = np.zeros((P, 6))
        r = np.empty(3 * P)
        r_new = np.empty(3 * P)
        J = np.empty((3 * P, K))
        tmp_theta = np.empty(K)
        cand = np.empty(K)
        for k in range(K):
            th[k] = min(max(th[k], lo[k]), hi[k])
        cost = _residuals(th, dirs, li, vi, pc, y[n], table, dt, comps, r)
        lam = 1e-3
        it = 0
        done = False
        while it < max_iter and not done:
            it += 1
            _jacobian(th, dirs, li, vi, pc, table, dt, comps, J, tmp_theta, dt2, comps2, hi)
            JtJ = J.T @ J
            g = J.T @ r
            # active set: a parameter at a bound whose gradient points outward stays there
            for k in range(K):
                if (th[k] <= lo[k] and g[k] > 0.0) or (th[k] >= hi[k] and g[k] < 0.0):
                    for q in range(K):
                        JtJ[k, q] = 0.0
                        JtJ[q, k] = 0.0
                    JtJ[k, k] = 1.0
                    g[k] = 0.0
            accepted = False
            for _ in range(12):
                A = JtJ.copy()
                for k in range(K):
                    A[k, k] += lam * max(JtJ[k, k], 1e-12) + 1e-15
                delta = np.linalg.solve(A, -g)
                for k in range(K):
                    cand[k] = min(max(th[k] + delta[k], lo[k]), hi[k])
                c_new = _residuals(cand, dirs, li, vi, pc, y[n], table, dt2, comps2, r_new)
                if c_new < cost:
                    rel = (cost - c_new) / max(cost, 1e-300)
                    for k in range(K):
                        th[k] = cand[k]
                    dt[:, :] = dt2
                    comps[:, :] = comps2
                    r[:] = r_new
                    cost = c_new
                    lam = max(lam / 3.0, 1e-9)
                    accepted = True
                    if rel < tol:
                        done = True
                        conv[n] = True
                    break
                lam *= 4.0
            if not accepted:  # no descent at any damping: a (projected) minimum
                done = True
                conv[n] = True
        theta[n] = th
        cost_out[n] = cost
        iters[n] = it
    return theta, cost_out, iters, conv


@njit(cache=True, fastmath=False, parallel=True)
def eval_pairs_batch(theta, dirs, li, vi, pc, table):
    N = theta.shape[0]
    P = li.shape[0]
    out = np.empty((N, P, 3))
    for n in prange(N):
        dt = np.zeros((dirs.shape[0], _DT))
        comps = np.zeros((P, 6))
        _dir_terms(theta[n], dirs, table, dt, True, True)
        _pair_comps(theta[n], li, vi, pc, dt, comps, True, True)
        for p in range(P):
            for c in range(3):
                out[n, p, c] = combine(theta[n], comps[p], c)
    return out


def pair_constants(dirs, li, vi):
    """Parameter-independent per-pair constants (P, 4): 1/|l+v|, dielectric F(v.h), (1-|v.h|)^5, 0."""
    l, v = dirs[li], dirs[vi]
    s = l + v
    norm = np.linalg.norm(s, axis=1)
    inv = np.where(norm > 1e-12, 1.0 / np.maximum(norm, 1e-12), 0.0)
    vh = np.abs(np.sum(v * s, axis=1)) * inv
    w5 = (1.0 - vh) ** 5
    return np.ascontiguousarray(np.stack([inv, F0_DIELECTRIC + (1 - F0_DIELECTRIC) * w5, w5, np.zeros_like(w5)], 1))
