"""Benchmark: frames per second of the WebGL2 viewer while brushing (pilefit.viewer).

Run: ``.venv/bin/python benchmarks/bench_viewer.py [--size N] [--frames F] [--samples 1,2]``

On the synthetic Alcantara of ``make run`` (:func:`pilefit.btf.synth.synthetic_params`,
``size x size``, seed 0), in headless Chromium (Debian's ``chromium`` or ``$PILEFIT_CHROMIUM``,
driven by PyPI ``playwright``; WebGL runs on the software rasteriser SwiftShader unless the
machine lends Chromium a GPU): per object (plane, sphere, cloth) and samples per pixel, the
viewer's ``window.pilefit.benchmark(F)`` brushes one capsule segment along a circle, uploads the
changed rows and draws a full frame, F times; printed are frames per second, the canvas and
the renderer. The page is served on 127.0.0.1 only. The machine may be shared: the load average
is printed with the results. (This replaces the frame-rate print of the viewer tests, which now
check only that the frames are drawn and change while brushing.)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

from pilefit.states import STATES
from pilefit.viewer.headless import CHROMIUM, FLAGS

TIMEOUT_MS = 300_000


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=64, help="texels per side of the states (default 64)")
    ap.add_argument("--frames", type=int, default=5, help="frames per measurement (default 5)")
    ap.add_argument("--samples", default="1,2", help="samples per pixel and axis, comma-separated (default 1,2)")
    ap.add_argument("--objects", default="plane,sphere,cloth")
    a = ap.parse_args()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sys.exit("PyPI playwright is not installed (extra 'browser')")
    if not os.path.isfile(CHROMIUM):
        sys.exit(f"chromium not found at {CHROMIUM} (apt-get install chromium, or set $PILEFIT_CHROMIUM)")
    import numpy as np

    from pilefit.btf.synth import synthetic_params
    from pilefit.viewer.server import start_background

    states = [{k: v.astype(np.float64) for k, v in synthetic_params(a.size, a.size, s, 0).items()} for s in STATES]
    server, url = start_background(states)
    try:
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=FLAGS, headless=True,
                                                       viewport={"width": 1300, "height": 820})
            ctx.set_default_timeout(TIMEOUT_MS)
            try:
                page = ctx.new_page()
                page.goto(url, timeout=TIMEOUT_MS)
                page.wait_for_function("window.pilefit && (window.pilefit.ready || window.pilefit.error)")
                err = page.evaluate("window.pilefit.error")
                if err:
                    sys.exit(f"viewer failed to start: {err}")
                page.evaluate("window.pilefit.benchmark(1)")  # warm-up (shader compilation)
                info = page.evaluate("window.pilefit.info()")
                print(f"load average {os.getloadavg()[0]:.2f}, states {a.size}x{a.size}, canvas {info['canvas']}, "
                      f"renderer {info['renderer']} (headless Chromium)")
                for obj in a.objects.split(","):
                    page.evaluate(f"window.pilefit.setObject('{obj}')")
                    for ss in (int(s) for s in a.samples.split(",")):
                        page.evaluate(f"window.pilefit.setSupersampling({ss}, 1)")
                        res = page.evaluate(f"window.pilefit.benchmark({a.frames})")
                        print(f"{obj:6s} {ss * ss:2d} sample(s)/px: {res['fps']:7.2f} frames/s while brushing "
                              f"(field {res['field']}, {res['frames']} frames in {res['seconds']:.2f} s)")
            finally:
                ctx.close()
    finally:
        server.shutdown()
        server.server_close()


if __name__ == "__main__":
    main()
