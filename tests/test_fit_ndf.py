"""Eq. 7-12: the parabolic map, the Monte Carlo NDF and the axes / sigmas of the initial guess."""

import numpy as np
import pytest

from pilefit.fit import axes_from_ndf, ndf_from_function, ndf_sample_pairs
from pilefit.fit.ndf import (cell_solid_angle, direction_to_parabolic, lookup_ndf, map_directions,
                             parabolic_to_direction)
from pilefit.model import eval_brdf, matrix_to_quat, ndf, normalize, quat_to_matrix


def _random_frames(N, rng, tilt=25):
    az = rng.uniform(0, 2 * np.pi, N)
    tl = np.radians(rng.uniform(0, tilt, N))
    n = np.stack([np.sin(tl) * np.cos(az), np.sin(tl) * np.sin(az), np.cos(tl)], 1)
    t = normalize(np.cross(n, rng.normal(size=(N, 3))))
    return np.stack([t, np.cross(n, t), n], -1)


def test_parabolic_map_round_trip():
    rng = np.random.default_rng(0)
    w = normalize(rng.normal(size=(100, 3)))
    w[:, 2] = np.abs(w[:, 2])
    p = direction_to_parabolic(w)
    assert np.all((p >= 0) & (p <= 1))
    np.testing.assert_allclose(parabolic_to_direction(2 * p - 1), w, atol=1e-12)
    # eq. 8: x' = 0.5 + 0.5 x / (z + 1)
    np.testing.assert_allclose(p[:, 0], 0.5 + 0.5 * w[:, 0] / (w[:, 2] + 1))


def test_cells_cover_the_hemisphere():
    assert abs(cell_solid_angle(128).sum() - 2 * np.pi) < 0.02 * 2 * np.pi


def test_mc_estimate_of_a_constant_brdf_is_exact_in_expectation():
    """f = 1: D_BTF(m) = mean over wi of cos_i where the mirror image is above the horizon.

    For m = +z every reflected direction is above, so D_BTF = E[cos_i] = 1/2 exactly for
    stratified uniform-in-cos samples averaged over strata."""
    wi, wo, cell = ndf_sample_pairs(16, 64, 0)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1, atol=1e-12)
    d = ndf_from_function(lambda a, b: np.ones((1, len(a), 3)), 16, 64, 0)[0]
    m, inside = map_directions(16)
    centre = d[inside & (m[..., 2] > 0.99)]
    np.testing.assert_allclose(centre, 0.5, atol=0.02)
    assert np.all(d[~inside] == 0)


def test_axes_and_sigmas_of_an_exact_sggx_ndf():
    """Eq. 9-12 on the true SGGX D recover the basis (to the map's resolution) and sigma."""
    rng = np.random.default_rng(1)
    R = _random_frames(32, rng)
    sig = np.sort(rng.uniform(0.2, 0.8, (32, 2)), axis=1)
    m, inside = map_directions(64)
    D = ndf(m[None], matrix_to_quat(R)[:, None, None], sig[:, None, None]) * inside
    basis, sigma = axes_from_ndf(D)
    Ri = quat_to_matrix(basis)
    assert np.all(np.linalg.det(Ri) > 0.999)
    ang_n = np.degrees(np.arccos(np.abs(np.sum(Ri[..., 2] * R[..., 2], -1)).clip(0, 1)))
    assert np.median(ang_n) < 3
    # eq. 10 finds the in-plane axis with the larger sigma (b here): compare sorted
    ang_t = np.degrees(np.arccos(np.abs(np.sum(Ri[..., 1] * R[..., 0], -1)).clip(0, 1)))
    assert np.median(ang_t) < 3
    np.testing.assert_allclose(np.sort(sigma, 1), sig, rtol=0.1)


def test_axes_from_a_monte_carlo_btf_ndf():
    """Eq. 7-12 on the Monte Carlo NDF of eq. 5 data recover normal, tangent and sigma, each
    far better than the trivial answers (identity basis, one sigma for all texels) score on
    the same texels: normals tilted 0-40 deg (the identity scores their tilt, median ~20 deg)."""
    rng = np.random.default_rng(2)
    R = _random_frames(16, rng, tilt=40)
    sig = np.sort(rng.uniform(0.2, 0.8, (16, 2)), axis=1)
    q = matrix_to_quat(R)
    d = ndf_from_function(lambda a, b: eval_brdf(a[None], b[None], q[:, None], sig[:, None],
                                                 np.full((16, 1, 3), 0.3), np.full((16, 1, 3), 0.02)),
                          32, 16, 0)
    basis, sigma = axes_from_ndf(d)
    Ri = quat_to_matrix(basis)

    def angle(a, b):  # degrees between axes, mod 180 (the SGGX is symmetric under axis -> -axis)
        return np.degrees(np.arccos(np.abs(np.sum(a * b, -1)).clip(0, 1)))

    identity = np.broadcast_to(np.eye(3), R.shape)
    # normal (eq. 9); measured 6.3 deg, identity 19.6 deg
    ang_n, ang_n0 = angle(Ri[..., 2], R[..., 2]), angle(identity[..., 2], R[..., 2])
    assert np.median(ang_n) < 10
    assert np.median(ang_n) < 0.5 * np.median(ang_n0)
    # tangent (eq. 10 takes the in-plane axis of larger sigma, the true b here, as w_x; so the
    # found w_y is the true t); measured 3.7 deg; identity's x or y axis > 45 deg
    ang_t = angle(Ri[..., 1], R[..., 0])
    ang_t0 = np.minimum(angle(identity[..., 0], R[..., 0]), angle(identity[..., 1], R[..., 0]))
    assert np.median(ang_t) < 10
    assert np.median(ang_t) < 0.25 * np.median(ang_t0)
    # sigma (eq. 12), matched to the true axes: found (s_x, s_y) are the true (s_b, s_t)
    assert np.all(sigma[:, 0] > sigma[:, 1])
    res = np.log(sigma[:, ::-1]) - np.log(sig)
    # per-texel variation: the residual spread (0.09, 0.10 measured) against that of the best
    # constant sigma (the spread of log sig itself, 0.25, 0.28)
    assert np.all(res.std(0) < 0.5 * np.log(sig).std(0))
    # scale: within a factor 1.4 (0.08, 0.22 measured); the fallback sigma (1, 1) scores 1.25, 0.59
    assert np.all(np.median(np.abs(res), 0) < np.log(1.4))
    assert np.all(np.median(np.abs(np.log(sig)), 0) > 1.5 * np.log(1.4))


def test_empty_map_gives_the_documented_fallback():
    basis, sigma = axes_from_ndf(np.zeros((2, 16, 16)))
    np.testing.assert_allclose(quat_to_matrix(basis), np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-12)
    np.testing.assert_array_equal(sigma, 1.0)


def test_lookup_is_bilinear_and_even():
    R = 8
    m, inside = map_directions(R)
    lin = np.tile(np.arange(R, dtype=float), (R, 1))[None]  # value = column index
    w = m[None, 3:5, 2]  # cell centres of row 3, 4 of column 2
    np.testing.assert_allclose(lookup_ndf(lin, w), 2.0, atol=1e-9)
    np.testing.assert_allclose(lookup_ndf(lin, -w), 2.0, atol=1e-9)  # D(-m) = D(m)


@pytest.mark.parametrize("n", [1, 4, 9])
def test_sample_count(n):
    wi, wo, cell = ndf_sample_pairs(8, n, 3)
    _, inside = map_directions(8)
    assert len(wi) == inside.sum() * n
    assert np.all(wi[:, 2] >= 0)
