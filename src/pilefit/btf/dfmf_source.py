"""The values :func:`pilefit.btf.dfmf_write.write_btf` factorises, as encoded blocks of texels.

A :class:`Source` wraps the writer's ``values`` (an array, a callable ``values(x0, y0, w, h)``
or an iterator of ``(x0, y0, block)``), checks every block's shape and finiteness, encodes
it into the colour model's channels and hands it over channel-major, ``(C, n, V L)`` float32,
with the indices ``y W + x`` of its texels: the block protocol of :mod:`pilefit.btf.lowrank`.
"""

from __future__ import annotations

import numpy as np

from .colour import encode_colour
from .dfmf_layout import BTFError
from .dfmf_parse import check_finite

__all__ = ["Source", "runs"]


class Source:
    """The matrices to factorise, ``B_c`` (cols = texels x rows = V L), encoded, float32.

    :meth:`passes` yields ``(texels, block)`` with ``block`` of shape (C, n, V L): for an
    array, one block holding the whole (channel-major) matrix; for a callable, one block
    per ``block x block`` texels (the callable is called again on every pass).
    :meth:`once` validates and encodes the blocks of an iterator, read once.
    """

    def __init__(self, values, width, height, rows, C, colour_model, block, path):
        self.rows, self.C, self.model, self.block = rows, C, colour_model, block
        self.W, self.H = width, height
        self.values = values
        self.path = path
        self.kind = "array" if isinstance(values, np.ndarray) else ("callable" if callable(values) else "iter")
        self.B = None
        if self.kind == "array":
            self.B = self._channel_major(values, path)

    def _channel_major(self, values, path):
        cols = self.W * self.H
        cm = np.moveaxis(values, -1, 0)
        if self.model == 0 and values.dtype == np.float32 and cm.flags.c_contiguous:
            B = cm.reshape(self.C, cols, self.rows)  # a view: the renderer writes this layout
            check_finite(B, path, "values")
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
            blk = encode_colour(blk, self.model)
        # channel-major and contiguous, so the products below run at BLAS speed
        return np.ascontiguousarray(np.moveaxis(blk, -1, 0), dtype=np.float32)

    def _call(self, x0, y0, w, h):
        blk = self.values(x0, y0, w, h)
        if np.ndim(blk) != 5 or np.shape(blk)[:2] != (h, w) or \
                np.shape(blk)[2] * np.shape(blk)[3] != self.rows or np.shape(blk)[4] != self.C:
            raise BTFError(f"{self.path}: values({x0}, {y0}, {w}, {h}) returned shape "
                           f"{np.shape(blk)}, expected ({h}, {w}, V, L, {self.C})")
        yy, xx = np.mgrid[y0:y0 + h, x0:x0 + w]
        return (yy * self.W + xx).ravel(), self._encode(blk, self.path)

    def passes(self, bands=False):
        """Yield ``(texel indices or slice, encoded block (C, n, V L))`` covering the image once.

        ``bands``: blocks of whole rows (or row segments) of about ``block**2`` texels, so
        that the texels of a block are few contiguous runs (for the streamed ``U = I`` file).
        """
        if self.kind == "iter":
            raise RuntimeError("iterators give one pass only")
        if self.B is not None:
            yield slice(0, self.W * self.H), self.B
            return
        bs = self.block
        if bands:
            n = bs * bs
            w = min(self.W, n)
            h = max(1, n // self.W)
            for y0 in range(0, self.H, h):
                for x0 in range(0, self.W, w):
                    yield self._call(x0, y0, min(w, self.W - x0), min(h, self.H - y0))
            return
        for y0 in range(0, self.H, bs):
            for x0 in range(0, self.W, bs):
                yield self._call(x0, y0, min(bs, self.W - x0), min(bs, self.H - y0))

    def once(self):
        """The iterator's ``(x0, y0, block)`` items as ``(texels, encoded block)``, checked.

        Raises :class:`BTFError` for a malformed item, a block outside the image and, at the
        end, for blocks that do not cover every texel exactly once.
        """
        C, W, H, path = self.C, self.W, self.H, self.path
        seen = np.zeros(W * H, np.int32)
        for item in self.values:
            try:
                x0, y0, blk = item
            except (TypeError, ValueError):
                raise BTFError(f"{path}: an iterator of values must yield (x0, y0, block)") from None
            blk = np.asarray(blk)
            if blk.ndim != 5 or blk.shape[4] != C:
                raise BTFError(f"{path}: block at ({x0}, {y0}) has shape {blk.shape}, "
                               f"expected (h, w, V, L, {C})")
            h, w = blk.shape[:2]
            if x0 < 0 or y0 < 0 or x0 + w > W or y0 + h > H or blk.shape[2] * blk.shape[3] != self.rows:
                raise BTFError(f"{path}: block at ({x0}, {y0}) of shape {blk.shape} does not fit "
                               f"a {W} x {H} image with {self.rows} light-view pairs")
            yy, xx = np.mgrid[y0:y0 + h, x0:x0 + w]
            t = (yy * W + xx).ravel()
            seen[t] += 1
            yield t, self._encode(blk, path)
        if np.any(seen != 1):
            raise BTFError(f"{path}: the blocks cover {np.sum(seen == 0)} texels zero times and "
                           f"{np.sum(seen > 1)} more than once")

    def gather(self, dtype):
        """All of one pass in one array ``(C, texels, rows)`` of ``dtype``."""
        B = np.zeros((self.C, self.W * self.H, self.rows), dtype)
        for t, blk in self.passes():
            for c in range(self.C):
                B[c, t] = blk[c]
        return B


def runs(t):
    """Contiguous runs of texel indices: list of ``(first texel, position in t, length)``."""
    if isinstance(t, slice):
        return [(t.start, 0, t.stop - t.start)]
    t = np.asarray(t)
    cut = np.flatnonzero(np.diff(t) != 1) + 1
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [len(t)]])
    return [(int(t[a]), int(a), int(b - a)) for a, b in zip(starts, ends)]
