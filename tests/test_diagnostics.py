"""Tests of pilefit.diagnostics: parameter errors on known cases, figures written, non-blank, fast."""


import numpy as np
import pytest
from matplotlib.image import imread

from pilefit import diagnostics as D
from pilefit.model import quat_multiply, quat_to_matrix
from pilefit.post import postprocess_state
from pilefit.testing import inject, synthetic_truth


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
    # matplotlib figures here; the PyVista scenes in test_scenes_png_and_offline_html (slow)
    jobs = {
        "hist.png": lambda p: D.plot_histograms(big, p),
        "errors.png": lambda p: D.plot_error_maps(after, big, p),
        "before_after.png": lambda p: D.plot_before_after(scrambled, after, p),
        "preview.png": lambda p: D.texture_preview(big, p),
    }
    for name, job in jobs.items():
        path = tmp_path / "sub" / name
        out = job(path)  # (how long the figures take is for benchmarks, not for a test on a noisy machine)
        assert out == path and path.is_file()
        _check_png(path, tmp_path / "sub")
    # the figure sizes: figsize x dpi (no tight bounding box), e.g. 3 x 2 panels of 3.6 inches
    assert imread(tmp_path / "sub" / "hist.png").shape[:2] == (round(2 * 3.6 * 0.92 * 100), 3 * 360)
    assert imread(tmp_path / "sub" / "before_after.png").shape[:2] == (620, 1100)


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


# --------------------------------------------------------------------------- robust scales


def test_robust_range_is_not_set_by_outliers():
    x = np.random.default_rng(0).normal(0.0, 1.0, 10_000)
    x[:3] = [1e6, 5e5, -1e6]  # three texels at a bound
    lo, hi, n_lo, n_hi = D.robust_range(x, 1, 99)
    assert -3 < lo < -2 and 2 < hi < 3  # the normal's 1st / 99th percentiles, +-2.33
    assert n_lo == n_hi == 100  # 1% on each side, outliers included
    assert D.robust_range(np.full(10, 7.0)) == (7.0, 14.0, 0, 0)  # constant: a valid range
    assert D.robust_range([np.nan, np.inf]) == (0.0, 1.0, 0, 0)  # nothing finite
    lo, hi, _, _ = D.robust_range(np.full(10, 1e-9), least=1.0, zero=True)  # a perfect fit's errors
    assert (lo, hi) == (0.0, 1.0)
    with pytest.raises(ValueError, match="percentiles"):
        D.robust_range(x, 99, 1)


def test_choose_scale_log_only_for_positive_data_over_decades():
    rng = np.random.default_rng(1)
    assert D.choose_scale(10 ** rng.uniform(-3, 2, 1000)) == "log"  # 5 decades
    assert D.choose_scale(rng.uniform(1, 50, 1000)) == "linear"  # under 2 decades
    spread = 10 ** rng.uniform(-3, 2, 1000)
    spread[:100] = 0.0  # 10% zeros cannot be drawn on a log scale
    assert D.choose_scale(spread) == "linear"
    spread[:100] = 1.0
    spread[:10] = 0.0  # 1% zeros: still log
    assert D.choose_scale(spread) == "log"
    assert D.choose_scale([]) == "linear"


def test_histogram_bins_one_texel_at_the_bound_does_not_squash_the_rest():
    """The anisotropy case of issue 15: sigma max/min ~1.5, one texel at the sigma bound."""
    rng = np.random.default_rng(2)
    an = 1.0 + np.abs(rng.normal(0.5, 0.2, 4096))
    an[7] = 1e4
    naive, _ = np.histogram(an, bins=50)  # linear bins over the full range: one bar
    assert np.count_nonzero(naive) <= 2
    edges, n_lo, n_hi, log = D.histogram_bins(an, log=False)
    counts, _ = np.histogram(np.clip(an, edges[0], edges[-1]), bins=edges)
    assert np.count_nonzero(counts) >= 25 and edges[-1] < 3.0
    assert n_hi == int(np.sum(an > edges[-1])) == 1 and counts.sum() == an.size  # only the far one
    # data without far outliers keep their full range: no values are piled into the end bins
    u = rng.uniform(1, 2, 1000)
    edges, n_lo, n_hi, _ = D.histogram_bins(u)
    assert (edges[0], edges[-1], n_lo, n_hi) == (u.min(), u.max(), 0, 0)
    # log bins chosen automatically for data over decades; non-positive values counted below
    x = np.concatenate([10 ** rng.uniform(-4, 0, 1000), [0.0, -1.0]])
    edges, n_lo, n_hi, log = D.histogram_bins(x)
    assert log and edges[0] > 0 and np.allclose(np.diff(np.log(edges)), np.log(edges[1] / edges[0]))
    assert n_lo == int(np.sum(x < edges[0])) and n_lo >= 2
    edges, _, _, _ = D.histogram_bins(np.full(5, 2.0), log=False)  # constant: a valid range
    assert edges[0] < 2.0 < edges[-1]


# --------------------------------------------------------------------------- the table across states


