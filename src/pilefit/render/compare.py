"""Fitted vs measured: the flat render of a texture beside the measured BTF image for the same
light and view (paper figures 8, 9), their difference (:func:`render_comparison`) and the
side-by-side panel (:func:`comparison_image`)."""

from __future__ import annotations

import numpy as np

from ..btf import BTFInterpolator
from ..model import luminance
from .image import tonemap
from .shade import _unit, render_flat

__all__ = ["render_comparison", "comparison_image"]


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
    # deferred: matplotlib (~0.3 s to import) only for the comparison figure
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
