"""Seamless tiling of a fitted texture: a larger texture without a visible grid.

A measured patch (150 x 150 texels for the Bonn captures) repeated across an object shows its
period as a faint grid. :func:`tile_texture` synthesises a texture of any size from it by
histogram-preserving blending of randomly offset copies (Heitz and Neyret 2018, *High-Performance
By-Example Noise using a Histogram-Preserving Blending Operator*):

1. The plane is covered by a triangle grid whose cells are about ``tile`` texels across; each
   grid vertex ``v`` draws a random offset ``o_v`` (seeded, from the vertex's integer
   coordinates only, so a texel's result never depends on the output's size or on other texels).
2. An output texel at ``x`` in the triangle with vertices ``v1, v2, v3`` and barycentric weights
   ``w1, w2, w3`` reads the input at ``x + o_vi`` (periodically) for each vertex.
3. Scalar channels (``kd``, ``ks`` per colour channel, the light-transport weights) are blended
   in Gaussian space: each channel is mapped to a standard normal by its empirical distribution
   (:func:`gaussianize`), the three reads are combined with the variance-preserving weights
   ``w_i / sqrt(sum w_i^2)``, and the result is mapped back (:func:`degaussianize`). The blend of
   independent reads then has the input's histogram (exactly for Gaussian data, closely
   otherwise) instead of the washed-out one of a linear blend.
4. The SGGX lobe is blended as the level-of-detail pyramid filters it (:mod:`pilefit.lod`): the
   mixture of the three lobes is the average of their matrices ``S`` (unit determinant), weighted
   by ``w_i`` times the luminance of each read's ``ks``, decomposed back into basis and sigmas in
   the canonical form, the tangent oriented along the read with the largest weight.

The offsets are the same for every channel and, for a given seed, for every state of a brushed
sample, so the states stay in register with each other (brushing blends them texel by texel).

Invalid input texels (``valid == 0``) are excluded: they take no part in the distributions, and a
read that lands on one gets weight 0 (the other reads are renormalised); an output texel all of
whose reads are invalid is invalid and holds the fit's fallback. The fit's diagnostics
(``psnr``, standard errors, ...) are not blended: ``psnr`` is that of the read with the largest
weight, and the others are dropped.
"""

from __future__ import annotations

import numpy as np

from .lod import sggx_decompose, sggx_matrices
from .model import luminance
from .params import check_params
from .rotations import quat_to_matrix

__all__ = ["tile_texture", "triangle_grid", "gaussianize", "degaussianize", "period_correlation"]

_SCALAR = ("kd", "ks", "masking", "multiscatter", "lobe2")
_FALLBACK = {"kd": 0.0, "ks": 0.0, "basis": (0.0, 0.0, 0.0, 1.0), "sigma": (1.0, 1.0)}


def triangle_grid(x, y, tile):
    """The triangle of a skewed grid under points ``(x, y)`` and their barycentric weights.

    Parameters
    ----------
    x, y : ndarray (...)   positions, texels.
    tile : float > 0       the grid's cell side, texels (equilateral triangles of that side).

    Returns
    -------
    vertices : int64 (..., 3, 2)   integer lattice coordinates of the three vertices.
    weights : float64 (..., 3)     barycentric weights, >= 0, summing to 1.
    """
    # skew into the lattice where the triangles are the halves of unit squares
    u = np.asarray(x, dtype=np.float64) / tile
    v = np.asarray(y, dtype=np.float64) / tile
    a = u - v / np.sqrt(3.0)
    b = v * 2.0 / np.sqrt(3.0)
    ia, ib = np.floor(a), np.floor(b)
    fa, fb = a - ia, b - ib
    fc = 1.0 - fa - fb
    lower = fc > 0  # the triangle (0,0), (1,0), (0,1) of the cell, else (1,1), (0,1), (1,0)
    base = np.stack([ia, ib], -1).astype(np.int64)
    off_lo = np.array([[0, 0], [1, 0], [0, 1]])
    off_hi = np.array([[1, 1], [0, 1], [1, 0]])
    verts = base[..., None, :] + np.where(lower[..., None, None], off_lo, off_hi)
    w = np.where(lower[..., None], np.stack([fc, fa, fb], -1), np.stack([-fc, 1.0 - fa, 1.0 - fb], -1))
    return verts, np.clip(w, 0.0, 1.0)


