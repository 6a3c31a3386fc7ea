"""The WebGL2 viewer in headless Chromium (Debian's ``chromium`` + PyPI ``playwright``), and its server.

The browser tests need Chromium (``apt-get install chromium``; ``$PILEFIT_CHROMIUM`` overrides the
path) and the ``playwright`` package (no ``playwright install``: it launches the system Chromium);
they are skipped with the reason otherwise. The server and mesh tests need neither. Only
127.0.0.1 is used; every wait has a timeout. Screenshots go to ``results/test-artifacts/``.
"""

import io
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from pilefit import brush, model, render
from pilefit.cli import main
from pilefit.states import STATES
from pilefit.textures import read_texture, write_texture
from pilefit.viewer import scene

#: The browser: $PILEFIT_CHROMIUM, else chromium on PATH, else Debian's /usr/bin/chromium.
CHROMIUM = os.environ.get("PILEFIT_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
TIMEOUT_MS = 120_000
ARTIFACTS = Path(__file__).resolve().parents[1] / "results" / "test-artifacts"

#: Shader vs compiled renderer: |gpu - cpu| <= RTOL |cpu| + ATOL_REL max(cpu) (float32 GPU arithmetic).
RTOL, ATOL_REL = 2e-3, 2e-5

#: Brightness change (8-bit sRGB, mean over the band within radius / 2 of the stroke) of a
#: full-strength stroke at the default view of the viewer before this one (main at 287cbb2),
#: on the synthetic Alcantara (pilefit.btf.synth.synthetic_params, 64 x 64, seed 0): the
#: largest of its strokes, center_left -> center_right, 58.4 -> 51.7 at light (30, 0), view
#: (0, 0), exposure 0 (the stroke center_left -> bottom_center of the test below gave -4.6).
TODAY = 6.6


def _chromium_or_skip():
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"chromium not found at {CHROMIUM} (apt-get install chromium, or `make sysdeps` as root)")
    return pytest.importorskip("playwright.sync_api", reason="PyPI playwright is not installed (extra 'browser')")


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    sync_api = _chromium_or_skip()
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=CHROMIUM, args=FLAGS,
            headless=True, viewport={"width": 1300, "height": 820})
        ctx.set_default_timeout(TIMEOUT_MS)
        try:
            yield ctx
        finally:
            ctx.close()


def open_viewer(browser, source, query="", **server_kwargs):
    from pilefit.viewer.server import start_background

    server, url = start_background(source, **server_kwargs)
    assert url.startswith("http://127.0.0.1:")
    page = browser.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{url}?{query}", timeout=TIMEOUT_MS)
    page.wait_for_function("window.pilefit && (window.pilefit.ready || window.pilefit.error)", timeout=TIMEOUT_MS)
    err = page.evaluate("window.pilefit.error")
    if err or errors:
        page.close()
        server.shutdown()
        pytest.fail(f"viewer failed to start: {err} {errors}")
    return server, page


def shot(page):
    """Screenshot of the canvas as the browser composites it (the on-screen frame-rate text hidden)."""
    from PIL import Image

    page.evaluate("document.getElementById('hud').style.visibility = 'hidden'")
    png = page.locator("#view").screenshot()
    page.evaluate("document.getElementById('hud').style.visibility = 'visible'")
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), np.float64)


def read_canvas(page):
    """The canvas's drawing buffer, 8-bit RGB, exactly as the shaders wrote it."""
    rc = page.evaluate("window.pilefit.readCanvas()")
    return np.asarray(rc["rgb"], np.float64).reshape(rc["height"], rc["width"], 3)


@pytest.fixture(scope="module")
def textures(tmp_path_factory):
    """Eight demo states (48 x 64: not square, to catch transpositions) written as float32 EXR."""
    d = tmp_path_factory.mktemp("states")
    for s, p in zip(STATES, brush.demo_states((48, 64), seed=11)):
        write_texture(d / f"{s}.exr", p)
    return d


@pytest.fixture(scope="module")
def terms_textures(tmp_path_factory):
    """The demo states of :func:`textures` with light-transport channels (masking, multiscatter
    random in [0, 1] per texel and state), written as float32 EXR."""
    d = tmp_path_factory.mktemp("terms_states")
    rng = np.random.default_rng(13)
    for s, p in zip(STATES, brush.demo_states((48, 64), seed=11)):
        write_texture(d / f"{s}.exr", dict(p, masking=rng.uniform(0, 1, (48, 64)), multiscatter=rng.uniform(0, 1, (48, 64))))
    return d


@pytest.fixture(scope="module")
def synthetic_states():
    """The ground truth of `make run`'s synthetic dataset (64 x 64, seed 0), float64."""
    from pilefit.btf.synth import synthetic_params

    return [{k: v.astype(np.float64) for k, v in synthetic_params(64, 64, s, 0).items()} for s in STATES]


@pytest.fixture(scope="module")
def viewer(browser, textures):
    """The plane with the field equal to the texture (one repeat), one sample per pixel."""
    server, page = open_viewer(browser, textures, "repeats=1&ss=1&w=256&h=192")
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


def read_scene(page):
    sc = page.evaluate("window.pilefit.readScene()")
    h, w = sc["height"], sc["width"]
    return (np.asarray(sc["radiance"], np.float64).reshape(h, w, 3),
            np.asarray(sc["chart"], np.float64).reshape(h, w, 4))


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


# --------------------------------------------------------------------------- browser: model


