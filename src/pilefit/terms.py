"""Terms beyond eq. 5: grazing masking-shadowing, a multiple-scattering fill, a second lobe.

The paper's model (eq. 5) is single scattering from an unoccluded microflake layer with one
lobe. A real pile also shadows and masks itself at grazing angles, scatters light more than
once among its fibres, and may reflect through a second, broader lobe. pilefit can add three
optional, per-texel terms:

``masking`` (``s``, in [0, 1])
    ``g(mu) = 1 - s exp(-mu / MASKING_MU0)`` with ``mu = max(cos, 0)``: 1 at the normal,
    ``1 - s`` at the horizon; it multiplies the whole of eq. 5 once for the light and once
    for the view, ``g(cos_i) g(cos_o)``.
``multiscatter`` (``m``, in [0, MULTISCATTER_MAX])
    a smooth fill proportional to the specular albedo, ``m ks (1 + wi . wo) / (2 pi)``
    (forward-leaning, energy ``m ks`` over the hemisphere pair), added after the masking.
``lobe2`` (``w``, in [0, 1])
    a second specular lobe with the same basis and the broader standard deviations
    ``sigma ** LOBE2_EXPONENT`` per axis (half-way to the isotropic distribution in
    ``log sigma``, :func:`lobe2_sigma`); the specular part of eq. 5 becomes the mixture
    ``ks ((1 - w) D-term(sigma) + w D-term(sigma2))``, so the specular albedo stays ``ks``.
    As ``kd / pi`` is common to both, eq. 5 with the second lobe is
    ``(1 - w) f_eq5(sigma) + w f_eq5(sigma2)`` (:func:`mix_lobes`).

So the BRDF with terms is::

    f = g(cos_i) g(cos_o) (ks ((1 - w) D(sigma) + w D(sigma2)) + kd / pi) + m ks (1 + wi . wo) / (2 pi)

and with ``s = m = w = 0`` it is eq. 5 exactly (the texture channels ``masking``,
``multiscatter`` and ``lobe2`` absent mean 0). The ``terms`` channel records which terms the fit kept per
texel (:data:`TERM_BITS`, a bit mask; 0: eq. 5). Everything that evaluates the material
(the fit's PSNR, the renderers, the viewer, the exports) uses these functions or their
compiled twins in :mod:`pilefit.kernels`.

Degenerate cases: directions below the horizon give ``f = 0`` (as eq. 5); ``s``, ``m`` and
``w`` are clipped to their ranges by the functions that take them; ``sigma2`` is finite and
positive for every positive ``sigma`` (``sigma = 1``, the isotropic lobe, maps to itself).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MASKING_MU0", "MULTISCATTER_MAX", "LOBE2_EXPONENT", "TERM_BITS", "TERM_NAMES", "TERM_CHANNELS",
           "masking_factor", "multiscatter_lobe", "lobe2_sigma", "mix_lobes", "apply_terms", "terms_of",
           "parse_terms", "has_terms", "TERM_MAX", "TERM_WORDS", "UNIDENTIFIED_BITS", "TERMS_MAX", "term_shares",
           "describe_terms"]

#: Width of the grazing fall-off of :func:`masking_factor` in ``cos theta``: at
#: ``cos theta = 0.15`` (81.4 deg from the normal) the loss is ``s / e``, at the lowest ring of
#: the Bonn dome (75 deg) ``0.18 s``, at 60 deg ``0.036 s``.
MASKING_MU0 = 0.15

#: Upper bound of the multiple-scattering weight ``m`` (a fill of at most this many times
#: the single-scattering albedo: beyond it the term is no longer a fill).
MULTISCATTER_MAX = 1.0

#: Exponent of the second lobe's standard deviations, ``sigma2 = sigma ** LOBE2_EXPONENT``
#: per axis: 0.5 puts it half-way between the first lobe and the isotropic sphere
#: (``sigma = 1``) in ``log sigma`` (e.g. 0.09 -> 0.3, 0.25 -> 0.5; a fibre-like 4 -> 2).
LOBE2_EXPONENT = 0.5

#: Bit of each term in the ``terms`` channel.
TERM_BITS = {"masking": 1, "multiscatter": 2, "lobe2": 4}

#: The terms, in bit order.
TERM_NAMES = tuple(TERM_BITS)

#: Texture channel of each term's parameter.
TERM_CHANNELS = {"masking": "masking", "multiscatter": "multiscatter", "lobe2": "lobe2"}

#: Upper bound of each term's parameter (the lower bound is 0).
TERM_MAX = {"masking": 1.0, "multiscatter": MULTISCATTER_MAX, "lobe2": 1.0}

#: How reports, figures and exports name each term: ``(symbol of its weight, name, what the
#: weight is, why a texel cannot identify it)``.
TERM_WORDS = {
    "masking": ("s", "masking-shadowing", "loss of the masking factor g at the horizon", "too few grazing pairs"),
    "multiscatter": ("m", "multiple-scattering fill", "weight of the fill (times ks)", "no specular albedo"),
    "lobe2": ("w", "second specular lobe", "weight of the second specular lobe",
              "no specular albedo, or an isotropic lobe"),
}


def parse_terms(value):
    """A ``terms`` option (``'none'``, ``'all'``, or names joined by ``+`` or ``,``) -> tuple of names.

    Raises ValueError naming the unknown term.
    """
    text = str(value).strip().lower()
    if text in ("", "none"):
        return ()
    if text == "all":
        return TERM_NAMES
    names = [t.strip() for t in text.replace(",", "+").split("+") if t.strip()]
    for t in names:
        if t not in TERM_BITS:
            raise ValueError(f"unknown light-transport term {t!r}; known: {', '.join(TERM_NAMES)}, 'all', 'none'")
    return tuple(t for t in TERM_NAMES if t in names)  # canonical order, no repeats


def masking_factor(mu, s):
    """``g(mu) = 1 - s exp(-max(mu, 0) / MASKING_MU0)``, broadcast; ``s`` clipped to [0, 1]."""
    mu = np.maximum(np.asarray(mu, dtype=np.float64), 0.0)
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    return 1.0 - s * np.exp(-mu / MASKING_MU0)


def multiscatter_lobe(wi, wo):
    """``(1 + wi . wo) / (2 pi)`` (..., ) of unit directions (..., 3); 0 below either horizon."""
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    return np.where(above, (1.0 + np.sum(wi * wo, axis=-1)) / (2 * np.pi), 0.0)


def lobe2_sigma(sigma):
    """The second lobe's standard deviations ``sigma ** LOBE2_EXPONENT`` (..., 2), broadcast.

    Guard: ``sigma`` is floored at the smallest positive float64 (a 0 would give 0).
    """
    return np.power(np.maximum(np.asarray(sigma, dtype=np.float64), np.finfo(np.float64).tiny), LOBE2_EXPONENT)


def mix_lobes(f1, f2, w):
    """Eq. 5 with the second lobe from eq. 5 at ``sigma`` (``f1``) and at ``lobe2_sigma(sigma)`` (``f2``).

    ``(1 - w) f1 + w f2`` (..., C), ``w`` (...) clipped to [0, 1]; ``w = 0`` returns ``f1``'s
    values bit for bit (``1 f1 + 0 f2``, ``f2`` finite).
    """
    w = np.clip(np.asarray(w, dtype=np.float64), 0.0, 1.0)[..., None]
    return (1.0 - w) * np.asarray(f1, dtype=np.float64) + w * np.asarray(f2, dtype=np.float64)


def has_terms(params):
    """True where a params dict carries any light-transport channel (``masking``, ``multiscatter``, ``lobe2``)."""
    return any(c in params for c in TERM_CHANNELS.values())


def terms_of(params):
    """``(s, m, w)`` per texel from a params dict: the ``masking``, ``multiscatter`` and
    ``lobe2`` channels, 0 where absent, clipped to their ranges.

    Returns None when the set has none of them (eq. 5 alone: callers skip the terms).
    """
    if not has_terms(params):
        return None
    ref = np.asarray(params["kd"])[..., 0]
    out = []
    for t in TERM_NAMES:
        v = np.broadcast_to(np.asarray(params.get(TERM_CHANNELS[t], 0.0), dtype=np.float64), ref.shape)
        out.append(np.clip(v, 0.0, TERM_MAX[t]))
    return tuple(out)


def apply_terms(f, wi, wo, ks, s, m):
    """The BRDF with terms from eq. 5's value ``f`` (..., C).

    Parameters
    ----------
    f : ndarray (..., C)   eq. 5 (``ks D-term + kd / pi``; 0 below the horizon)
    wi, wo : ndarray (..., 3)   unit directions
    ks : ndarray (..., C)   specular albedo (broadcast against ``f``)
    s, m : ndarray (...)   masking and multiple-scattering weights (broadcast)

    Returns
    -------
    ndarray (..., C): ``g(cos_i) g(cos_o) f + m ks (1 + wi . wo) / (2 pi)`` (0 below the horizon).
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    m = np.clip(np.asarray(m, dtype=np.float64), 0.0, MULTISCATTER_MAX)
    g = masking_factor(wi[..., 2], s) * masking_factor(wo[..., 2], s)
    return g[..., None] * f + (m * multiscatter_lobe(wi, wo))[..., None] * np.asarray(ks, dtype=np.float64)


