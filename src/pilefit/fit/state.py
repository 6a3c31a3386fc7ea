"""The state-level stage: what belongs to the whole state, computed once, then the tiles.

:func:`pool_state` estimates the state's pooled term weights and view noise from a seeded
subsample of its texels (fitted by the per-tile stage with their own weights);
:func:`fit_btf` fits a whole BTF (or a region): the pooled estimates first where they are
needed, then :func:`pilefit.fit.tile.fit_block` per tile with them. The pipeline runs the same
two steps as its ``pool_state`` and ``fit_tile`` rules.
"""

from __future__ import annotations

import time

import numpy as np

from ..params import predict
from ..terms import TERM_BITS, TERM_CHANNELS, TERM_NAMES, UNIDENTIFIED_BITS, parse_terms
from .pairs import read_pairs, tile_grid
from .pool import NOISE_EDGES_DEG, decide_auto, needs_pool, pool_blocks, view_noise
from .tile import fit_block

__all__ = ["pool_state", "fit_btf"]


def pool_state(btf, options, progress=None):
    """The state's pooled estimates: light-transport term weights and the views' noise.

    The texels of :func:`pool_blocks` (``options['term_pool_texels']``, over the whole
    BTF) are fitted with their own weights (``term_scope: texel``: each keeps a term where
    ``term_selection`` says it pays) and uniformly drawn pairs. Per requested term, the
    state's weight is the median over the valid texels of their weights, 0 where a texel
    dropped it: a term that fewer than half of them keep is off (weight 0). A term that fewer
    than half of them can identify (too few grazing pairs, ks = 0, sigma near 1) is marked
    ``unidentified``. With ``pair_weights: view_noise`` the residuals of those fits give
    the rms noise per view zenith-angle bin (:func:`view_noise`). With ``terms: auto`` the
    subsample is fitted with every term, and per term the residual it explains is measured (the
    subsample's RSS with the term's weight set to 0 over that of its fit); with either setting
    ``auto`` the decision (:func:`pilefit.fit.pool.decide_auto`) is stored as ``auto``, which
    the tiles apply (:func:`pilefit.fit.pool.resolve_auto`).

    Parameters
    ----------
    btf : pilefit.btf.BTF
    options : dict   resolved options
    progress : callable(done_texels, total_texels), optional

    Returns
    -------
    dict: ``masking``, ``multiscatter``, ``lobe2`` (floats, 0 when off or not requested),
    ``unidentified`` {term: bool}, ``kept_share`` {term: share of the valid subsample
    texels keeping it}, ``texels`` (valid texels of the subsample), ``blocks`` (list of
    ``[x0, y0, w, h]``), ``view_noise`` (``{"edges_deg": [...], "rms": [...]}`` or None) and,
    with ``terms`` or ``pair_weights`` ``auto``, ``auto`` (:func:`pilefit.fit.pool.decide_auto`).
    """
    auto_terms = options["terms"] == "auto" and options["solver"] == "lm"
    names = TERM_NAMES if auto_terms else parse_terms("none" if options["terms"] == "auto" else options["terms"])
    blocks = pool_blocks(btf.width, btf.height, options["term_pool_texels"], options["seed"])
    own = dict(options, terms="+".join(names) or "none", term_scope="texel", pair_weights="uniform")
    noisy = options["pair_weights"] in ("view_noise", "auto")
    decide = options["terms"] == "auto" or options["pair_weights"] == "auto"
    rss = {"full": 0.0, **{t: 0.0 for t in names}}  # residual sums of squares with and without each term
    fits, res, wos, done, total = [], [], [], 0, sum(b[2] * b[3] for b in blocks)
    for (x, y, w, h) in blocks:
        f = {k: np.asarray(v).reshape(w * h, *np.shape(v)[2:]) for k, v in fit_block(btf, x, y, w, h, own).items()}
        fits.append({k: f[k] for k in ("valid", "terms", *TERM_CHANNELS.values()) if k in f})
        if noisy or auto_terms:  # the residuals of the valid texels at their own fit pairs
            wi, wo, vals = read_pairs(btf, x, y, w, h, own)
            ok = f["valid"] > 0
            fv = {k: v[ok] for k, v in f.items()}
            meas = np.asarray(vals, np.float64)[ok]
            r = meas - predict(wi[ok], wo[ok], fv)
            if noisy:
                res.append(r)
                wos.append(wo[ok])
            if auto_terms:
                rss["full"] += float(np.nansum(np.square(r)))
                for t in names:  # the same fit with term t switched off: what the term explains
                    rss[t] += float(np.nansum(np.square(meas - predict(wi[ok], wo[ok], dict(fv, **{
                        TERM_CHANNELS[t]: np.zeros_like(fv[TERM_CHANNELS[t]])})))))
        done += w * h
        if progress is not None:
            progress(done, total)
    fit = {k: np.concatenate([f[k] for f in fits]) for k in fits[0]} if fits else {}
    valid = np.asarray(fit.get("valid", np.zeros(0))) > 0
    bits = np.asarray(fit.get("terms", np.zeros(len(valid)))).astype(np.int64)[valid]
    out = {t: 0.0 for t in TERM_BITS}
    out.update(unidentified={}, kept_share={}, texels=int(valid.sum()), blocks=[list(b) for b in blocks],
               view_noise=None)
    for t in names:
        # guard: no valid texel in the subsample -> the term cannot be identified
        unid = not valid.any() or np.mean((bits & UNIDENTIFIED_BITS[t]) > 0) > 0.5
        kept = (bits & TERM_BITS[t]) > 0
        out["unidentified"][t] = bool(unid)
        out["kept_share"][t] = float(kept.mean()) if valid.any() else 0.0
        if not unid:
            w = np.where(kept, np.asarray(fit[TERM_CHANNELS[t]], np.float64)[valid], 0.0)
            out[t] = float(np.median(w))
    if noisy:
        wo = np.concatenate(wos) if wos else np.zeros((0, 0, 3))
        r = np.concatenate(res) if res else np.zeros((0, 0, 3))
        out["view_noise"] = {"edges_deg": list(NOISE_EDGES_DEG), "rms": view_noise(wo, r)}
    if decide:
        # guard: an exact fit (RSS 0) explains nothing more with a term
        gain = {t: (10.0 * np.log10(rss[t] / rss["full"]) if rss["full"] > 0 and rss[t] > 0 else 0.0) for t in names}
        out["auto"] = decide_auto(options, gain, (out["view_noise"] or {}).get("rms"),
                                  {t: out[t] for t in TERM_BITS}, out["unidentified"])
    return out
    return out