def test_replay_matches_pilefit_brush(viewer, textures, tmp_path):
    """The same stroke list through `pilefit brush` and through the viewer gives the same textures."""
    (tmp_path / "s.json").write_text(json.dumps(DOC))
    out = tmp_path / "b.exr"
    assert main(["brush", str(textures), "--strokes", str(tmp_path / "s.json"), "-o", str(out)]) == 0
    cli = read_texture(out, require=("stretch",))
    viewer.evaluate("(d) => window.pilefit.importStrokes(d)", DOC)
    got = read_state(viewer)
    np.testing.assert_allclose(got["stretch"], cli["stretch"], atol=1e-7)  # EXR stores float32
    _, V = brush.brush_states(brush.load_states([textures])[0], DOC)
    np.testing.assert_allclose(got["stretch"], V, atol=1e-12)  # JS float64 == numba float64
    assert_params_close(got, cli)
    # the export is the same document, accepted by pilefit.brush.validate_strokes
    doc = viewer.evaluate("window.pilefit.exportStrokes()")
    assert doc["initial_state"] == "top_right" and doc["edit"] == DOC["edit"]
    assert [s["points"] for s in doc["strokes"]] == [s["points"] for s in DOC["strokes"]]
    p2, V2 = brush.brush_states(brush.load_states([textures])[0], doc)
    np.testing.assert_array_equal(V2, V)


def test_shader_matches_compiled_renderer(viewer, textures):
    """WebGL eq. 5 (+ blend + edits) vs pilefit.render.render_flat of the brushed textures."""
    viewer.evaluate("(d) => window.pilefit.importStrokes(d)", DOC)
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


def test_shader_with_terms_matches_compiled_renderer(browser):
    """States with the light-transport channels (masking, multiscatter differing per state),
    strokes and edits: the WebGL render against pilefit.render.render_flat of `pilefit brush`'s
    result (which blends the terms as the viewer does)."""
    states = brush.demo_states((48, 64), seed=11)
    rng = np.random.default_rng(12)
    for s in states:
        s["masking"] = rng.uniform(0, 1, (48, 64))
        s["multiscatter"] = rng.uniform(0, 1, (48, 64))
    states = [{k: v.astype(np.float32) for k, v in s.items()} for s in states]  # what the GPU receives
    server, page = open_viewer(browser, states, "repeats=1&ss=1&w=256&h=192")
    try:
        page.evaluate("(d) => window.pilefit.importStrokes(d)", DOC)
        params, _ = brush.brush_states(states, DOC)
        assert "masking" in params and "multiscatter" in params
        got = read_state(page)
        st = page.evaluate("window.pilefit.readState()")
        for key in ("masking", "multiscatter"):
            np.testing.assert_allclose(np.asarray(st[key]).reshape(48, 64), params[key], atol=1e-6, err_msg=key)
        assert_params_close(got, params)
        worst = 0.0
        for light, view in [((30, 20), (0, 0)), ((60, 200), (60, 20)), ((80, 0), (84, 150)), ((23.5, 300), (67.5, 120))]:
            gpu = render_gpu(page, light, view, (48, 64))
            cpu = render.render_flat(params, render.direction(*light), render.direction(*view)).astype(np.float64)
            err = np.abs(gpu - cpu)
            bound = RTOL * np.abs(cpu) + ATOL_REL * cpu.max()
            assert np.all(err <= bound), f"light {light} view {view}: max rel err {np.max(err / (np.abs(cpu) + 1e-30))}"
            worst = max(worst, float(np.max(err / np.maximum(np.abs(cpu), 1e-3 * cpu.max()))))
        print(f"\nshader with terms vs compiled renderer: max relative error {worst:.2e} (tolerance {RTOL:g})")
    finally:
        page.close()
        server.shutdown()


def test_undo_redo_blend_and_bad_imports(viewer, textures):
    pf = "window.pilefit"
    viewer.evaluate(f"(d) => {pf}.importStrokes(d)", DOC)
    full = read_state(viewer)["stretch"]
    assert viewer.evaluate(f"{pf}.undo()") is True  # an import is one undo step
    V0 = brush.initial_stretch((48, 64), "top_right")
    np.testing.assert_allclose(read_state(viewer)["stretch"], V0, atol=1e-12)
    assert viewer.evaluate(f"{pf}.undo()") is False
    assert viewer.evaluate(f"{pf}.redo()") is True
    np.testing.assert_array_equal(read_state(viewer)["stretch"], full)
    # state selector + blend: the fabric brushed toward 180 + 45 (k + t) degrees
    viewer.evaluate(f"{pf}.setEdit({{}})")
    viewer.evaluate(f"{pf}.reset(3, 0.25)")
    got = read_state(viewer)
    a = math.radians(180 + 45 * 3.25)
    V = np.broadcast_to([math.cos(a), math.sin(a)], (48, 64, 2))
    ref = brush.blend_states(brush.stack_states(brush.load_states([textures])[0]), V)
    assert_params_close(got, ref)
    with pytest.raises(Exception, match="blend"):
        viewer.evaluate(f"{pf}.exportStrokes()")
    # bad documents are refused with the messages of pilefit.brush.validate_strokes; nothing changes
    before = read_state(viewer)["stretch"]
    for bad, msg in [({"strokes": [{"points": [[0, 1], [2]]}]}, "every point must be"),
                     ({"radius": -1}, "radius must be a positive"),
                     ({"colour": 1}, "unknown keys"),
                     ({"initial_state": "sideways"}, "initial_state"),
                     ({"edit": {"anisotropy": 2}}, "anisotropy")]:
        with pytest.raises(Exception, match=msg):
            viewer.evaluate(f"(d) => {pf}.importStrokes(d)", bad)
        with pytest.raises(brush.StrokeError):
            brush.brush_states(brush.demo_states((4, 4)), bad)
    np.testing.assert_array_equal(read_state(viewer)["stretch"], before)
    viewer.evaluate(f"{pf}.reset(0)")


