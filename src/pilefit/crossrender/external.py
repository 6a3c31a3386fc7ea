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
import subprocess
import sys
from pathlib import Path

import numpy as np

from ..viewer import headless as _headless
from .scene import LIGHT_INTENSITY, LIGHT_POSITION

__all__ = ["ToolMissing", "CHROMIUM", "CHROMIUM_FLAGS", "render_threejs", "render_blender", "blender_python",
           "render_sample_viewer", "scene_glb", "SAMPLE_VIEWER_SKIP"]

#: The browser and its flags (:mod:`pilefit.viewer.headless`, the viewer's tests use the same).
CHROMIUM, CHROMIUM_FLAGS = _headless.CHROMIUM, _headless.FLAGS
_TIMEOUT_MS = 120_000


class ToolMissing(RuntimeError):
    """An outside renderer is not installed (the message names the install command)."""


def _light():
    return {"position": list(LIGHT_POSITION), "intensity": LIGHT_INTENSITY}


def _browser_page(js_dir, routes):
    """playwright's ``sync_playwright`` and a route handler serving ``http://pilefit.test/...`` from
    ``routes`` (ToolMissing when playwright or Chromium is missing)."""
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


def _as_image(rgb, w, h):
    """A page's flat RGB list (rows top to bottom: the pages flip WebGL's rows) as (h, w, 3)."""
    return np.asarray(rgb, np.float64).reshape(h, w, 3)


def render_threejs(models, js_dir, context=None):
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
    results = _render_pages(js_dir, routes, "three.js", [[f"/model/{i}.glb", int(w), int(h), _light()]
                                                         for i, (_, w, h) in enumerate(models)], context=context)
    images = [_as_image(res.pop("rgb"), w, h) for res, (_, w, h) in zip(results, models)]
    return images, results[0] if results else None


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


def scene_glb(glb_path, out_path, w, h):
    """A copy of an exported ``.glb`` that carries the scene: an orthographic camera (node at
    ``(0, 0, 3)``, glTF cameras look along ``-z`` with ``+y`` up; ``xmag`` 1/2, ``ymag`` h / 2w) and
    a ``KHR_lights_punctual`` point light at :data:`LIGHT_POSITION` of intensity
    :data:`LIGHT_INTENSITY` (the extension's candela, which renderers take as radiant intensity)."""
    import struct

    data = Path(glb_path).read_bytes()
    (jlen,) = struct.unpack_from("<I", data, 12)
    doc = json.loads(data[20:20 + jlen])
    rest = data[20 + jlen:]
    n = len(doc["nodes"])
    doc["cameras"] = [{"type": "orthographic", "orthographic": {"xmag": 0.5, "ymag": 0.5 * h / w,
                                                                "znear": 0.1, "zfar": 10.0}}]
    doc["nodes"] += [{"name": "camera", "camera": 0, "translation": [0.0, 0.0, 3.0]},
                     {"name": "light", "translation": list(LIGHT_POSITION),
                      "extensions": {"KHR_lights_punctual": {"light": 0}}}]
    doc["scenes"][0]["nodes"] += [n, n + 1]
    doc.setdefault("extensions", {})["KHR_lights_punctual"] = {
        "lights": [{"type": "point", "color": [1.0, 1.0, 1.0], "intensity": LIGHT_INTENSITY}]}
    doc["extensionsUsed"] = sorted(set(doc.get("extensionsUsed", [])) | {"KHR_lights_punctual"})
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    out = struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(js) + len(rest)) + struct.pack("<I4s", len(js), b"JSON")
    Path(out_path).write_bytes(out + js + rest)
    return Path(out_path)


def _sample_viewer_environment(folder):
    """What the Sample Viewer's renderer needs even without IBL: a black 32 x 16 Radiance panorama
    (``black.hdr``: adds no light) and the sheen albedo LUT ``lut_sheen_E.png`` (the package does not
    ship it): ``E(n.v, sheen roughness)`` of :func:`pilefit.gltf.brdf.sheen_albedo_table`, columns
    ``n.v`` 0..1, rows the roughness 0..1 (clamped below the table's 0.07), 8-bit grey."""
    from PIL import Image

    from ..gltf.brdf import SHEEN_ROUGHNESS_MIN, sheen_albedo

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    head = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 16 +X 32\n"
    (folder / "black.hdr").write_bytes(head + bytes(32 * 16 * 4))
    n = 32
    lut = np.array([[sheen_albedo(mu, max(a, SHEEN_ROUGHNESS_MIN)) for mu in np.linspace(0, 1, n)]
                    for a in np.linspace(0, 1, n)])
    Image.fromarray(np.round(np.clip(lut, 0, 1) * 255).astype(np.uint8)).save(folder / "lut_sheen_E.png")
    return folder


