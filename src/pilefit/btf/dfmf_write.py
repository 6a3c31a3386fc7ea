"""Writing Bonn DFMF ``.btf`` files (layout: :mod:`pilefit.btf.dfmf_layout`), block by block.

:func:`write_btf` factorises each colour channel's matrix ``B_c`` (cols = W H texels x
rows = V L pairs) and writes the factors; :func:`write_btf_factors` writes given factors.
The values can be an array, a callable that returns blocks of texels (called again on every
pass: memory stays at one block plus the factors) or an iterator read once. Which
factorisation (see :func:`write_btf`):

* ``n_components = K`` below full rank: the randomised SVD of :mod:`pilefit.btf.lowrank`
  (one-pass sketch for an iterator);
* lossless (``n_components`` None or full rank): the exact SVD when the matrix is small
  (``min(rows, cols) <= EXACT_SVD_MAX`` and its float64 copy within ``EXACT_SVD_BYTES``)
  *and* it reproduces every texel to :data:`LOSSLESS_RTOL` of that texel's largest value;
  otherwise the exact factorisation ``U = I`` (or ``SxV = I``), streamed to the file block
  by block, which stores every value itself (rounded to the scalar type only).

Every file is written under a temporary name and renamed when complete
(:func:`pilefit.atomic.atomic_path`); the free disk space is checked first and any write
error (a full disk) is reported with the file's name, leaving nothing behind.
"""

from __future__ import annotations

import errno
import os
import shutil
import struct
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from .colour import WRITABLE_MODELS
from .dfmf_layout import SCALAR_NAMES, SCALARS, BTFError, factor_bytes
from .dfmf_source import Source, runs
from .directions import to_spherical
from .kept_blocks import KeptBlocks, _nearest_dir
from .lowrank import exact_svd, one_pass_svd, randomized_svd

__all__ = ["write_btf", "write_btf_factors", "write_memory", "btf_file_bytes", "check_free_space",
           "KeptBlocks", "EXACT_SVD_MAX",
           "EXACT_SVD_BYTES", "LOSSLESS_RTOL"]

#: Largest ``min(rows, cols)`` for which a lossless write tries the exact SVD.
EXACT_SVD_MAX = 1024

#: Largest float64 copy of all channels (bytes) the exact SVD may gather.
EXACT_SVD_BYTES = 1 << 30

#: Lossless check of the exact SVD, per scalar type: every stored value must come back
#: within this fraction of its texel's largest ``|value|`` (per channel, in the colour
#: model's space), else the exact ``U = I`` factorisation is written instead. A texel far
#: brighter than the rest (1e30) would otherwise swamp its neighbours' precision.
LOSSLESS_RTOL = {"half": 1e-2, "float": 1e-5, "double": 1e-5}

_CHUNK = 1 << 24  # bytes per write of the identity factors


# --------------------------------------------------------------------------- header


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


def _full_header(lights, views, width, height, K, colour_model, cosine_divided, rotations, metadata):
    names = ["R", "G", "B"] if colour_model == 0 else ["logY", "U/Y", "V/Y"]
    head = _header_bytes(lights, views, width, height, cosine_divided, rotations, names, metadata or {})
    return head + struct.pack("<Ii3f9f", K, colour_model, 0.0, 0.0, 0.0, *np.eye(3).ravel())


# --------------------------------------------------------------------------- sizes


