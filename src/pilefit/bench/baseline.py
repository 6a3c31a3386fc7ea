"""The per-texel baseline solver of the sweep: ``scipy.optimize.least_squares`` on eq. 5.

Trust region reflective with a finite-difference Jacobian, the same parameters and options as
the batched LM (:func:`pilefit.fit.fit_pairs`), so ``benchmarks/sweep.py`` can set the two side
by side. Not used by the pipeline.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from ..fit import linear_albedo, psnr_rmse, validate_pairs
from ..fit.core import luminance_split
from ..kernels import eval_brdf_batch
from ..model import matrix_to_quat, quat_to_matrix, so3_exp

__all__ = ["fit_pairs_scipy"]


def _scipy_state(p, R0, C):
    """Unpack the baseline's parameters ``p = (v (3), log sigma (2), ks (C), kd (C))``."""
    R = R0 @ so3_exp(p[:3])
    return R, np.exp(p[3:5]), p[5:5 + C], p[5 + C:5 + 2 * C]


def fit_pairs_scipy(wi, wo, values, init, options):
    """Per-texel baseline fit of eq. 5 with ``scipy.optimize.least_squares`` (eq. 13-15).

    Parameters (12 with RGB, 8 with luminance): a rotation vector about the initial basis,
    log sigma (bounded by ``options['sigma_bounds']``), ks, kd >= 0 (bounds, no variable
    projection). Residuals ``f_eq5 cos_i - measured`` over pairs with both directions above
    the horizon; Jacobian by 2-point finite differences; ``max_nfev = max_iterations``
    Jacobian evaluations' worth (``(n_params + 1) max_iterations``); ``ftol``, ``xtol``,
    ``gtol`` as in the options. Luminance mode as :func:`pilefit.fit.core.luminance_split`.

    Parameters
    ----------
    wi, wo, values : (N, P, 3) arrays, as :func:`pilefit.fit.fit_pairs`.
    init : dict  ``basis`` (N, 4), ``sigma`` (N, 2).
    options : resolved options (``mode``, ``dtype``, ``max_iterations``, tolerances, bounds).

    Returns
    -------
    dict of (N, ...) arrays: kd, ks (N, 3), basis (N, 4), sigma (N, 2), psnr, rmse, iterations,
    converged, valid. Invalid texels get the fallback of :func:`pilefit.fit.core.apply_fallback`.
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if wi.ndim != 3 or wi.shape != wo.shape or values.shape[:2] != wi.shape[:2]:
        raise ValueError(f"fit_pairs_scipy: wi, wo, values must be (N, P, 3), got {wi.shape}, "
                         f"{wo.shape}, {values.shape}")
    dt = np.float32 if options["dtype"] == "float32" else np.float64
    N = wi.shape[0]
    valid = validate_pairs(wi, wo, values)
    basis0 = np.broadcast_to(np.asarray(init["basis"], dtype=np.float64), (N, 4))
    sigma0 = np.broadcast_to(np.asarray(init["sigma"], dtype=np.float64), (N, 2))
    lo, hi = np.log(options["sigma_bounds"])
    lum = options["mode"] == "luminance"
    out = {"kd": np.zeros((N, 3)), "ks": np.zeros((N, 3)), "basis": np.tile([0, 0, 0, 1.0], (N, 1)),
           "sigma": np.ones((N, 2)), "psnr": np.zeros(N), "rmse": np.zeros(N),
           "iterations": np.zeros(N), "converged": np.zeros(N), "valid": valid.astype(np.float64)}
    for n in np.flatnonzero(valid):
        keep = (wi[n, :, 2] > 0) & (wo[n, :, 2] > 0)
        a, b = wi[n, keep].astype(dt).astype(np.float64), wo[n, keep].astype(dt).astype(np.float64)
        v = values[n, keep].astype(dt).astype(np.float64)
        if lum:
            y, chroma = luminance_split(v[None])
            y, chroma = y[0], chroma[0]
        else:
            y, chroma = v, None
        C = y.shape[1]
        R0 = quat_to_matrix(basis0[n])
        ks0, kd0 = linear_albedo(a[None], b[None], y[None], basis0[n][None], sigma0[n][None])
        ks0, kd0 = ks0[0], kd0[0]
        cos_i = a[:, 2:3]

        def resid(p):
            R, s, ks, kd = _scipy_state(p, R0, C)
            f = eval_brdf_batch(a[None], b[None], R[None], s[None], ks[None], kd[None])[0]
            return (f * cos_i - y).ravel()

        p0 = np.concatenate([np.zeros(3), np.clip(np.log(sigma0[n]), lo + 1e-9, hi - 1e-9),
                             np.maximum(ks0, 0), np.maximum(kd0, 0)])
        lb = np.concatenate([[-np.pi] * 3, [lo, lo], np.zeros(2 * C)])
        ub = np.concatenate([[np.pi] * 3, [hi, hi], np.full(2 * C, np.inf)])
        p0 = np.clip(p0, lb, np.where(np.isfinite(ub), ub, p0 + 1))
        try:
            res = least_squares(resid, p0, bounds=(lb, ub), method="trf", jac="2-point",
                                ftol=max(options["ftol"], 1e-15), xtol=max(options["xtol"], 1e-15),
                                gtol=max(options["gtol"], 1e-15),
                                max_nfev=(len(p0) + 1) * options["max_iterations"])
            p, status, nfev = res.x, res.status, res.nfev
        except (ValueError, np.linalg.LinAlgError):  # guard: keep the initial point
            p, status, nfev = p0, 0, 0
        R, s, ks, kd = _scipy_state(p, R0, C)
        if chroma is not None:
            ks, kd = ks * chroma, kd * chroma
        model = eval_brdf_batch(wi[n][None], wo[n][None], R[None], s[None], ks[None], kd[None])[0]
        model *= np.clip(wi[n, :, 2:3], 0, None)
        out["psnr"][n], out["rmse"][n] = (float(x[0]) for x in psnr_rmse(values[n][None], model[None]))
        out["kd"][n], out["ks"][n], out["sigma"][n] = kd, ks, s
        out["basis"][n] = matrix_to_quat(R)
        out["iterations"][n] = nfev
        out["converged"][n] = float(status > 0)
    return out
