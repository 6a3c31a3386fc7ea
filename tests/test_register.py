"""Parallax: the physical height-field effect of the synthesis and its registration (pilefit.parallax)."""

import json

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from pilefit.btf import dome1_directions
from pilefit.btf.synth import synthesize_dataset, synthetic_params
from pilefit.btf.synth_height import height_map
from pilefit.btf.effects import resolve_effects
from pilefit.btf.synth_render import CLEAN_EFFECTS, DEFAULT_EFFECTS, parallax_offsets, render_btf_values
from pilefit.parallax import (RegistrationError, bilinear_taps, estimate_height, refine_view_shifts, register_block,
                              register_values, sample_bilinear, view_images, view_shifts)

DIRS = dome1_directions()
LIGHTS = DIRS[::10]  # 16 lights over all rings: fast; the views must be all 151 for the estimate


def test_view_shifts_follow_the_rows_down_convention():
    th = np.radians(45)
    t = view_shifts([[np.sin(th), 0, np.cos(th)], [0, np.sin(th), np.cos(th)], [0, 0, 1]])
    np.testing.assert_allclose(t, [[1, 0], [0, -1], [0, 0]], atol=1e-12)
    assert np.all(np.isfinite(view_shifts([[1, 0, 0]])))  # a view at the horizon: large, finite
    with pytest.raises(RegistrationError, match="views"):
        view_shifts([[0, 0]])


def test_bilinear_is_exact_on_a_linear_function_and_wraps():
    yy, xx = np.mgrid[0:7, 0:9].astype(float)
    img = 2 * xx - 3 * yy + 1
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 8, 50), rng.uniform(0, 6, 50)
    np.testing.assert_allclose(sample_bilinear(img, x, y), 2 * x - 3 * y + 1, atol=1e-12)
    idx, w = bilinear_taps([8.5], [0.0], 9, 7, "wrap")  # halfway between the last and first column
    assert sorted(idx[0][w[0] > 0].tolist()) == [0, 8] and np.allclose(w.sum(-1), 1)
    with pytest.raises(RegistrationError, match="mode"):
        bilinear_taps([0.0], [0.0], 3, 3, "mirror")


@pytest.mark.parametrize("mode", ["nearest", "wrap"])
def test_view_spread_is_the_variance_of_the_bilinear_lookups(mode):
    # the compiled plane-sweep cost against NumPy: bilinear taps, then numpy.var over the views
    from pilefit.parallax.estimate import _view_spread

    rng = np.random.default_rng(5)
    V, H, W = 7, 9, 11
    imgs = rng.normal(size=(V, H, W))
    t = rng.normal(scale=1.5, size=(V, 2))
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    for z in (-1.0, 0.0, 0.37, 2.5):
        idx, w = bilinear_taps(xx[None] - z * t[:, 0, None, None], yy[None] - z * t[:, 1, None, None], W, H, mode)
        vals = np.einsum("vhwk,vhwk->vhw", w, imgs.reshape(V, H * W)[np.arange(V)[:, None, None, None], idx])
        np.testing.assert_allclose(_view_spread(imgs, t, z, mode == "wrap"), vals.var(axis=0), rtol=1e-12,
                                   atol=1e-14)


def test_height_field_is_opt_in_and_checked():
    assert resolve_effects(None) == DEFAULT_EFFECTS  # the default dataset's effects: unchanged
    assert "height_field" not in resolve_effects({"height_field": None})
    eff = resolve_effects({"height_field": {"amplitude": 2}})
    assert eff["height_field"] == {"amplitude": 2.0, "seed": 0, "tilt": [0.0, 0.0]}
    for bad, msg in (({"amplitude": -1}, "amplitude"), ({"amp": 1}, "unknown keys"), (3, "mapping"),
                     ({"tilt": [0.1]}, "tilt"), ({"seed": -2}, "seed")):
        with pytest.raises(ValueError, match=msg):
            resolve_effects({"height_field": bad})
    h = height_map(32, 24, 2.0, seed=3)
    assert h.shape == (24, 32) and np.isclose(h.min(), 0.5) and np.isclose(h.max(), 2.0)
    assert np.abs(np.diff(h, axis=1)).mean() > np.abs(np.diff(h, axis=0)).mean()  # stripes across the columns
    np.testing.assert_array_equal(h, height_map(32, 24, 2.0, seed=3))


