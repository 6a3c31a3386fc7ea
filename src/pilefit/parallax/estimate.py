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
sub-step by a parabola (:func:`cost_volume`, :func:`subtexel_minimum`). A second pass leaves out
of each texel's vote the views in which its surface point is hidden under the first pass's
height (:func:`pilefit.parallax.visible_views`), per texel without the window; both passes'
minima are regularised by a smoothness prior solved globally (:func:`smooth_heights`), weighted
by each texel's confidence (:func:`cost_confidence`: the cost curve's contrast, 0 where the
minimum lies on a search bound), so that texels without a confident minimum take their
neighbours' heights rather than a bound. A least-squares plane ``offset + tilt . (X - centre)``
through the confident texels is the global offset / tilt of the rectification plane. Model selection: unless the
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
from scipy import sparse
from scipy.sparse.linalg import spsolve

from .refine import MIN_VIEW_GAIN, refine_view_shifts
from .sampling import _tap, view_images
from .taps import RegistrationError, view_shifts
from .visibility import visible_views

__all__ = ["estimate_height", "estimate_memory", "local_contrast", "gaussian_smooth", "cost_volume", "subtexel_minimum", "cost_confidence", "smooth_heights", "fit_plane"]


def fit_plane(z, good, weights):
    """The weighted least-squares plane of a height map: ``offset + tilt . ((col, row) - centre)``.

    Parameters
    ----------
    z : (H, W) float        heights, texels.
    good : (H, W) bool      the texels that take part.
    weights : (H, W) float  their weights (e.g. the estimate's confidence).

    Returns
    -------
    coef : (3,) float64     ``offset, tilt_col, tilt_row`` (texels, texels per texel).
    plane : (H, W) float64  the plane at every texel.
    """
    H, W = z.shape
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    A = np.stack([np.ones(good.sum()), xx[good] - cx, yy[good] - cy], -1)
    wts = weights[good]
    coef, *_ = np.linalg.lstsq(A * wts[:, None], z[good] * wts, rcond=None)
    return coef, coef[0] + coef[1] * (xx - cx) + coef[2] * (yy - cy)


def gaussian_smooth(a, sigma, wrap):
    """Gaussian filter of the last two axes of ``a`` (..., h, w): float64, the same shape.

    The filter of ``scipy.ndimage.gaussian_filter`` (its kernel: ``exp(-x^2 / (2 sigma^2))`` for
    ``|x| <= int(4 sigma + 0.5)``, normalised; separable, rows then columns), written here because
    the parallax detection of every ``pilefit fit`` would otherwise import SciPy's ndimage for
    it (about 45 ms of a ~1 s fast fit). ``wrap``: periodic (else the border texel repeats, scipy's
    ``mode='nearest'``). ``sigma <= 0``: ``a`` unchanged. One image at a time: the memory beyond
    the result is a few images.
    """
    a = np.asarray(a, dtype=np.float64)
    out = a.copy()
    if not sigma > 0:
        return out
    r = int(4.0 * float(sigma) + 0.5)
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / float(sigma)) ** 2)
    k /= k.sum()
    h, w = a.shape[-2:]
    rows = np.arange(-r, h + r) % h if wrap else np.clip(np.arange(-r, h + r), 0, h - 1)
    cols = np.arange(-r, w + r) % w if wrap else np.clip(np.arange(-r, w + r), 0, w - 1)
    flat = out.reshape(-1, h, w)
    for img in flat:  # in place, image by image
        p = img[rows]
        acc = np.zeros((h, w))
        for j, kj in enumerate(k):  # taps in order: the same sum for every texel
            acc += kj * p[j:j + h]
        p = acc[:, cols]
        acc = np.zeros((h, w))
        for j, kj in enumerate(k):
            acc += kj * p[:, j:j + w]
        img[...] = acc
    return out


def cost_volume(norm, t, zs, window, wrap, seen=None):
    """Cross-view cost of every candidate height: (Z, h, w) float64.

    Parameters
    ----------
    norm : (V, h, w) standardised view images; ``t`` (V, 2) their shifts (texels per texel).
    zs : (Z,) candidate heights, texels.
    window : float >= 0   Gaussian standard deviation (texels) of the aggregation; 0: none.
    wrap : bool   periodic images (else clamped at the border).
    seen : optional (h w, V) bool   the views that vote for each texel (:func:`visible_views`;
        at least two per texel); None: all.

    Returns
    -------
    (Z, h, w)   the variance over the (voting) views of ``norm[v]`` at ``X - z t_v``, averaged
    over the window.
    """
    out = np.empty((len(zs),) + norm.shape[1:])
    for i, z in enumerate(zs):
        c = (_view_spread(norm, t, float(z), wrap) if seen is None
             else _view_spread_masked(norm, t, float(z), wrap, np.ascontiguousarray(seen)))
        out[i] = gaussian_smooth(c, window, wrap) if window > 0 else c
    return out


