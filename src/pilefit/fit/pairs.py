"""The seeded light-view pairs of a block, read in chunks of whole rows.

Shared by the initial guess (:mod:`pilefit.fit.init`) and the file-level fit
(:mod:`pilefit.fit.tile`), so that neither imports the other.
"""

from __future__ import annotations

import numpy as np

__all__ = ["read_pairs", "row_chunks", "tile_grid", "holdout_size", "read_holdout"]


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
