"""The Mitsuba 3 plugin ``pilefit_sggx`` (pilefit.mitsuba) and ``pilefit export --to mitsuba``.

Oracles: :func:`pilefit.render.render_flat` / :func:`render_sphere` (numba, eq. 5), the NumPy
reference :mod:`pilefit.model`, hemisphere quadrature, the Lommel-Seeliger closed form, and
Mitsuba's own chi-square test (``mitsuba.chi2``) of ``sample`` against ``pdf``.
"""

import json
import math

import numpy as np
import pytest

from pilefit import model
from pilefit.cli import main
from pilefit.render import direction, render_flat, render_sphere
from pilefit.terms import MULTISCATTER_MAX, apply_terms, lobe2_sigma, mix_lobes
from pilefit.testing import random_texture as synthetic_params
from pilefit.textures import read_texture, write_texture

try:
    import mitsuba as mi
    import drjit as dr
except ImportError:  # the optional extra pilefit[mitsuba] is not installed
    mi = dr = None

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

def _llvm_problem():
    if mi is None:
        return "mitsuba is not installed (pip install .[mitsuba])"
    if "llvm_ad_rgb" not in mi.variants():
        return "this Mitsuba build has no llvm_ad_rgb variant"
    from pilefit.mitsuba.bsdf import check_llvm

    try:
        check_llvm()  # an old libLLVM aborts the whole process, so check before any kernel
    except ValueError as exc:
        return str(exc)
    return None


def use(variant):
    """Set the Mitsuba variant and register the plugin (skip if unusable)."""
    if mi is None:
        pytest.skip("mitsuba is not installed (pip install .[mitsuba])")
    if variant.startswith("llvm"):
        why = _llvm_problem()
        if why:
            pytest.skip(why)
    mi.set_variant(variant)
    import pilefit.mitsuba as pm

    pm.register()
    return pm


def real_params(alcantara_fits, crop=(60, 40, 16, 12)):
    from pilefit.btf.synth import fits_to_params

    p = fits_to_params(alcantara_fits["top_left"], crop=crop)
    p["psnr"] = np.zeros(p["kd"].shape[:2], np.float32)
    return p


def bitmap(a):
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(a, dtype=np.float32)),
            "raw": True, "filter_type": "nearest"}


def constant_bsdf(pm, kd, ks, basis, sigma, terms=None):
    """One texel as a plugin dict; ``terms = (s, m)`` or ``(s, m, w)`` adds the light-transport
    terms map (``w``, the second lobe's weight, 0 when not given)."""
    params = {k: np.asarray(v, dtype=np.float64)[None, None] for k, v in
              (("kd", kd), ("ks", ks), ("basis", basis), ("sigma", sigma))}
    if terms is not None:
        for name, value in zip(("masking", "multiscatter", "lobe2"), terms):
            params[name] = np.full((1, 1), value)
    maps = pm.encode_maps(params)
    return {"type": "pilefit_sggx", **{k: bitmap(v) for k, v in maps.items()}}


ROTATED = model.matrix_to_quat(model.so3_exp(np.array([0.5, -0.3, 0.8])))


def rel_rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def terms3(terms):
    """``(s, m, w)`` of a test's ``terms`` tuple (``w = 0`` when only ``(s, m)`` is given)."""
    return tuple(terms) + (0.0,) * (3 - len(terms))


def numpy_brdf(wi, wo, basis, sigma, ks, kd, terms=None):
    """The NumPy oracle of the plugin's ``f`` (..., 3): eq. 5 (:func:`pilefit.model.eval_brdf`),
    with ``terms`` the second lobe mixed in (:func:`pilefit.terms.mix_lobes` of eq. 5 at
    ``sigma`` and at :func:`pilefit.terms.lobe2_sigma`) and then :func:`pilefit.terms.apply_terms`."""
    basis, sigma = np.asarray(basis, float), np.asarray(sigma, float)
    ks, kd = np.asarray(ks, float), np.asarray(kd, float)
    f = model.eval_brdf(wi, wo, basis, sigma, ks, kd)
    if terms is None:
        return f
    s, m, w = terms3(terms)
    if np.any(np.asarray(w) > 0):
        f = mix_lobes(f, model.eval_brdf(wi, wo, basis, lobe2_sigma(sigma), ks, kd), w)
    return apply_terms(f, wi, wo, ks, s, m)


# --------------------------------------------------------------------------- maps (no Mitsuba)


def test_map_encoding_keeps_S_and_w_at_least_half():
    import pilefit.mitsuba as pm

    p = synthetic_params(20, 20, seed=7)
    rng = np.random.default_rng(0)
    p["basis"] = model.normalize(rng.normal(size=(20, 20, 4)))  # any rotation, either sign
    maps = pm.encode_maps(p)
    assert all(maps[k].shape == (20, 20, 3) and maps[k].dtype == np.float32 for k in pm.MAPS)
    xyz = maps["basis"].astype(np.float64)
    w = np.sqrt(1 - np.sum(xyz ** 2, -1))
    assert w.min() >= 0.5 - 1e-6
    back = pm.decode_maps(maps)
    S0 = model.sggx_matrix(p["basis"].astype(np.float64), p["sigma"].astype(np.float64))
    S1 = model.sggx_matrix(back["basis"].astype(np.float64), back["sigma"].astype(np.float64))
    np.testing.assert_allclose(S1, S0, atol=2e-6)
    assert np.all(maps["sigma"][..., 2] == 1)
    assert "terms" not in maps and "masking" not in back  # no light-transport channels: no terms map


