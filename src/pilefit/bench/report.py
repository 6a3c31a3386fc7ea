"""Writers of the benchmark reports: markdown tables, CSV (atomic), the Pareto plot (PNG, atomic)."""

from __future__ import annotations

import csv
import io
import math

import numpy as np

from ..atomic import atomic_path, write_text
from .pareto import pareto_front

__all__ = ["markdown_table", "write_csv", "pareto_plot"]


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
    import matplotlib  # only when plotting; the Agg backend before pyplot loads

    matplotlib.use("Agg")
    # pyplot and the ticker after the backend: deferred with matplotlib above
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
