"""The WebGL2 viewer in headless Chromium (Debian's ``chromium`` + PyPI ``playwright``).

Needs Chromium (``apt-get install chromium``; ``$PILEFIT_CHROMIUM`` overrides the path) and the
``playwright`` package (no ``playwright install``: it launches the system Chromium); the whole
module is skipped with the reason otherwise. Only 127.0.0.1 is used; every wait has a
timeout. Artefacts (a screenshot of a brushed fabric) go to ``results/test-artifacts/``.
"""

import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from pilefit import brush, model, render
from pilefit.cli import main
from pilefit.states import STATES
from pilefit.textures import read_texture, write_texture

#: The browser: $PILEFIT_CHROMIUM, else chromium on PATH, else Debian's /usr/bin/chromium.
CHROMIUM = os.environ.get("PILEFIT_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
TIMEOUT_MS = 30_000
ARTIFACTS = Path(__file__).resolve().parents[1] / "results" / "test-artifacts"

#: Shader vs compiled renderer: |gpu - cpu| <= RTOL |cpu| + ATOL_REL max(cpu) (float32 GPU arithmetic).
RTOL, ATOL_REL = 2e-3, 2e-5

sync_api = pytest.importorskip("playwright.sync_api", reason="PyPI playwright is not installed (extra 'browser')")
if not Path(CHROMIUM).is_file():
    pytest.skip(f"chromium not found at {CHROMIUM} (apt-get install chromium)", allow_module_level=True)


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=CHROMIUM, args=FLAGS,
            headless=True, viewport={"width": 1400, "height": 1100})
        ctx.set_default_timeout(TIMEOUT_MS)
        try:
            yield ctx
        finally:
            ctx.close()


def open_viewer(browser, source, canvas=256):
    from pilefit.viewer.server import start_background

    server, url = start_background(source)
    assert url.startswith("http://127.0.0.1:")
    page = browser.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{url}?canvas={canvas}", timeout=TIMEOUT_MS)
    page.wait_for_function("window.pilefit && (window.pilefit.ready || window.pilefit.error)", timeout=TIMEOUT_MS)
    err = page.evaluate("window.pilefit.error")
    if err:
        server.shutdown()
        pytest.fail(f"viewer failed to start: {err} {errors}")
    return server, page


@pytest.fixture(scope="module")
def textures(tmp_path_factory):
    """Eight demo states (48 x 64: not square, to catch transpositions) written as float32 EXR."""
    d = tmp_path_factory.mktemp("states")
    for s, p in zip(STATES, brush.demo_states((48, 64), seed=11)):
        write_texture(d / f"{s}.exr", p)
    return d


@pytest.fixture(scope="module")
def viewer(browser, textures):
    server, page = open_viewer(browser, textures)
    yield page
    page.close()
    server.shutdown()


def read_state(page):
    st = page.evaluate("window.pilefit.readState()")
    H, W = st["height"], st["width"]
    out = {k: np.asarray(st[k], np.float64).reshape(H, W, -1) for k in ("stretch", "kd", "ks", "basis")}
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


DOC = {"initial_state": "top_right", "radius": 9,
       "strokes": [{"points": [[4, 30], [20, 26.5], [40, 24], [60, 28]]},
                   {"points": [[32, 44], [30, 20], [34, 3]], "radius": 6, "strength": 0.6}],
       "edit": {"kd_tint": [1.0, 0.7, 0.5], "ks_tint": [0.9, 1.0, 1.1], "smoothness": 0.8, "anisotropy": 0.7}}


def test_replay_matches_pilefit_brush(viewer, textures, tmp_path):
    """The same stroke list through `pilefit brush` and through the viewer gives the same textures."""
    (tmp_path / "s.json").write_text(json.dumps(DOC))
    out = tmp_path / "b.exr"
    assert main(["brush", str(textures), "--strokes", str(tmp_path / "s.json"), "-o", str(out)]) == 0
    cli = read_texture(out, require=("stretch",))
    viewer.evaluate("(d) => window.pilefit.replay(d)", DOC)
    got = read_state(viewer)
    np.testing.assert_allclose(got["stretch"], cli["stretch"], atol=1e-7)  # EXR stores float32
    _, V = brush.brush_states(brush.load_states([textures])[0], DOC)
    np.testing.assert_allclose(got["stretch"], V, atol=1e-12)  # JS float64 == numba float64
    assert_params_close(got, cli)


