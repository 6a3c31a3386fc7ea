"""Reading a BTF through its height map (pilefit.parallax.read) against resampling the decoded values."""

import numpy as np
import pytest

from pilefit.btf import dome1_directions, read_btf
from pilefit.btf.synth import synthesize_dataset
from pilefit.btf.synth_render import CLEAN_EFFECTS, DEFAULT_EFFECTS
from pilefit.parallax import registration_taps, view_shifts, whole_views
from pilefit.parallax import btf_view_images, register_block, view_images, write_height_map
from pilefit.parallax import RegisteredBTF, RegistrationError, open_fitted, read_height_map

DIRS = dome1_directions()


@pytest.fixture(scope="module")
def height_field_btf(tmp_path_factory):
    """A 13 x 10 state with a pile height field (fractional shifts), K = 32 (not lossless)."""
    d = tmp_path_factory.mktemp("hf")
    eff = dict(CLEAN_EFFECTS, height_field={"amplitude": 1.5, "seed": 1}, compression=32)
    res = synthesize_dataset(d / "data", width=13, height=10, states=["top_left"], seed=0, effects=eff,
                             directions=DIRS[::3])
    src = read_btf(res["states"]["top_left"]["btf"])
    est = write_height_map(src, d / "h.exr")
    return src, d / "h.exr", est


def test_view_means_equal_the_decoded_mean(height_field_btf):
    src = height_field_btf[0]
    np.testing.assert_allclose(btf_view_images(src), view_images(src.block(0, 0, src.width, src.height)),
                               rtol=1e-5, atol=1e-6 * np.abs(src.block(0, 0, 4, 4)).max())


