"""Initial guess from the NDF map: axes (eq. 9-11), standard deviations (eq. 12), albedos.

* eq. 9: ``w_z = argmax D_BTF(m)`` over the map cells, refined by the D-weighted mean
  direction of the 3 x 3 cells around the peak (sub-cell accuracy);
* eq. 10, read with the paper's "PCA on the NDF": ``w_x`` maximises ``m^T T m`` over the
  unit ``m`` perpendicular to ``w_z``, ``T = integral m m^T D_BTF(m) dm``. (The literal
  argmax of D_BTF on that great circle looks only at the horizon, where the dome has no
  data; it chose the tangent at random in our synthetic tests.)
* eq. 11: ``w_y = w_z x w_x`` -- the paper writes ``w_x x w_z``, which is the same axis with
  the opposite sign; we take the sign that makes ``[w_x w_y w_z]`` a proper rotation;
* eq. 12: ``S_v = integral |M^T m| D_BTF(m) dm`` over the hemisphere (solid-angle weighted
  cells); since D(m) = D(-m) this is the SGGX projected area ``sigma(axis)`` for a true
  SGGX D; the scale is fixed by dividing by the ``w_z`` component: ``sigma = (S_x, S_y)/S_z``.
* ks, kd: non-negative linear least squares per channel given that geometry
  (:func:`linear_albedo`).
A texel whose map is all zero (no data) gets the identity basis and sigma (1, 1).
"""

from __future__ import annotations

import numpy as np

from ..model import matrix_to_quat, normalize
from . import solve
from .core import _state_from_init, validate_pairs
from .ndf import cell_solid_angle, map_directions
from .pairs import read_pairs, row_chunks

__all__ = ["axes_from_ndf", "linear_albedo", "initial_guess"]


def axes_from_ndf(ndf):
    """Eq. 9-12 on parabolic maps ``(N, R, R)`` -> ``basis`` (N, 4), ``sigma`` (N, 2)."""
    ndf = np.asarray(ndf, dtype=np.float64)
    N, R, _ = ndf.shape
    m, inside = map_directions(R)
    flat = np.where(inside, ndf, -np.inf).reshape(N, -1)
    k = np.argmax(flat, axis=1)
    i, j = np.divmod(k, R)
    # eq. 9 refined: weighted mean of the 3x3 neighbourhood
    wz = np.zeros((N, 3))
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            ii = np.clip(i + di, 0, R - 1)
            jj = np.clip(j + dj, 0, R - 1)
            wgt = np.where(inside[ii, jj], ndf[np.arange(N), ii, jj], 0.0)
            wz += np.maximum(wgt, 0)[:, None] * m[ii, jj]
    wz = normalize(np.where(np.linalg.norm(wz, axis=1, keepdims=True) > 0, wz, [0, 0, 1.0]))
    # eq. 10 by PCA: the direction perpendicular to w_z that maximises m^T T m, with
    # T = integral m m^T D_BTF(m) dm the second-moment (PCA) matrix of the map -- the
    # top eigenvector of T restricted to the plane perpendicular to w_z
    dw = cell_solid_angle(R)
    Dm = np.maximum(ndf, 0) * dw
    mf = m.reshape(-1, 3)
    Dmf = Dm.reshape(N, -1)
    # einsum, not a BLAS matrix product: gemm's blocking depends on the number of rows,
    # so a texel's result would depend on the tile it is fitted in (last bits, amplified
    # by the non-linear fit); einsum reduces each texel's row in a fixed order.
    T = np.einsum("np,pk->nk", Dmf, (mf[:, :, None] * mf[:, None, :]).reshape(-1, 9)).reshape(N, 3, 3)
    Pz = np.eye(3)[None] - wz[:, :, None] * wz[:, None, :]
    lam, V = np.linalg.eigh(Pz @ T @ Pz)
    wx = V[:, :, -1]
    degenerate = ~(lam[:, -1] > lam[:, -2] * (1 + 1e-9))  # guard: isotropic in-plane lobe
    e1 = normalize(np.cross(wz, np.where(np.abs(wz[:, 2:3]) < 0.9, [0, 0, 1.0], [1.0, 0, 0])))
    wx = np.where(degenerate[:, None], e1, wx)
    wx = normalize(wx - np.sum(wx * wz, 1, keepdims=True) * wz)
    wy = np.cross(wz, wx)  # eq. 11 with the sign of a proper rotation
    M = np.stack([wx, wy, wz], axis=-1)  # columns t, b, n
    # eq. 12
    Sv = np.empty((N, 3))
    for c0 in range(0, N, 256):  # chunks bound the (chunk, R*R, 3) temporaries
        sl = slice(c0, c0 + 256)
        proj = np.abs(mf[None] @ M[sl])  # |axis . m| per cell
        Sv[sl] = (Dmf[sl, None, :] @ proj)[:, 0]
    empty = ~(Sv[:, 2] > 0)
    sigma = Sv[:, :2] / np.where(empty, 1.0, Sv[:, 2])[:, None]
    sigma[empty] = 1.0
    M[empty] = np.eye(3)
    return matrix_to_quat(M), sigma


