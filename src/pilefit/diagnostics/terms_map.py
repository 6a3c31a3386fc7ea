"""The light-transport terms each texel kept: :func:`term_summary` (numbers) and :func:`plot_terms_map`.

A fit with ``terms`` (:mod:`pilefit.terms`, :func:`pilefit.fit.terms_fit.fit_terms`) writes
three channels: ``masking`` (``s`` in [0, 1]), ``multiscatter`` (``m`` in [0,
``MULTISCATTER_MAX``]) and the bit mask ``terms`` (1: masking kept, 2: multiscatter kept, 4:
masking requested but not identifiable at the texel, 8: the same for multiscatter). A set
without any of them is eq. 5 alone and has no terms map (:func:`term_summary` returns None).
Without the ``terms`` channel (a set written by hand, or blended) a term counts as kept where
its value is above 0, and nothing is known about identifiability.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pilefit.terms import MULTISCATTER_MAX, TERM_BITS
from .scales import robust_range
from ._common import _figure, _save

__all__ = ["TERM_CATEGORIES", "UNIDENTIFIED_BITS", "term_summary", "plot_terms_map"]

#: The ``terms`` channel's bits saying a requested term was not identifiable at the texel
#: (the values of :data:`pilefit.fit.terms_fit.UNIDENTIFIED_BITS`; repeated here so that the
#: figures do not import the fitter).
UNIDENTIFIED_BITS = {"masking": 4, "multiscatter": 8}

#: Category of a texel (the kept bits, 0..3): (key, legend label, colour). Colours of the
#: Okabe-Ito palette (distinct for colour-blind readers); no-data texels are grey.
TERM_CATEGORIES = (
    ("eq5", "eq. 5 only", "#efe6cf"),
    ("masking", "masking", "#e69f00"),
    ("multiscatter", "multiscatter", "#0072b2"),
    ("both", "masking + multiscatter", "#cc79a7"),
)

#: Below this many texels that kept a term its colour range ends at the largest value (else
#: at the 99th percentile).
_FEW_KEPT = 100

_NO_DATA = "#9a9a9a"
_NOT_KEPT = "#f4f4f4"
_HATCH = {"masking": "////", "multiscatter": "\\\\\\\\"}
_VALUE = {"masking": ("masking s", "s: loss of the masking factor g at the horizon", 1.0),
          "multiscatter": ("multiple scattering m", "m: weight of the fill (times ks)", MULTISCATTER_MAX)}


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


def term_summary(params, where="params"):
    """Which light-transport terms each texel kept, and the shares and medians of the page.

    Parameters
    ----------
    params : dict with any of ``masking``, ``multiscatter``, ``terms`` (same shape, e.g. (H, W)),
        optionally ``valid`` (texels with ``valid <= 0.5`` have no data)
    where : str, named in errors

    Returns
    -------
    None when the set has none of the three channels (eq. 5 alone), else a dict:
    ``category`` (shape of the channels; int: -1 no data, else the kept bits 0..3 = index of
    :data:`TERM_CATEGORIES`); ``kept``, ``unidentified`` ({term: bool array}); ``values``
    ({term: float array}, 0 where absent); ``has_bits`` (the ``terms`` channel is present);
    ``texels``; ``shares`` (of all texels: ``eq5``, ``masking``, ``multiscatter``, ``both``
    (the categories), ``no_data``, ``masking_kept``, ``multiscatter_kept`` (with or without the
    other term), ``masking_unidentified``, ``multiscatter_unidentified``); ``medians`` and
    ``p5``, ``p95`` ({term: over the texels that kept it; NaN where none did}).

    Raises ValueError (naming ``where`` and the channel) for a shape mismatch, a non-finite
    value, a value out of range or a ``terms`` value that is not a whole number in 0..15.
    """
    present = [k for k in ("terms", "masking", "multiscatter") if k in params]
    if not present:
        return None
    shape = np.shape(params[present[0]])
    values = {}
    for term, (_, _, top) in _VALUE.items():
        values[term] = (_channel(params, term, shape, 0.0, top, where) if term in params
                        else np.zeros(shape))
    has_bits = "terms" in params
    if has_bits:
        bits = _channel(params, "terms", shape, 0, 15, where)
        if np.any(bits != np.round(bits)):
            raise ValueError(f"{where}: 'terms' is not a whole-number bit mask (0..15)")
        bits = bits.astype(np.int64)
        kept = {t: (bits & TERM_BITS[t]) > 0 for t in TERM_BITS}
        unidentified = {t: (bits & UNIDENTIFIED_BITS[t]) > 0 for t in TERM_BITS}
    else:
        kept = {t: values[t] > 0 for t in TERM_BITS}
        unidentified = {t: np.zeros(shape, dtype=bool) for t in TERM_BITS}
    category = kept["masking"] * TERM_BITS["masking"] + kept["multiscatter"] * TERM_BITS["multiscatter"]
    category = np.asarray(category, dtype=np.int64)
    if "valid" in params:
        valid = np.asarray(params["valid"], dtype=np.float64)
        if valid.shape != tuple(shape):
            raise ValueError(f"{where}: 'valid' has shape {valid.shape}, the term channels {tuple(shape)}")
        category = np.where(valid > 0.5, category, -1)
    n = int(np.prod(shape))
    if n == 0:
        raise ValueError(f"{where}: the term channels are empty")
    shares = {key: float(np.sum(category == code)) / n for code, (key, _, _) in enumerate(TERM_CATEGORIES)}
    shares["no_data"] = float(np.sum(category < 0)) / n
    for t in TERM_BITS:
        shares[f"{t}_kept"] = float(np.sum(kept[t])) / n
        shares[f"{t}_unidentified"] = float(np.sum(unidentified[t])) / n

    def stat(t, q):
        v = values[t][kept[t]]
        return float(np.percentile(v, q)) if v.size else float("nan")

    return {"category": category, "kept": kept, "unidentified": unidentified, "values": values,
            "has_bits": has_bits, "texels": n, "shares": shares,
            "medians": {t: stat(t, 50) for t in TERM_BITS}, "p5": {t: stat(t, 5) for t in TERM_BITS},
            "p95": {t: stat(t, 95) for t in TERM_BITS}}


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
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    rects = [Rectangle((j - 0.5, i - 0.5), w, 1.0) for i, j, w in _runs(mask)]
    if rects:
        ax.add_collection(PatchCollection(rects, facecolor="none", edgecolor="black", linewidth=0.0,
                                          hatch=pattern))


def _pct(x):
    return f"{100 * x:.1f}%"


def plot_terms_map(params, path, requested=None, selection=None):
    """Map of the light-transport terms each texel kept, and maps of their values.

    Left: the kept terms per texel in four categorical colours (eq. 5 only, masking,
    multiscatter, both; grey: no data), hatched where a requested term was not identifiable
    (``////`` masking: too few grazing pairs; ``\\\\`` multiscatter: no specular albedo), with
    the share of all texels of each in the legend. Middle and right: ``s`` and ``m`` on the
    texels that kept the term (light grey elsewhere), colour range 0 to the 99th percentile of
    those values (values beyond clamped and counted; to their maximum where fewer than 100
    texels kept the term), with median and 5th-95th percentile in the title. Row 0 at the top,
    x to the right.

    Parameters
    ----------
    params : dict with (H, W) ``masking``, ``multiscatter``, ``terms`` (any of them; see
        :func:`term_summary`), optionally ``valid``
    path : output PNG (written atomically)
    requested, selection : str, optional -- the fit options ``terms`` and ``term_selection``,
        stated in the title

    Returns the PNG path. ValueError when the set has no term channel (eq. 5 alone) or a
    channel is bad (:func:`term_summary`).
    """
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap, to_rgba
    from matplotlib.patches import Patch

    ts = term_summary(params)
    if ts is None:
        raise ValueError("params: no light-transport term channel (masking, multiscatter, terms): "
                         "the fit is eq. 5 alone and has no terms map")
    cat = ts["category"]
    if cat.ndim != 2:
        raise ValueError(f"params: the term channels must have shape (H, W), got {cat.shape}")
    H, W = cat.shape
    sh = ts["shares"]
    fig, axes = _figure(3, size=4.3, height=5.4)
    fig.get_layout_engine().set(wspace=0.06, h_pad=0.1)
    head = "light-transport terms per texel"
    if requested is not None or selection is not None:
        head += (f" (requested: {requested if requested is not None else '?'}, "
                 f"selection: {selection if selection is not None else '?'})")
    fig.suptitle(f"{head}\n{H} x {W} texels, x right, y up (row 0 at the top)", fontsize=10)
    # left: categories
    ax = axes[0, 0]
    rgba = np.zeros((H, W, 4))
    for code, (_, _, c) in enumerate(TERM_CATEGORIES):
        rgba[cat == code] = to_rgba(c)
    rgba[cat < 0] = to_rgba(_NO_DATA)
    ax.imshow(rgba, interpolation="nearest")
    for t in TERM_BITS:
        _hatch(ax, ts["unidentified"][t], _HATCH[t])
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    kept_any = 1.0 - sh["eq5"] - sh["no_data"]
    ax.set_title(f"terms kept per texel (legend below)\n{_pct(kept_any)} of texels keep at least one", fontsize=9)
    handles = [Patch(facecolor=c, edgecolor="k", linewidth=0.5, label=f"{label}: {_pct(sh[key])}")
               for key, label, c in TERM_CATEGORIES]
    if sh["no_data"] > 0:
        handles.append(Patch(facecolor=_NO_DATA, edgecolor="k", linewidth=0.5, label=f"no data: {_pct(sh['no_data'])}"))
    if ts["has_bits"]:
        why = {"masking": "too few grazing pairs", "multiscatter": "no specular albedo"}
        for t in TERM_BITS:
            handles.append(Patch(facecolor="white", edgecolor="k", linewidth=0.5, hatch=_HATCH[t],
                                 label=f"{t} not identifiable ({why[t]}): {_pct(sh[f'{t}_unidentified'])}"))
    else:
        handles.append(Patch(facecolor="white", edgecolor="none",
                             label="no 'terms' channel: kept = value above 0; identifiability unknown"))
    fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8, frameon=False,
               title="left map: terms kept, share of all texels", title_fontsize=8.5)
    # middle, right: the values where kept
    for ax, t in zip(axes[0, 1:], TERM_BITS):
        name, label, top = _VALUE[t]
        keep = ts["kept"][t]
        v = ts["values"][t]
        ax.set_xticks([])
        ax.set_yticks([])
        vmap = np.where(keep, v, np.nan)
        cm = colormaps["viridis"].with_extremes(bad=_NOT_KEPT)
        if keep.any():
            # a percentile of a few values would clamp real texels: the largest value below
            # _FEW_KEPT kept texels
            few = int(keep.sum()) < _FEW_KEPT
            lo, hi, _, n_hi = robust_range(v[keep], 1, 100 if few else 99, zero=True)
            hi = min(hi, top) if hi > 0 else top
            n_hi = int(np.sum(v[keep] > hi))
            im = ax.imshow(np.clip(vmap, lo, hi), cmap=cm, vmin=lo, vmax=hi, interpolation="nearest")
            ax.set_title(f"{name}, kept at {_pct(sh[f'{t}_kept'])} of texels\nmedian {ts['medians'][t]:.3g}, "
                         f"5th-95th pct {ts['p5'][t]:.3g} to {ts['p95'][t]:.3g}", fontsize=9)
            cb = fig.colorbar(im, ax=ax, shrink=0.8)
            cb.set_label(label, fontsize=8)
            note = (f"\n{n_hi} of the {int(keep.sum())} kept values above the range (clamped)" if n_hi else "")
            ax.set_xlabel(f"colour range 0 to the {'largest' if few else '99th pct of the'} kept value"
                          f"{'' if few else 's'}\nlight grey: {t} not kept" + note, fontsize=7.5)
        else:
            ax.imshow(np.ones((H, W)), cmap=ListedColormap([_NOT_KEPT]), vmin=0, vmax=1, interpolation="nearest")
            ax.set_title(f"{name}: kept at no texel", fontsize=9)
            ax.text(0.5, 0.5, f"no texel kept {t}", ha="center", va="center", transform=ax.transAxes, fontsize=9)
    return _save(fig, Path(path))
