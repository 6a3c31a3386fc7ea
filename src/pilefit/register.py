"""Parallax registration of a rectified BTF: estimate the pile's height field, resample the views.

A measured BTF is rectified against a reference plane: the texel at position ``x`` (columns,
rows) of view ``v`` shows the surface point ``X`` whose pile stands ``h(X)`` texels above the
plane, seen along the view direction ``w_o = (sin theta cos phi, sin theta sin phi, cos theta)``::

    x = X - h(X) t_v,        t_v = tan(theta_o) (cos phi_o, -sin phi_o)      (texels, col / row)

(:func:`view_shifts`; rows grow downward while the texture's y axis points up, hence the
minus sign). The paper's model (eq. 5) assumes ``h = 0``; with ``h != 0`` a texel's values in
the grazing views belong to its neighbours and the fit absorbs the mismatch into wrong
normals and lobes.

:func:`estimate_height` recovers ``h`` from cross-view consistency: for each candidate height
``z`` (a plane sweep), every view's light-averaged image is looked up at ``X - z t_v``
(bilinear) and the spread of the normalised images across the views is the cost of ``z`` at
``X``; the cost is averaged over a small Gaussian window, minimised per texel and refined to a
sub-step by a parabola. A least-squares plane ``offset + tilt . (X - centre)`` through the
confident texels is the global offset / tilt of the rectification plane; texels whose cost
curve is flat (no texture to register) take the plane's value. Model selection: unless the
heights lower the cost of ``z = 0`` (no parallax) by a clear share, the height is 0 and the
data are left as they are, so registration costs nothing where there is nothing to explain. :func:`register_block`
resamples every view of a block of values by a height map (the exact inverse of the model
above, bilinear), so that texel ``X`` holds the appearance of surface point ``X`` in every
view before the fit.

Pure functions on arrays; the pipeline's ``register`` stage (``scripts/register.py``) reads
and writes the files.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import gaussian_filter

from .parallax import RegistrationError, bilinear_taps, view_shifts

__all__ = ["view_shifts", "bilinear_taps", "sample_bilinear", "view_images", "estimate_height", "register_values",
           "register_block", "register_btf_file", "RegistrationError"]

def sample_bilinear(img, x, y, mode="nearest"):
    """Bilinear lookup of ``img`` (H, W, ...) at positions ``x, y`` (...) -> (..., img.shape[2:])."""
    img = np.asarray(img)
    H, W = img.shape[:2]
    idx, w = bilinear_taps(x, y, W, H, mode)
    flat = img.reshape(H * W, -1)
    out = np.einsum("...k,...kc->...c", w, flat[idx])
    return out.reshape(np.shape(x) + img.shape[2:])


def view_images(values):
    """One image per view: the mean over lights and channels, (V, h, w) float64.

    Parameters
    ----------
    values : (h, w, V, L, C) BTF values (any convention; e.g. :meth:`pilefit.btf.BTF.block`).
    """
    a = np.asarray(values)
    if a.ndim != 5:
        raise RegistrationError(f"values must be (h, w, V, L, C), got shape {a.shape}")
    img = a.mean(axis=(3, 4), dtype=np.float64)  # (h, w, V)
    img = np.where(np.isfinite(img), img, 0.0)
    return np.moveaxis(img, -1, 0)


def _check_height(height, shape):
    h = np.asarray(height, dtype=np.float64)
    if h.shape != tuple(shape):
        raise RegistrationError(f"height map must be {tuple(shape)}, got {h.shape}")
    if not np.all(np.isfinite(h)):
        raise RegistrationError("height map contains NaN or Inf")
    return h


def estimate_height(images, views, max_tan=2.0, z_range=(-1.0, 5.0), z_step=0.1, window=0.5,
                    mode="nearest", min_confidence=0.05, min_gain=0.3):
    """Per-texel height above the rectification plane from cross-view consistency.

    Parameters
    ----------
    images : (V, h, w) per-view images (:func:`view_images`) or (h, w, V, L, C) values.
    views : (V, 3) view directions.
    max_tan : float > 0   only views with ``tan(theta_o) <= max_tan`` vote (default 2: the
        Dome 1 rings up to 60 deg; grazing views change their appearance most).
    z_range : (zmin, zmax)   candidate heights, texels; ``z_step`` their spacing.
    window : float >= 0   Gaussian standard deviation (texels) of the cost aggregation.
    mode : ``'nearest'`` (measured data) or ``'wrap'`` (periodic images).
    min_confidence : float   texels whose relative cost contrast
        ``(median_z cost - min_z cost) / median_z cost`` is below this take the plane's height.
    min_gain : float   model selection: unless the best heights lower the cost of ``z = 0`` by at
        least this share (median over texels, ``gain``), the data show no parallax and the
        height is 0 everywhere (on clean synthetic data without parallax the gain is 0.12,
        with heights of 0.1-0.5 texels 0.60, with the default 0.5 texel offset 0.71).

    Returns
    -------
    dict
        ``height`` (h, w) float64, texels: plane + relative height (the map to register with);
        ``relative`` (h, w): ``height - plane``;
        ``offset`` float and ``tilt`` (2,) (texels of height per texel along columns, rows): the
        least-squares plane ``offset + tilt . ((col, row) - centre)`` through the confident texels;
        ``confidence`` (h, w) in [0, 1]; ``flat`` bool (no texture to register) and ``note``
        str (why the height is 0, or the plane where nothing could be registered);
        ``views_used`` int; ``gain`` float (see ``min_gain``).
        Always finite.
    """
    imgs = np.asarray(images)
    if imgs.ndim == 5:
        imgs = view_images(imgs)
    if imgs.ndim != 3:
        raise RegistrationError(f"images must be (V, h, w), got shape {imgs.shape}")
    t = view_shifts(views)
    V, H, W = imgs.shape
    if len(t) != V:
        raise RegistrationError(f"{V} view images but {len(t)} view directions")
    zmin, zmax = float(z_range[0]), float(z_range[1])
    if not (math.isfinite(zmin) and math.isfinite(zmax) and zmax > zmin):
        raise RegistrationError(f"z_range must be finite with zmax > zmin, got {z_range}")
    if not (z_step > 0 and math.isfinite(z_step)) or (zmax - zmin) / z_step > 10000:
        raise RegistrationError(f"z_step must be > 0 with at most 10000 candidates, got {z_step}")
    if not max_tan > 0:
        raise RegistrationError(f"max_tan must be > 0, got {max_tan}")
    imgs = np.where(np.isfinite(imgs), imgs, 0.0).astype(np.float64)
    tan = np.hypot(t[:, 0], t[:, 1])
    std = imgs.reshape(V, -1).std(axis=1)
    scale = np.abs(imgs).reshape(V, -1).max(axis=1)
    use = (np.asarray(views)[:, 2] > 0) & (tan <= max_tan) & (std > 1e-6 * np.maximum(scale, 1e-30)) & (std > 0)
    zero = np.zeros((H, W))
    flat_out = dict(height=zero, relative=zero.copy(), offset=0.0, tilt=np.zeros(2), confidence=zero.copy(),
                    flat=True, views_used=int(use.sum()), gain=0.0)
    if use.sum() < 2 or not np.any(tan[use] > 1e-9):
        return dict(flat_out, note="fewer than two textured views with tan(theta_o) <= max_tan (or none "
                                   "tilted): nothing to register, height set to 0")
    norm = (imgs[use] - imgs[use].reshape(use.sum(), -1).mean(1)[:, None, None]) / std[use][:, None, None]
    tu = t[use]
    zs = np.arange(zmin, zmax + 0.5 * z_step, z_step)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    flat_imgs = norm.reshape(len(tu), H * W)
    vi = np.arange(len(tu))[:, None, None, None] * (H * W)

    def cost_at(z):
        """Spread of the views looked up at X - z t_v, aggregated over the window, (H, W)."""
        idx, w = bilinear_taps(xx[None] - z * tu[:, 0, None, None], yy[None] - z * tu[:, 1, None, None],
                               W, H, mode)  # (Vu, H, W, 4)
        warped = np.einsum("vhwk,vhwk->vhw", w, flat_imgs.ravel()[idx + vi])
        c = warped.var(axis=0)
        return gaussian_filter(c, window, mode="wrap" if mode == "wrap" else "nearest") if window > 0 else c

    cost = np.stack([cost_at(z) for z in zs])
    k = np.argmin(cost, axis=0)
    kk = np.clip(k, 1, len(zs) - 2) if len(zs) >= 3 else k
    z = zs[k].copy()
    if len(zs) >= 3:  # parabola through the three costs around the minimum
        c0 = np.take_along_axis(cost, (kk - 1)[None], 0)[0]
        c1 = np.take_along_axis(cost, kk[None], 0)[0]
        c2 = np.take_along_axis(cost, (kk + 1)[None], 0)[0]
        den = c0 - 2 * c1 + c2
        d = np.where(den > 1e-300, 0.5 * (c0 - c2) / np.where(den > 1e-300, den, 1.0), 0.0)
        inner = (k == kk)
        z = np.where(inner, zs[kk] + np.clip(d, -0.5, 0.5) * z_step, z)
    med = np.median(cost, axis=0)
    cmin = cost.min(axis=0)
    conf = np.where(med > 0, (med - cmin) / np.where(med > 0, med, 1.0), 0.0)
    conf = np.clip(np.nan_to_num(conf), 0.0, 1.0)
    # model selection: the height field must explain the views better than no parallax at all
    c0 = cost_at(0.0)
    gain = float(np.median(np.where(c0 > 0, (c0 - np.minimum(cost.min(axis=0), c0)) / np.where(c0 > 0, c0, 1.0),
                                    0.0)))
    if not gain >= min_gain:
        return dict(flat_out, confidence=conf, views_used=int(use.sum()), flat=False, gain=gain,
                    note=f"no parallax: the best heights lower the cross-view cost by {gain:.2f} (median), "
                         f"less than min_gain {min_gain}: height set to 0")
    good = conf >= min_confidence
    if good.sum() < 3:
        return dict(flat_out, confidence=conf, views_used=int(use.sum()), gain=gain,
                    note=f"no texel has a cost contrast >= {min_confidence}: flat images, height set to 0")
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    A = np.stack([np.ones(good.sum()), xx[good] - cx, yy[good] - cy], -1)
    wts = conf[good]
    coef, *_ = np.linalg.lstsq(A * wts[:, None], z[good] * wts, rcond=None)
    plane = coef[0] + coef[1] * (xx - cx) + coef[2] * (yy - cy)
    height = np.where(good, z, plane)
    note = "ok" if good.all() else (f"{int((~good).sum())} of {good.size} texels without texture to register "
                                    "take the plane's height")
    return dict(height=height, relative=height - plane, offset=float(coef[0]), tilt=coef[1:].copy(),
                confidence=conf, flat=False, views_used=int(use.sum()), gain=gain, note=note)


def register_block(values, views, height, mode="nearest", out=None):
    """Resample every view of a block so that texel ``X`` shows surface point ``X``.

    ``registered[X, v] = values[X - height(X) t_v, v]`` (bilinear, :func:`view_shifts`): the
    inverse of the rectification model of the module docstring.

    Parameters
    ----------
    values : (h, w, V, L, C) float array.
    views : (V, 3) view directions.
    height : (h, w) height map, texels (e.g. ``estimate_height(...)["height"]``).
    mode : ``'nearest'`` or ``'wrap'``.
    out : optional (h, w, V, L, C) float32 array to write into.

    Returns
    -------
    ndarray (h, w, V, L, C) float32.
    """
    vals = np.asarray(values)
    if vals.ndim != 5:
        raise RegistrationError(f"values must be (h, w, V, L, C), got shape {vals.shape}")
    H, W, V, L, C = vals.shape
    t = view_shifts(views)
    if len(t) != V:
        raise RegistrationError(f"values have {V} views but {len(t)} view directions were given")
    h = _check_height(height, (H, W))
    if out is None:
        out = np.empty(vals.shape, np.float32)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    for v in range(V):
        idx, w = bilinear_taps(xx - h * t[v, 0], yy - h * t[v, 1], W, H, mode)
        src = vals[:, :, v].reshape(H * W, L * C)
        res = np.einsum("hwk,hwkc->hwc", w, src[idx])
        out[:, :, v] = res.reshape(H, W, L, C)
    return out


def register_values(values, views, mode="nearest", **estimate_kw):
    """Estimate the height of a block (:func:`estimate_height`) and resample it by it (:func:`register_block`).

    Parameters
    ----------
    values : (h, w, V, L, C) BTF values; views : (V, 3).
    mode : ``'nearest'`` or ``'wrap'``, for both steps; ``estimate_kw``: :func:`estimate_height`'s options.

    Returns
    -------
    (registered, estimate) : (h, w, V, L, C) float32 values and :func:`estimate_height`'s dict.
        Where the height is 0 (flat images, or no parallax found) the values come back
        unchanged (as float32).
    """
    est = estimate_height(view_images(values), views, mode=mode, **estimate_kw)
    if not np.any(est["height"]):  # flat images, or no parallax: nothing to resample
        return np.asarray(values, dtype=np.float32).copy(), est
    return register_block(values, views, est["height"], mode=mode), est


def register_btf_file(btf, out_btf, out_height, block=32, progress=None, **estimate_kw):
    """The pipeline's ``register`` stage: a BTF file in, its height map and the registered BTF out.

    Reads the per-view images band by band (:func:`view_images`), estimates the height
    (:func:`estimate_height`, ``mode='nearest'``: measured images are not periodic), writes it
    as an OpenEXR texture (channels ``height``, ``relative``, ``confidence``; header
    attributes ``pilefit.register.*``: offset, tilt, note) and the registered values as a
    DFMF file with the source's K, colour model, scalar and cosine convention. The values are
    registered block by block (each ``block`` x ``block`` block read with a halo of
    ``ceil(max |h| max tan(theta_o)) + 1`` texels, ``h`` over the block), so memory stays at a block.

    Parameters
    ----------
    btf : pilefit.btf.BTF or path
    out_btf, out_height : paths   written atomically (temporary name, then renamed).
    block : int   texels per side of the blocks.
    progress : callable(str), optional   one line per step.
    estimate_kw : options of :func:`estimate_height` (``mode`` is ``'nearest'``).

    Returns
    -------
    dict  :func:`estimate_height`'s result (without the maps) plus ``halo`` (the largest, texels)
        and the writer's dict.
    """
    from .btf import read_btf
    from .btf.dfmf_write import write_btf
    from .textures import write_texture

    src = read_btf(btf) if not hasattr(btf, "block") else btf
    W, H = src.width, src.height
    V = len(src.views)
    say = progress or (lambda s: None)
    imgs = np.empty((V, H, W))
    for y0 in range(0, H, block):
        h = min(block, H - y0)
        imgs[:, y0:y0 + h] = view_images(src.block(0, y0, W, h))
    est = estimate_height(imgs, src.views, mode="nearest", **estimate_kw)
    say(f"height: median {np.median(est['height']):.3f} texels, plane offset {est['offset']:.3f}, "
        f"tilt {est['tilt'][0]:+.4f} {est['tilt'][1]:+.4f}; {est['note']}")
    attrs = {"pilefit.register.offset": repr(est["offset"]),
             "pilefit.register.tilt": " ".join(repr(float(a)) for a in est["tilt"]),
             "pilefit.register.note": est["note"], "pilefit.register.views_used": str(est["views_used"])}
    write_texture(out_height, {k: est[k].astype(np.float32) for k in ("height", "relative", "confidence")},
                  attributes=attrs, require=())
    t = view_shifts(src.views)
    tmax = np.hypot(t[:, 0], t[:, 1]).max()
    hmap = est["height"]
    halo = int(math.ceil(np.abs(hmap).max() * tmax)) + 1

    def values(x0, y0, w, h):
        # texel X looks up X - h(X) t_v: the halo is the block's own largest shift
        halo = int(math.ceil(np.abs(hmap[y0:y0 + h, x0:x0 + w]).max() * tmax)) + 1
        ax, ay = max(x0 - halo, 0), max(y0 - halo, 0)
        bx, by = min(x0 + w + halo, W), min(y0 + h + halo, H)
        vals = src.block(ax, ay, bx - ax, by - ay)
        reg = register_block(vals, src.views, hmap[ay:by, ax:bx], mode="nearest")
        return reg[y0 - ay:y0 - ay + h, x0 - ax:x0 - ax + w]

    rows, texels = V * len(src.lights), W * H
    k = max(src.components)
    lossless = k >= min(rows, texels)
    scalar = {2: "half", 4: "float", 8: "double"}[src.scalar_size]
    res = write_btf(out_btf, values, src.lights, src.views, n_components=None if lossless else k,
                    colour_model=src.colour_model, scalar=scalar, cosine_divided=src.cosine_divided,
                    width=W, height=H, block_size=block)
    say(f"registered BTF: {W} x {H} texels, K = {'lossless' if lossless else k}, halo {halo} texels")
    return dict({k_: v for k_, v in est.items() if k_ not in ("height", "relative", "confidence")},
                halo=halo, write=res)
