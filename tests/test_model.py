"""Tests of the NumPy reference of eq. 5 (pilefit.model): identities, oracles, derivatives, extremes."""

import numpy as np
import pytest
from scipy.linalg import expm

from pilefit import model as M

RNG_SEED = 20161


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def upper_dirs(rng, n):
    """Random unit directions in the upper hemisphere (z > 0.02)."""
    v = unit(rng.normal(size=(n, 3)))
    v[:, 2] = np.abs(v[:, 2]) + 0.02
    return unit(v)


def random_params(rng, n, lo=0.05, hi=1.5):
    q = unit(rng.normal(size=(n, 4)))
    s = rng.uniform(lo, hi, size=(n, 2))
    return q, s


# ---------------------------------------------------------------- independent generic-S formula


def generic_specular(wi, wo, S):
    """Eq. 5 specular term from a general SPD matrix S, written from the textbook formulas
    (D = 1/(pi sqrt(det S) (m^T S^-1 m)^2), sigma = sqrt(w^T S w)) -- independent of model.ndf."""
    h = unit(wi + wo)
    Sinv = np.linalg.inv(S)
    det = np.linalg.det(S)
    D = 1.0 / (np.pi * np.sqrt(det) * np.einsum("...i,...ij,...j->...", h, Sinv, h) ** 2)
    si = np.sqrt(np.einsum("...i,...ij,...j->...", wi, S, wi))
    so = np.sqrt(np.einsum("...i,...ij,...j->...", wo, S, wo))
    return D / (4 * (so * wi[..., 2] + si * wo[..., 2]))


def test_ndf_matches_textbook_formula_and_scale_invariance():
    rng = np.random.default_rng(RNG_SEED)
    wi, wo = upper_dirs(rng, 500), upper_dirs(rng, 500)
    q, s = random_params(rng, 500)
    S = M.sggx_matrix(q, s)
    ref = generic_specular(wi, wo, S)
    np.testing.assert_allclose(M.eval_specular(wi, wo, q, s), ref, rtol=1e-10)
    # scale invariance: D(cS) = sqrt(c) D(S) and sigma(cS) = sqrt(c) sigma(S): f unchanged
    for c in (1e-3, 0.37, 12.0, 1e4):
        np.testing.assert_allclose(generic_specular(wi, wo, c * S), ref, rtol=1e-10)
    # and D itself scales as sqrt(c) (SPEC 1)
    h = unit(wi + wo)
    Sinv = np.linalg.inv(S)
    D = lambda SS, Si: 1 / (np.pi * np.sqrt(np.linalg.det(SS)) * np.einsum("...i,...ij,...j->...", h, Si, h) ** 2)
    np.testing.assert_allclose(D(4 * S, Sinv / 4), 2 * D(S, Sinv), rtol=1e-12)
    np.testing.assert_allclose(M.ndf(h, q, s), D(S, Sinv), rtol=1e-10)


def test_reciprocity():
    rng = np.random.default_rng(RNG_SEED + 1)
    wi, wo = upper_dirs(rng, 1000), upper_dirs(rng, 1000)
    q, s = random_params(rng, 1000, 0.01, 3.0)
    ks, kd = rng.uniform(size=(1000, 3)), rng.uniform(size=(1000, 3))
    a = M.eval_brdf(wi, wo, q, s, ks, kd)
    b = M.eval_brdf(wo, wi, q, s, ks, kd)
    np.testing.assert_allclose(a, b, rtol=1e-12)
    # with a Fresnel factor too (F(h.wi) = F(h.wo))
    np.testing.assert_allclose(M.eval_brdf(wi, wo, q, s, ks, kd, ior=1.5),
                               M.eval_brdf(wo, wi, q, s, ks, kd, ior=1.5), rtol=1e-12)


