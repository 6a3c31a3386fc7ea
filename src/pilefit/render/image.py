"""Output of a render: tone mapping linear radiance to 8-bit sRGB (:func:`tonemap`) and
writing it to PNG atomically (:func:`write_png`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..atomic import atomic_path

__all__ = ["tonemap", "write_png", "MAX_EXPOSURE"]


def _srgb(x):
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(np.maximum(x, 0.0031308), 1 / 2.4) - 0.055)


#: Largest exposure magnitude, stops: 2**64 spans float32 radiance from 1e-19 to 1e19.
MAX_EXPOSURE = 64.0


def tonemap(img, exposure=0.0, method="clamp"):
    """Linear radiance -> 8-bit sRGB.

    ``img * 2**exposure`` (exposure in stops, finite, ``|exposure| <=`` :data:`MAX_EXPOSURE`),
    then ``clamp`` to [0, 1] or ``reinhard`` ``x / (1 + x)``, then the sRGB transfer curve.
    NaN is an error. Shape (..., 3) -> uint8.
    """
    exposure = float(exposure)
    if not (abs(exposure) <= MAX_EXPOSURE):  # also NaN
        raise ValueError(f"exposure must be a finite number of stops in [-{MAX_EXPOSURE:g}, "
                         f"{MAX_EXPOSURE:g}], got {exposure!r}")
    img = np.asarray(img, dtype=np.float64)
    if not np.all(np.isfinite(img)):
        raise ValueError("image to tone map contains NaN or Inf")
    with np.errstate(over="ignore"):  # radiance near float64 overflow saturates to white
        x = np.maximum(np.nan_to_num(img * 2.0 ** exposure, posinf=np.finfo(np.float64).max), 0.0)
    if method == "clamp":
        x = np.minimum(x, 1.0)
    elif method == "reinhard":
        x = x / (1.0 + x)
    else:
        raise ValueError(f"unknown tone mapping {method!r}; use 'clamp' or 'reinhard'")
    return np.round(_srgb(x) * 255).astype(np.uint8)


def write_png(path, rgb8):
    """Write an 8-bit (H, W, 3) image to PNG atomically (temporary name, then rename)."""
    # deferred: Pillow (matplotlib's dependency, ~0.1 s) only when a PNG is written
    from PIL import Image

    path = Path(path)
    rgb8 = np.asarray(rgb8)
    if rgb8.dtype != np.uint8 or rgb8.ndim != 3 or rgb8.shape[2] not in (3, 4):
        raise ValueError(f"{path}: expected an (H, W, 3) uint8 image, got {rgb8.dtype} {rgb8.shape}")
    with atomic_path(path) as tmp:
        Image.fromarray(rgb8).save(tmp, format="PNG")
