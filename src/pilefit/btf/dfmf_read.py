"""Reading Bonn DFMF (and FMF) ``.btf`` files, memory-mapped (layout: :mod:`pilefit.btf.dfmf_layout`).

* :func:`read_btf` / :class:`BTF`: the header parsed and checked against the file length
  (:mod:`pilefit.btf.dfmf_parse`), the factors memory-mapped, decoded on demand per block
  (:meth:`BTF.block`), per seeded pair subset (:meth:`BTF.pairs`, a numba gather) or per image
  (:meth:`BTF.image`), through the colour model (:mod:`pilefit.btf.colour`);
* :func:`to_brdf`: ``f`` from stored ``f cos_i`` values;
* :func:`btf_header`: the header as a dict (``pilefit info``).
"""

from __future__ import annotations

import mmap
from pathlib import Path

import numpy as np
from numba import njit, prange

from .colour import COLOUR_MODELS, decode_colour
from .dfmf_layout import TAGS, BTFError
from .dfmf_parse import Cursor, parse_common, parse_factor
from .dfmf_parse import check_finite as _scan_finite
from . import draws
from .directions import from_spherical, to_spherical

__all__ = ["BTF", "read_btf", "btf_header", "to_brdf"]


# --------------------------------------------------------------------------- kernels


# The one decode order. Every value of a DFMF file is a dot product of a texel's coefficients
# (a row of SxV) with a row of U. All readers (pairs, blocks, images, registered reads) compute it
# here, as ``acc = 0; acc += u[k] * s[k]`` for k = 0, 1, ..., K-1 in float32, each product and each
# sum rounded (no fastmath: LLVM may neither reassociate nor fuse into FMA). The value of a texel
# therefore depends only on its own coefficients and the row, never on how many texels or rows are
# decoded together, the thread count or the vector width of the CPU (docs/developing.md).


@njit(cache=True, fastmath=False, parallel=True)
def _gather_pairs(U, S, rows, src):
    """``out[n, p, c] = sum_k U[c, rows[n, p], k] S[c, src[n, p], k]``; U (C, R, K), S (C, M, K) float32.

    ``src`` (N, P) indexes the texels of ``S`` (a texel's own row of ``S`` for a plain read,
    the source texel of a registered read, :class:`pilefit.parallax.RegisteredBTF`).
    Each sum in the fixed order k = 0..K-1 (the module's decode order); four pairs at a time,
    each with its own accumulator, so the additions overlap without being reordered.
    """
    C, _, K = U.shape
    N, P = rows.shape
    out = np.empty((N, P, C), np.float32)
    P4 = P - P % 4
    for n in prange(N):
        for c in range(C):
            for p in range(0, P4, 4):
                u0, u1, u2, u3 = U[c, rows[n, p]], U[c, rows[n, p + 1]], U[c, rows[n, p + 2]], U[c, rows[n, p + 3]]
                s0, s1, s2, s3 = S[c, src[n, p]], S[c, src[n, p + 1]], S[c, src[n, p + 2]], S[c, src[n, p + 3]]
                a0 = np.float32(0.0)
                a1 = np.float32(0.0)
                a2 = np.float32(0.0)
                a3 = np.float32(0.0)
                for k in range(K):
                    a0 += u0[k] * s0[k]
                    a1 += u1[k] * s1[k]
                    a2 += u2[k] * s2[k]
                    a3 += u3[k] * s3[k]
                out[n, p, c] = a0
                out[n, p + 1, c] = a1
                out[n, p + 2, c] = a2
                out[n, p + 3, c] = a3
            for p in range(P4, P):
                u = U[c, rows[n, p]]
                s = S[c, src[n, p]]
                acc = np.float32(0.0)
                for k in range(K):
                    acc += u[k] * s[k]
                out[n, p, c] = acc
    return out


