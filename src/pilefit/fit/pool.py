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
from ..terms import TERM_BITS
from .pairs import tile_grid

__all__ = ["POOL_BLOCK", "NOISE_EDGES_DEG", "needs_pool", "check_pooled", "pool_blocks", "zenith_bin", "view_noise",
           "view_weights", "write_pool", "read_pool", "describe_pool"]

#: Side of the blocks (texels) of the subsample the state's estimates come from.
POOL_BLOCK = 8


#: Edges of the view zenith-angle bins of the noise estimate (degrees; the Bonn dome's views
#: reach 75 deg).
NOISE_EDGES_DEG = (0.0, 15.0, 30.0, 45.0, 55.0, 65.0, 90.0)


def needs_pool(options):
    """Whether a fit with these options needs the state's pooled estimates
    (:func:`pilefit.fit.state.pool_state`): light-transport terms with ``term_scope: sample``, or ``pair_weights: view_noise``."""
    return (options["terms"] != "none" and options["term_scope"] == "sample") or options["pair_weights"] == "view_noise"


def check_pooled(options, pooled):
    """ValueError unless the state's pooled estimates are given where ``options`` need them."""
    if needs_pool(options) and pooled is None:
        raise ValueError("term_scope 'sample' (with terms) and pair_weights 'view_noise' need the state's pooled "
                         "estimates (pooled=, from pilefit.fit.state.pool_state)")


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
    return pooled
