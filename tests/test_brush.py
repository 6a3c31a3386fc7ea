"""The brushing model of section 5 (pilefit.brush) and `pilefit brush`."""

import json

import numpy as np
import pytest

from pilefit import brush, model
from pilefit.cli import main
from pilefit.states import STATES, brushing_direction, state_index
from pilefit.textures import read_texture, write_texture


def sggx(p):
    return model.sggx_matrix(p["basis"], p["sigma"])


def test_capsule_falloff_closed_form():
    """Perpendicular stroke: V = normalize((w, 1 - w)) with w = 1 - d / r inside the capsule."""
    H, W, r = 40, 60, 8.0
    V0 = brush.initial_stretch((H, W), "top_center")  # (0, 1): toward row 0
    assert np.allclose(V0, [0.0, 1.0])
    x0, x1, y = 15.0, 45.0, 20.3
    V = brush.apply_segment(V0, (x0, y), (x1, y), radius=r)  # toward +x = (1, 0)
    rows, cols = np.indices((H, W))
    px = np.clip(cols, x0, x1)
    d = np.hypot(cols - px, rows - y)
    w = np.maximum(0.0, 1 - d / r)
    expect = np.stack([w, 1 - w], -1)
    expect /= np.linalg.norm(expect, axis=-1, keepdims=True)
    np.testing.assert_allclose(V, expect, atol=1e-12)
    assert np.all(V[d >= r] == V0[d >= r])  # outside the capsule: bit for bit unchanged
    assert np.all(np.abs(np.linalg.norm(V, axis=-1) - 1) < 1e-12)


@pytest.mark.parametrize("state", STATES)
def test_stroke_direction_selects_named_state(state):
    """A stroke toward a state's brushing direction puts the texels in that state (t = 0)."""
    H = W = 41
    d = brushing_direction(state)  # texture frame: y toward row 0
    p0 = np.array([20.0, 20.0])
    p1 = p0 + 10 * np.array([d[0], -d[1]])  # (col, row)
    V = brush.apply_segment(brush.initial_stretch((H, W), (state_index(state) + 4) % 8), p0, p1, 6.0)
    k0, k1, t = brush.stretch_to_states(V[20:21, 20:21])
    k = state_index(state)
    assert (k0[0, 0] == k and t[0, 0] < 1e-9) or (k1[0, 0] == k and t[0, 0] > 1 - 1e-9)


def test_stretch_to_states_angles():
    a = np.radians([180.0, 202.5, 0.0, 157.5, 179.999])
    k0, k1, t = brush.stretch_to_states(np.stack([np.cos(a), np.sin(a)], -1))
    assert list(k0) == [0, 0, 4, 7, 7] and list(k1) == [1, 1, 5, 0, 0]
    np.testing.assert_allclose(t, [0, 0.5, 0, 0.5, 1 - 0.001 / 45], atol=1e-9)


def test_no_motion_zero_strength_and_bad_input():
    V0 = brush.initial_stretch((10, 10), 3)
    assert np.array_equal(brush.apply_segment(V0, (5, 5), (5, 5)), V0)
    assert np.array_equal(brush.apply_stroke(V0, [[1, 1], [8, 8]], 4.0, 0.0), V0)
    assert np.array_equal(brush.apply_stroke(V0, [[1, 1]], 4.0), V0)
    with pytest.raises(brush.StrokeError, match="radius"):
        brush.apply_segment(V0, (1, 1), (3, 3), radius=0)
    with pytest.raises(brush.StrokeError, match="strength"):
        brush.apply_segment(V0, (1, 1), (3, 3), strength=2)
    with pytest.raises(brush.StrokeError, match="finite"):
        brush.apply_stroke(V0, [[1, np.nan], [2, 2]])
    with pytest.raises(ValueError, match="state index"):
        brush.initial_stretch((3, 3), 9)


def test_exact_cancellation_guard():
    """V = -u and w = 1/2 cancel: the texel takes the stroke direction (no NaN)."""
    V0 = brush.initial_stretch((1, 21), "center_left")  # (-1, 0)
    V = brush.apply_segment(V0, (0.0, 0.0), (10.0, 0.0), radius=2.0, strength=0.5)  # +x, w = 0.5 on axis
    assert np.all(np.isfinite(V))
    np.testing.assert_array_equal(V[0, 5], [1.0, 0.0])