def test_registered_reads_equal_resampling_the_decoded_state(height_field_btf):
    src, hpath, est = height_field_btf
    assert est["model"] == "height", est["note"]
    reg = open_fitted(src, hpath)
    assert isinstance(reg, RegisteredBTF) and not reg._whole.all()
    h, e, _ = read_height_map(hpath)
    whole = register_block(src.block(0, 0, 13, 10), src.views, h, mode="nearest", view_offset=e)
    tol = 1e-5 * np.abs(whole).max()
    np.testing.assert_allclose(reg.block(0, 0, 13, 10), whole, rtol=0, atol=tol)
    np.testing.assert_allclose(reg.block(3, 2, 5, 4), whole[2:6, 3:8], rtol=0, atol=tol)  # a block = its crop
    np.testing.assert_allclose(reg.image(17, 5), whole[:, :, 17, 5], rtol=0, atol=tol)
    # the pairs: the registered draw (rows, directions), the registered values at those rows
    L = len(src.lights)
    wi, wo, vals = reg.pairs(2, 3, 6, 5, n_pairs=200, seed=4)
    for r in range(5):
        for c in range(6):
            rows = reg.pair_indices(2 + c, 3 + r, 200, 4)
            np.testing.assert_array_equal(wi[r, c], src.lights[rows % L].astype(np.float32))
            np.testing.assert_array_equal(wo[r, c], src.views[rows // L].astype(np.float32))
            np.testing.assert_allclose(vals[r, c], whole[3 + r, 2 + c].reshape(-1, 3)[rows], rtol=0, atol=tol)
    hwi, _, hv = reg.holdout_pairs(2, 3, 6, 5, 200, 30, seed=4)
    rows = reg.holdout_indices(7, 7, 200, 30, 4)
    assert not set(rows) & set(reg.pair_indices(7, 7, 200, 4))  # disjoint from the fit pairs
    np.testing.assert_allclose(hv[4, 5], whole[7, 7].reshape(-1, 3)[rows], rtol=0, atol=tol)
    assert hwi.shape == (5, 6, 30, 3)


def test_border_texels_draw_from_the_views_inside_the_image(height_field_btf):
    """Clamped reads: a texel whose grazing views leave the image draws its pairs from the others."""
    src, hpath, _ = height_field_btf
    h, e, _ = read_height_map(hpath)
    reg = RegisteredBTF(src, h, e, hidden="keep")  # the border rule alone (hidden views: test_visibility)
    L = len(src.lights)
    n_border = 0
    for y in range(src.height):
        for x in range(src.width):
            inside = reg._views_inside([y * src.width + x])
            inside = None if inside is None else inside[0]
            rows = reg.pair_indices(x, y, 100, 3)
            if inside is None:  # every lookup inside: the source's draw, unchanged
                np.testing.assert_array_equal(rows, src.pair_indices(x, y, 100, 3))
                continue
            n_border += 1
            assert inside.any() and not inside.all()
            assert inside[rows // L].all()  # no pair from a view that leaves the image
            held = reg.holdout_indices(x, y, 100, 20, 3)
            assert inside[held // L].all() and not set(held) & set(rows)
    assert 0 < n_border < src.width * src.height
    # a block's draw is the texels' own draws, whichever texels share the block
    fit, held = reg.draw_rows([(x, y) for y in range(src.height) for x in range(src.width)], 100, 3, n_holdout=20)
    for k in (0, src.width - 1, src.width * src.height // 2):
        x, y = k % src.width, k // src.width
        np.testing.assert_array_equal(fit[k], reg.pair_indices(x, y, 100, 3))
        np.testing.assert_array_equal(held[k], reg.holdout_indices(x, y, 100, 20, 3))
    # periodic reads never leave the image
    assert RegisteredBTF(src, h, e, mode="wrap", hidden="keep")._views_inside([0]) is None


def test_whole_texel_views_are_copied_bit_for_bit(tmp_path):
    res = synthesize_dataset(tmp_path / "d", width=12, height=12, states=["center_right"], seed=0,
                             effects=dict(DEFAULT_EFFECTS, compression=None), directions=DIRS[::2])
    src = read_btf(res["states"]["center_right"]["btf"])
    est = write_height_map(src, tmp_path / "h.exr")
    assert est["model"] == "whole-texel", est["note"]
    reg = open_fitted(src, tmp_path / "h.exr")
    assert reg._whole.all()
    idx, w = reg.taps(np.arange(144))
    assert np.all(w[..., 0] == 1.0) and np.all(w[..., 1:] == 0.0)
    vals = src.block(0, 0, 12, 12).reshape(144, len(src.views), -1)
    got = reg.block(0, 0, 12, 12).reshape(144, len(src.views), -1)
    v = np.arange(len(src.views))
    np.testing.assert_array_equal(got, vals[idx[..., 0], v[None]])  # a copy, not a blend
    _, _, pv = reg.pairs(0, 0, 12, 12, n_pairs=64, seed=1)
    rows = src.pair_indices(5, 7, 64, 1)
    L = len(src.lights)
    want = []
    for r in rows:  # each pair read from its source texel alone: the same values, bit for bit
        s_ = idx[7 * 12 + 5, r // L, 0]
        want.append(src.pairs(int(s_ % 12), int(s_ // 12), 1, 1, n_pairs=None)[2].reshape(-1, 3)[r])
    np.testing.assert_array_equal(pv[7, 5], np.array(want))


def test_taps_and_whole_views_guards():
    h = np.full((3, 4), 0.5)
    t = view_shifts(DIRS[:5])
    e = np.zeros((5, 2))
    assert whole_views(h, t, e)[0]  # the nadir view is not displaced
    assert not whole_views(np.arange(12.0).reshape(3, 4) / 7, t, e)[1:].any()  # a varying height field
    idx, w = registration_taps(h, t, e, np.arange(12), np.arange(5), whole_views(h, t, e), "nearest")
    assert idx.shape == (12, 5, 4) and np.allclose(w.sum(-1), 1) and idx.min() >= 0 and idx.max() < 12


def test_open_fitted_without_parallax_is_the_btf_and_bad_maps_are_named(tmp_path, height_field_btf):
    from pilefit.textures import write_texture

    src, hpath, _ = height_field_btf
    flat = tmp_path / "flat.exr"
    write_texture(flat, {"height": np.zeros((10, 13), np.float32)}, require=(),
                  attributes={"pilefit.register.view_offsets": " ".join(["0.0"] * (2 * len(src.views)))})
    assert open_fitted(src, flat) is src
    small = tmp_path / "small.exr"
    write_texture(small, {"height": np.zeros((4, 4), np.float32)}, require=(),
                  attributes={"pilefit.register.view_offsets": "0 0"})
    with pytest.raises(RegistrationError, match="small.exr.*does not match"):
        open_fitted(src, small)
    bare = tmp_path / "bare.exr"
    write_texture(bare, {"height": np.zeros((10, 13), np.float32)}, require=())
    with pytest.raises(RegistrationError, match="bare.exr.*view_offsets"):
        read_height_map(bare)
    with pytest.raises(RegistrationError, match="finite"):
        RegisteredBTF(src, np.full((10, 13), np.nan))
    with pytest.raises(RegistrationError, match="view offsets"):
        RegisteredBTF(src, np.zeros((10, 13)), np.zeros((3, 2)))


def test_log_yuv_files_are_blended_after_decoding(height_field_btf, tmp_path):
    """Colour model 11 (log-YUV) is not linear: each tap is decoded, then blended (not the coefficients)."""
    from pilefit.btf.dfmf_write import write_btf

    src, hpath, _ = height_field_btf
    p = tmp_path / "yuv.btf"
    write_btf(p, src.block(0, 0, 13, 10), src.lights, src.views, n_components=None, colour_model=11)
    b = read_btf(p)
    h, e, _ = read_height_map(hpath)
    reg = RegisteredBTF(b, h, e)
    whole = register_block(b.block(0, 0, 13, 10), b.views, h, mode="nearest", view_offset=e)
    tol = 1e-5 * np.abs(whole).max()
    np.testing.assert_allclose(reg.block(0, 0, 13, 10), whole, rtol=0, atol=tol)
    _, _, vals = reg.pairs(0, 0, 13, 10, n_pairs=100, seed=2)
    rows = reg.pair_indices(9, 6, 100, 2)  # its own draw (hidden views dropped)
    np.testing.assert_allclose(vals[6, 9], whole[6, 9].reshape(-1, 3)[rows], rtol=0, atol=tol)
    # the registered reader's own reads agree bit for bit: pairs, blocks, rows of a block, images
    blk = reg.block(0, 0, 13, 10)
    np.testing.assert_array_equal(vals[6, 9], blk[6, 9].reshape(-1, 3)[rows])
    np.testing.assert_array_equal(reg.block_rows(0, 0, 13, 10, rows)[6 * 13 + 9], vals[6, 9])
    v, li = divmod(int(rows[3]), len(b.lights))
    np.testing.assert_array_equal(reg.image(v, li), blk[:, :, v, li])