def test_mouse_drag_on_the_plane_brushes_only_the_stroke(viewer, textures, tmp_path):
    """Drag on the 3-D plane: the recorded stroke (texel coordinates) changes only its capsule, and
    `pilefit brush` replays the exported strokes to the viewer's textures."""
    pf = "window.pilefit"
    viewer.evaluate(f"{pf}.reset(0)")
    viewer.evaluate(f"{pf}.setBrush(8, 1)")
    viewer.evaluate(f"{pf}.setCamera({{az: 270, el: 60}})")
    viewer.wait_for_timeout(200)
    before = read_state(viewer)
    _, chart = read_scene(viewer)
    H, W = 48, 64
    # page positions of two texels found in the chart (the camera looks from -y, 30 deg off the normal)
    box = viewer.locator("#view").bounding_box()
    ch, cw = chart.shape[:2]

    def page_of(col, row):
        d = (chart[..., 0] * W - 0.5 - col) ** 2 + (chart[..., 1] * H - 0.5 - row) ** 2
        d[chart[..., 2] < 0.5] = np.inf
        r, c = np.unravel_index(np.argmin(d), d.shape)
        return box["x"] + (c + 0.5) * box["width"] / cw, box["y"] + (r + 0.5) * box["height"] / ch

    (x0, y0), (x1, y1) = page_of(10, 30), page_of(54, 20)
    viewer.mouse.move(x0, y0)
    viewer.mouse.down()
    for k in range(1, 21):
        viewer.mouse.move(x0 + (x1 - x0) * k / 20, y0 + (y1 - y0) * k / 20)
    viewer.mouse.up()
    viewer.wait_for_timeout(100)
    after = read_state(viewer)
    doc = viewer.evaluate(f"{pf}.exportStrokes()")
    assert len(doc["strokes"]) == 1 and len(doc["strokes"][0]["points"]) >= 10
    pts = np.asarray(doc["strokes"][0]["points"])
    assert np.hypot(*(pts[0] - [10, 30])) < 2 and np.hypot(*(pts[-1] - [54, 20])) < 2
    radius = doc["strokes"][0]["radius"]
    assert radius == 8
    dist = polyline_distance(pts, (H, W))
    assert (dist > radius).mean() > 0.4
    changed = np.any(np.abs(after["stretch"] - before["stretch"]) > 1e-9, -1)
    assert changed[dist < 0.5 * radius].all() and not changed[dist > radius].any()
    dS = np.abs(model.sggx_matrix(after["basis"], after["sigma"]) - model.sggx_matrix(before["basis"], before["sigma"]))
    assert np.all(dS.max(axis=(-1, -2))[dist < 0.5 * radius] > 1e-3)  # the microflakes really turn
    for k in ("kd", "ks", "sigma", "basis"):
        assert np.array_equal(after[k][dist > radius], before[k][dist > radius]), k
    assert "fps" in viewer.inner_text("#hud")  # the on-screen frame rate
    (tmp_path / "s.json").write_text(json.dumps(doc))
    out = tmp_path / "m.exr"
    assert main(["brush", str(textures), "--strokes", str(tmp_path / "s.json"), "-o", str(out)]) == 0
    cli = read_texture(out, require=("stretch",))
    np.testing.assert_allclose(after["stretch"], cli["stretch"], atol=1e-7)
    assert_params_close(after, cli)
    viewer.evaluate(f"{pf}.undo()")
    np.testing.assert_array_equal(read_state(viewer)["stretch"], before["stretch"])
    viewer.evaluate(f"{pf}.setCamera({{az: 150, el: 20}})")


def test_angle_sweep_has_no_seams(browser):
    """Texel i brushed toward 360 i / N degrees: GPU == CPU, and continuous in the angle."""
    base = brush.demo_states((1, 1), seed=12)
    H, W = 16, 192
    states = [{k: np.broadcast_to(v[0, 0], (H, W) + v.shape[2:]).copy() for k, v in s.items()} for s in base]
    server, page = open_viewer(browser, states, "repeats=1&ss=1&w=192&h=64")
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


#: GLSL eq. 5 vs the NumPy model, relative (float32 on the GPU; measured 7.1e-6 with SwiftShader).
GLSL_RTOL = 1e-4

#: Light / view pairs of the GLSL-vs-NumPy tests: (40, 25) -> (40, 205) is the mirror direction of
#: the unrotated texels (the peak of D); 85 degrees is where the masking term matters; the last two
#: pairs lie below the horizon.
GLSL_PAIRS = [((40, 25), (40, 205)), ((30, 20), (0, 0)), ((60, 200), (60, 20)), ((85, 10), (85, 190)),
              ((0, 0), (75, 300)), ((88, 120), (80, 330)), ((95, 0), (10, 0)), ((20, 0), (92, 0))]


def _extreme_params(H=8, W=16, seed=55):
    """Random texels plus extremes (sigma 1e-3 to 5, zero albedos), float32 as the GPU receives them."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(H * W, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    sigma = np.exp(rng.uniform(np.log(0.02), np.log(3.0), size=(H * W, 2)))
    ks, kd = rng.uniform(0, 2, size=(H * W, 3)), rng.uniform(0, 1, size=(H * W, 3))
    q[:6] = [0, 0, 0, 1]
    sigma[:6] = [(1e-3, 1.0), (1.0, 1e-3), (0.05, 0.05), (5.0, 5.0), (1.0, 1.0), (5.0, 0.02)]
    ks[6], kd[7] = 0.0, 0.0
    p = {"kd": kd.reshape(H, W, 3), "ks": ks.reshape(H, W, 3), "basis": q.reshape(H, W, 4),
         "sigma": sigma.reshape(H, W, 2)}
    return {k: v.astype(np.float32) for k, v in p.items()}


def _reference(wi, wo, ref_p, terms=None):
    """NumPy reference ``f cos_i`` (H, W, 3): eq. 5 (pilefit.model.eval_brdf) and, with ``terms =
    (s, m, w)`` (H, W) each, the second lobe (pilefit.terms.mix_lobes of eq. 5 at sigma and at
    pilefit.terms.lobe2_sigma(sigma)) and then masking and fill (pilefit.terms.apply_terms)."""
    from pilefit.terms import apply_terms, lobe2_sigma, mix_lobes

    f = model.eval_brdf(wi, wo, ref_p["basis"], ref_p["sigma"], ref_p["ks"], ref_p["kd"])
    if terms is not None:
        s, m, w = terms
        if np.any(w > 0):  # w = 0 everywhere: mix_lobes would return f unchanged
            f2 = model.eval_brdf(wi, wo, ref_p["basis"], lobe2_sigma(ref_p["sigma"]), ref_p["ks"], ref_p["kd"])
            f = mix_lobes(f, f2, w)
        f = apply_terms(f, wi, wo, ref_p["ks"], s, m)
    return f * max(wi[2], 0.0)


def _predicted(wi, wo, ref_p, terms=None):
    """The same through the library's evaluation, pilefit.params.predict (compiled kernels), (H, W, 3)."""
    from pilefit.params import predict
    from pilefit.terms import TERM_CHANNELS, TERM_NAMES

    H, W = ref_p["kd"].shape[:2]
    flat = {k: v.reshape(H * W, -1) for k, v in ref_p.items()}
    if terms is not None:
        flat.update({TERM_CHANNELS[t]: np.reshape(v, -1) for t, v in zip(TERM_NAMES, terms)})

    def pairs(d):  # one direction for every texel: (N, 1, 3)
        return np.broadcast_to(np.asarray(d, np.float64), (H * W, 1, 3))

    return predict(pairs(wi), pairs(wo), flat).reshape(H, W, 3)


