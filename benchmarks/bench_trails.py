"""Benchmark: does a stroke read as a trail? The viewer at its default view and brush, per object.

Run: ``.venv/bin/python benchmarks/bench_trails.py [--fits DIR]``

In headless Chromium (Debian's ``chromium`` or ``$PILEFIT_CHROMIUM``, driven by PyPI
``playwright``; the viewer served on 127.0.0.1 only), for the built-in
fabric (the eight suede states of ``make run``, 64 x 64, seed 0; the stroke moves the fibres along
its direction) and for the two real Alcantara fits (top_left as the start state, bottom_right as
the stroke's target), on the plane, the sphere and the cloth: one full-strength stroke of the
default radius down the middle of the field. Printed per case, over the pixels whose texel lies
within radius / 2 of the stroke (the band; 8-bit sRGB, mean of the channels):

* the band's pixel standard deviation before the stroke (the texture the eye sees);
* the mean absolute pixel change, and its ratio to that standard deviation (the trail reads when
  the ratio is at least 1);
* the band's mean change (a trail may brighten one part and darken another);
* the largest change of a pixel farther than radius + 1 texel + its footprint from the stroke
  (0: nothing outside the stroke changes).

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

def read_chart(page):
    """Per pixel: the field coordinates (u, v in [0, 1]) it shows and whether it shows the fabric."""
    from pilefit.viewer.headless import read_scene

    return read_scene(page)[1]


def measure(browser, source, start, target, objects):
    from pilefit.viewer.headless import open_page as open_viewer, shot

    pf = "window.pilefit"
    rows = []
    server, page = open_viewer(browser, source)
    try:
        for obj in objects:
            page.evaluate(f"(s) => {pf}.reset(s === null ? undefined : s)", start)
            page.evaluate(f"(o) => {pf}.setObject(o)", obj)
            FW, FH = page.evaluate(f"{pf}.info()")["field"]
            page.evaluate(f"{pf}.setSupersampling(1, 1)")  # the chart of every pixel centre
            chart = read_chart(page)
            page.evaluate(f"{pf}.setSupersampling(2, 1)")  # the default samples
            page.wait_for_timeout(300)
            s0 = shot(page).mean(-1)
            R, x = page.evaluate(f"{pf}.exportStrokes().radius"), FW / 2
            stroke = {"points": [[x, -30], [x, FH + 30]]}
            if target:
                stroke["target"] = target
            doc = {"initial_state": start or page.evaluate(f"{pf}.exportStrokes().initial_state"), "radius": R,
                   "strokes": [stroke]}
            page.evaluate(f"(d) => {pf}.importStrokes(d)", doc)
            page.wait_for_timeout(300)
            s1 = shot(page).mean(-1)
            hit = chart[..., 2] > 0.5
            col = chart[..., 0] * FW - 0.5
            dcol = np.abs((col - x + FW / 2) % FW - FW / 2)  # the field wraps (sphere, cloth)
            foot = np.hypot(*np.gradient(col)) + np.hypot(*np.gradient(chart[..., 1] * FH))
            band = hit & (dcol < R / 2)
            far = hit & (dcol > R + 1 + np.minimum(foot, FW / 4))
            d = s1 - s0
            std = float(s0[band].std())
            mad = float(np.abs(d[band]).mean())
            rows.append({"object": obj, "band_pixels": int(band.sum()), "band_std": std, "mean_abs_change": mad,
                         "ratio": mad / std if std > 0 else float("nan"), "band_mean_change": float(d[band].mean()),
                         "band_mean_before": float(s0[band].mean()),
                         "max_change_outside": float(np.abs(d[far]).max()) if far.any() else float("nan")})
    finally:
        page.close()
        server.shutdown()
    return rows


def state_means(browser, source, states):
    """Mean 8-bit brightness of the fabric's pixels at the default view per state, the exposure held
    (metered on the first state)."""
    from pilefit.viewer.headless import open_page as open_viewer, shot

    pf = "window.pilefit"
    server, page = open_viewer(browser, source)
    try:
        page.evaluate(f"{pf}.setSupersampling(1, 1)")  # the chart: which pixels show the fabric
        hit = read_chart(page)[..., 2] > 0.5
        page.evaluate(f"{pf}.setSupersampling(2, 1)")
        out, exposure = [], None
        for s in states:
            page.evaluate(f"(s) => {pf}.reset(s)", s)
            page.wait_for_timeout(300)
            e = page.evaluate(f"{pf}.info().exposure")
            exposure = e if exposure is None else exposure
            out.append((s, float(shot(page)[hit].mean()), e == exposure))
        return out
    finally:
        page.close()
        server.shutdown()


def main(argv=None):
    from playwright.sync_api import sync_playwright

    from pilefit.btf.synth import fits_to_params, synthetic_params
    from pilefit.states import STATES
    from pilefit.textures import write_texture
    from pilefit.viewer.headless import CHROMIUM, FLAGS, TIMEOUT_MS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fits", default=str(ROOT.parent / "shared" / "data" / "alcantara-fits"),
                    help="folder of the real fits (top_left.npz, bottom_right.npz); skipped when absent")
    ap.add_argument("--objects", default="plane,sphere,cloth")
    a = ap.parse_args(argv)
    objects = a.objects.split(",")
    cases = []
    with tempfile.TemporaryDirectory() as work:
        built = Path(work) / "suede"
        built.mkdir()
        for s in STATES:
            p = synthetic_params(64, 64, s, 0, fabric="suede")
            p["psnr"] = np.full((64, 64), 30.0, np.float32)
            write_texture(built / f"{s}.exr", p)
        cases.append(("built-in suede (stroke direction)", built, None, None))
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
                for name, source, start, target in cases:
                    for r in measure(ctx, source, start, target, objects):
                        print(f"| {name} | {r['object']} | {r['band_std']:.1f} | {r['mean_abs_change']:.1f} | "
                              f"{r['ratio']:.2f} | {r['band_mean_change']:+.1f} (from {r['band_mean_before']:.1f}) | "
                              f"{r['max_change_outside']:.0f} |", flush=True)
            finally:
                ctx.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
