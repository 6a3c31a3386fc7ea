"""Helpers of the speed / accuracy benchmarks (``benchmarks/sweep.py``): metrics, Pareto front,
preset choice, the documented preset claims, table and plot writers, the per-texel scipy baseline.

Pure functions on arrays and lists of row dicts; the drivers in ``benchmarks/`` do the timing.

* :data:`PRESET_CLAIMS` -- the accuracy each preset of :data:`pilefit.fit.PRESETS` is documented
  to reach (``docs/speed-accuracy.md``), checked on unseen data by ``tests/test_bench.py``.
* :func:`point_metrics` -- one row of the sweep: time per texel per core, peak memory, median
  and 5th-percentile angular PSNR (``docs/developing.md``), parameter errors against the truth
  (:func:`pilefit.diagnostics.parameter_errors`), the appearance error against the true model
  over all pairs (:func:`appearance_error`), share of converged texels, finiteness.
* :func:`pareto_front`, :func:`choose_presets` -- the measured front of (time, error) and the
  rule that picks ``fast``, ``balanced``, ``accurate`` from it.
* :func:`fit_pairs_scipy` -- the per-texel baseline: ``scipy.optimize.least_squares`` (trust
  region reflective, finite-difference Jacobian) on eq. 5, with the same parameters as the LM.
"""

from __future__ import annotations

import csv
import io
import math
import time

import numpy as np

from .atomic import atomic_path, write_text

__all__ = [
    "PRESET_CLAIMS", "ERROR_KEYS", "psnr_stats", "all_finite", "sggx_error", "appearance_error", "point_metrics", "pareto_front",
    "choose_presets", "check_claims", "markdown_table", "write_csv", "best_time",
    "pareto_plot", "fit_pairs_scipy",
]

#: Accuracy each preset of :data:`pilefit.fit.PRESETS` is documented to reach, per dataset kind:
#: ``clean`` (eq. 5 + 1 % noise, :data:`pilefit.btf.CLEAN_EFFECTS`) and ``realistic`` (every effect
#: of :data:`pilefit.btf.DEFAULT_EFFECTS`), on a synthetic seed the presets were not tuned on.
#: Keys: bounds on the metrics of :func:`point_metrics` (``<metric>_min`` / ``<metric>_max``):
#: median PSNR against the true model over all pairs, median / 5th-percentile angular PSNR of the
#: fitted pairs (dB), median normal and tangent errors (degrees), median relative sigma error,
#: share of texels with finite outputs. On ``realistic`` data the parallax of grazing views
#: (``DEFAULT_EFFECTS``) limits every preset to ~21 dB against the truth and ~12-20 degrees of
#: normal error, so the claims there are about robustness, not precision. Set from the measured sweep
#: (``docs/speed-accuracy.md``) with a safety margin; checked by ``tests/test_bench.py``.
PRESET_CLAIMS = {
    "fast": {
        "clean": {"truth_psnr_median_min": 60.0, "psnr_median_min": 45.0, "psnr_p5_min": 40.0,
                  "normal_deg_median_max": 0.2, "tangent_deg_median_max": 0.3,
                  "sigma_rel_median_max": 0.01, "finite_share_min": 1.0},
        "realistic": {"truth_psnr_median_min": 17.0, "psnr_median_min": 19.0, "psnr_p5_min": 15.0,
                      "normal_deg_median_max": 25.0, "sigma_rel_median_max": 0.45, "finite_share_min": 1.0},
    },
    "balanced": {
        "clean": {"truth_psnr_median_min": 72.0, "psnr_median_min": 45.0, "psnr_p5_min": 40.0,
                  "normal_deg_median_max": 0.05, "tangent_deg_median_max": 0.1,
                  "sigma_rel_median_max": 0.003, "finite_share_min": 1.0},
        "realistic": {"truth_psnr_median_min": 17.0, "psnr_median_min": 20.0, "psnr_p5_min": 15.0,
                      "normal_deg_median_max": 25.0, "sigma_rel_median_max": 0.45, "finite_share_min": 1.0},
    },
    "accurate": {
        "clean": {"truth_psnr_median_min": 80.0, "psnr_median_min": 45.0, "psnr_p5_min": 40.0,
                  "normal_deg_median_max": 0.03, "tangent_deg_median_max": 0.05,
                  "sigma_rel_median_max": 0.002, "finite_share_min": 1.0},
        "realistic": {"truth_psnr_median_min": 17.0, "psnr_median_min": 20.0, "psnr_p5_min": 15.0,
                      "normal_deg_median_max": 25.0, "sigma_rel_median_max": 0.45, "finite_share_min": 1.0},
    },
}