def test_terms_map_encoding():
    """masking / multiscatter -> terms map (R, G) and back, exactly; bad values are refused."""
    import pilefit.mitsuba as pm

    p = synthetic_params(5, 7, seed=3)
    rng = np.random.default_rng(1)
    p["masking"] = rng.uniform(0, 1, (5, 7)).astype(np.float32)
    p["multiscatter"] = rng.uniform(0, MULTISCATTER_MAX, (5, 7)).astype(np.float32)
    p["lobe2"] = rng.uniform(0, 1, (5, 7)).astype(np.float32)
    maps = pm.encode_maps(p)
    assert maps["terms"].shape == (5, 7, 3) and maps["terms"].dtype == np.float32
    back = pm.decode_maps(maps)
    for name in ("masking", "multiscatter", "lobe2"):
        np.testing.assert_array_equal(back[name], p[name])
    np.testing.assert_array_equal(maps["terms"][..., 2], p["lobe2"])
    old = {k: v for k, v in p.items() if k != "lobe2"}  # a texture from before the second lobe: B = 0
    assert np.all(pm.encode_maps(old)["terms"][..., 2] == 0)
    only = {k: v for k, v in p.items() if k != "masking"}  # a channel absent: 0
    assert np.all(pm.encode_maps(only)["terms"][..., 0] == 0)
    lobe2_only = {k: v for k, v in p.items() if k not in ("masking", "multiscatter")}  # lobe2 alone: a terms map
    np.testing.assert_array_equal(pm.encode_maps(lobe2_only)["terms"],
                                  np.stack([np.zeros((5, 7)), np.zeros((5, 7)), p["lobe2"]], -1).astype(np.float32))
    for key, value, msg in (("masking", np.nan, "'masking' has NaN or Inf in 1 of 35 texels"),
                            ("masking", 1.5, "'masking' lies outside"), ("lobe2", 1.5, "'lobe2' lies outside"),
                            ("lobe2", -0.1, "'lobe2' lies outside")):
        bad = dict(p, **{key: p[key].copy()})
        bad[key][2, 3] = value
        with pytest.raises(ValueError, match=msg):
            pm.encode_maps(bad)


# --------------------------------------------------------------------------- (a) plane = pilefit render


@pytest.mark.parametrize("variant", ["scalar_rgb", "llvm_ad_rgb"])
@pytest.mark.parametrize("light,view", [((30, 90), (0, 0)), ((50, 20), (40, 200)), ((70, -60), (60, 45))])
def test_plane_render_equals_pilefit_render(tmp_path, variant, light, view, request):
    """Exported plane.xml (orthographic, one texel per pixel) vs render_flat: <= 1 % rel. RMSE."""
    use(variant)
    from pilefit.mitsuba.export import export_scene

    textures = {"synthetic": synthetic_params()}
    try:
        textures["real"] = real_params(request.getfixturevalue("alcantara_fits"))
    except pytest.skip.Exception:
        pass  # real fits absent: the synthetic texture alone
    for name, p in textures.items():
        tex = tmp_path / f"{name}.exr"
        write_texture(tex, p)
        export_scene(tex, tmp_path / name, plane_light=light, plane_view=view)
        img = np.array(mi.render(mi.load_file(str(tmp_path / name / "plane.xml"), spp=1)))[..., :3]
        ref = render_flat(p, direction(*light), direction(*view))
        assert img.shape == ref.shape
        err = rel_rmse(img, ref)
        assert err <= 1e-3, (name, err)  # measured ~1e-7 (float32); the issue asks <= 1 %


def _with_terms(p, seed=4, lobe2=True):
    """``p`` with masking / multiscatter (and, with ``lobe2``, lobe2) channels spanning their
    ranges (float32, as stored)."""
    rng = np.random.default_rng(seed)
    shape = p["kd"].shape[:2]
    out = dict(p, masking=rng.uniform(0, 1, shape).astype(np.float32),
               multiscatter=rng.uniform(0, MULTISCATTER_MAX, shape).astype(np.float32))
    if lobe2:
        out["lobe2"] = rng.uniform(0, 1, shape).astype(np.float32)
    return out


def _predict_flat(p, wi, wo):
    """``pilefit.params.predict`` (f cos_i) of every texel of ``p`` for one pair: (H, W, 3)."""
    from pilefit.params import predict

    H, W = p["kd"].shape[:2]
    flat = {k: np.asarray(v).reshape(H * W, *np.shape(v)[2:]) for k, v in p.items() if k != "_attributes"}
    pair = lambda d: np.broadcast_to(np.asarray(d, np.float64), (H * W, 1, 3))  # noqa: E731
    return predict(pair(wi), pair(wo), flat).reshape(H, W, 3)


@pytest.mark.parametrize("variant", ["scalar_rgb", "llvm_ad_rgb"])
@pytest.mark.parametrize("lobe2", [False, True])
def test_plane_render_with_terms_equals_numpy_model(tmp_path, variant, lobe2):
    """A texture with the light-transport channels: the export writes terms.exr and plane.xml
    uses it; the render equals the NumPy oracle (apply_terms of eq. 5, with ``lobe2`` the
    second lobe mixed in) times cos_i per texel, and pilefit.params.predict; without lobe2 also
    pilefit.render.render_flat; the same texture without the channels still gives eq. 5."""
    use(variant)
    from pilefit.mitsuba.export import export_scene

    p = _with_terms(synthetic_params(), lobe2=lobe2)
    write_texture(tmp_path / "t.exr", p)
    export_scene(tmp_path / "t.exr", tmp_path / "s", plane_light=(75, 20), plane_view=(80, 200))
    assert "terms.exr" in json.loads((tmp_path / "s" / "pilefit-scene.json").read_text())["maps"]
    assert 'name="terms"' in (tmp_path / "s" / "plane.xml").read_text()
    img = np.array(mi.render(mi.load_file(str(tmp_path / "s" / "plane.xml"), spp=1)))[..., :3]
    wi, wo = direction(75, 20), direction(80, 200)
    P = {k: np.asarray(v, np.float64) for k, v in p.items()}
    terms = (P["masking"], P["multiscatter"]) + ((P["lobe2"],) if lobe2 else ())
    ref = numpy_brdf(wi, wo, P["basis"], P["sigma"], P["ks"], P["kd"], terms) * wi[2]
    plain = model.eval_brdf(wi, wo, P["basis"], P["sigma"], P["ks"], P["kd"]) * wi[2]
    assert rel_rmse(img, ref) <= 1e-3, rel_rmse(img, ref)
    assert rel_rmse(img, _predict_flat(p, wi, wo)) <= 1e-3, rel_rmse(img, _predict_flat(p, wi, wo))
    assert rel_rmse(plain, ref) > 0.1  # the terms matter at these grazing directions
    if lobe2:
        one = numpy_brdf(wi, wo, P["basis"], P["sigma"], P["ks"], P["kd"], terms[:2]) * wi[2]
        assert rel_rmse(one, ref) > 0.05  # and so does the second lobe
    else:
        assert rel_rmse(img, render_flat(p, wi, wo)) <= 1e-3


