"""Reading Bonn DFMF (and FMF) ``.btf`` files, memory-mapped (layout: :mod:`pilefit.btf.dfmf_layout`).

* :func:`read_btf` / :class:`BTF`: the header parsed and checked against the file length
  (:mod:`pilefit.btf.dfmf_parse`), the factors memory-mapped, decoded on demand per block
  (:meth:`BTF.block`), per seeded pair subset (:meth:`BTF.pairs`, a numba gather; the draws:
  :mod:`pilefit.btf.dfmf_pairs`) or per image (:meth:`BTF.image`), through the colour model
  (:mod:`pilefit.btf.colour`); the decode kernels and :func:`~pilefit.btf.dfmf_decode.to_brdf`
  (``f`` from stored ``f cos_i`` values) are :mod:`pilefit.btf.dfmf_decode`;
* :func:`btf_header`: the header as a dict (``pilefit info``).
"""

from __future__ import annotations

import mmap
from pathlib import Path

import numpy as np

from .colour import COLOUR_MODELS, decode_colour
from .dfmf_decode import _decode_dense, _dot_rows64, _gather_pairs, to_brdf
from .dfmf_layout import TAGS, BTFError
from .dfmf_pairs import PairDraws
from .dfmf_parse import Cursor, parse_common, parse_factor
from .dfmf_parse import check_finite as _scan_finite
from .directions import from_spherical, to_spherical

__all__ = ["BTF", "read_btf", "btf_header"]


# --------------------------------------------------------------------------- the BTF object


class BTF(PairDraws):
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

    def _values_at(self, t, rows, what):
        """RGB values of texels ``t`` (N,) at the rows ``rows`` (N, P): (N, P, C) float32, checked finite."""
        return self.finish(self._decode_rows(t, rows), what)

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
