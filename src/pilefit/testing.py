"""Synthetic fields and symmetry scrambling for tests and benchmarks.

Ground truth for section 4.3 (:mod:`pilefit.post`) and for the error metrics
(:func:`pilefit.diagnostics.parameter_errors`), used by ``tests/test_post.py``,
``tests/test_diagnostics.py`` and ``benchmarks/bench_post.py``:

* :func:`synthetic_truth` -- a smooth brushed-pile parameter field with known orientation;
* :func:`inject` -- the same ``S`` (so the same BRDF) with scrambled bases: flips, swaps, signs.

Not used by the pipeline.
"""

from __future__ import annotations

import numpy as np

from .post import QUARTER_N, TURN_N, TURN_T
from .rotations import matrix_to_quat, normalize, quat_multiply, so3_exp

__all__ = ["synthetic_truth", "inject", "random_texture", "random_lobes", "direction"]


def synthetic_truth(H=48, W=48, phi0=np.radians(30), wobble=np.radians(25), noise_deg=0.0, seed=0):
    """A smooth brushed-pile field: tangent azimuth ``phi0 + wobble * sin(2 pi 1.3 x) cos(2 pi 0.7 y)``
    (``x, y`` in texels / max(H, W); + Gaussian noise of ``noise_deg`` degrees), normal tilted
    12 +- 3 degrees against the tangent, ``sx`` in [0.2, 0.5], ``sy = sx`` x [1.5, 3] (so sx < sy).

    Returns a params dict of float64 ``(H, W, ...)`` arrays: ``basis`` (4), ``sigma`` (2),
    ``ks`` in [0.1, 1) and ``kd`` in [0, 0.1) (3), seeded by ``seed``.
    """
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:H, 0:W] / max(H, W)
    phi = phi0 + wobble * np.sin(2 * np.pi * 1.3 * x) * np.cos(2 * np.pi * 0.7 * y)
    phi = phi + np.radians(noise_deg) * rng.standard_normal(phi.shape)
    tilt = np.radians(12 + 3 * rng.standard_normal(phi.shape))
    az = phi + np.pi
    n = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], -1)
    t0 = np.stack([np.cos(phi), np.sin(phi), 0 * phi], -1)
    t = normalize(t0 - np.sum(t0 * n, -1, keepdims=True) * n)
    R = np.stack([t, np.cross(n, t), n], -1)
    sx = rng.uniform(0.2, 0.5, phi.shape)
    sy = sx * rng.uniform(1.5, 3.0, phi.shape)
    return {"basis": matrix_to_quat(R), "sigma": np.stack([sx, sy], -1),
            "ks": rng.uniform(0.1, 1, phi.shape + (3,)), "kd": rng.uniform(0, 0.1, phi.shape + (3,))}


def inject(p, seed=1, swap=0.3, flip_texels=0.05, blobs=6, ndown=0.2, blob_r=(4, 10)):
    """Same S, scrambled bases: flipped discs and texels (about n), flipped normals (about t),
    swapped axes (90 deg about n with sigma exchanged), random quaternion signs.

    Parameters
    ----------
    p : params dict with ``basis`` (H, W, 4) and ``sigma`` (H, W, 2); other keys are copied.
    seed : int   seed of every random choice.
    swap, flip_texels, ndown : float   share of texels with swapped axes, turned about n, turned
        about t (each drawn independently).
    blobs : int, blob_r : (min, max)   discs of radius in ``blob_r`` texels turned about n (XOR
        with the single texels).

    Returns
    -------
    A new dict (``basis`` and ``sigma`` in the input's dtypes); the BRDF of every texel is unchanged.
    """
    rng = np.random.default_rng(seed)
    q = np.asarray(p["basis"], dtype=np.float64)
    s = np.asarray(p["sigma"], dtype=np.float64)
    H, W = q.shape[:2]
    yy, xx = np.mgrid[0:H, 0:W]
    f = rng.random((H, W)) < flip_texels
    for _ in range(blobs):
        cy, cx, r = rng.uniform(0, H), rng.uniform(0, W), rng.uniform(*blob_r)
        f ^= (yy - cy) ** 2 + (xx - cx) ** 2 < r * r
    q = np.where(f[..., None], quat_multiply(q, TURN_N), q)
    d = rng.random((H, W)) < ndown
    q = np.where(d[..., None], quat_multiply(q, TURN_T), q)
    sw = rng.random((H, W)) < swap
    q = np.where(sw[..., None], quat_multiply(q, QUARTER_N), q)
    s = np.where(sw[..., None], s[..., ::-1], s)
    q = q * np.where(rng.random((H, W, 1)) < 0.5, -1, 1)
    out = dict(p)
    out["basis"] = q.astype(np.asarray(p["basis"]).dtype)
    out["sigma"] = s.astype(np.asarray(p["sigma"]).dtype)
    return out


def random_texture(H=12, W=16, seed=3):
    """Varied per-texel bases (normals tilted up to ~35 deg, any azimuth), sigma, albedos."""
    rng = np.random.default_rng(seed)
    rv = rng.normal(scale=0.3, size=(H, W, 3))
    rz = np.zeros((H, W, 3))
    rz[..., 2] = rng.uniform(0, 2 * np.pi, (H, W))
    R = so3_exp(rz) @ so3_exp(rv)
    sx = rng.uniform(0.1, 0.8, (H, W))
    sy = sx + rng.uniform(0.0, 0.8, (H, W))
    return {
        "kd": rng.uniform(0.005, 0.1, (H, W, 3)).astype(np.float32),
        "ks": rng.uniform(0.1, 3.0, (H, W, 3)).astype(np.float32),
        "basis": matrix_to_quat(R).astype(np.float32),
        "sigma": np.stack([sx, sy], -1).astype(np.float32),
        "psnr": np.full((H, W), 30.0, np.float32),
    }


def random_lobes(rng, T):
    """``T`` texels of random parameters over wide ranges, drawn from ``rng`` in this order:
    unit quaternions (T, 4) (any rotation), sigma (T, 2) log-uniform in [1e-3, 10], ks (T, 3)
    uniform in [0, 2), kd (T, 3) uniform in [0, 1). Float64; for oracle tests of eq. 5."""
    q = normalize(rng.normal(size=(T, 4)))
    sigma = np.exp(rng.uniform(np.log(1e-3), np.log(10.0), size=(T, 2)))
    ks = rng.uniform(0, 2, size=(T, 3))
    kd = rng.uniform(0, 1, size=(T, 3))
    return q, sigma, ks, kd


def direction(theta_deg, phi_deg):
    """Unit vector (3,) at polar angle ``theta_deg`` from +z and azimuth ``phi_deg`` (degrees)."""
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])
