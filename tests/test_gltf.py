"""glTF 2.0 export: the closed-form glTF BRDF, its per-texel fit to eq. 5, the written file.

Outside tools (each test skips with the reason when its tool is absent; ``make test`` installs them):
the Khronos validator and three.js from ``tests/js`` (``make jsdeps``: ``npm ci``), Chromium
(``make sysdeps``) with PyPI playwright, Blender's ``bpy`` in ``.venv-blender`` (``make
blender-venv``; ``$PILEFIT_BLENDER_PYTHON`` overrides the interpreter).
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pygltflib", reason="pygltflib is not installed (extra 'gltf')")

from pilefit import model  # noqa: E402
from pilefit.btf.synth import synthetic_params  # noqa: E402
from pilefit.gltf import brdf, fit as gfit  # noqa: E402
from pilefit.gltf.export import export_gltf  # noqa: E402
from pilefit.textures import read_texture, write_texture  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
JS = ROOT / "tests" / "js"
NODE = shutil.which("node")


def _dirs(rng, n, min_cos=0.0):
    w = model.normalize(rng.normal(size=(n, 3)))
    w[:, 2] = np.abs(w[:, 2])
    w = model.normalize(w)
    return w[w[:, 2] > min_cos]


def _theta(**kw):
    """A parameter vector; the specular extension at its neutral values (f0 0.04, factor 1: the core)."""
    th = np.zeros(brdf.N_PARAMS)
    th[4], th[10] = 0.5, 0.5
    th[13:16], th[16] = 0.04, 1.0
    names = {"base": slice(0, 3), "metallic": 3, "roughness": 4, "strength": 5, "angle": 6,
             "sheen": slice(7, 10), "sheen_roughness": 10, "p": 11, "q": 12,
             "specular_color": slice(13, 16), "specular": 16}
    for k, v in kw.items():
        th[names[k]] = v
    return th


# --------------------------------------------------------------------------- the BRDF


def test_anisotropic_ggx_equals_eq5_sggx_special_case():
    """Metal with base colour 1 (F = 1), no sheen, flat normal: f = D V of the anisotropic GGX.

    For S = diag(ax^2, ay^2, 1) eq. 5's specular lobe is exactly 0.5 D G2 / (4 cos_i cos_o)
    with the GGX D and the height-correlated G2 (checked against Mitsuba in test_model.py), so
    f_gltf = 2 x eq. 5 specular with sigma = (alpha_t, alpha_b) along the rotated axes.
    """
    rng = np.random.default_rng(3)
    wi, wo = _dirs(rng, 4000, 0.25), _dirs(rng, 4000, 0.25)
    n = min(len(wi), len(wo))
    wi, wo = wi[:n], wo[:n]
    for r, s, ang in ((0.5, 0.0, 0.0), (0.4, 0.7, 0.6), (0.8, 0.3, -1.2)):
        th = _theta(base=1.0, metallic=1.0, roughness=r, strength=s, angle=ang, sheen=0.0)
        f = brdf.eval_gltf(wi, wo, th)
        a = r * r
        at = a + (1 - a) * s * s
        q = np.array([0, 0, np.sin(ang / 2), np.cos(ang / 2)])  # rotation about z by ang
        ref = 2 * model.eval_specular(wi, wo, q, np.array([at, a]))
        # where the reference code's clamp of V at 1 is not active
        keep = ref / model.ndf(model.normalize(wi + wo), q, np.array([at, a])) < 0.999
        np.testing.assert_allclose(f[keep, 0], ref[keep], rtol=1e-10)
        np.testing.assert_allclose(f[..., 1], f[..., 0], rtol=0, atol=0)
        assert keep.mean() > 0.5


def test_isotropic_core_against_appendix_b_formulas():
    """Strength 0: the core dielectric of glTF Appendix B, written out here independently."""
    rng = np.random.default_rng(4)
    wi, wo = _dirs(rng, 3000, 0.2), _dirs(rng, 3000, 0.2)
    n = min(len(wi), len(wo))
    wi, wo = wi[:n], wo[:n]
    base = np.array([0.6, 0.3, 0.1])
    r = 0.45
    th = _theta(base=base, metallic=0.3, roughness=r, strength=0.0, sheen=0.0)
    f = brdf.eval_gltf(wi, wo, th)
    a2 = r ** 4
    h = model.normalize(wi + wo)
    nl, nv, nh = wi[:, 2], wo[:, 2], h[:, 2]
    vh = np.abs(np.sum(wo * h, -1))
    D = a2 / (np.pi * (nh ** 2 * (a2 - 1) + 1) ** 2)
    V = 0.5 / (nl * np.sqrt(nv ** 2 * (1 - a2) + a2) + nv * np.sqrt(nl ** 2 * (1 - a2) + a2))
    V = np.minimum(V, 1.0)
    fr = (0.04 + 0.96 * (1 - vh) ** 5)[:, None]
    dielectric = (1 - fr) * base / np.pi + fr * (V * D)[:, None]
    metal = (base + (1 - base) * (1 - vh[:, None]) ** 5) * (V * D)[:, None]
    ref = 0.7 * dielectric + 0.3 * metal
    np.testing.assert_allclose(f, ref, rtol=1e-10)


def test_specular_extension_against_its_text():
    """KHR_materials_specular: fresnel_mix weight s (f0 + (1 - f0) (1 - |v.h|)^5) per channel, written
    out independently; and a metal of colour c equals the dielectric with base 0, specular c, factor 1
    (why the fit holds metallic at 0)."""
    rng = np.random.default_rng(11)
    wi, wo = _dirs(rng, 3000, 0.2), _dirs(rng, 3000, 0.2)
    n = min(len(wi), len(wo))
    wi, wo = wi[:n], wo[:n]
    base, f0, s, r = np.array([0.5, 0.2, 0.1]), np.array([0.3, 0.6, 0.9]), 0.7, 0.55
    f = brdf.eval_gltf(wi, wo, _theta(base=base, roughness=r, strength=0.0, sheen=0.0, specular_color=f0,
                                      specular=s))
    a2 = r ** 4
    h = model.normalize(wi + wo)
    nl, nv, nh = wi[:, 2], wo[:, 2], h[:, 2]
    w5 = ((1 - np.abs(np.sum(wo * h, -1))) ** 5)[:, None]
    D = a2 / (np.pi * (nh ** 2 * (a2 - 1) + 1) ** 2)
    V = np.minimum(0.5 / (nl * np.sqrt(nv ** 2 * (1 - a2) + a2) + nv * np.sqrt(nl ** 2 * (1 - a2) + a2)), 1.0)
    F = s * (f0 + (1 - f0) * w5)
    np.testing.assert_allclose(f, (1 - F) * base / np.pi + F * (V * D)[:, None], rtol=1e-10)
    metal = brdf.eval_gltf(wi, wo, _theta(base=f0, metallic=1.0, roughness=r, sheen=0.0))
    dielectric = brdf.eval_gltf(wi, wo, _theta(base=0.0, roughness=r, sheen=0.0, specular_color=f0, specular=1.0))
    np.testing.assert_allclose(metal, dielectric, rtol=1e-12)


def test_reciprocity_and_horizon():
    rng = np.random.default_rng(5)
    wi, wo = _dirs(rng, 2000), _dirs(rng, 2000)
    n = min(len(wi), len(wo))
    wi, wo = wi[:n], wo[:n]
    th = _theta(base=[0.5, 0.4, 0.3], metallic=0.2, roughness=0.6, strength=0.5, angle=0.4,
                sheen=[0.6, 0.3, 0.2], sheen_roughness=0.4, p=0.2, q=-0.15)
    f1 = brdf.eval_gltf(wi, wo, th)
    f2 = brdf.eval_gltf(wo, wi, th)
    np.testing.assert_allclose(f1, f2, rtol=1e-12, atol=1e-15)
    assert np.all(np.isfinite(f1)) and np.all(f1 >= 0)
    # below the shading normal's horizon the BRDF is the documented 0
    nrm = model.normalize(np.array([0.2, -0.15, 1.0]))
    below = (wi @ nrm <= 0) | (wo @ nrm <= 0)
    assert below.any() and np.all(f1[below] == 0)


def test_sheen_albedo_table_against_fine_quadrature():
    """E(mu, alpha_s) of the Charlie sheen BRDF: the table vs. Gauss-Legendre quadrature; E < 1."""
    E = brdf.sheen_albedo_table()
    assert E.shape == (32, 32) and np.all(E > 0) and np.all(E < 1)
    x, w = np.polynomial.legendre.leggauss(200)
    ct = 0.5 * (x + 1)
    phis = (np.arange(180) + 0.5) / 180 * np.pi
    for mu, a in ((0.3, 0.3), (0.8, 0.9), (0.55, 0.15)):
        v = np.array([np.sqrt(1 - mu * mu), 0, mu])
        acc = 0.0
        for c, wc in zip(ct, w):
            s = np.sqrt(1 - c * c)
            for ph in phis:
                lv = np.array([s * np.cos(ph), s * np.sin(ph), c])
                h = model.normalize(lv + v)
                acc += wc * 0.5 * brdf.charlie_sheen(c, mu, h[2], a) * c
        ref = acc * 2 * np.pi / len(phis)
        assert brdf.sheen_albedo(mu, a) == pytest.approx(ref, rel=3e-3, abs=1e-4)


def test_fast_pair_path_equals_generic_path():
    rng = np.random.default_rng(6)
    dirs, li, vi = gfit.fit_pairs(500, seed=2)
    th = np.stack([_theta(base=rng.uniform(0, 1, 3), metallic=rng.uniform(), roughness=rng.uniform(0.1, 1),
                          strength=rng.uniform(), angle=rng.uniform(-3, 3), sheen=rng.uniform(0, 1, 3),
                          sheen_roughness=rng.uniform(0.1, 1), p=rng.uniform(-.5, .5), q=rng.uniform(-.5, .5))
                   for _ in range(5)])
    fast = gfit.eval_pairs(th, dirs, li, vi)
    W = np.broadcast_to(dirs[li], (5, len(li), 3))
    V = np.broadcast_to(dirs[vi], (5, len(li), 3))
    np.testing.assert_allclose(fast, brdf.eval_gltf_batch(W, V, th), rtol=1e-12, atol=1e-16)


def test_bad_parameters_raise():
    with pytest.raises(ValueError, match="17 entries"):
        brdf.eval_gltf([0, 0, 1], [0, 0, 1], np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        brdf.eval_gltf([0, 0, 1], [0, 0, 1], np.full(brdf.N_PARAMS, np.nan))


# --------------------------------------------------------------------------- the fit


def test_fit_recovers_gltf_parameters_from_gltf_data():
    """Data made by the glTF BRDF itself: the fit from a perturbed start finds the parameters."""
    rng = np.random.default_rng(7)
    N = 12
    truth = np.zeros((N, brdf.N_PARAMS))
    truth[:, 0:3] = rng.uniform(0.05, 0.8, (N, 3))
    truth[:, 3] = 0.0  # the fit holds metallic at 0 (a metal is a dielectric with the specular extension)
    truth[:, 4] = rng.uniform(0.3, 0.8, N)
    truth[:, 5] = rng.uniform(0.3, 0.8, N)
    truth[:, 6] = rng.uniform(-1.4, 1.4, N)
    truth[:, 7:10] = rng.uniform(0.1, 0.7, (N, 3))
    truth[:, 10] = rng.uniform(0.3, 0.8, N)
    truth[:, 11:13] = rng.uniform(-0.3, 0.3, (N, 2))
    truth[:, 13:16] = rng.uniform(0.02, 0.6, (N, 3))  # KHR_materials_specular: F0 colour and factor
    truth[:, 16] = rng.uniform(0.3, 1.0, N)
    dirs, li, vi = gfit.fit_pairs(1024, seed=1)
    y = gfit.eval_pairs(truth, dirs, li, vi)
    start = truth + rng.normal(0, 0.02, truth.shape)  # the model has local minima: start nearby
    start[:, 6] = truth[:, 6] + rng.normal(0, 0.1, N)
    start[:, 3] = 0.0
    theta, cost, iters, conv = gfit.fit_gltf(y, dirs, li, vi, start, max_iter=100, tol=1e-12)
    rms = np.sqrt(cost / y[0].size)
    assert np.all(rms < 1e-6 * y.max(axis=(1, 2)))
    d = theta - truth
    d[:, 6] = (d[:, 6] + np.pi / 2) % np.pi - np.pi / 2  # direction up to sign
    np.testing.assert_allclose(d, 0, atol=2e-3)


@pytest.fixture(scope="module")
def small_texture(tmp_path_factory):
    p = synthetic_params(12, 10, seed=3)
    p["psnr"] = np.full((10, 12), 30.0, np.float32)
    path = tmp_path_factory.mktemp("gltf") / "tex.exr"
    write_texture(path, p)
    return path, p


def test_fit_texture_to_eq5(small_texture):
    """On eq. 5 texels the fit improves on its initial guess everywhere and the error is finite."""
    _, p = small_texture
    res = gfit.fit_texture(p, n_pairs=384)
    err = res["error_db"]
    assert err.shape == (10, 12) and np.all(np.isfinite(err))
    flat = {k: np.asarray(p[k], np.float64).reshape(120, -1) for k in ("kd", "ks", "basis", "sigma")}
    err0, _ = gfit.approximation_error(flat, gfit.initial_guess(flat))
    assert np.all(err.ravel() >= err0 - 1e-6)
    assert np.median(err) > 20.0  # measured 27.3 dB on the default 64 x 64 synthetic state (docs/gltf.md)
    th = res["theta"]
    assert np.all(th >= gfit.LOWER - 1e-12) and np.all(th[..., [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]]
                                                        <= gfit.UPPER[[0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]])
    # the error per view zenith ring: the Dome 1 rings (literal, degrees), and the whole texel's
    # mean square error is the pair-weighted mean of the rings' (one peak for all of them)
    from pilefit.gltf.summary import view_rings

    ring_deg, ring_of = view_rings(gfit.all_pairs()[0][gfit.all_pairs()[2]])
    np.testing.assert_allclose(ring_deg, [0, 11, 23.5, 30, 37.5, 45, 52.5, 60, 67.5, 75], atol=0.3)
    assert res["ring_error_db"].shape == (10, 12, 10)
    np.testing.assert_allclose(res["ring_deg"], ring_deg)
    n_r = np.bincount(ring_of).astype(np.float64)
    mse_r = 10.0 ** (-res["ring_error_db"] / 10.0)  # (rmse / peak)^2 per ring
    mse = 10.0 ** (-err / 10.0)
    np.testing.assert_allclose((mse_r * n_r).sum(-1) / n_r.sum(), mse, rtol=1e-9)


# --------------------------------------------------------------------------- the second lobe in the reference


def _flat_material(n_x, n_y, seed):
    """Flattened eq. 5 maps (N, ...) of the synthetic fabric, float64."""
    p = synthetic_params(n_x, n_y, seed=seed)
    return {k: np.asarray(p[k], np.float64).reshape(n_x * n_y, -1) for k in ("kd", "ks", "basis", "sigma")}


def _full_reference(flat, wi, wo, s, m, w):
    """The BRDF with terms times cos_i (N, P, 3), written out from the formula with the NumPy eq. 5
    of pilefit.model: g(ci) g(co) ((1 - w) f(sigma) + w f(sqrt(sigma))) + m ks (1 + wi.wo) / (2 pi),
    g(mu) = 1 - s exp(-mu / 0.15)."""
    args = [flat["basis"][:, None], flat["ks"][:, None], flat["kd"][:, None]]
    f1 = model.eval_brdf(wi[None], wo[None], args[0], flat["sigma"][:, None], args[1], args[2])
    f2 = model.eval_brdf(wi[None], wo[None], args[0], np.sqrt(flat["sigma"])[:, None], args[1], args[2])
    g = (1 - s[:, None] * np.exp(-wi[None, :, 2] / 0.15)) * (1 - s[:, None] * np.exp(-wo[None, :, 2] / 0.15))
    fill = m[:, None] * (1 + np.sum(wi * wo, -1))[None] / (2 * np.pi)
    f = g[..., None] * ((1 - w[:, None, None]) * f1 + w[:, None, None] * f2) + fill[..., None] * args[1]
    return f * wi[None, :, 2:3]


def test_fit_target_includes_the_second_lobe():
    """With ``lobe2`` the glTF fit's target is the BRDF with the second lobe: that of params.predict,
    the formula written out here, and not eq. 5 alone; ``lobe2 = 0`` is eq. 5 bit for bit."""
    from pilefit import params as P

    flat = _flat_material(4, 3, seed=5)
    N = len(flat["kd"])
    rng = np.random.default_rng(11)
    w = rng.uniform(0.3, 0.9, N)
    dirs, li, vi = gfit.fit_pairs(300, seed=0)
    wi, wo = dirs[li], dirs[vi]
    W = np.broadcast_to(wi, (N,) + wi.shape)
    V = np.broadcast_to(wo, (N,) + wo.shape)
    assert "lobe2" in gfit.MATERIAL_KEYS and "lobe2" in gfit.material_keys(dict(flat, lobe2=w))
    plain = gfit.eq5_values(flat, wi, wo)
    zeros = np.zeros(N)
    for terms in ({"lobe2": w},
                  {"masking": rng.uniform(0.3, 0.9, N), "multiscatter": rng.uniform(0.2, 0.8, N), "lobe2": w}):
        full = dict(flat, **terms)
        got = gfit.eq5_values(full, wi, wo)
        np.testing.assert_allclose(got, P.predict(W, V, full), rtol=1e-13, atol=0)
        ref = _full_reference(flat, wi, wo, terms.get("masking", zeros), terms.get("multiscatter", zeros), w)
        np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-14)
    # the second lobe alone moves the target: relative RMS change per texel, measured 0.062 to
    # 0.336, median 0.17 (w 0.3 to 0.9)
    got = gfit.eq5_values(dict(flat, lobe2=w), wi, wo)
    rel = np.sqrt(np.mean((got - plain) ** 2, axis=(1, 2)) / np.mean(plain ** 2, axis=(1, 2)))
    assert np.all(rel > 0.03) and np.median(rel) > 0.1, rel
    # lobe2 = 0: eq. 5 alone, bit for bit
    assert np.array_equal(gfit.eq5_values(dict(flat, lobe2=zeros), wi, wo), plain)


def test_fit_and_error_with_the_second_lobe():
    """fit_texture with ``lobe2``: the fit approaches the full material (its error against it is
    above that of the same fit to eq. 5 alone) and the error map is measured against it."""
    n = 2
    p = synthetic_params(n, n, seed=2)
    base = {k: np.asarray(p[k], np.float64) for k in ("kd", "ks", "basis", "sigma")}
    full = dict(base, lobe2=np.full((n, n), 0.7))
    with_lobe = gfit.fit_texture(full, n_pairs=192, max_iter=20, error_pairs=2000)
    without = gfit.fit_texture(base, n_pairs=192, max_iter=20, error_pairs=2000)
    flat_full = {k: v.reshape(n * n, -1) if v.ndim == 3 else v.reshape(n * n) for k, v in full.items()}
    pairs = gfit.fit_pairs(2000, 1)  # fit_texture's error pairs (seed + 1)
    err_full, _ = gfit.approximation_error(flat_full, with_lobe["theta"].reshape(n * n, -1), pairs)
    np.testing.assert_allclose(with_lobe["error_db"].ravel(), err_full, rtol=1e-12)
    err_ignored, _ = gfit.approximation_error(flat_full, without["theta"].reshape(n * n, -1), pairs)
    print(f"median error vs eq. 5 + second lobe: fitted to it {np.median(err_full):.2f} dB, "
          f"fitted to eq. 5 alone {np.median(err_ignored):.2f} dB")
    assert np.all(np.isfinite(err_full))
    assert np.median(err_full) > np.median(err_ignored) + 1.0


def test_export_reads_the_second_lobe_and_names_it(tmp_path):
    """The export loads ``lobe2`` with the eq. 5 maps and its error definition names the terms present."""
    from pilefit.gltf.export import load_texture
    from pilefit.gltf.summary import error_definition as _error_definition

    p = synthetic_params(5, 4, seed=1)
    p["lobe2"] = np.full((4, 5), 0.4, np.float32)
    p["psnr"] = np.full((4, 5), 30.0, np.float32)
    write_texture(tmp_path / "l2.exr", p)
    tex = load_texture(tmp_path / "l2.exr")
    np.testing.assert_allclose(tex["lobe2"], 0.4, rtol=1e-6)
    assert "masking" not in tex and "multiscatter" not in tex
    text = _error_definition(tex)
    assert "(second specular lobe; glTF has no such terms" in text and "masking" not in text
    both = _error_definition(dict(tex, masking=tex["lobe2"]))
    assert "(masking-shadowing, second specular lobe;" in both
    assert "f_eq5 cos_i" in _error_definition({k: tex[k] for k in ("kd", "ks", "basis", "sigma")})


# --------------------------------------------------------------------------- the file and the CLI


@pytest.fixture(scope="module")
def exported(small_texture, tmp_path_factory):
    tex, _ = small_texture
    out = tmp_path_factory.mktemp("out")
    glb = export_gltf(tex, out / "fabric.glb")
    gltf = export_gltf(tex, out / "fabric.gltf")
    return glb, gltf


def test_export_writes_files(exported):
    glb, gltf = exported
    names = {p.name for p in glb["paths"]}
    assert names == {"fabric.glb", "fabric.error.png", "fabric.params.exr"}
    assert {p.name for p in gltf["paths"]} >= {"fabric.gltf", "fabric.bin", "fabric_baseColor.png",
                                               "fabric_anisotropy.png", "fabric_sheen.png", "fabric_normal.png",
                                               "fabric_metallicRoughness.png"}
    for p in glb["paths"] + gltf["paths"]:
        assert p.is_file() and p.stat().st_size > 0
    params = read_texture(glb["paths"][2], require=("error_db", "base", "sheen"))
    np.testing.assert_allclose(params["error_db"], glb["result"]["error_db"], rtol=1e-6)
    assert params["base"].shape == (10, 12, 3)
    doc = json.loads(Path(gltf["paths"][0]).read_text())
    mat = doc["materials"][0]
    assert set(doc["extensionsUsed"]) == {"KHR_materials_anisotropy", "KHR_materials_sheen", "KHR_materials_specular"}
    assert "anisotropyTexture" in mat["extensions"]["KHR_materials_anisotropy"]
    assert "sheenColorTexture" in mat["extensions"]["KHR_materials_sheen"]
    assert "TANGENT" in doc["meshes"][0]["primitives"][0]["attributes"]
    assert mat["extras"]["pilefit"]["median_error_db"] == pytest.approx(np.median(gltf["result"]["error_db"]),
                                                                         abs=1e-3)
    from PIL import Image

    with Image.open(glb["paths"][1]) as im:  # the error figure
        assert im.size[0] > 300 and im.size[1] > 200


def test_textures_round_trip_within_8_bit():
    """decode_images(material_images(theta)) returns theta up to the 8-bit quantisation."""
    from pilefit.gltf.export import decode_images, material_images

    rng = np.random.default_rng(8)
    th = np.empty((6, 7, brdf.N_PARAMS))
    th[..., :6] = rng.uniform(0.05, 1, (6, 7, 6))
    th[..., 6] = rng.uniform(-1.5, 1.5, (6, 7))
    th[..., 7:11] = rng.uniform(0.07, 1, (6, 7, 4))
    th[..., 11:13] = rng.uniform(-0.5, 0.5, (6, 7, 2))
    th[..., 13:] = rng.uniform(0.02, 1, (6, 7, 4))
    back = decode_images(material_images(th))
    np.testing.assert_allclose(back[..., [3, 4, 5, 10]], th[..., [3, 4, 5, 10]], atol=0.5 / 255 + 1e-12)
    for k in (slice(0, 3), slice(7, 10)):  # sRGB 8-bit: relative steps of at most ~1/12 at 0.05
        np.testing.assert_allclose(back[..., k], th[..., k], rtol=0.05, atol=2e-3)
    d = (back[..., 6] - th[..., 6] + np.pi / 2) % np.pi - np.pi / 2
    assert np.abs(d).max() < 0.02
    np.testing.assert_allclose(back[..., 11:], th[..., 11:], atol=0.02)


def _run_cli(*argv):
    return subprocess.run([sys.executable, "-m", "pilefit.cli", *argv], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)


@pytest.mark.parametrize("case", ["missing_channels", "nan", "directory", "extension", "to"])
def test_bad_input_one_line_exit_2_nothing_written(case, tmp_path, small_texture):
    tex, p = small_texture
    out = tmp_path / "out" / "x.glb"
    src = str(tex)
    to = "gltf"
    if case == "missing_channels":
        q = {k: v for k, v in p.items() if k != "sigma"}
        src = str(tmp_path / "nosigma.exr")
        write_texture(src, q, require=())
        expect = "sigma"
    elif case == "nan":
        q = dict(p)
        q["kd"] = q["kd"].copy()
        q["kd"][2, 3, 1] = np.nan
        src = str(tmp_path / "nan.exr")
        write_texture(src, q)
        expect = "NaN"
    elif case == "directory":
        src = str(tmp_path)
        expect = "directory"
    elif case == "extension":
        out = tmp_path / "out" / "x.obj"
        expect = "extension"
    else:
        to = "fbx"
        expect = "invalid choice"
    r = _run_cli("export", src, "--to", to, "-o", str(out))
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert expect in r.stderr and "Traceback" not in r.stderr
    if case != "to":
        assert len(lines) == 1, r.stderr
    assert not out.parent.exists() or not any(out.parent.iterdir())


# --------------------------------------------------------------------------- outside tools


def _validator():
    if NODE is None:
        pytest.skip("node is not installed (the Khronos glTF validator is an npm package)")
    if not (JS / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("npm package gltf-validator is not installed (make jsdeps)")


@pytest.mark.parametrize("which", [0, 1], ids=["glb", "gltf"])
def test_khronos_validator_no_errors_no_warnings(exported, which):
    _validator()
    path = exported[which]["paths"][0]
    r = subprocess.run([NODE, str(JS / "validate.mjs"), str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    issues = json.loads(r.stdout)["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


def _blender_python():
    env = os.environ.get("PILEFIT_BLENDER_PYTHON")
    cands = [env] if env else [str(ROOT / ".venv-blender" / "bin" / "python"), sys.executable]
    for c in cands:
        if c and Path(c).is_file():
            r = subprocess.run([c, "-c", "import bpy"], capture_output=True, timeout=300)
            if r.returncode == 0:
                return c
    pytest.skip("no Python with Blender's bpy (make blender-venv, or set PILEFIT_BLENDER_PYTHON)")


@pytest.mark.slow
def test_blender_imports_and_renders(exported, tmp_path):
    py = _blender_python()
    png = tmp_path / "blender.png"
    r = subprocess.run([py, str(ROOT / "tests" / "blender" / "render_gltf.py"), str(exported[0]["paths"][0]),
                        str(png), "--size", "48", "--samples", "4"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT "))
    info = json.loads(line[len("RESULT "):])
    assert info["anisotropic_linked"] and info["anisotropic_rotation_linked"]  # KHR_materials_anisotropy
    assert info["sheen_weight"] > 0 and info["sheen_tint_linked"] and info["sheen_roughness_linked"]
    assert info["base_color_linked"] and info["normal_linked"]
    assert info["pixel_max"] > 0.05 and info["nonblack_fraction"] > 0.5  # the plane fills most of the view
    assert png.is_file()


@pytest.mark.slow
def test_threejs_loads_and_renders(exported, tmp_path, browser):
    """three.js in the session's Chromium (tests/conftest.py ``browser``: playwright's sync API
    starts once per thread, so a test may not start its own beside it)."""
    if not (JS / "node_modules" / "three" / "build" / "three.module.js").is_file():
        pytest.skip("npm package three is not installed (make jsdeps)")
    model_path = Path(exported[0]["paths"][0])

    def handle(route):
        url = route.request.url.split("://", 1)[1].split("/", 1)[1].split("?")[0]
        if url == "index.html":
            return route.fulfill(path=str(JS / "render_gltf.html"), content_type="text/html")
        if url == "model":
            return route.fulfill(body=model_path.read_bytes(), content_type="model/gltf-binary")
        if url.startswith("three/"):
            return route.fulfill(path=str(JS / "node_modules" / url), content_type="text/javascript")
        return route.fulfill(status=404, body="not found")

    page = browser.new_page()
    try:
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.route("http://pilefit.test/**", handle)  # nothing leaves the machine
        page.goto("http://pilefit.test/index.html?size=64", timeout=60_000)
        page.wait_for_function("window.result !== undefined", timeout=60_000)
        res = page.evaluate("window.result")
    finally:
        page.close()
    assert res["ok"], res.get("error")
    assert not errors, errors
    assert res["isPhysical"] and res["type"] == "MeshPhysicalMaterial"
    assert res["anisotropy"] > 0 and res["anisotropyMap"]
    assert res["sheen"] > 0 and res["sheenColorMap"] and res["sheenRoughnessMap"]
    assert res["map"] and res["normalMap"] and res["roughnessMap"] and res["metalnessMap"] and res["hasTangents"]
    assert res["pixelMax"] > 20 and res["nonblackFraction"] > 0.5
    (tmp_path / "three.png").write_bytes(base64.b64decode(res["png"].split(",", 1)[1]))
