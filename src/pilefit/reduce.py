"""Per-texel sums in a fixed order.

A texel's result must depend only on that texel's data, not on the other texels computed with it
(the tile, the chunk, the batch). NumPy's reductions do not promise that: a contiguous ``sum``
is pairwise and vectorised, and where a row starts relative to the vector alignment can change
how its first elements are grouped, so the same row can sum differently at another position in
the batch. These kernels add each texel's elements one after the other, in memory order, in
float64 (no fastmath: nothing is reassociated), so the sum is a function of the row alone, on any
CPU (docs/developing.md, "Reproducible results").
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["pair_sums", "texel_sums"]


@njit(cache=True, fastmath=False)
def _pair_sums(x):
    N, P, C = x.shape
    out = np.zeros((N, C))
    for n in range(N):
        for p in range(P):
            for c in range(C):
                out[n, c] += x[n, p, c]
    return out


def pair_sums(x):
    """Sums over the pairs, ``(N, P, C) -> (N, C)`` float64, each in the order p = 0..P-1."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 3:
        raise ValueError(f"pair_sums expects an (N, P, C) array, got shape {x.shape}")
    return _pair_sums(x)


def texel_sums(x):
    """Sums over everything but the first axis, ``(N, ...) -> (N,)`` float64, in memory order
    (row-major: for ``(N, P, C)`` pairs outer, channels inner)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim < 1:
        raise ValueError("texel_sums expects an array with a texel axis")
    flat = x.reshape(x.shape[0], -1, 1) if x.size else np.zeros((x.shape[0], 0, 1))
    return _pair_sums(flat)[:, 0]
