"""The light-transport terms each texel kept: :func:`term_summary` (numbers) and :func:`plot_terms_map`.

A fit with ``terms`` (:mod:`pilefit.terms`, :func:`pilefit.fit.terms_fit.fit_terms`) writes one
channel per term, ``masking`` (``s`` in [0, 1]), ``multiscatter`` (``m`` in [0,
``MULTISCATTER_MAX``]) and ``lobe2`` (``w`` in [0, 1]), and the bit mask ``terms``
(:data:`pilefit.terms.TERM_BITS` 1, 2, 4: the term was kept at the texel;
:data:`pilefit.terms.UNIDENTIFIED_BITS` 8, 16, 32: it was requested but is not identifiable
there). A set without any of them is eq. 5 alone and has no terms map (:func:`term_summary`
returns None). Without the ``terms`` channel (a set written by hand, or blended) a term counts
as kept where its value is above 0, and nothing is known about identifiability.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pilefit.terms import TERM_BITS, TERM_CHANNELS, TERM_MAX, TERM_NAMES, TERM_WORDS, TERMS_MAX, UNIDENTIFIED_BITS
from .scales import robust_range
from ._common import _figure, _named, _save

__all__ = ["TERM_COMBINATIONS", "COUNT_COLOURS", "TERM_LABELS", "UNIDENTIFIED_BITS", "term_summary",
           "plot_terms_map"]

#: How the figures and tables name each term: (symbol of its weight, what the weight is, why a
#: texel cannot identify it), from :data:`pilefit.terms.TERM_WORDS`.
TERM_LABELS = {t: (sym, f"{sym}: {what}", why) for t, (sym, _, what, why) in TERM_WORDS.items()}


def _combinations():
    """(code, key, label) of every combination of kept terms; code = the kept bits (0 .. 2^n - 1)."""
    out = []
    for code in range(1 << len(TERM_NAMES)):
        names = [t for t in TERM_NAMES if code & TERM_BITS[t]]
        out.append((code, "+".join(names) if names else "eq5", " + ".join(names) if names else "eq. 5 only"))
    return tuple(out)


#: Every combination of kept terms, index = the kept bits: (code, key of the shares, label).
TERM_COMBINATIONS = _combinations()

#: Colour of the number of terms a texel kept (0 .. 3): a light-to-dark ramp of one hue family
#: (ordered by lightness, so it reads without colour vision and in greyscale); no data is grey.
COUNT_COLOURS = ("#efe6cf", "#f4a259", "#c0392b", "#4a0d0d")

#: Below this many texels that kept a term its colour range ends at the largest value (else
#: at the 99th percentile).
_FEW_KEPT = 100

_NO_DATA = "#9a9a9a"
_NOT_KEPT = "#f4f4f4"
_HATCH = "////"


def _channel(params, key, shape, lo, hi, where):
    """``params[key]`` (float64, shape ``shape``), checked finite and in [lo, hi]."""
    a = np.asarray(params[key], dtype=np.float64)
    if a.shape != tuple(shape):
        raise ValueError(f"{where}: {key!r} must hold one value per texel, shape {tuple(shape)}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: {key!r} contains NaN or Inf")
    if np.any((a < lo) | (a > hi)):
        raise ValueError(f"{where}: {key!r} lies outside [{lo:g}, {hi:g}] in {int(np.sum((a < lo) | (a > hi)))} texels")
    return a


def _bits(params, shape, where):
    """The ``terms`` channel as int64 bit masks, checked whole numbers in 0 .. TERMS_MAX."""
    bits = _channel(params, "terms", shape, 0, TERMS_MAX, where)
    if np.any(bits != np.round(bits)):
        raise ValueError(f"{where}: 'terms' is not a whole-number bit mask (0..{TERMS_MAX})")
    return bits.astype(np.int64)


def term_summary(params, where="params"):
    """Which light-transport terms each texel kept, and the shares and medians of the page.

    Parameters
    ----------
    params : dict with any of ``masking``, ``multiscatter``, ``lobe2``, ``terms`` (same shape,
        e.g. (H, W)), optionally ``valid`` (texels with ``valid <= 0.5`` have no data)
    where : str, named in errors

    Returns
    -------
    None when the set has none of these channels (eq. 5 alone), else a dict:
    ``category`` (shape of the channels; int: -1 no data, else the kept bits 0..7 = index of
    :data:`TERM_COMBINATIONS`); ``count`` (int: -1 no data, else the number of kept terms);
    ``kept``, ``unidentified`` ({term: bool array}); ``values`` ({term: float array}, 0 where
    the channel is absent); ``has_bits`` (the ``terms`` channel is present); ``texels``;
    ``shares`` (of all texels: one per combination under its key of :data:`TERM_COMBINATIONS`
    (``eq5``, ``masking``, ..., ``masking+multiscatter+lobe2``), ``count_0`` .. ``count_3``,
    ``no_data``, ``<term>_kept`` (with or without the others) and ``<term>_unidentified``);
    ``medians`` and ``p5``, ``p95`` ({term: over the texels that kept it; NaN where none did}).

    Raises ValueError (naming ``where`` and the channel) for a shape mismatch, a non-finite
    value, a value out of range or a ``terms`` value that is not a whole number in 0..63.
    """
    present = [k for k in ("terms",) + tuple(TERM_CHANNELS.values()) if k in params]
    if not present:  # eq. 5 alone
        return None
    shape = np.shape(params[present[0]])
    values = {t: (_channel(params, TERM_CHANNELS[t], shape, 0.0, TERM_MAX[t], where) if TERM_CHANNELS[t] in params
                  else np.zeros(shape)) for t in TERM_NAMES}
    has_bits = "terms" in params
    if has_bits:
        bits = _bits(params, shape, where)
        kept = {t: (bits & TERM_BITS[t]) > 0 for t in TERM_NAMES}
        unidentified = {t: (bits & UNIDENTIFIED_BITS[t]) > 0 for t in TERM_NAMES}
    else:
        kept = {t: values[t] > 0 for t in TERM_NAMES}
        unidentified = {t: np.zeros(shape, dtype=bool) for t in TERM_NAMES}
    category = np.zeros(shape, dtype=np.int64)
    for t in TERM_NAMES:
        category |= np.where(kept[t], TERM_BITS[t], 0)
    count = np.sum([kept[t] for t in TERM_NAMES], axis=0).astype(np.int64)
    if "valid" in params:
        valid = np.asarray(params["valid"], dtype=np.float64)
        if valid.shape != tuple(shape):
            raise ValueError(f"{where}: 'valid' has shape {valid.shape}, the term channels {tuple(shape)}")
        category = np.where(valid > 0.5, category, -1)
        count = np.where(valid > 0.5, count, -1)
    n = int(np.prod(shape))
    if n == 0:
        raise ValueError(f"{where}: the term channels are empty")
    shares = {key: float(np.sum(category == code)) / n for code, key, _ in TERM_COMBINATIONS}
    shares.update({f"count_{k}": float(np.sum(count == k)) / n for k in range(len(TERM_NAMES) + 1)})
    shares["no_data"] = float(np.sum(category < 0)) / n
    for t in TERM_NAMES:
        shares[f"{t}_kept"] = float(np.sum(kept[t])) / n
        shares[f"{t}_unidentified"] = float(np.sum(unidentified[t])) / n

    def stat(t, q):
        v = values[t][kept[t]]
        return float(np.percentile(v, q)) if v.size else float("nan")

    return {"category": category, "count": count, "kept": kept, "unidentified": unidentified, "values": values,
            "has_bits": has_bits, "texels": n, "shares": shares,
            "medians": {t: stat(t, 50) for t in TERM_NAMES}, "p5": {t: stat(t, 5) for t in TERM_NAMES},
            "p95": {t: stat(t, 95) for t in TERM_NAMES}}


def _runs(mask):
    """(row, first column, length) of the horizontal runs of True in a 2-D mask."""
    out = []
    for i, row in enumerate(np.asarray(mask, dtype=bool)):
        d = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
        for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
            out.append((i, int(a), int(b - a)))
    return out


def _hatch(ax, mask, pattern):
    """Hatch the texels of ``mask`` (image coordinates: texel (i, j) centred on (j, i))."""
    # deferred: matplotlib (~0.3 s to import) only when a figure is drawn
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    rects = [Rectangle((j - 0.5, i - 0.5), w, 1.0) for i, j, w in _runs(mask)]
    if rects:
        ax.add_collection(PatchCollection(rects, facecolor="none", edgecolor="black", linewidth=0.0,
                                          hatch=pattern))


def _pct(x):
    return f"{100 * x:.1f}%"


def _bare(ax, H, W):
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])


def _combination_lines(shares, per_line=2):
    """The combinations that occur, largest share first, ``per_line`` to a line of text."""
    items = sorted(((shares[key], label) for _, key, label in TERM_COMBINATIONS if shares[key] > 0), reverse=True)
    parts = [f"{label} {_pct(v)}" for v, label in items]
    return "\n".join("; ".join(parts[i:i + per_line]) for i in range(0, len(parts), per_line)) or "no texel with data"


def _count_panel(ax, ts, H, W):
    """Top left: how many terms each texel kept (0 .. 3; grey no data) and the combinations' shares."""
    # deferred: matplotlib (~0.3 s to import) only when a figure is drawn
    from matplotlib.colors import to_rgba

    sh = ts["shares"]
    count = ts["count"]
    rgba = np.zeros((H, W, 4))
    for k, c in enumerate(COUNT_COLOURS):
        rgba[count == k] = to_rgba(c)
    rgba[count < 0] = to_rgba(_NO_DATA)
    ax.imshow(rgba, interpolation="nearest")
    _bare(ax, H, W)
    kept_any = 1.0 - sh["count_0"] - sh["no_data"]
    ax.set_title(f"number of terms kept per texel\n{_pct(kept_any)} of texels keep at least one", fontsize=9)
    ax.set_xlabel("share of all texels per combination:\n" + _combination_lines(sh), fontsize=7.5)


