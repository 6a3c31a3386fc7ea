"""Appearance-consistent parameter maps: per-texel variation the BRDF cannot see.

The real Alcantara fits vary strongly texel by texel in every parameter (lag-1 correlations
of 0.3-0.6, ks contrast up to 1.3), yet their renderings are smooth: at random light and
view directions the rendered luminance has a lag-1 correlation of 0.64-0.71 and a
coefficient of variation of 0.12-0.14. Their maps compensate one another (a brighter ks
where the lobe is wider or turned away), so most of the per-texel variation lies along the
directions of parameter space that eq. 5 renders alike. Maps drawn with the right marginals
and rank correlations but independent per texel render as speckle (CV 0.21-0.24, lag-1 0.3):
the ``suede`` fabric before :func:`settle_appearance`.

:func:`settle_appearance` moves each texel's parameters the least distance (in units of
:data:`METRIC`) that makes its rendering at :data:`LOOK_PAIRS` match a target: the texture's
own rendering, smoothed along the brushing direction (:func:`streak_smooth`). What eq. 5
cannot see stays; the visible speckle becomes streaks. ``docs/textures.md`` has the
measurements.
"""

from __future__ import annotations

import numpy as np

from ..model import eval_brdf_gradient, luminance, matrix_to_quat, quat_to_matrix
from ..rotations import so3_hat
from .fabric_stats import random_pairs


#: Light and view directions (each (32, 3), local frame) at which appearance is compared
#: (:func:`pilefit.btf.fabric_stats.random_pairs`, seed 7: not the pairs that measure the look).
LOOK_PAIRS = tuple(np.array(w) for w in zip(*random_pairs(32, seed=7)))

#: Scale of each parameter in the distance :func:`settle_appearance` minimises: the local
#: rotation about t, b, n (radians), log sx, log sy, log ks, log kd luminance. kd is held
#: stiffer than its own spread: otherwise dark texels fill in with diffuse light.
METRIC = np.array([0.12, 0.12, 0.40, 0.18, 0.24, 0.90, 0.40])

#: Least z component of a normal after a turn (cos 89 deg): a turn that would lay the normal
#: on or below the plane is not taken.
_MIN_NZ = float(np.cos(np.radians(89.0)))

#: Bounds of the ``suede`` fabric's sx, sy, ks and kd luminance (:mod:`pilefit.btf.synth` draws
#: inside them), kept after each step.
SUEDE_BOUNDS = {"sx": (0.05, 0.9), "sy": (0.08, 3.0), "ks": (1e-4, 20.0), "kd": (5e-6, 0.25)}


def streak_smooth(image, direction, along, across):
    """Periodic Gaussian smoothing of (H, W) ``image``, std ``along`` / ``across`` texels.

    ``direction`` is the unit 2-vector (texture ``x``, ``y``; ``y`` up, against the rows)
    of the ``along`` axis. Applied in the Fourier domain, so the result tiles as the input.
    """
    ku, kv = streak_frequencies(image.shape, direction)
    g = np.exp(-2.0 * np.pi ** 2 * ((along * ku) ** 2 + (across * kv) ** 2))
    return np.fft.ifft2(np.fft.fft2(image) * g).real


def streak_frequencies(shape, direction):
    """Spatial frequencies (cycles per texel) of an (H, W) FFT grid along and across ``direction``.

    ``direction`` is a unit 2-vector in texture ``x``, ``y`` (``y`` up: rows grow downward, so
    the row frequency is negated). Returns ``(ku, kv)``, each broadcastable to (H, W).
    """
    H, W = shape
    fy = -np.fft.fftfreq(H)[:, None]
    fx = np.fft.fftfreq(W)[None, :]
    return fx * direction[0] + fy * direction[1], fy * direction[0] - fx * direction[1]