@pytest.mark.parametrize("sig", [(1.0, 1.0), (0.3, 0.7), (0.5, 1.4)])
def test_ndf_normalisation_monte_carlo(sig):
    """SPEC 1: integral over the sphere of max(0, w.m) D(m) dm = sigma(w), uniform-sphere MC."""
    rng = np.random.default_rng(RNG_SEED + 2)
    n = 400_000
    m = unit(rng.normal(size=(n, 3)))
    q = unit(np.array([0.2, -0.4, 0.3, 0.8]))
    for w in unit(np.array([[0, 0, 1.0], [0.6, -0.3, 0.2], [1.0, 0.0, 0.0], [-0.2, 0.9, -0.5]])):
        vals = np.maximum(m @ w, 0) * M.ndf(m, q, sig) * 4 * np.pi
        est, err = vals.mean(), vals.std() / np.sqrt(n)
        assert abs(est - M.projected_area(w, q, sig)) < 5 * err + 1e-12
        assert err < 0.01 * est


def test_isotropic_ndf_is_one_over_pi():
    assert np.allclose(M.ndf(unit(np.array([0.3, 0.1, -0.5])), [0, 0, 0, 1], [1, 1]), 1 / np.pi)


def test_lommel_seeliger_special_case():
    rng = np.random.default_rng(RNG_SEED + 3)
    wi, wo = upper_dirs(rng, 300), upper_dirs(rng, 300)
    q, _ = random_params(rng, 300)
    ks = rng.uniform(size=(300, 3))
    f = M.eval_brdf(wi, wo, q, np.ones((300, 2)), ks, np.zeros(3))
    ls = ks / (4 * np.pi * (wi[:, 2] + wo[:, 2]))[:, None]
    np.testing.assert_allclose(f, ls, rtol=1e-12)