def _glsl_vs_numpy(page, ref_p, shape, terms=None):
    """Max relative errors of the viewer's flat render over GLSL_PAIRS against :func:`_reference`
    (NumPy) and :func:`_predicted` (pilefit.params.predict), and the largest reference value;
    ``terms = (s, m, w)`` per texel or None (eq. 5 alone)."""
    worst = worst_pred = top = 0.0
    for light, view in GLSL_PAIRS:
        wi, wo = render.direction(*light), render.direction(*view)
        gpu = render_gpu(page, light, view, shape)
        ref = _reference(wi, wo, ref_p, terms)
        pred = _predicted(wi, wo, ref_p, terms)
        if wi[2] <= 0 or wo[2] <= 0:
            assert np.all(gpu == 0), f"light {light} view {view}: below the horizon must be 0"
            assert np.all(ref == 0) and np.all(pred == 0)
            continue
        # the two CPU evaluations agree to float64 rounding (ref > 0: kd or ks > 0 at every texel)
        assert np.max(np.abs(pred - ref) / ref) < 1e-9, f"light {light} view {view}: predict vs NumPy"
        rel = np.abs(gpu - ref) / ref
        assert rel.max() <= GLSL_RTOL, f"light {light} view {view}: max rel err {rel.max():.3g}"
        worst = max(worst, float(rel.max()))
        worst_pred = max(worst_pred, float(np.max(np.abs(gpu - pred) / pred)))
        top = max(top, float(ref.max()))
    return worst, worst_pred, top


def test_shader_eq5_matches_numpy_model(browser):
    """The GLSL lobe (common.glsl ``radiance``) against the NumPy oracle pilefit.model.eval_brdf,
    at random parameters and at extremes (sigma 1e-3 to 5, zero albedos, the mirror peak of D,
    grazing and below-horizon directions); all eight states equal, so the blend is the identity."""
    H, W = 8, 16
    p = _extreme_params(H, W)
    ref_p = {k: v.astype(np.float64) for k, v in p.items()}
    server, page = open_viewer(browser, [p] * 8, f"repeats=1&ss=1&w={8 * W}&h={8 * H}")
    try:
        assert page.evaluate("window.pilefit.info().terms") is False
        worst, worst_pred, top = _glsl_vs_numpy(page, ref_p, (H, W))
        print(f"\nGLSL eq. 5 vs pilefit.model.eval_brdf: max relative error {worst:.2e} (vs "
              f"pilefit.params.predict {worst_pred:.2e}; tolerance {GLSL_RTOL:g}), values up to {top:.3g}")
    finally:
        page.close()
        server.shutdown()


def _terms_sweep(H, W):
    """Per-state terms (8, H, W) each, float32: s, m, w random (w in (0, 1]) with the corners of
    the ranges at row 0 in every state (s, m at columns 0-3; w = 0 at columns 4-5, the second lobe
    skipped, and w = 1 at 6-7), and a stretch sweep (H, W, 2) that gives every texel its own blend."""
    from pilefit.terms import MULTISCATTER_MAX

    rng = np.random.default_rng(56)
    s = rng.uniform(0, 1, size=(8, H, W)).astype(np.float32)
    m = rng.uniform(0, MULTISCATTER_MAX, size=(8, H, W)).astype(np.float32)
    w = (1.0 - rng.uniform(0, 1, size=(8, H, W))).astype(np.float32)  # (0, 1]
    s[:, 0, :4], m[:, 0, :4] = [0, 1, 0, 1], [0, 0, 1, 1]
    w[:, 0, 4:6], w[:, 0, 6:8] = 0, 1
    ang = np.radians(np.arange(H * W) * 360.0 / (H * W) + 0.37)
    V = np.stack([np.cos(ang), np.sin(ang)], -1).reshape(H, W, 2)
    return {"masking": s, "multiscatter": m, "lobe2": w}, V


@pytest.mark.parametrize("channels", [("masking", "multiscatter"), ("masking", "multiscatter", "lobe2"), ("lobe2",)],
                         ids="+".join)