def subtexel_minimum(cost, zs):
    """Per-texel minimum of a cost volume, refined by a parabola through three costs.

    Parameters
    ----------
    cost : (Z, h, w) costs at the candidate heights ``zs`` (Z,), evenly spaced.

    Returns
    -------
    (z, k) : (h, w) float64 heights (within ``zs[0] .. zs[-1]``) and (h, w) int, the index of
    the minimum (0 or Z - 1: on a bound of the search, not refined).
    """
    k = np.argmin(cost, axis=0)
    z = zs[k].astype(np.float64)
    if len(zs) < 3:  # guard: no neighbours to fit a parabola through
        return z, k
    step = zs[1] - zs[0]
    kk = np.clip(k, 1, len(zs) - 2)
    c0, c1, c2 = (np.take_along_axis(cost, (kk + d)[None], 0)[0] for d in (-1, 0, 1))
    den = c0 - 2 * c1 + c2
    d = np.where(den > 1e-300, 0.5 * (c0 - c2) / np.where(den > 1e-300, den, 1.0), 0.0)
    return np.where(k == kk, zs[kk] + np.clip(d, -0.5, 0.5) * step, z), k


def cost_confidence(cost, k):
    """Relative contrast of each texel's cost curve, ``(median_z - min_z) / median_z``, in [0, 1]: (h, w).

    0 where the minimum lies on a bound of the search (``k`` 0 or Z - 1): the cost keeps falling
    beyond the range, so the bound is no estimate of the height.
    """
    med = np.median(cost, axis=0)
    conf = np.where(med > 0, (med - cost.min(axis=0)) / np.where(med > 0, med, 1.0), 0.0)
    conf = np.clip(np.nan_to_num(conf), 0.0, 1.0)
    return np.where((k == 0) | (k == len(cost) - 1), 0.0, conf)


def smooth_heights(z, weight, smoothness, wrap):
    """Weighted least-squares heights under a smoothness prior: (h, w) float64.

    Minimises ``sum weight (h - z)^2 + smoothness sum_{4-neighbours} (h_i - h_j)^2`` (a sparse
    symmetric positive definite system, solved directly). The solution at every texel is a
    weighted mean of ``z``, so it stays within ``z.min() .. z.max()``; texels of weight 0 take
    their neighbours' heights.

    Parameters
    ----------
    z : (h, w) per-texel heights, texels; ``weight`` (h, w) >= 0 their confidences.
    smoothness : float >= 0   the prior's weight; 0: ``z`` unchanged.
    wrap : bool   periodic neighbours (else none across the border).
    """
    z = np.asarray(z, dtype=np.float64)
    if not smoothness > 0:
        return z.copy()
    H, W = z.shape
    idx = np.arange(H * W).reshape(H, W)
    pairs = [(idx[:, :-1], idx[:, 1:]), (idx[:-1], idx[1:])]
    if wrap:
        pairs += [(idx[:, -1:], idx[:, :1]), (idx[-1:], idx[:1])]
    a = np.concatenate([p[0].ravel() for p in pairs])
    b = np.concatenate([p[1].ravel() for p in pairs])
    a, b = a[a != b], b[a != b]  # guard: one texel wide, periodic: a texel is its own neighbour
    n = len(a)
    D = sparse.csr_matrix((np.r_[np.ones(n), -np.ones(n)], (np.r_[np.arange(n), np.arange(n)], np.r_[a, b])),
                          shape=(n, H * W))
    w = np.asarray(weight, dtype=np.float64).ravel()
    ridge = 1e-9 * max(w.max(), smoothness)  # guard: no weight in a connected region
    M = sparse.diags(w + ridge) + smoothness * (D.T @ D)
    rhs = w * z.ravel() + ridge * float(np.median(z))
    return np.clip(spsolve(M.tocsc(), rhs).reshape(H, W), z.min(), z.max())


def estimate_memory(width, height, n_views, z_range=(-1.0, 5.0), z_step=0.1):
    """Peak bytes :func:`estimate_height` holds for an image of ``width x height`` texels.

    The per-view images (float64, their local contrast and its temporaries: 5 copies of
    ``V h w``) and three cost volumes of ``Z h w`` (the two passes and ``z = 0``), ``Z`` the
    candidate heights; the per-view refinement samples at most 4096 texels. Measured with
    ``tracemalloc`` at 32 x 32 and 64 x 64 texels, 151 views, 61 candidates: 6.19 kB per texel
    against this estimate's 7.5 kB (``tests/test_register.py``).
    """
    n_z = int(math.floor((float(z_range[1]) - float(z_range[0])) / float(z_step) + 0.5)) + 1
    return int(width) * int(height) * 8 * (5 * int(n_views) + 3 * n_z)


