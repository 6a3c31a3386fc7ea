"""Batched Levenberg-Marquardt for eq. 13-15, compiled with numba.

Two layers:

* a generic, problem-agnostic LM in reverse-communication form (Marquardt scaling,
  Nielsen's damping update, MINPACK-style ``ftol / xtol / gtol`` tests):
  :func:`lm_start`, :func:`lm_propose`, :func:`lm_judge`, :func:`lm_accepted`. A problem
  drives them with its own ``linearize`` (J^T J, J^T r, cost = 0.5 ||r||^2), ``cost_at``
  and ``retract`` (the manifold update); the loop is::

      cost = linearize(x, JtJ, g); lm_start(fs, cost)
      while lm_propose(fs, x, JtJ, g, scale, xtol, gtol, fatol, max_iter, dx):
          retract(x, dx, xt)
          if lm_judge(fs, cost_at(xt)):
              x[:] = xt; lm_accepted(fs, linearize(x, JtJ, g), ftol)

  (reverse communication, not function arguments, because numba cannot cache functions
  that take other compiled functions as arguments). The eq. 5 driver evaluates the trial
  point with ``linearize`` directly (one pass with derivatives instead of a value pass and,
  when accepted, a derivative pass). The More-Garbow-Hillstrom tests
  (``tests/test_lm_mgh.py``) drive the same four functions.
* the eq. 5 problem, one texel per call, and :func:`fit_batch`, which runs all texels of
  a tile in parallel (``prange``).

Eq. 5 problem: parameterisation and variable projection
-------------------------------------------------------
Measured values are BTF values ``y = f cos_i`` (SPEC 3), so the model of pair ``p``,
channel ``c`` is ``ks_c a_p + kd_c b_p`` with ``a_p = spec_p cos_i`` and ``b_p = cos_i / pi``:
linear in ``(ks_c, kd_c)``. The non-linear parameters are 5: a LOCAL rotation
``omega`` (``R' = R expm([omega]_x)``, re-centred after every accepted step, so there is no
gimbal lock) and ``u = log(sigma_x, sigma_y)`` (log-parameters: sigma stays positive;
bounded to ``sigma_bounds``); the scale is fixed, sigma along n = 1. For fixed geometry
``(ks_c, kd_c)`` is the non-negative least-squares solution of a 2 x 2 problem (closed
form, :func:`nnls2`), i.e. variable projection; the reduced Jacobian is Kaufman's
``J_c = ks_c (I - P_A) G`` with ``G_pj = d a_p / d theta_j`` and ``P_A`` the projector on the
free columns of ``A = [a b]``. Everything the LM needs (``J^T J``, ``J^T r``, the cost) is a
function of the sums ``a.a, a.b, b.b, a.y_c, b.y_c, y_c.y_c, G^T G, G^T a, G^T b, G^T y_c``,
accumulated in one pass over the pairs: no per-pair arrays are stored.

Guard: the cost from these sums cancels when the residual is tiny relative to the data;
the loop therefore also stops when the predicted reduction falls below
``fatol = 1e-14 * y.y``.

State vector of one texel: ``x = [u_x, u_y, R_00 .. R_22]`` (11 numbers).
Status codes: 1 ftol, 2 xtol, 3 gtol, 4 fatol (converged), 0 max iterations, -1 failed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..kernels import so3_exp_nb, specular_grad, specular_value

__all__ = ["lm_start", "lm_propose", "lm_judge", "lm_accepted", "lm_running", "LM_STATE", "nnls2", "fit_texel", "fit_batch", "albedo_batch", "ANISOTROPIC", "ISOTROPIC", "normal_matrix_full", "STATUS_NAMES"]

STATUS_NAMES = {1: "ftol", 2: "xtol", 3: "gtol", 4: "fatol", 0: "max_iterations", -1: "failed"}
_INV_PI = 1.0 / math.pi


# --------------------------------------------------------------------------- generic LM


@njit(cache=True)
def _cholesky_solve(A, b, x):
    """Solve ``A x = b`` for symmetric positive definite ``A`` (n x n); False if not PD."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:  # guard: not positive definite (or NaN)
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    y = np.empty(n)
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        t = y[i]
        for k in range(i + 1, n):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]
    return True


