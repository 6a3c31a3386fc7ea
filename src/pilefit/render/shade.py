"""Compiled shading and the three geometries: ``plane`` (:func:`render_flat`), ``sphere``
(:func:`render_sphere`) and UV-mapped meshes (:func:`render_mesh`), with their memory estimate.

The numba loops :func:`_shade` (directional / point lights) and :func:`_shade_env` (environment
quadrature) evaluate eq. 5 per pixel, with the light-transport terms of :mod:`pilefit.terms`
when the texture has a ``masking``, ``multiscatter`` or ``lobe2`` channel (the ``terms`` flag;
one per-sample body, :func:`_lobe` and :func:`_brdf`);
:func:`_rasterize` is the z-buffer of :func:`render_mesh`. The texture's kernel arrays, its pyramid
and the filters are :mod:`pilefit.render.lookup`. See :mod:`pilefit.render` for what a rendered
pixel holds and the frames.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..btf.directions import from_spherical
from ..kernels import brdf_from_lobe, quat_to_matrix_into, specular_value
from ..lod import screen_lod, trilinear_taps
from ..terms_kernels import brdf_with_terms, specular_mixed, terms_factors
from .environment import environment_samples
from .lookup import PYRAMID_METHOD, _check_filter, _filtered, pyramid_params, texture_params

__all__ = ["direction", "render_flat", "render_sphere", "render_mesh", "render_memory"]

#: Pixels per parallel work item of the shading loops.
_CHUNK = 1024


def direction(theta_deg, phi_deg):
    """Unit vector of polar angle / azimuth given in degrees (file and CLI boundary), shape (3,)."""
    theta_deg = float(theta_deg)
    phi_deg = float(phi_deg)
    if not (math.isfinite(theta_deg) and math.isfinite(phi_deg)):
        raise ValueError(f"direction angles must be finite, got theta={theta_deg}, phi={phi_deg}")
    return from_spherical(math.radians(theta_deg), math.radians(phi_deg))


# --------------------------------------------------------------------------- compiled shading


@njit(cache=True, fastmath=False, inline="always")
def _pixel_texel(texel, wo, n, out):
    """Start pixel ``n``: zero ``out[n]``; return its texel, or -1 for the background and for a
    camera below the texel's horizon (no reflected light: the documented 0)."""
    for c in range(out.shape[1]):
        out[n, c] = 0.0
    return texel[n] if wo[n, 2] > 0.0 else -1


@njit(cache=True, fastmath=False, inline="always")
def _lobe(lx, ly, lz, ox, oy, oz, R, sigma, sigma2, ms, mm, ml, j, terms):
    """The specular value and the terms' factors ``(s, g, fill)`` of texel ``j`` for the local
    light ``l`` and view ``o``: eq. 5 (``g``, ``fill`` unused) or, with ``terms``, the second
    lobe's mixture and :func:`pilefit.terms_kernels.terms_factors`."""
    if not terms:
        return specular_value(lx, ly, lz, ox, oy, oz, R, sigma[j, 0], sigma[j, 1]), 1.0, 0.0
    s = specular_mixed(lx, ly, lz, ox, oy, oz, R, sigma[j, 0], sigma[j, 1], sigma2[j, 0], sigma2[j, 1], ml[j])
    g, fill = terms_factors(lx, ly, lz, ox, oy, oz, ms[j], mm[j])
    return s, g, fill


@njit(cache=True, fastmath=False, inline="always")
def _brdf(ks_c, kd_c, s, g, fill, terms):
    """eq. 5 from its specular value, or with the terms (:func:`pilefit.terms_kernels.brdf_with_terms`)."""
    return brdf_with_terms(ks_c, kd_c, s, g, fill) if terms else brdf_from_lobe(ks_c, kd_c, s)