def _render_log(R, z, chroma):
    """Log luminance of eq. 5 x cos_i at :data:`LOOK_PAIRS` (n, P) and its Jacobian (n, P, 7).

    ``R`` (n, 3, 3) bases, ``z`` (n, 4) log sx, log sy, log ks, log kd luminance, ``chroma``
    (n, 3). Columns of the Jacobian per unit of :data:`METRIC`. The look pairs lie above the
    horizon and kd > 0, so ``f > 0`` and the log is finite.
    """
    n = len(z)
    q = matrix_to_quat(R)
    sig = np.exp(z[:, :2])
    ks = np.exp(z[:, 2:3])
    kd = np.exp(z[:, 3:4])
    wi_all, wo_all = LOOK_PAIRS
    F = np.empty((n, len(wi_all)))
    J = np.empty((n, len(wi_all), 7))
    chain = np.concatenate([np.ones((n, 3)), sig, ks, kd], 1) * METRIC
    for j, (wi, wo) in enumerate(zip(wi_all, wo_all)):
        f, g = eval_brdf_gradient(np.broadcast_to(wi, (n, 3)), np.broadcast_to(wo, (n, 3)), q, sig, ks, kd)
        F[:, j] = np.log(f[:, 0] * wi[2])
        J[:, j] = g[:, 0] / f[:, :1] * chain
    return F, J


def _turn(R, w):
    """``R expm([w]_x)`` for (n, 3, 3) ``R`` and (n, 3) rotation vectors ``w`` (Rodrigues).

    Products by ``einsum`` (no BLAS call, as :func:`_solve_spd`). The guard below 1e-8 rad
    takes the Taylor coefficients (the closed forms divide by the angle).
    """
    th = np.sqrt(np.sum(w * w, axis=1))
    small = th < 1e-8
    ts = np.where(small, 1.0, th)
    a = np.where(small, 1.0, np.sin(ts) / ts)[:, None, None]
    b = np.where(small, 0.5, (1.0 - np.cos(ts)) / ts ** 2)[:, None, None]
    K = so3_hat(w)
    E = np.eye(3) + a * K + b * np.einsum("nij,njk->nik", K, K)
    return np.einsum("nij,njk->nik", R, E)


def _solve_spd(A, b):
    """Solve the (n, k, k) symmetric positive definite systems ``A x = b`` (b (n, k)).

    A batched Cholesky in elementwise NumPy (no LAPACK call), so that the result does not
    depend on the BLAS library's CPU kernels.
    """
    n, k, _ = A.shape
    L = np.zeros_like(A)
    for i in range(k):
        for j in range(i + 1):
            s = A[:, i, j] - np.sum(L[:, i, :j] * L[:, j, :j], axis=1)
            L[:, i, j] = np.sqrt(np.maximum(s, 1e-300)) if i == j else s / L[:, j, j]
    y = np.zeros_like(b)
    for i in range(k):
        y[:, i] = (b[:, i] - np.sum(L[:, i, :i] * y[:, :i], axis=1)) / L[:, i, i]
    x = np.zeros_like(b)
    for i in reversed(range(k)):
        x[:, i] = (y[:, i] - np.sum(L[:, i + 1:, i] * x[:, i + 1:], axis=1)) / L[:, i, i]
    return x


