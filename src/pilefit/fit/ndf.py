"""Monte Carlo estimate of the mirror NDF, eq. 7, stored in a parabolic map, eq. 8.

``D_BTF(m) = 1/(2 pi) integral over the hemisphere of f_BTF(wi -> 2 (m.wi) m - wi) dwi``.

* ``f_BTF`` is the BTF value ``f cos_i`` (SPEC 3). The BRDF ``f`` is interpolated at
  arbitrary directions by :class:`pilefit.btf.BTFInterpolator` (so the cosine is not
  interpolated with the data) and multiplied by the sample's ``cos_i``; colour is reduced
  to luminance. A reflected direction below the horizon contributes 0. (Tried on
  synthetic eq. 5 data: ``f cos_i`` gave median initial normal / tangent errors of about
  8 / 6 degrees, plain ``f`` about 70 degrees -- its ``1/(cos_i cos_o)`` peaks at the rim.)
* Stratified Monte Carlo: for every map cell ``m`` (its centre), ``k x k`` strata of the
  hemisphere, uniform in ``(cos theta, phi)`` (uniform solid angle, pdf ``1/(2 pi)``),
  one jittered sample each, ``k = round(sqrt(ndf_samples))``; the estimator is the mean
  of ``f``. The samples are the same for every texel (seeded from the options seed only),
  so the result does not depend on the tile.
* Parabolic map (eq. 8): pixel ``(i, j)`` (row, column) has centre
  ``x' = (j + 0.5)/R``, ``y' = (i + 0.5)/R``, ``p = 2 (x', y') - 1 = (x, y)/(1 + z)``.
  Cells with ``|p| > 1`` are outside the hemisphere and hold 0.
"""

from __future__ import annotations

import math
import zipfile

import numpy as np
from numba import njit, prange

from ..atomic import atomic_path
from ..btf import BTFInterpolator
from ..model import luminance
from .core import apply_threads

__all__ = ["parabolic_to_direction", "direction_to_parabolic", "map_directions", "cell_solid_angle",
           "ndf_sample_pairs", "ndf_accumulate", "ndf_from_function", "estimate_ndf", "lookup_ndf",
           "save_ndf_maps", "load_ndf_maps"]


def parabolic_to_direction(p):
    """Inverse of eq. 8 on ``p = (x, y)/(1 + z)``, ``|p| <= 1``: unit direction (..., 3)."""
    p = np.asarray(p, dtype=np.float64)
    r2 = np.sum(p * p, axis=-1, keepdims=True)
    return np.concatenate([2 * p, 1 - r2], axis=-1) / (1 + r2)


def direction_to_parabolic(w):
    """Eq. 8: map coordinates ``(x', y') = 0.5 + 0.5 (x, y)/(z + 1)`` of directions (..., 3).

    Guard: the lower hemisphere is first flipped (``D(m) = D(-m)``), so ``z >= 0``.
    """
    w = np.asarray(w, dtype=np.float64)
    w = np.where(w[..., 2:3] < 0, -w, w)
    return 0.5 + 0.5 * w[..., :2] / (w[..., 2:3] + 1)


def map_directions(resolution):
    """Cell-centre directions ``(R, R, 3)`` and the inside-the-disk mask ``(R, R)``."""
    c = (np.arange(resolution) + 0.5) / resolution * 2 - 1
    p = np.stack(np.meshgrid(c, c, indexing="xy"), axis=-1)  # [i, j] = (x = c[j], y = c[i])
    inside = np.sum(p * p, axis=-1) <= 1.0
    return parabolic_to_direction(np.where(inside[..., None], p, 0.0)), inside


def cell_solid_angle(resolution):
    """Solid angle of each map cell ``(R, R)``: ``dw = 16 / (1 + |p|^2)^2 dx' dy'``; 0 outside."""
    c = (np.arange(resolution) + 0.5) / resolution * 2 - 1
    p = np.stack(np.meshgrid(c, c, indexing="xy"), axis=-1)
    r2 = np.sum(p * p, axis=-1)
    return np.where(r2 <= 1.0, 16.0 / (1 + r2) ** 2 / resolution ** 2, 0.0)


