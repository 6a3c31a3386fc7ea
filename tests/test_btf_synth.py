"""Synthetic brushed fabric: exactness of clean data, the effects, the dataset, real fits through the files."""

import json

import numpy as np
import pytest

from pilefit.btf import dome1_directions, read_btf, write_btf
from pilefit.btf.synth import (CLEAN_EFFECTS, DEFAULT_EFFECTS, fits_to_params, parallax_offsets,
                               render_btf_values, synthesize_dataset, synthetic_params, write_rendered_btf)
from pilefit.model import eval_brdf, luminance, quat_to_matrix
from pilefit.states import STATES, brushing_direction


def eq5_values(params, lights, views):
    """eq. 5 (NumPy reference, pilefit.model) times cos_i, (H, W, V, L, 3) float64."""
    ex = lambda k: np.asarray(params[k], np.float64)[:, :, None, None]  # noqa: E731
    f = eval_brdf(lights[None, None, None], views[None, None, :, None], ex("basis"), ex("sigma"),
                  ex("ks"), ex("kd"))
    return f * lights[:, 2][None, None, None, :, None]


@pytest.fixture(scope="module")
def dirs():
    return dome1_directions()[::3]  # 51 directions: fast, all rings


def test_params_are_realistic_and_lean_against_brushing():
    for state in ("top_left", "bottom_right", "center_right"):
        p = synthetic_params(48, 48, state, seed=1)
        sx, sy = p["sigma"][..., 0], p["sigma"][..., 1]
        assert np.all(sx <= sy)
        assert 0.3 < np.median(sx) < 0.5 and 0.45 < np.median(sy) < 0.8
        assert 0.005 < np.median(luminance(p["kd"])) < 0.02
        assert 0.18 < np.median(luminance(p["ks"])) < 0.35
        # one chromaticity shared by kd and ks
        np.testing.assert_allclose(p["kd"] / luminance(p["kd"])[..., None],
                                   p["ks"] / luminance(p["ks"])[..., None], rtol=1e-4)
        R = quat_to_matrix(p["basis"].astype(np.float64))
        n, t = R[..., :, 2], R[..., :, 0]
        tilt = np.degrees(np.arccos(np.median(n[..., 2])))
        assert 8 < np.degrees(np.median(np.arccos(n[..., 2]))) < 16, tilt
        lean = np.mean(n[..., :2].reshape(-1, 2), axis=0)
        assert lean @ brushing_direction(state) < -0.1  # against the named direction
        assert np.median(np.abs(t[..., 1])) > 0.85  # tangents mostly along y
        # spatial correlation of about a texel, as in the real fits
        a = np.log(sx) - np.log(sx).mean()
        ac1 = np.mean(a[:, 1:] * a[:, :-1]) / a.var()
        ac4 = np.mean(a[:, 4:] * a[:, :-4]) / a.var()
        assert 0.2 < ac1 < 0.8 and abs(ac4) < 0.2
    # the fabric is shared between states, the lean is not
    a, b = synthetic_params(16, 16, "top_left", 3), synthetic_params(16, 16, "bottom_right", 3)
    assert np.corrcoef(np.log(luminance(a["kd"])).ravel(), np.log(luminance(b["kd"])).ravel())[0, 1] > 0.8


def test_clean_data_is_the_model_plus_noise(dirs):
    p = synthetic_params(6, 5, "top_center", seed=2)
    ref = eq5_values(p, dirs, dirs)
    v0, psnr0 = render_btf_values(p, dirs, dirs, effects={})
    np.testing.assert_allclose(v0, ref, rtol=2e-6, atol=1e-9)  # float32 storage of eq. 5
    assert np.all(np.isinf(psnr0))
    v, psnr = render_btf_values(p, dirs, dirs, effects=dict(CLEAN_EFFECTS), seed=4)
    r = (v / np.where(ref > 0, ref, np.nan) - 1)[ref > 1e-6]
    assert abs(np.mean(r)) < 5e-4 and abs(np.std(r) - 0.01) < 5e-4
    z = r / 0.01  # Gaussian: 4.55 % beyond 2 sigma, kurtosis 3
    assert 0.040 < np.mean(np.abs(z) > 2) < 0.051 and abs(np.mean(z ** 4) - 3) < 0.15
    assert np.all(v[ref == 0] == 0)  # relative noise only: zeros stay zeros
    assert np.all(np.isfinite(psnr)) and 30 < np.median(psnr) < 60
    # reproducible and independent of the region rendered
    v2, _ = render_btf_values(p, dirs, dirs, effects=dict(CLEAN_EFFECTS), seed=4, region=(2, 1, 3, 2))
    np.testing.assert_array_equal(v2, v[1:3, 2:5])
    v3, _ = render_btf_values(p, dirs, dirs, effects=dict(CLEAN_EFFECTS), seed=5)
    assert not np.array_equal(v3, v)
    # cosine-divided output is f
    f, _ = render_btf_values(p, dirs, dirs, effects={}, cosine_divided=True)
    np.testing.assert_allclose(f * dirs[:, 2][None, None, None, :, None], v0, rtol=2e-6, atol=1e-9)


