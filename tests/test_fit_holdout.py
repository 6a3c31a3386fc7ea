"""Held-out pairs: a generalisation metric that leaves the fit bit for bit unchanged.

Per texel, ``holdout * n_pairs`` extra pairs, disjoint from the fit pairs and seeded by the
texel's position, are predicted by the fitted eq. 5; their PSNR (the fit PSNR's definition and
peak) is the ``psnr_holdout`` channel. Checked: the indices (disjoint, seeded, block-free), the
fit unchanged with any ``holdout``, the channel against an independent NumPy evaluation, tile
independence, noiseless data (held-out = fit), noisy data with few pairs (held-out < fit: the
fit's own PSNR flatters it), and "not measured" (NaN and a message) when nothing is held out.
"""

import numpy as np
import pytest

from pilefit.fit import fit_block, fit_btf, resolve_options
from pilefit.fit.core import fit_peak, holdout_psnr, predict, psnr_rmse
from pilefit.fit.pairs import holdout_size, read_holdout
from pilefit.model import eval_brdf


def _dataset(tmp_path_factory, name, effects, width=6, height=5):
    from pilefit.btf import read_btf, synthesize_dataset

    d = tmp_path_factory.mktemp(name)
    synthesize_dataset(d, width=width, height=height, states=["center_right"], seed=4, effects=effects)
    return read_btf(d / "center_right.btf")


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    return _dataset(tmp_path_factory, "holdout_noisy", {"noise": 0.05}, width=8, height=6)


@pytest.fixture(scope="module")
def exact(tmp_path_factory):
    return _dataset(tmp_path_factory, "holdout_exact", {})  # eq. 5 exactly, float32 storage


def _opts(**kw):
    return resolve_options(overrides={"n_pairs": 256, "ndf_resolution": 16, **kw})


