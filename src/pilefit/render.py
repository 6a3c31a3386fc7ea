"""Rendering the fitted SVBRDF (paper sections 4.1 and 5, figures 7-9).

What a rendered pixel holds
---------------------------
Every renderer here returns *linear* RGB reflected radiance, float32, for lights of unit
strength:

* a directional light of unit irradiance (measured perpendicular to the light) gives
  ``L = f(wi, wo) cos_i`` -- exactly the quantity a BTF stores (the reflected-radiance to
  irradiance ratio, SPEC 3), so :func:`render_flat` compares pixel by pixel with
  ``btf.image(view, light)``;
* a point light of intensity ``I`` at distance ``d`` gives ``L = f cos_i I / d^2``;
* an environment map of radiance ``L_env`` gives ``sum_j f(wj, wo) cos_j L_env(wj) dw_j``
  (a deterministic quadrature over the map's texels, see :func:`environment_samples`).

``f`` is eq. 5 with ``F = 1`` (as the authors rendered), evaluated by
:func:`pilefit.kernels.specular_value` and :func:`pilefit.kernels.brdf_from_lobe` (the
compiled eq. 5 core the kernels and the synthesiser share) inside the compiled loops; 0 where
the light or the viewer is below a texel's horizon. :func:`tonemap` turns radiance into 8-bit sRGB.

Geometry
--------
* ``plane`` (:func:`render_flat`): the flat patch as the BTF saw it -- orthographic, one
  texel per pixel, rows top to bottom, the light and view directions the same at every texel.
* ``sphere`` (:func:`render_sphere`): a unit sphere seen orthographically, texture mapped
  by longitude (columns, eastward) and colatitude (rows, north pole at row 0); the texture
  frame is ``x`` = east, ``y`` = north, ``z`` = outward normal.
* any UV-mapped PyVista mesh (:func:`render_mesh`): rasterised with a z-buffer in compiled
  code; the texture frame follows the UV parameterisation (``x`` along increasing ``u``).

World frame of the sphere and meshes: ``z`` up; view and light directions point *from* the
object toward the camera / light.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit, prange

from .atomic import atomic_path
from .kernels import brdf_from_lobe, quat_to_matrix_into, specular_value
from .model import luminance
from .params import COMPONENT_COUNTS, check_params

__all__ = [
    "direction",
    "render_flat",
    "render_sphere",
    "render_mesh",
    "environment_samples",
    "tonemap",
    "write_png",
    "render_comparison",
    "comparison_image",
    "texture_params",
    "render_memory",
    "MAX_EXPOSURE",
]

#: Pixels per parallel work item of the shading loops.
_CHUNK = 1024


def direction(theta_deg, phi_deg):
    """Unit vector of polar angle / azimuth given in degrees (file and CLI boundary), shape (3,)."""
    from .btf.directions import from_spherical

    theta_deg = float(theta_deg)
    phi_deg = float(phi_deg)
    if not (math.isfinite(theta_deg) and math.isfinite(phi_deg)):
        raise ValueError(f"direction angles must be finite, got theta={theta_deg}, phi={phi_deg}")
    return from_spherical(math.radians(theta_deg), math.radians(phi_deg))


def texture_params(params):
    """Flatten a params dict (H, W, C) into contiguous float64 arrays (N, C) for the kernels.

    Checked with :func:`pilefit.params.check_params` (keys ``kd``, ``ks``, ``basis``, ``sigma``,
    finite values, any non-zero quaternion: the kernels normalise); raises :class:`ValueError`
    naming the offending key. Returns ``(arrays, (H, W))``.
    """
    shape = check_params(params, where="parameter set", valid_only=False, unit_basis=False)
    out = {key: np.ascontiguousarray(np.asarray(params[key], dtype=np.float64).reshape(-1, c))
           for key, c in COMPONENT_COUNTS.items()}
    return out, shape


# --------------------------------------------------------------------------- compiled shading


@njit(cache=True, fastmath=False, inline="always")
def _pixel_texel(texel, wo, n, out):
    """Start pixel ``n``: zero ``out[n]``; return its texel, or -1 for the background and for a
    camera below the texel's horizon (no reflected light: the documented 0)."""
    for c in range(out.shape[1]):
        out[n, c] = 0.0
    return texel[n] if wo[n, 2] > 0.0 else -1