def local_contrast(images, sigma, wrap):
    """Local contrast of per-view images: the log image less its local mean, over its local spread.

    Parameters
    ----------
    images : (V, h, w) float, finite, >= 0 (light-averaged radiance per view).
    sigma : float > 0   Gaussian standard deviation of the local mean and spread, texels.
    wrap : bool   periodic images (else clamped at the border).

    Returns
    -------
    (V, h, w) float64 ``(L - G L) / sqrt(G (L - G L)^2 + 1e-6)``, ``L = log max(image, 1e-6 max)``.

    The view-dependent shading of a fibre (a texel brighter in the views its lobe faces) scales
    the radiance of neighbouring texels differently per view; in the log it is an offset, and a
    smooth one the local mean removes, so what the views share (the texture's layout) dominates
    the cross-view cost. Measured on a 32 x 32 crop of a real Alcantara fit under a 0.5-2 texel
    height field (K = 64, the default effects): median height error 0.39 -> 0.29 texel; on the
    built-in synthetic fabric 0.166 -> 0.168 (docs/registration.md).
    """
    imgs = np.asarray(images, dtype=np.float64)
    floor = 1e-6 * np.maximum(np.abs(imgs).reshape(len(imgs), -1).max(axis=1), 1e-300)
    log = np.log(np.maximum(imgs, floor[:, None, None]))  # guard: zeros and negatives (noise) clamped
    mean = gaussian_smooth(log, sigma, wrap)
    dev = log - mean
    return dev / np.sqrt(gaussian_smooth(dev * dev, sigma, wrap) + 1e-6)


