"""Environment lighting: the deterministic quadrature of a latitude-longitude radiance map
(:func:`environment_samples`) that :func:`pilefit.render.render_sphere` / ``render_mesh`` sum over."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["environment_samples"]


def environment_samples(env, max_size=64):
    """Quadrature of a latitude-longitude environment map.

    Parameters
    ----------
    env : array_like (He, We, 3)
        Linear RGB radiance; row 0 is the zenith (+z), row ``He - 1`` the nadir; column
        ``j`` has azimuth ``phi = 2 pi (j + 0.5) / We`` (counter-clockwise from +x).
    max_size : int
        The map is box-filtered down to at most ``max_size`` columns first (the cost is
        pixels x samples).

    Returns
    -------
    dirs : (M, 3) world directions of the texel centres.
    weights : (M, 3) radiance times the texel's solid angle
        ``(2 pi / We) (cos theta_top - cos theta_bottom)``; ``weights.sum(0)`` of a constant
        map ``L`` is ``4 pi L``.
    """
    env = np.asarray(env, dtype=np.float64)
    if env.ndim != 3 or env.shape[2] != 3 or env.shape[1] < 2 or env.shape[0] < 1:
        raise ValueError(f"environment map must have shape (H, W, 3), got {env.shape}")
    if not np.all(np.isfinite(env)) or np.any(env < 0):
        raise ValueError("environment map must hold finite non-negative radiance")
    f = max(1, int(math.ceil(env.shape[1] / max_size)))
    He, We = env.shape[0] // f, env.shape[1] // f
    if He < 1:
        f, He, We = 1, env.shape[0], env.shape[1]
    env = env[:He * f, :We * f].reshape(He, f, We, f, 3).mean(axis=(1, 3))
    th_edges = np.linspace(0.0, np.pi, He + 1)
    th = 0.5 * (th_edges[:-1] + th_edges[1:])
    ph = 2 * np.pi * (np.arange(We) + 0.5) / We
    T, P = np.meshgrid(th, ph, indexing="ij")
    dirs = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    dw = (2 * np.pi / We) * (np.cos(th_edges[:-1]) - np.cos(th_edges[1:]))
    weights = (env * dw[:, None, None]).reshape(-1, 3)
    keep = np.any(weights > 0, axis=1)
    return np.ascontiguousarray(dirs[keep]), np.ascontiguousarray(weights[keep])
