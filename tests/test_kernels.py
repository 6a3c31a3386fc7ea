"""The compiled kernels (pilefit.kernels) agree with the NumPy reference (pilefit.model)."""

import numpy as np
import pytest
from numba import njit

from pilefit import kernels as K
from pilefit.btf import dome1_directions
from pilefit import model as M


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.fixture(scope="module")
def batch():
    rng = np.random.default_rng(7)
    N, P, C = 23, 41, 3
    wi = unit(rng.normal(size=(N, P, 3)))
    wo = unit(rng.normal(size=(N, P, 3)))
    wi[..., 2] = np.abs(wi[..., 2])
    wi[:, :3, 2] *= -1  # a few below the horizon
    wo[:, 5:7, 2] = np.abs(wo[:, 5:7, 2])
    q = unit(rng.normal(size=(N, 4)))
    R = M.quat_to_matrix(q)
    sigma = rng.uniform(0.02, 2.0, size=(N, 2))
    sigma[0] = [1e-4, 1.0]
    sigma[1] = [1.0, 1.0]
    ks = rng.uniform(size=(N, C))
    kd = rng.uniform(size=(N, C))
    ks[2] = 0.0
    return wi, wo, q, R, sigma, ks, kd


def _model(wi, wo, q, sigma, ks, kd):
    return M.eval_brdf(wi, wo, q[:, None], sigma[:, None], ks[:, None], kd[:, None])


def test_eval_brdf_batch_matches_model(batch):
    wi, wo, q, R, sigma, ks, kd = batch
    out = K.eval_brdf_batch(wi, wo, R, sigma, ks, kd)
    ref = _model(wi, wo, q, sigma, ks, kd)
    assert out.shape == ref.shape and out.dtype == np.float64
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=0)
    below = (wi[..., 2] <= 0) | (wo[..., 2] <= 0)
    assert below.any() and np.all(out[below] == 0)


def test_eval_brdf_batch_grad_matches_model(batch):
    wi, wo, q, R, sigma, ks, kd = batch
    out, grad = K.eval_brdf_batch_grad(wi, wo, R, sigma, ks, kd)
    ref, gref = M.eval_brdf_gradient(wi, wo, q[:, None], sigma[:, None], ks[:, None], kd[:, None])
    assert grad.shape == gref.shape == wi.shape[:2] + (3, 7)
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=0)
    scale = np.abs(gref).max(axis=-1, keepdims=True) + 1e-300
    np.testing.assert_allclose(grad / scale, gref / scale, rtol=0, atol=1e-12)


def test_scalar_kernels_match_model():
    rng = np.random.default_rng(8)
    n = 300
    wi, wo = unit(rng.normal(size=(n, 3))), unit(rng.normal(size=(n, 3)))
    wi[:, 2] = np.abs(wi[:, 2])
    q = unit(rng.normal(size=(n, 4)))
    s = rng.uniform(0.01, 3, size=(n, 2))
    f, g = M.specular_gradient(wi, wo, q, s)
    g_nb = np.empty(5)
    for i in range(n):
        R = K.quat_to_matrix_nb(*q[i])
        np.testing.assert_allclose(R, M.quat_to_matrix(q[i]), atol=1e-15)
        v = K.specular_value(*wi[i], *wo[i], R, s[i, 0], s[i, 1])
        v2 = K.specular_grad(*wi[i], *wo[i], R, s[i, 0], s[i, 1], g_nb)
        assert v == pytest.approx(v2, rel=1e-13)
        assert v == pytest.approx(f[i], rel=1e-12, abs=0)
        np.testing.assert_allclose(g_nb, g[i], rtol=1e-11, atol=1e-12 * np.abs(g[i]).max())
        if wo[i, 2] <= 0:
            assert v == 0.0 and np.all(g_nb == 0.0)


