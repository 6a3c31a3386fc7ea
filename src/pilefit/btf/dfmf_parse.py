"""Parsing the DFMF layout (:mod:`pilefit.btf.dfmf_layout`): a bounds-checked cursor, the header, the factors.

Every read names the section it is in, so a truncated or patched file gives a
:class:`~pilefit.btf.dfmf_layout.BTFError` that says where and why; nothing is allocated
from a count before the count is checked against the file length.
"""

from __future__ import annotations

import struct

import numpy as np

from .dfmf_layout import SCALARS, BTFError

__all__ = ["Cursor", "parse_common", "parse_factor", "check_finite"]


class Cursor:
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


def parse_common(cur, path, rotations_flag):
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


def parse_factor(cur, path, what, rows_expected, cols_expected, scalar=None, k=None):
    """One factorised matrix: (scalar size,) K, rows, cols, S, U, SxV, memory-mapped."""
    if scalar is None:
        scalar = cur.u8(f"{what} (scalar size)")
    if scalar not in SCALARS:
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
    dt = SCALARS[scalar]
    s = cur.array(dt, K, f"{what} (singular values)")
    U = cur.array(dt, rows * K, f"{what} (U)").reshape(rows, K)
    SxV = cur.array(dt, cols * K, f"{what} (SxV)").reshape(cols, K)
    return {"scalar": scalar, "K": K, "S": s, "U": U, "SxV": SxV}


def check_finite(arr, path, what, chunk=1 << 22):
    flat = arr.reshape(-1)
    for i in range(0, flat.size, chunk):
        if not np.all(np.isfinite(flat[i:i + chunk])):
            raise BTFError(f"{path}: {what} contains NaN or Inf")