def test_blend_states_pure_and_midway():
    states = brush.demo_states((6, 7), seed=1)
    stack = brush.stack_states(states)
    for k in range(8):
        p = brush.blend_states(stack, brush.initial_stretch((6, 7), k))
        np.testing.assert_allclose(sggx(p), sggx(states[k]), atol=1e-12)
        np.testing.assert_allclose(p["kd"], states[k]["kd"], atol=1e-15)
    # midway between states 7 and 0 (the wrap): linear parts are the means
    a = np.radians(180 - 22.5)
    V = np.broadcast_to([np.cos(a), np.sin(a)], (6, 7, 2))
    p = brush.blend_states(stack, V)
    np.testing.assert_allclose(p["sigma"], 0.5 * (states[7]["sigma"] + states[0]["sigma"]), atol=1e-12)
    # slerp midpoint: equal rotation distance to both ends (after symmetry alignment)
    q7 = states[7]["basis"]
    q0 = model.align_quaternion(states[0]["basis"], q7)
    d7 = np.abs(np.sum(p["basis"] * q7, -1))
    d0 = np.abs(np.sum(p["basis"] * q0, -1))
    np.testing.assert_allclose(d7, d0, atol=1e-9)


def test_blend_independent_of_symmetry_variant():
    """Replacing a state's basis by a symmetry variant (same S) changes no blended S."""
    states = brush.demo_states((5, 5), seed=2)
    flipped = [dict(s) for s in states]
    flipped[3]["basis"] = model.symmetry_variants(states[3]["basis"])[..., 2, :] * -1
    a = np.radians(180 + 45 * 2.3)  # between states 2 and 3
    V = np.broadcast_to([np.cos(a), np.sin(a)], (5, 5, 2))
    p1 = brush.blend_states(brush.stack_states(states), V)
    p2 = brush.blend_states(brush.stack_states(flipped), V)
    np.testing.assert_allclose(sggx(p1), sggx(p2), atol=1e-12)


def test_edit_params():
    p = {"kd": np.full((2, 2, 3), 0.1), "ks": np.full((2, 2, 3), 0.5),
         "sigma": np.array([[[0.2, 0.8], [0.9, 0.3]], [[0.5, 0.5], [1.0, 2.0]]]), "basis": np.zeros((2, 2, 4))}
    e = brush.edit_params(p, kd_tint=[1, 0.5, 0], ks_tint=[2, 2, 2], smoothness=0.5, anisotropy=0.25)
    np.testing.assert_allclose(e["kd"][0, 0], [0.1, 0.05, 0])
    np.testing.assert_allclose(e["ks"][0, 0], [1, 1, 1])
    np.testing.assert_allclose(e["sigma"], [[[0.025, 0.4], [0.45, 0.0375]], [[0.0625, 0.25], [0.125, 1.0]]])
    assert e["basis"] is p["basis"] and p["sigma"][0, 0, 0] == 0.2  # input untouched
    for bad in ({"smoothness": 0}, {"anisotropy": 1.5}, {"kd_tint": [1, 1]}, {"ks_tint": [1, -1, 1]}):
        with pytest.raises(ValueError):
            brush.edit_params(p, **bad)


def _write_states(d, states):
    for s, p in zip(STATES, states):
        write_texture(d / f"{s}.exr", p)


