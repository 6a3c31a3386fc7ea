"""Diagnostic figures of fitted SVBRDF parameters (issue 5's diagnostics, issue 6's pictures).

Every ``plot_*`` function takes params dicts (keys of ``docs/developing.md``, arrays of leading
shape ``(H, W)``) and writes one PNG atomically (a temporary file in the same folder, then
``os.replace``), so an interrupted run never leaves a half-written figure. The PSNR map, the
SGGX ellipsoid glyphs and the tangent field are PyVista scenes rendered off-screen (EGL, no X
server: :func:`pilefit.diagnostics.scene.offscreen_backend`), each optionally also written as
a self-contained interactive HTML page (``html=``); the other figures (the map of the
light-transport terms each texel kept among them, :func:`plot_terms_map`) use matplotlib's object
API (no pyplot state, no display). Every figure has a title, units, colour bars and legends;
colour and bin ranges are robust (percentiles, log where values span decades, outliers clamped
and counted: :mod:`pilefit.diagnostics.scales`).

Image conventions: a texture is drawn with row 0 at the top, as stored; the texture frame has
``x`` to the right and ``y`` toward row 0 (up), so a tangent ``(tx, ty)`` is drawn as an arrow
``(tx, ty)`` on the page. Colours of albedo maps are linear RGB scaled by an exposure (the
99th percentile of the luminance maps to 1) and sRGB-encoded.

:func:`parameter_errors` (the numbers behind :func:`plot_error_maps`) is a pure function the
benchmarks reuse: angle errors modulo the model's symmetries and relative errors.
"""

from __future__ import annotations

from .errors import parameter_errors, error_summary
from .figures import to_srgb, preview_render, plot_before_after, plot_histograms, plot_error_maps, texture_preview, plot_render_comparison
from .scenes import plot_psnr_map, glyph_mesh, plot_ellipsoid_glyphs, plot_tangent_field
from .scales import choose_scale, histogram_bins, robust_range
from .summary import detection_lines, read_errors_tsv, state_summary, summary_html, summary_tsv
from .terms_map import plot_terms_map, term_summary

__all__ = [
    "parameter_errors",
    "error_summary",
    "to_srgb",
    "preview_render",
    "plot_psnr_map",
    "glyph_mesh",
    "plot_ellipsoid_glyphs",
    "plot_tangent_field",
    "plot_histograms",
    "plot_error_maps",
    "plot_before_after",
    "texture_preview",
    "plot_render_comparison",
    "robust_range",
    "choose_scale",
    "histogram_bins",
    "state_summary",
    "read_errors_tsv",
    "summary_html",
    "detection_lines",
    "summary_tsv",
    "plot_terms_map",
    "term_summary",
]
