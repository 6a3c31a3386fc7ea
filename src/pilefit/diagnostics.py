"""Diagnostic figures of fitted SVBRDF parameters (issue 5's diagnostics, issue 6's pictures).

Every ``plot_*`` function takes params dicts (keys of ``docs/developing.md``, arrays of leading
shape ``(H, W)``) and writes one PNG atomically (a temporary file in the same folder, then
``os.replace``), so an interrupted run never leaves a half-written figure. The PSNR map, the
SGGX ellipsoid glyphs and the tangent field are PyVista scenes rendered off-screen (EGL, no X
server: :func:`pilefit._diagnostics.scene.offscreen_backend`), each optionally also written as
a self-contained interactive HTML page (``html=``); the other figures use matplotlib's object
API (no pyplot state, no display). Every figure has a title, units, colour bars and legends;
colour and bin ranges are robust (percentiles, log where values span decades, outliers clamped
and counted: :mod:`pilefit._diagnostics.scales`).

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
from pilefit.post import relabel_unit_axis
from pilefit._diagnostics.scales import choose_scale, histogram_bins, outside_note, robust_range
from pilefit._diagnostics.summary import read_errors_tsv, state_summary, summary_html, summary_tsv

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
    "plot_render_comparison",
    "robust_range",
    "choose_scale",
    "histogram_bins",
    "state_summary",
    "read_errors_tsv",
    "summary_html",
    "summary_tsv",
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


def _figure(ncols, nrows=1, size=3.6, height=None):
    """A matplotlib Figure on the Agg canvas (no pyplot state) and its (nrows, ncols) axes;
    ``height`` in inches (default ``0.92 size nrows``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size * ncols, size * nrows * 0.92 if height is None else height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _save(fig, path, dpi=100):
    return _atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))


# --------------------------------------------------------------------------- numbers