@njit(cache=True, fastmath=False, parallel=True)
def _shade(texel, wi, wo, scale, quat, sigma, ks, kd, sigma2, ms, mm, ml, terms, out):
    """``out[n] = f(wi[n], wo[n]) cos_i scale[n]`` for the texel ``texel[n]`` (-1: background).

    ``wi``, ``wo`` (N, 3) are in the texel's tangent frame; parameters indexed by texel. ``f``
    is eq. 5, or with ``terms`` ``f_terms = g(cos_i) g(cos_o) f_eq5' + m ks (1 + wi . wo) / (2 pi)``
    with ``f_eq5'`` eq. 5 with the second lobe (:mod:`pilefit.terms`,
    :func:`pilefit.terms_kernels.terms_factors`, :func:`pilefit.terms_kernels.specular_mixed`); ``ms``,
    ``mm``, ``ml`` (T,) the masking, multiple-scattering and second-lobe weights by texel,
    ``sigma2`` (T, 2) the second lobe's standard deviations (read only with ``terms``). A
    light below the horizon gives the documented 0.
    """
    N = texel.shape[0]
    C = ks.shape[1]
    nchunk = (N + _CHUNK - 1) // _CHUNK
    for b in prange(nchunk):
        R = np.empty((3, 3))  # one scratch matrix per chunk of pixels
        for n in range(b * _CHUNK, min(N, (b + 1) * _CHUNK)):
            j = _pixel_texel(texel, wo, n, out)
            wiz = wi[n, 2]
            if j < 0 or not wiz > 0.0:  # light below the horizon: the documented 0
                continue
            quat_to_matrix_into(quat[j, 0], quat[j, 1], quat[j, 2], quat[j, 3], R)
            s, g, fill = _lobe(wi[n, 0], wi[n, 1], wiz, wo[n, 0], wo[n, 1], wo[n, 2], R, sigma, sigma2, ms, mm, ml,
                               j, terms)
            w = wiz * scale[n]
            for c in range(C):
                out[n, c] = _brdf(ks[j, c], kd[j, c], s, g, fill, terms) * w


@njit(cache=True, inline="always")
def _to_tangent(frame, n, dx, dy, dz):
    """World direction ``(dx, dy, dz)`` in the tangent frame of pixel ``n`` (``frame[n]`` has the axes as columns)."""
    return (frame[n, 0, 0] * dx + frame[n, 1, 0] * dy + frame[n, 2, 0] * dz,
            frame[n, 0, 1] * dx + frame[n, 1, 1] * dy + frame[n, 2, 1] * dz,
            frame[n, 0, 2] * dx + frame[n, 1, 2] * dy + frame[n, 2, 2] * dz)


@njit(cache=True, fastmath=False, parallel=True)
def _shade_env(texel, frame, wo, env_dir, env_w, quat, sigma, ks, kd, sigma2, ms, mm, ml, terms, out):
    """Environment lighting: ``out[n] = sum_m f(wi_m, wo) cos_i env_w[m]`` (``f`` as in :func:`_shade`).

    ``frame`` (N, 3, 3) has the tangent-frame axes (x, y, z) as columns in world space;
    ``env_dir`` (M, 3) world directions, ``env_w`` (M, C) radiance times solid angle.
    """
    N = texel.shape[0]
    M = env_dir.shape[0]
    C = ks.shape[1]
    for n in prange(N):
        j = _pixel_texel(texel, wo, n, out)
        if j < 0:
            continue
        R = np.empty((3, 3))
        quat_to_matrix_into(quat[j, 0], quat[j, 1], quat[j, 2], quat[j, 3], R)
        for m in range(M):
            lx, ly, lz = _to_tangent(frame, n, env_dir[m, 0], env_dir[m, 1], env_dir[m, 2])
            if not lz > 0.0:
                continue
            s, g, fill = _lobe(lx, ly, lz, wo[n, 0], wo[n, 1], wo[n, 2], R, sigma, sigma2, ms, mm, ml, j, terms)
            for c in range(C):
                out[n, c] += _brdf(ks[j, c], kd[j, c], s, g, fill, terms) * lz * env_w[m, c]


def _term_arrays(p):
    """``(sigma2, ms, mm, ml, terms)`` of the shading loops for kernel arrays ``p`` of
    :func:`texture_params`: the texture's, or empty arrays and False without terms."""
    if "masking" in p:
        return p["sigma2"], p["masking"], p["multiscatter"], p["lobe2"], True
    none = np.zeros(0)
    return np.zeros((0, 2)), none, none, none, False


def _shade_any(p, texel, wi, wo, scale, out):
    """:func:`_shade` for kernel arrays ``p`` of :func:`texture_params`, with the terms if ``p`` has them."""
    _shade(texel, wi, wo, scale, p["basis"], p["sigma"], p["ks"], p["kd"], *_term_arrays(p), out)


def _unit(v, name):
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {v!r}")
    return v / np.linalg.norm(v)


