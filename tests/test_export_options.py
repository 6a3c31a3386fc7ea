"""``pilefit export``'s scene options (--light, --view, --size), their defaults shared with
``pilefit render`` (:mod:`pilefit.scene_defaults`), and the progress of the glTF export."""

import argparse
import io
import json
import xml.etree.ElementTree as ET

import numpy as np
import OpenEXR
import pytest

from cli_support import one_line_error
from pilefit import scene_defaults as sd
from pilefit.cli import main
from pilefit.render import direction


@pytest.fixture
def quick_gltf_fit(monkeypatch):
    """The glTF material fit with few pairs (as tests/test_cli_defects.py)."""
    import pilefit.gltf.fit as gfit

    real = gfit.fit_texture
    monkeypatch.setattr(gfit, "fit_texture", lambda tex, **kw: real(tex, **{**kw, "n_pairs": 48, "max_iter": 3,
                                                                              "error_pairs": 64}))


def _scene(folder, name):
    """(light direction, camera direction, resolution default or None) of a scene file."""
    root = ET.parse(folder / name).getroot()
    light = -np.array([float(root.find("emitter/vector").get(k)) for k in "xyz"])
    M = np.array(root.find("sensor/transform/matrix").get("value").split(), dtype=float).reshape(4, 4)
    view = -M[:3, 2]
    res = {d.get("name"): d.get("value") for d in root.findall("default")}.get("resolution")
    return light, view / np.linalg.norm(view), res


def _parsers():
    from pilefit.commands import export, render

    top = argparse.ArgumentParser()
    sub = top.add_subparsers()
    render.register(sub)
    export.register(sub)
    return sub.choices["render"], sub.choices["export"]


def test_defaults_are_one_set_for_render_and_export():
    """render, export and the Mitsuba exporter take their defaults from scene_defaults: the same objects."""
    from pilefit.commands.render import directions
    from pilefit.mitsuba import compare
    from pilefit.mitsuba import export as mexp

    assert mexp.PLANE_LIGHT is sd.PLANE_LIGHT and mexp.PLANE_VIEW is sd.PLANE_VIEW
    assert mexp.SPHERE_LIGHT is sd.SPHERE_LIGHT and mexp.SPHERE_VIEW is sd.SPHERE_VIEW
    assert mexp.SPHERE_TILES is sd.SPHERE_TILES and compare.SPHERE_TILES is sd.SPHERE_TILES
    assert mexp.SPHERE_SIZE is sd.SPHERE_SIZE
    assert mexp.write_scene.__defaults__[:4] == (sd.PLANE_LIGHT, sd.PLANE_VIEW, sd.SPHERE_LIGHT, sd.SPHERE_VIEW)
    assert mexp.write_scene.__kwdefaults__ is None and mexp.write_scene.__defaults__[-1] is sd.SPHERE_SIZE
    from pilefit.render.lookup import PYRAMID_METHOD  # sphere.xml's pyramid is pilefit render's

    assert mexp.write_scene.__defaults__[4] == PYRAMID_METHOD
    render_p, export_p = _parsers()
    r = render_p.parse_args(["t.exr", "-o", "x.png", "--geometry", "sphere"])
    e = export_p.parse_args(["t.exr", "--to", "mitsuba", "-o", "d"])
    assert (r.light, r.view, r.size) == (e.light, e.view, e.size) == (None, None, None)  # -> scene_defaults
    assert directions(r) == (sd.SPHERE_LIGHT, sd.SPHERE_VIEW)
    assert directions(render_p.parse_args(["t.exr", "-o", "x.png"])) == (sd.PLANE_LIGHT, sd.PLANE_VIEW)
    assert mexp.scene_options(e) == {}  # write_scene's defaults: the same objects
    helps = {a.dest: a.help for a in export_p._actions}
    assert sd.format_angles(sd.SPHERE_LIGHT) in helps["light"] and str(sd.SPHERE_SIZE) in helps["size"]


