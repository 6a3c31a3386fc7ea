"""Level-of-detail pyramids of fitted SVBRDF textures that filter the SGGX lobe correctly.

A texel of level ``l`` covers the ``2^l x 2^l`` block of level-0 texels ``[i 2^l, (i+1) 2^l) x
[j 2^l, (j+1) 2^l)`` (its *footprint*), clipped to the texture. :func:`build_pyramid` computes
every level from sums over that footprint (each level from the previous level's *sums*, not its
rounded parameters), so a level is the exact box average of level 0, also where an odd size
leaves a parent with fewer children.

What is averaged, and how (Heitz et al. 2015: a mixture of SGGX lobes is represented by the
average of their matrices ``S``):

* ``S = R diag(sx^2, sy^2, 1) R^T`` of each valid level-0 texel, scaled to unit determinant
  (:data:`S_SCALE`; eq. 5 does not see the scale of ``S``, the average does: the scale is the
  weight of the texel's lobe in the mixture) and weighted by the luminance of its ``ks`` (the
  lobe's share of the specular light; a diffuse-only texel, ``ks = 0``, adds nothing to the
  lobe), is averaged over the footprint; the mean is decomposed back into basis and sigmas in
  the texture's canonical form (:func:`sggx_decompose`: ``n`` the eigenvector nearest ``+z``
  with ``n.z >= 0``, the scale fixed by ``sigma_z = 1``, ``sx <= sy``, ``t`` oriented along the
  footprint's mean tangent and the quaternion's sign along the footprint's mean quaternion,
  as the field's orientation of :mod:`pilefit.post` does).
* ``ks``, ``kd`` and the light-transport weights ``masking``, ``multiscatter``, ``lobe2`` are
  averaged linearly over the valid texels of the footprint (the second lobe's ``sigma2``
  follows the averaged ``sigma``, as in brushing); ``terms`` is the OR of the masks of the
  valid texels.
* Validity: a texel is used where ``valid != 0`` (all texels when the set has no ``valid``)
  and its parameters are finite; a parent with no valid texel in its footprint is invalid
  (``valid = 0``) and holds the documented fallback ``kd = ks = 0``, identity basis,
  ``sigma = (1, 1)`` (and 0 for the term channels).
* The fit's diagnostics (``psnr``, ``rmse``, standard errors, ...) describe a fit, not a
  filtered texel: the levels above 0 do not carry them.

The naive alternative a real-time engine would use (average the quaternions, sign-aligned to
the first valid child and normalised, and the sigmas, level by level from the previous one) is
:func:`build_pyramid` with ``method="naive"``; ``benchmarks/bench_pyramid.py`` measures both
against the supersampled reference (``docs/textures.md``, section *Level of detail*) with
:mod:`pilefit.lod_measure`.

Every function is a pure function on arrays (NumPy only; the refit of each level to its footprint,
which calls the fit's solver, is :mod:`pilefit.lod_fit`).
"""

from __future__ import annotations

import numpy as np

from .model import luminance
from .params import check_params
from .rotations import matrix_to_quat, quat_to_matrix

__all__ = ["S_SCALE", "level_shapes", "sggx_matrices", "sggx_decompose", "build_pyramid", "footprint_mean",
           "level_offsets", "trilinear_taps", "screen_lod"]

#: The scale of ``S`` before averaging: ``"det"`` (unit determinant, the same ellipsoid volume for
#: every lobe; measured in ``benchmarks/bench_pyramid.py --variants``, levels 1-4: unit trace within
#: 1.4 dB, mostly below; the stored scale ``sigma_z = 1`` 0.7-3.8 dB below; docs/textures.md).
S_SCALE = "det"

#: Keys of a pyramid level besides the model (:data:`pilefit.params.MODEL_KEYS`).
_LINEAR_TERMS = ("masking", "multiscatter", "lobe2")


def level_shapes(shape):
    """The texel shapes of every level of a pyramid over a texture of shape ``(H, W)``.

    Each level halves both sides, rounding up (``ceil(n / 2)``; a side of 1 stays 1, as in
    OpenGL mipmaps), down to ``(1, 1)``.

    Parameters
    ----------
    shape : (int, int)   ``(H, W)``, both >= 1.

    Returns
    -------
    list of (int, int), level 0 first: ``(H, W)`` alone for a 1 x 1 texture; a 1 x N texture
    halves N only.
    """
    h, w = (int(v) for v in shape)
    if h < 1 or w < 1:
        raise ValueError(f"a pyramid needs a texture of at least 1 x 1 texels, got {h} x {w}")
    out = [(h, w)]
    while h > 1 or w > 1:
        h, w = (h + 1) // 2, (w + 1) // 2
        out.append((h, w))
    return out