# State of one LM run, a float64 array ``fs`` of length LM_STATE:
_COST, _LAM, _NU, _IT, _STATUS, _PRED, _FRESH = 0, 1, 2, 3, 4, 5, 6
LM_STATE = 7
_RUNNING = -2


@njit(cache=True)
def lm_start(fs, cost):
    """Initialise the LM state ``fs`` (LM_STATE,) after the first linearisation at ``cost``."""
    fs[_COST] = cost
    fs[_LAM] = 1e-3
    fs[_NU] = 2.0
    fs[_IT] = 0.0
    fs[_STATUS] = _RUNNING if math.isfinite(cost) else -1.0
    fs[_PRED] = 0.0
    fs[_FRESH] = 1.0


@njit(cache=True)
def lm_propose(fs, x, JtJ, g, scale, xtol, gtol, fatol, max_iter, dx):
    """Propose the next step ``dx`` from the current linearisation, or finish.

    Solves ``(J^T J + lam diag(scale)) dx = -g`` (Marquardt scaling with the running
    maximum of ``diag(J^T J)``, as MINPACK); a Cholesky failure raises ``lam``. Returns
    True when a step is proposed, False when the run has ended (``fs[_STATUS]`` >= -1).
    """
    if fs[_STATUS] != _RUNNING:
        return False
    n = g.shape[0]
    if fs[_FRESH] == 1.0:  # a new linearisation: one more iteration
        if fs[_IT] >= max_iter:
            fs[_STATUS] = 0.0
            return False
        fs[_IT] += 1.0
        fs[_FRESH] = 0.0
        gmax = 0.0
        for j in range(n):
            gmax = max(gmax, abs(g[j]))
            scale[j] = max(scale[j], JtJ[j, j])
        if gmax <= gtol:
            fs[_STATUS] = 3.0
            return False
    dmax = 0.0
    for j in range(n):
        dmax = max(dmax, scale[j])
    floor = 1e-12 * dmax if dmax > 0.0 else 1e-12  # guard: unidentified directions
    A = np.empty((n, n))
    mg = np.empty(n)
    while True:
        lam = fs[_LAM]
        for i in range(n):
            for j in range(n):
                A[i, j] = JtJ[i, j]
            A[i, i] += lam * max(scale[i], floor)
            mg[i] = -g[i]
        if _cholesky_solve(A, mg, dx):
            break
        fs[_LAM] = lam * fs[_NU]
        fs[_NU] *= 2.0
        if fs[_LAM] > 1e32:  # guard: the damped system never became positive definite
            fs[_STATUS] = -1.0
            return False
    pred = 0.0
    dnorm = 0.0
    xnorm = 0.0
    for i in range(n):
        Jd = 0.0
        for j in range(n):
            Jd += JtJ[i, j] * dx[j]
        pred -= dx[i] * g[i] + 0.5 * dx[i] * Jd
        dnorm += dx[i] * dx[i]
        xnorm += x[i] * x[i]
    if math.sqrt(dnorm) <= xtol * (math.sqrt(xnorm) + xtol):
        fs[_STATUS] = 2.0
        return False
    if pred <= fatol:
        fs[_STATUS] = 4.0
        return False
    fs[_PRED] = pred
    return True


@njit(cache=True)
def lm_judge(fs, cost_trial):
    """Accept (True) or reject the proposed step given the cost at the trial point.

    Gain ratio ``rho = actual / predicted reduction``; accepted when ``rho > 1e-4``, then
    ``lam *= max(1/3, 1 - (2 rho - 1)^3)`` (Nielsen), else ``lam *= nu, nu *= 2``.
    """
    pred = fs[_PRED]
    rho = (fs[_COST] - cost_trial) / pred if pred > 0.0 else -1.0
    if math.isfinite(cost_trial) and rho > 1e-4:
        t = 2.0 * rho - 1.0
        fs[_LAM] *= max(1.0 / 3.0, 1.0 - t * t * t)
        fs[_NU] = 2.0
        return True
    fs[_LAM] *= fs[_NU]
    fs[_NU] *= 2.0
    if fs[_LAM] > 1e32:  # guard: no descent possible in float64 -> at the minimum
        fs[_STATUS] = 4.0
    return False


