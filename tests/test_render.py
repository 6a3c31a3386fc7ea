"""The compiled renderer (pilefit.render) and `pilefit render`."""

import numpy as np
import pytest

from pilefit import brush, model, render
from pilefit.cli import main
from pilefit.scene_defaults import SPHERE_TILES
from pilefit.textures import read_texture, write_texture


def fit_params(npz_path):
    d = np.load(npz_path)
    return {"kd": d["kd"], "ks": d["ks"], "basis": d["quat_xyzw"], "sigma": d["sigma_xy"]}


def oracle(p, wi, wo):
    """Independent NumPy path: pilefit.model.eval_brdf times cos_i."""
    f = model.eval_brdf(wi, wo, np.asarray(p["basis"], float), np.asarray(p["sigma"], float),
                        np.asarray(p["ks"], float), np.asarray(p["kd"], float))
    return f * max(wi[2], 0.0)


def uniform(shape, kd=(0.1, 0.2, 0.3), ks=(0.0, 0.0, 0.0), basis=(0, 0, 0, 1.0), sigma=(1.0, 1.0)):
    H, W = shape
    return {"kd": np.broadcast_to(kd, (H, W, 3)).astype(float), "ks": np.broadcast_to(ks, (H, W, 3)).astype(float),
            "basis": np.broadcast_to(basis, (H, W, 4)).astype(float),
            "sigma": np.broadcast_to(sigma, (H, W, 2)).astype(float)}


@pytest.mark.parametrize("light,view", [((30, 20), (45, 200)), ((0, 0), (0, 0)), ((75, 300), (60, 120)),
                                        ((60, 10), (60, 190))])
def test_flat_matches_numpy_model_on_real_fits(alcantara_fits, light, view):
    for path in alcantara_fits.values():
        p = fit_params(path)
        wi, wo = render.direction(*light), render.direction(*view)
        img = render.render_flat(p, wi, wo)
        ref = oracle(p, wi, wo)
        assert img.shape == (150, 150, 3) and img.dtype == np.float32
        np.testing.assert_allclose(img, ref, rtol=2e-6, atol=1e-7 * ref.max())


def test_flat_lommel_seeliger_closed_form():
    """S = I: specular = ks / (4 pi (cos_i + cos_o)) (SPEC 1), times cos_i, plus kd cos_i / pi."""
    p = uniform((3, 4), kd=(0.05, 0.1, 0.2), ks=(1.0, 0.5, 0.25))
    wi, wo = render.direction(40, 10), render.direction(20, 250)
    ci, co = wi[2], wo[2]
    expect = (np.array([1.0, 0.5, 0.25]) / (4 * np.pi * (ci + co)) + np.array([0.05, 0.1, 0.2]) / np.pi) * ci
    np.testing.assert_allclose(render.render_flat(p, wi, wo), np.broadcast_to(expect, (3, 4, 3)), rtol=1e-6)


def test_flat_below_horizon_and_bad_input():
    p = uniform((2, 2), ks=(1, 1, 1))
    assert np.all(render.render_flat(p, render.direction(95, 0), render.direction(10, 0)) == 0)
    assert np.all(render.render_flat(p, render.direction(10, 0), render.direction(91, 0)) == 0)
    with pytest.raises(ValueError, match="finite"):
        render.direction(np.nan, 0)
    bad = dict(p, sigma=np.full((2, 2, 2), np.nan))
    with pytest.raises(ValueError, match="sigma"):
        render.render_flat(bad, (0, 0, 1), (0, 0, 1))
    with pytest.raises(ValueError, match="basis"):
        render.render_flat(dict(p, basis=np.zeros((2, 2, 4))), (0, 0, 1), (0, 0, 1))
    with pytest.raises(ValueError, match="kd"):
        render.render_flat({k: v for k, v in p.items() if k != "kd"}, (0, 0, 1), (0, 0, 1))


def test_sphere_lambertian_closed_form():
    kd = np.array([0.3, 0.6, 0.9])
    p = uniform((8, 16), kd=kd)
    light = render.direction(50, 30)
    img, mask = render.render_sphere(p, light, view=(0, 0, 1), size=64)
    # view along +z, orthographic: pixel (r, c) sees the normal (x, y, sqrt(1 - x^2 - y^2))
    s = (np.arange(64) + 0.5) / 64 * 2 - 1
    X, Y = np.meshgrid(s, -s)
    inside = X ** 2 + Y ** 2 < 1
    assert np.array_equal(mask, inside)
    n = np.stack([X, Y, np.sqrt(np.maximum(0, 1 - X ** 2 - Y ** 2))], -1)
    expect = kd / np.pi * np.maximum(n @ light, 0)[..., None] * inside[..., None]
    np.testing.assert_allclose(img, expect, atol=1e-6)


