"""Light-transport terms per texel, only where they pay: :func:`fit_terms`.

After the eq. 5 fit (:func:`pilefit.fit.fit_pairs`) of a chunk, each texel is fitted again
with the requested terms of :mod:`pilefit.terms` free (``options['terms']``), started from
its eq. 5 solution with ``s = m = w = 0`` (:mod:`.solve`). Then, per texel and per term
(``options['term_selection']``):

``'bic'`` (default)
    a term is kept where its Wald statistic ``(estimate / standard error)^2`` exceeds
    ``ln n`` (``n = P C`` fitted values): the BIC's price of one parameter, so that keeping
    it lowers the BIC to first order. Where some but not all terms are kept, the texel is
    fitted again with the kept ones (started from the full fit with the dropped terms at 0);
    the result is finally compared with eq. 5 by the BIC itself (``n ln(RSS / n) + k ln n``)
    and eq. 5 wins a tie.
``'holdout'``
    the candidate (eq. 5, all terms, the Wald-reduced set) that predicts the texel's
    held-out pairs best; needs held-out pairs. The held-out PSNR is then no longer an
    unbiased measure of that texel (the held-out pairs took part in a choice).
``'always'``
    every requested term that the texel can identify.

A term the data cannot identify is never fitted and is flagged: ``masking`` needs at least
:data:`MIN_GRAZING_PAIRS` pairs with ``min(cos_i, cos_o) < 2 MASKING_MU0`` (the grazing
pairs where the factor differs from 1); ``multiscatter`` and ``lobe2`` need ``ks > 0`` (the
fill is ``m ks``, the second lobe ``w ks``), ``lobe2`` also ``max |log sigma| >=``
:data:`LOBE2_MIN_LOG_SIGMA` (else both lobes are the same). The ``terms`` channel holds the bits of the kept
terms (:data:`pilefit.terms.TERM_BITS`: 1 masking, 2 multiscatter, 4 lobe2) plus
:data:`pilefit.terms.UNIDENTIFIED_BITS` (8, 16, 32) where the term was requested but not
identifiable.

With ``options['term_scope'] = 'sample'`` (the default of the file-level fits) the weights
are the sample's, not the texel's: :func:`pilefit.fit.state.pool_state` fits a seeded subsample
of the state's texels as above and takes, per term, the median weight over them (0 where a
texel dropped the term, so a term kept by fewer than half of them is off); :func:`fit_terms`
then fixes those weights (``pooled=``) and refits each texel's geometry and albedos, keeping
the terms where they pay. Interreflection and shadowing are properties of the pile, and one
weight per state no longer trades against ``kd``, ``ks`` and ``sigma`` texel by texel.
"""

from __future__ import annotations

import numba
import numpy as np

from ..model import matrix_to_quat, quat_to_matrix
from ..params import predict
from ..reduce import texel_sums
from ..terms import MASKING_MU0, TERM_BITS, TERM_CHANNELS, UNIDENTIFIED_BITS, parse_terms
from .core import _CHUNK_TEXELS, fit_peak, gauss_newton_stderr, holdout_psnr, lm_outputs, prepare_pairs, psnr_db
from .eq5_terms import N_GEOM as _NG, STATE_SIZE as _NX
from .solve import fit_batch_terms, normal_matrix_batch, tie_matrix

__all__ = ["fit_terms", "MIN_GRAZING_PAIRS", "LOBE2_MIN_LOG_SIGMA", "UNIDENTIFIED_BITS", "TERM_SELECTIONS"]

#: Fewest grazing pairs (``min(cos_i, cos_o) < 2 MASKING_MU0``, below 17.5 deg elevation)
#: with which the masking term is fitted.
MIN_GRAZING_PAIRS = 8


#: Smallest ``max |log sigma|`` of the eq. 5 fit with which the second lobe is fitted: with
#: ``sigma`` near 1 (the isotropic lobe) ``sigma ** LOBE2_EXPONENT`` is the same lobe and ``w``
#: cannot be told apart (0.2: the two lobes' sigma differ by at least 10 %).
LOBE2_MIN_LOG_SIGMA = 0.2

#: Values of ``options['term_selection']``.
TERM_SELECTIONS = ("bic", "holdout", "always")

_SLOT = {"masking": 5, "multiscatter": 6, "lobe2": 7}  # position among the 8 non-linear parameters
# position in the state [log sigma (2), R (9), s, m, w]: the 5 geometric parameters are 11 numbers
_STATE = {t: i + (_NX - _NG) for t, i in _SLOT.items()}


