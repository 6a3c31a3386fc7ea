"""A generic, problem-agnostic Levenberg-Marquardt in reverse-communication form, compiled with numba.

Marquardt scaling, Nielsen's damping update, MINPACK-style ``ftol / xtol / gtol`` tests:
:func:`lm_start`, :func:`lm_propose`, :func:`lm_judge`, :func:`lm_accepted`. A problem
drives them with its own ``linearize`` (J^T J, J^T r, cost = 0.5 ||r||^2), ``cost_at`` and
``retract`` (the manifold update); the loop is::

    cost = linearize(x, JtJ, g); lm_start(fs, cost)
    while lm_propose(fs, x, JtJ, g, scale, xtol, gtol, fatol, max_iter, dx):
        retract(x, dx, xt)
        if lm_judge(fs, cost_at(xt)):
            x[:] = xt; lm_accepted(fs, linearize(x, JtJ, g), ftol)

:func:`lm_solve` is that loop, once, for every problem of the fit: it takes the problem's
compiled ``linearize``, ``retract`` and ``freeze`` as arguments and is called from the
problem's own compiled (and cached) texel function, which numba specialises per problem
(:mod:`.solve`: eq. 5 of :mod:`.eq5`, and eq. 5 with the light-transport terms of
:mod:`.eq5_terms`). The More-Garbow-Hillstrom tests (``tests/test_lm_mgh.py``) drive the
four functions directly. :func:`reduce_tied` maps normal equations to a tied parameterisation.

Status codes: 1 ftol, 2 xtol, 3 gtol, 4 fatol (converged), 0 max iterations, -1 failed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["lm_start", "lm_propose", "lm_judge", "lm_accepted", "lm_running", "lm_iterations", "lm_status",
           "reduce_tied", "lm_solve", "LM_STATE", "STATUS_NAMES"]

STATUS_NAMES = {1: "ftol", 2: "xtol", 3: "gtol", 4: "fatol", 0: "max_iterations", -1: "failed"}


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


@njit(cache=True)
def lm_iterations(fs):
    """Iterations (linearisations after the first) of the run."""
    return int(fs[_IT])


@njit(cache=True)
def lm_status(fs):
    """Status code of the run (:data:`STATUS_NAMES`; -2 while running)."""
    return int(fs[_STATUS])


@njit(cache=True)
def reduce_tied(T, JtJ5, g5, JtJ, g):
    """``JtJ = T^T JtJ5 T``, ``g = T^T g5`` for a tied parameterisation ``theta5 = T theta``."""
    m, k = T.shape
    for a in range(k):
        s = 0.0
        for i in range(m):
            s += T[i, a] * g5[i]
        g[a] = s
        for b in range(k):
            s = 0.0
            for i in range(m):
                if T[i, a] != 0.0:
                    for j in range(m):
                        s += T[i, a] * JtJ5[i, j] * T[j, b]
            JtJ[a, b] = s


@njit(cache=True)
def lm_solve(linearize, retract, freeze, d, x, T, max_iter, ftol, xtol, gtol, J):
    """The LM loop of a problem with ``n`` non-linear parameters tied to ``k`` free ones.

    ``linearize(x, d, J, g) -> cost`` fills the ``n x n`` Gauss-Newton matrix and gradient
    at ``x``; ``retract(x, dx, d, x_new)`` moves along ``dx`` (n,) on the problem's manifold;
    ``freeze(x, J, g)`` zeroes the rows of parameters held at a bound (a no-op where there are
    none). ``d`` is the texel's data (its ``yy`` the squared values), ``x`` the state, updated
    in place, ``T`` (n, k) the tie matrix (:func:`reduce_tied`), ``J`` (n, n) receives the
    normal matrix at the solution. Returns ``(iterations, status)``.
    """
    n, k = T.shape
    fatol = 1e-14 * 0.5 * d.yy.sum()  # guard: cancellation floor of the cost from Gram sums
    xt = np.empty(x.shape[0])
    g = np.zeros(n)
    Jt = np.zeros((n, n))
    gt = np.zeros(n)
    JtJ = np.zeros((k, k))
    gk = np.zeros(k)
    scale = np.zeros(k)
    dx = np.empty(k)
    dxn = np.empty(n)
    fs = np.empty(LM_STATE)
    J[:, :] = 0.0
    cost = linearize(x, d, J, g)
    freeze(x, J, g)
    reduce_tied(T, J, g, JtJ, gk)
    lm_start(fs, cost)
    while lm_propose(fs, x, JtJ, gk, scale, xtol, gtol, fatol, max_iter, dx):
        for i in range(n):
            s = 0.0
            for a in range(k):
                s += T[i, a] * dx[a]
            dxn[i] = s
        retract(x, dxn, d, xt)
        # the trial point is linearised at once: most steps are accepted, and one pass
        # with derivatives is cheaper than a value pass followed by a derivative pass
        ct = linearize(xt, d, Jt, gt)
        if lm_judge(fs, ct):
            x[:] = xt
            J[:, :] = Jt
            g[:] = gt
            freeze(x, J, g)
            reduce_tied(T, J, g, JtJ, gk)
            lm_accepted(fs, ct, ftol)
    return lm_iterations(fs), lm_status(fs)
