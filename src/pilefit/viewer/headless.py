"""The viewer in headless Chromium: the browser, opening the page, reading its frame back.

What the viewer's tests (``tests/viewer_support.py``), its benchmarks (``benchmarks/bench_viewer.py``,
``benchmarks/bench_trails.py``) and the cross-renderer comparison (:mod:`pilefit.crossrender`) drive:
the system Chromium (``$PILEFIT_CHROMIUM``, else ``chromium`` on ``PATH``, else Debian's) through
PyPI ``playwright`` (no ``playwright install``), on 127.0.0.1 only.
"""

from __future__ import annotations

import io
import os
import shutil

import numpy as np

__all__ = ["CHROMIUM", "FLAGS", "TIMEOUT_MS", "open_page", "shot", "read_scene"]

#: The browser: $PILEFIT_CHROMIUM, else chromium on PATH, else Debian's /usr/bin/chromium.
CHROMIUM = os.environ.get("PILEFIT_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
#: Headless, no sandbox (containers run as root), no GPU, nothing that reaches the network.
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
#: Every wait's limit, milliseconds.
TIMEOUT_MS = 120_000


def open_page(browser, source, query="", canvas=(800, 600), timeout_ms=TIMEOUT_MS, **server_kwargs):
    """Serve ``source`` with the viewer (:func:`pilefit.viewer.server.start_background`) and open it
    in ``browser`` (a playwright browser or context); returns ``(server, page)``.

    ``canvas`` (w, h) fixes the canvas size (None: it follows the window) unless ``query`` sets it.
    RuntimeError (server and page closed) when the viewer reports an error or the page throws.
    """
    from .server import start_background

    if canvas and not any(k in query for k in ("w=", "h=", "canvas=")):
        query = f"w={canvas[0]}&h={canvas[1]}" + (f"&{query}" if query else "")
    server, url = start_background(source, **server_kwargs)
    if not url.startswith("http://127.0.0.1:"):
        server.shutdown()
        raise RuntimeError(f"the viewer serves {url}, not 127.0.0.1")
    page = browser.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{url}?{query}", timeout=timeout_ms)
    page.wait_for_function("window.pilefit && (window.pilefit.ready || window.pilefit.error)", timeout=timeout_ms)
    err = page.evaluate("window.pilefit.error")
    if err or errors:
        page.close()
        server.shutdown()
        raise RuntimeError(f"viewer failed to start: {err} {errors}")
    return server, page


def shot(page):
    """Screenshot of the canvas as the browser composites it (the on-screen frame-rate text hidden),
    8-bit RGB as float64 (h, w, 3)."""
    from PIL import Image

    page.evaluate("document.getElementById('hud').style.visibility = 'hidden'")
    png = page.locator("#view").screenshot()
    page.evaluate("document.getElementById('hud').style.visibility = 'visible'")
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), np.float64)


def read_scene(page):
    """The viewer's linear radiance (h, w, 3) and per-pixel chart (h, w, 4: field u, v in [0, 1],
    whether the pixel shows the fabric, ...) of the current frame."""
    sc = page.evaluate("window.pilefit.readScene()")
    h, w = sc["height"], sc["width"]
    return (np.asarray(sc["radiance"], np.float64).reshape(h, w, 3),
            np.asarray(sc["chart"], np.float64).reshape(h, w, 4))