def _vertex_offsets(verts, shape, seed):
    """Random integer offsets (..., 2) (rows, columns) of lattice vertices: a hash of (seed, i, j)."""
    h = (verts[..., 0].astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
         ^ verts[..., 1].astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
         ^ np.uint64(int(seed) & 0xFFFFFFFF) * np.uint64(0x165667B19E3779F9))
    with np.errstate(over="ignore"):
        for _ in range(2):  # SplitMix64's finaliser
            h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            h = h ^ (h >> np.uint64(31))
    H, W = shape
    return np.stack([(h % np.uint64(H)).astype(np.int64), ((h >> np.uint64(32)) % np.uint64(W)).astype(np.int64)], -1)


def gaussianize(values, valid):
    """Map each channel to a standard normal by its empirical distribution over the valid texels.

    Parameters
    ----------
    values : ndarray (N, C)   channel values.
    valid : ndarray (N,) bool

    Returns
    -------
    g : ndarray (N, C)   standard-normal scores (the valid texels' ranks; invalid texels 0).
    table : ndarray (K, C)   the sorted valid values, for :func:`degaussianize`.
    """
    from scipy.special import ndtri  # deferred: scipy.special only when a texture is tiled

    v = np.asarray(values, dtype=np.float64)
    good = v[valid]
    K = len(good)
    order = np.argsort(good, axis=0, kind="stable")
    ranks = np.empty_like(order)
    np.put_along_axis(ranks, order, np.arange(K)[:, None].repeat(v.shape[1], 1), 0)
    g = np.zeros_like(v)
    g[valid] = ndtri((ranks + 0.5) / K)
    return g, np.sort(good, axis=0)


def degaussianize(g, table):
    """Inverse of :func:`gaussianize`: standard-normal scores (N, C) back to values by the table's quantiles."""
    from scipy.special import ndtr  # deferred, as in gaussianize

    K = len(table)
    pos = np.clip(ndtr(np.asarray(g, dtype=np.float64)) * K - 0.5, 0.0, K - 1.0)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, K - 1)
    f = pos - lo
    cols = np.arange(table.shape[1])
    return table[lo, cols] * (1.0 - f) + table[hi, cols] * f


