"""The texture lookup of the renderers: a texture's parameters as kernel arrays, its SGGX pyramid, the filters.

* :func:`texture_params` -- a params dict flattened and checked for the shading loops of
  :mod:`pilefit.render.shade` (the light-transport channels with it when the texture has them);
* :func:`pyramid_params` -- the same for every level of the pyramid (:func:`pilefit.lod_fit.pyramid`);
* :data:`FILTERS` -- ``nearest`` and ``trilinear``; :func:`_filtered` blends the radiance of the
  trilinear taps (:func:`pilefit.lod.trilinear_taps`).
"""

from __future__ import annotations

import numpy as np

from ..params import COMPONENT_COUNTS, check_params
from ..terms import lobe2_sigma, terms_of

__all__ = ["FILTERS", "PYRAMIDS", "PYRAMID_METHOD", "texture_params", "pyramid_params"]


def texture_params(params):
    """Flatten a params dict (H, W, C) into contiguous float64 arrays (N, C) for the kernels.

    Checked with :func:`pilefit.params.check_params` (keys ``kd``, ``ks``, ``basis``, ``sigma``,
    finite values, any non-zero quaternion: the kernels normalise); raises :class:`ValueError`
    naming the offending key. Returns ``(arrays, (H, W))``. When the texture has the
    light-transport channels (``masking``, ``multiscatter``, ``lobe2``: :func:`pilefit.terms.terms_of`)
    ``arrays`` also holds them, ``(N,)`` each (an absent one as 0), and ``sigma2`` (N, 2), the
    second lobe's standard deviations, and the renderers shade with the terms.
    """
    shape = check_params(params, where="parameter set", valid_only=False, unit_basis=False)
    out = {key: np.ascontiguousarray(np.asarray(params[key], dtype=np.float64).reshape(-1, c))
           for key, c in COMPONENT_COUNTS.items()}
    st = terms_of(params)
    if st is not None:
        out["masking"], out["multiscatter"], out["lobe2"] = (np.ascontiguousarray(np.reshape(a, -1), dtype=np.float64)
                                                             for a in st)
        out["sigma2"] = np.ascontiguousarray(lobe2_sigma(out["sigma"]))
    return out, shape


#: The texture filters of the renderers: one texel per pixel, or trilinear in the SGGX pyramid.
FILTERS = ("nearest", "trilinear")


def _check_filter(filter):
    if filter not in FILTERS:
        raise ValueError(f"unknown texture filter {filter!r} ({', '.join(FILTERS)})")


#: The pyramid the trilinear filter looks up (:func:`pilefit.lod_fit.pyramid`'s ``method``):
#: ``"fit"``, each level's lobe refitted to its footprint (the most accurate; ``"sggx"``, the
#: moments alone, builds 30x faster: docs/textures.md, "Level of detail").
PYRAMID_METHOD = "fit"
PYRAMIDS = ("fit", "sggx")


def pyramid_params(params, method=PYRAMID_METHOD):
    """Kernel arrays of every level of the SGGX pyramid of a texture (:func:`pilefit.lod_fit.pyramid`
    with ``method``, ``"fit"`` or ``"sggx"``).

    Returns ``(arrays, shapes)``: ``arrays`` as :func:`texture_params`, the levels' texels
    concatenated row by row, level 0 first (:func:`pilefit.lod.level_offsets`); ``shapes`` the
    levels' ``(h, w)``.
    """
    if method not in PYRAMIDS:
        raise ValueError(f"unknown pyramid {method!r} ({', '.join(PYRAMIDS)})")
    texture_params(params)  # the one check, naming the key, before the pyramid
    from ..lod_fit import pyramid  # deferred: the refit's imports (the fit's solver) only for a pyramid

    pyr = pyramid(params, method)
    keys = [k for k in pyr[0] if k not in ("valid", "terms")]
    cat = {k: np.concatenate([np.reshape(np.asarray(lv[k], dtype=np.float64), (1, -1) + np.shape(lv[k])[2:])
                              for lv in pyr], axis=1) for k in keys}
    p, _ = texture_params(cat)
    return p, [lv["sigma"].shape[:2] for lv in pyr]


def _filtered(shade, idx, wts):
    """``sum_k wts[:, k] shade(idx[:, k])`` over the taps of :func:`pilefit.lod.trilinear_taps`;
    a tap whose weight is 0 at every pixel is not shaded."""
    out = None
    for k in range(idx.shape[1]):
        if not np.any(wts[:, k]):
            continue
        v = wts[:, k:k + 1] * shade(np.ascontiguousarray(idx[:, k]))
        out = v if out is None else out + v
    return out