def test_flat_height_field_is_the_bilinear_shift_of_the_plain_render():
    """Oracle: a constant height c (tiny amplitude, ``parallax`` = c) is view v seeing x + c t_v, bilinearly."""
    p = synthetic_params(10, 8, "top_left", 1)
    eff = dict(CLEAN_EFFECTS, noise=0.0)
    plain, _ = render_btf_values(p, LIGHTS, DIRS, eff)
    zero, _ = render_btf_values(p, LIGHTS, DIRS, dict(eff, height_field={"amplitude": 1e-9}))
    np.testing.assert_allclose(zero, plain, rtol=0, atol=1e-6 * plain.max())
    c = 0.7
    shifted, _ = render_btf_values(p, LIGHTS, DIRS, dict(eff, parallax=c, height_field={"amplitude": 1e-9}))
    t = view_shifts(DIRS)
    yy, xx = np.mgrid[0:8, 0:10].astype(float)
    for v in (0, 40, 100, 150):
        ref = sample_bilinear(plain[:, :, v], xx + c * t[v, 0], yy + c * t[v, 1], mode="wrap")
        np.testing.assert_allclose(shifted[:, :, v], ref, rtol=0, atol=2e-4 * plain.max())
    # the noise is the same hash as the other effects: zero height with noise = the plain noisy render
    a, _ = render_btf_values(p, LIGHTS, DIRS, dict(CLEAN_EFFECTS, height_field={"amplitude": 1e-9}), seed=5)
    b, _ = render_btf_values(p, LIGHTS, DIRS, CLEAN_EFFECTS, seed=5)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-6 * b.max())


def test_height_field_region_is_a_crop_of_the_whole():
    p = synthetic_params(12, 10, "center_left", 0)
    eff = dict(DEFAULT_EFFECTS, height_field={"amplitude": 2.0, "seed": 1})
    full, ps = render_btf_values(p, LIGHTS, DIRS, eff, seed=2)
    part, pp = render_btf_values(p, LIGHTS, DIRS, eff, seed=2, region=(3, 2, 6, 5))
    np.testing.assert_array_equal(part, full[2:7, 3:9])
    np.testing.assert_array_equal(pp, ps[2:7, 3:9])
    assert np.all(np.isfinite(full))


@pytest.fixture(scope="module")
def parallax_case():
    """24 x 24 texels, realistic effects (lossless), height 0.5-2 texels plus the 0.5 plane offset."""
    p = synthetic_params(24, 24, "center_right", 0)
    eff = dict(DEFAULT_EFFECTS, compression=None, height_field={"amplitude": 2.0, "seed": 0})
    vals, _ = render_btf_values(p, LIGHTS, DIRS, eff, seed=0)
    return p, np.ascontiguousarray(vals), height_map(24, 24, 2.0, 0, offset=eff["parallax"])


def test_estimated_height_matches_the_truth(parallax_case):
    """The map beats what carries no height detail: the best constant and a 1.5-texel blur of the truth."""
    _, vals, truth = parallax_case
    est = estimate_height(view_images(vals), DIRS, mode="wrap")
    err = np.abs(est["height"] - truth)
    const = np.median(np.abs(truth - np.median(truth)))  # 0.274: the best constant map
    blur = np.median(np.abs(gaussian_filter(truth, 1.5, mode="wrap") - truth))  # 0.219
    # measured 0.143 / 0.331 (texels; heights span 1.0-2.5, standard deviation 0.34)
    assert np.median(err) < min(0.16, 0.6 * const, 0.75 * blur), (np.median(err), const, blur)
    assert np.percentile(err, 90) < 0.4, np.percentile(err, 90)
    # inside the search range for the right reason: no texel sits on a bound (-1, 5)
    assert truth.min() - 0.3 < est["height"].min() and est["height"].max() < truth.max() + 0.5
    # the confidence ranks the texels: the confident half is the more accurate one
    c = est["confidence"]
    assert np.all((c >= 0) & (c <= 1)) and np.median(err[c >= np.median(c)]) < np.median(err[c < np.median(c)])
    assert 0 <= est["hidden"] < 0.05 and "not voting" in est["note"]
    assert abs(est["offset"] - truth.mean()) < 0.1
    assert np.abs(est["tilt"]).max() < 0.02 and not est["flat"]
    # continuous shifts h t_v: the height field is kept and the per-view refinement finds nothing to add
    r = est["refinement"]
    assert est["model"] == "height" and not r["whole"] and r["whole_share"] < 0.1 and r["refined"] == 151
    assert not r["applied"] and r["median_gain"] < 0.005 and np.all(est["view_offset"] == 0)
    yy, xx = np.mgrid[0:24, 0:24] - 11.5
    plane = est["offset"] + est["tilt"][0] * xx + est["tilt"][1] * yy
    np.testing.assert_allclose(est["height"] - est["relative"], plane, atol=1e-9)
    # a tilted rectification plane is recovered as the plane's tilt
    p = synthetic_params(24, 24, "center_right", 0)
    eff = dict(CLEAN_EFFECTS, height_field={"amplitude": 1.0, "seed": 0, "tilt": [0.04, -0.03]})
    v2, _ = render_btf_values(p, LIGHTS, DIRS, eff)
    e2 = estimate_height(view_images(v2), DIRS, mode="nearest")
    np.testing.assert_allclose(e2["tilt"], [0.04, -0.03], atol=0.01)


