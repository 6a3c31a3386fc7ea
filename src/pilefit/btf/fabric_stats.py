"""Texture statistics of a fabric's parameter maps: how grainy, streaked and glossy it is.

Each function takes a params dict (``kd``, ``ks`` (H, W, 3), ``basis`` (H, W, 4) quaternion
(x, y, z, w) of ``[t b n]``, ``sigma`` (H, W, 2)), as :func:`pilefit.btf.synth.synthetic_params`
returns and :func:`pilefit.btf.synth.fits_to_params` loads, and returns one number, so that a
synthetic fabric can be compared with the real Alcantara fits (``benchmarks/bench_fabric.py``,
``docs/textures.md``).

Directions follow the texture tangent frame of :mod:`pilefit.states`: ``x`` along a row (array
axis 1, to the right), ``y`` up a column (toward row 0, i.e. against array axis 0). "Along
columns" means from one row to the next within a column (array axis 0), "along rows" from one
column to the next within a row (array axis 1).

Spatial statistics are computed on ``log`` of the ks luminance (floored at :data:`LUM_FLOOR`)
and are *not* periodic: only pairs of texels inside the patch count (the real patches do not
tile), so a periodic synthetic patch and a cropped real one are measured alike.
"""

from __future__ import annotations

import numpy as np

from ..model import eval_brdf, luminance
from ..rotations import quat_to_matrix

__all__ = [
    "LUM_FLOOR",
    "ks_contrast",
    "log_ks",
    "lag1_correlation",
    "autocorrelation",
    "streak_direction",
    "median_sigma",
    "median_kd_ks_ratio",
    "median_tilt",
    "median_luminance",
    "axis_difference",
    "fabric_statistics",
    "random_pairs",
    "flat_rendering",
    "encode_rendering",
    "rendered_look",
]

#: Luminances are floored here before ``log`` (a fit's ks can be exactly 0).
LUM_FLOOR = 1e-6


def ks_contrast(params):
    """Coefficient of variation of the ks luminance across the patch.

    Parameters
    ----------
    params : dict   with ``ks`` (H, W, 3), linear RGB.

    Returns
    -------
    float   ``std / mean`` of the Rec. 709 luminance of ks (dimensionless, population std).
    """
    y = luminance(np.asarray(params["ks"], np.float64))
    return float(y.std() / max(y.mean(), LUM_FLOOR))


def log_ks(params):
    """``log`` of the ks luminance, (H, W) float64, floored at :data:`LUM_FLOOR`."""
    return np.log(np.maximum(luminance(np.asarray(params["ks"], np.float64)), LUM_FLOOR))


def lag1_correlation(params, axis):
    """Lag-1 autocorrelation of log ks luminance along columns (``axis=0``) or rows (``axis=1``).

    Parameters
    ----------
    params : dict   with ``ks`` (H, W, 3).
    axis : 0 or 1   0: neighbours one row apart in the same column (texture ``-y``);
        1: neighbours one column apart in the same row (texture ``x``).

    Returns
    -------
    float   ``mean((l[i] - m)(l[i+1] - m)) / var(l)`` over the pairs inside the patch (not
        periodic), with ``m`` and ``var`` the mean and variance of the whole patch; in [-1, 1].
    """
    if axis not in (0, 1):
        raise ValueError(f"axis must be 0 (along columns) or 1 (along rows), got {axis!r}")
    c = log_ks(params)
    c = c - c.mean()
    v = max(float(np.mean(c * c)), 1e-30)
    a, b = (c[1:], c[:-1]) if axis == 0 else (c[:, 1:], c[:, :-1])
    return float(np.mean(a * b) / v)