@njit(cache=True, fastmath=False, parallel=True)
def _decode_dense(UT, S):
    """``out[m, r, c] = sum_k UT[c, k, r] S[c, m, k]``; UT (C, K, R) (U transposed), S (C, M, K) float32.

    Every row of every texel, in the module's decode order (k = 0..K-1 per value: the loop over
    rows is the vectorised one, so no sum is reordered); the same values as :func:`_gather_pairs`,
    bit for bit. Rows in chunks of 1024 keep a texel's partial sums in the cache.
    """
    C, K, R = UT.shape
    M = S.shape[1]
    out = np.empty((M, R, C), np.float32)
    for m in prange(M):
        acc = np.empty(1024, np.float32)
        for c in range(C):
            s = S[c, m]
            for r0 in range(0, R, 1024):
                r1 = min(R, r0 + 1024)
                n = r1 - r0
                for j in range(n):
                    acc[j] = np.float32(0.0)
                for k in range(K):
                    sk = s[k]
                    u = UT[c, k]
                    for j in range(n):
                        acc[j] += u[r0 + j] * sk
                for j in range(n):
                    out[m, r0 + j, c] = acc[j]
    return out


@njit(cache=True, fastmath=False, parallel=True)
def _dot_rows64(A, B):
    """``out[m, r] = sum_k A[m, k] B[r, k]`` in float64, k = 0..K-1 in order; A (M, K), B (R, K)."""
    M, K = A.shape
    R = B.shape[0]
    out = np.empty((M, R), np.float64)
    for m in prange(M):
        for r in range(R):
            acc = 0.0
            for k in range(K):
                acc += np.float64(A[m, k]) * B[r, k]
            out[m, r] = acc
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
        tag = next((t for t in TAGS if bytes(buf[1:1 + len(t)]) == t), None)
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
            cur = Cursor(buf, p)
            cur.pos = off + (1 if rot else 0)
            try:
                hdr = parse_common(cur, p, rot)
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
            self._factors = [parse_factor(cur, p, f"channel {c}", L * V, self.width * self.height)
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
            f = parse_factor(cur, p, "FMF matrix", C * L * V, self.width * self.height, scalar=scalar)
            self._factors = [f]
        if cur.pos != cur.n:
            raise BTFError(f"{p}: counts do not match the file length: the data end at byte {cur.pos}, "
                           f"the file has {cur.n} ({cur.n - cur.pos} trailing bytes)")
        self.components = [f["K"] for f in self._factors]
        self.scalar_size = self._factors[0]["scalar"]
        self._U32T = None
        if check_finite:
            for c, f in enumerate(self._factors):
                for key in ("S", "U", "SxV"):
                    _scan_finite(f[key], p, f"channel {c} {key}")
        self._U32 = None

    # ------------------------------------------------------------------ helpers

    def __repr__(self):
        return (f"BTF({str(self.path)!r}, {self.width}x{self.height}, {len(self.lights)} lights x "
                f"{len(self.views)} views, K={self.components}, colour model {self.colour_model})")

    def close(self):
        """Release the memory map (arrays decoded earlier stay valid: they are copies)."""
        self._factors = None
        self._U32 = None
        self._U32T = None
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

    def _u32t(self):
        """:meth:`_u32` transposed, (C', Kmax, rows) contiguous (the dense decoder's layout); cached."""
        if getattr(self, "_U32T", None) is None:
            self._U32T = np.ascontiguousarray(np.swapaxes(self._u32(), 1, 2))
        return self._U32T

    def _sxv32(self, texels):
        kmax = max(self.components)
        out = np.zeros((len(self._factors), len(texels), kmax), np.float32)
        for c, f in enumerate(self._factors):
            out[c, :, :f["K"]] = f["SxV"][texels]
        return out

    def finish(self, raw, what):
        """Raw factor products -> RGB values, checked finite."""
        out = decode_colour(raw, self.colour_model).astype(np.float32, copy=False)
        if not np.all(np.isfinite(out)):
            raise BTFError(f"{self.path}: decoding {what} gives NaN or Inf (overflow in colour model "
                           f"{self.colour_model})")
        return out

    def _decode_rows(self, texels, rows):
        """Values at (texel n, row index rows[n, p]) for the DFMF rows ``v L + l``: (N, P, C)."""
        own = np.broadcast_to(np.arange(len(texels))[:, None], rows.shape)
        return self.decode_at(texels, own, rows)

    def coefficients(self, texels):
        """The stored texel factors ``SxV`` of the texels ``texels`` (M,): (C', M, Kmax) float32, zero-padded.

        One matrix per stored channel (C' = C for DFMF, 1 for FMF). A value is the dot product of
        a texel's coefficients with a row of ``U`` (:meth:`decode_at`), so for the linear colour
        model (0) a weighted sum of coefficients decodes to the same weighted sum of values.
        """
        return self._sxv32(np.asarray(texels, dtype=np.int64))

    def decode_at(self, texels, src, rows, coefficients=None):
        """Raw factor products at (texel ``texels[src[n, p]]``, row ``rows[n, p]``): (N, P, C) float32.

        ``texels`` (M,) flat texel indices ``y W + x``; ``src`` (N, P) indices into them; ``rows``
        (N, P) the rows ``v L + l``. ``coefficients`` (C', M, Kmax), optional: used instead of the
        texels' own (:meth:`coefficients`; ``texels`` is then ignored). Before the colour model
        (:meth:`finish` decodes them).
        """
        src = np.ascontiguousarray(src, dtype=np.int64)
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        S = self.coefficients(texels) if coefficients is None else np.ascontiguousarray(coefficients, np.float32)
        if self.format == "DFMF":
            return _gather_pairs(self._u32(), S, rows, src)
        C = self.n_channels
        N, P = rows.shape
        rr = (rows[..., None] * C + np.arange(C)).reshape(N, -1)
        ss = np.repeat(src, C, axis=1)
        return _gather_pairs(self._u32()[:1], S[:1], rr, ss).reshape(N, P, C)

    def decode_rows(self, coefficients, rows=None):
        """Raw values of every coefficient vector (C', M, Kmax) at the rows ``rows`` (R,; None: all
        ``V L``): (M, R, C) float32, before the colour model (:meth:`decode_at`, the same values
        bit for bit: one decode order, :func:`_decode_dense`)."""
        UT = self._u32t()
        C = self.n_channels
        S = np.ascontiguousarray(coefficients, dtype=np.float32)
        if self.format == "DFMF":
            Ur = UT if rows is None else np.ascontiguousarray(UT[:, :, np.asarray(rows, dtype=np.int64)])
            return _decode_dense(Ur, S)
        if rows is not None:
            UT = np.ascontiguousarray(UT[:, :, (np.asarray(rows, dtype=np.int64)[:, None] * C + np.arange(C)).ravel()])
        M = S.shape[1]
        return _decode_dense(UT, S[:1]).reshape(M, -1, C)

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
        L, V, C = len(self.lights), len(self.views), self.n_channels
        out = self.texel_values(self._texels(x0, y0, w, h), f"block x0={x0} y0={y0} w={w} h={h}")
        out = out.reshape(h, w, V, L, C)
        if brdf:
            out = to_brdf(out, self.lights[None, :, :], self.cosine_divided)
        return out

    def block_rows(self, x0, y0, w, h, rows):
        """The values of a block's texels at the rows ``rows`` (R,) (``v L + l``) only:
        (h w, R, C) float32, texels row-major (:meth:`block` restricted to those rows, the same
        values bit for bit)."""
        self._check_block(x0, y0, w, h)
        return self.texel_values(self._texels(x0, y0, w, h), f"block x0={x0} y0={y0} w={w} h={h}", rows)

    def texel_values(self, texels, what="texels", rows=None):
        """The light-view values of the texels ``texels`` (N,) (flat ``y W + x``): (N, R, C) float32.

        ``rows`` (R,): the rows ``v L + l`` to decode (None: all ``V L``, in that order).
        ``SxV[texels] @ U[rows]^T`` per channel, then the colour model; checked finite.
        """
        return self.finish(self.decode_rows(self._sxv32(np.asarray(texels, dtype=np.int64)), rows), what)

    def view_means(self, band=32):
        """Every texel's mean over the lights and channels of each view: (H, W, V) float32.

        For the linear colour models (DFMF model 0 and FMF) the mean is taken on the factors
        (``SxV . mean_l U``), which costs ``V`` instead of ``V L`` dot products per texel; for
        the others the values are decoded ``band`` rows at a time and averaged.
        """
        L, V, C = len(self.lights), len(self.views), self.n_channels
        H, W = self.height, self.width
        if self.colour_model != 0:
            out = np.empty((H, W, V), np.float32)
            for y0 in range(0, H, band):
                h = min(band, H - y0)
                out[y0:y0 + h] = self.block(0, y0, W, h).mean(axis=(3, 4))
            return out
        U = self._u32()
        per = V * L * (C if self.format == "FMF" else 1)
        acc = np.zeros((H * W, V), np.float64)
        for c, f in enumerate(self._factors):
            ubar = U[c, :per].reshape(V, -1, U.shape[2]).mean(axis=1, dtype=np.float64)  # (V, K)
            ubar = np.ascontiguousarray(ubar[:, :f["K"]])
            for t0 in range(0, H * W, band * W):  # bands of texels: memory stays at a band of SxV
                t1 = min(H * W, t0 + band * W)  # (one fixed-order dot per texel and view)
                acc[t0:t1] += _dot_rows64(np.ascontiguousarray(f["SxV"][t0:t1], dtype=np.float32), ubar)
        out = (acc / len(self._factors)).astype(np.float32).reshape(H, W, V)
        if not np.all(np.isfinite(out)):
            raise BTFError(f"{self.path}: the view means overflow (NaN or Inf)")
        return out

    def draw_rows(self, xy, n_pairs, seed, view_weights=None, n_holdout=0):
        """Rows ``v L + l`` of the fit pairs and held-out pairs of the texels ``xy`` (N, 2), sorted.

        Each texel's ``n_pairs`` distinct fit pairs and ``n_holdout`` held-out pairs (disjoint
        from them) come from a counter-based stream keyed by the seed and the texel's position
        (:mod:`pilefit.btf.draws`): they do not depend on the block, the tile or the machine,
        and the fit pairs are the same whatever ``n_holdout`` is. ``view_weights`` (V,)
        non-negative, optional: a fit pair is drawn with probability proportional to its view's
        weight (stratified, without replacement); None: uniformly. The held-out pairs are drawn
        uniformly from the rest. Views that leave the image for a texel (:meth:`_views_inside`,
        a registered read near the border) are not drawn from, unless too few pairs would remain.

        Returns ``fit (N, n_pairs)`` and ``held (N, n_holdout)`` int64. ValueError naming the
        file for ``n_pairs`` outside ``[1, L V)``, ``n_holdout`` outside ``[0, L V - n_pairs]``,
        a negative seed or bad weights.
        """
        L, V = len(self.lights), len(self.views)
        total = L * V
        if n_holdout and (n_pairs is None or n_pairs >= total):
            raise ValueError(f"{self.path}: n_pairs={n_pairs} uses all {total} pairs, none is left to hold out")
        if n_pairs is None or not 1 <= n_pairs < total:
            raise ValueError(f"{self.path}: n_pairs must be in [1, {total}), got {n_pairs}")
        if not 0 <= n_holdout <= total - n_pairs:
            raise ValueError(f"{self.path}: n_holdout must be in [0, {total - n_pairs}] (the pairs left after "
                             f"n_pairs={n_pairs} of {total}), got {n_holdout}")
        if seed < 0:
            raise ValueError(f"{self.path}: seed must be >= 0, got {seed}")
        xy = np.asarray(xy, dtype=np.int64).reshape(-1, 2)
        inside = self._views_inside(xy[:, 1] * self.width + xy[:, 0])
        return draws.draw_rows(xy, seed, int(n_pairs), L, V, view_weights, int(n_holdout), inside, str(self.path))

    def pair_indices(self, x, y, n_pairs, seed, view_weights=None):
        """Row indices ``v L + l`` of the light-view pairs of texel ``(x, y)``, sorted.

        The fit pairs of :meth:`draw_rows` for one texel; ``n_pairs`` None or ``>= L V``: all
        pairs in order.
        """
        total = len(self.lights) * len(self.views)
        if n_pairs is None or n_pairs >= total:
            return np.arange(total)
        return self.draw_rows([(x, y)], n_pairs, seed, view_weights)[0][0]

    def _strata(self, view_weights, n_pairs):
        """Strata of the weighted draw, ``(views, counts)`` (:func:`pilefit.btf.draws.strata`)."""
        V = len(self.views)
        w = np.asarray(view_weights, dtype=np.float64)
        if w.shape != (V,):
            raise ValueError(f"{self.path}: view_weights must be {V} finite numbers >= 0, got shape {w.shape}")
        return draws.strata(w, n_pairs, len(self.lights), str(self.path))

    def pairs(self, x0, y0, w, h, n_pairs=4096, seed=0, brdf=False, view_weights=None):
        """A seeded random subset of light-view pairs for every texel of a block.

        Parameters
        ----------
        x0, y0, w, h : int   the block (columns x0..x0+w-1, rows y0..y0+h-1).
        n_pairs : int or None
            Pairs per texel; None or ``>= L V`` gives all pairs in the fixed order
            ``v L + l`` (and ``wi``, ``wo`` are then read-only broadcast views).
        seed : int >= 0
            Each texel's subset is keyed by the seed and the texel's position
            (:meth:`draw_rows`): it does not depend on the block.
        brdf : bool   return ``f`` instead of the stored values.
        view_weights : (V,) array, optional   draw pairs by their view's weight (:meth:`pair_indices`)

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
            rows = self.draw_rows(self._block_xy(x0, y0, w, h), n_pairs, seed, view_weights)[0]
        return self._pairs_at(t, rows, h, w, full, brdf, f"pairs of block x0={x0} y0={y0}")

    def _views_inside(self, texels):
        """The views whose values the texels ``texels`` (N,) read from inside the image, (N, V)
        bool, or None: all of them.

        Always None for a file read as it is; a registered read (:class:`pilefit.parallax.RegisteredBTF`)
        looks views up at displaced texels, which near the border can leave the image.
        """
        return None

    def holdout_indices(self, x, y, n_pairs, n_holdout, seed, view_weights=None):
        """Row indices ``v L + l`` of ``n_holdout`` held-out pairs of texel ``(x, y)``, sorted.

        The held-out pairs of :meth:`draw_rows` for one texel: disjoint from the fit pairs of
        :meth:`pair_indices` ``(x, y, n_pairs, seed, view_weights)``. ValueError when ``n_pairs``
        covers all pairs (None or ``>= L V``: nothing is left to hold out) or when fewer than
        ``n_holdout`` pairs remain.
        """
        return self.draw_rows([(x, y)], n_pairs, seed, view_weights, n_holdout)[1][0]

    def _block_xy(self, x0, y0, w, h):
        """Columns and rows (N, 2) of the texels of a block, row by row."""
        yy, xx = np.mgrid[y0:y0 + h, x0:x0 + w]
        return np.stack([xx.ravel(), yy.ravel()], axis=1)

    def holdout_pairs(self, x0, y0, w, h, n_pairs, n_holdout, seed=0, brdf=False, view_weights=None):
        """The held-out light-view pairs of every texel of a block (:meth:`holdout_indices`).

        Same layout as :meth:`pairs`: ``wi, wo (h, w, n_holdout, 3)``, ``values (h, w,
        n_holdout, C)``, float32. They are disjoint from the pairs ``pairs(x0, y0, w, h,
        n_pairs, seed)`` gives for the same texels and do not depend on the block.
        """
        self._check_block(x0, y0, w, h)
        t = self._texels(x0, y0, w, h)
        rows = self.draw_rows(self._block_xy(x0, y0, w, h), n_pairs, seed, view_weights, n_holdout)[1]
        return self._pairs_at(t, rows, h, w, False, brdf, f"held-out pairs of block x0={x0} y0={y0}")

    def _values_at(self, t, rows, what):
        """RGB values of texels ``t`` (N,) at the rows ``rows`` (N, P): (N, P, C) float32, checked finite."""
        return self.finish(self._decode_rows(t, rows), what)

    def _pairs_at(self, t, rows, h, w, full, brdf, what):
        """Decode texels ``t`` at the rows ``rows`` (N, P); directions and values (h, w, P, .)."""
        L, V = len(self.lights), len(self.views)
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        P = rows.shape[1]
        if P:
            vals = self._values_at(t, rows, what)
        else:
            vals = np.empty((len(t), 0, self.n_channels), np.float32)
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
        C = self.n_channels
        UT = self._u32t()
        raw = np.empty((self.width * self.height, C), np.float32)
        for c in range(C):  # one channel's factors at a time (memory: one SxV in float32)
            f = self._factors[0 if self.format == "FMF" else c]
            u = UT[:1, :f["K"], r * C + c] if self.format == "FMF" else UT[c:c + 1, :f["K"], r]
            S = np.asarray(f["SxV"], dtype=np.float32)[None]
            raw[:, c] = _decode_dense(np.ascontiguousarray(u[:, :, None]), S)[:, 0, 0]
        out = self.finish(raw, f"image (view {view_index}, light {light_index})")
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