def test_no_parallax_keeps_the_data_as_they_are():
    """Model selection: on clean data without parallax the height is 0 and the values are untouched."""
    p = synthetic_params(24, 24, "center_right", 0)
    vals, _ = render_btf_values(p, LIGHTS, DIRS, CLEAN_EFFECTS)
    reg, est = register_values(vals, DIRS, mode="wrap")
    assert np.all(est["height"] == 0) and est["note"].startswith("no parallax") and est["gain"] < 0.3
    assert est["model"] == "none" and np.all(est["view_offset"] == 0)
    np.testing.assert_array_equal(reg, vals)


def test_rounded_parallax_is_recovered_to_the_whole_texel():
    """The default data's parallax (view v shifted by round(0.5 t_v) whole texels): every view's
    shift is found exactly, and the registered values are the render without parallax."""
    p = synthetic_params(24, 24, "center_right", 0)
    off = parallax_offsets(DIRS, 0.5).astype(float)
    eff = dict(DEFAULT_EFFECTS, compression=None)
    vals, _ = render_btf_values(p, LIGHTS, DIRS, eff, seed=0)
    est = estimate_height(view_images(vals), DIRS, mode="wrap")
    assert est["model"] == "whole-texel" and est["refinement"]["whole"], est["note"]
    assert np.all(est["height"] == est["offset"]) and np.all(est["relative"] == 0)
    np.testing.assert_allclose(est["offset"] * view_shifts(DIRS) + est["view_offset"], off, atol=1e-9)
    # oracle: noiseless data shifted by whole texels come back bit for bit
    eff0 = dict(eff, noise=0.0, noise_floor=0.0)
    shifted, _ = render_btf_values(p, LIGHTS, DIRS, eff0)
    plain, _ = render_btf_values(p, LIGHTS, DIRS, dict(eff0, parallax=0.0))
    reg, est0 = register_values(shifted, DIRS, mode="wrap")
    assert est0["model"] == "whole-texel"
    np.testing.assert_array_equal(reg, plain)
    # without the refinement (view_search=0) the continuous model blends neighbours: far from it
    reg1, _ = register_values(shifted, DIRS, mode="wrap", view_search=0.0)
    assert np.abs(reg1 - plain).max() > 0.1 * plain.max()


def test_register_block_view_offset_copies_whole_texels_and_blends_fractions():
    rng = np.random.default_rng(1)
    vals = rng.random((6, 7, 3, 2, 1)).astype(np.float32)
    views = DIRS[[0, 60, 140]]
    h = np.full((6, 7), 0.3)
    t = view_shifts(views)
    e = np.array([[0.0, 0.0], [2.0, -1.0], [0.25, 0.5]]) - 0.3 * t  # total shifts (0, 0), (2, -1), (0.25, 0.5)
    reg = register_block(vals, views, h, mode="wrap", view_offset=e)
    np.testing.assert_array_equal(reg[:, :, 0], vals[:, :, 0])
    np.testing.assert_array_equal(reg[:, :, 1], np.roll(vals[:, :, 1], (-1, 2), axis=(0, 1)))
    yy, xx = np.mgrid[0:6, 0:7].astype(float)
    ref = sample_bilinear(vals[:, :, 2], xx - 0.25, yy - 0.5, mode="wrap")
    np.testing.assert_allclose(reg[:, :, 2], ref, rtol=0, atol=1e-6)
    with pytest.raises(RegistrationError, match="view_offset"):
        register_block(vals, views, h, view_offset=np.zeros((2, 2)))
    with pytest.raises(RegistrationError, match="view_search"):
        estimate_height(np.ones((151, 4, 4)), DIRS, view_search=-1)
    with pytest.raises(RegistrationError, match="search"):
        refine_view_shifts(np.ones((3, 4, 4)), views, np.zeros((4, 4)), 0.0, search=0)


