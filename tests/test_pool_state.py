"""The state's pooled estimates (pilefit.fit.pool): the light-transport term weights of
``term_scope: sample`` and the fixed-weight fit of pilefit.fit.terms_fit.fit_terms(pooled=...),
the view noise and the pairs drawn by it (``pair_weights: view_noise``), and the JSON file."""

import json

import numpy as np
import pytest

from pilefit.btf import CLEAN_EFFECTS, read_btf, synthesize_dataset
from pilefit.fit import fit_block, fit_btf, fit_pairs, fit_terms, fit_tile, resolve_options
from pilefit.fit.options import DETECT_DEFAULTS
from pilefit.fit.state import pool_state
from pilefit.fit.pool import (POOL_BLOCK, describe_pool, needs_pool, pool_blocks, read_pool,
                              view_noise, view_weights, write_pool)
from pilefit.params import predict
from pilefit.terms import TERM_BITS, UNIDENTIFIED_BITS

from test_fit_terms import _data

# small and quick: 256 pairs (still >= 8 grazing ones per texel), 16 x 16 NDF maps
QUICK = {"n_pairs": 256, "ndf_resolution": 16, "max_iterations": 30, "terms": "all", "term_pool_texels": 64}


@pytest.fixture(scope="module")
def btfs(tmp_path_factory):
    """12 x 12 texels of one state: with shadowing 0.5 and interreflection 0.05 (the
    synthetic truth's formulas are the terms'), and clean (eq. 5 and 1 % noise)."""
    out = {}
    for name, eff in (("terms", dict(CLEAN_EFFECTS, shadowing=0.5, interreflection=0.05)),
                      ("clean", CLEAN_EFFECTS)):
        d = tmp_path_factory.mktemp(name)
        synthesize_dataset(d, width=12, height=12, states=["top_left"], seed=4, effects=eff)
        out[name] = read_btf(d / "top_left.btf")
    return out


def test_pool_blocks_are_seeded_distinct_and_inside():
    a = pool_blocks(20, 13, 100, seed=3)
    assert a == pool_blocks(20, 13, 100, seed=3)
    assert a != pool_blocks(20, 13, 100, seed=4)
    assert len(set(a)) == len(a)
    assert sum(w * h for _, _, w, h in a) >= 100
    for x, y, w, h in a:
        assert x % POOL_BLOCK == 0 and y % POOL_BLOCK == 0
        assert 1 <= w <= POOL_BLOCK and 1 <= h <= POOL_BLOCK and x + w <= 20 and y + h <= 13
    # fewer texels than asked: all of them; one texel asked: one block
    assert pool_blocks(5, 5, 1000, seed=0) == [(0, 0, 5, 5)]
    assert len(pool_blocks(64, 64, 1, seed=0)) == 1


def test_pool_recovers_the_sample_weights(btfs):
    opts = resolve_options("fast", QUICK)
    pooled = pool_state(btfs["terms"], opts)
    assert 64 <= pooled["texels"] == sum(w * h for _, _, w, h in pooled["blocks"]) < 144
    assert pooled["masking"] == pytest.approx(0.5, abs=0.05)
    assert pooled["multiscatter"] == pytest.approx(0.05, abs=0.01)
    assert pooled["lobe2"] == 0.0  # not in the data: kept by fewer than half
    assert pooled["kept_share"]["masking"] > 0.5 and pooled["kept_share"]["lobe2"] < 0.5
    assert not any(pooled["unidentified"].values())


def test_fit_block_fixes_the_pooled_weights_the_caller_computes(btfs):
    btf = btfs["terms"]
    opts = resolve_options("fast", QUICK)
    pooled = pool_state(btf, opts)
    with pytest.raises(ValueError, match="need the state's pooled estimates"):  # never computed per tile
        fit_block(btf, 2, 3, 7, 6, opts)
    given = fit_block(btf, 2, 3, 7, 6, opts, pooled=pooled)
    own, timings = fit_btf(btf, opts, tile=7, region=(2, 3, 7, 6))  # the state-level stage: pool, then tiles
    assert timings["pool"] > 0
    for k in given:
        np.testing.assert_array_equal(own[k], given[k], err_msg=k)
    bits = given["terms"].astype(int)
    for t in ("masking", "multiscatter"):
        kept = (bits & TERM_BITS[t]) > 0
        assert kept.mean() > 0.8, t
        assert np.all(given[t][kept] == pooled[t]) and np.all(given[t][~kept] == 0), t
    assert np.all(given["lobe2"] == 0) and not np.any(bits & TERM_BITS["lobe2"])
    # the texture of the whole BTF uses the same weights (fit_btf pools once, over the whole BTF)
    whole, t = fit_btf(btf, opts, tile=5, region=(2, 3, 7, 6))
    np.testing.assert_array_equal(whole["masking"], given["masking"])
    assert t["pool"] > 0


