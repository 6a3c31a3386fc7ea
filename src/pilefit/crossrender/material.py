"""The synthetic glTF material of the comparison, written with the export's own glTF writer.

The exact renderers see the eq. 5 bump of :func:`pilefit.crossrender.scene.synthetic_texture`;
the glTF renderers see its glTF counterpart with known parameters: the same bump as the normal
map and the anisotropy direction of each tile, so the highlight's orientation is known and only
the renderers' conventions can move it. (The per-texel fit of ``pilefit export --to gltf`` is
compared on the real crop, where it is the export itself.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..gltf.brdf import N_PARAMS
from ..gltf.export import _glb_bytes, _png_bytes, build_gltf, decode_images, material_images
from .scene import ANGLES_DEG, BUMP_SLOPE, KS, SIGMA

__all__ = ["synthetic_gltf_params", "write_glb"]


def synthetic_gltf_params(size, angles_deg=ANGLES_DEG, slope=BUMP_SLOPE, sigma=SIGMA, ks=KS):
    """glTF parameters (size, size * len(angles), 13) of the synthetic tiles.

    The eq. 5 lobe's glTF counterpart: metallic 1 with base colour ``ks / 2`` (for
    ``S = diag(ax^2, ay^2, 1)`` eq. 5's specular lobe is half the anisotropic GGX ``D V`` with
    ``alpha = (ax, ay)``: ``docs/gltf.md``), ``roughness = sqrt(sigma[0])`` (``alpha_b``),
    ``strength`` with ``mix(alpha, 1, strength^2) = sigma[1]`` (``alpha_t``), the anisotropy
    direction at the tile's angle, no sheen, the bump as normal-map slopes ``-(dz/dx, dz/dy)``
    of a spherical cap (normal ``normalize(slope X, slope Y, 1)``, X, Y in [-1, 1] over the tile).
    Returned as the 8-bit textures store them (what a renderer reads).
    """
    a_b, a_t = float(sigma[0]), float(sigma[1])
    strength = np.sqrt((a_t - a_b) / (1.0 - a_b))
    c = (np.arange(size) + 0.5) / size * 2 - 1
    X = np.broadcast_to(c[None, :], (size, size))
    Y = np.broadcast_to(-c[:, None], (size, size))
    parts = []
    for ang in angles_deg:
        th = np.zeros((size, size, N_PARAMS))
        th[..., 0:3] = ks / 2
        th[..., 3] = 1.0
        th[..., 4] = np.sqrt(a_b)
        th[..., 5] = strength
        th[..., 6] = np.radians(ang)
        th[..., 10] = 0.5
        th[..., 11] = slope * X
        th[..., 12] = slope * Y
        parts.append(th)
    return decode_images(material_images(np.concatenate(parts, axis=1)))


def write_glb(theta, path, name="pilefit synthetic"):
    """Write a ``.glb`` of the export's plane and material (:func:`pilefit.gltf.export.build_gltf`)
    for glTF parameters ``theta`` (H, W, 13); returns the path."""
    images = {k: _png_bytes(v) for k, v in material_images(theta).items()}
    gltf, blob = build_gltf(theta, {"source": name}, images, True, Path(path).stem)
    Path(path).write_bytes(_glb_bytes(gltf, blob))
    return Path(path)
