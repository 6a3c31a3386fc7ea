"""Benchmark: rendering and brushing (pilefit.render, pilefit.brush), side by side in one run.

Run: ``.venv/bin/python benchmarks/bench_render.py [--size N] [--threads T]``

On ``size x size`` demo states (:func:`pilefit.brush.demo_states`):

* flat patch: compiled :func:`pilefit.render.render_flat` vs the NumPy reference
  ``pilefit.model.eval_brdf(...) * cos_i`` (texels per second, ratio);
* state blend: :func:`pilefit.brush.blend_states` for the whole texture (texels per second);
* brushing: one capsule segment of radius 15 (numba, :func:`pilefit.brush.apply_segment`, which
  copies the field) vs the same update written with NumPy array expressions over the capsule's
  bounding box (segments per second, ratio), and the in-place numba kernel alone;
* sphere (directional light) and sphere under a 64 x 32 environment map (pixels per second).

numba runs with ``--threads`` threads (default 1: per-core figures). The machine may be shared:
the load average is printed with the results.
"""

from __future__ import annotations

import argparse
import os

import numba
import numpy as np

from pilefit import brush, model, render
from pilefit.bench import best_time as best


def numpy_segment(V, p0, p1, radius):
    """The capsule update of pilefit.brush with NumPy expressions (the comparison baseline)."""
    V = V.copy()
    H, W = V.shape[:2]
    d = np.subtract(p1, p0, dtype=float)
    L2 = d @ d
    u = np.array([d[0], -d[1]]) / np.sqrt(L2)
    c0, c1 = max(0, int(np.floor(min(p0[0], p1[0]) - radius))), min(W - 1, int(np.ceil(max(p0[0], p1[0]) + radius)))
    r0, r1 = max(0, int(np.floor(min(p0[1], p1[1]) - radius))), min(H - 1, int(np.ceil(max(p0[1], p1[1]) + radius)))
    rr, cc = np.mgrid[r0:r1 + 1, c0:c1 + 1]
    P = np.stack([cc - p0[0], rr - p0[1]], -1)
    t = np.clip(P @ d / L2, 0, 1)
    dist = np.linalg.norm(P - t[..., None] * d, axis=-1)
    w = np.maximum(0, 1 - dist / radius)[..., None]
    v = (1 - w) * V[r0:r1 + 1, c0:c1 + 1] + w * u
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    V[r0:r1 + 1, c0:c1 + 1] = np.where(n > 1e-12, v / np.where(n > 0, n, 1), u)
    return V


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    numba.set_num_threads(a.threads)
    states = brush.demo_states((a.size, a.size), seed=0)
    p = states[3]
    wi, wo = render.direction(35, 20), render.direction(40, 210)
    N = a.size * a.size
    render.render_flat(p, wi, wo)  # compile
    t_c = best(lambda: render.render_flat(p, wi, wo))
    t_n = best(lambda: model.eval_brdf(wi, wo, p["basis"], p["sigma"], p["ks"], p["kd"]) * wi[2])
    stack = brush.stack_states(states)
    V = brush.initial_stretch((a.size, a.size), 0)
    t_b = best(lambda: brush.blend_states(stack, V))
    c = a.size / 2
    p0, p1 = (c - 4.0, c), (c + 4.0, c + 1.0)
    brush.apply_segment(V, p0, p1, 15.0)
    np.testing.assert_allclose(brush.apply_segment(V, p0, p1, 15.0), numpy_segment(V, p0, p1, 15.0), atol=1e-12)
    reps = 200
    t_sn = best(lambda: [brush.apply_segment(V, p0, p1, 15.0) for _ in range(reps)]) / reps
    t_sp = best(lambda: [numpy_segment(V, p0, p1, 15.0) for _ in range(reps)]) / reps
    Vc = V.copy()
    t_si = best(lambda: [brush.stretch._apply_segment(Vc, p0[0], p0[1], p1[0], p1[1], 15.0, 1.0) for _ in range(reps)]) / reps
    render.render_sphere(p, wi, (0.2, 0.1, 1), size=64)
    S = 256
    t_s = best(lambda: render.render_sphere(p, wi, (0.2, 0.1, 1), size=S))
    env = np.random.default_rng(0).random((32, 64, 3))
    render.render_sphere(p, None, (0.2, 0.1, 1), size=32, environment=env)
    t_e = best(lambda: render.render_sphere(p, None, (0.2, 0.1, 1), size=128, environment=env), repeat=1)
    npix_s = np.pi / 4 * S * S
    npix_e = np.pi / 4 * 128 * 128
    print(f"load average {os.getloadavg()[0]:.2f}, numba threads {a.threads}, texture {a.size}x{a.size}")
    print(f"flat patch  compiled {N / t_c / 1e6:8.2f} M texels/s   NumPy {N / t_n / 1e6:8.2f} M texels/s   "
          f"ratio {t_n / t_c:6.1f}x")
    print(f"state blend {N / t_b / 1e6:8.2f} M texels/s (slerp, NumPy)")
    print(f"brush segment (r=15) numba {1 / t_sn:10.0f} /s   NumPy {1 / t_sp:10.0f} /s   ratio {t_sp / t_sn:6.1f}x"
          f"  (both copy the field; in place, numba: {1 / t_si:10.0f} /s)")
    print(f"sphere {S}x{S}, directional light {npix_s / t_s / 1e6:8.2f} M pixels/s ({t_s * 1e3:.1f} ms)")
    print(f"sphere 128x128, environment 64x32 ({64 * 32} samples/pixel) {npix_e / t_e / 1e3:8.1f} k pixels/s "
          f"({t_e:.2f} s)")


if __name__ == "__main__":
    main()
