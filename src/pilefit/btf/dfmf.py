"""Bonn DFMF ``.btf`` files: a memory-mapped reader and a truncated-SVD writer (SPEC section 3).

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

import mmap
import struct
from pathlib import Path

import numpy as np
from numba import njit, prange

from ..atomic import atomic_path
from .directions import from_spherical, to_spherical

__all__ = [
    "BTF",
    "BTFError",
    "read_btf",
    "write_btf",
    "btf_header",
    "to_brdf",
    "COLOUR_MODELS",
    "DRR_EPS",
]

#: Offset of the log-luminance colour models (btflib's ``drr_eps``).
DRR_EPS = 1e-5

#: Colour models this module decodes (and, for 0 and 11, writes).
COLOUR_MODELS = {0: "RGB", 1: "YUV", 9: "logY-UV", 11: "logY-U/Y-V/Y", 12: "logRGB"}

#: YUV -> RGB as in btflib (rows R, G, B; columns Y, U, V).
_YUV2RGB = np.array([[1.0, 0.0, 1.13983], [1.0, -0.39465, -0.5806], [1.0, 2.03211, 0.0]])
_RGB2YUV = np.linalg.inv(_YUV2RGB)

_TAGS = (b"DFMF08FC", b"FMF12FCE", b"FMF06FC")
_SCALARS = {2: "<f2", 4: "<f4", 8: "<f8"}
_SCALAR_NAMES = {"half": 2, "float": 4, "double": 8}


class BTFError(ValueError):
    """A ``.btf`` file (or the arguments for writing one) that cannot be used; names the file."""


# --------------------------------------------------------------------------- parsing


class _Cursor:
    """Bounds-checked little-endian reader over a buffer; every read states its section."""

    def __init__(self, buf, path):
        self.buf = buf
        self.n = len(buf)
        self.pos = 0
        self.path = path

    def need(self, nbytes, what):
        if nbytes < 0 or self.pos + nbytes > self.n:
            raise BTFError(f"{self.path}: truncated in {what}: needs {nbytes} bytes at offset "
                           f"{self.pos}, the file has {self.n}")

    def unpack(self, fmt, what):
        size = struct.calcsize("<" + fmt)
        self.need(size, what)
        out = struct.unpack_from("<" + fmt, self.buf, self.pos)
        self.pos += size
        return out

    def u8(self, what):
        return self.unpack("B", what)[0]

    def u32(self, what):
        return self.unpack("I", what)[0]

    def i32(self, what):
        return self.unpack("i", what)[0]

    def raw(self, nbytes, what):
        self.need(nbytes, what)
        out = bytes(self.buf[self.pos:self.pos + nbytes])
        self.pos += nbytes
        return out

    def array(self, dtype, count, what):
        dtype = np.dtype(dtype)
        self.need(count * dtype.itemsize, what)
        out = np.frombuffer(self.buf, dtype=dtype, count=count, offset=self.pos)
        self.pos += count * dtype.itemsize
        return out


def _cstr(b):
    return b.split(b"\0", 1)[0].decode("latin-1")


def _parse_common(cur, path, rotations_flag):
    """Sections 2-4 of the layout. Returns a dict of header fields."""
    hdr = {}
    start = cur.pos
    size = cur.u32("header size")
    version = cur.u32("header version")
    if version < 1:
        raise BTFError(f"{path}: header version {version} is not a Bonn BTF header version (>= 1)")
    hdr["version"] = version
    hdr["measurement_setup"] = _cstr(cur.raw(80, "header (measurement setup)"))
    hdr["image_sensor"] = _cstr(cur.raw(80, "header (image sensor)"))
    hdr["light_source"] = _cstr(cur.raw(80, "header (light source)"))
    hdr["ppmm"] = cur.unpack("f", "header (ppmm)")[0]
    hdr["rgb_scale"] = list(cur.unpack("3f", "header (RGB scale)"))
    hdr["cosine_flag"] = cur.u32("header (cosine flag)") if version > 1 else 0
    hdr["xml"] = ""
    if version > 2:
        n = cur.u32("header (XML length)")
        hdr["xml"] = cur.raw(n, "header (XML)").decode("utf-8", "replace")
    n_channels = 3
    names = ["R", "G", "B"]
    if version > 3:
        n_channels = cur.u32("header (channel count)")
        if not 1 <= n_channels <= 64:
            raise BTFError(f"{path}: implausible channel count {n_channels} in the header")
        names = []
        for c in range(n_channels):
            n = cur.u32(f"header (name length of channel {c})")
            names.append(cur.raw(n, f"header (name of channel {c})").decode("utf-8", "replace"))
    read = cur.pos - start
    if version <= 4 and size != read:
        raise BTFError(f"{path}: header size mismatch: the header says {size} bytes, "
                       f"version {version} has {read}")
    if version > 4:  # unknown later fields: skip them by the size, never backwards
        if size < read:
            raise BTFError(f"{path}: header size mismatch: the header says {size} bytes, "
                           f"at least {read} were read")
        cur.need(size - read, "header (fields of a later version)")
        cur.pos = start + size
    hdr["n_channels"] = n_channels
    hdr["channel_names"] = names

    n_views = cur.u32("view count")
    # each view needs at least 12 bytes: check before looping
    cur.need(12 * n_views, "view directions")
    if n_views < 1:
        raise BTFError(f"{path}: the file has no view directions")
    views = np.empty((n_views, 2), np.float64)
    lights = None
    for v in range(n_views):
        views[v] = cur.unpack("2f", f"view {v}")
        n_lights = cur.u32(f"light count of view {v}")
        lv = cur.array("<f4", 2 * n_lights, f"light directions of view {v}")
        if lights is None:
            if n_lights < 1:
                raise BTFError(f"{path}: view 0 has no light directions")
            lights = lv.copy()
        elif n_lights != lights.size // 2 or not np.array_equal(lv.view(np.uint32), lights.view(np.uint32)):
            raise BTFError(f"{path}: view {v} disagrees with view 0 on the light directions "
                           f"({n_lights} lights vs {lights.size // 2}); only one light set per file is supported")
    hdr["views_angles"] = views
    hdr["lights_angles"] = lights.reshape(-1, 2).astype(np.float64)
    for name, ang in (("view", views), ("light", hdr["lights_angles"])):
        if not np.all(np.isfinite(ang)):
            raise BTFError(f"{path}: a {name} direction is NaN or Inf")
    hdr["width"] = cur.u32("image width")
    hdr["height"] = cur.u32("image height")
    if hdr["width"] < 1 or hdr["height"] < 1:
        raise BTFError(f"{path}: empty image size {hdr['width']} x {hdr['height']}")
    hdr["rotations"] = None
    if rotations_flag:
        n_rot = cur.u32("rotation count")
        rot = cur.array("<f4", 9 * n_rot, "rotation matrices")
        if n_rot:
            rot = rot.reshape(n_rot, 3, 3).astype(np.float64)
            if not np.all(np.isfinite(rot)):
                raise BTFError(f"{path}: a rotation matrix contains NaN or Inf")
            hdr["rotations"] = rot
    return hdr


def _parse_factor(cur, path, what, rows_expected, cols_expected, scalar=None, k=None):
    """One factorised matrix: (scalar size,) K, rows, cols, S, U, SxV, memory-mapped."""
    if scalar is None:
        scalar = cur.u8(f"{what} (scalar size)")
    if scalar not in _SCALARS:
        raise BTFError(f"{path}: {what}: scalar size {scalar} is not 2, 4 or 8 bytes")
    K = cur.u32(f"{what} (component count)") if k is None else k
    rows = cur.u32(f"{what} (row count)")
    cols = cur.u32(f"{what} (column count)")
    if rows != rows_expected:
        raise BTFError(f"{path}: {what}: {rows} rows, but lights x views (x channels) = {rows_expected}")
    if cols != cols_expected:
        raise BTFError(f"{path}: {what}: {cols} columns, but width x height = {cols_expected}")
    if K < 1:
        raise BTFError(f"{path}: {what}: no components")
    total = K * (1 + rows + cols) * scalar  # Python ints: no overflow
    if cur.pos + total > cur.n:
        raise BTFError(f"{path}: {what}: counts do not match the file length: K={K}, rows={rows}, "
                       f"cols={cols} need {total} bytes at offset {cur.pos}, the file has {cur.n}")
    dt = _SCALARS[scalar]
    s = cur.array(dt, K, f"{what} (singular values)")
    U = cur.array(dt, rows * K, f"{what} (U)").reshape(rows, K)
    SxV = cur.array(dt, cols * K, f"{what} (SxV)").reshape(cols, K)
    return {"scalar": scalar, "K": K, "S": s, "U": U, "SxV": SxV}


def _check_finite(arr, path, what, chunk=1 << 22):
    flat = arr.reshape(-1)
    for i in range(0, flat.size, chunk):
        if not np.all(np.isfinite(flat[i:i + chunk])):
            raise BTFError(f"{path}: {what} contains NaN or Inf")


# --------------------------------------------------------------------------- colour models


def _decode_colour(c, model):
    """Decorrelated channels (..., 3) -> linear RGB (..., 3), float32, never clamped."""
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
    else:  # guarded at open
        raise ValueError(f"colour model {model}")
    return yuv @ _YUV2RGB.T.astype(c.dtype)


def _encode_colour(rgb, model):
    """Linear RGB (..., 3) -> the decorrelated channels of ``model`` (0 or 11), float64.

    Model 11 cannot hold luminance ``Y <= -1e-5`` (its log); such values are raised to
    ``Y = 0`` with their chromaticity kept (a documented clamp, only below zero).
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    if model == 0:
        return rgb
    yuv = rgb @ _RGB2YUV.T
    e = np.maximum(yuv[..., 0], 0.0) + DRR_EPS  # guard: log of a non-positive luminance
    out = np.empty_like(yuv)
    out[..., 0] = np.log(e)
    out[..., 1] = yuv[..., 1] / e
    out[..., 2] = yuv[..., 2] / e
    return out


