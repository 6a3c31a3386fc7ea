"""A glTF file of given glTF parameters, written with the export's own writer (the plane, tangents,
textures of ``pilefit export --to gltf``): the comparison's ``anisotropyRotation`` variant."""

from __future__ import annotations

from pathlib import Path

from ..gltf.export import _glb_bytes, build_gltf
from ..gltf.images import material_images, png_bytes

__all__ = ["write_glb"]


def write_glb(theta, path, rotation=0.0, name="pilefit synthetic"):
    """Write a ``.glb`` of the export's plane and material (:func:`pilefit.gltf.export.build_gltf`)
    for glTF parameters ``theta`` (H, W, 17), with ``anisotropyRotation`` = ``rotation``
    (radians; the texture's direction is then turned by it, counter-clockwise); returns the path."""
    images = {k: png_bytes(v) for k, v in material_images(theta).items()}
    gltf, blob = build_gltf(theta, {"source": name}, images, True, Path(path).stem)
    gltf.materials[0].extensions["KHR_materials_anisotropy"]["anisotropyRotation"] = float(rotation)
    Path(path).write_bytes(_glb_bytes(gltf, blob))
    return Path(path)
