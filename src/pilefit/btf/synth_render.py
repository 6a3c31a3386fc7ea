"""Rendering BTF values of a parameter set: eq. 5 at the measured directions, with effects.

:func:`render_btf_values` renders eq. 5 (compiled: :func:`pilefit.kernels.specular_value` and
:func:`pilefit.kernels.brdf_from_lobe`, the core the renderer shares) at the measured
directions with switchable effects the model lacks:

``noise`` (relative, e.g. 0.01) and ``noise_floor`` (absolute)
    sensor noise: ``v (1 + noise n1) + noise_floor n2``, ``n1, n2 ~ N(0, 1)`` drawn from a
    counter-based hash of (seed, texel, view, light, channel) -- independent of tiling.
``shadowing``
    shadowing and masking of the pile at grazing angles: the value is multiplied by
    ``g(cos_i) g(cos_o)``, ``g(mu) = 1 - shadowing exp(-mu / 0.15)`` (1 at the normal,
    ``1 - shadowing`` at the horizon; 0.85 - 0.91 at the lowest Bonn ring for 0.5): the
    ``masking`` term of :mod:`pilefit.terms` (:func:`~pilefit.terms.masking_factor`).
``interreflection``
    light scattered more than once among the fibres: an extra smooth term
    ``interreflection ks (1 + wi.wo) / (2 pi)`` added to ``f`` (the ``multiscatter`` term of
    :mod:`pilefit.terms` with ``m = interreflection``).
``second_lobe`` (opt-in, not in :data:`DEFAULT_EFFECTS`; 0: off)
    a second, broader specular lobe of weight ``w`` in [0, 1]: the specular part becomes
    ``ks ((1 - w) D(sigma) + w D(sigma ** LOBE2_EXPONENT))`` (the ``lobe2`` term of
    :mod:`pilefit.terms`); the truth and the PSNR stay those of eq. 5 with one lobe.
``parallax``
    misregistration of grazing views: view ``v`` sees the texel displaced by
    ``parallax tan(theta_o)`` texels along the view's azimuth (nearest texel, periodic).
``height_field`` (opt-in, not in :data:`DEFAULT_EFFECTS`; None: off)
    physical parallax: ``{amplitude, seed, tilt}``, a structured pile height field
    (:func:`pilefit.btf.synth_height.height_map`, ``amplitude / 4 .. amplitude`` texels plus
    ``parallax`` as the plane offset); each view shows the first surface point along its
    ray, sampled bilinearly, instead of the rounded global shift of ``parallax``.
``compression``
    the DFMF truncation: K components per channel (None: lossless storage).

With ``noise`` only (:data:`CLEAN_EFFECTS`), a value is exactly
``f cos_i (1 + noise n1)`` (``f`` of eq. 5 in float64, stored as float32).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..kernels import INV_PI, brdf_from_lobe, specular_value
from ..model import quat_to_matrix
from .directions import dome1_directions
from .noise import _gauss2
from ..terms import lobe2_sigma, masking_factor
from .effects import CLEAN_EFFECTS, DEFAULT_EFFECTS, resolve_effects
from .synth_height import render_with_height

__all__ = ["DEFAULT_EFFECTS", "CLEAN_EFFECTS", "parallax_offsets", "render_btf_values", "render_memory"]


def parallax_offsets(views, parallax):
    """Texel offsets (dcol, drow) of each view for a parallax of ``parallax`` texels per unit tan.

    ``(V, 2)`` int: ``round(parallax tan(theta_o) (cos phi, -sin phi))`` (rows grow downward,
    the texture's y axis points up).
    """
    views = np.asarray(views, dtype=np.float64)
    z = np.clip(views[:, 2], 1e-6, 1.0)  # guard: a view at the horizon
    tx = parallax * views[:, 0] / z
    ty = parallax * views[:, 1] / z
    return np.stack([np.rint(tx), np.rint(-ty)], -1).astype(np.int64)


@njit(cache=True, parallel=True)
def _specular_table(R, sig, lights, views):
    """Stage 1: the eq. 5 specular lobe (ks = 1) of every texel and pair, (M, V, L) float32.

    One :func:`pilefit.kernels.specular_value` call per (texel, view, light); the parallax
    shift and the truth both read this table, so no pair is evaluated twice.
    """
    M = R.shape[0]
    V, L = views.shape[0], lights.shape[0]
    out = np.empty((M, V, L), np.float32)  # float32: the values are stored as float32 anyway
    for m in prange(M):
        Rm = R[m]
        sx, sy = sig[m, 0], sig[m, 1]
        for v in range(V):
            for l in range(L):
                out[m, v, l] = specular_value(lights[l, 0], lights[l, 1], lights[l, 2],
                                              views[v, 0], views[v, 1], views[v, 2], Rm, sx, sy)
    return out


@njit(cache=True, parallel=True)
def _render_kernel(spec, spec_own, ks, kd, lights, views, src, tex_id, cosine_divided,
                   noise, floor, shadowing, interrefl, seed, g_light, g_view):
    """Stage 2: values (C, N, V, L) float32 and, per texel, the squared error and max against eq. 5.

    Texel ``n`` (parameters at row ``n``) seen from view ``v`` shows texel ``src[v, n]``
    (parallax) with the lobe table ``spec`` (the second lobe mixed in, if any); its truth is
    its own eq. 5 value, from ``spec_own`` (the same array without a second lobe).
    """
    N = src.shape[1]
    V, L, C = views.shape[0], lights.shape[0], ks.shape[1]
    out = np.empty((C, N, V, L), np.float32)  # channel-major: the writer's layout
    sse = np.zeros(N)
    vmax = np.zeros(N)
    useed = np.uint64(seed) * np.uint64(0x2545F4914F6CDD1D)
    for n in prange(N):
        acc = 0.0
        top = 0.0
        for v in range(V):
            m = src[v, n]
            wox, woy, woz = views[v, 0], views[v, 1], views[v, 2]
            go = g_view[v]
            for l in range(L):
                wix, wiy, wiz = lights[l, 0], lights[l, 1], lights[l, 2]
                above = wiz > 0.0 and woz > 0.0
                s = spec[m, v, l]
                s_own = spec_own[n, v, l]
                cosf = 1.0 if cosine_divided else max(wiz, 0.0)
                gi = g_light[l]
                lobe = (1.0 + wix * wox + wiy * woy + wiz * woz) * 0.5 * INV_PI
                base = np.uint64(((tex_id[n] * V + v) * L + l) * C)
                for c in range(C):
                    f = 0.0
                    f_true = 0.0
                    if above:  # eq. 5: f = ks spec + kd / pi; 0 below the horizon
                        f_true = brdf_from_lobe(ks[n, c], kd[n, c], s_own)
                        f = brdf_from_lobe(ks[m, c], kd[m, c], s)
                        if shadowing > 0.0 or interrefl > 0.0:
                            f = f * gi * go + interrefl * ks[m, c] * lobe
                    val = f * cosf
                    if noise > 0.0 or floor > 0.0:
                        n1, n2 = _gauss2(useed ^ (base + np.uint64(c)))
                        val = val * (1.0 + noise * n1) + floor * n2
                    out[c, n, v, l] = val
                    d = val - f_true * cosf
                    acc += d * d
                    top = max(top, val)
        sse[n] = acc
        vmax[n] = top
    return out, sse, vmax


def render_btf_values(params, lights=None, views=None, effects=None, seed=0, cosine_divided=False,
                      region=None):
    """Render BTF values of a parameter set with eq. 5 and the given effects.

    Parameters
    ----------
    params : dict   ``kd``, ``ks`` (H, W, 3), ``basis`` (H, W, 4), ``sigma`` (H, W, 2)
        (the "params" layout of ``docs/developing.md``; e.g. the real fits).
    lights, views : (L, 3), (V, 3)   default: :func:`dome1_directions`.
    effects : dict or None   keys of :data:`DEFAULT_EFFECTS` (missing keys are off, as in
        :data:`CLEAN_EFFECTS`); None means :data:`DEFAULT_EFFECTS`. ``compression`` is
        ignored here (it happens in the writer).
    seed : int >= 0          seed of the noise (hashed with the texel's position).
    cosine_divided : bool    False: ``f cos_i`` (the Bonn convention); True: ``f``.
    region : (x0, y0, w, h) or None   render only that block (parallax still looks up the
        whole image, periodic), so a writer can pull blocks of a large image.

    Returns
    -------
    values : ndarray (h, w, V, L, C) float32 (a view of channel-major memory, which
        :func:`write_btf` factorises without copying)
    psnr : ndarray (h, w) float32   angular PSNR, dB, of the values against eq. 5 without
        effects (``20 log10(max / RMSE)``; inf for noiseless data without effects).
    """
    eff = resolve_effects(effects)
    lights = dome1_directions() if lights is None else np.asarray(lights, dtype=np.float64)
    views = dome1_directions() if views is None else np.asarray(views, dtype=np.float64)
    kd = np.asarray(params["kd"], dtype=np.float64)
    H, W = kd.shape[:2]
    ks = np.asarray(params["ks"], dtype=np.float64).reshape(H * W, -1)
    kd = kd.reshape(H * W, -1)
    R = quat_to_matrix(np.asarray(params["basis"], dtype=np.float64)).reshape(H * W, 3, 3)
    sig = np.asarray(params["sigma"], dtype=np.float64).reshape(H * W, 2)
    for name, a in (("kd", kd), ("ks", ks), ("sigma", sig)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"render_btf_values: params[{name!r}] contains NaN or Inf")
    if seed < 0:
        raise ValueError(f"render_btf_values: seed must be >= 0, got {seed}")
    x0, y0, w, h = (0, 0, W, H) if region is None else (int(r) for r in region)
    if w < 1 or h < 1 or x0 < 0 or y0 < 0 or x0 + w > W or y0 + h > H:
        raise ValueError(f"render_btf_values: region {region} outside the {W} x {H} image")
    if eff.get("height_field"):  # physical parallax: pilefit.btf.synth_height
        return render_with_height(params, lights, views, eff, int(seed), bool(cosine_divided), (x0, y0, w, h),
                                  render=render_btf_values)
    yy, xx = np.mgrid[y0:y0 + h, x0:x0 + w]
    off = parallax_offsets(views, eff["parallax"])
    sx_ = np.mod(xx.ravel()[None, :] + off[:, :1], W)
    sy_ = np.mod(yy.ravel()[None, :] + off[:, 1:], H)
    tex = (yy * W + xx).ravel()
    src = (sy_ * W + sx_).astype(np.int64)  # (V, n) texel seen by view v
    # compact the parameters to the texels touched
    used, inv = np.unique(np.concatenate([tex, src.ravel()]), return_inverse=True)
    own = inv[:len(tex)]
    srcc = inv[len(tex):].reshape(src.shape)
    # the kernel indexes texel n's own parameters at position n: put them first
    order = np.concatenate([own, np.setdiff1d(np.arange(len(used)), own)])
    remap = np.empty(len(used), np.int64)
    remap[order] = np.arange(len(used))
    sel = used[order]
    R_sel, sig_sel = np.ascontiguousarray(R[sel]), np.ascontiguousarray(sig[sel])
    spec_own = _specular_table(R_sel, sig_sel, lights, views)
    spec = spec_own
    w2 = eff.get("second_lobe", 0.0)
    if w2 > 0:  # the second lobe: the mixture of the two lobes' tables (float64, stored as float32)
        spec2 = _specular_table(R_sel, np.ascontiguousarray(lobe2_sigma(sig_sel)), lights, views)
        spec = ((1.0 - w2) * spec_own.astype(np.float64) + w2 * spec2.astype(np.float64)).astype(np.float32)
    vals, sse, vmax = _render_kernel(spec, spec_own, np.ascontiguousarray(ks[sel]), np.ascontiguousarray(kd[sel]),
                                     lights, views, np.ascontiguousarray(remap[srcc]),
                                     tex.astype(np.int64), bool(cosine_divided), eff["noise"],
                                     eff["noise_floor"], eff["shadowing"], eff["interreflection"],
                                     int(seed), masking_factor(lights[:, 2], eff["shadowing"]),
                                     masking_factor(views[:, 2], eff["shadowing"]))
    C = ks.shape[1]
    rmse = np.sqrt(sse / (len(views) * len(lights) * C))
    with np.errstate(divide="ignore"):
        psnr = np.where(rmse > 0, 20 * np.log10(np.maximum(vmax, 1e-30) / np.where(rmse > 0, rmse, 1)),
                        np.inf)
    vals = np.moveaxis(vals.reshape(C, h, w, len(views), len(lights)), 0, -1)  # a view
    return (vals,
            psnr.reshape(h, w).astype(np.float32))


def render_memory(w, h, n_lights, n_views, views=None, parallax=0.0, height_field=False):
    """Peak memory of :func:`render_btf_values` for a ``w x h`` region, bytes.

    The values (``3 w h L V`` float32) plus the specular table of the region and the texels
    its parallax reaches (``(w + 2 d)(h + 2 d) L V`` float32, ``d`` the largest parallax
    offset of ``views``, in texels).
    """
    d = 0
    if views is not None and parallax > 0:
        d = int(np.abs(parallax_offsets(views, parallax)).max())
    rows = int(n_lights) * int(n_views)
    if height_field:  # the values plus two view chunks of 300 MB (pilefit.btf.synth_height)
        return 4 * rows * 3 * int(w) * int(h) + 600_000_000 + 100 * int(w) * int(h) * int(n_views)
    return 4 * rows * (3 * int(w) * int(h) + (int(w) + 2 * d) * (int(h) + 2 * d))
