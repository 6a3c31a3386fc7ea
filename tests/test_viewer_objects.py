"""The viewer's objects (headless Chromium): the sphere against `pilefit render --geometry sphere`,
the cloth and a user OBJ mesh. Fixtures and helpers: ``conftest.py``, ``viewer_support.py``."""

import numpy as np
import pytest

from pilefit import render
from pilefit.cli import main
from pilefit.states import STATES
from pilefit.textures import read_texture
from pilefit.viewer import scene
from viewer_support import open_viewer, read_canvas, read_scene


SPHERE_RTOL = 2e-3  # float32 ray-sphere intersection and frame on the GPU vs float64 on the CPU (measured 3.4e-4)


@pytest.mark.parametrize("source", ["textures", "terms_textures"])
def test_sphere_matches_cpu_renderer(browser, source, tmp_path, request, monkeypatch):
    """The sphere (orthographic, texture once around) against `pilefit render --geometry sphere`:
    linear radiance per pixel, with and without the sky, and the 8-bit PNG; without and with the
    light-transport terms."""
    from PIL import Image

    textures = request.getfixturevalue(source)
    S, state = 160, 5
    light, view, exposure = (50, 30), (60, 200), 3.0
    server, page = open_viewer(browser, textures, f"object=sphere&repeats=1&ss=1&canvas={S}&filter=nearest")  # the CPU: --filter nearest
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
        import pilefit.commands.render as render_cmd  # its sphere repeats the texture as sphere.xml (2 x 1):

        monkeypatch.setattr(render_cmd, "SPHERE_TILES", (1, 1))  # once around, as repeats=1 here
        assert main(["render", str(textures / f"{STATES[state]}.exr"), "-o", str(png), "--geometry", "sphere",
                     "--light", f"{light[0]},{light[1]}", "--view", f"{view[0]},{view[1]}",
                     "--size", str(S), "--exposure", str(exposure), "--filter", "nearest"]) == 0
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