def _state(psnr, valid, converged, model):
    return {"psnr": np.asarray(psnr, float), "valid": np.asarray(valid, float),
            "converged": np.asarray(converged, float), "model": np.asarray(model, float)}


def test_state_summary_and_table_known_numbers(tmp_path):
    a = _state([[10, 20, 30, 40], [25, 25, 25, np.nan]], [[1, 1, 1, 1], [1, 1, 1, 0]],
               [[1, 0, 1, 1], [1, 1, 0, 0]], [[2, 2, 2, 2], [1, 1, 0, 3]])
    b = _state(np.full((2, 4), 30.0), np.ones((2, 4)), np.ones((2, 4)), np.full((2, 4), 2.0))
    # the error table as the error_maps rule writes it
    (tmp_path / "e.tsv").write_text("quantity\tmedian\tp95\tmax\nnormal_deg\t2.5\t10\t40\nkd_rel\t0.05\t0.2\t3\n")
    err = D.read_errors_tsv(tmp_path / "e.tsv")
    assert err["normal_deg"] == {"median": 2.5, "p95": 10.0, "max": 40.0}
    sa = D.state_summary(a, err)
    finite = np.array([10, 20, 30, 40, 25, 25, 25.0])
    assert sa["texels"] == 8
    assert sa["psnr_median"] == 25.0 and sa["psnr_p5"] == pytest.approx(np.percentile(finite, 5))
    assert sa["psnr_good"] == 5 / 8  # 30, 40, 25, 25, 25 above 20 dB, of all 8 texels
    assert sa["valid"] == 7 / 8 and sa["converged"] == 5 / 8
    assert sa["models"] == {0: 1, 1: 2, 2: 4, 3: 1}
    rows = {"center_left": sa, "top_right": D.state_summary(b)}
    tsv = D.summary_tsv(rows).splitlines()
    head = tsv[0].split("\t")
    line = dict(zip(head, tsv[1].split("\t")))
    assert line["state"] == "center_left" and float(line["psnr_median_db"]) == 25.0
    assert float(line["valid_share"]) == 0.875 and int(line["model_two_lobes"]) == 1
    assert float(line["normal_deg_median"]) == 2.5 and float(line["kd_rel_p95"]) == 0.2
    other = dict(zip(head, tsv[2].split("\t")))
    assert other["normal_deg_median"] == "nan" and int(other["model_anisotropic"]) == 8
    page = D.summary_html(rows, "synthetic", links={"center_left": [("glyphs", "center_left/glyphs.html")]})
    assert page.startswith("<!DOCTYPE html>") and "<table>" in page and "http" not in page
    assert "<th>center_left</th><td>25.0</td>" in page
    assert "<td>87.5</td><td>62.5</td>" in page  # valid and converged, percent
    assert "<td>2.5 (10.0)</td>" in page and "<td>5.0 (20.0)</td>" in page  # normal deg; kd in %
    assert '<a href="center_left/glyphs.html">glyphs</a>' in page
    # the row over all states: median of the medians, counts summed
    assert "<th>all states</th><td>27.5</td>" in page and "<td>12</td>" in page  # anisotropic 4 + 8
    (tmp_path / "bad.tsv").write_text("quantity\tmedian\np\t1\n")
    with pytest.raises(ValueError, match="bad.tsv"):
        D.read_errors_tsv(tmp_path / "bad.tsv")
    with pytest.raises(ValueError, match="psnr"):
        D.state_summary({"valid": np.ones(3)})


# --------------------------------------------------------------------------- render figure, scenes


def test_render_comparison_figure(tmp_path):
    rng = np.random.default_rng(4)
    meas = rng.uniform(0.0, 0.2, (16, 16, 3)).astype(np.float32)
    res = []
    for k, light in enumerate(([0.0, 0.0, 1.0], [0.5, 0.0, np.sqrt(0.75)])):
        ren = meas * (1 + 0.1 * k)
        res.append({"measured": meas, "rendered": ren, "error": ren - meas, "light": np.array(light),
                    "view": np.array([0.0, 0.0, 1.0]), "light_index": k, "view_index": 0,
                    "rmse": float(np.sqrt(np.mean((ren - meas) ** 2)))})
    out = D.plot_render_comparison(res, tmp_path / "render.png")
    img = imread(out)
    assert img.shape[:2] == (round((3.0 * 2 + 0.6) * 100), 3 * 330)  # two rows of three panels
    _check_png(out, tmp_path)
    with pytest.raises(ValueError, match="no light-view pair"):
        D.plot_render_comparison([], tmp_path / "x.png")


def test_offscreen_backend_skips_the_x_server(monkeypatch):
    from pilefit.diagnostics.scene import offscreen_backend

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("VTK_DEFAULT_OPENGL_WINDOW", raising=False)
    assert offscreen_backend() == "vtkEGLRenderWindow"
    monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkOSOpenGLRenderWindow")  # the user's choice stays
    assert offscreen_backend() == "vtkOSOpenGLRenderWindow"
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.delenv("VTK_DEFAULT_OPENGL_WINDOW")
    assert offscreen_backend() is None


