"""The matplotlib figures: before/after, histograms, error maps, texture preview, render comparison."""

from __future__ import annotations

import numpy as np

from pilefit.model import eval_brdf, luminance
from pilefit.post import tangent_disagreement, tangent_smoothness
from ._common import (_AZIMUTH_TEXT, _RED_TINT, _RED_TINT_TEXT, _arrow_stride, _figure, _frames, _get, _luminance_image,
                      _named, _psnr, _save, _texel_shape)
from .errors import parameter_errors
from .scales import choose_scale, histogram_bins, outside_note, robust_range


def to_srgb(rgb, scale=None):
    """Linear RGB (..., 3) -> sRGB in [0, 1] after dividing by ``scale``.

    ``scale`` defaults to the 99th percentile of the luminance (guard: 1 when that is 0).
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    if scale is None:
        scale = float(np.percentile(luminance(rgb), 99)) if rgb.size else 1.0
    scale = scale if scale > 0 else 1.0
    c = np.clip(rgb / scale, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def preview_render(params, light_azimuth_deg=0.0, light_elevation_deg=40.0):
    """The texture lit by a distant light, seen from straight above: ``f(wi, wo) cos_i`` (eq. 5).

    ``wo = (0, 0, 1)``; ``wi`` at the given azimuth (counter-clockwise from +x, texture frame)
    and elevation. Returns linear RGB radiance (H, W, 3) for unit irradiance.
    """
    shape = _texel_shape(params)
    a, e = np.radians(light_azimuth_deg), np.radians(light_elevation_deg)
    wi = np.array([np.cos(a) * np.cos(e), np.sin(a) * np.cos(e), np.sin(e)])
    wo = np.array([0.0, 0.0, 1.0])
    f = eval_brdf(wi, wo, np.asarray(params["basis"], np.float64), _get(params, "sigma", shape, 2),
                  _get(params, "ks", shape, 3), _get(params, "kd", shape, 3))
    return f * wi[2]


def _draw_tangents(ax, params, stride, background, marks=True, title=None):
    """Tangent arrows (coloured by their oriented azimuth) over a grey image; returns smoothness.

    The arrows' colour is the azimuth of ``t`` in the texture plane (cyclic ``hsv``, 0 deg = +x,
    90 deg = +y); :func:`_tangent_legends` draws the matching colour bar and the red-tint key.
    """
    shape = _texel_shape(params)
    R = _frames(params)
    t = R[..., :, 0]
    H, W = shape
    bg = _luminance_image(params, background, shape)
    # the grey image is dimmed into [0.35, 0.85] so that arrows of every colour stay visible
    bg = np.full(shape, 0.85) if bg is None else 0.35 + 0.5 * bg
    ax.imshow(bg, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    if marks:
        m = tangent_disagreement(params["basis"])["texels"]
        overlay = np.zeros(shape + (4,))
        overlay[m] = _RED_TINT
        ax.imshow(overlay, interpolation="nearest")
    stride = _arrow_stride(shape, stride)
    off = stride // 2
    ii, jj = np.mgrid[off:H:stride, off:W:stride]
    u, v = t[ii, jj, 0], t[ii, jj, 1]
    az = np.degrees(np.arctan2(v, u)) % 360
    # Arrow length ~ the in-plane length of t (a tangent standing up looks short); "uv" angles
    # are on the page, so +v is up = toward row 0 = the texture's +y.
    q = ax.quiver(jj, ii, u, v, az, cmap="hsv", clim=(0, 360), angles="uv", scale_units="xy",
                  scale=1.0 / (0.9 * stride), pivot="middle", width=0.005, headwidth=3.5, headlength=4,
                  edgecolor="k", linewidth=0.3)
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_xlabel(f"x (texels; an arrow every {stride})", fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    sm = tangent_smoothness(params["basis"])
    ax.set_title(f"{title + ': ' if title else ''}{100 * sm['disagree_share']:.1f}% of neighbour pairs "
                 f"disagree, mean angle {sm['mean_angle_deg']:.0f} deg", fontsize=9)
    return sm, q


def _tangent_legends(fig, axes, quiver):
    """Colour bar of the arrow azimuth and the key of the red tint, below ``axes``."""
    # deferred: matplotlib (~0.3 s to import) only when a figure is drawn
    from matplotlib.patches import Patch

    cb = fig.colorbar(quiver, ax=axes, orientation="horizontal", shrink=0.6, aspect=40, pad=0.02,
                      ticks=[0, 90, 180, 270, 360])
    cb.ax.set_xticklabels(["0 (+x)", "90 (+y)", "180 (-x)", "270 (-y)", "360"], fontsize=8)
    cb.set_label(_AZIMUTH_TEXT, fontsize=8)
    fig.legend(handles=[Patch(facecolor=_RED_TINT[:3], alpha=_RED_TINT[3], edgecolor="k", label=_RED_TINT_TEXT)],
               loc="outside lower center", fontsize=8, frameon=False)


def _map(ax, fig, img, title, cmap="viridis", vmin=None, vmax=None, label=None, norm=None):
    im = ax.imshow(img, cmap=cmap, vmin=None if norm else vmin, vmax=None if norm else vmax, norm=norm,
                   interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)
    if cmap is not None and np.ndim(img) == 2:
        fig.colorbar(im, ax=ax, shrink=0.8, label=label)
    return im


def plot_before_after(before, after, path, stride=None, background="ks", state=None):
    """Tangent fields before and after post-processing, side by side, with their smoothness,
    the colour key of the arrows and the key of the red tint."""
    fig, axes = _figure(2, size=5.5, height=6.2)
    _, q = _draw_tangents(axes[0, 0], before, stride, background, title="before")
    _draw_tangents(axes[0, 1], after, stride, background, title="after")
    fig.suptitle(_named(state, "fiber tangents before and after post-processing (section 4.3: sort sx <= sy, "
                              "flip regions against the dominant direction)"), fontsize=10)
    _tangent_legends(fig, axes[0, :], q)
    return _save(fig, path)


def _log_axis(ax):
    """Log x axis with ticks at 1, 2, 5 x 10^k written as plain numbers (readable over less
    than a decade too)."""
    # deferred: matplotlib (~0.3 s to import) only when a figure is drawn
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _with_outliers(label, n_lo, n_hi, x):
    """An axis label, plus the count of far outliers piled in the end bins and the full range."""
    n = n_lo + n_hi
    if n:
        label += f"\n{n} far outlier{'s' if n > 1 else ''} in the end bins\nall values: {x.min():.3g} to {x.max():.3g}"
    return label


def _hist(ax, x, title, unit="", log=None, pct=(1.0, 99.0)):
    """Histogram of the finite values of ``x`` over robust bins (:func:`histogram_bins`); the
    values outside are piled into the end bins and counted below the axis."""
    x = np.asarray(x, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        ax.text(0.5, 0.5, "no finite value", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(title, fontsize=9)
        return
    edges, n_lo, n_hi, log = histogram_bins(x, log=log, lo_pct=pct[0], hi_pct=pct[1])
    ax.hist(np.clip(x, edges[0], edges[-1]), bins=edges, color="steelblue")
    if log:
        _log_axis(ax)
    ax.axvline(np.median(x), color="k", lw=1)
    label = title + (f" ({unit})" if unit else "") + (", log scale" if log else "")
    ax.set_xlabel(_with_outliers(label, n_lo, n_hi, x), fontsize=7.5)
    ax.set_ylabel("texels", fontsize=8)
    ax.set_title(f"{title}: median {np.median(x):.3g}", fontsize=9)


def plot_histograms(params, path, state=None):
    """Histograms of sx and sy, ks and kd luminance, PSNR, the normal's tilt from +z (degrees)
    and the anisotropy ``max / min`` of (sx, sy).

    Bins span the values' range, or the 1st-99th percentile where far outliers would stretch it
    (:func:`histogram_bins`; logarithmic where the values span more than two decades); the
    outliers are counted under the axis and piled in the end bins, so a texel at a bound does
    not squash the histogram. Panels whose key is absent (e.g. ``psnr`` before
    fitting) say so instead of failing.
    """
    shape = _texel_shape(params)
    R = _frames(params)
    fig, axes = _figure(3, 2, size=3.6)
    fig.suptitle(_named(state, f"parameter histograms ({shape[0]} x {shape[1]} texels; vertical line: median)"),
                 fontsize=10)
    sig = _get(params, "sigma", shape, 2)
    ax = axes[0, 0]
    edges, n_lo, n_hi, log = histogram_bins(sig, log=True)
    for k, name in enumerate(("sx", "sy")):
        ax.hist(np.clip(sig[..., k].ravel(), edges[0], edges[-1]), bins=edges, alpha=0.6, label=name)
    _log_axis(ax)
    ax.legend(fontsize=8)
    ax.set_xlabel(_with_outliers("SGGX standard deviation (along n: 1), log scale", n_lo, n_hi, sig), fontsize=7.5)
    ax.set_ylabel("texels", fontsize=8)
    ax.set_title(f"sigma: median sx {np.median(sig[..., 0]):.3g}, sy {np.median(sig[..., 1]):.3g}", fontsize=9)
    tilt = np.degrees(np.arccos(np.clip(np.abs(R[..., 2, 2]), 0, 1)))
    panels = [("ks", "ks luminance", ""), ("kd", "kd luminance", ""), ("psnr", "angular PSNR", "dB")]
    for ax, (key, title, unit) in zip([axes[0, 1], axes[0, 2], axes[1, 0]], panels):
        if key in params:
            x = _psnr(params, shape) if key == "psnr" else luminance(_get(params, key, shape, 3))
            _hist(ax, x, title, unit, log=False if key == "psnr" else None)
        else:
            ax.text(0.5, 0.5, f"no {key!r}", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(title, fontsize=9)
    _hist(axes[1, 1], tilt, "normal tilt from +z", "deg", log=False, pct=(0.0, 100.0))
    _hist(axes[1, 2], sig.max(-1) / np.maximum(sig.min(-1), 1e-12), "anisotropy sigma max / min", log=True)
    return _save(fig, path)


def plot_error_maps(params, truth, path, state=None):
    """Maps of :func:`parameter_errors`: tangent and normal angle errors (degrees, modulo the
    symmetries) and relative errors of sigma, ks and kd (percent), with their medians.

    Colour ranges start at 0 (or, on a log scale, at the 1st percentile) and end at the 99th
    percentile (at least 1 degree / 1 %, so the rounding noise of a perfect fit is black); a
    map whose values span more than two decades is drawn on a log scale (a few texels with a
    near-zero true value have huge relative errors). Texels beyond the range are clamped to
    the end colour and counted.
    """
    # deferred: matplotlib (~0.3 s to import) only when a figure is drawn
    from matplotlib.colors import LogNorm

    err = parameter_errors(params, truth)
    fig, axes = _figure(5, size=3.4, height=3.9)
    fig.suptitle(_named(state, "errors of the fit against the ground truth (modulo t ~ -t, n ~ -n, t/b exchange, "
                              "scale of S)"), fontsize=10)
    panels = [("tangent_deg", "tangent error", "deg", 1.0, 1.0), ("normal_deg", "normal error", "deg", 1.0, 1.0),
              ("sigma_rel", "sigma relative error", "%", 100.0, 1.0), ("ks_rel", "ks relative error", "%", 100.0, 1.0),
              ("kd_rel", "kd relative error", "%", 100.0, 1.0)]
    for ax, (k, title, unit, scale, least) in zip(axes[0], panels):
        e = err[k] * scale
        head = f"{title}\nmedian {np.median(e):.3g} {unit}, 95th pct {np.percentile(e, 95):.3g} {unit}"
        if choose_scale(e) == "log":
            lo, hi, n_lo, n_hi = robust_range(np.log10(e), 1, 99)
            norm = LogNorm(10 ** lo, 10 ** max(hi, lo + np.log10(2)))
            n_lo, n_hi = int(np.sum(e < norm.vmin)), int(np.sum(e > norm.vmax))
            _map(ax, fig, np.clip(e, norm.vmin, norm.vmax), head, "inferno", label=f"{unit}, log scale", norm=norm)
        else:
            lo, hi, n_lo, n_hi = robust_range(e, 1, 99, least=least, zero=True)
            _map(ax, fig, e, head, "inferno", lo, hi, label=unit)
        note = outside_note(n_lo, n_hi, e.size)
        if note:
            ax.set_xlabel(note.replace(" (", "\n("), fontsize=7)
    return _save(fig, path)


def texture_preview(params, path, state=None):
    """A contact sheet of one state's SVBRDF for the report.

    Top row: the texture lit from +x and from +y (40 degrees elevation, seen from above,
    eq. 5 with F = 1, one exposure for both, so anisotropic highlights compare), kd and ks as
    sRGB (each with its own exposure, stated). Bottom row: the normal map (``n * 0.5 + 0.5``,
    the usual tangent-space encoding), the tangent azimuth (cyclic colours), sx and sy (one
    scale), and the PSNR when present (else the anisotropy sy / sx).
    """
    shape = _texel_shape(params)
    R = _frames(params)
    kd = _get(params, "kd", shape, 3)
    ks = _get(params, "ks", shape, 3)
    sig = _get(params, "sigma", shape, 2)
    fig, axes = _figure(4, 2, size=3.2)
    fig.suptitle(_named(state, f"SVBRDF texture ({shape[0]} x {shape[1]} texels; x right, y up = toward row 0)"),
                 fontsize=10)
    rx = preview_render(params, 0.0)
    ry = preview_render(params, 90.0)
    scale = max(float(np.percentile(luminance(np.concatenate([rx, ry])), 99)), 1e-12)
    _map(axes[0, 0], fig, to_srgb(rx, scale), "lit from +x (40 deg)", None)
    _map(axes[0, 1], fig, to_srgb(ry, scale), "lit from +y (40 deg)", None)
    for ax, k, name in ((axes[0, 2], kd, "kd"), (axes[0, 3], ks, "ks")):
        sc = max(float(np.percentile(luminance(k), 99)), 1e-12)
        _map(ax, fig, to_srgb(k, sc), f"{name} (white = luminance {sc:.3g})", None)
    n = R[..., :, 2] * np.where(R[..., 2:3, 2] < 0, -1.0, 1.0)
    _map(axes[1, 0], fig, np.clip(n * 0.5 + 0.5, 0, 1), "normal map (n/2 + 1/2)", None)
    t = R[..., :, 0]
    az = np.degrees(np.arctan2(t[..., 1], t[..., 0])) % 360
    _map(axes[1, 1], fig, az, "tangent azimuth (from +x)", "twilight", 0, 360, label="deg")
    both = np.concatenate([sig[..., 0], sig[..., 1]], axis=1)
    hi = float(np.percentile(both, 99))
    _map(axes[1, 2], fig, both, "sx | sy (0 to the 99th pct)", "viridis", 0, hi if hi > 0 else 1,
         label="SGGX std. dev. (along n: 1)")
    if "psnr" in params:
        p = _psnr(params, shape)
        lo, hi, _, _ = robust_range(p, 1, 99)
        _map(axes[1, 3], fig, np.ma.masked_invalid(p), f"angular PSNR, median {np.nanmedian(p):.1f} dB", "magma",
             lo, hi, label="dB (1st-99th pct)")
    else:
        an = sig.max(-1) / np.maximum(sig.min(-1), 1e-12)
        _map(axes[1, 3], fig, an, "anisotropy sigma max/min", "viridis", 1,
             max(float(np.percentile(an, 99)), 1.0 + 1e-6), label="ratio (1 to the 99th pct)")
    return _save(fig, path)


def _angles(w):
    """(theta, phi) in degrees of a unit direction (3,) in the local frame."""
    w = np.asarray(w, dtype=np.float64)
    return float(np.degrees(np.arccos(np.clip(w[2], -1, 1)))), float(np.degrees(np.arctan2(w[1], w[0])) % 360)


def plot_render_comparison(results, path, error_range=None, measured_label="measured (BTF)", state=None):
    """Measured | fitted | error for light-view pairs, one row each, labelled.

    Parameters
    ----------
    results : list of dict
        :func:`pilefit.render.render_comparison` results (``measured``, ``rendered``, ``error``
        (H, W, 3) in the BTF's unit ``f cos_i``; ``light``, ``view`` directions;
        ``light_index``, ``view_index``; ``rmse``).
    path : output PNG.
    error_range : float, optional
        Top of the error colour scale in percent; default the 99th percentile of all error
        panels (at least 1 %).
    measured_label : str   the title of the measured panels (e.g. that the BTF was read
        through its height map).
    state : str, optional   the state's name, in front of the title (as every per-state figure).

    The measured and fitted panels of a row share one exposure (the 99th percentile of the
    measured luminance is white, sRGB). The error panel is the luminance of
    ``|fitted - measured|`` in percent of that same reference, one scale for all rows.
    """
    # deferred: pilefit.render loads numba (~0.4 s), which the other figures does not need otherwise
    from pilefit.render import tonemap

    if not results:
        raise ValueError("plot_render_comparison: no light-view pair to show")
    refs, rels = [], []
    for r in results:
        ref = float(np.percentile(luminance(np.asarray(r["measured"], np.float64)), 99))
        ref = ref if ref > 0 else 1.0  # guard: an all-black measurement
        refs.append(ref)
        rels.append(100.0 * luminance(np.abs(np.asarray(r["error"], np.float64))) / ref)
    if error_range is None:
        error_range = robust_range(np.concatenate([e.ravel() for e in rels]), 0, 99, least=1.0, zero=True)[1]
    n = len(results)
    H, W = np.asarray(results[0]["measured"]).shape[:2]
    fig, axes = _figure(3, n, size=3.3, height=3.0 * n + 0.6)
    fig.suptitle(_named(state, "flat patch: measured BTF and the fitted SVBRDF rendered for the same light and view\n"
                        "(theta from the surface normal, phi counter-clockwise from +x; snapped to measured directions)"),
                 fontsize=10)
    im = None
    for row, (r, ref, rel) in enumerate(zip(results, refs, rels)):
        exposure = float(np.clip(-np.log2(ref), -60, 60))  # stops: the reference maps to 1
        lt, lp = _angles(r["light"])
        vt, vp = _angles(r["view"])
        a0, a1, a2 = axes[row]
        a0.imshow(tonemap(r["measured"], exposure), interpolation="nearest")
        a1.imshow(tonemap(r["rendered"], exposure), interpolation="nearest")
        im = a2.imshow(np.clip(rel, 0, error_range), cmap="inferno", vmin=0, vmax=error_range,
                       interpolation="nearest")
        a0.set_title(measured_label, fontsize=9)
        a1.set_title("fitted (eq. 5 rendered)", fontsize=9)
        a2.set_title(f"|fitted - measured|, RMSE {r['rmse']:.3g}", fontsize=9)
        a0.set_ylabel(f"pair {row + 1}: light theta {lt:.0f}, phi {lp:.0f} deg (#{r['light_index']})\n"
                      f"view theta {vt:.0f}, phi {vp:.0f} deg (#{r['view_index']})\n"
                      f"white = {ref:.3g} (f cos_i, both panels)", fontsize=8)
        for a in (a0, a1, a2):
            a.set_xticks([])
            a.set_yticks([])
    cb = fig.colorbar(im, ax=axes[:, 2], shrink=0.8)
    cb.set_label("luminance error (% of the measured 99th percentile)", fontsize=8)
    return _save(fig, path)
