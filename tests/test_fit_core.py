"""Per-texel fitting on synthetic eq. 5 data with known ground truth (pilefit.fit.core, lm, init).

Data: pairs drawn from the 151 Dome 1 directions, values = eq. 5 (NumPy reference,
:func:`pilefit.model.eval_brdf`) times cos_i, times (1 + 1 % Gaussian noise). The initial
guess comes from eq. 7-12 on the analytic BRDF (:func:`pilefit.fit.ndf_from_function`), so
the whole chain NDF -> init -> LM is exercised without a BTF file.
"""

from __future__ import annotations

import numpy as np
import pytest

from pilefit.fit import axes_from_ndf, fit_pairs, ndf_from_function, psnr_rmse, resolve_options
from pilefit.btf import dome1_directions
from pilefit.fit.select import select_models
from pilefit.model import eval_brdf, matrix_to_quat, normalize, quat_to_matrix

def dome():
    """The 151 Bonn Dome 1 directions."""
    return dome1_directions()


def random_params(N, rng, sig_range=(0.15, 0.9), tilt=25):
    az = rng.uniform(0, 2 * np.pi, N)
    tl = np.radians(rng.uniform(0, tilt, N))
    n = np.stack([np.sin(tl) * np.cos(az), np.sin(tl) * np.sin(az), np.cos(tl)], 1)
    t = normalize(np.cross(n, rng.normal(size=(N, 3))))
    R = np.stack([t, np.cross(n, t), n], -1)
    sig = np.sort(rng.uniform(*sig_range, (N, 2)), axis=1)
    chroma = rng.uniform(0.5, 1.5, (N, 3))
    return dict(basis=matrix_to_quat(R), sigma=sig, ks=rng.uniform(0.1, 0.5, (N, 1)) * chroma,
                kd=rng.uniform(0.01, 0.05, (N, 1)) * chroma)


def render(params, wi, wo):
    f = eval_brdf(wi, wo, params["basis"][:, None], params["sigma"][:, None], params["ks"][:, None],
                  params["kd"][:, None])
    return f * np.clip(wi[..., 2:3], 0, None)


def make_pairs(params, P, rng, noise=0.01, dirs=None):
    d = dome() if dirs is None else dirs
    N = len(params["basis"])
    wi = d[rng.integers(0, len(d), (N, P))]
    wo = d[rng.integers(0, len(d), (N, P))]
    clean = render(params, wi, wo)
    return wi, wo, clean * (1 + noise * rng.normal(size=clean.shape)), clean


def ndf_init(params, options):
    def brdf(wi, wo):
        return eval_brdf(wi[None], wo[None], params["basis"][:, None], params["sigma"][:, None],
                         params["ks"][:, None], params["kd"][:, None])
    nd = ndf_from_function(brdf, options["ndf_resolution"], options["ndf_samples"], options["seed"])
    basis, sigma = axes_from_ndf(nd)
    return {"basis": basis, "sigma": sigma}


def axis_err(a, b):
    return np.degrees(np.arccos(np.clip(np.abs(np.sum(a * b, -1)), 0, 1)))


def tangent_err(Rf, Rt, sf, st):
    """Angle between the fitted and true fiber tangents modulo the symmetries of S.

    The tangent is the in-plane axis with the smaller sigma (sorting, SPEC 5); its sign is
    irrelevant (D(m) = D(-m)).
    """
    tf = np.where((sf[:, 0] <= sf[:, 1])[:, None], Rf[..., 0], Rf[..., 1])
    tt = np.where((st[:, 0] <= st[:, 1])[:, None], Rt[..., 0], Rt[..., 1])
    return axis_err(tf, tt)


@pytest.fixture(scope="module")
def options():
    return resolve_options(overrides={"ndf_resolution": 32})


@pytest.fixture(scope="module")
def recovery(options):
    rng = np.random.default_rng(11)
    gt = random_params(48, rng)
    wi, wo, vals, clean = make_pairs(gt, 512, rng)
    init = ndf_init(gt, options)
    out = fit_pairs(wi, wo, vals, init, options)
    return gt, wi, wo, vals, clean, init, out


def test_recovery_meets_the_issue_bounds(recovery):
    gt, wi, wo, vals, clean, init, out = recovery
    Rt, Rf = quat_to_matrix(gt["basis"]), quat_to_matrix(out["basis"])
    assert np.median(axis_err(Rf[..., 2], Rt[..., 2])) < 1.0
    assert np.median(tangent_err(Rf, Rt, out["sigma"], gt["sigma"])) < 2.0
    assert np.median(np.abs(np.sort(out["sigma"], 1) / gt["sigma"] - 1)) < 0.05
    assert np.median(np.abs(out["ks"] / gt["ks"] - 1)) < 0.03
    assert np.median(np.abs(out["kd"] / gt["kd"] - 1)) < 0.03
    floor, _ = psnr_rmse(vals, clean)  # PSNR of the noisy data against the truth
    assert np.mean(np.abs(out["psnr"] - floor) < 0.5) >= 0.95
    assert out["converged"].mean() >= 0.95
    assert np.all(out["valid"] == 1) and np.all(out["model"] == 2)


