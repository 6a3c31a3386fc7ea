"""The glTF material's 8-bit texture images, and what a renderer reads back from them.

Maps (:data:`MAP_NAMES`, one PNG each): ``baseColor`` (sRGB), ``metallicRoughness`` (R 0,
G roughness, B metallic; linear), ``normal`` (``n * 0.5 + 0.5``), ``anisotropy`` (RG direction
``(cos, sin) * 0.5 + 0.5``, B strength), ``sheen`` (RGB colour sRGB, A roughness) and
``specular`` (RGB the KHR_materials_specular colour as ``f0_c``, sRGB, A the specular factor;
the file's ``specularColorFactor`` is ``1 / 0.04``, so that ior 1.5's ``0.04`` times it times
the texture is ``f0_c``).
"""

from __future__ import annotations

import io

import numpy as np

from ..diagnostics import to_srgb
from .brdf import F0_DIELECTRIC, PARAM_NAMES, SPECULAR, SPECULAR_COLOR

__all__ = ["MAP_NAMES", "SPECULAR_COLOR_FACTOR", "material_images", "decode_images", "png_bytes"]

#: The material's images (:func:`material_images`), written as ``OUT_<name>.png`` beside a ``.gltf``.
MAP_NAMES = ("baseColor", "metallicRoughness", "normal", "anisotropy", "sheen", "specular")

#: KHR_materials_specular's ``specularColorFactor`` (each channel): ``f0_c`` = 0.04 x it x texture.
SPECULAR_COLOR_FACTOR = 1.0 / F0_DIELECTRIC


def _srgb8(rgb):
    return np.round(to_srgb(np.clip(rgb, 0, 1), scale=1.0) * 255).astype(np.uint8)


def _lin8(x):
    return np.round(np.clip(x, 0, 1) * 255).astype(np.uint8)


def _from_srgb8(c):
    x = np.asarray(c, dtype=np.float64) / 255.0
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def material_images(theta):
    """The material's 8-bit images from glTF parameters ``theta`` (H, W, 17): dict name -> (H, W, 3|4) uint8."""
    th = np.asarray(theta, dtype=np.float64)
    H, W = th.shape[:2]
    mr = np.zeros((H, W, 3))
    mr[..., 1] = th[..., 4]
    mr[..., 2] = th[..., 3]
    n = np.stack([th[..., 11], th[..., 12], np.ones((H, W))], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    ang = th[..., 6]
    aniso = np.stack([np.cos(ang) * 0.5 + 0.5, np.sin(ang) * 0.5 + 0.5, th[..., 5]], -1)
    sheen = np.concatenate([_srgb8(th[..., 7:10]), _lin8(th[..., 10:11])], -1)
    spec = np.concatenate([_srgb8(th[..., SPECULAR_COLOR:SPECULAR_COLOR + 3]),
                           _lin8(th[..., SPECULAR:SPECULAR + 1])], -1)
    images = (_srgb8(th[..., 0:3]), _lin8(mr), _lin8(n * 0.5 + 0.5), _lin8(aniso), sheen, spec)
    return dict(zip(MAP_NAMES, images))


def decode_images(images):
    """The parameters (H, W, 17) a glTF renderer reads back from :func:`material_images` (8-bit).

    Inverse of :func:`material_images` up to the 8-bit quantisation: sRGB decoding of the colours,
    ``x * 2 - 1`` for the normal and the anisotropy direction (the normal renormalised).
    """
    mr = images["metallicRoughness"] / 255.0
    n = images["normal"] / 255.0 * 2 - 1
    nz = np.maximum(n[..., 2], 1e-3)
    a = images["anisotropy"] / 255.0
    sh = images["sheen"]
    sp = images["specular"]
    th = np.empty(images["baseColor"].shape[:2] + (len(PARAM_NAMES),))
    th[..., 0:3] = _from_srgb8(images["baseColor"])
    th[..., 3] = mr[..., 2]
    th[..., 4] = mr[..., 1]
    th[..., 5] = a[..., 2]
    th[..., 6] = np.arctan2(a[..., 1] * 2 - 1, a[..., 0] * 2 - 1)
    th[..., 7:10] = _from_srgb8(sh[..., :3])
    th[..., 10] = sh[..., 3] / 255.0
    th[..., 11] = n[..., 0] / nz
    th[..., 12] = n[..., 1] / nz
    th[..., SPECULAR_COLOR:SPECULAR_COLOR + 3] = _from_srgb8(sp[..., :3])
    th[..., SPECULAR] = sp[..., 3] / 255.0
    return th


def png_bytes(img):
    """A uint8 image (H, W, 3|4) as PNG file bytes."""
    # deferred: Pillow (matplotlib's dependency, ~0.1 s) only when a PNG is written
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()