def test_flat_or_broken_images_give_zero_height_and_say_so():
    flat = np.ones((151, 6, 5))
    est = estimate_height(flat, DIRS)
    assert est["flat"] and "height set to 0" in est["note"]
    assert np.all(est["height"] == 0) and np.all(np.isfinite(est["confidence"]))
    noisy = np.random.default_rng(0).standard_normal((151, 6, 5))
    noisy[3, 2, 2] = np.nan
    noisy[7] = np.inf
    est = estimate_height(noisy, DIRS)
    assert all(np.all(np.isfinite(est[k])) for k in ("height", "relative", "confidence", "tilt"))
    vals = np.full((4, 4, 151, 2, 3), 0.25, np.float32)
    reg, est = register_values(vals, DIRS)
    assert est["flat"] and np.array_equal(reg, vals)
    with pytest.raises(RegistrationError, match="10 view images but 151 view directions"):
        estimate_height(flat[:10], DIRS)
    with pytest.raises(RegistrationError, match="height map"):
        register_block(vals, DIRS, np.full((4, 4), np.nan))


def test_register_block_inverts_the_rectification():
    """An analytic pattern rectified at a known varying height comes back to texel accuracy."""
    H = W = 32
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    f = lambda x, y: np.sin(2 * np.pi * x / 16) + np.cos(2 * np.pi * y / 16)  # noqa: E731
    h = 1.0 + 0.5 * np.sin(2 * np.pi * xx / W)
    views = DIRS[::7]
    t = view_shifts(views)
    # the rectified image of view v at x shows X = x + h(X) t_v: invert per texel by fixed point
    vals = np.empty((H, W, len(views), 1, 1), np.float32)
    for v in range(len(views)):
        X, Y = xx.copy(), yy.copy()
        for _ in range(60):
            hh = sample_bilinear(h, X, Y, "wrap")
            X, Y = xx + hh * t[v, 0], yy + hh * t[v, 1]
        vals[:, :, v, 0, 0] = f(X, Y)
    tan = np.hypot(t[:, 0], t[:, 1])
    ok = tan * 0.5 * 2 * np.pi / W < 0.5  # where the fixed point converges (slope x tan < 1)
    reg = register_block(vals, views, h, mode="wrap")[:, :, ok, 0, 0]
    err = np.abs(reg - f(xx, yy)[:, :, None])  # the bilinear interpolation error of f composed with the warp
    assert err.max() < 0.08 and np.median(err) < 0.02, (err.max(), np.median(err))
    assert np.abs(vals[:, :, ok, 0, 0] - f(xx, yy)[:, :, None]).max() > 0.5  # unregistered: far off


def test_synthesize_dataset_writes_the_true_height(tmp_path):
    from pilefit.textures import read_texture

    eff = dict(CLEAN_EFFECTS, parallax=0.25, height_field={"amplitude": 1.5, "seed": 4})
    res = synthesize_dataset(tmp_path, width=5, height=4, states=["top_left"], seed=0, effects=eff,
                             directions=DIRS[::5])
    t = read_texture(res["states"]["top_left"]["truth"])
    np.testing.assert_allclose(t["height"], height_map(5, 4, 1.5, 4, offset=0.25), rtol=1e-6)
    meta = json.loads((tmp_path / "dataset.json").read_text())
    assert meta["effects"]["height_field"] == {"amplitude": 1.5, "seed": 4, "tilt": [0.0, 0.0]}


def test_cli_synth_height_field(tmp_path):
    from pilefit.cli import main

    assert main(["synth", str(tmp_path / "a"), "--width", "3", "--height", "2", "--states", "top_left",
                 "--clean", "--height-field", "2"]) == 0
    meta = json.loads((tmp_path / "a" / "dataset.json").read_text())
    assert meta["effects"]["height_field"]["amplitude"] == 2.0
    assert main(["synth", str(tmp_path / "b"), "--width", "3", "--height", "2", "--height-field", "0"]) == 2
    assert not (tmp_path / "b" / "dataset.json").exists()