def test_sphere_frame_matches_flat_patch():
    """At the sphere point facing the camera the shading frame is the texture frame (x east, y north)."""
    p = uniform((4, 8), kd=(0.01, 0.01, 0.01), ks=(1, 1, 1), sigma=(0.2, 0.7),
                basis=model.matrix_to_quat(model.quat_to_matrix([0.1, -0.2, 0.3, 0.9])))
    # the point of the sphere at longitude 90 deg, latitude 0: east = -x, north = +z, normal = +y
    view = np.array([0.0, 1.0, 0.0])
    light_local = render.direction(35, 70)
    R_frame = np.array([[-1, 0, 0], [0, 0, 1], [0, 1, 0]], float).T  # columns east, north, normal
    light_world = R_frame @ light_local
    img, _ = render.render_sphere(p, light_world, view=view, size=65)
    flat = render.render_flat(p, light_local, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(img[32, 32], flat[0, 0], rtol=2e-3)


def test_mesh_plane_and_rotation_covariance():
    """A textured PyVista plane renders the flat-patch value; rotating mesh, light and view together changes nothing."""
    import pyvista as pv

    p = uniform((8, 8), kd=(0.02, 0.02, 0.02), ks=(0.8, 0.8, 0.8), sigma=(0.15, 0.6),
                basis=model.normalize(np.array([0.05, 0.2, 0.4, 0.9])))
    wi, wo = render.direction(40, 30), render.direction(25, 160)
    flat = render.render_flat(p, wi, wo)[0, 0]
    plane = pv.Plane(i_resolution=4, j_resolution=4).texture_map_to_plane()
    img, mask = render.render_mesh(p, plane, wi, view=wo, size=48)
    assert mask.mean() > 0.3
    np.testing.assert_allclose(img[mask], np.broadcast_to(flat, img[mask].shape), rtol=1e-5)
    ang = 70.0
    c, s = np.cos(np.radians(ang)), np.sin(np.radians(ang))
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    img2, mask2 = render.render_mesh(p, plane.rotate_z(ang, inplace=False), Rz @ wi, view=Rz @ wo, size=48)
    np.testing.assert_allclose(img2[mask2], np.broadcast_to(flat, img2[mask2].shape), rtol=1e-5)
    with pytest.raises(ValueError, match="texture coordinates"):
        render.render_mesh(p, pv.Sphere(), wi, view=wo, size=8)


def test_mesh_sphere_lambertian():
    import pyvista as pv

    kd = np.array([0.5, 0.5, 0.5])
    mesh = pv.Sphere(theta_resolution=96, phi_resolution=48).texture_map_to_sphere()
    light = render.direction(30, 200)
    img, mask = render.render_mesh(uniform((8, 8), kd=kd), mesh, light, view=(0, 0, 1), size=64)
    s = (np.arange(64) + 0.5) / 64 * 2 - 1
    X, Y = np.meshgrid(s, -s)
    r = np.sqrt(X ** 2 + Y ** 2) * 1.05 * 0.5  # the mesh is fitted to 1/1.05 of the frame, radius 0.5
    inner = r < 0.45
    n = np.stack([X, Y, np.zeros_like(X)], -1) * 1.05 * 0.5 / 0.5
    n[..., 2] = np.sqrt(np.maximum(0, 1 - n[..., 0] ** 2 - n[..., 1] ** 2))
    expect = kd[0] / np.pi * np.maximum(n @ light, 0)
    assert mask[inner].all()
    np.testing.assert_allclose(img[inner][:, 0], expect[inner], atol=0.01)


def test_environment_white_furnace_and_point_light():
    kd = np.array([0.2, 0.5, 0.8])
    p = uniform((4, 4), kd=kd)
    dirs, w = render.environment_samples(np.ones((64, 128, 3)))
    np.testing.assert_allclose(w.sum(0), 4 * np.pi, rtol=1e-9)
    img, mask = render.render_sphere(p, None, view=(0.3, 0.1, 1), size=24, environment=np.ones((32, 64, 3)))
    np.testing.assert_allclose(img[mask], np.broadcast_to(kd, img[mask].shape), rtol=5e-3)  # sum kd/pi cos dw = kd
    # point light: L = kd / pi cos_i I / d^2 with the exact distance to each sphere point
    pos = 3.0 * render.direction(40, 60)
    img, mask = render.render_sphere(p, {"position": pos, "intensity": 5.0}, view=(0, 0, 1), size=32)
    s = (np.arange(32) + 0.5) / 32 * 2 - 1
    X, Y = np.meshgrid(s, -s)
    P = np.stack([X, Y, np.sqrt(np.maximum(0, 1 - X ** 2 - Y ** 2))], -1)[mask]
    d = pos - P
    r2 = np.sum(d * d, -1)
    cos_i = np.maximum(np.sum(P * d, -1) / np.sqrt(r2), 0)
    np.testing.assert_allclose(img[mask], kd / np.pi * (cos_i * 5.0 / r2)[:, None], rtol=1e-5, atol=1e-9)
    with pytest.raises(ValueError, match="environment"):
        render.environment_samples(np.ones((4, 4)))
    with pytest.raises(ValueError, match="light"):
        render.render_sphere(p, None)


def test_tonemap_and_png(tmp_path):
    from PIL import Image

    x = np.array([[[0.0, 0.5, 1.0], [2.0, 0.25, 0.0031308]]])
    t = render.tonemap(x)
    assert t.dtype == np.uint8 and t[0, 0, 0] == 0 and t[0, 0, 2] == 255 and t[0, 1, 0] == 255
    assert t[0, 0, 1] == round((1.055 * 0.5 ** (1 / 2.4) - 0.055) * 255)
    assert np.array_equal(render.tonemap(x / 2, exposure=1), t)
    assert render.tonemap(np.array([[[1e6, 1, 0]]]), method="reinhard")[0, 0, 0] == 255
    with pytest.raises(ValueError, match="NaN"):
        render.tonemap(np.full((1, 1, 3), np.nan))
    render.write_png(tmp_path / "a.png", t)
    assert np.array_equal(np.asarray(Image.open(tmp_path / "a.png")), t)
    assert [q.name for q in tmp_path.iterdir()] == ["a.png"]


def _small_btf(tmp_path, p, cosine_divided=False):
    from pilefit.btf import write_btf

    lights = np.array([render.direction(t, f) for t, f in [(0, 0), (30, 20), (45, 135), (60, 250), (75, 300)]])
    views = np.array([render.direction(t, f) for t, f in [(0, 0), (23.5, 90), (52.5, 200), (67.5, 330)]])
    H, W = p["kd"].shape[:2]
    vals = np.empty((H, W, len(views), len(lights), 3))
    for v, wo in enumerate(views):
        for l, wi in enumerate(lights):
            vals[:, :, v, l] = oracle(p, wi, wo) / (wi[2] if cosine_divided else 1.0)
    path = tmp_path / ("cd.btf" if cosine_divided else "m.btf")
    write_btf(path, vals.astype(np.float32), lights, views, cosine_divided=cosine_divided)
    return path, lights, views


@pytest.mark.parametrize("cosine_divided", [False, True])
def test_render_comparison_against_written_btf(tmp_path, cosine_divided):
    from pilefit.btf import read_btf

    p = brush.demo_states((12, 10), seed=4)[2]
    path, lights, views = _small_btf(tmp_path, p, cosine_divided)
    btf = read_btf(path)
    res = render.render_comparison(p, btf, 2, 1)
    assert res["light_index"] == 2 and res["view_index"] == 1
    assert res["rmse"] < 1e-6 * float(res["measured"].max())
    # a direction snaps to the nearest measured one
    res2 = render.render_comparison(p, btf, render.direction(58, 245), render.direction(50, 195))
    assert (res2["light_index"], res2["view_index"]) == (3, 2)
    # a wrong fit shows up in the error image
    wrong = dict(p, ks=p["ks"] * 1.5)
    res3 = render.render_comparison(wrong, btf, 1, 0)
    np.testing.assert_allclose(res3["error"], res3["rendered"] - res3["measured"])
    assert res3["rmse"] > 1e-3 * float(res3["measured"].max())
    panel = render.comparison_image(res3, exposure=1)
    assert panel.shape == (12, 3 * 10 + 8, 3) and panel.dtype == np.uint8
    with pytest.raises(ValueError, match="out of range"):
        render.render_comparison(p, btf, 9, 0)
    # interpolation: exact at a measured direction; elsewhere the 9-term sum of f, times cos_i
    at = render.render_comparison(p, btf, lights[3], views[2], interpolate=True)
    np.testing.assert_allclose(at["measured"], res2["measured"], rtol=1e-5, atol=1e-8)
    from pilefit.btf import BTFInterpolator

    wi, wo = render.direction(50, 200), render.direction(40, 120)
    mid = render.render_comparison(p, btf, wi, wo, interpolate=True)
    np.testing.assert_allclose(mid["light"], wi)
    np.testing.assert_allclose(mid["view"], wo)
    vi, li, w = BTFInterpolator(btf.lights, btf.views).weights(wi[None], wo[None])
    f = sum(float(wk) * btf.image(int(v), int(l), brdf=True) for v, l, wk in zip(vi[0], li[0], w[0]))
    np.testing.assert_allclose(mid["measured"], f * wi[2], rtol=1e-4, atol=1e-7)
    assert np.abs(mid["error"]).max() > 0  # interpolation is not the model


def _srgb_to_linear(u8):
    """8-bit sRGB -> linear, the inverse of the transfer curve of :func:`render.tonemap`."""
    c = np.asarray(u8, float) / 255
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def test_cli_render(tmp_path, capsys):
    from PIL import Image

    def run(name, *args):
        assert main(["render", str(tex), "-o", str(tmp_path / name), *args]) == 0
        return np.asarray(Image.open(tmp_path / name))

    p = brush.demo_states((12, 10), seed=5)[0]
    tex = tmp_path / "t.exr"
    write_texture(tex, p)
    img = run("o.png", "--light", "30,20", "--view", "10,180")
    q = read_texture(tex)
    expect = render.tonemap(render.render_flat(q, render.direction(30, 20), render.direction(10, 180)))
    assert np.array_equal(img, expect)

    # --exposure and --tonemap, read back from 8 bits: the sphere's linear radiance x at
    # exposure 2 (clamp) is 4 x that at exposure 0, half that at exposure 3, and Reinhard maps
    # it to x / (1 + x)
    sphere = ("--geometry", "sphere", "--size", "32", "--light", "30,20", "--view", "0,0")
    x = _srgb_to_linear(run("s2.png", *sphere, "--exposure", "2"))
    assert x.shape == (32, 32, 3)
    lit = (x > 0.05) & (x < 0.45)  # well above 8-bit steps, below clamping at 2 x
    assert lit.sum() > 1000
    bright = x > 0.1
    assert bright.sum() > 300
    np.testing.assert_allclose(_srgb_to_linear(run("s0.png", *sphere))[bright], x[bright] / 4, rtol=0.08)
    np.testing.assert_allclose(_srgb_to_linear(run("s3.png", *sphere, "--exposure", "3"))[lit], 2 * x[lit],
                               rtol=0.03)
    rh = run("r2.png", *sphere, "--exposure", "2", "--tonemap", "reinhard")
    np.testing.assert_allclose(_srgb_to_linear(rh)[lit], x[lit] / (1 + x[lit]), rtol=0.03)
    # the sphere's texture repeats: those of the exported sphere.xml (scene_defaults)
    lin, _ = render.render_sphere(q, render.direction(30, 20), render.direction(0, 0), 32,
                                  tiles=SPHERE_TILES, filter="trilinear")
    assert np.array_equal(rh, render.tonemap(lin, 2, "reinhard"))

    # --environment adds light: a white environment brightens every pixel of the sphere, also
    # the ones the point light does not reach
    np.save(tmp_path / "env.npy", np.ones((8, 16, 3)))
    point = ("--geometry", "sphere", "--size", "16", "--point-light", "2,0,3")
    alone = run("p.png", *point).astype(int)
    env = run("e.png", *point, "--environment", str(tmp_path / "env.npy")).astype(int)
    disc = env.max(-1) > 0
    assert disc.sum() > 100
    assert np.all(env >= alone)
    assert np.all(env[disc].sum(-1) > alone[disc].sum(-1))
    dark = disc & (alone.max(-1) == 0)
    assert dark.sum() > 10 and np.all(env[dark].max(-1) > 30)

    path, _, _ = _small_btf(tmp_path, q)
    img = run("c.png", "--btf", str(path), "--light", "30,20", "--view", "23.5,90")
    assert "light #1 view #1" in capsys.readouterr().out
    assert img.shape == (12, 38, 3)
    for args, msg in ((["--light", "30"], "THETA,PHI"), (["--geometry", "mesh"], "--mesh")):
        assert main(["render", str(tex), "-o", str(tmp_path / "x.png"), *args]) == 2
        assert msg in capsys.readouterr().err
    assert main(["render", str(tmp_path / "missing.exr"), "-o", str(tmp_path / "x.png")]) == 2
    assert "missing.exr" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def _sweep(states, angles_deg, light, view):
    """Render one texel of uniform states brushed toward each angle (a row of texels)."""
    a = np.radians(angles_deg)
    V = np.stack([np.cos(a), np.sin(a)], -1)[None]
    wide = [{k: np.broadcast_to(v, (1, len(a)) + v.shape[2:]) for k, v in s.items()} for s in states]
    p = brush.blend_states(brush.stack_states(wide), V)
    return render.render_flat(p, render.direction(*light), render.direction(*view))[0].astype(np.float64)


def test_interpolated_states_have_no_seams():
    """Sweep of brushing angles: the rendered value is continuous (no seams, no popping).

    A jump would not shrink when the angular step shrinks; a continuous (Lipschitz) curve's
    largest step shrinks in proportion. The sweep crosses every state boundary, including the
    wrap from top_left back to center_left, and equals the pure states at their own angles.
    """
    base = brush.demo_states((1, 1), seed=21)
    # make the symmetry alignment matter: store some states with a different but equivalent basis
    for k in (1, 4, 6):
        base[k] = dict(base[k], basis=-model.symmetry_variants(base[k]["basis"])[..., k % 4, :])
    for light, view in [((40, 30), (30, 200)), ((60, 120), (20, 300)), ((10, 0), (70, 90))]:
        coarse = _sweep(base, np.arange(0, 360, 0.5), light, view)
        fine = _sweep(base, np.arange(0, 360, 0.125), light, view)
        jc = np.abs(np.diff(np.concatenate([coarse, coarse[:1]]), axis=0)).max()
        jf = np.abs(np.diff(np.concatenate([fine, fine[:1]]), axis=0)).max()
        assert jf < jc / 3, f"largest step {jc:.3g} -> {jf:.3g} when the angle step is quartered: a seam"
        assert np.ptp(fine, axis=0).max() > 30 * jf  # the states differ: the test has teeth
        # at the states' own angles the blend is the pure state
        for k, s in enumerate(base):
            pure = render.render_flat(s, render.direction(*light), render.direction(*view))[0, 0]
            at = _sweep(base, [(180 + 45 * k) % 360], light, view)[0]
            np.testing.assert_allclose(at, pure, rtol=1e-6)


def test_seam_detector_detects_a_seam():
    """The criterion above fails for a blend that pops (nearest state instead of interpolation)."""
    base = brush.demo_states((1, 1), seed=21)
    light, view = (40, 30), (30, 200)

    pure = np.stack([render.render_flat(s, render.direction(*light), render.direction(*view))[0, 0] for s in base])

    def popping(angles):
        return pure[np.round(np.mod(np.asarray(angles) - 180, 360) / 45).astype(int) % 8]

    jc = np.abs(np.diff(popping(np.arange(0, 360, 0.5)), axis=0)).max()
    jf = np.abs(np.diff(popping(np.arange(0, 360, 0.125)), axis=0)).max()
    assert not jf < jc / 3


@pytest.mark.slow
def test_comparison_on_synthetic_dataset(tmp_path):
    """Figures 8/9 on the BTF engineer's synthetic dataset: truth texture vs its own BTF.

    With noise only (1 % relative), the error image is the noise; with the default effects the
    model lacks (shadowing, interreflection, parallax, compression) the error grows.
    """
    from pilefit.btf import CLEAN_EFFECTS, dome1_directions, read_btf, synthesize_dataset

    dirs = dome1_directions()[::6]
    errs = {}
    for name, eff in (("clean", CLEAN_EFFECTS), ("default", None)):
        d = tmp_path / name
        synthesize_dataset(d, 16, 12, states=("bottom_right",), effects=eff, directions=dirs, seed=3)
        truth = read_texture(d / "truth" / "bottom_right.exr")
        with read_btf(d / "bottom_right.btf") as btf:
            res = render.render_comparison(truth, btf, 9, 14)
        rel = np.abs(res["error"]) / np.maximum(res["measured"], 1e-6)
        errs[name] = float(np.median(rel))
        if name == "clean":
            assert np.max(rel) < 6 * CLEAN_EFFECTS["noise"]
            assert 0.2 * CLEAN_EFFECTS["noise"] < errs[name] < 2 * CLEAN_EFFECTS["noise"]
    assert errs["default"] > 2 * errs["clean"]
    assert main(["render", str(tmp_path / "clean" / "truth" / "bottom_right.exr"), "-o", str(tmp_path / "f8.png"),
                 "--btf", str(tmp_path / "clean" / "bottom_right.btf"), "--light", "30,15", "--view", "45,0"]) == 0