@pytest.mark.slow
def test_sphere_render_matches_supersampled_pilefit_sphere(tmp_path):
    """sphere.xml vs render_sphere (same camera, light, UV frame): <= 1 % rel. RMSE at 4096 spp.

    Mitsuba averages each pixel's footprint, so pilefit is supersampled 16 x 16; measured
    (96 px, 32 x 32 texels): 4 x 4 and 256 spp 3.3e-2, 8 x 8 and 4096 spp 1.1e-2, 16 x 16 and
    4096 spp 5.8e-3, 24 x 24 and 16384 spp 3.3e-3: the residual is the footprint, then noise."""
    use("llvm_ad_rgb")
    from scipy.ndimage import binary_erosion

    from pilefit.mitsuba.export import export_scene
    from pilefit.scene_defaults import SPHERE_LIGHT, SPHERE_TILES, SPHERE_VIEW

    p = synthetic_params(32, 32, seed=5)
    write_texture(tmp_path / "t.exr", p)
    export_scene(tmp_path / "t.exr", tmp_path / "s")
    N, k = 96, 16
    img = np.array(mi.render(mi.load_file(str(tmp_path / "s" / "sphere.xml"), spp=4096, resolution=N,
                                          filter="nearest")))[..., :3]
    ref, mask = render_sphere(p, light=direction(*SPHERE_LIGHT), view=direction(*SPHERE_VIEW),
                              size=N * k, tiles=SPHERE_TILES)
    ref = ref.reshape(N, k, N, k, 3).mean((1, 3))
    inner = binary_erosion(mask.reshape(N, k, N, k).all((1, 3)), iterations=1)
    assert rel_rmse(img[inner], ref[inner]) <= 1e-2, rel_rmse(img[inner], ref[inner])
    # the file's default filter: the plugin's stochastic bilinear against pilefit's trilinear
    # (the bilinear blend of the shaded texels at these magnified texels); measured here
    # 1.0e-2 (the draw of the texel adds noise) against 0.31 for bilinear against nearest
    bil = np.array(mi.render(mi.load_file(str(tmp_path / "s" / "sphere.xml"), spp=4096, resolution=N)))[..., :3]
    tri, _ = render_sphere(p, light=direction(*SPHERE_LIGHT), view=direction(*SPHERE_VIEW),
                           size=N * k, tiles=SPHERE_TILES, filter="trilinear")
    tri = tri.reshape(N, k, N, k, 3).mean((1, 3))
    e_bil, e_cross = rel_rmse(bil[inner], tri[inner]), rel_rmse(bil[inner], ref[inner])
    print(f"\nsphere.xml vs pilefit: nearest/nearest {rel_rmse(img[inner], ref[inner]):.2e}, "
          f"bilinear/trilinear {e_bil:.2e}, bilinear/nearest {e_cross:.2e}")
    assert e_bil <= 1.5e-2 and e_cross > 3 * e_bil, (e_bil, e_cross)
    # a wrong frame (texture y flipped) is far off: the check has power
    flipped = dict(p, basis=p["basis"] * np.float32([-1, 1, -1, 1]))  # R -> F R F, F = diag(1, -1, 1)
    bad, _ = render_sphere(flipped, light=direction(*SPHERE_LIGHT), view=direction(*SPHERE_VIEW),
                           size=N * k, tiles=SPHERE_TILES)
    assert rel_rmse(img[inner], bad.reshape(N, k, N, k, 3).mean((1, 3))[inner]) > 0.15


@pytest.mark.slow
def test_sphere_trilinear_filters_minified_texels(tmp_path):
    """sphere.xml's default filter, trilinear in the fitted SGGX pyramid, on a minified texture
    (64 x 64 texels repeated 2 x 1 on a 24 px sphere: about 5 texels per pixel).

    Against the pixels' true average (level 0 alone, ``bilinear``, 2048 spp), measured: 1 spp
    0.40 against 0.80 for level 0 alone, 4 spp 0.37 / 0.43, 16 spp 0.21 / 0.21, 256 spp 0.055 /
    0.055 (rel. RMSE, mean of 3 seeds): the pyramid does what one sample per pixel cannot, and
    the footprint shrinks with ``1 / sqrt(spp)`` so that many samples converge alike. With the
    footprint of the whole pixel (``spp`` 1 in the plugin) at 1024 spp the image is pilefit
    render's trilinear one (the same pyramid and level rule), and far from level 0 alone."""
    use("llvm_ad_rgb")
    from scipy.ndimage import binary_erosion

    from pilefit.mitsuba.export import export_scene
    from pilefit.scene_defaults import SPHERE_LIGHT, SPHERE_TILES, SPHERE_VIEW

    p = synthetic_params(64, 64, seed=3)
    write_texture(tmp_path / "t.exr", p)
    export_scene(tmp_path / "t.exr", tmp_path / "s")
    xml, N = tmp_path / "s" / "sphere.xml", 24

    def render(spp, filter, seed=0, path=xml):
        return np.array(mi.render(mi.load_file(str(path), spp=spp, resolution=N, filter=filter), seed=seed))[..., :3]

    ref = render(2048, "bilinear")
    inner = binary_erosion(ref.mean(-1) > 0, iterations=2)
    err = {f: np.mean([rel_rmse(render(1, f, s)[inner], ref[inner]) for s in (1, 2, 3)]) for f in ("trilinear", "bilinear")}
    assert err["trilinear"] < 0.7 * err["bilinear"], err
    many = {f: rel_rmse(render(256, f, 1)[inner], ref[inner]) for f in ("trilinear", "bilinear")}
    assert many["trilinear"] < 1.1 * many["bilinear"], many
    whole = tmp_path / "s" / "whole.xml"  # the plugin's footprint: the whole pixel
    whole.write_text(xml.read_text().replace('<integer name="spp" value="$spp"/>', '<integer name="spp" value="1"/>'))
    assert whole.read_text() != xml.read_text()
    cpu, _ = render_sphere(p, light=direction(*SPHERE_LIGHT), view=direction(*SPHERE_VIEW), size=N,
                           tiles=SPHERE_TILES, filter="trilinear")
    e_tri = rel_rmse(render(1024, "trilinear", path=whole)[inner], cpu[inner])
    e_level0 = rel_rmse(render(1024, "bilinear")[inner], cpu[inner])
    print(f"\nminified sphere: 1 spp {err}, 256 spp {many}; against pilefit trilinear: "
          f"trilinear {e_tri:.3f}, level 0 {e_level0:.3f}")
    assert e_tri < 0.5 * e_level0, (e_tri, e_level0)


