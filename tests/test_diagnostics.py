"""Tests of pilefit.diagnostics: parameter errors on known cases, figures written, non-blank, fast."""

import time

import numpy as np
import pytest
from matplotlib.image import imread

from pilefit import diagnostics as D
from pilefit.model import quat_multiply, quat_to_matrix
from pilefit.post import postprocess_state
from test_post import inject, synthetic_truth


def _turn(axis, deg):
    """Right factor (x, y, z, w) of a rotation by ``deg`` about the basis' own axis 0/1/2."""
    h = np.radians(deg) / 2
    q = np.zeros(4)
    q[axis] = np.sin(h)
    q[3] = np.cos(h)
    return q


@pytest.fixture(scope="module")
def truth():
    p = synthetic_truth(16, 20, noise_deg=5)
    p["psnr"] = 30 + np.random.default_rng(1).standard_normal((16, 20))
    return p


# --------------------------------------------------------------------------- numbers


def test_parameter_errors_zero_modulo_symmetries(truth):
    scrambled = inject(truth, swap=0.4, flip_texels=0.3, ndown=0.4)
    e = D.parameter_errors(scrambled, truth)
    assert set(e) == {"tangent_deg", "normal_deg", "sigma_rel", "ks_rel", "kd_rel", "swapped"}
    assert all(v.shape == (16, 20) for v in e.values())
    for k in ("tangent_deg", "normal_deg"):
        assert np.max(e[k]) < 1e-6
    assert np.max(e["sigma_rel"]) < 1e-12
    assert 0.25 < e["swapped"].mean() < 0.55


def test_parameter_errors_known_rotations_and_scales(truth):
    fit = dict(truth)
    fit["basis"] = quat_multiply(truth["basis"], _turn(2, 20.0))  # 20 deg about n
    fit["sigma"] = truth["sigma"] * 1.1
    fit["ks"] = truth["ks"] * 1.2
    fit["kd"] = truth["kd"] + np.array([0.01, 0.0, 0.0])
    e = D.parameter_errors(inject(fit, seed=5), truth)  # symmetry scrambling must not matter
    np.testing.assert_allclose(e["tangent_deg"], 20.0, atol=1e-6)
    np.testing.assert_allclose(e["normal_deg"], 0.0, atol=1e-6)
    np.testing.assert_allclose(e["sigma_rel"], 0.1, rtol=1e-9)
    np.testing.assert_allclose(e["ks_rel"], 0.2, rtol=1e-9)
    np.testing.assert_allclose(e["kd_rel"], 0.01 / np.linalg.norm(truth["kd"], axis=-1), rtol=1e-9)

    fit["basis"] = quat_multiply(truth["basis"], _turn(0, 7.0))  # 7 deg about t: n tilts, t stays
    e = D.parameter_errors(fit, truth)
    np.testing.assert_allclose(e["normal_deg"], 7.0, atol=1e-6)
    np.testing.assert_allclose(e["tangent_deg"], 0.0, atol=1e-6)
    # an independent oracle for the normal angle: the arccos of the normals' dot
    n, nt = quat_to_matrix(fit["basis"])[..., :, 2], quat_to_matrix(truth["basis"])[..., :, 2]
    np.testing.assert_allclose(e["normal_deg"], np.degrees(np.arccos(np.abs(np.sum(n * nt, -1)))), atol=1e-5)


def test_parameter_errors_pair_axes_by_sigma_order(truth):
    """Sigmas exchanged without turning the basis (a different S): b is compared with t."""
    fit = dict(truth)
    fit["sigma"] = truth["sigma"][..., ::-1]
    e = D.parameter_errors(fit, truth)
    assert e["swapped"].all()
    np.testing.assert_allclose(e["tangent_deg"], 90.0, atol=1e-6)
    np.testing.assert_allclose(e["sigma_rel"], 0.0, atol=1e-12)


