"""The per-tile stage: fit a block (tile) of a BTF with the array cores (:func:`fit_block`).

The state-level work (the pooled estimates of :func:`pilefit.fit.state.pool_state`) and the
loop over the tiles of a whole BTF (:func:`pilefit.fit.state.fit_btf`) are the caller's.

All randomness comes from ``options['seed']`` and the texel's (x, y) (the pairs of
:meth:`pilefit.btf.BTF.pairs` and the held-out pairs of :meth:`pilefit.btf.BTF.holdout_pairs`;
the NDF samples use the seed only), so a texel's result does not depend on the tile it was
fitted in.
"""

from __future__ import annotations

import time

import numpy as np

from ..params import flatten, unflatten
from .core import fit_pairs, prepare_pairs
from .init import axes_from_ndf
from .ndf import estimate_ndf
from .pairs import read_holdout, read_pairs, row_chunks, tile_grid
from .pool import check_pooled, resolve_auto, view_weights
from .select import select_models
from .terms_fit import fit_terms

__all__ = ["read_pairs", "fit_tile", "fit_block", "tile_grid", "row_chunks"]


def fit_tile(btf, x0, y0, w, h, init_params, options, progress=None, pairs=None, timings=None, pooled=None):
    """Fit eq. 5 to every texel of a block of a BTF.

    Parameters
    ----------
    btf : pilefit.btf.BTF (or any object with ``pairs(x0, y0, w, h, n_pairs, seed)``, ``lights``,
        ``views`` and, when pairs are held out, ``holdout_pairs(x0, y0, w, h, n_pairs, n_holdout, seed)``)
    x0, y0, w, h : int   the block (columns x0..x0+w-1, rows y0..y0+h-1)
    init_params : dict   ``basis`` (h, w, 4), ``sigma`` (h, w, 2) from :func:`initial_guess`
    options : dict   resolved options
    progress : callable(done_texels, total_texels), optional
    pairs : (wi, wo, values) flattened as :func:`read_pairs` returns, optional; by default
        they are read chunk by chunk (``chunk_texels``), which bounds the memory
    timings : dict, optional   seconds are added to its ``pairs`` (reading) and ``fit`` keys
    pooled : dict, optional   the state's pooled estimates (:func:`pilefit.fit.state.pool_state`):
        term weights and view noise; needed when :func:`~pilefit.fit.pool.needs_pool`
        (``terms`` on with ``term_scope: sample``, or ``pair_weights: view_noise``)

    The held-out pairs (``options['holdout']``, :func:`pilefit.fit.pairs.read_holdout`) are
    read from ``btf`` with each chunk and only predicted (``psnr_holdout``): the fitted
    parameters are the same bit for bit with any ``holdout``.

    Returns
    -------
    params dict of (h, w, ...) arrays with the keys of ``docs/developing.md``.
    """
    check_pooled(options, pooled)
    options = resolve_auto(options, pooled)  # terms / pair_weights 'auto': the state's decision
    vw = None
    if options["pair_weights"] == "view_noise":  # pairs drawn by the inverse noise variance of their view
        if not pooled.get("view_noise"):  # guard: estimates pooled with pair_weights 'uniform'
            raise ValueError("pair_weights 'view_noise': the pooled estimates have no view noise "
                             "(pooled with pair_weights 'uniform'?)")
        vw = view_weights(btf.views, pooled["view_noise"])
    N = w * h
    init = flatten(init_params, keys=("basis", "sigma"), texel_shape=(h, w))[0]
    parts = []
    clock = {"pairs": 0.0, "fit": 0.0}
    for (r0, hh) in row_chunks(w, h, options["chunk_texels"]):
        sl = slice(r0 * w, (r0 + hh) * w)
        t0 = time.perf_counter()
        if pairs is None:  # read the pairs chunk by chunk: bounded memory
            wi, wo, vals = read_pairs(btf, x0, y0 + r0, w, hh, options, view_weights=vw)
        else:
            wi, wo, vals = (a[sl] for a in pairs)
        held = read_holdout(btf, x0, y0 + r0, w, hh, options, view_weights=vw)
        t1 = time.perf_counter()
        sub = {k: v[sl] for k, v in init.items()}
        prep = prepare_pairs(wi, wo, vals, options)  # once for eq. 5 and the terms
        part = fit_pairs(wi, wo, vals, sub, options, holdout=held, prepared=prep)
        if options["terms"] != "none":
            part = fit_terms(wi, wo, vals, part, options, holdout=held, prepared=prep,
                             pooled=pooled if options["term_scope"] == "sample" else None)
        if options["model_selection"] != "none":
            part = select_models(wi, wo, vals, part, options, holdout=held)
        parts.append(part)
        clock["pairs"] += t1 - t0
        clock["fit"] += time.perf_counter() - t1
        if progress is not None:
            progress(sl.stop, N)
    if timings is not None:
        for k, v in clock.items():
            timings[k] = timings.get(k, 0.0) + v
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return unflatten(out, (h, w))


def fit_block(btf, x0, y0, w, h, options, progress=None, timings=None, pooled=None):
    """The whole per-tile stage, a straight line: NDF (eq. 7-8) -> initial axes (eq. 9-12) ->
    pairs -> fit (eq. 13-15) -> terms -> model selection -> outputs.

    Nothing is written and nothing is decoded twice: the NDF maps are computed from the
    decoded block and reduced to the initial ``basis`` and ``sigma`` in memory (the linear
    ks, kd of :func:`pilefit.fit.initial_guess` are not computed: the fit eliminates ks, kd
    by variable projection and never reads them); the light-view pairs are then read once,
    chunk by chunk (``chunk_texels``), for the least squares. The result is the same, bit
    for bit, as :func:`estimate_ndf` -> :func:`initial_guess` -> :func:`fit_tile` on the
    same block and options.

    Parameters
    ----------
    btf : pilefit.btf.BTF
    x0, y0, w, h : int   the block (columns x0..x0+w-1, rows y0..y0+h-1)
    options : dict   resolved options
    progress : callable(done_texels, total_texels), optional
    timings : dict, optional   seconds are added to its ``ndf``, ``init``, ``pairs``, ``fit`` keys
    pooled : dict, optional   the state's pooled estimates (:func:`pilefit.fit.state.pool_state`),
        computed by the caller once per state; required when :func:`~pilefit.fit.pool.needs_pool`
        (the per-tile stage never computes state-level estimates itself)

    Returns
    -------
    params dict of (h, w, ...) arrays with the keys of ``docs/developing.md``.

    Peak memory: the block's NDF maps, ``8 w h R^2`` bytes for ``R = ndf_resolution``, plus
    one chunk of pairs and the solver's arrays (:func:`pilefit.fit.pairs.fit_memory`).
    """
    check_pooled(options, pooled)  # before any work: the caller owes the state's estimates
    options = resolve_auto(options, pooled)
    t0 = time.perf_counter()
    nd = estimate_ndf(btf, x0, y0, w, h, options)
    t1 = time.perf_counter()
    basis, sigma = axes_from_ndf(nd.reshape(h * w, *nd.shape[2:]))
    del nd
    t2 = time.perf_counter()
    if timings is not None:
        timings["ndf"] = timings.get("ndf", 0.0) + (t1 - t0)
        timings["init"] = timings.get("init", 0.0) + (t2 - t1)
    init = unflatten({"basis": basis, "sigma": sigma}, (h, w))
    return fit_tile(btf, x0, y0, w, h, init, options, progress=progress, timings=timings, pooled=pooled)
