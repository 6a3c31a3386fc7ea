"""The seeded light-view pairs of a block, read in chunks of whole rows.

Shared by the initial guess (:mod:`pilefit.fit.init`) and the file-level fit
(:mod:`pilefit.fit.tile`), so that neither imports the other.
"""

from __future__ import annotations

import numpy as np

__all__ = ["read_pairs", "row_chunks", "tile_grid", "holdout_size", "read_holdout", "fit_memory"]


def read_pairs(btf, x0, y0, w, h, options, view_weights=None):
    """The seeded pairs of a block, flattened: ``wi, wo (N, P, 3), values (N, P, C)``, ``N = w h``.

    ``options['n_pairs']`` pairs per texel (0: all), drawn from ``options['seed']`` and the
    texel's (x, y) by :meth:`pilefit.btf.BTF.pairs`, so they do not depend on the block;
    ``view_weights`` (V,): each pair drawn with probability proportional to its view's weight
    (:func:`pilefit.fit.pool.view_weights`), None: uniformly.
    """
    n = options["n_pairs"] or None
    extra = {} if view_weights is None else {"view_weights": view_weights}
    wi, wo, vals = btf.pairs(x0, y0, w, h, n_pairs=n, seed=options["seed"], **extra)
    N = w * h
    return (np.asarray(wi).reshape(N, -1, 3), np.asarray(wo).reshape(N, -1, 3),
            np.asarray(vals).reshape(N, -1, np.shape(vals)[-1]))


def holdout_size(options, n_total):
    """Held-out pairs per texel and, when there are none, why: ``(count, reason or None)``.

    ``count = round(holdout * n_pairs)`` extra pairs, drawn from the ``n_total - n_pairs``
    pairs the fit does not use (:meth:`pilefit.btf.BTF.holdout_indices`). None when
    ``holdout = 0``, when ``n_pairs = 0`` or ``>= n_total`` (the fit uses every pair), when the
    count rounds to 0 or when fewer pairs remain than it needs; the fit pairs never change.
    """
    n, frac = int(options["n_pairs"]), float(options.get("holdout", 0.0))
    if frac <= 0:
        return 0, "holdout = 0"
    if n == 0 or n >= n_total:
        return 0, f"n_pairs = {n} fits all {n_total} pairs, none is left to hold out"
    k = int(round(frac * n))
    if k < 1:
        return 0, f"holdout = {frac:g} of n_pairs = {n} rounds to no pair"
    if k > n_total - n:
        return 0, (f"holdout = {frac:g} of n_pairs = {n} needs {k} pairs, only {n_total - n} of the "
                   f"{n_total} are left")
    return k, None


def read_holdout(btf, x0, y0, w, h, options, view_weights=None):
    """The held-out pairs of a block, flattened like :func:`read_pairs`, or None (see :func:`holdout_size`).

    ``view_weights``: those the fit pairs were drawn with (the held-out pairs are drawn
    uniformly from the pairs the fit does not use either way).
    """
    k, _ = holdout_size(options, len(btf.lights) * len(btf.views))
    if k == 0:
        return None
    extra = {} if view_weights is None else {"view_weights": view_weights}
    wi, wo, vals = btf.holdout_pairs(x0, y0, w, h, options["n_pairs"], k, seed=options["seed"], **extra)
    N = w * h
    return (np.asarray(wi).reshape(N, k, 3), np.asarray(wo).reshape(N, k, 3),
            np.asarray(vals).reshape(N, k, np.shape(vals)[-1]))


def row_chunks(w, h, chunk_texels):
    """``(first row, rows)`` of the chunks of whole rows with about ``chunk_texels`` texels."""
    rows = max(1, min(h, chunk_texels // max(w, 1)))
    return [(r0, min(rows, h - r0)) for r0 in range(0, h, rows)]


def tile_grid(width, height, tile):
    """Blocks ``(x0, y0, w, h)`` covering a ``width x height`` image in ``tile``-sized steps."""
    return [(x, y, min(tile, width - x), min(tile, height - y))
            for y in range(0, height, tile) for x in range(0, width, tile)]


def fit_memory(options, width, height, n_lights, n_views, n_channels=3, tile=32):
    """Estimated peak memory of :func:`pilefit.fit.fit_btf`, bytes, from the sizes of its arrays.

    With ``N = min(tile, width) * min(tile, height)`` texels per tile, ``R`` the NDF map
    side, ``K = (pi / 4) R^2 round(sqrt(ndf_samples))^2`` the NDF sample pairs and
    ``P = min(n_pairs or L V, L V)`` the pairs per texel::

        bytes = 80 N R^2        NDF maps of the tile and their copies in the initial guess
              + 250 R^2         map directions, solid angles, counts
              + 320 K           sample pairs with their 9-term interpolation weights
              + 200 Nc P        one chunk's pairs (indices, directions, values) and solver arrays
              + 150 Nc Q        its Q held-out pairs (:func:`pilefit.fit.pairs.holdout_size`):
                                float32 as read, float64 copies and the prediction (from the
                                array sizes, not measured; 0 when nothing is held out)
              + 4 (C + 1) L V B a decoded block of B = min(N, max(tile, chunk_texels / 4)) texels
              + 500e6           the interpreter, NumPy, numba and the compiled kernels (a job that
                                compiles them, cold numba cache: 465-495 MB peak measured on a
                                7 x 5 tile, against 340-360 MB with the kernels cached)

    where ``Nc`` are the texels of one chunk of whole rows (:func:`row_chunks`: at most
    ``max(w, chunk_texels)``, since the pairs are read chunk by chunk). The coefficients are
    the measured peak resident memory per element (2026-12-15, 8 x 8 and 32 x 32 synthetic
    BTFs of 151 x 151 directions, six settings): the estimate less the fixed part is 0.9 to
    1.4 times the measured growth of the peak (e.g. ``ndf_resolution`` 512 on 8 x 8 texels:
    1.31 GB measured, 1.50 GB estimated; the ``balanced`` preset on 32 x 32 texels: 0.92 GB
    measured, 1.27 GB estimated). The pipeline's tile jobs (:func:`fit_block`, ``balanced``,
    measured from their ``ru_maxrss``): 16 x 16 texels 0.54 GB (estimate 0.89 GB), 32 x 32
    1.20 GB (1.77 GB), 64 x 64 1.21 GB (2.78 GB: the NDF maps and the pairs are not held at
    the same time, the sum over-estimates large tiles).

    Parameters
    ----------
    options : dict   resolved options (:func:`pilefit.fit.resolve_options`)
    width, height : int   texels fitted (the region)
    n_lights, n_views : int   directions of the BTF
    n_channels : int   colour channels C of the BTF
    tile : int   tile side (texels)
    """
    N = float(min(tile, width) * min(tile, height))
    R2 = float(options["ndf_resolution"]) ** 2
    k = max(1, int(round(float(options["ndf_samples"]) ** 0.5)))
    K = 0.7854 * R2 * k * k
    LV = float(n_lights) * float(n_views)
    P = min(float(options["n_pairs"]) or LV, LV)
    B = min(N, max(float(tile), options["chunk_texels"] / 4))
    w = min(tile, width)
    Nc = float(w * max(1, min(min(tile, height), options["chunk_texels"] // max(w, 1))))
    Q = float(holdout_size(options, int(n_lights) * int(n_views))[0])
    return (80 * N * R2 + 250 * R2 + 320 * K + 200 * Nc * P + 150 * Nc * Q
            + 4 * (n_channels + 1) * LV * B + 500e6)