def test_clean_data_pool_is_off_and_the_fit_is_eq5_bit_for_bit(btfs):
    btf = btfs["clean"]
    opts = resolve_options("fast", QUICK)
    pooled = pool_state(btf, opts)
    assert all(pooled[t] == 0 for t in TERM_BITS)
    with_terms = fit_block(btf, 0, 0, 6, 6, opts, pooled=pooled)
    plain = fit_block(btf, 0, 0, 6, 6, dict(opts, terms="none"))
    for k in ("basis", "sigma", "ks", "kd", "psnr", "psnr_holdout", "stderr_kd"):
        np.testing.assert_array_equal(with_terms[k], plain[k], err_msg=k)
    assert np.all(with_terms["terms"] == 0)


def test_fit_tile_needs_the_pooled_estimates(btfs):
    opts = resolve_options("fast", QUICK)
    assert needs_pool(opts) and not needs_pool(dict(opts, term_scope="texel"))
    assert not needs_pool(dict(opts, terms="none"))
    init = {"basis": np.tile([0, 0, 0, 1.0], (2, 2, 1)), "sigma": np.full((2, 2, 2), 0.5)}
    with pytest.raises(ValueError, match="pooled estimates"):
        fit_tile(btfs["terms"], 0, 0, 2, 2, init, opts)
    no_noise = {t: 0.0 for t in TERM_BITS} | {"unidentified": {}, "view_noise": None}
    with pytest.raises(ValueError, match="no view noise"):
        fit_tile(btfs["terms"], 0, 0, 2, 2, init, dict(opts, pair_weights="view_noise"), pooled=no_noise)