def test_so3_helpers_match_model():
    for v in ([0.3, -0.5, 1.2], [1e-6, 2e-6, -1e-6], [0.0, 0.0, 0.0], [0.0, 3.1, 0.0]):
        np.testing.assert_allclose(K.so3_exp_nb(*v), M.so3_exp(np.array(v)), atol=1e-15)
        np.testing.assert_allclose(K.so3_right_jacobian_nb(*v), M.so3_right_jacobian(np.array(v)), atol=1e-15)


def test_float32_in_float32_out(batch):
    wi, wo, q, R, sigma, ks, kd = batch
    out = K.eval_brdf_batch(wi.astype(np.float32), wo.astype(np.float32), R.astype(np.float32),
                            sigma.astype(np.float32), ks.astype(np.float32), kd.astype(np.float32))
    assert out.dtype == np.float32 and np.all(np.isfinite(out))
    ref = _model(wi, wo, q, sigma, ks, kd)
    np.testing.assert_allclose(out, ref, rtol=2e-3, atol=1e-6)


def test_bad_input_raises(batch):
    # the wrong shapes as C-contiguous arrays: the types of the good call, so no other
    # specialisation is compiled for them (a strided view is another numba type)
    wi, wo, q, R, sigma, ks, kd = batch
    bad = wi.copy()
    bad[3, 4, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        K.eval_brdf_batch(bad, wo, R, sigma, ks, kd)
    with pytest.raises(ValueError, match="NaN"):
        K.eval_brdf_batch_grad(wi, bad, R, sigma, ks, kd)
    bad = wo.copy()
    bad[-1, -1, 2] = -np.inf  # even below the horizon (where the value would be the documented 0)
    with pytest.raises(ValueError, match="Inf"):
        K.eval_brdf_batch(wi, bad, R, sigma, ks, kd)
    with pytest.raises(ValueError, match="Inf"):
        K.eval_brdf_batch_grad(bad, wo, R, sigma, ks, kd)
    with pytest.raises(ValueError, match="sigma"):
        K.eval_brdf_batch(wi, wo, R, sigma[:-1], ks, kd)
    with pytest.raises(ValueError, match="R must"):
        K.eval_brdf_batch(wi, wo, R[:-1], sigma, ks, kd)
    with pytest.raises(ValueError, match="ks and kd"):
        K.eval_brdf_batch(wi, wo, R, sigma, ks, np.ascontiguousarray(kd[:, :2]))
    with pytest.raises(ValueError, match="wi and wo"):
        K.eval_brdf_batch(wi, np.ascontiguousarray(wo[:, :-1]), R, sigma, ks, kd)


def test_extremes_finite():
    th = np.deg2rad(89.99)
    w = np.array([np.sin(th), 0.0, np.cos(th)])
    R = M.quat_to_matrix(unit([0.1, 0.2, 0.3, 0.9]))
    g = np.empty(5)
    for sx, sy in ((1e-4, 1.0), (1.0, 1e-4), (1e2, 1e-2), (0.0, 1.0), (1.0, 1.0)):
        for wo in (w, np.array([-w[0], 0.0, w[2]]), np.array([0.0, 1.0, 1e-4])):
            v = K.specular_grad(*w, *unit(wo), R, sx, sy, g)
            assert np.isfinite(v) and v >= 0 and np.all(np.isfinite(g))


@njit(cache=False)
def _user_kernel(wi, wo, R, sx, sy):
    """How other numba code calls the scalar API."""
    g = np.empty(5)
    out = np.empty((wi.shape[0], 2))
    for i in range(wi.shape[0]):
        out[i, 0] = K.specular_grad(wi[i, 0], wi[i, 1], wi[i, 2], wo[i, 0], wo[i, 1], wo[i, 2], R, sx, sy, g)
        out[i, 1] = K.specular_value(wi[i, 0], wi[i, 1], wi[i, 2], wo[i, 0], wo[i, 1], wo[i, 2], R, sx, sy)
    return out


def test_callable_from_other_numba_code():
    rng = np.random.default_rng(9)
    wi, wo = unit(rng.normal(size=(10, 3))), unit(rng.normal(size=(10, 3)))
    wi[:, 2] = np.abs(wi[:, 2])
    out = _user_kernel(wi, wo, np.eye(3), 0.3, 0.6)
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=1e-13)
    np.testing.assert_allclose(out[:, 1], M.eval_specular(wi, wo, np.eye(3), [0.3, 0.6]), rtol=1e-12)