def parameter_errors(params, truth, floor=1e-6):
    """Per-texel errors of fitted parameters against a ground truth, modulo the model's symmetries.

    The SGGX matrix ``S = R diag(sx^2, sy^2, 1) R^T`` (eq. 5) does not change under ``t ~ -t``,
    ``n ~ -n``, and the exchange of ``t`` and ``b`` together with ``sx`` and ``sy``; and eq. 5
    depends on ``S`` only up to scale, so the fit may carry its unit standard deviation on any
    axis: the fit is first rewritten with the unit axis nearest the true normal
    (:func:`pilefit.post.relabel_unit_axis`, ``S`` and the BRDF unchanged). The fit's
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
    R, s, _ = relabel_unit_axis(R, s, Rt[..., :, 2])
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
    """Tangent arrows (coloured by their oriented azimuth) over a grey image; returns smoothness.

    The arrows' colour is the azimuth of ``t`` in the texture plane (cyclic ``hsv``, 0 deg = +x,
    90 deg = +y); :func:`_tangent_legends` draws the matching colour bar and the red-tint key.
    """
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


#: RGBA of the tint on texels at a tangent disagreement (both figures and their legends).
_RED_TINT = (1.0, 0.0, 0.0, 0.3)
_RED_TINT_TEXT = "red tint: texel with a neighbour whose tangent points the opposite way (negative dot)"
_AZIMUTH_TEXT = "arrow colour: azimuth of t (deg, counter-clockwise from +x; 90 = +y = up)"


def _arrow_stride(shape, stride):
    """Texels between arrows: about 32 arrows across by default."""
    return max(1, max(shape) // 32) if stride is None else max(1, int(stride))


def _tangent_legends(fig, axes, quiver):
    """Colour bar of the arrow azimuth and the key of the red tint, below ``axes``."""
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


def _texel_plane(shape, z=0.0):
    """PyVista ImageData whose cells are the texels: texel (i, j) is the unit square centred on
    (j, H - 1 - i, z) (x right, y up = toward row 0). Cell arrays: :func:`_cells` of an (H, W) map."""
    import pyvista as pv

    H, W = shape
    return pv.ImageData(dimensions=(W + 1, H + 1, 1), spacing=(1.0, 1.0, 1.0), origin=(-0.5, -0.5, z))


def _cells(a):
    """(H, W[, C]) texel map -> the cell order of :func:`_texel_plane` (rows from the bottom)."""
    a = np.asarray(a)
    return np.ascontiguousarray(a[::-1].reshape((-1,) + a.shape[2:]))


def _scalar_bar(title, fmt="%.3g", n_labels=5):
    return {"title": title, "color": "black", "vertical": True, "position_x": 0.86, "position_y": 0.12,
            "height": 0.7, "width": 0.06, "fmt": fmt, "n_labels": n_labels, "title_font_size": 14,
            "label_font_size": 12}


def _top_view(plotter, zoom=1.0):
    """Look straight down on the texture plane (x right, y up), parallel projection."""
    plotter.view_xy()
    plotter.enable_parallel_projection()
    plotter.reset_camera()
    plotter.camera.zoom(zoom)


# --------------------------------------------------------------------------- figures


def plot_psnr_map(params, path, background=None, html=None, window_size=(820, 760)):
    """Map of the per-texel angular PSNR (dB), a PyVista scene seen from above.

    Texel (i, j) is a unit square at (j, H - 1 - i) (x right, y up = toward row 0); the colour
    range is the 1st to 99th percentile of the finite PSNR (texels beyond are clamped and
    counted in the title); texels without data (non-finite PSNR) are grey and counted.
    ``background``: None, a params key (``"ks"``, ``"kd"``) or an (H, W[, 3]) array drawn in grey
    beneath the PSNR at 65% opacity. ``html``: also write the interactive scene there. Returns
    the PNG path.
    """
    from pilefit._diagnostics.scene import add_title, new_plotter, write_scene

    shape = _texel_shape(params)
    psnr = _psnr(params, shape)
    bg = _luminance_image(params, background, shape)
    lo, hi, n_lo, n_hi = robust_range(psnr, 1, 99)
    H, W = shape
    nodata = int(np.sum(~np.isfinite(psnr)))
    fin = psnr[np.isfinite(psnr)]
    title = "angular PSNR per texel (dB)"
    lines = [title, f"median {np.median(fin):.1f} dB, 5th percentile {np.percentile(fin, 5):.1f} dB, "
             f"{100 * np.mean(fin > 20):.0f}% of texels above 20 dB",
             f"{H} x {W} texels, x right, y up (row 0 at the top)"]
    note = outside_note(n_lo, n_hi, psnr.size)
    if note:
        lines.append("colour range 1st-99th percentile; " + note)
    if nodata:
        lines.append(f"{nodata} texels without data (grey)")
    plotter = new_plotter(window_size)
    try:
        plane = _texel_plane(shape)
        plane.cell_data["PSNR (dB)"] = _cells(psnr)
        if bg is not None:
            under = _texel_plane(shape, z=-0.01)
            under.cell_data["grey"] = _cells(np.repeat(bg[..., None], 3, -1))
            plotter.add_mesh(under, scalars="grey", rgb=True, show_scalar_bar=False, lighting=False)
            lines.append(f"beneath: {background if isinstance(background, str) else 'image'} luminance in grey")
        plotter.add_mesh(plane, scalars="PSNR (dB)", cmap="magma", clim=(lo, hi), nan_color="#9a9a9a",
                         opacity=0.65 if bg is not None else 1.0, lighting=False,
                         scalar_bar_args=_scalar_bar("PSNR (dB)", "%.1f"))
        add_title(plotter, lines)
        _top_view(plotter, 0.92)
        write_scene(plotter, path, html, title, lines[1:])
    finally:
        plotter.close()
    return Path(path)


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


def plot_ellipsoid_glyphs(params, path, stride=8, color_by="ks", window_size=(900, 800), html=None):
    """SGGX ellipsoids on a grid of texels, rendered with PyVista off-screen.

    Each glyph is a unit sphere scaled by ``(sx, sy, 1)`` along ``(t, b, n)`` and rotated by the
    texel's basis (the ellipsoid whose projected area is ``sigma(w)``), centred on its texel in
    the texture frame (x right, y up = toward row 0, z out; the red/green/blue triad at the
    corner). Glyphs are normalised per texel to ``0.45 * stride / max(sx, sy, 1)``: the shape
    and orientation are exact, the size is not comparable between texels. Coloured by the
    luminance of ``ks``, by ``psnr`` or by the anisotropy ``max / min`` of ``(sx, sy)``
    (``color_by`` in {"ks", "psnr", "anisotropy"}); the colour range is the 1st-99th percentile,
    logarithmic where the values span more than two decades. ``html``: also write the
    interactive scene there.
    """
    from pilefit._diagnostics.scene import add_title, add_triad, new_plotter, write_scene

    shape = _texel_shape(params)
    sig = _get(params, "sigma", shape, 2)
    if color_by == "ks":
        scal, label = luminance(_get(params, "ks", shape, 3)), "ks luminance"
    elif color_by == "psnr":
        scal, label = _psnr(params, shape), "PSNR (dB)"
        scal = np.where(np.isfinite(scal), scal, np.nanmin(scal))
    elif color_by == "anisotropy":
        scal, label = sig.max(-1) / np.maximum(sig.min(-1), 1e-12), "anisotropy sigma max / min"
    else:
        raise ValueError(f"color_by must be 'ks', 'psnr' or 'anisotropy', got {color_by!r}")
    mesh, (ii, jj) = glyph_mesh(params, stride)
    stride = max(1, int(stride))
    values = scal[ii, jj]
    # values spanning decades are coloured by their log10 (one colour scale in the PNG and the
    # interactive page, whose viewer has no log lookup table)
    log = choose_scale(values) == "log"
    if log:
        values, label = np.log10(np.maximum(values, 1e-300)), f"log10 {label}"
    lo, hi, n_lo, n_hi = robust_range(values, 1, 99)
    mesh.point_data[label] = np.clip(np.repeat(values, mesh.n_points // ii.size), lo, hi)
    H, W = shape
    title = "SGGX ellipsoid glyphs"
    lines = [f"axes t, b, n with lengths sx, sy, 1, one every {stride} texels",
             "shape and orientation exact, size normalised per glyph",
             f"colour: {label}, 1st-99th percentile of the glyphs"
             + (f"; {n_lo + n_hi} glyphs clamped" if n_lo + n_hi else ""),
             "texture frame: x (red) right, y (green) up = toward row 0, z (blue) out of the surface"]
    plotter = new_plotter(window_size)
    try:
        plotter.add_mesh(mesh, scalars=label, cmap="viridis", smooth_shading=True, clim=(lo, hi),
                         scalar_bar_args=_scalar_bar(label, "%.3g"))
        add_triad(plotter, (-0.5 - 1.2 * stride, -0.5 - 1.2 * stride, 0.0), 1.2 * stride)
        # seen from beyond the bottom edge of the texture, 55 degrees above the surface, the
        # whole grid in view
        el = np.radians(55)
        plotter.view_vector((0.0, -np.cos(el), np.sin(el)), viewup=(0.0, 0.0, 1.0))
        plotter.reset_camera()
        plotter.camera.zoom(1.1)
        add_title(plotter, [f"{title}: {lines[0]}"] + lines[1:])
        write_scene(plotter, path, html, title, lines)
    finally:
        plotter.close()
    return Path(path)


def plot_tangent_field(params, path, stride=None, background="ks", html=None, window_size=(860, 800)):
    """Fiber tangents projected on the texture plane: arrows over a grey image (PyVista, top view).

    Arrows are coloured by their oriented azimuth (cyclic colour map, the colour bar is the
    key), so a flipped texel shows as a jump of colour and an opposite arrow; their length is
    the in-plane length of ``t``. Texels at a disagreement (negative dot with a neighbour) are
    tinted red (the legend). ``stride``: texels between arrows (default: about 32 arrows
    across). ``background``: a params key, an array or None. ``html``: also write the
    interactive scene there.
    """
    import pyvista as pv

    from pilefit._diagnostics.scene import add_title, new_plotter, write_scene
    from pilefit.post import tangent_disagreement, tangent_smoothness

    shape = _texel_shape(params)
    R = _frames(params)
    H, W = shape
    bg = _luminance_image(params, background, shape)
    bg = np.full(shape, 0.85) if bg is None else 0.35 + 0.5 * bg
    marks = tangent_disagreement(params["basis"])["texels"]
    sm = tangent_smoothness(params["basis"])
    stride = _arrow_stride(shape, stride)
    off = stride // 2
    ii, jj = np.mgrid[off:H:stride, off:W:stride]
    ii, jj = ii.ravel(), jj.ravel()
    t = R[ii, jj, :, 0]
    vec = np.stack([t[:, 0], t[:, 1], np.zeros(len(t))], -1)
    length = np.linalg.norm(vec, axis=-1)
    az = np.degrees(np.arctan2(t[:, 1], t[:, 0])) % 360
    title = "fiber tangent field"
    lines = [title + f": t projected on the texture plane, an arrow every {stride} texels (length: in-plane length of t)",
             f"{100 * sm['disagree_share']:.1f}% of neighbour pairs disagree, mean angle {sm['mean_angle_deg']:.0f} deg",
             _AZIMUTH_TEXT,
             _RED_TINT_TEXT + f" ({int(marks.sum())} texels)",
             "background: " + (f"{background} luminance (grey)" if isinstance(background, str) else
                               "grey image" if background is not None else "none")]
    plotter = new_plotter(window_size)
    try:
        plane = _texel_plane(shape)
        rgb = np.repeat(bg[..., None], 3, -1)
        a = _RED_TINT[3]
        rgb[marks] = (1 - a) * rgb[marks] + a * np.array(_RED_TINT[:3])
        plane.cell_data["background"] = _cells(np.clip(rgb * 255, 0, 255).astype(np.uint8))
        plotter.add_mesh(plane, scalars="background", rgb=True, show_scalar_bar=False, lighting=False)
        pts = pv.PolyData(np.stack([jj, H - 1 - ii, np.full(ii.size, 0.05)], -1).astype(np.float64))
        pts.point_data["vec"] = vec / np.maximum(length, 1e-12)[:, None]
        pts.point_data["len"] = length
        pts.point_data["tangent azimuth (deg)"] = az
        arrow = pv.Arrow(start=(-0.5, 0.0, 0.0), direction=(1.0, 0.0, 0.0), scale=1.0, tip_length=0.35,
                         tip_radius=0.12, shaft_radius=0.04)
        glyphs = pts.glyph(orient="vec", scale="len", factor=0.9 * stride, geom=arrow)
        plotter.add_mesh(glyphs, scalars="tangent azimuth (deg)", cmap="hsv", clim=(0, 360), lighting=False,
                         scalar_bar_args=_scalar_bar("tangent azimuth (deg)\n0 = +x, 90 = +y", "%.0f"))
        plotter.add_legend([["red tint: " + _RED_TINT_TEXT.split(": ", 1)[1], "#e06060"]], bcolor="white",
                           border=True, loc="lower left", size=(0.75, 0.04), face="rectangle")
        add_title(plotter, lines[:2] + lines[4:])
        _top_view(plotter, 0.9)
        write_scene(plotter, path, html, title, lines[1:])
    finally:
        plotter.close()
    return Path(path)


def plot_before_after(before, after, path, stride=None, background="ks"):
    """Tangent fields before and after post-processing, side by side, with their smoothness,
    the colour key of the arrows and the key of the red tint."""
    fig, axes = _figure(2, size=5.5, height=6.2)
    _, q = _draw_tangents(axes[0, 0], before, stride, background, title="before")
    _draw_tangents(axes[0, 1], after, stride, background, title="after")
    fig.suptitle("fiber tangents before and after post-processing (section 4.3: sort sx <= sy, "
                 "flip regions against the dominant direction)", fontsize=10)
    _tangent_legends(fig, axes[0, :], q)
    return _save(fig, path)


def _log_axis(ax):
    """Log x axis with ticks at 1, 2, 5 x 10^k written as plain numbers (readable over less
    than a decade too)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())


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
    if n_lo or n_hi:
        label += (f"\n{n_lo + n_hi} far outlier{'s' if n_lo + n_hi > 1 else ''} in the end bins"
                  f"\nall values: {x.min():.3g} to {x.max():.3g}")
    ax.set_xlabel(label, fontsize=7.5)
    ax.set_ylabel("texels", fontsize=8)
    ax.set_title(f"{title}: median {np.median(x):.3g}", fontsize=9)