def test_symmetry_variants_sign_flips_and_axis_swaps():
    rng = np.random.default_rng(RNG_SEED + 4)
    n = 200
    wi, wo = upper_dirs(rng, n), upper_dirs(rng, n)
    q, s = random_params(rng, n)
    ks, kd = rng.uniform(size=(n, 3)), rng.uniform(size=(n, 3))
    ref = M.eval_brdf(wi, wo, q, s, ks, kd)
    var = M.symmetry_variants(q)
    for k in range(4):
        np.testing.assert_allclose(M.eval_brdf(wi, wo, var[:, k], s, ks, kd), ref, rtol=1e-11)
        np.testing.assert_allclose(M.eval_brdf(wi, wo, -var[:, k], s, ks, kd), ref, rtol=1e-11)
    # every single column sign flip (improper matrices too), given as a 3x3 basis
    R = M.quat_to_matrix(q)
    for signs in np.array(np.meshgrid([1, -1], [1, -1], [1, -1])).reshape(3, -1).T:
        np.testing.assert_allclose(M.eval_specular(wi, wo, R * signs, s), M.eval_specular(wi, wo, q, s),
                                   rtol=1e-11)
    # swapping t and b together with their sigmas (a 90-degree turn about n)
    q90 = M.quat_multiply(q, [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    np.testing.assert_allclose(M.eval_brdf(wi, wo, q90, s[:, ::-1], ks, kd), ref, rtol=1e-11)
    # swapping t and n (sigma_n is fixed at 1, so rescale S: scale invariance)
    Rtn = R[:, :, [2, 1, 0]]
    sx, sy = s[:, 0], s[:, 1]
    s_tn = np.stack([1 / sx, sy / sx], -1)
    np.testing.assert_allclose(M.eval_specular(wi, wo, Rtn, s_tn), M.eval_specular(wi, wo, q, s), rtol=1e-10)


def test_isotropic_S_independent_of_rotation():
    rng = np.random.default_rng(RNG_SEED + 5)
    wi, wo = upper_dirs(rng, 100), upper_dirs(rng, 100)
    q, _ = random_params(rng, 100)
    f1 = M.eval_specular(wi, wo, q, [1.0, 1.0])
    f0 = M.eval_specular(wi, wo, [0, 0, 0, 1.0], [1.0, 1.0])
    np.testing.assert_allclose(f1, f0, rtol=1e-12)
    # sx = sy: the rotation about n is undefined and does not matter
    qz = M.quat_multiply(q, [0, 0, np.sin(0.3), np.cos(0.3)])
    np.testing.assert_allclose(M.eval_specular(wi, wo, qz, [0.4, 0.4]), M.eval_specular(wi, wo, q, [0.4, 0.4]),
                               rtol=1e-11)


# ---------------------------------------------------------------- Mitsuba 3 oracle


@pytest.fixture(scope="module")
def mi():
    mitsuba = pytest.importorskip("mitsuba")
    mitsuba.set_variant("scalar_rgb")
    return mitsuba


@pytest.mark.parametrize("ax,ay", [(0.3, 0.3), (0.1, 0.6), (0.8, 0.05), (1.0, 1.0)])
def test_against_mitsuba_anisotropic_ggx(mi, ax, ay):
    """S = diag(ax^2, ay^2, 1): D = GGX(ax, ay); sigma/cos = 1 + 2 Lambda; f = 0.5 D G2 / (4 cos cos)."""
    rng = np.random.default_rng(RNG_SEED + 6)
    dist = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, ax, ay)
    basis = [0, 0, 0, 1.0]
    sig = [ax, ay]
    for _ in range(60):
        wi, wo = upper_dirs(rng, 2)
        h = unit(wi + wo)
        d_mi = dist.eval(mi.Vector3f(*h))
        assert M.ndf(h, basis, sig) == pytest.approx(d_mi, rel=2e-5)
        lam = []
        for w in (wi, wo):
            g1 = dist.smith_g1(mi.Vector3f(*w), mi.Vector3f(*h))
            lam.append(1.0 / g1 - 1.0)
            assert M.projected_area(w, basis, sig) / w[2] == pytest.approx(1 + 2 * lam[-1], rel=2e-5)
        g2 = 1.0 / (1.0 + lam[0] + lam[1])
        ref = 0.5 * d_mi * g2 / (4 * wi[2] * wo[2])
        assert M.eval_specular(wi, wo, basis, sig) == pytest.approx(ref, rel=5e-5)


def test_against_mitsuba_basis_turned_about_normal(mi):
    """A basis turned by alpha about z: D(m) is Mitsuba's GGX(ax, ay) at the counter-turned m."""
    rng = np.random.default_rng(RNG_SEED + 15)
    ax, ay = 0.12, 0.5
    dist = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, ax, ay)
    for alpha in (0.3, 1.2, -2.0):
        q = [0.0, 0.0, np.sin(alpha / 2), np.cos(alpha / 2)]
        c, s_ = np.cos(alpha), np.sin(alpha)
        for _ in range(20):
            wi, wo = upper_dirs(rng, 2)
            h = unit(wi + wo)
            hl = np.array([c * h[0] + s_ * h[1], -s_ * h[0] + c * h[1], h[2]])
            assert M.ndf(h, q, [ax, ay]) == pytest.approx(dist.eval(mi.Vector3f(*hl)), rel=2e-5)
            wil = np.array([c * wi[0] + s_ * wi[1], -s_ * wi[0] + c * wi[1], wi[2]])
            lam = 1.0 / dist.smith_g1(mi.Vector3f(*wil), mi.Vector3f(*hl)) - 1.0
            assert M.projected_area(wi, q, [ax, ay]) / wi[2] == pytest.approx(1 + 2 * lam, rel=2e-5)


# ---------------------------------------------------------------- albedo


def hemisphere_quadrature(n_theta=400, n_phi=800):
    """Midpoint rule in (cos theta, phi) over the upper hemisphere: directions and weights (sr)."""
    c = (np.arange(n_theta) + 0.5) / n_theta
    p = (np.arange(n_phi) + 0.5) / n_phi * 2 * np.pi
    C, P = np.meshgrid(c, p, indexing="ij")
    s = np.sqrt(1 - C ** 2)
    w = np.stack([s * np.cos(P), s * np.sin(P), C], -1).reshape(-1, 3)
    return w, np.full(len(w), (1.0 / n_theta) * (2 * np.pi / n_phi))