def test_shader_terms_match_numpy_model(browser, channels):
    """The light-transport terms in GLSL against NumPy (pilefit.terms.mix_lobes and apply_terms on
    pilefit.model.eval_brdf) and pilefit.params.predict: the eight states share eq. 5's parameters
    and differ in the terms' channels, a stretch sweep blends them (linearly, like kd and ks), and
    every texel's s, m, w and radiance are compared. A set without ``lobe2`` is shaded with one
    lobe (w = 0), a set with only ``lobe2`` with s = m = 0."""
    from pilefit.terms import TERM_NAMES

    H, W = 8, 16
    p = _extreme_params(H, W)
    per_state, V = _terms_sweep(H, W)
    states = [dict(p, **{c: per_state[c][k] for c in channels}) for k in range(8)]
    k0, k1, t = brush.stretch_to_states(V)
    rows, cols = np.indices((H, W))
    blended = {c: ((1 - t) * per_state[c][k0, rows, cols] + t * per_state[c][k1, rows, cols]) if c in channels
               else np.zeros((H, W)) for c in TERM_NAMES}
    terms = tuple(blended[c] for c in TERM_NAMES)  # (s, m, w)
    ref_p = {k: v.astype(np.float64) for k, v in p.items()}
    server, page = open_viewer(browser, states, f"repeats=1&ss=1&w={8 * W}&h={8 * H}")
    try:
        assert page.evaluate("window.pilefit.info().terms") is True
        page.evaluate("(v) => window.pilefit.setStretch(v)", V.ravel().tolist())
        st = page.evaluate("window.pilefit.readState()")
        got = {c: np.asarray(st[c], np.float64).reshape(H, W) for c in TERM_NAMES}
        blend_err = max(float(np.abs(got[c] - blended[c]).max()) for c in TERM_NAMES)
        assert blend_err < 1e-5, f"blended terms differ by {blend_err:.3g}"
        for c in TERM_NAMES:  # an absent channel reads 0 exactly
            assert c in channels or np.all(got[c] == 0), c
        assert_params_close({k: np.asarray(st[k], np.float64).reshape(H, W, -1) for k in ("kd", "ks", "basis")}
                            | {"sigma": np.stack([st["sigma_x"], st["sigma_y"]], -1).reshape(H, W, 2)}, ref_p)
        worst, worst_pred, top = _glsl_vs_numpy(page, ref_p, (H, W), terms=terms)
        # the terms are not negligible at these directions: without them the error would be large
        if "masking" in channels:  # grazing light and view: the masking
            wi, wo = render.direction(85, 10), render.direction(85, 190)
            plain = _reference(wi, wo, ref_p)
            assert np.max(np.abs(render_gpu(page, (85, 10), (85, 190), (H, W)) - plain) / plain) > 0.5
        lobe2_effect = None
        if "lobe2" in channels:  # the mirror direction of the unrotated texels: the peak of the first lobe
            wi, wo = render.direction(40, 25), render.direction(40, 205)
            one_lobe = _reference(wi, wo, ref_p, terms[:2] + (np.zeros((H, W)),))
            lobe2_effect = float(np.max(np.abs(render_gpu(page, (40, 25), (40, 205), (H, W)) - one_lobe) / one_lobe))
            assert lobe2_effect > 0.5
        print(f"\nGLSL eq. 5 + terms ({'+'.join(channels)}) vs NumPy (pilefit.terms.mix_lobes, apply_terms of "
              f"pilefit.model.eval_brdf): max relative error {worst:.2e}, vs pilefit.params.predict "
              f"{worst_pred:.2e} (tolerance {GLSL_RTOL:g}), values up to {top:.3g}; blended terms to "
              f"{blend_err:.1e}" + ("" if lobe2_effect is None else
                                    f"; one lobe instead would be off by up to {lobe2_effect:.2f}"))
    finally:
        page.close()
        server.shutdown()


def test_shader_zero_terms_render_as_eq5(browser):
    """Textures whose terms are all 0 (masking, multiscatter and lobe2 channels present) render bit
    for bit as textures without the channels (g = 1 - 0 exp(.) = 1, + 0 ks fill, w = 0 skips the
    second lobe)."""
    H, W = 8, 16
    p = _extreme_params(H, W)
    _, V = _terms_sweep(H, W)
    zero = np.zeros((H, W), np.float32)
    images = []
    for src in ([dict(p, masking=zero, multiscatter=zero, lobe2=zero)] * 8, [p] * 8):
        server, page = open_viewer(browser, src, f"repeats=1&ss=1&w={8 * W}&h={8 * H}")
        try:
            assert page.evaluate("window.pilefit.info().terms") is ("lobe2" in src[0])
            page.evaluate("(v) => window.pilefit.setStretch(v)", V.ravel().tolist())
            images.append([render_gpu(page, light, view, (H, W)) for light, view in GLSL_PAIRS])
        finally:
            page.close()
            server.shutdown()
    for a, b in zip(*images):
        np.testing.assert_array_equal(a, b)
    assert max(float(a.max()) for a in images[0]) > 0


# --------------------------------------------------------------------------- browser: objects


SPHERE_RTOL = 2e-3  # float32 ray-sphere intersection and frame on the GPU vs float64 on the CPU (measured 3.4e-4)