def test_trilinear_needs_its_pyramid():
    pm = use("scalar_rgb")
    one = {k: bitmap(np.float32(v)[None, None] * np.ones((2, 2, 1), np.float32))
           for k, v in {"kd": [0.1] * 3, "ks": [0.3] * 3, "sigma": [0.3, 0.5, 1.0], "basis": [0.0] * 3}.items()}
    with pytest.raises(Exception, match="trilinear.*needs"):
        mi.load_dict({"type": "pilefit_sggx", **one, "filter": "trilinear"})
    film = {"film_x": mi.ScalarVector3f(2, 0, 0), "film_y": mi.ScalarVector3f(0, 2, 0), "resolution": 8}
    with pytest.raises(Exception, match="level 1 of the pyramid lacks"):
        mi.load_dict({"type": "pilefit_sggx", **one, "filter": "trilinear", "levels": 1, **film})
    with pytest.raises(Exception, match="filter must be one of"):
        mi.load_dict({"type": "pilefit_sggx", **one, "filter": "box"})
    b = mi.load_dict({"type": "pilefit_sggx", **one, "filter": "trilinear", "levels": 0, **film})
    assert "trilinear" in str(b) and pm is not None


# --------------------------------------------------------------------------- plugin vs NumPy model


@pytest.mark.parametrize("terms", [None, (0.7, 0.6), (1.0, MULTISCATTER_MAX), (0.0, 0.0, 0.35),
                                   (0.7, 0.6, 0.6), (1.0, MULTISCATTER_MAX, 1.0)])
@pytest.mark.parametrize("variant", ["scalar_rgb", "llvm_ad_rgb"])
def test_eval_pdf_sample_match_numpy_model(variant, terms):
    """eval = f cos_o (pilefit.model.eval_brdf; with ``terms = (s, m[, w])`` the second lobe
    mixed in by pilefit.terms.mix_lobes and then pilefit.terms.apply_terms; the same as
    pilefit.terms_kernels.eval_brdf_terms_batch), pdf = mixture of ``(1 - w) D_1/(4 sigma_1(wi)) +
    w D_2/(4 sigma_2(wi))`` and cos/pi (the fill m ks joins the cosine lobe's weight), sample =
    model.sample_specular of lobe 1 for ``sample1`` in ``[p_s w, p_s)`` and of lobe 2 (sigma2)
    below ``p_s w``; in both variants."""
    from pilefit.terms_kernels import eval_brdf_terms_batch

    pm = use(variant)
    kd, ks, sig = np.array([0.05, 0.1, 0.02]), np.array([0.5, 0.7, 0.2]), np.array([0.3, 0.9])
    b = mi.load_dict(constant_bsdf(pm, kd, ks, ROTATED, sig, terms))
    ctx = mi.BSDFContext()
    rng = np.random.default_rng(2)
    n = 64
    wi = rng.normal(size=(n, 3))
    wi[:, 2] = np.abs(wi[:, 2]) + 0.05
    wi = model.normalize(wi)
    wo = model.normalize(rng.normal(size=(n, 3)))  # both hemispheres
    u1, u2 = rng.random(n), rng.random(n)
    s, m, w = (0.0, 0.0, 0.0) if terms is None else terms3(terms)
    f = numpy_brdf(wi, wo, ROTATED, sig, ks, kd, terms) * np.maximum(wo[:, 2:3], 0)
    # the compiled twin agrees with the NumPy oracle (one texel, n pairs)
    tw = [None if terms is None else np.array([x]) for x in (s, m, w)]
    fk = eval_brdf_terms_batch(wi[None], wo[None], model.quat_to_matrix(ROTATED)[None], sig[None], ks[None],
                               kd[None], *tw)[0] * np.maximum(wo[:, 2:3], 0)
    np.testing.assert_allclose(fk, f, rtol=1e-12, atol=1e-15)
    ps = ks.mean() / (ks.mean() + kd.mean() + m * ks.mean())
    sig2 = lobe2_sigma(sig)
    pdf_s = (1 - w) * model.pdf_specular(wi, wo, ROTATED, sig) + w * model.pdf_specular(wi, wo, ROTATED, sig2)
    pdf = np.where(wo[:, 2] > 0, ps * pdf_s + (1 - ps) * wo[:, 2] / np.pi, 0)
    # sample1: lobe 2 (below ps w) in every other sample where w > 0, lobe 1 (in [ps w, ps)) else
    second = ((np.arange(n) % 2 == 0) & (w > 0)) | (w >= 1)  # w = 1: lobe 2 only
    s1 = np.where(second, 0.5 * ps * w, ps * (w + 0.5 * (1 - w))).astype(np.float32)
    ws = np.where(second[:, None], model.sample_specular(wi, ROTATED, sig2, u1, u2)[0],
                  model.sample_specular(wi, ROTATED, sig, u1, u2)[0])
    if variant.startswith("scalar"):
        got_f, got_p, got_w = [], [], []
        for i in range(n):
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*map(float, wi[i]))
            v, p = b.eval_pdf(ctx, si, mi.Vector3f(*map(float, wo[i])))
            bs, _ = b.sample(ctx, si, float(s1[i]), mi.Point2f(float(u1[i]), float(u2[i])))  # s1 < ps: specular
            got_f.append(list(v)), got_p.append(p), got_w.append(list(bs.wo))
        got_f, got_p, got_w = np.array(got_f), np.array(got_p), np.array(got_w)
    else:
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = mi.Vector3f(wi.T.astype(np.float32))
        v, p = b.eval_pdf(ctx, si, mi.Vector3f(wo.T.astype(np.float32)))
        bs, _ = b.sample(ctx, si, mi.Float(s1), mi.Point2f(u1.astype(np.float32), u2.astype(np.float32)))
        got_f, got_p, got_w = np.array(v).T, np.array(p), np.array(bs.wo).T
    np.testing.assert_allclose(got_f, f, rtol=2e-4, atol=1e-7)
    np.testing.assert_allclose(got_p, pdf, rtol=2e-4, atol=1e-7)
    np.testing.assert_allclose(got_w, ws, atol=2e-4)
    if w > 0:  # the second lobe is in the values: one lobe alone is far off
        one = numpy_brdf(wi, wo, ROTATED, sig, ks, kd, (s, m)) * np.maximum(wo[:, 2:3], 0)
        assert np.max(np.abs(one - f) / np.maximum(np.abs(f), 1e-3)) > 0.05


