"""Per-texel least-squares fit of the glTF material (:mod:`pilefit.gltf.brdf`) to eq. 5.

For every texel, the 17 glTF parameters (:data:`pilefit.gltf.brdf.PARAM_NAMES`) minimise

    sum over pairs p and channels c of (f_gltf(l_p, v_p) (n.l_p) - f_eq5(l_p, v_p) cos_i)^2

over a fixed subset of the Dome 1 light x view pairs (:func:`fit_pairs`), where ``f_eq5`` is the
texture's eq. 5 BRDF, or, where the texture has any of the light-transport channels ``masking``,
``multiscatter``, ``lobe2`` (:data:`pilefit.terms.TERM_CHANNELS`), its BRDF with those terms
(masking-shadowing, multiple-scattering fill, second specular lobe), both evaluated by
:func:`pilefit.terms_kernels.eval_brdf_terms_batch` as :func:`pilefit.params.predict` does: the glTF
material then approximates the full material, and the error is measured against it. The solver is a
batched, box-projected Levenberg-Marquardt (one texel per numba ``prange`` item): the Jacobian
columns of base colour, metallic, sheen colour, specular colour and specular factor are analytic
(the model is bilinear in them), the six others (roughness, anisotropy strength and angle, sheen
roughness, normal slopes) are forward differences. Bounds: colours, strength, specular colour and
specular factor in [0, 1], metallic 0 (a metal is the dielectric with base colour 0, specular
colour its colour and factor 1), roughness in
[:data:`~pilefit.gltf.brdf.ROUGHNESS_MIN`, 1], sheen roughness in
[:data:`~pilefit.gltf.brdf.SHEEN_ROUGHNESS_MIN`, 1], normal slopes in [-2, 2] (63 degrees).

The initial guess comes from eq. 5's own parameters (:func:`initial_guess`), so every texel is
fitted deterministically and independently of the others.

The approximation error (:func:`approximation_error`) uses exactly the fit PSNR of pilefit
(:func:`pilefit.fit.core.psnr_rmse`): ``20 log10(max / RMSE)`` over the texel's pairs and RGB
channels, max = the texel's largest reference value (eq. 5, with the terms where the texture has
them), by default over all 151 x 151 Dome 1 pairs.
"""

from __future__ import annotations

import numpy as np

from .. import model
from ..btf.directions import dome1_directions
from ..fit.core import psnr_rmse
from .summary import ring_psnr, view_rings
from ..params import predict
from ..terms import TERM_CHANNELS
from .brdf import (F0_DIELECTRIC, N_PARAMS, ROUGHNESS_MIN, SHEEN_ROUGHNESS_MIN, SPECULAR, SPECULAR_COLOR, _as_theta,
                   sheen_albedo_table)
from .solver import eval_pairs_batch, lm_batch, pair_constants

__all__ = ["best_of_starts", "core_to_specular", "CORE_LOWER", "CORE_UPPER", "fit_pairs", "all_pairs", "eq5_values", "MATERIAL_KEYS", "material_keys", "initial_guess", "fit_gltf", "approximation_error",
           "LOWER", "UPPER", "fit_texture", "eval_pairs"]

LOWER = np.array([0, 0, 0, 0, ROUGHNESS_MIN, 0, -1e9, 0, 0, 0, SHEEN_ROUGHNESS_MIN, -2, -2, 0, 0, 0, 0],
                 dtype=np.float64)
UPPER = np.array([1, 1, 1, 0, 1, 1, 1e9, 1, 1, 1, 1, 2, 2, 1, 1, 1, 1], dtype=np.float64)
# metallic is held at 0: with KHR_materials_specular a metal of colour c is the dielectric with base
# colour 0, specular colour c and specular factor 1, so a free metallic only makes the fit degenerate

#: Bounds of the core model (no specular extension: specular colour 0.04, factor 1; metallic free),
#: the second start of :func:`fit_texture`.
CORE_LOWER = LOWER.copy()
CORE_UPPER = UPPER.copy()
CORE_LOWER[SPECULAR_COLOR:SPECULAR_COLOR + 3] = CORE_UPPER[SPECULAR_COLOR:SPECULAR_COLOR + 3] = F0_DIELECTRIC
CORE_LOWER[SPECULAR] = CORE_UPPER[SPECULAR] = 1.0
CORE_UPPER[3] = 1.0



