"""Diagnostic figures of fitted SVBRDF parameters (issue 5's diagnostics, issue 6's pictures).

Every ``plot_*`` function takes params dicts (keys of ``docs/developing.md``, arrays of leading
shape ``(H, W)``) and writes one PNG atomically (a temporary file in the same folder, then
``os.replace``), so an interrupted run never leaves a half-written figure. 2D maps use
matplotlib's object API (no pyplot state, no display); the SGGX ellipsoid glyphs use PyVista
off-screen (``pyvista.OFF_SCREEN`` is set inside the function, never at import; VTK falls back
to EGL / OSMesa without an X server).

Image conventions: a texture is drawn with row 0 at the top, as stored; the texture frame has
``x`` to the right and ``y`` toward row 0 (up), so a tangent ``(tx, ty)`` is drawn as an arrow
``(tx, ty)`` on the page. Colours of albedo maps are linear RGB scaled by an exposure (the
99th percentile of the luminance maps to 1) and sRGB-encoded.

:func:`parameter_errors` (the numbers behind :func:`plot_error_maps`) is a pure function the
benchmarks reuse: angle errors modulo the model's symmetries and relative errors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pilefit.atomic import atomic_path
from pilefit.model import eval_brdf, luminance, quat_to_matrix

__all__ = [
    "parameter_errors",
    "error_summary",
    "to_srgb",
    "preview_render",
    "plot_psnr_map",
    "glyph_mesh",
    "plot_ellipsoid_glyphs",
    "plot_tangent_field",
    "plot_histograms",
    "plot_error_maps",
    "plot_before_after",
    "texture_preview",
]


# --------------------------------------------------------------------------- checks, output


def _texel_shape(params, where="params"):
    """(H, W) of a params dict, from ``basis``; ValueError naming the problem."""
    if "basis" not in params:
        raise ValueError(f"{where}: missing key 'basis'")
    q = np.asarray(params["basis"])
    if q.ndim != 3 or q.shape[-1] != 4:
        raise ValueError(f"{where}: 'basis' must have shape (H, W, 4), got {q.shape}")
    return q.shape[:2]


def _get(params, key, shape, channels=None, where="params", allow_nan=False):
    """``params[key]`` as float64, checked to be (H, W) or (H, W, channels) and finite
    (``allow_nan``: non-finite values are allowed, for maps where they mean "no data")."""
    if key not in params:
        raise ValueError(f"{where}: missing key {key!r}")
    a = np.asarray(params[key], dtype=np.float64)
    want = tuple(shape) + ((channels,) if channels else ())
    if a.shape != want:
        raise ValueError(f"{where}: {key!r} must have shape {want}, got {a.shape}")
    if not allow_nan and not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: {key!r} contains NaN or Inf")
    return a


def _psnr(params, shape):
    """The PSNR map (H, W) with non-finite texels (no data) as NaN; ValueError if none is finite."""
    p = _get(params, "psnr", shape, allow_nan=True)
    p = np.where(np.isfinite(p), p, np.nan)
    if not np.isfinite(p).any():
        raise ValueError("params: 'psnr' has no finite value")
    return p


def _frames(params, where="params"):
    """Rotation matrices (H, W, 3, 3) of ``basis``."""
    _texel_shape(params, where)
    q = np.asarray(params["basis"], dtype=np.float64)
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{where}: 'basis' contains NaN or Inf")
    try:
        return quat_to_matrix(q)
    except ValueError as e:
        raise ValueError(f"{where}: 'basis': {e}") from None


def _atomic_write(path, write):
    """Call ``write(tmp_path)`` then rename to ``path``; the temporary is removed on failure."""
    path = Path(path)
    with atomic_path(path) as tmp:
        write(str(tmp))
    return path


def _figure(ncols, nrows=1, size=3.6):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size * ncols, size * nrows * 0.92), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _save(fig, path, dpi=100):
    return _atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))


# --------------------------------------------------------------------------- numbers


def _nearest_scale_relabelling(R, sigma, n_ref):
    """Equivalent basis and sigmas of the same ``S`` (up to scale) whose unit axis is nearest ``n_ref``.

    ``S = R diag(sx^2, sy^2, 1) R^T`` divided by ``sx^2`` is ``[b n t] diag((sy/sx)^2, 1/sx^2, 1)
    [b n t]^T`` (a cyclic, hence proper, relabelling); divided by ``sy^2`` it is ``[n t b]
    diag(1/sy^2, (sx/sy)^2, 1) [n t b]^T``. Eq. 5 is scale invariant, so all three describe the
    same BRDF with the same ks. ``R`` (..., 3, 3), ``sigma`` (..., 2), ``n_ref`` (..., 3).
    Guard: a zero sigma cannot carry the unit scale, so that relabelling is never chosen.
    """
    sx, sy = sigma[..., 0], sigma[..., 1]
    t, b, n = R[..., :, 0], R[..., :, 1], R[..., :, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        cands = [
            (np.stack([t, b, n], -1), np.stack([sx, sy], -1), np.abs(np.sum(n * n_ref, -1))),
            (np.stack([b, n, t], -1), np.stack([sy / sx, 1 / sx], -1),
             np.where(sx > 0, np.abs(np.sum(t * n_ref, -1)), -1.0)),
            (np.stack([n, t, b], -1), np.stack([1 / sy, sx / sy], -1),
             np.where(sy > 0, np.abs(np.sum(b * n_ref, -1)), -1.0)),
        ]
    k = np.argmax(np.stack([c[2] for c in cands], -1), axis=-1)
    R_out = np.choose(k[..., None, None], [c[0] for c in cands])
    s_out = np.choose(k[..., None], [c[1] for c in cands])
    return R_out, s_out


def parameter_errors(params, truth, floor=1e-6):
    """Per-texel errors of fitted parameters against a ground truth, modulo the model's symmetries.

    The SGGX matrix ``S = R diag(sx^2, sy^2, 1) R^T`` (eq. 5) does not change under ``t ~ -t``,
    ``n ~ -n``, and the exchange of ``t`` and ``b`` together with ``sx`` and ``sy``; and eq. 5
    depends on ``S`` only up to scale, so the fit may carry its unit standard deviation on any
    axis: the fit is first rewritten with the unit axis nearest the true normal
    (:func:`_nearest_scale_relabelling`, ``S`` and the BRDF unchanged). The fit's
    axes are paired with the truth's by the order of the standard deviations: where
    ``(sx - sy)`` and ``(sx_true - sy_true)`` have opposite signs the fit's ``b`` and swapped
    sigma are compared with the truth's ``t`` and sigma (``swapped`` is True there). For a
    nearly isotropic texel the tangent error is therefore not meaningful.

    Parameters
    ----------
    params, truth : dict with ``basis`` (H, W, 4), ``sigma`` (H, W, 2), ``ks``, ``kd`` (H, W, 3)
    floor : float
        Guard of the relative errors: the denominator is ``max(|truth|, floor)``, so a zero
        true value gives ``|fit| / floor`` instead of a division by zero.

    Returns
    -------
    dict of (H, W) arrays
        ``tangent_deg`` : angle between the paired tangent axes, degrees in [0, 90];
        ``normal_deg`` : angle between the normals modulo ``n ~ -n``, degrees in [0, 90];
        ``sigma_rel`` : ``|sigma' - sigma_true| / |sigma_true|`` (2-vectors, after pairing);
        ``ks_rel``, ``kd_rel`` : ``|k - k_true| / |k_true|`` (RGB vector norms);
        ``swapped`` : bool, the fit's axes were exchanged for the comparison.
    """
    shape = _texel_shape(params, "params")
    if _texel_shape(truth, "truth") != shape:
        raise ValueError(f"truth: texel shape {_texel_shape(truth, 'truth')} differs from params' {shape}")
    R, Rt = _frames(params, "params"), _frames(truth, "truth")
    s = _get(params, "sigma", shape, 2)
    st = _get(truth, "sigma", shape, 2, "truth")
    R, s = _nearest_scale_relabelling(R, s, Rt[..., :, 2])
    swapped = (s[..., 0] - s[..., 1]) * (st[..., 0] - st[..., 1]) < 0
    axis = np.where(swapped[..., None], R[..., :, 1], R[..., :, 0])
    s_pair = np.where(swapped[..., None], s[..., ::-1], s)

    def angle(u, v):
        # atan2(|u x v|, |u . v|): accurate near 0 (arccos is not), modulo u ~ -u
        return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.abs(np.sum(u * v, axis=-1))))

    def rel(a, b):
        return np.linalg.norm(a - b, axis=-1) / np.maximum(np.linalg.norm(b, axis=-1), floor)

    return {
        "tangent_deg": angle(axis, Rt[..., :, 0]),
        "normal_deg": angle(R[..., :, 2], Rt[..., :, 2]),
        "sigma_rel": rel(s_pair, st),
        "ks_rel": rel(_get(params, "ks", shape, 3), _get(truth, "ks", shape, 3, "truth")),
        "kd_rel": rel(_get(params, "kd", shape, 3), _get(truth, "kd", shape, 3, "truth")),
        "swapped": swapped,
    }


def error_summary(errors, mask=None):
    """Median, 95th percentile and max of each float map of :func:`parameter_errors`.

    ``mask`` (H, W) bool selects texels (e.g. ``valid`` or anisotropic ones). Returns
    ``{key: {"median": .., "p95": .., "max": ..}}``.
    """
    out = {}
    for k, v in errors.items():
        if v.dtype == bool:
            continue
        x = v[mask] if mask is not None else v.ravel()
        if x.size == 0:
            out[k] = {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
            continue
        out[k] = {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(x.max())}
    return out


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


# --------------------------------------------------------------------------- drawing helpers


def _luminance_image(params, key, shape):
    """A (H, W) grey background from a params key ('ks', 'kd', 'psnr', ...) or an array."""
    if key is None:
        return None
    if isinstance(key, str):
        a = _get(params, key, shape, 3 if key in ("ks", "kd") else None)
    else:
        a = np.asarray(key, dtype=np.float64)
        if a.shape[:2] != tuple(shape) or a.ndim not in (2, 3):
            raise ValueError(f"background must have shape {tuple(shape)} or {tuple(shape) + (3,)}, got {a.shape}")
    if a.ndim == 3:
        a = luminance(a)
    lo, hi = np.percentile(a, [1, 99])
    return np.clip((a - lo) / (hi - lo if hi > lo else 1.0), 0, 1)


def _draw_tangents(ax, params, stride, background, marks=True, title=None):
    """Tangent arrows (coloured by their oriented azimuth) over a grey image; returns smoothness."""
    from pilefit.post import tangent_disagreement, tangent_smoothness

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
        overlay[m] = (1.0, 0.0, 0.0, 0.3)
        ax.imshow(overlay, interpolation="nearest")
    stride = max(1, max(H, W) // 32) if stride is None else max(1, int(stride))
    off = stride // 2
    ii, jj = np.mgrid[off:H:stride, off:W:stride]
    u, v = t[ii, jj, 0], t[ii, jj, 1]
    az = np.degrees(np.arctan2(v, u)) % 360
    # Arrow length ~ the in-plane length of t (a tangent standing up looks short); "uv" angles
    # are on the page, so +v is up = toward row 0 = the texture's +y.
    ax.quiver(jj, ii, u, v, az, cmap="hsv", clim=(0, 360), angles="uv", scale_units="xy",
              scale=1.0 / (0.9 * stride), pivot="middle", width=0.005, headwidth=3.5, headlength=4,
              edgecolor="k", linewidth=0.3)
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    sm = tangent_smoothness(params["basis"])
    ax.set_title(f"{title + ': ' if title else ''}{100 * sm['disagree_share']:.1f}% pairs disagree, "
                 f"mean {sm['mean_angle_deg']:.0f} deg", fontsize=9)
    return sm


def _map(ax, fig, img, title, cmap="viridis", vmin=None, vmax=None, label=None):
    im = ax.imshow(img, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)
    if cmap is not None and np.ndim(img) == 2:
        fig.colorbar(im, ax=ax, shrink=0.8, label=label)


# --------------------------------------------------------------------------- figures


def plot_psnr_map(params, path, background=None):
    """Map of the per-texel angular PSNR (dB), optionally over a grey image.

    ``background``: None, a params key (``"ks"``, ``"kd"``) or an (H, W[, 3]) array; drawn in
    grey with the PSNR on top at 65% opacity. Non-finite PSNR (texels without data) are left
    out and counted in the title. Returns the written path.
    """
    shape = _texel_shape(params)
    psnr = _psnr(params, shape)
    fig, axes = _figure(1, size=5.0)
    ax = axes[0, 0]
    bg = _luminance_image(params, background, shape)
    if bg is not None:
        ax.imshow(bg, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    lo, hi = np.nanpercentile(psnr, [1, 99])
    im = ax.imshow(np.ma.masked_invalid(psnr), cmap="magma", vmin=lo, vmax=hi if hi > lo else lo + 1,
                   alpha=0.65 if bg is not None else 1.0, interpolation="nearest")
    fig.colorbar(im, ax=ax, shrink=0.85, label="PSNR (dB)")
    ax.set_xticks([])
    ax.set_yticks([])
    nodata = int(np.sum(~np.isfinite(psnr)))
    ax.set_title(f"angular PSNR: median {np.nanmedian(psnr):.1f} dB, 5th pct {np.nanpercentile(psnr, 5):.1f} dB"
                 + (f", {nodata} texels without data" if nodata else ""), fontsize=9)
    return _save(fig, path)


def glyph_mesh(params, stride=8, resolution=(16, 10)):
    """Triangle mesh of SGGX ellipsoid glyphs on every ``stride``-th texel (PyVista PolyData).

    Glyph ``g`` at texel ``(i, j)`` is the unit sphere mapped by
    ``p = c + size R diag(sx, sy, 1) u``, with centre ``c = (j, H - 1 - i, 0)`` in the texture
    frame and ``size = 0.45 stride / max(sx, sy, 1)``. Returns ``(mesh, (rows, cols))``; the
    points of glyph ``g`` are ``mesh.points[g * M:(g + 1) * M]`` with ``M`` points per sphere.
    """
    import pyvista as pv

    shape = _texel_shape(params)
    R = _frames(params)
    sig = _get(params, "sigma", shape, 2)
    H, W = shape
    stride = max(1, int(stride))
    off = stride // 2
    ii, jj = np.mgrid[off:H:stride, off:W:stride]
    ii, jj = ii.ravel(), jj.ravel()
    sphere = pv.Sphere(radius=1.0, theta_resolution=resolution[0], phi_resolution=resolution[1])
    u = np.asarray(sphere.points, dtype=np.float64)
    tri = np.asarray(sphere.faces).reshape(-1, 4)  # (3, a, b, c) triangles
    s3 = np.concatenate([sig[ii, jj], np.ones((ii.size, 1))], axis=-1)
    size = 0.45 * stride / np.max(s3, axis=-1)
    centres = np.stack([jj, H - 1 - ii, np.zeros_like(ii)], -1).astype(np.float64)
    pts = np.einsum("gab,gb,pb->gpa", R[ii, jj], s3 * size[:, None], u) + centres[:, None, :]
    faces = tri[None].repeat(ii.size, 0)
    faces[..., 1:] += (np.arange(ii.size) * len(u))[:, None, None]
    return pv.PolyData(pts.reshape(-1, 3), faces.reshape(-1)), (ii, jj)


def plot_ellipsoid_glyphs(params, path, stride=8, color_by="ks", window_size=(900, 800)):
    """SGGX ellipsoids on a grid of texels, rendered with PyVista off-screen.

    Each glyph is a unit sphere scaled by ``(sx, sy, 1)`` along ``(t, b, n)`` and rotated by the
    texel's basis (the ellipsoid whose projected area is ``sigma(w)``, SPEC 1), centred on its
    texel in the texture frame (x right, y up = toward row 0, z out). Glyphs are normalised per
    texel to ``0.45 * stride / max(sx, sy, 1)``: the shape and orientation are exact, the size
    is not comparable between texels. Coloured by the luminance of ``ks``, by ``psnr`` or by the
    anisotropy ``sy / sx`` (``color_by`` in {"ks", "psnr", "anisotropy"}).
    """
    import pyvista as pv

    shape = _texel_shape(params)
    sig = _get(params, "sigma", shape, 2)
    if color_by == "ks":
        scal, label = luminance(_get(params, "ks", shape, 3)), "ks luminance"
    elif color_by == "psnr":
        scal, label = _psnr(params, shape), "PSNR (dB)"
        scal = np.where(np.isfinite(scal), scal, np.nanmin(scal))
    elif color_by == "anisotropy":
        scal, label = sig.max(-1) / np.maximum(sig.min(-1), 1e-12), "sigma max / min"
    else:
        raise ValueError(f"color_by must be 'ks', 'psnr' or 'anisotropy', got {color_by!r}")
    mesh, (ii, jj) = glyph_mesh(params, stride)
    mesh.point_data[label] = np.repeat(scal[ii, jj], mesh.n_points // ii.size)
    stride = max(1, int(stride))

    pv.OFF_SCREEN = True
    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    try:
        plotter.set_background("white")
        lo, hi = np.nanpercentile(scal[ii, jj], [1, 99])
        plotter.add_mesh(mesh, scalars=label, cmap="viridis", smooth_shading=True,
                         clim=(lo, hi if hi > lo else lo + 1e-6),
                         scalar_bar_args={"title": label, "color": "black", "vertical": True,
                                          "position_x": 0.88, "position_y": 0.2, "height": 0.6})
        # seen from beyond the bottom edge of the texture, 55 degrees above the surface, the
        # whole grid in view (outliers beyond the 1-99 percentile colour range are clamped)
        el = np.radians(55)
        plotter.view_vector((0.0, -np.cos(el), np.sin(el)), viewup=(0.0, 0.0, 1.0))
        plotter.reset_camera()
        plotter.camera.zoom(1.15)
        plotter.add_text(f"SGGX ellipsoids (x right, y up), every {stride} texels; colour: {label}",
                         font_size=9, color="black", position="upper_left")
        _atomic_write(path, lambda tmp: plotter.screenshot(tmp))
    finally:
        plotter.close()
    return Path(path)


def plot_tangent_field(params, path, stride=None, background="ks"):
    """Fiber tangents projected on the texture plane, as arrows over a grey image.

    Arrows are coloured by their oriented azimuth (cyclic colour map), so a flipped texel shows
    as a jump of colour and an opposite arrow; texels at a disagreement (negative dot with a
    neighbour) are tinted red. ``stride``: texels between arrows (default: about 32 arrows
    across). ``background``: a params key, an array or None.
    """
    fig, axes = _figure(1, size=6.0)
    _draw_tangents(axes[0, 0], params, stride, background)
    return _save(fig, path)


def plot_before_after(before, after, path, stride=None, background="ks"):
    """Tangent fields before and after post-processing, side by side, with their smoothness."""
    fig, axes = _figure(2, size=5.5)
    _draw_tangents(axes[0, 0], before, stride, background, title="before")
    _draw_tangents(axes[0, 1], after, stride, background, title="after")
    return _save(fig, path)


def plot_histograms(params, path):
    """Histograms of sx, sy, ks and kd luminance, PSNR and the normal's tilt from +z (degrees).

    Panels whose key is absent (e.g. ``psnr`` before fitting) say so instead of failing.
    """
    shape = _texel_shape(params)
    R = _frames(params)
    fig, axes = _figure(3, 2, size=3.4)

    def hist(ax, x, title, log=False):
        x = np.asarray(x, dtype=np.float64).ravel()
        if log:
            x = x[x > 0]
            bins = np.geomspace(x.min(), x.max() * 1.0001, 50) if x.size and x.max() > x.min() else 50
            ax.set_xscale("log")
        else:
            bins = 50
        ax.hist(x, bins=bins, color="steelblue")
        if x.size:
            ax.axvline(np.median(x), color="k", lw=1)
        ax.set_title(f"{title} (median {np.median(x):.3g})" if x.size else title, fontsize=9)

    sig = _get(params, "sigma", shape, 2)
    ax = axes[0, 0]
    lo, hi = max(sig.min(), 1e-4), max(sig.max(), 2e-4)
    bins = np.geomspace(lo, hi * 1.0001, 50)
    ax.hist(sig[..., 0].ravel(), bins=bins, alpha=0.6, label="sx")
    ax.hist(sig[..., 1].ravel(), bins=bins, alpha=0.6, label="sy")
    ax.set_xscale("log")
    ax.legend(fontsize=8)
    ax.set_title(f"sigma (median sx {np.median(sig[..., 0]):.3g}, sy {np.median(sig[..., 1]):.3g})", fontsize=9)
    tilt = np.degrees(np.arccos(np.clip(np.abs(R[..., 2, 2]), 0, 1)))
    panels = [("ks", "ks luminance", True), ("kd", "kd luminance", True), ("psnr", "PSNR (dB)", False)]
    for ax, (key, title, log) in zip([axes[0, 1], axes[0, 2], axes[1, 0]], panels):
        if key in params:
            x = _psnr(params, shape) if key == "psnr" else _get(params, key, shape, 3)
            x = luminance(x) if x.ndim == 3 else x[np.isfinite(x)]
            hist(ax, x, title, log)
        else:
            ax.text(0.5, 0.5, f"no {key!r}", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(title, fontsize=9)
    hist(axes[1, 1], tilt, "normal tilt from +z (deg)")
    hist(axes[1, 2], sig.max(-1) / np.maximum(sig.min(-1), 1e-12), "anisotropy sigma max/min")
    return _save(fig, path)


def plot_error_maps(params, truth, path):
    """Maps of :func:`parameter_errors`: tangent and normal angle errors (degrees, modulo the
    symmetries) and relative errors of sigma, ks and kd, with their medians."""
    err = parameter_errors(params, truth)
    fig, axes = _figure(5, size=3.3)
    # colour ranges: 0 to the 99th percentile, but at least 1 degree / 1% so that rounding
    # noise of a perfect fit shows as black
    panels = [("tangent_deg", "tangent error (deg)", 1.0), ("normal_deg", "normal error (deg)", 1.0),
              ("sigma_rel", "sigma rel. error", 0.01), ("ks_rel", "ks rel. error", 0.01),
              ("kd_rel", "kd rel. error", 0.01)]
    for ax, (k, title, least) in zip(axes[0], panels):
        e = err[k]
        top = max(float(np.percentile(e, 99)), least)
        _map(ax, fig, e, f"{title}\nmedian {np.median(e):.3g}, p95 {np.percentile(e, 95):.3g}", "inferno", 0, top)
    return _save(fig, path)


def texture_preview(params, path):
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
    _map(axes[1, 1], fig, az, "tangent azimuth (deg)", "twilight", 0, 360)
    both = np.concatenate([sig[..., 0], sig[..., 1]], axis=1)
    hi = float(np.percentile(both, 99))
    _map(axes[1, 2], fig, both, "sx | sy", "viridis", 0, hi if hi > 0 else 1)
    if "psnr" in params:
        p = _psnr(params, shape)
        _map(axes[1, 3], fig, np.ma.masked_invalid(p), f"PSNR (dB), median {np.nanmedian(p):.1f}", "magma",
             *np.nanpercentile(p, [1, 99]))
    else:
        an = sig.max(-1) / np.maximum(sig.min(-1), 1e-12)
        _map(axes[1, 3], fig, an, "anisotropy sigma max/min", "viridis", 1, float(np.percentile(an, 99)))
    return _save(fig, path)