def sggx_matrices(basis, sigma, scale=S_SCALE):
    """The SGGX matrices ``S = R diag(sx^2, sy^2, 1) R^T`` of texels, rescaled for averaging.

    Parameters
    ----------
    basis : array_like (..., 4)   quaternions ``(x, y, z, w)`` (normalised here)
    sigma : array_like (..., 2)   standard deviations along ``t``, ``b`` (> 0)
    scale : {"det", "trace", "unit_n"}
        ``"det"``: ``det S = 1`` (the default, :data:`S_SCALE`); ``"trace"``: ``trace S = 1``;
        ``"unit_n"``: as stored (``sigma_z = 1``).

    Returns
    -------
    S : ndarray (..., 3, 3) float64, symmetric positive definite, dimensionless.
    """
    R = quat_to_matrix(np.asarray(basis, dtype=np.float64))
    s = np.asarray(sigma, dtype=np.float64)
    lam = np.concatenate([s * s, np.ones(s.shape[:-1] + (1,))], -1)
    if scale == "trace":
        lam = lam / np.sum(lam, -1, keepdims=True)
    elif scale == "det":
        lam = lam / np.cbrt(np.prod(lam, -1, keepdims=True))
    elif scale != "unit_n":
        raise ValueError(f"unknown scale of S {scale!r} (det, trace, unit_n)")
    return np.einsum("...ik,...k,...jk->...ij", R, lam, R)


def sggx_decompose(S, t_ref=None, q_ref=None):
    """Basis and sigmas of SGGX matrices in the texture's canonical form.

    The eigenvector of ``S`` nearest ``+z`` (largest ``|z|``) is ``n``, turned to ``n.z >= 0``;
    the scale is fixed by its eigenvalue (``sigma_z = 1``); of the two others ``t`` has the
    smaller eigenvalue (``sx <= sy``), pointing along ``t_ref`` where given (``t . t_ref >= 0``),
    and ``b = n x t`` (a proper rotation). The quaternion's sign follows ``q_ref`` where given
    (``q . q_ref >= 0``), else ``w >= 0``. So ``S`` is reproduced up to scale and the result
    passes :func:`pilefit.post.is_canonical`.

    Parameters
    ----------
    S : array_like (..., 3, 3)   symmetric positive definite
    t_ref : array_like (..., 3), optional
    q_ref : array_like (..., 4), optional

    Returns
    -------
    basis : ndarray (..., 4) float64 unit quaternions ``(x, y, z, w)`` of ``[t b n]``
    sigma : ndarray (..., 2) float64, ``sqrt(lambda_t / lambda_n)``, ``sqrt(lambda_b / lambda_n)``

    Guard: eigenvalues are clamped at ``1e-30`` times the largest (a degenerate ``S`` gives a
    tiny positive sigma, never 0 or NaN).
    """
    S = np.asarray(S, dtype=np.float64)
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    lam, V = np.linalg.eigh(S)  # ascending eigenvalues, eigenvectors as columns
    lam = np.maximum(lam, 1e-30 * np.max(np.abs(lam), -1, keepdims=True) + 1e-300)
    k = np.argmax(np.abs(V[..., 2, :]), -1)  # the axis nearest +z carries sigma_z = 1
    others = np.array([[1, 2], [0, 2], [0, 1]])[k]  # ascending: t has the smaller eigenvalue
    take = lambda idx: np.take_along_axis(V, idx[..., None, :], -1)  # noqa: E731
    n = take(k[..., None])[..., 0]
    tb = take(others)
    t = tb[..., 0]
    lam_n = np.take_along_axis(lam, k[..., None], -1)[..., 0]
    lam_tb = np.take_along_axis(lam, others, -1)
    n = n * np.where(n[..., 2:3] < 0, -1.0, 1.0)
    if t_ref is not None:
        t = t * np.where(np.sum(t * np.asarray(t_ref, dtype=np.float64), -1, keepdims=True) < 0, -1.0, 1.0)
    b = np.cross(n, t)
    q = matrix_to_quat(np.stack([t, b, n], -1))
    if q_ref is not None:
        q = q * np.where(np.sum(q * np.asarray(q_ref, dtype=np.float64), -1, keepdims=True) < 0, -1.0, 1.0)
    sigma = np.sqrt(lam_tb / lam_n[..., None])
    return q, sigma


