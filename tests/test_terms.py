"""The light-transport terms (pilefit.terms) in every NumPy / numba consumer of a params set.

Oracle: the NumPy reference :func:`pilefit.terms.apply_terms` on top of :func:`pilefit.model.eval_brdf`
(eq. 5). Checked: the compiled twin (:func:`pilefit.terms_kernels.apply_terms_batch`), ``params.predict``,
``check_params``, the renderer's shading loops (directional / point, environment quadrature,
``render_flat``), texture and parameter-file IO, tiles, post-processing, brushing and the glTF fit's
target; bit-identity without the channels (and with them at 0); finiteness at the extremes
(s, m, w at 0 and 1 and outside their ranges, grazing directions, cosines exactly 0). The second
lobe (w, ``lobe2``) is checked against :func:`pilefit.terms.mix_lobes` of two eq. 5 evaluations.
"""

import json

import numpy as np
import pytest

from pilefit import brush, model, params as P, render, terms, terms_kernels
from pilefit.cli import main
from pilefit.post import postprocess_states
from pilefit.states import STATES
from pilefit.textures import load_params, read_texture, save_params, write_texture
from pilefit.tiles import merge_tiles
from pilefit.rotations import normalize
from pilefit.testing import direction, random_lobes

RTOL = 1e-12
#: compiled loops vs the NumPy model (the eq. 5 core reorders the arithmetic, as tests/test_render_oracle.py)
RTOL_RENDER = 1e-10


def unit(v):
    return normalize(np.asarray(v, dtype=np.float64))


@pytest.fixture(scope="module")
def texels():
    """T texels: quaternions, sigma, ks, kd and term weights (s, m, w), with the extremes of s, m, w."""
    rng = np.random.default_rng(14)
    T = 24
    q, sigma, ks, kd = random_lobes(rng, T)
    s = rng.uniform(0, 1, T)
    m = rng.uniform(0, terms.MULTISCATTER_MAX, T)
    w = rng.uniform(0, 1, T)
    s[:4], m[:4], w[:4] = [0, 1, 0, 1], [0, 0, 1, 1], [0, 1, 1, 0]
    ks[4] = 0.0  # diffuse only: the fill is 0
    sigma[5] = (1e-4, 1e-4)  # needle-thin lobe
    w[6] = 0.0
    return q, sigma, ks, kd, s, m, w


def _pairs(T, rng, P=20):
    """(T, P, 3) light / view directions: random ones plus grazing, exactly horizontal, normal and below."""
    wi = unit(rng.normal(size=(T, P, 3)))
    wo = unit(rng.normal(size=(T, P, 3)))
    wi[..., 2], wo[..., 2] = np.abs(wi[..., 2]), np.abs(wo[..., 2])
    wi[:, 0], wo[:, 0] = direction(89.99, 10), direction(89.99, 190)  # both grazing, opposite
    wi[:, 1], wo[:, 1] = direction(89.99, 10), direction(89.99, 10)  # grazing retro-reflection
    wi[:, 2], wo[:, 2] = direction(0, 0), direction(0, 0)  # normal incidence and view
    wi[:, 3], wo[:, 3] = np.array([1.0, 0, 0]), direction(30, 0)  # light exactly at the horizon (cos = 0)
    wi[:, 4], wo[:, 4] = direction(30, 0), np.array([0, 1.0, 0])  # view exactly at the horizon
    wi[:, 5], wo[:, 5] = np.array([1.0, 0, 0]), np.array([-1.0, 0, 0])  # both at the horizon
    wi[:, 6], wo[:, 6] = direction(95, 0), direction(30, 0)  # light below the horizon
    wi[:, 7], wo[:, 7] = direction(30, 0), direction(100, 40)  # view below the horizon
    return wi, wo


def _reference(wi, wo, q, sigma, ks, kd, s, m, w=None):
    """f with terms by the NumPy reference: model.eval_brdf (twice with the second lobe, mixed by
    terms.mix_lobes), then terms.apply_terms, (T, P, 3)."""
    f = model.eval_brdf(wi, wo, q[:, None], sigma[:, None], ks[:, None], kd[:, None])
    if w is not None:
        f2 = model.eval_brdf(wi, wo, q[:, None], terms.lobe2_sigma(sigma)[:, None], ks[:, None], kd[:, None])
        f = terms.mix_lobes(f, f2, w[:, None])
    return terms.apply_terms(f, wi, wo, ks[:, None], s[:, None], m[:, None])


