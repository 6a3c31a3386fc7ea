"""Seeded, stateless noise for the synthetic renderers: a 64-bit hash (SplitMix64's finaliser)
and two standard normal numbers from a key, callable from numba kernels (inline). Shared by
:mod:`.synth_render` and :mod:`.synth_height`, so that neither imports the other.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["_splitmix", "_gauss2"]


@njit(cache=True, inline="always")
def _splitmix(x):
    x = (x + np.uint64(0x9E3779B97F4A7C15))
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


@njit(cache=True, inline="always")
def _gauss2(key):
    """Two independent standard normal numbers from a 64-bit key.

    Marsaglia's polar method on hashed uniforms (no sin / cos): ``(u, v)`` uniform in the
    square, rejected outside the unit disk (21 %), rehashing the key for each try.
    """
    h = key
    while True:
        h = _splitmix(h)
        u = ((h >> np.uint64(32)) + np.uint64(1)) * (2.0 / 4294967297.0) - 1.0  # (-1, 1)
        v = ((h & np.uint64(0xFFFFFFFF)) + np.uint64(1)) * (2.0 / 4294967297.0) - 1.0
        q = u * u + v * v
        if 0.0 < q < 1.0:
            f = math.sqrt(-2.0 * math.log(q) / q)
            return u * f, v * f
