"""The state parameter sets on disk (``save_params`` / ``load_params``): texture precision and base files.

The pipeline keeps two sets per state, the merged fit (``fit/``) and the post-processed set
(``post/``). Stored at the precision the textures carry, with the post-processing's inputs
exact and the passed-through channels only in the fit, the textures post-processed from them
are the same bit for bit as from the lossless float64 sets, at a fraction of the bytes.
"""

import zipfile

import numpy as np
import pytest

from pilefit.post import postprocess_states
from pilefit.states import brushing_direction
from pilefit.testing import inject, synthetic_truth
from pilefit.textures import POST_INPUTS, TextureError, load_params, read_texture, save_params, write_texture


def raw_fit(H=24, W=20, seed=0):
    """A merged fit as the solver leaves it: float64 everywhere, scrambled bases, flags and counts."""
    rng = np.random.default_rng(seed)
    p = inject(synthetic_truth(H, W, noise_deg=3.0, seed=seed), seed=seed + 1)
    p["sigma"] = p["sigma"] * rng.uniform(0.9, 1.1, p["sigma"].shape)  # some sy above 1: relabelled
    p["psnr"] = rng.uniform(20, 40, (H, W))
    p["psnr_holdout"] = np.where(rng.random((H, W)) < 0.3, np.nan, rng.uniform(20, 40, (H, W)))
    p["rmse"] = rng.uniform(1e-4, 1e-2, (H, W))
    p["iterations"] = rng.integers(0, 300, (H, W)).astype(np.float64)
    p["valid"] = (rng.random((H, W)) < 0.95).astype(np.float64)
    p["converged"] = (rng.random((H, W)) < 0.9).astype(np.float64)
    p["model"] = rng.integers(0, 4, (H, W)).astype(np.float64)
    p["invalid_reason"] = np.where(rng.random((H, W)) < 0.5, 0.0, -rng.integers(1, 3, (H, W)))
    for k, c in (("stderr_kd", 3), ("stderr_ks", 3), ("stderr_sigma", 2), ("stderr_angle", 3)):
        p[k] = rng.lognormal(-6, 1, (H, W, c))
    return p


def members(path):
    with zipfile.ZipFile(path) as z:
        return sorted(n[:-4] for n in z.namelist())


def test_texture_precision_round_trip(tmp_path):
    p = raw_fit()
    p["huge"] = np.full((3, 2), 1e300)  # beyond float32: kept as float64
    p["signed_zero"] = np.where(p["valid"] > 0, 1.0, -0.0)  # whole numbers, but -0.0: float32
    save_params(tmp_path / "f.npz", p, precision="texture", exact=POST_INPUTS)
    with np.load(tmp_path / "f.npz") as z:
        stored = {k: z[k].dtype for k in z.files}
    assert stored["kd"] == np.float32 and stored["psnr_holdout"] == np.float32
    assert stored["basis"] == np.float64 and stored["sigma"] == np.float64  # exact=
    assert stored["valid"] == stored["model"] == stored["converged"] == np.uint8
    assert stored["iterations"] == np.uint16 and stored["invalid_reason"] == np.int8
    assert stored["huge"] == np.float64 and stored["signed_zero"] == np.float32
    back = load_params(tmp_path / "f.npz")
    assert sorted(back) == sorted(p)
    for k, a in p.items():
        assert back[k].dtype == a.dtype, k
        want = a if k in POST_INPUTS or k == "huge" else a.astype(np.float32).astype(a.dtype)
        np.testing.assert_array_equal(back[k], want, err_msg=k)  # NaN where NaN
    # a float32 texture of the loaded set is the texture of the original, bit for bit
    p.pop("huge")
    write_texture(tmp_path / "a.exr", p, require=())
    back.pop("huge")
    write_texture(tmp_path / "b.exr", back, require=())
    ta, tb = read_texture(tmp_path / "a.exr", require=()), read_texture(tmp_path / "b.exr", require=())
    for k in p:
        assert ta[k].tobytes() == tb[k].tobytes(), k
    # lossless stays the default
    save_params(tmp_path / "l.npz", p)
    for k, a in load_params(tmp_path / "l.npz").items():
        assert a.dtype == p[k].dtype and np.array_equal(a, p[k], equal_nan=True), k
    with pytest.raises(TextureError, match="precision must be"):
        save_params(tmp_path / "x.npz", p, precision="half")


