"""The in-process renderers of the comparison: Mitsuba 3 and the exported glTF material.

(pilefit's own eq. 5 renderer is :func:`pilefit.crossrender.scene.render_eq5`.) Each returns
linear RGB radiance (h, w, 3), row 0 at the top, of the scene of :mod:`.scene`.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..textures import read_texture
from .scene import LIGHT_INTENSITY, LIGHT_POSITION, pixel_geometry

__all__ = ["render_mitsuba", "render_gltf_params", "read_gltf_params"]


def render_mitsuba(texture_path, scene_dir, spp=256):
    """Export ``texture_path`` with ``pilefit export --to mitsuba`` into ``scene_dir``, put the
    scene's point light into its ``plane.xml`` and render it with the ``pilefit_sggx`` plugin
    (Mitsuba 3, ``llvm_ad_rgb`` where it runs, else ``scalar_rgb``); float32 (H, W, 3).

    Conversion: ``plane.xml`` measures the plane in texels (``W`` texels wide, centred, row 0
    at +y), so the light's position is :data:`LIGHT_POSITION` times ``W`` and its intensity
    :data:`LIGHT_INTENSITY` times ``W^2`` (the same irradiance). Its camera maps each pixel onto
    one texel; the film integrates the pixel (box filter), over which the point light's direction
    changes, so the sampler is ``stratified`` (``spp`` rounded to a square, jittered): compare with
    ``render_eq5(..., supersample=k)``.
    """
    from ..mitsuba.compare import render_scene
    from ..mitsuba.export import export_scene

    export_scene(texture_path, scene_dir, plane_light=(0.0, 0.0), plane_view=(0.0, 0.0))
    xml_path = Path(scene_dir) / "plane.xml"
    xml = xml_path.read_text()
    W = int(re.search(r'<integer name="width" value="(\d+)"/>', xml).group(1))
    x, y, z = (W * c for c in LIGHT_POSITION)
    point = (f'<emitter type="point">\n        <point name="position" x="{x!r}" y="{y!r}" z="{z!r}"/>\n'
             f'        <rgb name="intensity" value="{LIGHT_INTENSITY * W * W!r}"/>\n    </emitter>')
    xml, n = re.subn(r'<emitter type="directional">.*?</emitter>', point, xml, flags=re.S)
    if n != 1:
        raise ValueError(f"{xml_path}: no directional emitter to replace")
    xml, n = re.subn(r'<sampler type="independent">', '<sampler type="stratified">', xml)
    if n != 1:
        raise ValueError(f"{xml_path}: no independent sampler to replace")
    xml_path.write_text(xml)
    return render_scene(xml_path, spp=spp)


def read_gltf_params(params_exr):
    """The glTF parameters of an export's ``OUT.params.exr`` (as its 8-bit textures store them), (H, W, 17)."""
    from ..gltf.brdf import PARAM_NAMES

    tex = read_texture(params_exr, require=())
    cols = []
    for name in PARAM_NAMES:
        group, _, chan = name.partition(".")
        cols.append(tex[name] if name in tex else tex[group][..., {"R": 0, "G": 1, "B": 2, "p": 0, "q": 1}[chan]])
    return np.stack([np.asarray(c, np.float64) for c in cols], -1)


def render_gltf_params(theta, shape_px=None):
    """pilefit's evaluation of the glTF material (:func:`pilefit.gltf.brdf.eval_gltf_batch`) in the
    scene: ``f(l, v) (n.l) I / r^2`` with the shading normal, nearest texel; ``theta`` (H, W, 17)."""
    from ..gltf.brdf import eval_gltf_batch

    H, W = theta.shape[:2]
    shape_px = (H, W) if shape_px is None else tuple(shape_px)
    P, texel = pixel_geometry(shape_px, (H, W))
    d = np.asarray(LIGHT_POSITION)[None, :] - P
    r2 = np.sum(d * d, -1)
    wi = (d / np.sqrt(r2)[:, None])[:, None, :]
    wo = np.broadcast_to([0.0, 0.0, 1.0], wi.shape)
    f = eval_gltf_batch(wi, wo, theta.reshape(H * W, -1)[texel])[:, 0]
    return (f * (LIGHT_INTENSITY / r2)[:, None]).reshape(shape_px + (3,))
