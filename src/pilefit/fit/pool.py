"""The state's pooled estimates: light-transport term weights and the noise of the views.

Two things are properties of the whole captured state rather than of one texel, and one
subsample of its texels estimates both (:func:`pilefit.fit.state.pool_state`, beside the
per-tile fit it runs on the subsample; this module holds the pieces it is made of):

* the light-transport term weights (``term_scope: sample``, :mod:`pilefit.fit.terms_fit`):
  shadowing and interreflection belong to the pile; a texel's own weights trade against its
  ``kd``, ``ks`` and sigma;
* the noise of the measured values as a function of the view's zenith angle
  (``pair_weights: view_noise``): the DFMF compression of a BTF whose views are shifted by
  parallax loses most at grazing views (the shift grows with ``tan theta_o``), so those views
  are several times noisier after registration. The fit pairs are then drawn with
  probability proportional to the inverse noise variance of their view
  (:func:`view_weights`): inverse-variance weighting by sampling, with the kernels unchanged.

With ``terms: auto`` and / or ``pair_weights: auto`` (:data:`pilefit.fit.options.DETECT_DEFAULTS`,
the defaults of ``pilefit fit`` and the pipeline) the same subsample also decides what the
tiles fit (:func:`resolve_auto`): it is fitted with every term, and a term is switched on
only where at least half of the subsample keeps it (its pooled weight is above 0) and it
explains at least :data:`AUTO_MIN_GAIN_DB` of the subsample's residual; ``view_noise`` pairs
only where the noisiest view bin is :data:`AUTO_NOISE_RATIO` times the quietest. On data
without those effects only the subsample's fit runs and the tiles fit eq. 5 with uniform
pairs, the same bit for bit as ``terms: none``, ``pair_weights: uniform``.

The subsample is :func:`pool_blocks` (seeded random 8 x 8 blocks, ``term_pool_texels``
texels), fitted by :func:`pilefit.fit.fit_block` with each texel's own weights and uniform
pairs. :func:`write_pool` / :func:`read_pool` store the result as JSON (the pipeline's
``pool/<state>.json``).
"""

from __future__ import annotations

import json
import math

import numpy as np

from ..atomic import write_text
from ..terms import TERM_BITS, parse_terms
from .pairs import tile_grid

__all__ = ["POOL_BLOCK", "NOISE_EDGES_DEG", "AUTO_MIN_GAIN_DB", "AUTO_NOISE_RATIO", "needs_pool", "resolve_auto",
           "decide_auto", "describe_auto", "check_pooled", "pool_blocks", "zenith_bin", "view_noise",
           "view_weights", "write_pool", "read_pool", "describe_pool"]

#: Side of the blocks (texels) of the subsample the state's estimates come from.
POOL_BLOCK = 8


#: Edges of the view zenith-angle bins of the noise estimate (degrees; the Bonn dome's views
#: reach 75 deg).
NOISE_EDGES_DEG = (0.0, 15.0, 30.0, 45.0, 55.0, 65.0, 90.0)


#: Least share of the pooled subsample's residual a term must explain for ``terms: auto`` to
#: switch it on, dB: ``10 log10(RSS without the term / RSS with it)`` over the subsample's fit
#: pairs, every other parameter as fitted. Measured on one 24 x 24 synthetic state
#: (``benchmarks/bench_detect.py``): clean data 0.01 / 0.00 / 0.13 dB (masking / multiscatter /
#: lobe2; none kept by half of the subsample), the registered default data 2.30 / 2.89 / 0.55 dB
#: (lobe2 kept by fewer than half).
AUTO_MIN_GAIN_DB = 0.1

#: Least ratio of the noisiest to the quietest view zenith-angle bin (:func:`view_noise` of the
#: subsample's residuals) for ``pair_weights: auto`` to draw the pairs by the views' noise;
#: measured (as above): 1.37-1.54 on clean data (32 x 32, 24 x 24), 1.91 on the registered
#: built-in capture-like data (32 x 32), 3.55 on the registered whole-texel default data.
AUTO_NOISE_RATIO = 1.7