@pytest.mark.parametrize("source", ["textures", "terms_textures"])
def test_sphere_matches_cpu_renderer(browser, source, tmp_path, request):
    """The sphere (orthographic, texture once around) against `pilefit render --geometry sphere`:
    linear radiance per pixel, with and without the sky, and the 8-bit PNG; without and with the
    light-transport terms."""
    from PIL import Image

    textures = request.getfixturevalue(source)
    S, state = 160, 5
    light, view, exposure = (50, 30), (60, 200), 3.0
    server, page = open_viewer(browser, textures, f"object=sphere&repeats=1&ss=1&canvas={S}")
    try:
        page.evaluate(f"window.pilefit.reset({state})")
        page.evaluate(f"window.pilefit.setCamera({{ortho: true, orthoHalf: 1, dist: 5, az: {view[1]}, el: {90 - view[0]}}})")
        page.evaluate(f"window.pilefit.setLight({light[0]}, {light[1]}, 1)")
        page.evaluate(f"window.pilefit.setExposure({exposure})")
        params = read_texture(textures / f"{STATES[state]}.exr")
        assert ("masking" in params) == (source == "terms_textures") == page.evaluate("window.pilefit.info().terms")
        H, W = params["kd"].shape[:2]
        wi, wo = render.direction(*light), render.direction(*view)
        # the texel each CPU pixel uses (render.render_sphere's mapping), to compare like with like
        s = (np.arange(S) + 0.5) / S * 2 - 1
        X, Y = np.meshgrid(s, -s)
        v, right, up = render._camera(wo, S)
        Z = np.sqrt(np.maximum(1 - X * X - Y * Y, 0))
        P = X[..., None] * right + Y[..., None] * up + Z[..., None] * v
        th = np.arccos(np.clip(P[..., 2], -1, 1))
        ph = np.mod(np.arctan2(P[..., 1], P[..., 0]), 2 * np.pi)
        texel = (np.floor(th / np.pi * H).astype(int) % H) * W + np.floor(ph / (2 * np.pi) * W).astype(int) % W
        report = []
        for sky in (0.0, 0.5):
            page.evaluate(f"window.pilefit.setSky({sky})")
            gpu, chart = read_scene(page)
            env = scene.sky_map() * sky if sky else None
            cpu, mask = render.render_sphere(params, wi, wo, S, environment=env)
            inside = mask & (chart[..., 2] > 0.5) & (X * X + Y * Y < 0.98)
            same = inside & (chart[..., 3] == texel)
            assert same.sum() > 0.97 * inside.sum(), "the GPU picks other texels than the CPU"
            assert (mask ^ (chart[..., 2] > 0.5)).mean() < 0.005, "silhouettes differ"
            err = np.abs(gpu - cpu)[same]
            bound = SPHERE_RTOL * np.abs(cpu[same]) + 1e-4 * cpu.max()
            assert np.all(err <= bound), f"sky {sky}: max rel err {np.max(err / (np.abs(cpu[same]) + 1e-30)):.3g}"
            report.append(f"sky {sky}: max rel err {np.max(err / np.maximum(np.abs(cpu[same]), 1e-3 * cpu.max())):.2e} "
                          f"over {same.sum()} px ({same.sum() / inside.sum():.1%} same texel)")
        # the 8-bit image: `pilefit render --geometry sphere` and the viewer's canvas (sky off)
        page.evaluate("window.pilefit.setSky(0)")
        page.wait_for_timeout(200)
        png = tmp_path / "cpu_sphere.png"
        assert main(["render", str(textures / f"{STATES[state]}.exr"), "-o", str(png), "--geometry", "sphere",
                     "--light", f"{light[0]},{light[1]}", "--view", f"{view[0]},{view[1]}",
                     "--size", str(S), "--exposure", str(exposure)]) == 0
        cpu8 = np.asarray(Image.open(png).convert("RGB"), np.float64)
        page.evaluate("window.pilefit.draw()")
        gpu8 = read_canvas(page)
        d = np.abs(cpu8 - gpu8).max(-1)[same]
        assert d.max() <= 1, f"8-bit difference: 99th pct {np.percentile(d, 99)}, max {d.max()}"
        report.append(f"8-bit PNG vs canvas: max {d.max():.0f}, 99th percentile {np.percentile(d, 99):.0f} levels")
        print(f"\nsphere vs pilefit.render ({source}): " + "; ".join(report))
    finally:
        page.close()
        server.shutdown()


@pytest.mark.slow
def test_default_view_shows_brushing(browser, synthetic_states):
    """At the default view (plane, camera, light, sky, automatic exposure, 2 x 2 samples per pixel),
    a full-strength stroke changes only its capsule and brightens its band >= 3x TODAY."""
    pf = "window.pilefit"
    server, page = open_viewer(browser, synthetic_states)
    try:
        info = page.evaluate(f"{pf}.info()")
        FW, FH = info["field"]
        assert info["object"] == "plane" and info["autoExposure"] and info["initialState"] == 0
        page.evaluate(f"{pf}.setSupersampling(1, 1)")  # the chart of every pixel centre
        _, chart = read_scene(page)
        page.evaluate(f"{pf}.setSupersampling(2, 1)")
        page.wait_for_timeout(300)
        exposure = page.evaluate(f"{pf}.info().exposure")
        s0 = shot(page)
        R, x = page.evaluate(f"{pf}.exportStrokes().radius"), FW / 2  # the default brush
        doc = {"initial_state": 0, "radius": R,
               "strokes": [{"points": [[x, -30], [x, FH + 30]]}]}  # toward -y: bottom_center
        page.evaluate(f"(d) => {pf}.importStrokes(d)", doc)
        page.wait_for_timeout(300)
        s1 = shot(page)
        assert page.evaluate(f"{pf}.info().exposure") == exposure  # brushing keeps the exposure
        hit = chart[..., 2] > 0.5
        col = chart[..., 0] * FW - 0.5
        # a pixel's footprint in texels (its 2 x 2 samples reach half a pixel from the centre)
        foot = np.hypot(*np.gradient(col)) + np.hypot(*np.gradient(chart[..., 1] * FH))
        band = hit & (np.abs(col - x) < R / 2)
        far = hit & (np.abs(col - x) > R + 1 + foot)
        change = s1[band].mean() - s0[band].mean()
        assert band.sum() > 1000 and far.sum() > 10000
        assert not np.any(s0[far] != s1[far]), "pixels away from the stroke changed"
        print(f"\ndefault view: band mean {s0[band].mean():.1f} -> {s1[band].mean():.1f} of 255 "
              f"({change:+.1f}; {abs(change) / TODAY:.1f}x the {TODAY} before), exposure {exposure:.2f}")
        assert abs(change) >= 3 * TODAY
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "viewer_default_brushed.png"))
    finally:
        page.close()
        server.shutdown()