@pytest.mark.parametrize("sig,q", [((1.0, 1.0), (0, 0, 0, 1)), ((0.2, 0.8), (0.3, 0.1, 0.2, 0.9)),
                                   ((0.5, 0.5), (0, 0, 0, 1)), ((0.15, 1.0), (0.7, 0, 0, 0.7)),
                                   ((2.0, 3.0), (0.1, 0.5, -0.2, 0.8))])
def test_directional_albedo_below_one(sig, q):
    wo, dw = hemisphere_quadrature()
    rng = np.random.default_rng(RNG_SEED + 7)
    for theta in np.deg2rad([0.0, 30.0, 60.0, 80.0, 89.0]):
        wi = np.array([np.sin(theta), 0.0, np.cos(theta)])
        f = M.eval_specular(wi, wo, unit(q), sig)
        albedo = np.sum(f * wo[:, 2] * dw)
        assert 0.0 < albedo < 1.0
        # cross-check the quadrature with importance sampling (independent estimator)
        n = 100_000
        ws, pdf = M.sample_specular(np.broadcast_to(wi, (n, 3)),
                                    unit(q), sig, rng.random(n), rng.random(n))
        wt = np.where(ws[:, 2] > 0, M.eval_specular(np.broadcast_to(wi, (n, 3)), ws, unit(q), sig)
                      * ws[:, 2] / pdf, 0.0)
        assert albedo == pytest.approx(wt.mean(), abs=5 * wt.std() / np.sqrt(n) + 2e-3)


# ---------------------------------------------------------------- derivatives


def _fd(fun, x, eps):
    g = []
    for k in range(len(x)):
        d = np.zeros(len(x))
        d[k] = eps
        g.append((fun(x + d) - fun(x - d)) / (2 * eps))
    return np.stack(g, -1)


@pytest.mark.parametrize("ior", [None, 1.5])
def test_specular_gradient_vs_finite_differences(ior):
    rng = np.random.default_rng(RNG_SEED + 8)
    n = 200
    wi, wo = upper_dirs(rng, n), upper_dirs(rng, n)
    q, s = random_params(rng, n, 0.08, 1.5)
    R = M.quat_to_matrix(q)
    f, g = M.specular_gradient(wi, wo, q, s, ior=ior)
    np.testing.assert_allclose(f, M.eval_specular(wi, wo, q, s, ior=ior), rtol=1e-12)

    def fun(x):
        Rp = R @ M.so3_exp(np.broadcast_to(x[:3], (n, 3)))
        return M.eval_specular(wi, wo, Rp, s + x[3:], ior=ior)

    fd = _fd(fun, np.zeros(5), 1e-6)
    scale = np.abs(g).max(axis=-1, keepdims=True)
    np.testing.assert_allclose(g / scale, fd / scale, atol=2e-6)
    assert np.all(np.abs(g).max(axis=-1) > 0)


def test_local_rotation_convention_matches_scipy_expm():
    v = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(M.so3_exp(v), expm(M.so3_hat(v)), atol=1e-14)
    np.testing.assert_allclose(M.so3_exp(v * 1e-7), expm(M.so3_hat(v * 1e-7)), atol=1e-15)
    np.testing.assert_allclose(M.so3_hat(v) @ [1.0, 2.0, 3.0], np.cross(v, [1.0, 2.0, 3.0]))