def _state(base, N):
    """14-number states from an eq. 5 params dict (N, ...): ``[log sigma, R, s = m = w = 0]``."""
    x = np.zeros((N, _NX))
    x[:, :2] = np.log(np.clip(np.asarray(base["sigma"], dtype=np.float64), 1e-12, None))
    x[:, 2:11] = quat_to_matrix(np.asarray(base["basis"], dtype=np.float64)).reshape(N, 9)
    return x


def _run(wi, wo, y, x0, active, bits, options):
    """Fit the texels of ``active`` with the terms of the bit mask ``bits`` free.

    Returns ``x, ks, kd, cost, iters, jtj`` (the last: (N, 8, 8) profiled normal matrices).
    """
    N, _, C = y.shape
    x = x0.copy()
    ks, kd, cost, iters, status = lm_outputs(N, C)
    jtj = np.zeros((N, _NG, _NG))
    if active.any():
        lo, hi = np.log(options["sigma_bounds"])
        T = tie_matrix(*(bool(bits & TERM_BITS[t]) for t in TERM_BITS))
        with numba.parallel_chunksize(_CHUNK_TEXELS):
            fit_batch_terms(wi, wo, y, x0, active, T, options["max_iterations"], options["terms_ftol"],
                            options["xtol"], options["gtol"], lo, hi, x, ks, kd, cost, iters, status, jtj)
    return x, ks, kd, cost, iters, jtj


def _free(bits, C):
    """Indices of the free parameters among ``(omega, u, s, m, w, ks_0, kd_0, ...)`` for a bit mask."""
    return list(range(5)) + [_SLOT[t] for t in TERM_BITS if bits & TERM_BITS[t]] + list(range(_NG, _NG + 2 * C))


def _as_params(x, ks, kd, chroma):
    """A params dict (N, ...) of RGB albedos from 14-number states and the fitted channels."""
    N = x.shape[0]
    if chroma is not None:
        ks, kd = ks * chroma, kd * chroma
    out = {"basis": matrix_to_quat(x[:, 2:11].reshape(N, 3, 3)), "sigma": np.exp(x[:, :2]), "ks": ks, "kd": kd}
    out.update({TERM_CHANNELS[t]: x[:, _STATE[t]].copy() for t in TERM_BITS})
    return out


def _bic(rss, n, k):
    return n * np.log(np.maximum(rss, 1e-300) / n) + k * np.log(n)


def _n_terms(bits):
    """Number of kept terms per texel of a bit mask."""
    return sum((np.asarray(bits) & b) > 0 for b in TERM_BITS.values()).astype(np.int64)


def _wald_kept(full, x, jtj, cost, n_vals, C):
    """The terms each texel keeps after its full fit: Wald statistic ``> ln n`` (module docstring).

    ``full`` (N,) the bit masks fitted, ``x`` (N, 14) states, ``jtj`` (N, 8, 8) profiled normal
    matrices, ``cost`` (N,) half the RSS, ``n_vals`` fitted values per texel. Returns (N,) bit masks.
    """
    chosen = full.copy()
    for b in np.unique(full[full > 0]):
        sel = np.flatnonzero(full == b)
        free = _free(int(b), C)[:-2 * C]  # the non-linear ones
        dof = max(n_vals - len(free) - 2 * C, 1)
        sub = jtj[sel][:, free][:, :, free]
        # a term frozen at a bound has a zero row (solve.fit_texel_terms): decouple it (unit
        # diagonal), so the others' variances are those of the texel's free parameters
        diag = np.einsum("nii->ni", sub)
        frozen = diag <= 0.0
        sub[frozen[:, :, None] & np.eye(len(free), dtype=bool)[None]] = 1.0
        ok = np.linalg.eigvalsh(sub)[:, 0] > 1e-12 * np.abs(sub).max(axis=(1, 2))
        inv = np.full(sub.shape, np.inf)
        if ok.any():
            inv[ok] = np.linalg.inv(sub[ok])
        for t in TERM_BITS:
            if not b & TERM_BITS[t]:
                continue
            j = free.index(_SLOT[t])
            value = x[sel, _STATE[t]]
            var = inv[:, j, j] * 2 * cost[sel] / dof
            with np.errstate(divide="ignore", invalid="ignore"):
                z2 = np.where(var > 0, value ** 2 / var, 0.0)
            # frozen at 0: not wanted; frozen at the upper bound: wanted as much as it can be
            z2 = np.where(frozen[:, j], np.where(value > 0, np.inf, 0.0), z2)
            weak = ~(z2 > np.log(n_vals))
            chosen[sel[weak]] &= ~TERM_BITS[t]
    return chosen