def _term_panel(fig, ax, ts, t, H, W):
    """One term: its weight where kept (viridis; light grey not kept; grey no data), hatched where
    it was requested but is not identifiable."""
    # deferred: matplotlib (~0.3 s to import) only when a figure is drawn
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    sym, label, why = TERM_LABELS.get(t, (t, t, "not identifiable"))
    top = TERM_MAX[t]
    sh = ts["shares"]
    keep = ts["kept"][t]
    v = ts["values"][t]
    nodata = ts["count"] < 0
    _bare(ax, H, W)
    lines = []
    if keep.any():
        # a percentile of a few values would clamp real texels: the largest value below
        # _FEW_KEPT kept texels
        few = int(keep.sum()) < _FEW_KEPT
        lo, hi, _, _ = robust_range(v[keep], 1, 100 if few else 99, zero=True)
        hi = min(hi, top) if hi > 0 else top
        n_hi = int(np.sum(v[keep] > hi))
        cm = colormaps["viridis"].with_extremes(bad=_NOT_KEPT)
        im = ax.imshow(np.clip(np.where(keep, v, np.nan), lo, hi), cmap=cm, vmin=lo, vmax=hi,
                       interpolation="nearest")
        ax.set_title(f"{t} ({sym}), kept at {_pct(sh[f'{t}_kept'])} of texels\nmedian {ts['medians'][t]:.3g}, "
                     f"5th-95th pct {ts['p5'][t]:.3g} to {ts['p95'][t]:.3g}", fontsize=9)
        cb = fig.colorbar(im, ax=ax, shrink=0.8)
        cb.set_label(label, fontsize=8)
        lines.append(f"colour range 0 to the {'largest' if few else '99th pct of the'} kept value{'' if few else 's'}")
        if n_hi:
            lines.append(f"{n_hi} of the {int(keep.sum())} kept values above the range (clamped)")
    else:
        ax.imshow(np.ones((H, W)), cmap=ListedColormap([_NOT_KEPT]), vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(f"{t} ({sym}): kept at no texel", fontsize=9)
        ax.text(0.5, 0.5, f"no texel kept {t}", ha="center", va="center", transform=ax.transAxes, fontsize=9,
                bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8})
    if nodata.any():  # grey over the value map: these texels have no fit
        ax.imshow(np.where(nodata, 1.0, np.nan), cmap=ListedColormap([_NO_DATA]), vmin=0, vmax=1,
                  interpolation="nearest")
    unid = ts["unidentified"][t]
    _hatch(ax, unid, _HATCH)
    if ts["has_bits"]:
        lines.append(f"light grey: not kept; {_HATCH}: requested, not identifiable")
        lines.append(f"({why}) at {_pct(sh[f'{t}_unidentified'])} of texels")
    else:
        lines.append("light grey: not kept (no 'terms' channel:\nkept = value above 0, identifiability unknown)")
    ax.set_xlabel("\n".join(lines), fontsize=7.5)