def test_zero_terms_map_is_bit_identical_to_none():
    """A terms map of zeros (s = m = w = 0) gives eval, pdf and the sampled direction, pdf and
    weight bit for bit as the plugin without the map (eq. 5 alone, one lobe)."""
    pm = use("llvm_ad_rgb")
    kd, ks, sig = (0.05, 0.1, 0.02), (0.5, 0.7, 0.2), (0.3, 0.9)
    rng = np.random.default_rng(3)
    n = 2048
    wi = model.normalize(rng.normal(size=(n, 3)) * [1, 1, 0.5] + [0, 0, 0.6])
    wo = model.normalize(rng.normal(size=(n, 3)))
    u = rng.random((3, n)).astype(np.float32)
    out = []
    for terms in (None, (0.0, 0.0, 0.0)):
        b = mi.load_dict(constant_bsdf(pm, kd, ks, ROTATED, sig, terms))
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = mi.Vector3f(wi.T.astype(np.float32))
        v, p = b.eval_pdf(mi.BSDFContext(), si, mi.Vector3f(wo.T.astype(np.float32)))
        bs, w = b.sample(mi.BSDFContext(), si, mi.Float(u[0]), mi.Point2f(u[1], u[2]))
        out.append([np.array(x) for x in (v, p, bs.wo, bs.pdf, w)])
    for a, c in zip(*out):
        np.testing.assert_array_equal(a, c)
    assert np.count_nonzero(out[0][4]) > n // 2


# --------------------------------------------------------------------------- (b) energy


def _albedo_quadrature(b, wi, n_theta=400, n_phi=800):
    """Midpoint rule in (cos theta, phi) of eval (= f cos_o) over the upper hemisphere."""
    mu = (np.arange(n_theta) + 0.5) / n_theta
    ph = (np.arange(n_phi) + 0.5) / n_phi * 2 * np.pi
    M, P = np.meshgrid(mu, ph, indexing="ij")
    st = np.sqrt(1 - M ** 2)
    wo = np.stack([st * np.cos(P), st * np.sin(P), M], -1).reshape(-1, 3)
    n = len(wo)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*map(float, wi))
    v = np.array(b.eval(mi.BSDFContext(), si, mi.Vector3f(wo.T.astype(np.float32))))
    return v.sum(axis=-1) * (1.0 / n_theta) * (2 * np.pi / n_phi)


def _albedo_sampled(b, wi, n=400_000, seed=0):
    rng = np.random.default_rng(seed)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*map(float, wi))
    u = rng.random((3, n)).astype(np.float32)
    _, w = b.sample(mi.BSDFContext(), si, mi.Float(u[0]), mi.Point2f(u[1], u[2]))
    w = np.array(w)
    return w.mean(axis=-1), w.std(axis=-1) / math.sqrt(n)


@pytest.mark.parametrize("sigma,basis", [((1.0, 1.0), (0, 0, 0, 1.0)), ((0.15, 0.6), tuple(ROTATED)),
                                         ((0.05, 1.2), (0, 0, 0, 1.0)), ((0.6, 0.9), tuple(ROTATED))])
def test_energy_sampled_albedo_matches_quadrature_and_is_at_most_one(sigma, basis):
    pm = use("llvm_ad_rgb")
    b = mi.load_dict(constant_bsdf(pm, (0, 0, 0), (1, 1, 1), basis, sigma))
    for theta in (0.0, 40.0, 75.0, 88.0):
        wi = direction(theta, 30.0)
        q = _albedo_quadrature(b, wi)
        m, se = _albedo_sampled(b, wi)
        assert np.all(q <= 1.0 + 1e-4) and np.all(m <= 1.0 + 5 * se + 1e-4), (theta, q, m)
        np.testing.assert_allclose(m, q, atol=5 * se.max() + 2e-3 * q.max())
        if sigma == (1.0, 1.0):  # S = I: Lommel-Seeliger, albedo (1 - mu ln((1 + mu) / mu)) / 2
            mu = wi[2]
            exact = 0.5 * (1 - mu * math.log((1 + mu) / mu))
            np.testing.assert_allclose(q, exact, rtol=2e-3)


def test_energy_diffuse_lobe_is_exact():
    pm = use("llvm_ad_rgb")
    b = mi.load_dict(constant_bsdf(pm, (0.7, 0.5, 0.2), (0, 0, 0), ROTATED, (0.3, 0.5)))
    wi = direction(50.0, 10.0)
    m, se = _albedo_sampled(b, wi, n=20_000)
    np.testing.assert_allclose(m, [0.7, 0.5, 0.2], rtol=1e-5)  # cosine sampling: weight = kd
    np.testing.assert_allclose(_albedo_quadrature(b, wi), [0.7, 0.5, 0.2], rtol=1e-4)


def _numpy_albedo_quadrature(wi, basis, sigma, ks, kd, terms, n_theta=400, n_phi=800):
    """The same midpoint rule on the NumPy oracle (:func:`numpy_brdf`, apply_terms of eq. 5 with
    the second lobe) times cos_o."""
    mu = (np.arange(n_theta) + 0.5) / n_theta
    ph = (np.arange(n_phi) + 0.5) / n_phi * 2 * np.pi
    M, P = np.meshgrid(mu, ph, indexing="ij")
    st = np.sqrt(1 - M ** 2)
    wo = np.stack([st * np.cos(P), st * np.sin(P), M], -1).reshape(-1, 3)
    f = numpy_brdf(wi, wo, basis, sigma, ks, kd, terms)
    return (f * wo[:, 2:3]).sum(0) * (1.0 / n_theta) * (2 * np.pi / n_phi)


