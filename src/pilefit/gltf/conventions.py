"""Anisotropy conventions of the glTF export (``pilefit export --to gltf --anisotropy-convention``).

``khr`` (default) writes KHR_materials_anisotropy as its text says: the direction of increased
roughness in the anisotropy texture's RG, counter-clockwise from the mesh tangent, strength in B,
``alpha_t = mix(alpha, 1, strength^2)`` along it and ``alpha_b = alpha`` across
(``alpha = roughness^2``). Measured to agree with three.js and pilefit's own evaluation
(``docs/gltf.md``, cross-renderer comparison).

``blender`` writes the same lobe for Blender's glTF importer (glTF-Blender-IO in Blender 5.0),
which passes the strength unchanged to the Principled BSDF's *Anisotropic* input and the
roughness to its *Roughness*; Cycles then uses ``aspect = sqrt(1 - 0.9 A)``,
``alpha_x = r^2 / aspect`` along the direction and ``alpha_y = r^2 aspect`` across it, a narrower
and less elongated lobe than the extension's. The workaround solves for the ``(roughness,
strength)`` whose Blender lobe has the extension's ``(alpha_t, alpha_b)``:
``r^2 = sqrt(alpha_t alpha_b)``, ``A = (1 - alpha_b / alpha_t) / 0.9`` (clipped to [0, 1]: Blender
cannot stretch more than ``alpha_t / alpha_b = 10``). Such a file is wrong in every other renderer.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CONVENTIONS", "to_convention", "check_convention"]

#: Accepted values of ``--anisotropy-convention``.
CONVENTIONS = ("khr", "blender")


def check_convention(name):
    """Return ``name`` if it is one of :data:`CONVENTIONS`, else raise ValueError (one line)."""
    if name not in CONVENTIONS:
        raise ValueError(f"--anisotropy-convention: unknown convention {name!r}; choose one of "
                         + ", ".join(CONVENTIONS))
    return name


def to_convention(theta, name="khr"):
    """glTF parameters ``theta`` (..., 17) as the file must store them for convention ``name``.

    ``khr``: unchanged. ``blender``: roughness (index 4) and anisotropy strength (index 5)
    replaced as in the module docstring; the other parameters unchanged.
    """
    check_convention(name)
    th = np.array(theta, dtype=np.float64, copy=True)
    if name == "blender":
        a = th[..., 4] ** 2
        at = a + (1.0 - a) * th[..., 5] ** 2
        th[..., 4] = (a * at) ** 0.25
        th[..., 5] = np.clip((1.0 - a / np.maximum(at, 1e-12)) / 0.9, 0.0, 1.0)
    return th
