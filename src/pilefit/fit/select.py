"""Model selection per texel: diffuse only, isotropic, or the anisotropic eq. 5.

Candidates (``model`` channel codes of ``docs/developing.md``):

* 0 diffuse only: ``f = kd / pi`` (``kd`` by non-negative linear least squares, ``C``
  parameters); basis identity, sigma (1, 1), ks 0.
* 1 isotropic: ``sigma_x = sigma_y`` (the rotation about n drops out; 3 geometric
  parameters + ``2 C``), refined by LM from the anisotropic solution.
* 2 anisotropic eq. 5 (5 + ``2 C`` parameters), the solution passed in.

Criteria (``options['model_selection']``):

* ``'bic'``: lowest ``BIC = n ln(RSS / n) + k ln n`` with ``n = P * 3`` RGB values;
* ``'psnr_target'``: the simplest model whose PSNR reaches ``options['psnr_target']``
  (the anisotropic model when none does).

Unfitted parameters of a simpler model get standard error 0. When ``aniso`` carries the
light-transport terms of :func:`pilefit.fit.terms_fit.fit_terms`, its kept terms count as
parameters where the texel fitted their weights itself (``term_scope: texel``), and a texel that
takes a simpler model takes it without terms. (The optional
second specular lobe is not implemented.)
"""

from __future__ import annotations

import numpy as np

from ..reduce import pair_sums, texel_sums
from ..terms import TERM_BITS, TERM_CHANNELS
from .core import fit_pairs, fit_peak, holdout_psnr, invalid_reasons, psnr_rmse

__all__ = ["fit_diffuse", "bic", "select_models", "N_PARAMS"]


def fit_diffuse(wi, wo, values):
    """Diffuse-only fit ``values ~ kd cos_i / pi``: returns params dict over texels (N, ...)."""
    wi = np.nan_to_num(np.asarray(wi, dtype=np.float64))
    wo = np.nan_to_num(np.asarray(wo, dtype=np.float64))
    reason = invalid_reasons(wi, wo, values)
    valid = reason == 0
    y = np.nan_to_num(np.asarray(values, dtype=np.float64))
    N, P, C = y.shape
    b = np.clip(wi[..., 2], 0, None) * (wo[..., 2] > 0) / np.pi
    bb = np.maximum(texel_sums(b * b), 1e-300)  # guard: no pair above the horizon
    kd = np.maximum(pair_sums(b[..., None] * y) / bb[:, None], 0)
    model = b[..., None] * kd[:, None, :]
    psnr, rmse = psnr_rmse(y, model)
    rss = pair_sums((y - model) ** 2)
    se = np.sqrt(rss / max(P - 1, 1) / bb[:, None])
    z = np.zeros((N, 3))
    out = {"kd": kd, "ks": z.copy(), "basis": np.tile([0, 0, 0, 1.0], (N, 1)),
           "sigma": np.ones((N, 2)), "psnr": psnr, "rmse": rmse, "iterations": np.zeros(N),
           "converged": np.ones(N), "valid": valid.astype(float), "model": np.zeros(N),
           "stderr_kd": se, "stderr_ks": z.copy(), "stderr_sigma": np.zeros((N, 2)),
           "stderr_angle": z.copy(), "invalid_reason": reason.astype(float)}
    return out


#: free parameters of each model for C fitted channels
N_PARAMS = {0: lambda C: C, 1: lambda C: 3 + 2 * C, 2: lambda C: 5 + 2 * C}


def bic(rmse, n_values, k):
    """``n ln(RSS/n) + k ln n`` with ``RSS = n rmse^2`` (guard: RSS floored at 1e-300)."""
    rss = np.maximum(np.asarray(rmse, dtype=np.float64) ** 2 * n_values, 1e-300)
    return n_values * np.log(rss / n_values) + k * np.log(n_values)


def select_models(wi, wo, values, aniso, options, holdout=None):
    """Choose per texel among diffuse, isotropic and ``aniso`` (a :func:`fit_pairs` result).

    ``holdout``: the held-out pairs ``(wi, wo, values)`` (N, Q, 3) of :func:`fit_pairs`; they
    play no part in the choice, and ``psnr_holdout`` is that of the chosen model (NaN without them).
    Returns a new params dict (N, ...) whose ``model`` records the choice.
    """
    N, P, _ = np.shape(values)
    C = 1 if options["mode"] == "luminance" else 3
    cands = {0: fit_diffuse(wi, wo, values),
             1: fit_pairs(wi, wo, values, {"basis": aniso["basis"], "sigma": aniso["sigma"]},
                          dict(options, solver="lm"), tie="isotropic"),
             2: aniso}
    if options["model_selection"] == "bic":
        k = [np.full(N, N_PARAMS[m](C), dtype=np.float64) for m in (0, 1, 2)]
        if "terms" in aniso and options["term_scope"] == "texel":
            # the light-transport weights a texel fitted itself are parameters too (the state's
            # weights of term_scope 'sample' are not the texel's)
            bits = np.asarray(aniso["terms"]).astype(np.int64)
            k[2] = k[2] + sum((bits & b) > 0 for b in TERM_BITS.values())
        score = np.stack([bic(cands[m]["rmse"], P * 3, k[m]) for m in (0, 1, 2)], 1)
        choice = np.argmin(score, axis=1)
    elif options["model_selection"] == "psnr_target":
        ok = np.stack([cands[m]["psnr"] >= options["psnr_target"] for m in (0, 1, 2)], 1)
        choice = np.where(ok.any(1), np.argmax(ok, axis=1), 2)
    else:
        raise ValueError(f"option 'model_selection': unknown {options['model_selection']!r}")
    out = {k: np.array(v, copy=True) for k, v in aniso.items()}
    for m in (0, 1):
        sel = (choice == m) & (aniso["valid"] > 0)
        for k in out:
            if k in cands[m]:
                out[k][sel] = cands[m][k][sel]
    out["model"] = np.where(aniso["valid"] > 0, choice, 0).astype(np.float64)
    simpler = choice != 2
    for key in TERM_CHANNELS.values():  # the simpler models are eq. 5 without terms
        if key in out:
            out[key][simpler] = 0.0
    if "terms" in out:
        kept = sum(TERM_BITS.values())
        out["terms"][simpler] = (out["terms"][simpler].astype(np.int64) & ~kept).astype(np.float64)
    out["psnr_holdout"] = (np.full(N, np.nan) if holdout is None
                           else holdout_psnr(*holdout, out, fit_peak(values)))
    return out