def test_right_jacobian_chain_rule():
    """Parameterisation R(v) = R0 expm([v]_x) around an initial basis: dg/dv = grad(R(v)) @ J_r(v)."""
    rng = np.random.default_rng(RNG_SEED + 9)
    n = 50
    wi, wo = upper_dirs(rng, n), upper_dirs(rng, n)
    q, s = random_params(rng, n, 0.1, 1.2)
    R0 = M.quat_to_matrix(q)
    for v in (np.array([0.4, -0.7, 1.1]), np.array([2e-5, 1e-5, -3e-5]), np.array([0.0, 0.0, 2.9])):
        Rv = R0 @ M.so3_exp(v)
        _, g = M.specular_gradient(wi, wo, Rv, s)
        ana = g[:, :3] @ M.so3_right_jacobian(v)
        fd = _fd(lambda x: M.eval_specular(wi, wo, R0 @ M.so3_exp(x), s), v, 1e-6)
        scale = np.abs(ana).max(axis=-1, keepdims=True)
        np.testing.assert_allclose(ana / scale, fd / scale, atol=5e-6)


def test_eval_brdf_gradient_ks_kd_and_layout():
    rng = np.random.default_rng(RNG_SEED + 10)
    n = 100
    wi, wo = upper_dirs(rng, n), upper_dirs(rng, n)
    wo[:5, 2] = -0.1  # below the horizon: documented zero
    q, s = random_params(rng, n)
    ks, kd = rng.uniform(size=(n, 3)), rng.uniform(size=(n, 3))
    f, g = M.eval_brdf_gradient(wi, wo, q, s, ks, kd)
    assert f.shape == (n, 3) and g.shape == (n, 3, 7)
    np.testing.assert_allclose(f, M.eval_brdf(wi, wo, q, s, ks, kd), rtol=1e-13)
    eps = 1e-6
    for c in range(3):
        d = np.zeros(3)
        d[c] = eps
        fd_ks = (M.eval_brdf(wi, wo, q, s, ks + d, kd) - M.eval_brdf(wi, wo, q, s, ks - d, kd))[:, c] / (2 * eps)
        fd_kd = (M.eval_brdf(wi, wo, q, s, ks, kd + d) - M.eval_brdf(wi, wo, q, s, ks, kd - d))[:, c] / (2 * eps)
        np.testing.assert_allclose(g[:, c, 5], fd_ks, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(g[:, c, 6], fd_kd, rtol=1e-6, atol=1e-9)
    _, gs = M.specular_gradient(wi, wo, q, s)
    np.testing.assert_allclose(g[:, :, :5], ks[:, :, None] * gs[:, None, :], rtol=1e-14)
    assert np.all(g[:5] == 0) and np.all(f[:5] == 0)


# ---------------------------------------------------------------- extremes


def test_grazing_8999_degrees_finite():
    th = np.deg2rad(89.99)
    q = unit([0.2, 0.1, -0.3, 0.9])
    for phi_o in np.deg2rad([0.0, 90.0, 180.0, 37.0]):
        wi = np.array([np.sin(th), 0, np.cos(th)])
        wo = np.array([np.sin(th) * np.cos(phi_o), np.sin(th) * np.sin(phi_o), np.cos(th)])
        for sig in ([1, 1], [0.1, 0.9], [1e-4, 1.0], [0.3, 0.3]):
            f = M.eval_brdf(wi, wo, q, sig, [1, 1, 1], [0.1, 0.1, 0.1])
            v, g = M.specular_gradient(wi, wo, q, sig)
            assert np.all(np.isfinite(f)) and np.all(f >= 0.1 / np.pi - 1e-15)
            assert np.isfinite(v) and np.all(np.isfinite(g))
    # exactly at the horizon (90 deg): the documented zero
    assert np.all(M.eval_brdf([1, 0, 0], [0, 1, 0.5], q, [0.3, 0.5], [1] * 3, [1] * 3) == 0)


def test_h_at_horizon_finite():
    """wi = wo both at 89.99 deg: h is 0.01 deg above the horizon."""
    th = np.deg2rad(89.99)
    w = np.array([np.sin(th), 0, np.cos(th)])
    for q in (unit([0, 0, 0, 1]), unit([1, 0, 0, 1]), unit([0, 1, 0, 1])):
        for sig in ([0.01, 1], [1e-4, 1e-4], [1, 1], [100.0, 0.01]):
            f = M.eval_specular(w, w, q, sig)
            assert np.isfinite(f) and f >= 0


@pytest.mark.parametrize("ratio", [1e-4, 1e-2, 1.0, 1e2, 1e4])
def test_sigma_ratios_finite(ratio):
    rng = np.random.default_rng(RNG_SEED + 11)
    n = 500
    wi, wo = upper_dirs(rng, n), upper_dirs(rng, n)
    q, _ = random_params(rng, n)
    for base in (1e-2, 1.0):
        sig = np.array([base, base * ratio])
        f = M.eval_brdf(wi, wo, q, sig, np.ones(3), np.zeros(3))
        v, g = M.specular_gradient(wi, wo, q, sig)
        assert np.all(np.isfinite(f)) and np.all(f >= 0)
        assert np.all(np.isfinite(g))
    # also the needle limit sx = 0 exactly: finite (the NDF is concentrated on a circle)
    f = M.eval_brdf(wi, wo, q, [0.0, 1.0], np.ones(3), np.zeros(3))
    assert np.all(np.isfinite(f)) and np.all(f >= 0)


def test_ks_zero_is_lambert():
    rng = np.random.default_rng(RNG_SEED + 12)
    wi, wo = upper_dirs(rng, 50), upper_dirs(rng, 50)
    q, s = random_params(rng, 50)
    kd = rng.uniform(size=(50, 3))
    np.testing.assert_array_equal(M.eval_brdf(wi, wo, q, s, np.zeros(3), kd), kd / np.pi)
    f, g = M.eval_brdf_gradient(wi, wo, q, s, np.zeros(3), kd)
    assert np.all(g[..., :5] == 0) and np.all(g[..., 5] > 0)


def test_float32_in_float32_out():
    rng = np.random.default_rng(RNG_SEED + 13)
    wi, wo = upper_dirs(rng, 100).astype(np.float32), upper_dirs(rng, 100).astype(np.float32)
    q, s = random_params(rng, 100)
    ks = np.ones((100, 3), np.float32)
    f32 = M.eval_brdf(wi, wo, q.astype(np.float32), s.astype(np.float32), ks, ks * 0.2)
    assert f32.dtype == np.float32 and np.all(np.isfinite(f32))
    f64 = M.eval_brdf(wi.astype(np.float64), wo.astype(np.float64), q, s, ks.astype(np.float64), 0.2)
    np.testing.assert_allclose(f32, f64, rtol=1e-3)


def test_nan_direction_raises_and_below_horizon_zero():
    q, s = [0, 0, 0, 1.0], [0.3, 0.5]
    with pytest.raises(ValueError, match="NaN"):
        M.eval_brdf([np.nan, 0, 1], [0, 0, 1], q, s, [1] * 3, [1] * 3)
    with pytest.raises(ValueError, match="NaN"):
        M.eval_brdf_gradient([0, 0, 1], [0, np.inf, 1], q, s, [1] * 3, [1] * 3)
    with pytest.raises(ValueError, match="NaN"):
        M.sample_specular([np.nan, 0, 1], q, s, 0.5, 0.5)
    with pytest.raises(ValueError, match="last axis"):
        M.eval_brdf([0, 1], [0, 0, 1], q, s, [1] * 3, [1] * 3)
    f = M.eval_brdf(unit([0.3, 0, -0.5]), [0, 0, 1], q, s, [1] * 3, [1] * 3)
    assert np.all(f == 0)
    f = M.eval_brdf([0, 0, 1], unit([0.3, 0, -0.5]), q, s, [1] * 3, [1] * 3)
    assert np.all(f == 0)


# ---------------------------------------------------------------- rotations and interpolation


def test_quaternion_matrix_round_trip():
    rng = np.random.default_rng(RNG_SEED + 14)
    q = unit(rng.normal(size=(2000, 4)))
    q[:4] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]  # 180-degree turns: w = 0
    R = M.quat_to_matrix(q)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    q2 = M.matrix_to_quat(R)
    sign = np.sign(np.sum(q * q2, axis=-1))
    np.testing.assert_allclose(q2 * sign[:, None], q, atol=1e-12)
    np.testing.assert_allclose(M.quat_to_matrix(q2), R, atol=1e-13)
    # quat_multiply composes rotations like matrix products
    a, b = q[10:20], q[20:30]
    np.testing.assert_allclose(M.quat_to_matrix(M.quat_multiply(a, b)),
                               M.quat_to_matrix(a) @ M.quat_to_matrix(b), atol=1e-13)
    with pytest.raises(ValueError):
        M.quat_to_matrix([0, 0, 0, 0.0])