def render_flat(params, light, view, size=None, filter="nearest", pyramid=PYRAMID_METHOD):
    """The flat patch as the BTF saw it: orthographic, one texel per pixel (figures 8, 9).

    Parameters
    ----------
    params : dict
        ``kd``, ``ks`` (H, W, 3), ``basis`` (H, W, 4), ``sigma`` (H, W, 2).
    light, view : array_like (3,)
        Directions to the (directional, unit-irradiance) light and to the camera, local
        frame (z = normal). Build them from angles with :func:`direction`.
    size : int, optional
        Image width in pixels (default ``W``: one texel per pixel); the height keeps the
        aspect, ``max(1, round(H size / W))``. A pixel then covers ``W / size`` texels.
    filter : {"nearest", "trilinear"}
        ``nearest`` (default): the texel under the pixel's centre. ``trilinear``: bilinear in
        the two levels of the SGGX pyramid (:func:`pilefit.lod.build_pyramid`) nearest the
        pixel's footprint, ``lod = log2(max(W / width, H / height))``, linear between them
        (:func:`pilefit.lod.trilinear_taps`, edges clamped); the radiance of the 8 taps is
        blended. At one texel per pixel both filters give the same image.
    pyramid : {"fit", "sggx"}
        ``trilinear`` only: the pyramid's ``method`` (:data:`pilefit.render.lookup.PYRAMID_METHOD`,
        ``"fit"``: each level's lobe refitted to its footprint; ``"sggx"``: the moments).

    Returns
    -------
    img : ndarray (height, width, 3), float32: ``f(light, view) cos(theta_light)``, 1/sr -- the
        value a BTF stores for this light and view; 0 if either is below the horizon.
    """
    _check_filter(filter)
    p, (H, W) = texture_params(params)
    wi = _unit(light, "light direction")
    wo = _unit(view, "view direction")
    if size is None and filter == "nearest":
        N = H * W
        out = np.empty((N, 3))
        _shade_any(p, np.arange(N, dtype=np.int64), np.broadcast_to(wi, (N, 3)), np.broadcast_to(wo, (N, 3)),
                   np.ones(N), out)
        return out.reshape(H, W, 3).astype(np.float32)
    w_px = W if size is None else int(size)
    if w_px < 1:
        raise ValueError(f"image size must be positive, got {size}")
    h_px = max(1, int(round(H * w_px / W)))
    x = (np.arange(w_px) + 0.5) * (W / w_px)
    y = (np.arange(h_px) + 0.5) * (H / h_px)
    X, Y = np.meshgrid(x, y)
    N = w_px * h_px
    dirs = np.broadcast_to(wi, (N, 3)), np.broadcast_to(wo, (N, 3))

    def shade(p_, texel):
        out = np.empty((N, 3))
        _shade_any(p_, texel, dirs[0], dirs[1], np.ones(N), out)
        return out

    if filter == "nearest":
        texel = (np.minimum(np.floor(Y.ravel()), H - 1) * W + np.minimum(np.floor(X.ravel()), W - 1)).astype(np.int64)
        out = shade(p, texel)
    else:
        pp, shapes = pyramid_params(params, pyramid)
        lod = np.full(N, np.log2(max(W / w_px, H / h_px)))
        idx, wts = trilinear_taps(shapes, X.ravel(), Y.ravel(), lod, wrap=False)
        out = _filtered(lambda t: shade(pp, t), idx, wts)
    return out.reshape(h_px, w_px, 3).astype(np.float32)


def _light_terms(light, P, world_to_local):
    """Per-pixel ``wi`` (local) and irradiance scale for a directional or point light."""
    if isinstance(light, dict):
        if "position" in light:
            pos = np.asarray(light["position"], dtype=np.float64)
            if pos.shape != (3,) or not np.all(np.isfinite(pos)):
                raise ValueError(f"point light position must be a finite 3-vector, got {pos!r}")
            inten = float(light.get("intensity", 1.0))
            d = pos[None, :] - P
            r2 = np.sum(d * d, axis=1)
            if np.any(r2 == 0):
                raise ValueError("point light lies on the surface")
            wi_w = d / np.sqrt(r2)[:, None]
            scale = inten / r2
        else:
            wi_w = np.broadcast_to(_unit(light["direction"], "light direction"), P.shape)
            scale = np.full(len(P), float(light.get("irradiance", 1.0)))
    else:
        wi_w = np.broadcast_to(_unit(light, "light direction"), P.shape)
        scale = np.ones(len(P))
    return np.ascontiguousarray(world_to_local(wi_w)), np.ascontiguousarray(scale)