#: Parameter-error maps of :func:`pilefit.diagnostics.parameter_errors` summarised per point.
ERROR_KEYS = ("normal_deg", "tangent_deg", "sigma_rel", "ks_rel", "kd_rel")


def best_time(fn, repeat=3):
    """Shortest wall time of ``repeat`` calls of ``fn()``, seconds (the least disturbed run)."""
    best = math.inf
    for _ in range(max(1, int(repeat))):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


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
    count only NaN as non-finite.
    """
    ref = params["psnr"] if "psnr" in params else params["kd"]
    lead = np.shape(ref)
    ok = np.ones(lead, dtype=bool)
    for k, v in params.items():
        if k.startswith("_") or not isinstance(v, np.ndarray) or v.dtype.kind != "f":
            continue
        if v.shape[:len(lead)] != lead:
            continue
        bad = np.isnan(v) if k.startswith("stderr") else ~np.isfinite(v)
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
    from .model import sggx_matrix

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
    from .btf import dome1_directions
    from .kernels import eval_brdf_batch
    from .model import quat_to_matrix

    lights = dome1_directions() if lights is None else np.asarray(lights, dtype=np.float64)
    views = dome1_directions() if views is None else np.asarray(views, dtype=np.float64)
    lead = np.shape(truth["kd"])[:-1]
    N = int(np.prod(lead))
    li, vi = np.meshgrid(np.arange(len(lights)), np.arange(len(views)), indexing="ij")
    wi, wo = lights[li.ravel()], views[vi.ravel()]
    cos_i = np.clip(wi[:, 2], 0, None)[None, :, None]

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
        ft = eval_brdf_batch(W, O, quat_to_matrix(T["basis"][sl]), T["sigma"][sl], T["ks"][sl], T["kd"][sl]) * cos_i
        ff = eval_brdf_batch(W, O, quat_to_matrix(P["basis"][sl]), P["sigma"][sl], P["ks"][sl], P["kd"][sl]) * cos_i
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
    ``peak_mib``, ``psnr_median``, ``psnr_p5``, ``converged_share``, ``finite_share``, and
    per error key of :data:`ERROR_KEYS` ``<key>_median`` and ``<key>_p95``, and
    ``sggx_rel_median`` / ``_p95`` (:func:`sggx_error`), ``appearance_err_median`` / ``_p95``
    (:func:`appearance_error`) with ``truth_psnr_median``
    (``-20 log10`` of the median appearance error, dB) -- NaN without truth.
    """
    if n_texels < 1 or not seconds > 0:
        raise ValueError(f"point_metrics: need n_texels >= 1 and seconds > 0, got {n_texels}, {seconds}")
    from .diagnostics import error_summary, parameter_errors

    med, p5 = psnr_stats(params["psnr"])
    fin = all_finite(params)
    row = {
        "ms_per_texel": 1e3 * seconds * threads / n_texels,
        "texels_per_s_core": n_texels / (seconds * threads),
        "peak_mib": float("nan") if peak_bytes is None else peak_bytes / 2 ** 20,
        "psnr_median": med,
        "psnr_p5": p5,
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


def pareto_front(cost, error):
    """Mask of the points no other point dominates (both objectives minimised).

    Parameters
    ----------
    cost, error : arrays (n,)  e.g. time per texel and an error. NaN points are never on the
        front. Point i is dominated when some j has ``cost_j <= cost_i`` and
        ``error_j <= error_i`` with at least one strict inequality. Exact duplicates are both kept.

    Returns
    -------
    bool array (n,).
    """
    c = np.asarray(cost, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    if c.shape != e.shape or c.ndim != 1:
        raise ValueError(f"pareto_front: cost and error must be 1-D of equal length, got {c.shape}, {e.shape}")
    ok = np.isfinite(c) & np.isfinite(e)
    front = ok.copy()
    for i in np.flatnonzero(ok):
        dom = ok & (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        front[i] = not dom.any()
    return front


def choose_presets(cost, error, fast_factor=2.0, balanced_factor=1.1, accurate_factor=1.0):
    """Pick ``fast``, ``balanced`` and ``accurate`` among the Pareto-optimal points.

    Rule (stated in ``docs/speed-accuracy.md``): with ``e*`` the smallest error measured,
    ``accurate`` is the cheapest front point with error ``<= accurate_factor e*`` (1: the point
    of error ``e*``; slightly above 1 tolerates measurement noise), ``balanced`` the cheapest
    front point with error ``<= balanced_factor e*``, ``fast`` the cheapest front point with
    error ``<= fast_factor e*``. So ``cost(fast) <= cost(balanced) <= cost(accurate)``.

    Parameters
    ----------
    cost, error : arrays (n,)   NaN points are ignored.
    fast_factor >= balanced_factor >= accurate_factor >= 1.

    Returns
    -------
    dict ``{"fast": i, "balanced": j, "accurate": k}`` of indices into the arrays.
    """
    if not (fast_factor >= balanced_factor >= accurate_factor >= 1.0):
        raise ValueError(f"choose_presets: need fast_factor >= balanced_factor >= accurate_factor >= 1, got "
                         f"{fast_factor}, {balanced_factor}, {accurate_factor}")
    c = np.asarray(cost, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    front = pareto_front(c, e)
    if not front.any():
        raise ValueError("choose_presets: no point with a finite cost and error")
    idx = np.flatnonzero(front)
    best = e[idx].min()

    def cheapest(limit):
        cand = idx[e[idx] <= limit]
        return int(cand[np.argmin(c[cand])])

    return {"fast": cheapest(fast_factor * best), "balanced": cheapest(balanced_factor * best),
            "accurate": cheapest(accurate_factor * best)}


def check_claims(row, claims):
    """Failed claims of a metrics row: list of ``"key: measured vs bound"`` strings (empty = pass).

    ``claims`` maps ``<metric>_min`` / ``<metric>_max`` to bounds on ``row[<metric>]``; a
    missing or NaN metric fails.
    """
    failed = []
    for key, bound in claims.items():
        metric, kind = key.rsplit("_", 1)
        if kind not in ("min", "max"):
            raise ValueError(f"check_claims: claim {key!r} must end in _min or _max")
        v = row.get(metric, float("nan"))
        ok = (v >= bound) if kind == "min" else (v <= bound)
        if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and ok):
            failed.append(f"{metric}: {v} vs {'>=' if kind == 'min' else '<='} {bound}")
    return failed


def _fmt(v, digits=3):
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "nan" if math.isnan(v) else str(v)
        if v != 0 and (abs(v) >= 1e4 or abs(v) < 1e-3):
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}"
    return str(v)


def markdown_table(rows, columns, headers=None):
    """A GitHub markdown table of ``rows`` (list of dicts) restricted to ``columns``.

    Floats are written with 3 significant digits; a missing key gives an empty cell.
    """
    headers = list(columns) if headers is None else list(headers)
    if len(headers) != len(columns):
        raise ValueError("markdown_table: headers and columns differ in length")
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        out.append("| " + " | ".join(_fmt(r[c]) if c in r else "" for c in columns) + " |")
    return "\n".join(out) + "\n"


def write_csv(rows, path, columns=None):
    """Write rows (list of dicts) as CSV (atomic); ``columns`` default: union of keys in order."""
    if columns is None:
        columns = []
        for r in rows:
            columns += [k for k in r if k not in columns]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in columns})
    write_text(path, buf.getvalue())