def test_cli_brush_roundtrip(tmp_path):
    states = brush.demo_states((40, 50), seed=3)
    _write_states(tmp_path / "svbrdf", states)
    doc = {"initial_state": "bottom_center", "radius": 6,
           "strokes": [{"points": [[5, 20], [25, 18], [44, 21]]},
                       {"points": [[10, 35], [10, 5]], "radius": 4, "strength": 0.7}],
           "edit": {"ks_tint": [1, 0.8, 0.6], "smoothness": 0.9, "anisotropy": 0.8}}
    (tmp_path / "s.json").write_text(json.dumps(doc))
    out = tmp_path / "out.exr"
    assert main(["brush", str(tmp_path), "--strokes", str(tmp_path / "s.json"), "-o", str(out)]) == 0
    got = read_texture(out, require=("kd", "ks", "basis", "sigma", "stretch"))
    # the same states read back from float32 EXR, brushed in memory
    ref, V = brush.brush_states(brush.load_states([tmp_path])[0], doc)
    for k in ("kd", "ks", "basis", "sigma"):
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(got["stretch"], V, atol=1e-7)
    # texels out of reach of every stroke keep state 2 (with the edits)
    far = np.ones((40, 50), bool)
    far[10:30, :] = False
    far[:, 3:18] = False
    s2 = brush.edit_params(read_texture(tmp_path / "svbrdf" / "bottom_center.exr"), None, [1, 0.8, 0.6], 0.9, 0.8)
    np.testing.assert_allclose(got["sigma"][far], s2["sigma"][far], rtol=1e-6)
    assert not np.allclose(got["sigma"][20, 10:40], s2["sigma"][20, 10:40])
    # eight explicit paths in state order give the same output
    out2 = tmp_path / "out2.exr"
    paths = [str(tmp_path / "svbrdf" / f"{s}.exr") for s in STATES]
    assert main(["brush", *paths, "--strokes", str(tmp_path / "s.json"), "-o", str(out2)]) == 0
    np.testing.assert_array_equal(read_texture(out2, require=())["basis"], got["basis"])


def test_cli_brush_errors(tmp_path, capsys):
    _write_states(tmp_path, brush.demo_states((8, 8)))
    bad = tmp_path / "bad.json"
    for text, msg in (("{not json", "not a readable JSON"), ('{"strokes": [{"points": [[1]]}]}', "stroke 0"),
                      ('{"radius": -1}', "radius"), ('{"brushes": []}', "unknown keys"),
                      ('{"initial_state": "sideways"}', "sideways")):
        bad.write_text(text)
        assert main(["brush", str(tmp_path), "--strokes", str(bad), "-o", str(tmp_path / "o.exr")]) == 2
        err = capsys.readouterr().err
        assert msg in err and "bad.json" in err
    (tmp_path / "top_left.exr").unlink()
    bad.write_text("{}")
    assert main(["brush", str(tmp_path), "--strokes", str(bad), "-o", str(tmp_path / "o.exr")]) == 2
    assert "top_left" in capsys.readouterr().err
    assert not (tmp_path / "o.exr").exists()


# --------------------------------------------------------------------------- strokes in a viewer field


def _changed(V, state):
    return np.any(np.abs(V - brush.initial_stretch(V.shape[:2], state)) > 1e-9, axis=-1)


def test_field_strokes_change_the_same_texels_as_texel_strokes():
    """Round trip: strokes in the viewer's field coordinates (texture repeated across it) paint the
    texture like the same strokes in texel coordinates; crossing a repeat wraps around."""
    states = brush.demo_states((48, 64), seed=4)
    field = {"size": [960, 720], "repeats": [15, 15]}  # the viewer's default: field texel = material texel
    pts = [[5, 20], [25, 18], [44, 21]]
    tex = {"initial_state": "center_left", "radius": 6, "strokes": [{"points": pts}]}
    for i, j in ((0, 0), (7, 3), (14, 14)):
        doc = dict(tex, field=field, strokes=[{"points": [[x + 64 * i, y + 48 * j] for x, y in pts]}])
        _, V = brush.brush_states(states, doc)
        _, V_ref = brush.brush_states(states, tex)
        np.testing.assert_array_equal(V, V_ref)
        assert 300 < _changed(V, 0).sum() < 1500
    # across a repeat's edge (x 60 -> 70, y 46 -> 50): the copies shifted by one texture, wrapped
    doc = dict(tex, field=field, strokes=[{"points": [[64 * 3 + 60, 48 * 2 + 46], [64 * 3 + 70, 48 * 2 + 50]]}])
    _, V = brush.brush_states(states, doc)
    copies = [{"points": [[60 - 64 * i, 46 - 48 * j], [70 - 64 * i, 50 - 48 * j]]} for j in (0, 1) for i in (0, 1)]
    _, V_ref = brush.brush_states(states, dict(tex, strokes=copies))
    np.testing.assert_array_equal(V, V_ref)
    ch = _changed(V, 0)
    assert ch[47, 63] and ch[0, 0] and ch[2, 5] and ch[47, 2] and not ch[24, 32]
    # the field's outer edges do not wrap (one repeat: the field is the texture, as in the viewer)
    edge = dict(tex, radius=9, strokes=[{"points": [[2, 3], [30, 44]]}])
    _, V = brush.brush_states(states, dict(edge, field={"size": [64, 48], "repeats": [1, 1]}))
    np.testing.assert_array_equal(V, brush.brush_states(states, edge)[1])
    assert not _changed(V, 0)[:, 50:].any()
    # a field at another scale than the texture (half the texels per repeat): coordinates and radius scale
    doc = dict(tex, field={"size": [480, 360], "repeats": [15, 15]},
               strokes=[{"points": [[(x + 0.5) / 2 - 0.5, (y + 0.5) / 2 - 0.5] for x, y in pts], "radius": 3}])
    _, V = brush.brush_states(states, doc)
    _, V_ref = brush.brush_states(states, tex)
    np.testing.assert_allclose(V, V_ref, atol=1e-12)


