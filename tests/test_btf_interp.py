"""Barycentric light x view interpolation (SPEC 3, eq. 7's f_BTF)."""

import numpy as np
import pytest

from pilefit.btf import BTFInterpolator, dome1_directions, from_spherical, interpolate_values, stereographic
from pilefit.btf.interp import Triangulation


def _hemi(rng, n, max_theta=np.pi / 2):
    th = np.arccos(rng.uniform(np.cos(max_theta), 1, n))
    return from_spherical(th, rng.uniform(0, 2 * np.pi, n))


def _dense(idx, w, n):
    """Weights as dense (M, n) rows, so different but equal combinations compare equal."""
    D = np.zeros((len(idx), n))
    np.add.at(D, (np.arange(len(idx))[:, None], idx), w)
    return D


@pytest.fixture(scope="module")
def tri():
    return Triangulation(dome1_directions())


def test_vertices_are_reproduced(tri):
    d = dome1_directions()
    idx, w = tri.weights(d)
    D = _dense(idx, w, 151)
    np.testing.assert_allclose(D, np.eye(151), atol=1e-9)


def test_linear_precision_in_stereographic_coordinates(tri):
    """Barycentric weights reproduce every affine function of the projected point exactly."""
    rng = np.random.default_rng(2)
    w = _hemi(rng, 5000, np.radians(74.0))  # inside the hull (the 24-gon rim dips to 74.5 deg)
    idx, wt = tri.weights(w)
    np.testing.assert_allclose(wt.sum(-1), 1, atol=1e-12)
    assert np.all(wt >= 0)
    P = stereographic(dome1_directions())
    q = stereographic(w)
    rec = np.einsum("nk,nkj->nj", wt, P[idx])
    np.testing.assert_allclose(rec, q, atol=1e-12)


def test_compiled_locator_matches_scipy(tri):
    rng = np.random.default_rng(3)
    w = np.concatenate([_hemi(rng, 20000), rng.standard_normal((2000, 3))])  # incl. lower hemisphere
    i1, w1 = tri.weights(w)
    i2, w2 = tri.weights_scipy(w)
    np.testing.assert_allclose(_dense(i1, w1, 151), _dense(i2, w2, 151), atol=1e-9)


def test_outside_hull_clamps_to_rim(tri):
    rim = set(range(151 - 24, 151))
    th = np.radians(np.linspace(75.5, 90, 20))
    w = from_spherical(th, np.radians(3.75 + np.zeros(20)))  # between two rim directions
    idx, wt = tri.weights(w)
    for i, ww in zip(idx, wt):
        assert set(i[ww > 0]) <= rim
    # the azimuth halfway between rim vertices 0 and 1 (phi 0 and 15 deg): weights 3/4, 1/4
    np.testing.assert_allclose(np.sort(wt[0][:2]), [0.25, 0.75], atol=0.02)
    # every outside point gets the weights of its nearest rim point: same as theta = 75 deg
    i75, w75 = tri.weights(from_spherical(np.radians(75.0), np.radians(3.75)))
    np.testing.assert_allclose(_dense(idx, wt, 151)[0], _dense(i75[None], w75[None], 151)[0], atol=0.02)
    # straight down and the zero vector: finite, a convex combination
    i, ww = tri.weights(np.array([[0, 0, -1.0], [0, 0, 0.0]]))
    np.testing.assert_allclose(ww.sum(-1), 1)
    assert np.all(np.isfinite(ww))
    with pytest.raises(ValueError):
        tri.weights(np.array([[np.nan, 0, 1]]))


def test_nine_terms_and_application():
    d = dome1_directions()
    ip = BTFInterpolator(d, d)
    rng = np.random.default_rng(4)
    wi, wo = _hemi(rng, 300), _hemi(rng, 300)
    vi, li, w = ip.weights(wi, wo)
    assert vi.shape == li.shape == w.shape == (300, 9)
    np.testing.assert_allclose(w.sum(-1), 1, atol=1e-6)
    # separable: w[3a + b] = view weight a * light weight b
    lidx, lw = ip.light_tri.weights(wi)
    vidx, vw = ip.view_tri.weights(wo)
    np.testing.assert_array_equal(vi.reshape(300, 3, 3)[:, :, 0], vidx)
    np.testing.assert_array_equal(li.reshape(300, 3, 3)[:, 0, :], lidx)
    np.testing.assert_allclose(w.reshape(300, 3, 3), vw[:, :, None] * lw[:, None, :], rtol=1e-6)
    # applying to values separable in (view, light) gives the product of 1-D interpolants
    N = 5
    a = rng.random((N, 151, 1))
    b = rng.random((N, 151, 1))
    vals = (a[:, :, None, :] * b[:, None, :, :]).astype(np.float32)  # (N, V, L, 1)
    out = interpolate_values(vals, vi, li, w)  # shared weights
    av = np.einsum("pk,npk->np", vw, a[:, vidx, 0])
    bl = np.einsum("pk,npk->np", lw, b[:, lidx, 0])
    np.testing.assert_allclose(out[..., 0], av * bl, rtol=2e-5)
    # per-texel weights give the same
    out2 = interpolate_values(vals, np.broadcast_to(vi, (N, 300, 9)), np.broadcast_to(li, (N, 300, 9)),
                              np.broadcast_to(w, (N, 300, 9)))
    np.testing.assert_allclose(out2, out, rtol=1e-6)
    np.testing.assert_allclose(ip(vals, wi, wo), out, rtol=1e-6)
    with pytest.raises(ValueError):
        interpolate_values(vals, vi + 200, li, w)
