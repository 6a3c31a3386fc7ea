"""The PyVista figures: PSNR map, SGGX ellipsoid glyphs, tangent field (off-screen, optional offline HTML)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pilefit.diagnostics.scene import add_title, add_triad, new_plotter, write_scene
from pilefit.model import luminance
from pilefit.post import tangent_disagreement, tangent_smoothness
from ._common import (_AZIMUTH_TEXT, _RED_TINT, _RED_TINT_TEXT, _arrow_stride, _frames, _get, _luminance_image, _named,
                      _psnr, _texel_shape)
from .scales import choose_scale, outside_note, robust_range


def _texel_plane(shape, z=0.0):
    """PyVista ImageData whose cells are the texels: texel (i, j) is the unit square centred on
    (j, H - 1 - i, z) (x right, y up = toward row 0). Cell arrays: :func:`_cells` of an (H, W) map."""
    # deferred: PyVista (VTK, ~1 s to import) only when a 3-D scene is drawn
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


def _framed_view(plotter, box, window, frame):
    """Look straight down (parallel projection) so that ``box = (x0, x1, y0, y1)`` (scene units)
    fills the window's ``frame = (left, right, bottom, top)`` (fractions) as far as its aspect
    allows, centred there. Returns the fractions ``(left, right, bottom, top)`` the box covers."""
    x0, x1, y0, y1 = box
    fl, fr, fb, ft = frame
    wpx, hpx = window
    s = max((x1 - x0) / ((fr - fl) * wpx), (y1 - y0) / ((ft - fb) * hpx))  # scene units per pixel
    cx = 0.5 * (x0 + x1) - (0.5 * (fl + fr) - 0.5) * wpx * s
    cy = 0.5 * (y0 + y1) - (0.5 * (fb + ft) - 0.5) * hpx * s
    plotter.view_xy()
    plotter.enable_parallel_projection()
    plotter.reset_camera()
    cam = plotter.camera
    dist = max(cam.distance, 1.0)
    cam.focal_point = (cx, cy, 0.0)
    cam.position = (cx, cy, dist)
    cam.up = (0.0, 1.0, 0.0)
    cam.parallel_scale = 0.5 * hpx * s
    plotter.reset_camera_clipping_range()
    half_w, half_h = 0.5 * (x1 - x0) / (s * wpx), 0.5 * (y1 - y0) / (s * hpx)
    mx, my = 0.5 * (fl + fr), 0.5 * (fb + ft)
    return mx - half_w, mx + half_w, my - half_h, my + half_h


def _psnr_line(name, p):
    """'name: median .. dB, 5th percentile .. dB, ..% of texels above 20 dB' over the finite texels."""
    fin = p[np.isfinite(p)]
    return (f"{name}median {np.median(fin):.1f} dB, 5th percentile {np.percentile(fin, 5):.1f} dB, "
            f"{100 * np.sum(fin > 20) / p.size:.0f}% of texels above 20 dB")


#: Why a held-out PSNR map is missing (the channel is NaN everywhere or absent).
HOLDOUT_NOT_MEASURED = ("held-out PSNR: not measured (no pair was held out: holdout = 0, or n_pairs = 0 "
                        "fits every pair)")


def plot_psnr_map(params, path, background=None, html=None, window_size=None, state=None):
    """Map of the per-texel angular PSNR (dB), a PyVista scene seen from above, and beside it
    the held-out PSNR (``psnr_holdout``: the fit's prediction of pairs it never saw).

    Texel (i, j) is a unit square at (j, H - 1 - i) (x right, y up = toward row 0); the held-out
    map is the same grid shifted right by ``W + gap``, and both share one colour scale, the 1st
    to 99th percentile of their finite values (texels beyond are clamped and counted in the
    title); texels without data (non-finite PSNR) are grey and counted. Where ``psnr_holdout``
    is absent or NaN everywhere (nothing held out) only the fit map is drawn and the title says
    "not measured". ``background``: None, a params key (``"ks"``, ``"kd"``) or an (H, W[, 3])
    array drawn in grey beneath the maps at 65% opacity. ``html``: also write the interactive
    scene there. ``window_size``: pixels, default (820, 760) for one map and (1440, 760) for
    two. Returns the PNG path.
    """
    shape = _texel_shape(params)
    psnr = _psnr(params, shape)
    held = None
    if "psnr_holdout" in params:
        held = _get(params, "psnr_holdout", shape, allow_nan=True)
        held = np.where(np.isfinite(held), held, np.nan)
        if not np.isfinite(held).any():
            held = None
    maps = [psnr] if held is None else [psnr, held]
    if window_size is None:
        window_size = (820, 760) if held is None else (1440, 760)
    bg = _luminance_image(params, background, shape)
    both = np.concatenate([m.ravel() for m in maps])
    lo, hi, n_lo, n_hi = robust_range(both, 1, 99)
    H, W = shape
    gap = max(2, W // 8)
    nodata = int(np.sum(~np.isfinite(psnr)))
    if held is None:
        title = _named(state, "angular PSNR per texel (dB)")
        lines = [title, _psnr_line("", psnr), HOLDOUT_NOT_MEASURED]
    else:
        title = _named(state, "angular PSNR per texel (dB): left on the fit's pairs, right on held-out pairs "
                              "(never fitted)")
        gap_db = (psnr - held)[np.isfinite(psnr - held)]
        lines = [title, _psnr_line("fit: ", psnr), _psnr_line("held-out: ", held),
                 f"fit minus held-out: mean {np.mean(gap_db):.2f} dB, median {np.median(gap_db):.2f} dB, "
                 f"95th percentile {np.percentile(gap_db, 95):.2f} dB ({gap_db.size} texels with both)"]
    lines.append(f"{H} x {W} texels each, x right, y up (row 0 at the top)")
    note = outside_note(n_lo, n_hi, both.size)
    if note:
        lines.append(("one colour range for both maps, " if held is not None else "colour range ")
                     + "1st-99th percentile; " + note)
    if nodata:
        lines.append(f"{nodata} texels without data (grey)")
    if held is not None and int(np.sum(~np.isfinite(held))) > nodata:
        lines.append(f"{int(np.sum(~np.isfinite(held)))} texels without a held-out PSNR (grey)")
    plotter = new_plotter(window_size)
    # the maps below the title block (about 17 px per line) and left of the colour bar
    top = 1.0 - (17 * (len(lines) + (bg is not None)) + 52) / window_size[1]
    frame = _framed_view(plotter, (-0.5, len(maps) * W + (len(maps) - 1) * gap - 0.5, -0.5, H - 0.5), window_size,
                         (0.03, 0.82, 0.04, top))
    bar = dict(_scalar_bar("PSNR (dB)", "%.1f"), position_x=min(frame[1] + 0.02, 0.88), position_y=frame[2],
               height=frame[3] - frame[2])
    try:
        for k, m in enumerate(maps):
            x0 = k * (W + gap)
            plane = _texel_plane(shape)
            plane.translate((x0, 0.0, 0.0), inplace=True)
            plane.cell_data["PSNR (dB)"] = _cells(m)
            if bg is not None:
                under = _texel_plane(shape, z=-0.01)
                under.translate((x0, 0.0, 0.0), inplace=True)
                under.cell_data["grey"] = _cells(np.repeat(bg[..., None], 3, -1))
                plotter.add_mesh(under, scalars="grey", rgb=True, show_scalar_bar=False, lighting=False)
            plotter.add_mesh(plane, scalars="PSNR (dB)", cmap="magma", clim=(lo, hi), nan_color="#9a9a9a",
                             opacity=0.65 if bg is not None else 1.0, lighting=False, show_scalar_bar=k == 0,
                             scalar_bar_args=bar)
        if held is not None:
            # a point label starts at its point: at the left edge of each map, just above it
            plotter.add_point_labels(np.array([[-0.5, H + 0.5, 0.0], [W + gap - 0.5, H + 0.5, 0.0]]),
                                     ["fit PSNR (its own pairs)", "held-out PSNR (pairs never fitted)"],
                                     font_size=14, text_color="black", shape=None, show_points=False,
                                     always_visible=True)
        if bg is not None:
            lines.append(f"beneath: {background if isinstance(background, str) else 'image'} luminance in grey")
        add_title(plotter, lines)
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
    # deferred: PyVista (VTK, ~1 s to import) only when a 3-D scene is drawn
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


def plot_ellipsoid_glyphs(params, path, stride=8, color_by="ks", window_size=(900, 800), html=None, state=None):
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
    title = _named(state, "SGGX ellipsoid glyphs")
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
        # seen from beyond the bottom edge of the texture, 40 degrees above the surface, so the
        # ellipsoids' heights along n show (from higher up they read as flat ellipses)
        el = np.radians(40)
        plotter.view_vector((0.0, -np.cos(el), np.sin(el)), viewup=(0.0, 0.0, 1.0))
        plotter.reset_camera()
        plotter.camera.zoom(1.1)
        add_title(plotter, [f"{title}: {lines[0]}"] + lines[1:])
        write_scene(plotter, path, html, title, lines)
    finally:
        plotter.close()
    return Path(path)


def plot_tangent_field(params, path, stride=None, background="ks", html=None, window_size=(860, 800), state=None):
    """Fiber tangents projected on the texture plane: arrows over a grey image (PyVista, top view).

    Arrows are coloured by their oriented azimuth (cyclic colour map, the colour bar is the
    key), so a flipped texel shows as a jump of colour and an opposite arrow; their length is
    the in-plane length of ``t``. Texels at a disagreement (negative dot with a neighbour) are
    tinted red (the legend). ``stride``: texels between arrows (default: about 32 arrows
    across). ``background``: a params key, an array or None. ``html``: also write the
    interactive scene there.
    """
    # deferred: PyVista (VTK, ~1 s to import) only when a 3-D scene is drawn
    import pyvista as pv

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
    title = _named(state, "fiber tangent field")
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
        # the texture below the title (3 lines) and above the legend, left of the colour bar
        frame = _framed_view(plotter, (-0.5, W - 0.5, -0.5, H - 0.5), window_size,
                             (0.03, 0.76, 0.09, 1.0 - 130 / window_size[1]))
        bar = dict(_scalar_bar("tangent azimuth (deg)\n0 = +x, 90 = +y", "%.0f"),
                   position_x=min(frame[1] + 0.08, 0.88), position_y=frame[2], height=frame[3] - frame[2])
        plotter.add_mesh(glyphs, scalars="tangent azimuth (deg)", cmap="hsv", clim=(0, 360), lighting=False,
                         scalar_bar_args=bar)
        plotter.add_legend([["red tint: " + _RED_TINT_TEXT.split(": ", 1)[1], "#e06060"]], bcolor="white",
                           border=True, loc="lower left", size=(0.75, 0.04), face="rectangle")
        add_title(plotter, lines[:2] + lines[4:])
        write_scene(plotter, path, html, title, lines[1:])
    finally:
        plotter.close()
    return Path(path)