def test_default_scenes_have_render_defaults(tmp_path, texture):
    assert main(["export", str(texture), "--to", "mitsuba", "-o", str(tmp_path / "s"), "--quiet"]) == 0
    light, view, res = _scene(tmp_path / "s", "sphere.xml")
    np.testing.assert_allclose(light, direction(*sd.SPHERE_LIGHT), atol=1e-8)
    np.testing.assert_allclose(view, direction(*sd.SPHERE_VIEW), atol=1e-8)
    assert res == str(sd.SPHERE_SIZE)
    light, view, _ = _scene(tmp_path / "s", "plane.xml")
    np.testing.assert_allclose(light, direction(*sd.PLANE_LIGHT), atol=1e-8)
    np.testing.assert_allclose(view, direction(*sd.PLANE_VIEW), atol=1e-8)


def test_light_view_size_reach_both_scenes(tmp_path, texture, capsys):
    out = tmp_path / "s"
    assert main(["export", str(texture), "--to", "mitsuba", "-o", str(out), "--light", "40,10",
                 "--view", "30,200", "--size", "64"]) == 0
    assert "sphere.xml" in capsys.readouterr().out
    for name in ("plane.xml", "sphere.xml"):
        light, view, res = _scene(out, name)
        np.testing.assert_allclose(light, direction(40, 10), atol=1e-8)
        np.testing.assert_allclose(view, direction(30, 200), atol=1e-8)
    assert _scene(out, "sphere.xml")[2] == "64"
    rec = json.loads((out / "pilefit-scene.json").read_text())
    for scene in ("plane", "sphere"):
        np.testing.assert_allclose(rec[scene]["light"], direction(40, 10), atol=1e-12)
        np.testing.assert_allclose(rec[scene]["view"], direction(30, 200), atol=1e-12)
    assert "theta 40.0, phi 10.0 deg" in (out / "README.md").read_text()


@pytest.mark.parametrize("args,option", [
    (["--light", "30"], "--light"), (["--light", "a,b"], "--light"), (["--view", "nan,0"], "--view"),
    (["--view", "1,2,3"], "--view"), (["--view", "95,0"], "--view"), (["--size", "0"], "--size"),
])
def test_bad_scene_options_give_one_line_naming_the_option(tmp_path, texture, capsys, args, option):
    out = tmp_path / "s"
    assert main(["export", str(texture), "--to", "mitsuba", "-o", str(out), *args]) == 2
    assert option in one_line_error(capsys, "export")
    assert not out.exists()


@pytest.mark.parametrize("option", [["--view", "10,0"], ["--pyramid", "sggx"]])
def test_scene_options_are_refused_for_gltf(tmp_path, texture, capsys, option):
    out = tmp_path / "x.glb"
    assert main(["export", str(texture), "--to", "gltf", "-o", str(out), *option]) == 2
    assert option[0] in one_line_error(capsys, "export")
    assert not out.exists()


def test_pyramid_option_picks_the_level_textures(tmp_path, texture):
    from pilefit.lod_fit import pyramid
    from pilefit.mitsuba import encode_maps
    from pilefit.textures import read_texture

    params = read_texture(texture)
    for method in ("fit", "sggx"):
        out = tmp_path / method
        assert main(["export", str(texture), "--to", "mitsuba", "-o", str(out), "--pyramid", method, "--quiet"]) == 0
        rec = json.loads((out / "pilefit-scene.json").read_text())
        levels = pyramid(params, method)
        assert rec["pyramid"] == {"method": method, "levels": len(levels) - 1, "folder": "pyramid"}
        want = encode_maps({k: v for k, v in levels[1].items() if k != "valid"})["ks"]
        with OpenEXR.File(str(out / "pyramid" / "ks_1.exr"), separate_channels=True) as f:
            got = np.stack([f.channels()[c].pixels for c in "RGB"], -1)
        np.testing.assert_array_equal(got, want)
        assert f"`{method}`" in (out / "README.md").read_text()
    with OpenEXR.File(str(tmp_path / "fit" / "pyramid" / "ks_1.exr"), separate_channels=True) as f:
        fit_ks = f.channels()["R"].pixels
    with OpenEXR.File(str(tmp_path / "sggx" / "pyramid" / "ks_1.exr"), separate_channels=True) as f:
        assert not np.array_equal(fit_ks, f.channels()["R"].pixels)  # the refit moved the levels