def tile_texture(params, shape, seed=0, tile=None):
    """A texture of ``shape`` texels synthesised from ``params`` without a visible period.

    Parameters
    ----------
    params : dict   a fitted texture: ``kd``, ``ks`` (H, W, 3), ``basis`` (H, W, 4), ``sigma``
        (H, W, 2); optionally ``valid``, ``psnr`` (H, W) and the light-transport channels
        ``masking``, ``multiscatter``, ``lobe2`` (H, W) (blended), ``terms`` (the read with the
        largest weight). At least 2 x 2 texels, at least one of them valid.
    shape : (int, int)   output (rows, columns).
    seed : int   the grid's random offsets (the same seed gives the same offsets for every state).
    tile : float, optional   the triangle grid's cell, texels (default a third of the input's
        smaller side, at least 2): larger cells keep more of the input's structure in one piece,
        smaller ones hide its period better.

    Returns
    -------
    dict of float32 arrays (rows, columns, ...): ``kd``, ``ks``, ``basis``, ``sigma``, ``valid``,
    ``psnr`` (where the input has it), the light-transport channels the input has, and the count
    of invalid output texels under ``"_invalid"`` (int).
    """
    H, W = np.asarray(params["basis"]).shape[:2]
    if H < 2 or W < 2:
        raise ValueError(f"tile_texture: the texture is {W} x {H} texels; tiling needs at least 2 x 2")
    rows, cols = (int(shape[0]), int(shape[1]))
    if rows < 1 or cols < 1:
        raise ValueError(f"tile_texture: output size must be positive, got {cols} x {rows}")
    check_params(params, where="tile_texture", require=("kd", "ks", "basis", "sigma"), valid_only=True,
                 unit_basis=False, grid=True)
    ok = np.ones((H, W), bool) if "valid" not in params else np.asarray(params["valid"]).reshape(H, W) != 0
    if not ok.any():
        raise ValueError("tile_texture: the texture has no valid texel")
    tile = float(max(2.0, min(H, W) / 3.0) if tile is None else tile)
    if not tile > 0:
        raise ValueError(f"tile_texture: tile must be positive, got {tile}")
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float64)
    verts, w = triangle_grid(xx + 0.5, yy + 0.5, tile)
    off = _vertex_offsets(verts, (H, W), seed)
    src_r = (yy.astype(np.int64)[..., None] + off[..., 0]) % H  # (rows, cols, 3)
    src_c = (xx.astype(np.int64)[..., None] + off[..., 1]) % W
    flat = src_r * W + src_c
    okf = ok.ravel()
    w = np.where(okf[flat], w, 0.0)
    total = w.sum(-1, keepdims=True)
    out_ok = total[..., 0] > 0
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 0.0)
    dominant = np.take_along_axis(flat, np.argmax(w, -1)[..., None], -1)[..., 0]
    gw = w / np.sqrt(np.maximum(np.sum(w * w, -1, keepdims=True), 1e-300))  # variance-preserving
    out = {}
    for key in _SCALAR:
        if key not in params:
            continue
        v = np.asarray(params[key], dtype=np.float64).reshape(H * W, -1)
        g, table = gaussianize(v, okf)
        blended = np.einsum("rck,rckn->rcn", gw, g[flat])
        out[key] = degaussianize(blended.reshape(-1, v.shape[1]), table).reshape(rows, cols, -1)
        if np.asarray(params[key]).ndim == 2:
            out[key] = out[key][..., 0]
    S = sggx_matrices(np.asarray(params["basis"]).reshape(-1, 4), np.asarray(params["sigma"]).reshape(-1, 2))
    lobe = w * np.maximum(luminance(np.asarray(params["ks"], dtype=np.float64).reshape(-1, 3))[flat], 1e-6)
    Sm = np.einsum("rck,rckij->rcij", lobe, S[flat])
    q_dom = np.asarray(params["basis"], dtype=np.float64).reshape(-1, 4)[dominant]
    t_dom = quat_to_matrix(q_dom)[..., :, 0]
    basis, sigma = sggx_decompose(np.where(out_ok[..., None, None], Sm, np.eye(3)), t_ref=t_dom, q_ref=q_dom)
    out["basis"], out["sigma"] = basis, sigma
    for key in ("psnr", "terms"):
        if key in params:
            out[key] = np.asarray(params[key], dtype=np.float64).ravel()[dominant]
    out["valid"] = out_ok.astype(np.float64)
    bad = ~out_ok
    for key, value in _FALLBACK.items():
        out[key][bad] = value
    for key in ("masking", "multiscatter", "lobe2"):
        if key in out:
            out[key][bad] = 0.0
    res = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in out.items()}
    res["_invalid"] = int(bad.sum())
    return res


def period_correlation(image, period):
    """Correlation of ``image`` (rows, cols) with itself shifted by ``period`` (rows, cols) texels.

    1 for a texture that repeats with that period; near 0 where nothing repeats. The measure of a
    visible grid that :func:`tile_texture`'s tests and ``benchmarks/bench_tiling.py`` report.
    """
    a = np.asarray(image, dtype=np.float64)
    pr, pc = (int(period[0]), int(period[1]))
    x, y = a[: a.shape[0] - pr, : a.shape[1] - pc], a[pr:, pc:]
    x, y = x - x.mean(), y - y.mean()
    d = np.sqrt(np.sum(x * x) * np.sum(y * y))
    return float(np.sum(x * y) / d) if d > 0 else float("nan")
