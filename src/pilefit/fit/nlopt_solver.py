"""eq. 13-15 with nlopt (any algorithm, ``options['solver'] = 'nlopt:NAME'``), one texel at a time.

Parameterisation (5 numbers): a rotation vector ``v`` about the texel's initial basis,
``R = R0 expm([v]_x)`` (no gimbal lock within ``|v| < pi``, the bound given to nlopt), and
``u = log(sigma_x, sigma_y)`` bounded to ``log(sigma_bounds)``. ks, kd >= 0 are eliminated
by variable projection exactly as in the LM (:func:`pilefit.fit.eq5.albedo`), so the
objective is the reduced cost ``0.5 RSS(v, u)``. Gradient-based algorithms (``LD_*``) get
the analytic gradient: the reduced cost's gradient equals the partial gradient at the
optimal linear parameters, ``J^T r`` of :func:`pilefit.fit.eq5.linearize` in the local
rotation, mapped to ``v`` with the right Jacobian, ``d/dv = g_omega J_r(v)``.
Derivative-free algorithms (``LN_*``) ignore it.

Stopping: ``ftol_rel = ftol``, ``xtol_rel = xtol``, at most ``20 * max_iterations``
evaluations; ``iterations`` reports evaluations and ``converged`` is 1 for nlopt's success
codes other than MAXEVAL / MAXTIME.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..kernels import so3_exp_nb, so3_right_jacobian_nb
from . import eq5
from .options import nlopt_algorithms

__all__ = ["fit_nlopt"]


@njit(cache=True)
def _state(R0, p, x):
    """State ``[u_x, u_y, R row-major]`` of the nlopt parameters ``p = (v, u)``."""
    E = so3_exp_nb(p[0], p[1], p[2])
    R = R0 @ E
    x[0] = p[3]
    x[1] = p[4]
    for i in range(3):
        for j in range(3):
            x[2 + 3 * i + j] = R[i, j]


@njit(cache=True)
def _objective(R0, p, data, want_grad, grad):
    x = np.empty(11)
    _state(R0, p, x)
    if not want_grad:
        return eq5.cost(x, data)
    JtJ = np.empty((5, 5))
    g = np.empty(5)
    cost = eq5.linearize(x, data, JtJ, g)
    Jr = so3_right_jacobian_nb(p[0], p[1], p[2])
    for k in range(3):
        s = 0.0
        for i in range(3):
            s += g[i] * Jr[i, k]
        grad[k] = s
    grad[3] = g[3]
    grad[4] = g[4]
    return cost


def fit_nlopt(wi, wo, y, x0, valid, options, progress=None):
    """Fit every valid texel with nlopt; arrays as :func:`pilefit.fit.solve.fit_batch`.

    Returns ``(x (N, 11), ks (N, C), kd (N, C), cost (N,), evaluations (N,), converged (N,))``.
    """
    # deferred: nlopt only for the nlopt:* solvers
    import nlopt

    name = options["solver"].split(":", 1)[1]
    if name not in nlopt_algorithms():  # options not from resolve_options: not an attribute lookup of anything
        raise ValueError(f"option 'solver': {name!r} is not an nlopt algorithm this solver can run")
    algorithm = getattr(nlopt, name)
    N = wi.shape[0]
    C = y.shape[2]
    lo, hi = np.log(options["sigma_bounds"])
    x = x0.copy()
    ks = np.zeros((N, C))
    kd = np.zeros((N, C))
    cost = np.zeros(N)
    evals = np.zeros(N, dtype=np.int64)
    conv = np.zeros(N, dtype=bool)
    ok_codes = {nlopt.SUCCESS, nlopt.STOPVAL_REACHED, nlopt.FTOL_REACHED, nlopt.XTOL_REACHED}
    for n in range(N):
        if not valid[n]:
            continue
        data = eq5.texel_data(wi[n], wo[n], y[n], lo, hi)
        R0 = np.ascontiguousarray(x0[n, 2:].reshape(3, 3))
        gbuf = np.empty(5)
        best = [np.inf, None]  # the best point seen (kept when nlopt stops by an exception)

        def f(p, grad, R0=R0, data=data, gbuf=gbuf, best=best):
            want = grad.size > 0
            p = np.asarray(p, dtype=np.float64)
            c = _objective(R0, p, data, want, gbuf)
            if want:
                grad[:] = gbuf
            if c < best[0]:
                best[0], best[1] = c, p.copy()
            return float(c)

        opt = nlopt.opt(algorithm, 5)
        opt.set_min_objective(f)
        opt.set_lower_bounds([-np.pi] * 3 + [lo, lo])
        opt.set_upper_bounds([np.pi] * 3 + [hi, hi])
        opt.set_ftol_rel(options["ftol"])
        opt.set_xtol_rel(options["xtol"])
        opt.set_maxeval(20 * options["max_iterations"])
        opt.set_initial_step([0.1, 0.1, 0.1, 0.2, 0.2])
        p0 = np.concatenate([np.zeros(3), np.clip(x0[n, :2], lo, hi)])
        try:
            opt.optimize(p0)
            code = opt.last_optimize_result()
        except Exception:  # nlopt's failures (roundoff, generic runtime_error): keep the best point
            code = nlopt.FAILURE
        p = best[1] if best[1] is not None else p0
        _state(R0, p, x[n])
        cost[n] = eq5.albedo(x[n], data, ks[n], kd[n])
        evals[n] = opt.get_numevals()
        conv[n] = code in ok_codes
        if progress is not None and (n + 1) % 64 == 0:
            progress(n + 1, N)
    return x, ks, kd, cost, evals, conv