def linear_albedo(wi, wo, values, basis, sigma):
    """ks, kd >= 0 per channel by linear least squares for a fixed geometry.

    ``wi, wo`` (N, P, 3), ``values`` (N, P, C) measured ``f cos_i``; model
    ``(ks spec + kd/pi) cos_i``; ``basis`` (N, 4), ``sigma`` (N, 2). Returns ``ks, kd``
    (N, C). Texels with non-finite data get 0 (no crash).
    """
    wi = np.asarray(wi)
    wo = np.asarray(wo)
    values = np.asarray(values)
    N, P, C = values.shape
    ok = validate_pairs(wi, wo, values)
    x = _state_from_init({"basis": basis, "sigma": sigma}, N)
    ks = np.zeros((N, C))
    kd = np.zeros((N, C))
    solve.albedo_batch(wi, wo, values, x, ok, ks, kd)
    return ks, kd


def initial_guess(ndf_maps, btf, x0, y0, w, h, options, pairs=None):
    """Initial parameters of a block from its NDF maps and the BTF's pairs.

    Parameters
    ----------
    ndf_maps : ndarray (h, w, R, R)   from :func:`pilefit.fit.estimate_ndf`
    btf : pilefit.btf.BTF or None (then ``pairs`` is required)
    x0, y0, w, h : int   the block
    options : dict   resolved options (``n_pairs``, ``seed`` for the pairs)
    pairs : tuple (wi, wo, values) of (h, w, P, ...) arrays, optional (read from ``btf``)

    Returns
    -------
    params dict of (h, w, ...) arrays: basis, sigma, ks, kd.
    """
    ndf_maps = np.asarray(ndf_maps)
    if ndf_maps.shape[:2] != (h, w):
        raise ValueError(f"ndf_maps has shape {ndf_maps.shape}, expected ({h}, {w}, R, R)")
    basis, sigma = axes_from_ndf(ndf_maps.reshape(h * w, *ndf_maps.shape[2:]))
    ks = np.zeros((h * w, 3))
    kd = np.zeros((h * w, 3))
    for (r0, hh) in row_chunks(w, h, options["chunk_texels"]):
        sl = slice(r0 * w, (r0 + hh) * w)
        if pairs is None:  # chunks of rows bound the memory
            wi, wo, vals = read_pairs(btf, x0, y0 + r0, w, hh, options)
        else:
            wi, wo, vals = (np.asarray(a)[r0:r0 + hh].reshape(hh * w, *np.shape(a)[2:]) for a in pairs)
        ks[sl], kd[sl] = linear_albedo(wi, wo, vals, basis[sl], sigma[sl])
    return {"basis": basis.reshape(h, w, 4), "sigma": sigma.reshape(h, w, 2),
            "ks": ks.reshape(h, w, -1), "kd": kd.reshape(h, w, -1)}