def test_post_processed_set_keeps_only_what_changed_and_the_textures_are_bit_identical(tmp_path):
    states = ["top_left", "bottom_right"]
    fits = {s: raw_fit(seed=i) for i, s in enumerate(states)}
    dirs = {s: brushing_direction(s) for s in states}
    # today's lossless sets: the reference textures
    ref, _ = postprocess_states({s: dict(f) for s, f in fits.items()}, dirs, order=states)
    # the pipeline's: fit/ at texture precision with the post-processing's inputs exact, post/ on its base
    for s in states:
        save_params(tmp_path / "fit" / f"{s}.npz", fits[s], precision="texture", exact=POST_INPUTS)
    loaded = {s: load_params(tmp_path / "fit" / f"{s}.npz") for s in states}
    done, _ = postprocess_states(loaded, dirs, order=states)
    for s in states:
        fit_file, post_file = tmp_path / "fit" / f"{s}.npz", tmp_path / "post" / f"{s}.npz"
        save_params(post_file, done[s], precision="texture", base=fit_file)
        # the bases and sigmas, and their standard errors, which follow the axes they describe
        assert members(post_file) == ["__pilefit_base__", "__pilefit_stored_as__", "basis", "sigma",
                                      "stderr_angle", "stderr_sigma"]
        assert post_file.stat().st_size < 0.35 * fit_file.stat().st_size
        post = load_params(post_file)
        assert sorted(post) == sorted(fits[s])
        write_texture(tmp_path / f"{s}.ref.exr", ref[s], bases="canonical")
        write_texture(tmp_path / f"{s}.exr", post, bases="canonical")
        a, b = read_texture(tmp_path / f"{s}.ref.exr"), read_texture(tmp_path / f"{s}.exr")
        a.pop("_attributes"), b.pop("_attributes")
        assert sorted(a) == sorted(b)
        for k in a:
            assert a[k].tobytes() == b[k].tobytes(), (s, k)
    # the channels kept in the base are checked: a changed or missing base is a clear error
    post_file, fit_file = tmp_path / "post" / "top_left.npz", tmp_path / "fit" / "top_left.npz"
    changed = dict(fits["top_left"], kd=fits["top_left"]["kd"] * 2)
    save_params(fit_file, changed, precision="texture", exact=POST_INPUTS)
    with pytest.raises(TextureError, match="has changed since") as e:
        load_params(post_file)
    assert str(post_file) in str(e.value) and str(fit_file) in str(e.value)
    fit_file.unlink()
    with pytest.raises(TextureError, match="cannot be read") as e:
        load_params(post_file)
    assert str(post_file) in str(e.value)
    # the whole results folder moved elsewhere: the base is found (relative path)
    moved = tmp_path / "moved"
    (tmp_path / "post").rename(tmp_path / "moved_post")
    moved.mkdir()
    (tmp_path / "moved_post").rename(moved / "post")
    (tmp_path / "fit").rename(moved / "fit")
    assert sorted(load_params(moved / "post" / "bottom_right.npz")) == sorted(fits["bottom_right"])


def test_base_with_nothing_in_common_writes_everything(tmp_path):
    a = {"x": np.arange(6.0).reshape(2, 3)}
    save_params(tmp_path / "a.npz", a)
    save_params(tmp_path / "b.npz", {"y": np.ones((2, 3))}, base=tmp_path / "a.npz")
    assert members(tmp_path / "b.npz") == ["y"]
    with pytest.raises(TextureError, match="its own base"):
        save_params(tmp_path / "a.npz", a, base=tmp_path / "a.npz")
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(TextureError, match="bad.npz"):
        load_params(tmp_path / "bad.npz")