@pytest.mark.slow
def test_fit_after_registration_is_better(tmp_path, parallax_case):  # 16 x 16 texels
    """The fit (fast preset) of the registered block beats the fit of the data as measured."""
    from pilefit.btf import read_btf, write_btf
    from pilefit.diagnostics import parameter_errors
    from pilefit.fit import fit_block
    from pilefit.fit.options import resolve_options

    p = {k: v[:16, :16] for k, v in parallax_case[0].items()}
    # every light: the fit needs the pairs (the fixture's 16 lights are enough for the estimate only)
    eff = dict(CLEAN_EFFECTS, height_field={"amplitude": 2.0, "seed": 0})
    vals, _ = render_btf_values(p, DIRS, DIRS, eff, seed=0)
    vals = np.ascontiguousarray(vals)
    reg, est = register_values(vals, DIRS, mode="wrap")
    opts = resolve_options("fast", {"threads": 1})
    out = {}
    for name, v in (("raw", vals), ("registered", reg)):
        write_btf(tmp_path / f"{name}.btf", v, DIRS, DIRS, n_components=None)
        fit = fit_block(read_btf(tmp_path / f"{name}.btf"), 0, 0, 16, 16, opts)
        e = parameter_errors(fit, p)
        out[name] = (np.median(e["normal_deg"]), np.median(e["tangent_deg"]), np.median(fit["psnr"]))
    (n0, t0, p0), (n1, t1, p1) = out["raw"], out["registered"]
    assert n1 < 0.6 * n0 and t1 < 0.6 * t0 and p1 > p0 + 3, out


def test_register_btf_file_recovers_whole_texel_shifts_from_the_file(tmp_path):
    """The pipeline stage on the default effects (clamped borders, block by block): exact shifts."""
    from pilefit.btf import read_btf
    from pilefit.parallax import register_btf_file
    from pilefit.textures import read_texture

    dirs = DIRS[::2]
    res = synthesize_dataset(tmp_path / "d", width=16, height=16, states=["center_right"], seed=0,
                             effects=dict(DEFAULT_EFFECTS, compression=None), directions=dirs)
    src = read_btf(res["states"]["center_right"]["btf"])
    out = register_btf_file(src, tmp_path / "r.btf", tmp_path / "h.exr", block=8)
    assert out["model"] == "whole-texel", out["note"]
    hm = read_texture(tmp_path / "h.exr", require=("height",))
    assert hm["_attributes"]["pilefit.register.model"] == "whole-texel"
    # the synthesis's shifts, from its float64 directions (the file's float32 ones round a tie at
    # 0.5 tan = -0.5 the other way)
    off = parallax_offsets(dirs, 0.5)
    total = hm["height"][0, 0] * view_shifts(src.views) + out["view_offset"]
    np.testing.assert_allclose(total, off, atol=1e-6)
    # interior texels (no clamped lookup) are the source's values copied from the shifted texel
    reg = read_btf(tmp_path / "r.btf").block(0, 0, 16, 16)
    vals = src.block(0, 0, 16, 16)
    for v in (0, 50, 70):  # shifts (0, 0), (1, 1), (-2, 0)
        dx, dy = off[v]
        assert v == 0 or (dx, dy) != (0, 0)
        np.testing.assert_allclose(reg[4:12, 4:12, v], vals[4 - dy:12 - dy, 4 - dx:12 - dx, v], rtol=1e-5, atol=1e-7)


@pytest.mark.slow
def test_fit_after_whole_texel_registration_reaches_the_no_parallax_floor(tmp_path):  # 16 x 16 texels
    """Default effects (rounded parallax): the fit of the registered data is the fit without parallax."""
    from pilefit.btf import read_btf, write_btf
    from pilefit.diagnostics import parameter_errors
    from pilefit.fit import fit_block
    from pilefit.fit.options import resolve_options

    p = synthetic_params(16, 16, "center_right", 0)
    vals, _ = render_btf_values(p, DIRS, DIRS, DEFAULT_EFFECTS, seed=0)
    nop, _ = render_btf_values(p, DIRS, DIRS, dict(DEFAULT_EFFECTS, parallax=0.0), seed=0)
    reg, est = register_values(np.ascontiguousarray(vals), DIRS, mode="wrap")
    assert est["model"] == "whole-texel"
    opts = resolve_options("fast", {"threads": 1})
    out = {}
    for name, v in (("raw", vals), ("registered", reg), ("no parallax", nop)):
        write_btf(tmp_path / f"{name}.btf", np.ascontiguousarray(v), DIRS, DIRS, n_components=None)
        fit = fit_block(read_btf(tmp_path / f"{name}.btf"), 0, 0, 16, 16, opts)
        e = parameter_errors(fit, p)
        out[name] = (np.median(e["normal_deg"]), np.median(e["tangent_deg"]))
    (n0, t0), (n1, t1), (nf, tf) = out["raw"], out["registered"], out["no parallax"]
    assert n0 > 5 and t0 > 5 and n1 < 2 and t1 < 3 and abs(n1 - nf) < 0.3 and abs(t1 - tf) < 0.3, out