def _camera(view, size):
    """Orthographic camera looking at the origin from ``view``: pixel grid of (size, size)."""
    v = _unit(view, "view direction")
    up = np.array([0.0, 0.0, 1.0]) if abs(v[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    right = np.cross(up, v)
    right /= np.linalg.norm(right)
    up = np.cross(v, right)
    return v, right, up


def _shade_pixels(p, texel, frame, P, light, v, environment, env_max_size):
    """Shade pixels given their texel index, tangent frames (N, 3, 3) and positions (N, 3)."""
    N = len(texel)
    out = np.zeros((N, 3))

    def to_local(w):
        return np.einsum("nki,nk->ni", frame, w)

    wo = np.ascontiguousarray(to_local(np.broadcast_to(v, (N, 3))))
    if environment is not None:
        dirs, wts = environment_samples(environment, env_max_size)
        _shade_env(texel, np.ascontiguousarray(frame), wo, dirs, wts, p["basis"], p["sigma"], p["ks"], p["kd"],
                   *_term_arrays(p), out)
    if light is not None:
        wi, scale = _light_terms(light, P, to_local)
        tmp = np.empty((N, 3))
        _shade_any(p, texel, wi, wo, scale, tmp)
        out += tmp
    return out


def _shade_trilinear(params, xs, ys, mask, period, frame, P, light, v, environment, env_max_size, pyramid):
    """:func:`_shade_pixels` with the trilinear lookup in the pyramid: ``xs, ys`` the level-0 texel
    coordinates of the pixels of ``mask`` (in its order), ``period`` their repeat in ``x`` (and
    ``y``, or None) for the image-space differences."""
    pp, shapes = pyramid_params(params, pyramid)
    X = np.zeros(mask.shape)
    Y = np.zeros(mask.shape)
    X[mask], Y[mask] = xs, ys
    lod = screen_lod(X, Y, mask, period)[mask]
    idx, wts = trilinear_taps(shapes, xs, ys, lod, wrap=True)
    return _filtered(lambda t: _shade_pixels(pp, t, frame, P, light, v, environment, env_max_size), idx, wts)


def render_sphere(params, light=None, view=(0.0, 0.0, 1.0), size=256, environment=None,
                  tiles=(1, 1), env_max_size=64, filter="nearest",
                  pyramid=PYRAMID_METHOD):
    """A textured unit sphere, orthographic camera, one (or more) lights.

    Parameters
    ----------
    params : dict (H, W, C) texture parameters.
    light : (3,) direction (unit irradiance), or ``{"direction": d, "irradiance": E}``, or
        ``{"position": p, "intensity": I}`` (point light, world units: the sphere has radius 1),
        or None (environment only).
    view : (3,) direction from the sphere to the camera, world frame (z up).
    size : int, image side in pixels.
    environment : (He, We, 3) lat-long radiance map or None (see :func:`environment_samples`).
    tiles : (int, int)
        Texture repeats around (columns) and from pole to pole (rows).
    filter : {"nearest", "trilinear"}
        ``nearest`` (default): the texel under the pixel's centre; ``trilinear``: the SGGX
        pyramid (:func:`pilefit.lod.build_pyramid`) looked up trilinearly (repeating) with the
        footprint of each pixel from the image-space differences of its texel coordinates
        (:func:`pilefit.lod.screen_lod`); the radiance of the 8 taps is blended.
    pyramid : {"fit", "sggx"}   the pyramid's ``method``, as :func:`render_flat`.

    Returns
    -------
    img : (size, size, 3) float32 radiance (0 outside the sphere); ``mask`` (size, size) bool.
    """
    _check_filter(filter)
    if light is None and environment is None:
        raise ValueError("render_sphere needs a light, an environment map or both")
    size = int(size)
    if size < 1:
        raise ValueError(f"image size must be positive, got {size}")
    p, (H, W) = texture_params(params)
    v, right, up = _camera(view, size)
    s = (np.arange(size) + 0.5) / size * 2 - 1
    X, Y = np.meshgrid(s, -s)  # row 0 at the top of the image
    r2 = X * X + Y * Y
    mask = r2 < 1.0
    x, y = X[mask], Y[mask]
    z = np.sqrt(1.0 - x * x - y * y)
    P = x[:, None] * right + y[:, None] * up + z[:, None] * v  # = outward normal
    theta = np.arccos(np.clip(P[:, 2], -1, 1))
    phi = np.mod(np.arctan2(P[:, 1], P[:, 0]), 2 * np.pi)
    east = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], -1)
    north = np.cross(P, east)  # y of the texture frame: toward row 0 (the north pole)
    frame = np.stack([east, north, P], axis=-1)  # columns x, y, z
    if filter == "trilinear":
        xs, ys = phi / (2 * np.pi) * W * tiles[0], theta / np.pi * H * tiles[1]
        out = _shade_trilinear(params, xs, ys, mask, (W * tiles[0], None), frame, P, light, v, environment,
                               env_max_size, pyramid)
    else:
        col = np.floor(phi / (2 * np.pi) * W * tiles[0]).astype(np.int64) % W
        row = np.floor(theta / np.pi * H * tiles[1]).astype(np.int64) % H
        texel = row * W + col
        out = _shade_pixels(p, texel, frame, P, light, v, environment, env_max_size)
    img = np.zeros((size, size, 3), np.float32)
    img[mask] = out
    return img, mask


