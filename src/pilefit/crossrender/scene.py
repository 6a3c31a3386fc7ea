"""The shared scene and the test textures of the cross-renderer comparison.

Scene (every renderer, one set of conventions)
----------------------------------------------
* the plane of ``pilefit export --to gltf``: width 1 along +x (the texture's columns, the mesh
  tangent), texture row 0 at +y, normal +z, centred at the origin; in Mitsuba's ``plane.xml``
  the same plane measured in texels (scale ``W``);
* an orthographic camera straight above it (view direction ``-z``, image up ``+y``) whose image
  covers the plane exactly: pixel centres on texel centres, one pixel per texel;
* one point light at :data:`LIGHT_POSITION` (plane units, texture frame) of radiant intensity
  :data:`LIGHT_INTENSITY` (W/sr, so the irradiance at the light's foot is 1), no environment, no
  ambient term; linear radiance out, no tone mapping, no colour transform but the renderers'
  sRGB decoding of the colour textures.

Why a point light: a uniform material under an orthographic camera and a directional light
gives a uniform image (every pixel sees the same pair of directions). With the light close to
the plane each pixel sees the lobe at another half-vector, so the image of a uniform anisotropic
material is a picture of its NDF: a highlight elongated along the direction of increased
roughness, centred near the light's foot.
"""

from __future__ import annotations

import numpy as np

from ..render.lookup import texture_params

__all__ = ["LIGHT_POSITION", "LIGHT_INTENSITY", "ANGLES_DEG", "SIGMA", "KD", "KS", "uniform_texture",
           "real_crop", "pixel_geometry", "render_eq5"]

#: Point light, plane units (the plane is 1 wide), texture frame (x columns, y toward row 0, z normal).
LIGHT_POSITION = (0.05, 0.08, 0.4)
#: Radiant intensity, W/sr: irradiance 1 at the light's foot.
LIGHT_INTENSITY = LIGHT_POSITION[2] ** 2
#: Direction of increased roughness of the synthetic textures, degrees counter-clockwise from the
#: texture's x axis (the glTF mesh tangent).
ANGLES_DEG = (0.0, 30.0, 90.0)
#: SGGX standard deviations of the synthetic textures (across, along the highlight).
SIGMA = (0.1, 0.35)
KD = 0.04
KS = 0.8


def uniform_texture(size, angle_deg, sigma=SIGMA, kd=KD, ks=KS):
    """A uniform anisotropic eq. 5 texture (size x size texels), highlight along ``angle_deg``.

    Parameters
    ----------
    size : int               texels per side.
    angle_deg : float        direction of increased roughness (the SGGX axis of the larger
                             standard deviation), degrees counter-clockwise from the texture's x axis.
    sigma : (float, float)   SGGX standard deviations ``(across, along)``: canonical
                             ``sigma.x <= sigma.y``, so t lies across the highlight, b along it.
    kd, ks : float           grey diffuse and specular albedo.

    Returns
    -------
    dict of float32 arrays: ``kd``, ``ks`` (size, size, 3), ``basis`` (size, size, 4): the
    rotation about z by ``angle_deg - 90`` (b at ``angle_deg``), ``sigma`` (size, size, 2).
    """
    half = np.radians(angle_deg - 90.0) / 2
    q = np.array([0.0, 0.0, np.sin(half), np.cos(half)])
    if q[3] < 0:
        q = -q
    out = {"kd": np.full((size, size, 3), kd), "ks": np.full((size, size, 3), ks),
           "basis": np.broadcast_to(q, (size, size, 4)), "sigma": np.broadcast_to(np.asarray(sigma, float), (size, size, 2))}
    return {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in out.items()}


def real_crop(fit_path, size, x0=60, y0=40):
    """A ``size x size`` crop of a fit, float32 maps ``kd``, ``ks``, ``basis``, ``sigma``.

    ``fit_path``: a ``.npz`` of the real Alcantara fits, or a pilefit texture (``.exr``). A crop
    that leaves the texture is moved inside it (x0, y0 clipped); a texture smaller than ``size``
    raises ValueError naming the file.
    """
    from pathlib import Path

    if Path(fit_path).suffix.lower() == ".exr":
        from ..textures import read_texture

        full = read_texture(fit_path, require=("kd", "ks", "basis", "sigma"))
        full = {k: full[k] for k in ("kd", "ks", "basis", "sigma")}
    else:
        from ..btf.synth import fits_to_params

        full = fits_to_params(fit_path)
    H, W = full["kd"].shape[:2]
    if H < size or W < size:
        raise ValueError(f"{fit_path}: {W} x {H} texels, smaller than the {size} x {size} crop")
    x0, y0 = min(x0, W - size), min(y0, H - size)
    return {k: np.ascontiguousarray(v[y0:y0 + size, x0:x0 + size], dtype=np.float32) for k, v in full.items()}


def pixel_geometry(shape_px, shape_tex):
    """Pixel centres on the plane and the texel under each.

    Parameters
    ----------
    shape_px : (h, w)    image size, pixels (the plane's aspect: ``h / w = H / W``).
    shape_tex : (H, W)   texture size, texels.

    Returns
    -------
    points : ndarray (h w, 3)   pixel centres on the plane, plane units (z = 0).
    texel : ndarray (h w,) int64   row-major texel index (nearest).
    """
    h, w = shape_px
    H, W = shape_tex
    width, height = (1.0, H / W) if W >= H else (W / H, 1.0)
    c = (np.arange(w) + 0.5) / w
    r = (np.arange(h) + 0.5) / h
    X, Y = np.meshgrid((c - 0.5) * width, (0.5 - r) * height)
    col = np.minimum((c * W).astype(np.int64), W - 1)
    row = np.minimum((r * H).astype(np.int64), H - 1)
    texel = (row[:, None] * W + col[None, :]).ravel()
    return np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], -1), texel


def render_eq5(params, shape_px=None, supersample=1):
    """pilefit's renderer (its compiled eq. 5 shading kernel, nearest texel) in the scene, (h, w, 3) float64.

    ``shape_px`` (h, w) defaults to one pixel per texel. ``supersample`` k: each pixel is the mean
    of k x k points on a regular grid inside it (a box filter, as Mitsuba's film integrates the
    pixel); 1: the pixel centre, as a rasteriser samples.
    """
    from ..render.shade import _shade_any

    p, (H, W) = texture_params(params)
    shape_px = (H, W) if shape_px is None else tuple(shape_px)
    k = int(supersample)
    if k > 1:
        fine = render_eq5(params, (shape_px[0] * k, shape_px[1] * k))
        return fine.reshape(shape_px[0], k, shape_px[1], k, 3).mean(axis=(1, 3))
    P, texel = pixel_geometry(shape_px, (H, W))
    d = np.asarray(LIGHT_POSITION)[None, :] - P
    r2 = np.sum(d * d, -1)
    wi = np.ascontiguousarray(d / np.sqrt(r2)[:, None])
    wo = np.ascontiguousarray(np.broadcast_to([0.0, 0.0, 1.0], wi.shape))
    out = np.zeros((len(P), 3))
    _shade_any(p, texel, wi, wo, LIGHT_INTENSITY / r2, out)
    return out.reshape(shape_px + (3,))