@pytest.mark.parametrize("to,value,words", [("gltf", "three", "unknown convention 'three'"),
                                           ("mitsuba", "blender", "only with --to gltf")])
def test_bad_anisotropy_convention_is_one_line(tmp_path, texture, capsys, to, value, words):
    out = tmp_path / ("x.glb" if to == "gltf" else "s")
    assert main(["export", str(texture), "--to", to, "-o", str(out), "--anisotropy-convention", value]) == 2
    assert words in one_line_error(capsys, "export")
    assert not out.exists()


def test_blender_convention_export_is_named_in_the_file(tmp_path, texture, quick_gltf_fit):
    pygltflib = pytest.importorskip("pygltflib", reason="pygltflib is not installed (extra 'gltf')")
    conv = {}
    for name in ("khr", "blender"):
        out = tmp_path / f"{name}.glb"
        assert main(["export", str(texture), "--to", "gltf", "-o", str(out), "--quiet",
                     "--anisotropy-convention", name]) == 0
        conv[name] = pygltflib.GLTF2().load(str(out))
    for name, g in conv.items():
        assert g.materials[0].extras["pilefit"]["anisotropy_convention"] == name
    # the roughness and anisotropy images are written for Blender
    blobs = {k: g.binary_blob() for k, g in conv.items()}
    assert blobs["khr"] != blobs["blender"]


def test_render_names_the_option_in_its_error(tmp_path, texture, capsys):
    assert main(["render", str(texture), "-o", str(tmp_path / "x.png"), "--view", "1"]) == 2
    line = one_line_error(capsys, "render")
    assert "--view" in line and "THETA,PHI" in line


def test_render_sphere_defaults_are_the_exported_sphere(tmp_path, texture):
    """pilefit render --geometry sphere with its defaults = render_sphere at the scene defaults."""
    from PIL import Image

    from pilefit import render
    from pilefit.textures import read_texture

    out = tmp_path / "s.png"
    assert main(["render", str(texture), "-o", str(out), "--geometry", "sphere", "--size", "24"]) == 0
    lin, _ = render.render_sphere(read_texture(texture), direction(*sd.SPHERE_LIGHT), direction(*sd.SPHERE_VIEW),
                                  24, tiles=sd.SPHERE_TILES, filter="trilinear")
    assert np.array_equal(np.asarray(Image.open(out)), render.tonemap(lin))


# --------------------------------------------------------------------------- progress


class _Stream(io.StringIO):
    def __init__(self, tty):
        super().__init__()
        self.tty = tty

    def isatty(self):
        return self.tty


def test_progress_lines_and_terminal_line():
    from pilefit.progress import LOG_EVERY, Progress

    t = [0.0]
    log = _Stream(False)
    p = Progress("job", stream=log, clock=lambda: t[0])
    for done, now in ((0, 0.0), (10, 1.0), (20, LOG_EVERY + 0.5), (25, LOG_EVERY + 1.0)):
        t[0] = now
        p(done, 40)
    p.close()  # the held-back 25/40
    lines = log.getvalue().splitlines()
    assert [ln.split(":")[1].split()[0] for ln in lines] == ["0/40", "20/40", "25/40"]
    assert lines[1] == f"job: 20/40 texels, {LOG_EVERY + 0.5:.1f} s, {20 / (LOG_EVERY + 0.5):.0f} texels/s"
    tty = _Stream(True)
    p = Progress("job", stream=tty, clock=lambda: t[0])
    for done in (0, 20, 40):
        t[0] += 1.0
        p(done, 40)
    p.close()
    assert tty.getvalue().startswith("\rjob: 0/40") and tty.getvalue().endswith(" texels/s\n")
    assert tty.getvalue().count("\r") == 3 and tty.getvalue().count("\n") == 1
    quiet = _Stream(False)
    p = Progress("job", quiet=True, stream=quiet)
    p(0, 1), p(1, 1), p.close()
    assert quiet.getvalue() == ""


