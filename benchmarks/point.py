"""One measured point of the benchmarks: fit a block with given options and measure it.

Used by ``sweep.py`` (every sweep point and the preset check), ``stability.py`` (every extreme)
and ``tests/test_bench.py`` (the preset claims on an unseen seed).

* :class:`NDFCache` -- NDF maps (eq. 7-8) per dataset and setting, with their time per texel;
* :func:`run_point` -- initial guess + solver on a block, CPU time, traced peak memory, and the
  metrics of :func:`pilefit.bench.point_metrics` (with the held-out PSNR, predicted after timing).
"""

from __future__ import annotations

import contextlib
import io
import time
import tracemalloc

from benchmarks import common  # noqa: F401, I001  (before numpy: pins numba / BLAS to one core)
import numpy as np
from pilefit import bench
from pilefit.fit import estimate_ndf, fit_pairs, initial_guess, read_pairs
from pilefit.fit.core import fit_peak, holdout_psnr
from pilefit.fit.pairs import read_holdout

__all__ = ["NDFCache", "run_point"]


class NDFCache:
    """NDF maps per (dataset, ndf_resolution, ndf_samples, seed) and their seconds per texel.

    ``trace_memory=False``: no second, traced run for the peak memory (reported as NaN); for
    callers that check accuracy only (``tests/test_bench.py``): the maps are the same.
    """

    def __init__(self, trace_memory=True):
        self.maps = {}
        self.trace_memory = trace_memory

    def get(self, key, btf, w, h, opts):
        k = (key, opts["ndf_resolution"], opts["ndf_samples"], opts["seed"], w, h)
        if k not in self.maps:
            t0, c0 = time.perf_counter(), time.process_time()
            nd = estimate_ndf(btf, 0, 0, w, h, opts)
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            peak = float("nan")
            if self.trace_memory:
                tracemalloc.start()
                estimate_ndf(btf, 0, 0, w, h, opts)
                peak = tracemalloc.get_traced_memory()[1]
                tracemalloc.stop()
            self.maps[k] = (nd, dc / (w * h), peak, dt / (w * h))
        return self.maps[k]


def _fit_block(btf, nd, opts, solver, w, rows):
    """Initial guess + solver on the block ``(0, 0, w, rows)``; params of (rows, w, ...) arrays."""
    n = w * rows
    init = initial_guess(nd[:rows], btf, 0, 0, w, rows, opts)
    wi, wo, vals = read_pairs(btf, 0, 0, w, rows, opts)
    sub = {k: np.asarray(init[k]).reshape(n, -1) for k in ("basis", "sigma")}
    with contextlib.redirect_stdout(io.StringIO()):  # a solver's debugging prints stay out of the report
        if solver == "scipy":
            p = bench.fit_pairs_scipy(wi, wo, vals, sub, opts)
        else:
            p = fit_pairs(wi, wo, vals, sub, opts)
    return {k: v.reshape((rows, w) + v.shape[1:]) for k, v in p.items()}


def _holdout_map(btf, opts, p, w, rows):
    """``psnr_holdout`` (rows, w) of the fit ``p`` on the block's held-out pairs (NaN when none are)."""
    held = read_holdout(btf, 0, 0, w, rows, opts)
    if held is None:
        return np.full((rows, w), np.nan)
    n = w * rows
    vals = read_pairs(btf, 0, 0, w, rows, opts)[2]
    flat = {k: np.asarray(v).reshape((n,) + np.shape(v)[2:]) for k, v in p.items()}
    return holdout_psnr(*held, flat, fit_peak(vals)).reshape(rows, w)


def _memory_key(key, opts, solver, w, rows):
    return (key, solver.split(":")[0], opts["n_pairs"], opts["dtype"], opts["mode"], w, rows)


def run_point(btf, truth, opts, solver, ndf_cache, key, w, h, rows=None, memory=None, repeat=1):
    """Fit the block ``(0, 0, w, rows)`` with ``opts`` and measure it.

    ``solver``: ``'lm'``, ``'nlopt:NAME'`` (both through :func:`pilefit.fit.fit_pairs`) or
    ``'scipy'`` (:func:`pilefit.bench.fit_pairs_scipy`). Time is the process's CPU time
    (one thread: the wall time the point takes on an idle core, insensitive to other jobs on
    the machine; the wall time is kept as ``wall_ms_per_texel``). The timed run is not traced (tracemalloc
    slows Python code); the peak memory comes from a second, traced run, done once per
    memory-relevant setting (solver kind, n_pairs, dtype, mode; the NDF stage's traced peak is
    kept by the cache) and remembered in the dict ``memory``; with ``ndf_cache.trace_memory``
    off there is no traced run and ``peak_mib`` is NaN (the metrics of accuracy are the same).
    Returns ``(metrics row, params)``.
    """
    rows = h if rows is None else min(rows, h)
    nd, ndf_per_texel, ndf_peak, ndf_wall = ndf_cache.get(key, btf, w, h, opts)
    n = w * rows
    fit_wall = fit_s = float("inf")
    for _ in range(max(1, repeat)):  # the fastest of `repeat` runs: the least disturbed by other jobs
        t0, c0 = time.perf_counter(), time.process_time()
        p = _fit_block(btf, nd, opts, solver, w, rows)
        fit_wall = min(fit_wall, time.perf_counter() - t0)
        fit_s = min(fit_s, time.process_time() - c0)
    mk = _memory_key(key, opts, solver, w, rows)
    if not ndf_cache.trace_memory:
        peak = None  # point_metrics: peak_mib NaN
    elif memory is None or mk not in memory:
        tracemalloc.start()
        _fit_block(btf, nd, opts, solver, w, rows)
        peak = max(tracemalloc.get_traced_memory()[1], ndf_peak)
        tracemalloc.stop()
        if memory is not None:
            memory[mk] = peak
    else:
        peak = memory[mk]
    p["psnr_holdout"] = _holdout_map(btf, opts, p, w, rows)  # not timed: not part of the fit
    tr = None if truth is None else {k: np.asarray(v)[:rows, :w] for k, v in truth.items()}
    row = bench.point_metrics(p, tr, ndf_per_texel * n + fit_s, n, peak, threads=1)
    row["texels"] = n
    row["ndf_ms_per_texel"] = 1e3 * ndf_per_texel
    row["wall_ms_per_texel"] = 1e3 * (ndf_wall * n + fit_wall) / n
    return row, p