def all_pairs():
    """All Dome 1 light x view pairs as indices: ``(dirs (151, 3), li (22801,), vi (22801,))``, light-major."""
    d = dome1_directions()
    n = len(d)
    return d, np.repeat(np.arange(n), n), np.tile(np.arange(n), n)


def fit_pairs(n_pairs=384, seed=0):
    """A fixed random subset of the Dome 1 pairs: ``(dirs (151, 3), li, vi)``, ``li, vi`` (n_pairs,).

    The subset is the same for every texel (seeded by ``seed``); ``n_pairs >= 22801`` gives all.
    """
    d, li, vi = all_pairs()
    if n_pairs >= len(li):
        return d, li, vi
    idx = np.sort(np.random.default_rng([int(seed), 13]).choice(len(li), int(n_pairs), replace=False))
    return d, li[idx], vi[idx]


#: The texture channels the fit reads: eq. 5's maps and, where present, the light-transport terms
#: (:data:`pilefit.terms.TERM_CHANNELS`: ``masking``, ``multiscatter``, ``lobe2``).
MATERIAL_KEYS = ("kd", "ks", "basis", "sigma") + tuple(TERM_CHANNELS.values())


def material_keys(params):
    """The keys of :data:`MATERIAL_KEYS` that ``params`` has (eq. 5's four always first)."""
    return [k for k in MATERIAL_KEYS if k in params]


def eq5_values(params, wi, wo):
    """The reference BRDF times ``cos_i`` for texels ``params`` (flattened (N, ...)) at pairs (P, 3): (N, P, 3).

    The material the glTF fit approximates: eq. 5, or, where ``params`` has any of the
    light-transport channels ``masking``, ``multiscatter``, ``lobe2`` (N,)
    (:func:`pilefit.terms.terms_of`; an absent one is 0), the BRDF with those terms,
    ``g(cos_i) g(cos_o) ((1 - w) f_eq5(sigma) + w f_eq5(sigma2)) + m ks (1 + wi . wo) / (2 pi)``.
    This is :func:`pilefit.params.predict` (kernel :func:`pilefit.terms_kernels.eval_brdf_terms_batch`)
    with the same pairs for every texel. Without any term channel eq. 5 alone,
    unchanged bit for bit (and with every term 0 too).

    Parameters
    ----------
    params : dict of flattened arrays: ``kd, ks`` (N, 3), ``basis`` (N, 4), ``sigma`` (N, 2),
        optionally ``masking``, ``multiscatter``, ``lobe2`` (N,)
    wi, wo : ndarray (P, 3)   unit light and view directions, the same for every texel

    Returns
    -------
    ndarray (N, P, 3) float64, ``f cos_i`` (1/sr times the cosine).
    """
    N = len(params["kd"])
    return predict(np.broadcast_to(wi, (N,) + wi.shape), np.broadcast_to(wo, (N,) + wo.shape), params)