def test_initial_guess_is_already_close(recovery):
    gt, *_, init, out = recovery
    Rt, Ri = quat_to_matrix(gt["basis"]), quat_to_matrix(init["basis"])
    assert np.median(axis_err(Ri[..., 2], Rt[..., 2])) < 15
    assert np.median(tangent_err(Ri, Rt, init["sigma"], gt["sigma"])) < 15


def test_psnr_and_rmse_definition(recovery):
    gt, wi, wo, vals, clean, init, out = recovery
    model = render({k: out[k] for k in ("basis", "sigma", "ks", "kd")}, wi, wo)
    rmse = np.sqrt(np.mean((vals - model) ** 2, axis=(1, 2)))
    np.testing.assert_allclose(out["rmse"], rmse, rtol=1e-6)
    np.testing.assert_allclose(out["psnr"], 20 * np.log10(vals.max(axis=(1, 2)) / rmse), rtol=1e-6)


def test_result_independent_of_batch(recovery, options):
    gt, wi, wo, vals, clean, init, out = recovery
    sub = fit_pairs(wi[5:9], wo[5:9], vals[5:9], {k: v[5:9] for k, v in init.items()}, options)
    for k in ("basis", "sigma", "ks", "kd", "psnr"):
        np.testing.assert_array_equal(sub[k], out[k][5:9])


def test_standard_errors_match_the_scatter_over_noise(options):
    """Gauss-Newton standard errors vs the spread of estimates over 40 noise draws.

    Additive homoscedastic noise, the assumption behind ``s^2 (J^T J)^-1`` (with the
    multiplicative noise of the other tests the highlights are noisier and ks's error is
    underestimated by about 2x).
    """
    rng = np.random.default_rng(5)
    one = random_params(1, rng)
    gt = {k: np.repeat(v, 40, axis=0) for k, v in one.items()}
    d = dome()
    wi = np.repeat(d[rng.integers(0, len(d), (1, 512))], 40, axis=0)
    wo = np.repeat(d[rng.integers(0, len(d), (1, 512))], 40, axis=0)
    clean = render(gt, wi, wo)
    vals = clean + 0.01 * clean.mean() * rng.normal(size=clean.shape)
    out = fit_pairs(wi, wo, vals, {"basis": gt["basis"], "sigma": gt["sigma"]}, options)
    for key, se in (("ks", "stderr_ks"), ("kd", "stderr_kd"), ("sigma", "stderr_sigma")):
        ratio = np.std(out[key], axis=0) / np.median(out[se], axis=0)
        assert np.all((ratio > 0.6) & (ratio < 1.6)), (key, ratio)
    assert np.all(np.isfinite(out["stderr_angle"]))


def test_luminance_mode(options):
    rng = np.random.default_rng(3)
    gt = random_params(12, rng)  # one chromaticity per texel shared by ks and kd, as the authors
    chroma = gt["ks"] / gt["ks"].sum(1, keepdims=True) * 3
    gt["kd"] = gt["kd"].mean(1, keepdims=True) * chroma
    wi, wo, vals, clean = make_pairs(gt, 512, rng)
    out = fit_pairs(wi, wo, vals, {"basis": gt["basis"], "sigma": gt["sigma"]},
                    dict(options, mode="luminance"))
    assert np.median(np.abs(out["ks"] / gt["ks"] - 1)) < 0.03
    assert np.median(np.abs(out["kd"] / gt["kd"] - 1)) < 0.03
    floor, _ = psnr_rmse(vals, clean)
    assert np.mean(np.abs(out["psnr"] - floor) < 0.5) >= 0.9


def test_float32_storage_gives_the_same_fit(recovery, options):
    gt, wi, wo, vals, clean, init, out = recovery
    o32 = fit_pairs(wi[:8], wo[:8], vals[:8], {k: v[:8] for k, v in init.items()},
                    dict(options, dtype="float32"))
    np.testing.assert_allclose(o32["psnr"], out["psnr"][:8], atol=0.05)