def needs_pool(options):
    """Whether a fit with these options needs the state's pooled estimates
    (:func:`pilefit.fit.state.pool_state`): light-transport terms with ``term_scope: sample``,
    ``pair_weights: view_noise``, or either set to ``auto`` (decided from the subsample)."""
    return ((options["terms"] != "none" and options["term_scope"] == "sample") or options["terms"] == "auto"
            or options["pair_weights"] in ("view_noise", "auto"))


def check_pooled(options, pooled):
    """ValueError unless the state's pooled estimates are given where ``options`` need them."""
    if needs_pool(options) and pooled is None:
        raise ValueError("term_scope 'sample' (with terms), pair_weights 'view_noise' and the 'auto' settings need "
                         "the state's pooled estimates (pooled=, from pilefit.fit.state.pool_state)")


def decide_auto(options, gain_db, noise_rms, weights, unidentified):
    """What ``terms: auto`` and ``pair_weights: auto`` switch on, from the pooled subsample.

    Parameters
    ----------
    options : dict   resolved options (``terms``, ``pair_weights``, ``solver``)
    gain_db : dict {term: float}   residual each term explains on the subsample, dB (0 where not fitted)
    noise_rms : list of B floats or None   rms residual per view zenith-angle bin (:func:`view_noise`)
    weights : dict {term: float}   pooled weights (0: fewer than half of the subsample keep the term)
    unidentified : dict {term: bool}

    Returns
    -------
    dict: ``terms`` (the canonical ``terms`` value the tiles fit, ``'none'`` when declined),
    ``pair_weights`` (``'uniform'`` | ``'view_noise'``), ``gain_db`` {term: dB}, ``noise_ratio``
    (noisiest over quietest bin; 1 without bins) and ``why_terms``, ``why_pairs`` (one line each).
    Only the settings that were ``auto`` are decided; the others are returned as given.
    """
    out = {"terms": options["terms"], "pair_weights": options["pair_weights"],
           "gain_db": {t: float(g) for t, g in gain_db.items()}, "noise_ratio": 1.0}
    if options["terms"] == "auto":
        if options["solver"] != "lm":
            on, why = [], f"terms off: the light-transport terms need the 'lm' solver, not {options['solver']!r}"
        else:
            on = [t for t in TERM_BITS if weights.get(t, 0.0) > 0 and not unidentified.get(t, False)
                  and gain_db.get(t, 0.0) >= AUTO_MIN_GAIN_DB]
            seen = ", ".join(f"{t} {gain_db.get(t, 0.0):.2f} dB" for t in TERM_BITS)
            why = (f"terms {'+'.join(on)} switched on: kept by at least half of the subsample and explaining "
                   f">= {AUTO_MIN_GAIN_DB:g} dB of its residual ({seen})" if on else
                   f"terms off: none is kept by half of the subsample and explains >= {AUTO_MIN_GAIN_DB:g} dB "
                   f"of its residual ({seen})")
        out["terms"] = "+".join(on) or "none"
        out["why_terms"] = why
    if options["pair_weights"] == "auto":
        rms = [float(r) for r in (noise_rms or [])]
        ratio = max(rms) / min(rms) if rms and min(rms) > 0 else 1.0
        out["noise_ratio"] = float(ratio)
        noisy = ratio >= AUTO_NOISE_RATIO
        out["pair_weights"] = "view_noise" if noisy else "uniform"
        out["why_pairs"] = (f"view-noise pairs switched on: the noisiest view zenith bin is {ratio:.2f} times the "
                            f"quietest (>= {AUTO_NOISE_RATIO:g})" if noisy else
                            f"uniform pairs: the view zenith bins' noise differs by {ratio:.2f} times "
                            f"(< {AUTO_NOISE_RATIO:g})")
    return out