def _assert_close(got, ref, rtol):
    got, ref = np.asarray(got, np.float64), np.asarray(ref, np.float64)
    assert np.all(np.isfinite(got))
    np.testing.assert_array_equal(got == 0, ref == 0)  # the documented zeros, exactly
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=0)
    nz = ref != 0
    if nz.any():
        print(f"max relative error {np.max(np.abs(got[nz] - ref[nz]) / ref[nz]):.2e} over {nz.sum()} values")


# --------------------------------------------------------------------------- the compiled twin


def test_kernel_twin_matches_reference_including_extremes():
    rng = np.random.default_rng(1)
    N, Pn, C = 30, 20, 3
    wi, wo = _pairs(N, rng, Pn)
    f = rng.uniform(0, 5, size=(N, Pn, C))
    f[0, :, 0] = 1e8  # a large lobe value
    f[(wi[..., 2] <= 0) | (wo[..., 2] <= 0)] = 0.0  # eq. 5's zeros below the horizon
    ks = rng.uniform(0, 2, (N, C))
    s = rng.uniform(0, 1, N)
    m = rng.uniform(0, 1, N)
    s[:6] = [0, 1, 0, 1, -0.5, 1.5]  # the last two outside the range: clipped by both
    m[:6] = [0, 0, 1, 1, 2.0, -1.0]
    ref = terms.apply_terms(f, wi, wo, ks[:, None], s[:, None], m[:, None])
    got = f.copy()
    out = terms_kernels.apply_terms_batch(got, wi, wo, ks, s, m)
    assert out is got  # in place
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=1e-300)
    # the closed forms at the extremes: g(0) = 1 - s at the horizon, g(1) ~ 1 at the normal
    np.testing.assert_allclose(terms.masking_factor(0.0, 1.0), 0.0, atol=0)
    np.testing.assert_allclose(ref[1, 2], f[1, 2] * (1 - np.exp(-1 / terms.MASKING_MU0)) ** 2, rtol=1e-15)
    np.testing.assert_allclose(ref[2, 2], f[2, 2] + ks[2] * 2 / (2 * np.pi), rtol=1e-15)  # wi = wo = z, m = 1
    assert np.all(ref[:, 5] == 0) and np.all(ref[:, 6:8] == 0)  # on / below the horizon: 0
    # s = m = 0: eq. 5 bit for bit
    z = f.copy()
    terms_kernels.apply_terms_batch(z, wi, wo, ks, np.zeros(N), np.zeros(N))
    assert np.array_equal(z, f)
    # float32 in place as well (arithmetic in float64)
    f32 = f.astype(np.float32)
    terms_kernels.apply_terms_batch(f32, wi, wo, ks, s, m)
    np.testing.assert_allclose(f32, terms.apply_terms(f.astype(np.float32), wi, wo, ks[:, None], s[:, None],
                                                      m[:, None]), rtol=2e-7)


def test_kernel_twin_bad_input():
    f = np.zeros((2, 3, 3))
    w = np.tile([0, 0, 1.0], (2, 3, 1))
    with pytest.raises(ValueError, match="shape"):
        terms_kernels.apply_terms_batch(f, w[:, :2], w, np.zeros((2, 3)), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="ks"):
        terms_kernels.apply_terms_batch(f, w, w, np.zeros((2, 1)), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="writable"):
        terms_kernels.apply_terms_batch(np.broadcast_to(f, f.shape), w, w, np.zeros((2, 3)), np.zeros(2), np.zeros(2))


# --------------------------------------------------------------------------- params.predict, check_params


def _flat(q, sigma, ks, kd, **extra):
    return {"basis": q, "sigma": sigma, "ks": ks, "kd": kd, **extra}