def fit_btf(btf, options, tile=32, progress=None, region=None, pooled=None):
    """Fit a whole BTF (or a region ``(x0, y0, w, h)``): :func:`fit_block` per tile.

    Returns ``(params, timings)``: params of ``(H, W, ...)`` arrays, timings a dict of
    seconds spent in ``ndf`` (including decoding the BTF blocks), ``init`` (eq. 9-12 from
    the maps), ``pairs`` (reading the pairs, once) and ``fit``. Peak memory grows with
    ``tile`` up to ``chunk_texels`` texels: the NDF maps of a tile and the pairs of one
    chunk are held at once (about 150 MB for 32 x 32 texels and 4096 pairs).

    Where they are needed (``term_scope: sample`` with terms, ``pair_weights: view_noise``) the
    state's pooled estimates (:func:`pool_state`, over the whole BTF, also
    with a ``region``) are computed once, first, unless ``pooled`` gives them;
    ``timings['pool']`` is their time.
    """
    X0, Y0, W, H = (0, 0, btf.width, btf.height) if region is None else region
    out = None
    timings = {"ndf": 0.0, "pairs": 0.0, "init": 0.0, "fit": 0.0}
    if needs_pool(options) and pooled is None:
        t0 = time.perf_counter()
        pooled = pool_state(btf, options)
        timings["pool"] = time.perf_counter() - t0
    done = 0
    for (x, y, w, h) in tile_grid(W, H, tile):
        x, y = x + X0, y + Y0
        res = fit_block(btf, x, y, w, h, options, timings=timings, pooled=pooled)
        if out is None:
            out = {k: np.zeros((H, W) + v.shape[2:], v.dtype) for k, v in res.items()}
        for k, v in res.items():
            out[k][y - Y0:y - Y0 + h, x - X0:x - X0 + w] = v
        done += w * h
        if progress is not None:
            progress(done, W * H)
    return out, timings