def test_cloth_and_obj_mesh(browser, textures, tmp_path):
    """The generated cloth and a user OBJ draw, pick and brush; the frame follows the chart."""
    obj = tmp_path / "tile.obj"
    obj.write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0.2\nv -1 1 0.2\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3 4/4\n")
    server, page = open_viewer(browser, textures, "ss=1&w=200&h=150", mesh=obj)
    try:
        assert page.evaluate("window.pilefit.info().objects") == ["plane", "sphere", "cloth", "mesh"]
        for name in ("cloth", "mesh"):
            page.evaluate(f"window.pilefit.setObject('{name}', {{repeats: [1, 1]}})")
            page.evaluate("window.pilefit.setCamera({az: 270, el: 60})")
            L, chart = read_scene(page)
            hit = chart[..., 2] > 0.5
            assert hit.mean() > 0.2 and np.all(np.isfinite(L)) and L[hit].max() > 0
            # chart coordinates grow to the right (s) and downward (t) on screen, seen from -y
            rows, cols = np.nonzero(hit)
            assert np.corrcoef(cols, chart[..., 0][hit])[0, 1] > 0.9
            assert np.corrcoef(rows, chart[..., 1][hit])[0, 1] > 0.8
    finally:
        page.close()
        server.shutdown()


@pytest.mark.slow
def test_fps_while_brushing(browser, synthetic_states):
    """Frames per second of brush + upload + full frame at the default view, per object (printed)."""
    server, page = open_viewer(browser, synthetic_states)
    try:
        page.evaluate("window.pilefit.benchmark(1)")  # warm-up
        info = page.evaluate("window.pilefit.info()")
        print(f"\nviewer frames/s while brushing, canvas {info['canvas']}, {info['renderer']} "
              f"(headless Chromium, software SwiftShader, this machine):")
        # two frames per object at 1 sample per pixel: that every object brushes and draws is the
        # test (4 samples per pixel cost 4 x as much in software and add nothing to it)
        for obj in ("plane", "sphere", "cloth"):
            page.evaluate(f"window.pilefit.setObject('{obj}')")
            for ss in (1,):
                page.evaluate(f"window.pilefit.setSupersampling({ss}, 1)")
                res = page.evaluate("window.pilefit.benchmark(2)")
                assert res["fps"] > 0.05
                print(f"  {obj:6s} {ss * ss:2d} sample(s)/px: {res['fps']:6.2f} frames/s "
                      f"(field {res['field']}, {res['frames']} frames in {res['seconds']:.2f} s)")
    finally:
        page.close()
        server.shutdown()


# --------------------------------------------------------------------------- results folder, CLI


def _fake_results(root, datasets=("synthetic",)):
    for ds in datasets:
        d = root / ds / "svbrdf"
        d.mkdir(parents=True)
        for s, p in zip(STATES, brush.demo_states((8, 12), seed=3)):
            write_texture(d / f"{s}.exr", p)
    return root