def initial_guess(params):
    """Starting glTF parameters (N, 17) from eq. 5 parameters (flattened arrays (N, ...)).

    For S = diag(sx^2, sy^2, 1) eq. 5's NDF is the anisotropic GGX with ``alpha = (sx, sy)``
    along the basis' t and b (SPEC / pilefit.model), so: shading normal = the basis' n (turned
    into the upper hemisphere), ``roughness = sqrt(min sigma)``, ``strength`` from
    ``alpha_t = max sigma`` (``alpha_t = mix(alpha, 1, strength^2)``), angle = the direction of
    the larger sigma's axis in the tangent plane; base colour = kd, metallic 0, sheen 0.05 grey
    with roughness 0.5; the dielectric's specular colour ``0.7 ks`` (the GGX lobe of ks' height
    carries about that much) with specular factor 1.
    """
    R = model.quat_to_matrix(np.asarray(params["basis"], dtype=np.float64))
    sig = np.asarray(params["sigma"], dtype=np.float64)
    N = len(sig)
    th = np.zeros((N, N_PARAMS))
    th[:, 0:3] = np.clip(params["kd"], 0, 1)
    n = R[:, :, 2] * np.where(R[:, 2:3, 2] < 0, -1.0, 1.0)
    nz = np.maximum(n[:, 2], 0.3)
    th[:, 11] = np.clip(n[:, 0] / nz, -2, 2)
    th[:, 12] = np.clip(n[:, 1] / nz, -2, 2)
    ab = np.clip(sig.min(axis=1), ROUGHNESS_MIN ** 2, 1.0)
    at = np.clip(sig.max(axis=1), ab, 1.0)
    th[:, 4] = np.sqrt(ab)
    th[:, 5] = np.sqrt(np.clip((at - ab) / np.maximum(1 - ab, 1e-9), 0, 1))
    axis = np.where((sig[:, 0] > sig[:, 1])[:, None], R[:, :, 0], R[:, :, 1])
    th[:, 6] = np.arctan2(axis[:, 1], axis[:, 0])
    th[:, 7:10] = 0.05
    th[:, 10] = 0.5
    th[:, SPECULAR_COLOR:SPECULAR_COLOR + 3] = np.clip(0.7 * np.asarray(params["ks"], dtype=np.float64), 0, 1)
    th[:, SPECULAR] = 1.0
    return th


def eval_pairs(theta, dirs, li, vi):
    """The glTF model times ``n.l`` at index pairs: ``dirs`` (M, 3), ``li, vi`` (P,) -> (N, P, 3).

    The fast path of the fit (per-direction terms shared by the pairs); equals
    :func:`pilefit.gltf.brdf.eval_gltf_batch` at ``dirs[li], dirs[vi]``.
    """
    dirs = np.ascontiguousarray(dirs, dtype=np.float64)
    li = np.ascontiguousarray(li, dtype=np.int64)
    vi = np.ascontiguousarray(vi, dtype=np.int64)
    return eval_pairs_batch(_as_theta(theta), dirs, li, vi, pair_constants(dirs, li, vi), sheen_albedo_table())


