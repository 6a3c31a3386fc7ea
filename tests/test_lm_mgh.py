"""The generic LM of :mod:`pilefit.fit.lm` on More-Garbow-Hillstrom least-squares problems.

More, Garbow & Hillstrom, "Testing unconstrained optimization software", ACM TOMS 7 (1981):
problems 1-17, 19, 20 from their standard starting points, with the published minima of
``F = sum r_i^2``. The same problems run through scipy's MINPACK ``least_squares(method='lm')``
side by side; ``python tests/test_lm_mgh.py`` prints the table.

The Jacobians are central differences (``h = 1e-7 (1 + |x_j|)``), evaluated in numba, the
same for both solvers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from pilefit.fit.lm import LM_STATE, lm_accepted, lm_judge, lm_propose, lm_start

BARD_Y = [0.14, 0.18, 0.22, 0.25, 0.29, 0.32, 0.35, 0.39, 0.37, 0.58, 0.73, 0.96, 1.34, 2.10, 4.39]
GAUSS_Y = [0.0009, 0.0044, 0.0175, 0.0540, 0.1295, 0.2420, 0.3521, 0.3989, 0.3521, 0.2420, 0.1295,
           0.0540, 0.0175, 0.0044, 0.0009]
MEYER_Y = [34780, 28610, 23650, 19630, 16370, 13720, 11540, 9744, 8261, 7030, 6005, 5147, 4427, 3820,
           3307, 2872]
KOW_Y = [0.1957, 0.1947, 0.1735, 0.1600, 0.0844, 0.0627, 0.0456, 0.0342, 0.0323, 0.0235, 0.0246]
KOW_U = [4, 2, 1, 0.5, 0.25, 0.167, 0.125, 0.1, 0.0833, 0.0714, 0.0625]
OSB1_Y = [0.844, 0.908, 0.932, 0.936, 0.925, 0.908, 0.881, 0.850, 0.818, 0.784, 0.751, 0.718, 0.685,
          0.658, 0.628, 0.603, 0.580, 0.558, 0.538, 0.522, 0.506, 0.490, 0.478, 0.467, 0.457, 0.448,
          0.438, 0.431, 0.424, 0.420, 0.414, 0.411, 0.406]
OSB2_Y = [1.366, 1.191, 1.112, 1.013, 0.991, 0.885, 0.831, 0.847, 0.786, 0.725, 0.746, 0.679, 0.608,
          0.655, 0.616, 0.606, 0.602, 0.626, 0.651, 0.724, 0.649, 0.649, 0.694, 0.644, 0.624, 0.661,
          0.612, 0.558, 0.533, 0.495, 0.500, 0.423, 0.395, 0.375, 0.372, 0.391, 0.396, 0.405, 0.428,
          0.429, 0.523, 0.562, 0.607, 0.653, 0.672, 0.708, 0.633, 0.668, 0.645, 0.632, 0.591, 0.559,
          0.597, 0.625, 0.739, 0.710, 0.729, 0.720, 0.636, 0.581, 0.428, 0.292, 0.162, 0.098, 0.054]

# (id, name, m, x0, published minimum of F = sum r^2; alternatives accepted (local minima))
PROBLEMS = [
    (1, "Rosenbrock", 2, [-1.2, 1.0], [0.0]),
    (2, "Freudenstein-Roth", 2, [0.5, -2.0], [0.0, 48.9842]),
    (3, "Powell badly scaled", 2, [0.0, 1.0], [0.0]),
    (4, "Brown badly scaled", 3, [1.0, 1.0], [0.0]),
    (5, "Beale", 3, [1.0, 1.0], [0.0]),
    (6, "Jennrich-Sampson", 10, [0.3, 0.4], [124.362]),
    (7, "Helical valley", 3, [-1.0, 0.0, 0.0], [0.0]),
    (8, "Bard", 15, [1.0, 1.0, 1.0], [8.21487e-3, 17.4286]),
    (9, "Gaussian", 15, [0.4, 1.0, 0.0], [1.12793e-8]),
    (10, "Meyer", 16, [0.02, 4000.0, 250.0], [87.9458]),
    (12, "Box 3-D", 10, [0.0, 10.0, 20.0], [0.0]),
    (13, "Powell singular", 4, [3.0, -1.0, 0.0, 1.0], [0.0]),
    (14, "Wood", 6, [-3.0, -1.0, -3.0, -1.0], [0.0]),
    (15, "Kowalik-Osborne", 11, [0.25, 0.39, 0.415, 0.39], [3.07505e-4, 1.02734e-3]),
    (16, "Brown-Dennis", 20, [25.0, 5.0, -5.0, -1.0], [85822.2]),
    (17, "Osborne 1", 33, [0.5, 1.5, -1.0, 0.01, 0.02], [5.46489e-5]),
    (19, "Osborne 2", 65, [1.3, 0.65, 0.65, 0.7, 0.6, 3.0, 5.0, 7.0, 2.0, 4.5, 5.5], [4.01377e-2]),
    (20, "Watson", 31, [0.0] * 6, [2.28767e-3]),
]


def _table():
    """All data tables packed in one array (numba takes one argument for all problems)."""
    parts = [BARD_Y, GAUSS_Y, MEYER_Y, KOW_Y, KOW_U, OSB1_Y, OSB2_Y]
    return np.concatenate([np.asarray(p, dtype=np.float64) for p in parts])


_OFF = np.cumsum([0, 15, 15, 16, 11, 11, 33, 65])  # offsets of the tables in _table()


@njit(cache=True)
def residual(pid, x, tab, off, r):
    """r(x) of MGH problem ``pid`` into ``r`` (length m)."""
    m = r.shape[0]
    n = x.shape[0]
    if pid == 1:
        r[0] = 10.0 * (x[1] - x[0] * x[0])
        r[1] = 1.0 - x[0]
    elif pid == 2:
        r[0] = -13.0 + x[0] + ((5.0 - x[1]) * x[1] - 2.0) * x[1]
        r[1] = -29.0 + x[0] + ((x[1] + 1.0) * x[1] - 14.0) * x[1]
    elif pid == 3:
        r[0] = 1e4 * x[0] * x[1] - 1.0
        r[1] = math.exp(-x[0]) + math.exp(-x[1]) - 1.0001
    elif pid == 4:
        r[0] = x[0] - 1e6
        r[1] = x[1] - 2e-6
        r[2] = x[0] * x[1] - 2.0
    elif pid == 5:
        ys = (1.5, 2.25, 2.625)
        for i in range(3):
            r[i] = ys[i] - x[0] * (1.0 - x[1] ** (i + 1))
    elif pid == 6:
        for i in range(m):
            k = i + 1.0
            r[i] = 2.0 + 2.0 * k - (math.exp(k * x[0]) + math.exp(k * x[1]))
    elif pid == 7:
        th = math.atan(x[1] / x[0]) / (2 * math.pi) if x[0] != 0.0 else 0.25 * math.copysign(1.0, x[1])
        if x[0] < 0.0:
            th += 0.5
        r[0] = 10.0 * (x[2] - 10.0 * th)
        r[1] = 10.0 * (math.sqrt(x[0] * x[0] + x[1] * x[1]) - 1.0)
        r[2] = x[2]
    elif pid == 8:
        for i in range(m):
            u = i + 1.0
            v = 16.0 - u
            w = min(u, v)
            r[i] = tab[off[0] + i] - (x[0] + u / (x[1] * v + x[2] * w))
    elif pid == 9:
        for i in range(m):
            t = (8.0 - (i + 1.0)) / 2.0
            r[i] = x[0] * math.exp(-x[1] * (t - x[2]) ** 2 / 2.0) - tab[off[1] + i]
    elif pid == 10:
        for i in range(m):
            t = 45.0 + 5.0 * (i + 1.0)
            r[i] = x[0] * math.exp(x[1] / (t + x[2])) - tab[off[2] + i]
    elif pid == 12:
        for i in range(m):
            t = 0.1 * (i + 1.0)
            r[i] = math.exp(-t * x[0]) - math.exp(-t * x[1]) - x[2] * (math.exp(-t) - math.exp(-10 * t))
    elif pid == 13:
        r[0] = x[0] + 10.0 * x[1]
        r[1] = math.sqrt(5.0) * (x[2] - x[3])
        r[2] = (x[1] - 2.0 * x[2]) ** 2
        r[3] = math.sqrt(10.0) * (x[0] - x[3]) ** 2
    elif pid == 14:
        r[0] = 10.0 * (x[1] - x[0] * x[0])
        r[1] = 1.0 - x[0]
        r[2] = math.sqrt(90.0) * (x[3] - x[2] * x[2])
        r[3] = 1.0 - x[2]
        r[4] = math.sqrt(10.0) * (x[1] + x[3] - 2.0)
        r[5] = (x[1] - x[3]) / math.sqrt(10.0)
    elif pid == 15:
        for i in range(m):
            u = tab[off[4] + i]
            r[i] = tab[off[3] + i] - x[0] * (u * u + u * x[1]) / (u * u + u * x[2] + x[3])
    elif pid == 16:
        for i in range(m):
            t = (i + 1.0) / 5.0
            r[i] = (x[0] + t * x[1] - math.exp(t)) ** 2 + (x[2] + x[3] * math.sin(t) - math.cos(t)) ** 2
    elif pid == 17:
        for i in range(m):
            t = 10.0 * i
            r[i] = tab[off[5] + i] - (x[0] + x[1] * math.exp(-t * x[3]) + x[2] * math.exp(-t * x[4]))
    elif pid == 19:
        for i in range(m):
            t = i / 10.0
            r[i] = tab[off[6] + i] - (x[0] * math.exp(-t * x[4]) + x[1] * math.exp(-(t - x[8]) ** 2 * x[5])
                                      + x[2] * math.exp(-(t - x[9]) ** 2 * x[6])
                                      + x[3] * math.exp(-(t - x[10]) ** 2 * x[7]))
    elif pid == 20:
        for i in range(29):
            t = (i + 1.0) / 29.0
            s1 = 0.0
            for j in range(1, n):
                s1 += j * x[j] * t ** (j - 1)
            s2 = 0.0
            for j in range(n):
                s2 += x[j] * t ** j
            r[i] = s1 - s2 * s2 - 1.0
        r[29] = x[0]
        r[30] = x[1] - x[0] * x[0] - 1.0


@njit(cache=True)
def jacobian(pid, x, tab, off, J):
    """Central-difference Jacobian (m, n)."""
    m, n = J.shape
    rp = np.empty(m)
    rm = np.empty(m)
    xp = x.copy()
    for j in range(n):
        h = 1e-7 * (1.0 + abs(x[j]))
        xp[j] = x[j] + h
        residual(pid, xp, tab, off, rp)
        xp[j] = x[j] - h
        residual(pid, xp, tab, off, rm)
        xp[j] = x[j]
        for i in range(m):
            J[i, j] = (rp[i] - rm[i]) / (2 * h)


@njit(cache=True)
def _linearize(pid, x, tab, off, m, JtJ, g):
    n = x.shape[0]
    r = np.empty(m)
    J = np.empty((m, n))
    residual(pid, x, tab, off, r)
    jacobian(pid, x, tab, off, J)
    for a in range(n):
        g[a] = 0.0
        for i in range(m):
            g[a] += J[i, a] * r[i]
        for b in range(n):
            s = 0.0
            for i in range(m):
                s += J[i, a] * J[i, b]
            JtJ[a, b] = s
    c = 0.0
    for i in range(m):
        c += r[i] * r[i]
    return 0.5 * c


@njit(cache=True)
def _cost(pid, x, tab, off, m):
    r = np.empty(m)
    residual(pid, x, tab, off, r)
    c = 0.0
    for i in range(m):
        c += r[i] * r[i]
    return 0.5 * c


@njit(cache=True)
def solve_mgh(pid, x0, tab, off, m, max_iter, ftol, xtol, gtol):
    """Drive the pilefit LM on problem ``pid``: returns (x, F = sum r^2, iterations, status)."""
    n = x0.shape[0]
    x = x0.copy()
    xt = np.empty(n)
    JtJ = np.zeros((n, n))
    g = np.zeros(n)
    scale = np.zeros(n)
    dx = np.empty(n)
    fs = np.empty(LM_STATE)
    lm_start(fs, _linearize(pid, x, tab, off, m, JtJ, g))
    while lm_propose(fs, x, JtJ, g, scale, xtol, gtol, 0.0, max_iter, dx):
        for i in range(n):
            xt[i] = x[i] + dx[i]
        if lm_judge(fs, _cost(pid, xt, tab, off, m)):
            x[:] = xt
            lm_accepted(fs, _linearize(pid, x, tab, off, m, JtJ, g), ftol)
    return x, 2.0 * fs[0], int(fs[3]), int(fs[4])


def run_pilefit(prob):
    pid, _, m, x0, _ = prob
    return solve_mgh(pid, np.asarray(x0, dtype=np.float64), _table(), _OFF, m, 1000, 1e-15, 1e-15, 0.0)


def run_scipy(prob):
    from scipy.optimize import least_squares

    pid, _, m, x0, _ = prob
    tab = _table()

    def fun(x):
        r = np.empty(m)
        residual(pid, np.asarray(x, dtype=np.float64), tab, _OFF, r)
        return r

    def jac(x):
        J = np.empty((m, len(x0)))
        jacobian(pid, np.asarray(x, dtype=np.float64), tab, _OFF, J)
        return J

    res = least_squares(fun, np.asarray(x0, dtype=np.float64), jac=jac, method="lm",
                        ftol=1e-15, xtol=1e-15, gtol=1e-15, max_nfev=100000)
    return res.x, float(2 * res.cost), res.nfev


def _reached(F, targets):
    return any(F <= t * (1 + 1e-4) + 1e-10 for t in targets)


@pytest.mark.parametrize("prob", PROBLEMS, ids=[p[1] for p in PROBLEMS])
def test_mgh_reaches_published_minimum(prob):
    x, F, it, status = run_pilefit(prob)
    assert np.all(np.isfinite(x))
    _, Fs, _ = run_scipy(prob)
    # a published minimum (the global one or the local minimum MINPACK also reports), and
    # no worse than scipy's MINPACK from the same start
    assert _reached(F, prob[4]), (prob[1], F, prob[4], status)
    assert F <= Fs * (1 + 1e-4) + 1e-10 or _reached(F, prob[4][:1]), (prob[1], F, Fs)


def main():
    print(f"{'problem':22s} {'published':>12s} {'pilefit F':>12s} {'iters':>6s} {'scipy lm F':>12s} {'nfev':>6s}")
    for prob in PROBLEMS:
        _, F, it, st = run_pilefit(prob)
        _, Fs, nfev = run_scipy(prob)
        print(f"{prob[1]:22s} {prob[4][0]:12.6g} {F:12.6g} {it:6d} {Fs:12.6g} {nfev:6d}")


if __name__ == "__main__":
    main()
