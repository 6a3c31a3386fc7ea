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
same in every state; the lean and a small per-state perturbation differ. That is the
``blobs`` fabric (the default); ``fabric="suede"`` (:func:`_suede_params`) is finer grained
and streaked along each state's brushing direction, with the real fits' skewed, heavy-tailed
per-texel distributions (``docs/textures.md``; measured by :mod:`pilefit.btf.fabric_stats`).

:func:`render_btf_values` (:mod:`pilefit.btf.synth_render`) renders eq. 5 with the effects
the model lacks (noise, shadowing, interreflection, parallax; :data:`DEFAULT_EFFECTS`);
:func:`write_rendered_btf` writes the rendered values as a DFMF file, in memory for small
images and block by block for large ones (each block rendered once and kept in a temporary
file for the later passes of the writer's randomised SVD), so that memory stays bounded
(:func:`synth_memory`);
:func:`synthesize_dataset` writes a whole dataset (``pilefit synth``).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

from ..atomic import write_text
from ..interrupt import deferred_interrupt
from ..model import luminance, matrix_to_quat, normalize
from ..states import STATES, brushing_direction, state_index
from .synth_look import SUEDE_BOUNDS, settle_appearance, streak_frequencies
from ..textures import write_texture
from .dfmf_write import btf_file_bytes, check_free_space, write_btf, write_memory
from .directions import dome1_directions
from .effects import DENSE_VALUES_MAX
from .synth_height import height_map
from .synth_render import CLEAN_EFFECTS, DEFAULT_EFFECTS, parallax_offsets, render_btf_values, render_memory
from .effects import resolve_effects as _effects

__all__ = [
    "DEFAULT_EFFECTS",
    "CLEAN_EFFECTS",
    "synthetic_params",
    "render_btf_values",
    "synthesize_dataset",
    "parallax_offsets",
    "write_rendered_btf",
    "fits_to_params",
    "synth_memory",
    "DENSE_VALUES_MAX",
    "SEED_MAX",
    "FABRICS",
    "check_fabric",
]

#: Largest seed of a synthetic dataset: the noise kernels hash ``seed * 16 + state`` as a signed
#: 64-bit integer, so ``0 <= seed < 2**59`` (the config schema's bound of ``synthetic.seed``).
SEED_MAX = 2**59 - 1

#: Statistics of the real fits (see the module docstring).
_CHROMA = np.array([1.49, 0.90, 0.59])


def _field(rng, shape, corr=0.9):
    """Unit-variance Gaussian random field with a correlation length of ~``corr`` texels (periodic)."""
    g = gaussian_filter(rng.standard_normal(shape), corr, mode="wrap")
    return (g - g.mean()) / max(g.std(), 1e-12)


#: The fabric models of :func:`synthetic_params`.
FABRICS = ("blobs", "suede")


def check_fabric(fabric):
    """``fabric`` if it is one of :data:`FABRICS`, else ``ValueError`` naming the allowed values."""
    if not isinstance(fabric, str) or fabric not in FABRICS:
        raise ValueError(f"unknown fabric {fabric!r}; expected one of {', '.join(FABRICS)}")
    return fabric


def _params(lum_kd, lum_ks, chroma, n, ang, sx, sy):
    """The params dict of the maps (float32): kd, ks = luminance x chromaticity (one per texel);
    the basis ``[t b n]`` with ``t`` the texture's y axis made orthogonal to ``n`` (H, W, 3),
    turned about ``n`` by ``ang`` (H, W) radians; sigma ``(sx, sy)``."""
    yax = np.array([0.0, 1.0, 0.0])
    t = normalize(yax - np.sum(n * yax, -1, keepdims=True) * n)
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


def synthetic_params(width=64, height=64, state="center_right", seed=0, tilt_deg=11.5, fabric="blobs"):
    """Ground-truth parameter maps of one brushing state.

    Parameters
    ----------
    width, height : int >= 1   texels.
    state : str             one of :data:`pilefit.states.STATES`.
    seed : int              the fabric's seed (the same in every state).
    tilt_deg : float        ``blobs``: median tilt of the normals against the brushing
        direction; ``suede``: scales the normals' whole slope distribution so that their median
        tilt is about ``tilt_deg`` (leaning against the brushing direction on average).
    fabric : ``"blobs"`` or ``"suede"``  (:data:`FABRICS`)
        ``blobs`` (default, the model of the module docstring): isotropic blobs of ~1 texel,
        the same in every state. ``suede`` (:func:`_suede_params`): finer-grained fields
        streaked along the state's brushing direction, with the per-texel distributions of the
        real fits (skewed luminances, heavy-tailed normals and tangents); see ``docs/textures.md``.

    Returns
    -------
    params : dict  ``kd``, ``ks`` (H, W, 3), ``basis`` (H, W, 4) quaternion (x, y, z, w) of
        ``[t b n]`` with ``sx <= sy``, ``sigma`` (H, W, 2); float32.
    """
    check_fabric(fabric)
    width, height = _check_size("width", width), _check_size("height", height)
    si = state_index(state)
    if fabric == "suede":
        return _suede_params(width, height, state, int(seed), float(tilt_deg))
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
    # tangent: the texture's y axis turned about n by ~10 deg
    return _params(lum_kd, lum_ks, chroma, n, np.radians(10.0) * _field(st, shape), sx, sy)


#: ``suede``: correlation lengths (texels) of its fields along and across the brushing direction
#: (an exponential covariance ``exp(-r)``, :func:`_streaks`), chosen so that log ks luminance
#: has a lag-1 correlation of ~0.64 along and ~0.29 across the streaks at 150 x 150 (docs/textures.md).
_SUEDE_ALONG, _SUEDE_ACROSS = 1.5, 0.65
#: ``suede``: the normals' and tangents' fields are this much longer (the real fits' normals
#: have lag-1 correlations of 0.41-0.57, their ks luminance 0.34-0.42).
_SUEDE_ORIENT_SCALE = 1.3
#: ``suede``: correlations of the Gaussian fields behind log kd, log ks, log sx, log sy and the
#: normals' spread, ``2 sin(pi rho / 6)`` of the Spearman rank correlations rho of those maps
#: (the spread: of the tilt) in the real fits, averaged over the two patches.
_SUEDE_CORR = np.array([
    [1.00, -0.78, -0.65, -0.61, -0.36],
    [-0.78, 1.00, 0.56, 0.78, 0.65],
    [-0.65, 0.56, 1.00, 0.57, 0.32],
    [-0.61, 0.78, 0.57, 1.00, 0.47],
    [-0.36, 0.65, 0.32, 0.47, 1.00],
])
#: ``suede``: weight of the fabric's own fields (the same white noise in every state) against
#: the state's fields in each of the maps above. 0: each state draws its own texture, as in the
#: real fits, whose states' log ks luminances are uncorrelated texel by texel (0.01 between
#: top_left and bottom_right, at most 0.07 at any shift of up to 3 texels).
_SUEDE_FABRIC_WEIGHT = 0.0
#: ``suede``: log-normal spread across states of (ks level, ks contrast, kd / ks, sy): the real
#: states differ (top_left against bottom_right: ks median 0.236 / 0.274, ks contrast 1.34 /
#: 0.52, kd / ks 0.045 / 0.026, sy 0.579 / 0.648; over the eight patches ks medians 0.23-0.31
#: and contrasts 0.39-1.34), each state draws its factors from the seed.
_SUEDE_STATE_SPREAD = np.array([0.08, 0.30, 0.20, 0.03])
#: ``suede``: scale of the normals' per-texel slope spread before :func:`settle_appearance`,
#: which straightens the normals where that removes visible speckle (median tilt -1.2 deg):
#: the start value lands on the real fits' median tilt.
_SUEDE_SPREAD = 0.22


def _streaks(white, direction, along, across):
    """A periodic, unit-variance random field streaked along ``direction``.

    ``white`` (H, W) noise filtered in the Fourier domain by the square root of the spectrum
    of the covariance ``exp(-sqrt((du / along)**2 + (dv / across)**2))``, ``du`` along the unit
    2-vector ``direction`` (texture ``x``, ``y``; ``y`` points up, against the rows) and ``dv``
    across it: periodic, so the patch tiles. Returns (H, W) float64 with mean 0 and std 1
    (all zeros where the filtered noise is constant, e.g. a 1 x 1 patch).
    """
    ku, kv = streak_frequencies(white.shape, direction)
    amp = (1.0 + (2.0 * np.pi) ** 2 * ((along * ku) ** 2 + (across * kv) ** 2)) ** -0.75
    g = np.fft.ifft2(np.fft.fft2(white) * amp).real
    g = g - g.mean()
    s = g.std()
    return g / s if s > 1e-9 else np.zeros_like(g)


def _suede_params(width, height, state, seed, tilt_deg, settle=True):
    """``fabric="suede"`` of :func:`synthetic_params` (sizes and state already checked).

    Every map derives from fields of :func:`_streaks` elongated along the state's brushing
    direction, from the fabric's white noise (the same in every state, weight
    :data:`_SUEDE_FABRIC_WEIGHT`) mixed with the state's own; each state scales its levels by
    its own factors (:data:`_SUEDE_STATE_SPREAD`, drawn from ``seed`` and the state). Marginals
    from the real fits (``docs/textures.md``), before those factors: log ks luminance median
    log 0.25, 0.45 per unit above and a long dark tail below; log kd median log 0.009, 2.3 per
    unit below and saturating at ~+2.4 above; sx median 0.40 (log std 0.22), sy median 0.61
    (log 0.23 above, 0.33 below) with ``sy >= 1.02 sx``; one chromaticity per texel (log spread
    0.0045); normal slopes ``0.109`` against the brushing direction plus a heavy-tailed spread
    (Gaussian times log-normal); tangent along the texture's y axis turned about the normal by
    a heavy-tailed angle (~17 deg at the quartiles). Drawn independently, such maps render as
    speckle; :func:`pilefit.btf.synth_look.settle_appearance` (``settle``, on by default) then
    moves each texel along what eq. 5 cannot see until the rendering is streaked and smooth,
    as the real fits' renderings are.
    """
    shape = (height, width)
    si = state_index(state)
    u = brushing_direction(state)
    fab = np.random.default_rng([seed, 100])
    st = np.random.default_rng([seed, 101 + si])

    def streaks(rng, k=1.0):
        return _streaks(rng.standard_normal(shape), u, k * _SUEDE_ALONG, k * _SUEDE_ACROSS)

    levels = np.random.default_rng([seed, 200 + si]).standard_normal(4)
    f_ks, f_contrast, f_kd, f_sy = np.exp(_SUEDE_STATE_SPREAD * levels)
    L = np.linalg.cholesky(_SUEDE_CORR)
    zf = np.tensordot(L, np.stack([streaks(fab) for _ in range(5)]), 1)
    zs = np.tensordot(L, np.stack([streaks(st) for _ in range(5)]), 1)
    w = _SUEDE_FABRIC_WEIGHT
    a_kd, a_ks, a_sx, a_sy, a_spread = w * zf + math.sqrt(1.0 - w * w) * zs
    chroma_field = streaks(fab)
    lks = f_contrast * np.where(a_ks > 0, 0.45 * a_ks, 0.2 * a_ks - 0.7 * a_ks ** 2)
    lum_ks = np.clip(0.25 * f_ks * np.exp(lks), *SUEDE_BOUNDS["ks"])
    lkd = np.where(a_kd > 0, 2.4 * np.tanh(0.75 * a_kd), 2.3 * a_kd)
    lum_kd = np.clip(0.0090 * f_ks * f_kd * np.exp(lkd), *SUEDE_BOUNDS["kd"])
    sx = np.clip(0.40 * np.exp(0.22 * a_sx), *SUEDE_BOUNDS["sx"])
    sy = np.clip(0.61 * f_sy * np.exp(np.where(a_sy > 0, 0.23, 0.33) * a_sy), *SUEDE_BOUNDS["sy"])
    sy = np.maximum(sy, 1.02 * sx)  # stored convention sx <= sy
    chroma = _CHROMA * np.exp(0.0045 * chroma_field[..., None] * np.array([1.0, 0.0, -1.0]))
    chroma = chroma / luminance(chroma)[..., None]
    # normal: slopes against the brushing direction, heavy-tailed (Gaussian x log-normal)
    k = _SUEDE_ORIENT_SCALE
    d = -u
    e = np.array([-d[1], d[0]])
    spread = _SUEDE_SPREAD * np.exp(1.0 * a_spread)
    s_along = 0.109 + 0.7 * spread * streaks(st, k)
    s_across = spread * streaks(st, k)
    scale = math.tan(math.radians(tilt_deg)) / math.tan(math.radians(11.5))
    nx = scale * (s_along * d[0] + s_across * e[0])
    ny = scale * (s_along * d[1] + s_across * e[1])
    n = normalize(np.stack([nx, ny, np.ones(shape)], -1))
    # tangent: the texture's y axis turned about n (heavy-tailed)
    ang = np.clip(np.radians(20.0) * streaks(st, k) * np.exp(0.5 * streaks(st, k)), -1.4, 1.4)
    p = _params(lum_kd, lum_ks, chroma, n, ang, sx, sy)
    return settle_appearance(p, u) if settle else p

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


#: Texels per side of the blocks rendered for the block-by-block writer.
_BLOCK = 32

#: Memory of the interpreter with NumPy, SciPy, numba and the compiled kernels loaded, bytes.
_BASE_MEMORY = 400_000_000


def synth_memory(width, height, n_lights, n_views, n_components=64, colour_model=0, views=None,
                 parallax=0.0, max_bytes=DENSE_VALUES_MAX, height_field=False):
    """Estimated peak memory of :func:`write_rendered_btf` (one state of :func:`synthesize_dataset`).

    Parameters
    ----------
    width, height : int        texels.
    n_lights, n_views : int    directions.
    n_components : int or None   K (None: lossless).
    colour_model : 0 or 11.
    views : (V, 3) or None, parallax : float   for the parallax halo of a rendered block.
    max_bytes : int            the dense / block-by-block threshold (:data:`DENSE_VALUES_MAX`).
    height_field : bool        the ``height_field`` effect is on (its view-chunked rendering).

    Returns
    -------
    (bytes, mode) : estimated peak resident memory and ``'dense'`` (all values rendered at
        once, ``12 W H L V`` bytes) or ``'blocks'`` (32 x 32 blocks, kept on disk between
        the passes: as much disk space, not memory).
        The sum of :data:`_BASE_MEMORY`, the parameter maps (~200 bytes per texel),
        :func:`render_memory` and :func:`pilefit.btf.dfmf_write.write_memory`.
    """
    W, H, L, V = int(width), int(height), int(n_lights), int(n_views)
    rows, cols = L * V, W * H
    values = 12 * rows * cols
    common = _BASE_MEMORY + 200 * cols
    if values <= max_bytes:
        extra = values if colour_model != 0 else 0  # the encoded copy of model 11
        return (common + render_memory(W, H, L, V, views, parallax, height_field) + extra
                + write_memory(W, H, rows, n_components, block_texels=0), "dense")
    b = min(_BLOCK, W), min(_BLOCK, H)
    return (common + render_memory(b[0], b[1], L, V, views, parallax, height_field)
            + write_memory(W, H, rows, n_components, block_texels=b[0] * b[1]), "blocks")


def write_rendered_btf(path, params, lights=None, views=None, effects=None, seed=0, n_components=64,
                       max_bytes=DENSE_VALUES_MAX, svd_seed=0, keep_blocks=True, **write_kw):
    """Render ``params`` (:func:`render_btf_values`) and write them as a DFMF file.

    Renders in memory when the values fit in ``max_bytes`` (float32), else hands
    :func:`write_btf` a callable that renders 32 x 32 blocks on demand, so memory stays
    bounded (:func:`synth_memory`) and any image size works, e.g. 512 x 512 texels at the
    Dome 1 directions. The randomised SVD reads the values 4 times (1 subspace iteration):
    with ``keep_blocks`` (default) each block is rendered once and read back from an unnamed
    temporary float32 file beside ``path`` on the later passes
    (:class:`pilefit.btf.kept_blocks.KeptBlocks`: as many bytes as the values, 12 per texel
    and pair; never the output's space, blocks that do not fit on the disk are rendered
    again); ``keep_blocks=False`` renders every block on every pass (2.3x the CPU time at 150 x 150).
    Both give the same file bit for bit, and the same values as in memory to float32
    rounding (the same seeded algorithm; only the order of the sums differs).
    ``effects['compression']`` is ignored: ``n_components`` decides; ``svd_seed`` seeds the
    writer's randomised SVD. Returns :func:`write_btf`'s dict plus ``psnr`` (H, W) of the
    values against eq. 5.
    """
    lights = dome1_directions() if lights is None else np.asarray(lights, dtype=np.float64)
    views = dome1_directions() if views is None else np.asarray(views, dtype=np.float64)
    H, W = np.shape(params["kd"])[:2]
    cos_div = bool(write_kw.get("cosine_divided", False))
    nbytes = H * W * len(lights) * len(views) * 3 * 4
    if nbytes <= max_bytes:
        with deferred_interrupt():  # Ctrl-C waits for the parallel kernels (pilefit.interrupt)
            vals, psnr = render_btf_values(params, lights, views, effects, seed=seed, cosine_divided=cos_div)
        res = write_btf(path, vals, lights, views, n_components=n_components, seed=svd_seed, **write_kw)
    else:
        psnr = np.zeros((H, W), np.float32)

        def block(x0, y0, w, h):
            with deferred_interrupt():
                v, p = render_btf_values(params, lights, views, effects, seed=seed, cosine_divided=cos_div,
                                         region=(x0, y0, w, h))
            psnr[y0:y0 + h, x0:x0 + w] = p
            return v

        res = write_btf(path, block, lights, views, n_components=n_components, width=W, height=H,
                        block_size=_BLOCK, seed=svd_seed, keep_blocks=keep_blocks, **write_kw)
    res["psnr"] = psnr
    return res


def _check_size(name, v):
    if isinstance(v, bool) or int(v) != v or v < 1:
        raise ValueError(f"{name} must be a whole number of texels >= 1, got {v!r}")
    return int(v)


def _check_seed(seed):
    """``seed`` as an int in ``[0, SEED_MAX]``; ValueError otherwise."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= SEED_MAX:
        raise ValueError(f"seed must be a whole number in [0, 2**59 - 1 = {SEED_MAX}], got {seed!r}")
    return int(seed)


def synthesize_dataset(out_dir, width=64, height=64, states=STATES, seed=0, effects=None,
                       directions=None, colour_model=0, scalar="float", cosine_divided=False,
                       max_bytes=DENSE_VALUES_MAX, keep_blocks=True, fabric="blobs"):
    """Write a synthetic brushed-fabric dataset: ``<state>.btf`` and ``truth/<state>.exr``.

    Parameters
    ----------
    out_dir : str or Path
    width, height : int >= 1   texels per state.
    states : iterable of str   brushing states (default all eight, :data:`STATES`).
    seed : int                 fabric and noise seed, ``0 <= seed <= SEED_MAX`` (2**59 - 1).
    effects : dict or None     see :data:`DEFAULT_EFFECTS` (None) and :data:`CLEAN_EFFECTS`;
        missing keys are off.
    directions : (n, 3) or None  lights = views (default: the 151 Dome 1 directions).
    colour_model, scalar, cosine_divided : passed to :func:`write_btf`.
    max_bytes : int            values above this many bytes are rendered and written block by
        block (:func:`write_rendered_btf`); peak memory: :func:`synth_memory`.
    keep_blocks : bool         block by block, render each block once and keep it in a
        temporary file for the writer's later passes (:func:`write_rendered_btf`).
    fabric : str               the ground truth's fabric model, ``"blobs"`` (default) or
        ``"suede"`` (:func:`synthetic_params`, :data:`FABRICS`); recorded with the effects.

    Returns
    -------
    dict  ``{"states": {state: {"btf": path, "truth": path}}, "effects": ..., "fabric": ...,
        "seconds": ...}``;
        also written as ``out_dir/dataset.json``. The truth textures hold ``kd``, ``ks``,
        ``basis``, ``sigma`` and ``psnr`` (of the data before compression against eq. 5),
        and ``height`` (texels) where the ``height_field`` effect is on.
        Every file is written under a temporary name and renamed; the free disk space for
        all the BTFs is checked before any work.
    """
    t0 = time.perf_counter()
    width, height = _check_size("width", width), _check_size("height", height)
    seed = _check_seed(seed)
    fabric = check_fabric(fabric)
    eff = _effects(effects)
    out = Path(out_dir)
    dirs = dome1_directions() if directions is None else np.asarray(directions, dtype=np.float64)
    states = list(states)
    for s in states:
        state_index(s)
    rows = len(dirs) ** 2
    k = eff["compression"]
    k = min(rows, width * height) if k is None else min(int(k), rows, width * height)
    check_free_space(out / "dataset.json",
                     len(states) * (btf_file_bytes(width, height, rows, k, scalar, n_views=len(dirs))
                                    + 80 * width * height))
    rec = {}
    for s in states:
        params = synthetic_params(width, height, s, seed, fabric=fabric)
        btf_path = out / f"{s}.btf"
        res = write_rendered_btf(btf_path, params, dirs, dirs, eff, seed=seed * 16 + state_index(s),
                                 n_components=eff["compression"], max_bytes=max_bytes, svd_seed=seed,
                                 keep_blocks=keep_blocks,
                                 colour_model=colour_model, scalar=scalar, cosine_divided=cosine_divided,
                                 metadata={"measurement_setup": "pilefit synthetic brushed fabric",
                                           "image_sensor": "synthetic", "light_source": "synthetic",
                                           "xml": json.dumps({"state": s, "seed": seed, "effects": eff,
                                                                    "fabric": fabric})})
        truth = out / "truth" / f"{s}.exr"
        extra = {}
        if eff.get("height_field"):  # the physical parallax: its true height map (texels)
            hf = eff["height_field"]
            extra["height"] = height_map(width, height, hf["amplitude"], hf["seed"], hf["tilt"],
                                         offset=eff["parallax"]).astype(np.float32)
        write_texture(truth, dict(params, psnr=res["psnr"], **extra),
                      attributes={"state": s, "seed": str(seed), "effects": json.dumps(eff),
                                  "fabric": fabric})
        rec[s] = {"btf": str(btf_path), "truth": str(truth)}
    summary = {"states": rec, "width": width, "height": height, "seed": seed, "effects": eff,
               "fabric": fabric, "seconds": time.perf_counter() - t0}
    write_text(out / "dataset.json", json.dumps(summary, indent=2))
    return summary
