"""Every compiled eq. 5 path against the NumPy oracle :func:`pilefit.model.eval_brdf`.

The one SGGX core (:func:`pilefit.kernels.specular_value`, :func:`pilefit.kernels.brdf_from_lobe`)
is reached through four compiled callers: the batch kernel (``eval_brdf_batch``), the renderer's
directional / point-light loop (``render._shade``, and through it ``render_flat``), its
environment loop (``render._shade_env``), and the synthesiser (``synth_render._specular_table``
and ``render_btf_values``). Each is compared here with the readable NumPy model at random
parameters and directions and at the extremes: needle-thin and very wide lobes (sigma from 1e-4
to 10), mirror configurations at the peak of D, grazing and exactly horizontal directions,
directions below the horizon, zero albedos.
"""

import numpy as np
import pytest

from pilefit import kernels, model, render
from pilefit.btf import synth_render
from pilefit.rotations import normalize
from pilefit.testing import direction, random_lobes

#: float64 paths: the kernels reorder the arithmetic of the model (same formula and guards).
RTOL64 = 1e-10


def unit(v):
    return normalize(np.asarray(v, dtype=np.float64))


@pytest.fixture(scope="module")
def texels():
    """T texels of random and extreme parameters: quaternions (T, 4), sigma (T, 2), ks, kd (T, 3)."""
    rng = np.random.default_rng(2016)
    T = 40
    q, sigma, ks, kd = random_lobes(rng, T)
    extremes = [((0, 0, 0, 1), (1e-4, 1e-4)), ((0, 0, 0, 1), (1e-3, 3.0)), ((0.3, 0, 0, 0.95), (10.0, 0.01)),
                ((0, 0, 0, 1), (1.0, 1.0)), ((0, 0.7, 0, 0.7), (10.0, 10.0)), ((0, 0, 0, -1), (0.05, 0.2))]
    for i, (qi, si) in enumerate(extremes):
        q[i], sigma[i] = unit(qi), si
    ks[len(extremes)] = 0.0  # diffuse only
    kd[len(extremes) + 1] = 0.0  # specular only
    return q, sigma, ks, kd


def _pairs(q, rng, P=24):
    """(T, P, 3) light and view directions: random hemisphere pairs plus, per texel, the mirror
    configuration about its normal (the peak of D), grazing, horizontal and below-horizon ones."""
    T = len(q)
    wi = unit(rng.normal(size=(T, P, 3)))
    wo = unit(rng.normal(size=(T, P, 3)))
    wi[..., 2], wo[..., 2] = np.abs(wi[..., 2]), np.abs(wo[..., 2])
    n = model.quat_to_matrix(q)[:, :, 2]  # the ellipsoid's normal, (T, 3)
    n = np.where(n[:, 2:] < 0, -n, n)
    a = direction(40, 25)
    wi[:, 0] = a
    wo[:, 0] = unit(2 * (n @ a)[:, None] * n - a)  # mirror about n (may dip below the horizon)
    wi[:, 1], wo[:, 1] = direction(89.99, 10), direction(89.99, 190)  # both grazing, opposite
    wi[:, 2], wo[:, 2] = direction(89.99, 10), direction(89.99, 10)  # grazing retro-reflection
    wi[:, 3], wo[:, 3] = direction(0, 0), direction(0, 0)  # normal incidence and view
    wi[:, 4], wo[:, 4] = direction(90, 0), direction(30, 0)  # light exactly at the horizon: 0
    wi[:, 5], wo[:, 5] = direction(95, 0), direction(30, 0)  # light below the horizon
    wi[:, 6], wo[:, 6] = direction(30, 0), direction(100, 40)  # view below the horizon
    return wi, wo


def _oracle(wi, wo, q, sigma, ks, kd):
    """eq. 5 of texel t at its pairs, (T, P, 3), by pilefit.model."""
    return model.eval_brdf(wi, wo, q[:, None], sigma[:, None], ks[:, None], kd[:, None])


def _assert_matches(got, ref, rtol):
    got, ref = np.asarray(got, np.float64), np.asarray(ref, np.float64)
    assert np.all(np.isfinite(got))
    np.testing.assert_array_equal(got == 0, ref == 0)  # the documented zeros, exactly
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=0)
    nz = ref != 0
    if nz.any():
        print(f"max relative error {np.max(np.abs(got[nz] - ref[nz]) / ref[nz]):.2e} over {nz.sum()} values "
              f"({(~nz).sum()} zeros, largest {ref.max():.3g})")


def test_batch_kernel_matches_model(texels):
    q, sigma, ks, kd = texels
    wi, wo = _pairs(q, np.random.default_rng(1))
    ref = _oracle(wi, wo, q, sigma, ks, kd)
    assert ref.max() > 1e3 and np.any(ref[:, 4:7] == 0)  # the extremes are reached
    _assert_matches(kernels.eval_brdf_batch(wi, wo, model.quat_to_matrix(q), sigma, ks, kd), ref, RTOL64)
    R = model.quat_to_matrix(q)
    spec = np.array([[kernels.specular_value(*wi[t, p], *wo[t, p], R[t], *sigma[t]) for p in range(wi.shape[1])]
                     for t in range(len(q))])
    _assert_matches(spec, _oracle(wi, wo, q, sigma, np.ones((len(q), 1)), np.zeros((len(q), 1)))[..., 0], RTOL64)


