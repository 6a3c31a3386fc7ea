"""Physical parallax for the synthetic BTFs: a pile height field seen from each view.

The effect ``height_field`` of :func:`pilefit.btf.synth_render.render_btf_values`: the pile
stands ``h(X)`` texels above the rectification plane (:func:`height_map`: smooth noise plus
fibre-like stripes, ``amplitude / 4 .. amplitude``, plus the global ``parallax`` offset and an
optional plane tilt), and the rectified texel ``x`` of view ``v`` shows the first surface point
along the view ray, ``X = x + z t_v`` with ``z = h(X)`` (:func:`pilefit.parallax.view_shifts`;
found by marching the ray down from the highest point, then bisection: occlusion by taller
pile is included), its appearance interpolated bilinearly from the four texels around ``X``.
Noise is added afterwards per rectified texel (the sensor's pixel), with the same seeded hash
as the other effects.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from scipy.ndimage import gaussian_filter

from ..parallax import bilinear_taps, view_shifts
from .noise import _gauss2

__all__ = ["height_map", "ray_hits", "render_with_height"]

def height_map(width, height, amplitude=2.0, seed=0, tilt=(0.0, 0.0), offset=0.0):
    """The pile's height above the rectification plane, (height, width) float64, texels.

    ``offset + tilt . ((col, row) - centre) + amplitude (1/4 + 3/4 u)`` with ``u`` in [0, 1]:
    0.6 of a smooth periodic Gaussian field (correlation ~4 texels) plus 0.4 of fibre-like
    stripes along the rows (period ~5 texels, their phase wandering smoothly), rescaled to
    [0, 1]. Seeded by ``seed``; the same for every state.
    """
    rng = np.random.default_rng([int(seed), 7])
    shape = (int(height), int(width))
    smooth = gaussian_filter(rng.standard_normal(shape), 4.0, mode="wrap")
    wander = gaussian_filter(rng.standard_normal(shape), 3.0, mode="wrap")
    wander = wander / max(wander.std(), 1e-12)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    period = max(shape[1] / max(round(shape[1] / 5.0), 1), 2.0)  # periodic across the image
    stripes = np.sin(2 * np.pi * xx / period + 1.2 * wander)
    s = smooth / max(smooth.std(), 1e-12)
    u = 0.6 * s / 3.0 + 0.4 * stripes
    u = (u - u.min()) / max(u.max() - u.min(), 1e-12)
    cx, cy = (shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0
    return (float(offset) + tilt[0] * (xx - cx) + tilt[1] * (yy - cy)
            + float(amplitude) * (0.25 + 0.75 * u))


def ray_hits(hmap, t, xs, ys, dz=None, bisections=10):
    """Surface points seen at rectified positions ``(xs, ys)`` along shifts ``t`` (V, 2).

    Marches ``z`` from ``max(h)`` down to ``min(h)`` in steps of at most 0.25 texel along the
    image and 0.1 in height (or ``dz``) until ``h(x + z t) >= z`` (periodic, bilinear ``h``),
    then bisects ``bisections`` times (10: the hit's height to ``dz / 1024``). Returns the columns
    and rows of the hits, each (V, n) float64.
    """
    H, W = hmap.shape
    zmax, zmin = float(hmap.max()), float(hmap.min())
    xs = np.asarray(xs, dtype=np.float64)[None, :]
    ys = np.asarray(ys, dtype=np.float64)[None, :]
    tx, ty = t[:, :1], t[:, 1:]
    hflat = hmap.ravel()

    def h_at(z):
        idx, w = bilinear_taps(xs + z * tx, ys + z * ty, W, H, "wrap")
        return np.sum(w * hflat[idx], -1)

    V, n = len(t), xs.shape[1]
    if dz is None:
        dz = min(0.1, 0.25 / max(np.hypot(t[:, 0], t[:, 1]).max(), 1e-12))
    steps = max(int(math.ceil((zmax - zmin) / dz)), 1)
    hi = np.full((V, n), zmax)  # above the surface (h < z) or at the top
    lo = np.full((V, n), zmin)
    found = np.zeros((V, n), bool)
    prev = np.full((V, n), zmax)
    for i in range(steps + 1):
        z = max(zmax - i * dz, zmin)
        zz = np.full((V, n), z)
        hit = (h_at(zz) >= z) & ~found
        lo = np.where(hit, z, lo)
        hi = np.where(hit, prev, hi)
        found |= hit
        prev = zz
        if found.all():
            break
    for _ in range(int(bisections)):
        mid = 0.5 * (lo + hi)
        above = h_at(mid) >= mid
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    z = np.where(found, lo, zmin)
    return xs + z * tx, ys + z * ty


@njit(cache=True, parallel=True)
def _resample_noise(A, truth, idx, w, v0, V, tex_id, noise, floor, useed, out, sse, vmax):
    """Bilinear appearance of the hit points plus noise, for views ``v0 .. v0 + Vc - 1``.

    A (C, M, Vc, L) values of the touched texels, truth (C, N, Vc, L) eq. 5 without effects
    of each texel, idx / w (Vc, N, 4) taps into M; writes out (C, N, V, L) and accumulates the
    squared error against the truth and the maximum per texel.
    """
    C, N = out.shape[0], out.shape[1]
    Vc, L = A.shape[2], A.shape[3]
    for n in prange(N):
        acc = 0.0
        top = vmax[n]
        for vc in range(Vc):
            v = v0 + vc
            for l in range(L):
                base = np.uint64(((tex_id[n] * V + v) * L + l) * C)
                for c in range(C):
                    val = 0.0
                    for k in range(4):
                        val += w[vc, n, k] * A[c, idx[vc, n, k], vc, l]
                    if noise > 0.0 or floor > 0.0:
                        n1, n2 = _gauss2(useed ^ (base + np.uint64(c)))
                        val = val * (1.0 + noise * n1) + floor * n2
                    out[c, n, v, l] = val
                    d = val - truth[c, n, vc, l]
                    acc += d * d
                    top = max(top, val)
        sse[n] += acc
        vmax[n] = top


def render_with_height(params, lights, views, eff, seed, cosine_divided, region, render,
                       chunk_bytes=300_000_000):
    """The ``height_field`` branch of :func:`pilefit.btf.synth_render.render_btf_values` (same returns).

    Renders the touched texels with the other effects (noise off) and without them (the
    truth), view chunk by view chunk (each chunk's values at most ``chunk_bytes``), then
    resamples and adds the noise. ``render`` is ``render_btf_values`` itself, passed in so
    that this module does not import its caller.
    """
    render_btf_values = render

    hf = eff["height_field"]
    kd = np.asarray(params["kd"])
    H, W = kd.shape[:2]
    x0, y0, w, h = region
    hmap = height_map(W, H, hf["amplitude"], hf["seed"], hf["tilt"], offset=eff["parallax"])
    t = view_shifts(views)
    yy, xx = np.mgrid[y0:y0 + h, x0:x0 + w]
    tex = (yy * W + xx).ravel().astype(np.int64)
    flat = {k: np.asarray(params[k]).reshape(H * W, -1) for k in ("kd", "ks", "basis", "sigma")}
    C = flat["ks"].shape[1]
    V, L, N = len(views), len(lights), len(tex)
    out = np.empty((C, N, V, L), np.float32)
    sse = np.zeros(N)
    vmax = np.zeros(N)
    others = {k: eff[k] for k in ("shadowing", "interreflection", "second_lobe") if k in eff}
    own = {k: a[tex][None] for k, a in flat.items()}
    vc = max(1, min(V, int(chunk_bytes // max(4 * C * L * N * 4, 1))))
    dz = min(0.1, 0.25 / max(np.hypot(t[:, 0], t[:, 1]).max(), 1e-12))  # the same for every chunk
    useed = np.uint64((int(seed) * 0x2545F4914F6CDD1D) % 2 ** 64)  # as the kernel's uint64 product
    for v0 in range(0, V, vc):
        vs = slice(v0, min(v0 + vc, V))
        hx, hy = ray_hits(hmap, t[vs], xx.ravel(), yy.ravel(), dz)
        idx, wt = bilinear_taps(hx, hy, W, H, "wrap")  # (Vc, N, 4)
        used, inv = np.unique(idx, return_inverse=True)
        sub = {k: a[used][None] for k, a in flat.items()}
        A, _ = render_btf_values(sub, lights, views[vs], others, seed=0, cosine_divided=cosine_divided)
        T, _ = render_btf_values(own, lights, views[vs], {}, seed=0, cosine_divided=cosine_divided)
        A = np.ascontiguousarray(np.moveaxis(A[0], -1, 0))  # (C, M, Vc, L)
        T = np.ascontiguousarray(np.moveaxis(T[0], -1, 0))
        _resample_noise(A, T, np.ascontiguousarray(inv.reshape(idx.shape)), np.ascontiguousarray(wt), v0, V,
                        tex, eff["noise"], eff["noise_floor"], useed, out, sse, vmax)
        del A, T
    rmse = np.sqrt(sse / (V * L * C))
    with np.errstate(divide="ignore"):
        psnr = np.where(rmse > 0, 20 * np.log10(np.maximum(vmax, 1e-30) / np.where(rmse > 0, rmse, 1)), np.inf)
    vals = np.moveaxis(out.reshape(C, h, w, V, L), 0, -1)
    return vals, psnr.reshape(h, w).astype(np.float32)

