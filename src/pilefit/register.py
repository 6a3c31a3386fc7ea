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
its source BTF in the map's header (:func:`pilefit.registered.source_record`) and
:func:`pilefit.registered.read_height_map` refuses a map of another BTF, or with heights or view
offsets beyond :func:`pilefit.registered.height_bound`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from scipy.ndimage import gaussian_filter

from .parallax import RegistrationError, bilinear_taps, registration_taps, view_shifts, whole_views
from .registered import source_record

__all__ = ["view_shifts", "bilinear_taps", "sample_bilinear", "view_images", "estimate_height", "refine_view_shifts",
           "register_values", "register_block", "btf_view_images", "write_height_map", "register_btf_file",
           "RegistrationError", "MIN_VIEW_GAIN"]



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


@njit(cache=True, inline="always")
def _tap(img, x, y, wrap):
    """Bilinear value of ``img`` (H, W) at column ``x``, row ``y`` (clamped or periodic)."""
    H, W = img.shape
    if not wrap:
        x = min(max(x, 0.0), W - 1.0)
        y = min(max(y, 0.0), H - 1.0)
    x0 = math.floor(x)
    y0 = math.floor(y)
    fx = x - x0
    fy = y - y0
    c0 = int(x0)
    r0 = int(y0)
    if wrap:
        c0 %= W
        r0 %= H
        c1 = (c0 + 1) % W
        r1 = (r0 + 1) % H
    else:
        c1 = min(c0 + 1, W - 1)
        r1 = min(r0 + 1, H - 1)
    return ((1 - fy) * ((1 - fx) * img[r0, c0] + fx * img[r0, c1])
            + fy * ((1 - fx) * img[r1, c0] + fx * img[r1, c1]))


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
def _sample_views(imgs, xs, ys, base, t, d, wrap):
    """Each view's image at the sample texels displaced by its shift, (V, n).

    ``imgs`` (V, H, W); ``xs, ys, base`` (n,): sample columns, rows and the height less the
    constant part there; ``t`` (V, 2) view shifts; ``d`` (V, 2) constant displacements: view
    ``v`` is looked up at ``X - base(X) t_v - d_v``.
    """
    V = imgs.shape[0]
    n = xs.shape[0]
    out = np.empty((V, n))
    for v in prange(V):
        for i in range(n):
            out[v, i] = _tap(imgs[v], xs[i] - base[i] * t[v, 0] - d[v, 0], ys[i] - base[i] * t[v, 1] - d[v, 1], wrap)
    return out


@njit(cache=True, parallel=True)
def _shift_scores(imgs, xs, ys, base, t, cands, ref, wrap):
    """Normalised cross-correlation of each view displaced by each candidate with its reference, (V, K).

    As :func:`_sample_views` with ``cands`` (V, K, 2) candidate displacements; ``ref`` (V, n)
    zero mean, unit variance. A constant image scores -1.
    """
    V, K = cands.shape[0], cands.shape[1]
    n = xs.shape[0]
    out = np.empty((V, K))
    for v in prange(V):
        img = imgs[v]
        for k in range(K):
            sw = 0.0
            sww = 0.0
            swr = 0.0
            for i in range(n):
                val = _tap(img, xs[i] - base[i] * t[v, 0] - cands[v, k, 0],
                           ys[i] - base[i] * t[v, 1] - cands[v, k, 1], wrap)
                sw += val
                sww += val * val
                swr += val * ref[v, i]
            var = sww / n - (sw / n) ** 2
            out[v, k] = swr / n / math.sqrt(var) if var > 1e-24 else -1.0
    return out


def _standardise(a):
    """Rows of ``a`` (V, n) to zero mean and unit variance (constant rows -> 0)."""
    a = a - a.mean(axis=1, keepdims=True)
    s = a.std(axis=1, keepdims=True)
    return a / np.where(s > 0, s, 1.0)


