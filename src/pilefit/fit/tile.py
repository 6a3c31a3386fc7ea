"""File-level wrappers: fit a block (tile) of a BTF, or a whole BTF, with the array cores.

All randomness comes from ``options['seed']`` and the texel's (x, y) (the pairs of
:meth:`pilefit.btf.BTF.pairs`; the NDF samples use the seed only), so a texel's result
does not depend on the tile it was fitted in.
"""

from __future__ import annotations

import time

import numpy as np

from .core import fit_pairs
from .init import initial_guess
from .ndf import estimate_ndf
from .select import select_models

__all__ = ["read_pairs", "fit_tile", "fit_btf", "tile_grid", "row_chunks"]


def read_pairs(btf, x0, y0, w, h, options):
    """The seeded pairs of a block, flattened: ``wi, wo (N, P, 3), values (N, P, C)``."""
    n = options["n_pairs"] or None
    wi, wo, vals = btf.pairs(x0, y0, w, h, n_pairs=n, seed=options["seed"])
    N = w * h
    return (np.asarray(wi).reshape(N, -1, 3), np.asarray(wo).reshape(N, -1, 3),
            np.asarray(vals).reshape(N, -1, np.shape(vals)[-1]))


def fit_tile(btf, x0, y0, w, h, init_params, options, progress=None, pairs=None):
    """Fit eq. 5 to every texel of a block of a BTF.

    Parameters
    ----------
    btf : pilefit.btf.BTF (or any object with ``pairs(x0, y0, w, h, n_pairs, seed)``)
    x0, y0, w, h : int   the block (columns x0..x0+w-1, rows y0..y0+h-1)
    init_params : dict   ``basis`` (h, w, 4), ``sigma`` (h, w, 2) from :func:`initial_guess`
    options : dict   resolved options
    progress : callable(done_texels, total_texels), optional
    pairs : (wi, wo, values) flattened as :func:`read_pairs` returns, optional; by default
        they are read chunk by chunk (``chunk_texels``), which bounds the memory

    Returns
    -------
    params dict of (h, w, ...) arrays with the keys of ``docs/developing.md``.
    """
    N = w * h
    init = {k: np.asarray(init_params[k]).reshape(N, -1) for k in ("basis", "sigma")}
    parts = []
    for (r0, hh) in row_chunks(w, h, options["chunk_texels"]):
        sl = slice(r0 * w, (r0 + hh) * w)
        if pairs is None:  # read the pairs chunk by chunk: bounded memory
            wi, wo, vals = read_pairs(btf, x0, y0 + r0, w, hh, options)
        else:
            wi, wo, vals = (a[sl] for a in pairs)
        sub = {k: v[sl] for k, v in init.items()}
        part = fit_pairs(wi, wo, vals, sub, options)
        if options["model_selection"] != "none":
            part = select_models(wi, wo, vals, part, options)
        parts.append(part)
        if progress is not None:
            progress(sl.stop, N)
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return {k: v.reshape((h, w) + v.shape[1:]) for k, v in out.items()}


def row_chunks(w, h, chunk_texels):
    """``(first row, rows)`` of the chunks of whole rows with about ``chunk_texels`` texels."""
    rows = max(1, min(h, chunk_texels // max(w, 1)))
    return [(r0, min(rows, h - r0)) for r0 in range(0, h, rows)]


def tile_grid(width, height, tile):
    """Blocks ``(x0, y0, w, h)`` covering a ``width x height`` image in ``tile``-sized steps."""
    return [(x, y, min(tile, width - x), min(tile, height - y))
            for y in range(0, height, tile) for x in range(0, width, tile)]


def fit_btf(btf, options, tile=32, progress=None, region=None):
    """Fit a whole BTF (or a region ``(x0, y0, w, h)``): NDF, initial guess and fit per tile.

    Returns ``(params, timings)``: params of ``(H, W, ...)`` arrays, timings a dict of
    seconds spent in ``ndf`` (including decoding the BTF blocks), ``pairs`` (reading the
    tile's pairs, once for the init and the fit), ``init`` and ``fit``. Peak memory grows
    with ``tile``: the pairs of one tile are held at once (about 150 MB for 32 x 32 texels
    and 4096 pairs).
    """
    X0, Y0, W, H = (0, 0, btf.width, btf.height) if region is None else region
    out = None
    timings = {"ndf": 0.0, "pairs": 0.0, "init": 0.0, "fit": 0.0}
    done = 0
    for (x, y, w, h) in tile_grid(W, H, tile):
        x, y = x + X0, y + Y0
        t0 = time.perf_counter()
        nd = estimate_ndf(btf, x, y, w, h, options)
        t1 = time.perf_counter()
        pairs = read_pairs(btf, x, y, w, h, options)  # read once, for the init and the fit
        t2 = time.perf_counter()
        init = initial_guess(nd, None, x, y, w, h, options,
                             pairs=tuple(a.reshape(h, w, *a.shape[1:]) for a in pairs))
        t3 = time.perf_counter()
        res = fit_tile(btf, x, y, w, h, init, options, pairs=pairs)
        t4 = time.perf_counter()
        timings["ndf"] += t1 - t0
        timings["pairs"] += t2 - t1
        timings["init"] += t3 - t2
        timings["fit"] += t4 - t3
        if out is None:
            out = {k: np.zeros((H, W) + v.shape[2:], v.dtype) for k, v in res.items()}
        for k, v in res.items():
            out[k][y - Y0:y - Y0 + h, x - X0:x - X0 + w] = v
        done += w * h
        if progress is not None:
            progress(done, W * H)
    return out, timings
