"""Parallax geometry shared by the registration (:mod:`pilefit.parallax`) and the synthetic
height field (:mod:`pilefit.btf.synth_height`): the image shift of each view per texel of
height, and bilinear taps at sub-texel positions. Pure NumPy, no imports of the package.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RegistrationError", "view_shifts", "bilinear_taps", "whole_views", "registration_taps", "registration_positions",
           "WHOLE_TOL"]

_MODES = ("nearest", "wrap")


class RegistrationError(ValueError):
    """Bad input to a registration function (a one-line message naming the problem)."""


def view_shifts(views):
    """Image shift per texel of height of each view, ``t_v`` (V, 2) float64, (dcol, drow).

    Parameters
    ----------
    views : (V, 3) unit view directions in the texture's frame (z out of the surface).

    Returns
    -------
    ndarray (V, 2): ``(vx / vz, -vy / vz)``, i.e. ``tan(theta_o) (cos phi_o, -sin phi_o)``;
    ``vz`` is clipped to ``1e-6`` so a view at the horizon gives a large finite shift.
    """
    v = np.asarray(views, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
        raise RegistrationError(f"views must be a finite (V, 3) array, got shape {v.shape}")
    z = np.clip(v[:, 2], 1e-6, None)
    return np.stack([v[:, 0] / z, -v[:, 1] / z], -1)


def bilinear_taps(x, y, width, height, mode="nearest"):
    """Indices and weights of the bilinear interpolation at sub-texel positions.

    Texel ``(col, row)`` has its centre at ``(col, row)``.

    Parameters
    ----------
    x, y : array_like (...)   columns and rows (float texels).
    width, height : int       the image.
    mode : ``'nearest'`` (positions clamped to the image) or ``'wrap'`` (periodic).

    Returns
    -------
    idx : ndarray (..., 4) int64   flat texel indices ``row * width + col``
    w : ndarray (..., 4) float64   weights (sum 1)
    """
    if mode not in _MODES:
        raise RegistrationError(f"mode must be one of {_MODES}, got {mode!r}")
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if mode == "nearest":
        x = np.clip(x, 0.0, width - 1.0)
        y = np.clip(y, 0.0, height - 1.0)
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = x - x0
    fy = y - y0
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    if mode == "wrap":
        c0, c1 = np.mod(x0, width), np.mod(x0 + 1, width)
        r0, r1 = np.mod(y0, height), np.mod(y0 + 1, height)
    else:
        c0, c1 = x0, np.minimum(x0 + 1, width - 1)
        r0, r1 = y0, np.minimum(y0 + 1, height - 1)
    idx = np.stack([r0 * width + c0, r0 * width + c1, r1 * width + c0, r1 * width + c1], -1)
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], -1)
    return idx, w


#: A view whose displacement is within this of whole texels at every texel is copied, not blended.
WHOLE_TOL = 1e-6


def whole_views(height, t, view_offset):
    """Which views a registration displaces by whole texels everywhere, (V,) bool.

    View ``v`` is displaced by ``height(X) t_v + view_offset_v`` (texels); it is whole where both
    components are within :data:`WHOLE_TOL` of integers at every texel of ``height`` (H, W). The
    cheap test first: a displacement that varies over the map's range of heights is not.
    """
    h = np.asarray(height, dtype=np.float64)
    lo, hi = float(h.min()), float(h.max())
    out = np.zeros(len(t), dtype=bool)
    for v in range(len(t)):
        if abs((hi - lo) * t[v, 0]) >= WHOLE_TOL or abs((hi - lo) * t[v, 1]) >= WHOLE_TOL:
            continue
        d = h[..., None] * t[v] + view_offset[v]
        out[v] = bool(np.all(np.abs(d - np.rint(d)) < WHOLE_TOL))
    return out


def registration_taps(height, t, view_offset, texels, views, whole, mode="nearest"):
    """Where registered texels look up each view: bilinear taps at ``X - height(X) t_v - view_offset_v``.

    Parameters
    ----------
    height : (H, W) height map, texels; ``t`` (V, 2) view shifts (:func:`view_shifts`);
        ``view_offset`` (V, 2) texels (dcol, drow).
    texels : (N,) flat texel indices ``row W + col`` of the registered texels.
    views : (V',) view indices; ``whole`` (V,) bool (:func:`whole_views`): those views are
        looked up at the nearest texel, weights ``(1, 0, 0, 0)`` (a copy, no blending).
    mode : ``'nearest'`` (clamped at the border) or ``'wrap'`` (periodic).

    Returns
    -------
    idx : (N, V', 4) int64 flat source texels; w : (N, V', 4) float64, sum 1.
    """
    H, W = np.shape(height)
    x, y = registration_positions(height, t, view_offset, texels, views, whole)
    return bilinear_taps(x, y, W, H, mode)


def registration_positions(height, t, view_offset, texels, views, whole):
    """The source positions ``X - height(X) t_v - view_offset_v`` of :func:`registration_taps`, unclamped.

    Returns ``x, y`` (N, V') float64, columns and rows; a whole view's are rounded to the texel.
    Positions outside ``[0, W - 1] x [0, H - 1]`` are clamped (or wrapped) by the taps.
    """
    H, W = np.shape(height)
    texels = np.asarray(texels, dtype=np.int64)
    vs = np.asarray(views, dtype=np.int64)
    col, row = (texels % W).astype(np.float64), (texels // W).astype(np.float64)
    hh = np.asarray(height, dtype=np.float64).ravel()[texels][:, None]
    x = col[:, None] - (hh * t[vs, 0] + view_offset[vs, 0])
    y = row[:, None] - (hh * t[vs, 1] + view_offset[vs, 1])
    wv = np.asarray(whole, dtype=bool)[vs]
    x[:, wv], y[:, wv] = np.rint(x[:, wv]), np.rint(y[:, wv])  # exact taps (1, 0, 0, 0)
    return x, y