def settle_appearance(params, direction, *, along=3.5, across=0.8, gain=0.35, weight=0.95,
                      damping=0.01, steps=8):
    """Parameter maps whose rendering is the input's, smoothed into streaks.

    Parameters
    ----------
    params : dict of (H, W, ...) maps (kd, ks, basis, sigma), one chromaticity per texel.
    direction : (2,) unit vector, the streaks' direction (texture x, y).
    along, across : float    std (texels) of the target's smoothing (:func:`streak_smooth`).
    gain : float             the smoothed rendering's spread about its mean, as a fraction
        of the input rendering's (per look pair, in log luminance).
    weight : float           the target is ``(1 - weight) * own + weight * smoothed``.
    damping : float          weight of the distance to the input (per look pair, in units of
        :data:`METRIC`): small moves mostly the visible part of the variation.
    steps : int              Gauss-Newton steps, each clipped to 0.5 unit per parameter.

    Returns
    -------
    dict of float32 maps like ``params``, with the input's medians of sx, sy, ks and kd
    luminance (each map rescaled after the steps), ``sigma_x <= sigma_y`` (swapped with a quarter turn
    of the tangent where a step crossed them), every value inside the ``suede`` bounds, and no
    normal turned past 89 deg from the macro normal (such a turn is not taken).

    Raises
    ------
    ValueError
        Where sigma or the kd or ks luminance is not finite and > 0 (the step works in logs).
    """
    H, W = params["kd"].shape[:2]
    n = H * W
    ks0 = params["ks"].reshape(n, 3).astype(np.float64)
    chroma = ks0 / luminance(ks0)[:, None]
    R = quat_to_matrix(params["basis"].reshape(n, 4).astype(np.float64))
    levels = np.stack([params["sigma"][..., 0].ravel(), params["sigma"][..., 1].ravel(), luminance(ks0),
                       luminance(params["kd"].reshape(n, 3).astype(np.float64))], 1).astype(np.float64)
    bad = ~(np.isfinite(levels) & (levels > 0)).all(1)
    if bad.any():  # guard: the step works in logs of these (and f > 0 needs kd > 0)
        raise ValueError(f"settle_appearance: sigma and the kd and ks luminances must be finite and > 0; "
                         f"{int(bad.sum())} of {n} texels are not")
    z0 = np.log(levels)
    F, J = _render_log(R, z0, chroma)  # also the first step's
    img = F.T.reshape(-1, H, W)
    mean = img.mean((1, 2), keepdims=True)
    smooth = np.stack([streak_smooth(im, direction, along, across) for im in img]) - mean
    spread = smooth.std((1, 2), keepdims=True)
    smooth = mean + smooth * np.where(spread > 0, gain * img.std((1, 2), keepdims=True) / np.maximum(spread, 1e-300), 0.0)
    target = ((1.0 - weight) * img + weight * smooth).reshape(len(img), n).T
    lo = np.log([SUEDE_BOUNDS[k][0] for k in ("sx", "sy", "ks", "kd")])
    hi = np.log([SUEDE_BOUNDS[k][1] for k in ("sx", "sy", "ks", "kd")])
    z, turned = z0.copy(), np.zeros((n, 3))
    lam = damping * F.shape[1]
    for step in range(steps):
        if step:
            F, J = _render_log(R, z, chroma)
        u = np.concatenate([turned, z - z0], 1) / METRIC
        A = np.einsum("npi,npj->nij", J, J) + lam * np.eye(7)
        g = np.einsum("npi,np->ni", J, F - target) + lam * u
        du = np.clip(-_solve_spd(A, g), -0.5, 0.5) * METRIC
        turned_R = _turn(R, du[:, :3])
        keep = turned_R[:, 2, 2] < _MIN_NZ  # guard: n stays above the plane
        du[keep, :3] = 0.0
        R = np.where(keep[:, None, None], R, turned_R)
        turned += du[:, :3]
        z = np.clip(z + du[:, 3:], lo, hi)
    # the levels stay: sx, sy, ks, kd keep their medians (a common factor per map, which
    # brightens or widens every texel alike and brings no speckle back)
    z = np.clip(z + np.median(z0, axis=0) - np.median(z, axis=0), lo, hi)
    sx, sy = np.exp(z[:, 0]), np.exp(z[:, 1])
    swap = sx > sy  # the stored convention sx <= sy: a quarter turn about n swaps the axes
    t, b = R[:, :, 0].copy(), R[:, :, 1].copy()
    R[swap, :, 0], R[swap, :, 1] = b[swap], -t[swap]
    sigma = np.stack([np.where(swap, sy, sx), np.where(swap, sx, sy)], 1)
    return {
        "kd": (np.exp(z[:, 3:4]) * chroma).reshape(H, W, 3).astype(np.float32),
        "ks": (np.exp(z[:, 2:3]) * chroma).reshape(H, W, 3).astype(np.float32),
        "basis": matrix_to_quat(R).reshape(H, W, 4).astype(np.float32),
        "sigma": sigma.reshape(H, W, 2).astype(np.float32),
    }