#: Why the Sample Viewer did not run when it was not asked for.
SAMPLE_VIEWER_SKIP = ("not requested: it builds its environment (cubemaps, GGX and Lambertian prefiltering, "
                      "LUTs) before the first frame, about a minute in Chromium's software WebGL2; "
                      "benchmarks/cross_renderer.py runs it unless --no-sample-viewer")

#: Console errors of the Sample Viewer that do not concern the render: its Draco mesh decoder is
#: looked up even when no mesh is Draco-compressed.
_SAMPLE_VIEWER_BENIGN = ("Failed to initalize DracoDecoder",)

#: The Sample Viewer's output: ``(exposure x)^(1/2.2)`` in 8 bits, clamped at 1.
SAMPLE_VIEWER_GAMMA = 2.2


def render_sample_viewer(models, js_dir, work_dir, exposure=0.2, context=None):
    """The Khronos glTF Sample Viewer's renderer (npm ``@khronosgroup/gltf-viewer``) on ``models``.

    Each model is copied with the scene's camera and light (:func:`scene_glb`) and rendered with
    no IBL, tone map ``NONE`` and ``exposure``; the 8-bit output ``(exposure L)^(1/2.2)`` is
    decoded back to linear radiance. Returns (list of (h, w, 3) images, info dict).
    """
    js_dir = Path(js_dir)
    dist = js_dir / "node_modules" / "@khronosgroup" / "gltf-viewer" / "dist"
    if not (dist / "gltf-viewer.module.js").is_file():
        raise ToolMissing("npm package @khronosgroup/gltf-viewer is not installed (make jsdeps)")
    routes = {"index.html": ("file", js_dir / "cross_sample_viewer.html"), "sv/": ("file", dist)}
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    for i, (path, w, h) in enumerate(models):
        routes[f"model/{i}.glb"] = ("bytes", scene_glb(path, work_dir / f"sv{i}.glb", w, h).read_bytes())
    routes["env/"] = ("file", _sample_viewer_environment(work_dir / "env"))
    info = {"version": json.loads((dist.parent / "package.json").read_text())["version"]}
    results = _render_pages(js_dir, routes, "Sample Viewer", [[f"/model/{i}.glb", int(w), int(h), float(exposure)]
                                                               for i, (_, w, h) in enumerate(models)],
                            console=True, benign=_SAMPLE_VIEWER_BENIGN, context=context)
    images = [(_as_image(res["rgb"], w, h) / 255.0) ** SAMPLE_VIEWER_GAMMA / exposure
              for res, (_, w, h) in zip(results, models)]
    return images, info


def _render_pages(js_dir, routes, name, calls, console=False, benign=(), context=None):
    """Open ``index.html`` of ``routes`` in headless Chromium and return ``window.renderModel(*args)``
    for each ``args`` of ``calls``; page errors (and, with ``console``, console errors not starting
    with one of ``benign``) raise RuntimeError naming the renderer ``name``. ``context``: an open
    playwright browser (context) to use, e.g. a test session's (playwright's sync API cannot be
    started twice in one thread); default: a Chromium of its own."""
    sync_playwright, handle = _browser_page(js_dir, routes)
    if context is not None:
        return _render_in(context.new_page(), handle, name, calls, console, benign)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS, headless=True)
        try:
            return _render_in(browser.new_page(), handle, name, calls, console, benign)
        finally:
            browser.close()


def _render_in(page, handle, name, calls, console, benign):
    """:func:`_render_pages` on an open ``page`` (closed at the end)."""
    try:
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        if console:
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.route("http://pilefit.test/**", handle)  # nothing leaves the machine
        page.goto("http://pilefit.test/index.html", timeout=_TIMEOUT_MS)
        page.wait_for_function("window.ready === true || false", timeout=_TIMEOUT_MS)
        results = [page.evaluate("(a) => window.renderModel(...a)", args) for args in calls]
        errors = [e for e in errors if not e.startswith(tuple(benign))]
        if errors:
            raise RuntimeError(f"{name} page errors: {errors}")
        return results
    finally:
        page.close()


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use benchmarks/cross_renderer.py")
