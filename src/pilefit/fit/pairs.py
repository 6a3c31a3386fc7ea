"""The seeded light-view pairs of a block, read in chunks of whole rows.

Shared by the initial guess (:mod:`pilefit.fit.init`) and the file-level fit
(:mod:`pilefit.fit.tile`), so that neither imports the other.
"""

from __future__ import annotations

import numpy as np

__all__ = ["read_pairs", "row_chunks"]


def read_pairs(btf, x0, y0, w, h, options):
    """The seeded pairs of a block, flattened: ``wi, wo (N, P, 3), values (N, P, C)``, ``N = w h``.

    ``options['n_pairs']`` pairs per texel (0: all), drawn from ``options['seed']`` and the
    texel's (x, y) by :meth:`pilefit.btf.BTF.pairs`, so they do not depend on the block.
    """
    n = options["n_pairs"] or None
    wi, wo, vals = btf.pairs(x0, y0, w, h, n_pairs=n, seed=options["seed"])
    N = w * h
    return (np.asarray(wi).reshape(N, -1, 3), np.asarray(wo).reshape(N, -1, 3),
            np.asarray(vals).reshape(N, -1, np.shape(vals)[-1]))


def row_chunks(w, h, chunk_texels):
    """``(first row, rows)`` of the chunks of whole rows with about ``chunk_texels`` texels."""
    rows = max(1, min(h, chunk_texels // max(w, 1)))
    return [(r0, min(rows, h - r0)) for r0 in range(0, h, rows)]
