"""Robust colour and histogram scales of the diagnostic figures (pure functions of the data).

A figure whose colour or bin range is set by a few extreme texels shows nothing, so ranges come
from percentiles, values outside them are clamped and counted, and data spanning several
decades get a logarithmic scale.
"""

from __future__ import annotations

import numpy as np

__all__ = ["robust_range", "choose_scale", "histogram_bins", "outside_note"]


def _finite(x):
    x = np.asarray(x, dtype=np.float64).ravel()
    return x[np.isfinite(x)]


def robust_range(x, lo_pct=1.0, hi_pct=99.0, least=None, zero=False):
    """Colour range of ``x`` from its percentiles, so that a few extreme texels do not set it.

    Parameters
    ----------
    x : array_like
        Values; NaN and Inf are ignored.
    lo_pct, hi_pct : float
        Percentiles of the finite values giving the range, 0 <= lo_pct < hi_pct <= 100.
    least : float, optional
        Smallest width ``hi - lo`` (e.g. 1 degree for an angle error, so that the rounding noise
        of a perfect fit shows as the bottom colour instead of being stretched).
    zero : bool
        Start the range at 0 (errors, counts).

    Returns
    -------
    (lo, hi, n_below, n_above) : floats and ints; ``hi > lo`` always (guard: a constant or
    empty input gives ``(v, v + 1)`` or ``(0, 1)``); ``n_below`` / ``n_above`` count the finite
    values outside, which a figure clamps to the end colours and should state.
    """
    if not 0.0 <= lo_pct < hi_pct <= 100.0:
        raise ValueError(f"percentiles must satisfy 0 <= lo < hi <= 100, got {lo_pct}, {hi_pct}")
    v = _finite(x)
    if v.size == 0:
        return 0.0, 1.0, 0, 0
    lo, hi = (float(p) for p in np.percentile(v, [lo_pct, hi_pct]))
    if zero:
        lo = 0.0
    if least is not None and hi - lo < least:
        hi = lo + float(least)
    if not hi > lo:
        hi = lo + (abs(lo) if lo != 0 else 1.0)
    return lo, hi, int(np.sum(v < lo)), int(np.sum(v > hi))


def choose_scale(x, decades=2.0, lo_pct=1.0, hi_pct=99.0, max_nonpositive=0.05):
    """"log" if the positive values of ``x`` span more than ``decades`` decades between their
    ``lo_pct`` and ``hi_pct`` percentiles, else "linear".

    Non-finite values are ignored; zeros and negative values cannot be drawn on a log scale, so
    more than ``max_nonpositive`` of them (share of the finite values) forces "linear".
    """
    v = _finite(x)
    if v.size == 0:
        return "linear"
    pos = v[v > 0]
    if pos.size == 0 or (v.size - pos.size) > max_nonpositive * v.size:
        return "linear"
    lo, hi = np.percentile(pos, [lo_pct, hi_pct])
    return "log" if hi > lo * 10.0 ** decades else "linear"


def histogram_bins(x, bins=50, log=None, lo_pct=1.0, hi_pct=99.0, spread=2.0):
    """Bin edges covering the bulk of ``x``, with far outliers counted, not spread.

    One texel at a bound (e.g. a sigma of 1e-3 giving an anisotropy of 1e3) would otherwise
    stretch a linear range so far that every other value falls into one bar. The bins span the
    full range of the values unless it is more than ``spread`` times wider (on a log scale: in
    log units) than the ``lo_pct``-``hi_pct`` percentile range; then they span that percentile
    range widened by half its width on each side (within the data) and the values beyond are
    counted (a figure piles them into the end bins and says so).

    Parameters
    ----------
    x : array_like (finite values are used)
    bins : int, number of bins
    log : bool or None
        Logarithmic bins; None: :func:`choose_scale` decides.
    lo_pct, hi_pct : float, the percentile range used when outliers stretch the full range
    spread : float, how much wider than the percentile range the full range may be

    Returns
    -------
    (edges, n_below, n_above, log) : edges (bins + 1,) increasing; counts of finite values
    below the first edge (on a log scale including the values <= 0) and above the last; whether
    the bins are logarithmic.
    """
    v = _finite(x)
    if log is None:
        log = choose_scale(v) == "log"
    n_nonpos = 0
    if log:
        n_nonpos = int(np.sum(v <= 0))
        v = v[v > 0]
    if v.size == 0:
        return np.linspace(0.0, 1.0, bins + 1), n_nonpos, 0, bool(log)
    u = np.log10(v) if log else v
    lo, hi = float(u.min()), float(u.max())
    plo, phi = (float(p) for p in np.percentile(u, [lo_pct, hi_pct]))
    if hi - lo > spread * (phi - plo):
        # far outliers: the percentile range widened by half its width on each side (within
        # the data), so only the values far from the bulk end up outside
        pad = 0.5 * (phi - plo)
        lo, hi = max(lo, plo - pad), min(hi, phi + pad)
    if not hi > lo:  # constant data: one range around the value
        lo, hi = (lo - 0.2, lo + 0.2) if log else (lo - 0.5, lo + 0.5)
    edges = np.linspace(lo, hi, bins + 1)
    if log:
        edges = 10.0 ** edges
    return edges, int(np.sum(v < edges[0])) + n_nonpos, int(np.sum(v > edges[-1])), bool(log)


def outside_note(n_below, n_above, total, unit=""):
    """Text such as "3 texels above the colour range" for a title ('' when none is outside)."""
    parts = []
    if n_below:
        parts.append(f"{n_below} below")
    if n_above:
        parts.append(f"{n_above} above")
    if not parts:
        return ""
    share = 100.0 * (n_below + n_above) / max(total, 1)
    return f"{' and '.join(parts)} the range ({share:.1f}% of texels, clamped)"
