"""Does a stroke read as a trail? One default stroke in the viewer, measured per object.

The measure of ``benchmarks/bench_trails.py`` and ``tests/test_viewer_trails.py`` (docs/viewer.md,
"Does a stroke read as a trail?"): the viewer in headless Chromium (:mod:`.headless`) at its
default view and brush; one full-strength stroke of the default radius across the view, along
the chart's s axis (the texture's columns, the sphere's equator) through the field point seen at
the centre of the canvas. Over the band (the pixels whose field texel lies within radius / 2 of
the stroke; 8-bit sRGB, mean of the channels): the band's pixel standard deviation before the
stroke, the mean absolute change and their ratio (the trail reads when it is at least 1), the
band's mean change, and the largest change farther than radius + 1 texel + 3 footprints of the
pixel from the stroke (the footprint by the filter's own rule, :func:`pilefit.lod.screen_lod`,
wrapped at the field's seam; what the trilinear filter can reach; 0: nothing outside the stroke
changes).
"""

from __future__ import annotations

import numpy as np

from ..lod import screen_lod
from .headless import open_page, read_scene, shot

__all__ = ["measure", "state_means"]

def read_chart(page):
    """Per pixel: the field coordinates (u, v in [0, 1]) it shows and whether it shows the fabric."""
    return read_scene(page)[1]


def measure(browser, source, start, target, objects):
    """One default stroke per object: the band's statistics before and after it.

    Parameters
    ----------
    browser : playwright browser or context
    source : folder of state textures (as ``pilefit view`` takes)
    start : str or None   the start state (None: the viewer's default)
    target : str or None  the stroke's target state (None: the stroke's direction)
    objects : sequence of str   ``plane``, ``sphere``, ``cloth``

    Returns
    -------
    list of dict per object: ``band_pixels``, ``band_std``, ``mean_abs_change``, ``ratio``,
    ``band_mean_change``, ``band_mean_before``, ``max_change_outside`` (8-bit levels) and the
    screenshots ``before``, ``after`` (h, w, 3).
    """
    pf = "window.pilefit"
    rows = []
    server, page = open_page(browser, source)
    try:
        for obj in objects:
            page.evaluate(f"(s) => {pf}.reset(s === null ? undefined : s)", start)
            page.evaluate(f"(o) => {pf}.setObject(o)", obj)
            info = page.evaluate(f"{pf}.info()")
            FW, FH = info["field"]
            ss = info["supersampling"]  # the viewer's default samples, restored for the screenshots
            page.evaluate(f"{pf}.setSupersampling(1, 1)")  # the chart of every pixel centre
            chart = read_chart(page)
            page.evaluate(f"([a, b]) => {pf}.setSupersampling(a, b)", ss)
            page.wait_for_timeout(300)
            c0 = shot(page)
            s0 = c0.mean(-1)
            # the stroke a user makes: across what the view shows, along the chart's s (the
            # texture's columns; the sphere's equator), through the point seen at the centre
            R = page.evaluate(f"{pf}.exportStrokes().radius")
            cy, cx = chart.shape[0] // 2, chart.shape[1] // 2
            if not chart[cy, cx, 2] > 0.5:
                raise RuntimeError(f"{obj}: the centre of the view does not show the fabric")
            y = float(chart[cy, cx, 1] * FH)
            stroke = {"points": [[-30, y], [FW + 30, y]]}
            if target:
                stroke["target"] = target
            doc = {"initial_state": start or page.evaluate(f"{pf}.exportStrokes().initial_state"), "radius": R,
                   "strokes": [stroke]}
            page.evaluate(f"(d) => {pf}.importStrokes(d)", doc)
            page.wait_for_timeout(300)
            c1 = shot(page)
            s1 = c1.mean(-1)
            hit = chart[..., 2] > 0.5
            row = chart[..., 1] * FH  # field rows (texel centres at i + 0.5)
            drow = np.abs((np.floor(row) + 0.5 - y + FH / 2) % FH - FH / 2)
            # the pixel's footprint in field texels, by the rule of the filter (wrapped at the seam)
            foot = np.exp2(screen_lod(chart[..., 0] * FW, row, hit, period=(FW, FH)))  # -inf -> 0
            band = hit & (drow < R / 2)
            # the trilinear filter's coarser level has texels of up to 2 footprints and its
            # bilinear taps reach 1.5 of them: a stroke changes what lies within 3 footprints
            far = hit & (drow > R + 1 + 3.0 * foot)
            d = s1 - s0
            std = float(s0[band].std())
            mad = float(np.abs(d[band]).mean())
            rows.append({"object": obj, "band_pixels": int(band.sum()), "band_std": std, "mean_abs_change": mad,
                         "ratio": mad / std if std > 0 else float("nan"), "band_mean_change": float(d[band].mean()),
                         "band_mean_before": float(s0[band].mean()),
                         "max_change_outside": float(np.abs(d[far]).max()) if far.any() else float("nan"),
                         "before": c0, "after": c1})
    finally:
        page.close()
        server.shutdown()
    return rows


def state_means(browser, source, states):
    """Mean 8-bit brightness of the fabric's pixels at the default view per state, the exposure held
    (metered on the first state): [(state, mean, whether the exposure stayed)]."""

    pf = "window.pilefit"
    server, page = open_page(browser, source)
    try:
        ss = page.evaluate(f"{pf}.info()")["supersampling"]  # the viewer's default, restored below
        page.evaluate(f"{pf}.setSupersampling(1, 1)")  # the chart: which pixels show the fabric
        hit = read_chart(page)[..., 2] > 0.5
        page.evaluate(f"([a, b]) => {pf}.setSupersampling(a, b)", ss)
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
