"""The measured Pareto front of (time, error) and the rule that picks the presets from it."""

from __future__ import annotations

import numpy as np

__all__ = ["pareto_front", "choose_presets"]


def pareto_front(cost, error):
    """Mask of the points no other point dominates (both objectives minimised).

    Parameters
    ----------
    cost, error : arrays (n,)  e.g. time per texel and an error. NaN points are never on the
        front. Point i is dominated when some j has ``cost_j <= cost_i`` and
        ``error_j <= error_i`` with at least one strict inequality. Exact duplicates are both kept.

    Returns
    -------
    bool array (n,).
    """
    c = np.asarray(cost, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    if c.shape != e.shape or c.ndim != 1:
        raise ValueError(f"pareto_front: cost and error must be 1-D of equal length, got {c.shape}, {e.shape}")
    ok = np.isfinite(c) & np.isfinite(e)
    front = ok.copy()
    for i in np.flatnonzero(ok):
        dom = ok & (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        front[i] = not dom.any()
    return front


def choose_presets(cost, error, fast_factor=2.0, balanced_factor=1.1, accurate_factor=1.0):
    """Pick ``fast``, ``balanced`` and ``accurate`` among the Pareto-optimal points.

    Rule (stated in ``docs/speed-accuracy.md``): with ``e*`` the smallest error measured,
    ``accurate`` is the cheapest front point with error ``<= accurate_factor e*`` (1: the point
    of error ``e*``; slightly above 1 tolerates measurement noise), ``balanced`` the cheapest
    front point with error ``<= balanced_factor e*``, ``fast`` the cheapest front point with
    error ``<= fast_factor e*``. So ``cost(fast) <= cost(balanced) <= cost(accurate)``.

    Parameters
    ----------
    cost, error : arrays (n,)   NaN points are ignored.
    fast_factor >= balanced_factor >= accurate_factor >= 1.

    Returns
    -------
    dict ``{"fast": i, "balanced": j, "accurate": k}`` of indices into the arrays.
    """
    if not (fast_factor >= balanced_factor >= accurate_factor >= 1.0):
        raise ValueError(f"choose_presets: need fast_factor >= balanced_factor >= accurate_factor >= 1, got "
                         f"{fast_factor}, {balanced_factor}, {accurate_factor}")
    c = np.asarray(cost, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    front = pareto_front(c, e)
    if not front.any():
        raise ValueError("choose_presets: no point with a finite cost and error")
    idx = np.flatnonzero(front)
    best = e[idx].min()

    def cheapest(limit):
        cand = idx[e[idx] <= limit]
        return int(cand[np.argmin(c[cand])])

    return {"fast": cheapest(fast_factor * best), "balanced": cheapest(balanced_factor * best),
            "accurate": cheapest(accurate_factor * best)}