def btf_file_bytes(width, height, n_rows, components, scalar="float", header_bytes=None, n_views=None):
    """Size of a DFMF file, bytes.

    Parameters
    ----------
    width, height : int      texels.
    n_rows : int             light-view pairs ``L V``.
    components : int or sequence of 3 int   K per channel (lossless: ``min(L V, W H)``).
    scalar : 'half', 'float' or 'double'.
    header_bytes : int, optional   the exact header size; else an estimate from ``n_views``
        (``n_views`` None: ``sqrt(n_rows)`` views of ``sqrt(n_rows)`` lights).
    """
    ks = [int(components)] * 3 if np.ndim(components) == 0 else [int(k) for k in components]
    if header_bytes is None:
        v = int(round(np.sqrt(n_rows))) if n_views is None else int(n_views)
        header_bytes = 600 + v * (16 + 8 * max(1, n_rows // max(v, 1)))
    ss = SCALAR_NAMES[scalar]
    cols = int(width) * int(height)
    return int(header_bytes) + sum(factor_bytes(k, n_rows, cols, ss) for k in ks)


def write_memory(width, height, n_rows, n_components=None, block_texels=1024, channels=3):
    """Estimated peak memory of :func:`write_btf` with callable values, bytes (beyond the caller's).

    Formula (measured against ``resource.getrusage`` in ``tests/test_btf_stream.py``):

    * one block: ``9 C n_block rows`` (the caller's float32 block, its channel-major float32
      copy and the finiteness mask) and 64 MiB of BLAS workspace;
    * rank K < full: the randomised SVD's ``52 cols l`` for C = 3 (``l = min(K + 10, rows,
      cols)``: float32 sketches, float64 bases and their Gram temporaries) plus ``3 C rows l 8``;
    * lossless, exact SVD (small matrices): two float64 copies ``2 C cols rows 8``;
    * lossless otherwise (``U = I`` streamed to the file): the identity chunks, 2 x 16 MiB.
    """
    rows, cols, C = int(n_rows), int(width) * int(height), int(channels)
    block = 9 * C * min(int(block_texels), cols) * rows + (64 << 20)
    full = n_components is None or n_components >= min(rows, cols)
    if not full:
        ell = min(int(n_components) + 10, rows, cols)
        return block + (52 * C // 3) * cols * ell + 3 * C * rows * ell * 8
    dense = C * rows * cols * 8
    if min(rows, cols) <= EXACT_SVD_MAX and dense <= EXACT_SVD_BYTES:
        return block + 2 * dense
    return block + 2 * _CHUNK


# --------------------------------------------------------------------------- output


def check_free_space(path, nbytes):
    """Refuse (:class:`BTFError`) when ``nbytes`` will not fit in the free space where ``path`` goes."""
    where = _nearest_dir(path)
    try:
        free = shutil.disk_usage(where).free
    except OSError:
        return
    if nbytes > free:
        raise BTFError(f"{path}: the file needs {nbytes / 1e6:.1f} MB of disk space, "
                       f"{where} has {free / 1e6:.1f} MB free")


class _Output:
    """An open temporary file of known size; writes at offsets; errors name the final path."""

    def __init__(self, fh, path, nbytes):
        self.fd, self.path, self.nbytes = fh.fileno(), path, nbytes

    def fail(self, exc):
        raise OSError(exc.errno, f"{self.path}: cannot write the {self.nbytes / 1e6:.1f} MB file: "
                                 f"{exc.strerror or exc}; nothing was left behind") from exc

    def reserve(self):
        if hasattr(os, "posix_fallocate"):
            try:
                os.posix_fallocate(self.fd, 0, self.nbytes)
            except OSError as exc:
                if exc.errno in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):  # not on this file system
                    return
                self.fail(exc)

    def write(self, data, offset):
        mv = memoryview(data).cast("B")
        try:
            while len(mv):
                n = os.pwrite(self.fd, mv, offset)
                mv, offset = mv[n:], offset + n
        except OSError as exc:
            self.fail(exc)


def _as_scalar(arr, dt, path, what, scalar):
    a = np.ascontiguousarray(arr, dtype=dt)
    if not np.all(np.isfinite(a)):
        raise BTFError(f"{path}: {what} do not fit in {scalar} (max |value| {np.max(np.abs(arr)):.3g})")
    return a


def _write_factor_file(path, head, factors, rows, cols, scalar):
    ssize = SCALAR_NAMES[scalar]
    dt = SCALARS[ssize]
    total = len(head) + sum(factor_bytes(len(f[0]), rows, cols, ssize) for f in factors)
    with _reserved_output(path, head, total) as out:
        pos = len(head)
        for c, (s, U, SxV) in enumerate(factors):
            k = len(s)
            out.write(struct.pack("<BIII", ssize, k, rows, cols), pos)
            pos += 13
            for name, arr in (("singular values", s), ("U", U), ("SxV", SxV)):
                a = _as_scalar(arr, dt, path, f"channel {c} {name}", scalar)
                out.write(a, pos)
                pos += a.nbytes
    return Path(path)


@contextmanager
def _reserved_output(path, head, total):
    """An :class:`_Output` of ``total`` bytes at a temporary name beside ``path``, ``head`` written.

    Free space is checked first and the file's size reserved; the file is renamed to ``path``
    when the block succeeds (:func:`pilefit.atomic.atomic_path`), removed when it raises.
    """
    check_free_space(path, total)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            out = _Output(fh, path, total)
            out.reserve()
            out.write(head, 0)
            yield out


def _write_identity_file(path, head, src, scalar):
    """Lossless without an SVD, streamed: ``SxV = B, U = I`` (cols > rows) or ``U = B^T, SxV = I``.

    One pass over the values; each block goes straight to its place in the file. The file
    is as large as the data; the "singular values" are 1 (the layout does not require
    orthonormal factors) and every value is stored itself (rounded to ``scalar``).
    """
    C, rows, cols = src.C, src.rows, src.W * src.H
    ssize = SCALAR_NAMES[scalar]
    dt = np.dtype(SCALARS[ssize])
    K = min(rows, cols)
    data_u = cols <= rows  # the data go to U (rows x K = B^T); else to SxV (cols x K = B)
    per = factor_bytes(K, rows, cols, ssize)
    total = len(head) + C * per
    with _reserved_output(path, head, total) as out:
        base = [len(head) + c * per for c in range(C)]
        off_u = [b + 13 + K * ssize for b in base]
        off_sxv = [o + rows * K * ssize for o in off_u]
        n_id = K  # the identity is K x K
        id_off = off_sxv if data_u else off_u
        step = max(1, _CHUNK // (K * ssize))
        for c in range(C):
            out.write(struct.pack("<BIII", ssize, K, rows, cols), base[c])
            out.write(np.ones(K, dt), base[c] + 13)
            for r0 in range(0, n_id, step):
                n = min(step, n_id - r0)
                eye = np.zeros((n, K), dt)
                eye[np.arange(n), r0 + np.arange(n)] = 1
                out.write(eye, id_off[c] + r0 * K * ssize)
        blocks = src.once() if src.kind == "iter" else src.passes(bands=data_u)
        for t, blk in blocks:
            for c in range(C):
                for t0, i0, n in runs(t):
                    a = _as_scalar(blk[c, i0:i0 + n], dt, path, f"channel {c} values", scalar)
                    if not data_u:  # rows t0.. of SxV
                        out.write(a, off_sxv[c] + t0 * K * ssize)
                        continue
                    aT = np.ascontiguousarray(a.T)  # (rows, n): columns t0.. of U
                    for r in range(rows):
                        out.write(aT[r], off_u[c] + (r * K + t0) * ssize)
    return [np.ones(K)] * C


def _lossless_ok(B, factors, scalar, chunk=256):
    """True if the stored factors give back every value within ``LOSSLESS_RTOL`` of its texel's max."""
    dt = SCALARS[SCALAR_NAMES[scalar]]
    tol = LOSSLESS_RTOL[scalar]
    for c, (s, U, SxV) in enumerate(factors):
        U64 = np.asarray(U, dtype=dt).astype(np.float64)
        S64 = np.asarray(SxV, dtype=dt).astype(np.float64)
        if not (np.all(np.isfinite(U64)) and np.all(np.isfinite(S64))):
            return False
        for i in range(0, B.shape[1], chunk):
            b = B[c, i:i + chunk]
            err = np.max(np.abs(S64[i:i + chunk] @ U64.T - b), axis=1)
            if np.any(err > tol * np.max(np.abs(b), axis=1)):
                return False
    return True


# --------------------------------------------------------------------------- API


def write_btf(path, values, lights, views, n_components=None, colour_model=0, scalar="float",
              cosine_divided=False, rotations=None, width=None, height=None, seed=0,
              power_iterations=1, oversample=10, block_size=16, metadata=None, keep_blocks=False):
    """Write a DFMF ``.btf`` file (truncated SVD per channel), atomically.

    Parameters
    ----------
    path : str or Path
        Output file; written under a temporary name (:func:`pilefit.atomic.atomic_path`) and
        renamed when complete. The free space is checked first; a write error (a full disk)
        raises an ``OSError`` naming ``path`` and leaves nothing behind.
    values : ndarray (H, W, V, L, C), or callable, or iterable
        The BTF values (``f cos_i`` unless ``cosine_divided``), linear RGB (C = 3).
        A callable ``values(x0, y0, w, h) -> (h, w, V, L, C)`` is called once per block and
        pass (it must return the same numbers every time), so memory stays at one block
        plus the factors (:func:`write_memory`); an iterable of ``(x0, y0, block)`` is read
        once (one-pass sketch, less accurate than the multi-pass randomised SVD; lossless:
        streamed exactly). Both need ``width``, ``height``.
    lights, views : array_like (L, 3), (V, 3)   unit directions, local frame.
    n_components : int or None
        K per channel. None (or ``>= min(L V, W H)``): lossless, full rank: the exact SVD
        (through the small Gram matrix) when ``min(L V, W H) <= EXACT_SVD_MAX``, its float64
        copy fits ``EXACT_SVD_BYTES`` and it passes the :data:`LOSSLESS_RTOL` check; else
        the exact factorisation ``U = I`` or ``SxV = I`` (as large as the data), streamed.
        Otherwise a randomised SVD (Halko et al. 2011, ``oversample`` extra columns,
        ``power_iterations`` subspace iterations, :func:`pilefit.btf.lowrank.randomized_svd`;
        each texel's coefficients are then its own values projected on the pair basis, as an
        exact truncated SVD's are, so no texel's values leak into another's),
        seeded by ``seed``: the same numbers (to float32 rounding) whether ``values`` is an
        array or a callable.
    colour_model : 0 or 11   plain RGB, or btflib's log-YUV (luminance below 0 is raised to 0).
    scalar : 'half', 'float' or 'double'   storage of S, U and SxV.
    cosine_divided : bool    the cosine flag (True: values are ``f``).
    rotations : array_like (nRot, 3, 3) or None.
    block_size : int         texels per side of the blocks asked from a callable.
    metadata : dict, optional
        ``measurement_setup``, ``image_sensor``, ``light_source`` (<= 79 characters),
        ``ppmm``, ``rgb_scale``, ``xml``.
    keep_blocks : bool
        For a callable that is expensive to call (a renderer) and a randomised SVD (which
        reads the values ``3 + 2 power_iterations`` times): call it once per block and read the
        block back from a temporary file beside ``path`` on the later passes
        (:class:`KeptBlocks`: the same numbers, no more memory; blocks that do not fit on the
        disk are computed again). Ignored for arrays, iterators and lossless writes (one pass).

    Returns
    -------
    dict with ``singular_values`` (list of (K,) arrays per channel), ``path`` and, with
    ``keep_blocks``, ``blocks`` (``computed``, ``kept``, ``read`` counts, ``kept_bytes``).
    """
    path = Path(path)
    lights = np.asarray(lights, dtype=np.float64)
    views = np.asarray(views, dtype=np.float64)
    for name, d in (("lights", lights), ("views", views)):
        if d.ndim != 2 or d.shape[1] != 3 or len(d) < 1 or not np.all(np.isfinite(d)):
            raise BTFError(f"{path}: {name} must be a finite (n, 3) array, got shape {d.shape}")
    L, V = len(lights), len(views)
    if colour_model not in WRITABLE_MODELS:
        raise BTFError(f"{path}: the writer supports colour models 0 and 11, not {colour_model}")
    if scalar not in SCALAR_NAMES:
        raise BTFError(f"{path}: scalar must be 'half', 'float' or 'double', not {scalar!r}")
    if isinstance(values, np.ndarray) or (not callable(values) and hasattr(values, "__array__")):
        values = np.asarray(values)
        if values.ndim != 5 or values.shape[2:4] != (V, L) or values.shape[4] != 3:
            raise BTFError(f"{path}: values must have shape (H, W, {V}, {L}, 3), got {values.shape}")
        height, width = values.shape[:2]
    elif width is None or height is None:
        raise BTFError(f"{path}: width and height are needed when values is a callable or iterator")
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise BTFError(f"{path}: the image size must be at least 1 x 1 texels, got {width} x {height}")
    width, height = int(width), int(height)
    if int(block_size) != block_size or block_size < 1:
        raise BTFError(f"{path}: block_size must be an integer >= 1, got {block_size!r}")
    C = 3
    rows, cols = L * V, width * height
    full = n_components is None or n_components >= min(rows, cols)
    if not full and (int(n_components) != n_components or n_components < 1):
        raise BTFError(f"{path}: n_components must be an integer >= 1, got {n_components}")
    K = min(rows, cols) if full else int(n_components)
    check_free_space(path, btf_file_bytes(width, height, rows, min(K, rows, cols), scalar, n_views=V))
    src = Source(values, width, height, rows, C, colour_model, int(block_size), path)
    rng = np.random.default_rng(seed)

    def header(k):
        return _full_header(lights, views, width, height, k, colour_model, cosine_divided, rotations, metadata)

    if full:
        if src.kind != "iter" and min(rows, cols) <= EXACT_SVD_MAX and C * rows * cols * 8 <= EXACT_SVD_BYTES:
            B = src.gather(np.float64)
            factors = [exact_svd(B[c]) for c in range(C)]
            ok = _lossless_ok(B, factors, scalar)
            del B
            if ok:
                _write_factor_file(path, header(max(len(f[0]) for f in factors)), factors, rows, cols, scalar)
                return {"path": str(path), "singular_values": [np.asarray(f[0]) for f in factors]}
        s = _write_identity_file(path, header(K), src, scalar)
        return {"path": str(path), "singular_values": s}
    kept = None
    if keep_blocks and src.kind == "callable":
        # never the output's own space (checked above), and a fifth of the disk (at least 1 GiB)
        # stays free for everything else running beside it
        total = shutil.disk_usage(_nearest_dir(path)).total
        out_bytes = btf_file_bytes(width, height, rows, K, scalar, n_views=V)
        kept = KeptBlocks(values, path, reserve=out_bytes + max(1 << 30, total // 5))
        src = Source(kept, width, height, rows, C, colour_model, int(block_size), path)
    try:
        if src.kind == "iter":
            factors = one_pass_svd(src.once(), C, rows, cols, K, rng)
        else:
            factors = randomized_svd(src.passes, C, rows, cols, K, oversample, power_iterations, rng)
    finally:
        if kept is not None:  # before the output is written: its space is free again
            kept.close()
    write_btf_factors(path, lights, views, width, height, factors, colour_model=colour_model,
                      scalar=scalar, cosine_divided=cosine_divided, rotations=rotations, metadata=metadata)
    res = {"path": str(path), "singular_values": [np.asarray(f[0]) for f in factors]}
    if kept is not None:
        res["blocks"] = {"computed": kept.computed, "kept": kept.kept, "read": kept.read,
                         "kept_bytes": kept.kept_bytes}
    return res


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
    if scalar not in SCALAR_NAMES:
        raise BTFError(f"{path}: scalar must be 'half', 'float' or 'double', not {scalar!r}")
    if colour_model not in WRITABLE_MODELS:
        raise BTFError(f"{path}: the writer supports colour models 0 and 11, not {colour_model}")
    if len(factors) != 3:
        raise BTFError(f"{path}: need factors for 3 channels, got {len(factors)}")
    for c, (s, U, SxV) in enumerate(factors):
        k = len(s)
        if np.shape(U) != (rows, k) or np.shape(SxV) != (cols, k) or k < 1:
            raise BTFError(f"{path}: channel {c} factors have shapes {np.shape(s)}, {np.shape(U)}, "
                           f"{np.shape(SxV)}; expected (K,), ({rows}, K), ({cols}, K)")
    K = max(len(f[0]) for f in factors)
    head = _full_header(lights, views, width, height, K, colour_model, cosine_divided, rotations, metadata)
    return _write_factor_file(path, head, factors, rows, cols, scalar)
