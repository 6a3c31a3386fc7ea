"""Benchmark: does a stroke read as a trail? The viewer at its default view and brush, per object.

Run: ``.venv/bin/python benchmarks/bench_trails.py [--fits DIR] [--results DIR] [--seed N] [--figure PNG]``

In headless Chromium (Debian's ``chromium`` or ``$PILEFIT_CHROMIUM``, driven by PyPI
``playwright``; the viewer served on 127.0.0.1 only), for the built-in
fabric (the eight suede states of ``make run``, 64 x 64, seed 0, their ground truth; the stroke moves the fibres along
its direction), for the textures ``make run`` fitted to it (``--results``, when present: what
``pilefit view results`` shows) and for the two real Alcantara fits (top_left as the start state,
bottom_right as the stroke's target), on the plane, the sphere and the cloth: one full-strength stroke of the
default radius across the view, along the chart's s axis (the texture's columns, the sphere's
equator) through the field point seen at the centre of the canvas. Printed per case, over the pixels whose texel lies
within radius / 2 of the stroke (the band; 8-bit sRGB, mean of the channels):

* the band's pixel standard deviation before the stroke (the texture the eye sees);
* the mean absolute pixel change, and its ratio to that standard deviation (the trail reads when
  the ratio is at least 1);
* the band's mean change (a trail may brighten one part and darken another);
* the largest change of a pixel farther than radius + 1 texel + 3 of its footprints from the
  stroke (0: nothing outside the stroke changes; the trilinear filter's coarser level and its
  bilinear taps reach this far; the footprint is pilefit.lod.screen_lod's, wrapped at the seam).

First, per fabric, the mean brightness of the default view in each state with the exposure held
(metered on the first state): whether the states look different.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

def main(argv=None):
    from playwright.sync_api import sync_playwright

    from pilefit.btf.synth import fits_to_params, synthetic_params
    from pilefit.states import STATES
    from pilefit.textures import write_texture
    from pilefit.viewer.headless import CHROMIUM, FLAGS, TIMEOUT_MS
    from pilefit.viewer.trails import measure, state_means

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fits", default=str(ROOT.parent / "shared" / "data" / "alcantara-fits"),
                    help="folder of the real fits (top_left.npz, bottom_right.npz); skipped when absent")
    ap.add_argument("--objects", default="plane,sphere,cloth")
    ap.add_argument("--seed", type=int, default=0, help="seed of the built-in fabric (make run: 0)")
    ap.add_argument("--results", default=str(ROOT / "results" / "synthetic" / "svbrdf"),
                    help="folder of fitted state textures (make run's, what pilefit view results shows); "
                         "skipped when absent")
    ap.add_argument("--figure", help="write the before / after screenshots of every case as one PNG")
    a = ap.parse_args(argv)
    objects = a.objects.split(",")
    cases = []
    with tempfile.TemporaryDirectory() as work:
        built = Path(work) / "suede"
        built.mkdir()
        for s in STATES:
            p = synthetic_params(64, 64, s, a.seed, fabric="suede")
            p["psnr"] = np.full((64, 64), 30.0, np.float32)
            write_texture(built / f"{s}.exr", p)
        cases.append((f"built-in suede, seed {a.seed} (stroke direction)", built, None, None))
        fitted = Path(a.results)
        if fitted.is_dir() and any(fitted.glob("*.exr")):
            cases.append(("fitted by make run (stroke direction)", fitted, None, None))
        else:
            print(f"(no fitted textures in {fitted}: run make run to add them)")
        fits = Path(a.fits)
        if (fits / "top_left.npz").is_file() and (fits / "bottom_right.npz").is_file():
            real = Path(work) / "real"
            real.mkdir()
            for s in ("top_left", "bottom_right"):
                p = fits_to_params(fits / f"{s}.npz")
                p["psnr"] = np.full(p["kd"].shape[:2], 30.0, np.float32)
                write_texture(real / f"{s}.exr", p)
            cases.append(("real fits (top_left -> bottom_right)", real, "top_left", "bottom_right"))
        else:
            print(f"(no real fits in {fits}: only the built-in fabric)")
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(str(Path(work) / "profile"), executable_path=CHROMIUM,
                                                       args=FLAGS, headless=True,
                                                       viewport={"width": 1300, "height": 820})
            ctx.set_default_timeout(TIMEOUT_MS)
            try:
                for name, source, start, target in cases:
                    names = sorted(p.stem for p in source.glob("*.exr"))
                    names = [s for s in STATES if s in names]
                    means = state_means(ctx, source, names)
                    print(f"{name}: mean brightness per state at held exposure (8-bit): "
                          + ", ".join(f"{s} {m:.1f}" + ("" if held else " (exposure changed!)") for s, m, held in means))
                print()
                print("| fabric | object | band std | mean abs change | ratio | band mean change | max change outside |")
                print("|---|---|---|---|---|---|---|")
                shots = []
                for name, source, start, target in cases:
                    rows = measure(ctx, source, start, target, objects)
                    shots.append((name, rows))
                    for r in rows:
                        print(f"| {name} | {r['object']} | {r['band_std']:.1f} | {r['mean_abs_change']:.1f} | "
                              f"{r['ratio']:.2f} | {r['band_mean_change']:+.1f} (from {r['band_mean_before']:.1f}) | "
                              f"{r['max_change_outside']:.0f} |", flush=True)
            finally:
                ctx.close()
    if a.figure:
        _figure(shots, a.figure)
        print(f"wrote {a.figure}")
    return 0


def _figure(shots, path):
    """Per fabric two rows (before and after the stroke), one column per object, each pair cropped
    to the object."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(len(rows) for _, rows in shots)
    fig, axes = plt.subplots(2 * len(shots), n, figsize=(4.2 * n, 3.0 * 2 * len(shots) + 0.6), squeeze=False,
                             layout="constrained")
    for i, (name, rows) in enumerate(shots):
        for j in range(n):
            pair = [axes[2 * i, j], axes[2 * i + 1, j]]
            for ax in pair:
                ax.set_xticks([])
                ax.set_yticks([])
            if j >= len(rows):
                continue
            r = rows[j]
            fg = np.maximum(r["before"].mean(-1), r["after"].mean(-1)) > 70  # the object, not the background
            ys, xs = np.nonzero(fg)
            y0, y1 = max(ys.min() - 8, 0), ys.max() + 9
            x0, x1 = max(xs.min() - 8, 0), xs.max() + 9
            for ax, key in zip(pair, ("before", "after")):
                ax.imshow(np.clip(r[key][y0:y1, x0:x1], 0, 255).astype(np.uint8))
            if i == 0:
                pair[0].set_title(f"{r['object']}", fontsize=12)
            pair[1].set_xlabel(f"after: mean |change| {r['mean_abs_change']:.1f} = {r['ratio']:.2f} x band std "
                               f"{r['band_std']:.1f}", fontsize=9)
            if j == 0:
                pair[0].set_ylabel(f"{name}\nbefore", fontsize=9)
                pair[1].set_ylabel("after the stroke", fontsize=9)
    fig.suptitle("One default stroke across the default view (pilefit view, headless Chromium)", fontsize=13)
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