def test_sampler_twin_matches_model():
    rng = np.random.default_rng(10)
    n = 500
    wi = unit(rng.normal(size=(n, 3)))
    wi[:, 2] = np.abs(wi[:, 2])
    q = unit(rng.normal(size=(n, 4)))
    s = rng.uniform(0.02, 2.0, size=(n, 2))
    u1, u2 = rng.random(n), rng.random(n)
    wo_ref, pdf_ref = M.sample_specular(wi, q, s, u1, u2)
    R = M.quat_to_matrix(q)
    wo = np.empty(3)
    for i in range(n):
        pdf = K.sample_specular_nb(*wi[i], R[i], s[i, 0], s[i, 1], u1[i], u2[i], wo)
        np.testing.assert_allclose(wo, wo_ref[i], atol=1e-12)
        assert pdf == pytest.approx(pdf_ref[i], rel=1e-10)
        assert K.pdf_specular_nb(*wi[i], *wo, R[i], s[i, 0], s[i, 1]) == pytest.approx(pdf, rel=1e-12)
    assert K.pdf_specular_nb(0.0, 0.0, 1.0, 0.0, 0.0, -1.0, R[0], 0.3, 0.4) == 0.0


def test_batch_lanes_below_horizon_stay_zero_not_nan():
    """The branch-free loop computes the lobe everywhere; wo = -wi (no half vector) must give 0."""
    wi = np.array([[[0.3, 0.4, -np.sqrt(0.75)], [0.0, 0.0, 1.0]]])
    wo = np.array([[[-0.3, -0.4, np.sqrt(0.75)], [0.0, 0.0, -1.0]]])
    out = K.eval_brdf_batch(wi, wo, np.eye(3)[None], np.array([[0.3, 0.5]]), np.ones((1, 3)), np.ones((1, 3)))
    assert np.all(out == 0.0)
    out, g = K.eval_brdf_batch_grad(wi, wo, np.eye(3)[None], np.array([[0.3, 0.5]]), np.ones((1, 3)),
                                    np.ones((1, 3)))
    assert np.all(out == 0.0) and np.all(g == 0.0)


def dome_directions():
    """The 151 Bonn 'Dome 1' directions (SPEC 3), unit vectors."""
    return dome1_directions()


def test_real_alcantara_fits_kernels_match_model(alcantara_fits):
    """Real per-texel parameters, all 151 x 151 light-view pairs of the dome, a 4 x 4 texel subset."""
    d = dome_directions()
    assert len(d) == 151
    wi = np.repeat(d, 151, axis=0)
    wo = np.tile(d, (151, 1))
    for state, path in alcantara_fits.items():
        data = np.load(path)
        sl = (slice(0, 150, 40), slice(3, 150, 40))
        q = data["quat_xyzw"][sl].reshape(-1, 4).astype(np.float64)
        s = data["sigma_xy"][sl].reshape(-1, 2).astype(np.float64)
        ks = data["ks"][sl].reshape(-1, 3).astype(np.float64)
        kd = data["kd"][sl].reshape(-1, 3).astype(np.float64)
        N = len(q)
        WI, WO = np.broadcast_to(wi, (N,) + wi.shape), np.broadcast_to(wo, (N,) + wo.shape)
        out, grad = K.eval_brdf_batch_grad(np.ascontiguousarray(WI), np.ascontiguousarray(WO),
                                           M.quat_to_matrix(q), s, ks, kd)
        ref = M.eval_brdf(WI, WO, q[:, None], s[:, None], ks[:, None], kd[:, None])
        assert np.all(np.isfinite(out)) and np.all(np.isfinite(grad)), state
        np.testing.assert_allclose(out, ref, rtol=1e-12, err_msg=state)
        # the symmetry variants of the real bases render identically
        for k in range(4):
            qv = M.symmetry_variants(q)[:, k]
            np.testing.assert_allclose(M.eval_brdf(WI, WO, qv[:, None], s[:, None], ks[:, None], kd[:, None]),
                                       ref, rtol=1e-10, err_msg=state)


