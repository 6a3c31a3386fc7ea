"""Seeded draws of each texel's light-view pairs: the fit pairs and the held-out pairs.

A texel's draw depends only on the seed, the texel's position ``(x, y)`` and the draw's
parameters, never on the block, tile or thread it is computed in: every number comes from a
counter-based SplitMix64 stream keyed by ``(seed, x, y, stream)`` (stream 0: the fit pairs,
1: the held-out pairs) in unsigned 64-bit integer arithmetic, which gives the same draws on
every CPU. Distinct pairs are chosen by Floyd's algorithm (Bentley and Floyd 1987), one
uniform integer per chosen pair, and returned sorted.

Weighted draws (``view_weights``) are stratified: the views of equal weight form a stratum,
each stratum receives a share of the pairs proportional to its pairs times its weight
(:func:`strata`), and its pairs are chosen uniformly within it.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["strata", "draw_rows"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@njit(cache=True, inline="always")
def _mix(z):
    """The SplitMix64 finaliser (Steele et al. 2014): a bijection of uint64 with full avalanche."""
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def _key(seed, x, y, stream):
    """The stream's starting state, from the seed, the texel and the stream number (all >= 0)."""
    h = _mix(np.uint64(seed) + _GOLDEN)
    h = _mix(h ^ np.uint64(x))
    h = _mix(h ^ np.uint64(y))
    return _mix(h ^ np.uint64(stream))


@njit(cache=True, inline="always")
def _below(state, n):
    """Next state and a uniform integer in ``[0, n)`` (``n >= 1``; bias below ``n / 2**64``)."""
    state = state + _GOLDEN
    return state, np.int64(_mix(state) % np.uint64(n))


