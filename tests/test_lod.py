"""The SGGX level-of-detail pyramid (pilefit.lod) and the trilinear filter of pilefit render."""

from __future__ import annotations

import numpy as np
import pytest

from pilefit.lod import build_pyramid, footprint_mean, level_shapes, sggx_decompose, sggx_matrices, trilinear_taps
from pilefit.lod_fit import fitted_pyramid, pyramid
from pilefit.lod_measure import dome1_pairs, pyramid_psnr
from pilefit.post import is_canonical
from pilefit.rotations import quat_to_matrix


def _uniform(h, w, q=(0.1, -0.2, 0.05, 0.97), sigma=(0.3, 0.7)):
    q = np.asarray(q) / np.linalg.norm(q)
    # a canonical basis: n nearest +z, n.z > 0, sx <= sy
    return {"kd": np.full((h, w, 3), 0.02, np.float32), "ks": np.full((h, w, 3), 0.3, np.float32),
            "basis": np.broadcast_to(q, (h, w, 4)).astype(np.float32),
            "sigma": np.broadcast_to(np.asarray(sigma), (h, w, 2)).astype(np.float32)}


def test_uniform_texture_pyramid_equals_itself():
    p = _uniform(5, 6)
    pyr = build_pyramid(p)
    assert [lv["sigma"].shape[:2] for lv in pyr] == [(5, 6), (3, 3), (2, 2), (1, 1)]
    for lv in pyr[1:]:
        np.testing.assert_allclose(lv["kd"], 0.02, rtol=1e-6)
        np.testing.assert_allclose(lv["ks"], 0.3, rtol=1e-6)
        np.testing.assert_allclose(lv["sigma"], np.broadcast_to([0.3, 0.7], lv["sigma"].shape), atol=2e-6)
        np.testing.assert_allclose(np.abs(np.sum(lv["basis"] * p["basis"][0, 0], -1)), 1, atol=1e-6)
        assert np.all(lv["valid"] == 1) and lv["basis"].dtype == np.float32
        assert is_canonical(lv).all()


def test_average_of_two_known_lobes():
    # t along x, b along y, n along z: sigma (0.5, 1) and (1, 0.5), equal ks: the unit-determinant
    # S are diag(0.25, 1, 1) / 0.25^(1/3) and diag(1, 0.25, 1) / 0.25^(1/3); their mean is
    # c diag(0.625, 0.625, 1): isotropic in the plane, sigma = sqrt(0.625) on both axes
    p = _uniform(1, 2, q=(0, 0, 0, 1))
    p["sigma"] = np.array([[[0.5, 1.0], [1.0, 0.5]]], np.float32)
    top = build_pyramid(p)[1]
    np.testing.assert_allclose(top["sigma"][0, 0], [np.sqrt(0.625)] * 2, rtol=1e-6)
    np.testing.assert_allclose(quat_to_matrix(top["basis"][0, 0].astype(float))[:, 2], [0, 0, 1], atol=1e-6)
    # the same with one lobe turned 90 degrees about n (t along y): the same S as the first lobe
    S = 0.5 * (sggx_matrices([0, 0, 0, 1], [0.5, 1.0]) + sggx_matrices([0, 0, np.sqrt(0.5), np.sqrt(0.5)], [1.0, 0.5]))
    q, s = sggx_decompose(S)
    np.testing.assert_allclose(s, [0.5, 1.0], rtol=1e-9)
    np.testing.assert_allclose(np.abs(quat_to_matrix(q)[:, 0]), [1, 0, 0], atol=1e-9)