def test_renderer_point_and_directional_loop_matches_model(texels):
    """``render._shade``: per-pixel texel, local light / view and irradiance scale; -1 is background."""
    q, sigma, ks, kd = texels
    T = len(q)
    wi, wo = _pairs(q, np.random.default_rng(2))
    P = wi.shape[1]
    texel = np.repeat(np.arange(T), P)
    texel[::17] = -1
    scale = np.random.default_rng(3).uniform(0.1, 5.0, T * P)
    out = np.empty((T * P, 3))
    render._shade(texel, wi.reshape(-1, 3), wo.reshape(-1, 3), scale, q, sigma, ks, kd,
                  *render._term_arrays({}), out)
    ref = (_oracle(wi, wo, q, sigma, ks, kd) * np.maximum(wi[..., 2:], 0)).reshape(-1, 3) * scale[:, None]
    ref[texel < 0] = 0.0
    _assert_matches(out, ref, RTOL64)


def test_render_flat_matches_model(texels):
    """The public flat render (float32) of a 5 x 8 texture at pairs including grazing ones."""
    q, sigma, ks, kd = texels
    p = {"kd": kd.reshape(5, 8, 3), "ks": ks.reshape(5, 8, 3), "basis": q.reshape(5, 8, 4),
         "sigma": sigma.reshape(5, 8, 2)}
    for light, view in [((40, 25), (40, 205)), ((89.99, 10), (89.99, 190)), ((0, 0), (75, 300)), ((91, 0), (10, 0))]:
        wi, wo = render.direction(*light), render.direction(*view)
        img = render.render_flat(p, wi, wo)
        ref = model.eval_brdf(wi, wo, p["basis"], p["sigma"], p["ks"], p["kd"]) * max(wi[2], 0.0)
        assert img.dtype == np.float32
        _assert_matches(img, ref, 1e-7)  # float32 rounding of the float64 result


def test_renderer_environment_loop_matches_model(texels):
    """``render._shade_env``: world directions through random tangent frames, per-channel weights."""
    q, sigma, ks, kd = texels
    T = len(q)
    rng = np.random.default_rng(4)
    N, M = 3 * T, 60
    texel = np.tile(np.arange(T), 3)
    texel[5] = -1
    frame = model.quat_to_matrix(unit(rng.normal(size=(N, 4))))  # columns: tangent-frame axes, world
    wo = unit(rng.normal(size=(N, 3)))
    wo[:, 2] = np.abs(wo[:, 2])
    wo[7] = direction(89.99, 0)
    wo[8] = direction(120, 0)  # camera below this texel's horizon: 0
    env_dir = unit(rng.normal(size=(M, 3)))  # about half below each tangent plane
    env_w = rng.uniform(0, 2, size=(M, 3))
    out = np.empty((N, 3))
    render._shade_env(texel, frame, wo, env_dir, env_w, q, sigma, ks, kd,
                      *render._term_arrays({}), out)
    wl = np.einsum("nki,mk->nmi", frame, env_dir)  # local light directions, (N, M, 3)
    j = np.maximum(texel, 0)
    f = model.eval_brdf(wl, wo[:, None], q[j][:, None], sigma[j][:, None], ks[j][:, None], kd[j][:, None])
    ref = np.sum(f * np.maximum(wl[..., 2:], 0) * env_w[None], axis=1)
    ref[texel < 0] = 0.0
    _assert_matches(out, ref, RTOL64)


@pytest.mark.slow  # 7 s with a cold numba cache (the synthesiser's two parallel kernels compile)
def test_synthesiser_table_and_values_match_model(texels):
    """``synth_render._specular_table`` (float32 lobe) and ``render_btf_values`` without effects
    (tests/test_btf_synth.py compares realistic parameters on every run)."""
    q, sigma, ks, kd = texels
    lights = np.stack([direction(t, p) for t, p in [(0, 0), (40, 25), (75, 300), (89.99, 10), (90, 0), (95, 0)]])
    views = np.stack([direction(t, p) for t, p in [(0, 0), (40, 205), (60, 120), (89.99, 190), (89.99, 10)]])
    R = model.quat_to_matrix(q)
    table = synth_render._specular_table(R, sigma, lights, views)  # (T, V, L)
    spec = model.eval_brdf(lights[None, None], views[None, :, None], q[:, None, None], sigma[:, None, None],
                           np.ones((len(q), 1, 1, 1)), np.zeros((len(q), 1, 1, 1)))[..., 0]
    assert table.dtype == np.float32
    _assert_matches(table, spec, 1e-7)
    p = {"kd": kd.reshape(5, 8, 3), "ks": ks.reshape(5, 8, 3), "basis": q.reshape(5, 8, 4),
         "sigma": sigma.reshape(5, 8, 2)}
    for cosine_divided in (False, True):
        vals, psnr = synth_render.render_btf_values(p, lights, views, effects={}, cosine_divided=cosine_divided)
        f = model.eval_brdf(lights[None, None, None], views[None, None, :, None], p["basis"][:, :, None, None],
                            p["sigma"][:, :, None, None], p["ks"][:, :, None, None], p["kd"][:, :, None, None])
        ref = f if cosine_divided else f * np.maximum(lights[:, 2], 0)[:, None]
        _assert_matches(vals, ref, 3e-7)  # the lobe and the value each rounded to float32
        assert np.all(np.isinf(psnr))  # no effects: the truth itself