# --------------------------------------------------------------------------- kernels


@njit(cache=True, parallel=True, fastmath={"reassoc", "contract"})
def _gather_pairs(U, S, rows):
    """``out[n, p, c] = sum_k U[c, rows[n, p], k] S[c, n, k]``; U (C, R, K), S (C, N, K) float32.

    float32 dot products over K (reassociated so they vectorise, as BLAS would).
    """
    C, _, K = U.shape
    N, P = rows.shape
    out = np.empty((N, P, C), np.float32)
    for n in prange(N):
        for c in range(C):
            s = S[c, n]
            for p in range(P):
                u = U[c, rows[n, p]]
                acc = np.float32(0.0)
                for k in range(K):
                    acc += u[k] * s[k]
                out[n, p, c] = acc
    return out


def to_brdf(values, wi, cosine_divided):
    """BRDF values ``f`` from stored BTF values.

    Parameters
    ----------
    values : ndarray, shape (..., C)
    wi : ndarray, shape (..., 3), broadcasting against ``values[..., 0]``; light directions.
    cosine_divided : bool
        The file's convention. False: ``values = f cos_i`` and ``f = values / cos_i``;
        True: the values already are ``f``.

    Returns
    -------
    f : ndarray (..., C), float32; exactly 0 where ``cos_i <= 0`` (no irradiance, guard).
    """
    values = np.asarray(values)
    if cosine_divided:
        return values
    ci = np.asarray(wi)[..., 2].astype(np.float32)
    inv = np.where(ci > 0, 1.0 / np.where(ci > 0, ci, 1.0), 0.0).astype(np.float32)
    return values * inv[..., None]


# --------------------------------------------------------------------------- the BTF object