def test_strokes_that_miss_are_refused():
    states = brush.demo_states((16, 16), seed=4)
    field = {"size": [960, 960], "repeats": [60, 60]}
    out = {"points": [[2000, 30], [2100, 40]]}
    with pytest.raises(brush.StrokeError, match=r"1 of 2 strokes miss the field \(960x960 .*stroke 1\)"):
        brush.brush_states(states, {"field": field, "strokes": [{"points": [[5, 5], [9, 9]]}, out]})
    # just outside, but the capsule reaches in: accepted
    brush.brush_states(states, {"field": field, "radius": 5, "strokes": [{"points": [[-3, 5], [-3, 50]]}]})
    # old files (texel coordinates): refused only when every stroke misses the texture
    with pytest.raises(brush.StrokeError, match="every stroke misses the 16x16 texture"):
        brush.brush_states(states, {"radius": 5, "strokes": [out, {"points": [[30, 30], [40, 40]]}]})
    _, V = brush.brush_states(states, {"radius": 5, "strokes": [out, {"points": [[3, 3], [9, 9]]}]})
    assert _changed(V, 0).any()
    assert brush.brush_states(states, {"strokes": []})[1].shape == (16, 16, 2)  # no strokes: nothing to miss
    for bad in ({"size": [960, 960]}, {"size": [0, 960], "repeats": [1, 1]}, {"size": [9, 9], "repeats": [1, "2"]}):
        with pytest.raises(brush.StrokeError, match="field"):
            brush.validate_strokes({"field": bad})


def test_cli_brush_field_strokes(tmp_path, capsys):
    """`pilefit brush` on a viewer export (field recorded): the texels change; strokes off the field
    or off the texture (old files) are one-line errors naming the file, exit 2, no output."""
    _write_states(tmp_path, brush.demo_states((64, 64), seed=5))
    src = tmp_path / "strokes.json"
    field = {"size": [960, 960], "repeats": [15, 15]}
    src.write_text(json.dumps({"initial_state": "center_left", "radius": 30, "field": field,
                               "strokes": [{"points": [[400, 500], [520, 480]]}, {"points": [[100, 900], [150, 700]]}]}))
    out = tmp_path / "out.exr"
    assert main(["brush", str(tmp_path), "--strokes", str(src), "-o", str(out)]) == 0
    msg = capsys.readouterr().out
    assert "2 strokes on 64x64 texels (from the viewer's 960x960 field, texture repeated 15x15, wrapped)" in msg
    changed = int(msg.split("(")[-1].split()[0])
    assert changed > 1000
    V = read_texture(out, require=())["stretch"]
    assert _changed(V, 0).sum() == changed
    for doc, what in (({"field": field, "strokes": [{"points": [[1200, 50], [1300, 60]]}]}, "strokes miss the field"),
                      ({"strokes": [{"points": [[400, 500], [520, 480]]}]}, "every stroke misses the 64x64 texture")):
        src.write_text(json.dumps(doc))
        assert main(["brush", str(tmp_path), "--strokes", str(src), "-o", str(tmp_path / "o.exr")]) == 2
        err = capsys.readouterr().err
        assert what in err and "strokes.json" in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "o.exr").exists()
