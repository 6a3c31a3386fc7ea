"""Per-view refinement of the registration shifts by cross-view consistency (after the plane sweep)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .sampling import _check_height, _standardise, _tap
from .taps import RegistrationError, view_shifts

__all__ = ["refine_view_shifts", "MIN_VIEW_GAIN"]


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
