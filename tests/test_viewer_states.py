"""The viewer with fewer than eight states, the exported field, the exposure hold, the canvas size
(issue 26). Browser parts use the session's ``browser`` fixture (headless Chromium + playwright; skipped
when either is missing). Two demo states stand in for the two real fits (no shared data needed)."""

import json
import urllib.request

import numpy as np
import pytest

from pilefit import brush
from pilefit.cli import main
from pilefit.states import STATES
from pilefit.textures import read_texture, write_texture
from pilefit.viewer.server import fill_states, make_server, start_background

from viewer_support import open_viewer

def _two_states(root, shape=(12, 16)):
    """A results folder holding only top_left and bottom_right (the two real fits' states)."""
    d = root / "alcantara" / "svbrdf"
    d.mkdir(parents=True)
    demo = brush.demo_states(shape, seed=7)
    for s in ("top_left", "bottom_right"):
        write_texture(d / f"{s}.exr", demo[STATES.index(s)])
    return root


def test_fill_states_blends_the_missing_ones():
    demo = brush.demo_states((4, 5), seed=2)
    part = [p if s in ("top_left", "bottom_right") else None for s, p in zip(STATES, demo)]
    full, measured = fill_states(part)
    assert measured == ["bottom_right", "top_left"]
    k3, k7 = STATES.index("bottom_right"), STATES.index("top_left")
    for k in range(8):
        steps = (k - k3) % 8 if k in (4, 5, 6) else (k - k7) % 8  # from the measured state before it
        t = steps / 4
        a, b = (demo[k3], demo[k7]) if k in (4, 5, 6) else (demo[k7], demo[k3])
        if k in (k3, k7):
            np.testing.assert_array_equal(full[k]["kd"], demo[k]["kd"])
        else:
            np.testing.assert_allclose(full[k]["kd"], (1 - t) * a["kd"] + t * b["kd"], rtol=1e-12)
    one, measured = fill_states([None] * 7 + [demo[7]])
    assert measured == ["top_left"] and all(np.array_equal(p["ks"], demo[7]["ks"]) for p in one)


def test_two_state_results_folder_serves_and_lists_two(tmp_path):
    """Before: 'no complete set of state textures'. Now: served, the manifest names the two."""
    res = _two_states(tmp_path / "results")
    server, url = start_background(res, 0)
    try:
        man = json.loads(urllib.request.urlopen(url + "api/manifest.json", timeout=10).read())
        assert man["measured"] == ["bottom_right", "top_left"] and man["states"] == list(STATES)
        blob = urllib.request.urlopen(url + "api/states.bin", timeout=10).read()
        assert len(blob) == 4 * 3 * 8 * 12 * 16 * 4
    finally:
        server.shutdown()
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no complete set"):
        make_server(tmp_path / "empty", 0)


def test_view_and_brush_on_a_field_export_in_the_browser(browser, tmp_path):
    """Two states in the browser: the choosers list them; the exposure holds across state changes
    and says so; the canvas follows the window; the export records the field and `pilefit brush`
    (eight states) maps it onto the texture."""
    res = _two_states(tmp_path / "results")
    pf = "window.pilefit"
    server, page = open_viewer(browser, res, canvas=None)  # the canvas follows the window
    try:
        opts = page.evaluate("[...document.querySelectorAll('#state option')].map((o) => o.textContent)")
        targets = page.evaluate("[...document.querySelectorAll('#target option')].map((o) => o.textContent)")
        assert opts == ["3 bottom_right", "7 top_left"]
        assert targets == ["the stroke's direction", "state 3 bottom_right", "state 7 top_left"]
        info = page.evaluate(f"{pf}.info()")
        assert info["measured"] == ["bottom_right", "top_left"] and info["initialState"] == 3
        assert info["exposureMode"]["mode"] == "metered"
        assert "metered on bottom_right; held when the state changes" in page.inner_text("#exposureMode")
        e0 = info["exposure"]
        page.select_option("#state", "7")
        page.wait_for_timeout(500)
        info = page.evaluate(f"{pf}.info()")
        assert info["initialState"] == 7 and info["exposure"] == e0
        assert page.inner_text("#exposureMode") == ("exposure held: metered on bottom_right; states compare at "
                                                    "one exposure")
        assert "(held)" in page.inner_text("#hud")
        page.click("#holdExposure")  # untick: metered on every change
        page.wait_for_timeout(500)
        assert "metered on every change" in page.inner_text("#exposureMode")
        page.click("#holdExposure")
        with pytest.raises(Exception, match="not measured"):
            page.evaluate(f"{pf}.reset('center_left')")
        # the canvas fills the window beside the panel
        for w, h in ((1024, 700), (1900, 1000)):
            page.set_viewport_size({"width": w, "height": h})
            page.wait_for_timeout(300)
            c = page.evaluate("document.getElementById('view').getBoundingClientRect().toJSON()")
            p = page.evaluate("document.getElementById('panel').getBoundingClientRect().toJSON()")
            assert p["right"] <= w and c["right"] <= p["left"] and c["bottom"] <= h
            assert c["width"] > w - 400 and c["height"] > h - 40
            assert page.evaluate(f"{pf}.info().canvas") == [round(c["width"]), round(c["height"])]
        # a stroke toward the other state (target chooser), and the export
        page.evaluate(f"{pf}.setTarget('bottom_right')")
        doc = page.evaluate(f"{pf}.exportStrokes()")
        FW, FH = page.evaluate(f"{pf}.info().field")
        assert doc["field"] == {"size": [FW, FH], "repeats": [FW / 16, FH / 12]}
    finally:
        page.close()
        server.shutdown()
    # the export (a stroke in field coordinates, far from the first repeat) through pilefit brush
    full = tmp_path / "full"
    full.mkdir()
    for s, p in zip(STATES, brush.demo_states((12, 16), seed=7)):
        write_texture(full / f"{s}.exr", p)
    doc = dict(doc, initial_state="top_left", radius=3,
               strokes=[{"points": [[16 * 20 + 2, 12 * 30 + 6], [16 * 20 + 13, 12 * 30 + 5]]}])
    (tmp_path / "strokes.json").write_text(json.dumps(doc))
    assert main(["brush", str(full), "--strokes", str(tmp_path / "strokes.json"), "-o", str(tmp_path / "o.exr")]) == 0
    V = read_texture(tmp_path / "o.exr", require=())["stretch"]
    ref = brush.brush_states(brush.load_states([full])[0],
                             dict(doc, field=None, strokes=[{"points": [[2, 6], [13, 5]]}]))[1]
    np.testing.assert_array_equal(V.astype(np.float32), ref.astype(np.float32))
