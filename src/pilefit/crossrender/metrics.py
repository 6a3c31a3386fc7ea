"""Image metrics of the cross-renderer comparison: brightness correlation, highlight orientation, RMSE.

Images are linear RGB radiance (H, W, 3) of the same scene, row 0 at the top (texture row 0,
``+y``), one pixel per texel.
"""

from __future__ import annotations

import numpy as np

from ..model import luminance

__all__ = ["log_correlation", "highlight_orientation", "relative_rmse", "angle_difference"]


def log_correlation(image, reference, floor=1e-3):
    """Pearson correlation of the log luminance of two images.

    Parameters
    ----------
    image, reference : ndarray (H, W, 3)   linear RGB.
    floor : float   luminances below ``floor`` times the reference's 99th percentile are raised
                    to it (the log of a black pixel is not defined; 8-bit renderers quantise there).

    Returns
    -------
    float in [-1, 1] (NaN for a constant image).
    """
    a, b = luminance(np.asarray(image, np.float64)), luminance(np.asarray(reference, np.float64))
    if a.shape != b.shape:
        raise ValueError(f"images of different shapes: {a.shape} and {b.shape}")
    lo = floor * max(float(np.percentile(b, 99)), 1e-30)
    x, y = np.log(np.maximum(a, lo)).ravel(), np.log(np.maximum(b, lo)).ravel()
    x, y = x - x.mean(), y - y.mean()
    d = np.sqrt(np.sum(x * x) * np.sum(y * y))
    return float(np.sum(x * y) / d) if d > 0 else float("nan")


def highlight_orientation(image, threshold=0.2):
    """Orientation of the specular highlight from the second moments of the image above its diffuse level.

    The luminance's diffuse level is its median (the highlight covers a small part of the image);
    the weights are the luminance above ``level + threshold (peak - level)``, so the dim tails
    that the image's edges cut off do not pull the axes toward the edges.

    Parameters
    ----------
    image : ndarray (H, W, 3) or (H, W)   linear radiance, row 0 at the top.
    threshold : float                     share of the highlight's height below which pixels are ignored.

    Returns
    -------
    (angle_deg, elongation) : the long axis, degrees counter-clockwise from the image's +x
    (columns) with +y up (toward row 0), in (-90, 90]; and the ratio of the standard deviations
    along and across it (1: round, no orientation).
    """
    img = np.asarray(image, np.float64)
    L = luminance(img) if img.ndim == 3 else img
    level = float(np.median(L))
    peak = float(L.max())
    w = np.maximum(L - (level + threshold * (peak - level)), 0.0)
    if not np.any(w > 0):
        return float("nan"), 1.0
    H, W = L.shape
    x = np.arange(W)[None, :] + 0.0 * L
    y = -np.arange(H)[:, None] + 0.0 * L
    s = w.sum()
    mx, my = (w * x).sum() / s, (w * y).sum() / s
    cxx = (w * (x - mx) ** 2).sum() / s
    cyy = (w * (y - my) ** 2).sum() / s
    cxy = (w * (x - mx) * (y - my)).sum() / s
    ang = 0.5 * np.degrees(np.arctan2(2 * cxy, cxx - cyy))
    ev = np.linalg.eigvalsh(np.array([[cxx, cxy], [cxy, cyy]]))
    elong = float(np.sqrt(ev[1] / ev[0])) if ev[0] > 0 else float("inf")
    return float(ang if ang > -90 else ang + 180), elong


def angle_difference(a_deg, b_deg):
    """Difference of two orientations (defined modulo 180 degrees), degrees in (-90, 90]."""
    d = (float(a_deg) - float(b_deg)) % 180.0
    return d - 180.0 if d > 90.0 else d


def relative_rmse(image, reference):
    """``RMSE(image - reference) / RMS(reference)`` over all pixels and channels."""
    a, b = np.asarray(image, np.float64), np.asarray(reference, np.float64)
    if a.shape != b.shape:
        raise ValueError(f"images of different shapes: {a.shape} and {b.shape}")
    return float(np.sqrt(np.mean((a - b) ** 2) / max(np.mean(b ** 2), 1e-300)))