def ndf_sample_pairs(resolution, n_samples, seed):
    """Stratified sample pairs of eq. 7 for every map cell.

    Returns
    -------
    wi, wo : ndarray (K, 3)   light direction and its mirror image about the cell's ``m``
    cell : ndarray (K,) int   flat index ``i R + j`` of the cell each sample belongs to
    """
    m, inside = map_directions(resolution)
    cells = np.flatnonzero(inside.ravel())
    k = max(1, int(round(np.sqrt(n_samples))))
    rng = np.random.default_rng([int(seed), 7, 7])
    u = (np.arange(k)[None, :, None] + rng.random((len(cells), k, k))) / k  # cos theta strata
    v = (np.arange(k)[None, None, :] + rng.random((len(cells), k, k))) / k  # phi strata
    ct = u.reshape(len(cells), -1)
    phi = 2 * np.pi * v.reshape(len(cells), -1)
    st = np.sqrt(np.maximum(1 - ct * ct, 0))
    wi = np.stack([st * np.cos(phi), st * np.sin(phi), ct], axis=-1)  # (cells, k*k, 3)
    mc = m.reshape(-1, 3)[cells][:, None, :]
    wo = 2 * np.sum(mc * wi, axis=-1, keepdims=True) * mc - wi
    cell = np.repeat(cells, k * k)
    return wi.reshape(-1, 3), wo.reshape(-1, 3), cell


def ndf_accumulate(f_values, wi, wo, cell, resolution):
    """Eq. 7 estimator: mean luminance of ``f cos_i`` per cell.

    Parameters
    ----------
    f_values : ndarray (N, K, C) or (N, K)   BRDF values at the sample pairs (C = 3: RGB,
        reduced to luminance)
    wi, wo : ndarray (K, 3)   sample pairs (samples with ``wo_z <= 0`` count as 0)
    cell : ndarray (K,)   cell of each sample

    Returns
    -------
    ndf : ndarray (N, R, R) float64, 0 outside the disk.
    """
    f = np.asarray(f_values, dtype=np.float64)
    if f.ndim == 3:
        f = luminance(f) if f.shape[-1] == 3 else f.mean(axis=-1)
    f = np.where(np.asarray(wo)[None, :, 2] > 0, f * np.asarray(wi)[None, :, 2], 0.0)
    f = np.nan_to_num(f, nan=0.0, posinf=0.0, neginf=0.0)  # guard: invalid texels give 0 maps
    N = f.shape[0]
    R2 = resolution * resolution
    counts = np.bincount(cell, minlength=R2).astype(np.float64)
    out = np.zeros((N, R2))
    for n in range(N):
        out[n] = np.bincount(cell, weights=f[n], minlength=R2)
    out /= np.where(counts > 0, counts, 1.0)
    return out.reshape(N, resolution, resolution)


def ndf_from_function(brdf, resolution, n_samples, seed):
    """Eq. 7 for BRDFs given as a function ``brdf(wi (K,3), wo (K,3)) -> (N, K, C)``.

    The test path (an analytic BRDF instead of an interpolated BTF). Returns (N, R, R).
    """
    wi, wo, cell = ndf_sample_pairs(resolution, n_samples, seed)
    return ndf_accumulate(brdf(wi, wo), wi, wo, cell, resolution)


_WEIGHTS_CACHE = {}


def _samples_and_weights(interpolator, R, n_samples, seed):
    """Sample pairs and their interpolation weights, memoised per directions and options."""
    key = (interpolator.lights.tobytes(), interpolator.views.tobytes(), R, n_samples, seed)
    if key not in _WEIGHTS_CACHE:
        wi, wo, cell = ndf_sample_pairs(R, n_samples, seed)
        vi, li, wt = interpolator.weights(wi, wo)
        _WEIGHTS_CACHE.clear()  # keep one entry: a run uses one set of directions
        _WEIGHTS_CACHE[key] = (wi, wo, cell, vi.astype(np.int64), li.astype(np.int64),
                               wt.astype(np.float64))
    return _WEIGHTS_CACHE[key]