@njit(cache=True, fastmath=False, parallel=True)
def _shade(texel, wi, wo, scale, quat, sigma, ks, kd, out):
    """``out[n] = f(wi[n], wo[n]) cos_i scale[n]`` for the texel ``texel[n]`` (-1: background).

    ``wi``, ``wo`` (N, 3) are in the texel's tangent frame; parameters indexed by texel.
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
            s = specular_value(wi[n, 0], wi[n, 1], wiz, wo[n, 0], wo[n, 1], wo[n, 2], R, sigma[j, 0], sigma[j, 1])
            g = wiz * scale[n]
            for c in range(C):
                out[n, c] = brdf_from_lobe(ks[j, c], kd[j, c], s) * g


@njit(cache=True, fastmath=False, parallel=True)
def _shade_env(texel, frame, wo, env_dir, env_w, quat, sigma, ks, kd, out):
    """Environment lighting: ``out[n] = sum_m f(wi_m, wo) cos_i env_w[m]``.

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
            dx, dy, dz = env_dir[m, 0], env_dir[m, 1], env_dir[m, 2]
            lx = frame[n, 0, 0] * dx + frame[n, 1, 0] * dy + frame[n, 2, 0] * dz
            ly = frame[n, 0, 1] * dx + frame[n, 1, 1] * dy + frame[n, 2, 1] * dz
            lz = frame[n, 0, 2] * dx + frame[n, 1, 2] * dy + frame[n, 2, 2] * dz
            if not lz > 0.0:
                continue
            s = specular_value(lx, ly, lz, wo[n, 0], wo[n, 1], wo[n, 2], R, sigma[j, 0], sigma[j, 1])
            for c in range(C):
                out[n, c] += brdf_from_lobe(ks[j, c], kd[j, c], s) * lz * env_w[m, c]


def _unit(v, name):
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {v!r}")
    return v / np.linalg.norm(v)


def render_flat(params, light, view):
    """The flat patch as the BTF saw it: orthographic, one texel per pixel (figures 8, 9).

    Parameters
    ----------
    params : dict
        ``kd``, ``ks`` (H, W, 3), ``basis`` (H, W, 4), ``sigma`` (H, W, 2).
    light, view : array_like (3,)
        Directions to the (directional, unit-irradiance) light and to the camera, local
        frame (z = normal). Build them from angles with :func:`direction`.

    Returns
    -------
    img : ndarray (H, W, 3), float32: ``f(light, view) cos(theta_light)``, 1/sr -- the value
        a BTF stores for this light and view; 0 if either is below the horizon.
    """
    p, (H, W) = texture_params(params)
    wi = _unit(light, "light direction")
    wo = _unit(view, "view direction")
    N = H * W
    out = np.empty((N, 3))
    _shade(np.arange(N, dtype=np.int64), np.broadcast_to(wi, (N, 3)), np.broadcast_to(wo, (N, 3)),
           np.ones(N), p["basis"], p["sigma"], p["ks"], p["kd"], out)
    return out.reshape(H, W, 3).astype(np.float32)


# --------------------------------------------------------------------------- lights