@njit(cache=True, fastmath=False)
def _rasterize(px, py, depth, tris, size, tri_id, bary):
    """Z-buffer rasteriser: nearest triangle per pixel centre (largest depth toward the camera).

    ``px, py`` vertex pixel coordinates, ``depth`` toward the camera; ``tri_id`` (size, size)
    int64 filled with -1 for background; ``bary`` (size, size, 3).
    """
    zbuf = np.full((size, size), -np.inf)
    for f in range(tris.shape[0]):
        a, b, c = tris[f, 0], tris[f, 1], tris[f, 2]
        x0, y0, x1, y1, x2, y2 = px[a], py[a], px[b], py[b], px[c], py[c]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if abs(area) < 1e-14:  # guard: degenerate (edge-on) triangle covers no pixel centre
            continue
        c0 = max(0, int(math.floor(min(x0, x1, x2))))
        c1 = min(size - 1, int(math.ceil(max(x0, x1, x2))))
        r0 = max(0, int(math.floor(min(y0, y1, y2))))
        r1 = min(size - 1, int(math.ceil(max(y0, y1, y2))))
        for r in range(r0, r1 + 1):
            yc = r + 0.5
            for cc in range(c0, c1 + 1):
                xc = cc + 0.5
                w0 = ((x1 - xc) * (y2 - yc) - (x2 - xc) * (y1 - yc)) / area
                w1 = ((x2 - xc) * (y0 - yc) - (x0 - xc) * (y2 - yc)) / area
                w2 = 1.0 - w0 - w1
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                z = w0 * depth[a] + w1 * depth[b] + w2 * depth[c]
                if z > zbuf[r, cc]:
                    zbuf[r, cc] = z
                    tri_id[r, cc] = f
                    bary[r, cc, 0] = w0
                    bary[r, cc, 1] = w1
                    bary[r, cc, 2] = w2