def _angle(qa, qb):
    return 2 * np.arccos(np.clip(np.abs(np.sum(qa * qb, axis=-1)), 0, 1))


def test_slerp_minds_q_minus_q():
    q0 = unit([0.1, 0.2, 0.3, 0.9])
    q1 = M.quat_multiply(q0, [0, 0, np.sin(0.2), np.cos(0.2)])  # a 0.4 rad turn about n
    for target in (q1, -q1):
        mid = M.slerp(q0, target, 0.5)
        assert _angle(mid, q0) == pytest.approx(0.2, abs=1e-12)
        assert _angle(mid, q1) == pytest.approx(0.2, abs=1e-12)
    ts = np.linspace(0, 1, 11)
    path = M.slerp(q0, -q1, ts)
    np.testing.assert_allclose(_angle(path, q0), 0.4 * ts, atol=1e-10)
    # nearly equal rotations: no 0/0
    assert np.all(np.isfinite(M.slerp(q0, q0 + 1e-12, 0.3)))


def test_interpolate_params_takes_short_way():
    q0 = unit([0.0, 0.0, 0.0, 1.0])
    # b's basis is a 0.3 rad turn from a, then replaced by a symmetry variant (turn by pi about t)
    qb_true = np.array([0, 0, np.sin(0.15), np.cos(0.15)])
    qb = M.quat_multiply(qb_true, [1.0, 0, 0, 0])
    a = {"basis": q0, "sigma": np.array([0.2, 0.5]), "ks": np.full(3, 0.4), "kd": np.full(3, 0.1)}
    b = {"basis": -qb, "sigma": np.array([0.4, 0.9]), "ks": np.full(3, 0.8), "kd": np.full(3, 0.3)}
    mid = M.interpolate_params(a, b, 0.5)
    assert _angle(mid["basis"], q0) == pytest.approx(0.15, abs=1e-12)
    np.testing.assert_allclose(mid["sigma"], [0.3, 0.7])
    np.testing.assert_allclose(mid["ks"], 0.6)
    np.testing.assert_allclose(mid["kd"], 0.2)
    # S of the end point is b's S
    end = M.interpolate_params(a, b, 1.0)
    np.testing.assert_allclose(M.sggx_matrix(end["basis"], b["sigma"]), M.sggx_matrix(qb, b["sigma"]), atol=1e-12)
    # vectorised over texels with per-texel t
    A = {k: np.broadcast_to(v, (4,) + np.shape(v)) for k, v in a.items()}
    B = {k: np.broadcast_to(v, (4,) + np.shape(v)) for k, v in b.items()}
    out = M.interpolate_params(A, B, np.linspace(0, 1, 4))
    np.testing.assert_allclose(_angle(out["basis"], q0), 0.3 * np.linspace(0, 1, 4), atol=1e-10)


def test_moved_names_stay_importable_from_model():
    """rotations / sggx / sampling were split out of model: every name of theirs is re-exported
    by model as the same object, and model's own __all__ still resolves."""
    from pilefit import rotations, sampling, sggx

    for mod in (rotations, sggx, sampling):
        for name in mod.__all__:
            assert getattr(M, name) is getattr(mod, name), (mod.__name__, name)
    assert all(hasattr(M, name) for name in M.__all__)
    assert set(M.__all__) >= set(sggx.__all__) | set(sampling.__all__)