def test_fixed_weights_at_the_truth_recover_kd_and_count_no_parameter():
    wi, wo, y, truth = _data(N=16, n_pairs=1024, seed=5)
    opts = resolve_options("balanced", {"terms": "all", "n_pairs": 1024})
    base = fit_pairs(wi, wo, y, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    pooled = {"masking": 0.5, "multiscatter": 0.05, "lobe2": 0.0,
              "unidentified": {"masking": False, "multiscatter": False, "lobe2": True}}
    out = fit_terms(wi, wo, y, base, opts, pooled=pooled)
    bits = out["terms"].astype(int)
    assert np.all(bits & 3 == 3)  # the true terms lower the RSS everywhere
    assert np.all(bits & UNIDENTIFIED_BITS["lobe2"])  # the sample could not identify it: said so
    assert np.all(out["masking"] == 0.5) and np.all(out["multiscatter"] == 0.05) and np.all(out["lobe2"] == 0)
    kd_rel = np.median(np.abs(out["kd"] - truth["kd"]) / truth["kd"])
    base_kd_rel = np.median(np.abs(base["kd"] - truth["kd"]) / truth["kd"])
    assert kd_rel < 0.03 < base_kd_rel
    for k in ("psnr", "rmse", "stderr_kd", "stderr_ks", "stderr_sigma", "stderr_angle"):
        assert np.isfinite(out[k]).all(), k
    # the RSS of the kept model is the texel's, with the model as written to the channels
    res = y - predict(wi, wo, out)
    assert np.allclose(out["rmse"], np.sqrt(np.mean(res ** 2, axis=(1, 2))), rtol=1e-6)
    # wrong weights: a texel keeps them only where they lower its RSS (BIC with equal k)
    wrong = dict(pooled, masking=1.0, multiscatter=0.5)
    bad = fit_terms(wi, wo, y, base, opts, pooled=wrong)
    kept = (bad["terms"].astype(int) & 3) > 0
    assert np.all(bad["rmse"][kept] < base["rmse"][kept])
    assert np.array_equal(bad["kd"][~kept], base["kd"][~kept])


def test_term_weight_file_round_trip_and_errors(tmp_path):
    pooled = {"masking": 0.5, "multiscatter": 0.05, "lobe2": 0.0, "unidentified": {"lobe2": False},
              "kept_share": {"lobe2": 0.1}, "texels": 64, "blocks": [[0, 0, 8, 8]],
              "view_noise": {"edges_deg": [0.0, 30.0, 90.0], "rms": [0.01, 0.02]}}
    p = write_pool(tmp_path / "w.json", pooled)
    assert read_pool(p) == pooled
    assert "lobe2 0 (kept by 10 %)" in describe_pool(pooled) and "30-90 deg 0.02" in describe_pool(pooled)
    for bad in ({"edges_deg": [0.0, 90.0], "rms": [0.01, 0.02]}, {"edges_deg": [30.0, 0.0, 90.0], "rms": [1, 1]},
                {"edges_deg": [0.0, 30.0, 90.0], "rms": [0.0, 1.0]}, [1, 2]):
        (tmp_path / "noise.json").write_text(json.dumps(dict(pooled, view_noise=bad)))
        with pytest.raises(ValueError, match="noise.json: 'view_noise'"):
            read_pool(tmp_path / "noise.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: not a pooled-estimates file"):
        read_pool(tmp_path / "bad.json")
    (tmp_path / "neg.json").write_text(json.dumps(dict(pooled, masking=-1)))
    with pytest.raises(ValueError, match="neg.json: term weight 'masking'"):
        read_pool(tmp_path / "neg.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="list.json"):
        read_pool(tmp_path / "list.json")
    with pytest.raises(ValueError, match="missing.json"):
        read_pool(tmp_path / "missing.json")


def test_view_noise_bins_and_weights():
    # views at 10, 40 and 70 deg with residuals 1, 2 and 4: rms per bin, an empty bin borrows
    th = np.radians([10.0, 40.0, 70.0])
    wo = np.stack([np.sin(th), np.zeros(3), np.cos(th)], axis=-1)[None]  # (1, 3, 3)
    res = np.array([1.0, 2.0, 4.0])[None, :, None] * np.ones(3)
    rms = view_noise(wo, res, edges=(0, 20, 30, 50, 90))
    assert rms == pytest.approx([1.0, 1.0, 2.0, 4.0])  # the empty 20-30 bin: its nearest, 0-20 (a tie: the lower)
    assert view_noise(wo, np.zeros_like(res), edges=(0, 50, 90)) == [1.0, 1.0]  # no noise: uniform
    views = np.stack([np.sin(th), np.zeros(3), np.cos(th)], axis=-1)
    w = view_weights(views, {"edges_deg": [0, 20, 30, 50, 90], "rms": rms})
    assert w.sum() == pytest.approx(1.0) and w == pytest.approx(np.array([1.0, 1 / 4, 1 / 16]) / (1 + 1 / 4 + 1 / 16))


def test_pairs_drawn_by_view_weight(btfs):
    btf = btfs["clean"]
    V, L = len(btf.views), len(btf.lights)
    w = np.where(btf.views[:, 2] > np.cos(np.radians(40)), 1.0, 0.1)
    a = btf.pair_indices(3, 4, 2000, seed=1, view_weights=w)
    assert np.array_equal(a, btf.pair_indices(3, 4, 2000, seed=1, view_weights=w))  # seeded
    assert len(np.unique(a)) == 2000
    steep = (btf.views[:, 2] > np.cos(np.radians(40)))[a // L]
    uniform = (btf.views[:, 2] > np.cos(np.radians(40))).mean()  # the share a uniform draw gives
    # ten times the weight: far more of the steep views than uniform sampling gives
    assert steep.mean() > 2 * uniform and steep.mean() > 0.5, (steep.mean(), uniform)
    # stratified: the steep stratum's count is its share of pairs x weight, to the rounding
    n_steep = (w == 1.0).sum() * L
    exact = 2000 * n_steep / (n_steep + 0.1 * (V * L - n_steep))
    assert abs(steep.sum() - exact) <= 1
    # a stratum that would get more than it has gives the rest to the others
    views, counts = btf._strata(np.where(np.arange(V) == 0, 1e6, 1.0), 2000)
    assert counts.sum() == 2000 and L in counts  # view 0 alone: all of its L pairs
    held = btf.holdout_indices(3, 4, 2000, 300, seed=1, view_weights=w)
    assert not np.intersect1d(held, a).size  # disjoint from the weighted fit pairs
    with pytest.raises(ValueError, match="view_weights must be"):
        btf.pair_indices(0, 0, 10, 0, view_weights=-w)
    with pytest.raises(ValueError, match="fewer than n_pairs"):
        btf.pair_indices(0, 0, 10 * L, 0, view_weights=np.eye(V)[0])


def test_view_noise_pool_and_weighted_fit(btfs):
    btf = btfs["terms"]
    opts = resolve_options("fast", dict(QUICK, pair_weights="view_noise"))
    pooled = pool_state(btf, opts)
    noise = pooled["view_noise"]
    assert len(noise["rms"]) == len(noise["edges_deg"]) - 1 and all(r > 0 for r in noise["rms"])
    # the term weights do not depend on the pairs of the tiles: the same as without view noise
    plain = pool_state(btf, dict(opts, pair_weights="uniform"))
    assert plain["view_noise"] is None and all(plain[t] == pooled[t] for t in TERM_BITS)
    fit = fit_block(btf, 0, 0, 4, 4, opts, pooled=pooled)
    uni = fit_block(btf, 0, 0, 4, 4, dict(opts, pair_weights="uniform"), pooled=plain)
    assert not np.array_equal(fit["kd"], uni["kd"])  # other pairs
    for k in ("psnr", "psnr_holdout", "kd", "ks", "sigma"):
        assert np.isfinite(fit[k]).all(), k
    assert np.median(fit["psnr_holdout"]) > 35  # clean enough data: still a good prediction
    # only the view noise is pooled: no terms, pool still run and used
    o2 = resolve_options("fast", dict(QUICK, terms="none", pair_weights="view_noise"))
    assert needs_pool(o2)
    f2, t2 = fit_btf(btf, o2, tile=4, region=(0, 0, 4, 4))
    assert "terms" not in f2 and np.isfinite(f2["kd"]).all() and t2["pool"] > 0


def test_options_check_the_scope_and_the_subsample():
    assert resolve_options(None)["term_scope"] == "sample"
    assert resolve_options(None)["term_pool_texels"] == 64
    assert resolve_options("accurate")["term_pool_texels"] == 256
    assert resolve_options(None, {"term_scope": "texel"})["term_scope"] == "texel"
    with pytest.raises(ValueError, match="term_scope"):
        resolve_options(None, {"term_scope": "state"})
    with pytest.raises(ValueError, match="term_pool_texels"):
        resolve_options(None, {"term_pool_texels": 0})
    assert resolve_options(None)["pair_weights"] == "uniform"
    with pytest.raises(ValueError, match="pair_weights"):
        resolve_options(None, {"pair_weights": "elevation"})


def test_fit_command_pools_once_and_records_the_weights(btfs, tmp_path, capsys):
    from pilefit.cli import main
    from pilefit.textures import read_texture

    btf = btfs["terms"]
    sets = [a for k, v in QUICK.items() for a in ("--set", f"{k}={v}")]
    out = tmp_path / "t.exr"
    assert main(["fit", str(btf.path), "-o", str(out), "--preset", "fast", *sets, "--region", "0", "0", "6", "6",
                 "--raw"]) == 0
    cap = capsys.readouterr()
    assert "pooled over" in cap.err and "masking" in cap.err
    assert "pooled estimates" in cap.out  # the closing line times them with the other steps
    tex = read_texture(out)
    recorded = json.loads(tex["_attributes"]["pilefit.pool"])
    # the command's own defaults: pair_weights auto (DETECT_DEFAULTS) under the --set terms
    assert recorded == json.loads(json.dumps(pool_state(btf, resolve_options("fast", {**DETECT_DEFAULTS, **QUICK}))))
    kept = (tex["terms"].astype(int) & TERM_BITS["masking"]) > 0
    assert kept.any() and np.allclose(tex["masking"][kept], recorded["masking"], rtol=1e-6)
