"""The Bonn DFMF ``.btf`` layout: the format's constants and its error (SPEC section 3).

The reader is :mod:`pilefit.btf.dfmf_read` (parsing: :mod:`pilefit.btf.dfmf_parse`), the
writer :mod:`pilefit.btf.dfmf_write` (factorisations: :mod:`pilefit.btf.lowrank`), the colour
models :mod:`pilefit.btf.colour`.

Layout (little-endian), as read by Bonn's btflib and the authors' loader:

1. ``!`` + ``DFMF08FC`` (or the FMF tags ``FMF12FCE``, ``FMF06FC``), then an optional ``R``
   (rotations follow the image size).
2. Common header: u32 ``size``, u32 ``version``, three ``char[80]`` (setup, sensor, light
   source), f32 ppmm, f32[3] RGB scale; version > 1: u32 cosine flag; > 2: u32 length + XML;
   > 3: u32 channel count + length-prefixed names. ``size`` counts the bytes from the
   ``size`` field itself to the end of this block and is checked.
3. u32 nViews; per view: f32 theta, f32 phi (radians), u32 nLights, nLights x (f32 theta,
   f32 phi). Every view must list the same lights.
4. u32 width, u32 height; with ``R``: u32 nRot and nRot row-major 3x3 f32 matrices.
5. DFMF: u32 components, i32 colour model, f32[3] colour mean, f32[9] colour transform; per
   channel: u8 scalar size (2 half, 4 float, 8 double), u32 K, u32 rows (= L V), u32 cols
   (= W H), K singular values, U (rows x K, row-major), SxV (cols x K, row-major, S folded
   in). The file ends there.
6. ``value_c(x, y, l, v) = sum_k U_c[v L + l, k] SxV_c[y W + x, k]``, then the colour model:
   0 plain RGB; 11 log-YUV (``Y = exp(c0) - 1e-5``, ``U = c1 (Y + 1e-5)``,
   ``V = c2 (Y + 1e-5)``, YUV -> RGB). The ``(Y + 1e-5)`` factor is btflib's
   (``undecorrelate.m``); SPEC writes ``c1 Y``, which differs by ``1e-5 c1``. Models 1
   (YUV), 9 (log-Y, UV) and 12 (log-RGB) are decoded too. Nothing is clamped.

Value convention
----------------
A stored value is the reflected-radiance to irradiance ratio ``f cos(theta_i)`` unless the
cosine flag is set (:attr:`BTF.cosine_divided`), in which case it is ``f`` itself.
:meth:`BTF.to_brdf` (and the ``brdf=True`` option of the decoders) returns ``f`` either way:
``value / cos_i`` for ``cos_i > 0`` and a documented ``0`` at or below the horizon.
The fitting code compares the model's ``f cos_i`` (or ``f``, per the flag) with the values.

Row order of decoded arrays is the file's: rows top to bottom as in the BTF's images,
texel ``(x, y)`` is column ``x`` of row ``y``.
"""

from __future__ import annotations

__all__ = ["BTFError", "TAGS", "SCALARS", "SCALAR_NAMES", "factor_bytes"]

#: Signature tags after the ``!``.
TAGS = (b"DFMF08FC", b"FMF12FCE", b"FMF06FC")

#: Scalar size (bytes) -> NumPy dtype of the stored factors.
SCALARS = {2: "<f2", 4: "<f4", 8: "<f8"}

#: The writer's names for the scalar sizes.
SCALAR_NAMES = {"half": 2, "float": 4, "double": 8}


class BTFError(ValueError):
    """A ``.btf`` file (or the arguments for writing one) that cannot be used; names the file."""


def factor_bytes(k, rows, cols, scalar_size):
    """Bytes of one DFMF channel block: u8 scalar size, u32 K, rows, cols, then S, U, SxV."""
    return 13 + int(k) * (1 + int(rows) + int(cols)) * int(scalar_size)
