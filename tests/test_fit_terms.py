"""The fit with light-transport terms (pilefit.fit.eq5_terms, solve, terms_fit)."""

import numpy as np
import pytest

from pilefit.fit import eq5_terms as P
from pilefit.fit.core import fit_pairs
from pilefit.fit.options import resolve_options
from pilefit.fit.solve import fit_batch_terms, tie_matrix
from pilefit.fit.terms_fit import MIN_GRAZING_PAIRS, UNIDENTIFIED_BITS, fit_terms
from pilefit.model import quat_to_matrix
from pilefit.params import predict
from pilefit.btf.directions import dome1_directions


def _pairs(N, n_pairs, seed, min_cos=0.0):
    """Random (light, view) pairs of the Bonn dome per texel: wi, wo (N, P, 3)."""
    rng = np.random.default_rng(seed)
    d = dome1_directions()
    d = d[d[:, 2] > min_cos]
    li = rng.integers(0, len(d), (N, n_pairs))
    vi = rng.integers(0, len(d), (N, n_pairs))
    return d[li], d[vi]


def _truth(N, seed, s=0.5, m=0.05, w=0.0):
    rng = np.random.default_rng(seed)
    # bases with n within ~35 deg of +z (a pile, not a wall): small rotations about random axes
    axis = rng.normal(size=(N, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = rng.uniform(0, 0.3, N)
    q = np.concatenate([axis * np.sin(half)[:, None], np.cos(half)[:, None]], axis=1)
    return {"basis": q, "sigma": rng.uniform(0.2, 0.6, (N, 2)), "ks": rng.uniform(0.3, 1.0, (N, 3)),
            "kd": rng.uniform(0.05, 0.3, (N, 3)), "masking": np.full(N, s), "multiscatter": np.full(N, m),
            "lobe2": np.full(N, w)}


def _data(N=24, n_pairs=1024, seed=0, noise=0.01, **kw):
    wi, wo = _pairs(N, n_pairs, seed)
    truth = _truth(N, seed + 1, **kw)
    y = predict(wi, wo, truth)
    y = y * (1 + noise * np.random.default_rng(seed + 2).standard_normal(y.shape))
    return wi, wo, y, truth


def _state(truth, i, s, m, w=0.0):
    x = np.zeros(14)
    x[:2] = np.log(truth["sigma"][i])
    x[2:11] = quat_to_matrix(truth["basis"][i]).ravel()
    x[11], x[12], x[13] = s, m, w
    return x


@pytest.mark.parametrize("lobe", [False, True])
def test_linearize_gradient_matches_finite_differences(lobe):
    wi, wo, y, truth = _data(N=3, n_pairs=400, seed=3, w=0.3 if lobe else 0.0)
    for i in range(3):
        d = P.texel_data(wi[i], wo[i], y[i] * 1.3, -7.0, 7.0, lobe)  # off the optimum: a real gradient
        x = _state(truth, i, 0.3, 0.2, 0.4 if lobe else 0.0)
        JtJ = np.zeros((8, 8))
        g = np.zeros(8)
        c0 = P.linearize(x, d, JtJ, g)
        assert np.isclose(c0, P.cost(x, d), rtol=1e-10)
        if not lobe:  # w is not evaluated: its row is 0
            assert np.all(JtJ[7] == 0) and g[7] == 0
        xt = np.empty(14)
        for j in range(8 if lobe else 7):
            e = np.zeros(8)
            h = 1e-6
            e[j] = h
            P.retract(x, e, d, xt)
            cp = P.cost(xt, d)
            e[j] = -h
            P.retract(x, e, d, xt)
            cm = P.cost(xt, d)
            fd = (cp - cm) / (2 * h)
            assert fd == pytest.approx(g[j], rel=1e-4, abs=1e-8 * max(1.0, abs(c0))), (i, j)
        # Gauss-Newton matrix: symmetric positive semi-definite
        assert np.allclose(JtJ, JtJ.T)
        assert np.linalg.eigvalsh(JtJ).min() > -1e-9 * np.abs(JtJ).max()


def test_terms_fit_recovers_known_terms():
    wi, wo, y, truth = _data(N=16, n_pairs=1024, seed=5)
    opts = resolve_options("balanced", {"terms": "all", "n_pairs": 1024})
    base = fit_pairs(wi, wo, y, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    out = fit_terms(wi, wo, y, base, opts)
    bits = out["terms"].astype(int)
    assert np.all(bits & 3 == 3)
    # lobe2 is not in the data: dropped at most texels (the 1 % noise is relative, which the BIC
    # does not assume), and small where kept
    assert np.mean(bits & 4 > 0) <= 0.25 and np.all(out["lobe2"] < 0.1)
    assert np.median(np.abs(out["masking"] - 0.5)) < 0.02
    assert np.median(np.abs(out["multiscatter"] - 0.05)) < 0.005
    kd_rel = np.abs(out["kd"] - truth["kd"]) / truth["kd"]
    base_kd_rel = np.abs(base["kd"] - truth["kd"]) / truth["kd"]
    assert np.median(kd_rel) < 0.05 < np.median(base_kd_rel)
    assert np.median(out["psnr"]) > np.median(base["psnr"]) + 3
    for k in ("psnr", "rmse", "stderr_kd", "stderr_ks", "stderr_sigma", "stderr_angle"):
        assert np.isfinite(out[k]).all(), k


def test_clean_data_keeps_eq5_mostly_and_loses_no_accuracy():
    wi, wo, y, truth = _data(N=24, n_pairs=1024, seed=7, s=0.0, m=0.0)
    opts = resolve_options("balanced", {"terms": "all", "n_pairs": 1024})
    base = fit_pairs(wi, wo, y, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    out = fit_terms(wi, wo, y, base, opts)
    bits = out["terms"].astype(int) & 7
    assert (bits == 0).mean() >= 0.75  # eq. 5 is enough for most texels
    for k in ("kd", "ks", "sigma"):
        e_out = np.median(np.abs(out[k] - truth[k]) / truth[k])
        e_base = np.median(np.abs(base[k] - truth[k]) / truth[k])
        assert e_out <= 1.2 * e_base + 1e-3, k
    # where no term is kept the texel is the eq. 5 fit, bit for bit
    same = bits == 0
    for k in ("kd", "ks", "basis", "sigma", "psnr"):
        assert np.array_equal(out[k][same], base[k][same])
    assert np.all(out["masking"][same] == 0) and np.all(out["multiscatter"][same] == 0)
    assert np.all(out["lobe2"][same] == 0)


def test_unidentifiable_terms_are_flagged_and_left_out():
    N = 6
    wi, wo, _, truth = _data(N=N, n_pairs=512, seed=9)
    truth["ks"][:3] = 0.0  # diffuse texels: m ks cannot be seen
    y = predict(wi, wo, truth)
    opts = resolve_options("balanced", {"terms": "all", "term_selection": "always", "n_pairs": 512})
    base = fit_pairs(wi, wo, y, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    base["ks"][:3] = 0.0
    out = fit_terms(wi, wo, y, base, opts)
    bits = out["terms"].astype(int)
    assert np.all(bits[:3] & UNIDENTIFIED_BITS["multiscatter"])
    assert np.all((bits[:3] & 2) == 0) and np.all(out["multiscatter"][:3] == 0)
    assert np.all(bits[:3] & UNIDENTIFIED_BITS["lobe2"]) and np.all(out["lobe2"][:3] == 0)
    # no grazing pair: the masking term cannot be identified
    wi2, wo2 = _pairs(N, 512, 11, min_cos=0.5)
    y2 = predict(wi2, wo2, truth)
    base2 = fit_pairs(wi2, wo2, y2, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    out2 = fit_terms(wi2, wo2, y2, base2, opts)
    bits2 = out2["terms"].astype(int)
    assert np.all(bits2 & UNIDENTIFIED_BITS["masking"]) and np.all((bits2 & 1) == 0)
    assert MIN_GRAZING_PAIRS > 0


def test_terms_fit_is_finite_at_the_extremes():
    """Sharp and flat lobes, s = 1, m at its bound, grazing-only pairs, zero data."""
    N = 5
    wi, wo = _pairs(N, 256, 13)
    truth = _truth(N, 14)
    truth["sigma"][0] = (1e-3, 1e-3)
    truth["sigma"][1] = (1e3, 1e3)
    truth["masking"][2] = 1.0
    truth["multiscatter"][3] = 1.0
    y = predict(wi, wo, truth)
    y[4] = 0.0  # no positive value: an invalid texel
    wi[1, :, 2] = np.maximum(wi[1, :, 2], 1e-9)  # grazing directions
    opts = resolve_options("balanced", {"terms": "all", "term_selection": "always", "n_pairs": 256})
    base = fit_pairs(wi, wo, y, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    out = fit_terms(wi, wo, y, base, opts)
    for k, v in out.items():
        if k == "psnr_holdout":  # no held-out pairs given: NaN, "not measured"
            continue
        if k.startswith("stderr_"):  # inf is the documented "not determined by the data"
            assert not np.isnan(v).any() and np.all(v >= 0), k
        else:
            assert np.isfinite(v).all(), k
    assert out["valid"][4] == 0 and out["terms"][4] == 0


def test_lm_driver_respects_bounds():
    wi, wo, y, truth = _data(N=4, n_pairs=512, seed=15, s=1.0, m=1.0)
    y = y * 0 + predict(wi, wo, dict(truth, masking=np.ones(4), multiscatter=np.full(4, 3.0)))
    x0 = np.stack([_state(truth, i, 0.0, 0.0) for i in range(4)])
    x = x0.copy()
    ks = np.zeros((4, 3))
    kd = np.zeros((4, 3))
    c = np.zeros(4)
    it = np.zeros(4, np.int64)
    st = np.zeros(4, np.int64)
    fit_batch_terms(wi, wo, y, x0, np.ones(4, bool), tie_matrix(True, True), 100, 1e-10, 1e-10, 1e-12,
                    np.log(1e-3), np.log(1e3), x, ks, kd, c, it, st, np.zeros((4, 8, 8)))
    assert np.all((x[:, 11] >= 0) & (x[:, 11] <= 1) & (x[:, 12] >= 0) & (x[:, 12] <= 1))
    # the second lobe at its upper bound: w stays in [0, 1]
    y = predict(wi, wo, dict(truth, masking=np.zeros(4), multiscatter=np.zeros(4), lobe2=np.ones(4)))
    x = x0.copy()
    fit_batch_terms(wi, wo, y, x0, np.ones(4, bool), tie_matrix(False, False, True), 100, 1e-10, 1e-10, 1e-12,
                    np.log(1e-3), np.log(1e3), x, ks, kd, c, it, st, np.zeros((4, 8, 8)))
    assert np.all((x[:, 13] >= 0) & (x[:, 13] <= 1)) and np.all(np.isfinite(x)) and np.all(st >= 0)
    assert np.median(x[:, 13]) > 0.9
    assert np.all(np.isfinite(x)) and np.all(st >= 0)


def test_options_check_terms():
    assert resolve_options(None, {"terms": "multiscatter,masking"})["terms"] == "masking+multiscatter"
    assert resolve_options(None, {"terms": "all"})["terms"] == "masking+multiscatter+lobe2"
    assert resolve_options(None, {"terms": "lobe2+masking"})["terms"] == "masking+lobe2"
    assert resolve_options(None)["terms"] == "none"
    with pytest.raises(ValueError, match="option 'terms'.*shine"):
        resolve_options(None, {"terms": "shine"})
    with pytest.raises(ValueError, match="'lm' solver only"):
        resolve_options(None, {"terms": "masking", "solver": "nlopt:LD_LBFGS"})
    with pytest.raises(ValueError, match="term_selection"):
        resolve_options(None, {"term_selection": "vote"})


def test_holdout_selection_needs_held_out_pairs():
    wi, wo, y, truth = _data(N=2, n_pairs=256, seed=17)
    opts = resolve_options("balanced", {"terms": "all", "term_selection": "holdout"})
    base = fit_pairs(wi, wo, y, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    with pytest.raises(ValueError, match="needs held-out pairs"):
        fit_terms(wi, wo, y, base, opts)


def test_one_term_at_its_bound_does_not_hide_the_other():
    """Masking only in the data: with both terms requested, m stops at 0 and s is still kept."""
    wi, wo, y, truth = _data(N=12, n_pairs=1024, seed=19, s=0.5, m=0.0)
    opts = resolve_options("balanced", {"terms": "all", "n_pairs": 1024})
    base = fit_pairs(wi, wo, y, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    out = fit_terms(wi, wo, y, base, opts)
    bits = out["terms"].astype(int)
    assert np.all(bits & 1)
    assert np.mean((bits & 2) > 0) <= 0.25
    assert np.median(np.abs(out["masking"] - 0.5)) < 0.02


def test_second_lobe_is_recovered_where_the_data_have_it():
    """Data with a second lobe (w = 0.4) and no other term: lobe2 is kept, w and the albedos
    come back, and eq. 5 alone is visibly biased."""
    wi, wo, y, truth = _data(N=16, n_pairs=1024, seed=23, s=0.0, m=0.0, w=0.4)
    truth["sigma"][:] = np.random.default_rng(24).uniform(0.15, 0.35, (16, 2))  # lobes well apart
    y = predict(wi, wo, truth) * (1 + 0.01 * np.random.default_rng(25).standard_normal(y.shape))
    opts = resolve_options("balanced", {"terms": "all", "n_pairs": 1024})
    base = fit_pairs(wi, wo, y, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    out = fit_terms(wi, wo, y, base, opts)
    bits = out["terms"].astype(int)
    assert np.mean(bits & 4 > 0) >= 0.9
    assert np.median(np.abs(out["lobe2"] - 0.4)) < 0.03
    for k in ("ks", "sigma"):
        e_out = np.median(np.abs(out[k] - truth[k]) / truth[k])
        e_base = np.median(np.abs(base[k] - truth[k]) / truth[k])
        assert e_out < 0.05 < e_base, (k, e_out, e_base)
    assert np.median(out["psnr"]) > np.median(base["psnr"]) + 3
    # the prediction with the fitted second lobe is the data's
    assert np.median(out["psnr"]) > 35


def test_second_lobe_is_not_identifiable_at_an_isotropic_lobe():
    N = 4
    wi, wo, _, truth = _data(N=N, n_pairs=512, seed=27)
    truth["sigma"][:] = 1.0  # sigma ** LOBE2_EXPONENT = sigma: one lobe
    y = predict(wi, wo, truth)
    opts = resolve_options("balanced", {"terms": "lobe2", "term_selection": "always", "n_pairs": 512})
    base = fit_pairs(wi, wo, y, {"basis": truth["basis"], "sigma": truth["sigma"]}, opts)
    base["sigma"][:] = 1.0
    out = fit_terms(wi, wo, y, base, opts)
    bits = out["terms"].astype(int)
    assert np.all(bits & UNIDENTIFIED_BITS["lobe2"]) and np.all((bits & 4) == 0)
    assert np.all(out["lobe2"] == 0)
