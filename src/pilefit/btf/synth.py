"""A synthetic brushed pile fabric, measured like a Bonn BTF, with ground truth.

Per-texel parameter maps (:func:`synthetic_params`) follow the statistics of the real
Alcantara fits (``shared/data/alcantara-fits``, analysed with ``np.log`` of the luminances
and sigmas): spatial correlation of about one texel (autocorrelation 0.3-0.45 at lag 1,
~0.1 at lag 2, none beyond 4), log-normal luminances (kd median 0.008-0.012, log std 1.8;
ks median 0.24-0.27, log std 1.1; correlation of log kd and log ks -0.56), log sigma
(sx median 0.40, log std 0.22; sy median 0.60, log std 0.29; corr(log sx, log sy) 0.6,
corr(log ks, log sx) 0.47), one chromaticity per texel shared by kd and ks
(median RGB / luminance (1.49, 0.90, 0.59)), normals tilted 11-12 deg (median, per-texel
spread about 0.25 rad) *against* the state's brushing direction (``pilefit.states``),
tangents mostly along the texture's y axis. The fabric (its dye and fibre fields) is the
same in every state; the lean and a small per-state perturbation differ.

:func:`render_btf_values` renders eq. 5 (compiled, :func:`pilefit.kernels.specular_value`)
at the measured directions with switchable effects the model lacks:

``noise`` (relative, e.g. 0.01) and ``noise_floor`` (absolute)
    sensor noise: ``v (1 + noise n1) + noise_floor n2``, ``n1, n2 ~ N(0, 1)`` drawn from a
    counter-based hash of (seed, texel, view, light, channel) -- independent of tiling.
``shadowing``
    shadowing and masking of the pile at grazing angles: the value is multiplied by
    ``g(cos_i) g(cos_o)``, ``g(mu) = 1 - shadowing exp(-mu / 0.15)`` (1 at the normal,
    ``1 - shadowing`` at the horizon; 0.85 - 0.91 at the lowest Bonn ring for 0.5).
``interreflection``
    light scattered more than once among the fibres: an extra smooth term
    ``interreflection ks (1 + wi.wo) / (2 pi)`` added to ``f``.
``parallax``
    misregistration of grazing views: view ``v`` sees the texel displaced by
    ``parallax tan(theta_o)`` texels along the view's azimuth (nearest texel, periodic).
``compression``
    the DFMF truncation: K components per channel (None: lossless storage).

With ``noise`` only (:data:`CLEAN_EFFECTS`), a value is exactly
``f cos_i (1 + noise n1)`` (``f`` of eq. 5 in float64, stored as float32).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from numba import njit, prange
from scipy.ndimage import gaussian_filter

from ..atomic import write_text
from ..kernels import specular_value
from ..model import luminance, matrix_to_quat, normalize, quat_to_matrix
from ..states import STATES, brushing_direction, state_index
from .dfmf import write_btf
from .directions import dome1_directions

__all__ = [
    "DEFAULT_EFFECTS",
    "CLEAN_EFFECTS",
    "synthetic_params",
    "render_btf_values",
    "synthesize_dataset",
    "parallax_offsets",
    "write_rendered_btf",
    "fits_to_params",
]

#: Realistic default: every effect on, DFMF compressed to 64 components.
DEFAULT_EFFECTS = dict(noise=0.01, noise_floor=2e-4, shadowing=0.5, interreflection=0.05,
                       parallax=0.5, compression=64)

#: Clean data for recovery tests: eq. 5 plus 1 % relative noise, stored losslessly.
CLEAN_EFFECTS = dict(noise=0.01, noise_floor=0.0, shadowing=0.0, interreflection=0.0,
                     parallax=0.0, compression=None)

#: Every effect off: a missing key in an ``effects`` dict means this.
_OFF = dict(noise=0.0, noise_floor=0.0, shadowing=0.0, interreflection=0.0, parallax=0.0, compression=None)

_KEYS = set(DEFAULT_EFFECTS)
_SHADOW_MU0 = 0.15

#: Statistics of the real fits (see the module docstring).
_CHROMA = np.array([1.49, 0.90, 0.59])


def _effects(effects):
    eff = dict(DEFAULT_EFFECTS if effects is None else _OFF)
    if effects is not None:
        unknown = set(effects) - _KEYS
        if unknown:
            raise ValueError(f"unknown effects {sorted(unknown)}; known: {sorted(_KEYS)}")
        eff.update(effects)
    for k in ("noise", "noise_floor", "shadowing", "interreflection", "parallax"):
        v = float(eff[k])
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"effect {k} must be a finite number >= 0, got {eff[k]!r}")
        eff[k] = v
    if eff["shadowing"] > 1:
        raise ValueError(f"effect shadowing must be in [0, 1], got {eff['shadowing']}")
    c = eff["compression"]
    if c is not None and (int(c) != c or c < 1):
        raise ValueError(f"effect compression must be None or a component count >= 1, got {c!r}")
    return eff


def _field(rng, shape, corr=0.9):
    """Unit-variance Gaussian random field with a correlation length of ~``corr`` texels (periodic)."""
    g = gaussian_filter(rng.standard_normal(shape), corr, mode="wrap")
    return (g - g.mean()) / max(g.std(), 1e-12)


def synthetic_params(width=64, height=64, state="center_right", seed=0, tilt_deg=11.5):
    """Ground-truth parameter maps of one brushing state.

    Parameters
    ----------
    width, height : int     texels.
    state : str             one of :data:`pilefit.states.STATES`.
    seed : int              the fabric's seed (the same in every state).
    tilt_deg : float        median tilt of the normals against the brushing direction.

    Returns
    -------
    params : dict  ``kd``, ``ks`` (H, W, 3), ``basis`` (H, W, 4) quaternion (x, y, z, w) of
        ``[t b n]`` with ``sx <= sy``, ``sigma`` (H, W, 2); float32.
    """
    si = state_index(state)
    shape = (height, width)
    fab = np.random.default_rng([int(seed), 0])
    st = np.random.default_rng([int(seed), 1 + si])
    g = [_field(fab, shape) for _ in range(5)]
    p = [_field(st, shape) for _ in range(6)]
    mix = lambda a, b, w: w * a + math.sqrt(1 - w * w) * b  # noqa: E731  (unit variance kept)
    a_kd = mix(g[0], p[0], 0.95)
    a_ks = mix(-0.56 * a_kd + math.sqrt(1 - 0.56 ** 2) * g[1], p[1], 0.9)
    a_sx = mix(0.47 * a_ks + math.sqrt(1 - 0.47 ** 2) * g[2], p[2], 0.8)
    a_sy = mix(0.6 * a_sx + 0.8 * g[3], p[3], 0.8)
    lum_kd = np.clip(np.exp(np.log(0.010) + 1.8 * a_kd), 5e-5, 0.25)
    lum_ks = np.clip(np.exp(np.log(0.25) + 1.1 * a_ks), 1e-3, 4.0)
    sx = np.clip(np.exp(np.log(0.40) + 0.22 * a_sx), 0.05, 0.9)
    sy = np.clip(np.exp(np.log(0.62) + 0.29 * a_sy), 0.08, 3.0)
    sy = np.maximum(sy, 1.02 * sx)  # stored convention sx <= sy
    chroma = _CHROMA * np.exp(0.04 * g[4][..., None] * np.array([1.0, 0.0, -1.0]))
    chroma = chroma / luminance(chroma)[..., None]
    # normal: tilted against the brushing direction, with a per-texel spread
    d = -brushing_direction(state)
    tilt = np.radians(tilt_deg)
    nx = math.tan(tilt) * d[0] + 0.18 * p[4]
    ny = math.tan(tilt) * d[1] + 0.18 * p[5]
    n = normalize(np.stack([nx, ny, np.ones(shape)], -1))
    # tangent: the texture's y axis made orthogonal to n, turned about n by ~10 deg
    yax = np.array([0.0, 1.0, 0.0])
    t = normalize(yax - np.sum(n * yax, -1, keepdims=True) * n)
    ang = np.radians(10.0) * _field(st, shape)
    b0 = np.cross(n, t)
    t = np.cos(ang)[..., None] * t + np.sin(ang)[..., None] * b0
    b = np.cross(n, t)
    R = np.stack([t, b, n], axis=-1)  # columns t, b, n
    return {
        "kd": (lum_kd[..., None] * chroma).astype(np.float32),
        "ks": (lum_ks[..., None] * chroma).astype(np.float32),
        "basis": matrix_to_quat(R).astype(np.float32),
        "sigma": np.stack([sx, sy], -1).astype(np.float32),
    }


def _shadow_factor(mu, shadowing):
    """Shadowing / masking factor ``g(mu) = 1 - shadowing exp(-mu / 0.15)``, ``mu = max(cos, 0)``."""
    return 1.0 - shadowing * np.exp(-np.maximum(np.asarray(mu, dtype=np.float64), 0.0) / _SHADOW_MU0)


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


@njit(cache=True, inline="always")
def _splitmix(x):
    x = (x + np.uint64(0x9E3779B97F4A7C15))
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


@njit(cache=True, inline="always")
def _gauss2(key):
    """Two independent standard normal numbers from a 64-bit key.

    Marsaglia's polar method on hashed uniforms (no sin / cos): ``(u, v)`` uniform in the
    square, rejected outside the unit disk (21 %), rehashing the key for each try.
    """
    h = key
    while True:
        h = _splitmix(h)
        u = ((h >> np.uint64(32)) + np.uint64(1)) * (2.0 / 4294967297.0) - 1.0  # (-1, 1)
        v = ((h & np.uint64(0xFFFFFFFF)) + np.uint64(1)) * (2.0 / 4294967297.0) - 1.0
        q = u * u + v * v
        if 0.0 < q < 1.0:
            f = math.sqrt(-2.0 * math.log(q) / q)
            return u * f, v * f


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
def _render_kernel(spec, ks, kd, lights, views, src, tex_id, cosine_divided,
                   noise, floor, shadowing, interrefl, seed, g_light, g_view):
    """Stage 2: values (C, N, V, L) float32 and, per texel, the squared error and max against eq. 5.

    Texel ``n`` (parameters at row ``n``) seen from view ``v`` shows texel ``src[v, n]``
    (parallax); its truth is its own eq. 5 value.
    """
    N = src.shape[1]
    V, L, C = views.shape[0], lights.shape[0], ks.shape[1]
    out = np.empty((C, N, V, L), np.float32)  # channel-major: the writer's layout
    sse = np.zeros(N)
    vmax = np.zeros(N)
    inv_pi = 1.0 / math.pi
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
                s_own = spec[n, v, l]
                cosf = 1.0 if cosine_divided else max(wiz, 0.0)
                gi = g_light[l]
                lobe = (1.0 + wix * wox + wiy * woy + wiz * woz) * 0.5 * inv_pi
                base = np.uint64(((tex_id[n] * V + v) * L + l) * C)
                for c in range(C):
                    f = 0.0
                    f_true = 0.0
                    if above:  # eq. 5: f = ks spec + kd / pi; 0 below the horizon
                        f_true = ks[n, c] * s_own + kd[n, c] * inv_pi
                        f = ks[m, c] * s + kd[m, c] * inv_pi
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
    eff = _effects(effects)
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
    spec = _specular_table(np.ascontiguousarray(R[sel]), np.ascontiguousarray(sig[sel]), lights, views)
    vals, sse, vmax = _render_kernel(spec, np.ascontiguousarray(ks[sel]), np.ascontiguousarray(kd[sel]),
                                     lights, views, np.ascontiguousarray(remap[srcc]),
                                     tex.astype(np.int64), bool(cosine_divided), eff["noise"],
                                     eff["noise_floor"], eff["shadowing"], eff["interreflection"],
                                     int(seed), _shadow_factor(lights[:, 2], eff["shadowing"]),
                                     _shadow_factor(views[:, 2], eff["shadowing"]))
    C = ks.shape[1]
    rmse = np.sqrt(sse / (len(views) * len(lights) * C))
    with np.errstate(divide="ignore"):
        psnr = np.where(rmse > 0, 20 * np.log10(np.maximum(vmax, 1e-30) / np.where(rmse > 0, rmse, 1)),
                        np.inf)
    vals = np.moveaxis(vals.reshape(C, h, w, len(views), len(lights)), 0, -1)  # a view
    return (vals,
            psnr.reshape(h, w).astype(np.float32))


def fits_to_params(fits, crop=None):
    """A params dict from a fit file of ``shared/data/alcantara-fits`` (or its loaded dict).

    Maps ``quat_xyzw`` -> ``basis`` and ``sigma_xy`` -> ``sigma``; ``crop`` is
    ``(x0, y0, w, h)`` or None. Arrays are float32 (H, W, ...).
    """
    z = np.load(fits) if isinstance(fits, (str, Path)) else fits
    keys = {"kd": "kd", "ks": "ks", "basis": "quat_xyzw" if "quat_xyzw" in z else "basis",
            "sigma": "sigma_xy" if "sigma_xy" in z else "sigma"}
    out = {}
    for k, src in keys.items():
        a = np.asarray(z[src], dtype=np.float32)
        if crop is not None:
            x0, y0, w, h = crop
            a = a[y0:y0 + h, x0:x0 + w]
        out[k] = a
    return out


def write_rendered_btf(path, params, lights=None, views=None, effects=None, seed=0, n_components=64,
                       max_bytes=2 << 30, **write_kw):
    """Render ``params`` (:func:`render_btf_values`) and write them as a DFMF file.

    Renders in memory when the values fit in ``max_bytes`` (float32), else hands
    :func:`write_btf` a callable that renders 32 x 32 blocks on demand (each pass of the
    randomised SVD renders them again), so any image size works, e.g. the full
    150 x 150 real fits. ``effects['compression']`` is ignored: ``n_components`` decides.
    Returns :func:`write_btf`'s dict plus ``psnr`` (H, W) of the values against eq. 5.
    """
    lights = dome1_directions() if lights is None else np.asarray(lights, dtype=np.float64)
    views = dome1_directions() if views is None else np.asarray(views, dtype=np.float64)
    H, W = np.shape(params["kd"])[:2]
    cos_div = bool(write_kw.get("cosine_divided", False))
    nbytes = H * W * len(lights) * len(views) * 3 * 4
    if nbytes <= max_bytes:
        vals, psnr = render_btf_values(params, lights, views, effects, seed=seed, cosine_divided=cos_div)
        res = write_btf(path, vals, lights, views, n_components=n_components, **write_kw)
    else:
        psnr = np.zeros((H, W), np.float32)

        def block(x0, y0, w, h):
            v, p = render_btf_values(params, lights, views, effects, seed=seed, cosine_divided=cos_div,
                                     region=(x0, y0, w, h))
            psnr[y0:y0 + h, x0:x0 + w] = p
            return v

        res = write_btf(path, block, lights, views, n_components=n_components, width=W, height=H,
                        block_size=32, **write_kw)
    res["psnr"] = psnr
    return res


def synthesize_dataset(out_dir, width=64, height=64, states=STATES, seed=0, effects=None,
                       directions=None, colour_model=0, scalar="float", cosine_divided=False):
    """Write a synthetic brushed-fabric dataset: ``<state>.btf`` and ``truth/<state>.exr``.

    Parameters
    ----------
    out_dir : str or Path
    width, height : int        texels per state.
    states : iterable of str   brushing states (default all eight, :data:`STATES`).
    seed : int                 fabric and noise seed.
    effects : dict or None     see :data:`DEFAULT_EFFECTS` (None) and :data:`CLEAN_EFFECTS`;
        missing keys are off.
    directions : (n, 3) or None  lights = views (default: the 151 Dome 1 directions).
    colour_model, scalar, cosine_divided : passed to :func:`write_btf`.

    Returns
    -------
    dict  ``{"states": {state: {"btf": path, "truth": path}}, "effects": ..., "seconds": ...}``;
        also written as ``out_dir/dataset.json``. The truth textures hold ``kd``, ``ks``,
        ``basis``, ``sigma`` and ``psnr`` (of the data before compression against eq. 5).
    """
    from ..textures import write_texture

    t0 = time.perf_counter()
    eff = _effects(effects)
    out = Path(out_dir)
    dirs = dome1_directions() if directions is None else np.asarray(directions, dtype=np.float64)
    states = list(states)
    for s in states:
        state_index(s)
    rec = {}
    for s in states:
        params = synthetic_params(width, height, s, seed)
        vals, psnr = render_btf_values(params, dirs, dirs, eff, seed=seed * 16 + state_index(s),
                                       cosine_divided=cosine_divided)
        btf_path = out / f"{s}.btf"
        write_btf(btf_path, vals, dirs, dirs, n_components=eff["compression"], colour_model=colour_model,
                  scalar=scalar, cosine_divided=cosine_divided, seed=seed,
                  metadata={"measurement_setup": "pilefit synthetic brushed fabric",
                            "image_sensor": "synthetic", "light_source": "synthetic",
                            "xml": json.dumps({"state": s, "seed": seed, "effects": eff})})
        del vals
        truth = out / "truth" / f"{s}.exr"
        write_texture(truth, dict(params, psnr=psnr),
                      attributes={"state": s, "seed": str(seed), "effects": json.dumps(eff)})
        rec[s] = {"btf": str(btf_path), "truth": str(truth)}
    summary = {"states": rec, "width": width, "height": height, "seed": seed, "effects": eff,
               "seconds": time.perf_counter() - t0}
    write_text(out / "dataset.json", json.dumps(summary, indent=2))
    return summary
