"""Importance sampling of the specular lobe (SGGX visible normals): histogram / chi-square tests."""

import numpy as np
import pytest
from scipy import stats

from pilefit import model as M


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def sphere_bins_expected(pdf, n_c, n_p, sub):
    """Probability of each (cos theta, phi) bin over the whole sphere, midpoint rule with sub x sub cells."""
    c = (np.arange(n_c * sub) + 0.5) / (n_c * sub) * 2 - 1
    p = (np.arange(n_p * sub) + 0.5) / (n_p * sub) * 2 * np.pi - np.pi
    C, P = np.meshgrid(c, p, indexing="ij")
    s = np.sqrt(1 - C ** 2)
    w = np.stack([s * np.cos(P), s * np.sin(P), C], -1)
    cell = (2.0 / (n_c * sub)) * (2 * np.pi / (n_p * sub))
    return (pdf(w) * cell).reshape(n_c, sub, n_p, sub).sum(axis=(1, 3))


def chi2_pvalue(samples, expected_prob, n_c, n_p):
    n = len(samples)
    H, _, _ = np.histogram2d(samples[:, 2], np.arctan2(samples[:, 1], samples[:, 0]),
                             [np.linspace(-1, 1, n_c + 1), np.linspace(-np.pi, np.pi, n_p + 1)])
    E = expected_prob * n
    keep = E >= 5  # pool the sparse bins into one
    obs = np.append(H[keep], H[~keep].sum())
    exp = np.append(E[keep], E[~keep].sum())
    if exp[-1] < 5:
        obs, exp = obs[:-1], exp[:-1]
    chi2 = np.sum((obs - exp) ** 2 / exp)
    return stats.chi2.sf(chi2, len(obs) - 1), keep.sum()


CASES = {
    "isotropic-pole": (unit([0, 0, 1.0]), unit([0, 0, 0, 1.0]), (1.0, 1.0)),
    "isotropic-rough-tilted": (unit([0.6, -0.2, 0.5]), unit([0.3, 0.2, 0.1, 0.9]), (0.5, 0.5)),
    "aniso-tilted": (unit([0.5, 0.2, 0.8]), unit([0.3, -0.2, 0.5, 0.8]), (0.1, 0.6)),
    "strong-aniso-tilted-grazing": (unit([0.9, 0.3, 0.15]), unit([0.5, 0.1, -0.3, 0.8]), (0.04, 1.0)),
    "pancake-off-pole": (unit([-0.3, 0.7, 0.4]), unit([0.1, 0.7, 0.0, 0.7]), (2.5, 0.3)),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_sample_specular_chi_square(name):
    wi, q, sig = CASES[name]
    n = 200_000
    rng = np.random.default_rng(sorted(CASES).index(name) + 11)
    wo, pdf = M.sample_specular(np.broadcast_to(wi, (n, 3)), q, sig, rng.random(n), rng.random(n))
    assert np.all(np.isfinite(wo)) and np.all(np.isfinite(pdf)) and np.all(pdf > 0)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(pdf, M.pdf_specular(wi, wo, q, sig), rtol=1e-12)
    n_c, n_p = 16, 32
    expected = sphere_bins_expected(lambda w: M.pdf_specular(wi, w, q, sig), n_c, n_p, 24)
    assert expected.sum() == pytest.approx(1.0, abs=2e-3)  # the pdf integrates to 1 on the sphere
    p, used = chi2_pvalue(wo, expected, n_c, n_p)
    assert used >= 20
    assert p > 1e-3, f"{name}: chi-square p = {p:.2e}"


def test_chi_square_detects_a_wrong_pdf():
    """The test has power: an anisotropic sample is rejected against the isotropic pdf."""
    wi, q, sig = CASES["aniso-tilted"]
    n = 200_000
    rng = np.random.default_rng(3)
    wo, _ = M.sample_specular(np.broadcast_to(wi, (n, 3)), q, (0.12, 0.6), rng.random(n), rng.random(n))
    expected = sphere_bins_expected(lambda w: M.pdf_specular(wi, w, q, sig), 16, 32, 24)
    p, _ = chi2_pvalue(wo, expected, 16, 32)
    assert p < 1e-6


def test_visible_normals_density():
    """m is distributed as max(0, wi.m) D(m) / sigma(wi), and faces wi."""
    wi, q, sig = CASES["aniso-tilted"]
    n = 200_000
    rng = np.random.default_rng(5)
    m = M.sample_visible_normal(np.broadcast_to(wi, (n, 3)), q, sig, rng.random(n), rng.random(n))
    assert np.all(m @ wi >= -1e-12)
    dens = lambda w: np.maximum(w @ wi, 0) * M.ndf(w, q, sig) / M.projected_area(wi, q, sig)
    expected = sphere_bins_expected(dens, 16, 32, 24)
    p, _ = chi2_pvalue(m, expected, 16, 32)
    assert p > 1e-3


def test_below_horizon_samples_are_returned_and_weigh_zero():
    wi, q, sig = CASES["strong-aniso-tilted-grazing"]
    n = 20_000
    rng = np.random.default_rng(6)
    wo, pdf = M.sample_specular(np.broadcast_to(wi, (n, 3)), q, sig, rng.random(n), rng.random(n))
    below = wo[:, 2] <= 0
    assert below.any() and (~below).any()
    f = M.eval_brdf(np.broadcast_to(wi, (n, 3)), wo, q, sig, [1.0] * 3, [0.0] * 3)
    assert np.all(f[below] == 0)
    # the weight f cos_o / pdf is bounded by ks (the lobe is at most the phase function)
    wt = f[~below, 0] * wo[~below, 2] / pdf[~below]
    assert np.all(wt <= 1.0 + 1e-12)