@pytest.mark.parametrize("kd,terms", [((0, 0, 0), (0.0, 0.5)), ((0, 0, 0), (0.8, 0.0)), ((0.2, 0.1, 0.05), (0.7, 1.0)),
                                     ((0, 0, 0), (0.0, 0.0, 0.6)), ((0.2, 0.1, 0.05), (0.7, 1.0, 1.0))])
def test_energy_with_terms_sampled_matches_quadrature(kd, terms):
    """With the light-transport terms, the mean sampling weight (eval / pdf of the sampled
    direction) matches the quadrature of eval: sample stays unbiased; the quadrature equals the
    NumPy oracle's, the fill alone (s = 0) adds its closed form m ks (1/2 + cos_i / 3), and the
    second lobe alone (s = m = 0) gives the mixture ``(1 - w) A(sigma) + w A(sigma2)`` of the
    one-lobe albedos."""
    pm = use("llvm_ad_rgb")
    ks, sigma = (1.0, 0.8, 0.6), (0.15, 0.6)
    b = mi.load_dict(constant_bsdf(pm, kd, ks, ROTATED, sigma, terms))
    plain = mi.load_dict(constant_bsdf(pm, kd, ks, ROTATED, sigma))
    broad = mi.load_dict(constant_bsdf(pm, kd, ks, ROTATED, tuple(lobe2_sigma(sigma))))
    s, m_, w = terms3(terms)
    for theta in (0.0, 40.0, 75.0, 88.0):
        wi = direction(theta, 30.0)
        q = _albedo_quadrature(b, wi)
        m, se = _albedo_sampled(b, wi)
        np.testing.assert_allclose(m, q, atol=5 * se.max() + 2e-3 * q.max())
        np.testing.assert_allclose(q, _numpy_albedo_quadrature(wi, ROTATED, sigma, ks, kd, terms), rtol=1e-4, atol=1e-6)
        mixed = (1 - w) * _albedo_quadrature(plain, wi) + (w * _albedo_quadrature(broad, wi) if w > 0 else 0)
        fill = m_ * np.asarray(ks) * (0.5 + wi[2] / 3)
        if s == 0:  # no masking: the lobes' mixture plus the fill's closed form
            np.testing.assert_allclose(q, mixed + fill, rtol=1e-4, atol=1e-6)
        else:  # the masking takes energy away
            assert np.all(q < mixed + fill)


def test_white_furnace_render():
    """The plane under a constant environment of radiance 1 (path tracer, BSDF + emitter
    sampling with MIS): every pixel is the directional albedo (quadrature), <= 1. Without the
    row flip (``to_uv``) Mitsuba's rectangle has v growing toward +y, so the texture frame is
    mirrored (y toward row 0 = -y): the albedo is then that of the mirrored view direction."""
    pm = use("llvm_ad_rgb")
    from pilefit.mitsuba.export import plane_camera

    flip = mi.ScalarTransform4f().translate([0.0, 1.0, 0.0]).scale([1.0, -1.0, 1.0])
    for view, terms in (((0.0, 0.0), None), ((60.0, 120.0), None), ((70.0, 120.0), (0.8, 0.5, 0.6))):
        wv = direction(*view)
        for to_uv, w_tex in ((flip, wv), (None, wv * [1, -1, 1])):
            bsdf = constant_bsdf(pm, (0, 0, 0), (1, 1, 1), ROTATED, (0.15, 0.6), terms)
            if to_uv is not None:
                bsdf["to_uv"] = to_uv
            scene = mi.load_dict({
                "type": "scene", "integrator": {"type": "path", "max_depth": 2},
                "sensor": {"type": "orthographic", "to_world": mi.ScalarTransform4f(plane_camera(wv, 2, 2).tolist()),
                           "far_clip": 100.0, "sampler": {"type": "independent", "sample_count": 512},
                           "film": {"type": "hdrfilm", "width": 8, "height": 8, "pixel_format": "rgb",
                                    "rfilter": {"type": "box"}}},
                "env": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
                "plane": {"type": "rectangle", "bsdf": bsdf},
            })
            img = np.array(mi.render(scene, seed=1))[..., :3]
            q = _albedo_quadrature(mi.load_dict(constant_bsdf(pm, (0, 0, 0), (1, 1, 1), ROTATED, (0.15, 0.6), terms)),
                                   w_tex)
            assert np.all(q <= 1.0)
            se = img.std(axis=(0, 1)) / 8.0  # 64 pixels of 512 samples each
            np.testing.assert_allclose(img.mean(axis=(0, 1)), q, atol=5 * se.max() + 2e-3)


# --------------------------------------------------------------------------- (c) chi-square


def _chi2(pm, kd, wi, pdf_scale=None, sigma=(0.15, 0.6), terms=None, pdf_terms=None):
    """Mitsuba's chi-square test of the plugin's ``sample`` against its ``pdf``; ``pdf_terms``
    (if given) takes the pdf from a plugin with other terms (a deliberately wrong pdf)."""
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain

    wi = model.normalize(np.asarray(wi, dtype=np.float64))
    d = constant_bsdf(pm, kd, (0.6, 0.6, 0.6), ROTATED, sigma, terms)
    sample_func, pdf_func = BSDFAdapter("pilefit_sggx", d, wi=[float(x) for x in wi])
    if pdf_terms is not None:
        _, pdf_func = BSDFAdapter("pilefit_sggx", constant_bsdf(pm, kd, (0.6, 0.6, 0.6), ROTATED, sigma, pdf_terms),
                                  wi=[float(x) for x in wi])
    if pdf_scale is not None:  # a deliberately wrong pdf, to show the test's power
        inner = pdf_func

        def pdf_func(wo, *args):
            return inner(wo, *args) * (1.0 + pdf_scale * wo.x)
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func,
                         sample_dim=3, sample_count=1_000_000, res=101)
    return test.run(), test


@pytest.mark.parametrize("kd,wi,terms", [((0, 0, 0), (0.3, -0.2, 0.9), None), ((0, 0, 0), (-0.6, 0.5, 0.3), None),
                                         ((0, 0, 0), (0.95, 0.1, 0.08), None), ((0.3, 0.2, 0.1), (0.8, 0.1, 0.2), None),
                                         ((0.3, 0.2, 0.1), (0.0, 0.0, 1.0), None),
                                         ((0, 0, 0), (0.8, 0.1, 0.2), (0.8, 0.6)),
                                         ((0.3, 0.2, 0.1), (-0.6, 0.5, 0.3), (1.0, 1.0)),
                                         ((0, 0, 0), (0.3, -0.2, 0.9), (0.0, 0.0, 0.5)),
                                         ((0, 0, 0), (0.95, 0.1, 0.08), (0.0, 0.0, 1.0)),
                                         ((0.3, 0.2, 0.1), (0.8, 0.1, 0.2), (0.8, 0.6, 0.7))])