def fit_terms(wi, wo, values, base, options, holdout=None, pooled=None, prepared=None):
    """Add the requested light-transport terms to an eq. 5 fit, per texel where they pay.

    Parameters
    ----------
    wi, wo, values : ndarray (N, P, 3)   the pairs the eq. 5 fit ``base`` was fitted to
    base : dict (N, ...)   :func:`pilefit.fit.fit_pairs` result (anisotropic eq. 5)
    options : dict   resolved options (``terms``, ``term_selection``; LM settings)
    holdout : (wi, wo, values) (N, Q, 3) or None   held-out pairs (``psnr_holdout``; the
        ``'holdout'`` criterion)
    pooled : dict or None   the sample's term weights (:func:`pilefit.fit.state.pool_state`:
        ``masking``, ``multiscatter``, ``lobe2`` floats, 0 for a term the sample does not
        have, and ``unidentified`` {term: bool}). Given, every fitted texel gets those weights
        fixed (only its geometry and albedos are fitted again) and keeps them where
        ``term_selection`` says they pay (``'bic'``: a lower RSS, since the weights are not the
        texel's own parameters; ``'holdout'``: a better held-out prediction); a term the sample
        could not identify is flagged on every texel. None: each texel fits its own weights
        (``term_scope: texel``).
    prepared : tuple, optional   :func:`pilefit.fit.core.prepare_pairs` of these pairs and
        options (the eq. 5 fit's), computed here otherwise

    Returns
    -------
    A new params dict (N, ...): ``base``'s keys, replaced where terms were kept, plus
    ``masking``, ``multiscatter``, ``lobe2`` (0 where not kept) and ``terms`` (bits, module
    docstring).
    ``iterations`` adds the terms fit's iterations.
    """
    names = parse_terms(options["terms"])
    out = {k: np.array(v, copy=True) for k, v in base.items()}
    N, P, _ = np.shape(values)
    for t in TERM_BITS:
        out[TERM_CHANNELS[t]] = np.zeros(N)
    out["terms"] = np.zeros(N)
    if not names or N == 0:
        return out
    rule = options["term_selection"]
    if rule not in TERM_SELECTIONS:
        raise ValueError(f"option 'term_selection': expected one of {TERM_SELECTIONS}, got {rule!r}")
    if rule == "holdout" and (holdout is None or np.shape(holdout[2])[1] == 0):
        raise ValueError("option term_selection='holdout' needs held-out pairs (holdout > 0 and n_pairs > 0)")
    if options["solver"] != "lm":
        raise ValueError("the light-transport terms are fitted by the 'lm' solver only")
    wi_c, wo_c, vals, y, chroma, valid, _ = prepare_pairs(wi, wo, values, options) if prepared is None else prepared
    C = y.shape[-1]
    fitted = valid & (np.asarray(base["valid"]) > 0) & (np.asarray(base["model"]) == 2)
    # which requested terms each texel can identify (bit masks)
    ci, co = np.asarray(wi_c[..., 2], np.float64), np.asarray(wo_c[..., 2], np.float64)
    grazing = ((ci > 0) & (co > 0) & (np.minimum(ci, co) < 2 * MASKING_MU0)).sum(axis=1)
    specular = np.asarray(base["ks"]).max(axis=1) > 0
    # the second lobe differs from the first only where sigma is away from 1 (sigma2 = sigma^gamma)
    apart = np.abs(np.log(np.clip(np.asarray(base["sigma"], np.float64), 1e-300, None))).max(axis=1) >= LOBE2_MIN_LOG_SIGMA
    can = {"masking": grazing >= MIN_GRAZING_PAIRS, "multiscatter": specular, "lobe2": specular & apart}
    full = np.zeros(N, dtype=np.int64)
    flags = np.zeros(N, dtype=np.int64)
    for t in names:
        full[fitted & can[t]] |= TERM_BITS[t]
        flags[fitted & ~can[t]] |= UNIDENTIFIED_BITS[t]
    x0 = _state(base, N)
    n_vals = P * C

    def fit_sets(sets, start=x0):
        """Fit each texel with its own terms (``sets`` (N,) bit masks; 0: left out), from ``start``."""
        ks, kd, cost, iters, _ = lm_outputs(N, C)
        res = [start.copy(), ks, kd, cost, iters, np.zeros((N, _NG, _NG))]
        for b in np.unique(sets[sets > 0]):
            act = sets == b
            for r, v in zip(res, _run(wi_c, wo_c, y, start, act, int(b), options)):
                r[act] = v[act]
        return res

    if pooled is not None:  # the sample's weights, fixed: only the geometry is fitted again
        on = 0
        for t in names:
            if pooled["unidentified"].get(t, False):
                flags[fitted] |= UNIDENTIFIED_BITS[t]
            elif pooled[t] > 0:
                on |= TERM_BITS[t]
                x0[:, _STATE[t]] = pooled[t]
        full = np.where(fitted, on, 0)
        x, ks, kd, cost, it, jtj = _run(wi_c, wo_c, y, x0, full > 0, 0, options)  # terms tied off
        chosen = full.copy()
    else:
        x, ks, kd, cost, it, jtj = fit_sets(full)
        chosen = full.copy()
        if rule != "always":
            chosen = _wald_kept(full, x, jtj, cost, n_vals, C)
            # texels whose kept terms differ from the full set are fitted again with the kept ones
            redo = np.where((chosen > 0) & (chosen != full), chosen, 0)
            # started from the full fit with the dropped terms at 0: the kept ones are near their
            # optimum already (the dropped ones were not significant), so few iterations remain
            warm = x.copy()
            for t in TERM_BITS:
                warm[(redo & TERM_BITS[t]) == 0, _STATE[t]] = 0.0
            res = fit_sets(redo, warm)
            for a, r in zip((x, ks, kd, cost, it, jtj), res):
                a[redo > 0] = r[redo > 0]
    if rule == "holdout":  # among eq. 5, all terms and the kept terms: the best held-out prediction
        peak = fit_peak(values)
        cands = [holdout_psnr(*holdout, out, peak)]
        xF, ksF, kdF, costF, itF, _ = fit_sets(full) if np.any(chosen != full) else (x, ks, kd, cost, it, jtj)
        for xc, kc, dc, bits in ((xF, ksF, kdF, full), (x, ks, kd, chosen)):
            p = _as_params(xc, kc, dc, chroma)
            p["valid"] = (bits > 0).astype(float)
            cands.append(holdout_psnr(*holdout, p, peak))
        best = np.argmax(np.nan_to_num(np.stack(cands, 1), nan=-np.inf), axis=1)  # ties: the simplest
        use_full = (best == 1) & (full > 0)
        for a, b in ((x, xF), (ks, ksF), (kd, kdF), (cost, costF), (it, itF)):
            a[use_full] = b[use_full]
        chosen = np.where(use_full, full, np.where(best == 2, chosen, 0))
    act = chosen > 0
    if not act.any():
        out["terms"] = flags.astype(np.float64)
        return out
    # the RGB residuals of the texels with terms (rgb mode: 2 cost; luminance: the RGB model)
    p = _as_params(x[act], ks[act], kd[act], None if chroma is None else chroma[act])
    if chroma is None:
        rss = 2 * cost[act]
    else:
        pred = predict(wi_c[act], wo_c[act], p)
        rss = texel_sums(np.square(np.subtract(vals[act], pred, dtype=np.float64)))
    if rule == "bic":  # the final model against eq. 5 by the BIC itself, on RGB (eq. 5 wins a tie)
        base_rss = np.asarray(base["rmse"], np.float64)[act] ** 2 * (P * 3)
        # the sample's weights are not the texel's parameters: the same k as eq. 5
        k = 5 + 2 * C + (0 if pooled is not None else _n_terms(chosen[act]))
        better = _bic(rss, 3 * P, k) < _bic(base_rss, 3 * P, 5 + 2 * C)
        keep = np.flatnonzero(act)[better]
        act[:] = False
        act[keep] = True
        chosen[~act] = 0
        p = {key: v[better] for key, v in p.items()}
        rss = rss[better]
    out["terms"] = (chosen | flags).astype(np.float64)
    if not act.any():
        return out
    for key in ("basis", "sigma", "ks", "kd", *TERM_CHANNELS.values()):
        out[key][act] = p[key]
    peak = fit_peak(vals[act])
    rmse = np.sqrt(rss / (P * 3))
    out["rmse"][act] = rmse
    out["psnr"][act] = psnr_db(peak, rmse)
    out["iterations"][act] = out["iterations"][act] + it[act]
    # standard errors: the full Gauss-Newton matrix at the chosen model
    JtJ = np.zeros((N, _NG + 2 * C, _NG + 2 * C))
    normal_matrix_batch(wi_c, wo_c, y, x, ks, kd, act, JtJ)
    for b in np.unique(chosen[act]):
        sel = act & (chosen == b)
        free = _free(0 if pooled is not None else int(b), C)
        e = gauss_newton_stderr(JtJ[sel][:, free][:, :, free], 2 * cost[sel], n_vals - len(free))
        nt = len(free) - 5 - 2 * C
        e_ks, e_kd = e[:, 5 + nt::2], e[:, 6 + nt::2]
        if chroma is not None:
            e_ks, e_kd = e_ks * chroma[sel], e_kd * chroma[sel]
        out["stderr_angle"][sel] = e[:, 0:3]
        out["stderr_sigma"][sel] = out["sigma"][sel] * e[:, 3:5]
        out["stderr_ks"][sel] = e_ks
        out["stderr_kd"][sel] = e_kd
    if holdout is not None:
        out["psnr_holdout"] = holdout_psnr(*holdout, out, fit_peak(values))
    return out
