"""Brushing in the viewer (headless Chromium): strokes replayed, imported, undone and drawn with the
mouse against `pilefit brush`, and what a stroke does to the frame. Fixtures and helpers:
``conftest.py``, ``viewer_support.py``."""

import json
import math

import numpy as np
import pytest

from pilefit import brush, model
from pilefit.cli import main
from pilefit.textures import read_texture
from viewer_support import (ARTIFACTS, DOC, assert_params_close, open_viewer, polyline_distance, read_scene,
                            read_state, shot)


#: Brightness change (8-bit sRGB, mean over the band within radius / 2 of the stroke) of a
#: full-strength stroke at the default view of the viewer before this one (main at 287cbb2),
#: on the synthetic Alcantara (pilefit.btf.synth.synthetic_params, 64 x 64, seed 0): the
#: largest of its strokes, center_left -> center_right, 58.4 -> 51.7 at light (30, 0), view
#: (0, 0), exposure 0 (the stroke center_left -> bottom_center of the test below gave -4.6).
TODAY = 6.6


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


@pytest.mark.slow
def test_default_view_shows_brushing(browser, synthetic_states):
    """At the default view (plane, camera, light, sky, automatic exposure, 2 x 2 samples per pixel),
    a full-strength stroke changes only its capsule and brightens its band >= 2x TODAY."""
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
        g0, g1 = s0.mean(-1), s1.mean(-1)
        ratio = np.abs(g1 - g0)[band].mean() / g0[band].std()
        print(f"\ndefault view: band mean {s0[band].mean():.1f} -> {s1[band].mean():.1f} of 255 "
              f"({change:+.1f}; {abs(change) / TODAY:.1f}x the {TODAY} before), mean absolute change "
              f"{ratio:.2f}x the band's standard deviation, exposure {exposure:.2f}")
        # the blobs truth of this fixture (grainy): measured +18.2 and 0.79 at the default scene chosen
        # on the real fits, where tests/test_viewer_trails.py asserts a ratio >= 1
        assert abs(change) >= 2 * TODAY
        assert ratio >= 0.7
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "viewer_default_brushed.png"))
    finally:
        page.close()
        server.shutdown()


@pytest.mark.slow
def test_frames_are_drawn_and_change_while_brushing(browser, synthetic_states):
    """Brushing at the default view, per object (plane, sphere, cloth): the object is drawn, a
    stroke changes the frame, and the viewer's benchmark loop (brush + upload + frame, whose frame
    rate ``benchmarks/bench_viewer.py`` measures) runs and leaves the field as it was."""
    pf = "window.pilefit"
    # a 400 x 300 canvas: whether frames are drawn and change does not depend on its size, and
    # software WebGL shades a quarter of the 800 x 600 pixels
    server, page = open_viewer(browser, synthetic_states, canvas=(400, 300))
    try:
        FW, FH = page.evaluate(f"{pf}.info()")["field"]
        R = page.evaluate(f"{pf}.exportStrokes().radius")
        stroke = {"initial_state": 0, "radius": R, "strokes": [{"points": [[FW / 2, -30], [FW / 2, FH + 30]]}]}
        page.evaluate(f"{pf}.setSupersampling(1, 1)")  # one sample per pixel: enough to see a change
        for obj in ("plane", "sphere", "cloth"):
            page.evaluate(f"{pf}.setObject('{obj}')")
            page.evaluate(f"{pf}.reset(0)")
            page.evaluate(f"{pf}.draw()")
            s0 = shot(page)
            assert s0.std() > 5, f"{obj}: nothing drawn"
            page.evaluate(f"(d) => {pf}.importStrokes(d)", stroke)
            page.evaluate(f"{pf}.draw()")
            s1 = shot(page)
            changed = np.abs(s1 - s0).max(-1) > 2
            assert changed.mean() > 0.005, f"{obj}: the stroke did not change the frame"
            res = page.evaluate(f"{pf}.benchmark(2)")
            assert res["frames"] == 2 and res["object"] == obj and res["seconds"] > 0
            page.evaluate(f"{pf}.draw()")
            assert np.array_equal(shot(page), s1), f"{obj}: the benchmark's strokes stayed in the field"
            print(f"\n{obj}: a stroke changed {changed.mean():.1%} of the pixels")
    finally:
        page.close()
        server.shutdown()