def render_mesh(params, mesh, light=None, view=(0.0, 0.0, 1.0), size=256, environment=None,
                tiles=(1, 1), env_max_size=64, filter="nearest",
                pyramid=PYRAMID_METHOD):
    """A UV-mapped PyVista mesh under the same lights as :func:`render_sphere`.

    The mesh is triangulated, scaled to fit the image (orthographic camera looking at its
    centre from ``view``) and rasterised. Shading normals are the interpolated point normals;
    the texture frame's ``x`` is the surface direction of increasing ``u`` (per triangle,
    projected onto the tangent plane), ``y = z x x``. Texture coordinates ``(u, v)`` map to
    column ``u W`` and row ``(1 - v) H`` (VTK's ``v`` grows upward in the image), repeated
    ``tiles`` times. Returns ``(img, mask)`` as :func:`render_sphere`; ``filter`` as there
    (trilinear: the footprint from the image-space differences of the texel coordinates,
    modulo the repeat).
    """
    # deferred: PyVista (VTK, ~1 s to import) only for meshes
    import pyvista as pv

    _check_filter(filter)
    if light is None and environment is None:
        raise ValueError("render_mesh needs a light, an environment map or both")
    if not isinstance(mesh, pv.DataSet):
        raise ValueError(f"expected a PyVista mesh, got {type(mesh).__name__}")
    surf = mesh.extract_surface() if not isinstance(mesh, pv.PolyData) else mesh
    tc = surf.active_texture_coordinates
    if tc is None:
        raise ValueError("mesh has no texture coordinates (e.g. use texture_map_to_plane/sphere)")
    surf = surf.triangulate().compute_normals(point_normals=True, cell_normals=False,
                                              split_vertices=False, auto_orient_normals=False)
    tc = np.asarray(surf.active_texture_coordinates, dtype=np.float64)
    pts = np.asarray(surf.points, dtype=np.float64)
    nrm = np.asarray(surf.point_data["Normals"], dtype=np.float64)
    tris = np.asarray(surf.faces).reshape(-1, 4)[:, 1:].astype(np.int64)
    size = int(size)
    if size < 1 or len(tris) == 0:
        raise ValueError("mesh has no triangles" if len(tris) == 0 else f"bad image size {size}")
    p, (H, W) = texture_params(params)
    v, right, up = _camera(view, size)
    centre = 0.5 * (pts.min(0) + pts.max(0))
    q = pts - centre
    extent = max(np.max(np.abs(q @ right)), np.max(np.abs(q @ up)), 1e-12) * 1.05
    px = (q @ right / extent * 0.5 + 0.5) * size
    py = (0.5 - q @ up / extent * 0.5) * size
    tri_id = np.full((size, size), -1, np.int64)
    bary = np.zeros((size, size, 3))
    _rasterize(px, py, q @ v, tris, size, tri_id, bary)
    mask = tri_id >= 0
    f = tri_id[mask]
    w = bary[mask]
    vid = tris[f]
    P = np.einsum("nk,nkd->nd", w, pts[vid])
    n = np.einsum("nk,nkd->nd", w, nrm[vid])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    uv = np.einsum("nk,nkd->nd", w, tc[vid])
    # per-triangle dP/du from the UV parameterisation
    e1 = pts[tris[:, 1]] - pts[tris[:, 0]]
    e2 = pts[tris[:, 2]] - pts[tris[:, 0]]
    d1 = tc[tris[:, 1]] - tc[tris[:, 0]]
    d2 = tc[tris[:, 2]] - tc[tris[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    det = np.where(np.abs(det) > 1e-20, det, 1e-20)  # guard: UV-degenerate triangle
    dpdu = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) / det[:, None]
    t = dpdu[f]
    t = t - n * np.sum(t * n, axis=1, keepdims=True)
    tl = np.linalg.norm(t, axis=1, keepdims=True)
    # guard: no usable u direction -> any tangent perpendicular to n
    alt = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    t = np.where(tl > 1e-12, t / np.maximum(tl, 1e-30), alt / np.linalg.norm(alt, axis=1, keepdims=True))
    b = np.cross(n, t)
    frame = np.stack([t, b, n], axis=-1)
    if filter == "trilinear":
        out = _shade_trilinear(params, uv[:, 0] * W * tiles[0], (1 - uv[:, 1]) * H * tiles[1], mask,
                               (W * tiles[0], H * tiles[1]), frame,
                               P, light, v, environment, env_max_size, pyramid)
    else:
        col = np.floor(uv[:, 0] * W * tiles[0]).astype(np.int64) % W
        row = np.floor((1 - uv[:, 1]) * H * tiles[1]).astype(np.int64) % H
        out = _shade_pixels(p, row * W + col, frame, P, light, v, environment, env_max_size)
    img = np.zeros((size, size, 3), np.float32)
    img[mask] = out
    return img, mask


# --------------------------------------------------------------------------- memory


#: Peak bytes per pixel of :func:`render_sphere` / :func:`render_mesh` followed by
#: :func:`tonemap` (measured 2026-12-15 at 1024 and 2048 pixels: 264 sphere, 309 mesh,
#: with or without an environment map), rounded up.
_BYTES_PER_PIXEL = 320

#: Extra bytes per pixel of the trilinear filter: 8 tap indices and weights (128), the blended
#: radiance and the texel coordinates (estimated, not measured), rounded up.
_TRILINEAR_BYTES_PER_PIXEL = 256


def render_memory(size, filter="nearest"):
    """Estimated peak memory (bytes) of a ``size`` x ``size`` sphere or mesh render, tone mapped.

    ``320 size^2``: the per-pixel positions, frames (3 x 3), texel indices, radiance and the
    tone-mapping temporaries in float64 (measured, see ``_BYTES_PER_PIXEL``); with
    ``filter="trilinear"`` 256 bytes per pixel more (the taps; the pyramid itself is a third
    of the texture's size more).
    """
    extra = _TRILINEAR_BYTES_PER_PIXEL if filter == "trilinear" else 0
    return float(_BYTES_PER_PIXEL + extra) * float(size) ** 2