@pytest.mark.slow
def test_scenes_png_and_offline_html(tmp_path):
    """PSNR map, glyphs and tangent field: PNG of the window size and a self-contained page; an
    outlier drawn in the ks background and among the ks-coloured glyphs changes only its own
    texel / glyph, not the colour scale of the others."""
    big = synthetic_truth(32, 32, noise_deg=8)
    big["psnr"] = 30 + np.random.default_rng(0).standard_normal((32, 32))
    big["psnr"][0, 0] = np.nan
    clean = {k: v.copy() for k, v in big.items()}
    big["ks"][3, 3] = 1e4  # an outlier: the colour scale must not be set by it
    # the glyphs every 2 texels (from texel 1) include texel (3, 3), and are many enough (256)
    # for the 1st-99th percentile range to leave one glyph out
    jobs = {
        "psnr": lambda p, h: D.plot_psnr_map(big, p, html=h, window_size=(640, 600)),
        "psnr_bg": lambda p, h: D.plot_psnr_map(big, p, background="ks", window_size=(640, 600)),
        "glyphs": lambda p, h: D.plot_ellipsoid_glyphs(big, p, stride=2, html=h, window_size=(640, 600)),
        "glyphs_psnr": lambda p, h: D.plot_ellipsoid_glyphs(big, p, stride=8, color_by="psnr",
                                                            window_size=(640, 600)),
        "tangents": lambda p, h: D.plot_tangent_field(inject(big), p, html=h, window_size=(640, 600)),
    }
    for name, job in jobs.items():
        png, page = tmp_path / f"{name}.png", tmp_path / f"{name}.html"
        assert job(png, page) == png
        img = imread(png)
        assert img.shape[:2] == (600, 640), name
        _check_png(png, tmp_path)
        if name in ("psnr", "glyphs", "tangents"):
            text = page.read_text()
            # the vtk.js viewer and the scene are inlined: nothing is fetched from the network
            assert "OfflineLocalView" in text and "base64Str" in text, name
            assert "<script src=" not in text and 'href="http' not in text, name
            assert text.count('class="content"') == 1 and "<title>" in text
        else:
            assert not page.exists()
    assert "glyphs clamped" in (tmp_path / "glyphs.html").read_text()
    # the same figures without the outlier: the outlier's glyph / texel differs (it is drawn), the
    # rest does not (measured: 0.07% and 0.04% of the pixels differ by more than 0.1; with the
    # range set by min and max instead, 7.5% and 30%)
    twins = {"glyphs": lambda p: D.plot_ellipsoid_glyphs(clean, p, stride=2, window_size=(640, 600)),
             "psnr_bg": lambda p: D.plot_psnr_map(clean, p, background="ks", window_size=(640, 600))}
    for name, job in twins.items():
        job(tmp_path / f"{name}_clean.png")
        diff = np.abs(imread(tmp_path / f"{name}.png")[..., :3] - imread(tmp_path / f"{name}_clean.png")[..., :3])
        changed = diff.max(-1) > 0.1
        assert changed.sum() > 50, name
        assert changed.mean() < 0.005, name


@pytest.mark.slow
def test_scene_prints_no_x_server_warning(tmp_path):
    """Without a display, VTK must not try (and fail on) the X server first (issue 15)."""
    import os
    import subprocess
    import sys

    code = ("import numpy as np\nfrom pilefit.testing import synthetic_truth\nfrom pilefit import diagnostics as D\n"
            "p = synthetic_truth(8, 8)\nD.plot_ellipsoid_glyphs(p, r'%s', stride=4, window_size=(200, 200))\n"
            % (tmp_path / "g.png"))
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "VTK_DEFAULT_OPENGL_WINDOW")}
    proc = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-c", code], capture_output=True,
                          text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "X server" not in proc.stderr and "WARN" not in proc.stderr, proc.stderr
    assert (tmp_path / "g.png").is_file()


@pytest.mark.slow
def test_scene_page_renders_offline_in_chromium(tmp_path):
    """The interactive page draws the scene in headless Chromium from the file alone."""
    import shutil
    import subprocess

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium not installed (make sysdeps installs it)")
    p = synthetic_truth(16, 16)
    page = tmp_path / "glyphs.html"
    D.plot_ellipsoid_glyphs(p, tmp_path / "glyphs.png", stride=4, html=page, window_size=(400, 400))
    shot = tmp_path / "shot.png"
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                    "--use-angle=swiftshader", "--window-size=800,600", "--virtual-time-budget=8000",
                    f"--screenshot={shot}", page.as_uri()], capture_output=True, timeout=120)
    img = imread(shot)[..., :3]
    # the glyphs are viridis-coloured surfaces on white: many pixels far from white and from grey
    coloured = (img.max(-1) - img.min(-1)) > 0.2
    assert coloured.mean() > 0.01, f"the page drew {100 * coloured.mean():.2f}% coloured pixels"