@njit(cache=True)
def lm_accepted(fs, cost_new, ftol):
    """Record the cost after an accepted step (and its re-linearisation); ``ftol`` test."""
    red = fs[_COST] - cost_new
    fs[_COST] = cost_new
    fs[_FRESH] = 1.0
    if red <= ftol * cost_new and fs[_PRED] <= ftol * cost_new:
        fs[_STATUS] = 1.0


@njit(cache=True)
def lm_running(fs):
    """True while the run has not ended."""
    return fs[_STATUS] == _RUNNING


# --------------------------------------------------------------------------- eq. 5 problem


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


@njit(cache=True, inline="always")
def _geometry(x, R):
    for i in range(3):
        for j in range(3):
            R[i, j] = x[2 + 3 * i + j]
    return math.exp(x[0]), math.exp(x[1])


@njit(cache=True)
def _linear_sums(x, wi, wo, y, ci):
    """One pass without derivatives: ``a.a, a.b, a.y_c`` (returns aa, ab, ay (C,))."""
    R = np.empty((3, 3))
    sx, sy = _geometry(x, R)
    P, C = y.shape
    ay = np.zeros(C)
    aa = 0.0
    ab = 0.0
    for p in range(P):
        s = specular_value(float(wi[p, 0]), float(wi[p, 1]), float(wi[p, 2]),
                           float(wo[p, 0]), float(wo[p, 1]), float(wo[p, 2]), R, sx, sy)
        a = s * ci[p]
        aa += a * a
        ab += a * ci[p] * _INV_PI
        for c in range(C):
            ay[c] += a * y[p, c]
    return aa, ab, ay


@njit(cache=True)
def _cost_from_sums(aa, ab, bb, ay, by, yy, ks, kd):
    """``0.5 sum_c |y_c - ks_c a - kd_c b|^2`` from the Gram sums; fills ks, kd (NNLS)."""
    cost = 0.0
    for c in range(ay.shape[0]):
        k, d = nnls2(aa, ab, bb, ay[c], by[c])
        ks[c] = k
        kd[c] = d
        r2 = yy[c] - 2 * k * ay[c] - 2 * d * by[c] + k * k * aa + 2 * k * d * ab + d * d * bb
        cost += 0.5 * max(r2, 0.0)  # guard: cancellation can make r2 slightly negative
    return cost


@njit(cache=True)
def _brdf_cost(x, data):
    wi, wo, y, ci, bb, by, yy, lo, hi = data
    aa, ab, ay = _linear_sums(x, wi, wo, y, ci)
    C = y.shape[1]
    return _cost_from_sums(aa, ab, bb, ay, by, yy, np.empty(C), np.empty(C))


@njit(cache=True)
def _gram_sums(x, wi, wo, y, ci):
    """One pass with derivatives: aa, ab, ay (C,), GG (5,5), Ga (5,), Gb (5,), Gy (5, C)."""
    R = np.empty((3, 3))
    sx, sy = _geometry(x, R)
    P, C = y.shape
    grad = np.empty(5)
    Gp = np.empty(5)
    GG = np.zeros((5, 5))
    Ga = np.zeros(5)
    Gb = np.zeros(5)
    Gy = np.zeros((5, C))
    ay = np.zeros(C)
    aa = 0.0
    ab = 0.0
    for p in range(P):
        s = specular_grad(float(wi[p, 0]), float(wi[p, 1]), float(wi[p, 2]),
                          float(wo[p, 0]), float(wo[p, 1]), float(wo[p, 2]), R, sx, sy, grad)
        c0 = ci[p]
        a = s * c0
        b = c0 * _INV_PI
        Gp[0] = grad[0] * c0
        Gp[1] = grad[1] * c0
        Gp[2] = grad[2] * c0
        Gp[3] = grad[3] * sx * c0  # d/du_x = sx d/dsx (log-parameter)
        Gp[4] = grad[4] * sy * c0
        aa += a * a
        ab += a * b
        for c in range(C):
            ay[c] += a * y[p, c]
        for i in range(5):
            gi = Gp[i]
            Ga[i] += gi * a
            Gb[i] += gi * b
            for c in range(C):
                Gy[i, c] += gi * y[p, c]
            for j in range(i + 1):
                GG[i, j] += gi * Gp[j]
    for i in range(5):
        for j in range(i):
            GG[j, i] = GG[i, j]
    return aa, ab, ay, GG, Ga, Gb, Gy


