"""Dome 1 directions and the stereographic projection (SPEC 3)."""

import numpy as np
import pytest

from pilefit.btf import DOME1_RINGS, dome1_directions, from_spherical, stereographic, to_spherical


def test_dome1_rings_counts_and_offsets():
    d = dome1_directions()
    assert d.shape == (151, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-15)
    theta, phi = to_spherical(d)
    i = 0
    for t, n, off in DOME1_RINGS:
        np.testing.assert_allclose(np.degrees(theta[i:i + n]), t, atol=1e-9)
        expect = np.mod(off + np.arange(n) * 360.0 / n, 360)
        got = np.degrees(phi[i:i + n])
        if t == 0:
            got = np.zeros(1)  # azimuth of the normal is arbitrary
        np.testing.assert_allclose(got, expect, atol=1e-9)
        i += n
    assert i == 151
    # the SPEC table
    assert [n for _, n, _ in DOME1_RINGS] == [1, 6, 12, 12, 12, 18, 18, 24, 24, 24]


def test_spherical_round_trip():
    rng = np.random.default_rng(1)
    th = rng.uniform(0, np.pi / 2, 100)
    ph = rng.uniform(0, 2 * np.pi, 100)
    t2, p2 = to_spherical(from_spherical(th, ph))
    np.testing.assert_allclose(t2, th, atol=1e-12)
    np.testing.assert_allclose(p2, ph, atol=1e-12)


def test_stereographic_closed_forms():
    # (x, y) / (1 + z): radius tan(theta / 2)
    th = np.radians([0, 30, 60, 89.9])
    p = stereographic(from_spherical(th, np.zeros(4)))
    np.testing.assert_allclose(p[:, 0], np.tan(th / 2), atol=1e-12)
    np.testing.assert_allclose(p[:, 1], 0, atol=1e-12)
    # below the horizon: lifted onto it (unit circle), straight down -> (1, 0)
    q = stereographic(np.array([[0.0, 1.0, -0.5], [0, 0, -1.0]]))
    np.testing.assert_allclose(q, [[0, 1], [1, 0]], atol=1e-12)
    assert np.all(np.isfinite(stereographic(np.zeros((1, 3)))))


@pytest.mark.parametrize("w", [[1.0, 0, 0], [0.6, 0.8, 0.0]])
def test_stereographic_horizon_is_unit_circle(w):
    np.testing.assert_allclose(np.linalg.norm(stereographic(np.array(w))), 1.0)