class BTF:
    """A memory-mapped DFMF/FMF BTF. Create with :func:`read_btf`.

    Attributes
    ----------
    path : Path
    lights : ndarray (L, 3) float64 unit vectors, local frame (z = normal)
    views : ndarray (V, 3) float64 unit vectors
    width, height : int   texels per row, rows
    n_channels : int      colour channels of the decoded values (3)
    cosine_divided : bool False: values are ``f cos(theta_i)``; True: values are ``f``
    colour_model : int    0 RGB, 11 log-YUV, ... (:data:`COLOUR_MODELS`)
    n_components : int    the header's component count
    components : list of int   K of each stored channel matrix
    scalar_size : int     bytes per stored scalar (2, 4, 8)
    rotations : ndarray (nRot, 3, 3) or None
    header : dict         every header field (see :func:`btf_header`)
    format : str          ``'DFMF'`` or ``'FMF'``
    """

    def __init__(self, path, check_finite=True):
        self.path = Path(path)
        p = self.path
        if not p.exists():
            raise BTFError(f"{p}: no such BTF file")
        if not p.is_file():
            raise BTFError(f"{p}: not a regular file")
        size = p.stat().st_size
        if size == 0:
            raise BTFError(f"{p}: empty file")
        with open(p, "rb") as fh:
            try:
                self._mmap = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
            except (ValueError, OSError) as exc:
                raise BTFError(f"{p}: cannot memory-map ({exc})") from exc
        buf = memoryview(self._mmap)
        if buf[:1] != b"!":
            raise BTFError(f"{p}: wrong signature: expected '!DFMF08FC' (or an FMF tag), "
                           f"got {bytes(buf[:10])!r}")
        tag = next((t for t in _TAGS if bytes(buf[1:1 + len(t)]) == t), None)
        if tag is None:
            raise BTFError(f"{p}: wrong signature: expected '!DFMF08FC', '!FMF12FCE' or '!FMF06FC', "
                           f"got {bytes(buf[:10])!r}")
        off = 1 + len(tag)
        has_r = bytes(buf[off:off + 1]) == b"R"
        # The 'R' could in principle be the first byte of the header size: try with the
        # rotations first and fall back to none if that parse fails on the header.
        attempts = [True, False] if has_r else [False]
        err = None
        for rot in attempts:
            cur = _Cursor(buf, p)
            cur.pos = off + (1 if rot else 0)
            try:
                hdr = _parse_common(cur, p, rot)
                err = None
                break
            except BTFError as exc:
                err = err or exc
        if err is not None:
            raise err
        self.header = hdr
        self.format = "DFMF" if tag.startswith(b"DFMF") else "FMF"
        self.signature = "!" + tag.decode() + ("R" if rot else "")
        self.lights = from_spherical(hdr["lights_angles"][:, 0], hdr["lights_angles"][:, 1])
        self.views = from_spherical(hdr["views_angles"][:, 0], hdr["views_angles"][:, 1])
        self.width = int(hdr["width"])
        self.height = int(hdr["height"])
        self.n_channels = int(hdr["n_channels"])
        self.cosine_divided = bool(hdr["cosine_flag"])
        self.rotations = hdr["rotations"]
        L, V, C = len(self.lights), len(self.views), self.n_channels
        if self.format == "DFMF":
            self.n_components = cur.u32("DFMF header (component count)")
            self.colour_model = cur.i32("DFMF header (colour model)")
            self.colour_mean = np.array(cur.unpack("3f", "DFMF header (colour mean)"))
            self.colour_transform = np.array(cur.unpack("9f", "DFMF header (colour transform)")).reshape(3, 3)
            if self.colour_model not in COLOUR_MODELS:
                raise BTFError(f"{p}: unsupported colour model {self.colour_model} "
                               f"(supported: {sorted(COLOUR_MODELS)})")
            if self.colour_model != 0 and C != 3:
                raise BTFError(f"{p}: colour model {self.colour_model} needs 3 channels, the header has {C}")
            self._factors = [_parse_factor(cur, p, f"channel {c}", L * V, self.width * self.height)
                             for c in range(C)]
        else:
            self.colour_model = 0
            self.colour_mean = np.zeros(3)
            self.colour_transform = np.eye(3)
            hv = 0
            if tag == b"FMF12FCE":
                hv = cur.u8("FMF header version")
            if hv >= 1:
                hdr["dynamic_range_reduction"] = cur.u32("FMF header (dynamic range reduction)")
                if hdr["dynamic_range_reduction"] != 0:
                    raise BTFError(f"{p}: FMF dynamic range reduction {hdr['dynamic_range_reduction']} "
                                   "is not supported")
            if hv >= 2:
                ih, iw = cur.unpack("2I", "FMF height map size")
                cur.array("<u2", ih * iw, "FMF height map")
            if hv >= 3:
                raise BTFError(f"{p}: unknown FMF header version {hv}")
            self.n_components = cur.u32("FMF header (component count)")
            scalar = cur.u8("FMF (scalar size)")
            f = _parse_factor(cur, p, "FMF matrix", C * L * V, self.width * self.height, scalar=scalar)
            self._factors = [f]
        if cur.pos != cur.n:
            raise BTFError(f"{p}: counts do not match the file length: the data end at byte {cur.pos}, "
                           f"the file has {cur.n} ({cur.n - cur.pos} trailing bytes)")
        self.components = [f["K"] for f in self._factors]
        self.scalar_size = self._factors[0]["scalar"]
        if check_finite:
            for c, f in enumerate(self._factors):
                for key in ("S", "U", "SxV"):
                    _check_finite(f[key], p, f"channel {c} {key}")
        self._U32 = None

    # ------------------------------------------------------------------ helpers

    def __repr__(self):
        return (f"BTF({str(self.path)!r}, {self.width}x{self.height}, {len(self.lights)} lights x "
                f"{len(self.views)} views, K={self.components}, colour model {self.colour_model})")

    def close(self):
        """Release the memory map (arrays decoded earlier stay valid: they are copies)."""
        self._factors = None
        self._U32 = None
        try:
            self._mmap.close()
        except BufferError:  # a view is still alive somewhere; the map goes with it
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def shape(self):
        """``(height, width, V, L, C)``: the dense shape of :meth:`block` for the whole image."""
        return (self.height, self.width, len(self.views), len(self.lights), self.n_channels)

    def _check_block(self, x0, y0, w, h):
        for name, v in (("x0", x0), ("y0", y0), ("w", w), ("h", h)):
            if int(v) != v:
                raise ValueError(f"{self.path}: block {name}={v!r} is not an integer")
        if w < 1 or h < 1 or x0 < 0 or y0 < 0 or x0 + w > self.width or y0 + h > self.height:
            raise ValueError(f"{self.path}: block x0={x0}, y0={y0}, w={w}, h={h} is outside the "
                             f"{self.width} x {self.height} image")

    def _texels(self, x0, y0, w, h):
        yy, xx = np.mgrid[y0:y0 + h, x0:x0 + w]
        return (yy * self.width + xx).ravel()

    def _u32(self):
        """U of every channel as one float32 array (C', rows, Kmax), zero-padded; cached."""
        if self._U32 is None:
            kmax = max(self.components)
            out = np.zeros((len(self._factors), self._factors[0]["U"].shape[0], kmax), np.float32)
            for c, f in enumerate(self._factors):
                out[c, :, :f["K"]] = f["U"]
            self._U32 = out
        return self._U32

    def _sxv32(self, texels):
        kmax = max(self.components)
        out = np.zeros((len(self._factors), len(texels), kmax), np.float32)
        for c, f in enumerate(self._factors):
            out[c, :, :f["K"]] = f["SxV"][texels]
        return out

    def _finish(self, raw, what):
        """Raw factor products -> RGB values, checked finite."""
        out = _decode_colour(raw, self.colour_model).astype(np.float32, copy=False)
        if not np.all(np.isfinite(out)):
            raise BTFError(f"{self.path}: decoding {what} gives NaN or Inf (overflow in colour model "
                           f"{self.colour_model})")
        return out

    def _decode_rows(self, texels, rows):
        """Values at (texel n, row index rows[n, p]) for the DFMF rows ``v L + l``: (N, P, C)."""
        if self.format == "DFMF":
            return _gather_pairs(self._u32(), self._sxv32(texels), rows)
        C = self.n_channels
        U = self._u32()[0]
        S = self._sxv32(texels)[0]
        rr = (rows[..., None] * C + np.arange(C)).reshape(len(texels), -1)
        out = _gather_pairs(U[None], S[None], rr)
        return out.reshape(len(texels), rows.shape[1], C)

    # ------------------------------------------------------------------ decoders

    def block(self, x0, y0, w, h, brdf=False):
        """Every light-view value of a block of texels.

        Decodes only that block: ``SxV[block rows] @ U^T`` per channel.

        Parameters
        ----------
        x0, y0 : int   first column and row; w, h : int   block width and height, texels.
        brdf : bool    return ``f`` instead of the stored values (see :func:`to_brdf`).

        Returns
        -------
        values : ndarray, shape (h, w, V, L, C), float32.
        """
        self._check_block(x0, y0, w, h)
        t = self._texels(x0, y0, w, h)
        L, V, C = len(self.lights), len(self.views), self.n_channels
        U = self._u32()
        S = self._sxv32(t)
        if self.format == "DFMF":
            raw = np.empty((len(t), V * L, C), np.float32)
            for c in range(C):
                raw[:, :, c] = S[c] @ U[c].T
        else:
            raw = (S[0] @ U[0].T).reshape(len(t), V * L, C)
        out = self._finish(raw, f"block x0={x0} y0={y0} w={w} h={h}").reshape(h, w, V, L, C)
        if brdf:
            out = to_brdf(out, self.lights[None, :, :], self.cosine_divided)
        return out

    def pair_indices(self, x, y, n_pairs, seed):
        """Row indices ``v L + l`` of the light-view pairs of texel ``(x, y)``, sorted.

        A random subset of ``n_pairs`` distinct pairs drawn with
        ``numpy.random.default_rng([seed, x, y])``, so it depends only on the seed and the
        texel's position. ``n_pairs`` None or ``>= L V``: all pairs in order.
        """
        total = len(self.lights) * len(self.views)
        if n_pairs is None or n_pairs >= total:
            return np.arange(total)
        if n_pairs < 1:
            raise ValueError(f"{self.path}: n_pairs must be >= 1, got {n_pairs}")
        if seed < 0:
            raise ValueError(f"{self.path}: seed must be >= 0, got {seed}")
        rng = np.random.default_rng([int(seed), int(x), int(y)])
        return np.sort(rng.choice(total, size=int(n_pairs), replace=False))

    def pairs(self, x0, y0, w, h, n_pairs=4096, seed=0, brdf=False):
        """A seeded random subset of light-view pairs for every texel of a block.

        Parameters
        ----------
        x0, y0, w, h : int   the block (columns x0..x0+w-1, rows y0..y0+h-1).
        n_pairs : int or None
            Pairs per texel; None or ``>= L V`` gives all pairs in the fixed order
            ``v L + l`` (and ``wi``, ``wo`` are then read-only broadcast views).
        seed : int >= 0
            Each texel's subset is drawn from ``default_rng([seed, x, y])``
            (:meth:`pair_indices`): it does not depend on the block.
        brdf : bool   return ``f`` instead of the stored values.

        Returns
        -------
        wi : ndarray (h, w, P, 3)   light directions, float32
        wo : ndarray (h, w, P, 3)   view directions, float32
        values : ndarray (h, w, P, C) float32
        """
        self._check_block(x0, y0, w, h)
        L, V = len(self.lights), len(self.views)
        t = self._texels(x0, y0, w, h)
        full = n_pairs is None or n_pairs >= L * V
        if full:
            rows = np.broadcast_to(np.arange(L * V), (len(t), L * V))
        else:
            rows = np.stack([self.pair_indices(x0 + i % w, y0 + i // w, n_pairs, seed)
                             for i in range(len(t))])
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        vals = self._finish(self._decode_rows(t, rows), f"pairs of block x0={x0} y0={y0}")
        P = rows.shape[1]
        l32 = self.lights.astype(np.float32)
        v32 = self.views.astype(np.float32)
        if full:
            wi = np.broadcast_to(np.tile(l32, (V, 1)), (h, w, P, 3))
            wo = np.broadcast_to(np.repeat(v32, L, axis=0), (h, w, P, 3))
        else:
            wi = l32[rows % L].reshape(h, w, P, 3)
            wo = v32[rows // L].reshape(h, w, P, 3)
        vals = vals.reshape(h, w, P, self.n_channels)
        if brdf:
            vals = to_brdf(vals, wi, self.cosine_divided)
        return wi, wo, vals

    def image(self, view_index, light_index, brdf=False):
        """One measured image: every texel for one (view, light) pair, shape (H, W, C) float32."""
        L, V = len(self.lights), len(self.views)
        if not (0 <= view_index < V and 0 <= light_index < L):
            raise ValueError(f"{self.path}: image index (view {view_index}, light {light_index}) "
                             f"outside {V} views x {L} lights")
        r = view_index * L + light_index
        U = self._u32()
        C = self.n_channels
        raw = np.empty((self.width * self.height, C), np.float32)
        for c in range(C):
            f = self._factors[0 if self.format == "FMF" else c]
            rr = r * C + c if self.format == "FMF" else r
            raw[:, c] = np.asarray(f["SxV"], dtype=np.float32) @ U[0 if self.format == "FMF" else c, rr, :f["K"]]
        out = self._finish(raw, f"image (view {view_index}, light {light_index})")
        out = out.reshape(self.height, self.width, C)
        if brdf:
            out = to_brdf(out, self.lights[light_index], self.cosine_divided)
        return out

    def to_brdf(self, values, wi):
        """``f`` from values decoded from this file (:func:`to_brdf` with its cosine flag)."""
        return to_brdf(values, wi, self.cosine_divided)

    def info(self):
        """The header as a JSON-ready dict (what ``pilefit info`` prints)."""
        th_l, ph_l = to_spherical(self.lights)
        th_v, ph_v = to_spherical(self.views)
        return {
            "path": str(self.path),
            "signature": self.signature,
            "format": self.format,
            "header_version": self.header["version"],
            "width": self.width,
            "height": self.height,
            "n_channels": self.n_channels,
            "channel_names": self.header["channel_names"],
            "n_lights": len(self.lights),
            "n_views": len(self.views),
            "light_theta_deg": sorted({round(float(t), 3) for t in np.degrees(th_l)}),
            "view_theta_deg": sorted({round(float(t), 3) for t in np.degrees(th_v)}),
            "n_components": self.n_components,
            "components": self.components,
            "scalar_size": self.scalar_size,
            "colour_model": self.colour_model,
            "colour_model_name": COLOUR_MODELS.get(self.colour_model, "?"),
            "cosine_flag": int(self.header["cosine_flag"]),
            "cosine_divided": self.cosine_divided,
            "rotations": 0 if self.rotations is None else len(self.rotations),
            "measurement_setup": self.header["measurement_setup"],
            "image_sensor": self.header["image_sensor"],
            "light_source": self.header["light_source"],
            "ppmm": self.header["ppmm"],
            "rgb_scale": self.header["rgb_scale"],
            "xml": self.header["xml"],
            "file_bytes": self.path.stat().st_size,
        }


def read_btf(path, check_finite=True):
    """Open a Bonn DFMF (or FMF) ``.btf`` file, memory-mapped.

    Every count is checked against the file length before anything is mapped; the header
    size is checked; with ``check_finite`` (default) the stored factors are scanned once
    for NaN / Inf. Raises :class:`BTFError` (a ``ValueError``) naming the file and the cause.
    """
    return BTF(path, check_finite=check_finite)


def btf_header(path):
    """The header of a ``.btf`` file as a dict (see :meth:`BTF.info`)."""
    with read_btf(path, check_finite=False) as b:
        return b.info()


# --------------------------------------------------------------------------- writing


def _pack_str80(s):
    b = str(s or "").encode("latin-1", "replace")[:79]
    return b + b"\0" * (80 - len(b))


def _header_bytes(lights, views, width, height, cosine_divided, rotations, channel_names, meta):
    ppmm = float(meta.get("ppmm", 0.0))
    rgb_scale = meta.get("rgb_scale", (1.0, 1.0, 1.0))
    xml = str(meta.get("xml", "")).encode("utf-8")
    body = b"".join([
        struct.pack("<I", 4),  # version
        _pack_str80(meta.get("measurement_setup", "pilefit synthetic")),
        _pack_str80(meta.get("image_sensor", "")),
        _pack_str80(meta.get("light_source", "")),
        struct.pack("<f3f", ppmm, *rgb_scale),
        struct.pack("<I", 1 if cosine_divided else 0),
        struct.pack("<I", len(xml)), xml,
        struct.pack("<I", len(channel_names)),
        b"".join(struct.pack("<I", len(n.encode())) + n.encode() for n in channel_names),
    ])
    common = struct.pack("<I", len(body) + 4) + body
    th_l, ph_l = to_spherical(lights)
    th_v, ph_v = to_spherical(views)
    light_block = struct.pack("<I", len(lights)) + np.stack([th_l, ph_l], -1).astype("<f4").tobytes()
    parts = [struct.pack("<I", len(views))]
    for tv, pv in zip(th_v, ph_v):
        parts.append(struct.pack("<2f", tv, pv))
        parts.append(light_block)
    parts.append(struct.pack("<II", width, height))
    rot = np.zeros((0, 3, 3)) if rotations is None else np.asarray(rotations, dtype=np.float64)
    parts.append(struct.pack("<I", len(rot)) + rot.astype("<f4").tobytes())
    return b"!DFMF08FCR" + common + b"".join(parts)


class _Source:
    """The matrices to factorise, ``B_c`` (cols = texels x rows = V L), encoded, float32.

    :meth:`passes` yields ``(texels, block)`` with ``block`` of shape (C, n, V L): for an
    array, one block holding the whole (channel-major) matrix; for a callable, one block
    per ``block x block`` texels (the callable is called again on every pass).
    """

    def __init__(self, values, width, height, rows, C, colour_model, block, path):
        self.rows, self.C, self.model, self.block = rows, C, colour_model, block
        self.W, self.H = width, height
        self.values = values
        self.kind = "array" if isinstance(values, np.ndarray) else ("callable" if callable(values) else "iter")
        self.B = None
        if self.kind == "array":
            self.B = self._channel_major(values, path)

    def _channel_major(self, values, path):
        cols = self.W * self.H
        cm = np.moveaxis(values, -1, 0)
        if self.model == 0 and values.dtype == np.float32 and cm.flags.c_contiguous:
            B = cm.reshape(self.C, cols, self.rows)  # a view: the renderer writes this layout
            _check_finite(B, path, "values")
            return B
        B = np.empty((self.C, cols, self.rows), np.float32)
        flat = values.reshape(cols, self.rows, self.C)
        for i in range(0, cols, 256):
            B[:, i:i + 256] = self._encode(flat[i:i + 256][None], path)
        return B

    def _encode(self, blk, what):
        blk = np.asarray(blk)
        if not np.all(np.isfinite(blk)):
            raise BTFError(f"{what}: values contain NaN or Inf")
        n = blk.shape[0] * blk.shape[1]
        blk = blk.reshape(n, self.rows, self.C)
        if self.model != 0:
            blk = _encode_colour(blk, self.model)
        # channel-major and contiguous, so the products below run at BLAS speed
        return np.ascontiguousarray(np.moveaxis(blk, -1, 0), dtype=np.float32)

    def passes(self, path):
        """Yield ``(texel indices or slice, encoded block (C, n, V L))`` covering the image once."""
        if self.kind == "iter":
            raise RuntimeError("iterators give one pass only")
        if self.B is not None:
            yield slice(0, self.W * self.H), self.B
            return
        bs = self.block
        for y0 in range(0, self.H, bs):
            for x0 in range(0, self.W, bs):
                h, w = min(bs, self.H - y0), min(bs, self.W - x0)
                blk = self.values(x0, y0, w, h)
                if np.ndim(blk) != 5 or np.shape(blk)[:2] != (h, w) or \
                        np.shape(blk)[2] * np.shape(blk)[3] != self.rows or np.shape(blk)[4] != self.C:
                    raise BTFError(f"{path}: values({x0}, {y0}, {w}, {h}) returned shape "
                                   f"{np.shape(blk)}, expected ({h}, {w}, V, L, {self.C})")
                yy, xx = np.mgrid[y0:y0 + h, x0:x0 + w]
                yield (yy * self.W + xx).ravel(), self._encode(blk, path)


def _orth(a, rtol=1e-10):
    """Orthonormal basis of the range of ``a`` (n x l), float64.

    Gram-matrix eigendecomposition, done twice (as CholeskyQR2, but rank-revealing):
    directions with eigenvalue below ``rtol * max`` are dropped, so a rank-deficient
    sketch (e.g. all-zero data) gives fewer columns instead of NaN. Only GEMMs and a
    small ``l x l`` eigenproblem: much faster than LAPACK's QR of a tall matrix here.
    """
    q = np.asarray(a, dtype=np.float64)
    for _ in range(2):
        g = q.T @ q
        lam, vec = np.linalg.eigh(g)
        keep = lam > rtol * max(lam.max(), 1e-300)
        if not np.any(keep):
            return np.zeros((q.shape[0], 0))
        q = (q @ vec[:, keep]) / np.sqrt(lam[keep])
    return q


def _svd_wide(z):
    """SVD of a short, wide matrix ``z`` (l x rows) through its ``l x l`` Gram matrix.

    Returns ``ub (l, r), s (r,), vt (r, rows)`` with the singular values descending and
    only the ``r`` values above ``1e-7 s_max`` (the Gram route loses the smaller ones).
    """
    g = z @ z.T
    lam, vec = np.linalg.eigh(g)
    order = np.argsort(lam)[::-1]
    lam, vec = lam[order], vec[:, order]
    s = np.sqrt(np.clip(lam, 0, None))
    keep = s > 1e-7 * max(s[0] if len(s) else 0.0, 1e-300)
    ub, s = vec[:, keep], s[keep]
    vt = (ub.T @ z) / s[:, None]
    # one re-orthogonalisation of the right vectors for accuracy
    vq = _orth(vt.T)
    if vq.shape[1] == vt.shape[0]:
        m = z @ vq  # (l, r): z = m vq^T exactly within the range
        u2, s2, w2 = np.linalg.svd(m, full_matrices=False)
        return u2, s2, (vq @ w2.T).T
    return ub, s, vt


def _factorise_multipass(src, path, K, oversample, power_iterations, rng):
    """Randomised SVD (Halko, Martinsson, Tropp 2011, alg. 4.4) of ``B_c`` (cols x rows)."""
    C, rows, cols = src.C, src.rows, src.W * src.H
    ell = min(K + oversample, rows, cols)

    def right(M):  # orth(B M), M: list of (rows, l_c)
        Y = [np.zeros((cols, M[c].shape[1]), np.float32) for c in range(C)]
        for t, blk in src.passes(path):
            for c in range(C):
                Y[c][t] = blk[c] @ M[c].astype(np.float32)
        return [_orth(Y[c]) for c in range(C)]

    def left(Q):  # Q^T B  (l_c x rows)
        Z = [np.zeros((Q[c].shape[1], rows), np.float64) for c in range(C)]
        for t, blk in src.passes(path):
            for c in range(C):
                Z[c] += Q[c][t].T.astype(np.float32) @ blk[c]
        return Z

    Q = right([rng.standard_normal((rows, ell)) for _ in range(C)])
    for _ in range(power_iterations):
        Z = left(Q)
        Q = right([_orth(Z[c].T) for c in range(C)])
    Z = left(Q)
    out = []
    for c in range(C):
        ub, s, vt = _svd_wide(Z[c])
        k = min(K, len(s))
        if k == 0:  # all-zero channel: one zero component keeps the layout valid
            out.append((np.zeros(1), np.zeros((rows, 1)), np.zeros((cols, 1))))
            continue
        out.append((s[:k], vt[:k].T, (Q[c] @ ub[:, :k]) * s[:k]))
    return out


def _factorise_single_pass(values, src, path, K, rng):
    """One-pass sketch (Tropp, Yurtsever, Udell, Cevher 2017) for an iterator of blocks."""
    C, rows, W, H = src.C, src.rows, src.W, src.H
    cols = W * H
    k = min(2 * K + 1, rows, cols)
    ell = min(2 * k + 1, cols)
    omega = rng.standard_normal((C, rows, k)).astype(np.float32)
    psi = rng.standard_normal((C, ell, cols)).astype(np.float32)
    Y = np.zeros((C, cols, k), np.float32)
    Wm = np.zeros((C, ell, rows), np.float64)
    seen = np.zeros(cols, np.int32)
    for item in values:
        try:
            x0, y0, blk = item
        except (TypeError, ValueError):
            raise BTFError(f"{path}: an iterator of values must yield (x0, y0, block)") from None
        blk = np.asarray(blk)
        if blk.ndim != 5 or blk.shape[4] != C:
            raise BTFError(f"{path}: block at ({x0}, {y0}) has shape {blk.shape}, expected (h, w, V, L, {C})")
        h, w = blk.shape[:2]
        if x0 < 0 or y0 < 0 or x0 + w > W or y0 + h > H or blk.shape[2] * blk.shape[3] != rows:
            raise BTFError(f"{path}: block at ({x0}, {y0}) of shape {blk.shape} does not fit "
                           f"a {W} x {H} image with {rows} light-view pairs")
        yy, xx = np.mgrid[y0:y0 + h, x0:x0 + w]
        t = (yy * W + xx).ravel()
        seen[t] += 1
        e = src._encode(blk, path)
        for c in range(C):
            Y[c, t] = e[c] @ omega[c]
            Wm[c] += (psi[c][:, t] @ e[c]).astype(np.float64)
    if np.any(seen != 1):
        raise BTFError(f"{path}: the blocks cover {np.sum(seen == 0)} texels zero times and "
                       f"{np.sum(seen > 1)} more than once")
    out = []
    for c in range(C):
        Q = _orth(Y[c].astype(np.float64))
        X = np.linalg.lstsq(psi[c].astype(np.float64) @ Q, Wm[c], rcond=None)[0]
        ux, s, vt = _svd_wide(X)
        k = min(K, len(s))
        if k == 0:  # all-zero channel
            out.append((np.zeros(1), np.zeros((rows, 1)), np.zeros((cols, 1))))
            continue
        out.append((s[:k], vt[:k].T, (Q @ ux[:, :k]) * s[:k]))
    return out


def _gather(src, path, dtype):
    """All of the writer's value passes in one array ``(C, texels, rows)`` of ``dtype``."""
    B = np.zeros((src.C, src.W * src.H, src.rows), dtype)
    for t, blk in src.passes(path):
        for c in range(src.C):
            B[c, t] = blk[c]
    return B


def _factorise_lossless(src, path):
    """An exact factorisation without an SVD: ``SxV = B`` and ``U = I`` (or the transpose).

    Used for full-rank storage of large matrices (``min(rows, cols) > EXACT_SVD_MAX``),
    where LAPACK's SVD would take minutes; the file is then as large as the data and
    the "singular values" are 1 (the layout does not require orthonormal factors).
    """
    C, rows, cols = src.C, src.rows, src.W * src.H
    B = _gather(src, path, np.float32)
    out = []
    for c in range(C):
        if cols <= rows:  # B = I @ B^T^T: SxV = I (cols x cols), U = B^T (rows x cols)
            out.append((np.ones(cols), B[c].T, np.eye(cols, dtype=np.float32)))
        else:
            out.append((np.ones(rows), np.eye(rows, dtype=np.float32), B[c]))
    return out


#: Largest ``min(rows, cols)`` for which a full-rank write uses LAPACK's SVD.
EXACT_SVD_MAX = 1024


def _factorise_exact(src, path):
    """Full-rank SVD of each ``B_c`` through the small Gram matrix (``min(rows, cols)`` square).

    Components with a singular value below ``1e-7 s_max`` are dropped (float32 storage
    cannot hold them anyway), so a rank-deficient matrix gets fewer components.
    """
    C, rows, cols = src.C, src.rows, src.W * src.H
    if min(rows, cols) > EXACT_SVD_MAX:
        return _factorise_lossless(src, path)
    B = _gather(src, path, np.float64)
    out = []
    for c in range(C):
        if cols <= rows:
            ub, s, vt = _svd_wide(B[c])  # B = ub s vt: SxV = ub s, U = vt^T
            sxv, u = ub * s, vt.T
        else:
            ub, s, vt = _svd_wide(B[c].T)  # B^T = ub s vt: U = ub, SxV = vt^T s
            sxv, u = vt.T * s, ub
        if len(s) == 0:  # all-zero channel
            out.append((np.zeros(1), np.zeros((rows, 1)), np.zeros((cols, 1))))
            continue
        out.append((s, u, sxv))
    return out


def write_btf(path, values, lights, views, n_components=None, colour_model=0, scalar="float",
              cosine_divided=False, rotations=None, width=None, height=None, seed=0,
              power_iterations=1, oversample=10, block_size=16, metadata=None):
    """Write a DFMF ``.btf`` file (truncated SVD per channel), atomically.

    Parameters
    ----------
    path : str or Path
        Output file; written under a temporary name (:func:`pilefit.atomic.atomic_path`) and renamed when complete.
    values : ndarray (H, W, V, L, C), or callable, or iterable
        The BTF values (``f cos_i`` unless ``cosine_divided``), linear RGB (C = 3).
        A callable ``values(x0, y0, w, h) -> (h, w, V, L, C)`` is called once per block and
        pass (it must return the same numbers every time), so memory stays at one block
        plus the factors; an iterable of ``(x0, y0, block)`` is read once (one-pass sketch,
        less accurate than the multi-pass randomised SVD). Both need ``width``, ``height``.
    lights, views : array_like (L, 3), (V, 3)   unit directions, local frame.
    n_components : int or None
        K per channel. None (or ``>= min(L V, W H)``): lossless, full rank: the exact SVD
        (through the small Gram matrix) up to ``min(L V, W H) = EXACT_SVD_MAX``, beyond
        that the trivial exact factorisation ``U = I`` or ``SxV = I`` (as large as the
        data). Otherwise a randomised SVD (Halko et al. 2011, ``oversample`` extra
        columns, ``power_iterations`` subspace iterations), seeded by ``seed``.
    colour_model : 0 or 11   plain RGB, or btflib's log-YUV (luminance below 0 is raised to 0).
    scalar : 'half', 'float' or 'double'   storage of S, U and SxV.
    cosine_divided : bool    the cosine flag (True: values are ``f``).
    rotations : array_like (nRot, 3, 3) or None.
    metadata : dict, optional
        ``measurement_setup``, ``image_sensor``, ``light_source`` (<= 79 characters),
        ``ppmm``, ``rgb_scale``, ``xml``.

    Returns
    -------
    dict with ``singular_values`` (list of (K,) arrays per channel) and ``path``.
    """
    path = Path(path)
    lights = np.asarray(lights, dtype=np.float64)
    views = np.asarray(views, dtype=np.float64)
    for name, d in (("lights", lights), ("views", views)):
        if d.ndim != 2 or d.shape[1] != 3 or len(d) < 1 or not np.all(np.isfinite(d)):
            raise BTFError(f"{path}: {name} must be a finite (n, 3) array, got shape {d.shape}")
    L, V = len(lights), len(views)
    if colour_model not in (0, 11):
        raise BTFError(f"{path}: the writer supports colour models 0 and 11, not {colour_model}")
    if scalar not in _SCALAR_NAMES:
        raise BTFError(f"{path}: scalar must be 'half', 'float' or 'double', not {scalar!r}")
    if isinstance(values, np.ndarray) or (not callable(values) and hasattr(values, "__array__")):
        values = np.asarray(values)
        if values.ndim != 5 or values.shape[2:4] != (V, L) or values.shape[4] != 3:
            raise BTFError(f"{path}: values must have shape (H, W, {V}, {L}, 3), got {values.shape}")
        height, width = values.shape[:2]
    elif width is None or height is None:
        raise BTFError(f"{path}: width and height are needed when values is a callable or iterator")
    width, height = int(width), int(height)
    if width < 1 or height < 1:
        raise BTFError(f"{path}: empty image size {width} x {height}")
    C = 3
    rows, cols = L * V, width * height
    src = _Source(values, width, height, rows, C, colour_model, int(block_size), path)
    rng = np.random.default_rng(seed)
    full = n_components is None or n_components >= min(rows, cols)
    if not full and n_components < 1:
        raise BTFError(f"{path}: n_components must be >= 1, got {n_components}")
    if src.kind == "iter":
        if full:
            n_components = min(rows, cols)
        factors = _factorise_single_pass(values, src, path, int(n_components), rng)
    elif full:
        factors = _factorise_exact(src, path)
    else:
        factors = _factorise_multipass(src, path, int(n_components), oversample, power_iterations, rng)
    write_btf_factors(path, lights, views, width, height, factors, colour_model=colour_model,
                      scalar=scalar, cosine_divided=cosine_divided, rotations=rotations, metadata=metadata)
    return {"path": str(path), "singular_values": [np.asarray(f[0]) for f in factors]}


def write_btf_factors(path, lights, views, width, height, factors, colour_model=0, scalar="float",
                      cosine_divided=False, rotations=None, metadata=None):
    """Write given factors as a DFMF file, atomically (the last step of :func:`write_btf`).

    Parameters
    ----------
    factors : list of 3 tuples ``(s (K,), U (L V, K), SxV (W H, K))``, one per channel, in
        the decorrelated space of ``colour_model``; ``value_c = SxV_c[y W + x] . U_c[v L + l]``.
    Other parameters as :func:`write_btf`.
    """
    path = Path(path)
    lights = np.asarray(lights, dtype=np.float64)
    views = np.asarray(views, dtype=np.float64)
    L, V = len(lights), len(views)
    rows, cols = L * V, int(width) * int(height)
    if scalar not in _SCALAR_NAMES:
        raise BTFError(f"{path}: scalar must be 'half', 'float' or 'double', not {scalar!r}")
    ssize = _SCALAR_NAMES[scalar]
    if colour_model not in (0, 11):
        raise BTFError(f"{path}: the writer supports colour models 0 and 11, not {colour_model}")
    if len(factors) != 3:
        raise BTFError(f"{path}: need factors for 3 channels, got {len(factors)}")
    for c, (s, U, SxV) in enumerate(factors):
        k = len(s)
        if np.shape(U) != (rows, k) or np.shape(SxV) != (cols, k) or k < 1:
            raise BTFError(f"{path}: channel {c} factors have shapes {np.shape(s)}, {np.shape(U)}, "
                           f"{np.shape(SxV)}; expected (K,), ({rows}, K), ({cols}, K)")
    K = max(len(f[0]) for f in factors)
    dt = _SCALARS[ssize]
    names = ["R", "G", "B"] if colour_model == 0 else ["logY", "U/Y", "V/Y"]
    head = _header_bytes(lights, views, width, height, cosine_divided, rotations, names, metadata or {})
    head += struct.pack("<Ii3f9f", K, colour_model, 0.0, 0.0, 0.0, *np.eye(3).ravel())
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(head)
            for c, (s, U, SxV) in enumerate(factors):
                k = len(s)
                fh.write(struct.pack("<BIII", ssize, k, rows, cols))
                for name, arr in (("singular values", s), ("U", U), ("SxV", SxV)):
                    a = np.ascontiguousarray(arr, dtype=dt)
                    if not np.all(np.isfinite(a)):
                        raise BTFError(f"{path}: channel {c} {name} do not fit in {scalar} "
                                       f"(max |value| {np.max(np.abs(arr)):.3g})")
                    fh.write(memoryview(a).cast("B"))
    return path