@njit(cache=True)
def _brdf_linearize(x, data, JtJ, g):
    """Kaufman variable-projection normal equations of the 5 geometric parameters."""
    wi, wo, y, ci, bb, by, yy, lo, hi = data
    aa, ab, ay, GG, Ga, Gb, Gy = _gram_sums(x, wi, wo, y, ci)
    C = y.shape[1]
    ks = np.empty(C)
    kd = np.empty(C)
    cost = _cost_from_sums(aa, ab, bb, ay, by, yy, ks, kd)
    JtJ[:, :] = 0.0
    g[:] = 0.0
    det = aa * bb - ab * ab
    for c in range(C):
        k = ks[c]
        if k <= 0.0:  # ks_c at its bound: this channel does not see the geometry
            continue
        d = kd[c]
        k2 = k * k
        for i in range(5):
            # g = ks G^T r with r = ks a + kd b - y (A^T r = 0 on the free columns)
            g[i] += k * (k * Ga[i] + d * Gb[i] - Gy[i, c])
            for j in range(5):
                if d > 0.0 and det > 0.0:  # both free: project on span(a, b)
                    proj = (Ga[i] * (bb * Ga[j] - ab * Gb[j]) + Gb[i] * (aa * Gb[j] - ab * Ga[j])) / det
                elif aa > 0.0:  # kd at 0: project on a only
                    proj = Ga[i] * Ga[j] / aa
                else:
                    proj = 0.0
                JtJ[i, j] += k2 * (GG[i, j] - proj)
    return cost


@njit(cache=True)
def _brdf_retract(x, dx, data, x_new):
    """``R <- R expm([dx_0:3]_x)`` (re-orthonormalised), ``u <- clip(u + dx_3:5)``."""
    lo = data[7]
    hi = data[8]
    x_new[0] = min(max(x[0] + dx[3], lo), hi)
    x_new[1] = min(max(x[1] + dx[4], lo), hi)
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
            d = R[0, j] * R[0, k] + R[1, j] * R[1, k] + R[2, j] * R[2, k]
            for i in range(3):
                R[i, j] -= d * R[i, k]
        nrm = math.sqrt(R[0, j] ** 2 + R[1, j] ** 2 + R[2, j] ** 2)
        for i in range(3):
            R[i, j] /= nrm
    for i in range(3):
        for j in range(3):
            x_new[2 + 3 * i + j] = R[i, j]


@njit(cache=True)
def _texel_data(wi, wo, y, lo, hi):
    P, C = y.shape
    ci = np.empty(P)
    bb = 0.0
    by = np.zeros(C)
    yy = np.zeros(C)
    for p in range(P):
        c0 = max(float(wi[p, 2]), 0.0)  # guard: a pair below the horizon contributes 0
        if not float(wo[p, 2]) > 0.0:
            c0 = 0.0
        ci[p] = c0
        b = c0 * _INV_PI
        bb += b * b
        for c in range(C):
            yv = float(y[p, c])
            by[c] += b * yv
            yy[c] += yv * yv
    return (wi, wo, y, ci, bb, by, yy, lo, hi)


@njit(cache=True)
def _reduce(T, JtJ5, g5, JtJ, g):
    """``JtJ = T^T JtJ5 T``, ``g = T^T g5`` for a tied parameterisation ``theta5 = T theta``."""
    k = T.shape[1]
    for a in range(k):
        s = 0.0
        for i in range(5):
            s += T[i, a] * g5[i]
        g[a] = s
        for b in range(k):
            s = 0.0
            for i in range(5):
                if T[i, a] != 0.0:
                    for j in range(5):
                        s += T[i, a] * JtJ5[i, j] * T[j, b]
            JtJ[a, b] = s


