"""File level: NDF -> init -> fit on a small synthetic BTF file, tile independence, `pilefit fit`."""

import numpy as np
import pytest

from pilefit.fit import estimate_ndf, fit_btf, fit_tile, initial_guess, resolve_options
from pilefit.model import eval_brdf, quat_to_matrix


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from pilefit.btf import CLEAN_EFFECTS, synthesize_dataset

    d = tmp_path_factory.mktemp("fit_tile")
    synthesize_dataset(d, width=6, height=5, states=["center_right"], seed=4, effects=CLEAN_EFFECTS)
    return d


@pytest.fixture(scope="module")
def opts():
    return resolve_options(overrides={"n_pairs": 512, "ndf_resolution": 32})


def test_tile_fit_recovers_the_truth(dataset, opts):
    from pilefit.btf import read_btf
    from pilefit.textures import read_texture

    btf = read_btf(dataset / "center_right.btf")
    truth = read_texture(dataset / "truth" / "center_right.exr")
    nd = estimate_ndf(btf, 0, 0, 6, 5, opts)
    assert nd.shape == (5, 6, 32, 32) and np.all(np.isfinite(nd))
    init = initial_guess(nd, btf, 0, 0, 6, 5, opts)
    res = fit_tile(btf, 0, 0, 6, 5, init, opts)
    assert res["psnr"].shape == (5, 6) and res["kd"].shape == (5, 6, 3)
    Rt = quat_to_matrix(truth["basis"]).reshape(-1, 3, 3)
    Rf = quat_to_matrix(res["basis"]).reshape(-1, 3, 3)
    ang_n = np.degrees(np.arccos(np.abs(np.sum(Rt[..., 2] * Rf[..., 2], -1)).clip(0, 1)))
    assert np.median(ang_n) < 1.0
    np.testing.assert_allclose(np.median(np.abs(np.sort(res["sigma"], -1) / np.sort(truth["sigma"], -1) - 1)),
                               0, atol=0.05)
    assert np.median(np.abs(res["ks"] / truth["ks"] - 1)) < 0.03
    # noise floor on the same pairs: the truth's PSNR over the fitted texel's pairs
    wi, wo, vals = btf.pairs(0, 0, 6, 5, n_pairs=512, seed=opts["seed"])
    model = eval_brdf(wi, wo, truth["basis"][:, :, None], truth["sigma"][:, :, None],
                      truth["ks"][:, :, None], truth["kd"][:, :, None]) * wi[..., 2:3]
    rmse = np.sqrt(np.mean((vals - model) ** 2, axis=(2, 3)))
    floor = 20 * np.log10(vals.max(axis=(2, 3)) / rmse)
    assert np.mean(np.abs(res["psnr"] - floor) < 0.5) >= 0.95


def test_results_do_not_depend_on_the_tile_size(dataset, opts):
    from pilefit.btf import read_btf

    btf = read_btf(dataset / "center_right.btf")
    whole, _ = fit_btf(btf, opts, tile=6)
    tiled, t = fit_btf(btf, opts, tile=2)
    for k in ("basis", "sigma", "ks", "kd", "psnr"):
        np.testing.assert_allclose(tiled[k], whole[k], rtol=1e-9, atol=1e-12, err_msg=k)
    assert set(t) == {"ndf", "pairs", "init", "fit"}


def test_cli_writes_a_texture(dataset, tmp_path, capsys):
    from pilefit.cli import main
    from pilefit.textures import read_texture

    out = tmp_path / "fit.exr"
    rc = main(["fit", str(dataset / "center_right.btf"), "-o", str(out), "--preset", "balanced",
               "--set", "n_pairs=256", "--set", "ndf_resolution=16", "--tile", "3"])
    assert rc == 0
    tex = read_texture(out)
    for k in ("kd", "ks", "basis", "sigma", "psnr", "rmse", "valid", "model", "stderr_angle"):
        assert k in tex
    assert tex["psnr"].shape == (5, 6) and np.all(tex["valid"] == 1)
    assert "texels" in capsys.readouterr().err
    assert main(["fit", str(dataset / "center_right.btf"), "-o", str(out), "--set", "bogus=1"]) == 2
    assert main(["fit", str(tmp_path / "missing.btf"), "-o", str(out)]) == 2


def test_fused_ndf_kernel_matches_the_interpolator(dataset, opts):
    """estimate_ndf (fused gather, cosine folded into the weights) against the BTF package's
    own interpolate_values on f followed by the NumPy estimator ndf_accumulate."""
    from pilefit.btf import BTFInterpolator, interpolate_values, read_btf
    from pilefit.fit.ndf import ndf_accumulate, ndf_sample_pairs

    btf = read_btf(dataset / "center_right.btf")
    R = opts["ndf_resolution"]
    nd = estimate_ndf(btf, 1, 1, 3, 2, opts)
    wi, wo, cell = ndf_sample_pairs(R, opts["ndf_samples"], opts["seed"])
    ip = BTFInterpolator(btf.lights, btf.views)
    blk = btf.block(1, 1, 3, 2, brdf=True).reshape(6, len(btf.views), len(btf.lights), -1)
    f = interpolate_values(blk, *ip.weights(wi, wo))
    ref = ndf_accumulate(f, wi, wo, cell, R).reshape(2, 3, R, R)
    np.testing.assert_allclose(nd, ref, rtol=2e-4, atol=1e-7 * ref.max())
