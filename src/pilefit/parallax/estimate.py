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
data are left as they are, so registration costs nothing where there is nothing to explain.
:func:`refine_view_shifts` then refines each view's shift by a translation of its own, chosen
among candidates around the plane's prediction (sub-texel and whole-texel) by the same
cross-view consistency; where the refined shifts land on whole texels although the plane
predicts fractions, the data were shifted by whole texels per view (the default synthetic
parallax) and the registration becomes a whole-texel translation per view (a copy, no
blending of neighbours). :func:`register_block` resamples every view of a block of values by
a height map and the per-view offsets (the exact inverse of the model above, bilinear), so
that texel ``X`` holds the appearance of surface point ``X`` in every view before the fit.

Pure functions on arrays; the pipeline's ``register`` stage (``scripts/register.py``) reads
and writes the files. :func:`pilefit.workflow_config.check_register_knobs` checks the estimate's knobs against the config
schema's bounds (the command line and the config share it); :func:`write_height_map` records
its source BTF in the map's header (:func:`pilefit.parallax.source_record`) and
:func:`pilefit.parallax.read_height_map` refuses a map of another BTF, or with heights or view
offsets beyond :func:`pilefit.parallax.height_bound`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from scipy.ndimage import gaussian_filter

from .refine import MIN_VIEW_GAIN, refine_view_shifts
from .sampling import _tap, view_images
from .taps import RegistrationError, view_shifts

__all__ = ["estimate_height"]


def estimate_height(images, views, max_tan=2.0, z_range=(-1.0, 5.0), z_step=0.1, window=0.5,
                    mode="nearest", min_confidence=0.05, min_gain=0.3, view_search=0.6):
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
    view_search : float >= 0   radius (texels) of the per-view refinement of the shift
        (:func:`refine_view_shifts`: a translation per view on top of ``height t_v``, whole
        texels where the data were shifted by whole texels); 0: no refinement.

    Returns
    -------
    dict
        ``height`` (h, w) float64, texels: plane + relative height (the map to register with);
        ``relative`` (h, w): ``height - plane``;
        ``offset`` float and ``tilt`` (2,) (texels of height per texel along columns, rows): the
        least-squares plane ``offset + tilt . ((col, row) - centre)`` through the confident texels;
        ``confidence`` (h, w) in [0, 1]; ``flat`` bool (no texture to register) and ``note``
        str (why the height is 0, or the plane where nothing could be registered);
        ``views_used`` int; ``gain`` float (see ``min_gain``);
        ``view_offset`` (V, 2): the per-view displacement added to ``height t_v``
        (:func:`refine_view_shifts`; zeros without refinement); ``model``: ``'none'`` (height
        0, nothing to register), ``'height'`` (the height field, plus the refined offsets) or
        ``'whole-texel'`` (a whole-texel translation per view: ``height`` is the constant
        ``offset``, ``tilt`` and ``relative`` 0); ``refinement``: :func:`refine_view_shifts`'s
        scalars (or None). Always finite.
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
    if not (view_search >= 0 and math.isfinite(view_search)):
        raise RegistrationError(f"view_search must be a finite number >= 0, got {view_search}")
    flat_out = dict(height=zero, relative=zero.copy(), offset=0.0, tilt=np.zeros(2), confidence=zero.copy(),
                    flat=True, views_used=int(use.sum()), gain=0.0, view_offset=np.zeros((V, 2)), model="none",
                    refinement=None)
    if use.sum() < 2 or not np.any(tan[use] > 1e-9):
        return dict(flat_out, note="fewer than two textured views with tan(theta_o) <= max_tan (or none "
                                   "tilted): nothing to register, height set to 0")
    norm = (imgs[use] - imgs[use].reshape(use.sum(), -1).mean(1)[:, None, None]) / std[use][:, None, None]
    tu = t[use]
    zs = np.arange(zmin, zmax + 0.5 * z_step, z_step)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    norm = np.ascontiguousarray(norm, dtype=np.float64)
    tu = np.ascontiguousarray(tu, dtype=np.float64)

    def cost_at(z):
        """Spread of the views looked up at X - z t_v, aggregated over the window, (H, W)."""
        c = _view_spread(norm, tu, float(z), mode == "wrap")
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
    out = dict(height=height, relative=height - plane, offset=float(coef[0]), tilt=coef[1:].copy(),
               confidence=conf, flat=False, views_used=int(use.sum()), gain=gain, note=note,
               view_offset=np.zeros((V, 2)), model="height", refinement=None)
    if view_search > 0:
        ref = refine_view_shifts(imgs, views, height, coef[0], mode=mode, max_tan=max_tan, search=view_search)
        out["view_offset"] = ref.pop("view_offset")
        out["refinement"] = ref
        if ref["whole"]:
            out.update(height=np.full((H, W), float(coef[0])), relative=np.zeros((H, W)), tilt=np.zeros(2),
                       model="whole-texel")
            note = (f"whole-texel shifts per view ({ref['whole_share']:.2f} of the fractional predictions land "
                    f"on whole texels): a translation per view, no height field")
        elif ref["applied"]:
            note += (f"; per-view shifts refined (median cross-view correlation gain {ref['median_gain']:.4f})")
        elif ref["refined"]:
            note += (f"; per-view refinement not applied (median gain {ref['median_gain']:.4f} < "
                     f"{MIN_VIEW_GAIN}: the height explains the views)")
        out["note"] = note
    return out


@njit(cache=True, parallel=True)
def _view_spread(imgs, t, z, wrap):
    """Variance over the views of ``imgs[v]`` looked up at ``X - z t_v`` (bilinear), (H, W).

    ``imgs`` (V, H, W) standardised view images, ``t`` (V, 2) view shifts, ``z`` the candidate
    height (texels). Two passes per texel (the mean, then the squared deviations), as
    ``numpy.var``; no sample is stored.
    """
    V, H, W = imgs.shape
    out = np.empty((H, W))
    for r in prange(H):
        for c in range(W):
            s = 0.0
            for v in range(V):
                s += _tap(imgs[v], c - z * t[v, 0], r - z * t[v, 1], wrap)
            mean = s / V
            q = 0.0
            for v in range(V):
                e = _tap(imgs[v], c - z * t[v, 0], r - z * t[v, 1], wrap) - mean
                q += e * e
            out[r, c] = q / V
    return out
