"""The params contract (pilefit.params): check_params' grid and valid-texel rules, flatten/unflatten."""

from __future__ import annotations

import numpy as np
import pytest

from pilefit.params import check_params, flatten, unflatten
from pilefit.tiles import merge_tiles


def _params(shape=(3, 5), seed=0):
    rng = np.random.default_rng(seed)
    q = rng.standard_normal(shape + (4,))
    return {"kd": rng.random(shape + (3,)), "ks": rng.random(shape + (3,)),
            "basis": q / np.linalg.norm(q, axis=-1, keepdims=True), "sigma": 0.1 + rng.random(shape + (2,)),
            "psnr": rng.random(shape), "valid": np.ones(shape, np.float32)}


# --------------------------------------------------------------------------- check_params


def test_grid_requires_an_h_by_w_texel_shape():
    p = _params()
    assert check_params(p, grid=True) == (3, 5)
    flat, _ = flatten(p)
    assert check_params(flat) == (15,)  # a solver's (N, ...) set is fine without grid
    with pytest.raises(ValueError, match=r"^tex\.exr: 'basis' must have shape \(H, W, 4\), got \(15, 4\)$"):
        check_params(flat, where="tex.exr", require=("basis", "sigma"), grid=True)


def test_unit_basis_valid_checks_unit_norm_on_valid_texels_and_non_zero_everywhere():
    p = _params()
    p["basis"] = p["basis"].copy()
    p["basis"][0, 1] *= 1.5  # not unit
    p["valid"][0, 1] = 0
    kw = dict(valid_only=False, unit_basis="valid")
    assert check_params(p, **kw) == (3, 5)  # an invalid texel may carry any non-zero quaternion
    with pytest.raises(ValueError, match="'basis' is not a unit quaternion in 1 of 15 texels"):
        check_params(p, valid_only=False, unit_basis=True)
    p["valid"][0, 1] = 1
    with pytest.raises(ValueError, match="'basis' is not a unit quaternion in 1 of 15 texels"):
        check_params(p, **kw)
    p["valid"][0, 1] = 0
    p["basis"][0, 1] = 0
    with pytest.raises(ValueError, match="'basis' is a zero quaternion in 1 of 15 texels"):
        check_params(p, **kw)
    p["kd"] = p["kd"].copy()
    p["kd"][2, 2, 0] = np.nan
    p["valid"][2, 2] = 0  # not exempt: valid_only=False
    with pytest.raises(ValueError, match="'kd' has NaN or Inf in 1 of 15 texels"):
        check_params(p, **kw)
    with pytest.raises(ValueError, match="'valid' covers"):
        check_params(dict(_params(), valid=np.ones((5, 3))), **kw)


# --------------------------------------------------------------------------- flatten / unflatten


def test_flatten_puts_texel_i_j_at_row_i_w_plus_j_and_unflatten_inverts_it():
    p = _params((4, 6))
    flat, shape = flatten(p)
    assert shape == (4, 6)
    assert {k: v.shape for k, v in flat.items()} == {"kd": (24, 3), "ks": (24, 3), "basis": (24, 4),
                                                      "sigma": (24, 2), "psnr": (24,), "valid": (24,)}
    np.testing.assert_array_equal(flat["basis"][2 * 6 + 5], p["basis"][2, 5])
    assert flat["kd"].flags["C_CONTIGUOUS"] and np.shares_memory(flat["kd"], p["kd"])  # a view, no copy
    back = unflatten(flat, shape)
    for k in p:
        assert back[k].shape == p[k].shape and back[k].dtype == p[k].dtype
        np.testing.assert_array_equal(back[k], p[k])


def test_flatten_keys_dtype_and_an_already_flat_set():
    p = _params((2, 3))
    flat, shape = flatten(p, keys=("kd", "sigma"), dtype=np.float32)
    assert sorted(flat) == ["kd", "sigma"] and flat["kd"].dtype == np.float32 and shape == (2, 3)
    again, shape1 = flatten(flat)
    assert shape1 == (6,) and all(np.array_equal(again[k], flat[k]) for k in flat)
    # a non-contiguous input comes back contiguous, equal
    t = {"kd": np.asarray(p["kd"])[:, ::-1]}
    f, _ = flatten(t)
    assert f["kd"].flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(unflatten(f, (2, 3))["kd"], t["kd"])


def test_flatten_and_unflatten_name_the_key_that_does_not_fit():
    p = _params((2, 3))
    p["psnr"] = np.zeros((3, 2))
    with pytest.raises(ValueError, match=r"'psnr' covers \(3, 2\) texels, expected \(2, 3\)"):
        flatten(p)
    with pytest.raises(ValueError, match=r"'kd' has shape \(5, 3\), expected 6 texels \(2 x 3\)"):
        unflatten({"kd": np.zeros((5, 3))}, (2, 3))
    with pytest.raises(ValueError, match="empty parameter set"):
        flatten({})


def test_merge_accepts_flat_and_grid_tiles_alike():
    p = _params((4, 6))
    left = {k: v[:, :4] for k, v in p.items()}
    right = flatten({k: v[:, 4:] for k, v in p.items()})[0]  # the (h*w, ...) form of a fitted tile
    merged = merge_tiles([((0, 0, 4, 4), left), ((4, 0, 2, 4), right)], 6, 4)
    for k in p:
        np.testing.assert_array_equal(merged[k], p[k])
