"""The table across brushing states: fit quality, model counts and errors against the truth.

:func:`state_summary` reduces one state's params (and, for synthetic data, its error summary)
to numbers; :func:`summary_html` lays the states out as one HTML page (the report shows it
inline) and :func:`summary_tsv` as a tab-separated table with the same numbers.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from pilefit.terms import TERM_NAMES
from .terms_map import TERM_LABELS, term_summary

__all__ = ["MODEL_NAMES", "ERROR_QUANTITIES", "TERM_COLUMNS", "state_summary", "read_errors_tsv", "summary_html",
           "summary_tsv"]

#: Names of the per-texel model codes (``params["model"]``, docs/developing.md).
MODEL_NAMES = {0: "diffuse", 1: "isotropic", 2: "anisotropic", 3: "two lobes"}

#: Error quantities of :func:`pilefit.diagnostics.parameter_errors`: (key, column title, unit, scale).
ERROR_QUANTITIES = (
    ("normal_deg", "normal", "deg", 1.0),
    ("tangent_deg", "tangent", "deg", 1.0),
    ("sigma_rel", "sigma", "%", 100.0),
    ("ks_rel", "ks", "%", 100.0),
    ("kd_rel", "kd", "%", 100.0),
)

#: Columns of the light-transport terms (fits with ``terms``): (key of ``state_summary()["terms"]``,
#: column title, kind): "share" of all texels or "median" over the texels that kept the term.
#: Three per term of :data:`pilefit.terms.TERM_NAMES` (masking ``s``, multiscatter ``m``, lobe2
#: ``w``): kept, not identifiable, median weight.
TERM_COLUMNS = tuple(
    col for t in TERM_NAMES for col in (
        (f"{t}_kept", f"{t} kept<br>(%)", "share"),
        (f"{t}_unidentified", f"{t} not identifiable<br>(%)", "share"),
        (f"{t}_median", f"median {TERM_LABELS[t][0] if t in TERM_LABELS else t}", "median"),
    ))


def state_summary(params, errors=None, good_db=20.0):
    """Numbers of one state for the cross-state table.

    Parameters
    ----------
    params : dict with ``psnr`` (H, W) and optionally ``psnr_holdout``, ``valid``, ``converged``,
        ``model`` (H, W)
    errors : dict, optional
        ``{quantity: {"median": .., "p95": .., "max": ..}}`` as :func:`pilefit.diagnostics.error_summary`
        or :func:`read_errors_tsv` give (synthetic data: errors against the ground truth).
    good_db : float, the PSNR threshold of ``psnr_good`` (dB).

    Returns
    -------
    dict
        ``texels``; ``psnr_median``, ``psnr_p5`` (dB, over texels with a finite PSNR);
        ``psnr_good`` (share of all texels above ``good_db``); ``psnr_holdout_median``,
        ``psnr_holdout_p5``, ``psnr_holdout_good`` the same of the held-out PSNR (over the texels
        where it is measured, i.e. finite; NaN medians when none is), ``holdout_measured`` (share
        of all texels with a held-out PSNR; 0 when the key is absent); ``valid``, ``converged`` (shares of
        all texels; NaN when the key is absent); ``models`` ({code: count}, empty when absent);
        ``errors`` (as given, or {}); only when the set has light-transport channels
        (``masking``, ``multiscatter``, ``lobe2``, ``terms``:
        :func:`pilefit.diagnostics.terms_map.term_summary`), ``terms``: the keys of
        :data:`TERM_COLUMNS` (shares of all texels that kept a term or where it was requested but
        not identifiable; medians of ``s``, ``m`` and ``w`` over the texels that kept the term,
        NaN where none did).
    """
    if "psnr" not in params:
        raise ValueError("params: missing key 'psnr'")
    psnr = np.asarray(params["psnr"], dtype=np.float64)
    n = int(psnr.size)
    if n == 0:
        raise ValueError("params: 'psnr' is empty")
    fin = psnr[np.isfinite(psnr)]

    def share(key):
        if key not in params:
            return float("nan")
        a = np.asarray(params[key], dtype=np.float64)
        if a.shape != psnr.shape:
            raise ValueError(f"params: {key!r} has shape {a.shape}, 'psnr' {psnr.shape}")
        return float(np.mean(a > 0.5))

    held = np.full(psnr.shape, np.nan)
    if "psnr_holdout" in params:
        held = np.asarray(params["psnr_holdout"], dtype=np.float64)
        if held.shape != psnr.shape:
            raise ValueError(f"params: 'psnr_holdout' has shape {held.shape}, 'psnr' {psnr.shape}")
    held = held[np.isfinite(held)]
    models = {}
    if "model" in params:
        m = np.asarray(params["model"], dtype=np.float64)
        codes, counts = np.unique(np.round(m[np.isfinite(m)]).astype(int), return_counts=True)
        models = {int(c): int(k) for c, k in zip(codes, counts)}
    ts = term_summary(params)
    if ts is not None and ts["category"].shape != psnr.shape:
        raise ValueError(f"params: the term channels have shape {ts['category'].shape}, 'psnr' {psnr.shape}")
    out = {
        "texels": n,
        "psnr_median": float(np.median(fin)) if fin.size else float("nan"),
        "psnr_p5": float(np.percentile(fin, 5)) if fin.size else float("nan"),
        "psnr_good": float(np.sum(fin > good_db)) / n,
        "psnr_holdout_median": float(np.median(held)) if held.size else float("nan"),
        "psnr_holdout_p5": float(np.percentile(held, 5)) if held.size else float("nan"),
        "psnr_holdout_good": float(np.sum(held > good_db)) / n,
        "holdout_measured": float(held.size) / n,
        "good_db": float(good_db),
        "valid": share("valid"),
        "converged": share("converged"),
        "models": models,
        "errors": dict(errors or {}),
    }
    if ts is not None:  # a fit with light-transport terms (absent otherwise: the page is as without)
        out["terms"] = {**{k: ts["shares"][k] for k, _, kind in TERM_COLUMNS if kind == "share"},
                        **{f"{t}_median": ts["medians"][t] for t in TERM_NAMES}}
    return out


def read_errors_tsv(path):
    """The table written by the ``error_maps`` rule (``quantity  median  p95  max``) as a dict."""
    path = Path(path)
    lines = [l for l in path.read_text().splitlines() if l.strip()]
    if not lines or lines[0].split("\t")[:4] != ["quantity", "median", "p95", "max"]:
        raise ValueError(f"{path}: not an error table (expected the header 'quantity median p95 max')")
    out = {}
    for i, line in enumerate(lines[1:], start=2):
        parts = line.split("\t")
        if len(parts) != 4:
            raise ValueError(f"{path}: line {i} has {len(parts)} fields, expected 4")
        try:
            out[parts[0]] = {"median": float(parts[1]), "p95": float(parts[2]), "max": float(parts[3])}
        except ValueError:
            raise ValueError(f"{path}: line {i}: not a number in {line!r}") from None
    return out


def _fmt(x, digits=1):
    return "&ndash;" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _pct(x):
    return _fmt(100.0 * x if x == x else x, 1)


def _model_codes(rows):
    """Model codes to show: all the known ones (a zero count is informative) when any state has
    model counts, plus any unknown code found."""
    found = {c for r in rows.values() for c in r["models"]}
    return sorted(found | set(MODEL_NAMES)) if found else []


def detection_lines(pool=None, height=None):
    """What the detection switched on for one state and why, one line each.

    Parameters
    ----------
    pool : path, optional   the state's pooled estimates (``pool/<state>.json``,
        :func:`pilefit.fit.pool.read_pool`); its ``auto`` decision gives the terms and pairs lines
    height : path, optional   the state's height map (``register/<state>.exr``,
        :func:`pilefit.parallax.read_height_map`); its model and note give the registration line

    Returns
    -------
    list of str (empty where neither is given or nothing was decided). ValueError naming the
    file where one is not what the stage writes.
    """
    # deferred: the readers pull in the parallax package and OpenEXR only for pages that need them
    from ..fit.pool import describe_auto, read_pool
    from ..parallax import describe_registration, read_height_map

    out = []
    if height is not None:
        h, _, attrs = read_height_map(height)
        out.append(describe_registration(attrs.get("pilefit.register.model", "height"),
                                         attrs.get("pilefit.register.note", ""), float(np.median(h))))
    if pool is not None:
        out += describe_auto(read_pool(pool))
    return out


def summary_html(rows, dataset, links=None, detected=None):
    """One HTML page: a table with a row per state and a last row over all states.

    Parameters
    ----------
    rows : dict {state: :func:`state_summary` result}, in display order
    dataset : str, the dataset's name (page title)
    links : dict {state: [(label, href), ...]}, optional -- per-state links (interactive scenes)
    detected : dict {state: [line, ...]}, optional -- what the detection switched on per state
        and why (:func:`detection_lines`), listed under the table

    Returns
    -------
    str, a complete HTML document (no external resources).
    """
    if not rows:
        raise ValueError("summary_html: no state to show")
    codes = _model_codes(rows)
    err_keys = [q for q in ERROR_QUANTITIES if any(q[0] in r["errors"] for r in rows.values())]
    good_db = next(iter(rows.values()))["good_db"]
    head1 = ['<th rowspan="2">state</th>', '<th colspan="3">angular PSNR</th>',
             '<th colspan="3">held-out PSNR</th>',
             '<th rowspan="2">valid<br>(%)</th>', '<th rowspan="2">converged<br>(%)</th>']
    head2 = ["<th>median<br>(dB)</th>", "<th>5th pct<br>(dB)</th>", f"<th>&gt; {good_db:g} dB<br>(%)</th>"] * 2
    if codes:
        head1.append(f'<th colspan="{len(codes)}">texels per model</th>')
        head2 += [f"<th>{html.escape(MODEL_NAMES.get(c, str(c)))}</th>" for c in codes]
    # tables one above the other, each narrow enough for the report's frame: the fit's quality and
    # models, the errors against the truth, the terms (the links last); each row starts with its state
    split1, split2 = len(head1), len(head2)
    if err_keys:
        head1.append(f'<th colspan="{len(err_keys)}">error against the truth: median (95th pct)</th>')
        head2 += [f"<th>{name}<br>({unit})</th>" for _, name, unit, _ in err_keys]
    split3, split4 = len(head1), len(head2)
    with_terms = any("terms" in r for r in rows.values())
    if with_terms:
        head1.append(f'<th colspan="{len(TERM_COLUMNS)}">light-transport terms</th>')
        head2 += [f"<th>{title}</th>" for _, title, _ in TERM_COLUMNS]
    if links:
        head1.append('<th rowspan="2">interactive 3D</th>')

    def err_cell(r, key, scale):
        e = r["errors"].get(key)
        if e is None:
            return "<td>&ndash;</td>"
        return f"<td>{_fmt(e['median'] * scale)} ({_fmt(e['p95'] * scale)})</td>"

    body, splits, splits2 = [], [], []
    for state, r in rows.items():
        cells = [f"<th>{html.escape(state)}</th>", f"<td>{_fmt(r['psnr_median'])}</td>",
                 f"<td>{_fmt(r['psnr_p5'])}</td>", f"<td>{_pct(r['psnr_good'])}</td>"]
        cells += _holdout_cells(r)
        cells += [f"<td>{_pct(r['valid'])}</td>", f"<td>{_pct(r['converged'])}</td>"]
        cells += [f"<td>{r['models'].get(c, 0)}</td>" for c in codes]
        splits.append(len(cells))
        cells += [err_cell(r, k, sc) for k, _, _, sc in err_keys]
        splits2.append(len(cells))
        if with_terms:
            cells += _term_cells(r.get("terms"))
        if links:
            cells.append("<td>" + " ".join(f'<a href="{html.escape(h)}">{html.escape(l)}</a>'
                                           for l, h in links.get(state, [])) + "</td>")
        body.append(cells)
    texels = sum(r["texels"] for r in rows.values())
    cells = ["<th>all states</th>",
             f"<td>{_fmt(float(np.median([r['psnr_median'] for r in rows.values()])))}</td>",
             f"<td>{_fmt(min(r['psnr_p5'] for r in rows.values()))}</td>",
             f"<td>{_pct(sum(r['psnr_good'] * r['texels'] for r in rows.values()) / texels)}</td>"]
    measured = [r for r in rows.values() if r.get("holdout_measured", 0) > 0]
    if measured:
        good = sum(r["psnr_holdout_good"] * r["texels"] for r in measured) / sum(r["texels"] for r in measured)
        cells += [f"<td>{_fmt(float(np.median([r['psnr_holdout_median'] for r in measured])))}</td>",
                  f"<td>{_fmt(min(r['psnr_holdout_p5'] for r in measured))}</td>", f"<td>{_pct(good)}</td>"]
    else:
        cells += _holdout_cells({})
    for key in ("valid", "converged"):
        cells.append(f"<td>{_pct(sum(r[key] * r['texels'] for r in rows.values()) / texels)}</td>")
    cells += [f"<td>{sum(r['models'].get(c, 0) for r in rows.values())}</td>" for c in codes]
    splits.append(len(cells))
    for key, _, _, scale in err_keys:  # the median of the state medians (the largest 95th percentile)
        errs = [r["errors"][key] for r in rows.values() if key in r["errors"]]
        cells.append(f"<td>{_fmt(float(np.median([e['median'] for e in errs])) * scale)} "
                     f"({_fmt(max(e['p95'] for e in errs) * scale)})</td>" if errs else "<td>&ndash;</td>")
    splits2.append(len(cells))
    if with_terms:
        cells += _term_cells(_terms_over_states(rows))
    cells += ["<td></td>"] if links else []
    body.append(cells)
    tables = [(head1[:split1], head2[:split2], [c[:k] for c, k in zip(body, splits)])]
    if with_terms and err_keys:  # the errors alone, then the terms and the links
        tables.append((head1[:1] + head1[split1:split3], head2[split2:split4],
                       [c[:1] + c[k:k2] for c, k, k2 in zip(body, splits, splits2)]))
        splits, split1, split2 = splits2, split3, split4
    if len(head1) > split1:
        tables.append((head1[:1] + head1[split1:], head2[split2:], [c[:1] + c[k:] for c, k in zip(body, splits)]))
    n_states = len(rows)
    per_state = next(iter(rows.values()))["texels"]
    notes = [
        f"{n_states} states, {per_state} texels each. Angular PSNR per texel: 20 log10(max / RMSE) over "
        "its light-view pairs; the median and 5th percentile are over the texels with data.",
        "Held-out PSNR: the same PSNR (same max) of the fit's prediction of held-out light-view pairs, "
        "extra pairs of each texel that the fit never saw (the fit option holdout, a share of n_pairs); "
        "below the angular PSNR where the fit adapts to the noise of its own pairs (too few pairs for "
        "its parameters); an effect eq. 5 lacks lowers both alike. Median and 5th "
        "percentile over the texels where it is measured, the share over all texels. "
        + _not_measured_note(rows),
        "valid: texels with usable data; converged: the solver met its tolerance within the iteration limit.",
        "all states: median of the state medians, minimum of the 5th percentiles, shares and counts over "
        "all texels (the held-out PSNR: over the states where it is measured); errors: the median of the "
        "state medians and the largest 95th percentile.",
    ]
    if err_keys:
        notes.append("Errors against the synthetic ground truth, modulo the model's symmetries (t ~ -t, "
                     "n ~ -n, t/b exchange, the scale of S): angles in degrees, sigma, ks and kd as "
                     "relative errors in percent.")
    if with_terms:
        notes.append("Light-transport terms (the fit option terms): the share of all texels that kept the "
                     "masking (s), multiple-scattering (m) or second-lobe (lobe2, w) term, with or without "
                     "the others, and where the term was requested but the texel cannot identify it "
                     "(masking: too few grazing light-view pairs; multiple scattering and the second "
                     "lobe: no specular albedo); median s, m and w over the texels that kept the term "
                     "(&ndash;: none did). All states: shares over all texels, medians of the state "
                     "medians. The maps are in each state's terms.png.")
    if detected and any(detected.values()):
        notes.append("Switched on by the detection (registration, light-transport terms, view-noise pairs; "
                     "each declines where the data do not need it):<br>" + "<br>".join(
                         f"<b>{html.escape(s)}</b>: " + html.escape(line)
                         for s, lines in detected.items() for line in lines))
    if links:
        notes.append("The 3D links open self-contained interactive scenes (they work offline) when this "
                     "page is opened from its folder, results/&lt;dataset&gt;/diagnostics/; inside the "
                     "report use the links in the captions of the PSNR maps, glyphs and tangent fields.")
    # compact; a table wider than its frame scrolls sideways inside it rather than being cut
    style = ("body{font:14px sans-serif;margin:16px;color:#111}table{border-collapse:collapse;font-size:12px}"
             "div.wide{overflow-x:auto;max-width:100%;margin-bottom:12px}"
             "th,td{border:1px solid #bbb;padding:3px 5px;text-align:right}thead th{background:#eee;text-align:center}"
             "tbody th{text-align:left;background:#f7f7f7}tr.total td,tr.total th{border-top:2px solid #444;font-weight:bold}"
             "p{max-width:60em;color:#333}")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>pilefit: states of {html.escape(dataset)}</title><style>{style}</style></head><body>\n"
            f"<h2>Fit across the brushing states of dataset {html.escape(dataset)}</h2>\n"
            + "".join(_table_html(*t) for t in tables)
            + "".join(f"<p>{n}</p>\n" for n in notes) + "</body></html>\n")


def _table_html(head1, head2, rows):
    """One table of the page: two header rows, the state rows, the last row over all states."""
    body = [("<tr>" if i < len(rows) - 1 else '<tr class="total">') + "".join(c) + "</tr>" for i, c in enumerate(rows)]
    return ('<div class="wide"><table><thead><tr>' + "".join(head1) + "</tr><tr>" + "".join(head2)
            + "</tr></thead><tbody>\n" + "\n".join(body) + "\n</tbody></table></div>\n")


def _term_cells(t):
    """The light-transport cells of a row (:data:`TERM_COLUMNS`; dashes for a state without terms)."""
    if t is None:
        return ["<td>&ndash;</td>"] * len(TERM_COLUMNS)
    return [f"<td>{_pct(t[k]) if kind == 'share' else _fmt(t[k], 2)}</td>" for k, _, kind in TERM_COLUMNS]


def _terms_over_states(rows):
    """The light-transport numbers of the all-states row: shares over all texels of the states
    with terms, medians of their finite state medians (None when no state has terms)."""
    with_t = [r for r in rows.values() if "terms" in r]
    if not with_t:
        return None
    texels = sum(r["texels"] for r in with_t)
    out = {}
    for k, _, kind in TERM_COLUMNS:
        if kind == "share":
            out[k] = sum(r["terms"][k] * r["texels"] for r in with_t) / texels
        else:
            v = [r["terms"][k] for r in with_t if r["terms"][k] == r["terms"][k]]
            out[k] = float(np.median(v)) if v else float("nan")
    return out


def _holdout_cells(r):
    """The three held-out PSNR cells of a row (one "not measured" cell across them when none is)."""
    if not r.get("holdout_measured", 0) > 0:
        return ['<td colspan="3" style="text-align:center">not measured</td>']
    return [f"<td>{_fmt(r['psnr_holdout_median'])}</td>", f"<td>{_fmt(r['psnr_holdout_p5'])}</td>",
            f"<td>{_pct(r['psnr_holdout_good'])}</td>"]


def _not_measured_note(rows):
    """Which states have no held-out PSNR, and the reasons it can be missing ('' when all have one)."""
    missing = [s for s, r in rows.items() if not r.get("holdout_measured", 0) > 0]
    if not missing:
        return ""
    which = ("any state" if len(missing) == len(rows)
             else ("state " if len(missing) == 1 else "states ") + ", ".join(html.escape(s) for s in missing))
    return (f"Not measured in {which}: no pair was held out (holdout = 0, or n_pairs = 0 as in the accurate "
            "preset, which fits every pair and leaves none to hold out, or fewer pairs left than holdout asks).")


def summary_tsv(rows):
    """The numbers of :func:`summary_html` as a tab-separated table (one line per state)."""
    if not rows:
        raise ValueError("summary_tsv: no state to show")
    codes = _model_codes(rows)
    err_keys = [q[0] for q in ERROR_QUANTITIES if any(q[0] in r["errors"] for r in rows.values())]
    cols = ["state", "texels", "psnr_median_db", "psnr_p5_db", "psnr_good_share", "psnr_holdout_median_db",
            "psnr_holdout_p5_db", "psnr_holdout_good_share", "holdout_measured_share", "valid_share", "converged_share"]
    cols += [f"model_{MODEL_NAMES.get(c, str(c)).replace(' ', '_')}" for c in codes]
    cols += [f"{k}_{s}" for k in err_keys for s in ("median", "p95")]
    with_terms = any("terms" in r for r in rows.values())
    if with_terms:
        cols += [k + ("_share" if kind == "share" else "") for k, _, kind in TERM_COLUMNS]
    lines = ["\t".join(cols)]
    for state, r in rows.items():
        vals = [state, str(r["texels"])] + [f"{r.get(k, float('nan')):.6g}" for k in
                                            ("psnr_median", "psnr_p5", "psnr_good", "psnr_holdout_median",
                                             "psnr_holdout_p5", "psnr_holdout_good", "holdout_measured",
                                             "valid", "converged")]
        vals += [str(r["models"].get(c, 0)) for c in codes]
        for k in err_keys:
            e = r["errors"].get(k)
            vals += [f"{e['median']:.6g}", f"{e['p95']:.6g}"] if e else ["nan", "nan"]
        if with_terms:
            t = r.get("terms", {})
            vals += [f"{t.get(k, float('nan')):.6g}" for k, _, _ in TERM_COLUMNS]
        lines.append("\t".join(vals))
    return "\n".join(lines) + "\n"