def test_predict_without_and_with_terms(texels):
    q, sigma, ks, kd, s, m, w = texels
    wi, wo = _pairs(len(q), np.random.default_rng(2))
    plain = P.predict(wi, wo, _flat(q, sigma, ks, kd))
    zero = P.predict(wi, wo, _flat(q, sigma, ks, kd, masking=np.zeros(len(q)), multiscatter=np.zeros(len(q))))
    assert np.array_equal(zero, plain)  # s = m = 0: bit for bit
    only_s0 = P.predict(wi, wo, _flat(q, sigma, ks, kd, masking=np.zeros(len(q))))
    assert np.array_equal(only_s0, plain)
    got = P.predict(wi, wo, _flat(q, sigma, ks, kd, masking=s, multiscatter=m, terms=np.full(len(q), 3.0)))
    ref = _reference(wi, wo, q, sigma, ks, kd, s, m) * np.maximum(wi[..., 2:], 0)
    _assert_close(got, ref, RTOL_RENDER)
    assert not np.allclose(got, plain)
    # one channel alone: the other is 0
    got_m = P.predict(wi, wo, _flat(q, sigma, ks, kd, multiscatter=m))
    _assert_close(got_m, _reference(wi, wo, q, sigma, ks, kd, 0 * s, m) * np.maximum(wi[..., 2:], 0), RTOL_RENDER)
    # the second lobe, alone and with the others; at w = 0 the result is eq. 5's bit for bit
    assert np.array_equal(P.predict(wi, wo, _flat(q, sigma, ks, kd, lobe2=np.zeros(len(q)))), plain)
    got_w = P.predict(wi, wo, _flat(q, sigma, ks, kd, lobe2=w))
    _assert_close(got_w, _reference(wi, wo, q, sigma, ks, kd, 0 * s, 0 * m, w) * np.maximum(wi[..., 2:], 0),
                  RTOL_RENDER)
    assert np.array_equal(got_w[w == 0], plain[w == 0]) and not np.allclose(got_w, plain)
    got_all = P.predict(wi, wo, _flat(q, sigma, ks, kd, masking=s, multiscatter=m, lobe2=w))
    _assert_close(got_all, _reference(wi, wo, q, sigma, ks, kd, s, m, w) * np.maximum(wi[..., 2:], 0), RTOL_RENDER)


def _grid(H=3, W=4, seed=5):
    rng = np.random.default_rng(seed)
    return {"kd": rng.uniform(0, 1, (H, W, 3)), "ks": rng.uniform(0, 1, (H, W, 3)),
            "basis": unit(rng.normal(size=(H, W, 4))), "sigma": rng.uniform(0.1, 1, (H, W, 2)),
            "masking": rng.uniform(0, 1, (H, W)), "multiscatter": rng.uniform(0, 1, (H, W)),
            "lobe2": rng.uniform(0, 1, (H, W)), "terms": rng.integers(0, 64, (H, W)).astype(np.float32)}


@pytest.mark.parametrize("key,value,what", [
    ("masking", -0.01, r"'masking' lies outside \[0, 1\] in 1 of 12 texels"),
    ("masking", 1.5, "'masking' lies outside"),
    ("masking", np.nan, "'masking' has NaN or Inf"),
    ("multiscatter", terms.MULTISCATTER_MAX + 0.01, "'multiscatter' lies outside"),
    ("multiscatter", -1.0, "'multiscatter' lies outside"),
    ("multiscatter", np.inf, "'multiscatter' has NaN or Inf"),
    ("lobe2", 1.01, r"'lobe2' lies outside \[0, 1\]"),
    ("lobe2", -0.5, "'lobe2' lies outside"),
    ("lobe2", np.nan, "'lobe2' has NaN or Inf"),
    ("terms", 64, r"'terms' lies outside \[0, 63\]"),
    ("terms", -1, "'terms' lies outside"),
    ("terms", 1.5, "'terms' is not a whole-number bit mask"),
])
def test_check_params_rejects_out_of_range_terms(key, value, what):
    p = _grid()
    assert P.check_params(p, where="in.exr") == (3, 4)
    bad = dict(p)
    bad[key] = np.array(p[key], dtype=np.float64)
    bad[key][1, 2] = value
    with pytest.raises(ValueError, match=f"^in.exr: {what}"):
        P.check_params(bad, where="in.exr")
    # the fit's fallback texels (valid = 0) are exempt, as for the other channels
    assert P.check_params(dict(bad, valid=np.where(np.arange(12).reshape(3, 4) == 6, 0.0, 1.0)), where="x") == (3, 4)