def test_decompose_round_trip_and_canonical():
    rng = np.random.default_rng(3)
    q = rng.standard_normal((50, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    s = rng.uniform(0.1, 2.0, (50, 2))
    qd, sd = sggx_decompose(sggx_matrices(q, s))
    Sa = sggx_matrices(q, s, "det")
    Sb = sggx_matrices(qd, sd, "det")
    np.testing.assert_allclose(Sa, Sb, atol=1e-9)
    assert is_canonical({"basis": qd[None], "sigma": sd[None]}).all()
    assert np.allclose(np.linalg.det(quat_to_matrix(qd)), 1)


def test_invalid_texels_excluded():
    p = _uniform(2, 2)
    p["valid"] = np.array([[1, 0], [0, 0]], np.float32)
    p["ks"][0, 1] = 100.0  # garbage at invalid texels must not leak
    p["sigma"][1, 0] = (0.01, 5.0)
    p["basis"][1, 1] = (1, 0, 0, 0)
    top = build_pyramid(p)[1]
    np.testing.assert_allclose(top["ks"][0, 0], 0.3, rtol=1e-6)
    np.testing.assert_allclose(top["sigma"][0, 0], [0.3, 0.7], atol=2e-6)
    assert top["valid"][0, 0] == 1
    # no valid child: invalid, the documented fallback
    p["valid"][:] = 0
    top = build_pyramid(p)[1]
    assert top["valid"][0, 0] == 0 and np.all(top["ks"] == 0) and np.all(top["kd"] == 0)
    np.testing.assert_array_equal(top["basis"][0, 0], [0, 0, 0, 1])
    np.testing.assert_array_equal(top["sigma"][0, 0], [1, 1])


def test_small_and_odd_shapes_defined():
    one = build_pyramid(_uniform(1, 1))
    assert len(one) == 1 and one[0]["valid"][0, 0] == 1
    row = build_pyramid(_uniform(1, 5))
    assert [lv["sigma"].shape[:2] for lv in row] == [(1, 5), (1, 3), (1, 2), (1, 1)]
    assert level_shapes((3, 7)) == [(3, 7), (2, 4), (1, 2), (1, 1)]
    # an odd side: the last parent is the exact mean of its (fewer) children, at every level
    p = _uniform(3, 3)
    p["kd"] = np.arange(27, dtype=np.float32).reshape(3, 3, 3)
    pyr = build_pyramid(p)
    np.testing.assert_allclose(pyr[1]["kd"][1, 1], p["kd"][2, 2], rtol=1e-6)
    np.testing.assert_allclose(pyr[2]["kd"][0, 0], p["kd"].reshape(9, 3).mean(0), rtol=1e-6)
    with pytest.raises(ValueError, match="pyramid method"):
        build_pyramid(p, method="box")


def test_terms_channels_averaged_and_ored():
    p = _uniform(2, 2)
    p["masking"] = np.array([[0.2, 0.4], [0.6, 0.8]], np.float32)
    p["terms"] = np.array([[1, 2], [0, 8]], np.float32)
    top = build_pyramid(p)[1]
    np.testing.assert_allclose(top["masking"][0, 0], 0.5, rtol=1e-6)
    assert top["terms"][0, 0] == 11


def test_footprint_mean():
    v = np.arange(16.0).reshape(4, 4)
    ok = np.ones((4, 4), bool)
    ok[0, 0] = False
    m, n = footprint_mean(v, ok, 1)
    assert n[0, 0] == 3 and m[0, 0] == pytest.approx((1 + 4 + 5) / 3)
    m, n = footprint_mean(v, ok, 2)
    assert n[0, 0] == 15 and m[0, 0] == pytest.approx(v.sum() / 15)


def test_trilinear_taps():
    shapes = level_shapes((4, 4))
    idx, w = trilinear_taps(shapes, [0.5, 2.0], [0.5, 2.0], [0.0, 1.0])
    np.testing.assert_allclose(w.sum(1), 1)
    assert idx[0, 0] == 0 and w[0, 0] == 1 and np.all(w[0, 1:] == 0)
    # level 1 exactly, at the centre of the 2 x 2 level: its 4 texels a quarter each
    assert set(idx[1, :4]) == {16, 17, 18, 19} and np.allclose(w[1, 4:], 0) and np.allclose(w[1, :4], 0.25)


@pytest.fixture(scope="module")
def synthetic_truth():
    from pilefit.btf.synth import synthetic_params

    return synthetic_params(16, 16, "center_right", seed=0)


@pytest.mark.slow  # ~20 s with a cold numba cache (the compiled eq. 5 of pilefit.params.predict); 1 s warm
def test_psnr_claims_on_synthetic_texture(synthetic_truth):
    # the claim of benchmarks/bench_pyramid.py on a small texture: >= 35 dB median per level and
    # >= 6 dB above naive averaging; the naive pyramid fails the same thresholds
    wi, wo = dome1_pairs(300, seed=0)
    sggx = [np.nanmedian(x) for x in pyramid_psnr(build_pyramid(synthetic_truth, levels=3), wi, wo)[1:]]
    naive = [np.nanmedian(x) for x in pyramid_psnr(build_pyramid(synthetic_truth, levels=3, method="naive"),
                                                    wi, wo)[1:]]
    assert min(sggx) >= 35, sggx
    assert min(np.subtract(sggx, naive)) >= 6, (sggx, naive)
    assert min(naive) < 35, naive


def test_render_filter(synthetic_truth):
    from pilefit import render

    wi, wo = render.direction(30, 20), render.direction(25, 200)
    p = synthetic_truth
    near = render.render_flat(p, wi, wo)
    # one texel per pixel: the trilinear filter gives the same image
    np.testing.assert_array_equal(render.render_flat(p, wi, wo, filter="trilinear"), near)
    # 4 texels per pixel: level 2 of the pyramid, close to the pixel's mean of the fine render
    small = render.render_flat(p, wi, wo, size=4, filter="trilinear")
    assert small.shape == (4, 4, 3)
    box = near.reshape(4, 4, 4, 4, 3).mean(axis=(1, 3))
    assert np.max(np.abs(small - box)) < 0.1 * box.max()
    assert np.max(np.abs(render.render_flat(p, wi, wo, size=4) - box)) > np.max(np.abs(small - box))
    img, mask = render.render_sphere(p, (0.3, 0.2, 1.0), size=32, tiles=(4, 2), filter="trilinear")
    assert img.shape == (32, 32, 3) and np.all(np.isfinite(img)) and img[mask].max() > 0
    with pytest.raises(ValueError, match="texture filter"):
        render.render_flat(p, wi, wo, filter="cubic")


def test_render_cli_filter(tmp_path, synthetic_truth):
    from pilefit.cli import main
    from pilefit.textures import write_texture

    tex = tmp_path / "t.exr"
    write_texture(tex, dict(synthetic_truth, psnr=np.full((16, 16), 40.0, np.float32)))
    for f in ("nearest", "trilinear"):
        assert main(["render", str(tex), "-o", str(tmp_path / f"{f}.png"), "--size", "8", "--filter", f]) == 0
        assert (tmp_path / f"{f}.png").exists()
    assert main(["render", str(tex), "-o", str(tmp_path / "s.png"), "--geometry", "sphere", "--size", "16"]) == 0


# --------------------------------------------------------------------------- the fitted pyramid


def test_fitted_pyramid_of_a_uniform_texture_is_the_texture():
    # the moments are exact there: the refit finds nothing better and keeps them
    p = _uniform(6, 6)
    for lv in fitted_pyramid(p)[1:]:
        np.testing.assert_allclose(lv["ks"], 0.3, rtol=1e-5)
        np.testing.assert_allclose(lv["kd"], 0.02, rtol=1e-5)
        np.testing.assert_allclose(lv["sigma"], np.broadcast_to([0.3, 0.7], lv["sigma"].shape), atol=1e-5)
        np.testing.assert_allclose(np.abs(np.sum(lv["basis"] * p["basis"][0, 0], -1)), 1, atol=1e-6)


def test_fitted_pyramid_beats_the_moments_and_stays_canonical(synthetic_truth):
    wi, wo = dome1_pairs(300, seed=0)
    sggx = build_pyramid(synthetic_truth, levels=3)
    fit = fitted_pyramid(synthetic_truth, levels=3)
    ps = [np.nanmedian(x) for x in pyramid_psnr(sggx, wi, wo)[1:]]
    pf = [np.nanmedian(x) for x in pyramid_psnr(fit, wi, wo)[1:]]
    # measured 16 x 16: +2.4 to +3.9 dB per level (the refit pairs are not these Dome 1 pairs)
    assert min(np.subtract(pf, ps)) > 1.5, (pf, ps)
    for lv in fit[1:]:
        assert is_canonical(lv).all()
        assert lv["basis"].dtype == np.float32 and np.all(np.isfinite(lv["sigma"])) and np.all(lv["ks"] >= 0)
    # level 0 is the texture itself, the caller's arrays are not written
    assert fit[0]["ks"] is synthetic_truth["ks"] or np.array_equal(fit[0]["ks"], synthetic_truth["ks"])
    np.testing.assert_array_equal(build_pyramid(synthetic_truth, levels=3)[2]["sigma"], sggx[2]["sigma"])


def test_fitted_pyramid_is_the_same_whatever_the_band(synthetic_truth, monkeypatch):
    import pilefit.lod_fit as lod_fit

    ref = fitted_pyramid(synthetic_truth)
    monkeypatch.setattr(lod_fit, "BAND_LEVELS", 1)  # bands of 2 rows instead of 16: the same numbers
    other = fitted_pyramid(synthetic_truth)
    for a, b in zip(ref, other):
        for k in ("kd", "ks", "basis", "sigma", "valid"):
            np.testing.assert_array_equal(a[k], b[k])


def test_fitted_pyramid_excludes_invalid_texels(synthetic_truth):
    p = {k: np.array(v, copy=True) for k, v in synthetic_truth.items() if k in ("kd", "ks", "basis", "sigma")}
    p["valid"] = np.ones(p["sigma"].shape[:2], np.float32)
    p["valid"][3:6, 2:9] = 0
    q = {k: v.copy() for k, v in p.items()}
    q["ks"][3:6, 2:9] = 50.0  # what an invalid texel holds does not matter
    q["sigma"][3:6, 2:9] = 7.0
    a, b = fitted_pyramid(p), fitted_pyramid(q)
    for la, lb in zip(a[1:], b[1:]):
        for k in ("kd", "ks", "basis", "sigma", "valid"):
            np.testing.assert_array_equal(la[k], lb[k])
    # a footprint with no valid texel keeps the fallback
    p["valid"][:] = 0
    p["valid"][0, 0] = 1
    lv = fitted_pyramid(p)[1]
    assert lv["valid"][0, 0] == 1 and lv["valid"][4, 4] == 0 and np.all(lv["ks"][4, 4] == 0)


def test_fitted_pyramid_knobs_are_checked(synthetic_truth):
    from pilefit.lod_fit import refit_pairs

    with pytest.raises(ValueError, match="from_level"):
        fitted_pyramid(synthetic_truth, fit_from=0)
    with pytest.raises(ValueError, match="at least 8"):
        fitted_pyramid(synthetic_truth, fit_pairs=3)
    # fit_from above the top level: the moments as they are
    top = fitted_pyramid(synthetic_truth, fit_from=9)
    np.testing.assert_array_equal(top[1]["sigma"], build_pyramid(synthetic_truth)[1]["sigma"])
    wi, wo = refit_pairs(64, seed=3)
    assert wi.shape == wo.shape == (64, 3) and np.all(wi[:, 2] > 0) and np.all(wo[:, 2] > 0)
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1)
    assert not np.array_equal(wi, wo)


@pytest.mark.slow  # ~15 s: two 64 x 64 real crops, 1000 Dome 1 pairs
def test_fitted_pyramid_claims_on_the_real_fits(alcantara_fits):
    # the must-show of benchmarks/bench_pyramid.py: >= 35 dB median at levels 1-4 on the real fits,
    # >= 6 dB above the naive pyramid (measured 35.6-47.3 dB, 11.7-15.4 dB above naive)
    from pilefit.btf.synth import fits_to_params
    from pilefit.lod_measure import predict_grid

    wi, wo = dome1_pairs(1000, seed=0)
    for name, crop in (("top_left", (0, 0, 64, 64)), ("bottom_right", (40, 40, 64, 64))):
        p = fits_to_params(alcantara_fits[name], crop=crop)
        f0 = predict_grid(build_pyramid(p, levels=0)[0], wi, wo)
        med = {m: [float(np.nanmedian(x)) for x in pyramid_psnr(pyramid(p, m, levels=4), wi, wo,
                                                                 reference=f0)[1:]]
               for m in ("fit", "sggx", "naive")}
        assert min(med["fit"]) >= 35, (name, med)
        assert min(np.subtract(med["fit"], med["naive"])) >= 6, (name, med)
        assert min(np.subtract(med["fit"], med["sggx"])) >= 1.5, (name, med)
