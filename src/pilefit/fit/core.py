"""Array-level fitting of eq. 5 to light-view pairs (eq. 13-15): :func:`fit_pairs`.

Everything here is a pure function on arrays ``(N, P, ...)`` -- N texels, P pairs each.
The file-level wrappers (:func:`pilefit.fit.fit_tile`) only gather pairs and call this.

Parameterisation (both solvers)
-------------------------------
* rotation: LM updates a LOCAL rotation ``R <- R expm([omega]_x)`` re-centred after every
  accepted step; nlopt uses a rotation vector about the initial basis (right Jacobian in
  the gradient). No Euler angles, no gimbal lock.
* scale fixed: sigma along n is 1; ``sigma_x, sigma_y`` are log-parameters (positive by
  construction) clipped to ``options['sigma_bounds']``.
* ks, kd >= 0: eliminated by variable projection, each channel's 2 x 2 non-negative
  least squares solved in closed form for the current geometry.
* ``mode='rgb'``: one geometry, ks and kd per RGB channel. ``mode='luminance'``: fit the
  luminance (Rec. 709 weights), then ks, kd = luminance values x the texel's mean
  chromaticity (the authors' tools).

Quantities reported per texel
-----------------------------
* ``rmse`` = sqrt(mean over the texel's P pairs and C = 3 RGB channels of
  (measured - model)^2), where *measured* are the BTF values as stored, ``f cos_i``
  (SPEC 3), and the model is ``f_eq5 cos_i``. In luminance mode the model is the RGB
  reconstruction (luminance fit times chromaticity), compared with measured RGB.
* ``psnr`` = 20 log10(max / rmse), max = the texel's largest measured value over its pairs
  and channels (dB). A perfect fit is capped at 200 dB.
* ``psnr_holdout`` = the same PSNR of the fitted model's prediction of the texel's held-out
  pairs (``holdout=`` of :func:`fit_pairs`, pairs the fit never saw), with the same ``max``
  (the fit pairs' peak), so ``psnr - psnr_holdout = 20 log10(rmse_holdout / rmse)``
  (:func:`holdout_psnr`). NaN where it is not measured: no held-out pairs, an invalid texel,
  or held-out data with a non-finite value or direction.
* standard errors from the Gauss-Newton covariance ``s^2 (J^T J)^+`` of all parameters
  (``s^2`` = residual sum of squares / (P C - n_params)); a parameter the data do not
  determine (e.g. the rotation about n of an isotropic texel, or the geometry when
  ``ks = 0``) gets ``inf``.
* ``valid = 0`` for a texel with a non-finite value or direction, no positive value,
  fewer than 12 pairs above the horizon, a value above :data:`MAX_VALUE` (not a measurement:
  near float32 overflow the squares of the least squares overflow), or a fit that ended with
  a non-finite parameter or a PSNR below 0 dB (worse than the zero model, which is feasible).
  ``invalid_reason`` says which (:data:`INVALID_REASONS`, 0 for a valid texel). Its parameters are the documented fallback
  ``kd = ks = 0``, identity basis, ``sigma = (1, 1)``, ``psnr = rmse = 0``, stderr 0, and
  its neighbours are unaffected (texels are independent).
"""

from __future__ import annotations

import numba
import numpy as np

from .. import kernels
from ..model import luminance, matrix_to_quat, quat_to_matrix
from ..params import predict
from ..reduce import pair_sums, texel_sums
from ..terms import TERM_CHANNELS
from . import solve

__all__ = ["fit_pairs", "prepare_pairs", "validate_pairs", "invalid_reasons", "INVALID_REASONS", "MAX_VALUE", "apply_threads", "psnr_rmse", "gauss_newton_stderr", "luminance_split",
           "predict", "holdout_psnr", "fit_peak", "lm_outputs",
           "MIN_PAIRS", "PSNR_CAP"]

MIN_PAIRS = 12
PSNR_CAP = 200.0