def test_parameter_errors_guards_and_bad_input(truth):
    t0 = dict(truth)
    t0["kd"] = np.zeros_like(truth["kd"])
    e = D.parameter_errors(truth, t0, floor=1e-3)
    np.testing.assert_allclose(e["kd_rel"], np.linalg.norm(truth["kd"], axis=-1) / 1e-3)
    assert np.all(np.isfinite(e["kd_rel"]))
    with pytest.raises(ValueError, match="differs"):
        D.parameter_errors(truth, synthetic_truth(8, 8))
    bad = dict(truth)
    del bad["ks"]
    with pytest.raises(ValueError, match="'ks'"):
        D.parameter_errors(bad, truth)
    s = D.error_summary(D.parameter_errors(truth, truth))
    assert s["tangent_deg"]["max"] < 1e-6 and "swapped" not in s


def test_glyph_mesh_points_lie_on_the_sggx_ellipsoids(truth):
    mesh, (ii, jj) = D.glyph_mesh(truth, stride=4)
    assert ii.size == 4 * 5
    M = mesh.n_points // ii.size
    pts = np.asarray(mesh.points, dtype=np.float64).reshape(ii.size, M, 3)
    R = quat_to_matrix(truth["basis"][ii, jj])
    s3 = np.concatenate([truth["sigma"][ii, jj], np.ones((ii.size, 1))], -1)
    size = 0.45 * 4 / s3.max(-1)
    c = np.stack([jj, 16 - 1 - ii, 0 * ii], -1)
    local = np.einsum("gab,gpa->gpb", R, pts - c[:, None, :]) / (s3 * size[:, None])[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(local, axis=-1), 1.0, atol=1e-5)


# --------------------------------------------------------------------------- figures


def _check_png(path, tmp_path):
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert img[..., :3].std() > 0.03, f"{path} looks blank"
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name], "temporary file left behind"


def test_figures_written_non_blank_and_fast(truth, tmp_path):
    big = synthetic_truth(64, 64, noise_deg=8)
    big["psnr"] = 30 + np.random.default_rng(0).standard_normal((64, 64))
    scrambled = inject(big)
    after, _ = postprocess_state(scrambled, (1.0, 0.5))
    jobs = {
        "psnr.png": lambda p: D.plot_psnr_map(big, p, background="ks"),
        "psnr_plain.png": lambda p: D.plot_psnr_map(big, p),
        "glyphs.png": lambda p: D.plot_ellipsoid_glyphs(big, p, stride=8, color_by="psnr"),
        "tangents.png": lambda p: D.plot_tangent_field(scrambled, p),
        "hist.png": lambda p: D.plot_histograms(big, p),
        "errors.png": lambda p: D.plot_error_maps(after, big, p),
        "before_after.png": lambda p: D.plot_before_after(scrambled, after, p),
        "preview.png": lambda p: D.texture_preview(big, p),
    }
    for name, job in jobs.items():
        path = tmp_path / "sub" / name
        t0 = time.perf_counter()
        out = job(path)
        dt = time.perf_counter() - t0
        assert out == path and path.is_file()
        assert dt < 5.0, f"{name} took {dt:.1f} s"
        _check_png(path, tmp_path / "sub")


def test_histograms_and_preview_without_psnr(truth, tmp_path):
    p = {k: v for k, v in truth.items() if k != "psnr"}
    _check_png(D.plot_histograms(p, tmp_path / "h.png"), tmp_path)
    _check_png(D.texture_preview(p, tmp_path / "t.png"), tmp_path)