def _usable(params, shape):
    """Boolean (H, W): ``valid != 0`` (all when absent) and finite model parameters."""
    ok = np.ones(shape, dtype=bool)
    if "valid" in params:
        ok &= np.asarray(params["valid"]).reshape(shape) != 0
    for key in ("kd", "ks", "basis", "sigma"):
        a = np.asarray(params[key], dtype=np.float64)
        ok &= np.all(np.isfinite(a), -1)
    ok &= np.all(np.asarray(params["sigma"], dtype=np.float64) > 0, -1)
    ok &= np.linalg.norm(np.asarray(params["basis"], dtype=np.float64), axis=-1) > 0
    return ok


def _box_sum(a, shape):
    """Sum ``a`` (H, W, ...) over 2 x 2 blocks into ``shape`` (ceil(H/2), ceil(W/2)); odd sides padded with 0."""
    h, w = a.shape[:2]
    H2, W2 = shape
    if (h, w) != (2 * H2, 2 * W2):
        pad = [(0, 2 * H2 - h), (0, 2 * W2 - w)] + [(0, 0)] * (a.ndim - 2)
        a = np.pad(a, pad)
    return a.reshape((H2, 2, W2, 2) + a.shape[2:]).sum(axis=(1, 3))


def _box_or(a, shape):
    """Bitwise OR of whole numbers ``a`` (H, W) over 2 x 2 blocks (odd sides padded with 0)."""
    h, w = a.shape
    H2, W2 = shape
    a = np.pad(a, [(0, 2 * H2 - h), (0, 2 * W2 - w)])
    b = a.reshape(H2, 2, W2, 2)
    return b[:, 0, :, 0] | b[:, 0, :, 1] | b[:, 1, :, 0] | b[:, 1, :, 1]


def _level0(params, shape, ok):
    """The model keys of level 0 as given, plus ``valid`` (float32 0 / 1)."""
    out = {k: np.asarray(params[k]) for k in ("kd", "ks", "basis", "sigma")}
    for k in _LINEAR_TERMS + ("terms",):
        if k in params:
            out[k] = np.asarray(params[k])
    out["valid"] = ok.astype(np.float32)
    return out


def _fallback(level, ok, dtype):
    """The documented fallback at the invalid texels of a level dict (in place)."""
    bad = ~ok
    level["kd"][bad] = 0
    level["ks"][bad] = 0
    level["basis"][bad] = (0, 0, 0, 1)
    level["sigma"][bad] = 1
    for k in _LINEAR_TERMS + ("terms",):
        if k in level:
            level[k][bad] = 0
    level["valid"] = ok.astype(np.float32)
    for k in list(level):
        level[k] = level[k].astype(dtype, copy=False)
    return level


