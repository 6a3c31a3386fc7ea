"""DFMF colour models: decorrelated channels <-> linear RGB (btflib's conventions).

The DFMF factors hold three channels ``c`` of a colour model (SPEC section 3):

* 0 plain RGB;
* 1 YUV;
* 9 log-Y, U, V: ``Y = exp(c0) - 1e-5``;
* 11 log-YUV: ``Y = exp(c0) - 1e-5``, ``U = c1 (Y + 1e-5)``, ``V = c2 (Y + 1e-5)``;
* 12 log-RGB: ``RGB = exp(c) - 1e-5``.

then YUV -> RGB with btflib's matrix. The ``(Y + 1e-5)`` factor of model 11 is btflib's
(``undecorrelate.m``). Nothing is clamped when decoding. The writer encodes models 0 and 11.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DRR_EPS", "COLOUR_MODELS", "WRITABLE_MODELS", "decode_colour", "encode_colour"]

#: Offset of the log-luminance colour models (btflib's ``drr_eps``).
DRR_EPS = 1e-5

#: Colour models the reader decodes.
COLOUR_MODELS = {0: "RGB", 1: "YUV", 9: "logY-UV", 11: "logY-U/Y-V/Y", 12: "logRGB"}

#: Colour models the writer encodes.
WRITABLE_MODELS = (0, 11)

#: YUV -> RGB as in btflib (rows R, G, B; columns Y, U, V).
YUV2RGB = np.array([[1.0, 0.0, 1.13983], [1.0, -0.39465, -0.5806], [1.0, 2.03211, 0.0]])
RGB2YUV = np.linalg.inv(YUV2RGB)


def decode_colour(c, model):
    """Decorrelated channels -> linear RGB, never clamped.

    Parameters
    ----------
    c : ndarray (..., 3)   channel values of colour model ``model`` (float32 from the reader).
    model : int            a key of :data:`COLOUR_MODELS`.

    Returns
    -------
    rgb : ndarray (..., 3), the dtype of ``c``.
    """
    if model == 0:
        return c
    if model == 12:
        return np.exp(c) - DRR_EPS
    yuv = np.empty_like(c)
    if model == 1:
        yuv[...] = c
    elif model == 9:
        yuv[..., 0] = np.exp(c[..., 0]) - DRR_EPS
        yuv[..., 1:] = c[..., 1:]
    elif model == 11:
        e = np.exp(c[..., 0])
        yuv[..., 0] = e - DRR_EPS
        yuv[..., 1] = c[..., 1] * e
        yuv[..., 2] = c[..., 2] * e
    else:  # the reader refuses other models when it opens a file
        raise ValueError(f"colour model {model} is not one of {sorted(COLOUR_MODELS)}")
    return yuv @ YUV2RGB.T.astype(c.dtype)


def encode_colour(rgb, model):
    """Linear RGB -> the decorrelated channels of ``model`` (0 or 11), float64.

    Parameters
    ----------
    rgb : array_like (..., 3)
    model : int   0 or 11.

    Model 11 cannot hold luminance ``Y <= -1e-5`` (its log); such values are raised to
    ``Y = 0`` with their chromaticity kept (a documented clamp, only below zero).
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    if model == 0:
        return rgb
    if model != 11:
        raise ValueError(f"the writer encodes colour models {WRITABLE_MODELS}, not {model}")
    yuv = rgb @ RGB2YUV.T
    e = np.maximum(yuv[..., 0], 0.0) + DRR_EPS  # guard: log of a non-positive luminance
    out = np.empty_like(yuv)
    out[..., 0] = np.log(e)
    out[..., 1] = yuv[..., 1] / e
    out[..., 2] = yuv[..., 2] / e
    return out