def fit_gltf(y, dirs, li, vi, theta0, max_iter=40, tol=1e-6, lower=LOWER, upper=UPPER):
    """Fit the glTF parameters per texel by batched projected Levenberg-Marquardt.

    Parameters
    ----------
    y : ndarray (N, P, 3)     target values ``f_eq5 cos_i`` (or any ``f cos`` data) at the pairs.
    dirs : ndarray (M, 3)     directions; pair ``p`` is light ``dirs[li[p]]``, view ``dirs[vi[p]]``
                              (the same pairs for every texel).
    li, vi : ndarray (P,)     int indices into ``dirs``.
    theta0 : ndarray (N, 17)  starting parameters (:func:`initial_guess`).
    max_iter : int            LM iterations per texel.
    tol : float               stop when an accepted step lowers the cost by less than this, relatively.
    lower, upper : ndarray (17,)   bounds (default :data:`LOWER`, :data:`UPPER`; equal bounds hold a
                              parameter fixed, as :data:`CORE_LOWER` / :data:`CORE_UPPER` do).

    Returns
    -------
    theta : (N, 17), with the anisotropy angle wrapped to (-pi/2, pi/2] (the model depends on
    the direction only up to sign); cost : (N,) sum of squared residuals; iterations : (N,);
    converged : (N,) bool.
    """
    y = np.ascontiguousarray(y, dtype=np.float64)
    dirs = np.ascontiguousarray(dirs, dtype=np.float64)
    li = np.ascontiguousarray(li, dtype=np.int64)
    vi = np.ascontiguousarray(vi, dtype=np.int64)
    theta0 = _as_theta(theta0)
    if (y.ndim != 3 or y.shape[1:] != (len(li), 3) or li.shape != vi.shape or dirs.ndim != 2
            or theta0.shape != (len(y), N_PARAMS)):
        raise ValueError(f"fit_gltf: y (N, P, 3), li, vi (P,), theta0 (N, 17) expected, got "
                         f"{y.shape}, {li.shape}, {vi.shape}, {theta0.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError("fit_gltf: target values contain NaN or Inf")
    theta, cost, iters, conv = lm_batch(theta0, dirs, li, vi, pair_constants(dirs, li, vi), y,
                                         sheen_albedo_table(), np.asarray(lower, dtype=np.float64),
                                         np.asarray(upper, dtype=np.float64), int(max_iter), float(tol))
    theta[:, 6] = np.pi / 2 - np.mod(np.pi / 2 - theta[:, 6], np.pi)
    return theta, cost, iters, conv


def approximation_error(params, theta, pairs=None, chunk=64, rings=False):
    """Per-texel approximation error of the glTF material against eq. 5 (with terms where given), dB.

    ``20 log10(max / RMSE)`` over the pairs and RGB channels, max = the texel's largest eq. 5
    value (``f cos_i``, the reference's) over them: :func:`pilefit.fit.core.psnr_rmse`, the fit PSNR's
    definition. ``params``: flattened eq. 5 arrays (N, ...); ``theta`` (N, 17);
    ``pairs``: ``(dirs, li, vi)`` as :func:`fit_pairs` (default all 22,801 Dome 1 pairs). With
    any of ``masking``, ``multiscatter``, ``lobe2`` (N,) in ``params`` the reference (and its max)
    is the BRDF with those terms (:func:`eq5_values`).

    Returns ``(psnr_db (N,), rmse (N,))``; with ``rings``, also ``ring_deg (R,)``, ``ring_db (N, R)``:
    per view zenith ring (:func:`pilefit.gltf.summary.view_rings`), its pairs' RMSE against the texel's max.
    """
    dirs, li, vi = all_pairs() if pairs is None else pairs
    wi, wo = dirs[li], dirs[vi]
    N = len(theta)
    psnr = np.empty(N)
    rmse = np.empty(N)
    ring_deg, ring_of = view_rings(wo)
    ring_db = np.empty((N, len(ring_deg)))
    for s in range(0, N, chunk):
        sl = slice(s, min(s + chunk, N))
        sub = {k: np.asarray(params[k])[sl] for k in material_keys(params)}
        target = eq5_values(sub, wi, wo)
        approx = eval_pairs(theta[sl], dirs, li, vi)
        psnr[sl], rmse[sl] = psnr_rmse(target, approx)
        if rings:
            ring_db[sl] = ring_psnr(target, approx, ring_of, len(ring_deg))
    return (psnr, rmse, ring_deg, ring_db) if rings else (psnr, rmse)


def core_to_specular(theta):
    """Parameters (N, 17) of the core model (metallic m, specular extension neutral) written with the
    specular extension and metallic 0: specular colour ``0.04 (1 - m) + m base``, factor 1, base
    colour ``(1 - m) base``. The specular lobe is the same; the diffuse differs by the Fresnel
    weight's angular part only (exact at m = 0 and m = 1)."""
    th = np.array(theta, dtype=np.float64, copy=True)
    m = th[:, 3:4]
    th[:, SPECULAR_COLOR:SPECULAR_COLOR + 3] = F0_DIELECTRIC * (1 - m) + m * th[:, 0:3]
    th[:, SPECULAR] = 1.0
    th[:, 0:3] *= 1 - m
    th[:, 3] = 0.0
    return th


def best_of_starts(y, dirs, li, vi, theta0, max_iter=40, score=None):
    """:func:`fit_gltf` from two starts, the better per texel: ``theta0``, and the fit of the core
    model (no specular extension, metallic free) carried over by :func:`core_to_specular` and
    fitted on. The second start keeps every texel at least about as good as the core model alone;
    the first alone falls into a minimum without specular at some texels (measured on a real
    32 x 32 crop: 80 of 1024 texels 0.5 dB or more below the core model).

    Better = lower cost plus ``score(theta)`` (N,) where given: :func:`fit_texture` adds the
    squared error on independent pairs, which the fit never saw, so that a candidate with a spike
    between the fit's pairs (a near-mirror lobe at the roughness bound) loses (a real 48 x 48
    crop: the worst texel -12.7 dB chosen by the fit's cost alone, 19.0 dB with the score).
    Returns as :func:`fit_gltf`, ``iterations`` summed over the three fits."""
    a = fit_gltf(y, dirs, li, vi, theta0, max_iter=max_iter)
    core = theta0.copy()
    core[:, SPECULAR_COLOR:SPECULAR_COLOR + 3], core[:, SPECULAR] = F0_DIELECTRIC, 1.0
    c = fit_gltf(y, dirs, li, vi, core, max_iter=max_iter, lower=CORE_LOWER, upper=CORE_UPPER)
    b = fit_gltf(y, dirs, li, vi, core_to_specular(c[0]), max_iter=max_iter)
    ca, cb = (a[1], b[1]) if score is None else (a[1] + score(a[0]), b[1] + score(b[0]))
    take = cb < ca
    theta = np.where(take[:, None], b[0], a[0])
    return theta, np.where(take, b[1], a[1]), a[2] + b[2] + c[2], np.where(take, b[3], a[3])


def fit_texture(params, n_pairs=384, max_iter=40, seed=0, error_pairs=None, decode=None):
    """Fit the glTF material to every texel of a texture.

    Parameters
    ----------
    params : dict   eq. 5 maps ``kd, ks`` (H, W, 3), ``basis`` (H, W, 4), ``sigma`` (H, W, 2);
        optionally ``masking``, ``multiscatter``, ``lobe2`` (H, W): the fit's target and the
        error's reference are then the BRDF with these light-transport terms (:func:`eq5_values`).
    n_pairs : int   Dome 1 pairs used by the fit (:func:`fit_pairs`).
    max_iter : int  LM iterations.
    seed : int      the pair subset's seed.
    error_pairs : int, optional   pairs for the error map (default all 22,801).
    decode : callable, optional   maps the fitted (H, W, 17) to the parameters actually used
        (e.g. after quantisation into 8-bit textures); the error is that of the decoded ones.

    Returns
    -------
    dict with ``theta`` (H, W, 13: decoded if ``decode``), ``theta_fit`` (H, W, 13: the fit's),
    ``error_db`` (H, W) and ``rmse`` (H, W) of ``theta``, ``iterations`` (H, W), ``converged`` (H, W) bool,
    ``ring_deg`` (R,) and ``ring_error_db`` (H, W, R): the error per view zenith ring
    (:func:`approximation_error`).
    """
    H, W = np.asarray(params["kd"]).shape[:2]
    flat = {k: np.asarray(params[k], dtype=np.float64).reshape(H * W, -1) for k in ("kd", "ks", "basis", "sigma")}
    flat.update({k: np.asarray(params[k], dtype=np.float64).reshape(H * W) for k in material_keys(params)
                 if k not in flat})
    dirs, li, vi = fit_pairs(n_pairs, seed)
    y = eq5_values(flat, dirs[li], dirs[vi])
    vdirs, vli, vvi = fit_pairs(n_pairs, seed + 2)  # the starts' referee: pairs the fit never sees
    yv = eq5_values(flat, vdirs[vli], vdirs[vvi])

    def score(th):  # the squared error on those pairs, of the parameters as a renderer reads them
        used = th if decode is None else np.asarray(decode(th.reshape(H, W, N_PARAMS)), np.float64)
        return np.sum((eval_pairs(used.reshape(H * W, N_PARAMS), vdirs, vli, vvi) - yv) ** 2, axis=(1, 2))

    theta, cost, iters, conv = best_of_starts(y, dirs, li, vi, initial_guess(flat), max_iter, score=score)
    theta_fit = theta.reshape(H, W, N_PARAMS)
    used = theta_fit if decode is None else np.asarray(decode(theta_fit), dtype=np.float64)
    pairs = None if error_pairs is None else fit_pairs(error_pairs, seed + 1)
    err, rmse, ring_deg, ring_db = approximation_error(flat, used.reshape(H * W, N_PARAMS), pairs, rings=True)
    return {"theta": used, "theta_fit": theta_fit, "error_db": err.reshape(H, W),
            "rmse": rmse.reshape(H, W), "iterations": iters.reshape(H, W), "converged": conv.reshape(H, W),
            "ring_deg": ring_deg, "ring_error_db": ring_db.reshape(H, W, -1)}