def build_pyramid(params, levels=None, method="sggx", scale=S_SCALE, weight="ks"):
    """The level-of-detail pyramid of a texture: level 0 and its successive 2 x 2 box reductions.

    Parameters
    ----------
    params : dict
        A texture's params (``pilefit.textures.read_texture``): ``kd``, ``ks`` (H, W, 3),
        ``basis`` (H, W, 4), ``sigma`` (H, W, 2); optional ``valid`` (H, W) and the
        light-transport channels ``masking``, ``multiscatter``, ``lobe2``, ``terms`` (H, W).
        Other keys are ignored.
    levels : int, optional
        The most levels above 0 to build (default: down to 1 x 1, :func:`level_shapes`).
    method : {"sggx", "naive"}
        ``"sggx"`` (default): the SGGX-correct filtering of the module docstring, every level
        the exact box average of level 0 over its footprint (:func:`pilefit.lod_fit.fitted_pyramid`
        then refits each texel's lobe to its footprint). ``"naive"``: each level from the
        previous one, quaternions sign-aligned to the first valid child, averaged and
        normalised, sigmas averaged (the baseline of ``benchmarks/bench_pyramid.py``).
    scale : {"det", "trace", "unit_n"}
        The scale of each texel's ``S`` before averaging (:func:`sggx_matrices`; ``"sggx"`` only).
    weight : {"ks", "uniform"}
        The weight of each texel's ``S`` in the mean: the luminance of its ``ks`` (default) or
        1 (``"sggx"`` only).

    Returns
    -------
    list of dict, level 0 first, shapes :func:`level_shapes`: each with ``kd``, ``ks``
    (h, w, 3), ``basis`` (h, w, 4), ``sigma`` (h, w, 2), ``valid`` (h, w) and the term
    channels the input has, in the input's float type (float32 for float32 textures). Level 0
    holds the input arrays themselves (``valid`` added: 1 where usable, see the module
    docstring). A 1 x 1 texture gives ``[level 0]``; a 1 x N texture halves N down to 1 x 1.

    Raises
    ------
    ValueError
        If a model key is missing, of the wrong component count or not on an ``(H, W)`` grid
        (:func:`pilefit.params.check_params`), or ``method`` is unknown.
    """
    if method not in ("sggx", "naive"):
        raise ValueError(f"unknown pyramid method {method!r} (sggx, naive)")
    shape = check_params(params, where="pyramid input", valid_only=True, unit_basis=False, grid=True)
    shapes = level_shapes(shape)
    if levels is not None:
        shapes = shapes[:int(levels) + 1]
    dtype = np.result_type(np.asarray(params["sigma"]).dtype, np.float32)
    ok = _usable(params, shape)
    pyramid = [_level0(params, shape, ok)]
    if len(shapes) == 1:
        return pyramid
    if method == "naive":
        return _naive(pyramid, shapes, dtype)
    terms = [k for k in _LINEAR_TERMS if k in params]
    w = ok.astype(np.float64)
    q = np.where(ok[..., None], np.asarray(params["basis"], dtype=np.float64), (0, 0, 0, 1))
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    s = np.where(ok[..., None], np.asarray(params["sigma"], dtype=np.float64), 1.0)
    ks = np.where(ok[..., None], np.asarray(params["ks"], dtype=np.float64), 0.0)
    kd = np.where(ok[..., None], np.asarray(params["kd"], dtype=np.float64), 0.0)
    # lobe weight: luminance of ks (a lobe without specular light has no say in the mixture);
    # where a whole footprint has ks = 0 the lobes count equally (aS below)
    if weight not in ("ks", "uniform"):
        raise ValueError(f"unknown weight of S {weight!r} (ks, uniform)")
    a = w * np.maximum(luminance(ks), 0.0) if weight == "ks" else w
    S = sggx_matrices(q, s, scale)
    R = quat_to_matrix(q)
    sums = {
        "w": w, "a": a,
        "aS": a[..., None, None] * S, "wS": w[..., None, None] * S,
        "t": w[..., None] * R[..., :, 0], "q": w[..., None] * q,
        "ks": w[..., None] * ks, "kd": w[..., None] * kd,
    }
    for k in terms:
        sums[k] = w * np.where(ok, np.asarray(params[k], dtype=np.float64), 0.0)
    bits = (np.where(ok, np.asarray(params["terms"]), 0).astype(np.int64) if "terms" in params else None)
    for shp in shapes[1:]:
        sums = {k: _box_sum(v, shp) for k, v in sums.items()}
        n = sums["w"]
        okl = n > 0
        nz = np.where(okl, n, 1.0)
        use_a = sums["a"] > 0
        Sm = np.where(use_a[..., None, None], sums["aS"] / np.where(use_a, sums["a"], 1.0)[..., None, None],
                      sums["wS"] / nz[..., None, None])
        Sm = np.where(okl[..., None, None], Sm, np.eye(3))
        basis, sigma = sggx_decompose(Sm, t_ref=sums["t"], q_ref=sums["q"])
        level = {"kd": sums["kd"] / nz[..., None], "ks": sums["ks"] / nz[..., None], "basis": basis,
                 "sigma": sigma}
        for k in terms:
            level[k] = sums[k] / nz
        if bits is not None:
            bits = _box_or(bits, shp)
            level["terms"] = bits.astype(np.float64)
        pyramid.append(_fallback(level, okl, dtype))
    return pyramid