def test_check_params_terms_shape():
    p = _grid()
    with pytest.raises(ValueError, match=r"^t.exr: 'masking' must hold one value per texel, shape \(3, 4\)"):
        P.check_params(dict(p, masking=np.zeros((3, 4, 1))), where="t.exr")
    assert P.check_params({k: p[k] for k in P.MODEL_KEYS}, where="t.exr") == (3, 4)  # absent: fine


# --------------------------------------------------------------------------- the renderer


def test_renderer_directional_loop_matches_reference(texels):
    q, sigma, ks, kd, s, m, w = texels
    T = len(q)
    wi, wo = _pairs(T, np.random.default_rng(3))
    Pn = wi.shape[1]
    texel = np.repeat(np.arange(T), Pn)
    texel[::13] = -1
    scale = np.random.default_rng(4).uniform(0.1, 5.0, T * Pn)
    out = np.empty((T * Pn, 3))
    s2 = terms.lobe2_sigma(sigma)
    render._shade(texel, wi.reshape(-1, 3), wo.reshape(-1, 3), scale, q, sigma, ks, kd, s2, s, m, w, True, out)
    ref = (_reference(wi, wo, q, sigma, ks, kd, s, m, w) * np.maximum(wi[..., 2:], 0)).reshape(-1, 3) * scale[:, None]
    ref[texel < 0] = 0.0
    _assert_close(out, ref, RTOL_RENDER)
    # with s = m = w = 0 the loop gives the eq. 5 loop's numbers bit for bit
    z, e = np.empty_like(out), np.empty_like(out)
    render._shade(texel, wi.reshape(-1, 3), wo.reshape(-1, 3), scale, q, sigma, ks, kd, s2, 0 * s, 0 * m, 0 * w,
                  True, z)
    render._shade(texel, wi.reshape(-1, 3), wo.reshape(-1, 3), scale, q, sigma, ks, kd, *render._term_arrays({}), e)
    assert np.array_equal(z, e)


def test_renderer_environment_loop_matches_reference(texels):
    q, sigma, ks, kd, s, m, w = texels
    T = len(q)
    rng = np.random.default_rng(5)
    N, M = 2 * T, 50
    texel = np.tile(np.arange(T), 2)
    texel[3] = -1
    frame = model.quat_to_matrix(unit(rng.normal(size=(N, 4))))
    wo = unit(rng.normal(size=(N, 3)))
    wo[:, 2] = np.abs(wo[:, 2])
    wo[7] = direction(89.99, 0)
    wo[8] = np.array([0.0, 1.0, 0.0])  # camera exactly at the horizon: 0
    env_dir = unit(rng.normal(size=(M, 3)))
    env_w = rng.uniform(0, 2, size=(M, 3))
    out = np.empty((N, 3))
    render._shade_env(texel, frame, wo, env_dir, env_w, q, sigma, ks, kd, terms.lobe2_sigma(sigma), s, m, w, True,
                      out)
    wl = np.einsum("nki,mk->nmi", frame, env_dir)
    j = np.maximum(texel, 0)
    f = model.eval_brdf(wl, wo[:, None], q[j][:, None], sigma[j][:, None], ks[j][:, None], kd[j][:, None])
    f2 = model.eval_brdf(wl, wo[:, None], q[j][:, None], terms.lobe2_sigma(sigma[j])[:, None], ks[j][:, None],
                         kd[j][:, None])
    f = terms.mix_lobes(f, f2, w[j][:, None])
    f = terms.apply_terms(f, wl, wo[:, None], ks[j][:, None], s[j][:, None], m[j][:, None])
    ref = np.sum(f * np.maximum(wl[..., 2:], 0) * env_w[None], axis=1)
    ref[texel < 0] = 0.0
    _assert_close(out, ref, RTOL_RENDER)


