"""What the viewer tests share (``tests/test_viewer_*.py``): the headless Chromium they drive, the
viewer page and how to read it back, the stroke document of the brushing tests.

The browser tests need Chromium (``apt-get install chromium``; ``$PILEFIT_CHROMIUM`` overrides the
path) and the ``playwright`` package (no ``playwright install``: it launches the system Chromium);
they are skipped with the reason otherwise. The fixtures (``browser``, one per session; the
``textures``, ``terms_textures``, ``synthetic_states`` the pages show; ``viewer``, one page per
test file) are in ``conftest.py``. Only 127.0.0.1 is used; every wait has a timeout. Screenshots
go to ``results/test-artifacts/``.
"""

from pathlib import Path

import numpy as np
import pytest

from pilefit.viewer.headless import CHROMIUM, FLAGS, TIMEOUT_MS, open_page, read_scene, shot  # noqa: F401
ARTIFACTS = Path(__file__).resolve().parents[1] / "results" / "test-artifacts"

#: Shader vs compiled renderer: |gpu - cpu| <= RTOL |cpu| + ATOL_REL max(cpu) (float32 GPU arithmetic).
RTOL, ATOL_REL = 2e-3, 2e-5


def chromium_or_skip():
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"chromium not found at {CHROMIUM} (apt-get install chromium, or `make sysdeps` as root)")
    return pytest.importorskip("playwright.sync_api", reason="PyPI playwright is not installed (extra 'browser')")


def open_viewer(browser, source, query="", canvas=(800, 600), **server_kwargs):
    """Serve ``source`` and open the viewer; ``canvas`` (w, h) fixes the canvas size (the size the
    tests' figures were measured at, with less shading work in software WebGL than a canvas that
    fills the test browser's window); None: the canvas follows the window. A viewer that does not
    start fails the test (:func:`pilefit.viewer.headless.open_page`)."""
    try:
        return open_page(browser, source, query, canvas, **server_kwargs)
    except RuntimeError as exc:
        pytest.fail(str(exc))


def read_canvas(page):
    """The canvas's drawing buffer, 8-bit RGB, exactly as the shaders wrote it."""
    rc = page.evaluate("window.pilefit.readCanvas()")
    return np.asarray(rc["rgb"], np.float64).reshape(rc["height"], rc["width"], 3)

def read_state(page):
    st = page.evaluate("window.pilefit.readState()")
    H, W = st["height"], st["width"]
    out = {k: np.asarray(st[k], np.float64).reshape(H, W, -1) for k in ("stretch", "kd", "ks", "basis", "valid")}
    out["sigma"] = np.concatenate([np.asarray(st["sigma_x"]).reshape(H, W, 1),
                                   np.asarray(st["sigma_y"]).reshape(H, W, 1)], -1)
    return out


def render_gpu(page, light, view, shape):
    img = page.evaluate("([l, v]) => window.pilefit.renderLinear(l, v)", [list(light), list(view)])
    return np.asarray(img, np.float64).reshape(shape + (3,))


def assert_params_close(got, ref):
    for k in ("kd", "ks", "sigma"):
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-5, atol=1e-7, err_msg=k)
    dots = np.abs(np.sum(got["basis"] * np.asarray(ref["basis"]), -1))
    assert dots.min() > 1 - 1e-5, "basis quaternions differ"


def polyline_distance(points, shape):
    """Distance of every texel centre (col, row) of a (H, W) grid to a polyline of (x, y) points."""
    pts = np.asarray(points, np.float64)
    rows, cols = np.indices(shape)
    P = np.stack([cols, rows], -1).reshape(-1, 1, 2).astype(float)
    a, b = pts[:-1][None], pts[1:][None]
    ab = b - a
    t = np.clip(np.sum((P - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-18), 0, 1)
    return np.min(np.linalg.norm(P - (a + t[..., None] * ab), axis=-1), axis=1).reshape(shape)

DOC = {"initial_state": "top_right", "radius": 9,
       "strokes": [{"points": [[4, 30], [20, 26.5], [40, 24], [60, 28]]},
                   {"points": [[32, 44], [30, 20], [34, 3]], "radius": 6, "strength": 0.6}],
       "edit": {"kd_tint": [1.0, 0.7, 0.5], "ks_tint": [0.9, 1.0, 1.1], "smoothness": 0.8, "anisotropy": 0.7}}