def _naive(pyramid, shapes, dtype):
    """:func:`build_pyramid` with ``method="naive"``: each level the 2 x 2 mean of the previous one."""
    prev = {k: np.asarray(v, dtype=np.float64) for k, v in pyramid[0].items()}
    okp = prev["valid"] > 0
    prev["basis"] = np.where(okp[..., None], prev["basis"], (0, 0, 0, 1))
    for shp in shapes[1:]:
        h, w = prev["valid"].shape
        H2, W2 = shp
        pad = lambda a: np.pad(a, [(0, 2 * H2 - h), (0, 2 * W2 - w)] + [(0, 0)] * (a.ndim - 2))  # noqa: E731
        blocks = lambda a: pad(a).reshape((H2, 2, W2, 2) + a.shape[2:]).swapaxes(1, 2).reshape(  # noqa: E731
            (H2, W2, 4) + a.shape[2:])
        wv = blocks(okp.astype(np.float64))  # (H2, W2, 4)
        n = wv.sum(-1)
        okl = n > 0
        nz = np.where(okl, n, 1.0)
        q = blocks(prev["basis"])
        first = np.argmax(wv > 0, -1)
        qref = np.take_along_axis(q, first[..., None, None], -2)
        q = q * np.where(np.sum(q * qref, -1, keepdims=True) < 0, -1.0, 1.0)
        qm = np.sum(wv[..., None] * q, -2)
        norm = np.linalg.norm(qm, axis=-1, keepdims=True)
        qm = np.where(norm > 0, qm / np.where(norm > 0, norm, 1.0), (0, 0, 0, 1))
        level = {"basis": qm}
        for k in prev:
            if k not in ("basis", "valid"):
                v = blocks(prev[k])
                ww = wv if v.ndim == 3 else wv[..., None]
                level[k] = np.sum(ww * v, 2) / (nz if v.ndim == 3 else nz[..., None])
        if "terms" in level:
            level["terms"] = _box_or(np.where(okp, prev["terms"], 0).astype(np.int64), shp).astype(np.float64)
        level = _fallback(level, okl, dtype)
        pyramid.append(level)
        prev = {k: np.asarray(v, dtype=np.float64) for k, v in level.items()}
        okp = okl
    return pyramid


def footprint_mean(values, valid, level):
    """Mean of per-texel level-0 values over the valid texels of each level-``level`` footprint.

    The supersampled reference a pyramid level is measured against.

    Parameters
    ----------
    values : array_like (H, W, ...)   any per-texel quantity (e.g. BRDF values per pair)
    valid : array_like (H, W) bool
    level : int >= 0

    Returns
    -------
    mean : ndarray (h, w, ...) float64 (0 where a footprint has no valid texel),
    count : ndarray (h, w) int, the valid texels of each footprint.
    """
    v = np.asarray(values, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool)
    wv = ok.astype(np.float64)
    acc = np.where(ok.reshape(ok.shape + (1,) * (v.ndim - 2)), v, 0.0)
    for shp in level_shapes(ok.shape)[1:int(level) + 1]:
        acc = _box_sum(acc, shp)
        wv = _box_sum(wv, shp)
    nz = np.where(wv > 0, wv, 1.0)
    return acc / nz.reshape(nz.shape + (1,) * (v.ndim - 2)), wv.astype(np.int64)


# --------------------------------------------------------------------------- texture lookup


def level_offsets(shapes):
    """Where each level starts in the levels' texels concatenated row by row, level 0 first, (L + 1,) int."""
    sizes = [h * w for h, w in shapes]
    return np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)


def _bilinear(shapes, lvl, x, y, wrap):
    """The 4 bilinear taps of level ``lvl`` (N,) at level-0 coordinates ``x, y``: (idx (N, 4), w (N, 4))."""
    sh = np.asarray(shapes, dtype=np.int64)
    h, w = sh[lvl, 0], sh[lvl, 1]
    s = np.exp2(lvl.astype(np.float64))
    xl, yl = x / s - 0.5, y / s - 0.5  # texel i of a level has its centre at i + 0.5
    c0, r0 = np.floor(xl), np.floor(yl)
    fx, fy = xl - c0, yl - r0
    c0, r0 = c0.astype(np.int64), r0.astype(np.int64)
    cols, rows = np.stack([c0, c0 + 1], -1), np.stack([r0, r0 + 1], -1)
    if wrap:
        cols, rows = cols % w[:, None], rows % h[:, None]
    else:
        cols, rows = np.clip(cols, 0, (w - 1)[:, None]), np.clip(rows, 0, (h - 1)[:, None])
    off = level_offsets(shapes)[lvl]
    idx = off[:, None, None] + rows[:, :, None] * w[:, None, None] + cols[:, None, :]
    wt = np.stack([1 - fy, fy], -1)[:, :, None] * np.stack([1 - fx, fx], -1)[:, None, :]
    return idx.reshape(-1, 4), wt.reshape(-1, 4)