def test_render_flat_and_sphere_with_terms(texels):
    q, sigma, ks, kd, s, m, w = texels
    p = {"kd": kd.reshape(4, 6, 3), "ks": ks.reshape(4, 6, 3), "basis": q.reshape(4, 6, 4),
         "sigma": sigma.reshape(4, 6, 2)}
    pt = dict(p, masking=s.reshape(4, 6), multiscatter=m.reshape(4, 6), lobe2=w.reshape(4, 6),
              terms=np.full((4, 6), 7.0))
    for light, view in [((40, 25), (40, 205)), ((89.99, 10), (89.99, 190)), ((0, 0), (75, 300)), ((90, 0), (10, 0)),
                        ((91, 0), (10, 0))]:
        wi, wo = render.direction(*light), render.direction(*view)
        img = render.render_flat(pt, wi, wo)
        f = model.eval_brdf(wi, wo, p["basis"], p["sigma"], p["ks"], p["kd"])
        f2 = model.eval_brdf(wi, wo, p["basis"], terms.lobe2_sigma(p["sigma"]), p["ks"], p["kd"])
        f = terms.mix_lobes(f, f2, pt["lobe2"])
        ref = terms.apply_terms(f, wi, wo, p["ks"], pt["masking"], pt["multiscatter"]) * max(wi[2], 0.0)
        assert img.dtype == np.float32
        _assert_close(img, ref, 1e-7)  # float32 rounding of the float64 result
    # zero terms: the sphere (directional light + environment) is the eq. 5 one bit for bit
    env = np.random.default_rng(6).uniform(0, 1, (8, 16, 3))
    zero = dict(p, masking=np.zeros((4, 6)), multiscatter=np.zeros((4, 6)), lobe2=np.zeros((4, 6)))
    a, _ = render.render_sphere(p, light=(0.3, 0.2, 1.0), size=24, environment=env, env_max_size=8)
    b, _ = render.render_sphere(zero, light=(0.3, 0.2, 1.0), size=24, environment=env, env_max_size=8)
    c, _ = render.render_sphere(pt, light=(0.3, 0.2, 1.0), size=24, environment=env, env_max_size=8)
    assert np.array_equal(a, b)
    assert np.all(np.isfinite(c)) and not np.allclose(a, c)


def test_render_finite_at_extreme_terms():
    """s = 1 makes g(0) = 0 at the horizon; m = 1 the largest fill: finite, non-negative, zeros kept."""
    p = {"kd": np.full((2, 2, 3), 0.2), "ks": np.full((2, 2, 3), 4.0), "basis": np.tile([0, 0, 0, 1.0], (2, 2, 1)),
         "sigma": np.full((2, 2, 2), 1e-4), "masking": np.array([[0.0, 1.0], [1.0, 0.0]]),
         "multiscatter": np.array([[0.0, 0.0], [1.0, 1.0]]), "lobe2": np.array([[1.0, 0.0], [1.0, 0.5]])}
    z, x, y = np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])  # cos exactly 1 or 0
    for light, view in [(z, z), (render.direction(89.999, 0), render.direction(89.999, 180)), (x, z), (z, y),
                        (x, -x)]:
        img = render.render_flat(p, light, view)
        assert np.all(np.isfinite(img)) and np.all(img >= 0)
        if light[2] == 0 or view[2] == 0:
            assert np.all(img == 0)
        else:
            assert np.all(img > 0)


# --------------------------------------------------------------------------- files, tiles, post, brush


def test_texture_and_parameter_file_round_trip(tmp_path):
    p = _grid(5, 7)
    p["psnr"] = np.full((5, 7), 30.0)
    path = tmp_path / "t.exr"
    write_texture(path, p)
    got = read_texture(path)
    for k in ("masking", "multiscatter", "lobe2", "terms"):
        assert got[k].shape == (5, 7)
        np.testing.assert_array_equal(got[k], np.asarray(p[k], np.float32))  # float32 channels, as stored
    assert "multiscatter ks (1 + wi.wo)" in got["_attributes"]["pilefit.terms"]
    assert f"lobe2 D(sigma ** {terms.LOBE2_EXPONENT:g})" in got["_attributes"]["pilefit.terms"]
    assert P.check_params(got, where=str(path)) == (5, 7)
    # without the channels: no header attribute
    write_texture(tmp_path / "plain.exr", {k: p[k] for k in ("kd", "ks", "basis", "sigma", "psnr")})
    assert "pilefit.terms" not in read_texture(tmp_path / "plain.exr")["_attributes"]
    # parameter files at texture precision: the mask is stored as uint8, back as float64 exactly
    p64 = {k: np.asarray(v, np.float64) for k, v in p.items()}
    save_params(tmp_path / "t.npz", p64, precision="texture")
    with np.load(tmp_path / "t.npz") as z:
        assert z["terms"].dtype == np.uint8
    back = load_params(tmp_path / "t.npz")
    np.testing.assert_array_equal(back["terms"], p64["terms"])
    assert back["terms"].dtype == np.float64
    np.testing.assert_array_equal(back["masking"], p64["masking"].astype(np.float32))


