"""Measuring a level-of-detail pyramid (:mod:`pilefit.lod`) against the supersampled reference.

* :func:`dome1_pairs` -- the light-view pairs of the Dome 1 sampling (all or a seeded subset);
* :func:`predict_grid` -- a level's BTF values ``f cos_i`` for given pairs;
* :func:`pyramid_psnr` -- each level's angular PSNR against the footprint mean of level 0's
  predictions (:func:`pilefit.lod.footprint_mean`), through :func:`predict_grid`.

What ``benchmarks/bench_pyramid.py`` and the tests measure the pyramid with (NumPy only).
"""

from __future__ import annotations

import numpy as np

from .btf.directions import dome1_directions
from .fit.core import psnr_rmse
from .lod import footprint_mean
from .params import flatten, predict

__all__ = ["dome1_pairs", "predict_grid", "pyramid_psnr"]


def dome1_pairs(n_pairs=None, seed=0):
    """Light-view pairs of the Dome 1 sampling: all 151 x 151, or ``n_pairs`` of them drawn without
    replacement (seeded).

    Returns
    -------
    wi, wo : ndarray (P, 3) float64 unit directions, local frame.
    """
    d = dome1_directions()
    li, vi = np.meshgrid(np.arange(len(d)), np.arange(len(d)), indexing="ij")
    li, vi = li.ravel(), vi.ravel()
    if n_pairs is not None and int(n_pairs) < len(li):
        pick = np.sort(np.random.default_rng(seed).choice(len(li), int(n_pairs), replace=False))
        li, vi = li[pick], vi[pick]
    return d[li], d[vi]


def predict_grid(level, wi, wo, chunk=4096):
    """``f cos_i`` (h, w, P, 3) float32 of a level's texels for the pairs ``wi, wo`` (P, 3).

    ``level`` is a params dict of (h, w, ...) maps (a pyramid level; its ``terms`` and ``valid``
    bookkeeping is ignored, the light-transport channels are used, :func:`pilefit.params.predict`),
    evaluated in chunks of ``chunk`` texels (memory ``chunk * P * 3`` floats per chunk).
    """
    flat, shape = flatten({k: v for k, v in level.items() if k != "terms"}, dtype=np.float64)
    n = int(np.prod(shape))
    P = len(wi)
    out = np.empty((n, P, 3), np.float32)
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        sub = {k: v[a:b] for k, v in flat.items()}
        out[a:b] = predict(np.broadcast_to(wi, (b - a, P, 3)), np.broadcast_to(wo, (b - a, P, 3)), sub)
    return out.reshape(shape + (P, 3))


def pyramid_psnr(pyramid, wi, wo, reference=None):
    """Angular PSNR (dB) of every level against the supersampled reference of level 0.

    For each texel of level ``l`` the reference is the mean over the valid level-0 texels of
    its footprint of the BTF value eq. 5 predicts, ``f cos_i`` (with the light-transport terms
    where the level has them, :func:`pilefit.params.predict`), per pair and channel; the PSNR
    is the project's (:func:`pilefit.fit.core.psnr_rmse`: ``20 log10(max / RMSE)`` over the
    texel's pairs and channels, max = the reference's largest value).

    Parameters
    ----------
    pyramid : list of dict   :func:`build_pyramid`
    wi, wo : ndarray (P, 3)   the pairs (:func:`dome1_pairs`)
    reference : ndarray (H, W, P, 3), optional   level 0's predictions, when already computed

    Returns
    -------
    list of ndarray (h, w) float64, level 0 first (level 0 against itself: the cap, 200 dB);
    NaN at the invalid texels of the level.
    """
    f0 = predict_grid(pyramid[0], wi, wo) if reference is None else reference
    ok0 = np.asarray(pyramid[0]["valid"]) > 0
    out = []
    for lvl, level in enumerate(pyramid):
        ref, _ = footprint_mean(f0, ok0, lvl)
        mod = f0 if lvl == 0 else predict_grid(level, wi, wo)
        shp = ref.shape[:2]
        p, _ = psnr_rmse(ref.reshape((-1,) + ref.shape[2:]), mod.reshape((-1,) + mod.shape[2:]))
        p = p.reshape(shp)
        out.append(np.where(np.asarray(level["valid"]) > 0, p, np.nan))
    return out
