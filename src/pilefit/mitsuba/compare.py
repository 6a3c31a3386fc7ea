"""The report's comparison of Mitsuba 3 with pilefit's own renderer, for one exported texture.

:func:`render_scene` renders a scene folder written by :func:`pilefit.mitsuba.export.export_scene`
with the ``pilefit_sggx`` plugin; :func:`sphere_comparison` puts Mitsuba's sphere beside
:func:`pilefit.render.render_sphere` (same light, view and texture repeats) and their relative
difference in one labelled figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..render import direction, render_sphere, tonemap
from ..scene_defaults import SPHERE_LIGHT, SPHERE_TILES, SPHERE_VIEW
from . import register

__all__ = ["render_scene", "sphere_comparison", "pick_variant"]


def pick_variant():
    """``llvm_ad_rgb`` where it runs (libLLVM >= 19 here), else ``scalar_rgb``; sets it."""
    # optional dependency: Mitsuba 3 / Dr.Jit (pip install pilefit[mitsuba])
    import mitsuba as mi

    for variant in ("llvm_ad_rgb", "scalar_rgb"):
        if variant not in mi.variants():
            continue
        try:
            mi.set_variant(variant)
            register()
            return variant
        except (ValueError, ImportError, RuntimeError):  # register refuses an LLVM it cannot run
            continue
    raise ValueError("no usable Mitsuba RGB variant (llvm_ad_rgb or scalar_rgb)")


def render_scene(scene_path, spp=64, resolution=None, seed=0, filter=None):
    """Render a ``pilefit_sggx`` scene (plane.xml / sphere.xml): linear RGB (H, W, 3) float32.

    ``resolution`` and ``filter`` (``nearest`` | ``bilinear`` | ``trilinear``) set sphere.xml's parameters of
    those names (None: the file's defaults)."""
    # optional dependency: Mitsuba 3 / Dr.Jit (pip install pilefit[mitsuba])
    import mitsuba as mi

    pick_variant()
    kw = {"spp": int(spp)}
    if resolution is not None:
        kw["resolution"] = int(resolution)
    if filter is not None:
        kw["filter"] = str(filter)
    scene = mi.load_file(str(scene_path), **kw)
    img = np.array(mi.render(scene, seed=seed), dtype=np.float32)[..., :3]
    if not np.all(np.isfinite(img)):
        raise ValueError(f"{scene_path}: render produced NaN or Inf")
    return img


def sphere_comparison(params, scene_dir, out_png, size=256, spp=64, exposure=1.5, title=""):
    """Mitsuba's sphere | pilefit's sphere | relative difference, as a labelled PNG.

    Returns the relative RMSE of Mitsuba against pilefit on the inner sphere pixels. sphere.xml
    filters its texels trilinearly (the plugin's stochastic filter in the fitted pyramid), pilefit
    renders with ``--filter trilinear`` (the blend of the shaded taps of the same pyramid);
    pilefit shades pixel centres, Mitsuba averages the pixel footprint with ``spp`` samples
    (each filtering its share of it): the residual is that footprint and the sampling noise,
    which falls with ``spp``.
    """
    # deferred: matplotlib and SciPy's ndimage only for the comparison figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from scipy.ndimage import binary_erosion

    mit = render_scene(Path(scene_dir) / "sphere.xml", spp=spp, resolution=size)
    light, view = direction(*SPHERE_LIGHT), direction(*SPHERE_VIEW)
    ref, mask = render_sphere(params, light=light, view=view, size=size, tiles=SPHERE_TILES, filter="trilinear")
    inner = binary_erosion(mask, iterations=2)
    rel = float(np.sqrt(np.mean((mit[inner] - ref[inner]) ** 2)) / np.sqrt(np.mean(ref[inner] ** 2)))
    diff = np.where(mask, np.abs(mit - ref).mean(-1) / max(float(ref[inner].mean()), 1e-12), np.nan)
    fig = Figure(figsize=(10.5, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    axes[0].imshow(tonemap(mit, exposure))
    axes[0].set_title(f"Mitsuba 3, trilinear ({spp} spp)")
    axes[1].imshow(tonemap(ref, exposure))
    axes[1].set_title("pilefit render (eq. 5, trilinear)")
    im = axes[2].imshow(diff, cmap="magma", vmin=0, vmax=max(0.05, float(np.nanpercentile(diff, 99))))
    axes[2].set_title(f"|difference| / mean, rel. RMSE {100 * rel:.1f} %")
    fig.colorbar(im, ax=axes[2], shrink=0.8, label="relative to the mean radiance")
    for a in axes:
        a.set_xticks([])
        a.set_yticks([])
    fig.suptitle(f"{title}light (theta, phi) = {SPHERE_LIGHT} deg, view = {SPHERE_VIEW} deg, "
                 f"exposure {exposure:+.1f} stops")
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    return rel