def pareto_plot(groups, path, xlabel="ms per texel per core", ylabel="error", labels=None, marks=None):
    """Scatter of time against error per dataset, the Pareto front as a line (PNG, atomic).

    Parameters
    ----------
    groups : dict ``{title: (cost (n,), error (n,))}``   one panel each.
    path : output PNG.
    labels : dict ``{title: list of n str}``, optional   point labels (front points only).
    marks : dict ``{title: {name: index}}``, optional   points to highlight (the presets).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    n = len(groups)
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 4.5), squeeze=False)
    for ax, (title, (c, e)) in zip(axes[0], groups.items()):
        c = np.asarray(c, dtype=np.float64)
        e = np.asarray(e, dtype=np.float64)
        f = pareto_front(c, e)
        ax.scatter(c, e, s=14, c="0.6", label="sweep points")
        o = np.flatnonzero(f)[np.argsort(c[f])]
        ax.plot(c[o], e[o], "-o", color="C0", ms=4, label="Pareto front")
        if labels and title in labels:
            for i in o:
                ax.annotate(labels[title][i], (c[i], e[i]), fontsize=6, xytext=(3, 3),
                            textcoords="offset points")
        for k, (name, i) in enumerate((marks or {}).get(title, {}).items()):
            ax.scatter([c[i]], [e[i]], s=80, facecolors="none", edgecolors=f"C{k + 1}", linewidths=2,
                       label=f"preset {name}")
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # no overlapping minor labels
        ok = e[np.isfinite(e)]
        if ok.size and ok.min() > 0 and ok.max() / ok.min() > 3:
            ax.set_yscale("log")
            ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def _scipy_state(p, R0, C):
    """Unpack the baseline's parameters ``p = (v (3), log sigma (2), ks (C), kd (C))``."""
    from .model import so3_exp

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
    from scipy.optimize import least_squares

    from .fit.core import luminance_split, psnr_rmse, validate_pairs
    from .fit.init import linear_albedo
    from .kernels import eval_brdf_batch
    from .model import matrix_to_quat, quat_to_matrix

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