@njit(cache=True)
def fit_texel(wi, wo, y, x0, T, max_iter, ftol, xtol, gtol, lo, hi, x_out, ks_out, kd_out):
    """Fit eq. 5 to one texel by LM with variable projection.

    ``wi, wo`` (P, 3), ``y`` (P, C), ``x0`` (11,) initial state; ``T`` (5, k) maps the k
    free parameters to ``(omega_t, omega_b, omega_n, u_x, u_y)`` (identity: anisotropic;
    ``ISOTROPIC``: ``u_x = u_y`` and no turn about n). Fills ``x_out`` (11,),
    ``ks_out, kd_out`` (C,). Returns ``(cost, iterations, status)``, cost = 0.5 RSS.
    """
    data = _texel_data(wi, wo, y, lo, hi)
    yy = 0.0
    for c in range(y.shape[1]):
        yy += data[6][c]
    fatol = 1e-14 * 0.5 * yy  # guard: cancellation floor of the cost from Gram sums
    k = T.shape[1]
    x = x0.copy()
    xt = np.empty(11)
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
    cost = _brdf_linearize(x, data, JtJ5, g5)
    _reduce(T, JtJ5, g5, JtJ, g)
    lm_start(fs, cost)
    while lm_propose(fs, x, JtJ, g, scale, xtol, gtol, fatol, max_iter, dx):
        for i in range(5):
            s = 0.0
            for a in range(k):
                s += T[i, a] * dx[a]
            dx5[i] = s
        _brdf_retract(x, dx5, data, xt)
        # the trial point is linearised at once: most steps are accepted, and one pass
        # with derivatives is cheaper than a value pass followed by a derivative pass
        ct = _brdf_linearize(xt, data, JtJ5t, g5t)
        if lm_judge(fs, ct):
            x[:] = xt
            JtJ5[:, :] = JtJ5t
            g5[:] = g5t
            _reduce(T, JtJ5, g5, JtJ, g)
            lm_accepted(fs, ct, ftol)
    x_out[:] = x
    aa, ab, ay = _linear_sums(x, wi, wo, y, data[3])
    cost = _cost_from_sums(aa, ab, data[4], ay, data[5], data[6], ks_out, kd_out)
    return cost, int(fs[_IT]), int(fs[_STATUS])


#: Tie matrices ``T`` of :func:`fit_texel`: all 5 parameters, or the isotropic model
#: (``omega_t, omega_b`` tilt the normal, one common ``u = log sigma``).
ANISOTROPIC = np.eye(5)
ISOTROPIC = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0], [0, 0, 1.0], [0, 0, 1.0]])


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
    max_iter, ftol, xtol, gtol : see :func:`lm_propose`
    lo, hi : bounds of ``log sigma``
    x_out (N, 11), ks_out, kd_out (N, C), cost_out, iter_out, status_out (N,) : outputs
    """
    N = wi.shape[0]
    C = y.shape[2]
    for n in prange(N):
        if not active[n]:
            continue
        xo = np.empty(11)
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

    The variable-projection step alone (:func:`nnls2` on the Gram sums), in parallel.
    """
    N = wi.shape[0]
    for n in prange(N):
        if not active[n]:
            continue
        data = _texel_data(wi[n], wo[n], y[n], 0.0, 0.0)
        aa, ab, ay = _linear_sums(x[n], wi[n], wo[n], y[n], data[3])
        _cost_from_sums(aa, ab, data[4], ay, data[5], data[6], ks_out[n], kd_out[n])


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
        data = _texel_data(wi[n], wo[n], y[n], 0.0, 0.0)
        aa, ab, ay, GG, Ga, Gb, Gy = _gram_sums(x[n], wi[n], wo[n], y[n], data[3])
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
            M[ik + 1, ik + 1] = data[4]