#: Bit of the ``terms`` channel saying a requested term was not identifiable at the texel.
UNIDENTIFIED_BITS = {t: b << len(TERM_BITS) for t, b in TERM_BITS.items()}  # 8, 16, 32

#: Largest value of the ``terms`` channel (every bit set).
TERMS_MAX = (1 << (2 * len(TERM_BITS))) - 1


def term_shares(terms, valid=None):
    """Shares of texels that kept each term, and that could not identify it.

    Parameters
    ----------
    terms : array_like   the ``terms`` channel (bit masks, any shape)
    valid : array_like or None   the ``valid`` channel (same shape); shares are over valid texels

    Returns
    -------
    dict ``{name: (kept, unidentified)}`` of fractions in [0, 1] (NaN without valid texels).
    """
    bits = np.nan_to_num(np.asarray(terms, dtype=np.float64)).astype(np.int64)
    ok = np.ones(bits.shape, bool) if valid is None else np.asarray(valid) > 0
    n = int(ok.sum())
    out = {}
    for name in TERM_NAMES:
        if n == 0:
            out[name] = (float("nan"), float("nan"))
            continue
        kept = float(((bits & TERM_BITS[name]) > 0)[ok].mean())
        unid = float(((bits & UNIDENTIFIED_BITS[name]) > 0)[ok].mean())
        out[name] = (kept, unid)
    return out


def describe_terms(terms, valid=None):
    """One line for logs: ``'terms kept: masking 97.1 %, multiscatter 100.0 % (not identifiable: ...)'``."""
    shares = term_shares(terms, valid)
    kept = ", ".join(f"{k} {100 * v[0]:.1f} %" for k, v in shares.items())
    unid = [f"{k} {100 * v[1]:.1f} %" for k, v in shares.items() if v[1] > 0]
    return f"terms kept: {kept} of valid texels" + (f" (not identifiable: {', '.join(unid)})" if unid else "")