#: Largest plausible BTF value (reflectance ratio ``f cos_i``). The sharpest lobe the default
#: sigma bounds allow peaks near ``ks 4e4`` (D = 1 / (pi sx sy) at sx = sy = 1e-3), and even raw
#: 16-bit counts stay below 7e4: a texel with a value above 1e8 is corrupt data, not a highlight.
MAX_VALUE = 1e8

#: Codes of the ``invalid_reason`` channel.
INVALID_REASONS = {
    0: "valid",
    1: "non-finite value or direction",
    2: "no positive value",
    3: f"fewer than {MIN_PAIRS} pairs above the horizon",
    4: f"implausible value (magnitude above {MAX_VALUE:g})",
    5: "the fit ended with a non-finite parameter or a PSNR below 0 dB",
}


def apply_threads(options):
    """Set numba's thread count from ``options['threads']`` (0: leave numba's default)."""
    n = int(options.get("threads", 0) or 0)
    if n > 0:
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))


def invalid_reasons(wi, wo, values):
    """Per-texel code of :data:`INVALID_REASONS` before the fit (0: usable), shape ``(N,)`` int.

    The first failing test wins, in the order of the codes.
    """
    finite = (np.isfinite(values).all(axis=(1, 2)) & np.isfinite(wi).all(axis=(1, 2))
              & np.isfinite(wo).all(axis=(1, 2)))
    with np.errstate(invalid="ignore"):
        fin = np.where(np.isfinite(values), values, 0.0).reshape(len(values), -1)
        vmax = fin.max(axis=1, initial=-np.inf)
        vabs = np.abs(fin).max(axis=1, initial=0.0)
        above = ((wi[..., 2] > 0) & (wo[..., 2] > 0)).sum(axis=1) >= MIN_PAIRS
    code = np.zeros(len(values), dtype=np.int64)
    for c, ok in ((4, vabs <= MAX_VALUE), (3, above), (2, vmax > 0), (1, finite)):  # lowest code wins
        code[~ok] = c
    return code


def validate_pairs(wi, wo, values):
    """Per-texel validity mask, shape ``(N,)`` (see the module docstring)."""
    return invalid_reasons(wi, wo, values) == 0


def luminance_split(values):
    """Luminance ``(N, P, 1)`` and the texel's mean chromaticity ``(N, 3)``.

    chromaticity_c = sum_p y_c / sum_p Y, so that ``luminance(chroma) = 1`` and
    ``rgb ~ Y * chroma`` (the authors' luminance + chromaticity mode). Guard: a texel with
    zero total luminance gets chroma (1, 1, 1).
    """
    Y = luminance(np.asarray(values, dtype=np.float64))
    tot = texel_sums(Y)
    chroma = pair_sums(values) / np.where(tot > 0, tot, 1.0)[:, None]
    chroma[~(tot > 0)] = 1.0
    return Y[..., None], chroma


def psnr_rmse(measured, model, peak=None):
    """Per-texel ``(psnr dB, rmse)`` over pairs and channels of ``(N, P, C)`` arrays.

    ``peak`` (N,): the ``max`` of ``20 log10(max / rmse)``; default the largest value of
    ``measured`` per texel.
    """
    err = np.subtract(measured, model, dtype=np.float64)
    count = int(np.prod(err.shape[1:]))  # values per texel (guard: none gives NaN, as a mean would)
    rmse = np.sqrt(texel_sums(np.square(err, out=err)) / count) if count else np.full(len(err), np.nan)
    if peak is None:
        peak = np.max(measured, axis=(1, 2))
    return psnr_db(peak, rmse), rmse