def test_shader_matches_compiled_renderer(viewer, textures):
    """WebGL eq. 5 (+ blend + edits) vs pilefit.render.render_flat of the brushed textures."""
    viewer.evaluate("(d) => window.pilefit.replay(d)", DOC)
    params, _ = brush.brush_states(brush.load_states([textures])[0], DOC)
    worst = 0.0
    for light, view in [((30, 20), (0, 0)), ((45, 135), (52.5, 315)), ((60, 200), (60, 20)),
                        ((75, 0), (11, 15)), ((23.5, 300), (67.5, 120))]:
        gpu = render_gpu(viewer, light, view, (48, 64))
        cpu = render.render_flat(params, render.direction(*light), render.direction(*view)).astype(np.float64)
        err = np.abs(gpu - cpu)
        bound = RTOL * np.abs(cpu) + ATOL_REL * cpu.max()
        assert np.all(err <= bound), f"light {light} view {view}: max rel err {np.max(err / (np.abs(cpu) + 1e-30))}"
        worst = max(worst, float(np.max(err / np.maximum(np.abs(cpu), 1e-3 * cpu.max()))))
    print(f"\nshader vs compiled renderer: max relative error {worst:.2e} (tolerance {RTOL:g})")


def test_mouse_drag_brushes_only_the_stroke(viewer, textures, tmp_path):
    from PIL import Image

    viewer.evaluate("window.pilefit.reset(0)")
    before = read_state(viewer)
    canvas = viewer.locator("#view")
    shot0 = np.asarray(Image.open(io.BytesIO(canvas.screenshot())).convert("RGB"))
    box = canvas.bounding_box()
    H, W = 48, 64

    def client(x, y):  # texel coordinates -> page coordinates
        return box["x"] + (x + 0.5) / W * box["width"], box["y"] + (y + 0.5) / H * box["height"]

    viewer.mouse.move(*client(8, 30))
    viewer.mouse.down()
    for k in range(1, 21):
        viewer.mouse.move(*client(8 + 2.4 * k, 30 - 0.5 * k))
    viewer.mouse.up()
    viewer.wait_for_timeout(100)
    after = read_state(viewer)
    doc = viewer.evaluate("window.pilefit.exportStrokes()")
    assert len(doc["strokes"]) == 1 and len(doc["strokes"][0]["points"]) >= 10
    pts = np.asarray(doc["strokes"][0]["points"])
    radius = doc["strokes"][0]["radius"]
    # distance of every texel to the recorded polyline
    rows, cols = np.indices((H, W))
    P = np.stack([cols, rows], -1).reshape(-1, 1, 2).astype(float)
    a, b = pts[:-1][None], pts[1:][None]
    ab = b - a
    t = np.clip(np.sum((P - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-18), 0, 1)
    dist = np.min(np.linalg.norm(P - (a + t[..., None] * ab), axis=-1), axis=1).reshape(H, W)
    inside, outside = dist < radius - 0.5, dist > radius
    changed = np.any(np.abs(after["stretch"] - before["stretch"]) > 1e-9, -1)
    assert changed[dist < 0.5 * radius].all() and not changed[outside].any()
    dS = np.abs(model.sggx_matrix(after["basis"], after["sigma"]) - model.sggx_matrix(before["basis"], before["sigma"]))
    assert np.all(dS.max(axis=(-1, -2))[dist < 0.5 * radius] > 1e-3)
    for k in ("kd", "ks", "sigma", "basis"):
        assert np.array_equal(after[k][outside], before[k][outside]), k
    # rendered pixels: changed on the stroke, identical far from it
    shot1 = np.asarray(Image.open(io.BytesIO(canvas.screenshot())).convert("RGB"))
    ch, cw = shot1.shape[:2]
    prow = np.minimum((np.arange(ch) + 0.5) / ch * H, H - 1).astype(int)
    pcol = np.minimum((np.arange(cw) + 0.5) / cw * W, W - 1).astype(int)
    pdist = dist[prow[:, None], pcol[None, :]]
    diff = np.any(shot1 != shot0, -1)
    assert not diff[pdist > radius + 1].any(), "pixels far from the stroke changed"
    assert diff[pdist < 0.5 * radius].mean() > 0.5, "the brushed region did not change on screen"
    # per-texel shading + nearest blit (default) == shading every canvas pixel
    viewer.evaluate("window.pilefit.setShading('pixel')")
    viewer.wait_for_timeout(100)
    shot2 = np.asarray(Image.open(io.BytesIO(canvas.screenshot())).convert("RGB"))
    viewer.evaluate("window.pilefit.setShading('texel')")
    assert np.array_equal(shot2, shot1)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    viewer.screenshot(path=str(ARTIFACTS / "viewer_brushed.png"))
    # the exported stroke, replayed by `pilefit brush`, gives the viewer's textures
    (tmp_path / "s.json").write_text(json.dumps(doc))
    out = tmp_path / "m.exr"
    assert main(["brush", str(textures), "--strokes", str(tmp_path / "s.json"), "-o", str(out)]) == 0
    cli = read_texture(out, require=("stretch",))
    np.testing.assert_allclose(after["stretch"], cli["stretch"], atol=1e-7)
    assert_params_close(after, cli)


def test_angle_sweep_has_no_seams(browser):
    """Texel i brushed toward 360 i / N degrees: GPU == CPU, and continuous in the angle."""
    base = brush.demo_states((1, 1), seed=12)
    H, W = 16, 192
    states = [{k: np.broadcast_to(v[0, 0], (H, W) + v.shape[2:]).copy() for k, v in s.items()} for s in base]
    server, page = open_viewer(browser, states, canvas=192)
    try:
        ang = np.radians(np.arange(H * W) * 360.0 / (H * W))
        V = np.stack([np.cos(ang), np.sin(ang)], -1).reshape(H, W, 2)
        page.evaluate("(v) => window.pilefit.setStretch(v)", V.ravel().tolist())
        light, view = (40, 30), (30, 200)
        gpu = render_gpu(page, light, view, (H, W)).reshape(-1, 3)
        params = brush.blend_states(brush.stack_states([{k: v.astype(np.float32) for k, v in s.items()}
                                                        for s in states]), V)
        cpu = render.render_flat(params, render.direction(*light), render.direction(*view)).reshape(-1, 3)
        np.testing.assert_allclose(gpu, cpu, rtol=RTOL, atol=ATOL_REL * cpu.max())
        jumps_gpu = np.abs(np.diff(gpu, axis=0)).max()
        jumps_cpu = np.abs(np.diff(cpu, axis=0)).max()
        spread = cpu.max() - cpu.min()
        assert spread > 20 * jumps_cpu  # the sweep really varies, in small steps
        assert jumps_gpu <= 1.5 * jumps_cpu + 2 * ATOL_REL * cpu.max()
    finally:
        page.close()
        server.shutdown()


@pytest.mark.slow
def test_fps_while_brushing_1024(browser):
    """Frames per second of brush + upload + full draw on a 1024 x 1024 canvas (printed)."""
    server, page = open_viewer(browser, brush.demo_states((256, 256), seed=13), canvas=1024)
    try:
        page.evaluate("window.pilefit.benchmark(3)")  # warm-up (shader compilation)
        info = page.evaluate("window.pilefit.info()")
        print(f"\nviewer FPS while brushing, 1024x1024 canvas, 256x256 texels, radius 15, "
              f"{info['renderer']} (headless, software SwiftShader):")
        for frames, opts in ((10, {"shading": "pixel"}), (30, {"shading": "texel"}),
                             (60, {"shading": "texel", "dirtyOnly": True})):
            res = page.evaluate("([n, o]) => window.pilefit.benchmark(n, o)", [frames, opts])
            assert res["canvas"] == [1024, 1024] and res["fps"] > 0.5
            print(f"  {res['fps']:7.1f} frames/s  shading per {res['shading']}, "
                  f"{'dirty rectangle' if res['dirtyOnly'] else 'full frame'} "
                  f"({res['frames']} frames in {res['seconds']:.2f} s)")
        # after the dirty-rectangle frames the canvas equals a full redraw of the same state
        from PIL import Image

        canvas = page.locator("#view")
        incremental = np.asarray(Image.open(io.BytesIO(canvas.screenshot())).convert("RGB"))
        page.evaluate("window.pilefit.setShading('texel')")
        page.wait_for_timeout(200)
        full = np.asarray(Image.open(io.BytesIO(canvas.screenshot())).convert("RGB"))
        assert np.array_equal(incremental, full)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        Image.fromarray(full).save(ARTIFACTS / "viewer_1024.png")
    finally:
        page.close()
        server.shutdown()


def test_server_routes_and_localhost_only(textures):
    import urllib.error
    import urllib.request

    from pilefit.viewer.server import make_server, start_background

    server, url = start_background(textures)
    try:
        assert server.server_address[0] == "127.0.0.1"
        man = json.loads(urllib.request.urlopen(url + "api/manifest.json", timeout=10).read())
        assert (man["width"], man["height"], man["states"]) == (64, 48, list(STATES))
        blob = np.frombuffer(urllib.request.urlopen(url + "api/states.bin", timeout=10).read(), "<f4")
        packed = blob.reshape(3, 8, 48, 64, 4)
        ref = read_texture(textures / "bottom_left.exr")
        np.testing.assert_array_equal(packed[2, 1], ref["basis"])
        np.testing.assert_array_equal(packed[0, 1, ..., 3], ref["sigma"][..., 0])
        for bad in ("../server.py", "server.py", "nope"):
            with pytest.raises(urllib.error.HTTPError):
                urllib.request.urlopen(url + bad, timeout=10)
    finally:
        server.shutdown()
    with pytest.raises(ValueError, match="no such results directory"):
        make_server(textures / "nope")