@njit(cache=True, parallel=True)
def _draw_kernel(xy, seed, views, starts, counts, L, total, n_holdout, hold_views):
    """Fit rows (N, P) and held-out rows (N, n_holdout), sorted, of the texels ``xy`` (N, 2)."""
    N = xy.shape[0]
    P = 0
    for s in range(counts.shape[0]):
        P += counts[s]
    fit = np.empty((N, P), np.int64)
    held = np.empty((N, n_holdout), np.int64)
    for i in prange(N):
        chosen = np.zeros(total, np.bool_)
        state = _key(seed, xy[i, 0], xy[i, 1], 0)
        for s in range(counts.shape[0]):  # Floyd's algorithm within each stratum
            m = (starts[s + 1] - starts[s]) * L
            for j in range(m - counts[s], m):
                state, t = _below(state, j + 1)
                row = views[starts[s] + t // L] * L + t % L
                if chosen[row]:
                    t = j
                    row = views[starts[s] + t // L] * L + t % L
                chosen[row] = True
        k = 0
        for row in range(total):
            if chosen[row]:
                fit[i, k] = row
                k += 1
        if n_holdout == 0:
            continue
        # held out: uniformly from the pairs not chosen, in the views ``hold_views`` when
        # enough of them remain (guard: else from every view)
        n_in = 0
        for row in range(total):
            if not chosen[row] and hold_views[row // L]:
                n_in += 1
        rest = np.empty(total - P if n_in < n_holdout else n_in, np.int64)
        k = 0
        for row in range(total):
            if not chosen[row] and (n_in < n_holdout or hold_views[row // L]):
                rest[k] = row
                k += 1
        picked = np.zeros(total, np.bool_)
        state = _key(seed, xy[i, 0], xy[i, 1], 1)
        m = rest.shape[0]
        for j in range(m - n_holdout, m):
            state, t = _below(state, j + 1)
            if picked[rest[t]]:
                t = j
            picked[rest[t]] = True
        k = 0
        for row in range(total):
            if picked[row]:
                held[i, k] = row
                k += 1
    return fit, held


def strata(view_weights, n_pairs, L, what):
    """Strata of views with equal weight and the pairs drawn from each: ``(views, counts)``.

    Each stratum gets a share of ``n_pairs`` proportional to its pairs (``L`` per view) times
    its weight, capped at its pairs (the excess goes to the others, in proportion again),
    rounded by largest remainder: pairs drawn with probability proportional to their view's
    weight, stratified.

    Parameters
    ----------
    view_weights : (V,) non-negative finite weights.
    n_pairs : int >= 1;  L : int, lights per view;  what : str, the file named in errors.

    Returns
    -------
    views : list of (V_s,) int64 arrays, ascending, one per stratum that receives pairs
    counts : (S,) int64, pairs of each stratum, summing to ``n_pairs``

    ValueError naming ``what`` for weights of the wrong shape, negative or non-finite, or
    leaving fewer than ``n_pairs`` pairs with a positive weight.
    """
    w = np.asarray(view_weights, dtype=np.float64)
    if w.ndim != 1 or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"{what}: view_weights must be finite numbers >= 0, got shape {w.shape}")
    levels, which = np.unique(w, return_inverse=True)
    size = np.bincount(which, minlength=len(levels)) * L
    if size[levels > 0].sum() < n_pairs:  # guard: not enough pairs to draw distinct ones
        raise ValueError(f"{what}: view_weights leave {size[levels > 0].sum()} pairs, fewer than "
                         f"n_pairs={n_pairs}")
    share = np.zeros(len(levels))
    full = np.zeros(len(levels), dtype=bool)
    for _ in range(len(levels)):  # water-filling: at most one stratum fills up per round
        rest = n_pairs - size[full].sum()
        mass = np.where(full | (levels <= 0), 0.0, size * levels)
        share = np.where(full, size, rest * mass / max(mass.sum(), 1e-300))
        over = ~full & (share > size)
        if not over.any():
            break
        full |= over
    counts = np.floor(share).astype(np.int64)
    left = n_pairs - counts.sum()
    if left > 0:  # largest remainders, among the strata with room
        frac = np.where(counts < size, share - counts, -1.0)
        counts[np.argsort(-frac, kind="stable")[:left]] += 1
    keep = np.flatnonzero(counts > 0)
    return [np.flatnonzero(which == k) for k in keep], counts[keep]


def draw_rows(xy, seed, n_pairs, L, V, view_weights=None, n_holdout=0, inside=None, what="BTF"):
    """The fit pairs and held-out pairs of texels ``xy``: rows ``v L + l``, sorted per texel.

    Parameters
    ----------
    xy : (N, 2) int, the texels' columns and rows (>= 0).
    seed : int in [0, 2**63).
    n_pairs : int in [1, L V);  n_holdout : int >= 0, at most ``L V - n_pairs``.
    L, V : int, lights and views.
    view_weights : (V,) weights of the fit pairs' views (None: uniform).
    inside : (N, V) bool, optional: the views each texel may draw from (a registered read near
        the border). A texel draws its fit pairs from its views inside when they hold at least
        ``n_pairs`` pairs of positive weight, and its held-out pairs from the pairs left in
        them when at least ``n_holdout`` remain; otherwise from every view.
    what : str, the file named in errors.

    Returns
    -------
    fit : (N, n_pairs) int64;  held : (N, n_holdout) int64, disjoint from ``fit`` per texel.
    """
    xy = np.ascontiguousarray(xy, dtype=np.int64).reshape(-1, 2)
    N = len(xy)
    base = np.ones(V) if view_weights is None else np.asarray(view_weights, dtype=np.float64)
    if base.shape != (V,):
        raise ValueError(f"{what}: view_weights must be {V} finite numbers >= 0, got shape {base.shape}")
    if inside is None:
        groups = [(np.arange(N), np.ones(V, dtype=bool))]
    else:  # texels of one inside-pattern draw alike (a texel's draw does not depend on its group)
        inside = np.asarray(inside, dtype=bool).reshape(N, V)
        patterns, which = np.unique(inside, axis=0, return_inverse=True)
        groups = [(np.flatnonzero(which.ravel() == g), patterns[g]) for g in range(len(patterns))]
    fit = np.empty((N, n_pairs), np.int64)
    held = np.empty((N, n_holdout), np.int64)
    for members, views_in in groups:
        w = np.where(views_in, base, 0.0)
        if np.count_nonzero(w) * L < n_pairs:  # guard: too few views inside: draw from all of them
            w = base
        views, counts = strata(w, n_pairs, L, what)
        starts = np.zeros(len(views) + 1, np.int64)
        starts[1:] = np.cumsum([len(v) for v in views])
        flat = np.concatenate(views).astype(np.int64)
        f, h = _draw_kernel(xy[members], int(seed), flat, starts, counts.astype(np.int64), int(L), int(L * V),
                            int(n_holdout), np.ascontiguousarray(views_in))
        fit[members] = f
        held[members] = h
    return fit, held