def test_tiles_merge_carries_the_channels():
    p = _grid(6, 8)
    parts = [((x0, y0, 4, 3), {k: v[y0:y0 + 3, x0:x0 + 4] for k, v in p.items()}) for y0 in (0, 3) for x0 in (0, 4)]
    merged = merge_tiles(parts, 8, 6)
    for k in ("masking", "multiscatter", "lobe2", "terms"):
        np.testing.assert_array_equal(merged[k], p[k])


def test_postprocessing_passes_the_channels_through():
    from pilefit.testing import inject, synthetic_truth

    truth = synthetic_truth(12, 14, seed=2)
    scr = inject(truth, seed=3)
    rng = np.random.default_rng(7)
    extra = {"masking": rng.uniform(0, 1, (12, 14)), "multiscatter": rng.uniform(0, 1, (12, 14)),
             "lobe2": rng.uniform(0, 1, (12, 14)), "terms": rng.integers(0, 64, (12, 14)).astype(np.float64)}
    done, _ = postprocess_states({"top_left": dict(scr, **extra)})
    for k, v in extra.items():
        np.testing.assert_array_equal(done["top_left"][k], v)


def _term_states(shape=(10, 12), seed=0):
    states = brush.demo_states(shape, seed=seed)
    rng = np.random.default_rng(seed + 100)
    for i, st in enumerate(states):
        st["masking"] = rng.uniform(0, 1, shape)
        st["multiscatter"] = rng.uniform(0, 1, shape)
        st["lobe2"] = rng.uniform(0, 1, shape)
        st["terms"] = np.full(shape, float(1 << (i % 2)))  # states alternate: masking only / multiscatter only
    return states


def test_blend_interpolates_terms_and_ors_the_masks():
    states = _term_states()
    stack = brush.stack_states(states)
    H, W = 10, 12
    a = np.radians(180 + 45 * 2 + 45 * np.linspace(0, 0.999, H * W)).reshape(H, W)  # between states 2 and 3
    a[0, 0] = np.radians(180 + 45 * 2)  # exactly state 2 (t = 0)
    V = np.stack([np.cos(a), np.sin(a)], -1)
    out = brush.blend_states(stack, V)
    k0, k1, t = brush.stretch_to_states(V)
    rows, cols = np.indices((H, W))
    for key in ("masking", "multiscatter", "lobe2"):
        ref = (1 - t) * stack[key][k0, rows, cols] + t * stack[key][k1, rows, cols]
        np.testing.assert_array_equal(out[key], ref)
        lo = np.minimum(stack[key][k0, rows, cols], stack[key][k1, rows, cols])
        hi = np.maximum(stack[key][k0, rows, cols], stack[key][k1, rows, cols])
        assert np.all((out[key] >= lo - 1e-15) & (out[key] <= hi + 1e-15))
    assert out["terms"][0, 0] == 1  # state 2 alone (masking only)
    assert np.all(out["terms"][t > 0] == 3)  # states 2 and 3 both contribute: OR
    # states without the channels: the output has none (eq. 5 as before), the blend bit for bit unchanged
    plain = [{k: v for k, v in s.items() if k not in brush.TERM_KEYS} for s in states]
    out0 = brush.blend_states(brush.stack_states(plain), V)
    assert not set(brush.TERM_KEYS) & set(out0)
    for k in brush.PARAM_KEYS:
        np.testing.assert_array_equal(out0[k], out[k])
    # one state with the channels: the others count as 0
    mixed = [dict(plain[0], masking=np.ones((H, W)))] + plain[1:]
    st = brush.stack_states(mixed)
    assert st["masking"].shape == (8, H, W) and st["masking"][1:].max() == 0 and "multiscatter" not in st