def environment_samples(env, max_size=64):
    """Quadrature of a latitude-longitude environment map.

    Parameters
    ----------
    env : array_like (He, We, 3)
        Linear RGB radiance; row 0 is the zenith (+z), row ``He - 1`` the nadir; column
        ``j`` has azimuth ``phi = 2 pi (j + 0.5) / We`` (counter-clockwise from +x).
    max_size : int
        The map is box-filtered down to at most ``max_size`` columns first (the cost is
        pixels x samples).

    Returns
    -------
    dirs : (M, 3) world directions of the texel centres.
    weights : (M, 3) radiance times the texel's solid angle
        ``(2 pi / We) (cos theta_top - cos theta_bottom)``; ``weights.sum(0)`` of a constant
        map ``L`` is ``4 pi L``.
    """
    env = np.asarray(env, dtype=np.float64)
    if env.ndim != 3 or env.shape[2] != 3 or env.shape[1] < 2 or env.shape[0] < 1:
        raise ValueError(f"environment map must have shape (H, W, 3), got {env.shape}")
    if not np.all(np.isfinite(env)) or np.any(env < 0):
        raise ValueError("environment map must hold finite non-negative radiance")
    f = max(1, int(math.ceil(env.shape[1] / max_size)))
    He, We = env.shape[0] // f, env.shape[1] // f
    if He < 1:
        f, He, We = 1, env.shape[0], env.shape[1]
    env = env[:He * f, :We * f].reshape(He, f, We, f, 3).mean(axis=(1, 3))
    th_edges = np.linspace(0.0, np.pi, He + 1)
    th = 0.5 * (th_edges[:-1] + th_edges[1:])
    ph = 2 * np.pi * (np.arange(We) + 0.5) / We
    T, P = np.meshgrid(th, ph, indexing="ij")
    dirs = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    dw = (2 * np.pi / We) * (np.cos(th_edges[:-1]) - np.cos(th_edges[1:]))
    weights = (env * dw[:, None, None]).reshape(-1, 3)
    keep = np.any(weights > 0, axis=1)
    return np.ascontiguousarray(dirs[keep]), np.ascontiguousarray(weights[keep])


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
        _shade_env(texel, np.ascontiguousarray(frame), wo, dirs, wts,
                   p["basis"], p["sigma"], p["ks"], p["kd"], out)
    if light is not None:
        wi, scale = _light_terms(light, P, to_local)
        tmp = np.empty((N, 3))
        _shade(texel, wi, wo, scale, p["basis"], p["sigma"], p["ks"], p["kd"], tmp)
        out += tmp
    return out


