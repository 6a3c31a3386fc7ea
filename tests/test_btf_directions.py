"""Dome 1 directions and the stereographic projection (SPEC 3)."""

import numpy as np
import pytest

from pilefit.btf import DOME1_RINGS, dome1_directions, from_spherical, stereographic, to_spherical


#: The published Dome 1 table (SPEC 3; SparseBTF's ``bonn_angles.bin`` and NeuMIP's
#: ``ubo2014specs.py`` agree): theta (deg), count, azimuth offset (deg), azimuth step (deg),
#: written out here, not taken from :data:`DOME1_RINGS`.
PUBLISHED_DOME1 = [
    (0.0, 1, 0.0, 360.0),
    (11.0, 6, 15.0, 60.0),
    (23.5, 12, 0.0, 30.0),
    (30.0, 12, 15.0, 30.0),
    (37.5, 12, 0.0, 30.0),
    (45.0, 18, 0.0, 20.0),
    (52.5, 18, 7.5, 20.0),
    (60.0, 24, 0.0, 15.0),
    (67.5, 24, 7.5, 15.0),
    (75.0, 24, 0.0, 15.0),
]


def test_dome1_rings_counts_and_offsets():
    d = dome1_directions()
    assert d.shape == (151, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-15)
    theta, phi = to_spherical(d)
    i = 0
    for t, n, off, step in PUBLISHED_DOME1:
        np.testing.assert_allclose(np.degrees(theta[i:i + n]), t, atol=1e-9)
        if t > 0:  # azimuth of the normal is arbitrary
            expect = np.mod(off + step * np.arange(n), 360)
            np.testing.assert_allclose(np.degrees(phi[i:i + n]), expect, atol=1e-9)
        i += n
    assert i == 151
    # a few directions written out: the normal, the first of the 11 deg ring (phi 15), the
    # second of the 52.5 deg ring (index 62, phi 27.5), the last one (theta 75, phi 345)
    s, c = np.sin, np.cos
    r = np.radians
    np.testing.assert_allclose(d[[0, 1, 62, 150]], [
        [0, 0, 1],
        [s(r(11)) * c(r(15)), s(r(11)) * s(r(15)), c(r(11))],
        [s(r(52.5)) * c(r(27.5)), s(r(52.5)) * s(r(27.5)), c(r(52.5))],
        [s(r(75)) * c(r(345)), s(r(75)) * s(r(345)), c(r(75))]], atol=1e-12)
    # the module's table is the published one
    assert [tuple(ring) for ring in DOME1_RINGS] == [(t, n, off) for t, n, off, _ in PUBLISHED_DOME1]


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
