"""Shared pieces of the parallax estimate: bilinear lookups of the views' images, checks."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .taps import RegistrationError, bilinear_taps

__all__ = ["sample_bilinear", "view_images"]


def sample_bilinear(img, x, y, mode="nearest"):
    """Bilinear lookup of ``img`` (H, W, ...) at positions ``x, y`` (...) -> (..., img.shape[2:])."""
    img = np.asarray(img)
    H, W = img.shape[:2]
    idx, w = bilinear_taps(x, y, W, H, mode)
    flat = img.reshape(H * W, -1)
    out = np.einsum("...k,...kc->...c", w, flat[idx])
    return out.reshape(np.shape(x) + img.shape[2:])


def view_images(values):
    """One image per view: the mean over lights and channels, (V, h, w) float64.

    Parameters
    ----------
    values : (h, w, V, L, C) BTF values (any convention; e.g. :meth:`pilefit.btf.BTF.block`).
    """
    a = np.asarray(values)
    if a.ndim != 5:
        raise RegistrationError(f"values must be (h, w, V, L, C), got shape {a.shape}")
    img = a.mean(axis=(3, 4), dtype=np.float64)  # (h, w, V)
    img = np.where(np.isfinite(img), img, 0.0)
    return np.moveaxis(img, -1, 0)


def _check_height(height, shape):
    h = np.asarray(height, dtype=np.float64)
    if h.shape != tuple(shape):
        raise RegistrationError(f"height map must be {tuple(shape)}, got {h.shape}")
    if not np.all(np.isfinite(h)):
        raise RegistrationError("height map contains NaN or Inf")
    return h


@njit(cache=True, inline="always")
def _tap(img, x, y, wrap):
    """Bilinear value of ``img`` (H, W) at column ``x``, row ``y`` (clamped or periodic)."""
    H, W = img.shape
    if not wrap:
        x = min(max(x, 0.0), W - 1.0)
        y = min(max(y, 0.0), H - 1.0)
    x0 = math.floor(x)
    y0 = math.floor(y)
    fx = x - x0
    fy = y - y0
    c0 = int(x0)
    r0 = int(y0)
    if wrap:
        c0 %= W
        r0 %= H
        c1 = (c0 + 1) % W
        r1 = (r0 + 1) % H
    else:
        c1 = min(c0 + 1, W - 1)
        r1 = min(r0 + 1, H - 1)
    return ((1 - fy) * ((1 - fx) * img[r0, c0] + fx * img[r0, c1])
            + fy * ((1 - fx) * img[r1, c0] + fx * img[r1, c1]))


def _standardise(a):
    """Rows of ``a`` (V, n) to zero mean and unit variance (constant rows -> 0)."""
    a = a - a.mean(axis=1, keepdims=True)
    s = a.std(axis=1, keepdims=True)
    return a / np.where(s > 0, s, 1.0)