def render_sphere(params, light=None, view=(0.0, 0.0, 1.0), size=256, environment=None,
                  tiles=(1, 1), env_max_size=64):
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

    Returns
    -------
    img : (size, size, 3) float32 radiance (0 outside the sphere); ``mask`` (size, size) bool.
    """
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
                tiles=(1, 1), env_max_size=64):
    """A UV-mapped PyVista mesh under the same lights as :func:`render_sphere`.

    The mesh is triangulated, scaled to fit the image (orthographic camera looking at its
    centre from ``view``) and rasterised. Shading normals are the interpolated point normals;
    the texture frame's ``x`` is the surface direction of increasing ``u`` (per triangle,
    projected onto the tangent plane), ``y = z x x``. Texture coordinates ``(u, v)`` map to
    column ``u W`` and row ``(1 - v) H`` (VTK's ``v`` grows upward in the image), repeated
    ``tiles`` times. Returns ``(img, mask)`` as :func:`render_sphere`.
    """
    import pyvista as pv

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
    col = np.floor(uv[:, 0] * W * tiles[0]).astype(np.int64) % W
    row = np.floor((1 - uv[:, 1]) * H * tiles[1]).astype(np.int64) % H
    out = _shade_pixels(p, row * W + col, frame, P, light, v, environment, env_max_size)
    img = np.zeros((size, size, 3), np.float32)
    img[mask] = out
    return img, mask


# --------------------------------------------------------------------------- output


def _srgb(x):
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(np.maximum(x, 0.0031308), 1 / 2.4) - 0.055)


#: Largest exposure magnitude, stops: 2**64 spans float32 radiance from 1e-19 to 1e19.
MAX_EXPOSURE = 64.0

#: Peak bytes per pixel of :func:`render_sphere` / :func:`render_mesh` followed by
#: :func:`tonemap` (measured 2026-12-15 at 1024 and 2048 pixels: 264 sphere, 309 mesh,
#: with or without an environment map), rounded up.
_BYTES_PER_PIXEL = 320


def render_memory(size):
    """Estimated peak memory (bytes) of a ``size`` x ``size`` sphere or mesh render, tone mapped.

    ``320 size^2``: the per-pixel positions, frames (3 x 3), texel indices, radiance and the
    tone-mapping temporaries in float64 (measured, see ``_BYTES_PER_PIXEL``).
    """
    return float(_BYTES_PER_PIXEL) * float(size) ** 2


def tonemap(img, exposure=0.0, method="clamp"):
    """Linear radiance -> 8-bit sRGB.

    ``img * 2**exposure`` (exposure in stops, finite, ``|exposure| <=`` :data:`MAX_EXPOSURE`),
    then ``clamp`` to [0, 1] or ``reinhard`` ``x / (1 + x)``, then the sRGB transfer curve.
    NaN is an error. Shape (..., 3) -> uint8.
    """
    exposure = float(exposure)
    if not (abs(exposure) <= MAX_EXPOSURE):  # also NaN
        raise ValueError(f"exposure must be a finite number of stops in [-{MAX_EXPOSURE:g}, "
                         f"{MAX_EXPOSURE:g}], got {exposure!r}")
    img = np.asarray(img, dtype=np.float64)
    if not np.all(np.isfinite(img)):
        raise ValueError("image to tone map contains NaN or Inf")
    with np.errstate(over="ignore"):  # radiance near float64 overflow saturates to white
        x = np.maximum(np.nan_to_num(img * 2.0 ** exposure, posinf=np.finfo(np.float64).max), 0.0)
    if method == "clamp":
        x = np.minimum(x, 1.0)
    elif method == "reinhard":
        x = x / (1.0 + x)
    else:
        raise ValueError(f"unknown tone mapping {method!r}; use 'clamp' or 'reinhard'")
    return np.round(_srgb(x) * 255).astype(np.uint8)


def write_png(path, rgb8):
    """Write an 8-bit (H, W, 3) image to PNG atomically (temporary name, then rename)."""
    from PIL import Image

    path = Path(path)
    rgb8 = np.asarray(rgb8)
    if rgb8.dtype != np.uint8 or rgb8.ndim != 3 or rgb8.shape[2] not in (3, 4):
        raise ValueError(f"{path}: expected an (H, W, 3) uint8 image, got {rgb8.dtype} {rgb8.shape}")
    with atomic_path(path) as tmp:
        Image.fromarray(rgb8).save(tmp, format="PNG")


# --------------------------------------------------------------------------- fitted vs measured


def _nearest(dirs, w):
    dirs = np.asarray(dirs, dtype=np.float64)
    return int(np.argmax(dirs @ np.asarray(w, dtype=np.float64)))


def _measured_image(btf, li, vi):
    """Measured ``f cos_i`` image for the light / view indices."""
    img = np.asarray(btf.image(vi, li), dtype=np.float32)
    if getattr(btf, "cosine_divided", False):  # the file stores f: bring it to f cos_i
        img = img * np.float32(max(float(btf.lights[li][2]), 0.0))
    return img


def render_comparison(params, btf, light, view, interpolate=False):
    """Fitted SVBRDF and measured BTF for the same light and view (figures 8, 9).

    Parameters
    ----------
    params : dict (H, W, C) texture parameters (same texel grid as the BTF's images).
    btf : object with ``lights`` (L, 3), ``views`` (V, 3) unit directions and
        ``image(view_index, light_index) -> (H, W, C)`` (as :func:`pilefit.btf.read_btf`);
        if ``btf.cosine_divided`` the stored ``f`` is multiplied by ``cos_i`` first.
    light, view : int or array_like (3,)
        Indices into ``btf.lights`` / ``btf.views``, or directions.
    interpolate : bool
        False (default): directions are snapped to the nearest measured direction (the
        measured image exists only there) and both images use it. True: the measured side
        is interpolated at the given directions with :class:`pilefit.btf.BTFInterpolator`
        (9 light x view terms of ``f``, then times ``cos_i``), the render uses them exactly.

    Returns
    -------
    dict with ``rendered``, ``measured``, ``error`` (= rendered - measured), all (H, W, 3)
    float32 in the BTF's unit (``f cos_i``), and ``light_index``, ``view_index`` (nearest
    measured), ``light``, ``view`` (the directions rendered), ``rmse``.
    """
    li = int(light) if np.ndim(light) == 0 else _nearest(btf.lights, light)
    vi = int(view) if np.ndim(view) == 0 else _nearest(btf.views, view)
    if not (0 <= li < len(btf.lights) and 0 <= vi < len(btf.views)):
        raise ValueError(f"light index {li} or view index {vi} out of range "
                         f"({len(btf.lights)} lights, {len(btf.views)} views)")
    if interpolate and (np.ndim(light) or np.ndim(view)):
        from .btf import BTFInterpolator

        wi = _unit(light, "light direction") if np.ndim(light) else np.asarray(btf.lights[li], np.float64)
        wo = _unit(view, "view direction") if np.ndim(view) else np.asarray(btf.views[vi], np.float64)
        vidx, lidx, w = BTFInterpolator(btf.lights, btf.views).weights(wi[None], wo[None])
        f = 0.0
        for v_k, l_k, w_k in zip(vidx[0], lidx[0], w[0]):
            if w_k > 0:
                cos_k = float(btf.lights[l_k][2])
                # guard: a measured light at the horizon carries no f information
                f = f + float(w_k) * _measured_image(btf, int(l_k), int(v_k)) / max(cos_k, 1e-6)
        measured = (np.asarray(f, dtype=np.float64) * max(wi[2], 0.0)).astype(np.float32)
    else:
        wi = np.asarray(btf.lights[li], dtype=np.float64)
        wo = np.asarray(btf.views[vi], dtype=np.float64)
        measured = _measured_image(btf, li, vi)
    rendered = render_flat(params, wi, wo)
    if measured.ndim == 2:
        measured = np.repeat(measured[..., None], 3, axis=-1)
    if measured.shape != rendered.shape:
        raise ValueError(f"BTF image is {measured.shape}, texture renders {rendered.shape}")
    err = rendered - measured
    return {"rendered": rendered, "measured": measured, "error": err, "light_index": li,
            "view_index": vi, "light": wi, "view": wo, "rmse": float(np.sqrt(np.mean(err ** 2)))}


def comparison_image(result, exposure=0.0, error_range=0.25, gap=4):
    """Side-by-side panel: rendered | measured | error (uint8, (H, 3 W + 2 gap, 3)).

    The first two panels are tone mapped with the same exposure; the error panel shows the
    luminance of ``|rendered - measured|`` relative to the 99th percentile of the measured
    luminance, from 0 (black) to ``error_range`` (white) through matplotlib's ``inferno``.
    """
    import matplotlib

    ren = tonemap(result["rendered"], exposure)
    mea = tonemap(result["measured"], exposure)
    ref = float(np.percentile(luminance(result["measured"].astype(np.float64)), 99))
    ref = ref if ref > 0 else 1.0  # guard: an all-black measurement
    rel = luminance(np.abs(result["error"]).astype(np.float64)) / ref / float(error_range)
    err = (matplotlib.colormaps["inferno"](np.clip(rel, 0, 1))[..., :3] * 255).round().astype(np.uint8)
    H = ren.shape[0]
    sep = np.full((H, gap, 3), 255, np.uint8)
    return np.concatenate([ren, sep, mea, sep, err], axis=1)