def test_blocked_gltf_fit_equals_the_whole_fit():
    import pilefit.gltf.fit as gfit
    from pilefit import brush
    from pilefit.gltf.export import fit_in_blocks

    tex = {k: np.asarray(v, np.float64) for k, v in brush.demo_states((6, 5), seed=2)[0].items()
           if k in ("kd", "ks", "basis", "sigma")}
    kw = {"n_pairs": 48, "max_iter": 3, "error_pairs": 64}
    calls = []
    parts = fit_in_blocks(tex, lambda d, n: calls.append((d, n)), block_texels=12, **kw)  # 6 rows of 5: blocks of 2 rows
    whole = gfit.fit_texture(tex, **kw)
    assert calls == [(0, 30), (10, 30), (20, 30), (30, 30)]
    assert parts.keys() == whole.keys()
    for k in whole:
        np.testing.assert_array_equal(parts[k], whole[k], err_msg=k)


def test_gltf_export_prints_progress_unless_quiet(tmp_path, texture, quick_gltf_fit, monkeypatch, capsys):
    import pilefit.gltf.export as gexport
    import pilefit.progress

    monkeypatch.setattr(gexport, "BLOCK_TEXELS", 12)  # 6 rows of 5 texels: blocks of 2 rows
    monkeypatch.setattr(pilefit.progress, "LOG_EVERY", 0.0)  # every block (stderr is not a terminal here)
    assert main(["export", str(texture), "--to", "gltf", "-o", str(tmp_path / "x.glb")]) == 0
    err = capsys.readouterr().err.splitlines()
    lines = [ln for ln in err if ln.startswith(f"glTF fit {texture}: ")]
    assert [ln.split(": ")[1].split()[0] for ln in lines] == ["0/30", "10/30", "20/30", "30/30"]
    assert all(ln.endswith(" texels/s") and "\r" not in ln for ln in lines)
    assert main(["export", str(texture), "--to", "gltf", "-o", str(tmp_path / "y.glb"), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and "texels/s" not in cap.out


def test_gltf_export_of_invalid_texels_says_how_many_and_what_is_written(tmp_path, quick_gltf_fit, capsys):
    """Texels with valid = 0 (whatever their maps hold, NaN included) are written as the fit's
    fallback, error NaN, left out of the summary, counted in the log and the file's extras; none
    left: one line. (A NaN at a valid texel is an error: tests/test_gltf.py.)"""
    pygltflib = pytest.importorskip("pygltflib", reason="pygltflib is not installed (extra 'gltf')")
    from pilefit import brush
    from pilefit.textures import read_texture, write_texture

    p = brush.demo_states((6, 5), seed=2)[0]
    p["valid"] = np.ones(p["kd"].shape[:2], np.float32)
    p["valid"][1, 2] = p["valid"][3, 4] = 0
    p["kd"][3, 4] = np.nan
    src, out = tmp_path / "t.exr", tmp_path / "t.glb"
    write_texture(src, p)
    assert main(["export", str(src), "--to", "gltf", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "2 invalid texels written as the fit's fallback" in err, err
    extras = pygltflib.GLTF2().load(str(out)).materials[0].extras["pilefit"]
    assert extras["invalid_texels"] == 2 and "fallback" in extras["invalid_texels_written_as"]
    e = read_texture(tmp_path / "t.params.exr", require=())
    bad = np.zeros(p["kd"].shape[:2], bool)
    bad[1, 2] = bad[3, 4] = True
    assert np.isnan(e["error_db"][bad]).all() and np.isfinite(e["error_db"][~bad]).all()
    assert np.isfinite(extras["median_error_db"])
    assert np.all(e["base"][bad] < 0.02)  # black: the fallback kd = ks = 0
    p["valid"][:] = 0
    write_texture(src, p)
    assert main(["export", str(src), "--to", "gltf", "-o", str(tmp_path / "n.glb")]) == 2
    assert "no valid texel" in one_line_error(capsys, "export")
    assert not (tmp_path / "n.glb").exists()