def test_view_accepts_the_results_folder(tmp_path):
    """`pilefit view results` on the folder layout `make run` writes: served over HTTP (CLI, subprocess)."""
    res = _fake_results(tmp_path / "results")
    proc = subprocess.Popen([sys.executable, "-m", "pilefit.cli", "view", str(res), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        t0 = time.time()
        while "http://" not in line and time.time() - t0 < 60:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                pytest.fail(f"pilefit view exited: {proc.stderr.read()}")
        url = line[line.index("http://"):].split()[0]
        man = json.loads(urllib.request.urlopen(url + "api/manifest.json", timeout=10).read())
        assert (man["width"], man["height"], man["states"]) == (12, 8, list(STATES))
        assert set(man["objects"]) == {"plane", "sphere", "cloth"}
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_view_results_folder_errors(tmp_path, capsys):
    res = _fake_results(tmp_path / "results", ("a", "b"))
    assert main(["view", str(res), "--port", "0", "--dataset", "nope"]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "a, b" in err and err.count("\n") == 1
    assert main(["view", str(res), "--port", "0"]) == 2
    assert "--dataset" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing"), "--port", "0"]) == 2
    assert "no such results directory" in capsys.readouterr().err
    from pilefit.viewer.server import make_server

    server, _ = make_server(res, dataset="b")
    server.server_close()


# --------------------------------------------------------------------------- server


def _request(port, host, path="/api/manifest.json"):
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n".encode())
        data = b""
        while True:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    return int(data.split(b" ", 2)[1]), data


def test_server_routes_and_localhost_only(textures):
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
        dirs, weights = scene.sky_samples()
        np.testing.assert_allclose(man["sky"]["dirs"], dirs)
        for bad in ("../server.py", "server.py", "nope", "api/mesh/mesh.bin"):
            with pytest.raises(urllib.error.HTTPError):
                urllib.request.urlopen(url + bad, timeout=10)
    finally:
        server.shutdown()
        server.server_close()
    with pytest.raises(ValueError, match="no such results directory"):
        make_server(textures / "nope")


def test_server_sends_the_terms_only_when_present(textures, terms_textures):
    """/api/terms.bin: (8, H, W, 3) float32 s, m, w of the states (0 for a state or channel
    without them), only for textures with a channel; the manifest says which, with the constants
    of pilefit.terms."""
    from pilefit import terms
    from pilefit.viewer.server import pack_terms, start_background

    # the EXR set with masking and multiscatter only; in memory a set with the second lobe too
    rng = np.random.default_rng(14)
    lobe2_states = [dict(p, multiscatter=rng.uniform(0, 1, (48, 64)), lobe2=rng.uniform(0, 1, (48, 64)))
                    for p in brush.demo_states((48, 64), seed=11)]
    k = STATES.index("center_right")
    for src, has in ((textures, False), (terms_textures, True), (lobe2_states, True)):
        server, url = start_background(src)
        try:
            man = json.loads(urllib.request.urlopen(url + "api/manifest.json", timeout=10).read())
            assert man["terms"] is has
            assert (man["maskingMu0"], man["multiscatterMax"], man["lobe2Exponent"]) == (
                terms.MASKING_MU0, terms.MULTISCATTER_MAX, terms.LOBE2_EXPONENT)
            if not has:
                with pytest.raises(urllib.error.HTTPError):
                    urllib.request.urlopen(url + "api/terms.bin", timeout=10)
                continue
            blob = np.frombuffer(urllib.request.urlopen(url + "api/terms.bin", timeout=10).read(), "<f4")
            tm = blob.reshape(8, 48, 64, 3)[k]
            ref = read_texture(src / "center_right.exr") if isinstance(src, Path) else src[k]
            for c, name in enumerate(("masking", "multiscatter", "lobe2")):
                want = np.asarray(ref.get(name, 0.0), np.float32)  # EXR: float32 already; dicts: rounded once
                np.testing.assert_array_equal(tm[..., c], np.broadcast_to(want, (48, 64)), err_msg=name)
        finally:
            server.shutdown()
            server.server_close()
    states = brush.demo_states((3, 4))
    assert pack_terms(states) is None
    states[2] = dict(states[2], multiscatter=np.full((3, 4), 0.5))  # one state, one channel
    tm = pack_terms(states)
    assert tm.shape == (8, 3, 4, 3) and tm[2, ..., 1].min() == 0.5 and np.count_nonzero(tm) == 12
    states[5] = dict(states[5], lobe2=np.full((3, 4), 1.5))  # the second lobe alone, clipped to [0, 1]
    tm = pack_terms(states)
    assert np.all(tm[5, ..., 2] == 1.0) and np.count_nonzero(tm[..., 2]) == 12 and np.count_nonzero(tm) == 24
    assert pack_terms([dict(states[0], lobe2=np.full((3, 4), 0.25))] + states[1:])[0, 0, 0].tolist() == [0, 0, 0.25]
    states[2]["multiscatter"][0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        pack_terms(states)


def test_server_refuses_foreign_host_headers(textures):
    """DNS rebinding: only Host 127.0.0.1:PORT and localhost:PORT are answered."""
    from pilefit.viewer.server import start_background

    server, _ = start_background(textures)
    port = server.server_address[1]
    try:
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST:{port}"):
            status, body = _request(port, host)
            assert status == 200 and b'"states"' in body, host
        for host in ("evil.example", f"evil.example:{port}", "127.0.0.1", f"127.0.0.1:{port + 1}", ""):
            status, body = _request(port, host)
            assert status == 403 and b'"states"' not in body, host
        status, body = _request(port, "evil.example", "/api/states.bin")
        assert status == 403 and len(body) < 1000
    finally:
        server.shutdown()
        server.server_close()


def test_server_bounds_threads_and_times_out_idle_connections(textures):
    """300 half-sent requests hold at most max_threads threads, and are closed after the timeout."""
    from pilefit.viewer.server import start_background

    server, _ = start_background(textures, timeout=0.5, max_threads=8)
    port = server.server_address[1]
    base = threading.active_count()
    socks = []
    try:
        for _ in range(300):
            s = socket.create_connection(("127.0.0.1", port), timeout=10)
            s.sendall(b"GET /api/manifest.json HTTP/1.1\r\nHo")  # never finished
            socks.append(s)
        time.sleep(0.3)
        assert threading.active_count() <= base + 8
        time.sleep(1.5)  # past the timeout: the held connections are closed by the server
        assert threading.active_count() <= base + 8
        closed = 0
        for s in socks[:8]:
            s.settimeout(5)
            try:
                closed += s.recv(100) == b""
            except ConnectionResetError:
                closed += 1
        assert closed == 8
        for s in socks:
            s.close()
        t0 = time.time()
        while threading.active_count() > base and time.time() - t0 < 5:
            time.sleep(0.05)
        status, _ = _request(port, f"127.0.0.1:{port}")  # still serving
        assert status == 200
    finally:
        for s in socks:
            s.close()
        server.shutdown()
        server.server_close()


# --------------------------------------------------------------------------- meshes


def test_meshes_and_obj_reader(tmp_path):
    plane = scene.plane_mesh()
    np.testing.assert_allclose(plane["extent"], [2, 2])
    np.testing.assert_allclose(plane["tangents"] / np.linalg.norm(plane["tangents"], axis=1, keepdims=True),
                               np.tile([1.0, 0, 0], (4, 1)))
    cloth = scene.cloth_mesh(32)
    assert np.all(cloth["normals"][:, 2] > 0.3)  # a height field: normals point up
    # s grows with x, t toward -y (the texture's rows)
    P, st = cloth["positions"], cloth["st"]
    np.testing.assert_allclose(st[:, 0], (P[:, 0] + 1) / 2)
    np.testing.assert_allclose(st[:, 1], (1 - P[:, 1]) / 2)
    obj = tmp_path / "quad.obj"
    obj.write_text("# quad\nv 0 0 0\nv 2 0 0\nv 2 2 0\nv 0 2 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
                   "f 1/1/1 2/2/1 3/3/1 4/4/1\n")
    m = scene.read_obj(obj)
    assert m["triangles"].shape == (2, 3)
    np.testing.assert_allclose(m["positions"][:, :2].min(0), [-1, -1])
    np.testing.assert_allclose(m["st"][:, 1], 1 - np.array([0, 0, 1, 1.0]))
    np.testing.assert_allclose(m["tangents"][:, 0] > 0, True)
    for text, msg in [("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "no texture coordinate"),
                      ("v 0 0 0\nvt 0 0\nf 1/1 2/1 3/1\n", "out of range"),
                      ("v 0 0 zero\n", "cannot parse"),
                      ("# nothing\n", "not an OBJ mesh")]:
        obj.write_text(text)
        with pytest.raises(scene.MeshError, match=msg):
            scene.read_obj(obj)
    with pytest.raises(scene.MeshError, match="no such mesh file"):
        scene.read_obj(tmp_path / "none.obj")
    # the sky: the lit upper hemisphere plus a dark ground, as render.environment_samples sees it
    dirs, w = scene.sky_samples()
    assert len(dirs) <= 64 and np.all(w > 0)
    assert w[dirs[:, 2] > 0].sum() > 5 * w[dirs[:, 2] < 0].sum()