def test_each_effect_is_switchable_and_physical(dirs):
    p = synthetic_params(8, 8, "center_left", seed=3)
    base, _ = render_btf_values(p, dirs, dirs, effects={})
    cos_i = dirs[:, 2]
    # shadowing: a factor g(cos_i) g(cos_o) < 1, close to 1 at the normal, smallest at grazing
    sh, _ = render_btf_values(p, dirs, dirs, effects=dict(shadowing=0.5))
    ratio = sh / np.where(base > 0, base, 1)
    g = lambda mu: 1 - 0.5 * np.exp(-mu / 0.15)  # noqa: E731
    np.testing.assert_allclose(ratio[base > 1e-6],
                               np.broadcast_to((g(dirs[:, 2])[:, None] * g(cos_i)[None, :])[None, None, :, :, None],
                                               base.shape)[base > 1e-6], rtol=1e-5)
    # interreflection: adds a smooth positive term, proportional to ks
    ir, _ = render_btf_values(p, dirs, dirs, effects=dict(interreflection=0.1))
    extra = ir - base
    assert np.all(extra >= -1e-7) and extra.max() > 0
    lobe = (1 + dirs @ dirs.T) / (2 * np.pi)  # (V, L)
    expect = 0.1 * p["ks"][:, :, None, None, :] * lobe[None, None, :, :, None] * cos_i[None, None, None, :, None]
    np.testing.assert_allclose(extra, expect, rtol=1e-4, atol=1e-7)
    # second lobe: eq. 5 with the lobe2 term of pilefit.terms (params.predict), truth and PSNR of eq. 5
    from pilefit.params import predict

    sl, psnr_sl = render_btf_values(p, dirs, dirs, effects=dict(second_lobe=0.4))
    H, W = p["kd"].shape[:2]
    flat = {k: np.asarray(v, np.float64).reshape(H * W, -1) for k, v in p.items() if k in ("kd", "ks", "basis", "sigma")}
    V, L = len(dirs), len(dirs)
    wi = np.broadcast_to(np.tile(dirs, (V, 1)), (H * W, V * L, 3))  # pair (v, l): light l
    wo = np.broadcast_to(np.repeat(dirs, L, axis=0), (H * W, V * L, 3))
    ref = predict(wi, wo, dict(flat, lobe2=np.full(H * W, 0.4))).reshape(H, W, V, L, -1)
    np.testing.assert_allclose(sl, ref, rtol=1e-5, atol=1e-8)
    assert not np.allclose(sl, base, rtol=1e-3) and np.all(np.isfinite(psnr_sl)) and np.all(psnr_sl < 60)
    with pytest.raises(ValueError, match="second_lobe"):
        render_btf_values(p, dirs, dirs, effects=dict(second_lobe=1.5))
    # parallax: grazing views see a displaced texel, the normal view does not
    off = parallax_offsets(dirs, 1.0)
    assert np.all(off[0] == 0) and np.abs(off).max() >= 3
    px, _ = render_btf_values(p, dirs, dirs, effects=dict(parallax=1.0))
    for v in (0, len(dirs) - 1):
        dx, dy = off[v]
        shifted = np.roll(base[:, :, v], shift=(-dy, -dx), axis=(0, 1))
        np.testing.assert_allclose(px[:, :, v], shifted, rtol=1e-6)
    # noise floor: additive, also where the model is 0
    fl, _ = render_btf_values(p, dirs, dirs, effects=dict(noise_floor=1e-3))
    assert 0.8e-3 < np.std(fl - base) < 1.2e-3
    with pytest.raises(ValueError, match="unknown effects"):
        render_btf_values(p, dirs, dirs, effects=dict(blur=1))
    with pytest.raises(ValueError, match="shadowing"):
        render_btf_values(p, dirs, dirs, effects=dict(shadowing=2))


