"""Texels of a pilefit texture the glTF export cannot fit: which, and what is written for them.

A texel is invalid where the texture says so (``valid == 0``: the fit gave up on it; its maps
may hold anything, NaN included; a non-finite map at a valid texel is a corrupt file and an
error). The export writes such a texel as the fit's documented fallback,
:data:`FALLBACK` (a black texel: no diffuse, no specular), leaves it out of the error summary
(its error is NaN in ``OUT.params.exr`` and the error map) and names the count and the values
in the material's ``extras.pilefit`` (:func:`invalid_summary`).
"""

from __future__ import annotations

import numpy as np

from ..params import valid_texels

__all__ = ["FALLBACK", "invalid_texels", "with_fallback", "invalid_summary"]

#: The values written for an invalid texel: the fit's fallback (``docs/textures.md``, ``valid``).
FALLBACK = {"kd": (0.0, 0.0, 0.0), "ks": (0.0, 0.0, 0.0), "basis": (0.0, 0.0, 0.0, 1.0), "sigma": (1.0, 1.0)}


def invalid_texels(tex):
    """(H, W) bool: ``valid == 0`` (none where the texture has no ``valid`` channel;
    :func:`pilefit.params.valid_texels`)."""
    return ~valid_texels(tex)


def with_fallback(tex, bad, where="texture"):
    """``(copy of tex, bad)``: the :data:`FALLBACK` maps hold the fallback at the texels ``bad``
    (H, W), the light-transport channels there are 0 (plain eq. 5). ValueError naming ``where``
    when no texel is left."""
    if bad.all():
        raise ValueError(f"{where}: no valid texel (all {bad.size} have valid = 0)")
    out = {k: np.array(v, dtype=np.float64, copy=True) if isinstance(v, np.ndarray) else v for k, v in tex.items()}
    if not bad.any():
        return out, bad
    for k, v in FALLBACK.items():
        out[k][bad] = v
    for k in ("masking", "multiscatter", "lobe2"):
        if k in out:
            out[k][bad] = 0.0
    return out, bad


def invalid_summary(bad):
    """The ``extras.pilefit`` entries of the invalid texels: their count and what was written."""
    return {"invalid_texels": int(np.count_nonzero(bad)),
            "invalid_texels_written_as": "the fit's fallback: kd = ks = 0, identity basis, sigma = (1, 1) "
                                         "(black; error NaN, left out of the error summary)"}