def resolve_auto(options, pooled):
    """``options`` with ``terms: auto`` and ``pair_weights: auto`` replaced by the state's decision.

    Parameters
    ----------
    options : dict   resolved options
    pooled : dict or None   :func:`pilefit.fit.state.pool_state`'s result, holding ``auto``
        (:func:`decide_auto`) when either setting was ``auto``

    Returns
    -------
    dict: ``options`` itself where nothing is ``auto``, else a copy with the decided values.
    ValueError where a setting is ``auto`` and ``pooled`` has no decision.
    """
    if options["terms"] != "auto" and options["pair_weights"] != "auto":
        return options
    check_pooled(options, pooled)
    decided = pooled.get("auto") if isinstance(pooled, dict) else None
    if not isinstance(decided, dict):
        raise ValueError("terms / pair_weights 'auto': the pooled estimates hold no decision "
                         "(pooled with other options?)")
    out = dict(options)
    for key in ("terms", "pair_weights"):
        if out[key] == "auto":
            out[key] = decided[key]
    return out


def describe_auto(pooled):
    """The lines saying what ``auto`` switched on and why (:func:`decide_auto`), or [] without a decision."""
    decided = (pooled or {}).get("auto") or {}
    return [decided[k] for k in ("why_terms", "why_pairs") if decided.get(k)]


def pool_blocks(width, height, n_texels, seed):
    """Seeded random blocks ``(x0, y0, w, h)`` of :data:`POOL_BLOCK` texels a side (clipped at
    the border), at least ``n_texels`` texels together, none twice; all blocks when there
    are too few."""
    grid = tile_grid(width, height, POOL_BLOCK)
    order = np.random.default_rng([int(seed), 0x706F6F6C]).permutation(len(grid))  # "pool"
    out, n = [], 0
    for i in order:
        if n >= n_texels:
            break
        out.append(grid[i])
        n += grid[i][2] * grid[i][3]
    return sorted(out, key=lambda b: (b[1], b[0]))


def zenith_bin(dirs, edges=NOISE_EDGES_DEG):
    """Index of the zenith-angle bin of each direction: ``b`` with ``edges[b] <= theta < edges[b + 1]``.

    Parameters
    ----------
    dirs : ndarray (..., 3)   unit directions (local frame)
    edges : sequence of B + 1 increasing angles, degrees

    Returns
    -------
    int ndarray (...): in [0, B - 1]; guard: angles outside the edges go to the nearest end bin
    (the last bin includes its upper edge).
    """
    th = np.degrees(np.arccos(np.clip(np.asarray(dirs, np.float64)[..., 2], -1.0, 1.0)))
    return np.clip(np.searchsorted(np.asarray(edges, np.float64), th, side="right") - 1, 0, len(edges) - 2)


def view_noise(wo, residuals, edges=NOISE_EDGES_DEG):
    """Root-mean-square residual per view zenith-angle bin (:func:`zenith_bin`).

    Parameters
    ----------
    wo : ndarray (N, P, 3)   view directions of the pairs (local frame)
    residuals : ndarray (N, P, C)   measured minus fitted values (non-finite ones are ignored)
    edges : sequence of B + 1 angles, degrees

    Returns
    -------
    list of B floats: the rms residual of the pairs whose view lies in each bin. Guards: a bin
    without pairs takes the value of the nearest bin with pairs; all bins empty or zero gives
    ones (uniform).
    """
    r2 = np.where(np.isfinite(residuals), np.square(residuals, dtype=np.float64), np.nan)
    r2 = np.nanmean(r2, axis=-1) if r2.size else r2.sum(axis=-1)
    ok = np.isfinite(r2)
    B = len(edges) - 1
    b = zenith_bin(wo, edges)[ok]
    n = np.bincount(b, minlength=B)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.bincount(b, weights=r2[ok], minlength=B) / n)  # NaN where a bin is empty
    have = np.flatnonzero(np.isfinite(rms) & (rms > 0))
    if have.size == 0:
        return [1.0] * B
    for k in range(B):  # guard: an empty bin borrows its nearest neighbour's value
        if not (np.isfinite(rms[k]) and rms[k] > 0):
            rms[k] = rms[have[np.argmin(np.abs(have - k))]]
    return [float(v) for v in rms]