def test_bad_input_writes_nothing(truth, tmp_path):
    p = {k: v for k, v in truth.items() if k != "psnr"}
    with pytest.raises(ValueError, match="psnr"):
        D.plot_psnr_map(p, tmp_path / "x.png")
    with pytest.raises(ValueError, match="color_by"):
        D.plot_ellipsoid_glyphs(p, tmp_path / "y.png", color_by="nope")
    nan = dict(p)
    nan["sigma"] = p["sigma"].copy()
    nan["sigma"][0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        D.texture_preview(nan, tmp_path / "z.png")
    with pytest.raises(ValueError, match="background"):
        D.plot_tangent_field(p, tmp_path / "w.png", background=np.zeros((3, 3)))
    assert list(tmp_path.iterdir()) == []


def test_preview_render_matches_the_brdf(truth):
    """The lit preview is f(wi, wo) cos_i of eq. 5; for ks = 0 it is the Lambert term kd/pi cos_i."""
    p = dict(truth)
    p["ks"] = np.zeros_like(truth["ks"])
    r = D.preview_render(p, 0.0, 30.0)
    np.testing.assert_allclose(r, truth["kd"] / np.pi * np.sin(np.radians(30.0)), rtol=1e-6)
    srgb = D.to_srgb(np.array([[0.0, 0.0031308, 1.0, 4.0]]).T.repeat(3, 1), scale=1.0)
    np.testing.assert_allclose(srgb[:, 0], [0.0, 0.04045, 1.0, 1.0], atol=1e-5)


def test_real_fit_figures(alcantara_fits, tmp_path):
    d = np.load(alcantara_fits["bottom_right"])
    p = {"basis": d["quat_xyzw"][:64, :64], "sigma": d["sigma_xy"][:64, :64], "ks": d["ks"][:64, :64],
         "kd": d["kd"][:64, :64]}
    _check_png(D.plot_ellipsoid_glyphs(p, tmp_path / "g.png"), tmp_path)
    _check_png(D.texture_preview(p, tmp_path / "p.png"), tmp_path)


def test_psnr_without_data_texels(truth, tmp_path):
    p = dict(truth)
    p["psnr"] = truth["psnr"].copy()
    p["psnr"][:4] = np.nan
    _check_png(D.plot_psnr_map(p, tmp_path / "a.png", background="kd"), tmp_path)
    _check_png(D.plot_histograms(p, tmp_path / "b.png"), tmp_path)
    _check_png(D.texture_preview(p, tmp_path / "c.png"), tmp_path)
    p["psnr"] = np.full_like(truth["psnr"], np.nan)
    with pytest.raises(ValueError, match="no finite"):
        D.plot_psnr_map(p, tmp_path / "d.png")
    assert not (tmp_path / "d.png").exists()


def test_parameter_errors_see_through_the_scale_relabelling():
    """A fit that carries the unit sigma on its tangent (same S up to scale) has zero error."""
    from pilefit.diagnostics import parameter_errors
    from pilefit.model import eval_brdf, matrix_to_quat, normalize, quat_to_matrix

    rng = np.random.default_rng(3)
    H, W = 4, 5
    q = normalize(rng.normal(size=(H, W, 4)))
    sig = rng.uniform(0.2, 0.9, size=(H, W, 2))
    ks = rng.uniform(0.1, 1, size=(H, W, 3))
    kd = rng.uniform(0.0, 0.1, size=(H, W, 3))
    truth = {"basis": q, "sigma": sig, "ks": ks, "kd": kd}
    R = quat_to_matrix(q)
    t, b, n = R[..., :, 0], R[..., :, 1], R[..., :, 2]
    relabelled = {"basis": matrix_to_quat(np.stack([b, n, t], -1)),
                  "sigma": np.stack([sig[..., 1] / sig[..., 0], 1 / sig[..., 0]], -1), "ks": ks, "kd": kd}
    # the two describe the same BRDF
    wi = normalize(rng.normal(size=(H, W, 3)) * [1, 1, 0] + [0, 0, 1.5])
    wo = normalize(rng.normal(size=(H, W, 3)) * [1, 1, 0] + [0, 0, 1.2])
    np.testing.assert_allclose(eval_brdf(wi, wo, q, sig, ks, kd),
                               eval_brdf(wi, wo, relabelled["basis"], relabelled["sigma"], ks, kd), rtol=1e-10)
    err = parameter_errors(relabelled, truth)
    assert np.max(err["normal_deg"]) < 1e-5
    assert np.max(err["tangent_deg"]) < 1e-5
    assert np.max(err["sigma_rel"]) < 1e-10
    # a genuinely wrong normal is still reported: the basis turned by 20 degrees about b
    c, s_ = np.cos(np.radians(20)), np.sin(np.radians(20))
    tilted = dict(truth, basis=matrix_to_quat(np.stack([c * t - s_ * n, b, s_ * t + c * n], -1)))
    np.testing.assert_allclose(parameter_errors(tilted, truth)["normal_deg"], 20.0, atol=1e-6)
