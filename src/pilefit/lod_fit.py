"""The fitted SGGX pyramid: each level's lobe refitted to the supersampled average of its footprint.

:func:`pilefit.lod.build_pyramid` averages the matrices ``S`` of a footprint (the moments of the
mixture, Heitz et al. 2015). The mean ``S`` is the natural SGGX of a mixture of microflake
*volumes*, but eq. 5 divides each lobe's ``D`` by its own projected area, so the BRDF of a
mixture of surface lobes is not the BRDF of their mean ``S``: on the real Alcantara fits the
moments' lobe points up to a few degrees off the mixture's peak at footprints of 8 x 8 texels
and more (``benchmarks/bench_pyramid.py``). :func:`fitted_pyramid` keeps the moments as the start and
fits each texel of levels ``>= from_level`` with the fit's own solver
(:func:`pilefit.fit.core.fit_pairs`, eq. 5, Levenberg-Marquardt, ``ks`` and ``kd`` by
variable projection) to the **mean of its footprint's level-0 BTF values** ``f cos_i`` on
``n_pairs`` light-view pairs: one lobe, the one closest to the mixture in least squares.

* The pairs (:func:`refit_pairs`): light and view drawn independently from the cosine-weighted
  hemisphere, seeded (the same for every texel and level); they are not the Dome 1 pairs the
  benchmark measures with, so the measurement is out of sample.
* Guard: a texel keeps its moments where the refit's RMSE on the pairs is not lower (the
  refit starts from the moments, so that is a solver failure, never the common case); invalid
  texels of the level (no valid texel in the footprint) keep the fallback.
* The light-transport channels (``masking``, ``multiscatter``, ``lobe2``, ``terms``) stay
  averaged: the refit sees eq. 5 alone, the level-0 values predicted without the terms.
* The result is canonical (:func:`pilefit.lod.sggx_decompose`, the sign along the moments'
  quaternion), so it passes :func:`pilefit.post.is_canonical` like every level.
* Memory: the level-0 values are computed in bands of ``2^k`` rows (``k = min(levels, 4)``),
  each band's levels up to ``k`` fitted as soon as they are complete, and only level ``k``'s
  sums (``H W / 4^k x n_pairs x 3`` float64) kept for the levels above: about
  ``16 W n_pairs x 24`` bytes at any time (25 MB for a 512-texel-wide texture).

Cost (measured on one core, ``benchmarks/bench_pyramid.py``) is listed in ``docs/textures.md``.
"""

from __future__ import annotations

import numpy as np

from .lod import _box_sum, build_pyramid, level_shapes, sggx_decompose, sggx_matrices
from .lod_measure import predict_grid

__all__ = ["REFIT_PAIRS", "refit_pairs", "refit_levels", "fitted_pyramid", "PYRAMID_METHODS", "pyramid"]

#: Light-view pairs per texel of the refit (the knob ``fit_pairs`` of :func:`fitted_pyramid`).
REFIT_PAIRS = 256

#: Levels computed in one band of level-0 rows (a band is ``2^BAND_LEVELS`` rows).
BAND_LEVELS = 4

_EQ5 = ("kd", "ks", "basis", "sigma")


def refit_pairs(n_pairs=REFIT_PAIRS, seed=0):
    """Light and view directions for the refit: each drawn independently, cosine-weighted.

    Parameters
    ----------
    n_pairs : int >= 8
    seed : int

    Returns
    -------
    wi, wo : ndarray (n_pairs, 3) float64 unit vectors with ``z > 0`` (local frame).
    """
    n = int(n_pairs)
    if n < 8:
        raise ValueError(f"the pyramid refit needs at least 8 light-view pairs, got {n_pairs}")
    u = np.random.default_rng(int(seed)).random((2, n, 2))
    r = np.sqrt(u[..., 0])
    phi = 2.0 * np.pi * u[..., 1]
    # guard: z >= 1e-3 (a direction exactly on the horizon carries no signal in eq. 5)
    z = np.sqrt(np.maximum(1.0 - u[..., 0], 1e-6))
    d = np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d[0], d[1]


def _fit_options():
    """The fit's options for the refit: ``balanced``, RGB (each channel's ks and kd fitted)."""
    from .fit.options import resolve_options

    return resolve_options("balanced", {"mode": "rgb"})