def plot_histograms(params, path):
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
    fig.suptitle(f"parameter histograms ({shape[0]} x {shape[1]} texels; vertical line: median)", fontsize=10)
    sig = _get(params, "sigma", shape, 2)
    ax = axes[0, 0]
    edges, n_lo, n_hi, log = histogram_bins(sig, log=True)
    for k, name in enumerate(("sx", "sy")):
        ax.hist(np.clip(sig[..., k].ravel(), edges[0], edges[-1]), bins=edges, alpha=0.6, label=name)
    _log_axis(ax)
    ax.legend(fontsize=8)
    label = "SGGX standard deviation (along n: 1), log scale"
    if n_lo or n_hi:
        label += (f"\n{n_lo + n_hi} far outlier{'s' if n_lo + n_hi > 1 else ''} in the end bins"
                  f"\nall values: {sig.min():.3g} to {sig.max():.3g}")
    ax.set_xlabel(label, fontsize=7.5)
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


def plot_error_maps(params, truth, path):
    """Maps of :func:`parameter_errors`: tangent and normal angle errors (degrees, modulo the
    symmetries) and relative errors of sigma, ks and kd (percent), with their medians.

    Colour ranges start at 0 (or, on a log scale, at the 1st percentile) and end at the 99th
    percentile (at least 1 degree / 1 %, so the rounding noise of a perfect fit is black); a
    map whose values span more than two decades is drawn on a log scale (a few texels with a
    near-zero true value have huge relative errors). Texels beyond the range are clamped to
    the end colour and counted.
    """
    from matplotlib.colors import LogNorm

    err = parameter_errors(params, truth)
    fig, axes = _figure(5, size=3.4, height=3.9)
    fig.suptitle("errors of the fit against the ground truth (modulo t ~ -t, n ~ -n, t/b exchange, scale of S)",
                 fontsize=10)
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
    fig.suptitle(f"SVBRDF texture ({shape[0]} x {shape[1]} texels; x right, y up = toward row 0)", fontsize=10)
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


def plot_render_comparison(results, path, error_range=None):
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

    The measured and fitted panels of a row share one exposure (the 99th percentile of the
    measured luminance is white, sRGB). The error panel is the luminance of
    ``|fitted - measured|`` in percent of that same reference, one scale for all rows.
    """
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
    fig.suptitle("flat patch: measured BTF and the fitted SVBRDF rendered for the same light and view\n"
                 "(theta from the surface normal, phi counter-clockwise from +x; snapped to measured directions)",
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
        a0.set_title("measured (BTF)", fontsize=9)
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
