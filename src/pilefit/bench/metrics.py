"""Metrics of one benchmark point: PSNR statistics, finiteness, errors against the truth.

* :func:`point_metrics` -- one row of the sweep: time per texel per core, peak memory, median
  and 5th-percentile angular PSNR (``docs/developing.md``), parameter errors against the truth
  (:func:`pilefit.diagnostics.parameter_errors`), the appearance error against the true model
  over all pairs (:func:`appearance_error`), share of converged texels, finiteness.
* :func:`sggx_error` -- the relative error of ``S``, blind to every symmetry of eq. 5.

Pure functions on arrays; the drivers in ``benchmarks/`` do the timing.
"""

from __future__ import annotations

import math

import numpy as np

from ..btf import dome1_directions
from ..diagnostics import error_summary, parameter_errors
from ..model import sggx_matrix
from ..params import predict

__all__ = ["ERROR_KEYS", "psnr_stats", "all_finite", "sggx_error", "appearance_error", "point_metrics"]

#: Parameter-error maps of :func:`pilefit.diagnostics.parameter_errors` summarised per point.
ERROR_KEYS = ("normal_deg", "tangent_deg", "sigma_rel", "ks_rel", "kd_rel")


def psnr_stats(psnr, valid=None):
    """Median and 5th percentile of a PSNR map (dB).

    Parameters
    ----------
    psnr : array (...)  per-texel angular PSNR, dB.
    valid : bool array of the same shape, optional; texels where False are left out.

    Returns
    -------
    ``(median, p5)`` floats; ``(nan, nan)`` when no texel is left. Non-finite values count as
    0 dB (the worst), so a NaN cannot raise the statistics.
    """
    p = np.asarray(psnr, dtype=np.float64)
    if valid is not None:
        p = p[np.asarray(valid, dtype=bool)]
    p = np.where(np.isfinite(p), p, 0.0).ravel()
    if p.size == 0:
        return float("nan"), float("nan")
    return float(np.median(p)), float(np.percentile(p, 5))


def all_finite(params):
    """Per-texel bool map: every float array of ``params`` is finite at that texel.

    ``params`` is a dict of ``(H, W, ...)`` (or ``(N, ...)``) arrays; keys starting with ``_``
    and non-array entries are ignored; the leading shape is the one of ``psnr`` (or ``kd``).
    Standard errors may be ``inf`` by design (unidentified parameters), so ``stderr_*`` maps
    count only NaN as non-finite; ``psnr_holdout`` may be NaN by design (not measured), so it
    counts only as infinite.
    """
    ref = params["psnr"] if "psnr" in params else params["kd"]
    lead = np.shape(ref)
    ok = np.ones(lead, dtype=bool)
    for k, v in params.items():
        if k.startswith("_") or not isinstance(v, np.ndarray) or v.dtype.kind != "f":
            continue
        if v.shape[:len(lead)] != lead:
            continue
        bad = np.isnan(v) if k.startswith("stderr") else np.isinf(v) if k == "psnr_holdout" else ~np.isfinite(v)
        ok &= ~bad.reshape(lead + (-1,)).any(axis=-1)
    return ok


def sggx_error(params, truth):
    """Per-texel relative error of the SGGX matrix, invariant to every symmetry of eq. 5.

    ``|| S / tr S - S_t / tr S_t ||_F / || S_t / tr S_t ||_F`` with ``S = R diag(sx^2, sy^2, 1) R^T``
    (:func:`pilefit.model.sggx_matrix`). Dividing by the trace removes the scale, to which eq. 5
    is invariant (SPEC 1), so sign flips, axis exchanges and the relabelling of which axis is
    called the normal (possible through the scale: ``(sx, sy, 1)`` on ``(t, b, n)`` is the same S
    as ``(sy/sx, 1/sx, 1)`` on ``(b, n, t)``) all give 0, and so does any rotation of an
    isotropic S. Shape: the texel shape of ``truth``.
    """
    S = sggx_matrix(np.asarray(params["basis"], dtype=np.float64), np.asarray(params["sigma"], dtype=np.float64))
    St = sggx_matrix(np.asarray(truth["basis"], dtype=np.float64), np.asarray(truth["sigma"], dtype=np.float64))
    S = S / np.trace(S, axis1=-2, axis2=-1)[..., None, None]  # trace >= 1 (sz = 1): no division by 0
    St = St / np.trace(St, axis1=-2, axis2=-1)[..., None, None]
    return np.linalg.norm(S - St, axis=(-2, -1)) / np.linalg.norm(St, axis=(-2, -1))