def _refit(level, rows, sums, count, wi, wo, options):
    """Refit the texels of ``level`` in ``rows`` (a slice of its rows) to ``sums / count`` (in place)."""
    from .fit.core import fit_pairs, psnr_rmse

    ok = (np.asarray(level["valid"])[rows] > 0) & (count > 0)
    if not np.any(ok):
        return
    P = len(wi)
    ref = (sums[ok] / count[ok][:, None, None])  # (N, P, 3)
    N = len(ref)
    start = {k: np.asarray(level[k])[rows][ok].astype(np.float64) for k in _EQ5}
    out = fit_pairs(np.ascontiguousarray(np.broadcast_to(wi, (N, P, 3))),
                    np.ascontiguousarray(np.broadcast_to(wo, (N, P, 3))), ref,
                    {"basis": start["basis"], "sigma": start["sigma"]}, options)
    basis, sigma = sggx_decompose(sggx_matrices(out["basis"], out["sigma"], "unit_n"), q_ref=start["basis"])
    new = {"kd": out["kd"], "ks": out["ks"], "basis": basis, "sigma": sigma}
    # guard: keep the moments where the refit is not better on the pairs (a solver failure)
    grid = lambda p: predict_grid({k: v[:, None] for k, v in p.items()}, wi, wo)[:, 0]  # noqa: E731
    _, rmse_old = psnr_rmse(ref, grid(start), peak=1.0)
    _, rmse_new = psnr_rmse(ref, grid(new), peak=1.0)
    better = np.isfinite(rmse_new) & (rmse_new < rmse_old) & np.all(np.isfinite(sigma), -1)
    take = ok.copy()
    take[ok] = better  # the texels of the rows whose refit is kept
    for k in _EQ5:
        level[k][rows][take] = new[k][better]  # level[k][rows] is a view (a slice of rows)


def refit_levels(pyramid, from_level=1, n_pairs=REFIT_PAIRS, seed=0):
    """Refit the lobes of a pyramid's levels ``>= from_level`` to their footprints (module docstring).

    Parameters
    ----------
    pyramid : list of dict
        :func:`pilefit.lod.build_pyramid` with ``method="sggx"``; the levels above 0 are
        changed in place (level 0 is read, never written).
    from_level : int >= 1
    n_pairs : int >= 8   light-view pairs per texel (:func:`refit_pairs`)
    seed : int

    Returns
    -------
    The same list.
    """
    from_level = int(from_level)
    if from_level < 1:
        raise ValueError(f"from_level must be >= 1 (level 0 is the texture itself), got {from_level}")
    L = len(pyramid) - 1
    if L < from_level:
        return pyramid
    for lv in pyramid[1:]:
        for k in _EQ5:
            lv[k] = np.array(lv[k], copy=True)  # writable, and not shared with the caller's arrays
    wi, wo = refit_pairs(n_pairs, seed)
    options = _fit_options()
    base = pyramid[0]
    H, W = np.shape(base["valid"])
    shapes = level_shapes((H, W))[:L + 1]
    k = min(L, BAND_LEVELS)
    step = 1 << k
    top = []  # level k's sums and counts, band by band
    for r0 in range(0, H, step):
        r1 = min(H, r0 + step)
        ok = np.asarray(base["valid"])[r0:r1] > 0
        vals = predict_grid({key: np.asarray(base[key])[r0:r1] for key in _EQ5}, wi, wo).astype(np.float64)
        s = np.where(ok[..., None, None], vals, 0.0)
        c = ok.astype(np.float64)
        for lvl in range(1, k + 1):
            shp = level_shapes(c.shape)[1]
            s, c = _box_sum(s, shp), _box_sum(c, shp)
            if lvl >= from_level:
                i0 = r0 >> lvl
                _refit(pyramid[lvl], slice(i0, i0 + shp[0]), s, c, wi, wo, options)
        top.append((s, c))
    s = np.concatenate([t[0] for t in top])
    c = np.concatenate([t[1] for t in top])
    for lvl in range(k + 1, L + 1):
        s, c = _box_sum(s, shapes[lvl]), _box_sum(c, shapes[lvl])
        if lvl >= from_level:
            _refit(pyramid[lvl], slice(0, shapes[lvl][0]), s, c, wi, wo, options)
    return pyramid


def fitted_pyramid(params, levels=None, fit_from=1, fit_pairs=REFIT_PAIRS, seed=0):
    """:func:`pilefit.lod.build_pyramid` (the SGGX moments), then each texel of the levels
    ``>= fit_from`` refitted to its footprint (:func:`refit_levels`).

    Parameters
    ----------
    params : dict   a texture's params, as :func:`pilefit.lod.build_pyramid`.
    levels : int, optional   the most levels above 0 (default: down to 1 x 1).
    fit_from : int >= 1   the lowest refitted level.
    fit_pairs : int >= 8   light-view pairs per texel (:func:`refit_pairs`).
    seed : int   of the pairs.

    Returns
    -------
    list of dict, as :func:`pilefit.lod.build_pyramid` (the same keys, shapes and dtypes; every
    level canonical).
    """
    return refit_levels(build_pyramid(params, levels=levels), from_level=fit_from, n_pairs=fit_pairs, seed=seed)


#: The pyramids :func:`pyramid` builds: ``"fit"`` (:func:`fitted_pyramid`), ``"sggx"`` (the
#: moments, :func:`pilefit.lod.build_pyramid`) and ``"naive"`` (a real-time engine's).
PYRAMID_METHODS = ("fit", "sggx", "naive")


def pyramid(params, method="fit", levels=None):
    """The pyramid of ``method`` (:data:`PYRAMID_METHODS`) of a texture."""
    if method not in PYRAMID_METHODS:
        raise ValueError(f"unknown pyramid method {method!r} ({', '.join(PYRAMID_METHODS)})")
    if method == "fit":
        return fitted_pyramid(params, levels=levels)
    return build_pyramid(params, levels=levels, method=method)