def test_synthesize_dataset_small(tmp_path, dirs):
    from pilefit.textures import read_texture

    res = synthesize_dataset(tmp_path / "ds", width=8, height=6, states=["top_left", "bottom_right"],
                             seed=1, effects=dict(DEFAULT_EFFECTS, compression=12), directions=dirs)
    assert set(res["states"]) == {"top_left", "bottom_right"}
    summary = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert summary["effects"]["compression"] == 12
    for state, rec in res["states"].items():
        b = read_btf(rec["btf"])
        assert (b.width, b.height, b.components) == (8, 6, [12, 12, 12])
        truth = read_texture(rec["truth"])
        p = synthetic_params(8, 6, state, seed=1)
        for k in ("kd", "ks", "basis", "sigma"):
            np.testing.assert_allclose(truth[k], p[k], rtol=1e-6)
        assert truth["psnr"].shape == (6, 8) and 15 < np.median(truth["psnr"]) < 50
        # the file holds (a compressed version of) the rendered values
        vals, _ = render_btf_values(p, dirs, dirs, effects=DEFAULT_EFFECTS, seed=1 * 16 + STATES.index(state))
        got = b.block(0, 0, 8, 6)
        for c in range(3):  # the writer's truncation is near the Eckart-Young optimum for K = 12
            B = vals[..., c].reshape(48, -1).astype(np.float64)
            lam = np.sort(np.linalg.eigvalsh(B @ B.T))[::-1]  # squared singular values
            optimum = np.sqrt(np.sum(np.clip(lam[12:], 0, None)))
            assert np.linalg.norm(got[..., c].reshape(48, -1) - B) <= 1.1 * optimum


def test_cli_synth(tmp_path):
    from pilefit.cli import main

    rc = main(["synth", str(tmp_path / "c"), "--width", "4", "--height", "3", "--states", "top_left",
               "--clean", "--compression", "none"])
    assert rc == 0
    b = read_btf(tmp_path / "c" / "top_left.btf")
    assert (b.width, b.height, len(b.lights)) == (4, 3, 151)
    assert b.components == [12, 12, 12]  # lossless: full rank = number of texels
    assert (tmp_path / "c" / "truth" / "top_left.exr").is_file()
    # defaults: every effect, K = 64 (capped by the 6 texels: full rank)
    assert main(["synth", str(tmp_path / "d"), "--width", "3", "--height", "2", "--states", "top_left"]) == 0
    meta = json.loads((tmp_path / "d" / "dataset.json").read_text())
    assert meta["effects"] == DEFAULT_EFFECTS


@pytest.mark.slow
def test_real_fits_through_writer_and_reader(tmp_path, alcantara_fits):
    """The real Alcantara fits, rendered with eq. 5 at the Dome 1 directions, written with
    K = 32 components and read back: the decoded values reproduce eq. 5 within the
    truncation error, which is at most 1.05 x the Eckart-Young optimum for K = 32 and, for
    this 16 x 16 crop, below 2 % relative RMSE; with K = full rank, to float precision."""
    params = fits_to_params(alcantara_fits["top_left"], crop=(60, 40, 16, 16))
    d = dome1_directions()
    vals, _ = render_btf_values(params, d, d, effects={})
    ref = eq5_values(params, d, d)
    np.testing.assert_allclose(vals, ref, rtol=2e-6, atol=1e-9)
    K = 32
    write_btf(tmp_path / "k.btf", vals, d, d, n_components=K, power_iterations=2)
    got = read_btf(tmp_path / "k.btf").block(0, 0, 16, 16)
    for c in range(3):
        B = vals[..., c].reshape(256, -1).astype(np.float64)
        lam = np.sort(np.linalg.eigvalsh(B @ B.T))[::-1]  # squared singular values
        optimum = np.sqrt(np.sum(np.clip(lam[K:], 0, None)))
        err = np.linalg.norm(got[..., c].reshape(256, -1) - ref[..., c].reshape(256, -1))
        assert err <= 1.05 * optimum + 1e-6 * np.linalg.norm(B)
        assert err / np.linalg.norm(B) < 0.02
    write_btf(tmp_path / "f.btf", vals, d, d, n_components=None)
    full = read_btf(tmp_path / "f.btf").block(0, 0, 16, 16)
    np.testing.assert_allclose(full, ref, rtol=1e-4, atol=1e-5 * ref.max())


def test_write_rendered_btf_in_memory_and_by_blocks(tmp_path, dirs):
    p = synthetic_params(10, 7, "bottom_left", seed=4)
    eff = dict(CLEAN_EFFECTS, parallax=0.5)
    a = write_rendered_btf(tmp_path / "a.btf", p, dirs, dirs, eff, seed=2, n_components=20)
    b = write_rendered_btf(tmp_path / "b.btf", p, dirs, dirs, eff, seed=2, n_components=20, max_bytes=0)
    np.testing.assert_allclose(b["psnr"], a["psnr"], rtol=1e-5)
    va = read_btf(tmp_path / "a.btf").block(0, 0, 10, 7)
    vb = read_btf(tmp_path / "b.btf").block(0, 0, 10, 7)
    np.testing.assert_allclose(vb, va, rtol=1e-3, atol=1e-4 * np.abs(va).max())