def autocorrelation(field, max_lag=3):
    """Non-periodic autocorrelation of a 2-D field at lags up to ``max_lag`` texels.

    Parameters
    ----------
    field : (H, W) array
    max_lag : int   largest lag per axis (must be < H and < W).

    Returns
    -------
    (2 max_lag + 1, 2 max_lag + 1) float64   ``C[max_lag + dr, max_lag + dc]``: the mean of
        ``f[r, c] f[r + dr, c + dc]`` over the pairs inside the field, divided by the field's
        variance (``f`` minus its mean); ``C`` at the centre is 1.
    """
    f = np.asarray(field, np.float64)
    f = f - f.mean()
    H, W = f.shape
    if not 0 < max_lag < min(H, W):
        raise ValueError(f"max_lag must be in [1, {min(H, W) - 1}] for a {H} x {W} field, got {max_lag!r}")
    v = max(float(np.mean(f * f)), 1e-30)
    n = 2 * max_lag + 1
    C = np.empty((n, n))
    for i, dr in enumerate(range(-max_lag, max_lag + 1)):
        for j, dc in enumerate(range(-max_lag, max_lag + 1)):
            a = f[max(dr, 0):H + min(dr, 0), max(dc, 0):W + min(dc, 0)]
            b = f[max(-dr, 0):H + min(-dr, 0), max(-dc, 0):W + min(-dc, 0)]
            C[i, j] = np.mean(a * b) / v
    return C


def streak_direction(params, max_lag=3, field=None):
    """Direction along which the log ks luminance is streaked, and how strongly.

    The principal axis of the tensor ``M = sum_d max(C(d), 0) d d^T / |d|^2`` over the lags
    ``d = (dx, dy) != 0`` with ``|dx|, |dy| <= max_lag`` (:func:`autocorrelation`, ``dx`` along
    rows, ``dy = -dr`` up the columns): the direction in which neighbours stay most alike.

    Parameters
    ----------
    params : dict or None   with ``ks`` (H, W, 3); ignored when ``field`` is given.
    max_lag : int           texels.
    field : (H, W) array or None   a field to measure instead of log ks luminance.

    Returns
    -------
    (angle, elongation) : angle in degrees in [0, 180), counter-clockwise from the texture's
        ``x`` axis (an axis, so 0 and 180 are the same); elongation: the ratio of the tensor's
        eigenvalues, large / small (1 for an isotropic field).
    """
    C = autocorrelation(log_ks(params) if field is None else field, max_lag)
    M = np.zeros((2, 2))
    for i, dr in enumerate(range(-max_lag, max_lag + 1)):
        for j, dc in enumerate(range(-max_lag, max_lag + 1)):
            if dr == 0 and dc == 0:
                continue
            d = np.array([dc, -dr], float)
            M += max(C[i, j], 0.0) * np.outer(d, d) / (d @ d)
    w, v = np.linalg.eigh(M)
    angle = float(np.degrees(np.arctan2(v[1, 1], v[0, 1])) % 180.0)
    return angle, float(w[1] / max(w[0], 1e-30))


def axis_difference(a, b):
    """Smallest difference of two axes given as angles in degrees, in [0, 90]."""
    d = abs((float(a) - float(b)) % 180.0)
    return min(d, 180.0 - d)


def median_sigma(params):
    """Median SGGX standard deviations ``(sx, sy)`` over the patch (``sigma`` (H, W, 2), unitless)."""
    s = np.asarray(params["sigma"], np.float64).reshape(-1, 2)
    return float(np.median(s[:, 0])), float(np.median(s[:, 1]))


def median_kd_ks_ratio(params):
    """Median over the texels of ``luminance(kd) / luminance(ks)`` (dimensionless)."""
    kd = luminance(np.asarray(params["kd"], np.float64))
    ks = np.maximum(luminance(np.asarray(params["ks"], np.float64)), LUM_FLOOR)
    return float(np.median(kd / ks))


def median_luminance(params, key):
    """Median over the texels of the luminance of ``params[key]`` (``"kd"`` or ``"ks"``, (H, W, 3))."""
    return float(np.median(luminance(np.asarray(params[key], np.float64))))


