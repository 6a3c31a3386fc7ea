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

Where the texture has the light-transport channels ``masking`` / ``multiscatter``
(:mod:`pilefit.terms`), ``f`` is the BRDF with the terms,
``g(cos_i) g(cos_o) f_eq5 + m ks (1 + wi . wo) / (2 pi)`` (compiled twin
:func:`pilefit.terms_kernels.terms_factors`), in every renderer here; without them the eq. 5 loops run
unchanged. No renderer here samples the BRDF (lights are evaluated directly and environment maps
by a deterministic quadrature), so the terms change the value only, never a sampling weight.

Geometry
--------
* ``plane`` (:func:`render_flat`): the flat patch as the BTF saw it -- orthographic, one
  texel per pixel, rows top to bottom, the light and view directions the same at every texel.
* ``sphere`` (:func:`render_sphere`): a unit sphere seen orthographically, texture mapped
  by longitude (columns, eastward) and colatitude (rows, north pole at row 0); the texture
  frame is ``x`` = east, ``y`` = north, ``z`` = outward normal.
* any UV-mapped PyVista mesh (:func:`render_mesh`): rasterised with a z-buffer in compiled
  code; the texture frame follows the UV parameterisation (``x`` along increasing ``u``).

Texture filter (``filter=``, all three): ``nearest`` (the library's default) shades the texel
under each pixel's centre; ``trilinear`` looks up the SGGX level-of-detail pyramid
(:func:`pilefit.lod.build_pyramid`): bilinear in the two levels nearest the pixel's footprint,
linear between them, the radiance of the 8 taps blended (the compiled loops run once per tap,
unchanged). The footprint is ``W / width`` texels on the plane and comes from the image-space
differences of the texel coordinates on the sphere and meshes (:func:`pilefit.lod.screen_lod`).

World frame of the sphere and meshes: ``z`` up; view and light directions point *from* the
object toward the camera / light.

Modules
-------
:mod:`.shade` (compiled shading loops, :func:`render_flat`, :func:`render_sphere`,
:func:`render_mesh`, :func:`render_memory`), :mod:`.lookup` (:func:`texture_params`,
:func:`pyramid_params`, :data:`FILTERS`), :mod:`.environment` (:func:`environment_samples`),
:mod:`.image` (:func:`tonemap`, :func:`write_png`) and :mod:`.compare` (:func:`render_comparison`,
:func:`comparison_image`); every name is imported from here.
"""

from __future__ import annotations

from .compare import comparison_image, render_comparison
from .environment import environment_samples
from .image import MAX_EXPOSURE, tonemap, write_png
from .shade import _camera, _shade, _shade_env, _term_arrays, _unit  # noqa: F401  (used by tests and pilefit.mitsuba)
from .lookup import FILTERS, pyramid_params, texture_params
from .shade import direction, render_flat, render_memory, render_mesh, render_sphere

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
    "pyramid_params",
    "FILTERS",
    "render_memory",
    "MAX_EXPOSURE",
]