def test_cli_brush_writes_the_channels(tmp_path):
    states = _term_states((16, 20), seed=4)
    for s, p in zip(STATES, states):
        write_texture(tmp_path / f"{s}.exr", p)
    doc = {"initial_state": "top_left", "radius": 5, "strokes": [{"points": [[2, 8], [18, 8]]}]}
    (tmp_path / "s.json").write_text(json.dumps(doc))
    out = tmp_path / "out.exr"
    assert main(["brush", str(tmp_path), "--strokes", str(tmp_path / "s.json"), "-o", str(out)]) == 0
    got = read_texture(out, require=())
    ref, _ = brush.brush_states(brush.load_states([tmp_path])[0], doc)
    for k in ("masking", "multiscatter", "lobe2", "terms"):
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-6, atol=1e-7)
    assert set(np.unique(got["terms"])) <= {1.0, 2.0, 3.0}
    assert P.check_params(got, where=str(out)) == (16, 20)


# --------------------------------------------------------------------------- the glTF fit's target


def test_gltf_target_is_the_material_with_terms():
    from pilefit.gltf.fit import eq5_values, fit_pairs

    p = _grid(3, 4, seed=9)
    flat, _ = P.flatten({k: p[k] for k in ("kd", "ks", "basis", "sigma", "masking", "multiscatter")})
    dirs, li, vi = fit_pairs(64, seed=0)
    wi, wo = dirs[li], dirs[vi]
    N = len(flat["kd"])
    W = np.broadcast_to(wi, (N,) + wi.shape)
    V = np.broadcast_to(wo, (N,) + wo.shape)
    got = eq5_values(flat, wi, wo)
    np.testing.assert_allclose(got, P.predict(W, V, flat), rtol=1e-13, atol=0)
    ref = _reference(W, V, flat["basis"], flat["sigma"], flat["ks"], flat["kd"], flat["masking"], flat["multiscatter"])
    np.testing.assert_allclose(got, ref * wi[None, :, 2:3], rtol=RTOL_RENDER)
    plain = {k: flat[k] for k in ("kd", "ks", "basis", "sigma")}
    zero = dict(plain, masking=np.zeros(N), multiscatter=np.zeros(N))
    assert np.array_equal(eq5_values(zero, wi, wo), eq5_values(plain, wi, wo))


@pytest.mark.slow  # 34 s on the loaded 2-core machine (two glTF fits and their errors)
def test_gltf_fit_to_the_material_with_terms_beats_ignoring_them():
    """The export fits the full material: against it, its error is lower than that of a glTF fit to eq. 5
    alone (benchmarks/bench_gltf_terms.py measures both on 16 x 16 texels)."""
    from pilefit.btf.synth import synthetic_params
    from pilefit.gltf.fit import approximation_error, fit_pairs, fit_texture

    n = 4
    p = synthetic_params(width=n, height=n, seed=1)
    base = {k: np.asarray(p[k], dtype=np.float64) for k in ("kd", "ks", "basis", "sigma")}
    rng = np.random.default_rng(3)
    full = dict(base, masking=rng.uniform(0.5, 0.9, (n, n)), multiscatter=rng.uniform(0.4, 0.8, (n, n)))
    with_terms = fit_texture(full, n_pairs=256, max_iter=30, error_pairs=3000)
    without = fit_texture(base, n_pairs=256, max_iter=30, error_pairs=3000)
    flat, _ = P.flatten(full)
    err_ignored, _ = approximation_error(flat, without["theta"].reshape(n * n, -1), fit_pairs(3000, 1))
    print(f"median error vs the full material: fitted to it {np.median(with_terms['error_db']):.2f} dB, "
          f"fitted to eq. 5 alone {np.median(err_ignored):.2f} dB")
    assert np.all(np.isfinite(with_terms["error_db"]))
    assert np.median(with_terms["error_db"]) > np.median(err_ignored) + 3.0
