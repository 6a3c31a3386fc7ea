"""Seamless tiling (``pilefit.tiling``, ``pilefit tile``): histograms kept, no period, states in register."""

import numpy as np
import pytest

from cli_support import one_line_error
from pilefit.cli import main
from pilefit.model import luminance
from pilefit.testing import random_texture
from pilefit.textures import read_texture, write_texture
from pilefit.tiling import degaussianize, gaussianize, period_correlation, tile_texture, triangle_grid


def test_triangle_grid_weights_are_barycentric():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-50, 50, 2000), rng.uniform(-50, 50, 2000)
    verts, w = triangle_grid(x, y, 7.0)
    assert np.all(w >= 0) and np.allclose(w.sum(-1), 1.0)
    # the weights interpolate the vertices' positions (barycentric): sum w_i p_i = p
    a, b = verts[..., 0].astype(float), verts[..., 1].astype(float)
    px = 7.0 * (a + 0.5 * b)  # the lattice back in the plane (equilateral triangles of side 7)
    py = 7.0 * (np.sqrt(3.0) / 2.0) * b
    np.testing.assert_allclose(np.sum(w * px, -1), x, atol=1e-9)
    np.testing.assert_allclose(np.sum(w * py, -1), y, atol=1e-9)


def test_gaussianize_round_trip():
    rng = np.random.default_rng(1)
    v = np.stack([rng.lognormal(0, 1, 500), rng.uniform(0, 1, 500)], -1)
    valid = rng.uniform(size=500) > 0.1
    g, table = gaussianize(v, valid)
    assert abs(np.mean(g[valid])) < 0.05 and abs(np.std(g[valid]) - 1) < 0.05
    np.testing.assert_allclose(degaussianize(g[valid], table), v[valid], rtol=1e-9)


@pytest.fixture(scope="module")
def tex():
    return random_texture(32, 32, seed=4)


def test_tiled_texture_keeps_histograms_and_has_no_period(tex):
    out = tile_texture(tex, (96, 96), seed=3)
    assert out["_invalid"] == 0 and out["kd"].shape == (96, 96, 3) and out["basis"].shape == (96, 96, 4)
    for key in ("kd", "ks"):  # per channel, the quantiles of the input (histogram-preserving blending)
        a, b = np.asarray(tex[key]).reshape(-1, 3), out[key].reshape(-1, 3)
        for c in range(3):
            qa, qb = np.percentile(a[:, c], [10, 25, 50, 75, 90]), np.percentile(b[:, c], [10, 25, 50, 75, 90])
            np.testing.assert_allclose(qb, qa, atol=0.06 * (qa[-1] - qa[0]), err_msg=f"{key}[{c}]")
    L = np.log(luminance(out["ks"]))
    plain = np.log(luminance(np.tile(np.asarray(tex["ks"]), (3, 3, 1))))
    assert period_correlation(plain, (32, 0)) > 0.999 and period_correlation(plain, (0, 32)) > 0.999
    assert abs(period_correlation(L, (32, 0))) < 0.15 and abs(period_correlation(L, (0, 32))) < 0.15
    # a linear blend of the same reads would lose contrast; the histogram-preserving one does not
    assert np.std(L) > 0.9 * np.std(np.log(luminance(np.asarray(tex["ks"]))))
    n = quat_n(out["basis"])
    assert np.all(n[..., 2] >= 0) and np.all(out["sigma"][..., 0] <= out["sigma"][..., 1] + 1e-6)


def quat_n(q):
    from pilefit.rotations import quat_to_matrix

    return quat_to_matrix(np.asarray(q, np.float64))[..., :, 2]


def test_same_seed_same_offsets_for_every_state(tex):
    other = random_texture(32, 32, seed=9)
    mark = np.arange(32 * 32, dtype=np.float32).reshape(32, 32)  # which input texel dominates
    a = tile_texture(dict(tex, psnr=mark), (40, 50), seed=5)
    b = tile_texture(dict(other, psnr=mark), (40, 50), seed=5)
    np.testing.assert_array_equal(a["psnr"], b["psnr"])  # the same texel of each state, so they brush together
    c = tile_texture(dict(tex, psnr=mark), (40, 50), seed=6)
    assert not np.array_equal(a["psnr"], c["psnr"])
    again = tile_texture(dict(tex, psnr=mark), (40, 50), seed=5)
    for k in ("kd", "ks", "basis", "sigma"):
        np.testing.assert_array_equal(a[k], again[k])
    # a texel's result does not depend on the output's size
    big = tile_texture(dict(tex, psnr=mark), (60, 70), seed=5)
    for k in ("kd", "basis", "sigma", "psnr"):
        np.testing.assert_array_equal(big[k][:40, :50], a[k])


def test_invalid_texels_take_no_part_and_bad_input_is_refused(tex):
    p = dict(tex, valid=np.ones((32, 32), np.float32))
    p["valid"][:, :16] = 0  # the left half invalid, its values marked
    p["kd"] = np.asarray(p["kd"]).copy()
    p["kd"][:, :16] = 7.0
    out = tile_texture(p, (64, 64), seed=1)
    assert out["kd"].max() < 7.0  # no invalid value read
    bad = out["valid"] == 0
    assert out["_invalid"] == int(bad.sum()) and np.all(out["kd"][bad] == 0) and np.all(out["ks"][bad] == 0)
    with pytest.raises(ValueError, match="at least 2 x 2"):
        tile_texture({k: np.asarray(v)[:1] for k, v in tex.items()}, (8, 8))
    with pytest.raises(ValueError, match="no valid texel"):
        tile_texture(dict(tex, valid=np.zeros((32, 32))), (8, 8))


def test_tile_command_writes_every_state_or_none(tmp_path, tex, capsys):
    a, b = tmp_path / "top_left.exr", tmp_path / "bottom_right.exr"
    write_texture(a, tex)
    write_texture(b, random_texture(32, 32, seed=9))
    out = tmp_path / "tiled"
    assert main(["tile", str(a), str(b), "-o", str(out), "--size", "48", "40", "--seed", "2"]) == 0
    assert "48 x 40 texels" in capsys.readouterr().out
    back = read_texture(out / "top_left.exr")
    assert back["kd"].shape == (40, 48, 3) and back["_attributes"]["pilefit.bases"].startswith("canonical")
    assert (out / "bottom_right.exr").is_file()
    for argv, words in ((["--size", "0", "5"], "--size 0 5"), (["--size", "8", "8", "--tile", "1"], "--tile 1")):
        assert main(["tile", str(a), "-o", str(tmp_path / "x"), *argv]) == 2
        assert words in one_line_error(capsys, "tile")
        assert not (tmp_path / "x").exists()
    assert main(["tile", str(a), "-o", str(tmp_path), "--size", "8", "8"]) == 2  # would overwrite its input
    assert "refusing to overwrite" in one_line_error(capsys, "tile")