#: Median cross-correlation gain per view below which fractional per-view shifts are not applied.
MIN_VIEW_GAIN = 0.005

_UNIT = np.stack(np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], indexing="ij"), -1).reshape(9, 2)


def refine_view_shifts(images, views, height, offset, mode="nearest", max_tan=2.0, search=0.6,
                       max_samples=4096, iterations=2, min_view_gain=None):
    """Per-view refinement of the registration shift by cross-view consistency.

    The plane sweep (:func:`estimate_height`) models view ``v``'s displacement as
    ``h(X) t_v``; a measured (or rounded) BTF may displace each view by its own translation on
    top of that. Here view ``v`` is displaced by ``(h(X) - offset) t_v + s_v`` and its constant
    part ``s_v`` is searched near the plane's prediction ``p_v = offset t_v``: a grid of
    spacing ``search / 3`` within ``+-search`` texels plus the whole texels around ``p_v``,
    then a grid of 0.05 texels around the best. A candidate's score is the normalised
    cross-correlation of the view's displaced image with the mean of the other displaced
    views (those with ``tan(theta_o) <= max_tan``), over up to ``max_samples`` texels; the
    reference is rebuilt from the chosen shifts and the search repeated (``iterations``).

    Whole-texel shifts: where the plane predicts a fractional shift (``|p - round p| > 0.2``,
    per component) but the refined shifts land on whole texels (``|s - round s| < 0.1``) in at
    least half of the components (and at least 8 of them), the data were shifted by whole
    texels per view (as the synthetic ``parallax`` effect does): the shift is then a translation
    per view, ``s_v`` the best whole-texel candidate around the refined one, and the height is
    the constant ``offset``, so that the resampling copies texels instead of blending them.
    Otherwise the refined (fractional) shifts are kept only if they raise the views'
    cross-correlation by at least ``min_view_gain`` (median over the views): on the synthetic
    height field, whose shifts are exactly ``h t_v``, the median gain is 0.0003-0.002 (the
    search fits noise) and the offsets stay 0.

    Parameters
    ----------
    images : (V, h, w) per-view images (:func:`view_images`).
    views : (V, 3) view directions.
    height : (h, w) height map, texels; ``offset`` float: its plane's offset (the constant part).
    mode : ``'nearest'`` or ``'wrap'``; in ``'nearest'`` the samples keep away from the border.
    max_tan : float   views with ``tan(theta_o) <= max_tan`` make the reference; every textured
        view above the horizon is refined.
    search : float > 0   search radius, texels.
    max_samples : int   at most this many sample texels (a regular subgrid).
    iterations : int >= 1.
    min_view_gain : float   see above (None: :data:`MIN_VIEW_GAIN`).

    Returns
    -------
    dict
        ``view_offset`` (V, 2) float64, texels (dcol, drow): the per-view displacement to add
        to ``height t_v`` (:func:`register_block`); 0 for views not refined;
        ``whole`` bool (whole-texel shifts detected; then ``height`` must be taken constant,
        ``offset``); ``whole_share`` float (the share of the test above; NaN: too few
        components); ``score_before``, ``score_after``: the mean cross-correlation of the
        refined views with the final reference at ``p_v`` and at the chosen shifts;
        ``median_gain``: the median of their difference per view (NaN for whole texels);
        ``applied`` bool: whether ``view_offset`` holds the refinement (else zeros);
        ``refined`` int: the views searched.
    """
    if mode not in ("nearest", "wrap"):
        raise RegistrationError(f"mode must be one of ('nearest', 'wrap'), got {mode!r}")
    if not (search > 0 and math.isfinite(search)):
        raise RegistrationError(f"search must be a finite number > 0, got {search}")
    imgs = np.asarray(images, dtype=np.float64)
    V, H, W = imgs.shape
    t = view_shifts(views)
    h = _check_height(height, (H, W))
    imgs = np.where(np.isfinite(imgs), imgs, 0.0)
    tan = np.hypot(t[:, 0], t[:, 1])
    std = imgs.reshape(V, -1).std(axis=1)
    live = (np.asarray(views)[:, 2] > 0) & (std > 1e-6 * np.maximum(np.abs(imgs).reshape(V, -1).max(axis=1), 1e-30))
    ref_views = live & (tan <= max_tan)
    zero = np.zeros((V, 2))
    none = dict(view_offset=zero, whole=False, whole_share=float("nan"), score_before=float("nan"),
                score_after=float("nan"), median_gain=float("nan"), applied=False, refined=0)
    if ref_views.sum() < 3:
        return none
    wrap = mode == "wrap"
    base = h - float(offset)
    p = float(offset) * t
    # sample texels: away from the border where it is clamped, a regular subgrid of at most max_samples
    reach = np.abs(base).max() * tan[live].max() + search + 1.0 + np.abs(p[live]).max()
    m = 0 if wrap else int(min(math.ceil(reach), (min(H, W) - 1) // 4))
    rows, cols = np.arange(m, H - m), np.arange(m, W - m)
    stride = max(1, int(math.ceil(math.sqrt(len(rows) * len(cols) / max_samples))))
    yy, xx = np.meshgrid(rows[::stride].astype(np.float64), cols[::stride].astype(np.float64), indexing="ij")
    xs, ys = xx.ravel(), yy.ravel()
    bs = base[ys.astype(np.int64), xs.astype(np.int64)]
    li = np.flatnonzero(live)
    im = np.ascontiguousarray(imgs[li])
    tl = np.ascontiguousarray(t[li])
    in_ref = ref_views[li]
    g = np.arange(-3, 4) * (search / 3.0)
    grid = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    fine = np.stack(np.meshgrid(np.arange(-3, 4) * 0.05, np.arange(-3, 4) * 0.05, indexing="ij"), -1).reshape(-1, 2)
    pl = p[li]
    coarse = np.concatenate([pl[:, None] + grid[None], np.rint(pl)[:, None] + _UNIT[None]], axis=1)

    def references(shift, b):
        """Leave-one-out mean of the standardised displaced reference views, standardised, (Vl, n)."""
        cur = _standardise(_sample_views(im, xs, ys, b, tl, np.ascontiguousarray(shift), wrap))
        tot = cur[in_ref].sum(axis=0)
        ref = np.where(in_ref[:, None], tot[None] - cur, tot[None])
        return _standardise(ref)

    def best(cands, ref, b):
        sc = _shift_scores(im, xs, ys, b, tl, np.ascontiguousarray(cands), ref, wrap)
        k = np.argmax(sc, axis=1)
        return cands[np.arange(len(cands)), k], sc[np.arange(len(cands)), k]

    s = pl.copy()
    ref = references(s, bs)
    for it in range(max(1, int(iterations))):
        s, _ = best(coarse, ref, bs)
        s, score = best(s[:, None] + fine[None], ref, bs)
        ref = references(s, bs)
    # the plane's prediction scored against the same (final) reference
    before = _shift_scores(im, xs, ys, bs, tl, np.ascontiguousarray(pl[:, None]), ref, wrap)[:, 0]
    fp, fs = np.abs(pl - np.rint(pl)), np.abs(s - np.rint(s))
    frac = fp > 0.2
    share = float(np.mean(fs[frac] < 0.1)) if frac.sum() >= 8 else float("nan")
    whole = bool(share >= 0.5)
    if whole:  # a translation per view, by whole texels: no height field
        b0 = np.zeros_like(bs)
        si = np.rint(s)
        s, score = best(si[:, None] + _UNIT[None], references(si, b0), b0)
    gain = float(np.median(score - before)) if not whole else float("nan")
    applied = whole or gain >= (MIN_VIEW_GAIN if min_view_gain is None else min_view_gain)
    off = np.zeros((V, 2))
    if applied:
        off[li] = s - pl
    return dict(view_offset=off, whole=whole, whole_share=share, score_before=float(np.mean(before)),
                score_after=float(np.mean(score)), median_gain=gain, applied=bool(applied), refined=int(len(li)))


def register_block(values, views, height, mode="nearest", out=None, view_offset=None):
    """Resample every view of a block so that texel ``X`` shows surface point ``X``.

    ``registered[X, v] = values[X - height(X) t_v - view_offset_v, v]`` (bilinear,
    :func:`view_shifts`): the inverse of the rectification model of the module docstring,
    with the per-view translation of :func:`refine_view_shifts`. Where a view's displacement
    is a whole number of texels everywhere (:func:`pilefit.parallax.whole_views`), its texels
    are copied, not blended; the taps are :func:`pilefit.parallax.registration_taps`, those a
    registered read of a file takes (:class:`pilefit.registered.RegisteredBTF`).

    Parameters
    ----------
    values : (h, w, V, L, C) float array.
    views : (V, 3) view directions.
    height : (h, w) height map, texels (e.g. ``estimate_height(...)["height"]``).
    mode : ``'nearest'`` or ``'wrap'``.
    out : optional (h, w, V, L, C) float32 array to write into.
    view_offset : optional (V, 2) texels (dcol, drow), e.g. ``estimate_height(...)["view_offset"]``.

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
    e = np.zeros((V, 2)) if view_offset is None else np.asarray(view_offset, dtype=np.float64)
    if e.shape != (V, 2) or not np.all(np.isfinite(e)):
        raise RegistrationError(f"view_offset must be a finite ({V}, 2) array, got shape {e.shape}")
    if out is None:
        out = np.empty(vals.shape, np.float32)
    whole = whole_views(h, t, e)
    texels = np.arange(H * W)
    for v in range(V):
        idx, w = registration_taps(h, t, e, texels, [v], whole, mode)
        src = vals[:, :, v].reshape(H * W, L * C)
        if whole[v]:  # whole texels: a copy
            out[:, :, v] = src[idx[:, 0, 0]].reshape(H, W, L, C)
        else:
            out[:, :, v] = np.einsum("nk,nkc->nc", w[:, 0], src[idx[:, 0]]).reshape(H, W, L, C)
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
    if not np.any(est["height"]) and not np.any(est["view_offset"]):  # flat, or no parallax: nothing to resample
        return np.asarray(values, dtype=np.float32).copy(), est
    return register_block(values, views, est["height"], mode=mode, view_offset=est["view_offset"]), est


def btf_view_images(btf):
    """One image per view of a BTF file: the mean over lights and channels, (V, H, W) float64.

    As :func:`view_images` of the whole decoded BTF, computed on the factors where the colour
    model is linear (:meth:`pilefit.btf.BTF.view_means`), so the state is never decoded whole.
    """
    img = np.moveaxis(np.asarray(btf.view_means(), dtype=np.float64), -1, 0)
    return np.where(np.isfinite(img), img, 0.0)


def write_height_map(btf, out_height, progress=None, **estimate_kw):
    """The pipeline's ``register`` stage: a BTF file in, its height map out (a texture).

    Estimates the height (:func:`estimate_height`, ``mode='nearest'``: measured images are not
    periodic) from the per-view images (:func:`btf_view_images`) and writes it as an OpenEXR
    texture, atomically: channels ``height``, ``relative``, ``confidence``; header attributes
    ``pilefit.register.*``: offset, tilt, note, views_used, model, view_offsets (the per-view
    displacements, ``dcol drow`` per view in the file's view order) and the record of the
    source BTF, ``source_name``, ``source_size``, ``source_sha256`` (:func:`pilefit.registered.source_record`).
    The fit reads the BTF through it (:func:`pilefit.registered.open_fitted`, the map checked
    against the BTF by :func:`pilefit.registered.read_height_map`); nothing is resampled or rewritten.

    Parameters
    ----------
    btf : pilefit.btf.BTF or path
    out_height : path
    progress : callable(str), optional   one line per step.
    estimate_kw : options of :func:`estimate_height` (``mode`` is ``'nearest'``).

    Returns
    -------
    dict  :func:`estimate_height`'s result (``height``, ``view_offset`` and the scalars).
    """
    from .btf import read_btf
    from .textures import write_texture

    src = read_btf(btf) if not hasattr(btf, "block") else btf
    est = estimate_height(btf_view_images(src), src.views, mode="nearest", **estimate_kw)
    (progress or (lambda s: None))(
        f"height: median {np.median(est['height']):.3f} texels, plane offset {est['offset']:.3f}, "
        f"tilt {est['tilt'][0]:+.4f} {est['tilt'][1]:+.4f}; {est['note']}")
    attrs = {f"pilefit.register.source_{k}": str(v) for k, v in source_record(src.path).items()}
    attrs.update({"pilefit.register.offset": repr(est["offset"]),
             "pilefit.register.tilt": " ".join(repr(float(a)) for a in est["tilt"]),
             "pilefit.register.note": est["note"], "pilefit.register.views_used": str(est["views_used"]),
             "pilefit.register.model": est["model"],
             "pilefit.register.view_offsets": " ".join(repr(round(float(a), 9)) for a in est["view_offset"].ravel())})
    write_texture(out_height, {k: est[k].astype(np.float32) for k in ("height", "relative", "confidence")},
                  attributes=attrs, require=())
    return est


def register_btf_file(btf, out_btf, out_height, block=32, progress=None, **estimate_kw):
    """A registered copy of a BTF file: its height map (:func:`write_height_map`) and the resampled BTF.

    The pipeline does not write the copy (the fit reads through the height map,
    :class:`pilefit.registered.RegisteredBTF`); this is for tools that need the registered
    values as a file. They are read block by block through the height map as written (its
    float32 channels) and written as a DFMF file with the source's K, colour model, scalar and
    cosine convention, atomically, so memory stays at a block.

    Parameters
    ----------
    btf : pilefit.btf.BTF or path
    out_btf, out_height : paths   written atomically (temporary name, then renamed).
    block : int   texels per side of the blocks.
    progress : callable(str), optional   one line per step.
    estimate_kw : options of :func:`estimate_height` (``mode`` is ``'nearest'``).

    Returns
    -------
    dict  :func:`estimate_height`'s result (without the maps) plus ``halo`` (the largest
        displacement, texels, rounded up, plus 1) and the writer's dict.
    """
    from .btf import read_btf
    from .btf.dfmf_write import write_btf
    from .registered import open_fitted

    src = read_btf(btf) if not hasattr(btf, "block") else btf
    W, H = src.width, src.height
    say = progress or (lambda s: None)
    est = write_height_map(src, out_height, progress=say, **estimate_kw)
    reg = open_fitted(src, out_height)
    t = view_shifts(src.views)
    halo = int(math.ceil(float(np.max(np.abs(est["height"]).max() * np.hypot(t[:, 0], t[:, 1])
                                      + np.abs(est["view_offset"]).max(axis=1))))) + 1
    rows, texels = len(src.views) * len(src.lights), W * H
    k = max(src.components)
    lossless = k >= min(rows, texels)
    scalar = {2: "half", 4: "float", 8: "double"}[src.scalar_size]
    res = write_btf(out_btf, reg.block, src.lights, src.views, n_components=None if lossless else k,
                    colour_model=src.colour_model, scalar=scalar, cosine_divided=src.cosine_divided,
                    width=W, height=H, block_size=block)
    say(f"registered BTF: {W} x {H} texels, K = {'lossless' if lossless else k}, halo {halo} texels")
    return dict({k_: v for k_, v in est.items() if k_ not in ("height", "relative", "confidence")},
                halo=halo, write=res)