def psnr_db(peak, rmse):
    """``20 log10(peak / rmse)`` (dB) per texel, capped at ``PSNR_CAP``.

    Guards: ``rmse = 0`` (an exact fit) gives the cap; a NaN or ``-inf`` (``peak <= 0``)
    gives 0 dB.
    """
    peak = np.asarray(peak, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        psnr = 20 * np.log10(peak / rmse)
    psnr = np.where(rmse > 0, psnr, PSNR_CAP)
    return np.minimum(np.nan_to_num(psnr, nan=0.0, neginf=0.0), PSNR_CAP)


def holdout_psnr(wi, wo, values, params, peak):
    """PSNR (dB) of the fitted model on held-out pairs, shape (N,); NaN where not measured.

    Parameters
    ----------
    wi, wo : ndarray (N, Q, 3)   the held-out pairs' directions (Q = 0: nothing measured)
    values : ndarray (N, Q, C)   their measured values ``f cos_i``
    params : dict over texels (N, ...)   the fit (``basis``, ``sigma``, ``ks``, ``kd``, ``valid``)
    peak : ndarray (N,)   the ``max`` of the fit PSNR (largest measured value of the fit pairs)

    Returns
    -------
    ndarray (N,): :func:`psnr_rmse` of :func:`predict` against ``values`` with ``peak``
    (the fit PSNR's definition, capped at 200 dB); NaN for ``Q = 0``, an invalid texel, or
    held-out data with a non-finite value or direction.
    """
    values = np.asarray(values)
    N, Q = values.shape[:2]
    out = np.full(N, np.nan)
    if Q == 0:
        return out
    wi, wo = np.asarray(wi), np.asarray(wo)
    ok = (np.isfinite(values).all(axis=(1, 2)) & np.isfinite(wi).all(axis=(1, 2))
          & np.isfinite(wo).all(axis=(1, 2)))
    if "valid" in params:
        ok &= np.asarray(params["valid"]) > 0
    if not ok.any():
        return out
    sub = {k: np.asarray(params[k])[ok] for k in ("basis", "sigma", "ks", "kd", *TERM_CHANNELS.values())
           if k in params}
    out[ok] = psnr_rmse(values[ok], predict(wi[ok], wo[ok], sub), np.asarray(peak)[ok])[0]
    return out


def gauss_newton_stderr(JtJ, rss, dof):
    """Standard errors ``sqrt(diag(s^2 (J^T J)^+))``, ``s^2 = rss / dof``.

    ``JtJ`` (N, n, n). Directions with eigenvalue below ``1e-10`` of the largest are
    unidentified: every parameter with weight on them gets ``inf``.
    """
    JtJ = np.asarray(JtJ)
    n = JtJ.shape[-1]
    d = np.sqrt(np.maximum(np.einsum("nii->ni", JtJ), 1e-300))
    Js = JtJ / d[:, :, None] / d[:, None, :]  # Jacobi scaling for a meaningful threshold
    lam, V = np.linalg.eigh(Js)
    lmax = np.maximum(lam[:, -1:], 1e-300)
    good = lam > 1e-10 * lmax
    inv = np.where(good, 1.0 / np.where(good, lam, 1.0), 0.0)
    # sums over the eigenvectors k in a fixed order, element by element (no einsum or BLAS, whose
    # order may follow the batch's shape): each texel's error depends on its own matrix only
    V2 = V * V
    var = np.zeros(JtJ.shape[:2])
    weight_bad = np.zeros(JtJ.shape[:2])
    for k in range(n):
        var += V2[:, :, k] * inv[:, None, k]
        weight_bad += V2[:, :, k] * (~good[:, None, k])
    var /= d * d
    s2 = (rss / max(dof, 1))[:, None]
    se = np.sqrt(np.maximum(var * s2, 0))
    se[weight_bad > 1e-6] = np.inf
    se[np.einsum("nii->ni", JtJ) <= 0] = np.inf
    assert se.shape[-1] == n
    return se


def _state_from_init(init, N):
    basis = np.broadcast_to(np.asarray(init["basis"], dtype=np.float64), (N, 4))
    sigma = np.broadcast_to(np.asarray(init["sigma"], dtype=np.float64), (N, 2))
    R = quat_to_matrix(basis)
    x0 = np.empty((N, 11))
    x0[:, :2] = np.log(np.clip(sigma, 1e-12, None))
    x0[:, 2:] = R.reshape(N, 9)
    return x0


#: Texels per work item of the parallel LM (dynamic scheduling; the default split of the
#: tile into one contiguous range per thread leaves a thread idle behind slow texels).
_CHUNK_TEXELS = 4


def _sanitised(a, valid, fill, dtype):
    """``a`` (N, P, K) as ``dtype``, with the pairs of invalid texels set to ``fill`` (K,).

    One conversion at most (none when every texel is valid and the dtype matches). The
    kernels are compiled per input dtype and numba lets LLVM fuse multiply-adds, so float32
    and float64 arrays of the same values can differ in the last bits: the ``dtype`` option
    decides, never the reader's dtype.
    """
    if valid.all():
        return np.asarray(a, dtype=dtype)
    return np.where(valid[:, None, None], a, fill.astype(dtype)).astype(dtype, copy=False)


def prepare_pairs(wi, wo, values, options):
    """The solvers' view of a chunk of pairs: ``(wi, wo, values, y, chroma, valid, reason)``.

    ``wi, wo`` as ``options['dtype']`` and ``values`` with the pairs of invalid texels
    replaced (directions +z, values 0: no kernel sees a NaN; their results are replaced by
    the fallback anyway); ``y`` (N, P, C) what is fitted (RGB, or the luminance with
    ``chroma`` (N, 3) in luminance mode, else None); ``valid`` (N,) bool and ``reason`` (N,)
    the codes of :func:`invalid_reasons`.
    """
    dtype = np.float32 if options["dtype"] == "float32" else np.float64
    reason = invalid_reasons(wi, wo, values)
    valid = reason == 0
    wi_c = _sanitised(wi, valid, np.array([0, 0, 1.0]), dtype)
    wo_c = _sanitised(wo, valid, np.array([0, 0, 1.0]), dtype)
    vals = _sanitised(values, valid, np.zeros(3), values.dtype)
    if options["mode"] == "luminance":
        y, chroma = luminance_split(vals)
    else:
        y, chroma = vals, None
    return wi_c, wo_c, vals, np.asarray(y, dtype=dtype), chroma, valid, reason


def lm_outputs(N, C):
    """Zeroed per-texel outputs of a batched LM fit: ``ks, kd`` (N, C), ``cost`` (N,),
    ``iterations, status`` (N,) int64."""
    return (np.zeros((N, C)), np.zeros((N, C)), np.zeros(N), np.zeros(N, dtype=np.int64),
            np.zeros(N, dtype=np.int64))


def fit_pairs(wi, wo, values, init, options, progress=None, tie="anisotropic", holdout=None, prepared=None):
    """Fit eq. 5 to each texel's pairs with the solver of ``options['solver']``.

    Parameters
    ----------
    wi, wo : ndarray, shape (N, P, 3)
        Unit light / view directions of each texel's pairs (local frame).
    values : ndarray, shape (N, P, 3)
        Measured BTF values, ``f cos_i`` (linear RGB).
    init : dict
        Initial geometry: ``basis`` (N, 4) quaternions and ``sigma`` (N, 2) (from
        :func:`pilefit.fit.initial_guess`); ks, kd are not needed (variable projection).
    options : dict
        Resolved options (:func:`pilefit.fit.options.resolve_options`).
    progress : callable(done, total), optional
    tie : ``'anisotropic'`` (eq. 5, 5 geometric parameters) or ``'isotropic'``
        (``sigma_x = sigma_y``, 3 geometric parameters; LM only)
    holdout : (wi, wo, values) of shapes (N, Q, 3), (N, Q, 3), (N, Q, 3), optional
        Held-out pairs: never fitted (the result is the same bit for bit without them), only
        predicted, for ``psnr_holdout`` (:func:`holdout_psnr`); without them it is NaN.
    prepared : tuple, optional
        :func:`prepare_pairs` of these pairs and options, when the caller has it already (the
        terms fit of the same chunk reuses it); computed here otherwise.

    Returns
    -------
    dict of arrays over texels (N, ...): kd, ks (N, 3), basis (N, 4), sigma (N, 2), psnr,
    psnr_holdout, rmse, iterations, converged, valid, model (N,), stderr_kd, stderr_ks (N, 3),
    stderr_sigma (N, 2), stderr_angle (N, 3).
    """
    wi = np.asarray(wi)
    wo = np.asarray(wo)
    values = np.asarray(values)
    if wi.ndim != 3 or wi.shape[-1] != 3 or wo.shape != wi.shape:
        raise ValueError(f"wi and wo must both have shape (N, P, 3), got {wi.shape} and {wo.shape}")
    if values.shape[:2] != wi.shape[:2] or values.shape[-1] != 3:
        raise ValueError(f"values must have shape (N, P, 3) matching wi {wi.shape}, got {values.shape}")
    if options.get("fresnel_ior") is not None:
        raise ValueError("option 'fresnel_ior': a Fresnel factor is not supported by the solvers")
    apply_threads(options)
    N, P, _ = wi.shape
    wi_c, wo_c, vals, y, chroma, valid, reason = (prepare_pairs(wi, wo, values, options) if prepared is None
                                                  else prepared)
    C = y.shape[-1]
    x0 = _state_from_init(init, N)
    lo, hi = np.log(options["sigma_bounds"])
    x0[:, :2] = np.clip(x0[:, :2], lo, hi)
    if tie == "isotropic":
        x0[:, :2] = x0[:, :2].mean(axis=1, keepdims=True)

    solver = options["solver"]
    if solver == "lm":
        x = x0.copy()
        ks, kd, cost, iters, status = lm_outputs(N, C)
        T = solve.ISOTROPIC if tie == "isotropic" else solve.ANISOTROPIC
        # texels take from 1 to max_iterations iterations: small chunks balance the threads
        with numba.parallel_chunksize(_CHUNK_TEXELS):
            solve.fit_batch(wi_c, wo_c, y, x0, valid, T, options["max_iterations"], options["ftol"],
                            options["xtol"], options["gtol"], lo, hi, x, ks, kd, cost, iters, status)
        converged = status > 0
    elif solver.startswith("nlopt:"):
        # deferred: the nlopt driver (~7 ms to import) only for the nlopt:* solvers, off the fit's start-up
        from .nlopt_solver import fit_nlopt

        if tie != "anisotropic":
            raise ValueError("the isotropic model is fitted by the 'lm' solver only")
        x, ks, kd, cost, iters, converged = fit_nlopt(wi_c, wo_c, y, x0, valid, options, progress)
    else:
        raise ValueError(f"option 'solver': unknown solver {solver!r}")

    if tie == "isotropic":
        x[:, :2] = x[:, :2].mean(axis=1, keepdims=True)  # exact already; guard round-off
    out = _finish(wi_c, wo_c, vals, y, chroma, valid, x, ks, kd, iters, converged, reason)
    out["model"][:] = np.where(out["valid"] > 0, 1.0 if tie == "isotropic" else 2.0, 0.0)
    out["psnr_holdout"] = np.full(N, np.nan)
    if holdout is not None:
        out["psnr_holdout"] = holdout_psnr(*holdout, out, fit_peak(values))
    return out


def fit_peak(values):
    """The ``max`` of the fit PSNR per texel, (N,): the largest finite value over the fit
    pairs and channels (as :func:`psnr_rmse` takes it for a valid texel)."""
    values = np.asarray(values)
    return np.max(np.where(np.isfinite(values), values, 0.0), axis=(1, 2), initial=0.0).astype(np.float64)


def _finish(wi, wo, values, y, chroma, valid, x, ks, kd, iters, converged, reason):
    """Assemble the params dict: PSNR/RMSE on RGB, standard errors, fallbacks.

    ``values`` (N, P, 3) are the measured RGB values with the pairs of invalid texels already
    zeroed (``fit_pairs``' sanitised copy); ``reason`` (N,) int, the codes of :func:`invalid_reasons`; texels whose fit ended with a
    non-finite parameter or a negative PSNR are made invalid here (code 5).
    """
    N, P, _ = wi.shape
    C = y.shape[-1]
    R = x[:, 2:].reshape(N, 3, 3)
    sigma = np.exp(x[:, :2])
    # Gauss-Newton covariance of the fitted quantities (channels as fitted)
    JtJ = np.zeros((N, 5 + 2 * C, 5 + 2 * C))
    solve.normal_matrix_full(wi, wo, y, x, ks, kd, valid, JtJ)
    # the model's values and residuals in float64, with as few (N, P, C) temporaries as possible
    model_y = kernels.eval_brdf_batch(np.asarray(wi, np.float64), np.asarray(wo, np.float64), R, sigma, ks, kd)
    model_y *= np.clip(np.asarray(wi[..., 2], np.float64), 0, None)[..., None]
    err = np.subtract(y, model_y, dtype=np.float64)
    rss = texel_sums(np.square(err, out=err))
    del err
    se = np.zeros((N, 5 + 2 * C))
    if valid.any():
        se[valid] = gauss_newton_stderr(JtJ[valid], rss[valid], P * C - (5 + 2 * C))
    se_ks = se[:, 5::2]
    se_kd = se[:, 6::2]
    if chroma is not None:  # luminance + chromaticity: rgb = Y-fit * chroma
        ks_rgb, kd_rgb = ks * chroma, kd * chroma
        se_ks, se_kd = se_ks * chroma, se_kd * chroma
        model_y = model_y * chroma[:, None, :]
    else:
        ks_rgb, kd_rgb = ks, kd
    psnr, rmse = psnr_rmse(values, model_y)
    out = {
        "kd": kd_rgb,
        "ks": ks_rgb,
        "basis": matrix_to_quat(R),
        "sigma": sigma,
        "psnr": psnr,
        "rmse": rmse,
        "iterations": iters.astype(np.float64),
        "converged": converged.astype(np.float64),
        "valid": valid.astype(np.float64),
        "model": np.full(N, 2.0),
        "stderr_kd": se_kd,
        "stderr_ks": se_ks,
        "stderr_sigma": sigma * se[:, 3:5],  # sigma = exp(u): d sigma = sigma du
        "stderr_angle": se[:, 0:3],
    }
    with np.errstate(invalid="ignore"):
        failed = valid & ~(np.all(np.isfinite(np.concatenate([kd_rgb, ks_rgb, x], axis=1)), axis=1)
                           & np.isfinite(psnr) & (psnr >= 0))
    reason = np.where(failed, 5, reason)
    valid = reason == 0
    out["valid"] = valid.astype(np.float64)
    out["invalid_reason"] = reason.astype(np.float64)
    return apply_fallback(out, valid)


def apply_fallback(params, valid):
    """Replace the parameters of invalid texels by the documented fallback (in place)."""
    bad = ~np.asarray(valid, dtype=bool)
    if not bad.any():
        return params
    fallback = {"kd": 0.0, "ks": 0.0, "sigma": 1.0, "psnr": 0.0, "rmse": 0.0, "iterations": 0.0,
                "converged": 0.0, "valid": 0.0, "model": 0.0, "stderr_kd": 0.0, "stderr_ks": 0.0,
                "stderr_sigma": 0.0, "stderr_angle": 0.0}
    for k, v in fallback.items():
        params[k][bad] = v
    params["basis"][bad] = np.array([0, 0, 0, 1.0])
    return params