def appearance_error(params, truth, lights=None, views=None, chunk=64):
    """Per-texel relative RMSE of the fitted model against the true model over every light-view pair.

    Both parameter sets are rendered with eq. 5 as ``f cos_i`` (F = 1) at all ``L x V`` pairs
    (default: the 151 Dome 1 directions each); the error of a texel is
    ``RMSE(fit - truth) / max(truth)`` over pairs and RGB channels, so ``-20 log10`` of it is the
    angular PSNR of the fit against the noiseless ground truth. It does not depend on how many
    pairs the fit used. Guard: a texel whose true values are all 0 uses the fit's maximum (and
    gives 0 when both are 0).

    Parameters
    ----------
    params, truth : dict   ``basis`` (..., 4), ``sigma`` (..., 2), ``ks``, ``kd`` (..., 3).
    lights, views : (L, 3), (V, 3) unit directions, optional.

    Returns
    -------
    ndarray (...) of the texel shape, float64.
    """
    lights = dome1_directions() if lights is None else np.asarray(lights, dtype=np.float64)
    views = dome1_directions() if views is None else np.asarray(views, dtype=np.float64)
    lead = np.shape(truth["kd"])[:-1]
    N = int(np.prod(lead))
    li, vi = np.meshgrid(np.arange(len(lights)), np.arange(len(views)), indexing="ij")
    wi, wo = lights[li.ravel()], views[vi.ravel()]
    def flat(p, k, m):
        return np.ascontiguousarray(np.asarray(p[k], dtype=np.float64).reshape(N, m))

    P = {k: flat(params, k, m) for k, m in (("basis", 4), ("sigma", 2), ("ks", 3), ("kd", 3))}
    T = {k: flat(truth, k, m) for k, m in (("basis", 4), ("sigma", 2), ("ks", 3), ("kd", 3))}
    out = np.zeros(N)
    for a in range(0, N, chunk):
        sl = slice(a, min(N, a + chunk))
        n = sl.stop - sl.start
        W = np.broadcast_to(wi, (n,) + wi.shape).copy()
        O = np.broadcast_to(wo, (n,) + wo.shape).copy()
        ft = predict(W, O, {k: v[sl] for k, v in T.items()})
        ff = predict(W, O, {k: v[sl] for k, v in P.items()})
        rmse = np.sqrt(np.mean((ff - ft) ** 2, axis=(1, 2)))
        peak = ft.max(axis=(1, 2))
        peak = np.where(peak > 0, peak, ff.max(axis=(1, 2)))
        out[sl] = np.where(peak > 0, rmse / np.where(peak > 0, peak, 1.0), 0.0)
    return out.reshape(lead)


def point_metrics(params, truth, seconds, n_texels, peak_bytes=None, threads=1):
    """Metrics of one benchmark point.

    Parameters
    ----------
    params : dict   fitted params of ``(H, W, ...)`` arrays (``psnr``, ``converged``, ``valid``,
        ``kd``, ``ks``, ``basis``, ``sigma``).
    truth : dict or None   ground truth of the same texels (``basis``, ``sigma``, ``ks``, ``kd``).
    seconds : float   wall time of the whole fit of those texels (NDF + initial guess + solver).
    n_texels : int    texels fitted.
    peak_bytes : int or None   peak traced memory.
    threads : int     cores used (time per texel per core = seconds * threads / n_texels).

    Returns
    -------
    dict: ``ms_per_texel`` (milliseconds per texel per core), ``texels_per_s_core``,
    ``peak_mib``, ``psnr_median``, ``psnr_p5``, ``psnr_holdout_median``, ``psnr_holdout_p5`` (over
    the texels with a finite ``psnr_holdout``; NaN when none is, or the key is absent),
    ``converged_share``, ``finite_share``, and
    per error key of :data:`ERROR_KEYS` ``<key>_median`` and ``<key>_p95``, and
    ``sggx_rel_median`` / ``_p95`` (:func:`sggx_error`), ``appearance_err_median`` / ``_p95``
    (:func:`appearance_error`) with ``truth_psnr_median``
    (``-20 log10`` of the median appearance error, dB) -- NaN without truth.
    """
    if n_texels < 1 or not seconds > 0:
        raise ValueError(f"point_metrics: need n_texels >= 1 and seconds > 0, got {n_texels}, {seconds}")
    med, p5 = psnr_stats(params["psnr"])
    held = np.asarray(params.get("psnr_holdout", np.nan), dtype=np.float64)
    hmed, hp5 = psnr_stats(held, np.isfinite(held)) if np.isfinite(held).any() else (float("nan"),) * 2
    fin = all_finite(params)
    row = {
        "ms_per_texel": 1e3 * seconds * threads / n_texels,
        "texels_per_s_core": n_texels / (seconds * threads),
        "peak_mib": float("nan") if peak_bytes is None else peak_bytes / 2 ** 20,
        "psnr_median": med,
        "psnr_p5": p5,
        "psnr_holdout_median": hmed,
        "psnr_holdout_p5": hp5,
        "converged_share": float(np.mean(np.asarray(params["converged"]) > 0)),
        "finite_share": float(np.mean(fin)),
    }
    if truth is not None:
        t = {k: np.asarray(truth[k], dtype=np.float64) for k in ("basis", "sigma", "ks", "kd")}
        p = {k: np.where(np.isfinite(params[k]), params[k], 0.0) for k in ("basis", "sigma", "ks", "kd")}
        p["basis"] = np.where(np.linalg.norm(p["basis"], axis=-1, keepdims=True) > 0, p["basis"],
                              np.array([0, 0, 0, 1.0]))
        summ = error_summary(parameter_errors(p, t))
        for k in ERROR_KEYS:
            row[f"{k}_median"] = summ[k]["median"]
            row[f"{k}_p95"] = summ[k]["p95"]
        sg = sggx_error(p, t)
        row["sggx_rel_median"] = float(np.median(sg))
        row["sggx_rel_p95"] = float(np.percentile(sg, 95))
        app = appearance_error(p, t)
        row["appearance_err_median"] = float(np.median(app))
        row["appearance_err_p95"] = float(np.percentile(app, 95))
        m = row["appearance_err_median"]
        row["truth_psnr_median"] = -20 * math.log10(m) if m > 0 else float("inf")
    else:
        for k in ERROR_KEYS + ("appearance_err", "sggx_rel"):
            row[f"{k}_median"] = row[f"{k}_p95"] = float("nan")
        row["truth_psnr_median"] = float("nan")
    return row
