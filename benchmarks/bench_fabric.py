"""Benchmark: the statistics of the built-in fabrics beside those of the real Alcantara fits.

Run: ``.venv/bin/python benchmarks/bench_fabric.py [--sizes 64 150] [--seed 0]``

Prints, side by side, every statistic of :func:`pilefit.btf.fabric_stats.fabric_statistics`
(ks contrast, non-periodic lag-1 correlations of log ks luminance along columns and rows,
median sigma x / y, median kd / ks luminance ratio, median kd and ks luminances, median normal
tilt, streak direction and elongation) for

* the real patches present in the Alcantara fits folder beside the repository (the
  rows are skipped with a message where it is absent);
* the built-in ``blobs`` and ``suede`` fabrics (:func:`pilefit.btf.synth.synthetic_params`) in
  all eight brushing states, at each size.

Then, per suede row, whether each statistic lies within the real range widened by 25 % of its
width on each side (``lo - 0.25 (hi - lo) .. hi + 0.25 (hi - lo)``), and the angle between the
streak direction and the state's brushing direction (as axes, degrees; "follows" when at most
15 deg). The ranges are literal (:data:`RANGES`): the eight real patches' where they are known
(ks contrast, lag-1 correlation, median tilt and luminances), else the two patches' in the fits
folder (sigma x / y, kd / ks ratio).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pilefit.btf.fabric_stats import (axis_difference, encode_rendering, fabric_statistics, flat_rendering,
                                      random_pairs, rendered_look)
from pilefit.btf.synth import FABRICS, _suede_params, fits_to_params, synthetic_params
from pilefit.states import STATES, state_angle

ROOT = Path(__file__).resolve().parents[1]
FITS = ROOT.parent / "shared" / "data" / "alcantara-fits"

#: statistic -> (lo, hi, where the range comes from)
RANGES = {
    "ks_cv": (0.39, 1.34, "8 patches"),
    "lag1_columns": (0.27, 0.64, "8 patches"),
    "lag1_rows": (0.27, 0.64, "8 patches"),
    "sigma_x": (0.393, 0.404, "2 patches"),
    "sigma_y": (0.579, 0.648, "2 patches"),
    "kd_ks": (0.026, 0.045, "2 patches"),
    "kd_median": (0.005, 0.02, "8 patches"),
    "ks_median": (0.23, 0.31, "8 patches"),
    "tilt_deg": (10.0, 14.0, "8 patches"),
}
#: Most degrees between a state's streak direction and its brushing direction that "follow" it.
FOLLOW_DEG = 15.0
SLACK = 0.25

COLUMNS = [("ks_cv", "ksCV", "{:.2f}"), ("lag1_columns", "lag1c", "{:.2f}"), ("lag1_rows", "lag1r", "{:.2f}"),
           ("sigma_x", "sx", "{:.3f}"), ("sigma_y", "sy", "{:.3f}"), ("kd_ks", "kd/ks", "{:.3f}"),
           ("kd_median", "kd", "{:.4f}"), ("ks_median", "ks", "{:.3f}"), ("tilt_deg", "tilt", "{:.1f}"),
           ("streak_deg", "streak", "{:.0f}"), ("elongation", "elong", "{:.2f}")]


def within(key, v):
    lo, hi, _ = RANGES[key]
    w = hi - lo
    return lo - SLACK * w <= v <= hi + SLACK * w


def header():
    return f"{'source':<30}" + "".join(f"{h:>8}" for _, h, _ in COLUMNS) + f"{'brush':>7}{'diff':>6}  in range"


def row(name, st, state=None, check=False):
    line = f"{name:<30}" + "".join(f"{fmt.format(st[k]):>8}" for k, _, fmt in COLUMNS)
    if state is not None:
        b = float(np.degrees(state_angle(state)) % 180.0)
        d = axis_difference(st["streak_deg"], b)
        line += f"{b:>7.0f}{d:>6.1f}"
        if check:
            bad = [k for k in RANGES if not within(k, st[k])]
            line += "  " + ("all" if not bad else "OUT: " + ",".join(bad))
            line += "" if d <= FOLLOW_DEG else " streak off"
            return line, not bad, d <= FOLLOW_DEG
    return line, True, True


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 150])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--figure", type=Path, default=None,
                    help="write flat renderings of the real fits and of suede before / after its settling step (PNG)")
    args = ap.parse_args(argv)
    print("ranges (lo-hi, +-25 % of the width allowed):",
          "; ".join(f"{k} {lo:g}-{hi:g} ({src})" for k, (lo, hi, src) in RANGES.items()))
    print("lag1c: along columns (row to row, axis 0); lag1r: along rows (column to column, axis 1); "
          "non-periodic. streak, brush: axes in degrees counter-clockwise from the texture's x.")
    print(header())
    if FITS.is_dir():
        for f in sorted(FITS.glob("*.npz")):
            state = f.stem if f.stem in STATES else None
            print(row(f"real {f.stem} 150x150", fabric_statistics(fits_to_params(f)), state)[0])
    else:
        print(f"(real patches skipped: {FITS} is absent)")
    tally = {}
    for size in args.sizes:
        for fabric in FABRICS:
            for s in STATES:
                st = fabric_statistics(synthetic_params(size, size, s, args.seed, fabric=fabric))
                line, ok, follows = row(f"{fabric} {s} {size}", st, s, check=fabric == "suede")
                print(line)
                if fabric == "suede":
                    t = tally.setdefault(size, [0, 0, 0])
                    t[0] += ok
                    t[1] += follows
                    t[2] += 1
    for size, (ok, follows, n) in tally.items():
        print(f"suede {size}x{size}: {ok}/{n} states with every statistic in range, "
              f"{follows}/{n} streaked along the brushing direction (<= {FOLLOW_DEG:g} deg)")
    look(args.seed, args.figure)
    return 0


def look(seed, figure=None, size=150):
    """The rendered look (pilefit.btf.fabric_stats.rendered_look) of the real fits and of suede
    with and without its settling step; optionally a figure of flat renderings at two pairs."""
    cases = []
    if FITS.is_dir():
        cases += [(f"real {s}", fits_to_params(FITS / f"{s}.npz")) for s in ("top_left", "bottom_right")]
    for s in ("top_left", "bottom_right", "center_left", "top_center"):
        cases.append((f"suede {s}, before settling", _suede_params(size, size, s, seed, 11.5, settle=False)))
        cases.append((f"suede {s}", synthetic_params(size, size, s, seed, fabric="suede")))
    print(f"rendered look, {size} x {size} (eq. 5 x cos_i at 12 random pairs; CV of the gamma-encoded "
          "rendering over its median, lag-1 of its log; medians over the pairs):")
    for name, p in cases:
        cv, lag = rendered_look(p)
        print(f"  {name:<36} CV {cv:.3f}  lag-1 {lag:.2f}")
    if figure is None:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    shown = [c for c in cases if "top_left" in c[0] or "bottom_right" in c[0]]
    pairs = random_pairs(2, seed=3)
    fig, axes = plt.subplots(len(pairs), len(shown), figsize=(2.6 * len(shown), 2.9 * len(pairs)),
                             layout="constrained", squeeze=False)
    for r, (wi, wo) in enumerate(pairs):
        for c, (name, p) in enumerate(shown):
            g, _ = encode_rendering(flat_rendering(p, wi, wo))
            ax = axes[r, c]
            ax.imshow(g, cmap="gray", vmin=0.0, vmax=2.0, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{name}\npair {r + 1}: CV {g.std() / g.mean():.2f}", fontsize=8)
    fig.suptitle("Flat renderings of eq. 5 x cos_i (gamma 2.2, over the median): real fits and the built-in suede",
                 fontsize=10)
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=90)
    plt.close(fig)
    print(f"wrote {figure}")


if __name__ == "__main__":
    raise SystemExit(main())