def test_chi_square_sample_against_pdf(kd, wi, terms, tmp_path, monkeypatch):
    """mitsuba.chi2.ChiSquareTest through the plugin's own sample / pdf (BSDFAdapter), rotated
    anisotropic S (sx = 0.15, sy = 0.6), with and without the diffuse lobe and the terms (whose
    fill shifts the lobe weight toward the cosine lobe, and whose second lobe, w > 0, joins the
    specular branch's sampling in the proportion w)."""
    pm = use("llvm_ad_rgb")
    monkeypatch.chdir(tmp_path)  # a failing ChiSquareTest writes chi2_data.py into the cwd
    ok, test = _chi2(pm, kd, wi, terms=terms)
    assert ok, test.messages


def test_chi_square_rejects_a_wrong_pdf(tmp_path, monkeypatch):
    pm = use("llvm_ad_rgb")
    monkeypatch.chdir(tmp_path)  # the rejected test writes chi2_data.py into the cwd
    ok, _ = _chi2(pm, (0, 0, 0), (0.3, -0.2, 0.9), pdf_scale=0.1)
    assert not ok
    # the second lobe's share of the samples is seen: sampling with w = 0.5 against the
    # one-lobe pdf (w = 0) is rejected
    ok, test = _chi2(pm, (0, 0, 0), (0.3, -0.2, 0.9), terms=(0.0, 0.0, 0.5), pdf_terms=(0.0, 0.0, 0.0))
    assert not ok and test.p_value < 1e-6, test.p_value


# --------------------------------------------------------------------------- (e) export command


def test_export_command_writes_a_scene_folder(tmp_path, capsys):
    p = synthetic_params(6, 10)
    write_texture(tmp_path / "t.exr", p)
    out = tmp_path / "scene"
    assert main(["export", str(tmp_path / "t.exr"), "--to", "mitsuba", "-o", str(out)]) == 0
    names = sorted(x.name for x in out.iterdir())
    assert names == sorted(["README.md", "basis.exr", "kd.exr", "ks.exr", "pilefit-scene.json", "plane.xml",
                            "pyramid", "sigma.exr", "sphere.xml"])
    rec = json.loads((out / "pilefit-scene.json").read_text())
    assert (rec["width"], rec["height"]) == (10, 6)
    back = _exported_maps(out)  # the maps read back (standard RGB EXR) give the same S per texel
    np.testing.assert_allclose(model.sggx_matrix(back["basis"].astype(float), back["sigma"].astype(float)),
                               model.sggx_matrix(p["basis"].astype(float), p["sigma"].astype(float)), atol=2e-6)
    np.testing.assert_array_equal(back["ks"], p["ks"])
    assert "terms" not in (out / "plane.xml").read_text()  # no light-transport channels: no terms map
    # exporting again replaces a folder this exporter wrote
    assert main(["export", str(tmp_path / "t.exr"), "--to", "mitsuba", "-o", str(out), "--quiet"]) == 0
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".")]


def test_export_with_terms_writes_the_terms_map(tmp_path, capsys):
    """masking / multiscatter / lobe2 channels -> terms.exr (R, G, B exactly), in both scenes and
    the README; the other maps and the XML otherwise as without the channels; lobe2 alone also
    writes terms.exr (R = G = 0)."""
    import OpenEXR

    p = synthetic_params(6, 10)
    pt = _with_terms(p)
    write_texture(tmp_path / "plain.exr", p)
    write_texture(tmp_path / "terms.exr", pt)
    for name in ("plain", "terms"):
        assert main(["export", str(tmp_path / f"{name}.exr"), "--to", "mitsuba", "-o", str(tmp_path / name)]) == 0
    assert "terms.exr" in capsys.readouterr().out
    a, b = tmp_path / "plain", tmp_path / "terms"
    assert sorted(x.name for x in b.iterdir()) == sorted([x.name for x in a.iterdir()] + ["terms.exr"])
    with OpenEXR.File(str(b / "terms.exr"), separate_channels=True) as f:
        ch = f.channels()
        assert sorted(ch) == ["B", "G", "R"]
        np.testing.assert_array_equal(ch["R"].pixels, pt["masking"])
        np.testing.assert_array_equal(ch["G"].pixels, pt["multiscatter"])
        np.testing.assert_array_equal(ch["B"].pixels, pt["lobe2"])
    levels = json.loads((b / "pilefit-scene.json").read_text())["pyramid"]["levels"]
    for xml, extra in (("plane.xml", 1), ("sphere.xml", 1 + levels)):  # sphere.xml: terms_L of each level
        ta, tb = (a / xml).read_text(), (b / xml).read_text()
        assert 'name="terms"' in tb and tb.replace(str(b), str(a)).count("<texture") == ta.count("<texture") + extra
    assert levels > 0 and all((b / "pyramid" / f"terms_{lv}.exr").is_file() for lv in range(1, levels + 1))
    readme = (b / "README.md").read_text()
    assert "terms.exr" in readme and "lobe2" in readme and "terms.exr" not in (a / "README.md").read_text()
    for m in ("kd", "ks", "sigma", "basis"):
        assert (a / f"{m}.exr").read_bytes() == (b / f"{m}.exr").read_bytes()
    write_texture(tmp_path / "lobe2.exr", dict(p, lobe2=pt["lobe2"]))
    assert main(["export", str(tmp_path / "lobe2.exr"), "--to", "mitsuba", "-o", str(tmp_path / "l2"), "--quiet"]) == 0
    with OpenEXR.File(str(tmp_path / "l2" / "terms.exr"), separate_channels=True) as f:
        ch = f.channels()
        assert np.all(ch["R"].pixels == 0) and np.all(ch["G"].pixels == 0)
        np.testing.assert_array_equal(ch["B"].pixels, pt["lobe2"])