def median_tilt(params):
    """Median angle between the microflake normal (third column of ``basis``) and +z, degrees."""
    n = quat_to_matrix(np.asarray(params["basis"], np.float64))[..., :, 2]
    nz = n[..., 2] / np.linalg.norm(n, axis=-1)
    return float(np.degrees(np.median(np.arccos(np.clip(nz, -1.0, 1.0)))))


def fabric_statistics(params):
    """All of the statistics above, as a dict of floats.

    Keys: ``ks_cv``, ``lag1_columns``, ``lag1_rows``, ``sigma_x``, ``sigma_y``, ``kd_ks``,
    ``kd_median``, ``ks_median`` (luminances), ``tilt_deg``, ``streak_deg``, ``elongation``.
    """
    sx, sy = median_sigma(params)
    ang, el = streak_direction(params)
    return {"ks_cv": ks_contrast(params), "lag1_columns": lag1_correlation(params, 0),
            "lag1_rows": lag1_correlation(params, 1), "sigma_x": sx, "sigma_y": sy,
            "kd_ks": median_kd_ks_ratio(params), "kd_median": median_luminance(params, "kd"),
            "ks_median": median_luminance(params, "ks"), "tilt_deg": median_tilt(params),
            "streak_deg": ang, "elongation": el}


def random_pairs(n=12, seed=1, max_theta_deg=65.0):
    """``n`` light / view pairs ``(wi, wo)`` (unit 3-vectors, local frame), uniform in angle up to
    ``max_theta_deg`` and in azimuth, from ``seed``: the pairs :func:`rendered_look` measures at."""
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(0.0, max_theta_deg, (n, 2)))
    ph = np.radians(rng.uniform(0.0, 360.0, (n, 2)))
    w = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    return list(zip(w[:, 0], w[:, 1]))


def flat_rendering(params, wi, wo):
    """(H, W) luminance of eq. 5 times ``cos_i`` of every texel, lit from ``wi``, seen from ``wo``."""
    H, W = params["kd"].shape[:2]
    n = H * W
    f = eval_brdf(np.broadcast_to(wi, (n, 3)), np.broadcast_to(wo, (n, 3)),
                  params["basis"].reshape(n, 4).astype(np.float64), params["sigma"].reshape(n, 2).astype(np.float64),
                  params["ks"].reshape(n, 3).astype(np.float64), params["kd"].reshape(n, 3).astype(np.float64))
    return (luminance(f) * wi[2]).reshape(H, W)


def encode_rendering(y):
    """A :func:`flat_rendering` ``y`` over its median, clipped at 4 and gamma-encoded (1 / 2.2):
    ``(encoded, median)``; ValueError when the median is not positive (a black fabric)."""
    m = np.median(y)
    if not m > 0:
        raise ValueError("rendered_look: the median rendering is not positive (a black fabric)")
    return np.clip(y / m, 0.0, 4.0) ** (1 / 2.2), m


def rendered_look(params, pairs=None):
    """How grainy the fabric *renders*: (CV, lag-1), medians over ``pairs``.

    Per pair (default :func:`random_pairs`), the :func:`flat_rendering` as :func:`encode_rendering`
    encodes it: its coefficient of variation over the texels; and the lag-1
    correlation of its log (floored at :data:`LUM_FLOOR` times the median), the mean of the two
    axes. The real Alcantara fits: CV 0.12-0.14, lag-1 0.64-0.71 (``docs/textures.md``).
    """
    cv, lag = [], []
    for wi, wo in pairs or random_pairs():
        y = flat_rendering(params, wi, wo)
        g, m = encode_rendering(y)
        cv.append(g.std() / g.mean())
        z = np.log(np.maximum(y, LUM_FLOOR * m))
        z = (z - z.mean()) / max(z.std(), 1e-12)
        lag.append(0.5 * ((z[:, 1:] * z[:, :-1]).mean() + (z[1:] * z[:-1]).mean()))
    return float(np.median(cv)), float(np.median(lag))