def test_extremes_do_not_crash_and_are_flagged(options):
    rng = np.random.default_rng(9)
    gt = random_params(8, rng)
    gt["ks"][0] = 0.0                                  # ks = 0: diffuse only
    gt["sigma"][1] = [0.5, 0.5]                        # isotropic
    gt["sigma"][2] = [0.02, 0.6]                       # needle-like
    gt["sigma"][3] = [2.5, 3.0]                        # pancake (n is the short axis)
    wi, wo, vals, clean = make_pairs(gt, 512, rng)
    vals[4, 7, 1] = np.nan                             # NaN texel
    vals[5] = 0.0                                      # all-zero texel
    wi[6, 3] = np.nan                                  # NaN direction
    held = make_pairs(gt, 64, rng)[:3]                 # held-out pairs: predicted, never fitted
    out = fit_pairs(wi, wo, vals, {"basis": gt["basis"], "sigma": gt["sigma"]}, options, holdout=held)
    for k, v in out.items():
        if k != "psnr_holdout":  # NaN = not measured (an invalid texel), checked below
            assert np.all(np.isfinite(v) | (k.startswith("stderr") and np.isinf(v))), k
    np.testing.assert_array_equal(out["valid"], [1, 1, 1, 1, 0, 0, 0, 1])
    np.testing.assert_array_equal(np.isfinite(out["psnr_holdout"]), out["valid"] > 0)
    assert np.all(out["ks"][4:7] == 0) and np.all(out["psnr"][4:7] == 0)
    floor, _ = psnr_rmse(vals[[0, 1, 2, 3, 7]], clean[[0, 1, 2, 3, 7]])
    assert np.all(out["psnr"][[0, 1, 2, 3, 7]] > floor - 0.5)
    assert np.all(out["ks"][0] < 0.01 * gt["kd"][0].max() + 1e-3)
    # the rotation about n of the isotropic texel is (nearly) unidentified: its standard
    # error is huge compared with that of an anisotropic texel
    assert out["stderr_angle"][1, 2] > 0.1 > 100 * np.median(out["stderr_angle"][[2, 7], 2])
    # neighbours unaffected: fitting the good texels alone gives the same numbers
    good = [0, 1, 2, 3, 7]
    alone = fit_pairs(wi[good], wo[good], vals[good],
                      {"basis": gt["basis"][good], "sigma": gt["sigma"][good]}, options)
    np.testing.assert_array_equal(alone["psnr"], out["psnr"][good])


def test_grazing_only_pairs(options):
    rng = np.random.default_rng(4)
    gt = random_params(6, rng)
    d = dome()
    graz = d[np.degrees(np.arccos(d[:, 2])) > 59]
    wi, wo, vals, clean = make_pairs(gt, 512, rng, dirs=graz)
    out = fit_pairs(wi, wo, vals, ndf_init(gt, options), options)
    floor, _ = psnr_rmse(vals, clean)
    assert np.all(np.isfinite(out["psnr"]))
    assert np.median(out["psnr"] - floor) > -0.5


def test_model_selection_bic(options):
    rng = np.random.default_rng(8)
    gt = random_params(9, rng)
    gt["ks"][:3] = 0.0              # diffuse
    gt["sigma"][3:6] = 0.45         # isotropic
    wi, wo, vals, clean = make_pairs(gt, 512, rng)
    aniso = fit_pairs(wi, wo, vals, {"basis": gt["basis"], "sigma": gt["sigma"]}, options)
    sel = select_models(wi, wo, vals, aniso, dict(options, model_selection="bic"))
    assert list(sel["model"][:3]) == [0, 0, 0]
    assert list(sel["model"][6:]) == [2, 2, 2]
    assert np.sum(sel["model"][3:6] == 1) >= 2
    # a low PSNR target picks the simplest model that reaches it
    sel2 = select_models(wi, wo, vals, aniso, dict(options, model_selection="psnr_target", psnr_target=1.0))
    assert np.all(sel2["model"] == 0)


def test_bad_input_raises(options):
    with pytest.raises(ValueError, match="shape"):
        fit_pairs(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), {}, options)


@pytest.mark.parametrize("solver", ["nlopt:LD_SLSQP", "nlopt:LN_BOBYQA", "nlopt:LD_LBFGS"])
def test_nlopt_solvers_reach_the_lm_minimum(recovery, options, solver):
    gt, wi, wo, vals, clean, init, out = recovery
    sl = slice(0, 6)
    r = fit_pairs(wi[sl], wo[sl], vals[sl], {k: v[sl] for k, v in init.items()}, dict(options, solver=solver))
    assert np.all(np.isfinite(r["psnr"]))
    # SLSQP (analytic gradient) and BOBYQA (derivative-free) reach the LM's PSNR; L-BFGS
    # stops early on some texels (nlopt roundoff), so only most of them
    close = np.abs(r["psnr"] - out["psnr"][sl]) < 0.05
    assert close.mean() >= (0.6 if solver.endswith("LBFGS") else 1.0), (r["psnr"], out["psnr"][sl])


def test_nlopt_gradient_matches_finite_differences(recovery):
    from pilefit.fit import eq5
    from pilefit.fit.core import _state_from_init
    from pilefit.fit.nlopt_solver import _objective

    gt, wi, wo, vals, *_ = recovery
    x0 = _state_from_init(gt, len(wi))
    data = eq5.texel_data(wi[0], wo[0], vals[0], -7.0, 7.0)
    R0 = x0[0, 2:].reshape(3, 3).copy()
    p = np.array([0.1, -0.2, 0.3, x0[0, 0] + 0.1, x0[0, 1] - 0.1])
    g = np.empty(5)
    _objective(R0, p, data, True, g)
    fd = np.empty(5)
    for k in range(5):
        e = np.zeros(5)
        e[k] = 1e-6
        fd[k] = (_objective(R0, p + e, data, False, g.copy()) - _objective(R0, p - e, data, False, g.copy())) / 2e-6
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-9 * np.abs(fd).max())