def _exported_maps(folder):
    """The maps of an exported scene folder read back (standard RGB EXR) and decoded."""
    import OpenEXR

    import pilefit.mitsuba as pm

    maps = {}
    for m in pm.MAPS:
        with OpenEXR.File(str(folder / f"{m}.exr"), separate_channels=True) as f:
            ch = f.channels()
            assert sorted(ch) == ["B", "G", "R"]
            maps[m] = np.stack([ch[c].pixels for c in "RGB"], -1)
    return pm.decode_maps(maps)


def test_export_a_folder_of_textures(tmp_path):
    """One scene folder per texture, named after it, holding that texture's maps (not another's)."""
    d = tmp_path / "svbrdf"
    d.mkdir()
    src = {"top_left": synthetic_params(4, 6, seed=1), "bottom_right": synthetic_params(4, 6, seed=2)}
    for name, p in src.items():
        write_texture(d / f"{name}.exr", p)
    assert main(["export", str(d), "--to", "mitsuba", "-o", str(tmp_path / "out"), "--quiet"]) == 0
    assert sorted(x.name for x in (tmp_path / "out").iterdir() if x.is_dir()) == ["bottom_right", "top_left"]
    for name, p in src.items():
        out = tmp_path / "out" / name
        rec = json.loads((out / "pilefit-scene.json").read_text())
        assert (rec["width"], rec["height"]) == (6, 4)
        back = _exported_maps(out)
        for key in ("kd", "ks"):
            np.testing.assert_array_equal(back[key], p[key], err_msg=f"{name} {key}")
        np.testing.assert_allclose(model.sggx_matrix(back["basis"].astype(float), back["sigma"].astype(float)),
                                   model.sggx_matrix(p["basis"].astype(float), p["sigma"].astype(float)),
                                   atol=2e-6, err_msg=name)
        xml = (out / "plane.xml").read_text()
        assert "kd.exr" in xml and "basis.exr" in xml
        other = "bottom_right" if name == "top_left" else "top_left"
        assert other not in xml
    # the two sources differ, so a swap or a copy of one texture into both folders is seen
    assert not np.array_equal(src["top_left"]["kd"], src["bottom_right"]["kd"])


def _bad_inputs(tmp_path):
    p = synthetic_params(4, 4)
    no_basis = {k: v for k, v in p.items() if k != "basis"}
    write_texture(tmp_path / "no_basis.exr", no_basis, require=())
    nan = dict(p, kd=p["kd"].copy())
    nan["kd"][1, 2, 0] = np.nan
    write_texture(tmp_path / "nan.exr", nan)
    zero_sigma = dict(p, sigma=p["sigma"].copy())
    zero_sigma["sigma"][0, 0] = 0
    write_texture(tmp_path / "zero_sigma.exr", zero_sigma)
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no textures here")
    (tmp_path / "garbage.exr").write_bytes(b"not an exr")
    write_texture(tmp_path / "bad_masking.exr", dict(p, masking=np.full((4, 4), 1.5, np.float32)))
    return {
        "bad_masking.exr": "'masking' lies outside [0, 1] in 16 of 16 texels",
        "no_basis.exr": "missing channels",
        "nan.exr": "NaN or Inf in 1 of 16 texels",
        "zero_sigma.exr": "not positive",
        "empty": "no textures",
        "garbage.exr": "not a readable OpenEXR",
        "missing.exr": "no such texture file",
    }


def test_export_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys):
    cases = _bad_inputs(tmp_path)
    before = sorted(x.name for x in tmp_path.iterdir())
    for name, message in cases.items():
        out = tmp_path / f"out_{name}"
        rc = main(["export", str(tmp_path / name), "--to", "mitsuba", "-o", str(out)])
        err = capsys.readouterr().err.strip()
        assert rc == 2, name
        assert len(err.splitlines()) == 1 and message in err and name in err, (name, err)
        assert err.startswith("pilefit export: error:")
        assert not out.exists()
    assert sorted(x.name for x in tmp_path.iterdir()) == before  # no temporary folders left


def test_export_refuses_to_overwrite_a_foreign_folder(tmp_path, capsys):
    write_texture(tmp_path / "t.exr", synthetic_params(4, 4))
    out = tmp_path / "mine"
    out.mkdir()
    (out / "keep.txt").write_text("user data")
    assert main(["export", str(tmp_path / "t.exr"), "--to", "mitsuba", "-o", str(out)]) == 2
    assert "was not written by pilefit export" in capsys.readouterr().err
    assert sorted(x.name for x in out.iterdir()) == ["keep.txt"]


def test_render_module_cli(tmp_path, capsys):
    """``python -m pilefit.mitsuba`` renders an exported scene (scalar variant, tiny image)."""
    use("scalar_rgb")
    from pilefit.mitsuba.__main__ import main as render_main

    p = synthetic_params(4, 6)
    write_texture(tmp_path / "t.exr", p)
    assert main(["export", str(tmp_path / "t.exr"), "--to", "mitsuba", "-o", str(tmp_path / "s"), "--quiet"]) == 0
    out = tmp_path / "plane.exr"
    assert render_main([str(tmp_path / "s" / "plane.xml"), "-o", str(out), "--variant", "scalar_rgb",
                        "--spp", "1"]) == 0
    img = read_texture(out, require=())
    got = np.stack([img["R"], img["G"], img["B"]], -1)
    from pilefit.scene_defaults import PLANE_LIGHT, PLANE_VIEW

    ref = render_flat(p, direction(*PLANE_LIGHT), direction(*PLANE_VIEW))
    assert rel_rmse(got, ref) < 1e-3
    assert render_main([str(tmp_path / "nope.xml"), "-o", str(out)]) == 2
    assert "no such scene file" in capsys.readouterr().err


def test_old_libllvm_is_refused_with_a_message(monkeypatch):
    """libLLVM 15/16 abort the process inside Dr.Jit kernels here: refuse before any kernel."""
    if mi is None:
        pytest.skip("mitsuba is not installed (pip install .[mitsuba])")
    from pilefit.mitsuba.bsdf import check_llvm

    monkeypatch.setattr(dr.detail, "llvm_version", lambda: (15, 0, 6))
    with pytest.raises(ValueError, match="libLLVM 15.0.6 is older than 19.*libllvm19"):
        check_llvm()