def test_register_btf_file_blocks_equal_the_whole(tmp_path):
    """The pipeline stage: block-by-block registration with halos = the whole image at once."""
    from pilefit.btf import read_btf
    from pilefit.parallax import register_btf_file
    from pilefit.textures import read_texture

    eff = dict(CLEAN_EFFECTS, height_field={"amplitude": 2.0, "seed": 0})
    res = synthesize_dataset(tmp_path / "d", width=14, height=11, states=["top_left"], seed=0, effects=eff,
                             directions=DIRS[::2])
    src = read_btf(res["states"]["top_left"]["btf"])
    out = register_btf_file(src, tmp_path / "r.btf", tmp_path / "h.exr", block=5)
    hm = read_texture(tmp_path / "h.exr", require=("height",))
    assert hm["height"].shape == (11, 14) and np.all(np.isfinite(hm["height"]))
    attrs = hm["_attributes"]
    assert out["halo"] >= 1 and "pilefit.register.offset" in attrs and attrs["pilefit.register.model"] == out["model"]
    voff = np.array([float(a) for a in attrs["pilefit.register.view_offsets"].split()]).reshape(-1, 2)
    np.testing.assert_allclose(voff, out["view_offset"], atol=1e-8)
    whole = register_block(src.block(0, 0, 14, 11), src.views, hm["height"], mode="nearest", view_offset=voff)
    reg = read_btf(tmp_path / "r.btf")
    assert reg.components == src.components  # lossless in, lossless out
    np.testing.assert_allclose(reg.block(0, 0, 14, 11), whole, rtol=0, atol=1e-5 * np.abs(whole).max())


def test_second_pass_pieces_mask_views_and_regularise():
    """The masked cost is the variance over the seen views; the prior fills unconfident texels within range."""
    from pilefit.parallax.estimate import cost_confidence, cost_volume, smooth_heights, subtexel_minimum

    rng = np.random.default_rng(0)
    imgs = rng.standard_normal((5, 6, 7))
    t = rng.uniform(-1, 1, (5, 2))
    zs = np.array([0.0, 0.4])
    seen = np.ones((42, 5), bool)
    np.testing.assert_allclose(cost_volume(imgs, t, zs, 0.0, True, seen), cost_volume(imgs, t, zs, 0.0, True))
    seen[:, 0] = False  # view 0 hidden everywhere: the same as leaving it out
    np.testing.assert_allclose(cost_volume(imgs, t, zs, 0.0, True, seen), cost_volume(imgs[1:], t[1:], zs, 0.0, True))
    # a parabola's minimum is found between the steps; a minimum on a bound has confidence 0
    zs = np.linspace(0, 2, 11)
    cost = (zs[:, None, None] - np.array([[0.73, 0.0]])[None]) ** 2 + 0.1
    z, k = subtexel_minimum(cost, zs)
    np.testing.assert_allclose(z[0, 0], 0.73, atol=1e-9)
    conf = cost_confidence(cost, k)
    assert conf[0, 0] > 0.5 and conf[0, 1] == 0
    z = np.array([[1.0, 2.0, 5.0], [1.5, 1.0, 2.0]])
    w = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    h = smooth_heights(z, w, 0.2, False)
    # within the data's range; the weightless texel (a bound value 5) is the mean of its neighbours
    assert np.all((h >= 1.0) & (h <= 2.0)) and abs(h[0, 2] - 0.5 * (h[0, 1] + h[1, 2])) < 1e-6
    np.testing.assert_array_equal(smooth_heights(z, w, 0.0, False), z)
    with pytest.raises(RegistrationError, match="smoothness"):
        estimate_height(np.ones((151, 4, 4)), DIRS, smoothness=-1)