def estimate_ndf(btf, x0, y0, w, h, options, interpolator=None):
    """Eq. 7-8 for every texel of a block of a BTF.

    Parameters
    ----------
    btf : pilefit.btf.BTF
    x0, y0, w, h : int   the block (columns x0..x0+w-1, rows y0..y0+h-1)
    options : dict   resolved options (``ndf_resolution``, ``ndf_samples``, ``seed``,
        ``chunk_texels``)
    interpolator : pilefit.btf.BTFInterpolator, optional (built from the file's directions)

    Returns
    -------
    ndf : ndarray (h, w, R, R) float64, the parabolic maps of ``D_BTF``.
    """
    apply_threads(options)
    R = options["ndf_resolution"]
    if interpolator is None:
        interpolator = BTFInterpolator(btf.lights, btf.views)
    wi, wo, cell, vi, li, wt = _samples_and_weights(interpolator, R, options["ndf_samples"],
                                                    options["seed"])
    cosi = np.where(wo[:, 2] > 0, wi[:, 2], 0.0)
    if not btf.cosine_divided:
        # f = value / cos(light vertex): fold the division into the weights, so the block
        # is decoded as stored (guard: a light at or below the horizon gets weight 0)
        cl = np.asarray(btf.lights, dtype=np.float64)[li, 2]
        wt = np.where(cl > 0, wt / np.where(cl > 0, cl, 1.0), 0.0)
    counts = np.maximum(np.bincount(cell, minlength=R * R), 1).astype(np.float64)
    # only the rows (v L + l) the samples interpolate from are decoded (a few thousand of the
    # 22,801 at the fast preset's resolution); ``col`` (K, 9) indexes them
    L = len(btf.lights)
    used, col = np.unique(vi * L + li, return_inverse=True)
    col = col.reshape(vi.shape).astype(np.int64)
    out = np.zeros((h * w, R, R))
    # chunks of whole rows bound the memory of the decoded block (N x rows x C floats)
    rows_per_chunk = max(1, min(h, options["chunk_texels"] // 4 // max(w, 1)))
    for r0 in range(0, h, rows_per_chunk):
        hh = min(rows_per_chunk, h - r0)
        lum = np.ascontiguousarray(luminance(btf.block_rows(x0, y0 + r0, w, hh, used)))
        sums = _ndf_kernel(lum, col, wt, cosi, cell, R * R)
        out[r0 * w:(r0 + hh) * w] = (sums / counts).reshape(-1, R, R)
    return out.reshape(h, w, R, R)


@njit(cache=True, parallel=True)
def _ndf_kernel(lum, col, w, cosi, cell, n_cells):
    """Eq. 7 estimator fused with the 9-term interpolation.

    ``lum`` (N, R') luminance of the stored values at the decoded rows; ``col, w`` (K, 9)
    the interpolator's shared weights, ``col`` indexing those rows; ``cosi`` (K,) ``cos_i``
    of the sample (divided by the light's cosine where the file stores ``f cos_i``), 0 where
    the reflected direction is below the horizon; ``cell`` (K,) -> (N, n_cells) sum of
    ``f cos_i`` per cell. (Equivalent to ``pilefit.btf.interpolate_values`` followed by a
    per-cell sum, without the (N, K, C) intermediate.)
    """
    N = lum.shape[0]
    K = col.shape[0]
    out = np.zeros((N, n_cells))
    for n in prange(N):
        for k in range(K):
            if cosi[k] == 0.0:
                continue
            s = 0.0
            for j in range(9):
                s += w[k, j] * lum[n, col[k, j]]
            v = s * cosi[k]
            if math.isfinite(v):  # guard: invalid texels give 0 maps
                out[n, cell[k]] += v
    return out


def lookup_ndf(ndf, dirs):
    """Bilinear lookup of parabolic maps at directions.

    ``ndf`` (N, R, R), ``dirs`` (N, M, 3) (any hemisphere: ``D(-m) = D(m)``) -> (N, M).
    """
    N, R, _ = ndf.shape
    xy = direction_to_parabolic(dirs) * R - 0.5  # continuous (column, row) pixel coords
    x = np.clip(xy[..., 0], 0, R - 1)
    y = np.clip(xy[..., 1], 0, R - 1)
    j0 = np.clip(np.floor(x).astype(int), 0, R - 2)
    i0 = np.clip(np.floor(y).astype(int), 0, R - 2)
    fx = x - j0
    fy = y - i0
    n = np.arange(N)[:, None]
    return ((1 - fy) * ((1 - fx) * ndf[n, i0, j0] + fx * ndf[n, i0, j0 + 1])
            + fy * ((1 - fx) * ndf[n, i0 + 1, j0] + fx * ndf[n, i0 + 1, j0 + 1]))


def save_ndf_maps(path, ndf, tile):
    """Write a block's NDF maps as a diagnostic file: float32, compressed, atomically.

    The fit never reads these files (:func:`pilefit.fit.fit_block` keeps the maps in
    memory); they are for looking at. Stored in ``np.savez_compressed`` format under a
    temporary name that is renamed when complete.

    Parameters
    ----------
    path : str or Path   output ``.npz``
    ndf : ndarray (h, w, R, R)   from :func:`estimate_ndf` (rounded to float32)
    tile : (x0, y0, w, h)   the block, stored as ``tile`` (int64, 4)
    """
    ndf = np.asarray(ndf, dtype=np.float32)
    tile = np.asarray(tile, dtype=np.int64)
    if ndf.ndim != 4 or tile.shape != (4,) or ndf.shape[:2] != (tile[3], tile[2]):
        raise ValueError(f"{path}: NDF maps of shape {ndf.shape} do not fit the tile {tuple(tile)}")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, ndf=ndf, tile=tile)


def load_ndf_maps(path):
    """``(ndf (h, w, R, R) float32, (x0, y0, w, h))`` from :func:`save_ndf_maps`'s file.

    Raises ValueError naming the file if it is missing, unreadable or lacks a key.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            return z["ndf"], tuple(int(v) for v in z["tile"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: not an NDF map file ({exc})") from None