def trilinear_taps(shapes, x, y, lod, wrap=False):
    """The 8 texels and weights of a trilinear lookup in a pyramid (bilinear in two levels, linear across).

    Parameters
    ----------
    shapes : list of (h, w)   the levels' shapes (:func:`level_shapes`)
    x, y : array_like (N,)
        Level-0 texel coordinates, column and row (texel ``(i, j)`` spans ``[j, j+1) x [i, i+1)``;
        a texel of level ``l`` spans ``2^l`` of them).
    lod : array_like (N,)
        Level of detail, ``log2`` of the pixel's footprint in level-0 texels; clamped to
        ``[0, L]`` (below 0: bilinear in level 0).
    wrap : bool
        Repeat the texture (sphere, meshes; exact where the level sides divide the level-0 sides,
        as for power-of-two textures); otherwise clamp at the edges (the plane).

    Returns
    -------
    idx : ndarray (N, 8) int64, texels of the levels concatenated (:func:`level_offsets`)
    w : ndarray (N, 8) float64, the weights, summing to 1 per row; a pixel at an integer ``lod``
        and a texel centre has weight exactly 1 on that texel and 0 on the others.
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    top = len(shapes) - 1
    lod = np.clip(np.nan_to_num(np.asarray(lod, dtype=np.float64).ravel(), nan=0.0), 0.0, top)
    l0 = np.minimum(np.floor(lod).astype(np.int64), top)
    l1 = np.minimum(l0 + 1, top)
    f = lod - l0
    i0, w0 = _bilinear(shapes, l0, x, y, wrap)
    i1, w1 = _bilinear(shapes, l1, x, y, wrap)
    return np.concatenate([i0, i1], 1), np.concatenate([w0 * (1 - f)[:, None], w1 * f[:, None]], 1)


def screen_lod(x, y, mask, period=None):
    """Level of detail per pixel from the image-space derivatives of the texel coordinates.

    ``rho = max(|d(x, y)/d column|, |d(x, y)/d row|)`` (the isotropic rule of OpenGL), from
    forward differences between neighbouring pixels inside ``mask`` (backward at the edge of the
    mask, none: 0), ``lod = log2(rho)``.

    Parameters
    ----------
    x, y : ndarray (h, w)   level-0 texel coordinates of each pixel (anything outside ``mask``)
    mask : ndarray (h, w) bool   the pixels that show the texture
    period : (float, float), optional
        The repeat of ``x`` and ``y`` in texels (a wrapped texture: differences are taken modulo it).

    Returns
    -------
    lod : ndarray (h, w) float64 (``-inf`` where no neighbour differs: the taps clamp it to 0).
    """
    mask = np.asarray(mask, dtype=bool)

    def diff(a, axis, per):
        a = np.where(mask, a, 0.0)
        d = np.zeros_like(a)
        m = np.zeros_like(mask)
        sl_a = [slice(None)] * 2
        sl_b = [slice(None)] * 2
        sl_a[axis], sl_b[axis] = slice(1, None), slice(None, -1)
        fwd = np.diff(a, axis=axis)
        both = mask[tuple(sl_a)] & mask[tuple(sl_b)]
        if per is not None:
            fwd = fwd - per * np.round(fwd / per)
        d[tuple(sl_b)] = np.where(both, fwd, 0.0)  # forward difference at the lower pixel
        m[tuple(sl_b)] = both
        back = np.zeros_like(a)
        back[tuple(sl_a)] = np.where(both, fwd, 0.0)
        mb = np.zeros_like(mask)
        mb[tuple(sl_a)] = both
        return np.where(m, d, np.where(mb, back, 0.0))

    px, py = (None, None) if period is None else period
    dxc, dyc = diff(x, 1, px), diff(y, 1, py)
    dxr, dyr = diff(x, 0, px), diff(y, 0, py)
    rho = np.maximum(np.hypot(dxc, dyc), np.hypot(dxr, dyr))
    with np.errstate(divide="ignore"):
        return np.log2(rho)
