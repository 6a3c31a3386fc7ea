"""Per-texel least-squares fit of the glTF material (:mod:`pilefit.gltf.brdf`) to eq. 5.

For every texel, the 13 glTF parameters (:data:`pilefit.gltf.brdf.PARAM_NAMES`) minimise

    sum over pairs p and channels c of (f_gltf(l_p, v_p) (n.l_p) - f_eq5(l_p, v_p) cos_i)^2

over a fixed subset of the Dome 1 light x view pairs (:func:`fit_pairs`), where ``f_eq5`` is the
texture's eq. 5 BRDF, or, where the texture has any of the light-transport channels ``masking``,
``multiscatter``, ``lobe2`` (:data:`pilefit.terms.TERM_CHANNELS`), its BRDF with those terms
(masking-shadowing, multiple-scattering fill, second specular lobe), both evaluated by
:func:`pilefit.terms_kernels.eval_brdf_terms_batch` as :func:`pilefit.params.predict` does: the glTF
material then approximates the full material, and the error is measured against it. The solver is a
batched, box-projected Levenberg-Marquardt (one texel per numba ``prange`` item): the Jacobian
columns of base colour, metallic and sheen colour are analytic (the model is bilinear in them),
the six others (roughness, anisotropy strength and angle, sheen roughness, normal slopes) are
forward differences. Bounds: colours, metallic and strength in [0, 1], roughness in
[:data:`~pilefit.gltf.brdf.ROUGHNESS_MIN`, 1], sheen roughness in
[:data:`~pilefit.gltf.brdf.SHEEN_ROUGHNESS_MIN`, 1], normal slopes in [-2, 2] (63 degrees).

The initial guess comes from eq. 5's own parameters (:func:`initial_guess`), so every texel is
fitted deterministically and independently of the others.

The approximation error (:func:`approximation_error`) uses exactly the fit PSNR of pilefit
(:func:`pilefit.fit.core.psnr_rmse`): ``20 log10(max / RMSE)`` over the texel's pairs and RGB
channels, max = the texel's largest reference value (eq. 5, with the terms where the texture has
them), by default over all 151 x 151 Dome 1 pairs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .. import model
from ..btf.directions import dome1_directions
from ..fit.core import psnr_rmse
from .summary import ring_psnr, view_rings
from ..params import predict
from ..terms import TERM_CHANNELS
from .brdf import (F0_DIELECTRIC, N_PARAMS, ROUGHNESS_MIN, SHEEN_ROUGHNESS_MIN, _as_theta, _sheen_lambda,
                   _table_lookup, combine, sheen_albedo_table)

__all__ = ["fit_pairs", "all_pairs", "eq5_values", "MATERIAL_KEYS", "material_keys", "initial_guess", "fit_gltf", "approximation_error",
           "LOWER", "UPPER", "fit_texture", "eval_pairs"]

LOWER = np.array([0, 0, 0, 0, ROUGHNESS_MIN, 0, -1e9, 0, 0, 0, SHEEN_ROUGHNESS_MIN, -2, -2], dtype=np.float64)
UPPER = np.array([1, 1, 1, 1, 1, 1, 1e9, 1, 1, 1, 1, 2, 2], dtype=np.float64)

#: Parameters differenced numerically and the component groups they touch.
_FD = np.array([4, 5, 6, 10, 11, 12], dtype=np.int64)
_FD_STEP = 1e-6


def all_pairs():
    """All Dome 1 light x view pairs as indices: ``(dirs (151, 3), li (22801,), vi (22801,))``, light-major."""
    d = dome1_directions()
    n = len(d)
    return d, np.repeat(np.arange(n), n), np.tile(np.arange(n), n)


def fit_pairs(n_pairs=384, seed=0):
    """A fixed random subset of the Dome 1 pairs: ``(dirs (151, 3), li, vi)``, ``li, vi`` (n_pairs,).

    The subset is the same for every texel (seeded by ``seed``); ``n_pairs >= 22801`` gives all.
    """
    d, li, vi = all_pairs()
    if n_pairs >= len(li):
        return d, li, vi
    idx = np.sort(np.random.default_rng([int(seed), 13]).choice(len(li), int(n_pairs), replace=False))
    return d, li[idx], vi[idx]


#: The texture channels the fit reads: eq. 5's maps and, where present, the light-transport terms
#: (:data:`pilefit.terms.TERM_CHANNELS`: ``masking``, ``multiscatter``, ``lobe2``).
MATERIAL_KEYS = ("kd", "ks", "basis", "sigma") + tuple(TERM_CHANNELS.values())


def material_keys(params):
    """The keys of :data:`MATERIAL_KEYS` that ``params`` has (eq. 5's four always first)."""
    return [k for k in MATERIAL_KEYS if k in params]


def eq5_values(params, wi, wo):
    """The reference BRDF times ``cos_i`` for texels ``params`` (flattened (N, ...)) at pairs (P, 3): (N, P, 3).

    The material the glTF fit approximates: eq. 5, or, where ``params`` has any of the
    light-transport channels ``masking``, ``multiscatter``, ``lobe2`` (N,)
    (:func:`pilefit.terms.terms_of`; an absent one is 0), the BRDF with those terms,
    ``g(cos_i) g(cos_o) ((1 - w) f_eq5(sigma) + w f_eq5(sigma2)) + m ks (1 + wi . wo) / (2 pi)``.
    This is :func:`pilefit.params.predict` (kernel :func:`pilefit.terms_kernels.eval_brdf_terms_batch`)
    with the same pairs for every texel. Without any term channel eq. 5 alone,
    unchanged bit for bit (and with every term 0 too).

    Parameters
    ----------
    params : dict of flattened arrays: ``kd, ks`` (N, 3), ``basis`` (N, 4), ``sigma`` (N, 2),
        optionally ``masking``, ``multiscatter``, ``lobe2`` (N,)
    wi, wo : ndarray (P, 3)   unit light and view directions, the same for every texel

    Returns
    -------
    ndarray (N, P, 3) float64, ``f cos_i`` (1/sr times the cosine).
    """
    N = len(params["kd"])
    return predict(np.broadcast_to(wi, (N,) + wi.shape), np.broadcast_to(wo, (N,) + wo.shape), params)


def initial_guess(params):
    """Starting glTF parameters (N, 13) from eq. 5 parameters (flattened arrays (N, ...)).

    For S = diag(sx^2, sy^2, 1) eq. 5's NDF is the anisotropic GGX with ``alpha = (sx, sy)``
    along the basis' t and b (SPEC / pilefit.model), so: shading normal = the basis' n (turned
    into the upper hemisphere), ``roughness = sqrt(min sigma)``, ``strength`` from
    ``alpha_t = max sigma`` (``alpha_t = mix(alpha, 1, strength^2)``), angle = the direction of
    the larger sigma's axis in the tangent plane; base colour = kd, metallic 0, sheen 0.05 grey
    with roughness 0.5.
    """
    R = model.quat_to_matrix(np.asarray(params["basis"], dtype=np.float64))
    sig = np.asarray(params["sigma"], dtype=np.float64)
    N = len(sig)
    th = np.zeros((N, N_PARAMS))
    th[:, 0:3] = np.clip(params["kd"], 0, 1)
    n = R[:, :, 2] * np.where(R[:, 2:3, 2] < 0, -1.0, 1.0)
    nz = np.maximum(n[:, 2], 0.3)
    th[:, 11] = np.clip(n[:, 0] / nz, -2, 2)
    th[:, 12] = np.clip(n[:, 1] / nz, -2, 2)
    ab = np.clip(sig.min(axis=1), ROUGHNESS_MIN ** 2, 1.0)
    at = np.clip(sig.max(axis=1), ab, 1.0)
    th[:, 4] = np.sqrt(ab)
    th[:, 5] = np.sqrt(np.clip((at - ab) / np.maximum(1 - ab, 1e-9), 0, 1))
    axis = np.where((sig[:, 0] > sig[:, 1])[:, None], R[:, :, 0], R[:, :, 1])
    th[:, 6] = np.arctan2(axis[:, 1], axis[:, 0])
    th[:, 7:10] = 0.05
    th[:, 10] = 0.5
    return th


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
    for p in range(P):
        nl, F, w5, DV, S, Emax = comps[p, 0], comps[p, 1], comps[p, 2], comps[p, 3], comps[p, 4], comps[p, 5]
        scale = 1.0 - smax * Emax
        A = ((1.0 - m) * (1.0 - F) / math.pi + m * (1.0 - w5) * DV) * nl
        B = ((1.0 - m) * F + m * w5) * DV * nl
        dA = (-(1.0 - F) / math.pi + (1.0 - w5) * DV) * nl
        dB = (w5 - F) * DV * nl
        for c in range(3):
            row = 3 * p + c
            for k in range(N_PARAMS):
                J[row, k] = 0.0
            base = theta[c]
            J[row, c] = scale * A
            J[row, 3] = scale * (base * dA + dB)
            J[row, 7 + c] = S * nl
            J[row, kmax] -= Emax * (base * A + B)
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
def _lm_batch(theta0, dirs, li, vi, pc, y, table, lo, hi, max_iter, tol):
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
def _eval_pairs_batch(theta, dirs, li, vi, pc, table):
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


def _pair_constants(dirs, li, vi):
    """Parameter-independent per-pair constants (P, 4): 1/|l+v|, dielectric F(v.h), (1-|v.h|)^5, 0."""
    l, v = dirs[li], dirs[vi]
    s = l + v
    norm = np.linalg.norm(s, axis=1)
    inv = np.where(norm > 1e-12, 1.0 / np.maximum(norm, 1e-12), 0.0)
    vh = np.abs(np.sum(v * s, axis=1)) * inv
    w5 = (1.0 - vh) ** 5
    return np.ascontiguousarray(np.stack([inv, F0_DIELECTRIC + (1 - F0_DIELECTRIC) * w5, w5, np.zeros_like(w5)], 1))


def eval_pairs(theta, dirs, li, vi):
    """The glTF model times ``n.l`` at index pairs: ``dirs`` (M, 3), ``li, vi`` (P,) -> (N, P, 3).

    The fast path of the fit (per-direction terms shared by the pairs); equals
    :func:`pilefit.gltf.brdf.eval_gltf_batch` at ``dirs[li], dirs[vi]``.
    """
    dirs = np.ascontiguousarray(dirs, dtype=np.float64)
    li = np.ascontiguousarray(li, dtype=np.int64)
    vi = np.ascontiguousarray(vi, dtype=np.int64)
    return _eval_pairs_batch(_as_theta(theta), dirs, li, vi, _pair_constants(dirs, li, vi), sheen_albedo_table())


def fit_gltf(y, dirs, li, vi, theta0, max_iter=40, tol=1e-6):
    """Fit the glTF parameters per texel by batched projected Levenberg-Marquardt.

    Parameters
    ----------
    y : ndarray (N, P, 3)     target values ``f_eq5 cos_i`` (or any ``f cos`` data) at the pairs.
    dirs : ndarray (M, 3)     directions; pair ``p`` is light ``dirs[li[p]]``, view ``dirs[vi[p]]``
                              (the same pairs for every texel).
    li, vi : ndarray (P,)     int indices into ``dirs``.
    theta0 : ndarray (N, 13)  starting parameters (:func:`initial_guess`).
    max_iter : int            LM iterations per texel.
    tol : float               stop when an accepted step lowers the cost by less than this, relatively.

    Returns
    -------
    theta : (N, 13), with the anisotropy angle wrapped to (-pi/2, pi/2] (the model depends on
    the direction only up to sign); cost : (N,) sum of squared residuals; iterations : (N,);
    converged : (N,) bool.
    """
    y = np.ascontiguousarray(y, dtype=np.float64)
    dirs = np.ascontiguousarray(dirs, dtype=np.float64)
    li = np.ascontiguousarray(li, dtype=np.int64)
    vi = np.ascontiguousarray(vi, dtype=np.int64)
    theta0 = _as_theta(theta0)
    if (y.ndim != 3 or y.shape[1:] != (len(li), 3) or li.shape != vi.shape or dirs.ndim != 2
            or theta0.shape != (len(y), N_PARAMS)):
        raise ValueError(f"fit_gltf: y (N, P, 3), li, vi (P,), theta0 (N, 13) expected, got "
                         f"{y.shape}, {li.shape}, {vi.shape}, {theta0.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError("fit_gltf: target values contain NaN or Inf")
    theta, cost, iters, conv = _lm_batch(theta0, dirs, li, vi, _pair_constants(dirs, li, vi), y,
                                         sheen_albedo_table(), LOWER, UPPER, int(max_iter), float(tol))
    theta[:, 6] = np.pi / 2 - np.mod(np.pi / 2 - theta[:, 6], np.pi)
    return theta, cost, iters, conv


def approximation_error(params, theta, pairs=None, chunk=64, rings=False):
    """Per-texel approximation error of the glTF material against eq. 5 (with terms where given), dB.

    ``20 log10(max / RMSE)`` over the pairs and RGB channels, max = the texel's largest eq. 5
    value (``f cos_i``, the reference's) over them: :func:`pilefit.fit.core.psnr_rmse`, the fit PSNR's
    definition. ``params``: flattened eq. 5 arrays (N, ...); ``theta`` (N, 13);
    ``pairs``: ``(dirs, li, vi)`` as :func:`fit_pairs` (default all 22,801 Dome 1 pairs). With
    any of ``masking``, ``multiscatter``, ``lobe2`` (N,) in ``params`` the reference (and its max)
    is the BRDF with those terms (:func:`eq5_values`).

    Returns ``(psnr_db (N,), rmse (N,))``; with ``rings``, also ``ring_deg (R,)``, ``ring_db (N, R)``:
    per view zenith ring (:func:`pilefit.gltf.summary.view_rings`), its pairs' RMSE against the texel's max.
    """
    dirs, li, vi = all_pairs() if pairs is None else pairs
    wi, wo = dirs[li], dirs[vi]
    N = len(theta)
    psnr = np.empty(N)
    rmse = np.empty(N)
    ring_deg, ring_of = view_rings(wo)
    ring_db = np.empty((N, len(ring_deg)))
    for s in range(0, N, chunk):
        sl = slice(s, min(s + chunk, N))
        sub = {k: np.asarray(params[k])[sl] for k in material_keys(params)}
        target = eq5_values(sub, wi, wo)
        approx = eval_pairs(theta[sl], dirs, li, vi)
        psnr[sl], rmse[sl] = psnr_rmse(target, approx)
        if rings:
            ring_db[sl] = ring_psnr(target, approx, ring_of, len(ring_deg))
    return (psnr, rmse, ring_deg, ring_db) if rings else (psnr, rmse)


def fit_texture(params, n_pairs=384, max_iter=40, seed=0, error_pairs=None, decode=None):
    """Fit the glTF material to every texel of a texture.

    Parameters
    ----------
    params : dict   eq. 5 maps ``kd, ks`` (H, W, 3), ``basis`` (H, W, 4), ``sigma`` (H, W, 2);
        optionally ``masking``, ``multiscatter``, ``lobe2`` (H, W): the fit's target and the
        error's reference are then the BRDF with these light-transport terms (:func:`eq5_values`).
    n_pairs : int   Dome 1 pairs used by the fit (:func:`fit_pairs`).
    max_iter : int  LM iterations.
    seed : int      the pair subset's seed.
    error_pairs : int, optional   pairs for the error map (default all 22,801).
    decode : callable, optional   maps the fitted (H, W, 13) to the parameters actually used
        (e.g. after quantisation into 8-bit textures); the error is that of the decoded ones.

    Returns
    -------
    dict with ``theta`` (H, W, 13: decoded if ``decode``), ``theta_fit`` (H, W, 13: the fit's),
    ``error_db`` (H, W) and ``rmse`` (H, W) of ``theta``, ``iterations`` (H, W), ``converged`` (H, W) bool,
    ``ring_deg`` (R,) and ``ring_error_db`` (H, W, R): the error per view zenith ring
    (:func:`approximation_error`).
    """
    H, W = np.asarray(params["kd"]).shape[:2]
    flat = {k: np.asarray(params[k], dtype=np.float64).reshape(H * W, -1) for k in ("kd", "ks", "basis", "sigma")}
    flat.update({k: np.asarray(params[k], dtype=np.float64).reshape(H * W) for k in material_keys(params)
                 if k not in flat})
    dirs, li, vi = fit_pairs(n_pairs, seed)
    y = eq5_values(flat, dirs[li], dirs[vi])
    theta, cost, iters, conv = fit_gltf(y, dirs, li, vi, initial_guess(flat), max_iter=max_iter)
    theta_fit = theta.reshape(H, W, N_PARAMS)
    used = theta_fit if decode is None else np.asarray(decode(theta_fit), dtype=np.float64)
    pairs = None if error_pairs is None else fit_pairs(error_pairs, seed + 1)
    err, rmse, ring_deg, ring_db = approximation_error(flat, used.reshape(H * W, N_PARAMS), pairs, rings=True)
    return {"theta": used, "theta_fit": theta_fit, "error_db": err.reshape(H, W),
            "rmse": rmse.reshape(H, W), "iterations": iters.reshape(H, W), "converged": conv.reshape(H, W),
            "ring_deg": ring_deg, "ring_error_db": ring_db.reshape(H, W, -1)}