def estimate_height(images, views, max_tan=2.0, z_range=(-1.0, 5.0), z_step=0.1, window=0.5,
                    mode="nearest", min_confidence=0.05, min_gain=0.3, view_search=0.6, smoothness=0.2,
                    contrast_window=2.0):
    """Per-texel height above the rectification plane from cross-view consistency.

    Parameters
    ----------
    images : (V, h, w) per-view images (:func:`view_images`) or (h, w, V, L, C) values.
    views : (V, 3) view directions.
    max_tan : float > 0   only views with ``tan(theta_o) <= max_tan`` vote (default 2: the
        Dome 1 rings up to 60 deg; grazing views change their appearance most).
    z_range : (zmin, zmax)   candidate heights, texels; ``z_step`` their spacing.
    window : float >= 0   Gaussian standard deviation (texels) of the cost aggregation of the first
        pass (the model selection and the height under which the views' visibility is decided)
        and, with ``smoothness`` 0, of the second; otherwise the prior regularises the second.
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
    smoothness : float >= 0   weight of the smoothness prior (:func:`smooth_heights`): the
        height map minimises ``sum conf (h - z)^2 + smoothness sum (h_i - h_j)^2`` over the
        texels and their 4-neighbours, ``z`` the sub-texel minimum of each texel's cost and
        ``conf`` its confidence (0 where the cost has no minimum inside the search range);
        0: the per-texel minima, the plane where they are not confident.
    contrast_window : float >= 0   the views vote with their local contrast
        (:func:`local_contrast`, this Gaussian standard deviation in texels); 0: with the
        light-averaged images themselves. Which views vote (those with texture) is decided on the
        images either way.

    Returns
    -------
    dict
        ``height`` (h, w) float64, texels: plane + relative height (the map to register with);
        ``relative`` (h, w): ``height - plane``;
        ``offset`` float and ``tilt`` (2,) (texels of height per texel along columns, rows): the
        least-squares plane ``offset + tilt . ((col, row) - centre)`` through the confident texels;
        ``confidence`` (h, w) in [0, 1] (:func:`cost_confidence`; 0 where the texel took its
        height from its neighbours or the plane); ``hidden`` float: the share of texel-view
        pairs the first pass's height hides (:func:`pilefit.parallax.visible_views`), which the
        second pass leaves out of the vote; ``flat`` bool (no texture to register) and ``note``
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
    if not (smoothness >= 0 and math.isfinite(smoothness)):
        raise RegistrationError(f"smoothness must be a finite number >= 0, got {smoothness}")
    if not (view_search >= 0 and math.isfinite(view_search)):
        raise RegistrationError(f"view_search must be a finite number >= 0, got {view_search}")
    flat_out = dict(height=zero, relative=zero.copy(), offset=0.0, tilt=np.zeros(2), confidence=zero.copy(),
                    flat=True, views_used=int(use.sum()), gain=0.0, view_offset=np.zeros((V, 2)), model="none",
                    refinement=None, hidden=0.0)
    if use.sum() < 2 or not np.any(tan[use] > 1e-9):
        return dict(flat_out, note="fewer than two textured views with tan(theta_o) <= max_tan (or none "
                                   "tilted): nothing to register, height set to 0")
    if not (contrast_window >= 0 and math.isfinite(contrast_window)):
        raise RegistrationError(f"contrast_window must be a finite number >= 0, got {contrast_window}")
    feat, fstd = imgs[use], std[use]
    if contrast_window > 0:
        feat = local_contrast(feat, contrast_window, mode == "wrap")
        fstd = feat.reshape(len(feat), -1).std(axis=1)
        if not np.all(fstd > 0):  # guard: a view without local contrast votes with its image
            raw = ~(fstd > 0)
            feat[raw], fstd[raw] = imgs[use][raw], std[use][raw]
    norm = (feat - feat.reshape(len(feat), -1).mean(1)[:, None, None]) / fstd[:, None, None]
    tu = np.ascontiguousarray(t[use], dtype=np.float64)
    zs = np.arange(zmin, zmax + 0.5 * z_step, z_step)
    norm = np.ascontiguousarray(norm, dtype=np.float64)
    wrap = mode == "wrap"

    # pass 1: every voting view
    cost = cost_volume(norm, tu, zs, window, wrap)
    z, k = subtexel_minimum(cost, zs)
    conf = cost_confidence(cost, k)
    # model selection: the height field must explain the views better than no parallax at all
    c0 = cost_volume(norm, tu, np.zeros(1), window, wrap)[0]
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
    first = smooth_heights(z, np.where(good, conf, 0.0), smoothness, wrap)
    # pass 2: only the views that see each texel under the first-pass height vote
    # (per texel, not aggregated over a window where the smoothness prior regularises instead)
    seen = visible_views(first, tu, mode=mode)
    hidden = float(1.0 - seen.mean())
    seen[seen.sum(axis=1) < 2] = True  # guard: a texel seen by fewer than two views keeps them all
    cost2 = cost_volume(norm, tu, zs, 0.0 if smoothness > 0 else window, wrap, seen)
    z2, k2 = subtexel_minimum(cost2, zs)
    conf2 = cost_confidence(cost2, k2)
    if (conf2 >= min_confidence).sum() >= 3:  # guard: else the masked pass found nothing confident
        z, conf, good = z2, conf2, conf2 >= min_confidence
    coef, plane = fit_plane(z, good, conf)
    if smoothness > 0:
        height = smooth_heights(z, np.where(good, conf, 0.0), smoothness, wrap)
        fill = "take their neighbours' heights (smoothness prior)"
    else:
        height = np.where(good, z, np.clip(plane, zmin, zmax))
        fill = "take the plane's height"
    note = "ok" if good.all() else (f"{int((~good).sum())} of {good.size} texels without texture to register "
                                    f"(or with the cost's minimum on a search bound) {fill}")
    note += f"; {hidden:.4f} of the texel-view pairs hidden under the first pass's height, not voting"
    out = dict(height=height, relative=height - plane, offset=float(coef[0]), tilt=coef[1:].copy(),
               confidence=np.where(good, conf, 0.0), flat=False, views_used=int(use.sum()), gain=gain, note=note,
               view_offset=np.zeros((V, 2)), model="height", refinement=None, hidden=hidden)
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


@njit(cache=True, parallel=True)
def _view_spread_masked(imgs, t, z, wrap, seen):
    """:func:`_view_spread` over the views ``seen[r W + c]`` (h w, V) bool marks, (H, W).

    A texel with no voting view gets 0 (the caller gives each at least two).
    """
    V, H, W = imgs.shape
    out = np.zeros((H, W))
    for r in prange(H):
        for c in range(W):
            n = r * W + c
            s = 0.0
            m = 0
            for v in range(V):
                if seen[n, v]:
                    s += _tap(imgs[v], c - z * t[v, 0], r - z * t[v, 1], wrap)
                    m += 1
            if m == 0:
                continue
            mean = s / m
            q = 0.0
            for v in range(V):
                if seen[n, v]:
                    e = _tap(imgs[v], c - z * t[v, 0], r - z * t[v, 1], wrap) - mean
                    q += e * e
            out[r, c] = q / m
    return out
