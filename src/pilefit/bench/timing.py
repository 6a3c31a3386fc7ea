"""Timing helper of the benchmark drivers (``benchmarks/``)."""

from __future__ import annotations

import math
import time

__all__ = ["best_time"]


def best_time(fn, repeat=3):
    """Shortest wall time of ``repeat`` calls of ``fn()``, seconds (the least disturbed run)."""
    best = math.inf
    for _ in range(max(1, int(repeat))):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best