def test_real_alcantara_directional_albedo_below_one(alcantara_fits):
    """Specular term with ks = 1: hemispherical albedo < 1 for real fitted geometry (midpoint rule)."""
    nt, npp = 300, 600
    c = (np.arange(nt) + 0.5) / nt
    p = (np.arange(npp) + 0.5) / npp * 2 * np.pi
    C, P = np.meshgrid(c, p, indexing="ij")
    wo = np.stack([np.sqrt(1 - C ** 2) * np.cos(P), np.sqrt(1 - C ** 2) * np.sin(P), C], -1).reshape(-1, 3)
    dw = (1.0 / nt) * (2 * np.pi / npp)
    for state, path in alcantara_fits.items():
        data = np.load(path)
        q = data["quat_xyzw"][::50, 7::50].reshape(-1, 4).astype(np.float64)
        s = data["sigma_xy"][::50, 7::50].reshape(-1, 2).astype(np.float64)
        N = len(q)
        for theta in np.deg2rad([0.0, 45.0, 75.0]):
            wi = np.broadcast_to([np.sin(theta), 0.0, np.cos(theta)], (N, len(wo), 3)).copy()
            f = K.eval_brdf_batch(wi, np.ascontiguousarray(np.broadcast_to(wo, wi.shape)), M.quat_to_matrix(q), s,
                                  np.ones((N, 1)), np.zeros((N, 1)))
            albedo = (f[..., 0] * wo[:, 2]).sum(axis=1) * dw
            assert np.all(albedo > 0) and np.all(albedo < 1), (state, theta, albedo.max())


def test_wrong_ndim_is_value_error(batch):
    wi, wo, q, R, sigma, ks, kd = batch
    with pytest.raises(ValueError, match="wi must be a real array with 3 dimensions"):
        K.eval_brdf_batch(wi[0], wo, R, sigma, ks, kd)
    with pytest.raises(ValueError, match="ks must be"):
        K.eval_brdf_batch_grad(wi, wo, R, sigma, ks[:, 0], kd)
    with pytest.raises(ValueError, match="sigma must be"):
        K.eval_brdf_batch(wi, wo, R, [[0.1, 0.2]], ks, kd)


def test_compiled_cores_callable_from_numba(batch):
    wi, wo, q, R, sigma, ks, kd = batch

    @njit
    def user(wi, wo, R, sigma, ks, kd):
        return K.eval_brdf_batch_nb(wi, wo, R, sigma, ks, kd), K.eval_brdf_batch_grad_nb(wi, wo, R, sigma, ks, kd)[1]

    out, grad = user(wi, wo, R, sigma, ks, kd)
    np.testing.assert_array_equal(out, K.eval_brdf_batch(wi, wo, R, sigma, ks, kd))
    np.testing.assert_array_equal(grad, K.eval_brdf_batch_grad(wi, wo, R, sigma, ks, kd)[1])


def test_luminance_path_matches_rgb_path(batch):
    """C = 1 takes the fused loop, C = 3 the two-pass loop: same numbers."""
    wi, wo, q, R, sigma, ks, kd = batch
    rgb = K.eval_brdf_batch(wi, wo, R, sigma, ks, kd)
    for c in range(3):
        lum = K.eval_brdf_batch(wi, wo, R, sigma, ks[:, c:c + 1].copy(), kd[:, c:c + 1].copy())
        np.testing.assert_array_equal(lum[..., 0], rgb[..., c])
    bad = wi.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        K.eval_brdf_batch(bad, wo, R, sigma, ks[:, :1].copy(), kd[:, :1].copy())