def view_weights(views, noise):
    """Sampling weight of each view, ``1 / rms^2`` of its zenith-angle bin (:func:`view_noise`).

    Parameters
    ----------
    views : ndarray (V, 3)   the BTF's view directions
    noise : dict   ``edges_deg`` (B + 1,) and ``rms`` (B,), as :func:`pilefit.fit.state.pool_state` stores them

    Returns
    -------
    ndarray (V,) float64, summing to 1. Guard: rms values are floored at 1e-6 of their
    largest, so no view gets an infinite weight.
    """
    rms = np.asarray(noise["rms"], np.float64)
    rms = np.maximum(rms, 1e-6 * rms.max())
    w = 1.0 / np.square(rms[zenith_bin(views, noise["edges_deg"])])
    return w / w.sum()


def describe_pool(pooled):
    """One line of text: the term weights (with the share of the subsample keeping each) and
    the view noise per zenith-angle bin."""
    parts = [f"{t} {pooled[t]:.4g} (kept by {100 * pooled['kept_share'][t]:.0f} %"
             + (", unidentified" if pooled["unidentified"][t] else "") + ")" for t in pooled["kept_share"]]
    noise = pooled.get("view_noise")
    if noise:
        e, r = noise["edges_deg"], noise["rms"]
        parts.append("view noise rms " + ", ".join(f"{e[i]:g}-{e[i + 1]:g} deg {r[i]:.3g}" for i in range(len(r))))
    return f"pooled over {pooled['texels']} texels: " + ("; ".join(parts) or "nothing requested")


def write_pool(path, pooled):
    """Write :func:`pilefit.fit.state.pool_state`'s result as JSON, atomically."""
    return write_text(path, json.dumps(pooled, indent=1, sort_keys=True) + "\n")


def _number(v):
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def read_pool(path):
    """Read a :func:`write_pool` file; ValueError naming the file and the problem otherwise."""
    try:
        with open(path) as fh:
            pooled = json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a pooled-estimates file ({exc})") from None
    if not isinstance(pooled, dict) or not isinstance(pooled.get("unidentified"), dict):
        raise ValueError(f"{path}: not a pooled-estimates file (no 'unidentified' table)")
    for t in TERM_BITS:
        v = pooled.get(t)
        if not _number(v) or v < 0:
            raise ValueError(f"{path}: term weight {t!r} must be a finite number >= 0, got {v!r}")
    noise = pooled.get("view_noise")
    if noise is not None:
        edges = noise.get("edges_deg") if isinstance(noise, dict) else None
        rms = noise.get("rms") if isinstance(noise, dict) else None
        if not (isinstance(edges, list) and isinstance(rms, list) and len(edges) == len(rms) + 1 >= 2
                and all(_number(e) for e in edges) and all(_number(r) and r > 0 for r in rms)
                and all(a < b for a, b in zip(edges, edges[1:]))):
            raise ValueError(f"{path}: 'view_noise' must hold increasing 'edges_deg' and one positive "
                             f"'rms' per bin, got {noise!r}")
    decided = pooled.get("auto")
    if decided is not None:
        ok = isinstance(decided, dict) and decided.get("pair_weights") in ("uniform", "view_noise")
        try:
            ok = ok and "auto" != decided.get("terms") and (parse_terms(decided.get("terms")) is not None)
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(f"{path}: 'auto' must hold the decided 'terms' and 'pair_weights', got {decided!r}")
    return pooled
