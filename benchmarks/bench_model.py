"""Benchmark: eq. 5 BRDF evaluations per second per core, compiled vs NumPy vs plain Python.

Run: ``.venv/bin/python benchmarks/bench_model.py [--texels N] [--pairs P]``

All paths evaluate the same per-texel pairs (luminance, C = 1) in one process, side by side:

* compiled: :func:`pilefit.kernels.eval_brdf_batch` / ``eval_brdf_batch_grad`` with ONE numba
  thread (``numba.set_num_threads(1)``), so the figure is per core;
* NumPy: :func:`pilefit.model.eval_brdf` / ``eval_brdf_gradient`` (single-threaded NumPy);
* plain Python: a loop over the scalar kernels ``specular_value`` / ``specular_grad`` of a second
  copy of :mod:`pilefit.kernels` imported with ``NUMBA_DISABLE_JIT`` (the same source, run by the
  interpreter, helpers included).

Targets (issue 2): compiled >= 50 M evaluations/s/core value only, >= 10 M with all derivatives.
The machine may be shared: the load average is printed with the results, and every rate is
given both per wall-clock second and per CPU second of this (single-threaded) process.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import time

import numba
import numpy as np

from pilefit import kernels as K
from pilefit import model as M


def best_rate(fn, n_evals, repeat):
    """Evaluations per second of the fastest of ``repeat`` runs of ``fn()``: (wall clock, CPU time).

    The CPU-time rate (``time.process_time``, this process only; every path runs on one
    thread) is what one core delivers while it runs, even when the shared machine is loaded."""
    best_w = best_c = np.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        best_w = min(best_w, time.perf_counter() - t0)
        best_c = min(best_c, time.process_time() - c0)
    return np.array([n_evals / best_w, n_evals / max(best_c, 1e-9)])


def make_inputs(n_texels, n_pairs, seed=0):
    rng = np.random.default_rng(seed)
    def dirs():
        v = rng.normal(size=(n_texels, n_pairs, 3))
        v /= np.linalg.norm(v, axis=-1, keepdims=True)
        v[..., 2] = np.abs(v[..., 2])
        return v
    q = rng.normal(size=(n_texels, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return dict(wi=dirs(), wo=dirs(), q=q, R=M.quat_to_matrix(q),
                sigma=rng.uniform(0.05, 1.0, (n_texels, 2)),
                ks=rng.uniform(size=(n_texels, 1)), kd=rng.uniform(size=(n_texels, 1)))


def interpreted_kernels():
    """A copy of pilefit.kernels whose @njit functions are plain Python functions."""
    old = numba.config.DISABLE_JIT
    numba.config.DISABLE_JIT = True
    try:
        spec = importlib.util.spec_from_file_location("pilefit._kernels_interpreted", K.__file__)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        numba.config.DISABLE_JIT = old
    assert not hasattr(mod.specular_value, "py_func")  # really not compiled
    return mod


def python_loop(x, n, grad, kpy):
    wi, wo, R, s, ks, kd = x["wi"], x["wo"], x["R"], x["sigma"], x["ks"], x["kd"]
    val, gr = kpy.specular_value, kpy.specular_grad
    g = np.empty(5)
    P = wi.shape[1]
    out = []
    for k in range(n):
        t, p = divmod(k, P)
        a, b = wi[t, p].tolist(), wo[t, p].tolist()
        sx, sy = float(s[t, 0]), float(s[t, 1])
        if grad:
            v = gr(a[0], a[1], a[2], b[0], b[1], b[2], R[t], sx, sy, g)
        else:
            v = val(a[0], a[1], a[2], b[0], b[1], b[2], R[t], sx, sy)
        out.append(ks[t, 0] * v + kd[t, 0] / np.pi)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--texels", type=int, default=16,
                    help="texels, 4096 pairs each by default (16: 1.5 MB of directions, L2-resident as in a "
                         "per-texel fit that revisits its pairs every iteration; raise it, e.g. 256, to "
                         "measure the memory-bound streaming case)")
    ap.add_argument("--pairs", type=int, default=4096)
    ap.add_argument("--python-evals", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    numba.set_num_threads(1)
    x = make_inputs(args.texels, args.pairs)
    n = args.texels * args.pairs
    a = (x["wi"], x["wo"], x["R"], x["sigma"], x["ks"], x["kd"])
    # compile / warm up, and check the paths agree
    ref = M.eval_brdf(x["wi"], x["wo"], x["q"][:, None], x["sigma"][:, None], x["ks"][:, None], x["kd"][:, None])
    assert np.allclose(K.eval_brdf_batch(*a), ref, rtol=1e-12, atol=0)
    assert np.allclose(K.eval_brdf_batch_grad(*a)[0], ref, rtol=1e-12, atol=0)
    load0 = os.getloadavg()

    mq, ms, mks, mkd = x["q"][:, None], x["sigma"][:, None], x["ks"][:, None], x["kd"][:, None]
    npy = args.python_evals
    kpy = interpreted_kernels()
    assert np.allclose(python_loop(x, 100, False, kpy), ref.reshape(-1)[:100], rtol=1e-12, atol=0)
    runs = {
        ("compiled", "value"): (lambda: K.eval_brdf_batch(*a), n),
        ("compiled", "value+grad"): (lambda: K.eval_brdf_batch_grad(*a), n),
        ("numpy", "value"): (lambda: M.eval_brdf(x["wi"], x["wo"], mq, ms, mks, mkd), n),
        ("numpy", "value+grad"): (lambda: M.eval_brdf_gradient(x["wi"], x["wo"], mq, ms, mks, mkd), n),
        ("python", "value"): (lambda: python_loop(x, npy, False, kpy), npy),
        ("python", "value+grad"): (lambda: python_loop(x, npy, True, kpy), npy),
    }
    # interleaved rounds, best time per path: a load change on the shared machine hits all
    # paths; within a round each path runs 3 times back to back (its data warm in cache, as in
    # a fit that revisits a texel's pairs every iteration)
    rates = {k: np.zeros(2) for k in runs}
    for _ in range(args.repeat):
        for k, (fn, cnt) in runs.items():
            rates[k] = np.maximum(rates[k], best_rate(fn, cnt, 3))
    load1 = os.getloadavg()

    print(f"eq. 5 BRDF evaluations per second, 1 core (numba threads = {numba.get_num_threads()}), "
          f"{args.texels} texels x {args.pairs} pairs, float64, luminance (C = 1)")
    print(f"load average before / after: {load0[0]:.2f} / {load1[0]:.2f} on {os.cpu_count()} CPUs")
    print("M evaluations/s; 'wall' = wall clock, 'cpu' = per CPU-second of this process")
    print(f"{'path':<10}{'value wall':>12}{'value cpu':>12}{'grad wall':>12}{'grad cpu':>12}")
    for p in ("compiled", "numpy", "python"):
        v, g = rates[p, "value"] / 1e6, rates[p, "value+grad"] / 1e6
        print(f"{p:<10}{v[0]:>12.3f}{v[1]:>12.3f}{g[0]:>12.3f}{g[1]:>12.3f}")
    for kind in ("value", "value+grad"):
        c = rates["compiled", kind][1]
        print(f"ratio (cpu) compiled/numpy ({kind}): {c / rates['numpy', kind][1]:8.1f}   "
              f"compiled/python: {c / rates['python', kind][1]:8.1f}")
    for kind, target in (("value", 50e6), ("value+grad", 10e6)):
        w, c = rates["compiled", kind]
        print(f"target {kind} >= {target / 1e6:.0f} M/s/core: wall {'met' if w >= target else 'NOT met'}, "
              f"cpu {'met' if c >= target else 'NOT met'}")
    return rates


if __name__ == "__main__":
    main()