def test_holdout_indices_are_disjoint_seeded_and_do_not_depend_on_the_block(noisy):
    total = len(noisy.lights) * len(noisy.views)
    for (x, y) in ((0, 0), (5, 3), (7, 5)):
        fit = noisy.pair_indices(x, y, 256, 7)
        held = noisy.holdout_indices(x, y, 256, 40, 7)
        assert len(held) == 40 and len(np.unique(held)) == 40 and np.all(np.diff(held) > 0)
        assert np.intersect1d(fit, held).size == 0 and held.min() >= 0 and held.max() < total
        # its own stream: the fit pairs are those of n_pairs alone, the held-out ones change with the seed
        np.testing.assert_array_equal(noisy.pair_indices(x, y, 256, 7), fit)
        assert not np.array_equal(noisy.holdout_indices(x, y, 256, 40, 8), held)
    assert not np.array_equal(noisy.holdout_indices(1, 0, 256, 40, 7), noisy.holdout_indices(0, 1, 256, 40, 7))
    # the block's pairs are each texel's own, read at those rows
    wi, wo, val = noisy.holdout_pairs(2, 1, 5, 4, 256, 40, seed=7)
    whole = noisy.holdout_pairs(0, 0, 8, 6, 256, 40, seed=7)
    for a, b in zip((wi, wo, val), whole):
        np.testing.assert_array_equal(a, b[1:5, 2:7])
    rows = noisy.holdout_indices(4, 3, 256, 40, 7)
    L = len(noisy.lights)
    np.testing.assert_array_equal(wi[2, 2], noisy.lights[rows % L].astype(np.float32))
    np.testing.assert_array_equal(wo[2, 2], noisy.views[rows // L].astype(np.float32))
    block = noisy.block(4, 3, 1, 1)[0, 0].reshape(-1, noisy.n_channels)  # (V L, C)
    np.testing.assert_allclose(val[2, 2], block[rows], rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="none is left"):
        noisy.holdout_indices(0, 0, None, 10, 0)
    with pytest.raises(ValueError, match="n_holdout"):
        noisy.holdout_indices(0, 0, total - 5, 6, 0)


def test_holdout_size_and_option():
    o = resolve_options(None)
    assert o["holdout"] == 0.1 and holdout_size(o, 22801) == (410, None)
    assert resolve_options("fast")["holdout"] == 0.1 and holdout_size(resolve_options("fast"), 22801)[0] == 26
    k, why = holdout_size(resolve_options("accurate"), 22801)
    assert k == 0 and "n_pairs = 0" in why and "none is left" in why
    assert holdout_size(dict(o, holdout=0.0), 22801) == (0, "holdout = 0")
    k, why = holdout_size(dict(o, n_pairs=22000), 22801)
    assert k == 0 and "only 801" in why
    assert holdout_size(dict(o, n_pairs=4), 22801)[1].endswith("rounds to no pair")
    assert holdout_size(dict(o, n_pairs=22801), 22801)[0] == 0
    assert resolve_options(None, ["holdout=0"])["holdout"] == 0.0
    for bad in ("-0.1", "1.5", "nan", "x"):
        with pytest.raises(ValueError, match="holdout"):
            resolve_options(None, [f"holdout={bad}"])


@pytest.mark.parametrize("extra", [{}, {"model_selection": "bic", "chunk_texels": 16}])
def test_the_fit_is_the_same_bit_for_bit_with_any_holdout(noisy, extra):
    box = (1, 1, 6, 4)
    off = fit_block(noisy, *box, _opts(holdout=0.0, **extra))
    for h in (0.1, 0.7):
        on = fit_block(noisy, *box, _opts(holdout=h, **extra))
        assert sorted(on) == sorted(off)
        for k in off:
            if k != "psnr_holdout":
                assert on[k].dtype == off[k].dtype
                np.testing.assert_array_equal(on[k], off[k], err_msg=k)
        assert np.all(np.isfinite(on["psnr_holdout"]))
    assert np.all(np.isnan(off["psnr_holdout"]))


def test_psnr_holdout_equals_an_independent_numpy_evaluation(noisy):
    opts = _opts(holdout=0.25, model_selection="bic")
    p, _ = fit_btf(noisy, opts, tile=8)
    assert p["psnr_holdout"].shape == (6, 8) and set(np.unique(p["model"])) <= {0.0, 1.0, 2.0}
    wi, wo, val = noisy.holdout_pairs(0, 0, 8, 6, 256, 64, seed=opts["seed"])
    _, _, fit_val = noisy.pairs(0, 0, 8, 6, 256, seed=opts["seed"])
    e = lambda a: np.asarray(a, dtype=np.float64)[:, :, None]  # noqa: E731
    model = eval_brdf(wi.astype(np.float64), wo.astype(np.float64), e(p["basis"]), e(p["sigma"]),
                      e(p["ks"]), e(p["kd"])) * np.clip(wi[..., 2:3], 0, None)
    rmse = np.sqrt(np.mean((val - model) ** 2, axis=(2, 3)))
    expect = 20 * np.log10(fit_val.max(axis=(2, 3)) / rmse)
    np.testing.assert_allclose(p["psnr_holdout"], expect, atol=1e-6)
    # the fit's own PSNR has the same definition on its pairs (same peak)
    wf, wof, _ = noisy.pairs(0, 0, 8, 6, 256, seed=opts["seed"])
    N = 48
    flat = {k: np.asarray(v).reshape((N,) + np.shape(v)[2:]) for k, v in p.items()}
    mf = predict(wf.reshape(N, -1, 3), wof.reshape(N, -1, 3), flat)
    ps, _ = psnr_rmse(fit_val.reshape(N, -1, 3), mf)
    np.testing.assert_allclose(ps, p["psnr"].ravel(), atol=1e-6)
    # read_holdout: the same pairs, flattened
    held = read_holdout(noisy, 0, 0, 8, 6, opts)
    assert held[0].shape == (N, 64, 3)
    np.testing.assert_allclose(holdout_psnr(*held, flat, fit_peak(fit_val.reshape(N, -1, 3))),
                               p["psnr_holdout"].ravel(), atol=1e-9)


def test_psnr_holdout_does_not_depend_on_the_tile(noisy):
    opts = _opts(holdout=0.2)
    whole, _ = fit_btf(noisy, opts, tile=8)
    tiled, _ = fit_btf(noisy, opts, tile=3)
    np.testing.assert_allclose(tiled["psnr_holdout"], whole["psnr_holdout"], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(tiled["psnr"], whole["psnr"])


def test_noiseless_data_generalise_exactly(exact):
    p, _ = fit_btf(exact, _opts(holdout=0.5), tile=6)
    # eq. 5 is the truth: the unseen pairs are predicted to the float32 precision of the file
    assert p["psnr"].min() > 100 and p["psnr_holdout"].min() > 100
    assert abs(float(np.median(p["psnr_holdout"] - p["psnr"]))) < 1.0


def test_noisy_data_few_pairs_held_out_is_below_the_fit(noisy):
    # 32 pairs (96 values) for 11 parameters: the fit follows the noise, unseen pairs show it
    few, _ = fit_btf(noisy, _opts(n_pairs=32, holdout=1.0), tile=8)
    gap = few["psnr"] - few["psnr_holdout"]
    assert gap.mean() > 0.5 and np.mean(gap > 0) > 0.7
    # 256 pairs: the gap shrinks (measured 2.45 dB mean at 32 pairs, 0.43 dB at 256)
    many, _ = fit_btf(noisy, _opts(n_pairs=256, holdout=1.0), tile=8)
    g = many["psnr"] - many["psnr_holdout"]
    assert 0 < g.mean() < 1.0 and gap.mean() > g.mean() + 1.0


def test_nothing_held_out_is_nan_and_said(noisy, tmp_path, capsys):
    from pilefit.cli import main
    from pilefit.textures import read_texture

    p = fit_block(noisy, 0, 0, 2, 2, resolve_options("accurate", {"ndf_resolution": 16, "max_iterations": 5}))
    assert p["psnr_holdout"].shape == (2, 2) and np.all(np.isnan(p["psnr_holdout"]))
    out = tmp_path / "a.exr"
    assert main(["fit", str(noisy.path), "-o", str(out), "--set", "n_pairs=64", "--set", "holdout=0",
                 "--set", "ndf_resolution=16", "--region", "0", "0", "2", "2", "--quiet"]) == 0
    assert "held-out PSNR not measured (holdout = 0)" in capsys.readouterr().out
    tex = read_texture(out)
    assert np.all(np.isnan(tex["psnr_holdout"]))
    assert main(["fit", str(noisy.path), "-o", str(out), "--set", "n_pairs=64",
                 "--set", "ndf_resolution=16", "--region", "0", "0", "2", "2", "--quiet"]) == 0
    said = capsys.readouterr().out
    assert "median held-out PSNR" in said and "6 pairs per texel" in said
    tex = read_texture(out)
    assert np.all(np.isfinite(tex["psnr_holdout"])) and tex["psnr_holdout"].dtype == np.float32


def test_benchmark_metrics_report_the_holdout_and_count_nan_as_not_measured():
    from pilefit import bench

    p = {"psnr": np.full((2, 2), 30.0), "converged": np.ones((2, 2)), "kd": np.zeros((2, 2, 3)),
         "psnr_holdout": np.array([[20.0, 24.0], [28.0, np.nan]])}
    assert bench.all_finite(p).all()  # NaN = not measured, by design
    row = bench.point_metrics(p, None, 1.0, 4)
    assert row["psnr_holdout_median"] == 24.0 and row["finite_share"] == 1.0
    assert row["psnr_holdout_p5"] == pytest.approx(np.percentile([20, 24, 28], 5))
    p["psnr_holdout"] = np.array([[np.inf, 24.0], [28.0, 1.0]])
    assert bench.all_finite(p).sum() == 3
    p["psnr_holdout"] = np.full((2, 2), np.nan)
    assert np.isnan(bench.point_metrics(p, None, 1.0, 4)["psnr_holdout_median"])