def plot_terms_map(params, path, requested=None, selection=None, state=None):
    """Map of the light-transport terms each texel kept, and of their weights: a 2 x 2 figure.

    Top left: how many terms each texel kept (0 to 3, a light-to-dark ramp; grey: no data), with
    the share of all texels of each combination of terms under it. The other three panels, one
    per term (masking ``s``, multiscatter ``m``, lobe2 ``w``): the weight on the texels that kept
    the term (viridis; light grey where not kept), hatched ``////`` where the term was requested
    but is not identifiable at the texel (masking: too few grazing pairs; multiscatter and lobe2:
    no specular albedo), colour range 0 to the 99th percentile of the kept values (values beyond
    clamped and counted; to their maximum where fewer than 100 texels kept the term), median and
    5th-95th percentile in the title. One panel per term keeps one colour scale and one hatch per
    panel where eight combinations and three hatches on one map would not read. Row 0 at the
    top, x to the right.

    Parameters
    ----------
    params : dict with (H, W) ``masking``, ``multiscatter``, ``lobe2``, ``terms`` (any of them;
        see :func:`term_summary`), optionally ``valid``
    path : output PNG (written atomically)
    requested, selection : str, optional -- the fit options ``terms`` and ``term_selection``,
        stated in the title

    Returns the PNG path. ValueError when the set has no term channel (eq. 5 alone) or a
    channel is bad (:func:`term_summary`).
    """
    # deferred: matplotlib (~0.3 s to import) only when a figure is drawn
    from matplotlib.patches import Patch

    ts = term_summary(params)
    if ts is None:
        raise ValueError("params: no light-transport term channel (masking, multiscatter, lobe2, terms): "
                         "the fit is eq. 5 alone and has no terms map")
    cat = ts["category"]
    if cat.ndim != 2:
        raise ValueError(f"params: the term channels must have shape (H, W), got {cat.shape}")
    H, W = cat.shape
    sh = ts["shares"]
    ncols = 2
    nrows = (len(TERM_NAMES) + 1 + ncols - 1) // ncols
    fig, axes = _figure(ncols, nrows, size=4.6, height=4.9 * nrows + 0.9)
    fig.get_layout_engine().set(wspace=0.06, h_pad=0.12)
    head = "light-transport terms per texel"
    if requested is not None or selection is not None:
        head += (f" (requested: {requested if requested is not None else '?'}, "
                 f"selection: {selection if selection is not None else '?'})")
    fig.suptitle(f"{_named(state, head)}\n{H} x {W} texels, x right, y up (row 0 at the top)", fontsize=10)
    flat = axes.ravel()
    _count_panel(flat[0], ts, H, W)
    for ax, t in zip(flat[1:], TERM_NAMES):
        _term_panel(fig, ax, ts, t, H, W)
    for ax in flat[1 + len(TERM_NAMES):]:
        ax.set_axis_off()
    handles = [Patch(facecolor=c, edgecolor="k", linewidth=0.5,
                     label=f"{k} term{'s' if k != 1 else ''}{' (eq. 5 only)' if k == 0 else ''}: {_pct(sh[f'count_{k}'])}")
               for k, c in enumerate(COUNT_COLOURS[:len(TERM_NAMES) + 1])]
    if sh["no_data"] > 0:
        handles.append(Patch(facecolor=_NO_DATA, edgecolor="k", linewidth=0.5, label=f"no data: {_pct(sh['no_data'])}"))
    handles.append(Patch(facecolor=_NOT_KEPT, edgecolor="k", linewidth=0.5, label="term panels: term not kept"))
    if ts["has_bits"]:
        handles.append(Patch(facecolor=_NOT_KEPT, edgecolor="k", linewidth=0.5, hatch=_HATCH,
                             label="term panels: requested but not identifiable"))
    fig.legend(handles=handles, loc="outside lower center", ncols=4, fontsize=8, frameon=False,
               title="top left: number of terms kept, share of all texels; grey and hatching as in every panel",
               title_fontsize=8.5)
    return _save(fig, Path(path))
