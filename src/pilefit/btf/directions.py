"""Measured direction sets and their stereographic triangulation (SPEC section 3).

Directions are unit 3-vectors in the local frame (``z`` = macroscopic normal); angles
appear only at file boundaries (:func:`to_spherical`, :func:`from_spherical`).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "DOME1_RINGS",
    "dome1_directions",
    "from_spherical",
    "to_spherical",
    "stereographic",
]

#: Bonn UBO2014 "Dome 1" rings: (theta in degrees, number of directions, phi offset in degrees).
DOME1_RINGS = (
    (0.0, 1, 0.0),
    (11.0, 6, 15.0),
    (23.5, 12, 0.0),
    (30.0, 12, 15.0),
    (37.5, 12, 0.0),
    (45.0, 18, 0.0),
    (52.5, 18, 7.5),
    (60.0, 24, 0.0),
    (67.5, 24, 7.5),
    (75.0, 24, 0.0),
)


def from_spherical(theta, phi):
    """Unit vectors from polar angle ``theta`` and azimuth ``phi`` (radians), shape ``(..., 3)``."""
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def to_spherical(w):
    """``(theta, phi)`` in radians of directions ``w`` (..., 3); ``phi`` in ``[0, 2 pi)``.

    ``w`` need not be normalised; ``theta = atan2(|w_xy|, w_z)`` (0 for the normal).
    """
    w = np.asarray(w, dtype=np.float64)
    theta = np.arctan2(np.hypot(w[..., 0], w[..., 1]), w[..., 2])
    phi = np.mod(np.arctan2(w[..., 1], w[..., 0]), 2 * np.pi)
    return theta, phi


def dome1_directions():
    """The 151 directions of the Bonn Dome 1 sampling (lights and views alike).

    Ring by ring in the order of :data:`DOME1_RINGS` (theta ascending), within a ring
    ``phi = offset + k 360/count`` for ``k = 0 .. count-1``.

    Returns
    -------
    w : ndarray, shape (151, 3), float64 unit vectors, local frame.
    """
    theta, phi = [], []
    for t, n, off in DOME1_RINGS:
        k = np.arange(n)
        theta.append(np.full(n, np.radians(t)))
        phi.append(np.radians(off + k * 360.0 / n))
    return from_spherical(np.concatenate(theta), np.concatenate(phi))


def stereographic(w):
    """Stereographic projection from the south pole, ``(x, y) / (1 + z)``, shape ``(..., 2)``.

    Maps the upper hemisphere onto the unit disk (the horizon onto the unit circle).
    Guard: directions below the horizon are first lifted onto it (``z`` set to 0 and the
    vector renormalised), so every input lands in the closed unit disk; the straight-down
    direction ``(0, 0, -1)`` has no horizon image and maps to ``(1, 0)``.
    """
    w = np.asarray(w, dtype=np.float64)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    below = z < 0
    r = np.hypot(x, y)
    safe = np.where(r > 0, r, 1.0)
    x = np.where(below, np.where(r > 0, x / safe, 1.0), x)
    y = np.where(below, np.where(r > 0, y / safe, 0.0), y)
    z = np.where(below, 0.0, z)
    n = np.sqrt(x * x + y * y + z * z)
    n = np.where(n > 0, n, 1.0)  # guard: zero vector -> projects to the centre
    d = 1.0 + z / n
    return np.stack([x / n / d, y / n / d], axis=-1)
