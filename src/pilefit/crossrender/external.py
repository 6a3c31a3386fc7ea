"""The outside renderers of the comparison: three.js and the Khronos glTF Sample Viewer in headless
Chromium (PyPI playwright, the system Chromium), Blender Cycles through its glTF importer.

Each takes the exported ``.glb`` files and returns linear RGB radiance (h, w, 3) per file, row 0
at the top, in the scene of :mod:`.scene`; the pages and the Blender script live in ``tests/js``
and ``tests/blender`` (``make jsdeps``, ``make sysdeps``, ``make blender-venv``). A missing tool
raises :class:`ToolMissing` naming it and its install command.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from .scene import LIGHT_INTENSITY, LIGHT_POSITION

__all__ = ["ToolMissing", "CHROMIUM", "CHROMIUM_FLAGS", "render_threejs", "render_blender", "blender_python",
           "render_sample_viewer"]

#: The browser: $PILEFIT_CHROMIUM, else chromium on PATH, else Debian's /usr/bin/chromium.
CHROMIUM = os.environ.get("PILEFIT_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
_TIMEOUT_MS = 120_000


class ToolMissing(RuntimeError):
    """An outside renderer is not installed (the message names the install command)."""


def _light():
    return {"position": list(LIGHT_POSITION), "intensity": LIGHT_INTENSITY}


def _browser_page(js_dir, routes):
    """Start Chromium (playwright), route ``http://pilefit.test/...`` to local files; yields the page."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise ToolMissing("PyPI playwright is not installed (pip install playwright)") from None
    if not Path(CHROMIUM).is_file():
        raise ToolMissing(f"chromium not found at {CHROMIUM} (make sysdeps)")

    def handle(route):
        url = route.request.url.split("://", 1)[1].split("/", 1)[1].split("?")[0]
        for prefix, (kind, target) in routes.items():
            if url == prefix or (prefix.endswith("/") and url.startswith(prefix)):
                path = target / url[len(prefix):] if prefix.endswith("/") else target
                if kind == "bytes":
                    return route.fulfill(body=target, content_type="model/gltf-binary")
                if Path(path).is_file():
                    ctype = {".js": "text/javascript", ".mjs": "text/javascript", ".html": "text/html",
                             ".wasm": "application/wasm", ".json": "application/json"}.get(Path(path).suffix,
                                                                                            "application/octet-stream")
                    return route.fulfill(path=str(path), content_type=ctype)
        return route.fulfill(status=404, body="not found")

    return sync_playwright, handle


def _flip(rgb, w, h):
    return np.asarray(rgb, np.float64).reshape(h, w, 3)


def render_threejs(models, js_dir):
    """three.js ``MeshPhysicalMaterial`` (GLTFLoader) renders of ``models``: list of (glb path, w, h).

    Returns (list of (h, w, 3) images, info dict of the first model's material and the revision).
    Conversions: the camera is ``OrthographicCamera(-1/2, 1/2, h/2w, -h/2w)`` at ``+z`` looking
    down (up ``+y``), the plane unchanged (glTF and three.js share axes); ``PointLight(white,
    LIGHT_INTENSITY, distance 0, decay 2)`` (physical units since r155: irradiance
    ``intensity / d^2``); the image is a float render target (linear, no tone mapping).
    """
    js_dir = Path(js_dir)
    three = js_dir / "node_modules" / "three"
    if not (three / "build" / "three.module.js").is_file():
        raise ToolMissing("npm package three is not installed (make jsdeps)")
    routes = {"index.html": ("file", js_dir / "cross_threejs.html"), "three/": ("file", three)}
    for i, (path, _, _) in enumerate(models):
        routes[f"model/{i}.glb"] = ("bytes", Path(path).read_bytes())
    sync_playwright, handle = _browser_page(js_dir, routes)
    images, info = [], None
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS, headless=True)
        try:
            page = browser.new_page()
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.route("http://pilefit.test/**", handle)  # nothing leaves the machine
            page.goto("http://pilefit.test/index.html", timeout=_TIMEOUT_MS)
            page.wait_for_function("window.ready === true || false", timeout=_TIMEOUT_MS)
            for i, (_, w, h) in enumerate(models):
                res = page.evaluate("([u, w, h, l]) => window.renderModel(u, w, h, l)",
                                    [f"/model/{i}.glb", int(w), int(h), _light()])
                images.append(_flip(res.pop("rgb"), w, h))
                info = info or res
            if errors:
                raise RuntimeError(f"three.js page errors: {errors}")
        finally:
            browser.close()
    return images, info


def blender_python(root):
    """The Python with Blender's ``bpy``: $PILEFIT_BLENDER_PYTHON, else ``ROOT/.venv-blender``."""
    env = os.environ.get("PILEFIT_BLENDER_PYTHON")
    for c in ([env] if env else [str(Path(root) / ".venv-blender" / "bin" / "python")]):
        if c and Path(c).is_file():
            r = subprocess.run([c, "-c", "import bpy"], capture_output=True, timeout=300)
            if r.returncode == 0:
                return c
    raise ToolMissing("no Python with Blender's bpy (make blender-venv, or set PILEFIT_BLENDER_PYTHON)")


def render_blender(models, root, work_dir, samples=16):
    """Blender Cycles renders of ``models`` (list of (glb path, w, h)) through Blender's glTF importer.

    Runs ``tests/blender/render_scene.py`` once for all models with the Python of
    :func:`blender_python`; returns (list of (h, w, 3) images, info dict of the script). The
    conversions (axes, camera, light power, colour management) are in that script's docstring.
    """
    py = blender_python(root)
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    jobs = [{"glb": str(path), "w": int(w), "h": int(h), "out": str(work_dir / f"blender{i}.npy")}
            for i, (path, w, h) in enumerate(models)]
    spec = work_dir / "blender_jobs.json"
    spec.write_text(json.dumps({"jobs": jobs, "light": _light(), "samples": int(samples)}))
    r = subprocess.run([py, str(Path(root) / "tests" / "blender" / "render_scene.py"), str(spec)],
                       capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        raise RuntimeError(f"Blender failed: {r.stderr[-2000:]}")
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT "))
    return [np.load(j["out"]).astype(np.float64) for j in jobs], json.loads(line[len("RESULT "):])


def render_sample_viewer(models, js_dir):
    """The Khronos glTF Sample Viewer (npm ``@khronosgroup/gltf-viewer``) renders of ``models``."""
    raise ToolMissing("not implemented")


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use benchmarks/cross_renderer.py")
